//! Raw bindings: bindgen's output for the MuJoCo 2.2.2 headers, the process-global error and
//! warning hooks, and the four OSMesa functions the renderer needs.
#![allow(
    non_upper_case_globals,
    non_camel_case_types,
    non_snake_case,
    dead_code,
    clippy::all,
    clippy::pedantic,
    unsafe_op_in_unsafe_fn
)]

include!(concat!(env!("OUT_DIR"), "/mujoco_bindings.rs"));

/// Signature of MuJoCo's user error/warning handlers. `"C-unwind"` because marvel's error
/// handler unwinds (see `sim::error`).
pub type MessageHandler = Option<unsafe extern "C-unwind" fn(msg: *const std::os::raw::c_char)>;

unsafe extern "C-unwind" {
    /// Process-global fatal error hook; when null MuJoCo prints, waits for Enter and exits.
    pub static mut mju_user_error: MessageHandler;
    /// Process-global warning hook; when null MuJoCo prints to stdout and MUJOCO_LOG.TXT.
    pub static mut mju_user_warning: MessageHandler;
}

/// Opaque OSMesa context.
#[repr(C)]
pub struct osmesa_context {
    _private: [u8; 0],
}
pub type OSMesaContext = *mut osmesa_context;

pub const OSMESA_RGBA: u32 = 0x1908; // GL_RGBA
pub const GL_UNSIGNED_BYTE: u32 = 0x1401;

unsafe extern "C" {
    pub fn OSMesaCreateContextExt(
        format: u32,
        depth_bits: i32,
        stencil_bits: i32,
        accum_bits: i32,
        sharelist: OSMesaContext,
    ) -> OSMesaContext;
    pub fn OSMesaMakeCurrent(
        ctx: OSMesaContext,
        buffer: *mut std::ffi::c_void,
        kind: u32,
        width: i32,
        height: i32,
    ) -> u8;
    pub fn OSMesaDestroyContext(ctx: OSMesaContext);
}
