//! Verification-state layouts: which state a file's numbers refer to.
//!
//! A TVLG model (`model.json`), a Marvel-loop run (`config.json`, whose `state.json` holds θ over
//! the same state) and a policy over the verification state (a run's `policy.json`,
//! `model_policy.json`, `safe/iter-N/policy.json`) are matrices over a state vector. Their
//! dimensions are checked on load, but a state whose coordinates change *meaning* at the same
//! dimension (Thrower's coordinates 14–15: ball x-y in layout 1, ball − goal x-y in layout 2)
//! would be read silently as something else. So these files carry a `state_layout`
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
//! **Files without the field.** marvel wrote Thrower files without the field for both layouts,
//! so a file without it may be over either Thrower layout. Where a file's
//! content shows which ([`Recorded::Shown`]), that decides: a run's `config.json` embeds its
//! benchmark text, whose variable names at coordinates 14–15 were `ball_x`, `ball_y` (layout 1)
//! and are `dx`, `dy` (layout 2) in the embedded `thrower.toml`; a policy or model of a run
//! directory whose `config.json` passed the check has the run's layout (`marvel plot --run`). A
//! loose `model.json` or policy file holds nothing that identifies the state (dimensions are the
//! same, names are not stored), so for Thrower it is refused, saying that it cannot tell and how
//! to mark a file written for the current state. For every task whose layout is still 1
//! (Hopper, Reacher, Pusher, the double pendulum) and for native benchmarks, a file without the
//! field has the only layout there was and loads (backward compatible). A mismatch is always
//! refused. Every error is one line naming the file, the field, what was found and what was
//! expected.
//!
//! Certificates carry no layout: they only refer to known-dynamics benchmarks (a MuJoCo file is
//! not one), embed the benchmark's whole text and compare it with the user's file.

use crate::dynamics::tvlg::Tvlg;
use crate::env::TaskInfo;

/// The name of the field in every file format that records a layout.
pub const FIELD: &str = "state_layout";

/// Benchmark variables that identify a layout: (coordinate, name) pairs.
type Names = [(usize, &'static str); 2];

/// Benchmark variable names that identify a task's layout in a file's embedded benchmark text
/// (the names marvel's own embedded file used for that layout): task, version, coordinates and
/// their names.
const NAMED: &[(&str, u32, Names)] = &[
    ("thrower", 1, [(14, "ball_x"), (15, "ball_y")]),
    ("thrower", 2, [(14, "dx"), (15, "dy")]),
];

/// The layout of the state a benchmark's models, runs and loop policies are over.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StateLayout {
    /// The identifier written into files (`"thrower/2"`, `"variables/x,v,theta,omega"`).
    pub id: String,
    /// The task's earlier layouts (a file without the field may have any of these) and what
    /// changed at the current one; empty for a layout that never changed.
    earlier: Vec<String>,
    change: &'static str,
}

/// What a file says about its layout.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Recorded<'a> {
    /// Its `state_layout` field.
    Field(&'a str),
    /// No field, but its content shows the layout: `id`, and what showed it (`by`, a noun
    /// phrase for the error).
    Shown { id: String, by: String },
    /// No field, and nothing in the file identifies the layout.
    Missing,
}

impl<'a> Recorded<'a> {
    /// The field `field` if present, else `otherwise`.
    pub fn field_or(field: Option<&'a str>, otherwise: Recorded<'a>) -> Recorded<'a> {
        field.map_or(otherwise, Recorded::Field)
    }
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
    #[error("{file}: field `{FIELD}` is missing and the file's layout, shown by {by}, is \"{found}\", expected \"{expected}\": the file predates the change ({change}); fit a new model or start a new run")]
    ShownMismatch {
        file: String,
        by: String,
        found: String,
        expected: String,
        change: &'static str,
    },
    #[error("{file}: field `{FIELD}` is missing and nothing in the file tells which verification state it is over: marvel wrote files without the field for {earlier} and for \"{expected}\" ({change}); a file written for the current state: add \"{FIELD}\": \"{expected}\" to it, else fit a new model or start a new run")]
    Unidentified {
        file: String,
        earlier: String,
        expected: String,
        change: &'static str,
    },
}

impl StateLayout {
    /// The layout of a MuJoCo task's verification state.
    pub fn of_task(info: &TaskInfo) -> StateLayout {
        StateLayout {
            id: format!("{}/{}", info.name, info.layout_version),
            earlier: (1..info.layout_version)
                .map(|v| format!("{}/{v}", info.name))
                .collect(),
            change: info.layout_change.unwrap_or(""),
        }
    }

    /// The layout of a natively simulated benchmark's state: its variables, in order.
    pub fn of_variables(variables: &[String]) -> StateLayout {
        StateLayout {
            id: format!("variables/{}", variables.join(",")),
            earlier: Vec::new(),
            change: "",
        }
    }

    /// What the variable names of a MuJoCo benchmark file for `info` show about the layout it
    /// was written for (`NAMED`), e.g. a run's embedded benchmark text; `Missing` where the
    /// names identify none.
    pub fn shown_by_variables(info: &TaskInfo, variables: &[String]) -> Recorded<'static> {
        NAMED
            .iter()
            .find(|(task, _, names)| {
                *task == info.name
                    && names
                        .iter()
                        .all(|(i, n)| variables.get(*i).is_some_and(|v| v == n))
            })
            .map_or(Recorded::Missing, |(task, version, names)| {
                Recorded::Shown {
                    id: format!("{task}/{version}"),
                    by: format!(
                        "its benchmark's variables {} ({})",
                        names
                            .iter()
                            .map(|(i, _)| i.to_string())
                            .collect::<Vec<_>>()
                            .join(", "),
                        names
                            .iter()
                            .map(|(_, n)| format!("`{n}`"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                }
            })
    }

    /// `model`, fitted over this layout's state, with the layout recorded (what every fit for
    /// a benchmark does before the model is used or saved).
    pub fn stamp(&self, model: Tvlg) -> Tvlg {
        Tvlg {
            state_layout: Some(self.id.clone()),
            ..model
        }
    }

    /// Checks what the file `file` says about its layout against this layout.
    pub fn check(&self, file: &str, recorded: Recorded) -> Result<(), LayoutError> {
        match recorded {
            Recorded::Field(f) if f == self.id => Ok(()),
            Recorded::Field(f) => Err(LayoutError::Mismatch {
                file: file.to_string(),
                found: f.to_string(),
                expected: self.id.clone(),
            }),
            Recorded::Shown { id, .. } if id == self.id => Ok(()),
            Recorded::Shown { id, by } => Err(LayoutError::ShownMismatch {
                file: file.to_string(),
                by,
                found: id,
                expected: self.id.clone(),
                change: self.change,
            }),
            Recorded::Missing if self.earlier.is_empty() => Ok(()),
            Recorded::Missing => Err(LayoutError::Unidentified {
                file: file.to_string(),
                earlier: self
                    .earlier
                    .iter()
                    .map(|l| format!("\"{l}\""))
                    .collect::<Vec<_>>()
                    .join(", "),
                expected: self.id.clone(),
                change: self.change,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::find_task;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    /// Thrower's variables with `a`, `b` at coordinates 14-15.
    fn thrower_variables(a: &str, b: &str) -> Vec<String> {
        let mut v: Vec<String> = (0..19).map(|i| format!("c{i}")).collect();
        v[14] = a.to_string();
        v[15] = b.to_string();
        v
    }

    #[test]
    fn a_thrower_file_without_the_field_loads_or_is_refused_by_what_its_content_shows() {
        let info = find_task("thrower").unwrap();
        let thrower = StateLayout::of_task(info);
        assert_eq!(thrower.id, "thrower/2");
        // A layout-2 run without the field: its benchmark text says dx, dy.
        let shown = StateLayout::shown_by_variables(info, &thrower_variables("dx", "dy"));
        assert!(thrower.check("run/config.json", shown).is_ok());
        // A layout-1 run: ball_x, ball_y.
        let shown = StateLayout::shown_by_variables(info, &thrower_variables("ball_x", "ball_y"));
        let e = thrower
            .check("run/config.json", shown)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "run/config.json: field `state_layout` is missing and the file's layout, shown by its benchmark's variables 14, 15 (`ball_x`, `ball_y`), is \"thrower/1\", expected \"thrower/2\": the file predates the change (coordinates 14-15 became ball - goal x-y (layout 1: ball x-y, with the goal at 17-18 as now)); fit a new model or start a new run"
        );
        // Other names identify nothing; neither does a loose model or policy.
        let other = StateLayout::shown_by_variables(info, &thrower_variables("p", "q"));
        assert_eq!(other, Recorded::Missing);
        let e = thrower.check("m.json", other).unwrap_err().to_string();
        assert_eq!(
            e,
            "m.json: field `state_layout` is missing and nothing in the file tells which verification state it is over: marvel wrote files without the field for \"thrower/1\" and for \"thrower/2\" (coordinates 14-15 became ball - goal x-y (layout 1: ball x-y, with the goal at 17-18 as now)); a file written for the current state: add \"state_layout\": \"thrower/2\" to it, else fit a new model or start a new run"
        );
        // The field decides over the content.
        assert!(thrower
            .check("m.json", Recorded::Field("thrower/2"))
            .is_ok());
        let e = thrower
            .check("m.json", Recorded::Field("thrower/1"))
            .unwrap_err();
        assert!(e
            .to_string()
            .contains("is \"thrower/1\", expected \"thrower/2\""));
        assert_eq!(
            Recorded::field_or(Some("thrower/1"), Recorded::Missing),
            Recorded::Field("thrower/1")
        );
    }

    #[test]
    fn the_embedded_thrower_files_variables_show_the_current_layout() {
        // A run started from it records the field; one without the field is placed by its names.
        let b = crate::benchmark::mujoco::MujocoBenchmark::resolve("thrower").unwrap();
        match StateLayout::shown_by_variables(b.task, &b.variables) {
            Recorded::Shown { id, .. } => assert_eq!(id, StateLayout::of_task(b.task).id),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn files_without_the_field_load_for_layouts_that_never_changed_and_mismatches_never_do() {
        for task in ["hopper", "reacher", "pusher", "double-pendulum"] {
            let info = find_task(task).unwrap();
            let l = StateLayout::of_task(info);
            assert_eq!(l.id, format!("{task}/1"));
            assert!(l.check("m.json", Recorded::Missing).is_ok(), "{task}");
            assert!(l.check("m.json", Recorded::Field(&l.id)).is_ok(), "{task}");
            assert!(
                l.check("m.json", Recorded::Field("thrower/2")).is_err(),
                "{task}"
            );
            // No names identify a layout of these tasks (there is only one).
            let v = names(&["dx", "dy"]);
            assert_eq!(StateLayout::shown_by_variables(info, &v), Recorded::Missing);
        }
        let native = StateLayout::of_variables(&names(&["x", "v"]));
        assert_eq!(native.id, "variables/x,v");
        assert!(native.check("m.json", Recorded::Missing).is_ok());
        let e = native
            .check("m.json", Recorded::Field("variables/v,x"))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "m.json: field `state_layout` is \"variables/v,x\", expected \"variables/x,v\" (the file was written for another verification state)"
        );
    }
}
