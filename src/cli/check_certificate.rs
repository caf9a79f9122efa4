//! `marvel check-certificate C`: recompute a certificate's proof from the certificate alone
//! (it embeds the benchmark text and the policy), compare every field it states with the
//! recomputation, and confirm or refute it; a confirmed certificate's verdict is printed with
//! its scope (docs/verdicts.md).
//!
//! With `--bench` and `--policy` it also confirms that the certificate is about exactly those
//! files; without `--bench`, a certificate that names a built-in benchmark must embed marvel's
//! built-in text of that name. The full SHA-256 of the benchmark and the policy are printed, so
//! a user can compare them with their own files.
//!
//! The check is [`crate::jobs::verify::check`]; with `--json` its outcome is printed as one JSON
//! object.
//!
//! Exit status: 0 when confirmed, 2 when refuted, 1 when unreadable (docs/exit-codes.md).

use std::path::PathBuf;

use crate::jobs::verify::CheckJob;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Certificate JSON file written by `marvel verify --out`.
    pub certificate: PathBuf,
    /// Also require that the certificate is about this benchmark (a TOML file or a built-in
    /// name): its text must be the certificate's, byte for byte.
    #[arg(long)]
    pub bench: Option<String>,
    /// Also require that the certificate is about this policy file, JSON or ONNX (same parameters).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Print one JSON object (confirmed or refuted, the scope, the SHA-256s) instead of the
    /// report.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> anyhow::Result<super::Status> {
    let c = crate::jobs::verify::check(&CheckJob {
        certificate: args.certificate,
        bench: args.bench,
        policy: args.policy,
    })?;
    if args.json {
        super::print_json(&c)?;
    } else if let (Some(parts), Some(verdict)) = (c.parts, &c.verdict) {
        println!(
            "confirmed: benchmark {}, {parts} part(s), recomputed from the certificate; every \
             stated field matches",
            c.benchmark
        );
        println!("benchmark sha256 {}", c.benchmark_sha256);
        println!("policy    sha256 {}", c.policy_sha256);
        println!("{verdict}");
        if c.written_by != c.checked_by {
            println!(
                "note: written by marvel {}, checked by marvel {}",
                c.written_by, c.checked_by
            );
        }
    } else {
        for r in &c.problems {
            println!("refuted: {r}");
        }
    }
    if c.confirmed {
        Ok(super::Status::Done)
    } else {
        eprintln!(
            "marvel: certificate {} refuted ({} problem(s))",
            c.certificate,
            c.problems.len()
        );
        Ok(super::Status::NotVerified)
    }
}
