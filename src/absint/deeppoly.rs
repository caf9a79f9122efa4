//! DeepPoly (Singh et al. POPL 2019; ELINA `fppoly`) for MLP policies whose input is a state
//! zonotope (algorithms.md §1a, §1d).
//!
//! **Input.** The state is `s = c + Gε + δ` (a [`Zonotope`]); its noise symbols `ε ∈ [−1, 1]^m`
//! are DeepPoly's input variables. The first affine layer is exactly the zonotope
//! `x₀ = (W₁G)ε + (W₁c + b₁)` (with its rounding term), so back-substitution ends at `ε`.
//!
//! **Neurons.** Every tanh / ReLU neuron `y = g(x)`, `x ∈ [l, u]`, gets a lower and an upper line
//! `a_L x + b_L ≤ y ≤ a_U x + b_U`:
//!
//! | case | lower | upper |
//! |---|---|---|
//! | `u − l ≤ 1e-9·(1 + |l| + |u|)` | `g(l)` (slope 0) | `g(u)` (slope 0) |
//! | tanh, `0 ≤ l` | chord through `(l, g(l))` | tangent at `u` |
//! | tanh, `u ≤ 0` | tangent at `l` | chord through `(u, g(u))` |
//! | tanh, `l < 0 < u` | slope `λ' = min(g'(l), g'(u))` through `(l, g(l))` | slope `λ'` through `(u, g(u))` |
//! | relu, `0 ≤ l` / `u ≤ 0` | identity / zero | identity / zero |
//! | relu, mixed | `y ≥ x` if `u > −l`, else `y ≥ 0` | chord `u(x − l)/(u − l)` |
//!
//! **Bounds.** The concrete bounds of layer k ≥ 1 come from full back-substitution to `ε`
//! (upper line where the running coefficient is ≥ 0, lower line where it is < 0, and the other way
//! round for a lower bound), intersected with the interval (IBP) bound of the layer from the
//! previous layer's concrete bounds, as ELINA does. So every concrete bound is at least as tight
//! as interval propagation on the same network.
//!
//! **Output.** Back-substituting the output gives `A_L ε + b_L ≤ π(s) ≤ A_U ε + b_U`, which becomes
//! the action zonotope `½(A_L + A_U)ε + ½(b_L + b_U) + r ⊙ ε_new`,
//! `r = ½(|A_U − A_L|·1 + b_U − b_L)`: the first m columns are the state's symbols, then one
//! new symbol per action (then one more per action if clipped).
//!
//! **Rounding.** Each line's intercept is widened by a bound on the f64 error of the line
//! (libm ≤ 2 ulp, chord/tangent slope, intercept). Each back-substitution step adds to a per-row
//! slack the error of its f64 products (times the magnitude bound of the variables it multiplies)
//! and the rounding of the bias sums, and the input's rounding term enters as `|Λ|·δ`. The
//! gradient ignores the slacks.
//!
//! **Gradient.** The backward pass reverses every back-substitution as matrix products
//! (`Λ ← ΛW`: `∂Λ = ∂Λ' Wᵀ`, `∂W += Λᵀ ∂Λ'`), sends the adjoints of the line coefficients to the
//! neuron's `(l, u)` through the formulas of the chosen case (not through the case choice), and
//! `(l, u)` to whichever of back-substitution and IBP was the tighter.

use super::deepz::{activation_op, clip_rows};
use super::kernels;
use super::nonlinear::UnaryOp;
use super::rounding::{
    dot_error, down, down_n, gamma, inflate, up, up_n, ETA, LIBM_ULPS, UNIT_ROUNDOFF,
};
use super::zonotope::{sign, ElementwiseSaved, Zonotope, ZonotopeAdjoint};
use super::{check_layers, AbsintError, IntervalBox, LayerAdjoint};
use crate::linalg::{Matrix, Vector};
use crate::policy::{Activation, Layer};

/// Which endpoint a relaxation line passes through.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Anchor {
    Lower = 0,
    Upper = 1,
}

/// One relaxation line `y ⋚ s·x + (g(p) − s·p)` through `(p, g(p))`, `p` the anchor endpoint.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Line {
    slope: f64,
    anchor: Anchor,
    /// `∂s/∂l`, `∂s/∂u`.
    ds: [f64; 2],
}

/// The two lines of every neuron of one nonlinear layer, as vectors for the matrix steps.
#[derive(Debug, Clone)]
struct Relaxation {
    a_l: Vector,
    b_l: Vector,
    a_u: Vector,
    b_u: Vector,
    lines: Vec<(Line, Line)>,
    ends: Vec<Endpoints>,
}

/// Saved interval-propagation bound of one layer.
#[derive(Debug, Clone)]
struct IbpSaved {
    mid: Vector,
    rad: Vector,
}

/// One back-substitution chain (to `ε`), with every intermediate coefficient matrix.
#[derive(Debug, Clone)]
struct Chain {
    upper: bool,
    /// The layer whose post-activation the chain starts over.
    start: usize,
    /// `lam_act[j]`: coefficients over `y_j` before the activation step (nonlinear layers only).
    lam_act: Vec<Option<Matrix>>,
    /// `lam_aff[j]`: coefficients over `x_j` before the affine step (or the final step at j = 0).
    lam_aff: Vec<Matrix>,
    /// Result: coefficients over `ε` and the bias (without slack).
    a: Matrix,
    bias: Vector,
    slack: Vector,
}

impl Chain {
    /// The sound bias: `bias ± slack`.
    fn sound_bias(&self) -> Vector {
        if self.upper {
            Vector::from_fn(self.bias.len(), |i, _| up(self.bias[i] + self.slack[i]))
        } else {
            Vector::from_fn(self.bias.len(), |i, _| down(self.bias[i] - self.slack[i]))
        }
    }

    /// The concrete bound `max/min over ε` of each row, rounded outward.
    fn concrete(&self) -> Vector {
        let (rows, m) = self.a.shape();
        let b = self.sound_bias();
        let mut s = vec![0.0; rows];
        kernels::abs_row_sums_acc(rows, self.a.as_slice(), &mut s);
        Vector::from_fn(rows, |i, _| {
            let s = inflate(s[i], m);
            if self.upper {
                up(b[i] + s)
            } else {
                down(b[i] - s)
            }
        })
    }
}

/// How the output expressions were obtained.
#[derive(Debug, Clone)]
enum Output {
    /// One linear layer: the action is the zonotope `x₀` itself.
    Exact,
    /// Last layer linear: its pre-activation chains are the output expressions.
    LayerChains,
    /// Last layer nonlinear: chains from the identity over its post-activation.
    OwnChains(Box<(Chain, Chain)>),
}

/// What [`deeppoly`]'s backward needs.
#[derive(Debug, Clone)]
pub struct DeepPolySaved {
    /// `x₀ = W₁ s + b₁` as a zonotope over the state's symbols.
    first: Zonotope,
    /// Concrete pre-activation bounds of every layer (as returned by [`DeepPolySaved::bounds`]).
    bounds: Vec<IntervalBox>,
    relax: Vec<Option<Relaxation>>,
    /// Upper and lower chains of every layer k ≥ 1 (index k − 1).
    chains: Vec<(Chain, Chain)>,
    ibp: Vec<Option<IbpSaved>>,
    /// Per layer k ≥ 1 and neuron: whether back-substitution (true) or IBP (false) gave the lower
    /// / upper bound.
    chosen: Vec<(Vec<bool>, Vec<bool>)>,
    output: Output,
    /// The unclipped output and the clip's enclosures, when clipping.
    clip: Option<(Zonotope, ElementwiseSaved)>,
}

impl DeepPolySaved {
    /// Concrete pre-activation bounds of every layer (the last one: the network output).
    pub fn bounds(&self) -> &[IntervalBox] {
        &self.bounds
    }
}

/// A neuron's activation values at its range endpoints, computed once (two libm calls for tanh):
/// `g`, `g'`, `g''` at `l` (index 0) and `u` (index 1).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Endpoints {
    x: [f64; 2],
    g: [f64; 2],
    d: [f64; 2],
    dd: [f64; 2],
}

impl Endpoints {
    fn new(act: Activation, l: f64, u: f64) -> Endpoints {
        let one = |x: f64| match act {
            Activation::Tanh => {
                let t = x.tanh();
                let d = 1.0 - t * t;
                (t, d, -2.0 * t * d)
            }
            Activation::Relu => (x.max(0.0), f64::from(x > 0.0), 0.0),
            Activation::Linear => (x, 1.0, 0.0),
        };
        let (gl, dl, ddl) = one(l);
        let (gu, du, ddu) = one(u);
        Endpoints {
            x: [l, u],
            g: [gl, gu],
            d: [dl, du],
            dd: [ddl, ddu],
        }
    }
}

/// The two lines of a neuron with pre-activation range `[l, u]` (the §1a table).
fn neuron_lines(act: Activation, e: &Endpoints) -> (Line, Line) {
    let [l, u] = e.x;
    let w = u - l;
    let line = |slope: f64, anchor: Anchor, ds: [f64; 2]| Line { slope, anchor, ds };
    let flat = (
        line(0.0, Anchor::Lower, [0.0; 2]),
        line(0.0, Anchor::Upper, [0.0; 2]),
    );
    let identity = (
        line(1.0, Anchor::Lower, [0.0; 2]),
        line(1.0, Anchor::Upper, [0.0; 2]),
    );
    let chord = |anchor| {
        let s = (e.g[1] - e.g[0]) / w;
        line(s, anchor, [(s - e.d[0]) / w, (e.d[1] - s) / w])
    };
    match act {
        Activation::Linear => identity,
        _ if w <= 1e-9 * (1.0 + l.abs() + u.abs()) => flat,
        Activation::Tanh => {
            let tangent_u = line(e.d[1], Anchor::Upper, [0.0, e.dd[1]]);
            let tangent_l = line(e.d[0], Anchor::Lower, [e.dd[0], 0.0]);
            if l >= 0.0 {
                (chord(Anchor::Lower), tangent_u)
            } else if u <= 0.0 {
                (tangent_l, chord(Anchor::Upper))
            } else {
                let (s, ds) = if e.d[0] <= e.d[1] {
                    (e.d[0], [e.dd[0], 0.0])
                } else {
                    (e.d[1], [0.0, e.dd[1]])
                };
                (line(s, Anchor::Lower, ds), line(s, Anchor::Upper, ds))
            }
        }
        Activation::Relu => {
            if l >= 0.0 {
                identity
            } else if u <= 0.0 {
                flat
            } else {
                let lower = if u > -l {
                    line(1.0, Anchor::Upper, [0.0; 2])
                } else {
                    line(0.0, Anchor::Lower, [0.0; 2])
                };
                (lower, chord(Anchor::Upper))
            }
        }
    }
}

/// Intercept `g(p) − s·p` of a line.
fn intercept(line: &Line, e: &Endpoints) -> f64 {
    let q = line.anchor as usize;
    e.g[q] - line.slope * e.x[q]
}

/// `∂intercept/∂(l, u)`: `[p = q](g'(p) − s) − p·∂s/∂q`.
fn intercept_d(line: &Line, e: &Endpoints) -> [f64; 2] {
    let q = line.anchor as usize;
    let p = e.x[q];
    let mut d = [-p * line.ds[0], -p * line.ds[1]];
    d[q] += e.d[q] - line.slope;
    d
}

fn relax_layer(act: Activation, b: &IntervalBox) -> Relaxation {
    let n = b.dims();
    let mut r = Relaxation {
        a_l: Vector::zeros(n),
        b_l: Vector::zeros(n),
        a_u: Vector::zeros(n),
        b_u: Vector::zeros(n),
        lines: Vec::with_capacity(n),
        ends: Vec::with_capacity(n),
    };
    for i in 0..n {
        let (l, u) = (b.lower[i], b.upper[i]);
        let e = Endpoints::new(act, l, u);
        let (lo, hi) = neuron_lines(act, &e);
        let (gl, gu) = (e.g[0], e.g[1]);
        // f64 error of a line: libm, slope, product, intercept (see module docs); plus the
        // libm error of the concrete activation `g(x)` at any x of the range (|g(x)| is at most
        // |g(l)| + |g(u)| for a monotone g, up to libm's own error in gl, gu).
        let (rel, abs) = activation_op(act).map_or((0.0, 0.0), UnaryOp::concrete_error);
        let concrete = up(rel * up(2.0 * (gl.abs() + gu.abs())) + abs);
        let slack = |s: f64| {
            8.0 * UNIT_ROUNDOFF * (gl.abs() + gu.abs() + s.abs() * (l.abs() + u.abs()))
                + 4.0 * ETA
                + concrete
        };
        r.a_l[i] = lo.slope;
        r.b_l[i] = down(intercept(&lo, &e) - slack(lo.slope));
        r.a_u[i] = hi.slope;
        r.b_u[i] = up(intercept(&hi, &e) + slack(hi.slope));
        r.lines.push((lo, hi));
        r.ends.push(e);
    }
    r
}

/// Outward bounds of the post-activation of a monotone activation (`relax` holds the values at
/// the endpoints for nonlinear layers).
fn post_bounds(b: &IntervalBox, relax: Option<&Relaxation>) -> IntervalBox {
    match relax {
        None => b.clone(),
        Some(r) => {
            let n = b.dims();
            // LIBM_ULPS for libm's error at the endpoint, as many again for the concrete
            // activation's own libm error at any point of the range.
            IntervalBox {
                lower: Vector::from_fn(n, |i, _| down_n(r.ends[i].g[0], 2 * LIBM_ULPS)),
                upper: Vector::from_fn(n, |i, _| up_n(r.ends[i].g[1], 2 * LIBM_ULPS)),
            }
        }
    }
}

/// Per neuron of `layer`, a bound on `|fl(W y + b) − (W y + b)|` for every `y` with
/// `|y| ≤ mag` (the concrete f64 pre-activation, a dot product of `n + 1` terms).
fn concrete_affine_error(layer: &Layer, mag: &Vector) -> Vec<f64> {
    let (rows, n) = layer.weight.shape();
    let g = gamma(n + 1);
    (0..rows)
        .map(|i| {
            let s: f64 = layer.bias[i].abs()
                + (0..n)
                    .map(|j| layer.weight[(i, j)].abs() * mag[j])
                    .sum::<f64>();
            up(g * inflate(s, 2 * n + 1) + (n + 1) as f64 * ETA)
        })
        .collect()
}

/// `max(|lower|, |upper|)` per coordinate.
fn magnitude(b: &IntervalBox) -> Vector {
    Vector::from_fn(b.dims(), |i, _| b.lower[i].abs().max(b.upper[i].abs()))
}

struct Net<'a> {
    layers: &'a [Layer],
    first: &'a Zonotope,
    first_abs_rows: &'a Vector,
    relax: &'a [Option<Relaxation>],
    /// Magnitude bounds of every pre-activation and post-activation.
    pre_mag: &'a [Vector],
    post_mag: &'a [Vector],
}

impl Net<'_> {
    /// Back-substitutes `lam·y_start + bias` down to `ε` (upper bound if `upper`).
    ///
    /// Slack per step (the f64 error of the step, as a bound on the error of the inequality it
    /// asserts): an activation step's coefficients are single products, off by `u·|Λx|` times the
    /// magnitude of the variable; an affine step `Λx W` is off by `γ_p (|Λx||W|)` times the
    /// magnitudes of the previous layer's outputs; the bias sums by `γ` of their absolute terms.
    fn chain(&self, start: usize, lam: Matrix, bias: Vector, upper: bool) -> Chain {
        let rows = lam.nrows();
        let mut lam = lam;
        let mut bias = bias;
        let mut slack = Vector::zeros(rows);
        let mut lam_act = vec![None; start + 1];
        let mut lam_aff = Vec::with_capacity(start + 1);
        for j in (0..=start).rev() {
            // Activation step over y_j → x_j.
            let lam_x = match &self.relax[j] {
                Some(r) => {
                    let p = lam.ncols();
                    let mut lx = Matrix::zeros(rows, p);
                    let (bs, ss) = (bias.as_mut_slice(), slack.as_mut_slice());
                    let ls = lam.as_slice();
                    let lxs = lx.as_mut_slice();
                    for c in 0..p {
                        let (a_pos, b_pos, a_neg, b_neg) = if upper {
                            (r.a_u[c], r.b_u[c], r.a_l[c], r.b_l[c])
                        } else {
                            (r.a_l[c], r.b_l[c], r.a_u[c], r.b_u[c])
                        };
                        let mag = self.pre_mag[j][c];
                        let col = &ls[c * rows..(c + 1) * rows];
                        let ocol = &mut lxs[c * rows..(c + 1) * rows];
                        for i in 0..rows {
                            let v = col[i];
                            let (a, b) = if v >= 0.0 {
                                (a_pos, b_pos)
                            } else {
                                (a_neg, b_neg)
                            };
                            let x = v * a;
                            ocol[i] = x;
                            let prod = v * b;
                            bs[i] += prod;
                            ss[i] +=
                                UNIT_ROUNDOFF * (x.abs() * mag + 2.0 * prod.abs() + bs[i].abs());
                        }
                    }
                    lam_act[j] = Some(lam);
                    lx
                }
                None => lam,
            };
            let p = lam_x.ncols();
            let lxs = lam_x.as_slice();
            if j == 0 {
                // Final step over x₀ = c₀ + G₀ε + δ₀.
                let f = self.first;
                let m = f.num_generators();
                let mut a = Matrix::zeros(rows, m);
                kernels::gemm_acc(rows, p, lxs, f.generators.as_slice(), a.as_mut_slice());
                let g = gamma(p + 2);
                let tiny = (p * (m + 2)) as f64 * ETA;
                let (bs, ss) = (bias.as_mut_slice(), slack.as_mut_slice());
                let mut abs = vec![0.0; rows];
                let mut prop = vec![0.0; rows];
                for k in 0..p {
                    let col = &lxs[k * rows..(k + 1) * rows];
                    let (ck, mk, ek) = (
                        f.center[k],
                        self.first_abs_rows[k] + f.center[k].abs(),
                        f.rounding[k],
                    );
                    for i in 0..rows {
                        let w = col[i];
                        bs[i] += w * ck;
                        abs[i] += w.abs() * mk;
                        prop[i] += w.abs() * ek;
                    }
                }
                for i in 0..rows {
                    ss[i] += g * (abs[i] + bs[i].abs()) + prop[i] + tiny;
                }
                lam_aff.push(lam_x);
                lam_aff.reverse();
                let slack = Vector::from_fn(rows, |i, _| inflate(slack[i], 8 * (start + 2) + m));
                return Chain {
                    upper,
                    start,
                    lam_act,
                    lam_aff,
                    a,
                    bias,
                    slack,
                };
            }
            // Affine step over x_j = W_j y_{j−1} + b_j.
            let layer = &self.layers[j];
            let nj = layer.weight.ncols();
            let mut next = Matrix::zeros(rows, nj);
            kernels::gemm_acc(rows, p, lxs, layer.weight.as_slice(), next.as_mut_slice());
            let mag = &self.post_mag[j - 1];
            let ws = layer.weight.as_slice();
            // `g`: the step's own products; `gc`: the concrete f64 pre-activation
            // `x_j = fl(W_j y + b_j)` (a dot product of nj + 1 terms) is off from the exact one
            // by γ_{nj+1}(Σ_l |W_kl|·mag_l + |b_k|), which its coefficient carries into the bound.
            let g = gamma(p + 2) + gamma(nj + 1);
            let tiny = (p * (2 * nj + 3)) as f64 * ETA;
            let (bs, ss) = (bias.as_mut_slice(), slack.as_mut_slice());
            for k in 0..p {
                // Σ_l |W_kl|·mag_l and |b_k|, shared by every row.
                let wm: f64 = (0..nj).map(|l| ws[l * p + k].abs() * mag[l]).sum::<f64>()
                    + layer.bias[k].abs();
                let bk = layer.bias[k];
                let col = &lxs[k * rows..(k + 1) * rows];
                for i in 0..rows {
                    bs[i] += col[i] * bk;
                    ss[i] += g * col[i].abs() * wm;
                }
            }
            for i in 0..rows {
                ss[i] += g * bs[i].abs() + tiny;
            }
            lam_aff.push(lam_x);
            lam = next;
        }
        unreachable!("the loop returns at j = 0")
    }
}

/// DeepPoly image of the state zonotope `input` under the MLP `layers` (optionally clipped to
/// `clip = (low, high)`), as an action zonotope sharing `input`'s symbols. Errors on shapes that
/// do not chain.
pub fn deeppoly(
    layers: &[Layer],
    input: &Zonotope,
    clip: Option<&(Vector, Vector)>,
) -> Result<(Zonotope, DeepPolySaved), AbsintError> {
    check_layers(layers, input.dims())?;
    let nl = layers.len();
    let first = input.affine_map(&layers[0].weight, Some(&layers[0].bias));
    let m = first.num_generators();
    let first_abs_rows = first.abs_row_sums();
    let mut bounds = vec![first.concretize()];
    let mut relax: Vec<Option<Relaxation>> = Vec::with_capacity(nl);
    let mut post: Vec<IntervalBox> = Vec::with_capacity(nl);
    let mut pre_mag: Vec<Vector> = Vec::with_capacity(nl);
    let mut post_mag: Vec<Vector> = Vec::with_capacity(nl);
    let mut chains = Vec::with_capacity(nl.saturating_sub(1));
    let mut ibp = vec![None];
    let mut chosen = vec![(Vec::new(), Vec::new())];
    for k in 0..nl {
        if k > 0 {
            let layer = &layers[k];
            let net = Net {
                layers,
                first: &first,
                first_abs_rows: &first_abs_rows,
                relax: &relax,
                pre_mag: &pre_mag,
                post_mag: &post_mag,
            };
            let mut cu = net.chain(k - 1, layer.weight.clone(), layer.bias.clone(), true);
            let mut cl = net.chain(k - 1, layer.weight.clone(), layer.bias.clone(), false);
            // The concrete pre-activation `fl(W_k y + b_k)` is off from the exact `W_k y + b_k`
            // the chains bound by at most γ_{n+1}(|b_k| + |W_k|·mag(y)).
            let concrete = concrete_affine_error(layer, &post_mag[k - 1]);
            for (i, e) in concrete.iter().enumerate() {
                cu.slack[i] = up(cu.slack[i] + e);
                cl.slack[i] = up(cl.slack[i] + e);
            }
            let (bs_hi, bs_lo) = (cu.concrete(), cl.concrete());
            // Interval bound from the previous layer's concrete post-activation bounds.
            let pb = &post[k - 1];
            let p = pb.dims();
            let mid = Vector::from_fn(p, |i, _| 0.5 * (pb.lower[i] + pb.upper[i]));
            let rad = Vector::from_fn(p, |i, _| {
                up(pb.upper[i] - mid[i]).max(up(mid[i] - pb.lower[i]))
            });
            let c = &layer.weight * &mid + &layer.bias;
            let rows = layer.weight.nrows();
            let (mut lo, mut hi) = (Vector::zeros(rows), Vector::zeros(rows));
            let (mut ch_lo, mut ch_hi) = (vec![true; rows], vec![true; rows]);
            for i in 0..rows {
                let mut r = 0.0;
                let mut abs_c = layer.bias[i].abs();
                for j in 0..p {
                    r += layer.weight[(i, j)].abs() * rad[j];
                    abs_c += (layer.weight[(i, j)] * mid[j]).abs();
                }
                let r = up(up(inflate(r, p) + dot_error(p + 1, abs_c)) + concrete[i]);
                let (ib_lo, ib_hi) = (down(c[i] - r), up(c[i] + r));
                ch_lo[i] = bs_lo[i] >= ib_lo;
                ch_hi[i] = bs_hi[i] <= ib_hi;
                lo[i] = bs_lo[i].max(ib_lo);
                hi[i] = bs_hi[i].min(ib_hi);
            }
            bounds.push(IntervalBox {
                lower: lo,
                upper: hi,
            });
            chains.push((cu, cl));
            ibp.push(Some(IbpSaved { mid, rad }));
            chosen.push((ch_lo, ch_hi));
        }
        let act = layers[k].activation;
        relax.push(match act {
            Activation::Linear => None,
            _ => Some(relax_layer(act, &bounds[k])),
        });
        let pb = post_bounds(&bounds[k], relax[k].as_ref());
        pre_mag.push(magnitude(&bounds[k]));
        post_mag.push(magnitude(&pb));
        post.push(pb);
    }
    // Output expressions.
    let last = nl - 1;
    let (output, out) = if layers[last].activation == Activation::Linear {
        if nl == 1 {
            (Output::Exact, first.clone())
        } else {
            let (cu, cl) = &chains[last - 1];
            (Output::LayerChains, action_zonotope(cu, cl, m))
        }
    } else {
        let p = layers[last].weight.nrows();
        let net = Net {
            layers,
            first: &first,
            first_abs_rows: &first_abs_rows,
            relax: &relax,
            pre_mag: &pre_mag,
            post_mag: &post_mag,
        };
        let cu = net.chain(last, Matrix::identity(p, p), Vector::zeros(p), true);
        let cl = net.chain(last, Matrix::identity(p, p), Vector::zeros(p), false);
        let z = action_zonotope(&cu, &cl, m);
        (Output::OwnChains(Box::new((cu, cl))), z)
    };
    let (out, clip_saved) = match clip {
        Some(c) => {
            let (clipped, s) = clip_rows(&out, c)?;
            (clipped, Some((out, s)))
        }
        None => (out, None),
    };
    Ok((
        out,
        DeepPolySaved {
            first,
            bounds,
            relax,
            chains,
            ibp,
            chosen,
            output,
            clip: clip_saved,
        },
    ))
}

/// `½(A_L + A_U)ε + ½(b_L + b_U) + r ⊙ ε_new` with a sound radius `r`.
fn action_zonotope(cu: &Chain, cl: &Chain, m: usize) -> Zonotope {
    let p = cu.bias.len();
    let (bu, bl) = (cu.sound_bias(), cl.sound_bias());
    let mut g = Matrix::zeros(p, m + p);
    let mut center = Vector::zeros(p);
    for i in 0..p {
        center[i] = 0.5 * (bu[i] + bl[i]);
        let (mut du, mut dl) = (0.0, 0.0);
        for j in 0..m {
            let mid = 0.5 * (cu.a[(i, j)] + cl.a[(i, j)]);
            g[(i, j)] = mid;
            du += (cu.a[(i, j)] - mid).abs();
            dl += (mid - cl.a[(i, j)]).abs();
        }
        let ru = inflate(du, 2 * m + 2) + up(bu[i] - center[i]).abs();
        let rl = inflate(dl, 2 * m + 2) + up(center[i] - bl[i]).abs();
        g[(i, m + i)] = up(up(ru.max(rl)) * (1.0 + 4.0 * UNIT_ROUNDOFF));
    }
    Zonotope::new(center, g)
}

/// Adjoints of one layer's relaxation coefficients.
#[derive(Debug, Clone)]
struct RelaxAdjoint {
    a_l: Vector,
    b_l: Vector,
    a_u: Vector,
    b_u: Vector,
}

struct Adjoints<'a> {
    relax: Vec<Option<RelaxAdjoint>>,
    first: ZonotopeAdjoint,
    layer: &'a mut [LayerAdjoint],
}

impl DeepPolySaved {
    /// Back-propagates a chain: `a_adj`, `bias_adj` are the adjoints of its result.
    fn chain_backward(
        &self,
        layers: &[Layer],
        chain: &Chain,
        a_adj: &Matrix,
        bias_adj: &Vector,
        adj: &mut Adjoints,
    ) -> Matrix {
        let f = &self.first;
        let rows = bias_adj.len();
        let n0 = f.dims();
        let ba = bias_adj.as_slice();
        // Final step: A = Λx G₀, bias += Λx c₀.
        let lx = &chain.lam_aff[0];
        let mut lam_x_adj = Matrix::zeros(rows, n0);
        let lxa = lam_x_adj.as_mut_slice();
        kernels::gemm_nt_acc(rows, n0, a_adj.as_slice(), f.generators.as_slice(), lxa);
        kernels::gemm_nt_acc(rows, n0, ba, f.center.as_slice(), lxa);
        adj.first.ensure_columns(a_adj.ncols());
        kernels::gemm_tn_acc(
            rows,
            n0,
            lx.as_slice(),
            a_adj.as_slice(),
            &mut adj.first.generators.as_mut_slice()[..n0 * a_adj.ncols()],
        );
        kernels::gemm_tn_acc(rows, n0, lx.as_slice(), ba, adj.first.center.as_mut_slice());
        let mut j = 0;
        loop {
            // Activation step j (backward): Λx = Λ⁺ a_pos + Λ⁻ a_neg; bias += Λ⁺ b_pos + Λ⁻ b_neg.
            let lam_adj = match (&chain.lam_act[j], &self.relax[j], &mut adj.relax[j]) {
                (Some(lam), Some(r), Some(ra)) => {
                    let (rows, p) = lam.shape();
                    let mut la = Matrix::zeros(rows, p);
                    for c in 0..p {
                        for i in 0..rows {
                            let v = lam[(i, c)];
                            let pos = v >= 0.0;
                            let use_upper = pos == chain.upper;
                            let (a, b) = if use_upper {
                                (r.a_u[c], r.b_u[c])
                            } else {
                                (r.a_l[c], r.b_l[c])
                            };
                            la[(i, c)] = lam_x_adj[(i, c)] * a + bias_adj[i] * b;
                            if use_upper {
                                ra.a_u[c] += lam_x_adj[(i, c)] * v;
                                ra.b_u[c] += bias_adj[i] * v;
                            } else {
                                ra.a_l[c] += lam_x_adj[(i, c)] * v;
                                ra.b_l[c] += bias_adj[i] * v;
                            }
                        }
                    }
                    la
                }
                _ => lam_x_adj,
            };
            if j == chain.start {
                return lam_adj;
            }
            // Affine step j + 1: Λ_{j} = Λx_{j+1} W_{j+1}, bias += Λx_{j+1} b_{j+1}.
            let lx = chain.lam_aff[j + 1].as_slice();
            let w = &layers[j + 1].weight;
            let pj1 = w.nrows();
            let la = &mut adj.layer[j + 1];
            kernels::gemm_tn_acc(rows, pj1, lx, lam_adj.as_slice(), la.weight.as_mut_slice());
            kernels::gemm_tn_acc(rows, pj1, lx, ba, la.bias.as_mut_slice());
            lam_x_adj = Matrix::zeros(rows, pj1);
            let lxa = lam_x_adj.as_mut_slice();
            kernels::gemm_nt_acc(rows, pj1, lam_adj.as_slice(), w.as_slice(), lxa);
            kernels::gemm_nt_acc(rows, pj1, ba, layers[j + 1].bias.as_slice(), lxa);
            j += 1;
        }
    }

    /// Backward of [`deeppoly`]: accumulates `∂L/∂(input center, generators)` into `in_adj` (if
    /// given) and `∂L/∂(W_k, b_k)` into `layer_adj[k]`.
    pub fn backward(
        &self,
        layers: &[Layer],
        input: &Zonotope,
        out_adj: &ZonotopeAdjoint,
        in_adj: Option<&mut ZonotopeAdjoint>,
        layer_adj: &mut [LayerAdjoint],
    ) {
        let nl = layers.len();
        let m = self.first.num_generators();
        let mut out_adj = out_adj.clone();
        if let Some((unclipped, s)) = &self.clip {
            let mut a = ZonotopeAdjoint::zeros_like(unclipped);
            unclipped.elementwise_backward(s, &out_adj, &mut a);
            out_adj = a;
        }
        let mut adj = Adjoints {
            relax: self
                .relax
                .iter()
                .map(|r| {
                    r.as_ref().map(|r| {
                        let n = r.a_l.len();
                        RelaxAdjoint {
                            a_l: Vector::zeros(n),
                            b_l: Vector::zeros(n),
                            a_u: Vector::zeros(n),
                            b_u: Vector::zeros(n),
                        }
                    })
                })
                .collect(),
            first: ZonotopeAdjoint::zeros_like(&self.first),
            layer: layer_adj,
        };
        // Adjoints of every layer's concrete (lower, upper) bounds.
        let mut bound_adj: Vec<(Vector, Vector)> = self
            .bounds
            .iter()
            .map(|b| (Vector::zeros(b.dims()), Vector::zeros(b.dims())))
            .collect();
        // Adjoints of the chain results of layer k ≥ 1 (upper A, upper bias, lower A, lower bias).
        let mut chain_adj: Vec<(Matrix, Vector, Matrix, Vector)> = self
            .chains
            .iter()
            .map(|(cu, _)| {
                let (r, c) = cu.a.shape();
                (
                    Matrix::zeros(r, c),
                    Vector::zeros(r),
                    Matrix::zeros(r, c),
                    Vector::zeros(r),
                )
            })
            .collect();
        // Output: center = ½(b_U + b_L), mid = ½(A_U + A_L), r = ½(Σ|A_U − A_L| + b_U − b_L).
        let output_chain_adj = |cu: &Chain, cl: &Chain| {
            let (p, _) = cu.a.shape();
            let mut au = Matrix::zeros(p, m);
            let mut al = Matrix::zeros(p, m);
            let mut bu = Vector::zeros(p);
            let mut bl = Vector::zeros(p);
            for i in 0..p {
                let r_adj = out_adj.generators[(i, m + i)];
                bu[i] = 0.5 * (out_adj.center[i] + r_adj);
                bl[i] = 0.5 * (out_adj.center[i] - r_adj);
                for j in 0..m {
                    let g = 0.5 * out_adj.generators[(i, j)];
                    let s = 0.5 * r_adj * sign(cu.a[(i, j)] - cl.a[(i, j)]);
                    au[(i, j)] = g + s;
                    al[(i, j)] = g - s;
                }
            }
            (au, bu, al, bl)
        };
        match &self.output {
            Output::Exact => {
                Zonotope::add_backward(&out_adj, &mut adj.first);
            }
            Output::LayerChains => {
                let (cu, cl) = &self.chains[nl - 2];
                chain_adj[nl - 2] = output_chain_adj(cu, cl);
            }
            Output::OwnChains(c) => {
                let (cu, cl) = c.as_ref();
                let (au, bu, al, bl) = output_chain_adj(cu, cl);
                self.chain_backward(layers, cu, &au, &bu, &mut adj);
                self.chain_backward(layers, cl, &al, &bl, &mut adj);
            }
        }
        for k in (0..nl).rev() {
            // Relaxation k → its bounds (l, u).
            if let (Some(r), Some(ra)) = (&self.relax[k], &adj.relax[k]) {
                for (i, (lo_line, hi_line)) in r.lines.iter().enumerate() {
                    let e = &r.ends[i];
                    let dl = intercept_d(lo_line, e);
                    let du = intercept_d(hi_line, e);
                    for q in 0..2 {
                        let v = ra.a_l[i] * lo_line.ds[q]
                            + ra.b_l[i] * dl[q]
                            + ra.a_u[i] * hi_line.ds[q]
                            + ra.b_u[i] * du[q];
                        if q == 0 {
                            bound_adj[k].0[i] += v;
                        } else {
                            bound_adj[k].1[i] += v;
                        }
                    }
                }
            }
            let (lo_adj, hi_adj) =
                std::mem::replace(&mut bound_adj[k], (Vector::zeros(0), Vector::zeros(0)));
            if k == 0 {
                self.first.concretize_backward(
                    lo_adj.as_slice(),
                    hi_adj.as_slice(),
                    &mut adj.first,
                );
                break;
            }
            // Bounds of layer k: back-substitution or IBP, whichever was chosen.
            let (ch_lo, ch_hi) = &self.chosen[k];
            let (cu, cl) = &self.chains[k - 1];
            let ca = &mut chain_adj[k - 1];
            let rows = lo_adj.len();
            let mut ibp_c = Vector::zeros(rows);
            let mut ibp_r = Vector::zeros(rows);
            for i in 0..rows {
                if ch_hi[i] {
                    ca.1[i] += hi_adj[i];
                    for j in 0..m {
                        ca.0[(i, j)] += hi_adj[i] * sign(cu.a[(i, j)]);
                    }
                } else {
                    ibp_c[i] += hi_adj[i];
                    ibp_r[i] += hi_adj[i];
                }
                if ch_lo[i] {
                    ca.3[i] += lo_adj[i];
                    for j in 0..m {
                        ca.2[(i, j)] -= lo_adj[i] * sign(cl.a[(i, j)]);
                    }
                } else {
                    ibp_c[i] += lo_adj[i];
                    ibp_r[i] -= lo_adj[i];
                }
            }
            if let Some(ib) = &self.ibp[k] {
                if ibp_c.iter().chain(ibp_r.iter()).any(|v| *v != 0.0) {
                    let w = &layers[k].weight;
                    let la = &mut adj.layer[k];
                    la.bias += &ibp_c;
                    la.weight.ger(1.0, &ibp_c, &ib.mid, 1.0);
                    for i in 0..w.nrows() {
                        for j in 0..w.ncols() {
                            la.weight[(i, j)] += ibp_r[i] * sign(w[(i, j)]) * ib.rad[j];
                        }
                    }
                    let mid_adj = w.transpose() * &ibp_c;
                    let rad_adj = w.abs().transpose() * &ibp_r;
                    let prev = self.relax[k - 1].as_ref();
                    for j in 0..w.ncols() {
                        let ylo_adj = 0.5 * (mid_adj[j] - rad_adj[j]);
                        let yhi_adj = 0.5 * (mid_adj[j] + rad_adj[j]);
                        let (dl, du) =
                            prev.map_or((1.0, 1.0), |r| (r.ends[j].d[0], r.ends[j].d[1]));
                        bound_adj[k - 1].0[j] += ylo_adj * dl;
                        bound_adj[k - 1].1[j] += yhi_adj * du;
                    }
                }
            }
            let empty = (
                Matrix::zeros(0, 0),
                Vector::zeros(0),
                Matrix::zeros(0, 0),
                Vector::zeros(0),
            );
            let (au, bu, al, bl) = std::mem::replace(&mut chain_adj[k - 1], empty);
            let lam_u = self.chain_backward(layers, cu, &au, &bu, &mut adj);
            let lam_l = self.chain_backward(layers, cl, &al, &bl, &mut adj);
            // The chain started from Λ = W_k, bias = b_k.
            let la = &mut adj.layer[k];
            la.weight += &lam_u;
            la.weight += &lam_l;
            la.bias += &bu;
            la.bias += &bl;
        }
        input.affine_map_backward(
            &layers[0].weight,
            &adj.first,
            in_adj,
            Some(&mut adj.layer[0].weight),
            Some(&mut adj.layer[0].bias),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::absint::deepz::deepz;
    use crate::absint::testutil::*;
    use crate::absint::Interval;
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
}
