//! What a verdict covers. A "verified" means nothing without its scope: over which time the
//! property is claimed, of which dynamics, and for which actions of the policy. Every place that
//! prints a verdict (`verify`, `check-certificate`, `train`, the unknown-dynamics loop) and every
//! certificate states a [`Scope`], and prints it through its one [`Display`](std::fmt::Display).
//! docs/verdicts.md explains each scope.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::benchmark::Benchmark;
use crate::policy::Policy;

/// Over which time a verified property holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Time {
    /// φ_reach is S0 itself: every rollout from S0 is safe at every step until it returns into
    /// S0, which it does within `k` steps, and then starts over. An inductive invariant: safe for
    /// all time.
    Inductive { k: usize },
    /// No φ_reach: safe at steps `1..=steps` (the horizon T). Nothing is claimed after step T.
    Steps { steps: usize },
    /// φ_reach other than S0: every rollout from S0 is safe at every step until it reaches
    /// φ_reach, and reaches it by step `k` (at most the horizon). Nothing is claimed after it
    /// has reached φ_reach.
    ReachAvoid { k: usize },
}

/// Which dynamics the claim is about.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Model {
    /// The benchmark's own equations: the claim is about the system they define.
    Known,
    /// A learned time-varying linear-Gaussian model: the claim covers the states within
    /// `coverage` standard deviations of their mean in every coordinate, under the model, not
    /// the real environment.
    Learned { coverage: f64 },
    /// S0 split into `parts` boxes, each with its own policy and the TVLG model learned from
    /// rollouts starting in it: the claim for a start is the one of its part's policy under its
    /// part's model at `coverage`, not about the real environment.
    LearnedParts { coverage: f64, parts: usize },
}

/// Which actions of the policy the claim covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Actions {
    /// The policy is deterministic: its actions are the ones verified.
    Deterministic,
    /// The policy is Gaussian (it has `log_std`); only its mean action was verified, the noise
    /// a sampled action adds is not covered.
    Mean,
    /// The policy is Gaussian and its noise is part of the learned model's state distribution,
    /// so it is covered up to the model's coverage.
    NoiseInModel,
}

/// The scope of a verdict.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scope {
    pub time: Time,
    pub model: Model,
    pub actions: Actions,
}

impl Time {
    /// The time scope of a verified known-dynamics result on `benchmark` whose parts met
    /// φ_reach (or ended) at steps `t_primes`.
    pub fn of(benchmark: &Benchmark, t_primes: impl IntoIterator<Item = usize>) -> Time {
        let k = t_primes.into_iter().max().unwrap_or(0);
        if benchmark.reach_is_s0() {
            Time::Inductive { k }
        } else if benchmark.reach.is_some() {
            Time::ReachAvoid { k }
        } else {
            Time::Steps {
                steps: benchmark.horizon,
            }
        }
    }
}

impl Actions {
    /// The actions a known-dynamics verification of `policy` covers: it verifies the mean.
    pub fn of_known(policy: &Policy) -> Actions {
        if policy.log_std.is_some() {
            Actions::Mean
        } else {
            Actions::Deterministic
        }
    }
}

impl Scope {
    /// The scope of a verified known-dynamics result (see [`Time::of`]).
    pub fn known(
        benchmark: &Benchmark,
        policy: &Policy,
        t_primes: impl IntoIterator<Item = usize>,
    ) -> Scope {
        Scope {
            time: Time::of(benchmark, t_primes),
            model: Model::Known,
            actions: Actions::of_known(policy),
        }
    }

    /// Whether the claim holds for all time (an inductive invariant).
    pub fn for_all_time(&self) -> bool {
        matches!(self.time, Time::Inductive { .. })
    }
}

impl fmt::Display for Time {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Time::Inductive { k } => write!(
                f,
                "for all time: every rollout from S0 stays safe and returns into S0 within K = {k} \
                 steps (an inductive invariant)"
            ),
            Time::Steps { steps } => write!(
                f,
                "for T = {steps} steps only: every rollout from S0 is safe at steps 1..{steps}; \
                 nothing is claimed after step {steps}"
            ),
            Time::ReachAvoid { k } => write!(
                f,
                "reach-avoid by step K = {k}: every rollout from S0 stays safe until it reaches \
                 phi_reach, which it does within {k} steps; nothing is claimed after"
            ),
        }
    }
}

impl fmt::Display for Scope {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Model::Learned { coverage } = self.model {
            write!(
                f,
                "with respect to the learned TVLG model at coverage n = {coverage} (states within \
                 {coverage} standard deviations of their mean in every coordinate; not a proof \
                 about the real environment), "
            )?;
        }
        if let Model::LearnedParts { coverage, parts } = self.model {
            write!(
                f,
                "with respect to the learned TVLG models of {parts} parts of S0 at coverage \
                 n = {coverage} (each start under its part's policy and the model fitted from \
                 that part's rollouts, states within {coverage} standard deviations of their mean \
                 in every coordinate; not a proof about the real environment), "
            )?;
        }
        write!(f, "{}", self.time)?;
        match self.actions {
            Actions::Deterministic => Ok(()),
            Actions::Mean => write!(
                f,
                "; for the policy's mean action only (the Gaussian noise of its log_std is not \
                 covered)"
            ),
            Actions::NoiseInModel => write!(
                f,
                "; the policy's Gaussian action noise is covered up to the model's coverage"
            ),
        }
    }
}

impl Scope {
    /// The scope in a few words, for a table cell: "all time (K = 12)", "T = 50 steps",
    /// "reach by K = 30", then "; learned model n = 5" and "; mean action" where they apply.
    /// The [`Display`](fmt::Display) form is the one a verdict prints.
    pub fn brief(&self) -> String {
        let mut s = match self.time {
            Time::Inductive { k } => format!("all time (K = {k})"),
            Time::Steps { steps } => format!("T = {steps} steps"),
            Time::ReachAvoid { k } => format!("reach by K = {k}"),
        };
        if let Model::Learned { coverage } = self.model {
            s.push_str(&format!("; learned model n = {coverage}"));
        }
        if let Model::LearnedParts { coverage, parts } = self.model {
            s.push_str(&format!("; learned models of {parts} parts n = {coverage}"));
        }
        match self.actions {
            Actions::Deterministic => {}
            Actions::Mean => s.push_str("; mean action"),
            Actions::NoiseInModel => s.push_str("; noise in model"),
        }
        s
    }
}

/// The line that announces a verified result, the same everywhere.
pub fn verified_line(scope: &Scope) -> String {
    format!("VERIFIED {scope}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_time_scope_names_what_it_claims() {
        let s = |time| Scope {
            time,
            model: Model::Known,
            actions: Actions::Deterministic,
        };
        assert!(s(Time::Inductive { k: 12 }).to_string().starts_with(
            "for all time: every rollout from S0 stays safe and returns into S0 within K = 12"
        ));
        assert!(s(Time::Steps { steps: 40 })
            .to_string()
            .starts_with("for T = 40 steps only"));
        assert!(s(Time::ReachAvoid { k: 7 })
            .to_string()
            .starts_with("reach-avoid by step K = 7"));
    }

    #[test]
    fn a_learned_model_and_a_mean_action_are_named_in_the_scope() {
        let s = Scope {
            time: Time::Steps { steps: 5 },
            model: Model::Learned { coverage: 3.0 },
            actions: Actions::Mean,
        }
        .to_string();
        assert!(
            s.starts_with("with respect to the learned TVLG model at coverage n = 3"),
            "{s}"
        );
        assert!(s.contains("not a proof about the real environment"), "{s}");
        assert!(s.ends_with("for the policy's mean action only (the Gaussian noise of its log_std is not covered)"), "{s}");
    }

    #[test]
    fn a_scope_round_trips_through_json() {
        let s = Scope {
            time: Time::ReachAvoid { k: 9 },
            model: Model::Learned { coverage: 5.0 },
            actions: Actions::NoiseInModel,
        };
        let text = serde_json::to_string(&s).unwrap();
        assert_eq!(serde_json::from_str::<Scope>(&text).unwrap(), s);
        assert!(
            text.contains(r#""time":{"kind":"reach_avoid","k":9}"#),
            "{text}"
        );
    }
}
