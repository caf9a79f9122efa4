//! `marvel check-certificate C`: recompute a certificate's proof from the certificate alone
//! (it embeds the benchmark text and the policy) and confirm or refute it.
//!
//! Exit status: 0 when confirmed, 1 when refuted or unreadable.

use std::path::PathBuf;

use anyhow::bail;

use crate::verify::certificate::Certificate;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Certificate JSON file written by `marvel verify --out`.
    pub certificate: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let cert = Certificate::load(&args.certificate)?;
    match cert.check() {
        Ok(report) => {
            println!(
                "confirmed: benchmark {} (sha256 {}), {} part(s), recomputed from the certificate",
                cert.benchmark.name,
                &cert.benchmark.sha256[..16.min(cert.benchmark.sha256.len())],
                report.parts
            );
            if report.inductive {
                println!(
                    "every rollout from S0 returns into S0 within K = {} steps, safe throughout \
                     (safe for unbounded time)",
                    report.max_k
                );
            } else {
                println!(
                    "every rollout from S0 is safe up to its step T' (at most {})",
                    report.horizon
                );
            }
            if cert.marvel_version != env!("CARGO_PKG_VERSION") {
                println!(
                    "note: written by marvel {}, checked by marvel {}",
                    cert.marvel_version,
                    env!("CARGO_PKG_VERSION")
                );
            }
            Ok(())
        }
        Err(reasons) => {
            for r in &reasons {
                println!("refuted: {r}");
            }
            bail!(
                "certificate {} refuted ({} problem(s))",
                args.certificate.display(),
                reasons.len()
            )
        }
    }
}
