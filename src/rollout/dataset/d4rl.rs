//! A batch in D4RL's flat layout: one row per transition, episodes back to back, as
//! `d4rl.offline_env.OfflineEnv.get_dataset` loads a file and `d4rl.qlearning_dataset` reads
//! it.
//!
//! | dataset | shape | type |
//! |---|---|---|
//! | `observations` | `[S, obs_dim]` | f64, the observation each action was taken in |
//! | `actions` | `[S, act_dim]` | f64 |
//! | `rewards` | `[S]` | f64 |
//! | `terminals` | `[S]` | bool, the task's termination rule fired after this step |
//! | `timeouts` | `[S]` | bool, the episode was cut after this step (horizon, divergence) |
//! | `next_observations` | `[S, obs_dim]` | f64, the observation after this step |
//!
//! `next_observations` is the key `qlearning_dataset` returns; stored, it keeps the true next
//! observation of an episode's last transition, which the flat rows alone lose. D4RL's
//! `infos/qpos` and `infos/qvel` (MuJoCo's full state) are not written: a marvel log holds
//! the verification state, not `qpos`/`qvel`. The provenance is on the file's attributes.

use std::path::Path;

use super::{put, put_attr, put_str_attr, rows, Source};
use crate::io::{AtomicOutput, IoError};

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    pub episodes: usize,
    pub steps: usize,
    /// Rollouts of the log left out (diverged at their first step).
    pub skipped: usize,
}

/// Writes `source` to `out` (reserved with [`AtomicOutput::new`]) and renames it into place.
pub fn write(source: &Source<'_>, out: AtomicOutput) -> Result<Written, IoError> {
    let target = out.target().to_path_buf();
    let path: &Path = &target;
    let episodes = source.episodes();
    let b = source.batch;
    let (od, ad) = (b.obs_dim, b.act_dim);
    let steps: usize = episodes.iter().map(|e| e.steps).sum();
    let mut obs = Vec::with_capacity(steps * od);
    let mut next_obs = Vec::with_capacity(steps * od);
    let mut actions = Vec::with_capacity(steps * ad);
    let mut rewards = Vec::with_capacity(steps);
    let mut terminals = vec![false; steps];
    let mut timeouts = vec![false; steps];
    for e in &episodes {
        let (i, s) = (e.rollout, e.steps);
        obs.extend_from_slice(rows(&b.observations, i, b.horizon + 1, od, 0, s));
        next_obs.extend_from_slice(rows(&b.observations, i, b.horizon + 1, od, 1, s));
        actions.extend_from_slice(rows(&b.actions, i, b.horizon, ad, 0, s));
        rewards.extend_from_slice(rows(&b.rewards, i, b.horizon, 1, 0, s));
        let last = rewards.len() - 1;
        terminals[last] = e.terminated;
        timeouts[last] = !e.terminated;
    }
    {
        let file = hdf5::File::create(out.temp_path()).map_err(super::h5err(path))?;
        put(&file, "observations", &[steps, od], &obs, true, path)?;
        put(&file, "actions", &[steps, ad], &actions, true, path)?;
        put(&file, "rewards", &[steps], &rewards, true, path)?;
        put(&file, "terminals", &[steps], &terminals, true, path)?;
        put(&file, "timeouts", &[steps], &timeouts, true, path)?;
        put(
            &file,
            "next_observations",
            &[steps, od],
            &next_obs,
            true,
            path,
        )?;
        put_str_attr(&file, "layout", "D4RL (flat transitions)", path)?;
        put_attr(&file, "episodes", episodes.len() as u64, path)?;
        put_attr(&file, "steps", steps as u64, path)?;
        if let serde_json::Value::Object(p) = source.provenance() {
            for (k, v) in p {
                match v {
                    serde_json::Value::String(s) => put_str_attr(&file, &k, &s, path)?,
                    serde_json::Value::Number(n) if n.is_u64() => {
                        put_attr(&file, &k, n.as_u64().unwrap_or(0), path)?
                    }
                    other => put_str_attr(&file, &k, &other.to_string(), path)?,
                }
            }
        }
        file.flush().map_err(super::h5err(path))?;
    }
    out.commit()?;
    Ok(Written {
        episodes: episodes.len(),
        steps,
        skipped: b.n - episodes.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::super::tests::{batch, meta, source};
    use super::*;

    #[test]
    fn transitions_are_flat_with_one_terminal_or_timeout_per_episode() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.h5");
        let b = batch();
        let m = meta("{}");
        let w = write(&source(&b, &m), AtomicOutput::new(&p).unwrap()).unwrap();
        assert_eq!((w.episodes, w.steps, w.skipped), (3, 6, 1));
        let f = hdf5::File::open(&p).unwrap();
        let get = |n: &str| f.dataset(n).unwrap().read_raw::<bool>().unwrap();
        assert_eq!(
            get("terminals"),
            vec![false, true, false, false, false, false]
        );
        assert_eq!(
            get("timeouts"),
            vec![false, false, false, false, true, true]
        );
        let obs: Vec<f64> = f.dataset("observations").unwrap().read_raw().unwrap();
        let next: Vec<f64> = f.dataset("next_observations").unwrap().read_raw().unwrap();
        // Row 1 is rollout 0's 2nd step: next is its final observation (row 2 of the rollout).
        assert_eq!(&next[3..6], b.observation(0, 2));
        assert_eq!(&obs[6..9], b.observation(1, 0));
        assert_eq!(f.dataset("observations").unwrap().shape(), vec![6, 3]);
    }
}
