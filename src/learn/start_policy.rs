//! A run that starts from a policy file (`marvel train --policy FILE`, marvel's JSON or ONNX
//! through [`Policy::load`]) instead of the route's own start: the checks that the file's policy
//! is one the learner trains, and the record of the start in `config.json`
//! ([`PolicyStart`]: the file's path and the SHA-256 of its bytes).
//!
//! The start only sets θ at iteration 0; every later iteration works from `state.json`, so a
//! resumed run continues identically whether or not the file is still there. A file that is
//! there with other bytes than the run started from is refused on resume: the directory would no
//! longer be the run its command line describes.

use std::path::Path;

use anyhow::{bail, Context};
use serde::{Deserialize, Serialize};

use crate::linalg::Vector;
use crate::policy::{Policy, PolicyKind};

/// The start of a run from a policy file, as `config.json` records it (field `start_policy`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyStart {
    /// The file's absolute path when the run started.
    pub path: String,
    /// Hex SHA-256 of the file's bytes.
    pub sha256: String,
}

/// Reads the policy file at `path`: the policy and the record of it.
pub fn read(path: &Path) -> anyhow::Result<(Policy, PolicyStart)> {
    let policy = Policy::load(path)?;
    let bytes = crate::io::input::read_bytes(path, crate::io::input::POLICY_FILE)
        .with_context(|| format!("{}: cannot read policy file", path.display()))?;
    let absolute = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf());
    Ok((
        policy,
        PolicyStart {
            path: absolute.display().to_string(),
            sha256: crate::io::sha256_hex(&bytes),
        },
    ))
}

impl PolicyStart {
    /// On resume: an error when the file is there with other bytes than the run started from.
    /// A file that is gone is no error (θ at iteration 0 is in the run's history already).
    pub fn check_unchanged(&self) -> anyhow::Result<()> {
        let path = Path::new(&self.path);
        let Ok(bytes) = crate::io::input::read_bytes(path, crate::io::input::POLICY_FILE) else {
            return Ok(());
        };
        let now = crate::io::sha256_hex(&bytes);
        if now != self.sha256 {
            bail!(
                "{}: the policy file this run started from has changed (SHA-256 {now}, the run \
                 recorded {}): resuming would not continue the run its command describes; \
                 restore the file or start a new run",
                self.path,
                self.sha256
            );
        }
        Ok(())
    }
}

fn plural(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// `4-16-16-1 (tanh, tanh, linear)`: the widths and activations of an MLP.
fn mlp_shape(layers: &[crate::absint::Layer]) -> String {
    let mut widths = vec![layers.first().map_or(0, |l| l.weight.ncols()).to_string()];
    widths.extend(layers.iter().map(|l| l.weight.nrows().to_string()));
    let acts: Vec<String> = layers
        .iter()
        .map(|l| format!("{:?}", l.activation).to_lowercase())
        .collect();
    format!("{} ({})", widths.join("-"), acts.join(", "))
}

fn class(kind: &PolicyKind) -> String {
    match kind {
        PolicyKind::Linear { .. } => "a linear policy".into(),
        PolicyKind::Mlp { layers } => format!("an MLP {}", mlp_shape(layers)),
        PolicyKind::Zero => "the zero policy (no parameters)".into(),
        PolicyKind::Uniform { .. } => "a uniformly random policy (no parameters)".into(),
    }
}

/// The dimension checks both routes share: inputs against the benchmark's states, outputs
/// against its actions, and no clip of the mean action (the learners train an unclipped mean).
fn check_dims(
    file: &Policy,
    source: &str,
    bench: &str,
    states: usize,
    actions: usize,
) -> anyhow::Result<()> {
    if file.obs_dim != states {
        bail!(
            "{source}: {}, benchmark `{bench}` has {}",
            plural(file.obs_dim, "input", "inputs"),
            plural(states, "state", "states")
        );
    }
    if file.act_dim != actions {
        bail!(
            "{source}: {}, benchmark `{bench}` has {}",
            plural(file.act_dim, "output", "outputs"),
            plural(actions, "action", "actions")
        );
    }
    if file.action_clip.is_some() {
        bail!(
            "{source}: the policy clips its actions, and benchmark `{bench}`'s learner trains an \
             unclipped policy"
        );
    }
    Ok(())
}

/// Whether the policy file at `path` is a start `bench`'s learner accepts, with the checks and
/// errors of [`known_theta`] and [`unknown_start`], but without creating anything. Why:
/// `marvel sweep plan` checks every cell's start policy against that cell's benchmark, so a
/// sweep does not fail cell by cell, hours in, on a policy of the wrong shape.
pub fn check(path: &Path, bench: &crate::learn::unknown::TrainBenchmark) -> anyhow::Result<()> {
    use crate::learn::unknown::TrainBenchmark;
    let file = Policy::load(path)?;
    let source = path.display().to_string();
    match bench {
        TrainBenchmark::Unknown(b) => unknown_start(&file, &source, b).map(|_| ()),
        TrainBenchmark::Known(b) => {
            let spec = crate::learn::training::TrainingSpec::of(b)?;
            // The learned policy's shape does not depend on the draw.
            let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
            let learned = crate::learn::policy_init::initial_policy(
                &spec.policy,
                b.state_dim(),
                b.action_dim(),
                &mut rng,
            );
            known_theta(&file, &source, b, &learned).map(|_| ())
        }
    }
}

/// Known dynamics: the parameters θ the run starts from, given the policy the learner trains
/// (`learned`, the benchmark's `[training]` policy class and shape). Accepted: a policy of the
/// same class and shape (an MLP: the same widths and activations), and, for an MLP benchmark, a
/// linear policy, embedded in the MLP as `init = "lqr"` embeds the LQR gain. A Gaussian policy's
/// `log_std` is left out (the learners train the mean). Errors name the file and what the
/// benchmark expects.
pub fn known_theta(
    file: &Policy,
    source: &str,
    bench: &crate::benchmark::Benchmark,
    learned: &Policy,
) -> anyhow::Result<Vector> {
    let name = &bench.name;
    check_dims(file, source, name, bench.state_dim(), bench.action_dim())?;
    if let Some(layout) = &file.state_layout {
        bail!(
            "{source}: the policy is over the verification state `{layout}` of an \
             unknown-dynamics task, benchmark `{name}` has known dynamics"
        );
    }
    match (&file.kind, &learned.kind) {
        (PolicyKind::Linear { .. }, PolicyKind::Linear { .. }) => Ok(file.params()),
        (PolicyKind::Mlp { layers: a }, PolicyKind::Mlp { layers: b }) => {
            let same = a.len() == b.len()
                && a.iter().zip(b).all(|(x, y)| {
                    x.weight.shape() == y.weight.shape() && x.activation == y.activation
                });
            if !same {
                bail!(
                    "{source}: an MLP {}, benchmark `{name}` trains an MLP {}",
                    mlp_shape(a),
                    mlp_shape(b)
                );
            }
            Ok(file.params())
        }
        (PolicyKind::Linear { .. }, PolicyKind::Mlp { .. }) => {
            let mut mlp = learned.clone();
            let mut linear = file.clone();
            linear.log_std = None;
            crate::learn::policy_init::embed_linear(&linear, &mut mlp, &bench.s0)
                .map_err(|e| anyhow::anyhow!("{source}: benchmark `{name}`: {e}"))?;
            Ok(mlp.params())
        }
        (kind, learned_kind) => bail!(
            "{source}: {}, benchmark `{name}` trains {}",
            class(kind),
            class(learned_kind)
        ),
    }
}

/// Unknown dynamics: the mean gain `K`, bias `k` and, when the file has one, `log σ` of the
/// linear-Gaussian policy the loop starts from. Accepted: a linear policy over the benchmark's
/// verification state (a `state_layout`, when the file records one, must be the benchmark's),
/// with or without Gaussian noise; without, the benchmark's `tvlg.initial_std` is kept.
pub fn unknown_start(
    file: &Policy,
    source: &str,
    bench: &crate::learn::unknown::UnknownBenchmark,
) -> anyhow::Result<(crate::linalg::Matrix, Vector, Option<Vector>)> {
    let name = &bench.name;
    check_dims(file, source, name, bench.state_dim, bench.action_dim)?;
    if let Some(layout) = &file.state_layout {
        bench.state_layout().check(source, Some(layout))?;
    }
    let PolicyKind::Linear { gain, bias } = &file.kind else {
        bail!(
            "{source}: {}, benchmark `{name}` (unknown dynamics) trains a linear-Gaussian policy: \
             give a linear policy",
            class(&file.kind)
        );
    };
    Ok((gain.clone(), bias.clone(), file.log_std.clone()))
}
