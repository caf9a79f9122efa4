//! `marvel bench verify`: the speed of one symbolic rollout with its loss, and of the same with
//! the reverse-mode gradient, on the linearized cart-pole (4 states, T = 200), with a linear
//! policy and with a 2×(4×4) tanh MLP (DeepPoly and DeepZ). Run it from a release build; it
//! uses one core.
//!
//! Each configuration reports, measured in the same run:
//! * **baseline**: the concrete closed-loop rollout of the same policy for T steps from the center
//!   of S0 (what one simulated episode costs);
//! * **rollout + loss**: the symbolic rollout (zonotopes, policy abstraction, concretization of
//!   every step) and the loss of Def. 4.8;
//! * **rollout + loss + gradient**: the same, taped, plus the backward sweep to ∂L/∂θ and ∂L/∂S0.
//!
//! and the ratios gradient/rollout (reverse mode: the goal is < 5) and rollout/baseline. Every
//! time is thread CPU time (`CLOCK_THREAD_CPUTIME_ID`), the best of `--rounds` rounds, which
//! filters out other processes on a shared machine.
//! The policies are chosen so that the rollout runs the full 200 steps with a positive loss (a
//! zero loss would skip the backward sweep).

use std::hint::black_box;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};

use crate::benchmark::Benchmark;
use crate::linalg::{Matrix, Vector};
use crate::policy::{Policy, PolicyDomain};
use crate::verify::gradient::rollout_loss_gradient;
use crate::verify::loss::stopped_rollout_loss;
use crate::verify::workload::{mlp_like_gain, GAIN};
use crate::verify::{closed_loop, s0_box, VerifyOptions};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Repetitions of each measurement; the best counts.
    #[arg(long, default_value_t = 5)]
    pub rounds: usize,
    /// Minimum duration of one round, in milliseconds.
    #[arg(long, default_value_t = 200)]
    pub round_ms: u64,
    /// Run only the configurations whose name contains this text (e.g. `linear`, `deepz`).
    #[arg(long)]
    pub only: Option<String>,
}

fn linear_policy() -> Policy {
    Policy::linear(Matrix::from_row_slice(1, 4, &GAIN), Vector::zeros(1))
}

/// The benchmark's 2×(4×4) tanh MLP, [`mlp_like_gain`] of [`GAIN`].
fn mlp_policy() -> Policy {
    mlp_like_gain(&GAIN)
}

/// CPU time of the calling thread (excludes time the thread waits for a core, so that numbers
/// stay meaningful on a machine shared with other work).
fn thread_cpu_time() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `clock_gettime` writes into the valid `timespec` we pass.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return Duration::ZERO;
    }
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

/// Best thread-CPU time per call of `f` over `rounds` rounds of at least `round` (wall) each.
fn time_per_call(rounds: usize, round: Duration, mut f: impl FnMut()) -> Duration {
    f();
    let mut best = Duration::MAX;
    for _ in 0..rounds.max(1) {
        let start = Instant::now();
        let cpu = thread_cpu_time();
        let mut calls = 0u32;
        while start.elapsed() < round {
            f();
            calls += 1;
        }
        best = best.min((thread_cpu_time() - cpu) / calls.max(1));
    }
    best
}

fn micros(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if cfg!(debug_assertions) {
        println!(
            "warning: debug build; run `cargo run --release -- bench verify` for real numbers"
        );
    }
    let bench = Benchmark::resolve("cartpole-linear")?;
    let s0 = s0_box(&bench);
    let round = Duration::from_millis(args.round_ms);
    let center: Vec<f64> = s0.center().iter().copied().collect();
    println!(
        "marvel bench verify: {} (4 states, T = {}), one core, best of {} rounds",
        bench.name, bench.horizon, args.rounds
    );
    println!(
        "{:<22} {:>12} {:>14} {:>18} {:>10} {:>12} {:>8}",
        "policy", "baseline µs", "rollout µs", "rollout+grad µs", "grad/roll", "roll/base", "goal"
    );
    let configs = [
        ("linear", linear_policy(), PolicyDomain::DeepPoly, 50.0),
        (
            "mlp 2x(4x4) deeppoly",
            mlp_policy(),
            PolicyDomain::DeepPoly,
            2000.0,
        ),
        (
            "mlp 2x(4x4) deepz",
            mlp_policy(),
            PolicyDomain::DeepZ,
            2000.0,
        ),
    ];
    for (name, policy, domain, goal_us) in configs {
        if args
            .only
            .as_ref()
            .is_some_and(|o| !name.contains(o.as_str()))
        {
            continue;
        }
        let options = VerifyOptions {
            domain,
            ..VerifyOptions::default()
        };
        let cl = closed_loop(&bench, &policy, &options)?;
        let probe =
            rollout_loss_gradient(&cl, &s0, bench.horizon, &bench.safe, bench.reach.as_ref())
                .with_context(|| format!("{name}: symbolic rollout failed"))?;
        if probe.loss.total <= 0.0 || probe.boxes.len() != bench.horizon + 1 {
            bail!(
                "{name}: the benchmark policy must run all {} steps with a positive loss",
                bench.horizon
            );
        }
        let baseline = time_per_call(args.rounds, round, || {
            black_box(cl.concrete_rollout(black_box(&center), bench.horizon));
        });
        let mut failed = false;
        let rollout = time_per_call(args.rounds, round, || {
            match cl.symbolic_rollout(&s0, bench.horizon, bench.reach.as_ref(), false) {
                Ok(r) => {
                    black_box(stopped_rollout_loss(
                        &r.boxes,
                        r.reached_at,
                        bench.horizon,
                        &bench.safe,
                        bench.reach.as_ref(),
                    ));
                }
                Err(_) => failed = true,
            }
        });
        let gradient = time_per_call(args.rounds, round, || {
            match rollout_loss_gradient(&cl, &s0, bench.horizon, &bench.safe, bench.reach.as_ref())
            {
                Ok(g) => {
                    black_box(g);
                }
                Err(_) => failed = true,
            }
        });
        if failed {
            bail!("{name}: a symbolic rollout failed during the measurement");
        }
        let (b, r, g) = (micros(baseline), micros(rollout), micros(gradient));
        let verdict = if g < goal_us { "met" } else { "missed" };
        println!(
            "{:<22} {:>12.2} {:>14.1} {:>18.1} {:>10.2} {:>12.1} {:>8}",
            name,
            b,
            r,
            g,
            g / r,
            r / b,
            format!("{verdict} (<{goal_us} µs)")
        );
    }
    println!(
        "reference (PyTorch autodiff): linear 6.9 ms forward / 34.6 ms with gradient; \
         MLP DeepZ 33.7 ms / 177 ms"
    );
    Ok(())
}
