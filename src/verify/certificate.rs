//! Verification certificates (JSON) and their independent re-check.
//!
//! A certificate holds everything needed to redo the proof: the benchmark file text (and its
//! SHA-256), the policy (and the SHA-256 of its JSON text), the abstract-domain settings, the
//! partition of S0, per part its loss, `K = T'` and every step's box, and the verdict's
//! [`Scope`]. `check` recomputes the symbolic rollout of every part from the certificate's inputs
//! (benchmark text, policy, domain, order, partition) and rebuilds the certificate those give;
//! it confirms the claim only if (1) the benchmark text matches its hash, (2) the parts are a
//! bisection partition of S0 that covers it exactly, (3) the recomputation verifies the policy,
//! and (4) **every field the certificate states equals the recomputed one**: `verified`,
//! `inductive`, `s0_safe`, `loss`, `max_k`, `scope`, `coverage`, the part count against
//! `max_parts`, and per part `loss`, `k`, `reached`, `failure` and every box. A mismatch is
//! refuted with the field named. The format is documented in `docs/reference/certificate.md`.
//!
//! **Floats are compared exactly.** The recomputation runs the same code on the same inputs, and
//! marvel's abstract interpretation is deterministic and bit-identical across thread counts; the
//! JSON writer and reader round-trip every f64 exactly (`float_roundtrip`). So a stated number
//! that differs from the recomputed one in any bit is a statement the proof does not make, and
//! is refuted; no tolerance is needed, and none could be justified.
//!
//! A certificate is self-contained, so on its own it proves a claim about the benchmark text
//! *it embeds*. Two checks tie that text to what the user means: a certificate that names a
//! built-in benchmark must embed exactly marvel's built-in text of that name (otherwise anyone
//! could write an easy system under a famous name), and [`Certificate::check_with`] compares
//! the embedded benchmark and policy with the files the user holds. A benchmark is reported as
//! a built-in only when its text is the built-in's ([`Benchmark::builtin_name`]). Certificates
//! of a learned (TVLG) model, which carry a coverage, are not re-checkable here and are refuted.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::scope::Scope;
use super::{closed_loop, s0_box, summarize, PartResult, Verification, VerifyOptions};
use crate::absint::IntervalBox;
use crate::benchmark::{Benchmark, EMBEDDED};
use crate::io::AtomicOutput;
use crate::linalg::Vector;
use crate::policy::{Policy, PolicyDomain};
use crate::verify::loss::rollout_loss;

/// Format tag of this certificate version.
pub const FORMAT: &str = "marvel-certificate/2";

/// The previous format, which stated no scope; such a certificate is refused with a hint.
const FORMAT_1: &str = "marvel-certificate/1";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxRecord {
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BenchmarkRecord {
    pub name: String,
    pub sha256: String,
    /// The whole benchmark file.
    pub text: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartRecord {
    pub s0: BoxRecord,
    /// `None` when the abstraction failed.
    pub loss: Option<f64>,
    /// `T'`: the step at which φ_reach was met (the return time K when φ_reach = S0), or T.
    pub k: Option<usize>,
    pub reached: bool,
    pub failure: Option<String>,
    /// The boxes `S_0 … S_K` (empty if some bound is not finite).
    pub boxes: Vec<BoxRecord>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Certificate {
    pub format: String,
    pub marvel_version: String,
    pub benchmark: BenchmarkRecord,
    /// The policy in marvel's policy JSON format.
    pub policy: serde_json::Value,
    pub policy_sha256: String,
    /// `"deeppoly"` or `"deepz"`.
    pub domain: String,
    /// Girard order ρ.
    pub order: usize,
    pub max_parts: usize,
    /// Probabilistic coverage of a learned model; `null` for deterministic dynamics.
    pub coverage: Option<f64>,
    pub verified: bool,
    /// φ_reach = S0: a verified result holds for unbounded time.
    pub inductive: bool,
    pub s0_safe: bool,
    /// Mean loss over the parts (`null` if a part failed).
    pub loss: Option<f64>,
    pub max_k: Option<usize>,
    /// What the verdict covers: time (inductive, T steps, reach-avoid by K), dynamics, and
    /// whether only the mean action of a Gaussian policy was verified.
    pub scope: Scope,
    pub parts: Vec<PartRecord>,
}

/// Errors reading or writing a certificate.
#[derive(Debug, thiserror::Error)]
pub enum CertificateError {
    #[error("{0}: cannot read certificate: {1}")]
    Read(String, std::io::Error),
    #[error("{path}: line {line}, column {column}: not a valid certificate: {message}")]
    Json {
        path: String,
        line: usize,
        column: usize,
        message: String,
    },
    #[error(
        "{0}: certificate format `{FORMAT_1}` states no scope of its verdict; verify the policy \
         again with this marvel to get a `{FORMAT}` certificate"
    )]
    OldFormat(String),
    #[error("{0}: cannot write certificate: {1}")]
    Write(String, std::io::Error),
}

fn sha256_hex(text: &str) -> String {
    crate::io::sha256_hex(text.as_bytes())
}

fn record(b: &IntervalBox) -> BoxRecord {
    BoxRecord {
        lower: b.lower.iter().copied().collect(),
        upper: b.upper.iter().copied().collect(),
    }
}

fn to_box(r: &BoxRecord) -> IntervalBox {
    IntervalBox {
        lower: Vector::from_vec(r.lower.clone()),
        upper: Vector::from_vec(r.upper.clone()),
    }
}

fn finite(b: &IntervalBox) -> bool {
    b.lower.iter().chain(b.upper.iter()).all(|v| v.is_finite())
}

fn finite_or_none(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

fn part_record(p: &PartResult) -> PartRecord {
    let boxes = if p.boxes.iter().all(finite) {
        p.boxes.iter().map(record).collect()
    } else {
        Vec::new()
    };
    PartRecord {
        s0: record(&p.s0),
        loss: p.loss.as_ref().and_then(|l| finite_or_none(l.total)),
        k: p.loss.as_ref().map(|l| l.t_prime),
        reached: p.loss.as_ref().is_some_and(|l| l.reached),
        failure: p.failure.clone(),
        boxes,
    }
}

/// A value as its JSON text, for the messages that name a mismatch.
fn json<T: Serialize>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_else(|_| "?".to_string())
}

/// `field `name`: the certificate states X, the recomputation gives Y`, when they differ.
fn compare<T: Serialize + PartialEq>(
    problems: &mut Vec<String>,
    field: &str,
    stated: &T,
    recomputed: &T,
) {
    if stated != recomputed {
        problems.push(format!(
            "field `{field}`: the certificate states {}, the recomputation gives {}",
            json(stated),
            json(recomputed)
        ));
    }
}

impl Certificate {
    /// The certificate of a verification run.
    pub fn new(
        benchmark: &Benchmark,
        policy: &Policy,
        options: &VerifyOptions,
        v: &Verification,
    ) -> Certificate {
        let policy_text = policy.to_json_string();
        let parts = v.parts.iter().map(part_record).collect();
        Certificate {
            format: FORMAT.to_string(),
            marvel_version: env!("CARGO_PKG_VERSION").to_string(),
            benchmark: BenchmarkRecord {
                name: benchmark.name.clone(),
                sha256: benchmark.content_hash(),
                text: benchmark.source_text.clone(),
            },
            policy: serde_json::from_str(&policy_text).unwrap_or(serde_json::Value::Null),
            policy_sha256: sha256_hex(&policy_text),
            domain: options.domain.name().to_string(),
            order: options.order,
            max_parts: options.max_parts,
            coverage: None,
            verified: v.verified,
            inductive: v.inductive,
            s0_safe: v.s0_safe,
            loss: finite_or_none(v.loss),
            max_k: v.max_k(),
            scope: v
                .scope(benchmark, policy)
                .unwrap_or_else(|| Scope::known(benchmark, policy, None)),
            parts,
        }
    }

    /// Reads a certificate file.
    pub fn load(path: &Path) -> Result<Certificate, CertificateError> {
        let name = path.display().to_string();
        let text = crate::io::input::read_text(path, crate::io::input::CERTIFICATE_FILE)
            .map_err(|e| CertificateError::Read(name.clone(), e))?;
        let old = || {
            serde_json::from_str::<serde_json::Value>(&text)
                .is_ok_and(|v| v.get("format").and_then(|f| f.as_str()) == Some(FORMAT_1))
        };
        serde_json::from_str(&text).map_err(|e| {
            if old() {
                return CertificateError::OldFormat(name.clone());
            }
            CertificateError::Json {
                path: name,
                line: e.line(),
                column: e.column(),
                message: e
                    .to_string()
                    .split(" at line ")
                    .next()
                    .unwrap_or("")
                    .to_string(),
            }
        })
    }

    /// Writes the certificate through [`AtomicOutput`]: a temporary file renamed into place,
    /// removed if anything fails, so a good certificate is never replaced by a partial one.
    pub fn save(&self, path: &Path) -> Result<(), CertificateError> {
        let name = path.display().to_string();
        let io_err = |e: crate::io::IoError| {
            CertificateError::Write(name.clone(), std::io::Error::other(e.to_string()))
        };
        let text = serde_json::to_string_pretty(self).unwrap_or_default() + "\n";
        let out = AtomicOutput::new(path).map_err(io_err)?;
        std::fs::write(out.temp_path(), text)
            .map_err(|e| CertificateError::Write(name.clone(), e))?;
        out.commit().map_err(io_err)
    }

    /// Re-checks the certificate from its own contents (see the module docs). `Ok(())` confirms
    /// that the policy is verified on the benchmark; `Err(reasons)` refutes the certificate.
    pub fn check(&self) -> Result<CheckReport, Vec<String>> {
        self.check_with(None, None)
    }

    /// [`Certificate::check`], and also that the certificate is about `benchmark` (its exact
    /// text) and `policy` (its exact parameters) when they are given. Without `benchmark`, a
    /// certificate naming a built-in benchmark must embed the built-in text.
    pub fn check_with(
        &self,
        expected_benchmark: Option<&Benchmark>,
        expected_policy: Option<&Policy>,
    ) -> Result<CheckReport, Vec<String>> {
        let mut problems = Vec::new();
        if self.format != FORMAT {
            return Err(vec![format!(
                "unknown certificate format `{}` (expected `{FORMAT}`)",
                self.format
            )]);
        }
        if sha256_hex(&self.benchmark.text) != self.benchmark.sha256 {
            problems.push("the benchmark text does not match its recorded SHA-256".to_string());
        }
        if let Some(c) = self.coverage {
            problems.push(format!(
                "the certificate is about a learned model at coverage {c}; only certificates of \
                 known dynamics (coverage null) can be re-checked"
            ));
        }
        match expected_benchmark {
            Some(b) if b.source_text != self.benchmark.text => problems.push(format!(
                "the certificate's benchmark (sha256 {}) is not the given benchmark `{}` (sha256 {})",
                sha256_hex(&self.benchmark.text),
                b.name,
                b.content_hash()
            )),
            Some(_) => {}
            None => {
                if let Some((_, builtin)) = EMBEDDED.iter().find(|(n, _)| *n == self.benchmark.name)
                {
                    if *builtin != self.benchmark.text {
                        problems.push(format!(
                            "the certificate names the built-in benchmark `{}` but embeds a \
                             different text (sha256 {}, built-in {}); pass --bench FILE to check \
                             it against the file it was verified on",
                            self.benchmark.name,
                            sha256_hex(&self.benchmark.text),
                            sha256_hex(builtin)
                        ));
                    }
                }
            }
        }
        let benchmark = match Benchmark::parse(&self.benchmark.text, "<certificate benchmark>") {
            Ok(b) => b,
            Err(e) => return Err(vec![format!("the embedded benchmark is invalid: {e}")]),
        };
        if benchmark.name != self.benchmark.name {
            problems.push(format!(
                "benchmark name `{}` differs from the embedded file's `{}`",
                self.benchmark.name, benchmark.name
            ));
        }
        let policy_text = self.policy.to_string();
        let policy = match Policy::from_json_str(&policy_text, "<certificate policy>") {
            Ok(p) => p,
            Err(e) => return Err(vec![format!("the embedded policy is invalid: {e}")]),
        };
        if policy.content_hash() != self.policy_sha256 {
            problems.push("the policy does not match its recorded SHA-256".to_string());
        }
        if let Some(p) = expected_policy {
            let given = p.content_hash();
            if given != self.policy_sha256 {
                problems.push(format!(
                    "the certificate's policy (sha256 {}) is not the given policy (sha256 {given})",
                    self.policy_sha256
                ));
            }
        }
        let domain = match self.domain.as_str() {
            "deeppoly" => PolicyDomain::DeepPoly,
            "deepz" => PolicyDomain::DeepZ,
            other => return Err(vec![format!("unknown domain `{other}`")]),
        };
        if !self.verified {
            problems.push("the certificate does not claim the policy verified".to_string());
        }
        let s0 = s0_box(&benchmark);
        let parts: Vec<IntervalBox> = self.parts.iter().map(|p| to_box(&p.s0)).collect();
        if parts
            .iter()
            .any(|p| p.dims() != s0.dims() || p.upper.len() != s0.dims())
        {
            return Err(vec!["a part has the wrong dimension".to_string()]);
        }
        if let Some((i, t, r)) = self.parts.iter().enumerate().find_map(|(i, p)| {
            p.boxes
                .iter()
                .enumerate()
                .find(|(_, r)| r.lower.len() != s0.dims() || r.upper.len() != s0.dims())
                .map(|(t, r)| (i, t, r))
        }) {
            return Err(vec![format!(
                "part {i}: recorded box of step {t} has lower/upper lengths {}/{}, expected the \
                 state dimension {}",
                r.lower.len(),
                r.upper.len(),
                s0.dims()
            )]);
        }
        if !covers(&s0, &parts) {
            problems.push("the parts are not a bisection partition covering S0".to_string());
        }
        if self.parts.len() > self.max_parts {
            problems.push(format!(
                "field `max_parts`: the certificate states at most {} parts but has {}",
                self.max_parts,
                self.parts.len()
            ));
        }
        let options = VerifyOptions {
            domain,
            order: self.order,
            max_parts: self.max_parts,
        };
        let cl = match closed_loop(&benchmark, &policy, &options) {
            Ok(cl) => cl,
            Err(e) => return Err(vec![e.to_string()]),
        };
        let results: Vec<PartResult> = parts
            .iter()
            .map(|part| {
                match cl.symbolic_rollout(part, benchmark.horizon, benchmark.reach.as_ref(), false)
                {
                    Ok(rollout) => PartResult {
                        s0: part.clone(),
                        loss: Some(rollout_loss(
                            &rollout.boxes,
                            benchmark.horizon,
                            &benchmark.safe,
                            benchmark.reach.as_ref(),
                        )),
                        boxes: rollout.boxes.to_vec(),
                        failure: None,
                    },
                    Err(e) => PartResult {
                        s0: part.clone(),
                        loss: None,
                        boxes: Vec::new(),
                        failure: Some(e.to_string()),
                    },
                }
            })
            .collect();
        let v = summarize(&benchmark, results);
        let recomputed = Certificate::new(&benchmark, &policy, &options, &v);
        for (i, p) in v.parts.iter().enumerate() {
            if let Some(f) = &p.failure {
                problems.push(format!("part {i}: the recomputation failed: {f}"));
            } else if let Some(l) = p.loss.as_ref().filter(|l| l.total != 0.0) {
                problems.push(format!("part {i}: recomputed loss is {} (not 0)", l.total));
            }
        }
        if !v.s0_safe {
            problems.push("S0 is not inside φ_safe".to_string());
        }
        self.compare_statements(&recomputed, &mut problems);
        if problems.is_empty() {
            Ok(CheckReport {
                parts: parts.len(),
                scope: recomputed.scope,
            })
        } else {
            Err(problems)
        }
    }

    /// Every field this certificate states about the proof against `recomputed`, the
    /// certificate the recomputation from this one's inputs gives.
    fn compare_statements(&self, recomputed: &Certificate, problems: &mut Vec<String>) {
        compare(problems, "verified", &self.verified, &recomputed.verified);
        compare(
            problems,
            "inductive",
            &self.inductive,
            &recomputed.inductive,
        );
        compare(problems, "s0_safe", &self.s0_safe, &recomputed.s0_safe);
        compare(problems, "loss", &self.loss, &recomputed.loss);
        compare(problems, "max_k", &self.max_k, &recomputed.max_k);
        compare(problems, "scope", &self.scope, &recomputed.scope);
        for (i, (stated, rec)) in self.parts.iter().zip(&recomputed.parts).enumerate() {
            let field = |name: &str| format!("parts[{i}].{name}");
            compare(problems, &field("loss"), &stated.loss, &rec.loss);
            compare(problems, &field("k"), &stated.k, &rec.k);
            compare(problems, &field("reached"), &stated.reached, &rec.reached);
            compare(problems, &field("failure"), &stated.failure, &rec.failure);
            if stated.boxes.len() != rec.boxes.len() {
                problems.push(format!(
                    "field `parts[{i}].boxes`: the certificate states {} boxes, the recomputation \
                     gives {}",
                    stated.boxes.len(),
                    rec.boxes.len()
                ));
            } else if let Some(t) = (0..rec.boxes.len()).find(|&t| stated.boxes[t] != rec.boxes[t])
            {
                problems.push(format!(
                    "field `parts[{i}].boxes[{t}]`: the recorded box of step {t} is not the \
                     recomputed one"
                ));
            }
        }
    }
}

/// What a confirmed certificate proves.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckReport {
    pub parts: usize,
    /// What the confirmed verdict covers (recomputed, equal to the stated one).
    pub scope: Scope,
}

/// Whether `parts` is a partition of `b` by repeated midpoint bisection (exact, no volume
/// arithmetic): either one part equals `b`, or some dimension's midpoint splits no part and both
/// halves are covered. If no part straddles a midpoint, the parts inside each half must cover it,
/// so the first such dimension can be taken without backtracking.
///
/// The halves are checked from a work list, not by recursion, so a partition as deep as the
/// floating-point format allows is accepted: a split is only taken where the midpoint lies
/// strictly inside the box, so each half has fewer floats in the split dimension than its box,
/// and the work ends (its depth is bounded by the floating-point format, not by a cap).
pub fn covers(b: &IntervalBox, parts: &[IntervalBox]) -> bool {
    let inside: Vec<&IntervalBox> = parts.iter().filter(|p| b.contains_box(p)).collect();
    let mut work: Vec<(IntervalBox, Vec<&IntervalBox>)> = vec![(b.clone(), inside)];
    while let Some((b, parts)) = work.pop() {
        match split_cover(&b, parts) {
            Cover::Exact => {}
            Cover::No => return false,
            Cover::Halves(left, right) => {
                work.push(left);
                work.push(right);
            }
        }
    }
    true
}

/// One step of [`covers`] on box `b` with the parts inside it.
enum Cover<'a> {
    /// One part is exactly `b`.
    Exact,
    /// `b` is not covered by a bisection partition of these parts.
    No,
    /// Both halves of a split along which no part straddles the midpoint, with their parts.
    Halves(
        (IntervalBox, Vec<&'a IntervalBox>),
        (IntervalBox, Vec<&'a IntervalBox>),
    ),
}

fn split_cover<'a>(b: &IntervalBox, parts: Vec<&'a IntervalBox>) -> Cover<'a> {
    if parts.is_empty() {
        return Cover::No;
    }
    if parts.len() == 1 {
        return if *parts[0] == *b {
            Cover::Exact
        } else {
            Cover::No
        };
    }
    for d in 0..b.dims() {
        let (left, right) = b.bisect(d);
        let mid = left.upper[d];
        // Only a midpoint strictly inside makes progress (two adjacent floats have none).
        if !(b.lower[d] < mid && mid < b.upper[d]) {
            continue;
        }
        if parts.iter().any(|p| p.lower[d] < mid && mid < p.upper[d]) {
            continue;
        }
        let l: Vec<&IntervalBox> = parts
            .iter()
            .copied()
            .filter(|p| p.upper[d] <= mid)
            .collect();
        let r: Vec<&IntervalBox> = parts
            .iter()
            .copied()
            .filter(|p| p.lower[d] >= mid)
            .collect();
        if l.is_empty() || r.is_empty() {
            continue;
        }
        return Cover::Halves((left, l), (right, r));
    }
    Cover::No
}
