//! `marvel verify BENCH --policy P [--out cert.json]`: verify a policy on a known-dynamics
//! benchmark, print the verdict with its scope (docs/verdicts.md) and the loss, and write a
//! certificate (the job: [`crate::jobs::verify`]); with `--json`, the verdict as one JSON object.
//!
//! Exit status: 0 when verified, 2 when not verified, 1 on an error (docs/exit-codes.md).

use std::path::PathBuf;

use crate::jobs::verify::VerifyJob;
use crate::policy::PolicyDomain;
use crate::verify::{VerifyOptions, DEFAULT_ORDER};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Domain {
    Deeppoly,
    Deepz,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Benchmark file (TOML) or the name of an embedded benchmark (cartpole-linear, cartpole,
    /// pendulum).
    pub bench: String,
    /// Policy file: marvel's JSON or an ONNX model (`.onnx`).
    #[arg(long)]
    pub policy: PathBuf,
    /// Write the certificate here when the policy is verified (written to a temporary name,
    /// then renamed). A policy that is not verified writes nothing, so an earlier good
    /// certificate at this path is never replaced by a failed one.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Abstract domain for MLP policies.
    #[arg(long, value_enum, default_value_t = Domain::Deeppoly)]
    pub domain: Domain,
    /// Cap on the number of parts of S0 (input-space partitioning).
    #[arg(long, value_parser = super::flags::at_least_one, default_value_t = 64)]
    pub max_parts: usize,
    /// Girard order ρ: at most n·ρ generators per step.
    #[arg(long, value_parser = super::flags::at_least_one, default_value_t = DEFAULT_ORDER)]
    pub order: usize,
    /// Print one JSON object (the verdict, its scope and the loss) instead of the report.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> anyhow::Result<super::Status> {
    let job = VerifyJob {
        bench: args.bench,
        policy: args.policy,
        out: args.out,
        options: VerifyOptions {
            domain: match args.domain {
                Domain::Deeppoly => PolicyDomain::DeepPoly,
                Domain::Deepz => PolicyDomain::DeepZ,
            },
            order: args.order,
            max_parts: args.max_parts,
        },
    };
    let v = crate::jobs::verify::run(&job)?;
    if args.json {
        super::print_json(&v)?;
    } else {
        println!(
            "benchmark {}, policy {} ({} parameters), domain {}, horizon {}",
            v.benchmark, v.policy, v.parameters, v.domain, v.horizon
        );
        println!(
            "parts: {} ({} verified), mean loss {}",
            v.parts, v.verified_parts, v.loss
        );
        if let Some(out) = &v.certificate {
            println!("certificate written to {out}");
        }
        println!("{}", v.verdict);
        if let Some(out) = job.out.as_ref().filter(|_| !v.verified) {
            println!("no certificate written to {}", out.display());
        }
    }
    match &v.reason {
        None => Ok(super::Status::Done),
        Some(reason) => {
            eprintln!("marvel: not verified: {reason}");
            Ok(super::Status::NotVerified)
        }
    }
}
