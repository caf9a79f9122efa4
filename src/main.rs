//! The `marvel` command line: parse, dispatch to `marvel::cli`, print one-line errors.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use marvel::cli;

/// marvel: verification-based safe policy synthesis.
#[derive(Debug, Parser)]
#[command(name = "marvel", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Verify a policy on a known-dynamics benchmark; print the verdict and write a certificate.
    Verify(cli::verify::Args),
    /// Recompute a verification certificate from itself and confirm or refute it.
    CheckCertificate(cli::check_certificate::Args),
    /// Benchmarks (speed ratios measured in the same run).
    Bench(cli::bench::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Verify(a) => cli::verify::run(a),
        Command::CheckCertificate(a) => cli::check_certificate::run(a),
        Command::Bench(a) => cli::bench::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("marvel: error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes on one line, joined by ": ", leaving out a cause whose text the
/// message already contains.
fn one_line(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let part = cause.to_string();
        if !text.contains(&part) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&part);
        }
    }
    text.replace('\n', " ")
}
