//! Raw bindings: bindgen's output for the MuJoCo 2.2.2 headers and the process-global error and
//! warning hooks. (OSMesa's come from the `osmesa-sys` crate, see `sim::render`.)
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
