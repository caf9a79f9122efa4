//! marvel's Python module, as a researcher uses it: built and installed into the repository's
//! `.venv/` (made by `.ci/install-deps`) with `maturin develop --release`, then its pytest
//! suite (python/tests/) runs against this build of the `marvel` command. The module shares
//! this workspace's `target/`, so after the first build only changed crates recompile.

use std::path::{Path, PathBuf};
use std::process::Command;

fn venv() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv")
}

/// The virtual environment's `tool`, or a failure that says how to make it.
fn venv_tool(tool: &str) -> PathBuf {
    let path = venv().join("bin").join(tool);
    assert!(
        path.exists(),
        "{} does not exist: run .ci/install-deps (it creates {} with python/requirements.txt) \
         before `cargo test`",
        path.display(),
        venv().display()
    );
    path
}

fn run(mut cmd: Command, what: &str) {
    let status = cmd
        .status()
        .unwrap_or_else(|e| panic!("cannot run {what}: {e}"));
    assert!(status.success(), "{what} failed ({status})");
}

#[test]
fn the_python_module_builds_installs_and_passes_its_pytest_suite() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = venv_tool("python");
    let maturin = venv_tool("maturin");
    venv_tool("pytest");
    let mut build = Command::new(&maturin);
    build
        .current_dir(root)
        .args(["develop", "--release", "--quiet"])
        .env("VIRTUAL_ENV", venv())
        // Inherited from this test's cargo: they would point the nested build elsewhere.
        .env_remove("CARGO_TARGET_DIR")
        .env_remove("RUSTFLAGS");
    run(build, "maturin develop --release (the Python module)");
    let mut pytest = Command::new(&python);
    pytest
        .current_dir(root)
        .args([
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "python/tests",
        ])
        .env("MARVEL_BIN", env!("CARGO_BIN_EXE_marvel"));
    run(pytest, "pytest python/tests");
}
