//! `marvel train BENCH` when BENCH is an unknown-dynamics benchmark (a MuJoCo task, or a file
//! with a `[tvlg]` table): the Marvel loop of Fig. 3 or its NPG baseline in a run directory
//! (`learn::marvel_loop`), with a progress line, Ctrl-C safety and `--resume`.

use std::path::Path;

use indicatif::{ProgressBar, ProgressStyle};

use crate::learn::marvel_loop::{load, run, start, LoopStart, LoopSummary};
use crate::learn::run_dir::RunDir;
use crate::learn::train::Outcome;
use crate::learn::unknown::UnknownBenchmark;

/// Starts a new run of `bench` in `out` and runs it.
pub fn start_and_run(
    bench: &UnknownBenchmark,
    settings: &LoopStart,
    out: &Path,
    quiet: bool,
) -> anyhow::Result<super::Status> {
    let dir = start(bench, settings, out)?;
    run_dir(&dir, None, quiet)
}

/// Continues the run in `dir` (with a new budget `iters`).
pub fn run_dir(dir: &RunDir, iters: Option<usize>, quiet: bool) -> anyhow::Result<super::Status> {
    let (config, _) = load(dir)?;
    let stop = super::train::interrupt_flag();
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new_spinner()
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} {prefix} iteration {pos} {msg} [{elapsed}]")
            .unwrap_or_else(|_| ProgressStyle::default_spinner()),
    );
    bar.set_prefix(format!("{} ({})", dir.root.display(), config.method.name()));
    let (outcome, state) = run(dir, iters, stop, &mut |row| {
        bar.set_position(row.iteration as u64 + 1);
        bar.set_message(format!(
            "loss {:.4e} reward {:.2} (sample {:.2} s, fit {:.2} s, verify {:.3} s, update {:.3} s)",
            row.abstract_loss, row.reward, row.sampling, row.fitting, row.verifying, row.updating
        ));
    })?;
    bar.finish_and_clear();
    if outcome == Outcome::Interrupted {
        return Ok(super::print_interrupted(dir, state.iteration));
    }
    let summary: LoopSummary = dir.read_json("summary.json")?;
    print_summary(&summary, dir);
    Ok(if summary.first_safe.is_some() {
        super::Status::Done
    } else {
        super::Status::NotVerified
    })
}

/// The summary in a few lines.
pub fn print_summary(s: &LoopSummary, dir: &RunDir) {
    let head = format!("{} ({}, seed {})", s.benchmark, s.method.name(), s.seed);
    match s.first_safe {
        Some(i) => println!(
            "{head}: zero abstract loss at iteration {i} (safe policy in {}): {}",
            dir.path(&format!("safe/iter-{i:05}")).display(),
            s.first_safe_scope.as_ref().map_or_else(
                || format!("it holds {}", s.semantics),
                crate::verify::scope::verified_line
            )
        ),
        None => println!(
            "{head}: no zero abstract loss in {} iterations; best loss {:.4e}, final {:.4e}",
            s.iterations, s.best_abstract_loss, s.final_abstract_loss
        ),
    }
    let total = s.seconds_sampling + s.seconds_fitting + s.seconds_verifying + s.seconds_updating;
    let pct = |x: f64| if total > 0.0 { 100.0 * x / total } else { 0.0 };
    println!(
        "{} iterations, {:.1} s: sampling {:.1} %, fitting {:.1} %, verifying {:.1} %, updating {:.1} %; reward final {:.2}, best {:.2}",
        s.iterations,
        s.seconds,
        pct(s.seconds_sampling),
        pct(s.seconds_fitting),
        pct(s.seconds_verifying),
        pct(s.seconds_updating),
        s.final_reward,
        s.best_reward
    );
}
