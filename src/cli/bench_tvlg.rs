//! `marvel bench tvlg`: the cost of one Marvel iteration on Hopper (paper Fig. 3) at the
//! paper's scale, 50 rollouts × 500 steps, measured in one run (release build):
//!
//! * **sampling**: the 50 rollouts, in parallel. The rollouts run all 500 steps whatever
//!   Hopper's termination rule says (a fallen hopper keeps simulating), so the fit sees the full
//!   25 000 transitions the benchmark is about;
//! * **fitting**: the TVLG fit with the GMM prior (EM over all 25 000 triples, D = 25, K = 20),
//!   and, as baselines measured on the same data, (a) the fit without the prior and (b) a
//!   straightforward EM (per point and cluster: a vector allocation and a triangular solve; one
//!   thread), compared per EM iteration;
//! * **verifying**: one TVLG symbolic rollout of 500 steps with the gradient of its loss;
//! * **updating**: the Eq. 7 KL-constrained step (analytic Fisher from the 25 000 states).
//!
//! Each measurement is the best of `--rounds` (filters interference on a shared machine).
//! The shares of an iteration's time are printed twice: with the cold fit (the loop's first
//! iteration) and with the warm-started refit (every later iteration).
//! For scale: a numpy/scikit-learn fit in the GPS style takes 16 s for this size on one core.

use std::time::Instant;

use rayon::prelude::*;

use crate::benchmark::mujoco::MujocoBenchmark;
use crate::dynamics::gmm::Gmm;
use crate::dynamics::tvlg::{FitOptions, Trajectories, Tvlg};
use crate::env::mujoco::load_task_model;
use crate::env::{Env, MujocoEnv};
use crate::learn::kl_step::kl_constrained_step;
use crate::linalg::{Matrix, Vector};
use crate::rollout::rollout_rng;
use crate::verify::tvlg::{rollout_loss_gradient, LinearGaussianPolicy, DEFAULT_COVERAGE};

#[derive(Debug, clap::Args)]
pub struct TvlgArgs {
    #[arg(long, default_value_t = 50)]
    pub rollouts: usize,
    #[arg(long, default_value_t = 500)]
    pub horizon: usize,
    /// Repetitions of each measurement; the best counts.
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    /// EM iterations of the straightforward baseline (it is slow; its per-iteration time is what
    /// is compared).
    #[arg(long, default_value_t = 2)]
    pub naive_iterations: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Threads for sampling and the EM (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

fn best_of<T>(rounds: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut last = None;
    for _ in 0..rounds.max(1) {
        let start = Instant::now();
        let v = f();
        best = best.min(start.elapsed().as_secs_f64());
        last = Some(v);
    }
    match last {
        Some(v) => (best, v),
        None => unreachable!("rounds.max(1) >= 1"),
    }
}

/// Process CPU seconds (all threads): what other processes on a shared machine cannot inflate.
fn process_cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec out-pointer; CLOCK_PROCESS_CPUTIME_ID always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// [`best_of`] that also reports the best round's process CPU time.
fn best_of_cpu<T>(rounds: usize, mut f: impl FnMut() -> T) -> (f64, f64, T) {
    let mut best = (f64::INFINITY, f64::INFINITY);
    let mut last = None;
    for _ in 0..rounds.max(1) {
        let (start, cpu) = (Instant::now(), process_cpu_seconds());
        let v = f();
        best.0 = best.0.min(start.elapsed().as_secs_f64());
        best.1 = best.1.min(process_cpu_seconds() - cpu);
        last = Some(v);
    }
    match last {
        Some(v) => (best.0, best.1, v),
        None => unreachable!("rounds.max(1) >= 1"),
    }
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "?".into())
}

/// A straightforward EM iteration: for every point and cluster a fresh difference vector and a
/// triangular solve, then the M-step by rank-one updates. One thread. Returns the log-likelihood.
fn naive_em_iteration(points: &Matrix, gmm: &mut Gmm) -> f64 {
    let (p, d) = points.shape();
    let k = gmm.mass.len();
    let chols: Vec<Matrix> = gmm
        .covariances
        .iter()
        .map(crate::dynamics::gmm::cholesky_with_jitter)
        .collect();
    let mut resp = Matrix::zeros(p, k);
    let mut ll = 0.0;
    for i in 0..p {
        let x = points.row(i).transpose();
        let mut logs = vec![0.0; k];
        for kk in 0..k {
            let diff = &x - &gmm.means[kk];
            let y = chols[kk]
                .solve_lower_triangular(&diff)
                .unwrap_or_else(|| diff.clone());
            let log_det: f64 = 2.0 * (0..d).map(|j| chols[kk][(j, j)].ln()).sum::<f64>();
            logs[kk] = gmm.mass[kk].ln()
                - 0.5 * (y.norm_squared() + log_det + d as f64 * (2.0 * std::f64::consts::PI).ln());
        }
        let max = logs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let lse = max + logs.iter().map(|l| (l - max).exp()).sum::<f64>().ln();
        ll += lse;
        for kk in 0..k {
            resp[(i, kk)] = (logs[kk] - lse).exp();
        }
    }
    for kk in 0..k {
        let total: f64 = resp.column(kk).sum();
        let mut mu = Vector::zeros(d);
        for i in 0..p {
            mu += points.row(i).transpose() * resp[(i, kk)];
        }
        mu /= total;
        let mut sigma = Matrix::zeros(d, d);
        for i in 0..p {
            let diff = points.row(i).transpose() - &mu;
            sigma.ger(resp[(i, kk)] / total, &diff, &diff, 1.0);
        }
        for j in 0..d {
            sigma[(j, j)] += 1e-6;
        }
        gmm.mass[kk] = total / p as f64;
        gmm.means[kk] = mu;
        gmm.covariances[kk] = sigma;
    }
    ll
}

pub fn bench_tvlg(a: TvlgArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.rollouts >= 1 && a.horizon >= 1,
        "--rollouts and --horizon must be at least 1"
    );
    if let Some(t) = a.threads {
        anyhow::ensure!(t >= 1, "--threads must be at least 1");
        // The global pool is used by the EM; ignore the error if it was already built.
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build_global();
    }
    let bench = MujocoBenchmark::resolve("hopper")?;
    let (info, model) = load_task_model(bench.task.name, None)?;
    let (n, m, horizon) = (info.verif_dim, info.act_dim, a.horizon);
    let ctrl = model.ctrl_range();
    let policy_obs = crate::jobs::accuracy::exploration_policy(info.obs_dim, &ctrl);
    // Sampling: every rollout runs all steps (termination ignored), in parallel.
    let sample_all = |seed: u64| -> anyhow::Result<(Vec<f64>, Vec<f64>)> {
        let per: Vec<anyhow::Result<(Vec<f64>, Vec<f64>)>> = (0..a.rollouts)
            .into_par_iter()
            .map(|i| {
                let mut env = MujocoEnv::new(info, model.clone())?;
                let mut rng = rollout_rng(seed, i);
                env.reset(&mut rng)?;
                let mut states = vec![0.0; (horizon + 1) * n];
                let mut actions = vec![0.0; horizon * m];
                let mut obs = vec![0.0; info.obs_dim];
                env.verification_state(&mut states[..n]);
                for t in 0..horizon {
                    env.observation(&mut obs);
                    let act = &mut actions[t * m..(t + 1) * m];
                    policy_obs.sample_action(&obs, &mut rng, act);
                    env.step(act)?;
                    env.verification_state(&mut states[(t + 1) * n..(t + 2) * n]);
                }
                Ok((states, actions))
            })
            .collect();
        let mut s = Vec::with_capacity(a.rollouts * (horizon + 1) * n);
        let mut u = Vec::with_capacity(a.rollouts * horizon * m);
        for r in per {
            let (rs, ru) = r?;
            s.extend(rs);
            u.extend(ru);
        }
        Ok((s, u))
    };
    let (t_sample, data) = best_of(a.rounds, || sample_all(a.seed));
    let (states, actions) = data?;
    let traj = Trajectories::new(a.rollouts, horizon, n, m, &states, &actions)?;
    let options = FitOptions {
        seed: a.seed,
        ..FitOptions::default()
    };
    let (t_fit, c_fit, fit) = best_of_cpu(a.rounds, || Tvlg::fit(&traj, &options));
    let tvlg = fit?;
    // The Marvel loop refits every iteration; GPS warm-starts the EM from the previous fit.
    let (next_states, next_actions) = sample_all(a.seed.wrapping_add(1))?;
    let next = Trajectories::new(a.rollouts, horizon, n, m, &next_states, &next_actions)?;
    let (_, first_gmm) = Tvlg::fit_warm(&traj, &options, None)?;
    let (t_warm, c_warm, warm_fit) = best_of_cpu(a.rounds, || {
        Tvlg::fit_warm(&next, &options, first_gmm.as_ref())
    });
    let warm_iters = warm_fit?.1.map_or(0, |g| g.iterations);
    let (t_plain, plain) = best_of(a.rounds, || {
        Tvlg::fit(
            &traj,
            &FitOptions {
                prior: None,
                ..options
            },
        )
    });
    plain?;
    // The fit with the in-sample Σ_t only (what the held-out estimate costs on top).
    let (t_in_sample, c_in_sample, in_sample) = best_of_cpu(a.rounds, || {
        Tvlg::fit(
            &traj,
            &FitOptions {
                held_out_noise: false,
                ..options
            },
        )
    });
    in_sample?;
    // The EM alone, and the straightforward EM per iteration, on the same pooled triples.
    let prior = options.prior.unwrap_or_default();
    let pooled = traj.pooled_triples(0);
    let k = (pooled.nrows() / prior.min_samples_per_cluster)
        .min(prior.max_clusters)
        .max(2);
    let (t_em, c_em, gmm) = best_of_cpu(a.rounds, || {
        Gmm::fit(&pooled, k, prior.max_iterations, a.seed, None)
    });
    let em_iters = gmm.iterations.max(1);
    let mut naive = Gmm::fit(&pooled, k, 0, a.seed, None);
    let start = Instant::now();
    for _ in 0..a.naive_iterations.max(1) {
        naive_em_iteration(&pooled, &mut naive);
    }
    let t_naive_iter = start.elapsed().as_secs_f64() / a.naive_iterations.max(1) as f64;
    let t_em_iter = t_em / em_iters as f64;
    let kernels = dense_kernels(&gmm, n + m, a.rounds);
    // Verifying: one symbolic rollout with its gradient, for a linear-Gaussian policy on the
    // verification state (the exploration policy: zero gain).
    let policy = LinearGaussianPolicy {
        gain: Matrix::zeros(m, n),
        bias: Vector::from_iterator(m, ctrl.iter().map(|r| 0.5 * (r.0 + r.1))),
        log_std: Vector::from_iterator(m, ctrl.iter().map(|r| (0.1 * (r.1 - r.0)).ln())),
    };
    let mut env = MujocoEnv::new(info, model.clone())?;
    let s0 = bench.s0_box(&mut env)?;
    let (t_verify, (_, loss, grad)) = best_of(a.rounds.max(5), || {
        rollout_loss_gradient(
            &tvlg,
            &policy,
            &s0,
            DEFAULT_COVERAGE,
            horizon,
            &bench.safe,
            bench.reach.as_ref(),
        )
    });
    // Updating: Eq. 7 with the Fisher from all visited states.
    let visited = Matrix::from_fn(a.rollouts * horizon, n, |r, j| {
        let (i, t) = (r / horizon, r % horizon);
        states[(i * (horizon + 1) + t) * n + j]
    });
    let (t_update, _) = best_of(a.rounds.max(5), || {
        kl_constrained_step(&policy, &grad, &visited, 0.01)
    });
    let threads = rayon::current_num_threads();
    println!(
        "  (1-minute load average at the end: {}; 2 cores)",
        load_average()
    );
    println!(
        "bench tvlg: Hopper, {} rollouts × {} steps = {} transitions, D = {}, K = {}, {} thread(s), best of {} rounds",
        a.rollouts,
        horizon,
        pooled.nrows(),
        pooled.ncols(),
        k,
        threads,
        a.rounds
    );
    println!("  sampling            {t_sample:>9.3} s");
    println!("  TVLG fit with prior {t_fit:>9.3} s   ({c_fit:.3} CPU-s; goal < 1 s; numpy/sklearn GPS-style: 16 s on one core)");
    println!(
        "  GMM EM alone        {t_em:>9.3} s   ({c_em:.3} CPU-s; {em_iters} iterations, {:.1} ms each; on the pooled triples from its own start, so its iteration count can differ from the fit's)",
        1e3 * t_em_iter
    );
    println!("  refit warm-started from the previous iteration's GMM {t_warm:>7.3} s   ({c_warm:.3} CPU-s; {warm_iters} EM iterations; the steady state of the Marvel loop)");
    println!(
        "  baseline: fit with the in-sample Σ_t only {t_in_sample:>7.3} s   ({c_in_sample:.3} CPU-s; the held-out Σ_t costs {:.2}× CPU)",
        c_fit / c_in_sample.max(1e-12)
    );
    println!(
        "  baseline: fit without prior {t_plain:>9.3} s   (the prior costs {:.1}× the plain fit)",
        t_fit / t_plain.max(1e-12)
    );
    println!(
        "  baseline: straightforward EM {:.1} ms per iteration → {:.1}× slower than ours per iteration ({:.1} s for {em_iters} iterations)",
        1e3 * t_naive_iter,
        t_naive_iter / t_em_iter.max(1e-12),
        t_naive_iter * em_iters as f64
    );
    println!(
        "  symbolic rollout + gradient {t_verify:>9.4} s   (loss {:.3e}, {} steps)",
        loss.total, horizon
    );
    println!("  Eq. 7 KL step       {t_update:>9.4} s");
    for k in &kernels {
        println!(
            "  dense kernel: {:<44} faer {:>8.2} µs, {} {:>8.2} µs → faer takes {:.2}× the time; results {}",
            k.name,
            1e6 * k.faer,
            k.other_name,
            1e6 * k.other,
            k.faer / k.other.max(1e-15),
            if k.max_rel_diff == 0.0 {
                "bit-identical".to_string()
            } else {
                format!("differ by up to {:.1e} relative", k.max_rel_diff)
            }
        );
    }
    // The shares of one Marvel iteration: the first (cold fit) and the steady state (the fit
    // warm-started from the previous iteration's GMM, as the loop does).
    for (name, fit) in [
        ("first iteration (cold fit)", t_fit),
        ("steady state (warm refit)", t_warm),
    ] {
        let total = t_sample + fit + t_verify + t_update;
        println!(
            "  {name}: {total:.3} s wall: sampling {:.1} %, fitting {:.1} %, verifying {:.1} %, updating {:.1} %",
            100.0 * t_sample / total,
            100.0 * fit / total,
            100.0 * t_verify / total,
            100.0 * t_update / total
        );
    }
    Ok(())
}

/// One dense kernel timed both ways on the same inputs (seconds per call, best of the rounds).
struct KernelTiming {
    name: &'static str,
    faer: f64,
    other_name: &'static str,
    other: f64,
    /// Largest `|faer − other| / max|other|` over the outputs.
    max_rel_diff: f64,
}

fn max_rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let scale = b
        .iter()
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(f64::MIN_POSITIVE);
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs() / scale))
}

/// Seconds per call of `f`, best of `rounds` rounds of `reps` calls.
fn per_call(rounds: usize, reps: usize, mut f: impl FnMut()) -> f64 {
    best_of(rounds, || {
        for _ in 0..reps {
            f();
        }
    })
    .0 / reps as f64
}

/// The dense kernels of the fit at Hopper's sizes, each by faer and by what it replaced, on
/// the same inputs: the E-step product of one block (the clusters' weights times 256 points'
/// features, against the register-tiled kernel), the Cholesky factorisation of the fitted
/// clusters' covariances (D × D, against nalgebra's), and one step's held-out solves (the
/// `inputs × inputs` block with 51 right-hand sides at once, against nalgebra's, which solves
/// them column by column).
fn dense_kernels(gmm: &Gmm, inputs: usize, rounds: usize) -> Vec<KernelTiming> {
    use crate::dynamics::gmm::{e_step_product, e_step_product_tiled};
    use crate::linalg;
    let k = gmm.mass.len();
    let d = gmm.means[0].len();
    let fd = d * (d + 1) / 2 + d;
    let block = 256;
    let wave = |i: usize, j: usize| ((i * 37 + j * 101) % 997) as f64 / 997.0 - 0.5;
    let weights = Matrix::from_fn(k, fd, wave);
    let features: Vec<f64> = (0..fd * block).map(|i| wave(i, i / fd)).collect();
    let (mut a, mut b) = (vec![0.0; k * block], vec![0.0; k * block]);
    let t_faer = per_call(rounds, 200, || {
        e_step_product(&weights, &features, fd, &mut a)
    });
    let t_tiled = per_call(rounds, 200, || {
        e_step_product_tiled(&weights, &features, fd, &mut b)
    });
    let mut out = vec![KernelTiming {
        name: "E-step product (K × (S+D)) · ((S+D) × 256)",
        faer: t_faer,
        other_name: "register-tiled kernel",
        other: t_tiled,
        max_rel_diff: max_rel_diff(&a, &b),
    }];
    let covs = &gmm.covariances;
    let mut diff = 0.0f64;
    for c in covs {
        if let (Some(f), Some(n)) = (
            linalg::cholesky_lower(c),
            nalgebra::Cholesky::new(c.clone()),
        ) {
            diff = diff.max(max_rel_diff(f.as_slice(), n.l().as_slice()));
        }
    }
    let t_faer = per_call(rounds, 50, || {
        for c in covs {
            std::hint::black_box(linalg::cholesky_lower(c));
        }
    }) / covs.len() as f64;
    let t_nal = per_call(rounds, 50, || {
        for c in covs {
            std::hint::black_box(nalgebra::Cholesky::new(c.clone()));
        }
    }) / covs.len() as f64;
    out.push(KernelTiming {
        name: "Cholesky factorisation (D × D)",
        faer: t_faer,
        other_name: "nalgebra",
        other: t_nal,
        max_rel_diff: diff,
    });
    let g = covs[0].view((0, 0), (inputs, inputs)).into_owned();
    let rhs = Matrix::from_fn(inputs, 51, wave);
    let l = crate::dynamics::gmm::cholesky_with_jitter(&g);
    let chol = nalgebra::Cholesky::pack_dirty(l.clone());
    let mut batched = rhs.clone();
    let mut single = rhs.clone();
    let t_faer = per_call(rounds, 500, || {
        batched.copy_from(&rhs);
        linalg::cholesky_solve_in_place(&l, &mut batched);
    });
    let t_nal = per_call(rounds, 500, || {
        single.copy_from(&rhs);
        chol.solve_mut(&mut single);
    });
    out.push(KernelTiming {
        name: "held-out solves (inputs², 51 right-hand sides)",
        faer: t_faer,
        other_name: "nalgebra",
        other: t_nal,
        max_rel_diff: max_rel_diff(batched.as_slice(), single.as_slice()),
    });
    out
}
