//! Helpers shared by the end-to-end tests (each `tests/*.rs` file is its own crate; this module
//! is included with `mod common;`).

use std::process::Command;

/// Runs the `marvel` binary: (exit success, stdout, stderr).
pub fn marvel(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_marvel"))
        .args(args)
        .output()
        .expect("the marvel binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}
