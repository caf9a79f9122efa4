//! Input-space partitioning for the Marvel loop on unknown dynamics (paper Sec. 4.1.2 applied
//! to the TVLG route of Sec. 4.2): S0 is split into boxes ("parts"), and every part has a
//! learner of its own: its linear-Gaussian policy, its rollouts (all starting in the part), its
//! TVLG model fitted from them and its verification from the part's box against that model.
//!
//! **Why.** One TVLG around one mean trajectory describes one way the system moves. When S0
//! holds starts that need different motions (Pusher's object on either side of the goal,
//! Thrower's goal anywhere in a 0.6 m square), one linear model fitted through all of them
//! describes none, and one linear policy cannot send them all into the goal's box. Per part the
//! starts are closer together, the model is fitted where the part's policy takes the system,
//! and the policy may differ from part to part.
//!
//! **The policy.** The deployed policy is the one of the part the initial state lies in (on a
//! shared face, either: both are verified there); it keeps acting for the whole episode. This
//! choice, rather than one shared policy verified against every part's model, lets the loop run
//! each part's iteration ([`super::marvel_loop`]'s sample, fit, verify and update) unchanged.
//!
//! **The verdict.** The loss of the partition is the largest part loss (a part that is verified
//! counts 0), so it is 0 exactly when every part is verified; a part counts as verified only by
//! its own policy under its own model. A verified part keeps its policy and is not sampled
//! again. When every part is verified, `safe/iter-NNNNN/` receives the partition
//! (`partition.json`, each part's policy, model and report) and the scope says "with respect to
//! the learned TVLG models of P parts of S0 at coverage n".
//!
//! **Refinement.** A part whose loss stays positive for `split_patience` iterations without a
//! 1 % improvement of its best is bisected (while there are fewer than `max_parts` parts), at
//! the midpoint of the dimension whose halves lower the loss most under the part's current model
//! (the mean of the two halves' losses, evaluated from the halves' boxes), among the dimensions
//! at whose midpoint the part's sampled starts lie on both sides: every child has starts to
//! sample (Thrower's `dx` and `goal_x` are tied by the fixed ball, so after a split along one
//! of them a split along the other would leave a child no reset can reach). When no halving
//! lowers the loss, the dimension widest relative to S0 among those is split (ties: the widest
//! in its own units). Both halves start
//! from the parent's policy, value baseline and GMM prior. The halves cover the parent exactly
//! (they share the midpoint face), so the parts always cover S0.
//!
//! **Seeds.** Part `id`'s iteration `i` draws from `(mix(seed, id), i)`; a resumed run repeats
//! an uninterrupted one exactly (the parts' state is in `state.json`, written last).
//!
//! What a partitioned run adds to its directory:
//!
//! ```text
//! RUN_DIR/
//!   partition.json         the parts (boxes, state, files) after the last iteration
//!   parts/part-NNN/        policy.json (current), model.json, model_policy.json (its policy)
//!   safe/part-NNN/         policy.json, model.json, report.txt of the part's verified policy
//!   safe/iter-NNNNN/       when every part is verified: partition.json, report.txt, and
//!                          part-NNN/{policy,model}.json, accuracy on fresh rollouts per part
//!   policy.json            the first part's current policy
//! ```

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::absint::IntervalBox;
use crate::dynamics::gmm::Gmm;
use crate::dynamics::tvlg::Tvlg;
use crate::learn::marvel_loop::{
    iteration, learned_scope, plot_run, policy_file, policy_of, safe_report, summary, theta_of,
};
use crate::learn::npg::LinearBaseline;
use crate::learn::run_dir::{
    ModelProgress, ProgressRow, RunDir, RunDirError, TrainConfig, TrainState,
};
use crate::learn::train::{mix, Outcome};
use crate::learn::unknown::UnknownBenchmark;
use crate::verify::scope::{verified_line, Actions, Model, Scope, Time};
use crate::verify::tvlg::{symbolic_rollout, tvlg_rollout_loss, Controller, LinearGaussianPolicy};

/// A part of S0 and its learner, as `state.json` keeps it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartLearner {
    /// The part's number (the root is 0; the halves of a split get the next free numbers).
    pub id: usize,
    /// The part's box.
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    /// The part's policy θ (K row-major, k, log σ).
    pub theta: Vec<f64>,
    pub baseline: LinearBaseline,
    pub prior_gmm: Option<Gmm>,
    /// The abstract loss of the part's last iteration (f64::MAX: no complete model).
    pub loss: f64,
    /// The lowest loss since the part was made, and the iterations since it last fell by 1 %.
    pub best_loss: f64,
    pub stall: usize,
    /// The mean shaped return of the part's last rollouts.
    pub reward: f64,
    /// The part's verified policy, when there is one.
    pub safe: Option<PartSafe>,
}

/// Where and what a part's zero loss was.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartSafe {
    pub iteration: usize,
    /// The scope of the part's own zero loss.
    pub scope: Scope,
}

impl PartLearner {
    /// The part's box.
    pub fn s0(&self) -> IntervalBox {
        IntervalBox {
            lower: crate::linalg::Vector::from_vec(self.lower.clone()),
            upper: crate::linalg::Vector::from_vec(self.upper.clone()),
        }
    }

    fn dir(&self) -> String {
        format!("parts/part-{:03}", self.id)
    }

    fn safe_dir(&self) -> String {
        format!("safe/part-{:03}", self.id)
    }
}

/// The file `partition.json`: the parts with their boxes, state and files.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PartitionFile {
    pub benchmark: String,
    pub variables: Vec<String>,
    pub coverage: f64,
    /// "the policy of the part the initial state lies in".
    pub policy_rule: String,
    pub parts: Vec<PartEntry>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PartEntry {
    pub id: usize,
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
    pub loss: f64,
    pub verified_at: Option<usize>,
    /// Relative to the file's directory.
    pub policy: String,
    pub model: Option<String>,
    /// Fresh rollouts' states outside the part's boxes: `[outside, states]` (verified
    /// partitions only).
    pub accuracy: Option<[usize; 2]>,
}

/// The part loss the partition counts: 0 for a verified part.
fn counted_loss(p: &PartLearner) -> f64 {
    if p.safe.is_some() {
        0.0
    } else {
        p.loss
    }
}

/// The loss of the steps a symbolic rollout from `s0` covers (safe plus reach atoms), the
/// measure the split compares halves by.
fn covered_loss(
    bench: &UnknownBenchmark,
    model: &Tvlg,
    policy: &LinearGaussianPolicy,
    s0: &IntervalBox,
) -> f64 {
    let ro = symbolic_rollout(
        model,
        Controller::Policy(policy),
        s0,
        bench.settings.coverage,
        bench.horizon,
    );
    let l = tvlg_rollout_loss(&ro, bench.horizon, &bench.safe, bench.reach.as_ref());
    let v = l.safe_loss + l.reach_loss;
    if v.is_nan() {
        f64::INFINITY
    } else {
        v
    }
}

/// The dimension to bisect `part` along (see the module's "Refinement"), or `None` when no
/// dimension has sampled starts on both sides of its midpoint.
pub fn split_dimension(
    bench: &UnknownBenchmark,
    part: &IntervalBox,
    starts: &[Vec<f64>],
    fitted: Option<(&Tvlg, &LinearGaussianPolicy)>,
) -> Option<usize> {
    let n = part.lower.len();
    let eligible: Vec<usize> = (0..n)
        .filter(|&d| {
            let (left, _) = part.bisect(d);
            let mid = left.upper[d];
            part.lower[d] < mid
                && mid < part.upper[d]
                && starts.iter().any(|s| s[d] < mid)
                && starts.iter().any(|s| s[d] > mid)
        })
        .collect();
    if eligible.is_empty() {
        return None;
    }
    if let Some((model, policy)) = fitted {
        let base = covered_loss(bench, model, policy, part);
        let mut best: Option<(usize, f64)> = None;
        for &d in &eligible {
            let (l, r) = part.bisect(d);
            let halves = 0.5
                * (covered_loss(bench, model, policy, &l) + covered_loss(bench, model, policy, &r));
            let gain = base - halves;
            if gain > 0.0 && best.is_none_or(|(_, g)| gain > g) {
                best = Some((d, gain));
            }
        }
        if let Some((d, _)) = best {
            return Some(d);
        }
    }
    // Widest relative to S0, then widest in its own units.
    let key = |d: usize| {
        let width = part.upper[d] - part.lower[d];
        let full = bench.s0.upper[d] - bench.s0.lower[d];
        (width / if full > 0.0 { full } else { 1.0 }, width)
    };
    eligible
        .into_iter()
        .fold(None, |best: Option<usize>, d| match best {
            Some(b) if key(b) >= key(d) => Some(b),
            _ => Some(d),
        })
}

/// Fresh rollouts of `policy` from `part` against its model's boxes: `[outside, states]`, a
/// state (rollout, step `1..=steps`) counted outside when any coordinate leaves its step's box.
pub fn part_accuracy(
    bench: &UnknownBenchmark,
    part: &IntervalBox,
    policy: &LinearGaussianPolicy,
    model: &Tvlg,
    steps: usize,
    rollouts: usize,
    seed: u64,
) -> anyhow::Result<[usize; 2]> {
    let b = bench.restricted(part);
    let samples = b.sample(&policy_file(policy, &b.state_layout()), rollouts, seed)?;
    let ro = symbolic_rollout(
        model,
        Controller::Policy(policy),
        part,
        bench.settings.coverage,
        bench.horizon,
    );
    let steps = steps.min(ro.boxes.len() - 1);
    let batch = &samples.batch;
    let (mut outside, mut total) = (0, 0);
    for r in 0..batch.n {
        for t in 1..=steps.min(batch.lengths[r]) {
            let s = batch.state(r, t);
            let bx = &ro.boxes[t];
            total += 1;
            if s.iter()
                .enumerate()
                .any(|(i, &x)| !(bx.lower[i] <= x && x <= bx.upper[i]))
            {
                outside += 1;
            }
        }
    }
    Ok([outside, total])
}

/// Fresh rollouts per part for the accuracy of a verified partition.
pub const ACCURACY_ROLLOUTS: usize = 100;

/// The combined time scope of the parts' zero losses: the latest reach step, or the shortest
/// checked horizon.
fn combined_time(parts: &[PartLearner]) -> Option<Time> {
    let times: Vec<Time> = parts
        .iter()
        .map(|p| p.safe.as_ref().map(|s| s.scope.time))
        .collect::<Option<_>>()?;
    let mut out = *times.first()?;
    for t in &times[1..] {
        out = match (out, *t) {
            (Time::Inductive { k: a }, Time::Inductive { k: b }) => Time::Inductive { k: a.max(b) },
            (Time::Steps { steps: a }, Time::Steps { steps: b }) => Time::Steps { steps: a.min(b) },
            (Time::Steps { steps }, _) | (_, Time::Steps { steps }) => Time::Steps { steps },
            (a, b) => Time::ReachAvoid {
                k: time_k(a).max(time_k(b)),
            },
        };
    }
    Some(out)
}

fn time_k(t: Time) -> usize {
    match t {
        Time::Inductive { k } | Time::ReachAvoid { k } => k,
        Time::Steps { steps } => steps,
    }
}

fn write_err(dir: &RunDir, sub: &str) -> impl Fn(std::io::Error) -> RunDirError {
    let path = dir.path(sub).display().to_string();
    move |source| RunDirError::Write {
        path: path.clone(),
        source,
    }
}

fn partition_file(
    bench: &UnknownBenchmark,
    parts: &[PartLearner],
    prefix: &str,
    accuracy: &[Option<[usize; 2]>],
) -> PartitionFile {
    PartitionFile {
        benchmark: bench.name.clone(),
        variables: bench.variables.clone(),
        coverage: bench.settings.coverage,
        policy_rule: "the policy of the part the initial state lies in, for the whole episode"
            .into(),
        parts: parts
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let sub = if prefix.is_empty() {
                    if p.safe.is_some() {
                        p.safe_dir()
                    } else {
                        p.dir()
                    }
                } else {
                    format!("part-{:03}", p.id)
                };
                PartEntry {
                    id: p.id,
                    lower: p.lower.clone(),
                    upper: p.upper.clone(),
                    loss: counted_loss(p),
                    verified_at: p.safe.as_ref().map(|s| s.iteration),
                    policy: format!("{sub}/policy.json"),
                    model: Some(format!("{sub}/model.json")),
                    accuracy: accuracy.get(k).copied().flatten(),
                }
            })
            .collect(),
    }
}

/// What a part's split decision needs: its sampled starts, its model and the policy sampled.
type SplitInput = (Vec<Vec<f64>>, Option<Tvlg>, LinearGaussianPolicy);

/// The partitioned loop: continues the run in `dir` (its budget already settled by
/// [`super::marvel_loop::run`]) until every part is verified, the budget is used or `stop` is
/// set.
pub(crate) fn run(
    dir: &RunDir,
    config: &TrainConfig,
    mut state: TrainState,
    bench: &UnknownBenchmark,
    stop: &AtomicBool,
    on_iteration: &mut dyn FnMut(&ProgressRow),
) -> anyhow::Result<(Outcome, TrainState)> {
    let s = &bench.settings;
    let layout = bench.state_layout();
    let (n, m) = (bench.state_dim, bench.action_dim);
    {
        let Some(learner) = state.learner.unknown_mut() else {
            return Err(dir.wrong_route("state.json", "unknown").into());
        };
        if learner.parts.is_empty() {
            learner.parts.push(PartLearner {
                id: 0,
                lower: bench.s0.lower.iter().copied().collect(),
                upper: bench.s0.upper.iter().copied().collect(),
                theta: state.theta.clone(),
                baseline: learner.baseline.clone(),
                prior_gmm: learner.prior_gmm.clone(),
                loss: f64::MAX,
                best_loss: f64::MAX,
                stall: 0,
                reward: f64::MIN,
                safe: None,
            });
        }
        for p in &learner.parts {
            anyhow::ensure!(
                p.theta.len() == m * n + 2 * m && p.lower.len() == n && p.upper.len() == n,
                "{}: part {}: expected a box of {n} variables and {} parameters",
                dir.path("state.json").display(),
                p.id,
                m * n + 2 * m
            );
        }
    }
    let verified = |st: &TrainState| {
        st.learner
            .unknown()
            .is_some_and(|l| !l.safe_iterations.is_empty())
    };
    while !state.done && !verified(&state) && state.iteration < config.iters {
        let started = Instant::now();
        let i = state.iteration;
        let Some(learner) = state.learner.unknown_mut() else {
            return Err(dir.wrong_route("state.json", "unknown").into());
        };
        let mut progress = ModelProgress {
            sampling: 0.0,
            fitting: 0.0,
            verifying: 0.0,
            updating: 0.0,
            model_horizon: bench.horizon,
            kl: 0.0,
            unsafe_rollouts: 0,
        };
        let counted = learner.parts.len();
        // What each part's split decision needs: its box, starts, model and sampled policy.
        let mut fitted: Vec<Option<SplitInput>> = Vec::with_capacity(counted);
        for part in learner.parts.iter_mut() {
            if part.safe.is_some() {
                fitted.push(None);
                continue;
            }
            let b = bench.restricted(&part.s0());
            let mut cfg = config.clone();
            cfg.seed = mix(config.seed, part.id as u64);
            let policy = policy_of(&part.theta, n, m);
            let it = iteration(
                &b,
                &cfg,
                &policy,
                &part.baseline,
                part.prior_gmm.as_ref(),
                // The trust region is one run's acceptance test; `[tvlg]` refuses it together
                // with a partition (`learn::unknown::read_settings`).
                None,
                i,
            )?;
            if !crate::numbers::all_finite(&theta_of(&it.policy)) {
                anyhow::bail!(
                    "{}: iteration {i}, part {}: the policy's parameters are no longer finite \
                     (the step diverged); the run directory keeps the state after {i} \
                     iteration(s)",
                    dir.root.display(),
                    part.id
                );
            }
            if let Some(p) = &it.row.model {
                progress.sampling += p.sampling;
                progress.fitting += p.fitting;
                progress.verifying += p.verifying;
                progress.updating += p.updating;
                progress.model_horizon = progress.model_horizon.min(p.model_horizon);
                progress.kl = progress.kl.max(p.kl);
                progress.unsafe_rollouts += p.unsafe_rollouts;
            }
            part.loss = it.row.abstract_loss;
            part.reward = it.row.reward;
            part.prior_gmm = it.prior_gmm;
            let sub = part.dir();
            std::fs::create_dir_all(dir.path(&sub)).map_err(write_err(dir, &sub))?;
            if let Some(model) = &it.model {
                // The policy the model's rollouts were sampled from (σ raised to `explore_std`).
                policy_file(&it.sampled, &layout)
                    .save(&dir.path(&format!("{sub}/model_policy.json")))?;
                model.save(&dir.path(&format!("{sub}/model.json")))?;
            }
            if let Some((model, loss)) = &it.safe {
                let safe = part.safe_dir();
                std::fs::create_dir_all(dir.path(&safe)).map_err(write_err(dir, &safe))?;
                policy_file(&policy, &layout).save(&dir.path(&format!("{safe}/policy.json")))?;
                model.save(&dir.path(&format!("{safe}/model.json")))?;
                dir.write_text(
                    &format!("{safe}/report.txt"),
                    &format!(
                        "part {} of S0: {}\n{}",
                        part.id,
                        crate::learn::unknown::describe_box(&part.s0(), &bench.variables),
                        safe_report(&b, config, i, model, loss)
                    ),
                )?;
                part.safe = Some(PartSafe {
                    iteration: i,
                    scope: learned_scope(&b, s.coverage, loss),
                });
                fitted.push(None);
            } else {
                part.theta = theta_of(&it.policy);
                part.baseline = it.baseline;
                fitted.push(Some((it.starts, it.model, policy)));
            }
            policy_file(&policy_of(&part.theta, n, m), &layout)
                .save(&dir.path(&format!("{sub}/policy.json")))?;
        }
        let loss = learner
            .parts
            .iter()
            .map(counted_loss)
            .fold(0.0f64, f64::max);
        let reward = learner.parts.iter().map(|p| p.reward).sum::<f64>() / counted as f64;
        // Refinement: stalled parts, the worst first, while the cap allows.
        for (p, _) in learner
            .parts
            .iter_mut()
            .zip(&fitted)
            .filter(|(_, f)| f.is_some())
        {
            if p.loss < p.best_loss && (p.best_loss == f64::MAX || p.loss < 0.99 * p.best_loss) {
                p.best_loss = p.loss;
                p.stall = 0;
            } else {
                p.stall += 1;
            }
        }
        let mut order: Vec<usize> = (0..counted)
            .filter(|&k| fitted[k].is_some() && learner.parts[k].stall >= s.split_patience)
            .collect();
        order.sort_by(|&a, &b| {
            learner.parts[b]
                .loss
                .total_cmp(&learner.parts[a].loss)
                .then(a.cmp(&b))
        });
        let mut next_id = learner.parts.iter().map(|p| p.id).max().unwrap_or(0) + 1;
        let mut splits: Vec<(usize, usize)> = Vec::new();
        let mut count = counted;
        for k in order {
            if count >= s.max_parts {
                break;
            }
            let Some((starts, model, policy)) = &fitted[k] else {
                continue;
            };
            let part = learner.parts[k].s0();
            let with_model = model.as_ref().map(|md| (md, policy));
            if let Some(d) = split_dimension(bench, &part, starts, with_model) {
                splits.push((k, d));
                count += 1;
            }
        }
        if !splits.is_empty() {
            let old = std::mem::take(&mut learner.parts);
            for (k, p) in old.into_iter().enumerate() {
                match splits.iter().find(|(j, _)| *j == k) {
                    Some(&(_, d)) => {
                        let (l, r) = p.s0().bisect(d);
                        for half in [l, r] {
                            learner.parts.push(PartLearner {
                                id: next_id,
                                lower: half.lower.iter().copied().collect(),
                                upper: half.upper.iter().copied().collect(),
                                best_loss: f64::MAX,
                                stall: 0,
                                ..p.clone()
                            });
                            next_id += 1;
                        }
                    }
                    None => learner.parts.push(p),
                }
            }
        }
        let all_safe = learner.parts.iter().all(|p| p.safe.is_some());
        if all_safe {
            let sub = format!("safe/iter-{i:05}");
            std::fs::create_dir_all(dir.path(&sub)).map_err(write_err(dir, &sub))?;
            let mut accuracy = Vec::new();
            for p in &learner.parts {
                let from = p.safe_dir();
                let to = format!("{sub}/part-{:03}", p.id);
                std::fs::create_dir_all(dir.path(&to)).map_err(write_err(dir, &to))?;
                for f in ["policy.json", "model.json", "report.txt"] {
                    std::fs::copy(
                        dir.path(&format!("{from}/{f}")),
                        dir.path(&format!("{to}/{f}")),
                    )
                    .map_err(write_err(dir, &to))?;
                }
                let policy = LinearGaussianPolicy::from_policy(&crate::policy::Policy::load(
                    &dir.path(&format!("{to}/policy.json")),
                )?)
                .map_err(|e| anyhow::anyhow!("{to}/policy.json: {e}"))?;
                let model = Tvlg::load(&dir.path(&format!("{to}/model.json")))?;
                let steps = p
                    .safe
                    .as_ref()
                    .map_or(bench.horizon, |s| time_k(s.scope.time));
                accuracy.push(Some(part_accuracy(
                    bench,
                    &p.s0(),
                    &policy,
                    &model,
                    steps,
                    ACCURACY_ROLLOUTS,
                    mix(mix(config.seed, p.id as u64), 0xacc),
                )?));
            }
            let file = partition_file(bench, &learner.parts, "safe", &accuracy);
            dir.write_json(&format!("{sub}/partition.json"), &file)?;
            let scope = Scope {
                time: combined_time(&learner.parts).unwrap_or(Time::Steps {
                    steps: bench.horizon,
                }),
                model: Model::LearnedParts {
                    coverage: s.coverage,
                    parts: learner.parts.len(),
                },
                actions: Actions::NoiseInModel,
            };
            let (out, states) = accuracy
                .iter()
                .flatten()
                .fold((0, 0), |(a, b), [o, t]| (a + o, b + t));
            dir.write_text(
                &format!("{sub}/report.txt"),
                &format!(
                    "benchmark {} ({} method, seed {}), iteration {i}\n\
                     S0 is split into {} parts (partition.json); the policy of the part the \
                     initial state lies in has abstract safety loss 0 under the TVLG model \
                     fitted from that part's rollouts (part-NNN/report.txt).\n{}.\n\
                     Fresh rollouts ({ACCURACY_ROLLOUTS} per part) outside their part's boxes: \
                     {out} of {states} states ({:.3} %).\n",
                    config.benchmark,
                    config.method.name(),
                    config.seed,
                    learner.parts.len(),
                    verified_line(&scope),
                    100.0 * out as f64 / states.max(1) as f64,
                ),
            )?;
            learner.first_safe_scope.get_or_insert(scope);
            learner.safe_iterations.push(i);
        }
        dir.write_json(
            "partition.json",
            &partition_file(bench, &learner.parts, "", &[]),
        )?;
        if let Some(first) = learner.parts.first() {
            let theta = first.theta.clone();
            policy_file(&policy_of(&theta, n, m), &layout).save(&dir.path("policy.json"))?;
            state.theta = theta;
        }
        state.seconds += started.elapsed().as_secs_f64();
        let row = ProgressRow {
            iteration: i,
            abstract_loss: loss,
            reward,
            parts: counted,
            seconds: state.seconds,
            model: Some(progress),
        };
        state.best_abstract_loss = state.best_abstract_loss.min(loss);
        state.history.push(row.clone());
        state.iteration += 1;
        dir.write_progress(&state.history)?;
        dir.write_json("state.json", &state)?;
        on_iteration(&row);
        if stop.load(Ordering::SeqCst) && !verified(&state) && state.iteration < config.iters {
            plot_run(dir, config, bench, &state);
            return Ok((Outcome::Interrupted, state));
        }
    }
    if !state.done {
        state.done = true;
        let mut sum = summary(config, bench, &state);
        sum.parts = state.learner.unknown().map_or(1, |l| l.parts.len());
        dir.write_json("summary.json", &sum)?;
        dir.write_json("state.json", &state)?;
    }
    plot_run(dir, config, bench, &state);
    let outcome = if verified(&state) {
        Outcome::Verified
    } else {
        Outcome::BudgetUsed
    };
    Ok((outcome, state))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::Vector;

    const LINE: &str = r#"
name = "line"
variables = ["x", "y"]
actions = ["u"]
horizon = 5
s0 = "0 <= x <= 1 && 0 <= y <= 1"
safe = "-5 <= x <= 5"
[dynamics]
A = [[1.0, 0.0], [0.0, 1.0]]
B = [[0.1], [0.0]]
[training]
policy = "linear"
alive = 1.0
[tvlg]
rollouts = 4
max_parts = 4
"#;

    fn bx(lower: [f64; 2], upper: [f64; 2]) -> IntervalBox {
        IntervalBox {
            lower: Vector::from_vec(lower.to_vec()),
            upper: Vector::from_vec(upper.to_vec()),
        }
    }

    #[test]
    fn a_split_needs_starts_on_both_sides_of_the_midpoint() {
        let b = UnknownBenchmark::parse(LINE, "line.toml").unwrap().unwrap();
        assert_eq!(b.settings.max_parts, 4);
        let part = bx([0.0, 0.0], [1.0, 1.0]);
        // x tied to one side (as Thrower's dx within a goal_x half): only y may be split.
        let tied = vec![vec![0.1, 0.2], vec![0.2, 0.9], vec![0.4, 0.6]];
        assert_eq!(split_dimension(&b, &part, &tied, None), Some(1));
        // Both eligible: the widest relative to S0 (x spans all of S0's x, y half of its y).
        let half = bx([0.0, 0.0], [1.0, 0.5]);
        let both = vec![vec![0.1, 0.1], vec![0.9, 0.4]];
        assert_eq!(split_dimension(&b, &half, &both, None), Some(0));
        // No start on the far side of any midpoint: no split.
        let one = vec![vec![0.1, 0.1], vec![0.2, 0.2]];
        assert_eq!(split_dimension(&b, &part, &one, None), None);
        // A start on the midpoint itself is on neither side.
        let mid = vec![vec![0.5, 0.5], vec![0.5, 0.5]];
        assert_eq!(split_dimension(&b, &part, &mid, None), None);
    }

    #[test]
    fn restricted_rollouts_start_in_the_part_uniformly_or_by_rejecting_task_resets() {
        // Natively simulated: uniform in the part.
        let b = UnknownBenchmark::parse(LINE, "line.toml").unwrap().unwrap();
        let part = bx([0.5, 0.0], [1.0, 0.25]);
        let zero =
            crate::policy::Policy::linear(crate::linalg::Matrix::zeros(1, 2), Vector::zeros(1));
        let s = b.restricted(&part).sample(&zero, 200, 7).unwrap();
        let starts: Vec<&[f64]> = (0..200).map(|i| s.batch.state(i, 0)).collect();
        assert!(starts
            .iter()
            .all(|x| (0.5..=1.0).contains(&x[0]) && (0.0..=0.25).contains(&x[1])));
        assert!(starts.iter().any(|x| x[0] < 0.6) && starts.iter().any(|x| x[0] > 0.9));
        // Pusher with gym's reset: the task's resets are drawn again until the object lies in
        // the part (the left half of S0's object x).
        let p = UnknownBenchmark::resolve("pusher").unwrap().unwrap();
        let ox = p.variables.iter().position(|v| v == "obj_x").unwrap();
        let mid = 0.5 * (p.s0.lower[ox] + p.s0.upper[ox]);
        let mut left = p.s0.clone();
        left.upper[ox] = mid;
        let policy = crate::policy::Policy::linear(
            crate::linalg::Matrix::zeros(p.action_dim, p.state_dim),
            Vector::zeros(p.action_dim),
        );
        let mut short = p.restricted(&left);
        short.horizon = 2;
        let s = short.sample(&policy, 20, 3).unwrap();
        for i in 0..20 {
            let x = s.batch.state(i, 0);
            assert!(
                (0..p.state_dim).all(|d| left.lower[d] <= x[d] && x[d] <= left.upper[d]),
                "{x:?}"
            );
        }
        // Unrestricted, the same seed starts on both sides.
        let mut all = p.clone();
        all.horizon = 2;
        let s = all.sample(&policy, 20, 3).unwrap();
        assert!((0..20).any(|i| s.batch.state(i, 0)[ox] > mid));
    }

    #[test]
    fn the_partitions_time_scope_is_the_latest_reach_step() {
        let part = |time| PartLearner {
            id: 0,
            lower: vec![],
            upper: vec![],
            theta: vec![],
            baseline: LinearBaseline::default(),
            prior_gmm: None,
            loss: 0.0,
            best_loss: 0.0,
            stall: 0,
            reward: 0.0,
            safe: Some(PartSafe {
                iteration: 0,
                scope: Scope {
                    time,
                    model: Model::Learned { coverage: 5.0 },
                    actions: Actions::NoiseInModel,
                },
            }),
        };
        let parts = [
            part(Time::ReachAvoid { k: 12 }),
            part(Time::ReachAvoid { k: 30 }),
        ];
        assert_eq!(combined_time(&parts), Some(Time::ReachAvoid { k: 30 }));
        let inductive = [
            part(Time::Inductive { k: 3 }),
            part(Time::Inductive { k: 9 }),
        ];
        assert_eq!(combined_time(&inductive), Some(Time::Inductive { k: 9 }));
        let mut open = parts.clone();
        open[1].safe = None;
        assert_eq!(combined_time(&open), None, "not every part is verified");
    }
}
