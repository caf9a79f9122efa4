//! `marvel verify BENCH --policy P [--out cert.json]`: verify a policy on a known-dynamics
//! benchmark, print the verdict with its scope (docs/verdicts.md) and the loss, and write a
//! certificate.
//!
//! Exit status: 0 when verified, 2 when not verified, 1 on an error (docs/exit-codes.md).

use std::path::PathBuf;

use anyhow::{bail, Context};

use crate::benchmark::Benchmark;
use crate::policy::{Policy, PolicyDomain};
use crate::verify::certificate::Certificate;
use crate::verify::scope::verified_line;
use crate::verify::{verify, VerifyOptions, DEFAULT_ORDER};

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
    /// Policy JSON file.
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
}

pub fn run(args: Args) -> anyhow::Result<super::Status> {
    if args.max_parts == 0 {
        bail!("--max-parts must be at least 1");
    }
    if args.order == 0 {
        bail!("--order must be at least 1");
    }
    let bench = Benchmark::resolve(&args.bench)?;
    let policy = Policy::load(&args.policy)?;
    policy
        .check_dims(bench.state_dim(), bench.action_dim())
        .with_context(|| {
            format!(
                "policy {} does not fit benchmark {} ({} state variables, {} actions)",
                args.policy.display(),
                bench.name,
                bench.state_dim(),
                bench.action_dim()
            )
        })?;
    let options = VerifyOptions {
        domain: match args.domain {
            Domain::Deeppoly => PolicyDomain::DeepPoly,
            Domain::Deepz => PolicyDomain::DeepZ,
        },
        order: args.order,
        max_parts: args.max_parts,
    };
    let v = verify(&bench, &policy, &options)?;
    println!(
        "benchmark {}, policy {} ({} parameters), domain {}, horizon {}",
        bench.label(),
        args.policy.display(),
        policy.num_params(),
        options.domain.name(),
        bench.horizon
    );
    let verified_parts = v.parts.iter().filter(|p| p.verified()).count();
    println!(
        "parts: {} ({} verified), mean loss {}",
        v.parts.len(),
        verified_parts,
        v.loss
    );
    if let Some(out) = args.out.as_ref().filter(|_| v.verified) {
        Certificate::new(&bench, &policy, &options, &v).save(out)?;
        println!("certificate written to {}", out.display());
    }
    if let Some(scope) = v.scope(&bench, &policy) {
        println!("{}", verified_line(&scope));
        Ok(super::Status::Done)
    } else {
        let reason = if !v.s0_safe {
            "S0 is not inside phi_safe".to_string()
        } else if let Some(f) = v.first_failure() {
            format!("the abstraction failed on a part: {f}")
        } else {
            format!("mean abstract safety loss {} > 0", v.loss)
        };
        println!("not verified: {reason}");
        if let Some(out) = &args.out {
            println!("no certificate written to {}", out.display());
        }
        eprintln!("marvel: not verified: {reason}");
        Ok(super::Status::NotVerified)
    }
}
