use super::gradient::BackwardScratch;
use super::*;
use crate::absint::deepz::deepz;
use crate::absint::testutil::*;
use crate::absint::Interval;
use crate::absint::{LayerAdjoint, ZonotopeAdjoint};
use rand::Rng;

fn tanh_net_1() -> Vec<Layer> {
    vec![Layer {
        weight: Matrix::from_element(1, 1, 1.0),
        bias: Vector::zeros(1),
        activation: Activation::Tanh,
    }]
}

fn interval_input(l: f64, u: f64) -> Zonotope {
    Zonotope::new(
        Vector::from_element(1, 0.5 * (l + u)),
        Matrix::from_element(1, 1, 0.5 * (u - l)),
    )
}

#[test]
fn one_tanh_neuron_gets_the_bounds_of_the_table() {
    let g = |x: f64| x.tanh();
    let gd = |x: f64| 1.0 - x.tanh().powi(2);
    let tol = 1e-13;
    // (l, u, expected (a_L, b_L, a_U, b_U)) per case of algorithms.md §1a.
    let chord = |l: f64, u: f64| (g(u) - g(l)) / (u - l);
    let cases: Vec<(f64, f64, [f64; 4])> = vec![
        // 0 ≤ l: lower chord through l, upper tangent at u
        (
            0.5,
            2.0,
            [
                chord(0.5, 2.0),
                g(0.5) - chord(0.5, 2.0) * 0.5,
                gd(2.0),
                g(2.0) - gd(2.0) * 2.0,
            ],
        ),
        // u ≤ 0: lower tangent at l, upper chord through u
        (
            -1.5,
            -0.2,
            [
                gd(-1.5),
                g(-1.5) + gd(-1.5) * 1.5,
                chord(-1.5, -0.2),
                g(-0.2) + chord(-1.5, -0.2) * 0.2,
            ],
        ),
        // l < 0 < u, |l| ≤ u: λ' = g'(u)
        (
            -0.5,
            1.5,
            [
                gd(1.5),
                g(-0.5) + gd(1.5) * 0.5,
                gd(1.5),
                g(1.5) - gd(1.5) * 1.5,
            ],
        ),
        // l < 0 < u, |l| > u: λ' = g'(l)
        (
            -2.0,
            0.3,
            [
                gd(-2.0),
                g(-2.0) + gd(-2.0) * 2.0,
                gd(-2.0),
                g(0.3) - gd(-2.0) * 0.3,
            ],
        ),
        // l = u: constants
        (0.7, 0.7, [0.0, g(0.7), 0.0, g(0.7)]),
    ];
    for (l, u, e) in cases {
        let (out, saved) = deeppoly(&tanh_net_1(), &interval_input(l, u), None).unwrap();
        let r = saved.relax[0].as_ref().unwrap();
        let b = &saved.bounds[0];
        assert!((b.lower[0] - l).abs() < tol && (b.upper[0] - u).abs() < tol);
        let got = [r.a_l[0], r.b_l[0], r.a_u[0], r.b_u[0]];
        for k in 0..4 {
            assert!(
                (got[k] - e[k]).abs() < tol,
                "[{l}, {u}] coefficient {k}: {} vs {}",
                got[k],
                e[k]
            );
        }
        // The action zonotope's range is within [g(l), g(u)] up to the line gap and rounding.
        let range = out.concretize();
        assert!(range.lower[0] <= g(l) && range.upper[0] >= g(u));
    }
}

/// Interval (IBP) bounds of every pre-activation, from the state zonotope's box.
fn ibp_bounds(layers: &[Layer], input: &Zonotope) -> Vec<Vec<Interval>> {
    let b = input.concretize();
    let mut x: Vec<Interval> = (0..b.dims()).map(|i| b.interval(i)).collect();
    let mut out = Vec::new();
    for l in layers {
        let pre: Vec<Interval> = (0..l.weight.nrows())
            .map(|i| {
                let mut s = Interval::point(l.bias[i]);
                for (j, xj) in x.iter().enumerate() {
                    s = s + xj.scale(l.weight[(i, j)]);
                }
                s
            })
            .collect();
        x = pre
            .iter()
            .map(|p| match l.activation {
                Activation::Tanh => p.tanh(),
                Activation::Relu => Interval::new(p.lo.max(0.0), p.hi.max(0.0)),
                Activation::Linear => *p,
            })
            .collect();
        out.push(pre);
    }
    out
}

fn random_case(r: &mut rand_chacha::ChaCha8Rng) -> (Vec<Layer>, Zonotope) {
    let n = r.gen_range(1..5);
    let m = r.gen_range(1..6);
    let h1 = r.gen_range(1..6);
    let h2 = r.gen_range(1..6);
    let p = r.gen_range(1..3);
    let hidden = if r.gen_bool(0.7) {
        Activation::Tanh
    } else {
        Activation::Relu
    };
    let last = if r.gen_bool(0.8) {
        Activation::Linear
    } else {
        Activation::Tanh
    };
    let depth = r.gen_range(1..4);
    let dims: Vec<usize> = match depth {
        1 => vec![n, p],
        2 => vec![n, h1, p],
        _ => vec![n, h1, h2, p],
    };
    let scale = r.gen_range(0.3..2.5);
    let layers = random_layers(r, &dims, hidden, last, scale);
    (layers, random_zonotope(r, n, m))
}

#[test]
fn deeppoly_and_deepz_contain_every_sampled_action_with_the_shared_symbols() {
    let mut r = rng(41);
    let mut checked = 0;
    for t in 0..400 {
        let (layers, z) = random_case(&mut r);
        let m = z.num_generators();
        let clip = (t % 4 == 0).then(|| {
            let p = layers.last().unwrap().weight.nrows();
            (Vector::from_element(p, -0.5), Vector::from_element(p, 0.6))
        });
        let (dp, saved) = deeppoly(&layers, &z, clip.as_ref()).unwrap();
        let (dz, _) = deepz(&layers, &z, clip.as_ref()).unwrap();
        for k in 0..25 {
            let eps = sample_eps(&mut r, m, k);
            let s = z.eval(&eps);
            let mut a = net_eval(&layers, s.as_slice());
            if let Some((lo, hi)) = &clip {
                for (i, v) in a.iter_mut().enumerate() {
                    *v = v.clamp(lo[i], hi[i]);
                }
            }
            assert_shared_containment(&dp, m, &eps, &a, "deeppoly");
            assert_shared_containment(&dz, m, &eps, &a, "deepz");
            // every layer's concrete bounds contain the concrete pre-activation
            let mut v = s.as_slice().to_vec();
            for (li, l) in layers.iter().enumerate() {
                let pre = &l.weight * Vector::from_column_slice(&v) + &l.bias;
                assert!(
                    saved.bounds()[li].contains(pre.as_slice()),
                    "layer {li} bounds"
                );
                v = pre.iter().map(|x| l.activation.apply(*x)).collect();
            }
            checked += 1;
        }
    }
    assert!(checked >= 10_000);
}

#[test]
fn deeppoly_bounds_are_never_looser_than_interval_bounds() {
    let mut r = rng(42);
    let mut strictly_tighter = 0;
    for _ in 0..500 {
        let (layers, z) = random_case(&mut r);
        let (_, saved) = deeppoly(&layers, &z, None).unwrap();
        let ibp = ibp_bounds(&layers, &z);
        for (k, layer_ibp) in ibp.iter().enumerate() {
            for (i, iv) in layer_ibp.iter().enumerate() {
                let b = &saved.bounds()[k];
                // Both are outward rounded along different paths; allow rounding-level slack.
                let ulps = |v: f64| 1e-13 * (1.0 + v.abs());
                assert!(
                    b.lower[i] >= iv.lo - ulps(iv.lo) && b.upper[i] <= iv.hi + ulps(iv.hi),
                    "layer {k} neuron {i}: [{}, {}] looser than IBP [{}, {}]",
                    b.lower[i],
                    b.upper[i],
                    iv.lo,
                    iv.hi
                );
                if b.upper[i] - b.lower[i] < 0.99 * iv.width() {
                    strictly_tighter += 1;
                }
            }
        }
    }
    assert!(
        strictly_tighter > 100,
        "DeepPoly should often be strictly tighter"
    );
}

fn check_net_gradients(
    layers: &[Layer],
    z: &Zonotope,
    clip: Option<&(Vector, Vector)>,
    use_deeppoly: bool,
    r: &mut rand_chacha::ChaCha8Rng,
) {
    let run = |ls: &[Layer], zz: &Zonotope| {
        if use_deeppoly {
            deeppoly(ls, zz, clip).unwrap().0
        } else {
            deepz(ls, zz, clip).unwrap().0
        }
    };
    let out = run(layers, z);
    let fun = Functional::random(r, out.dims(), out.num_generators());
    let mut in_adj = ZonotopeAdjoint::zeros_like(z);
    let mut la = LayerAdjoint::zeros_like(layers);
    if use_deeppoly {
        let (_, s) = deeppoly(layers, z, clip).unwrap();
        s.backward(layers, z, &fun.adj, Some(&mut in_adj), &mut la);
    } else {
        let (_, s) = deepz(layers, z, clip).unwrap();
        s.backward(layers, z, &fun.adj, Some(&mut in_adj), &mut la);
    }
    let name = if use_deeppoly { "deeppoly" } else { "deepz" };
    let h = 1e-6;
    for k in 0..layers.len() {
        for i in 0..layers[k].weight.nrows() {
            for j in 0..layers[k].weight.ncols() {
                let mut f = |v: f64| {
                    let mut ls = layers.to_vec();
                    ls[k].weight[(i, j)] = v;
                    fun.value(&run(&ls, z))
                };
                let fd = central_diff(&mut f, layers[k].weight[(i, j)], h);
                assert_close(fd, la[k].weight[(i, j)], &format!("{name} W{k}[{i},{j}]"));
            }
            let mut f = |v: f64| {
                let mut ls = layers.to_vec();
                ls[k].bias[i] = v;
                fun.value(&run(&ls, z))
            };
            let fd = central_diff(&mut f, layers[k].bias[i], h);
            assert_close(fd, la[k].bias[i], &format!("{name} b{k}[{i}]"));
        }
    }
    for i in 0..z.dims() {
        let mut f = |v: f64| {
            let mut zz = z.clone();
            zz.center[i] = v;
            fun.value(&run(layers, &zz))
        };
        assert_close(
            central_diff(&mut f, z.center[i], h),
            in_adj.center[i],
            &format!("{name} c{i}"),
        );
        for j in 0..z.num_generators() {
            let mut f = |v: f64| {
                let mut zz = z.clone();
                zz.generators[(i, j)] = v;
                fun.value(&run(layers, &zz))
            };
            let fd = central_diff(&mut f, z.generators[(i, j)], h);
            assert_close(fd, in_adj.generators[(i, j)], &format!("{name} G[{i},{j}]"));
        }
    }
}

#[test]
fn deeppoly_and_deepz_backward_match_finite_differences() {
    let mut r = rng(43);
    for t in 0..12 {
        // 2×(4×4) tanh nets like the benchmark policies, plus a tanh output and a ReLU net.
        let (hidden, last) = match t % 3 {
            0 => (Activation::Tanh, Activation::Linear),
            1 => (Activation::Tanh, Activation::Tanh),
            _ => (Activation::Relu, Activation::Linear),
        };
        let layers = random_layers(&mut r, &[4, 4, 4, 2], hidden, last, 0.8);
        let z = Zonotope::new(
            random_vector(&mut r, 4, 1.0),
            random_matrix(&mut r, 4, 5, 0.3),
        );
        let clip =
            (t % 4 == 3).then(|| (Vector::from_element(2, -0.4), Vector::from_element(2, 0.5)));
        check_net_gradients(&layers, &z, clip.as_ref(), true, &mut r);
        check_net_gradients(&layers, &z, clip.as_ref(), false, &mut r);
    }
}

#[test]
fn deeppoly_is_usually_tighter_than_deepz() {
    let mut r = rng(44);
    let (mut dp_w, mut dz_w) = (0.0, 0.0);
    for _ in 0..200 {
        let layers = random_layers(
            &mut r,
            &[4, 4, 4, 1],
            Activation::Tanh,
            Activation::Linear,
            1.0,
        );
        let z = Zonotope::new(
            random_vector(&mut r, 4, 1.0),
            random_matrix(&mut r, 4, 4, 0.3),
        );
        let a = deeppoly(&layers, &z, None).unwrap().0.concretize();
        let b = deepz(&layers, &z, None).unwrap().0.concretize();
        dp_w += a.upper[0] - a.lower[0];
        dz_w += b.upper[0] - b.lower[0];
    }
    assert!(
        dp_w < dz_w,
        "mean action width: deeppoly {dp_w} vs deepz {dz_w}"
    );
}

/// A random case of [`random_case`]'s kind, sometimes with an output clip and a rounding
/// term, with more generators (so that buffers change shape from case to case).
fn random_reuse_case(
    r: &mut rand_chacha::ChaCha8Rng,
) -> (Vec<Layer>, Zonotope, Option<(Vector, Vector)>) {
    let (layers, mut z) = random_case(r);
    if r.gen_bool(0.5) {
        let m = r.gen_range(0..30);
        z = random_zonotope(r, z.dims(), m);
    }
    if r.gen_bool(0.5) {
        for i in 0..z.dims() {
            z.rounding[i] = r.gen_range(0.0..1e-6);
        }
    }
    let p = layers.last().map_or(0, |l| l.weight.nrows());
    let clip = r
        .gen_bool(0.25)
        .then(|| (Vector::from_element(p, -0.4), Vector::from_element(p, 0.5)));
    (layers, z, clip)
}

#[test]
fn released_saved_state_gives_the_same_gradient_bit_for_bit_and_keeps_less() {
    // `release_recomputable` (what a taped closed loop does on every step) against the full
    // saved state: the backward recomputes x₀'s generators and reads the kept signs, so every
    // gradient must be the same bit for bit, on nets of every output kind (one layer, last
    // layer linear or not, clipped). The released buffers go to the spare pool and the next
    // forward into the same saved state (`saved`) takes them back.
    let mut r = rng(46);
    let mut out = Zonotope::point(&Vector::zeros(0));
    let mut saved = DeepPolySaved::empty();
    let mut checked = 0;
    for case in 0..3000 {
        let (layers, z, clip) = random_reuse_case(&mut r);
        let Ok((fresh_out, full)) = deeppoly(&layers, &z, clip.as_ref()) else {
            continue;
        };
        deeppoly_into(&layers, &z, clip.as_ref(), &mut out, &mut saved).unwrap();
        assert_same_zonotope(&out, &fresh_out, &format!("case {case} output"));
        let before = saved.heap_bytes();
        saved.release_recomputable();
        assert!(saved.released);
        if layers.len() > 1 && z.num_generators() >= 8 {
            assert!(
                saved.heap_bytes() < before,
                "case {case}: {} bytes kept of {before}",
                saved.heap_bytes()
            );
        }
        let fun = Functional::random(&mut r, out.dims(), out.num_generators());
        assert_backward_on_new_scratch_is_the_same(&layers, &z, &fun, &saved, &full, case);
        checked += 1;
    }
    assert!(checked >= 2500, "{checked} cases ran without an error");
}

/// `saved`'s backward sweep (on this thread's buffers) and `reference`'s on new scratch
/// buffers give the same adjoints bit for bit.
fn assert_backward_on_new_scratch_is_the_same(
    layers: &[Layer],
    z: &Zonotope,
    fun: &Functional,
    saved: &DeepPolySaved,
    reference: &DeepPolySaved,
    case: usize,
) {
    let mut in_a = ZonotopeAdjoint::zeros_like(z);
    let mut in_b = ZonotopeAdjoint::zeros_like(z);
    let mut la_a = LayerAdjoint::zeros_like(layers);
    let mut la_b = LayerAdjoint::zeros_like(layers);
    saved.backward(layers, z, &fun.adj, Some(&mut in_a), &mut la_a);
    reference.backward_with(
        layers,
        z,
        &fun.adj,
        Some(&mut in_b),
        &mut la_b,
        &mut BackwardScratch::new(),
    );
    assert_same_adjoints((&in_a, &la_a), (&in_b, &la_b), &format!("case {case}"));
}

#[test]
fn deeppoly_into_reused_buffers_equals_a_fresh_run_bit_for_bit() {
    // One set of buffers serves thousands of nets of changing shapes (as the closed loop's
    // pools do); every output, saved bound and gradient must equal a run on fresh buffers.
    let mut r = rng(45);
    let mut out = Zonotope::point(&Vector::zeros(0));
    let mut saved = DeepPolySaved::empty();
    let mut checked = 0;
    for case in 0..3000 {
        let (layers, z, clip) = random_reuse_case(&mut r);
        // The reference runs on new forward work buffers: `deeppoly` itself would use the
        // same (dirty) per-thread ones as the reused run.
        let fresh = {
            let mut fresh_out = Zonotope::point(&Vector::zeros(0));
            let mut fresh_saved = DeepPolySaved::empty();
            deeppoly_with(
                &layers,
                &z,
                clip.as_ref(),
                &mut fresh_out,
                &mut fresh_saved,
                &mut ForwardWork::new(),
            )
            .map(|()| (fresh_out, fresh_saved))
        };
        let reused = deeppoly_into(&layers, &z, clip.as_ref(), &mut out, &mut saved);
        let (fresh_out, fresh_saved) = match (fresh, reused) {
            (Ok(f), Ok(())) => f,
            (Err(a), Err(b)) => {
                assert_eq!(a, b, "case {case}");
                // The buffers hold no meaningful value now; start over.
                saved = DeepPolySaved::empty();
                continue;
            }
            (f, u) => panic!("case {case}: fresh {:?} vs reused {:?}", f.err(), u.err()),
        };
        assert_same_zonotope(&out, &fresh_out, &format!("case {case} output"));
        for (k, (a, b)) in saved.bounds().iter().zip(fresh_saved.bounds()).enumerate() {
            assert_eq!(
                bits(a.lower.as_slice()),
                bits(b.lower.as_slice()),
                "{case}/{k}"
            );
            assert_eq!(
                bits(a.upper.as_slice()),
                bits(b.upper.as_slice()),
                "{case}/{k}"
            );
        }
        assert_eq!(saved.bounds().len(), fresh_saved.bounds().len());
        // Backward: the per-thread buffers (dirty from earlier cases) against new ones.
        let fun = Functional::random(&mut r, out.dims(), out.num_generators());
        assert_backward_on_new_scratch_is_the_same(&layers, &z, &fun, &saved, &fresh_saved, case);
        checked += 1;
    }
    assert!(checked >= 2500, "{checked} cases ran without an error");
}

#[test]
fn deepz_into_reused_buffers_equals_a_fresh_run_bit_for_bit() {
    use crate::absint::deepz::{deepz_into, DeepZSaved};
    let mut r = rng(46);
    let mut out = Zonotope::point(&Vector::zeros(0));
    let mut saved = DeepZSaved::empty();
    let mut checked = 0;
    for case in 0..3000 {
        let (layers, z, clip) = random_reuse_case(&mut r);
        let fresh = deepz(&layers, &z, clip.as_ref());
        let reused = deepz_into(&layers, &z, clip.as_ref(), &mut out, &mut saved);
        let (fresh_out, fresh_saved) = match (fresh, reused) {
            (Ok(f), Ok(())) => f,
            (Err(a), Err(b)) => {
                assert_eq!(a, b, "case {case}");
                saved = DeepZSaved::empty();
                continue;
            }
            (f, u) => panic!("case {case}: fresh {:?} vs reused {:?}", f.err(), u.err()),
        };
        assert_same_zonotope(&out, &fresh_out, &format!("case {case} output"));
        let fun = Functional::random(&mut r, out.dims(), out.num_generators());
        let mut in_a = ZonotopeAdjoint::zeros_like(&z);
        let mut in_b = ZonotopeAdjoint::zeros_like(&z);
        let mut la_a = LayerAdjoint::zeros_like(&layers);
        let mut la_b = LayerAdjoint::zeros_like(&layers);
        saved.backward(&layers, &z, &fun.adj, Some(&mut in_a), &mut la_a);
        fresh_saved.backward(&layers, &z, &fun.adj, Some(&mut in_b), &mut la_b);
        assert_same_adjoints((&in_a, &la_a), (&in_b, &la_b), &format!("case {case}"));
        checked += 1;
    }
    assert!(checked >= 2500, "{checked} cases ran without an error");
}

#[test]
fn mismatched_layers_are_an_error_not_a_panic() {
    let layers = tanh_net_1();
    let z = Zonotope::from_center_radius(&Vector::zeros(2), &Vector::from_element(2, 0.1));
    assert!(matches!(
        deeppoly(&layers, &z, None),
        Err(AbsintError::DimensionMismatch { .. })
    ));
    assert!(matches!(
        deepz(&layers, &z, None),
        Err(AbsintError::DimensionMismatch { .. })
    ));
}
