//! `marvel train [BENCH] [--method marvel|npg] [--seed S] [--iters N] --out RUN_DIR` and
//! `marvel train --resume RUN_DIR [--iters N]`: train a policy in a run directory (layout in
//! `learn::run_dir`). Without BENCH it trains the embedded default,
//! CartPole. A known-dynamics benchmark runs Marvel's CEGIS loop or NPG (`learn::train`); an
//! unknown-dynamics one (a MuJoCo task, or a file with a `[tvlg]` table) the Marvel loop of
//! Fig. 3 or its NPG baseline (`learn::marvel_loop`). This module parses, calls and prints.
//! Ctrl-C stops after the current iteration and leaves a directory `--resume` continues from.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use anyhow::bail;

use super::Status;
use crate::jobs::train as job;
use crate::learn::cegis::Gradient;
use crate::learn::marvel_loop;
use crate::learn::run_dir::{Method, ModelSummary, ProgressRow, RunDir, TrainSummary};
use crate::learn::train::{Outcome, RouteSettings, TrainSettings};
use crate::learn::unknown::{TrainBenchmark, UnknownBenchmark};
use crate::policy::PolicyDomain;
use crate::verify::scope::verified_line;

/// The benchmark `marvel train` trains when none is named.
pub const DEFAULT_BENCHMARK: &str = "cartpole";

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum GradientArg {
    /// Reverse mode through the abstract transformers.
    WhiteBox,
    /// Two-sided random search (Sec. 4.1.3).
    BlackBox,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DomainArg {
    Deeppoly,
    Deepz,
}

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Benchmark file (TOML) or embedded benchmark name (see `marvel benchmarks`); default
    /// cartpole.
    pub bench: Option<String>,
    /// Marvel's CEGIS loop or the NPG baseline (default: marvel).
    #[arg(long, value_enum)]
    pub method: Option<Method>,
    /// Seed of every random choice of the run (default 0).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Iteration budget (with --resume: the new budget).
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub iters: Option<usize>,
    /// The run directory to create.
    #[arg(long, required_unless_present = "resume")]
    pub out: Option<PathBuf>,
    /// Continue the run in this directory.
    #[arg(long, conflicts_with_all = ["bench", "out", "policy"])]
    pub resume: Option<PathBuf>,
    /// Start from this policy file (marvel's JSON or ONNX) instead of `--init`: of the
    /// benchmark's policy class and shape (unknown dynamics: a linear policy, the mean gain).
    #[arg(long, conflicts_with = "init")]
    pub policy: Option<PathBuf>,
    /// How Marvel gets the gradient of the abstract loss (default: white-box).
    #[arg(long, value_enum)]
    pub gradient: Option<GradientArg>,
    /// Random-search directions per iteration (black-box gradient; default 8).
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub directions: Option<usize>,
    /// Random-search perturbation scale ν (black-box gradient; default 0.01).
    #[arg(long, value_parser = super::flags::positive)]
    pub nu: Option<f64>,
    /// Adam learning rate (default: the benchmark's `training.learning_rate`).
    #[arg(long, value_parser = super::flags::positive)]
    pub learning_rate: Option<f64>,
    /// Cap on the number of parts of S0 (default: the benchmark's `training.max_parts`).
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub max_parts: Option<usize>,
    /// Iterations without 1 % improvement before the partition is refined (default: the
    /// benchmark's `training.patience`).
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub patience: Option<usize>,
    /// Tightening δ of the training specification (default: the benchmark's `training.margin`).
    #[arg(long, value_parser = super::flags::non_negative)]
    pub margin: Option<f64>,
    /// Make every K-th Marvel iteration an NPG reward step.
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub npg_every: Option<usize>,
    /// NPG's normalized step size δ (KL budget per step).
    #[arg(long, value_parser = super::flags::positive)]
    pub npg_step_size: Option<f64>,
    /// NPG episodes per iteration.
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub npg_episodes: Option<usize>,
    /// The NPG baseline: verify its mean policy every N-th iteration and at the last (default 1).
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub npg_verify_every: Option<usize>,
    /// Where the policy starts (default: the benchmark's `training.init`).
    #[arg(long, value_enum)]
    pub init: Option<crate::learn::training::PolicyInit>,
    /// Abstract domain for MLP policies (default: deeppoly).
    #[arg(long, value_enum)]
    pub domain: Option<DomainArg>,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Unknown-dynamics benchmarks: the coverage n of the TVLG boxes (default: the
    /// benchmark's `tvlg.coverage`, 5).
    #[arg(long, value_parser = super::flags::non_negative)]
    pub coverage: Option<f64>,
    /// Unknown-dynamics benchmarks: rollouts per iteration (default: `tvlg.rollouts`, 50).
    #[arg(long, value_parser = super::flags::at_least_two)]
    pub rollouts: Option<usize>,
    /// Unknown-dynamics benchmarks: keep training after the first policy with zero loss.
    #[arg(long)]
    pub keep_going: bool,
}

impl Args {
    /// The flags given that only a known-dynamics benchmark takes.
    fn known_dynamics_flags(&self) -> Vec<&'static str> {
        let given = [
            ("--gradient", self.gradient.is_some()),
            ("--directions", self.directions.is_some()),
            ("--nu", self.nu.is_some()),
            ("--learning-rate", self.learning_rate.is_some()),
            ("--max-parts", self.max_parts.is_some()),
            ("--patience", self.patience.is_some()),
            ("--margin", self.margin.is_some()),
            ("--npg-every", self.npg_every.is_some()),
            ("--npg-step-size", self.npg_step_size.is_some()),
            ("--npg-episodes", self.npg_episodes.is_some()),
            ("--npg-verify-every", self.npg_verify_every.is_some()),
            ("--domain", self.domain.is_some()),
            ("--init", self.init.is_some()),
        ];
        given.iter().filter(|g| g.1).map(|g| g.0).collect()
    }

    /// The flags given that only an unknown-dynamics benchmark takes.
    fn unknown_dynamics_flags(&self) -> Vec<&'static str> {
        let given = [
            ("--coverage", self.coverage.is_some()),
            ("--rollouts", self.rollouts.is_some()),
            ("--keep-going", self.keep_going),
        ];
        given.iter().filter(|g| g.1).map(|g| g.0).collect()
    }

    /// Refuses flags that do not apply: with `--resume` every setting is the run's own (only
    /// `--iters` and `--quiet` apply); otherwise the flags of the other kind of benchmark.
    fn check_applicable(&self, unknown_dynamics: bool, bench: &str) -> anyhow::Result<()> {
        let (wrong, why) = if self.resume.is_some() {
            let mut all = self.known_dynamics_flags();
            if self.method.is_some() {
                all.push("--method");
            }
            if self.seed.is_some() {
                all.push("--seed");
            }
            all.extend(self.unknown_dynamics_flags());
            (
                all,
                "a resumed run keeps the settings it was started with".to_string(),
            )
        } else if unknown_dynamics {
            (
                self.known_dynamics_flags(),
                format!("{bench} has unknown dynamics (TVLG models), and these set the known-dynamics learner"),
            )
        } else {
            (
                self.unknown_dynamics_flags(),
                format!("{bench} has known dynamics, and these set the unknown-dynamics loop"),
            )
        };
        match wrong.as_slice() {
            [] => Ok(()),
            [one] => bail!("{one} does not apply here: {why}"),
            many => bail!("{} do not apply here: {why}", many.join(", ")),
        }
    }
}

/// The checks `train` makes of its arguments before it creates anything: the benchmark resolves,
/// its S0 has a finite width, and every flag given applies to it. `marvel sweep plan` runs them
/// on every cell (the numbers themselves are checked as clap parses them).
pub fn check_args(args: &Args) -> anyhow::Result<()> {
    if args.resume.is_some() {
        return args.check_applicable(false, "");
    }
    let name = args.bench.as_deref().unwrap_or(DEFAULT_BENCHMARK);
    let train_bench = UnknownBenchmark::resolve_any(name)?;
    if let Some(policy) = &args.policy {
        crate::learn::start_policy::check(policy, &train_bench)?;
    }
    let bench = match train_bench {
        TrainBenchmark::Unknown(_) => return args.check_applicable(true, name),
        TrainBenchmark::Known(b) => b,
    };
    args.check_applicable(false, name)?;
    crate::learn::unknown::check_uniform_width(
        &crate::verify::s0_box(&bench),
        &bench.variables,
        name,
    )?;
    if args.gradient != Some(GradientArg::BlackBox)
        && (args.directions.is_some() || args.nu.is_some())
    {
        bail!("--directions and --nu set the black-box gradient: give --gradient black-box");
    }
    Ok(())
}

/// The flag SIGINT, SIGTERM and SIGHUP set (see [`super::signals`]).
pub fn interrupt_flag() -> &'static AtomicBool {
    super::signals::stop_flag()
}

/// The settings of a new run of `bench` from the flags (checked by [`check_args`] first).
fn settings_of(args: &Args, bench: &TrainBenchmark) -> anyhow::Result<TrainSettings> {
    let mut s = TrainSettings::for_benchmark(
        bench,
        args.method.unwrap_or(Method::Marvel),
        args.seed.unwrap_or(0),
        args.iters,
    );
    s.policy = args.policy.clone();
    match &mut s.route {
        RouteSettings::Unknown(u) => {
            u.coverage = args.coverage;
            u.rollouts = args.rollouts;
            u.stop_when_safe = args.keep_going.then_some(false);
        }
        RouteSettings::Known(k) => {
            k.gradient = match args.gradient.unwrap_or(GradientArg::WhiteBox) {
                GradientArg::WhiteBox => {
                    if args.directions.is_some() || args.nu.is_some() {
                        bail!("--directions and --nu set the black-box gradient: give --gradient black-box");
                    }
                    Gradient::WhiteBox
                }
                GradientArg::BlackBox => Gradient::BlackBox {
                    directions: args.directions.unwrap_or(8),
                    nu: args.nu.unwrap_or(0.01),
                },
            };
            k.learning_rate = args.learning_rate;
            k.max_parts = args.max_parts;
            k.patience = args.patience;
            k.npg_every = args.npg_every;
            k.margin = args.margin;
            k.init = args.init;
            if let Some(d) = args.npg_step_size {
                k.npg.step_size = d;
            }
            if let Some(n) = args.npg_episodes {
                k.npg.episodes = n;
            }
            if let Some(n) = args.npg_verify_every {
                k.npg.verify_every = n;
            }
            k.domain = match args.domain.unwrap_or(DomainArg::Deeppoly) {
                DomainArg::Deeppoly => PolicyDomain::DeepPoly,
                DomainArg::Deepz => PolicyDomain::DeepZ,
            };
        }
    }
    Ok(s)
}

pub fn run(args: Args) -> anyhow::Result<Status> {
    let (dir, iters) = match (&args.resume, &args.out) {
        (Some(dir), _) => {
            args.check_applicable(false, "")?;
            (RunDir::open(dir)?, args.iters)
        }
        (None, Some(out)) => {
            let name = args.bench.as_deref().unwrap_or(DEFAULT_BENCHMARK);
            // The file is read and parsed once, whichever its dynamics.
            let bench = job::resolve(name)?;
            match &bench {
                TrainBenchmark::Unknown(_) => args.check_applicable(true, name)?,
                TrainBenchmark::Known(b) => {
                    args.check_applicable(false, name)?;
                    crate::learn::unknown::check_uniform_width(
                        &crate::verify::s0_box(b),
                        &b.variables,
                        name,
                    )?;
                }
            }
            let settings = settings_of(&args, &bench)?;
            (job::start(&bench, &settings, out)?, None)
        }
        (None, None) => bail!("give --out RUN_DIR for a new run or --resume RUN_DIR"),
    };
    if dir.read_config()?.is_unknown() {
        return run_loop(&dir, iters, args.quiet);
    }
    let stop = interrupt_flag();
    let bar = crate::progress::iteration_spinner(args.quiet, "training");
    bar.set_prefix(dir.root.display().to_string());
    let (outcome, iteration) = job::run(&dir, iters, stop, !args.quiet, &mut |row| {
        bar.set_position(row.iteration as u64 + 1);
        bar.set_message(format!(
            "loss {:.4e} parts {} reward {:.2}",
            row.abstract_loss, row.parts, row.reward
        ));
    })?;
    bar.finish_and_clear();
    match outcome {
        Outcome::Interrupted => return Ok(super::print_interrupted(&dir, iteration)),
        Outcome::Verified | Outcome::BudgetUsed => {}
    }
    let summary = dir.read_summary()?;
    print_summary(&summary, &dir);
    Ok(if summary.verified {
        Status::Done
    } else {
        Status::NotVerified
    })
}

fn print_summary(s: &TrainSummary, dir: &RunDir) {
    let name = s.benchmark_label.as_deref().unwrap_or(&s.benchmark);
    if s.verified {
        let scope = s
            .scope
            .as_ref()
            .map_or_else(|| "VERIFIED".to_string(), verified_line);
        println!(
            "{} ({}, seed {}): {scope}; after {} iterations, {} parts, {:.2} s; certificate {} ({}); sampling check: {} violations in {} rollouts",
            name,
            s.method.name(),
            s.seed,
            s.iterations,
            s.parts,
            s.seconds,
            dir.path("certificate.json").display(),
            if s.certificate_confirmed { "re-checked: confirmed" } else { "re-check FAILED" },
            s.sample_violations,
            s.sampled
        );
    } else {
        println!(
            "{} ({}, seed {}): not verified after {} iterations; best abstract loss {}, reward {:.2}, {:.2} s",
            name,
            s.method.name(),
            s.seed,
            s.iterations,
            // A run history records an infinite loss (no finite bound) as f64::MAX.
            if s.best_abstract_loss < f64::MAX {
                format!("{:.4}", s.best_abstract_loss)
            } else {
                "inf (no finite bound at any iteration)".to_string()
            },
            s.final_reward,
            s.seconds
        );
    }
}

/// Continues the run in `dir` (with a new budget `iters`).
fn run_loop(dir: &RunDir, iters: Option<usize>, quiet: bool) -> anyhow::Result<Status> {
    let (config, _) = marvel_loop::load(dir)?;
    let stop = interrupt_flag();
    let bar = crate::progress::iteration_spinner(quiet, "training");
    bar.set_prefix(format!("{} ({})", dir.root.display(), config.method.name()));
    let (outcome, iteration) = job::run(dir, iters, stop, !quiet, &mut |row: &ProgressRow| {
        bar.set_position(row.iteration as u64 + 1);
        let m = row.model.unwrap_or_default();
        bar.set_message(format!(
            "loss {:.4e} reward {:.2} (sample {:.2} s, fit {:.2} s, verify {:.3} s, update {:.3} s)",
            row.abstract_loss, row.reward, m.sampling, m.fitting, m.verifying, m.updating
        ));
    })?;
    bar.finish_and_clear();
    if outcome == Outcome::Interrupted {
        return Ok(super::print_interrupted(dir, iteration));
    }
    let summary = dir.read_summary()?;
    let Some(model) = &summary.model else {
        bail!(
            "{}: expected the `model` part of an unknown-dynamics run",
            dir.path("summary.json").display()
        );
    };
    print_loop_summary(&summary, model, dir);
    Ok(if model.first_safe.is_some() {
        Status::Done
    } else {
        Status::NotVerified
    })
}

/// A Marvel-loop run's summary in a few lines.
fn print_loop_summary(s: &TrainSummary, m: &ModelSummary, dir: &RunDir) {
    let head = format!("{} ({}, seed {})", s.benchmark, s.method.name(), s.seed);
    match m.first_safe {
        Some(i) => println!(
            "{head}: zero abstract loss at iteration {i} (safe policy in {}): {}",
            dir.path(&format!("safe/iter-{i:05}")).display(),
            s.scope.as_ref().map_or_else(
                || format!("it holds {}", m.semantics),
                crate::verify::scope::verified_line
            )
        ),
        None => println!(
            "{head}: no zero abstract loss in {} iterations; best loss {:.4e}, final {:.4e}",
            s.iterations, s.best_abstract_loss, m.final_abstract_loss
        ),
    }
    let total = m.seconds_sampling + m.seconds_fitting + m.seconds_verifying + m.seconds_updating;
    let pct = |x: f64| if total > 0.0 { 100.0 * x / total } else { 0.0 };
    println!(
        "{} iterations, {:.1} s: sampling {:.1} %, fitting {:.1} %, verifying {:.1} %, updating {:.1} %; reward final {:.2}, best {:.2}",
        s.iterations,
        s.seconds,
        pct(m.seconds_sampling),
        pct(m.seconds_fitting),
        pct(m.seconds_verifying),
        pct(m.seconds_updating),
        s.final_reward,
        m.best_reward
    );
}
