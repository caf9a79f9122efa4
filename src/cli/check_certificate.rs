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
//! Exit status: 0 when confirmed, 2 when refuted, 1 when unreadable (docs/exit-codes.md).

use std::path::PathBuf;

use crate::benchmark::Benchmark;
use crate::policy::Policy;
use crate::verify::certificate::Certificate;
use crate::verify::scope::verified_line;

/// The embedded benchmark as reports name it (built-in only by content).
fn benchmark_label(cert: &Certificate) -> String {
    Benchmark::parse(&cert.benchmark.text, "<certificate benchmark>")
        .map(|b| b.label())
        .unwrap_or_else(|_| format!("`{}`", cert.benchmark.name))
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Certificate JSON file written by `marvel verify --out`.
    pub certificate: PathBuf,
    /// Also require that the certificate is about this benchmark (a TOML file or a built-in
    /// name): its text must be the certificate's, byte for byte.
    #[arg(long)]
    pub bench: Option<String>,
    /// Also require that the certificate is about this policy JSON file (same parameters).
    #[arg(long)]
    pub policy: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<super::Status> {
    let cert = Certificate::load(&args.certificate)?;
    let bench = args.bench.as_deref().map(Benchmark::resolve).transpose()?;
    let policy = args.policy.as_deref().map(Policy::load).transpose()?;
    match cert.check_with(bench.as_ref(), policy.as_ref()) {
        Ok(report) => {
            println!(
                "confirmed: benchmark {}, {} part(s), recomputed from the certificate; every \
                 stated field matches",
                benchmark_label(&cert),
                report.parts
            );
            println!("benchmark sha256 {}", cert.benchmark.sha256);
            println!("policy    sha256 {}", cert.policy_sha256);
            println!("{}", verified_line(&report.scope));
            if cert.marvel_version != env!("CARGO_PKG_VERSION") {
                println!(
                    "note: written by marvel {}, checked by marvel {}",
                    cert.marvel_version,
                    env!("CARGO_PKG_VERSION")
                );
            }
            Ok(super::Status::Done)
        }
        Err(reasons) => {
            for r in &reasons {
                println!("refuted: {r}");
            }
            eprintln!(
                "marvel: certificate {} refuted ({} problem(s))",
                args.certificate.display(),
                reasons.len()
            );
            Ok(super::Status::NotVerified)
        }
    }
}
