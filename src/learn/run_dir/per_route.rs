//! The per-route run-directory formats `marvel-run/1` (known dynamics) and `marvel-loop/1`
//! (unknown dynamics, the Marvel loop), converted on load into the one format of
//! [`super::TRAIN_FORMAT`]: such a directory still resumes and still collects. A resumed run
//! writes its files in the one format; each file is converted by its own shape, so a directory
//! whose files were rewritten one by one reads the same.
//!
//! The conversion moves fields, it computes nothing: `config.json`'s route-specific settings go
//! under `dynamics`, `state.json`'s learner state under `learner`, the unknown-dynamics
//! progress rows' phase timings under `model`, and an unknown-dynamics `summary.json` takes the
//! shared fields with its own under `model`.

use serde_json::{Map, Value};

/// Format tag of a known-dynamics `config.json` of the per-route format.
pub const KNOWN_FORMAT: &str = "marvel-run/1";
/// Format tag of an unknown-dynamics `config.json` of the per-route format.
pub const UNKNOWN_FORMAT: &str = "marvel-loop/1";

/// The fields of a `marvel-run/1` `config.json` that are `dynamics.known` now.
const KNOWN_CONFIG: [&str; 7] = [
    "cegis",
    "npg",
    "domain",
    "order",
    "episode_steps",
    "reward_episodes",
    "init",
];
/// The fields of a `marvel-loop/1` progress row that are its `model` part now.
const MODEL_ROW: [&str; 7] = [
    "sampling",
    "fitting",
    "verifying",
    "updating",
    "model_horizon",
    "kl",
    "unsafe_rollouts",
];

/// Moves `names` (those present) out of `from` into a new object.
fn take(from: &mut Map<String, Value>, names: &[&str]) -> Map<String, Value> {
    names
        .iter()
        .filter_map(|n| from.remove(*n).map(|v| (n.to_string(), v)))
        .collect()
}

fn tagged(tag: &str, inner: Map<String, Value>) -> Value {
    let mut m = Map::new();
    m.insert(tag.to_string(), Value::Object(inner));
    Value::Object(m)
}

/// A `config.json` of `format` ([`KNOWN_FORMAT`] or [`UNKNOWN_FORMAT`]) in the one format;
/// `None` for any other format.
pub fn config(mut v: Map<String, Value>, format: &str) -> Option<Map<String, Value>> {
    let dynamics = match format {
        KNOWN_FORMAT => tagged("known", take(&mut v, &KNOWN_CONFIG)),
        UNKNOWN_FORMAT => {
            let mut u = Map::new();
            if let Some(s) = v.remove("settings") {
                u.insert("tvlg".into(), s);
            }
            u.extend(take(&mut v, &["state_layout"]));
            tagged("unknown", u)
        }
        _ => return None,
    };
    v.insert("dynamics".into(), dynamics);
    v.insert("format".into(), Value::from(super::TRAIN_FORMAT));
    Some(v)
}

/// A `state.json` in the one format: one with a `learner` field is already, one with `cegis`
/// is a known-dynamics state, one with `baseline` an unknown-dynamics state.
pub fn state(mut v: Map<String, Value>) -> Map<String, Value> {
    if v.contains_key("learner") {
        return v;
    }
    let learner = if v.contains_key("cegis") {
        tagged("known", take(&mut v, &["cegis", "npg", "verified_at"]))
    } else if v.contains_key("baseline") {
        if let Some(Value::Array(rows)) = v.get_mut("history") {
            for row in rows.iter_mut() {
                if let Value::Object(r) = row {
                    let model = take(r, &MODEL_ROW);
                    r.insert("parts".into(), Value::from(1));
                    r.insert("model".into(), Value::Object(model));
                }
            }
        }
        tagged(
            "unknown",
            take(
                &mut v,
                &[
                    "baseline",
                    "safe_iterations",
                    "prior_gmm",
                    "first_safe_scope",
                ],
            ),
        )
    } else {
        // Neither shape: left as it is, for the reader to name what is missing.
        return v;
    };
    v.insert("learner".into(), learner);
    v
}

/// A `summary.json` in the one format. A known-dynamics summary of `marvel-run/1` has the one
/// format's shape already; an unknown-dynamics one (it has `semantics` and no `dims`) is
/// converted, with `dims`, the state dimension, given by the caller.
pub fn summary(mut v: Map<String, Value>, dims: impl FnOnce() -> usize) -> Map<String, Value> {
    if v.contains_key("dims") || !v.contains_key("semantics") {
        return v;
    }
    let mut s = take(&mut v, &["benchmark", "method", "seed"]);
    let first_safe = v.get("first_safe").cloned().unwrap_or(Value::Null);
    s.insert("dims".into(), Value::from(dims()));
    s.insert("verified".into(), Value::from(!first_safe.is_null()));
    s.extend(take(&mut v, &["iterations"]));
    s.insert("k".into(), Value::Null);
    s.insert("parts".into(), Value::from(1));
    s.extend(take(
        &mut v,
        &["best_abstract_loss", "final_reward", "seconds"],
    ));
    s.insert("certificate_confirmed".into(), Value::from(false));
    s.insert("sampled".into(), Value::from(0));
    s.insert("sample_violations".into(), Value::from(0));
    s.insert(
        "scope".into(),
        v.remove("first_safe_scope").unwrap_or(Value::Null),
    );
    s.insert("benchmark_label".into(), Value::Null);
    s.insert("model".into(), Value::Object(v));
    s
}

#[cfg(test)]
mod tests {
    use super::super::{
        DynamicsConfig, LearnerState, RunDir, TrainConfig, TrainState, TrainSummary,
    };

    const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/run-dir");

    fn fixture(name: &str) -> RunDir {
        RunDir::open(&std::path::Path::new(FIXTURES).join(name)).unwrap()
    }

    #[test]
    fn a_known_dynamics_run_of_the_per_route_format_reads_as_the_one_format() {
        let dir = fixture("marvel-run-1");
        let (config, state): (TrainConfig, TrainState) = dir.load().unwrap();
        assert_eq!(config.format, super::super::TRAIN_FORMAT);
        let DynamicsConfig::Known(k) = &config.dynamics else {
            panic!("{config:?}")
        };
        assert_eq!((k.domain.as_str(), k.reward_episodes), ("deeppoly", 20));
        let LearnerState::Known(l) = &state.learner else {
            panic!("{state:?}")
        };
        assert_eq!(l.verified_at, None);
        assert_eq!((state.iteration, state.history.len()), (3, 3));
        assert!(state.history.iter().all(|r| r.model.is_none()));
        let summary: TrainSummary = dir.read_summary().unwrap();
        assert!(!summary.verified && summary.model.is_none());
        assert_eq!((summary.iterations, summary.dims), (3, 2));
    }

    #[test]
    fn an_unknown_dynamics_run_of_the_per_route_format_reads_as_the_one_format() {
        let dir = fixture("marvel-loop-1");
        let (config, state) = dir.load().unwrap();
        let DynamicsConfig::Unknown(u) = &config.dynamics else {
            panic!("{config:?}")
        };
        assert_eq!(u.state_layout, "variables/x,v");
        assert_eq!(u.tvlg.rollouts, 10);
        let LearnerState::Unknown(l) = &state.learner else {
            panic!("{state:?}")
        };
        assert_eq!(l.safe_iterations, vec![8]);
        let row = &state.history[8];
        assert_eq!((row.abstract_loss, row.parts), (0.0, 1));
        assert_eq!(row.model.unwrap().model_horizon, 20);
        let summary = dir.read_summary().unwrap();
        assert!(summary.verified);
        assert_eq!(summary.dims, 2, "from θ's length and the action count");
        let model = summary.model.unwrap();
        assert_eq!(model.first_safe, Some(8));
        assert_eq!(summary.scope, state_scope(&state));
    }

    fn state_scope(state: &TrainState) -> Option<crate::verify::Scope> {
        match &state.learner {
            LearnerState::Unknown(l) => l.first_safe_scope,
            LearnerState::Known(_) => None,
        }
    }

    #[test]
    fn a_config_of_an_unknown_format_is_refused_naming_the_file_and_both_formats() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = RunDir::create(tmp.path()).unwrap();
        std::fs::write(dir.path("config.json"), "{\"format\": \"marvel-run/9\"}").unwrap();
        let e = dir.load().unwrap_err().to_string();
        assert!(
            e.contains("config.json: format is \"marvel-run/9\", expected \"marvel-train/1\""),
            "{e}"
        );
        std::fs::write(dir.path("config.json"), "{\"seed\": 1}").unwrap();
        let e = dir.load().unwrap_err().to_string();
        assert!(
            e.contains("config.json: field `format`: expected a string"),
            "{e}"
        );
    }
}
