//! Verification-state layouts: which state a file's numbers refer to.
//!
//! A TVLG model (`model.json`), a Marvel-loop run (`config.json`, whose `state.json` holds θ over
//! the same state) and a policy over the verification state (a run's `policy.json`,
//! `model_policy.json`, `safe/iter-N/policy.json`) are matrices over a state vector. Their
//! dimensions are checked on load, but a state whose coordinates change *meaning* at the same
//! dimension would be read silently as something else. So these files carry a `state_layout`
//! field, compared on load with the layout of the benchmark they are used with:
//!
//! - a **MuJoCo task's** layout is `"<task>/<version>"` ([`TaskInfo::layout_version`]), e.g.
//!   `"hopper/1"`, `"thrower/2"`: the verification state is fixed by marvel's code, not by the
//!   benchmark file (whose `variables` only name its coordinates), so the version is raised
//!   whenever the code changes a coordinate's meaning;
//! - a **natively simulated** benchmark's (a file with `[dynamics]` and `[tvlg]`, e.g.
//!   `cartpole-unknown`) is `"variables/<name>,<name>,..."`, its state variables in order: the
//!   file defines its state, so its variable names are the layout.
//!
//! A file used with a benchmark must carry the field, and it must name the benchmark's layout;
//! anything else is refused with one line naming the file, the field, what was found and what
//! was expected.
//!
//! Certificates carry no layout: they only refer to known-dynamics benchmarks (a MuJoCo file is
//! not one), embed the benchmark's whole text and compare it with the user's file.

use crate::dynamics::tvlg::Tvlg;
use crate::env::TaskInfo;

/// The name of the field in every file format that records a layout.
pub const FIELD: &str = "state_layout";

/// The layout of the state a benchmark's models, runs and loop policies are over.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StateLayout {
    /// The identifier written into files (`"thrower/2"`, `"variables/x,v,theta,omega"`).
    pub id: String,
}

/// A file that does not say it is over the state layout it is used with.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LayoutError {
    #[error("{file}: field `{FIELD}` is \"{found}\", expected \"{expected}\" (the file was written for another verification state)")]
    Mismatch {
        file: String,
        found: String,
        expected: String,
    },
    #[error("{file}: field `{FIELD}` is missing: expected \"{expected}\", the verification state the file is over (every model, Marvel-loop run and loop policy marvel writes names it)")]
    Missing { file: String, expected: String },
}

impl StateLayout {
    /// The layout of a MuJoCo task's verification state.
    pub fn of_task(info: &TaskInfo) -> StateLayout {
        StateLayout {
            id: format!("{}/{}", info.name, info.layout_version),
        }
    }

    /// The layout of a natively simulated benchmark's state: its variables, in order.
    pub fn of_variables(variables: &[String]) -> StateLayout {
        StateLayout {
            id: format!("variables/{}", variables.join(",")),
        }
    }

    /// `model`, fitted over this layout's state, with the layout recorded (what every fit for
    /// a benchmark does before the model is used or saved).
    pub fn stamp(&self, model: Tvlg) -> Tvlg {
        Tvlg {
            state_layout: Some(self.id.clone()),
            ..model
        }
    }

    /// Checks the `state_layout` field of the file `file` (`None`: the file has none) against
    /// this layout.
    pub fn check(&self, file: &str, recorded: Option<&str>) -> Result<(), LayoutError> {
        match recorded {
            Some(f) if f == self.id => Ok(()),
            Some(f) => Err(LayoutError::Mismatch {
                file: file.to_string(),
                found: f.to_string(),
                expected: self.id.clone(),
            }),
            None => Err(LayoutError::Missing {
                file: file.to_string(),
                expected: self.id.clone(),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::find_task;

    #[test]
    fn a_file_of_the_benchmarks_layout_loads_and_one_of_another_or_without_the_field_does_not() {
        for task in ["hopper", "reacher", "pusher", "double-pendulum", "thrower"] {
            let info = find_task(task).unwrap();
            let l = StateLayout::of_task(info);
            assert_eq!(l.id, format!("{task}/{}", info.layout_version));
            assert!(l.check("m.json", Some(&l.id)).is_ok(), "{task}");
            let e = l.check("m.json", None).unwrap_err().to_string();
            assert_eq!(
                e,
                format!("m.json: field `state_layout` is missing: expected \"{}\", the verification state the file is over (every model, Marvel-loop run and loop policy marvel writes names it)", l.id)
            );
        }
        let thrower = StateLayout::of_task(find_task("thrower").unwrap());
        assert_eq!(thrower.id, "thrower/2");
        let e = thrower
            .check("m.json", Some("thrower/1"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("is \"thrower/1\", expected \"thrower/2\""),
            "{e}"
        );
        let native = StateLayout::of_variables(&["x".to_string(), "v".to_string()]);
        assert_eq!(native.id, "variables/x,v");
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
