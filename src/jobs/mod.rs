//! The jobs: [`train`] (either route, in a run directory), [`verify`] (and the re-check of a
//! certificate), [`accuracy`], [`rollout`], [`render`], [`breakdown`] and [`plot`]. Each job
//! kind is one entry that takes a typed configuration and returns a typed summary; `marvel
//! <command>` builds the configuration from its flags and prints the summary (as text, or with
//! `--json` as one JSON object: every summary is `Serialize`), a sweep's cells run those same
//! commands, and the Python module calls the entries directly.
//!
//! A job reports how far it is through [`Progress`]; it prints nothing itself.

pub mod accuracy;
pub mod breakdown;
pub mod plot;
pub mod render;
pub mod rollout;
pub mod train;
pub mod verify;

use std::path::Path;

use anyhow::Context;

use crate::benchmark::layout::StateLayout;
use crate::env::TaskInfo;
use crate::linalg::Vector;
use crate::policy::{Policy, PolicyKind};

/// Where a job reports progress: a phase of counted steps begins, advances one step at a time
/// (from any worker thread) and ends. The command line draws a bar; a library caller may ignore
/// it ([`NoProgress`]).
pub trait Progress: Sync {
    /// A phase of `len` steps called `what` begins (ending the one before, if any).
    fn begin(&self, what: &str, len: u64);
    /// One step of the current phase is done.
    fn step(&self);
    /// The current phase is over.
    fn end(&self);
}

/// Progress that goes nowhere.
pub struct NoProgress;

impl Progress for NoProgress {
    fn begin(&self, _: &str, _: u64) {}
    fn step(&self) {}
    fn end(&self) {}
}

/// The policy a job runs on a MuJoCo task: the file at `path`, or gym's `action_space.sample()`
/// (uniform over the control range) when none is given. Returns the policy and its
/// provenance: the file name and the SHA-256 of its bytes (of its JSON text for the default).
pub fn load_policy(
    path: Option<&Path>,
    info: &TaskInfo,
    ctrl_range: &[(f64, f64)],
) -> anyhow::Result<(Policy, String, String)> {
    match path {
        Some(p) => {
            let policy = Policy::load(p)?;
            policy
                .check_dims(info.obs_dim, info.act_dim)
                .with_context(|| {
                    format!(
                        "policy file {} does not fit task {}",
                        p.display(),
                        info.name
                    )
                })?;
            let bytes = crate::io::input::read_bytes(p, crate::io::input::POLICY_FILE)
                .with_context(|| format!("cannot read policy file {}", p.display()))?;
            Ok((
                policy,
                p.display().to_string(),
                crate::io::sha256_hex(&bytes),
            ))
        }
        None => {
            let low = Vector::from_iterator(ctrl_range.len(), ctrl_range.iter().map(|r| r.0));
            let high = Vector::from_iterator(ctrl_range.len(), ctrl_range.iter().map(|r| r.1));
            let policy = Policy {
                obs_dim: info.obs_dim,
                act_dim: info.act_dim,
                kind: PolicyKind::Uniform { low, high },
                action_clip: None,
                log_std: None,
                state_layout: None,
            };
            let json = policy.to_json_string();
            Ok((
                policy,
                "(uniform random over the action range)".into(),
                crate::io::sha256_hex(json.as_bytes()),
            ))
        }
    }
}

/// Checks that the file `file`, whose numbers are over a verification state, records in its
/// `state_layout` field (`recorded`) the layout `layout` it is used with. A file without the
/// field is refused: nothing else in a policy or model file says which state it is over.
pub fn check_layout(
    layout: &StateLayout,
    file: &str,
    recorded: Option<&str>,
) -> anyhow::Result<()> {
    layout.check(file, recorded)?;
    Ok(())
}
