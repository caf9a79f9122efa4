//! The run directory of `marvel train`: everything a run needs to be inspected, plotted and
//! resumed, in one format for known and unknown dynamics (docs/reference/run-directory.md).
//!
//! ```text
//! RUN_DIR/
//!   config.json            TrainConfig: the run's settings and the benchmark file text
//!                          (format marvel-train/1)
//!   state.json             TrainState: the learner's state after the last finished iteration
//!   progress.csv           ProgressRow per iteration (PROGRESS_HEADER)
//!   policy.json            the current policy
//!   summary.json           TrainSummary: the outcome
//!   plots/loss.png         abstract loss per iteration
//!   known dynamics:   verified_policy.json, certificate.json (once the loss is 0)
//!   unknown dynamics: model.json, model_policy.json, safe/iter-NNNNN/, plots/reward.png
//! ```
//!
//! What the two routes share is one field of each file; what differs is one field holding an
//! enum ([`DynamicsConfig`], [`LearnerState`]) or an optional part ([`ModelProgress`],
//! [`ModelSummary`]). Directories of the per-route formats `marvel-run/1` and
//! `marvel-loop/1` are read through [`per_route`], which converts them on load.
//!
//! Every file is written to a temporary name in the same directory and renamed into place, and
//! `state.json` is written after the files it refers to, so a run killed at any moment leaves
//! the state of its last finished iteration: `--resume` continues from there and reaches the
//! same result as an uninterrupted run. Floats are written with serde_json's exact round trip.

pub mod per_route;

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::dynamics::gmm::Gmm;
use crate::learn::cegis::{CegisConfig, CegisState};
use crate::learn::npg::{LinearBaseline, NpgConfig, NpgState};
use crate::learn::training::PolicyInit;
use crate::learn::unknown::LoopSettings;
use crate::verify::Scope;

/// Format tag of `config.json`.
pub const TRAIN_FORMAT: &str = "marvel-train/1";

/// Which learner a run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Marvel: the CEGIS loop on the abstract safety loss (known dynamics), the loop of Fig. 3
    /// with the Eq. 7 step (unknown dynamics).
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
pub struct TrainConfig {
    pub format: String,
    pub marvel_version: String,
    pub benchmark: String,
    /// The benchmark file text (a run does not depend on files outside its directory).
    pub benchmark_text: String,
    pub method: Method,
    pub seed: u64,
    /// Iteration budget.
    pub iters: usize,
    /// The settings of the route the benchmark's dynamics take.
    pub dynamics: DynamicsConfig,
    /// The policy file the run started from (`None`: the route's own start).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_policy: Option<crate::learn::start_policy::PolicyStart>,
}

/// The route-specific settings of a run: `{"known": {...}}` or `{"unknown": {...}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum DynamicsConfig {
    /// Known dynamics: Marvel's CEGIS loop or NPG on the benchmark's equations.
    Known(KnownConfig),
    /// Unknown dynamics: the Marvel loop on TVLG models fitted to sampled rollouts.
    Unknown(UnknownConfig),
}

/// The settings of a known-dynamics run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KnownConfig {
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
    pub init: Option<PolicyInit>,
}

/// The settings of an unknown-dynamics run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnknownConfig {
    /// The loop's `[tvlg]` settings: model coverage n, rollouts per iteration, the KL steps.
    pub tvlg: LoopSettings,
    /// The layout of the state θ, the models and the policies of the run are over
    /// (`crate::benchmark::layout`), checked against the benchmark text on resume.
    pub state_layout: String,
}

impl TrainConfig {
    /// The configuration of a new run of this marvel version (`format` and `marvel_version`
    /// filled in), either route's.
    pub fn new(
        benchmark: &str,
        benchmark_text: &str,
        method: Method,
        seed: u64,
        iters: usize,
        dynamics: DynamicsConfig,
    ) -> TrainConfig {
        TrainConfig {
            format: TRAIN_FORMAT.to_string(),
            marvel_version: env!("CARGO_PKG_VERSION").to_string(),
            benchmark: benchmark.to_string(),
            benchmark_text: benchmark_text.to_string(),
            method,
            seed,
            iters,
            dynamics,
            start_policy: None,
        }
    }

    /// The known-dynamics settings, or an error naming `config.json` of `dir`.
    pub fn known(&self, dir: &RunDir) -> Result<&KnownConfig, RunDirError> {
        match &self.dynamics {
            DynamicsConfig::Known(k) => Ok(k),
            DynamicsConfig::Unknown(_) => Err(dir.wrong_route("config.json", "known")),
        }
    }

    /// The unknown-dynamics settings, or an error naming `config.json` of `dir`.
    pub fn unknown(&self, dir: &RunDir) -> Result<&UnknownConfig, RunDirError> {
        match &self.dynamics {
            DynamicsConfig::Unknown(u) => Ok(u),
            DynamicsConfig::Known(_) => Err(dir.wrong_route("config.json", "unknown")),
        }
    }

    /// Whether the run trains on unknown dynamics.
    pub fn is_unknown(&self) -> bool {
        matches!(self.dynamics, DynamicsConfig::Unknown(_))
    }
}

/// One row of `progress.csv` (and of the history in `state.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProgressRow {
    pub iteration: usize,
    /// The abstract safety loss of this iteration's policy (known dynamics, Marvel: over the
    /// partition; NPG: of the mean policy over the verifier's partition; unknown dynamics:
    /// `ℓ_D` of the TVLG symbolic rollout). `f64::MAX`: no finite bound.
    pub abstract_loss: f64,
    /// Mean return: of the deterministic policy (known dynamics), of this iteration's sampled
    /// rollouts (unknown dynamics).
    pub reward: f64,
    /// Parts of S0 the loss is over (unknown dynamics: 1, the box of S0).
    pub parts: usize,
    /// Wall-clock seconds since the start of the run (summed over its resumed parts).
    pub seconds: f64,
    /// The phases of an unknown-dynamics iteration (`None` for known dynamics).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelProgress>,
}

/// What an unknown-dynamics iteration adds to its progress row.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelProgress {
    /// Seconds of the iteration's phases.
    pub sampling: f64,
    pub fitting: f64,
    pub verifying: f64,
    pub updating: f64,
    /// Steps the fitted model covers.
    pub model_horizon: usize,
    /// Mean KL(π_old ‖ π_new) over the sampled states, of this iteration's whole update.
    pub kl: f64,
    /// This iteration's sampled rollouts whose real state left φ_safe (or diverged): what the
    /// real environment says of the sampled policy, whatever the model says.
    pub unsafe_rollouts: usize,
}

/// The header of `progress.csv`; a known-dynamics run leaves the model columns empty.
pub const PROGRESS_HEADER: &str = "iteration,abstract_loss,reward,parts,seconds,sampling,fitting,verifying,updating,model_horizon,kl,unsafe_rollouts";

/// `state.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainState {
    /// Iterations finished.
    pub iteration: usize,
    /// The policy's parameters after `iteration` iterations (unknown dynamics: `K` row-major,
    /// `k`, `log σ` of the linear-Gaussian policy).
    pub theta: Vec<f64>,
    pub best_abstract_loss: f64,
    pub seconds: f64,
    /// The run reached its end (verified, or the budget was used up).
    pub done: bool,
    pub history: Vec<ProgressRow>,
    /// The route-specific state of the learner.
    pub learner: LearnerState,
}

/// The route-specific learner state: `{"known": {...}}` or `{"unknown": {...}}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", deny_unknown_fields)]
pub enum LearnerState {
    Known(KnownLearner),
    Unknown(UnknownLearner),
}

/// The state of the known-dynamics learners between iterations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KnownLearner {
    pub cegis: CegisState,
    pub npg: NpgState,
    /// The iteration (1-based count of evaluations) at which the policy was verified.
    pub verified_at: Option<usize>,
}

/// The state of the unknown-dynamics loop between iterations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnknownLearner {
    /// The NPG value baseline.
    pub baseline: LinearBaseline,
    /// Iterations whose policy had zero abstract loss (each has a `safe/iter-NNNNN/`).
    pub safe_iterations: Vec<usize>,
    /// The GMM prior of the last fit: the next fit's EM starts from it (GPS does the same),
    /// which takes about a third of a cold fit's time. Kept here so a resumed run fits exactly
    /// as an uninterrupted one (`None` before the first fit: a cold start).
    pub prior_gmm: Option<Gmm>,
    /// What the first zero loss covers (`None` while there is none).
    pub first_safe_scope: Option<Scope>,
    /// The trust region of the steps with its best policy so far, when the run's `[tvlg]`
    /// settings ask for the acceptance test (`learn::kl_step::TrustRegion`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trust_region: Option<crate::learn::kl_step::TrustRegion>,
    /// The parts of S0 and each part's learner, with `[tvlg] max_parts` above 1
    /// (`learn::unknown_parts`); empty otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub parts: Vec<crate::learn::unknown_parts::PartLearner>,
}

impl LearnerState {
    pub fn known(&self) -> Option<&KnownLearner> {
        match self {
            LearnerState::Known(k) => Some(k),
            LearnerState::Unknown(_) => None,
        }
    }

    pub fn known_mut(&mut self) -> Option<&mut KnownLearner> {
        match self {
            LearnerState::Known(k) => Some(k),
            LearnerState::Unknown(_) => None,
        }
    }

    pub fn unknown(&self) -> Option<&UnknownLearner> {
        match self {
            LearnerState::Unknown(u) => Some(u),
            LearnerState::Known(_) => None,
        }
    }

    pub fn unknown_mut(&mut self) -> Option<&mut UnknownLearner> {
        match self {
            LearnerState::Unknown(u) => Some(u),
            LearnerState::Known(_) => None,
        }
    }
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainSummary {
    pub benchmark: String,
    pub method: Method,
    pub seed: u64,
    pub dims: usize,
    /// A verdict was reached, of the scope `scope` states: for known dynamics the policy is
    /// verified on the benchmark's equations; for unknown dynamics a policy had zero loss with
    /// respect to its learned TVLG model (`Model::Learned` in the scope).
    pub verified: bool,
    /// Known dynamics: iterations until the policy was verified (Marvel) or run (NPG);
    /// unknown dynamics: iterations run.
    pub iterations: usize,
    /// `max K_i`: steps to return into S0 (inductive benchmarks only).
    pub k: Option<usize>,
    pub parts: usize,
    pub best_abstract_loss: f64,
    pub final_reward: f64,
    pub seconds: f64,
    /// `check-certificate` confirmed the certificate written by this run (known dynamics).
    pub certificate_confirmed: bool,
    /// Concrete rollouts in the sampling check, and how many violated the property.
    pub sampled: usize,
    pub sample_violations: usize,
    /// What the verdict covers (`None` when not verified).
    pub scope: Option<Scope>,
    /// How reports name the benchmark: built-in only when its text is a built-in's
    /// ([`crate::benchmark::Benchmark::label`]).
    pub benchmark_label: Option<String>,
    /// What an unknown-dynamics run adds (`None` for known dynamics).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelSummary>,
}

/// The part of `summary.json` only an unknown-dynamics run has.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSummary {
    /// The first iteration whose policy had zero abstract loss.
    pub first_safe: Option<usize>,
    pub safe_iterations: Vec<usize>,
    pub final_abstract_loss: f64,
    pub best_reward: f64,
    pub seconds_sampling: f64,
    pub seconds_fitting: f64,
    pub seconds_verifying: f64,
    pub seconds_updating: f64,
    /// The coverage n of the TVLG boxes.
    pub coverage: f64,
    /// What a zero loss means.
    pub semantics: String,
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

    /// `progress.csv` from the history: [`PROGRESS_HEADER`], one line per row.
    pub fn write_progress(&self, history: &[ProgressRow]) -> Result<(), RunDirError> {
        let mut csv = String::from(PROGRESS_HEADER);
        csv.push('\n');
        for r in history {
            csv.push_str(&format!(
                "{},{},{},{},{:.3}",
                r.iteration,
                csv_loss(r.abstract_loss),
                r.reward,
                r.parts,
                r.seconds
            ));
            match &r.model {
                Some(m) => csv.push_str(&format!(
                    ",{:.4},{:.4},{:.4},{:.4},{},{:.3e},{}\n",
                    m.sampling,
                    m.fitting,
                    m.verifying,
                    m.updating,
                    m.model_horizon,
                    m.kl,
                    m.unsafe_rollouts
                )),
                None => csv.push_str(",,,,,,,\n"),
            }
        }
        self.write_text("progress.csv", &csv)
    }

    /// A JSON file of the run as an object (`name` names it in errors).
    fn read_object(
        &self,
        name: &str,
    ) -> Result<serde_json::Map<String, serde_json::Value>, RunDirError> {
        match self.read_json::<serde_json::Value>(name)? {
            serde_json::Value::Object(m) => Ok(m),
            _ => Err(self.invalid(name, "expected a JSON object".into())),
        }
    }

    /// `value` as `T`, or an error naming the file `name`.
    fn typed<T: DeserializeOwned>(
        &self,
        name: &str,
        value: serde_json::Map<String, serde_json::Value>,
    ) -> Result<T, RunDirError> {
        serde_json::from_value(serde_json::Value::Object(value))
            .map_err(|e| self.invalid(name, format!("corrupt run file: {e}")))
    }

    fn invalid(&self, name: &str, message: String) -> RunDirError {
        RunDirError::Invalid {
            path: self.path(name).display().to_string(),
            message,
        }
    }

    /// The error of a file (`name`) that holds a run of the other route than `expected`.
    pub fn wrong_route(&self, name: &str, expected: &str) -> RunDirError {
        self.invalid(name, format!("expected a run on {expected} dynamics"))
    }

    /// `config.json`, of the one format or converted from a per-route one ([`per_route`]).
    pub fn read_config(&self) -> Result<TrainConfig, RunDirError> {
        let v = self.read_object("config.json")?;
        let format = match v.get("format") {
            Some(serde_json::Value::String(f)) => f.clone(),
            _ => {
                return Err(self.invalid(
                    "config.json",
                    format!("field `format`: expected a string, e.g. \"{TRAIN_FORMAT}\""),
                ))
            }
        };
        let v = if format == TRAIN_FORMAT {
            v
        } else {
            per_route::config(v, &format).ok_or_else(|| {
                self.invalid(
                    "config.json",
                    format!(
                        "format is \"{format}\", expected \"{TRAIN_FORMAT}\" (or \"{}\", \"{}\", read by conversion)",
                        per_route::KNOWN_FORMAT,
                        per_route::UNKNOWN_FORMAT
                    ),
                )
            })?
        };
        self.typed("config.json", v)
    }

    /// `state.json`, of the one format or converted from a per-route one ([`per_route`]).
    pub fn read_state(&self) -> Result<TrainState, RunDirError> {
        let v = per_route::state(self.read_object("state.json")?);
        self.typed("state.json", v)
    }

    /// Reads a run's configuration and state, with clear errors for a missing or corrupt
    /// directory or files of the two routes mixed.
    pub fn load(&self) -> Result<(TrainConfig, TrainState), RunDirError> {
        let config = self.read_config()?;
        let state = self.read_state()?;
        if config.is_unknown() != matches!(state.learner, LearnerState::Unknown(_)) {
            let route = if config.is_unknown() {
                "unknown"
            } else {
                "known"
            };
            return Err(self.wrong_route("state.json", route));
        }
        if state.history.len() != state.iteration {
            return Err(self.invalid(
                "state.json",
                format!(
                    "{} progress rows for {} iterations",
                    state.history.len(),
                    state.iteration
                ),
            ));
        }
        Ok((config, state))
    }

    /// `summary.json` as JSON in the one format (converted from a per-route one, [`per_route`]),
    /// checked to be a [`TrainSummary`]. The fields are those of the file: a reader that
    /// tabulates them (`marvel sweep collect`) sees no field the file does not have.
    pub fn summary_json(&self) -> Result<serde_json::Value, RunDirError> {
        Ok(serde_json::Value::Object(self.summary_object()?))
    }

    fn summary_object(&self) -> Result<serde_json::Map<String, serde_json::Value>, RunDirError> {
        let v = per_route::summary(self.read_object("summary.json")?, || {
            // A per-route unknown-dynamics summary has no state dimension: θ is K (m × n),
            // k and log σ of the m actions.
            let m = self
                .read_config()
                .ok()
                .and_then(|c| c.unknown(self).ok().map(|u| u.tvlg.initial_std.len()))
                .unwrap_or(1)
                .max(1);
            let theta = self.read_state().map(|s| s.theta.len()).unwrap_or(0);
            theta.saturating_sub(2 * m) / m
        });
        self.typed::<TrainSummary>("summary.json", v.clone())?;
        Ok(v)
    }

    /// `summary.json` (converted from a per-route format, [`per_route`]).
    pub fn read_summary(&self) -> Result<TrainSummary, RunDirError> {
        self.typed("summary.json", self.summary_object()?)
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
        let e = dir.read_config().unwrap_err().to_string();
        assert!(e.contains("config.json: line 1, column"), "{e}");
        assert!(e.contains("corrupt run file"), "{e}");
        let e = RunDir::create(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("already holds a run"), "{e}");
    }

    #[test]
    fn known_and_unknown_progress_rows_are_written_under_the_one_header() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = RunDir::create(tmp.path()).unwrap();
        let row = |model| ProgressRow {
            iteration: 0,
            abstract_loss: f64::MAX,
            reward: -1.5,
            parts: 1,
            seconds: 0.25,
            model,
        };
        let unknown = ModelProgress {
            model_horizon: 20,
            unsafe_rollouts: 3,
            ..ModelProgress::default()
        };
        dir.write_progress(&[row(None), row(Some(unknown))])
            .unwrap();
        let csv = std::fs::read_to_string(dir.path("progress.csv")).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], PROGRESS_HEADER);
        assert_eq!(lines[1], "0,inf,-1.5,1,0.250,,,,,,,");
        assert_eq!(
            lines[2],
            "0,inf,-1.5,1,0.250,0.0000,0.0000,0.0000,0.0000,20,0.000e0,3"
        );
        let columns = PROGRESS_HEADER.split(',').count();
        assert!(lines.iter().all(|l| l.split(',').count() == columns));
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
