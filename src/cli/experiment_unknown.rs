//! `marvel experiment unknown BENCH`: the Marvel loop against the NPG baseline on an
//! unknown-dynamics benchmark with the same seed and budget (paper Fig. 2b for CartPole, Fig. 5e
//! for Hopper): two run directories, the loss and reward curves of both in one PNG each, and a
//! Markdown table with the time split. An existing run directory is resumed, so an interrupted
//! experiment continues where it stopped.

use std::io::Write;
use std::path::PathBuf;

use crate::io::AtomicOutput;
use crate::learn::marvel_loop::{curves, is_loop_dir, load, start, LoopStart, LoopSummary};
use crate::learn::plot::{plot_losses, plot_values};
use crate::learn::run_dir::{Method, RunDir};
use crate::learn::unknown::UnknownBenchmark;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// An unknown-dynamics benchmark: a MuJoCo task (hopper, ...) or a file with a [tvlg] table
    /// (cartpole-unknown).
    pub bench: String,
    /// Iteration budget of each method.
    #[arg(long, value_parser = super::flags::at_least_one, default_value_t = 100)]
    pub iters: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Rollouts per iteration (default: the benchmark's `tvlg.rollouts`).
    #[arg(long, value_parser = super::flags::at_least_two)]
    pub rollouts: Option<usize>,
    /// Coverage n (default: the benchmark's `tvlg.coverage`).
    #[arg(long, value_parser = super::flags::non_negative)]
    pub coverage: Option<f64>,
    /// Keep training Marvel after its first policy with zero loss (the curves then span the
    /// same budget).
    #[arg(long)]
    pub keep_going: bool,
    /// Directory for the two runs, the plots and the table (created if missing).
    #[arg(long)]
    pub out_dir: Option<PathBuf>,
    /// Hide the progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// A loss for the table: `inf` for a model shorter than the horizon (stored as f64::MAX).
fn loss_text(l: f64) -> String {
    if l == f64::MAX || !l.is_finite() {
        "inf".into()
    } else {
        format!("{l:.4e}")
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let bench = UnknownBenchmark::resolve(&args.bench)?.ok_or_else(|| {
        anyhow::anyhow!(
            "{}: not an unknown-dynamics benchmark (a MuJoCo task, or a file with a [tvlg] table)",
            args.bench
        )
    })?;
    let out_dir = args
        .out_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("results/unknown-{}", bench.name)));
    std::fs::create_dir_all(&out_dir)
        .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", out_dir.display()))?;
    let mut summaries = Vec::new();
    for method in [Method::Marvel, Method::Npg] {
        let root = out_dir.join(method.name());
        let dir = if root.join("config.json").is_file() {
            let dir = RunDir::open(&root)?;
            anyhow::ensure!(
                is_loop_dir(&dir),
                "{}: holds a run that is not a Marvel-loop run",
                root.display()
            );
            dir
        } else {
            let mut s = LoopStart::new(method, args.seed, args.iters);
            s.rollouts = args.rollouts;
            s.coverage = args.coverage;
            s.stop_when_safe = args.keep_going.then_some(false);
            start(&bench, &s, &root)?
        };
        super::train_unknown::run_dir(&dir, Some(args.iters), args.quiet)?;
        let (config, state) = load(&dir)?;
        if !state.done {
            println!("interrupted; rerun the same command to continue");
            return Ok(());
        }
        let summary: LoopSummary = dir.read_json("summary.json")?;
        summaries.push((
            summary,
            state.history,
            config.settings.coverage,
            config.settings.rollouts,
        ));
    }
    let (ml, mr) = curves(&summaries[0].1);
    let (nl, nr) = curves(&summaries[1].1);
    let coverage = summaries[0].2;
    plot_losses(
        &out_dir.join("loss.png"),
        &format!(
            "{}: TVLG abstract safety loss (n = {coverage}), seed {}",
            bench.name, args.seed
        ),
        &[("marvel", &ml), ("npg", &nl)],
    )?;
    plot_values(
        &out_dir.join("reward.png"),
        &format!("{}: mean shaped return, seed {}", bench.name, args.seed),
        "mean return of the sampled rollouts",
        &[("marvel", &mr), ("npg", &nr)],
    )?;
    let table_path = out_dir.join("comparison.md");
    let out = AtomicOutput::new(&table_path)?;
    {
        let mut f = std::fs::File::create(out.temp_path())
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", table_path.display()))?;
        let mut text = format!(
            "# {}: Marvel against the NPG baseline (seed {}, budget {} iterations, {} rollouts per iteration)\n\n\
             A zero loss holds {}.\n\n\
             | method | iterations | first zero loss | best loss | final loss | final reward | best reward | unsafe sampled rollouts | seconds | sampling | fitting | verifying | updating |\n\
             |---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
            bench.name,
            args.seed,
            args.iters,
            args.rollouts.unwrap_or(bench.settings.rollouts),
            summaries[0].0.semantics
        );
        for (s, history, _, rollouts) in &summaries {
            // The real environment's verdict on every policy the run sampled.
            let unsafe_rollouts: usize = history.iter().map(|r| r.unsafe_rollouts).sum();
            let sampled: usize = history.len() * rollouts;
            let t =
                s.seconds_sampling + s.seconds_fitting + s.seconds_verifying + s.seconds_updating;
            let pct = |x: f64| if t > 0.0 { 100.0 * x / t } else { 0.0 };
            text.push_str(&format!(
                "| {} | {} | {} | {} | {} | {:.2} | {:.2} | {} of {} | {:.1} | {:.1} % | {:.1} % | {:.1} % | {:.1} % |\n",
                s.method.name(),
                s.iterations,
                s.first_safe.map_or("none".to_string(), |i| i.to_string()),
                loss_text(s.best_abstract_loss),
                loss_text(s.final_abstract_loss),
                s.final_reward,
                s.best_reward,
                unsafe_rollouts,
                sampled,
                s.seconds,
                pct(s.seconds_sampling),
                pct(s.seconds_fitting),
                pct(s.seconds_verifying),
                pct(s.seconds_updating),
            ));
        }
        f.write_all(text.as_bytes())
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", table_path.display()))?;
        print!("{text}");
    }
    out.commit()?;
    println!(
        "wrote {}, {} and {}",
        out_dir.join("loss.png").display(),
        out_dir.join("reward.png").display(),
        table_path.display()
    );
    Ok(())
}
