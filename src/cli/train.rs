//! `marvel train [BENCH] [--method marvel|npg] [--seed S] [--iters N] --out RUN_DIR` and
//! `marvel train --resume RUN_DIR [--iters N]`: train a policy in a run directory (layout in
//! `learn::run_dir`). Without BENCH it trains the embedded default, CartPole. Ctrl-C stops after
//! the current iteration and leaves a directory `--resume` continues from.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

use anyhow::bail;
use indicatif::{ProgressBar, ProgressStyle};

use crate::benchmark::Benchmark;
use crate::learn::cegis::Gradient;
use crate::learn::marvel_loop::{is_loop_dir, LoopStart};
use crate::learn::run_dir::{Method, RunDir, Summary};
use crate::learn::train::{run as run_training, start, Outcome, TrainSettings};
use crate::learn::unknown::UnknownBenchmark;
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
    /// Marvel's CEGIS loop or the NPG baseline.
    #[arg(long, value_enum, default_value_t = Method::Marvel)]
    pub method: Method,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Iteration budget (with --resume: the new budget).
    #[arg(long)]
    pub iters: Option<usize>,
    /// The run directory to create.
    #[arg(long, required_unless_present = "resume")]
    pub out: Option<PathBuf>,
    /// Continue the run in this directory.
    #[arg(long, conflicts_with_all = ["bench", "out"])]
    pub resume: Option<PathBuf>,
    /// How Marvel gets the gradient of the abstract loss.
    #[arg(long, value_enum, default_value_t = GradientArg::WhiteBox)]
    pub gradient: GradientArg,
    /// Random-search directions per iteration (black-box gradient).
    #[arg(long, default_value_t = 8)]
    pub directions: usize,
    /// Random-search perturbation scale ν (black-box gradient).
    #[arg(long, default_value_t = 0.01)]
    pub nu: f64,
    /// Adam learning rate (default: the benchmark's `training.learning_rate`).
    #[arg(long)]
    pub learning_rate: Option<f64>,
    /// Cap on the number of parts of S0 (default: the benchmark's `training.max_parts`).
    #[arg(long)]
    pub max_parts: Option<usize>,
    /// Iterations without 1 % improvement before the partition is refined (default: the
    /// benchmark's `training.patience`).
    #[arg(long)]
    pub patience: Option<usize>,
    /// Tightening δ of the training specification (default: the benchmark's `training.margin`).
    #[arg(long)]
    pub margin: Option<f64>,
    /// Make every K-th Marvel iteration an NPG reward step.
    #[arg(long)]
    pub npg_every: Option<usize>,
    /// NPG's normalized step size δ (KL budget per step).
    #[arg(long)]
    pub npg_step_size: Option<f64>,
    /// NPG episodes per iteration.
    #[arg(long)]
    pub npg_episodes: Option<usize>,
    /// Abstract domain for MLP policies.
    #[arg(long, value_enum, default_value_t = DomainArg::Deeppoly)]
    pub domain: DomainArg,
    /// Hide the progress bar.
    #[arg(long)]
    pub quiet: bool,
    /// Unknown-dynamics benchmarks: the coverage n of the TVLG boxes (default: the
    /// benchmark's `tvlg.coverage`, 5).
    #[arg(long)]
    pub coverage: Option<f64>,
    /// Unknown-dynamics benchmarks: rollouts per iteration (default: `tvlg.rollouts`, 50).
    #[arg(long)]
    pub rollouts: Option<usize>,
    /// Unknown-dynamics benchmarks: keep training after the first policy with zero loss.
    #[arg(long)]
    pub keep_going: bool,
}

/// The Ctrl-C flag, installed once per process.
pub fn interrupt_flag() -> Arc<AtomicBool> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        let f = flag.clone();
        // Without a handler (e.g. one is already installed) Ctrl-C kills the process, which the
        // atomic writes also survive.
        let _ = ctrlc::set_handler(move || f.store(true, Ordering::SeqCst));
        flag
    })
    .clone()
}

/// The checks `train` makes of its arguments before it creates anything: the benchmark resolves
/// and the numbers are in range. `marvel sweep plan` runs them on every cell.
pub fn check_args(args: &Args) -> anyhow::Result<()> {
    if args.resume.is_some() {
        return Ok(());
    }
    let name = args.bench.as_deref().unwrap_or(DEFAULT_BENCHMARK);
    if UnknownBenchmark::resolve(name)?.is_some() {
        return Ok(());
    }
    let bench = Benchmark::resolve(name)?;
    crate::learn::unknown::check_uniform_width(
        &crate::verify::s0_box(&bench),
        &bench.variables,
        name,
    )?;
    check_known_flags(args)
}

fn check_known_flags(args: &Args) -> anyhow::Result<()> {
    if args.directions == 0 || args.nu.is_nan() || args.nu <= 0.0 {
        bail!("--directions must be at least 1 and --nu positive");
    }
    if let Some(d) = args.npg_step_size {
        if d.is_nan() || d <= 0.0 {
            bail!("--npg-step-size must be positive");
        }
    }
    if args.npg_episodes == Some(0) {
        bail!("--npg-episodes must be at least 1");
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // Unknown dynamics (a MuJoCo task, or a file with a [tvlg] table): the Marvel loop of Fig. 3.
    if let Some(dir) = &args.resume {
        let dir = RunDir::open(dir)?;
        if is_loop_dir(&dir) {
            return super::train_unknown::run_dir(&dir, args.iters, args.quiet);
        }
    } else if let Some(out) = &args.out {
        let name = args.bench.as_deref().unwrap_or(DEFAULT_BENCHMARK);
        if let Some(bench) = UnknownBenchmark::resolve(name)? {
            let mut s = LoopStart::new(args.method, args.seed, args.iters.unwrap_or(200));
            s.coverage = args.coverage;
            s.rollouts = args.rollouts;
            s.stop_when_safe = args.keep_going.then_some(false);
            return super::train_unknown::start_and_run(&bench, &s, out, args.quiet);
        }
    }
    let (dir, iters) = match (&args.resume, &args.out) {
        (Some(dir), _) => (RunDir::open(dir)?, args.iters),
        (None, Some(out)) => {
            let name = args.bench.as_deref().unwrap_or(DEFAULT_BENCHMARK);
            let bench = Benchmark::resolve(name)?;
            crate::learn::unknown::check_uniform_width(
                &crate::verify::s0_box(&bench),
                &bench.variables,
                name,
            )?;
            check_known_flags(&args)?;
            let mut s = TrainSettings::new(args.method, args.seed, args.iters.unwrap_or(2000));
            s.gradient = match args.gradient {
                GradientArg::WhiteBox => Gradient::WhiteBox,
                GradientArg::BlackBox => Gradient::BlackBox {
                    directions: args.directions,
                    nu: args.nu,
                },
            };
            s.learning_rate = args.learning_rate;
            s.max_parts = args.max_parts;
            s.patience = args.patience;
            s.npg_every = args.npg_every;
            s.margin = args.margin;
            if let Some(d) = args.npg_step_size {
                s.npg.step_size = d;
            }
            if let Some(n) = args.npg_episodes {
                s.npg.episodes = n;
            }
            s.domain = match args.domain {
                DomainArg::Deeppoly => PolicyDomain::DeepPoly,
                DomainArg::Deepz => PolicyDomain::DeepZ,
            };
            (start(&bench, &s, out)?, None)
        }
        (None, None) => bail!("give --out RUN_DIR for a new run or --resume RUN_DIR"),
    };
    let stop = interrupt_flag();
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new_spinner()
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} {prefix} iteration {pos} {msg} [{elapsed}]")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    bar.set_prefix(dir.root.display().to_string());
    let (outcome, state) = run_training(&dir, iters, &stop, &mut |row| {
        bar.set_position(row.iteration as u64 + 1);
        bar.set_message(format!(
            "loss {:.4e} parts {} reward {:.2}",
            row.abstract_loss, row.parts, row.reward
        ));
    })?;
    bar.finish_and_clear();
    match outcome {
        Outcome::Interrupted => {
            println!(
                "interrupted after {} iterations; continue with: marvel train --resume {}",
                state.iteration,
                dir.root.display()
            );
            return Ok(());
        }
        Outcome::Verified | Outcome::BudgetUsed => {}
    }
    let summary: Summary = dir.read_json("summary.json")?;
    print_summary(&summary, &dir);
    Ok(())
}

fn print_summary(s: &Summary, dir: &RunDir) {
    let name = s.benchmark_label.as_deref().unwrap_or(&s.benchmark);
    if s.verified {
        let scope = s.scope.as_ref().map_or_else(
            || "VERIFIED (scope not recorded by the marvel that wrote this run)".to_string(),
            verified_line,
        );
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
