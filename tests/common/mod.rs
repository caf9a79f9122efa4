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

/// Runs the `marvel` binary for a command that ran to its end, verified (status 0) or not
/// (status 2): (ran, stdout, stderr).
#[allow(dead_code)] // not every test crate uses it
pub fn marvel_ran(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_marvel"))
        .args(args)
        .output()
        .expect("the marvel binary runs");
    (
        matches!(out.status.code(), Some(0) | Some(2)),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}
