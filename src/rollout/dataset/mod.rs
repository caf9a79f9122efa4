//! A rollout batch as an offline-RL dataset: the episodes a batch holds, in the form Minari
//! ([`minari`]) and D4RL ([`d4rl`]) store them (see `docs/reference/datasets.md`).
//!
//! An episode is one rollout: `steps + 1` observations (the last the one after the final
//! action), `steps` actions and rewards, and at the last step either a termination (the task's
//! termination rule fired) or a truncation (anything else ended it: the horizon, a divergence,
//! or a batch sampled with `--ignore-termination`, whose rollouts ran on past the rule and so
//! are not the task's episodes). A diverged rollout's last transition is left out, as the
//! verifier's model fit leaves it out: the state the diverging step produced is not meaningful.
//! A rollout left with no step is not an episode.

pub mod d4rl;
pub mod minari;

use std::path::Path;

use hdf5::types::VarLenUnicode;

use super::hdf5_log::BatchMeta;
use super::Batch;
use crate::io::IoError;

/// One episode of a batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Episode {
    /// The rollout of the batch it comes from.
    pub rollout: usize,
    /// Actions in the episode (its observations are one more).
    pub steps: usize,
    /// The task's termination rule ended it (else it was truncated).
    pub terminated: bool,
    /// The rollout diverged; its diverging transition is not in the episode.
    pub diverged: bool,
}

/// The episodes of a batch and what it came from.
#[derive(Debug, Clone)]
pub struct Source<'a> {
    pub batch: &'a Batch,
    pub meta: &'a BatchMeta,
    /// The log file (what the provenance names).
    pub log: &'a Path,
    /// SHA-256 of the log file's bytes.
    pub log_sha256: String,
    /// The range of each actuator (the action space's bounds).
    pub action_range: Vec<(f64, f64)>,
}

impl Source<'_> {
    /// Whether the batch was sampled with the termination rule ignored (read from its flags;
    /// a log without flags was sampled with the rule applied).
    pub fn ignored_termination(&self) -> bool {
        serde_json::from_str::<serde_json::Value>(&self.meta.flags)
            .ok()
            .and_then(|v| v.get("ignore_termination").and_then(|b| b.as_bool()))
            .unwrap_or(false)
    }

    /// The batch's episodes, in rollout order.
    pub fn episodes(&self) -> Vec<Episode> {
        let ignored = self.ignored_termination();
        let b = self.batch;
        (0..b.n)
            .filter_map(|i| {
                let steps = if b.diverged[i] {
                    b.lengths[i].saturating_sub(1)
                } else {
                    b.lengths[i]
                };
                (steps > 0).then_some(Episode {
                    rollout: i,
                    steps,
                    terminated: b.terminated[i] && !b.diverged[i] && !ignored,
                    diverged: b.diverged[i],
                })
            })
            .collect()
    }

    /// The provenance every export records, as JSON (Minari's metadata, D4RL's attributes).
    pub fn provenance(&self) -> serde_json::Value {
        let m = self.meta;
        let flags = serde_json::from_str::<serde_json::Value>(&m.flags)
            .unwrap_or_else(|_| serde_json::Value::String(m.flags.clone()));
        serde_json::json!({
            "source_log": self.log.display().to_string(),
            "source_log_sha256": self.log_sha256,
            "task": self.batch.task,
            "gym_id": m.gym_id,
            "seed": self.batch.seed,
            "horizon": self.batch.horizon,
            "rollouts": self.batch.n,
            "policy_file": m.policy_file,
            "policy_sha256": m.policy_sha256,
            "mjcf_file": m.mjcf_file,
            "mjcf_sha256": m.mjcf_sha256,
            "mujoco_version": m.mujoco_version,
            "marvel_version": m.marvel_version,
            "exported_by": format!("marvel {}", env!("CARGO_PKG_VERSION")),
            "flags": flags,
            "state_coords": m.state_coords,
        })
    }
}

/// The rows `from..from + rows` of rollout `i` of a padded `[N, stride, width]` array.
pub(crate) fn rows(
    data: &[f64],
    i: usize,
    stride: usize,
    width: usize,
    from: usize,
    rows: usize,
) -> &[f64] {
    let at = (i * stride + from) * width;
    &data[at..at + rows * width]
}

/// Maps an HDF5 error to a write error naming `path`.
pub(crate) fn h5err(path: &Path) -> impl Fn(hdf5::Error) -> IoError + '_ {
    move |e| IoError::Write {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Writes a dataset of the given shape (chunked, shuffled and deflated when `deflate`, and
/// not empty).
pub(crate) fn put<T: hdf5::H5Type>(
    group: &hdf5::Group,
    name: &str,
    shape: &[usize],
    data: &[T],
    deflate: bool,
    path: &Path,
) -> Result<(), IoError> {
    let mut builder = group.new_dataset::<T>();
    if deflate && shape.iter().all(|&d| d > 0) {
        let mut chunk = shape.to_vec();
        chunk[0] = chunk[0].min(1024);
        builder = builder.shuffle().deflate(4).chunk(chunk);
    }
    builder
        .shape(shape)
        .create(name)
        .and_then(|d| d.write_raw(data))
        .map_err(h5err(path))
}

/// Writes a string attribute on a group or file.
pub(crate) fn put_str_attr(
    loc: &hdf5::Location,
    name: &str,
    value: &str,
    path: &Path,
) -> Result<(), IoError> {
    let v: VarLenUnicode = value.parse().map_err(|e| IoError::Write {
        path: path.to_path_buf(),
        message: format!("attribute {name}: {e}"),
    })?;
    loc.new_attr::<VarLenUnicode>()
        .shape(())
        .create(name)
        .and_then(|a| a.write_scalar(&v))
        .map_err(h5err(path))
}

/// Writes a scalar attribute on a group or file.
pub(crate) fn put_attr<T: hdf5::H5Type>(
    loc: &hdf5::Location,
    name: &str,
    value: T,
    path: &Path,
) -> Result<(), IoError> {
    loc.new_attr::<T>()
        .shape(())
        .create(name)
        .and_then(|a| a.write_scalar(&value))
        .map_err(h5err(path))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Four rollouts (horizon 3): one that terminates after 2 steps, one that runs to the
    /// horizon, one that diverges at its 2nd step, one that diverges at its 1st.
    pub fn batch() -> Batch {
        let (n, t, sd, od, ad) = (4, 3, 2, 3, 1);
        let lengths = vec![2, 3, 2, 1];
        let fill = |stride: usize, w: usize, extra: usize, k: f64| {
            let mut v = vec![0.0; n * stride * w];
            for (i, &l) in lengths.iter().enumerate() {
                for j in 0..(l + extra) * w {
                    v[i * stride * w + j] = (i * 100 + j) as f64 * k + 0.25;
                }
            }
            v
        };
        Batch {
            task: "hopper".into(),
            n,
            horizon: t,
            seed: 7,
            state_dim: sd,
            obs_dim: od,
            act_dim: ad,
            states: fill(t + 1, sd, 1, 0.5),
            observations: fill(t + 1, od, 1, -0.125),
            actions: fill(t, ad, 0, 1e-3),
            rewards: fill(t, 1, 0, 2.0),
            lengths,
            terminated: vec![true, false, false, false],
            diverged: vec![false, false, true, true],
        }
    }

    pub fn meta(flags: &str) -> BatchMeta {
        BatchMeta {
            policy_file: "p.json".into(),
            policy_sha256: "ab".repeat(32),
            state_coords: vec!["qpos rootz (height)".into(), "qvel rootx".into()],
            gym_id: "Hopper-v2".into(),
            mjcf_file: "models/hopper.xml".into(),
            mjcf_sha256: "cd".repeat(32),
            mujoco_version: "2.2.2".into(),
            marvel_version: "0.1.0".into(),
            flags: flags.into(),
        }
    }

    pub fn source<'a>(b: &'a Batch, m: &'a BatchMeta) -> Source<'a> {
        Source {
            batch: b,
            meta: m,
            log: Path::new("log.h5"),
            log_sha256: "ef".repeat(32),
            action_range: vec![(-1.0, 1.0)],
        }
    }

    #[test]
    fn episodes_end_in_termination_or_truncation_and_drop_diverging_transitions() {
        let b = batch();
        let m = meta(r#"{"ignore_termination":false}"#);
        let e = source(&b, &m).episodes();
        assert_eq!(
            e,
            vec![
                Episode {
                    rollout: 0,
                    steps: 2,
                    terminated: true,
                    diverged: false
                },
                Episode {
                    rollout: 1,
                    steps: 3,
                    terminated: false,
                    diverged: false
                },
                // Rollout 3 diverged at its only step: no episode.
                Episode {
                    rollout: 2,
                    steps: 1,
                    terminated: false,
                    diverged: true
                },
            ]
        );
    }

    #[test]
    fn a_batch_sampled_past_termination_has_only_truncated_episodes() {
        let b = batch();
        let m = meta(r#"{"ignore_termination":true}"#);
        assert!(source(&b, &m).episodes().iter().all(|e| !e.terminated));
    }
}
