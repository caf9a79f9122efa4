//! Benchmark files for MuJoCo tasks, whose dynamics are unknown to the verifier and learned as a
//! TVLG model (paper Sec. 4.2, 5.2). Same keys as the known-dynamics files (`name`,
//! `description`, `variables`, `horizon`, `s0`, `safe`, `reach`) with a `[mujoco]` table naming
//! the task in place of `[dynamics]`:
//!
//! ```toml
//! name = "hopper"
//! variables = ["z", "angle", ...]     # one name per verification-state coordinate
//! horizon = 500
//! s0 = "1.245 <= z <= 1.255 && ..."   # a box, or "reset" (see below)
//! safe = "z >= 0.7 && -0.2 <= angle <= 0.2"
//! [mujoco]
//! task = "hopper"
//! ```
//!
//! `s0 = "reset"` is for tasks whose reset distribution is not a box in the verification state
//! (Reacher's random target, Pusher's random cylinder): S0 is then the interval hull of
//! [`RESET_SAMPLES`] seeded resets of the task, each side widened by 1 % of its width (at least
//! 1e-6). It is an estimate of the initial set, deterministic, and says so in reports.

use serde::Deserialize;

use crate::absint::IntervalBox;
use crate::benchmark::{BenchmarkError, Document};
use crate::env::{find_task, Env, MujocoEnv, TaskInfo};
use crate::linalg::Vector;
use crate::rollout::rollout_rng;
use crate::spec::{parse_property, Property};

/// The MuJoCo benchmark files compiled into the binary.
pub const EMBEDDED_MUJOCO: &[(&str, &str)] = &[
    ("hopper", include_str!("../../benchmarks/hopper.toml")),
    ("reacher", include_str!("../../benchmarks/reacher.toml")),
    (
        "reacher-front",
        include_str!("../../benchmarks/reacher-front.toml"),
    ),
    ("pusher", include_str!("../../benchmarks/pusher.toml")),
    ("thrower", include_str!("../../benchmarks/thrower.toml")),
    (
        "double-pendulum",
        include_str!("../../benchmarks/double-pendulum.toml"),
    ),
];

/// Resets sampled for `s0 = "reset"`.
pub const RESET_SAMPLES: usize = 10_000;
/// The seed of those resets (distinct from any rollout seed a user is likely to pick).
const RESET_SEED: u64 = 0x5e7_5eed;

/// How S0 is given.
#[derive(Debug, Clone, PartialEq)]
pub enum InitialSet {
    /// A box from the file.
    Box(IntervalBox),
    /// The hull of seeded resets (computed by [`MujocoBenchmark::s0_box`]).
    Reset,
}

/// A parsed MuJoCo benchmark.
#[derive(Debug, Clone)]
pub struct MujocoBenchmark {
    pub name: String,
    pub description: String,
    pub task: &'static TaskInfo,
    pub variables: Vec<String>,
    pub horizon: usize,
    pub s0: InitialSet,
    pub safe: Property,
    pub reach: Option<Property>,
    /// The `[tvlg]` table (the Marvel loop's settings), as parsed with the file; read by
    /// `learn::unknown`.
    pub tvlg: Option<toml::Table>,
}

/// A MuJoCo benchmark-file error: the file, the line/column or field, and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum MujocoBenchmarkError {
    /// Reading or parsing the file: the same errors (and messages) as any benchmark file.
    #[error(transparent)]
    Format(#[from] BenchmarkError),
    #[error("`{0}` is neither a MuJoCo benchmark file nor an embedded one (embedded: {names})",
        names = EMBEDDED_MUJOCO.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", "))]
    Unknown(String),
    #[error("{0}")]
    Env(String),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    name: String,
    #[serde(default)]
    description: String,
    variables: Vec<String>,
    horizon: usize,
    s0: String,
    safe: String,
    #[serde(default)]
    reach: Option<String>,
    mujoco: MujocoTable,
    /// Kept on [`MujocoBenchmark::tvlg`].
    #[serde(default)]
    tvlg: Option<toml::Table>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MujocoTable {
    task: String,
}

impl MujocoBenchmark {
    /// `spec` as a file path if such a file exists, else as an embedded benchmark name.
    pub fn resolve(spec: &str) -> Result<MujocoBenchmark, MujocoBenchmarkError> {
        let path = std::path::Path::new(spec);
        if path.is_file() {
            let text = crate::io::input::read_text(path, crate::io::input::BENCHMARK_FILE)
                .map_err(|e| BenchmarkError::Read(spec.to_string(), e))?;
            return MujocoBenchmark::parse(&text, spec);
        }
        match EMBEDDED_MUJOCO.iter().find(|(n, _)| *n == spec) {
            Some((name, text)) => MujocoBenchmark::parse(text, &format!("<embedded {name}>")),
            None => Err(MujocoBenchmarkError::Unknown(spec.to_string())),
        }
    }

    /// Parses and checks a file; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<MujocoBenchmark, MujocoBenchmarkError> {
        MujocoBenchmark::from_document(Document::parse(text, file)?)
    }

    /// Checks a parsed file as a MuJoCo benchmark.
    pub fn from_document(doc: Document) -> Result<MujocoBenchmark, MujocoBenchmarkError> {
        let file = doc.file().to_string();
        let file = file.as_str();
        let raw: File = doc.deserialize()?;
        let field = |field: &str, message: String| {
            MujocoBenchmarkError::from(BenchmarkError::Field {
                file: file.to_string(),
                field: field.to_string(),
                message,
            })
        };
        let task = find_task(&raw.mujoco.task).map_err(|e| field("mujoco.task", e.to_string()))?;
        if raw.variables.len() != task.verif_dim {
            return Err(field(
                "variables",
                format!(
                    "task {} has {} verification-state coordinates ({}), found {} names",
                    task.name,
                    task.verif_dim,
                    task.verif_coords.join(", "),
                    raw.variables.len()
                ),
            ));
        }
        if raw.horizon == 0 {
            return Err(field(
                "horizon",
                "expected a positive number of steps".into(),
            ));
        }
        let prop = |name: &str, text: &str| {
            parse_property(text, &raw.variables).map_err(|e| field(name, e.to_string()))
        };
        let s0 = if raw.s0.trim() == "reset" {
            InitialSet::Reset
        } else {
            let p = prop("s0", &raw.s0)?;
            let (lo, hi) = p.as_box(task.verif_dim).ok_or_else(|| {
                field(
                    "s0",
                    "expected a box: lower and upper bounds on every variable, joined by &&".into(),
                )
            })?;
            InitialSet::Box(IntervalBox {
                lower: Vector::from_vec(lo),
                upper: Vector::from_vec(hi),
            })
        };
        let safe = prop("safe", &raw.safe)?;
        let reach = raw.reach.as_deref().map(|r| prop("reach", r)).transpose()?;
        Ok(MujocoBenchmark {
            name: raw.name,
            description: raw.description,
            task,
            variables: raw.variables,
            horizon: raw.horizon,
            s0,
            safe,
            reach,
            tvlg: raw.tvlg,
        })
    }

    /// The S0 box: the file's, or the widened hull of seeded resets of `env` (see the module docs).
    pub fn s0_box(&self, env: &mut MujocoEnv) -> Result<IntervalBox, MujocoBenchmarkError> {
        match &self.s0 {
            InitialSet::Box(b) => Ok(b.clone()),
            InitialSet::Reset => {
                let n = self.task.verif_dim;
                let mut lo = Vector::from_element(n, f64::INFINITY);
                let mut hi = Vector::from_element(n, f64::NEG_INFINITY);
                let mut s = vec![0.0; n];
                for i in 0..RESET_SAMPLES {
                    let mut rng = rollout_rng(RESET_SEED, i);
                    env.reset(&mut rng)
                        .map_err(|e| MujocoBenchmarkError::Env(e.to_string()))?;
                    env.verification_state(&mut s);
                    for j in 0..n {
                        lo[j] = lo[j].min(s[j]);
                        hi[j] = hi[j].max(s[j]);
                    }
                }
                for j in 0..n {
                    let pad = (0.01 * (hi[j] - lo[j])).max(1e-6);
                    lo[j] -= pad;
                    hi[j] += pad;
                }
                Ok(IntervalBox {
                    lower: lo,
                    upper: hi,
                })
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_mujoco_benchmarks_parse() {
        for (name, _) in EMBEDDED_MUJOCO {
            let b = MujocoBenchmark::resolve(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(b.variables.len(), b.task.verif_dim);
        }
    }

    #[test]
    fn hopper_benchmark_has_the_papers_safety_property() {
        let b = MujocoBenchmark::resolve("hopper").unwrap();
        assert_eq!(b.horizon, 500);
        let mut s = vec![0.0; 11];
        s[0] = 1.0;
        assert!(b.safe.holds(&s));
        s[0] = 0.69;
        assert!(!b.safe.holds(&s));
        s[0] = 1.0;
        s[1] = 0.21;
        assert!(!b.safe.holds(&s));
    }

    #[test]
    fn wrong_variable_count_names_the_field_and_the_coordinates() {
        let text = "name = \"h\"\nvariables = [\"z\"]\nhorizon = 5\ns0 = \"reset\"\nsafe = \"true\"\n[mujoco]\ntask = \"hopper\"\n";
        let e = MujocoBenchmark::parse(text, "h.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("h.toml") && e.contains("`variables`") && e.contains("11"),
            "{e}"
        );
        let e = MujocoBenchmark::parse("name = 3", "x.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.toml: line 1"), "{e}");
    }
}
