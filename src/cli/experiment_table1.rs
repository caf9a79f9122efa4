//! `marvel experiment table1 [--seeds K] [--out DIR]`: the paper's Table 1 (and the ACC row of
//! Sec. 5.1) with our numbers beside the paper's.
//!
//! For every benchmark and seed it trains Marvel and the NPG baseline, each in its own run
//! directory under `DIR/runs/<bench>/<method>-s<seed>` (a finished run is reused and an
//! interrupted one resumed, so the command can be re-run after Ctrl-C), in parallel across runs.
//! It writes `DIR/table1.md`, `DIR/table1.csv` and `DIR/plots/<bench>.png` (abstract loss per
//! iteration, Marvel against the baseline, seed 0). Medians are over the seeds; "iterations"
//! counts gradient steps until the abstract loss is 0.

use std::path::{Path, PathBuf};

use anyhow::bail;
use rayon::prelude::*;

use crate::benchmark::Benchmark;
use crate::cli::train::interrupt_flag;
use crate::learn::plot::plot_losses;
use crate::learn::run_dir::{write_atomic, Method, RunDir, RunState, Summary};
use crate::learn::train::{load, run as run_training, start, Outcome, TrainSettings};

/// A row of the paper's Table 1: benchmark, marvel name, paper dims, baseline AbsLoss, K, Iters.
pub struct PaperRow {
    pub paper_name: &'static str,
    pub bench: &'static str,
    pub dims: usize,
    pub abs_loss: Option<f64>,
    pub k: Option<usize>,
    pub iters: usize,
}

/// The paper's published numbers (Table 1; ACC from Sec. 5.1, Fig. 4).
pub const PAPER: &[PaperRow] = &[
    PaperRow {
        paper_name: "MagneticSup",
        bench: "magnetic-sup",
        dims: 2,
        abs_loss: Some(33.78),
        k: Some(1),
        iters: 352,
    },
    PaperRow {
        paper_name: "Pendulum",
        bench: "lin-pendulum",
        dims: 2,
        abs_loss: Some(2.03),
        k: Some(3),
        iters: 400,
    },
    PaperRow {
        paper_name: "Satellite",
        bench: "satellite",
        dims: 2,
        abs_loss: Some(6.17),
        k: Some(3),
        iters: 224,
    },
    PaperRow {
        paper_name: "Helicopter",
        bench: "helicopter",
        dims: 3,
        abs_loss: Some(0.43),
        k: Some(3),
        iters: 574,
    },
    PaperRow {
        paper_name: "MagneticPtr",
        bench: "magnetic-ptr",
        dims: 3,
        abs_loss: Some(0.47),
        k: Some(9),
        iters: 859,
    },
    PaperRow {
        paper_name: "InverPendulum",
        bench: "inver-pendulum",
        dims: 4,
        abs_loss: Some(0.31),
        k: Some(3),
        iters: 1738,
    },
    PaperRow {
        paper_name: "4CarPlatoon",
        bench: "car-platoon-4",
        dims: 8,
        abs_loss: Some(1.33),
        k: Some(10),
        iters: 121,
    },
    PaperRow {
        paper_name: "ACC",
        bench: "acc",
        dims: 6,
        abs_loss: None,
        k: None,
        iters: 63,
    },
];

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Seeds per benchmark and method (0 .. K-1).
    #[arg(long, value_parser = super::flags::seed_count, default_value_t = 1)]
    pub seeds: u64,
    /// Output directory.
    #[arg(long, default_value = "experiments/table1")]
    pub out: PathBuf,
    /// Iteration budget of Marvel.
    #[arg(long, value_parser = super::flags::at_least_one, default_value_t = 3000)]
    pub iters: usize,
    /// Iterations of the NPG baseline.
    #[arg(long, value_parser = super::flags::at_least_one, default_value_t = 300)]
    pub npg_iters: usize,
    /// Only these benchmarks (marvel names, comma-separated).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
}

struct Job {
    bench: &'static str,
    method: Method,
    seed: u64,
    iters: usize,
}

fn run_one(out: &Path, job: &Job) -> anyhow::Result<(Summary, RunState)> {
    let dir_path =
        out.join("runs")
            .join(job.bench)
            .join(format!("{}-s{}", job.method.name(), job.seed));
    let dir = if dir_path.join("config.json").is_file() {
        RunDir::open(&dir_path)?
    } else {
        let bench = Benchmark::resolve(job.bench)?;
        start(
            &bench,
            &TrainSettings::new(job.method, job.seed, job.iters),
            &dir_path,
        )?
    };
    let (_, state) = load(&dir)?;
    if !state.done {
        let (outcome, _) = run_training(&dir, Some(job.iters), interrupt_flag(), &mut |_| {})?;
        if outcome == Outcome::Interrupted {
            return Err(crate::cli::Interrupted::now("re-run the same command to continue").into());
        }
    }
    let (_, state) = load(&dir)?;
    Ok((dir.read_json("summary.json")?, state))
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// `-` for no value; `inf` for a failed abstraction (recorded as `f64::MAX` in the run files).
fn fmt_opt(x: Option<f64>, digits: usize) -> String {
    match x {
        None => "-".to_string(),
        Some(v) if v >= f64::MAX => "inf".to_string(),
        Some(v) => format!("{v:.digits$}"),
    }
}

/// Runs the Table 1 experiment.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.seeds == 0 {
        bail!("--seeds must be at least 1");
    }
    let rows: Vec<&PaperRow> = PAPER
        .iter()
        .filter(|r| args.only.is_empty() || args.only.iter().any(|o| o == r.bench))
        .collect();
    if rows.is_empty() {
        bail!(
            "--only names no Table 1 benchmark (known: {})",
            PAPER.iter().map(|r| r.bench).collect::<Vec<_>>().join(", ")
        );
    }
    std::fs::create_dir_all(args.out.join("plots"))?;
    let mut jobs = Vec::new();
    for r in &rows {
        for seed in 0..args.seeds {
            jobs.push(Job {
                bench: r.bench,
                method: Method::Marvel,
                seed,
                iters: args.iters,
            });
            jobs.push(Job {
                bench: r.bench,
                method: Method::Npg,
                seed,
                iters: args.npg_iters,
            });
        }
    }
    eprintln!(
        "running {} training runs under {}",
        jobs.len(),
        args.out.display()
    );
    let results: Vec<anyhow::Result<(Summary, RunState)>> =
        jobs.par_iter().map(|j| run_one(&args.out, j)).collect();
    let mut done = Vec::new();
    for (j, r) in jobs.iter().zip(results) {
        match r {
            Ok(x) => done.push((j, x)),
            Err(e) => bail!("{} ({}, seed {}): {e:#}", j.bench, j.method.name(), j.seed),
        }
    }
    let mut md = String::from(
        "| Benchmark | Dim | Baseline AbsLoss (ours / paper) | Baseline final AbsLoss | K (ours / paper) | Iters (ours / paper) | Verified | Seconds to verify | Reward Marvel / NPG | Certificate | Sampling violations |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut csv = String::from(
        "benchmark,marvel_name,dims,paper_dims,npg_best_abs_loss,paper_abs_loss,npg_final_abs_loss,k,paper_k,iters,paper_iters,verified_seeds,seeds,median_seconds,marvel_reward,npg_reward,certificates_confirmed,sampled,sample_violations\n",
    );
    for r in &rows {
        let of = |m: Method| -> Vec<&(Summary, RunState)> {
            done.iter()
                .filter(|(j, _)| j.bench == r.bench && j.method == m)
                .map(|(_, x)| x)
                .collect()
        };
        let marvel = of(Method::Marvel);
        let npg = of(Method::Npg);
        let verified: Vec<&&(Summary, RunState)> =
            marvel.iter().filter(|(s, _)| s.verified).collect();
        let iters = median(verified.iter().map(|(s, _)| s.iterations as f64).collect());
        let secs = median(verified.iter().map(|(s, _)| s.seconds).collect());
        let k = median(
            verified
                .iter()
                .filter_map(|(s, _)| s.k.map(|k| k as f64))
                .collect(),
        );
        let npg_loss = median(npg.iter().map(|(s, _)| s.best_abstract_loss).collect());
        // Where the baseline ends: its best may be its start (the same policy Marvel starts from).
        let npg_final = median(
            npg.iter()
                .filter_map(|(_, st)| st.history.last().map(|h| h.abstract_loss))
                .collect(),
        );
        let marvel_reward = median(marvel.iter().map(|(s, _)| s.final_reward).collect());
        let npg_reward = median(npg.iter().map(|(s, _)| s.final_reward).collect());
        let confirmed = verified
            .iter()
            .filter(|(s, _)| s.certificate_confirmed)
            .count();
        let sampled: usize = verified.iter().map(|(s, _)| s.sampled).sum();
        let violations: usize = verified.iter().map(|(s, _)| s.sample_violations).sum();
        let dims = marvel.first().map_or(0, |(s, _)| s.dims);
        md.push_str(&format!(
            "| {} (`{}`) | {} | {} / {} | {} | {} / {} | {} / {} | {}/{} | {} | {} / {} | {}/{} confirmed | {} in {} |\n",
            r.paper_name,
            r.bench,
            dims,
            fmt_opt(npg_loss, 2),
            fmt_opt(r.abs_loss, 2),
            fmt_opt(npg_final, 2),
            fmt_opt(k, 0),
            r.k.map_or("-".into(), |k| k.to_string()),
            fmt_opt(iters, 0),
            r.iters,
            verified.len(),
            marvel.len(),
            fmt_opt(secs, 2),
            fmt_opt(marvel_reward, 1),
            fmt_opt(npg_reward, 1),
            confirmed,
            verified.len(),
            violations,
            sampled
        ));
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            r.paper_name,
            r.bench,
            dims,
            r.dims,
            fmt_opt(npg_loss, 6),
            fmt_opt(r.abs_loss, 2),
            fmt_opt(npg_final, 6),
            fmt_opt(k, 1),
            r.k.map_or("-".into(), |k| k.to_string()),
            fmt_opt(iters, 1),
            r.iters,
            verified.len(),
            marvel.len(),
            fmt_opt(secs, 3),
            fmt_opt(marvel_reward, 3),
            fmt_opt(npg_reward, 3),
            confirmed,
            sampled,
            violations
        ));
        // Fig. 2b / 4 style: Marvel against the baseline, seed 0.
        let curve = |xs: &[&(Summary, RunState)]| -> Vec<(f64, f64)> {
            xs.iter()
                .find(|(s, _)| s.seed == 0)
                .map(|(_, st)| {
                    st.history
                        .iter()
                        .map(|h| (h.iteration as f64, h.abstract_loss))
                        .collect()
                })
                .unwrap_or_default()
        };
        let (mc, nc) = (curve(&marvel), curve(&npg));
        let _ = plot_losses(
            &args.out.join("plots").join(format!("{}.png", r.bench)),
            &format!("{}: abstract safety loss", r.paper_name),
            &[("Marvel", &mc), ("NPG baseline", &nc)],
        );
    }
    md.push_str(&format!(
        "\nSeeds: {} per benchmark and method; medians over the seeds (iterations and seconds over the verified seeds). \
         Baseline AbsLoss: the best abstract loss of the NPG mean policy during {} iterations (iteration 0, the start it shares with Marvel, included), \
         over the verifier's partition of S0 (up to 64 parts, as Marvel's loss); final: the loss at its last iteration. \
         Reward: mean return of the final deterministic policy over 20 episodes of the shaped reward.\n",
        args.seeds, args.npg_iters
    ));
    write_atomic(&args.out.join("table1.md"), md.as_bytes())?;
    write_atomic(&args.out.join("table1.csv"), csv.as_bytes())?;
    print!("{md}");
    Ok(())
}
