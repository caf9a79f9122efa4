//! Generates the MuJoCo 2.2.2 FFI bindings from the vendored headers and links Debian's
//! `libmujoco`. (`libOSMesa` is loaded at run time by the renderer, through `osmesa-sys`.)
//!
//! Every imported function gets the `"C-unwind"` ABI: marvel's MuJoCo error handler unwinds out
//! of MuJoCo with a Rust panic payload (see `src/sim/error.rs`), and unwinding through a foreign
//! call is only defined when the call is declared `"C-unwind"`.

use std::env;
use std::path::PathBuf;

fn main() {
    let manifest =
        PathBuf::from(env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let include = manifest.join("vendor-headers");
    println!("cargo:rerun-if-changed=vendor-headers/mujoco");
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rustc-link-lib=dylib=mujoco");

    let bindings = bindgen::Builder::default()
        .header(include.join("mujoco/mujoco.h").to_string_lossy())
        .clang_arg(format!("-I{}", include.display()))
        .allowlist_function("mj_.*|mju_.*|mjv_.*|mjr_.*")
        .allowlist_type("mj.*")
        .allowlist_var("mjVERSION_HEADER|mjN.*|mjMAX.*|mjMIN.*")
        // The process-global error/warning hooks are declared by hand with a "C-unwind" type.
        .blocklist_item("mju_user_error|mju_user_warning")
        .override_abi(bindgen::Abi::CUnwind, "mj.*")
        .prepend_enum_name(false)
        .derive_default(true)
        .layout_tests(false)
        .generate_comments(false)
        .generate()
        .expect("bindgen failed on vendor-headers/mujoco/mujoco.h (is libclang-dev installed?)");
    let out = PathBuf::from(env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    bindings
        .write_to_file(out.join("mujoco_bindings.rs"))
        .expect("cannot write the MuJoCo bindings into OUT_DIR");
}
