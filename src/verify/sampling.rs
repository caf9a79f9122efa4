//! The sampling check at the end of a verified run: `n` initial states drawn uniformly from S0,
//! each simulated concretely through the closed loop, counting the samples that violate the
//! property. It is an independent sanity check of the verdict (a sound verifier never meets a
//! violation), and on CartPole it simulates 2·10⁷ steps, so its simulator is the allocation-free
//! [`ConcreteLoop`]: the same arithmetic as [`ClosedLoop::concrete_step`] in the same order (so
//! every trajectory is bit-identical and the verdict is the same), on buffers reused for every
//! step and sample.

use rand::Rng;
use rayon::prelude::*;

use crate::absint::ops::{division, product};
use crate::absint::{Activation, ScalarOp, UnaryOp};
use crate::benchmark::Benchmark;
use crate::dynamics::{Dynamics, ExprDynamics, Op, SystemDynamics};
use crate::policy::{Policy, PolicyKind};
use crate::rollout::rollout_rng;
use crate::verify::{closed_loop, ClosedLoop, VerifyOptions};

/// Samples simulated between two updates of the progress bar.
const PROGRESS_CHUNK: usize = 256;

/// The sampling check: `n` initial states drawn uniformly from S0 (sample `i` from
/// `rollout_rng(seed ^ 0x5A5A_5A5A, i)`), each simulated concretely for T steps. A sample
/// violates the property if it leaves φ_safe at a step `1..=T` before meeting φ_reach — when
/// φ_reach is S0 (an inductive proof of unbounded safety) every one of the T steps must be safe —
/// or, with a φ_reach other than S0, never meets it within T. Returns `(n, violations)`.
/// `progress` counts the samples done (it does not change what is computed).
pub fn sampling_check(
    benchmark: &Benchmark,
    policy: &Policy,
    options: &VerifyOptions,
    n: usize,
    seed: u64,
    progress: &indicatif::ProgressBar,
) -> anyhow::Result<(usize, usize)> {
    let cl = closed_loop(benchmark, policy, options)?;
    let sim = ConcreteLoop::new(&cl);
    let inductive = benchmark.reach_is_s0();
    let reach = if inductive {
        None
    } else {
        benchmark.reach.as_ref()
    };
    let (lo, hi) = &benchmark.s0;
    let chunks = n.div_ceil(PROGRESS_CHUNK);
    let violations: usize = (0..chunks)
        .into_par_iter()
        .map_init(
            || sim.scratch(),
            |scratch, c| {
                let samples = c * PROGRESS_CHUNK..((c + 1) * PROGRESS_CHUNK).min(n);
                let done = samples.len() as u64;
                let mut bad = 0;
                for i in samples {
                    let mut rng = rollout_rng(seed ^ 0x5A5A_5A5A, i);
                    let mut s = std::mem::take(&mut scratch.state);
                    let mut next = std::mem::take(&mut scratch.next);
                    for (x, (&l, &h)) in s.iter_mut().zip(lo.iter().zip(hi)) {
                        *x = if h > l { rng.gen_range(l..=h) } else { l };
                    }
                    let mut violated = usize::from(reach.is_some());
                    for _ in 0..benchmark.horizon {
                        sim.step(&s, &mut next, scratch);
                        std::mem::swap(&mut s, &mut next);
                        if !benchmark.safe.holds(&s) {
                            violated = 1;
                            break;
                        }
                        if reach.is_some_and(|r| r.holds(&s)) {
                            violated = 0;
                            break;
                        }
                    }
                    bad += violated;
                    scratch.state = s;
                    scratch.next = next;
                }
                progress.inc(done);
                bad
            },
        )
        .sum();
    Ok((n, violations))
}

/// One MLP layer laid out for in-place evaluation: `(row-major weights, bias, activation,
/// inputs)`.
type FlatLayer = (Vec<f64>, Vec<f64>, Activation, usize);

/// The concrete closed loop `s' = F(s, clip(π(s)))` of a [`ClosedLoop`] without allocations:
/// the MLP's layers row-major and evaluated in place, the dynamics' expression DAG as a flat
/// list of operations over a reused value buffer. Every operation is the one
/// [`ClosedLoop::concrete_step`] runs, in the same order, so the states are bit-identical.
pub struct ConcreteLoop<'a> {
    cl: &'a ClosedLoop<'a>,
    /// The MLP's layers as `(row-major weights, bias, activation, inputs)`; `None` for the other
    /// policy kinds (which [`Policy::mean_action`] evaluates without allocating).
    layers: Option<Vec<FlatLayer>>,
    /// The expression dynamics' nodes; `None` for linear dynamics (whose step does not
    /// allocate).
    tape: Option<Tape>,
}

/// Buffers of one thread of [`ConcreteLoop`] (from [`ConcreteLoop::scratch`]).
pub struct Scratch {
    action: Vec<f64>,
    /// Two layer buffers of the widest layer, used alternately.
    hidden: [Vec<f64>; 2],
    /// The expression nodes' values.
    values: Vec<f64>,
    /// The current and the next state of the sample being simulated.
    state: Vec<f64>,
    next: Vec<f64>,
}

/// One node of an expression DAG, with the unary operator resolved.
#[derive(Debug, Clone, Copy)]
enum Instr {
    State(usize),
    Action(usize),
    Const(f64),
    Add(usize, usize),
    Sub(usize, usize),
    Mul(usize, usize),
    Div(usize, usize),
    Neg(usize),
    Unary(UnaryOp, usize),
}

struct Tape {
    instrs: Vec<Instr>,
    outputs: Vec<usize>,
}

impl Tape {
    fn of(d: &ExprDynamics) -> Tape {
        let n = d.state_dim();
        let instrs = d
            .nodes
            .iter()
            .map(|node| match node.op {
                Op::Input(i) if i < n => Instr::State(i),
                Op::Input(i) => Instr::Action(i - n),
                Op::Const(v) => Instr::Const(v),
                Op::Add(a, b) => Instr::Add(a, b),
                Op::Sub(a, b) => Instr::Sub(a, b),
                Op::Mul(a, b) => Instr::Mul(a, b),
                Op::Div(a, b) => Instr::Div(a, b),
                Op::Neg(a) => Instr::Neg(a),
                Op::Square(a) => Instr::Unary(UnaryOp::Square, a),
                Op::Sin(a) => Instr::Unary(UnaryOp::Sin, a),
                Op::Cos(a) => Instr::Unary(UnaryOp::Cos, a),
                Op::Tanh(a) => Instr::Unary(UnaryOp::Tanh, a),
                Op::Exp(a) => Instr::Unary(UnaryOp::Exp, a),
                Op::Clip(a, lo, hi) => Instr::Unary(UnaryOp::Clip { lo, hi }, a),
            })
            .collect();
        Tape {
            instrs,
            outputs: d.outputs.clone(),
        }
    }

    /// `ExprDynamics::step` on `values` (resized to the node count).
    fn run(&self, state: &[f64], action: &[f64], values: &mut [f64], next: &mut [f64]) {
        for (k, instr) in self.instrs.iter().enumerate() {
            values[k] = match *instr {
                Instr::State(i) => state[i],
                Instr::Action(i) => action[i],
                Instr::Const(v) => v,
                Instr::Add(a, b) => values[a] + values[b],
                Instr::Sub(a, b) => values[a] - values[b],
                Instr::Mul(a, b) => product::eval(values[a], values[b]),
                Instr::Div(a, b) => division::eval(values[a], values[b]),
                Instr::Neg(a) => -values[a],
                Instr::Unary(u, a) => u.eval(values[a]),
            };
        }
        for (out, &node) in next.iter_mut().zip(&self.outputs) {
            *out = values[node];
        }
    }
}

impl<'a> ConcreteLoop<'a> {
    pub fn new(cl: &'a ClosedLoop<'a>) -> ConcreteLoop<'a> {
        let layers = match &cl.policy.kind {
            PolicyKind::Mlp { layers } => Some(
                layers
                    .iter()
                    .map(|l| {
                        let (rows, cols) = l.weight.shape();
                        let mut w = Vec::with_capacity(rows * cols);
                        for i in 0..rows {
                            for j in 0..cols {
                                w.push(l.weight[(i, j)]);
                            }
                        }
                        (w, l.bias.iter().copied().collect(), l.activation, cols)
                    })
                    .collect(),
            ),
            _ => None,
        };
        let tape = match cl.dynamics {
            SystemDynamics::Expr(d) => Some(Tape::of(d)),
            SystemDynamics::Linear(_) => None,
        };
        ConcreteLoop { cl, layers, tape }
    }

    /// Buffers for one thread.
    pub fn scratch(&self) -> Scratch {
        let width = self.layers.as_ref().map_or(0, |ls| {
            ls.iter()
                .map(|(_, b, _, cols)| b.len().max(*cols))
                .max()
                .unwrap_or(0)
        });
        let n = self.cl.dynamics.state_dim();
        Scratch {
            action: vec![0.0; self.cl.dynamics.action_dim()],
            hidden: [vec![0.0; width], vec![0.0; width]],
            values: vec![0.0; self.tape.as_ref().map_or(0, |t| t.instrs.len())],
            state: vec![0.0; n],
            next: vec![0.0; n],
        }
    }

    /// `next = F(state, clip(π(state)))`, bit-identical to [`ClosedLoop::concrete_step`].
    pub fn step(&self, state: &[f64], next: &mut [f64], scratch: &mut Scratch) {
        let policy = self.cl.policy;
        match &self.layers {
            Some(layers) => {
                let [x, y] = &mut scratch.hidden;
                x[..state.len()].copy_from_slice(state);
                let mut width = state.len();
                for (w, bias, activation, cols) in layers {
                    debug_assert_eq!(*cols, width);
                    for (i, yi) in y[..bias.len()].iter_mut().enumerate() {
                        let mut sum = bias[i];
                        for (wij, xj) in w[i * cols..(i + 1) * cols].iter().zip(&x[..width]) {
                            sum += wij * xj;
                        }
                        *yi = activation.apply(sum);
                    }
                    width = bias.len();
                    std::mem::swap(x, y);
                }
                scratch.action.copy_from_slice(&x[..width]);
                if let Some((low, high)) = &policy.action_clip {
                    for (i, a) in scratch.action.iter_mut().enumerate() {
                        *a = a.clamp(low[i], high[i]);
                    }
                }
            }
            None => policy.mean_action(state, &mut scratch.action),
        }
        if let Some((l, h)) = &self.cl.action_bounds {
            for (i, a) in scratch.action.iter_mut().enumerate() {
                *a = a.clamp(l[i], h[i]);
            }
        }
        match (&self.tape, self.cl.dynamics) {
            (Some(tape), _) => tape.run(state, &scratch.action, &mut scratch.values, next),
            (None, d) => d.step(state, &scratch.action, next),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::absint::network::Layer;
    use crate::linalg::{Matrix, Vector};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn hidden() -> indicatif::ProgressBar {
        indicatif::ProgressBar::hidden()
    }

    /// The check as it reads with [`ClosedLoop::concrete_step`]: the reference the fast
    /// simulator must agree with sample by sample.
    fn reference_check(b: &Benchmark, policy: &Policy, n: usize, seed: u64) -> Vec<bool> {
        let cl = closed_loop(b, policy, &VerifyOptions::default()).unwrap();
        let reach = if b.reach_is_s0() {
            None
        } else {
            b.reach.as_ref()
        };
        let (lo, hi) = &b.s0;
        (0..n)
            .map(|i| {
                let mut rng = rollout_rng(seed ^ 0x5A5A_5A5A, i);
                let mut s: Vec<f64> = lo
                    .iter()
                    .zip(hi)
                    .map(|(&l, &h)| if h > l { rng.gen_range(l..=h) } else { l })
                    .collect();
                let mut next = vec![0.0; s.len()];
                for _ in 0..b.horizon {
                    cl.concrete_step(&s, &mut next);
                    std::mem::swap(&mut s, &mut next);
                    if !b.safe.holds(&s) {
                        return true;
                    }
                    if reach.is_some_and(|r| r.holds(&s)) {
                        return false;
                    }
                }
                reach.is_some()
            })
            .collect()
    }

    /// A seeded 4×4 tanh MLP of `b`'s shape (uniform weights in ±1/√fan_in, the output layer
    /// times `out_scale`, so large scales drive the actions into the actuator limits).
    fn mlp(b: &Benchmark, seed: u64, out_scale: f64) -> Policy {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let widths = [b.state_dim(), 4, 4, b.action_dim()];
        let layers = (0..3)
            .map(|k| {
                let (fan_in, fan_out) = (widths[k], widths[k + 1]);
                let scale = (1.0 / fan_in as f64).sqrt() * if k == 2 { out_scale } else { 1.0 };
                Layer {
                    weight: Matrix::from_fn(fan_out, fan_in, |_, _| {
                        scale * rng.gen_range(-1.0..1.0)
                    }),
                    bias: Vector::from_fn(fan_out, |_, _| 0.1 * rng.gen_range(-1.0..1.0)),
                    activation: if k == 2 {
                        Activation::Linear
                    } else {
                        Activation::Tanh
                    },
                }
            })
            .collect();
        Policy::mlp(layers)
    }

    #[test]
    fn the_fast_simulator_gives_the_reference_steps_bit_for_bit() {
        // Expression dynamics (CartPole, Pendulum's sin) and linear ones, MLP and linear
        // policies, with actions large enough to hit the actuator limits.
        for name in [
            "cartpole",
            "lin-pendulum",
            "car-platoon-4",
            "inver-pendulum",
        ] {
            let b = Benchmark::resolve(name).unwrap();
            for policy in [
                mlp(&b, 3, 1.0),
                mlp(&b, 4, 1e4),
                Policy::linear(
                    crate::linalg::Matrix::from_element(b.action_dim(), b.state_dim(), -7.5),
                    crate::linalg::Vector::from_element(b.action_dim(), 0.25),
                ),
            ] {
                let cl = closed_loop(&b, &policy, &VerifyOptions::default()).unwrap();
                let sim = ConcreteLoop::new(&cl);
                let mut scratch = sim.scratch();
                let mut rng = ChaCha8Rng::seed_from_u64(9);
                for _ in 0..50 {
                    let s: Vec<f64> = (0..b.state_dim())
                        .map(|_| rng.gen_range(-0.6..0.6))
                        .collect();
                    let (mut want, mut got) = (vec![0.0; s.len()], vec![1.0; s.len()]);
                    cl.concrete_step(&s, &mut want);
                    sim.step(&s, &mut got, &mut scratch);
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&got), bits(&want), "{name}");
                }
            }
        }
    }

    #[test]
    fn the_check_counts_the_same_violations_as_the_reference_simulation() {
        // Unstable open loop (violations on many samples) and a φ_reach other than S0.
        for name in ["cartpole", "satellite", "magnetic-sup"] {
            let b = Benchmark::resolve(name).unwrap();
            for policy in [mlp(&b, 1, 1.0), mlp(&b, 2, 300.0)] {
                let want = reference_check(&b, &policy, 700, 5);
                let (n, bad) =
                    sampling_check(&b, &policy, &VerifyOptions::default(), 700, 5, &hidden())
                        .unwrap();
                assert_eq!(n, 700);
                assert_eq!(bad, want.iter().filter(|&&v| v).count(), "{name}");
            }
        }
    }

    #[test]
    fn the_progress_bar_counts_every_sample_of_a_partial_chunk() {
        let b = Benchmark::resolve("satellite").unwrap();
        let bar = indicatif::ProgressBar::hidden();
        let n = 3 * PROGRESS_CHUNK + 7;
        sampling_check(&b, &mlp(&b, 0, 1.0), &VerifyOptions::default(), n, 1, &bar).unwrap();
        assert_eq!(bar.position(), n as u64);
    }

    /// The old and the new simulator on a verified CartPole policy, interleaved in one run
    /// (`cargo test --release --lib sampling_speed -- --ignored --nocapture`).
    #[test]
    #[ignore]
    fn sampling_speed() {
        let b = Benchmark::resolve("cartpole").unwrap();
        let policy = crate::verify::workload::verified_cartpole_policy();
        let n: usize = std::env::var("SAMPLES")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(5000);
        for round in 0..3 {
            let t = std::time::Instant::now();
            let old = rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .unwrap()
                .install(|| reference_check(&b, &policy, n, 0));
            let t_old = t.elapsed().as_secs_f64();
            let t = std::time::Instant::now();
            let new = rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .unwrap()
                .install(|| sampling_check(&b, &policy, &VerifyOptions::default(), n, 0, &hidden()))
                .unwrap();
            let t_new = t.elapsed().as_secs_f64();
            assert_eq!(new.1, old.iter().filter(|&&v| v).count());
            println!(
                "round {round}: {n} samples, reference {t_old:.3} s, fast {t_new:.3} s, ratio {:.1}",
                t_old / t_new
            );
        }
    }
}
