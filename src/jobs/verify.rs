//! Verifying a policy on a known-dynamics benchmark and writing its certificate (`marvel
//! verify`), and recomputing a certificate's proof from the certificate alone (`marvel
//! check-certificate`). Each verdict comes with its scope (docs/verdicts.md).

use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;

use crate::benchmark::Benchmark;
use crate::policy::Policy;
use crate::verify::certificate::Certificate;
use crate::verify::scope::{verified_line, Scope};
use crate::verify::{verify, VerifyOptions};

/// One verification.
#[derive(Debug, Clone)]
pub struct VerifyJob {
    /// A benchmark file or the name of an embedded benchmark.
    pub bench: String,
    /// The policy file.
    pub policy: PathBuf,
    /// Where to write the certificate when the policy is verified (a policy that is not
    /// verified writes nothing, so an earlier certificate at this path is never replaced by a
    /// failed one).
    pub out: Option<PathBuf>,
    pub options: VerifyOptions,
}

/// The verdict: the fields of `marvel verify --json`.
#[derive(Debug, Clone, Serialize)]
pub struct VerifySummary {
    /// How reports name the benchmark ([`Benchmark::label`]).
    pub benchmark: String,
    pub policy: String,
    pub parameters: usize,
    /// `"deeppoly"` or `"deepz"`.
    pub domain: &'static str,
    pub horizon: usize,
    /// Parts of S0, and how many of them were verified.
    pub parts: usize,
    pub verified_parts: usize,
    /// The mean abstract safety loss over the parts (`null` when not a number).
    pub loss: f64,
    pub verified: bool,
    /// What the verdict covers (verified only).
    pub scope: Option<Scope>,
    /// The verdict line: `VERIFIED <scope>`, or `not verified: <reason>`.
    pub verdict: String,
    /// Why the policy is not verified (not verified only).
    pub reason: Option<String>,
    /// The certificate written (verified with an output path only).
    pub certificate: Option<String>,
}

/// Verifies the policy and, when it is verified, writes the certificate.
pub fn run(job: &VerifyJob) -> anyhow::Result<VerifySummary> {
    anyhow::ensure!(job.options.max_parts >= 1, "--max-parts must be at least 1");
    anyhow::ensure!(job.options.order >= 1, "--order must be at least 1");
    let bench = Benchmark::resolve(&job.bench)?;
    let policy = Policy::load(&job.policy)?;
    policy
        .check_dims(bench.state_dim(), bench.action_dim())
        .with_context(|| {
            format!(
                "policy {} does not fit benchmark {} ({} state variables, {} actions)",
                job.policy.display(),
                bench.name,
                bench.state_dim(),
                bench.action_dim()
            )
        })?;
    let v = verify(&bench, &policy, &job.options)?;
    let mut certificate = None;
    if let Some(out) = job.out.as_ref().filter(|_| v.verified) {
        Certificate::new(&bench, &policy, &job.options, &v).save(out)?;
        certificate = Some(out.display().to_string());
    }
    let scope = v.scope(&bench, &policy);
    let reason = match scope {
        Some(_) => None,
        None if !v.s0_safe => Some("S0 is not inside phi_safe".to_string()),
        None => Some(match v.first_failure() {
            Some(f) => format!("the abstraction failed on a part: {f}"),
            None => format!("mean abstract safety loss {} > 0", v.loss),
        }),
    };
    Ok(VerifySummary {
        benchmark: bench.label(),
        policy: job.policy.display().to_string(),
        parameters: policy.num_params(),
        domain: job.options.domain.name(),
        horizon: bench.horizon,
        parts: v.parts.len(),
        verified_parts: v.parts.iter().filter(|p| p.verified()).count(),
        loss: v.loss,
        verified: scope.is_some(),
        verdict: match (&scope, &reason) {
            (Some(s), _) => verified_line(s),
            (None, r) => format!("not verified: {}", r.as_deref().unwrap_or("")),
        },
        scope,
        reason,
        certificate,
    })
}

/// One certificate to re-check.
#[derive(Debug, Clone)]
pub struct CheckJob {
    /// The certificate file.
    pub certificate: PathBuf,
    /// Also require that it is about this benchmark (a file or a built-in name): its text must
    /// be the certificate's, byte for byte.
    pub bench: Option<String>,
    /// Also require that it is about this policy file (same parameters).
    pub policy: Option<PathBuf>,
}

/// The outcome of a re-check: the fields of `marvel check-certificate --json`.
#[derive(Debug, Clone, Serialize)]
pub struct CheckSummary {
    pub certificate: String,
    /// Every stated field matches the recomputation.
    pub confirmed: bool,
    /// How reports name the embedded benchmark (a built-in only by content).
    pub benchmark: String,
    /// The full SHA-256 of the benchmark text and of the policy, as the certificate states them.
    pub benchmark_sha256: String,
    pub policy_sha256: String,
    /// Parts of S0 recomputed (confirmed only).
    pub parts: Option<usize>,
    /// What the confirmed verdict covers.
    pub scope: Option<Scope>,
    /// `VERIFIED <scope>` (confirmed only).
    pub verdict: Option<String>,
    /// What refutes the certificate (empty when confirmed).
    pub problems: Vec<String>,
    /// The marvel version that wrote the certificate, and the one that checked it.
    pub written_by: String,
    pub checked_by: String,
}

/// Recomputes the certificate's proof and compares every field it states.
pub fn check(job: &CheckJob) -> anyhow::Result<CheckSummary> {
    let cert = Certificate::load(&job.certificate)?;
    let bench = job.bench.as_deref().map(Benchmark::resolve).transpose()?;
    let policy = job.policy.as_deref().map(Policy::load).transpose()?;
    let benchmark = Benchmark::parse(&cert.benchmark.text, "<certificate benchmark>")
        .map(|b| b.label())
        .unwrap_or_else(|_| format!("`{}`", cert.benchmark.name));
    let (parts, scope, problems) = match cert.check_with(bench.as_ref(), policy.as_ref()) {
        Ok(report) => (Some(report.parts), Some(report.scope), Vec::new()),
        Err(problems) => (None, None, problems),
    };
    Ok(CheckSummary {
        certificate: job.certificate.display().to_string(),
        confirmed: scope.is_some(),
        benchmark,
        benchmark_sha256: cert.benchmark.sha256.clone(),
        policy_sha256: cert.policy_sha256.clone(),
        parts,
        verdict: scope.as_ref().map(verified_line),
        scope,
        problems,
        written_by: cert.marvel_version.clone(),
        checked_by: env!("CARGO_PKG_VERSION").to_string(),
    })
}
