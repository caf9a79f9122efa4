//! The run directory of `marvel train`: everything a run needs to be inspected, plotted and
//! resumed.
//!
//! ```text
//! RUN_DIR/
//!   config.json            the run's settings and the benchmark file text (format marvel-run/1)
//!   state.json             the learner's state after the last finished iteration (for --resume)
//!   progress.csv           iteration,abstract_loss,reward,parts,seconds
//!   policy.json            the current policy
//!   verified_policy.json   the verified policy (Marvel, once the loss is 0)
//!   certificate.json       its certificate (re-check: marvel check-certificate)
//!   summary.json           the outcome (verified, iterations, K, seconds, best loss)
//!   plots/loss.png         abstract loss per iteration
//! ```
//!
//! Every file is written to a temporary name in the same directory and renamed into place, and
//! `state.json` is written after the files it refers to, so a run killed at any moment leaves
//! the state of its last finished iteration: `--resume` continues from there and reaches the
//! same result as an uninterrupted run. Floats are written with serde_json's exact round trip.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::learn::cegis::{CegisConfig, CegisState};
use crate::learn::npg::{NpgConfig, NpgState};

/// Format tag of `config.json`.
pub const RUN_FORMAT: &str = "marvel-run/1";

/// Which learner a run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Marvel's CEGIS loop on the abstract safety loss.
    Marvel,
    /// The NPG baseline on the shaped reward.
    Npg,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Marvel => "marvel",
            Method::Npg => "npg",
        }
    }
}

/// `config.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    pub format: String,
    pub marvel_version: String,
    pub benchmark: String,
    /// The benchmark file text (a run does not depend on files outside its directory).
    pub benchmark_text: String,
    pub method: Method,
    pub seed: u64,
    /// Iteration budget.
    pub iters: usize,
    pub cegis: CegisConfig,
    pub npg: NpgConfig,
    /// `"deeppoly"` or `"deepz"`.
    pub domain: String,
    pub order: usize,
    /// Steps per NPG episode and per reward evaluation.
    pub episode_steps: usize,
    /// Episodes of the deterministic policy per reward evaluation.
    pub reward_episodes: usize,
    /// Where the policy started, when it overrides the benchmark's `training.init`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init: Option<crate::learn::training::PolicyInit>,
}

/// One row of `progress.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProgressRow {
    pub iteration: usize,
    /// The abstract safety loss before this iteration's step (Marvel: over the partition;
    /// NPG: of the mean policy over the whole S0).
    pub abstract_loss: f64,
    /// Mean return of the deterministic policy.
    pub reward: f64,
    pub parts: usize,
    /// Wall-clock seconds since the start of the run (summed over its resumed parts).
    pub seconds: f64,
}

/// `state.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunState {
    /// Iterations finished.
    pub iteration: usize,
    /// The policy's θ after `iteration` iterations.
    pub theta: Vec<f64>,
    pub cegis: CegisState,
    pub npg: NpgState,
    pub best_abstract_loss: f64,
    /// The iteration (1-based count of evaluations) at which the policy was verified.
    pub verified_at: Option<usize>,
    pub seconds: f64,
    /// The run reached its end (verified, or the budget was used up).
    pub done: bool,
    pub history: Vec<ProgressRow>,
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub benchmark: String,
    pub method: Method,
    pub seed: u64,
    pub dims: usize,
    pub verified: bool,
    /// Iterations until the policy was verified (Marvel) or run (NPG).
    pub iterations: usize,
    /// `max K_i`: steps to return into S0 (inductive benchmarks only).
    pub k: Option<usize>,
    pub parts: usize,
    pub best_abstract_loss: f64,
    pub final_reward: f64,
    pub seconds: f64,
    /// `check-certificate` confirmed the certificate written by this run.
    pub certificate_confirmed: bool,
    /// Concrete rollouts in the sampling check, and how many violated the property.
    pub sampled: usize,
    pub sample_violations: usize,
    /// What the verdict covers (`None` when not verified).
    pub scope: Option<crate::verify::Scope>,
    /// How reports name the benchmark: built-in only when its text is a built-in's
    /// ([`crate::benchmark::Benchmark::label`]).
    pub benchmark_label: Option<String>,
}

/// A run-directory error naming the file and what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    #[error(
        "{0}: not a run directory (no config.json); start one with `marvel train BENCH --out DIR`"
    )]
    Missing(String),
    #[error("{path}: cannot read: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: line {line}, column {column}: corrupt run file: {message}")]
    Corrupt {
        path: String,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
    #[error("{path}: cannot write: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
}

/// A run directory on disk.
#[derive(Debug, Clone)]
pub struct RunDir {
    pub root: PathBuf,
}

/// Writes `bytes` to `path` through [`crate::io::AtomicOutput`].
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), RunDirError> {
    crate::io::write_file(path, bytes).map_err(|e| RunDirError::Write {
        path: path.display().to_string(),
        source: std::io::Error::other(e.message().to_string()),
    })
}

impl RunDir {
    pub fn new(root: &Path) -> RunDir {
        RunDir {
            root: root.to_path_buf(),
        }
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }

    /// Creates the directory for a new run; refuses one that already holds a run.
    pub fn create(root: &Path) -> Result<RunDir, RunDirError> {
        let dir = RunDir::new(root);
        if dir.path("config.json").exists() {
            return Err(RunDirError::Invalid {
                path: root.display().to_string(),
                message: "already holds a run; continue it with `marvel train --resume`, or choose another --out".into(),
            });
        }
        std::fs::create_dir_all(dir.path("plots")).map_err(|source| RunDirError::Write {
            path: root.display().to_string(),
            source,
        })?;
        Ok(dir)
    }

    /// Opens an existing run directory.
    pub fn open(root: &Path) -> Result<RunDir, RunDirError> {
        let dir = RunDir::new(root);
        if !dir.path("config.json").is_file() {
            return Err(RunDirError::Missing(root.display().to_string()));
        }
        Ok(dir)
    }

    pub fn write_json<T: Serialize>(&self, name: &str, value: &T) -> Result<(), RunDirError> {
        let text = serde_json::to_string_pretty(value).map_err(|e| RunDirError::Invalid {
            path: self.path(name).display().to_string(),
            message: e.to_string(),
        })?;
        write_atomic(&self.path(name), (text + "\n").as_bytes())
    }

    pub fn read_json<T: DeserializeOwned>(&self, name: &str) -> Result<T, RunDirError> {
        let path = self.path(name);
        let shown = path.display().to_string();
        let text =
            crate::io::input::read_text(&path, crate::io::input::RUN_FILE).map_err(|source| {
                RunDirError::Read {
                    path: shown.clone(),
                    source,
                }
            })?;
        serde_json::from_str(&text).map_err(|e| RunDirError::Corrupt {
            path: shown,
            line: e.line(),
            column: e.column(),
            message: e
                .to_string()
                .split(" at line ")
                .next()
                .unwrap_or("")
                .to_string(),
        })
    }

    pub fn write_text(&self, name: &str, text: &str) -> Result<(), RunDirError> {
        write_atomic(&self.path(name), text.as_bytes())
    }

    /// `progress.csv` from the history.
    pub fn write_progress(&self, history: &[ProgressRow]) -> Result<(), RunDirError> {
        let mut csv = String::from("iteration,abstract_loss,reward,parts,seconds\n");
        for r in history {
            csv.push_str(&format!(
                "{},{},{},{},{:.3}\n",
                r.iteration,
                csv_loss(r.abstract_loss),
                r.reward,
                r.parts,
                r.seconds
            ));
        }
        self.write_text("progress.csv", &csv)
    }
}

/// An abstract loss for `progress.csv`: a failed abstraction is stored as `f64::MAX` (JSON has
/// no infinity), and the CSV says `inf`.
pub fn csv_loss(loss: f64) -> String {
    if loss == f64::MAX {
        "inf".to_string()
    } else {
        loss.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_or_corrupt_run_directory_gives_a_clear_error() {
        let tmp = tempfile::tempdir().unwrap();
        let e = RunDir::open(&tmp.path().join("nope"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a run directory (no config.json)"), "{e}");
        let dir = RunDir::create(tmp.path()).unwrap();
        std::fs::write(dir.path("config.json"), "{\"format\": 3,").unwrap();
        let dir = RunDir::open(tmp.path()).unwrap();
        let e = dir
            .read_json::<RunConfig>("config.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("config.json: line 1, column"), "{e}");
        assert!(e.contains("corrupt run file"), "{e}");
        let e = RunDir::create(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("already holds a run"), "{e}");
    }

    #[test]
    fn atomic_writes_leave_no_temporary_behind() {
        let tmp = tempfile::tempdir().unwrap();
        let p = tmp.path().join("x.json");
        write_atomic(&p, b"1").unwrap();
        write_atomic(&p, b"2").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "2");
        assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 1);
    }
}
