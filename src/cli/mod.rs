//! The `marvel` subcommands. Each module has a clap `Args` struct and a `run` function; the
//! binary only parses and dispatches.

pub mod bench;
pub mod bench_verify;
pub mod check_certificate;
pub mod verify;
