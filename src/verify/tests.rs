//! End-to-end tests of symbolic rollouts, verification, gradients and certificates.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::absint::{Activation, Layer};
use crate::benchmark::Benchmark;
use crate::linalg::{Matrix, Vector};
use crate::policy::{Policy, PolicyDomain};
use crate::verify::gradient::rollout_loss_gradient;

/// LQR gain (Q = diag(100, 1, 1, 1), R = 1) of the Euler-discretized linear cart-pole.
pub(crate) fn lqr_cartpole_linear() -> Policy {
    Policy::linear(
        Matrix::from_row_slice(1, 4, &[9.403, 9.534, -57.299, -14.788]),
        Vector::zeros(1),
    )
}

/// LQR gain of the gym cart-pole linearized at the origin (tau = 0.02).
pub(crate) fn lqr_cartpole_gym() -> Policy {
    Policy::linear(
        Matrix::from_row_slice(1, 4, &[0.910, 2.132, 30.59, 7.842]),
        Vector::zeros(1),
    )
}

/// A 2×(4×4) tanh MLP with a linear 1-output layer, seeded.
pub(crate) fn mlp_policy(seed: u64, out_scale: f64) -> Policy {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut layer = |rows: usize, cols: usize, act: Activation, s: f64| Layer {
        weight: Matrix::from_fn(rows, cols, |_, _| rng.gen_range(-s..s)),
        bias: Vector::from_fn(rows, |_, _| rng.gen_range(-0.1..0.1)),
        activation: act,
    };
    Policy::mlp(vec![
        layer(4, 4, Activation::Tanh, 1.0),
        layer(4, 4, Activation::Tanh, 1.0),
        layer(1, 4, Activation::Linear, out_scale),
    ])
}

/// Initial states: every corner of S0 and uniform samples.
fn sample_initial_states(s0: &IntervalBox, count: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<f64>> {
    let n = s0.dims();
    let mut out = Vec::new();
    for mask in 0..(1usize << n) {
        out.push(
            (0..n)
                .map(|i| {
                    if mask >> i & 1 == 1 {
                        s0.upper[i]
                    } else {
                        s0.lower[i]
                    }
                })
                .collect(),
        );
    }
    for _ in 0..count {
        out.push(
            (0..n)
                .map(|i| rng.gen_range(s0.lower[i]..=s0.upper[i]))
                .collect(),
        );
    }
    out
}

/// Every sampled concrete rollout stays inside every step's box of the symbolic rollout.
fn assert_rollouts_inside_boxes(bench: &Benchmark, policy: &Policy, domain: PolicyDomain) -> usize {
    let options = VerifyOptions {
        domain,
        ..VerifyOptions::default()
    };
    let cl = closed_loop(bench, policy, &options).unwrap();
    let s0 = s0_box(bench);
    let rollout = cl
        .symbolic_rollout(&s0, bench.horizon, None, false)
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    for init in sample_initial_states(&s0, 300, &mut rng) {
        let states = cl.concrete_rollout(&init, rollout.boxes.len() - 1);
        for (t, s) in states.iter().enumerate() {
            assert!(
                rollout.boxes.contains(t, s),
                "step {t}: {s:?} outside {:?}",
                rollout.boxes.get(t)
            );
        }
    }
    rollout.boxes.len() - 1
}

#[test]
fn concrete_rollouts_stay_in_the_boxes_linear_system_linear_policy() {
    let bench = Benchmark::resolve("cartpole-linear").unwrap();
    assert_eq!(
        assert_rollouts_inside_boxes(&bench, &lqr_cartpole_linear(), PolicyDomain::DeepPoly),
        200
    );
}

#[test]
fn concrete_rollouts_stay_in_the_boxes_nonlinear_system_linear_policy() {
    let mut bench = Benchmark::resolve("cartpole").unwrap();
    bench.horizon = 100;
    assert_eq!(
        assert_rollouts_inside_boxes(&bench, &lqr_cartpole_gym(), PolicyDomain::DeepPoly),
        100
    );
}

/// The concrete f64 rollouts (policy forward pass and dynamics step in round-to-nearest, libm
/// `sin`/`cos`/`tanh`, as `ClosedLoop::concrete_step` computes them) from a point S0 and from a
/// tiny S0 land inside every step's box over the whole horizon. With a point S0 a box is as wide
/// as the accumulated rounding terms, so this checks exactly the part of the enclosure that
/// covers floating-point error: the f64 trajectory drifts from the real-arithmetic one, and the
/// boxes must follow the f64 one.
fn assert_f64_rollouts_inside_boxes_from_tiny_s0(
    bench: &Benchmark,
    policy: &Policy,
    domain: PolicyDomain,
) {
    let options = VerifyOptions {
        domain,
        ..VerifyOptions::default()
    };
    let cl = closed_loop(bench, policy, &options).unwrap();
    let center = s0_box(bench).center();
    for half_width in [0.0, 1e-12] {
        let s0 = IntervalBox {
            lower: center.map(|c| c - half_width),
            upper: center.map(|c| c + half_width),
        };
        let rollout = cl
            .symbolic_rollout(&s0, bench.horizon, None, false)
            .unwrap();
        assert_eq!(rollout.boxes.len(), bench.horizon + 1);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for init in sample_initial_states(&s0, 20, &mut rng) {
            let states = cl.concrete_rollout(&init, bench.horizon);
            for (t, s) in states.iter().enumerate() {
                assert!(
                    rollout.boxes.contains(t, s),
                    "{} {domain:?}, half-width {half_width}, step {t}: {s:?} outside {:?}",
                    bench.name,
                    rollout.boxes.get(t)
                );
            }
        }
    }
}

#[test]
fn f64_rollouts_from_a_point_s0_stay_in_every_box_linear_system() {
    let bench = Benchmark::resolve("cartpole-linear").unwrap();
    assert_f64_rollouts_inside_boxes_from_tiny_s0(
        &bench,
        &lqr_cartpole_linear(),
        PolicyDomain::DeepPoly,
    );
    for domain in [PolicyDomain::DeepPoly, PolicyDomain::DeepZ] {
        assert_f64_rollouts_inside_boxes_from_tiny_s0(&bench, &lqr_like_mlp(), domain);
    }
}

#[test]
fn f64_rollouts_from_a_point_s0_stay_in_every_box_nonlinear_system() {
    let bench = Benchmark::resolve("cartpole").unwrap();
    assert_f64_rollouts_inside_boxes_from_tiny_s0(
        &bench,
        &lqr_cartpole_gym(),
        PolicyDomain::DeepPoly,
    );
    let bench = Benchmark::resolve("pendulum").unwrap();
    let policy = Policy::linear(
        Matrix::from_row_slice(1, 2, &[-2.0, -1.0]),
        Vector::zeros(1),
    );
    assert_f64_rollouts_inside_boxes_from_tiny_s0(&bench, &policy, PolicyDomain::DeepPoly);
}

/// Where the real-arithmetic enclosure is not a proof for the f64 simulation: a deadbeat loop
/// (`A + BK` nilpotent, so `|A + BK| ≪ |A| + |B||K|`) run as one fused map. The fused map's own
/// error terms bound how far *its* f64 result is from the exact `(A + BK)x`, but the concrete
/// step computes `u = fl(Kx)` and then `fl(Ax + Bu)`, whose worst-case error (Higham's γ bound
/// of those two dot products) is larger. The step's rounding term must now cover both.
#[test]
fn the_fused_step_covers_the_worst_case_error_of_the_concrete_two_stage_step() {
    use crate::absint::rounding::gamma;
    use crate::absint::Zonotope;
    use crate::dynamics::{linear::LinearDynamics, SystemDynamics};
    let a = Matrix::from_row_slice(2, 2, &[1.0, 1.0, 0.0, 1.0]);
    let b = Matrix::from_row_slice(2, 1, &[0.5, 1.0]);
    let k = Matrix::from_row_slice(1, 2, &[-1.0, -1.5]);
    let dynamics = SystemDynamics::Linear(LinearDynamics::discrete(
        a.clone(),
        b.clone(),
        Vector::zeros(2),
    ));
    let policy = Policy::linear(k.clone(), Vector::zeros(1));
    let cl = ClosedLoop {
        dynamics: &dynamics,
        policy: &policy,
        action_bounds: None,
        domain: PolicyDomain::DeepPoly,
        order: DEFAULT_ORDER,
    };
    let fused = cl.fused_linear().unwrap();
    let x = Vector::from_vec(vec![1.0, 1.0]);
    let z = Zonotope::point(&x);
    let mut action = Zonotope::point(&Vector::zeros(0));
    let (next, _) = cl
        .abstract_step(z.clone(), Some(&fused), &mut action, false)
        .unwrap();
    // The real-arithmetic enclosure alone: the fused map with its matrix error.
    let mut exact_real = Zonotope::point(&Vector::zeros(0));
    z.affine_map_uncertain_into(
        &fused.m,
        &fused.m_err,
        Some(&fused.d),
        Some(&fused.d_err),
        &mut exact_real,
    );
    // Worst case of the concrete step: |B|·γ_3|K||x| + γ_4(|A||x| + |B||u|), |u| = |Kx|.
    let u = (k.abs() * x.abs())[0];
    let x_abs = x.abs();
    for r in 0..2 {
        let e_u = b[(r, 0)].abs() * gamma(3) * u;
        let e_x = gamma(4) * ((a.abs() * &x_abs)[r] + b[(r, 0)].abs() * u);
        let concrete = e_u + e_x;
        assert!(
            exact_real.rounding[r] < concrete,
            "row {r}: the real-arithmetic term {:e} would already cover {concrete:e}",
            exact_real.rounding[r]
        );
        assert!(
            next.rounding[r] >= exact_real.rounding[r] + concrete,
            "row {r}: {:e} < {:e} + {concrete:e}",
            next.rounding[r],
            exact_real.rounding[r]
        );
    }
}

#[test]
fn lqr_policy_is_verified_inductively_on_the_linear_cartpole() {
    let bench = Benchmark::resolve("cartpole-linear").unwrap();
    let v = verify(&bench, &lqr_cartpole_linear(), &VerifyOptions::default()).unwrap();
    assert!(v.verified, "loss {}", v.loss);
    assert!(v.inductive);
    assert_eq!(v.parts.len(), 1);
    let k = v.max_k().unwrap();
    assert!((150..=170).contains(&k), "K = {k}");
}

#[test]
fn an_unsafe_policy_is_reported_unsafe() {
    let bench = Benchmark::resolve("cartpole-linear").unwrap();
    // No feedback: the pole falls. A concrete rollout from a corner of S0 leaves φ_safe...
    let policy = Policy::linear(Matrix::zeros(1, 4), Vector::zeros(1));
    let cl = closed_loop(&bench, &policy, &VerifyOptions::default()).unwrap();
    let states = cl.concrete_rollout(&[0.05, 0.1, 0.05, 0.05], bench.horizon);
    assert!(states.iter().any(|s| !bench.safe.holds(s)));
    // ...and verification, even with partitioning, does not call it verified.
    let options = VerifyOptions {
        max_parts: 8,
        ..VerifyOptions::default()
    };
    let v = verify(&bench, &policy, &options).unwrap();
    assert!(!v.verified);
    assert!(v.loss > 0.0);
    assert_eq!(v.parts.len(), 8);
}

/// A linear cart-pole with a tight safe box and no reach: the loss is positive and smooth.
fn tight_benchmark(horizon: usize) -> Benchmark {
    let text = Benchmark::resolve("cartpole-linear")
        .unwrap()
        .source_text
        .replace("horizon = 200", &format!("horizon = {horizon}"))
        .replace("reach = \"S0\"\n", "")
        .replace(
            "safe = \"-0.3 <= x <= 0.3 && -0.5 <= x_dot <= 0.5 && -0.3 <= theta <= 0.3 && -0.5 <= theta_dot <= 0.5\"",
            "safe = \"-0.07 <= x <= 0.07 && -0.2 <= x_dot <= 0.2 && -0.06 <= theta <= 0.06 && -0.2 <= theta_dot <= 0.2\"",
        );
    Benchmark::parse(&text, "tight").unwrap()
}

fn loss_of(bench: &Benchmark, policy: &Policy, domain: PolicyDomain) -> f64 {
    let options = VerifyOptions {
        domain,
        ..VerifyOptions::default()
    };
    let cl = closed_loop(bench, policy, &options).unwrap();
    let r = cl
        .symbolic_rollout(&s0_box(bench), bench.horizon, None, false)
        .unwrap();
    rollout_loss(&r.boxes, bench.horizon, &bench.safe, None).total
}

/// Reverse-mode `∂L/∂θ` against central differences; returns the worst relative error.
fn gradient_error(bench: &Benchmark, policy: &Policy, domain: PolicyDomain) -> f64 {
    let options = VerifyOptions {
        domain,
        ..VerifyOptions::default()
    };
    let cl = closed_loop(bench, policy, &options).unwrap();
    let g = rollout_loss_gradient(&cl, &s0_box(bench), bench.horizon, &bench.safe, None).unwrap();
    assert!(g.loss.total > 0.0, "the test needs a positive loss");
    let theta = policy.params();
    let norm = g.theta.iter().map(|v| v * v).sum::<f64>().sqrt();
    let mut worst: f64 = 0.0;
    for i in 0..theta.len() {
        let h = 1e-6 * (1.0 + theta[i].abs());
        let mut p = policy.clone();
        let mut t = theta.clone();
        t[i] += h;
        p.set_params(t.as_slice());
        let up = loss_of(bench, &p, domain);
        t[i] -= 2.0 * h;
        p.set_params(t.as_slice());
        let down = loss_of(bench, &p, domain);
        let fd = (up - down) / (2.0 * h);
        worst = worst.max((fd - g.theta[i]).abs() / norm.max(1e-12));
    }
    worst
}

#[test]
fn gradient_matches_finite_differences_linear_policy_60_steps() {
    let bench = tight_benchmark(60);
    // A non-zero bias: with a symmetric box the upper and lower atoms tie (a kink).
    let mut policy = lqr_cartpole_linear();
    let mut theta = policy.params();
    theta[4] = 0.3;
    policy.set_params(theta.as_slice());
    let err = gradient_error(&bench, &policy, PolicyDomain::DeepPoly);
    assert!(err < 1e-5, "relative error {err}");
}

#[test]
fn s0_center_and_radius_gradients_match_finite_differences() {
    let bench = tight_benchmark(50);
    let policy = lqr_cartpole_linear();
    let cl = closed_loop(&bench, &policy, &VerifyOptions::default()).unwrap();
    let s0 = s0_box(&bench);
    let g = rollout_loss_gradient(&cl, &s0, bench.horizon, &bench.safe, None).unwrap();
    let loss = |b: &IntervalBox| {
        let r = cl.symbolic_rollout(b, bench.horizon, None, false).unwrap();
        rollout_loss(&r.boxes, bench.horizon, &bench.safe, None).total
    };
    let norm = g.s0_radius.iter().map(|v| v * v).sum::<f64>().sqrt();
    for i in 0..4 {
        let h = 1e-7;
        let (mut p, mut m) = (s0.clone(), s0.clone());
        p.lower[i] -= h;
        p.upper[i] += h;
        m.lower[i] += h;
        m.upper[i] -= h;
        let fd = (loss(&p) - loss(&m)) / (2.0 * h);
        assert!(
            (fd - g.s0_radius[i]).abs() < 1e-5 * norm,
            "dim {i}: {fd} vs {}",
            g.s0_radius[i]
        );
    }

    // The center: on an off-center box (a centered one sits on the kink where the upper and the
    // lower bound of a coordinate violate equally).
    let mut shifted = s0.clone();
    for i in 0..4 {
        shifted.lower[i] += 0.004 * (i as f64 + 1.0);
        shifted.upper[i] += 0.004 * (i as f64 + 1.0);
    }
    let g = rollout_loss_gradient(&cl, &shifted, bench.horizon, &bench.safe, None).unwrap();
    let norm = g.s0_center.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(norm > 0.0);
    for i in 0..4 {
        let h = 1e-7;
        let (mut p, mut m) = (shifted.clone(), shifted.clone());
        p.lower[i] += h;
        p.upper[i] += h;
        m.lower[i] -= h;
        m.upper[i] -= h;
        let fd = (loss(&p) - loss(&m)) / (2.0 * h);
        assert!(
            (fd - g.s0_center[i]).abs() < 1e-5 * norm,
            "dim {i}: {fd} vs {}",
            g.s0_center[i]
        );
    }
}

#[test]
fn certificate_round_trips_and_is_confirmed() {
    let bench = Benchmark::resolve("cartpole-linear").unwrap();
    let policy = lqr_cartpole_linear();
    let options = VerifyOptions::default();
    let v = verify(&bench, &policy, &options).unwrap();
    let cert = certificate::Certificate::new(&bench, &policy, &options, &v);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("cert.json");
    cert.save(&path).unwrap();
    let loaded = certificate::Certificate::load(&path).unwrap();
    assert_eq!(loaded, cert);
    let report = loaded.check().unwrap();
    assert!(report.scope.for_all_time());
    assert_eq!(
        report.scope.time,
        scope::Time::Inductive {
            k: v.max_k().unwrap()
        }
    );
    assert_eq!(Some(report.scope), v.scope(&bench, &policy));
}

#[test]
fn a_certificate_with_a_ragged_recorded_box_is_refuted_without_a_panic() {
    let bench = Benchmark::resolve("cartpole-linear").unwrap();
    let policy = lqr_cartpole_linear();
    let options = VerifyOptions::default();
    let v = verify(&bench, &policy, &options).unwrap();
    let mut bad = certificate::Certificate::new(&bench, &policy, &options, &v);
    bad.parts[0].boxes[1].upper.clear();
    let reasons = bad.check().unwrap_err();
    assert!(
        reasons
            .iter()
            .any(|r| r.contains("step 1 has lower/upper lengths 4/0")),
        "{reasons:?}"
    );
}

#[test]
fn a_policy_whose_abstraction_turns_nan_is_not_verified() {
    // tanh(1e308·x + 1e308) over x ∈ [−0.5, 0.5]: the pre-activation range computes inf − inf.
    let text = r#"
name = "t"
variables = ["x"]
actions = ["u"]
action_low = [-inf]
action_high = [inf]
s0 = "-0.5 <= x <= 0.5"
safe = "-10 <= x <= 10"
horizon = 3
[dynamics]
A = [[1.0]]
B = [[1.0]]
"#;
    let bench = Benchmark::parse(text, "t.toml").unwrap();
    let policy = Policy::from_json_str(
        r#"{"kind":"mlp","obs_dim":1,"act_dim":1,"layers":[
            {"weight":[[1e308]],"bias":[1e308],"activation":"tanh"},
            {"weight":[[1.0]],"bias":[0],"activation":"linear"}]}"#,
        "pf.json",
    )
    .unwrap();
    for domain in [PolicyDomain::DeepPoly, PolicyDomain::DeepZ] {
        let options = VerifyOptions {
            domain,
            max_parts: 4,
            ..VerifyOptions::default()
        };
        match verify(&bench, &policy, &options) {
            Ok(v) => assert!(!v.verified, "{domain:?}: {v:?}"),
            Err(e) => assert!(!e.to_string().is_empty()),
        }
    }
}

#[test]
fn tampered_certificates_are_refuted() {
    let bench = Benchmark::resolve("cartpole-linear").unwrap();
    let policy = lqr_cartpole_linear();
    let options = VerifyOptions::default();
    let v = verify(&bench, &policy, &options).unwrap();
    let cert = certificate::Certificate::new(&bench, &policy, &options, &v);

    // A weaker policy with the old claim.
    let mut bad = cert.clone();
    let mut weak = policy.clone();
    weak.set_params(&[0.0, 0.0, 0.0, 0.0, 0.0]);
    bad.policy = serde_json::from_str(&weak.to_json_string()).unwrap();
    assert!(bad.check().is_err());

    // A part removed: S0 is no longer covered.
    let mut bad = cert.clone();
    let half = s0_box(&bench).bisect(0).0;
    bad.parts[0].s0 = certificate::BoxRecord {
        lower: half.lower.iter().copied().collect(),
        upper: half.upper.iter().copied().collect(),
    };
    let reasons = bad.check().unwrap_err();
    assert!(
        reasons.iter().any(|r| r.contains("covering S0")),
        "{reasons:?}"
    );

    // A shrunk recorded box.
    let mut bad = cert.clone();
    bad.parts[0].boxes[10].upper[0] -= 1e-3;
    let reasons = bad.check().unwrap_err();
    assert!(reasons.iter().any(|r| r.contains("step 10")), "{reasons:?}");

    // A changed benchmark text.
    let mut bad = cert;
    bad.benchmark.text = bad.benchmark.text.replace("horizon = 200", "horizon = 180");
    assert!(bad.check().is_err());
}

#[test]
fn bisection_partitions_cover_their_box_exactly() {
    let b = IntervalBox {
        lower: Vector::from_vec(vec![0.0, 0.0]),
        upper: Vector::from_vec(vec![1.0, 1.0]),
    };
    let (l, r) = b.bisect(0);
    let (rl, rr) = r.bisect(1);
    assert!(certificate::covers(
        &b,
        &[l.clone(), rl.clone(), rr.clone()]
    ));
    assert!(!certificate::covers(&b, &[l.clone(), rl.clone()]));
    assert!(!certificate::covers(&b, &[l, rl.clone(), rl]));
}

#[test]
fn a_girard_order_whose_generator_cap_overflows_means_no_reduction() {
    let bench = Benchmark::resolve("cartpole-linear").unwrap();
    let policy = lqr_like_mlp();
    let s0 = s0_box(&bench);
    let rollout = |order| {
        let options = VerifyOptions {
            domain: PolicyDomain::DeepZ,
            order,
            ..VerifyOptions::default()
        };
        let cl = closed_loop(&bench, &policy, &options).unwrap();
        cl.symbolic_rollout(&s0, 30, None, true).unwrap()
    };
    let huge = rollout(usize::MAX);
    assert!(huge.tape.iter().all(|e| e.reduced_from.is_none()));
    // The same as an order that is merely larger than any generator count reached.
    let large = rollout(1000);
    assert_eq!(huge.boxes, large.boxes);
}

#[test]
fn a_bisection_partition_deeper_than_two_hundred_levels_is_accepted() {
    // Bisect [0, 1] × [0, 1] 300 times, always keeping the lower half of x: the parts are
    // [2^-(k+1), 2^-k] × [0, 1] for k < 300 and [0, 2^-300] × [0, 1], 300 levels deep.
    let b = IntervalBox {
        lower: Vector::from_vec(vec![0.0, 0.0]),
        upper: Vector::from_vec(vec![1.0, 1.0]),
    };
    let mut parts = Vec::new();
    let mut rest = b.clone();
    for _ in 0..300 {
        let (l, r) = rest.bisect(0);
        parts.push(r);
        rest = l;
    }
    parts.push(rest.clone());
    assert!(certificate::covers(&b, &parts));
    // Dropping the deepest part leaves a hole, which is still found.
    assert!(!certificate::covers(&b, &parts[..300]));
    // And a part that is not a bisection cell (a sliver cut off the deepest one) is refuted.
    let mut sliver = parts.clone();
    sliver.last_mut().unwrap().upper[0] = 2f64.powi(-301);
    assert!(!certificate::covers(&b, &sliver));
}

#[test]
fn concrete_rollouts_stay_in_the_boxes_linear_system_mlp_policy() {
    let mut bench = Benchmark::resolve("cartpole-linear").unwrap();
    bench.horizon = 60;
    for domain in [PolicyDomain::DeepPoly, PolicyDomain::DeepZ] {
        assert_eq!(
            assert_rollouts_inside_boxes(&bench, &mlp_policy(1, 0.5), domain),
            60
        );
    }
}

#[test]
fn concrete_rollouts_stay_in_the_boxes_nonlinear_system_mlp_policy() {
    let mut bench = Benchmark::resolve("cartpole").unwrap();
    bench.horizon = 40;
    for domain in [PolicyDomain::DeepPoly, PolicyDomain::DeepZ] {
        assert_eq!(
            assert_rollouts_inside_boxes(&bench, &mlp_policy(2, 0.5), domain),
            40
        );
    }
}

#[test]
fn gradient_matches_finite_differences_mlp_policy_60_steps() {
    let bench = tight_benchmark(60);
    for domain in [PolicyDomain::DeepPoly, PolicyDomain::DeepZ] {
        let err = gradient_error(&bench, &mlp_policy(3, 0.3), domain);
        assert!(err < 1e-5, "{domain:?}: relative error {err}");
    }
}

#[test]
fn gradient_matches_finite_differences_nonlinear_system_linear_policy() {
    let mut bench = Benchmark::resolve("cartpole").unwrap();
    bench.horizon = 50;
    bench.reach = None;
    bench.safe = crate::spec::parse_property(
        "-0.06 <= x <= 0.06 && -0.055 <= theta <= 0.055",
        &bench.variables,
    )
    .unwrap();
    let mut policy = lqr_cartpole_gym();
    let mut theta = policy.params();
    theta[4] = 0.2;
    policy.set_params(theta.as_slice());
    let err = gradient_error(&bench, &policy, PolicyDomain::DeepPoly);
    assert!(err < 1e-5, "relative error {err}");
}

/// `a = 10 K tanh(tanh(0.1 s))` with the LQR gain: an MLP that acts like the LQR near 0.
fn lqr_like_mlp() -> Policy {
    super::workload::mlp_like_gain(&[9.403, 9.534, -57.299, -14.788])
}

#[test]
fn an_mlp_policy_is_verified_inductively_with_deeppoly_and_deepz() {
    let bench = Benchmark::resolve("cartpole-linear").unwrap();
    let mut ks = Vec::new();
    for domain in [PolicyDomain::DeepPoly, PolicyDomain::DeepZ] {
        let options = VerifyOptions {
            domain,
            ..VerifyOptions::default()
        };
        let v = verify(&bench, &lqr_like_mlp(), &options).unwrap();
        assert!(v.verified, "{domain:?}: loss {}", v.loss);
        let cert = certificate::Certificate::new(&bench, &lqr_like_mlp(), &options, &v);
        assert!(cert.check().is_ok());
        ks.push(v.max_k().unwrap());
    }
    // On this net DeepPoly's tighter boxes return into S0 no later than DeepZ's.
    assert!(ks[0] <= ks[1], "K deeppoly {} vs deepz {}", ks[0], ks[1]);
}

#[test]
fn a_nonlinear_pendulum_is_verified_over_its_horizon() {
    let bench = Benchmark::resolve("pendulum").unwrap();
    let policy = Policy::linear(
        Matrix::from_row_slice(1, 2, &[-2.0, -1.0]),
        Vector::zeros(1),
    );
    let v = verify(&bench, &policy, &VerifyOptions::default()).unwrap();
    assert!(v.verified && !v.inductive);
    assert_eq!(v.parts[0].boxes.len(), bench.horizon + 1);
    // With the opposite sign the pendulum falls over: not verified.
    let bad = Policy::linear(Matrix::from_row_slice(1, 2, &[2.0, 1.0]), Vector::zeros(1));
    assert!(
        !verify(&bench, &bad, &VerifyOptions::default())
            .unwrap()
            .verified
    );
}

#[test]
fn the_loss_of_a_stopped_rollout_equals_the_loss_recomputed_from_its_boxes() {
    let bench = Benchmark::resolve("cartpole-linear").unwrap();
    let s0 = s0_box(&bench);
    // The LQR gain returns into S0 (the rollout stops at K); the weaker gain does not.
    let weak = Policy::linear(
        Matrix::from_row_slice(1, 4, &[0.953, 2.215, -31.255, -8.018]),
        Vector::zeros(1),
    );
    let mut stopped_early = false;
    for policy in [lqr_cartpole_linear(), weak] {
        let cl = closed_loop(&bench, &policy, &VerifyOptions::default()).unwrap();
        let r = cl
            .symbolic_rollout(&s0, bench.horizon, bench.reach.as_ref(), false)
            .unwrap();
        stopped_early |= r.reached_at.is_some();
        let full = rollout_loss(&r.boxes, bench.horizon, &bench.safe, bench.reach.as_ref());
        let stopped = loss::stopped_rollout_loss(
            &r.boxes,
            r.reached_at,
            bench.horizon,
            &bench.safe,
            bench.reach.as_ref(),
        );
        assert_eq!(full, stopped);
    }
    assert!(stopped_early, "one of the rollouts must meet φ_reach");
}

/// The rollout of `cl` with or without its fused linear map, step by step.
fn rollout_boxes(
    cl: &ClosedLoop<'_>,
    s0: &IntervalBox,
    horizon: usize,
    fused: bool,
) -> Vec<IntervalBox> {
    let f = if fused { cl.fused_linear() } else { None };
    let mut action = crate::absint::Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0));
    let mut z = crate::absint::Zonotope::from_box(s0);
    let mut boxes = vec![z.concretize()];
    for _ in 0..horizon {
        let (next, tape) = cl.abstract_step(z, f.as_ref(), &mut action, true).unwrap();
        let fused_step = matches!(tape.unwrap().maps, closed_loop::StepMaps::FusedLinear);
        assert_eq!(
            fused_step, fused,
            "the fused map must be used exactly when given"
        );
        boxes.push(next.concretize());
        z = next;
    }
    boxes
}

#[test]
fn fused_linear_closed_loop_is_never_looser_than_policy_then_dynamics() {
    let bench = Benchmark::resolve("cartpole-linear").unwrap();
    let s0 = s0_box(&bench);
    for policy in [
        lqr_cartpole_linear(),
        linear_gain(&[0.953, 2.215, -31.255, -8.018]),
    ] {
        let cl = closed_loop(&bench, &policy, &VerifyOptions::default()).unwrap();
        assert!(cl.fused_linear().is_some());
        let fused = rollout_boxes(&cl, &s0, bench.horizon, true);
        let general = rollout_boxes(&cl, &s0, bench.horizon, false);
        let mut max_gain = 0.0f64;
        for (t, (f, g)) in fused.iter().zip(&general).enumerate() {
            for i in 0..f.dims() {
                // Not looser beyond the rounding accounting: the two ways round differently,
                // and rounding terms become generators (at 1e-9 of a row's size) at different
                // steps; 1e-8 of the width allowed.
                let tol = 1e-8 * (g.upper[i] - g.lower[i]);
                assert!(
                    f.lower[i] >= g.lower[i] - tol && f.upper[i] <= g.upper[i] + tol,
                    "step {t}, dim {i}: fused {:?} vs general {:?}",
                    (f.lower[i], f.upper[i]),
                    (g.lower[i], g.upper[i])
                );
                let wf = f.upper[i] - f.lower[i];
                let wg = g.upper[i] - g.lower[i];
                max_gain = max_gain.max((wg - wf) / wg);
            }
        }
        // Narrower only by the rounding accounting (one product instead of two per step, over
        // 200 steps): the same abstract set.
        assert!(
            max_gain < 1e-6,
            "fused narrower by {max_gain:e}: not the same set"
        );
    }
}

#[test]
fn fused_linear_rollouts_contain_sampled_concrete_rollouts_and_are_used() {
    let bench = Benchmark::resolve("cartpole-linear").unwrap();
    let s0 = s0_box(&bench);
    let policy = linear_gain(&[0.953, 2.215, -31.255, -8.018]);
    let cl = closed_loop(&bench, &policy, &VerifyOptions::default()).unwrap();
    let r = cl.symbolic_rollout(&s0, bench.horizon, None, true).unwrap();
    assert!(r.fused.is_some());
    assert_eq!(
        r.kernel_steps, bench.horizon,
        "the fused kernel runs every step"
    );
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    for x0 in sample_initial_states(&s0, 200, &mut rng) {
        for (t, x) in cl.concrete_rollout(&x0, bench.horizon).iter().enumerate() {
            for (i, v) in x.iter().enumerate() {
                assert!(
                    r.boxes.lower(t)[i] <= *v && *v <= r.boxes.upper(t)[i],
                    "step {t}, dim {i}"
                );
            }
        }
    }
}

fn linear_gain(k: &[f64]) -> Policy {
    Policy::linear(
        Matrix::from_row_slice(1, k.len(), k),
        Vector::from_vec(vec![0.01]),
    )
}

#[test]
fn fused_linear_gradient_matches_finite_differences() {
    let bench = tight_benchmark(60);
    let policy = linear_gain(&[9.403, 9.534, -57.299, -14.788]);
    let cl = closed_loop(&bench, &policy, &VerifyOptions::default()).unwrap();
    let r = cl
        .symbolic_rollout(&s0_box(&bench), bench.horizon, None, true)
        .unwrap();
    assert_eq!(
        r.kernel_steps, bench.horizon,
        "every step of this rollout must take the fused kernel"
    );
    let err = gradient_error(&bench, &policy, PolicyDomain::DeepPoly);
    assert!(err < 1e-5, "relative error {err}");
}

/// Thousands of random fused linear closed loops (random `A`, `B`, `K`, `k`, `c`, S0, with and
/// without actuator bounds): f64 concrete rollouts (the corners of S0 and uniform samples, run
/// by [`ClosedLoop::concrete_step`]) stay inside every step's box of the symbolic rollout, and
/// the fused map is actually taken.
#[test]
fn random_fused_linear_rollouts_contain_sampled_f64_rollouts() {
    use crate::dynamics::{linear::LinearDynamics, SystemDynamics};
    let mut rng = ChaCha8Rng::seed_from_u64(2027);
    let mut fused_steps = 0usize;
    for system in 0..2000 {
        let n = rng.gen_range(1..=4);
        let p = rng.gen_range(1..=2);
        let entry = |r: &mut ChaCha8Rng, s: f64| {
            // Some exact zeros and ones (the structure of real models), mostly random values.
            match r.gen_range(0..6) {
                0 => 0.0,
                1 => 1.0,
                _ => r.gen_range(-s..s),
            }
        };
        let a = Matrix::from_fn(n, n, |_, _| entry(&mut rng, 1.2));
        let b = Matrix::from_fn(n, p, |_, _| entry(&mut rng, 1.0));
        let c = Vector::from_fn(n, |_, _| entry(&mut rng, 0.1));
        let gain = Matrix::from_fn(p, n, |_, _| entry(&mut rng, 1.0));
        let bias = Vector::from_fn(p, |_, _| entry(&mut rng, 0.1));
        let dynamics = SystemDynamics::Linear(LinearDynamics::discrete(a, b, c));
        let policy = Policy::linear(gain, bias);
        let action_bounds = rng
            .gen_bool(0.3)
            .then(|| (Vector::from_element(p, -1e6), Vector::from_element(p, 1e6)));
        let cl = ClosedLoop {
            dynamics: &dynamics,
            policy: &policy,
            action_bounds,
            domain: PolicyDomain::DeepPoly,
            order: DEFAULT_ORDER,
        };
        let center = Vector::from_fn(n, |_, _| rng.gen_range(-1.0..1.0));
        let radius = Vector::from_fn(n, |_, _| {
            if rng.gen_bool(0.2) {
                0.0
            } else {
                rng.gen_range(0.0..0.5)
            }
        });
        let s0 = IntervalBox {
            lower: &center - &radius,
            upper: &center + &radius,
        };
        let horizon = 15;
        let r = cl.symbolic_rollout(&s0, horizon, None, true).unwrap();
        fused_steps += r.kernel_steps
            + r.tape
                .iter()
                .filter(|e| matches!(e.maps, closed_loop::StepMaps::FusedLinear))
                .count();
        for x0 in sample_initial_states(&s0, 4, &mut rng) {
            for (t, x) in cl.concrete_rollout(&x0, horizon).iter().enumerate() {
                for (i, v) in x.iter().enumerate() {
                    assert!(
                        r.boxes.lower(t)[i] <= *v && *v <= r.boxes.upper(t)[i],
                        "system {system}, step {t}, dim {i}: {v} outside [{}, {}]",
                        r.boxes.lower(t)[i],
                        r.boxes.upper(t)[i]
                    );
                }
            }
        }
    }
    assert!(
        fused_steps > 2000 * 15 * 9 / 10,
        "fused steps {fused_steps}"
    );
}

/// A random linear closed loop for the kernel tests: `A`, `B`, `c`, `K`, `k` with some exact
/// zeros and ones, S0 with some zero radii (rows whose rounding terms become generators), and
/// actuator bounds that are absent, loose, or tight enough to act during the rollout.
struct RandomLinearLoop {
    dynamics: crate::dynamics::SystemDynamics,
    policy: Policy,
    action_bounds: Option<(Vector, Vector)>,
    order: usize,
    s0: IntervalBox,
}

impl RandomLinearLoop {
    fn sample(rng: &mut ChaCha8Rng, max_n: usize) -> RandomLinearLoop {
        use crate::dynamics::{linear::LinearDynamics, SystemDynamics};
        let n = rng.gen_range(1..=max_n);
        let p = if rng.gen_bool(0.1) {
            rng.gen_range(3..=4)
        } else {
            rng.gen_range(1..=2)
        };
        let entry = |r: &mut ChaCha8Rng, s: f64| match r.gen_range(0..6) {
            0 => 0.0,
            1 => 1.0,
            _ => r.gen_range(-s..s),
        };
        let a = Matrix::from_fn(n, n, |_, _| entry(rng, 1.1));
        let b = Matrix::from_fn(n, p, |_, _| entry(rng, 1.0));
        let c = Vector::from_fn(n, |_, _| entry(rng, 0.1));
        let gain = Matrix::from_fn(p, n, |_, _| entry(rng, 0.6));
        let bias = Vector::from_fn(p, |_, _| entry(rng, 0.1));
        let action_bounds = match rng.gen_range(0..3) {
            0 => None,
            1 => Some((Vector::from_element(p, -1e6), Vector::from_element(p, 1e6))),
            _ => {
                let w = rng.gen_range(0.5..4.0);
                Some((Vector::from_element(p, -w), Vector::from_element(p, w)))
            }
        };
        let order = if rng.gen_bool(0.2) {
            rng.gen_range(1..=2)
        } else {
            DEFAULT_ORDER
        };
        let center = Vector::from_fn(n, |_, _| {
            if rng.gen_bool(0.2) {
                0.0
            } else {
                rng.gen_range(-1.0..1.0)
            }
        });
        let radius = Vector::from_fn(n, |_, _| {
            if rng.gen_bool(0.2) {
                0.0
            } else {
                rng.gen_range(0.0..0.3)
            }
        });
        RandomLinearLoop {
            dynamics: SystemDynamics::Linear(LinearDynamics::discrete(a, b, c)),
            policy: Policy::linear(gain, bias),
            action_bounds,
            order,
            s0: IntervalBox {
                lower: &center - &radius,
                upper: &center + &radius,
            },
        }
    }

    fn closed_loop(&self) -> ClosedLoop<'_> {
        ClosedLoop {
            dynamics: &self.dynamics,
            policy: &self.policy,
            action_bounds: self.action_bounds.clone(),
            domain: PolicyDomain::DeepPoly,
            order: self.order,
        }
    }
}

/// The fused kernel ([`linear_loop::LinearLoop`]) on thousands of random linear loops of
/// dimension 1–9 with 1–4 actions (every size the kernel is compiled for, and some it leaves to
/// the general path): (a) sampled f64 concrete
/// rollouts stay in every step's box; (b) its boxes, last zonotope and stop step are
/// bit-identical to the general path's (so its boxes contain the reference's, trivially). The
/// rollouts cover whole-horizon kernel runs, hand-overs to the general loop in the middle (the
/// clip starts acting, the generator cap is near), rounding terms turned into generators, and
/// stops at φ_reach.
#[test]
fn linear_loop_kernel_boxes_equal_the_reference_and_contain_sampled_f64_rollouts() {
    let mut rng = ChaCha8Rng::seed_from_u64(4242);
    let (mut kernel_steps, mut handovers, mut symbolized, mut stops) = (0, 0, 0, 0);
    let horizon = 12;
    for system in 0..3000 {
        let sys = RandomLinearLoop::sample(&mut rng, 9);
        let cl = sys.closed_loop();
        let n = sys.s0.dims();
        // Sometimes stop at a box around the initial one (φ_reach = a neighbourhood of S0).
        let reach = rng.gen_bool(0.3).then(|| {
            let grow = rng.gen_range(1.0..3.0);
            let lo: Vec<f64> = (0..n).map(|i| sys.s0.lower[i] * grow - 0.5).collect();
            let hi: Vec<f64> = (0..n).map(|i| sys.s0.upper[i] * grow + 0.5).collect();
            crate::spec::Property::from_box(&lo, &hi)
        });
        let taped = rng.gen_bool(0.5);
        let fast = cl.symbolic_rollout_with(&sys.s0, horizon, reach.as_ref(), taped, true);
        let reference = cl.symbolic_rollout_with(&sys.s0, horizon, reach.as_ref(), taped, false);
        let (fast, reference) = match (fast, reference) {
            (Ok(f), Ok(r)) => (f, r),
            (Err(f), Err(r)) => {
                assert_eq!(f, r, "system {system}: the same failure");
                continue;
            }
            (f, r) => panic!("system {system}: kernel {f:?} vs reference {r:?}"),
        };
        assert_eq!(fast.boxes, reference.boxes, "system {system}: boxes");
        assert_eq!(fast.last, reference.last, "system {system}: last zonotope");
        assert_eq!(fast.reached_at, reference.reached_at, "system {system}");
        assert_eq!(reference.kernel_steps, 0);
        let compiled = n <= linear_loop::MAX_STATES
            && sys.policy.num_params() / (n + 1) <= linear_loop::MAX_ACTIONS;
        assert_eq!(fast.kernel.is_some(), reference.fused.is_some() && compiled);
        assert!(fast.kernel_steps + fast.tape.len() <= horizon);
        if taped {
            assert_eq!(fast.kernel_tape.steps(), fast.kernel_steps);
            assert_eq!(
                fast.kernel_steps + fast.tape.len(),
                fast.boxes.len() - 1,
                "system {system}: one tape entry per step"
            );
        }
        kernel_steps += fast.kernel_steps;
        let steps = fast.boxes.len() - 1;
        handovers += usize::from(fast.kernel_steps > 0 && fast.kernel_steps < steps);
        symbolized += usize::from(fast.kernel_steps == steps && fast.last.num_generators() > n);
        stops += usize::from(fast.reached_at.is_some());
        for x0 in sample_initial_states(&sys.s0, 3, &mut rng) {
            for (t, x) in cl.concrete_rollout(&x0, steps).iter().enumerate() {
                assert!(
                    fast.boxes.contains(t, x),
                    "system {system}, step {t}: {x:?} outside {:?}",
                    fast.boxes.get(t)
                );
            }
        }
    }
    assert!(
        kernel_steps > 3000 * horizon / 3,
        "kernel steps {kernel_steps}"
    );
    assert!(handovers > 100, "hand-overs {handovers}");
    assert!(
        symbolized > 40,
        "rollouts with symbolized rounding {symbolized}"
    );
    assert!(stops > 100, "stopped rollouts {stops}");
}

/// The kernel's reverse sweep equals the general path's on hundreds of random linear loops
/// (`∂L/∂θ`, `∂L/∂c`, `∂L/∂r` within 1e-9 of their size: the kernel sums `∂L/∂M` over the
/// steps before multiplying by `Bᵀ`, so the roundings differ), including rollouts the kernel
/// hands over to the general loop.
#[test]
fn linear_loop_kernel_gradient_equals_the_reference_on_random_systems() {
    let mut rng = ChaCha8Rng::seed_from_u64(777);
    let (mut compared, mut handovers) = (0, 0);
    for system in 0..600 {
        let sys = RandomLinearLoop::sample(&mut rng, 6);
        let cl = sys.closed_loop();
        let n = sys.s0.dims();
        let safe = crate::spec::Property::from_box(&vec![-0.5; n], &vec![0.5; n]);
        let run = |kernel| {
            crate::verify::gradient::rollout_loss_gradient_with(
                &cl, &sys.s0, 10, &safe, None, kernel,
            )
        };
        let (Ok(fast), Ok(reference)) = (run(true), run(false)) else {
            continue;
        };
        assert_eq!(fast.loss, reference.loss, "system {system}");
        assert_eq!(fast.boxes, reference.boxes, "system {system}");
        let pairs = [
            (&fast.theta, &reference.theta),
            (&fast.s0_center, &reference.s0_center),
            (&fast.s0_radius, &reference.s0_radius),
        ];
        for (f, r) in pairs {
            let scale = r.iter().map(|v| v.abs()).fold(1e-300, f64::max);
            if !scale.is_finite() {
                continue;
            }
            for (a, b) in f.iter().zip(r.iter()) {
                assert!(
                    (a - b).abs() <= 1e-9 * scale,
                    "system {system}: kernel {f:?} vs reference {r:?}"
                );
            }
        }
        if fast.loss.total > 0.0 {
            compared += 1;
            let k = cl
                .symbolic_rollout(&sys.s0, 10, None, false)
                .unwrap()
                .kernel_steps;
            handovers += usize::from(k > 0 && k < 10);
        }
    }
    assert!(compared > 200, "rollouts with a gradient {compared}");
    assert!(handovers > 20, "hand-overs {handovers}");
}

/// Central differences of the kernel's loss against its reverse-mode `∂L/∂θ` on the tight
/// linear cart-pole, once run by the kernel alone and once handed over to the general loop in
/// the middle of the rollout (actuator limits the action reaches there).
#[test]
fn linear_loop_kernel_gradient_matches_finite_differences_with_and_without_hand_over() {
    let mut bench = tight_benchmark(60);
    let s0 = s0_box(&bench);
    let kernel_steps = |bench: &Benchmark, policy: &Policy| {
        let cl = closed_loop(bench, policy, &VerifyOptions::default()).unwrap();
        cl.symbolic_rollout(&s0, bench.horizon, None, false)
            .unwrap()
            .kernel_steps
    };
    let policy = linear_gain(&[9.403, 9.534, -57.299, -14.788]);
    assert_eq!(kernel_steps(&bench, &policy), 60);
    let err = gradient_error(&bench, &policy, PolicyDomain::DeepPoly);
    assert!(err < 1e-5, "kernel alone: relative error {err}");
    // A weaker gain whose action range grows near the end, and the widest actuator limit at
    // which the kernel hands over in the middle of the rollout.
    let policy = linear_gain(&[1.0, 1.0, -15.0, -1.0]);
    let limit = (0..100)
        .map(|i| 2.0 - 0.01 * i as f64)
        .find(|&w| {
            bench.action_bounds = Some((vec![-w], vec![w]));
            let k = kernel_steps(&bench, &policy);
            k > 5 && k < 50
        })
        .expect("some limit makes the clip act in the middle of the rollout");
    bench.action_bounds = Some((vec![-limit], vec![limit]));
    let err = gradient_error(&bench, &policy, PolicyDomain::DeepPoly);
    assert!(err < 1e-5, "kernel then general loop: relative error {err}");
}

/// Everything a rollout with its gradient computes, as bit patterns.
fn gradient_bits(g: &crate::verify::gradient::RolloutGradient) -> Vec<u64> {
    let mut out = Vec::new();
    for t in 0..g.boxes.len() {
        out.extend(
            g.boxes
                .lower(t)
                .iter()
                .chain(g.boxes.upper(t))
                .map(|x| x.to_bits()),
        );
    }
    out.push(g.loss.total.to_bits());
    for v in [&g.theta, &g.s0_center, &g.s0_radius] {
        out.extend(v.iter().map(|x| x.to_bits()));
    }
    out
}

#[test]
fn mlp_rollouts_on_recycled_buffers_equal_rollouts_on_fresh_ones_bit_for_bit() {
    // The closed loop builds each step's saved state in buffers recycled from earlier rollouts
    // (per-thread pools). A rollout with gradient on a new thread (empty pools: every buffer
    // fresh) must compute exactly what this thread computes after its pools have served other
    // policies, domains, systems and horizons.
    let mut rng = ChaCha8Rng::seed_from_u64(61);
    let linear = Benchmark::resolve("cartpole-linear").unwrap();
    let nonlinear = Benchmark::resolve("cartpole").unwrap();
    let mut cases = Vec::new();
    for case in 0..24u64 {
        let mut b = if case % 4 == 3 {
            nonlinear.clone()
        } else {
            linear.clone()
        };
        b.horizon = rng.gen_range(5..60);
        let mut p = mlp_policy(200 + case, rng.gen_range(0.1..1.5));
        if case % 3 == 1 {
            p.action_clip = Some((Vector::from_element(1, -0.5), Vector::from_element(1, 0.6)));
        }
        let domain = if case % 2 == 0 {
            PolicyDomain::DeepPoly
        } else {
            PolicyDomain::DeepZ
        };
        cases.push((b, p, domain));
    }
    let run = |(b, p, domain): &(Benchmark, Policy, PolicyDomain)| {
        let options = VerifyOptions {
            domain: *domain,
            ..VerifyOptions::default()
        };
        let cl = closed_loop(b, p, &options).unwrap();
        let g = rollout_loss_gradient(&cl, &s0_box(b), b.horizon, &b.safe, b.reach.as_ref());
        g.map(|g| gradient_bits(&g)).map_err(|e| e.to_string())
    };
    // Twice through every case on this thread, in an order that changes the shapes each time.
    let mut warm = Vec::new();
    for round in 0..2 {
        for (i, case) in cases.iter().enumerate() {
            let r = run(case);
            if round == 1 {
                warm.push((i, r));
            }
        }
    }
    let mut nonzero = 0;
    for (i, warm_result) in warm {
        let case = cases[i].clone();
        let fresh = std::thread::spawn(move || run(&case)).join().unwrap();
        assert_eq!(warm_result, fresh, "case {i}");
        nonzero += usize::from(fresh.is_ok());
    }
    assert!(nonzero >= 20, "{nonzero} cases ran");
}

#[test]
fn a_taped_deeppoly_rollout_keeps_no_unreduced_zonotope_and_a_small_policy_state() {
    // The bench's MLP on the linear cart-pole (≈ 80 generators per state): each taped step keeps
    // its state, the action, the DeepPoly state without x₀'s generators and the chains'
    // results, and of the Girard reduction only its column map and the boxed signs.
    use crate::absint::deeppoly;
    let bench = Benchmark::resolve("cartpole-linear").unwrap();
    let policy = super::workload::mlp_like_gain(&super::workload::GAIN);
    let cl = closed_loop(&bench, &policy, &VerifyOptions::default()).unwrap();
    let rollout = cl
        .symbolic_rollout(&s0_box(&bench), bench.horizon, None, true)
        .unwrap();
    assert_eq!(rollout.tape.len(), bench.horizon);
    let (mut kept, mut full) = (0usize, 0usize);
    for entry in &rollout.tape {
        let crate::verify::closed_loop::StepMaps::General(g) = &entry.maps else {
            panic!("an MLP step is a general step");
        };
        let crate::policy::PolicySaved::DeepPoly(released) = &g.policy_saved else {
            panic!("the default domain is DeepPoly");
        };
        let crate::policy::PolicyKind::Mlp { layers } = &policy.kind else {
            panic!("an MLP policy");
        };
        let (_, unreleased) = deeppoly(layers, &entry.state, None).unwrap();
        kept += released.heap_bytes();
        full += unreleased.heap_bytes();
    }
    assert!(
        2 * kept < full,
        "the DeepPoly states keep {kept} of {full} bytes"
    );
    let per_step = rollout
        .tape
        .iter()
        .map(crate::verify::closed_loop::StepTape::heap_bytes)
        .sum::<usize>()
        / bench.horizon;
    // State 4 × ~80, action 1 × ~81, the small DeepPoly matrices and one-byte signs, the
    // reduction's boxed columns (≈ 8.2 kB; 9.8 kB with the DeepPoly forward's own buffers and
    // the reduction's kept columns and f64 signs; with the unreduced zonotope and the full
    // DeepPoly state it was ≈ 19 kB).
    assert!(per_step < 9_000, "{per_step} bytes per taped step");
    crate::verify::closed_loop::recycle_tape(rollout.tape);
}

/// The bit patterns of every step box, loss and gradient of a fixed set of MLP rollouts, of the
/// DeepPoly / DeepZ transformers with their backward on random nets, and of a TVLG fit with its
/// GMM prior, fitted controller and TVLG rollout gradient: one value per line, `tag hex...`.
///
/// These are the outputs that a change of speed must reproduce bit for bit; the test below
/// compares them with the digests in `tests/data/reference_outputs.txt`.
fn reference_outputs() -> String {
    use crate::absint::{deeppoly, deepz, LayerAdjoint, Zonotope, ZonotopeAdjoint};
    use std::fmt::Write as _;
    let mut out = String::new();
    let put = |out: &mut String, tag: &str, xs: &[f64]| {
        let _ = write!(out, "{tag}");
        for x in xs {
            let _ = write!(out, " {:016x}", x.to_bits());
        }
        out.push('\n');
    };
    let mut cases: Vec<(String, Benchmark, Policy)> = Vec::new();
    let bench = Benchmark::resolve("cartpole-linear").unwrap();
    let bench_mlp = super::workload::mlp_like_gain(&super::workload::GAIN);
    cases.push(("bench".into(), bench.clone(), bench_mlp));
    cases.push(("lqr-like".into(), bench.clone(), lqr_like_mlp()));
    for seed in 0..12u64 {
        let mut b = bench.clone();
        b.horizon = 30 + 10 * seed as usize;
        let mut p = mlp_policy(100 + seed, 0.2 + 0.1 * seed as f64);
        if seed % 3 == 1 {
            p.action_clip = Some((Vector::from_element(1, -0.7), Vector::from_element(1, 0.6)));
        }
        cases.push((format!("random{seed}"), b, p));
    }
    for (name, seed) in [("cartpole", 7u64), ("cartpole", 8)] {
        let mut b = Benchmark::resolve(name).unwrap();
        b.horizon = 40;
        cases.push((format!("{name}{seed}"), b, mlp_policy(seed, 0.5)));
    }
    for (name, b, p) in &cases {
        for domain in [PolicyDomain::DeepPoly, PolicyDomain::DeepZ] {
            let options = VerifyOptions {
                domain,
                ..VerifyOptions::default()
            };
            let cl = closed_loop(b, p, &options).unwrap();
            let s0 = s0_box(b);
            let tag = format!("{name}/{}", domain.name());
            match rollout_loss_gradient(&cl, &s0, b.horizon, &b.safe, b.reach.as_ref()) {
                Ok(g) => {
                    for t in 0..g.boxes.len() {
                        put(&mut out, &format!("{tag} box{t}"), g.boxes.lower(t));
                        put(&mut out, &format!("{tag} box{t}u"), g.boxes.upper(t));
                    }
                    put(&mut out, &format!("{tag} loss"), &[g.loss.total]);
                    put(&mut out, &format!("{tag} theta"), &g.theta);
                    put(&mut out, &format!("{tag} dc"), &g.s0_center);
                    put(&mut out, &format!("{tag} dr"), &g.s0_radius);
                }
                Err(e) => {
                    let _ = writeln!(out, "{tag} error {e}");
                }
            }
            let r = cl
                .symbolic_rollout(&s0, b.horizon, b.reach.as_ref(), false)
                .unwrap();
            let last = r.boxes.len() - 1;
            put(
                &mut out,
                &format!("{tag} untaped-last"),
                r.boxes.upper(last),
            );
        }
    }
    // The transformers on random nets and zonotopes, with their backward.
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    for case in 0..300 {
        let acts = [Activation::Tanh, Activation::Relu, Activation::Linear];
        let widths: Vec<usize> = (0..rng.gen_range(2..5))
            .map(|_| rng.gen_range(1..6))
            .collect();
        let n = widths[0];
        let mut layers = Vec::new();
        for k in 1..widths.len() {
            let act = if k + 1 == widths.len() && rng.gen_bool(0.5) {
                Activation::Linear
            } else {
                acts[rng.gen_range(0..2)]
            };
            let s = rng.gen_range(0.2..2.0);
            layers.push(Layer {
                weight: Matrix::from_fn(widths[k], widths[k - 1], |_, _| rng.gen_range(-s..s)),
                bias: Vector::from_fn(widths[k], |_, _| rng.gen_range(-0.3..0.3)),
                activation: act,
            });
        }
        let _ = acts[2];
        let m = rng.gen_range(0..30);
        let mut z = Zonotope::new(
            Vector::from_fn(n, |_, _| rng.gen_range(-1.0..1.0)),
            Matrix::from_fn(n, m, |_, _| rng.gen_range(-0.3..0.3)),
        );
        for i in 0..n {
            z.rounding[i] = rng.gen_range(0.0..1e-6);
        }
        let p = widths[widths.len() - 1];
        let clip = rng
            .gen_bool(0.3)
            .then(|| (Vector::from_element(p, -0.5), Vector::from_element(p, 0.4)));
        for dp in [true, false] {
            let tag = format!("net{case}/{}", if dp { "dp" } else { "dz" });
            let res = if dp {
                deeppoly(&layers, &z, clip.as_ref()).map(|(a, s)| (a, Some(s), None))
            } else {
                deepz(&layers, &z, clip.as_ref()).map(|(a, s)| (a, None, Some(s)))
            };
            let Ok((a, sp, sz)) = res else {
                let _ = writeln!(out, "{tag} error");
                continue;
            };
            put(&mut out, &format!("{tag} c"), a.center.as_slice());
            put(&mut out, &format!("{tag} g"), a.generators.as_slice());
            put(&mut out, &format!("{tag} r"), a.rounding.as_slice());
            let adj = ZonotopeAdjoint {
                center: Vector::from_fn(a.dims(), |_, _| rng.gen_range(-1.0..1.0)),
                generators: Matrix::from_fn(a.dims(), a.num_generators(), |_, _| {
                    rng.gen_range(-1.0..1.0)
                }),
            };
            let mut in_adj = ZonotopeAdjoint::zeros_like(&z);
            let mut la = LayerAdjoint::zeros_like(&layers);
            if let Some(s) = sp {
                s.backward(&layers, &z, &adj, Some(&mut in_adj), &mut la);
                for (k, b) in s.bounds().iter().enumerate() {
                    put(&mut out, &format!("{tag} bounds{k}"), b.lower.as_slice());
                    put(&mut out, &format!("{tag} bounds{k}u"), b.upper.as_slice());
                }
            }
            if let Some(s) = sz {
                s.backward(&layers, &z, &adj, Some(&mut in_adj), &mut la);
            }
            put(&mut out, &format!("{tag} dc"), in_adj.center.as_slice());
            put(&mut out, &format!("{tag} dg"), in_adj.generators.as_slice());
            for (k, l) in la.iter().enumerate() {
                put(&mut out, &format!("{tag} dw{k}"), l.weight.as_slice());
                put(&mut out, &format!("{tag} db{k}"), l.bias.as_slice());
            }
        }
    }
    reference_fit_outputs(&mut out, &put);
    out
}

/// The TVLG part of [`reference_outputs`]: a fit with the GMM prior (and the mixture itself),
/// the fitted controller, and the TVLG rollout loss with its gradient, on seeded rollouts of a
/// noisy, mildly nonlinear 4-state system.
fn reference_fit_outputs(out: &mut String, put: &dyn Fn(&mut String, &str, &[f64])) {
    use crate::dynamics::tvlg::{FitOptions, FittedController, Trajectories, Tvlg};
    use crate::verify::tvlg::{rollout_loss_gradient as tvlg_gradient, LinearGaussianPolicy};
    use rand_distr::{Distribution, Normal};
    let (rollouts, horizon, n, m) = (40usize, 30usize, 4usize, 1usize);
    let a = Matrix::from_row_slice(
        n,
        n,
        &[
            1.0, 0.02, 0.0, 0.0, 0.0, 1.0, -0.015, 0.0, 0.0, 0.0, 1.0, 0.02, 0.0, 0.0, 0.3, 1.0,
        ],
    );
    let b = Matrix::from_row_slice(n, m, &[0.0, 0.02, 0.0, -0.03]);
    let gain = Matrix::from_row_slice(m, n, &[0.9, 2.1, 30.6, 7.8]);
    let mut rng = ChaCha8Rng::seed_from_u64(2718);
    let noise = Normal::new(0.0, 1.0).unwrap();
    let mut states = Vec::with_capacity(rollouts * (horizon + 1) * n);
    let mut actions = Vec::with_capacity(rollouts * horizon * m);
    for _ in 0..rollouts {
        let mut x = Vector::from_fn(n, |_, _| rng.gen_range(-0.05..0.05));
        states.extend(x.iter());
        for _ in 0..horizon {
            let u = &gain * &x + Vector::from_fn(m, |_, _| 0.3 * noise.sample(&mut rng));
            actions.extend(u.iter());
            let mut next = &a * &x + &b * &u;
            next[1] += 0.01 * x[2].sin();
            for v in next.iter_mut() {
                *v += 1e-3 * noise.sample(&mut rng);
            }
            x = next;
            states.extend(x.iter());
        }
    }
    let data = Trajectories::new(rollouts, horizon, n, m, &states, &actions).unwrap();
    let options = FitOptions::default();
    // The E-step's product uses fused multiply-adds where the CPU has them (`dynamics::gmm`),
    // which changes the last bits of a fit: its digest is recorded per kernel.
    // faer picks its kernels by the CPU's vector width at run time, so a CPU with AVX-512
    // gets a digest of its own (not recorded here: this machine kind has none).
    let kernel = if cfg!(target_arch = "x86_64") && avx512_e_step() {
        "avx512"
    } else if cfg!(target_arch = "x86_64") && fma_e_step() {
        "fma"
    } else {
        "no-fma"
    };
    let (model, gmm) = Tvlg::fit_warm(&data, &options, None).unwrap();
    let gmm = gmm.expect("the default fit has a GMM prior");
    let tag = format!("fit[{kernel}]");
    put(out, &format!("{tag}/gmm mass"), &gmm.mass);
    for (k, (mean, cov)) in gmm.means.iter().zip(&gmm.covariances).enumerate() {
        put(out, &format!("{tag}/gmm mean{k}"), mean.as_slice());
        put(out, &format!("{tag}/gmm cov{k}"), cov.as_slice());
    }
    put(out, &format!("{tag}/gmm loglik"), &[gmm.log_likelihood]);
    for (t, step) in model.steps.iter().enumerate() {
        put(out, &format!("{tag}/tvlg a{t}"), step.a.as_slice());
        put(out, &format!("{tag}/tvlg b{t}"), step.b.as_slice());
        put(out, &format!("{tag}/tvlg c{t}"), step.c.as_slice());
        put(out, &format!("{tag}/tvlg sigma{t}"), step.sigma.as_slice());
    }
    let controller = FittedController::fit(&data, horizon, &options).unwrap();
    for t in 0..controller.gains.len() {
        put(
            out,
            &format!("{tag}/controller k{t}"),
            controller.gains[t].as_slice(),
        );
        put(
            out,
            &format!("{tag}/controller b{t}"),
            controller.biases[t].as_slice(),
        );
        put(
            out,
            &format!("{tag}/controller s{t}"),
            controller.covariances[t].as_slice(),
        );
    }
    let bench = Benchmark::resolve("cartpole").unwrap();
    let policy = LinearGaussianPolicy {
        gain,
        bias: Vector::zeros(m),
        log_std: Vector::from_element(m, 0.3f64.ln()),
    };
    // Tighter than CartPole's φ_safe, so that the loss and its gradient are not zero.
    let safe = crate::spec::parse_property(
        "-0.2 <= x <= 0.2 && -0.02 <= theta <= 0.02",
        &bench.variables,
    )
    .unwrap();
    let (rollout, loss, gradient) =
        tvlg_gradient(&model, &policy, &s0_box(&bench), 5.0, horizon, &safe, None);
    for (t, bx) in rollout.boxes.iter().enumerate() {
        put(out, &format!("{tag}/rollout box{t}"), bx.lower.as_slice());
        put(out, &format!("{tag}/rollout box{t}u"), bx.upper.as_slice());
    }
    put(out, &format!("{tag}/rollout loss"), &[loss.total]);
    put(
        out,
        &format!("{tag}/rollout gradient"),
        gradient.flat().as_slice(),
    );
}

/// Whether faer may run AVX-512 kernels for `dynamics::gmm`'s E-step on this CPU.
fn avx512_e_step() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether `dynamics::gmm`'s E-step runs its fused multiply-add kernel on this CPU.
fn fma_e_step() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The section a line of [`reference_outputs`] belongs to: its case (`bench/deeppoly`,
/// `fit[fma]/tvlg`, ...), with the random nets in groups of 25 (`nets025-049/dp`).
fn reference_section(line: &str) -> String {
    let case = line.split(' ').next().unwrap_or("");
    if let Some(rest) = case.strip_prefix("net") {
        if let Some((number, domain)) = rest.split_once('/') {
            if let Ok(i) = number.parse::<usize>() {
                let first = i / 25 * 25;
                return format!("nets{first:03}-{:03}/{domain}", first + 24);
            }
        }
    }
    case.to_string()
}

/// `(section, SHA-256 of its lines)` in order of first appearance.
fn reference_digests(outputs: &str) -> Vec<(String, String)> {
    use sha2::{Digest, Sha256};
    let mut sections: Vec<(String, Sha256)> = Vec::new();
    for line in outputs.lines() {
        let name = reference_section(line);
        let i = match sections.iter().position(|(s, _)| *s == name) {
            Some(i) => i,
            None => {
                sections.push((name, Sha256::new()));
                sections.len() - 1
            }
        };
        sections[i].1.update(line.as_bytes());
        sections[i].1.update(b"\n");
    }
    sections
        .into_iter()
        .map(|(name, h)| {
            let digest = h.finalize();
            let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
            (name, hex)
        })
        .collect()
}

/// Symbolic rollouts (DeepPoly and DeepZ, linear and nonlinear dynamics, with and without an
/// output clip), their losses and gradients, the transformers with their backward on 300 random
/// nets, and a TVLG fit with its prior, controller and rollout gradient are bit-identical to the
/// committed reference, and the same on 1 and 2 threads.
///
/// A change that alters any of these bits on purpose (new arithmetic, not only new speed)
/// regenerates the reference with `MARVEL_BLESS=1 cargo test --release --lib reference_outputs`
/// and says so in its commit. `MARVEL_DUMP=path` also writes the full values (2 MB) so that two
/// builds can be compared line by line. The fit's digest is per E-step kernel (with and without
/// fused multiply-adds); a CPU whose kernel has no recorded digest checks the rest.
#[test]
fn reference_outputs_are_bit_identical_to_the_committed_reference_on_one_and_two_threads() {
    let on = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(reference_outputs)
    };
    let outputs = on(1);
    assert!(
        outputs == on(2),
        "the reference outputs differ between 1 and 2 threads"
    );
    if let Ok(path) = std::env::var("MARVEL_DUMP") {
        std::fs::write(path, &outputs).unwrap();
    }
    let digests = reference_digests(&outputs);
    let file =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/reference_outputs.txt");
    let kernel_of = |name: &str| {
        name.strip_prefix("fit[")
            .and_then(|r| r.split_once(']'))
            .map(|(k, _)| k.to_string())
    };
    if std::env::var_os("MARVEL_BLESS").is_some() {
        // Keep the digests of the other fit kernel, which this CPU cannot recompute.
        let old = std::fs::read_to_string(&file).unwrap_or_default();
        let ours: Vec<Option<String>> = digests.iter().map(|(n, _)| kernel_of(n)).collect();
        let mut text = String::from(
            "# SHA-256 of each section of marvel's reference outputs (src/verify/tests.rs,\n\
             # `reference_outputs`). Regenerate: MARVEL_BLESS=1 cargo test --release --lib reference_outputs\n",
        );
        for (name, hex) in &digests {
            text.push_str(&format!("{name} {hex}\n"));
        }
        for line in old.lines().filter(|l| !l.starts_with('#')) {
            let name = line.split(' ').next().unwrap_or("");
            if let Some(k) = kernel_of(name) {
                if !ours.contains(&Some(k)) {
                    text.push_str(line);
                    text.push('\n');
                }
            }
        }
        std::fs::write(&file, text).unwrap();
        return;
    }
    let text = std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let reference: Vec<(&str, &str)> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .filter_map(|l| l.split_once(' '))
        .collect();
    let kernel = digests
        .iter()
        .find_map(|(n, _)| kernel_of(n))
        .expect("the outputs have a fit section");
    let recorded_kernel = reference
        .iter()
        .any(|(n, _)| kernel_of(n).as_deref() == Some(kernel.as_str()));
    let mut problems = Vec::new();
    for (name, hex) in &digests {
        if kernel_of(name).is_some() && !recorded_kernel {
            eprintln!("{name}: no reference digest for the `{kernel}` E-step kernel; not compared");
            continue;
        }
        match reference.iter().find(|(n, _)| n == name) {
            Some((_, h)) if h == hex => {}
            Some(_) => problems.push(format!("{name}: changed")),
            None => problems.push(format!("{name}: not in the reference")),
        }
    }
    for (name, _) in &reference {
        let other_kernel = kernel_of(name).is_some_and(|k| k != kernel);
        if !other_kernel && !digests.iter().any(|(n, _)| n == name) {
            problems.push(format!("{name}: in the reference but no longer computed"));
        }
    }
    assert!(
        problems.is_empty(),
        "the reference outputs differ from {}:\n  {}",
        file.display(),
        problems.join("\n  ")
    );
}
