//! Verification-state layouts: which state a file's numbers refer to.
//!
//! A TVLG model (`model.json`), a Marvel-loop run (`config.json`, whose `state.json` holds θ over
//! the same state) and a policy over the verification state (a run's `policy.json`,
//! `model_policy.json`, `safe/iter-N/policy.json`) are matrices over a state vector. Their
//! dimensions are checked on load, but a state whose coordinates change *meaning* at the same
//! dimension (Thrower's coordinates 14–15, ball x-y until session 4, ball − goal x-y since) would
//! be read silently as something else. So these files carry a `state_layout` field, compared on
//! load with the layout of the benchmark they are used with:
//!
//! - a **MuJoCo task's** layout is `"<task>/<version>"` ([`TaskInfo::layout_version`]), e.g.
//!   `"hopper/1"`, `"thrower/2"`: the verification state is fixed by marvel's code, not by the
//!   benchmark file (whose `variables` only name its coordinates), so the version is raised
//!   whenever the code changes a coordinate's meaning;
//! - a **natively simulated** benchmark's (a file with `[dynamics]` and `[tvlg]`, e.g.
//!   `cartpole-unknown`) is `"variables/<name>,<name>,..."`, its state variables in order: the
//!   file defines its state, so its variable names are the layout.
//!
//! **Files without the field** (written before it existed) were written for layout 1 of their
//! task: they keep loading for every task whose layout is still 1 (Hopper, Reacher, Pusher, the
//! double pendulum) and for native benchmarks (backward compatible), and are refused for
//! Thrower, whose layout is 2 (the error says the file predates the ball − goal state). A
//! mismatch is always refused. The error is one line naming the file, the field, what was found
//! and what was expected.
//!
//! Certificates carry no layout: they only refer to known-dynamics benchmarks (a MuJoCo file is
//! not one), embed the benchmark's whole text and compare it with the user's file.

use crate::env::TaskInfo;

/// The name of the field in every file format that records a layout.
pub const FIELD: &str = "state_layout";

/// The layout of the state a benchmark's models, runs and loop policies are over.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StateLayout {
    /// The identifier written into files (`"thrower/2"`, `"variables/x,v,theta,omega"`).
    pub id: String,
    /// What a file without the field means: `Some(id)` of layout 1 of a task whose layout has
    /// changed since, with what changed (`None`: a file without the field has this layout).
    legacy: Option<(String, &'static str)>,
}

/// A file written for another state layout than the one it is used with.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LayoutError {
    #[error("{file}: field `{FIELD}` is \"{found}\", expected \"{expected}\" (the file was written for another verification state)")]
    Mismatch {
        file: String,
        found: String,
        expected: String,
    },
    #[error("{file}: field `{FIELD}` is missing, so the file has layout \"{implied}\", expected \"{expected}\": it predates the change ({change}); fit a new model or start a new run (a file written by hand for the current state: add \"{FIELD}\": \"{expected}\")")]
    Predates {
        file: String,
        implied: String,
        expected: String,
        change: &'static str,
    },
}

impl StateLayout {
    /// The layout of a MuJoCo task's verification state.
    pub fn of_task(info: &TaskInfo) -> StateLayout {
        let legacy = (info.layout_version != 1)
            .then(|| (format!("{}/1", info.name), info.layout_change.unwrap_or("")));
        StateLayout {
            id: format!("{}/{}", info.name, info.layout_version),
            legacy,
        }
    }

    /// The layout of a natively simulated benchmark's state: its variables, in order.
    pub fn of_variables(variables: &[String]) -> StateLayout {
        StateLayout {
            id: format!("variables/{}", variables.join(",")),
            legacy: None,
        }
    }

    /// Checks the `state_layout` field (`found`) of the file `file` against this layout.
    pub fn check(&self, file: &str, found: Option<&str>) -> Result<(), LayoutError> {
        match (found, &self.legacy) {
            (Some(f), _) if f == self.id => Ok(()),
            (Some(f), _) => Err(LayoutError::Mismatch {
                file: file.to_string(),
                found: f.to_string(),
                expected: self.id.clone(),
            }),
            (None, None) => Ok(()),
            (None, Some((implied, change))) => Err(LayoutError::Predates {
                file: file.to_string(),
                implied: implied.clone(),
                expected: self.id.clone(),
                change,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::find_task;

    #[test]
    fn a_thrower_file_without_the_field_is_refused_as_predating_the_ball_minus_goal_state() {
        let thrower = StateLayout::of_task(find_task("thrower").unwrap());
        assert_eq!(thrower.id, "thrower/2");
        let e = thrower
            .check("run/model.json", None)
            .unwrap_err()
            .to_string();
        for part in [
            "run/model.json",
            "field `state_layout` is missing",
            "\"thrower/1\"",
            "expected \"thrower/2\"",
            "ball - goal",
        ] {
            assert!(e.contains(part), "{part}: {e}");
        }
        assert!(thrower.check("m.json", Some("thrower/2")).is_ok());
        let e = thrower.check("m.json", Some("thrower/1")).unwrap_err();
        assert!(e
            .to_string()
            .contains("is \"thrower/1\", expected \"thrower/2\""));
    }

    #[test]
    fn files_without_the_field_load_for_layouts_that_never_changed_and_mismatches_never_do() {
        for task in ["hopper", "reacher", "pusher", "double-pendulum"] {
            let l = StateLayout::of_task(find_task(task).unwrap());
            assert_eq!(l.id, format!("{task}/1"));
            assert!(l.check("m.json", None).is_ok(), "{task}");
            assert!(l.check("m.json", Some(&l.id)).is_ok(), "{task}");
            assert!(l.check("m.json", Some("thrower/2")).is_err(), "{task}");
        }
        let vars: Vec<String> = ["x", "v"].iter().map(|s| s.to_string()).collect();
        let native = StateLayout::of_variables(&vars);
        assert_eq!(native.id, "variables/x,v");
        assert!(native.check("m.json", None).is_ok());
        let e = native
            .check("m.json", Some("variables/v,x"))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "m.json: field `state_layout` is \"variables/v,x\", expected \"variables/x,v\" (the file was written for another verification state)"
        );
    }
}
