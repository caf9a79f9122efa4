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
use super::zonotope::{
    copy_matrix, copy_vector, row_bounds, shape_matrix, sign, zero_matrix, zero_vector,
    ElementwiseSaved, Scratch, Zonotope, ZonotopeAdjoint,
};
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

impl Relaxation {
    fn empty() -> Relaxation {
        Relaxation {
            a_l: Vector::zeros(0),
            b_l: Vector::zeros(0),
            a_u: Vector::zeros(0),
            b_u: Vector::zeros(0),
            lines: Vec::new(),
            ends: Vec::new(),
        }
    }
}

/// Saved interval-propagation bound of one layer.
#[derive(Debug, Clone)]
struct IbpSaved {
    mid: Vector,
    rad: Vector,
}

/// An empty box (a buffer to be filled).
fn empty_box() -> IntervalBox {
    IntervalBox {
        lower: Vector::zeros(0),
        upper: Vector::zeros(0),
    }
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
    /// A chain with no steps yet (the buffers for [`Net::chain_into`]).
    fn empty() -> Chain {
        Chain {
            upper: true,
            start: 0,
            lam_act: Vec::new(),
            lam_aff: Vec::new(),
            a: Matrix::zeros(0, 0),
            bias: Vector::zeros(0),
            slack: Vector::zeros(0),
        }
    }

    /// Row `i`'s sound bias: `bias ± slack`.
    fn sound_bias(&self, i: usize) -> f64 {
        if self.upper {
            up(self.bias[i] + self.slack[i])
        } else {
            down(self.bias[i] - self.slack[i])
        }
    }

    /// The concrete bound `max/min over ε` of each row, rounded outward, into `out`.
    fn concrete_into(&self, out: &mut Vec<f64>) {
        let (rows, m) = self.a.shape();
        out.clear();
        out.resize(rows, 0.0);
        kernels::abs_row_sums_acc(rows, self.a.as_slice(), out);
        for (i, o) in out.iter_mut().enumerate() {
            let b = self.sound_bias(i);
            let s = inflate(*o, m);
            *o = if self.upper { up(b + s) } else { down(b - s) };
        }
    }
}

/// How the output expressions were obtained.
#[derive(Debug, Clone)]
enum Output {
    /// One linear layer: the action is the zonotope `x₀` itself.
    Exact,
    /// Last layer linear: its pre-activation chains are the output expressions.
    LayerChains,
    /// Last layer nonlinear: chains from the identity over its post-activation (in
    /// [`DeepPolySaved::own`]).
    OwnChains,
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
    /// The output chains of [`Output::OwnChains`] (a kept buffer otherwise).
    own: Box<(Chain, Chain)>,
    /// The unclipped output and the clip's enclosures, when clipping.
    clip: Option<(Zonotope, ElementwiseSaved)>,
    /// Whether [`DeepPolySaved::release_recomputable`] gave away the generators of
    /// [`DeepPolySaved::first`] (the backward recomputes them) and the chains' result matrices
    /// (the backward reads only their signs, kept in `signs`).
    released: bool,
    signs: ResultSigns,
}

/// What the backward reads of the chains' results `A`: their signs (the subgradient of the
/// concrete bounds' `Σ|A|`), one byte per entry instead of eight.
#[derive(Debug, Clone, Default)]
struct ResultSigns {
    /// Per layer k ≥ 1 (index k − 1): `sign(A)` of the upper and the lower chain (rows × m,
    /// column-major, as `A`).
    chains: Vec<(Vec<i8>, Vec<i8>)>,
    /// `sign(A_U − A_L)` of the output chains (p × m), for the radius of the action.
    output: Vec<i8>,
}

/// `sign(x)` as a byte: `f64::from` of it is exactly [`sign`]`(x)` (−1, +0 or 1; 0 for NaN).
#[inline]
fn sign_byte(x: f64) -> i8 {
    i8::from(x > 0.0) - i8::from(x < 0.0)
}

impl ResultSigns {
    /// The signs of `saved`'s chain results (which must still hold them).
    fn fill(&mut self, saved: &DeepPolySaved) {
        let of = |a: &Matrix, out: &mut Vec<i8>| {
            out.resize(a.len(), 0);
            kernels::sign_bytes(a.as_slice(), out);
        };
        self.chains
            .resize_with(saved.chains.len(), Default::default);
        for ((su, sl), (cu, cl)) in self.chains.iter_mut().zip(&saved.chains) {
            of(&cu.a, su);
            of(&cl.a, sl);
        }
        let output = match saved.output {
            Output::Exact => None,
            Output::LayerChains => saved.chains.last(),
            Output::OwnChains => Some(&*saved.own),
        };
        match output {
            Some((cu, cl)) => {
                let (u, l) = (cu.a.as_slice(), cl.a.as_slice());
                self.output.resize(u.len(), 0);
                for ((o, &u), &l) in self.output.iter_mut().zip(u).zip(l) {
                    *o = sign_byte(u - l);
                }
            }
            None => self.output.clear(),
        }
    }
}

/// The forward pass's own buffers, which its backward does not read: one set per thread
/// ([`FORWARD_WORK`]), not one per saved state, so that a taped closed loop's saved states hold
/// only what the backward reads (a smaller tape) and every step's forward writes into the same
/// few hot buffers.
#[derive(Debug, Clone)]
struct ForwardWork {
    first_abs_rows: Vector,
    post: Vec<IntervalBox>,
    pre_mag: Vec<Vector>,
    post_mag: Vec<Vector>,
    concrete: Vec<f64>,
    bs_hi: Vec<f64>,
    bs_lo: Vec<f64>,
    ibp_center: Vector,
    identity: Matrix,
    zero_bias: Vec<f64>,
}

impl ForwardWork {
    fn new() -> ForwardWork {
        ForwardWork {
            first_abs_rows: Vector::zeros(0),
            post: Vec::new(),
            pre_mag: Vec::new(),
            post_mag: Vec::new(),
            concrete: Vec::new(),
            bs_hi: Vec::new(),
            bs_lo: Vec::new(),
            ibp_center: Vector::zeros(0),
            identity: Matrix::zeros(0, 0),
            zero_bias: Vec::new(),
        }
    }
}

thread_local! {
    /// The [`ForwardWork`] of [`deeppoly_into`] (per thread, so rayon workers never share).
    static FORWARD_WORK: std::cell::RefCell<ForwardWork> =
        std::cell::RefCell::new(ForwardWork::new());
}

impl DeepPolySaved {
    /// Nothing saved yet: the buffers for [`deeppoly_into`].
    pub fn empty() -> DeepPolySaved {
        DeepPolySaved {
            first: Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0)),
            bounds: Vec::new(),
            relax: Vec::new(),
            chains: Vec::new(),
            ibp: Vec::new(),
            chosen: Vec::new(),
            output: Output::Exact,
            own: Box::new((Chain::empty(), Chain::empty())),
            clip: None,
            released: false,
            signs: ResultSigns::default(),
        }
    }

    /// Hands the largest matrices of the saved state to this thread's spare buffers: the
    /// generators of `x₀ = W₁ s + b₁` (n₁ × m) and every chain's result `A` (rows × m). `x₀`'s
    /// generators are an exact function of the input zonotope, and the backward recomputes them
    /// with the same kernel on the same operands; of the results `A` the backward reads only
    /// the signs, which are kept (one byte per entry). So the gradient is the same bit for bit.
    /// A closed loop calls this on every taped step: it cuts the saved state of a step by more
    /// than half (a 200-step tape then nearly fits the core's cache), and the next step's
    /// forward writes into the same few hot buffers. The concrete bounds and the action are
    /// computed before and are unaffected.
    pub fn release_recomputable(&mut self) {
        if self.released {
            return;
        }
        let mut signs = std::mem::take(&mut self.signs);
        signs.fill(self);
        self.signs = signs;
        SPARE_MATRICES.with(|cell| {
            let mut spare = cell.borrow_mut();
            let mut give = |m: &mut Matrix| {
                if !m.is_empty() && spare.len() < SPARE_CAPACITY {
                    spare.push(std::mem::replace(m, Matrix::zeros(0, 0)));
                }
            };
            give(&mut self.first.generators);
            for (cu, cl) in self.chains.iter_mut() {
                give(&mut cu.a);
                give(&mut cl.a);
            }
            let (cu, cl) = &mut *self.own;
            give(&mut cu.a);
            give(&mut cl.a);
        });
        self.released = true;
    }
}

#[cfg(test)]
impl DeepPolySaved {
    /// Bytes of heap this saved state holds (buffer capacities), for the tape-size tests.
    pub(crate) fn heap_bytes(&self) -> usize {
        use std::mem::size_of;
        let mat = |x: &Matrix| x.data.as_vec().capacity() * 8;
        let vec = |x: &Vector| x.data.as_vec().capacity() * 8;
        let zon = |z: &Zonotope| vec(&z.center) + mat(&z.generators) + vec(&z.rounding);
        let bx = |b: &IntervalBox| vec(&b.lower) + vec(&b.upper);
        let chain = |c: &Chain| {
            c.lam_act.iter().flatten().map(mat).sum::<usize>()
                + c.lam_act.capacity() * size_of::<Option<Matrix>>()
                + c.lam_aff.iter().map(mat).sum::<usize>()
                + c.lam_aff.capacity() * size_of::<Matrix>()
                + mat(&c.a)
                + vec(&c.bias)
                + vec(&c.slack)
        };
        zon(&self.first)
            + self.bounds.iter().map(bx).sum::<usize>()
            + self
                .relax
                .iter()
                .flatten()
                .map(|r| {
                    vec(&r.a_l)
                        + vec(&r.b_l)
                        + vec(&r.a_u)
                        + vec(&r.b_u)
                        + r.lines.capacity() * size_of::<(Line, Line)>()
                        + r.ends.capacity() * size_of::<Endpoints>()
                })
                .sum::<usize>()
            + self
                .chains
                .iter()
                .map(|(u, l)| chain(u) + chain(l))
                .sum::<usize>()
            + self
                .ibp
                .iter()
                .flatten()
                .map(|i| vec(&i.mid) + vec(&i.rad))
                .sum::<usize>()
            + self
                .chosen
                .iter()
                .map(|(l, u)| l.capacity() + u.capacity())
                .sum::<usize>()
            + chain(&self.own.0)
            + chain(&self.own.1)
            + self.clip.as_ref().map_or(0, |(z, e)| {
                zon(z) + e.bounds.capacity() * size_of::<crate::absint::LinearBound>()
            })
            + self
                .signs
                .chains
                .iter()
                .map(|(u, l)| u.capacity() + l.capacity())
                .sum::<usize>()
            + self.signs.output.capacity()
    }
}

/// Most matrices kept in one thread's [`SPARE_MATRICES`].
const SPARE_CAPACITY: usize = 64;

thread_local! {
    /// Matrices given away by [`DeepPolySaved::release_recomputable`], for the next forward to
    /// write into (per thread, so rayon workers never share).
    static SPARE_MATRICES: std::cell::RefCell<Vec<Matrix>> =
        const { std::cell::RefCell::new(Vec::new()) };
}

/// Gives `m` a spare buffer when it has none (it is about to be overwritten), so that a
/// forward after [`DeepPolySaved::release_recomputable`] allocates nothing.
fn reclaim(m: &mut Matrix) {
    if m.is_empty() {
        if let Some(spare) = SPARE_MATRICES.with(|cell| cell.borrow_mut().pop()) {
            *m = spare;
        }
    }
}

/// The result `A = Λx G₀` of a chain's final step (over `x₀ = c₀ + G₀ε + δ₀`), into `out`
/// (overwritten: [`kernels::gemm_set`], the values of zeroing and accumulating).
fn chain_result_into(lam_x: &Matrix, first: &Zonotope, out: &mut Matrix) {
    let (rows, p) = lam_x.shape();
    let m = first.num_generators();
    shape_matrix(out, rows, m);
    kernels::gemm_set(
        rows,
        p,
        lam_x.as_slice(),
        first.generators.as_slice(),
        out.as_mut_slice(),
    );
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

/// The relaxation of a layer with pre-activation bounds `b`, into `r` (its buffers reused).
fn relax_layer_into(act: Activation, b: &IntervalBox, r: &mut Relaxation) {
    let n = b.dims();
    zero_vector(&mut r.a_l, n);
    zero_vector(&mut r.b_l, n);
    zero_vector(&mut r.a_u, n);
    zero_vector(&mut r.b_u, n);
    r.lines.clear();
    r.ends.clear();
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
}

/// Outward bounds of the post-activation of a monotone activation (`relax` holds the values at
/// the endpoints for nonlinear layers), into `out`.
fn post_bounds_into(b: &IntervalBox, relax: Option<&Relaxation>, out: &mut IntervalBox) {
    match relax {
        None => {
            copy_vector(&mut out.lower, b.lower.as_slice());
            copy_vector(&mut out.upper, b.upper.as_slice());
        }
        Some(r) => {
            let n = b.dims();
            zero_vector(&mut out.lower, n);
            zero_vector(&mut out.upper, n);
            // LIBM_ULPS for libm's error at the endpoint, as many again for the concrete
            // activation's own libm error at any point of the range.
            for i in 0..n {
                out.lower[i] = down_n(r.ends[i].g[0], 2 * LIBM_ULPS);
                out.upper[i] = up_n(r.ends[i].g[1], 2 * LIBM_ULPS);
            }
        }
    }
}

/// Per neuron of `layer`, a bound on `|fl(W y + b) − (W y + b)|` for every `y` with
/// `|y| ≤ mag` (the concrete f64 pre-activation, a dot product of `n + 1` terms), into `out`.
fn concrete_affine_error_into(layer: &Layer, mag: &Vector, out: &mut Vec<f64>) {
    let (rows, n) = layer.weight.shape();
    let g = gamma(n + 1);
    out.clear();
    out.extend((0..rows).map(|i| {
        let s: f64 = layer.bias[i].abs()
            + (0..n)
                .map(|j| layer.weight[(i, j)].abs() * mag[j])
                .sum::<f64>();
        up(g * inflate(s, 2 * n + 1) + (n + 1) as f64 * ETA)
    }));
}

/// `max(|lower|, |upper|)` per coordinate, into `out`.
fn magnitude_into(b: &IntervalBox, out: &mut Vector) {
    zero_vector(out, b.dims());
    for i in 0..b.dims() {
        out[i] = b.lower[i].abs().max(b.upper[i].abs());
    }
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
    fn chain_into(&self, start: usize, lam0: &Matrix, bias0: &[f64], upper: bool, c: &mut Chain) {
        // The row count as a literal for the common sizes: the body is inlined into each arm,
        // so its loops over the rows are unrolled for that count (the same operations).
        macro_rules! rows {
            ($rows:expr) => {
                self.chain_rows_into($rows, start, lam0, bias0, upper, c)
            };
        }
        kernels::unrolled_for!(lam0.nrows(), rows)
    }

    /// [`Net::chain_into`] for `rows = lam0.nrows()`.
    #[inline(always)]
    fn chain_rows_into(
        &self,
        rows: usize,
        start: usize,
        lam0: &Matrix,
        bias0: &[f64],
        upper: bool,
        c: &mut Chain,
    ) {
        c.upper = upper;
        c.start = start;
        c.lam_act.resize_with(start + 1, || None);
        c.lam_aff.resize_with(start + 1, || Matrix::zeros(0, 0));
        copy_vector(&mut c.bias, bias0);
        zero_vector(&mut c.slack, rows);
        // `Λ` over `y_j` lives in `lam_act[j]` for a nonlinear layer j, else directly in
        // `lam_aff[j]` (the activation step is then the identity).
        {
            let slot = if self.relax[start].is_some() {
                c.lam_act[start].get_or_insert_with(|| Matrix::zeros(0, 0))
            } else {
                c.lam_act[start] = None;
                &mut c.lam_aff[start]
            };
            copy_matrix(slot, lam0);
        }
        for j in (0..=start).rev() {
            // Activation step over y_j → x_j.
            if let Some(r) = &self.relax[j] {
                let lam = c.lam_act[j]
                    .as_ref()
                    .expect("a nonlinear layer's coefficients are in lam_act");
                let p = lam.ncols();
                let lx = &mut c.lam_aff[j];
                // Every entry is written below (`ocol[i] = x`), so no zeroing pass.
                shape_matrix(lx, rows, p);
                let (bs, ss) = (c.bias.as_mut_slice(), c.slack.as_mut_slice());
                let ls = lam.as_slice();
                let lxs = lx.as_mut_slice();
                for col_index in 0..p {
                    let (a_pos, b_pos, a_neg, b_neg) = if upper {
                        (
                            r.a_u[col_index],
                            r.b_u[col_index],
                            r.a_l[col_index],
                            r.b_l[col_index],
                        )
                    } else {
                        (
                            r.a_l[col_index],
                            r.b_l[col_index],
                            r.a_u[col_index],
                            r.b_u[col_index],
                        )
                    };
                    let mag = self.pre_mag[j][col_index];
                    let col = &ls[col_index * rows..(col_index + 1) * rows];
                    let ocol = &mut lxs[col_index * rows..(col_index + 1) * rows];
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
                        ss[i] += UNIT_ROUNDOFF * (x.abs() * mag + 2.0 * prod.abs() + bs[i].abs());
                    }
                }
            }
            let (lower_aff, upper_aff) = c.lam_aff.split_at_mut(j);
            let lam_x = &upper_aff[0];
            let p = lam_x.ncols();
            let lxs = lam_x.as_slice();
            if j == 0 {
                // Final step over x₀ = c₀ + G₀ε + δ₀.
                let f = self.first;
                let m = f.num_generators();
                reclaim(&mut c.a);
                chain_result_into(lam_x, f, &mut c.a);
                let g = gamma(p + 2);
                let tiny = (p * (m + 2)) as f64 * ETA;
                let (bs, ss) = (c.bias.as_mut_slice(), c.slack.as_mut_slice());
                let mut abs_s = Scratch::new(rows);
                let mut prop_s = Scratch::new(rows);
                let (abs, prop) = (abs_s.get(), prop_s.get());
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
                for v in ss.iter_mut() {
                    *v = inflate(*v, 8 * (start + 2) + m);
                }
                return;
            }
            // Affine step over x_j = W_j y_{j−1} + b_j.
            let layer = &self.layers[j];
            let nj = layer.weight.ncols();
            let next = if self.relax[j - 1].is_some() {
                c.lam_act[j - 1].get_or_insert_with(|| Matrix::zeros(0, 0))
            } else {
                c.lam_act[j - 1] = None;
                &mut lower_aff[j - 1]
            };
            // `gemm_set`: the values of zeroing `next` and accumulating (`gemm_acc`), bit for bit.
            shape_matrix(next, rows, nj);
            kernels::gemm_set(rows, p, lxs, layer.weight.as_slice(), next.as_mut_slice());
            let mag = &self.post_mag[j - 1].as_slice()[..nj];
            let ws = layer.weight.as_slice();
            // `g`: the step's own products; `gc`: the concrete f64 pre-activation
            // `x_j = fl(W_j y + b_j)` (a dot product of nj + 1 terms) is off from the exact one
            // by γ_{nj+1}(Σ_l |W_kl|·mag_l + |b_k|), which its coefficient carries into the bound.
            let g = gamma(p + 2) + gamma(nj + 1);
            let tiny = (p * (2 * nj + 3)) as f64 * ETA;
            let (bs, ss) = (c.bias.as_mut_slice(), c.slack.as_mut_slice());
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
        }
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
    let mut out = Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0));
    let mut saved = DeepPolySaved::empty();
    deeppoly_into(layers, input, clip, &mut out, &mut saved)?;
    Ok((out, saved))
}

/// [`deeppoly`] into existing buffers: `out` and `saved` (from an earlier call, of any shapes)
/// keep their allocations, so a closed loop that runs it every step allocates (almost) nothing
/// once the shapes have settled. The result is the same bit for bit as [`deeppoly`]'s: every
/// buffer is overwritten or zeroed before it is read, and the arithmetic is the same code. On an
/// error, `out` and `saved` hold no meaningful value.
pub fn deeppoly_into(
    layers: &[Layer],
    input: &Zonotope,
    clip: Option<&(Vector, Vector)>,
    out: &mut Zonotope,
    s: &mut DeepPolySaved,
) -> Result<(), AbsintError> {
    FORWARD_WORK.with(|cell| match cell.try_borrow_mut() {
        Ok(mut w) => deeppoly_with(layers, input, clip, out, s, &mut w),
        // Only a re-entrant call (none today) would find the buffers taken.
        Err(_) => deeppoly_with(layers, input, clip, out, s, &mut ForwardWork::new()),
    })
}

/// [`deeppoly_into`] with the forward's own buffers `w` (every one is overwritten or zeroed
/// before it is read, so their earlier contents and shapes do not matter).
fn deeppoly_with(
    layers: &[Layer],
    input: &Zonotope,
    clip: Option<&(Vector, Vector)>,
    out: &mut Zonotope,
    s: &mut DeepPolySaved,
    w: &mut ForwardWork,
) -> Result<(), AbsintError> {
    check_layers(layers, input.dims())?;
    let nl = layers.len();
    s.released = false;
    reclaim(&mut s.first.generators);
    Zonotope::affine_sum_into(
        &[(&layers[0].weight, input)],
        Some(&layers[0].bias),
        &mut s.first,
    );
    let m = s.first.num_generators();
    // `Zonotope::abs_row_sums`, into the kept buffer.
    zero_vector(&mut w.first_abs_rows, s.first.dims());
    s.first.abs_row_sums_into(w.first_abs_rows.as_mut_slice());
    s.bounds.resize_with(nl, empty_box);
    {
        // `Zonotope::concretize_into` from the row sums just computed (the same sums, so the
        // same box, without a second pass over the generators).
        let (n, f, b0) = (s.first.dims(), &s.first, &mut s.bounds[0]);
        zero_vector(&mut b0.lower, n);
        zero_vector(&mut b0.upper, n);
        let fac = 1.0 + gamma(m + 2);
        for i in 0..n {
            let (lo, hi) = row_bounds(f.center[i], w.first_abs_rows[i], f.rounding[i], fac);
            b0.lower[i] = lo;
            b0.upper[i] = hi;
        }
    }
    s.relax.resize_with(nl, || None);
    w.post.resize_with(nl, empty_box);
    w.pre_mag.resize_with(nl, || Vector::zeros(0));
    w.post_mag.resize_with(nl, || Vector::zeros(0));
    s.chains
        .resize_with(nl - 1, || (Chain::empty(), Chain::empty()));
    s.ibp.resize_with(nl, || None);
    s.ibp[0] = None;
    s.chosen.resize_with(nl, || (Vec::new(), Vec::new()));
    s.chosen[0].0.clear();
    s.chosen[0].1.clear();
    for k in 0..nl {
        if k > 0 {
            let layer = &layers[k];
            let net = Net {
                layers,
                first: &s.first,
                first_abs_rows: &w.first_abs_rows,
                relax: &s.relax,
                pre_mag: &w.pre_mag,
                post_mag: &w.post_mag,
            };
            let (cu, cl) = &mut s.chains[k - 1];
            net.chain_into(k - 1, &layer.weight, layer.bias.as_slice(), true, cu);
            net.chain_into(k - 1, &layer.weight, layer.bias.as_slice(), false, cl);
            // The concrete pre-activation `fl(W_k y + b_k)` is off from the exact `W_k y + b_k`
            // the chains bound by at most γ_{n+1}(|b_k| + |W_k|·mag(y)).
            concrete_affine_error_into(layer, &w.post_mag[k - 1], &mut w.concrete);
            let concrete = &w.concrete;
            for (i, e) in concrete.iter().enumerate() {
                cu.slack[i] = up(cu.slack[i] + e);
                cl.slack[i] = up(cl.slack[i] + e);
            }
            cu.concrete_into(&mut w.bs_hi);
            cl.concrete_into(&mut w.bs_lo);
            let (bs_hi, bs_lo) = (&w.bs_hi, &w.bs_lo);
            // Interval bound from the previous layer's concrete post-activation bounds.
            let pb = &w.post[k - 1];
            let p = pb.dims();
            let ib = s.ibp[k].get_or_insert_with(|| IbpSaved {
                mid: Vector::zeros(0),
                rad: Vector::zeros(0),
            });
            zero_vector(&mut ib.mid, p);
            zero_vector(&mut ib.rad, p);
            for i in 0..p {
                ib.mid[i] = 0.5 * (pb.lower[i] + pb.upper[i]);
            }
            for i in 0..p {
                ib.rad[i] = up(pb.upper[i] - ib.mid[i]).max(up(ib.mid[i] - pb.lower[i]));
            }
            let (mid, rad) = (&ib.mid, &ib.rad);
            // `W_k·mid + b_k` (the product as nalgebra's `*` computes it: a gemv).
            let rows = layer.weight.nrows();
            zero_vector(&mut w.ibp_center, rows);
            w.ibp_center.gemv(1.0, &layer.weight, mid, 0.0);
            w.ibp_center += &layer.bias;
            let c = &w.ibp_center;
            let bk = &mut s.bounds[k];
            zero_vector(&mut bk.lower, rows);
            zero_vector(&mut bk.upper, rows);
            let (ch_lo, ch_hi) = &mut s.chosen[k];
            ch_lo.clear();
            ch_lo.resize(rows, true);
            ch_hi.clear();
            ch_hi.resize(rows, true);
            // `W_k` column-major (rows × p) as a slice: entry (i, j) at j·rows + i, read
            // without nalgebra's per-index shape checks.
            let ws = &layer.weight.as_slice()[..rows * p];
            let (rad, mid) = (&rad.as_slice()[..p], &mid.as_slice()[..p]);
            for i in 0..rows {
                let mut r = 0.0;
                let mut abs_c = layer.bias[i].abs();
                for j in 0..p {
                    let wij = ws[j * rows + i];
                    r += wij.abs() * rad[j];
                    abs_c += (wij * mid[j]).abs();
                }
                let r = up(up(inflate(r, p) + dot_error(p + 1, abs_c)) + concrete[i]);
                let (ib_lo, ib_hi) = (down(c[i] - r), up(c[i] + r));
                ch_lo[i] = bs_lo[i] >= ib_lo;
                ch_hi[i] = bs_hi[i] <= ib_hi;
                bk.lower[i] = bs_lo[i].max(ib_lo);
                bk.upper[i] = bs_hi[i].min(ib_hi);
            }
        }
        let act = layers[k].activation;
        match act {
            Activation::Linear => s.relax[k] = None,
            _ => relax_layer_into(
                act,
                &s.bounds[k],
                s.relax[k].get_or_insert_with(Relaxation::empty),
            ),
        }
        post_bounds_into(&s.bounds[k], s.relax[k].as_ref(), &mut w.post[k]);
        magnitude_into(&s.bounds[k], &mut w.pre_mag[k]);
        magnitude_into(&w.post[k], &mut w.post_mag[k]);
    }
    // Output expressions (into the unclipped buffer when clipping).
    let mut unclipped = match (clip, s.clip.take()) {
        (Some(_), Some((z, _))) => Some(z),
        (Some(_), None) => Some(Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0))),
        (None, _) => None,
    };
    let target = unclipped.as_mut().unwrap_or(&mut *out);
    let last = nl - 1;
    s.output = if layers[last].activation == Activation::Linear {
        if nl == 1 {
            *target = s.first.clone();
            Output::Exact
        } else {
            let (cu, cl) = &s.chains[last - 1];
            action_zonotope_into(cu, cl, m, target);
            Output::LayerChains
        }
    } else {
        let p = layers[last].weight.nrows();
        zero_matrix(&mut w.identity, p, p);
        w.identity.fill_with_identity();
        w.zero_bias.clear();
        w.zero_bias.resize(p, 0.0);
        let net = Net {
            layers,
            first: &s.first,
            first_abs_rows: &w.first_abs_rows,
            relax: &s.relax,
            pre_mag: &w.pre_mag,
            post_mag: &w.post_mag,
        };
        let (cu, cl) = &mut *s.own;
        net.chain_into(last, &w.identity, &w.zero_bias, true, cu);
        net.chain_into(last, &w.identity, &w.zero_bias, false, cl);
        action_zonotope_into(cu, cl, m, target);
        Output::OwnChains
    };
    if let (Some(c), Some(unclipped)) = (clip, unclipped) {
        let (clipped, cs) = clip_rows(&unclipped, c)?;
        *out = clipped;
        s.clip = Some((unclipped, cs));
    }
    Ok(())
}

/// `½(A_L + A_U)ε + ½(b_L + b_U) + r ⊙ ε_new` with a sound radius `r`, into `out`.
fn action_zonotope_into(cu: &Chain, cl: &Chain, m: usize, out: &mut Zonotope) {
    let p = cu.bias.len();
    zero_matrix(&mut out.generators, p, m + p);
    zero_vector(&mut out.center, p);
    zero_vector(&mut out.rounding, p);
    let (g, center) = (out.generators.as_mut_slice(), &mut out.center);
    let (au, al) = (cu.a.as_slice(), cl.a.as_slice());
    for i in 0..p {
        let (bu, bl) = (cu.sound_bias(i), cl.sound_bias(i));
        center[i] = 0.5 * (bu + bl);
        let (mut du, mut dl) = (0.0, 0.0);
        // Row i of the column-major p × m matrices: entries i, i + p, i + 2p, …
        let row_u = au.iter().skip(i).step_by(p);
        let row_l = al.iter().skip(i).step_by(p);
        for ((&u, &l), gv) in row_u
            .zip(row_l)
            .zip(g.iter_mut().skip(i).step_by(p))
            .take(m)
        {
            let mid = 0.5 * (u + l);
            *gv = mid;
            du += (u - mid).abs();
            dl += (mid - l).abs();
        }
        let ru = inflate(du, 2 * m + 2) + up(bu - center[i]).abs();
        let rl = inflate(dl, 2 * m + 2) + up(center[i] - bl).abs();
        g[(m + i) * p + i] = up(up(ru.max(rl)) * (1.0 + 4.0 * UNIT_ROUNDOFF));
    }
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
    relax: &'a mut [Option<RelaxAdjoint>],
    first: &'a mut ZonotopeAdjoint,
    layer: &'a mut [LayerAdjoint],
}

/// The adjoints of a chain's result: upper A, upper bias, lower A, lower bias.
type ChainPairAdjoint = (Matrix, Vector, Matrix, Vector);

/// Buffers of [`DeepPolySaved::backward`], reused from call to call (see [`BACKWARD_SCRATCH`]).
struct BackwardScratch {
    /// `∂L/∂(unclipped output)`, when clipping.
    unclipped: ZonotopeAdjoint,
    relax: Vec<Option<RelaxAdjoint>>,
    first: ZonotopeAdjoint,
    /// Adjoints of every layer's concrete (lower, upper) bounds.
    bound_adj: Vec<(Vector, Vector)>,
    /// Adjoints of the chain results of layer k ≥ 1.
    chain_adj: Vec<ChainPairAdjoint>,
    /// Adjoints of the output chains of [`Output::OwnChains`].
    own_adj: ChainPairAdjoint,
    /// The two coefficient adjoints of [`DeepPolySaved::chain_backward`].
    lam: (Matrix, Matrix),
    ibp_c: Vector,
    ibp_r: Vector,
    /// `x₀` with its generators recomputed, after [`DeepPolySaved::release_recomputable`].
    first_x: Zonotope,
    /// The signs of the chains' results, when the saved state still holds the results.
    signs: ResultSigns,
}

impl BackwardScratch {
    fn new() -> BackwardScratch {
        let pair = || {
            (
                Matrix::zeros(0, 0),
                Vector::zeros(0),
                Matrix::zeros(0, 0),
                Vector::zeros(0),
            )
        };
        BackwardScratch {
            unclipped: ZonotopeAdjoint::zeros(0, 0),
            relax: Vec::new(),
            first: ZonotopeAdjoint::zeros(0, 0),
            bound_adj: Vec::new(),
            chain_adj: Vec::new(),
            own_adj: pair(),
            lam: (Matrix::zeros(0, 0), Matrix::zeros(0, 0)),
            ibp_c: Vector::zeros(0),
            ibp_r: Vector::zeros(0),
            first_x: Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0)),
            signs: ResultSigns::default(),
        }
    }
}

thread_local! {
    /// The buffers [`DeepPolySaved::backward`] reuses: a closed loop runs it once per step with
    /// the same shapes, and allocating its dozens of small adjoints every time cost more than
    /// its products. Per thread, so rayon workers never share.
    static BACKWARD_SCRATCH: std::cell::RefCell<BackwardScratch> =
        std::cell::RefCell::new(BackwardScratch::new());
}

/// A pair of chain adjoints shaped like `cu.a` (rows × m) in `out`'s buffers, for a caller that
/// overwrites every entry of the two matrices (the bias adjoints, which are accumulated, are
/// zeroed).
fn shape_pair(out: &mut ChainPairAdjoint, rows: usize, m: usize) {
    shape_matrix(&mut out.0, rows, m);
    zero_vector(&mut out.1, rows);
    shape_matrix(&mut out.2, rows, m);
    zero_vector(&mut out.3, rows);
}

/// `∂/∂A` of the concrete bounds of one layer: `±adj·sign(A)` on the rows back-substitution
/// chose, added into the chain results' adjoints `a_hi`, `a_lo` (rows × m, column-major), or,
/// when `fresh`, written as `0 ± x` (what adding to a zeroed buffer gives, bit for bit, signed
/// zeros included; the other rows 0). Every entry is updated once, so the order changes nothing.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn bound_rows_adj(
    rows: usize,
    fresh: bool,
    ch_hi: &[bool],
    ch_lo: &[bool],
    hi_s: &[f64],
    lo_s: &[f64],
    sua: &[i8],
    sla: &[i8],
    a_hi: &mut [f64],
    a_lo: &mut [f64],
    m: usize,
) {
    if rows == 0 {
        return;
    }
    let (ch_hi, ch_lo) = (&ch_hi[..rows], &ch_lo[..rows]);
    let (hi_s, lo_s) = (&hi_s[..rows], &lo_s[..rows]);
    let cols = a_hi[..rows * m]
        .chunks_exact_mut(rows)
        .zip(a_lo[..rows * m].chunks_exact_mut(rows))
        .zip(sua[..rows * m].chunks_exact(rows))
        .zip(sla[..rows * m].chunks_exact(rows));
    if fresh {
        for (((h, l), su), sl) in cols {
            for i in 0..rows {
                h[i] = if ch_hi[i] {
                    0.0 + hi_s[i] * f64::from(su[i])
                } else {
                    0.0
                };
                l[i] = if ch_lo[i] {
                    0.0 - lo_s[i] * f64::from(sl[i])
                } else {
                    0.0
                };
            }
        }
    } else {
        for (((h, l), su), sl) in cols {
            for i in 0..rows {
                if ch_hi[i] {
                    h[i] += hi_s[i] * f64::from(su[i]);
                }
                if ch_lo[i] {
                    l[i] -= lo_s[i] * f64::from(sl[i]);
                }
            }
        }
    }
}

/// An empty pair (taken out of a buffer slot without allocating).
fn empty_pair() -> ChainPairAdjoint {
    (
        Matrix::zeros(0, 0),
        Vector::zeros(0),
        Matrix::zeros(0, 0),
        Vector::zeros(0),
    )
}

impl DeepPolySaved {
    /// Back-propagates a chain: `a_adj`, `bias_adj` are the adjoints of its result; `f` is
    /// `x₀` (with its generators). Returns the adjoint of the chain's starting coefficients,
    /// which lives in `lam.0`.
    #[allow(clippy::too_many_arguments)]
    fn chain_backward<'b>(
        &self,
        layers: &[Layer],
        f: &Zonotope,
        chain: &Chain,
        a_adj: &Matrix,
        bias_adj: &Vector,
        adj: &mut Adjoints,
        lam: &'b mut (Matrix, Matrix),
    ) -> &'b Matrix {
        // The row count as a literal for the common sizes (as in [`Net::chain_into`]).
        macro_rules! rows {
            ($rows:expr) => {
                self.chain_rows_backward($rows, layers, f, chain, a_adj, bias_adj, adj, lam)
            };
        }
        kernels::unrolled_for!(bias_adj.len(), rows)
    }

    /// [`DeepPolySaved::chain_backward`] for `rows = bias_adj.len()`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn chain_rows_backward<'b>(
        &self,
        rows: usize,
        layers: &[Layer],
        f: &Zonotope,
        chain: &Chain,
        a_adj: &Matrix,
        bias_adj: &Vector,
        adj: &mut Adjoints,
        lam: &'b mut (Matrix, Matrix),
    ) -> &'b Matrix {
        let n0 = f.dims();
        let ba = bias_adj.as_slice();
        // `lam.0` holds the current coefficient adjoint, `lam.1` is where the next is built.
        let (cur, spare) = (&mut lam.0, &mut lam.1);
        // Final step: A = Λx G₀, bias += Λx c₀.
        let lx = &chain.lam_aff[0];
        zero_matrix(cur, rows, n0);
        let lxa = cur.as_mut_slice();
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
            if let (Some(lam), Some(r), Some(ra)) =
                (&chain.lam_act[j], &self.relax[j], &mut adj.relax[j])
            {
                let lam_x_adj = &*cur;
                let p = lam.ncols();
                debug_assert_eq!(lam.nrows(), rows);
                // Every entry is written below (`la[e] = …`), so no zeroing pass.
                shape_matrix(spare, rows, p);
                let la = spare.as_mut_slice();
                let (ls, lxa) = (lam.as_slice(), lam_x_adj.as_slice());
                let ba = &ba[..rows];
                for c in 0..p {
                    // Column c's coefficients, and its four adjoint sums in locals (each sum
                    // adds the same terms in the same order as accumulating in place).
                    let (r_au, r_bu, r_al, r_bl) = (
                        r.a_u.as_slice()[c],
                        r.b_u.as_slice()[c],
                        r.a_l.as_slice()[c],
                        r.b_l.as_slice()[c],
                    );
                    let (mut s_au, mut s_bu, mut s_al, mut s_bl) = (
                        ra.a_u.as_slice()[c],
                        ra.b_u.as_slice()[c],
                        ra.a_l.as_slice()[c],
                        ra.b_l.as_slice()[c],
                    );
                    let col = c * rows..(c + 1) * rows;
                    let (lcol, xcol, ocol) = (&ls[col.clone()], &lxa[col.clone()], &mut la[col]);
                    for i in 0..rows {
                        let v = lcol[i];
                        let pos = v >= 0.0;
                        let use_upper = pos == chain.upper;
                        let (a, b) = if use_upper {
                            (r_au, r_bu)
                        } else {
                            (r_al, r_bl)
                        };
                        ocol[i] = xcol[i] * a + ba[i] * b;
                        if use_upper {
                            s_au += xcol[i] * v;
                            s_bu += ba[i] * v;
                        } else {
                            s_al += xcol[i] * v;
                            s_bl += ba[i] * v;
                        }
                    }
                    ra.a_u.as_mut_slice()[c] = s_au;
                    ra.b_u.as_mut_slice()[c] = s_bu;
                    ra.a_l.as_mut_slice()[c] = s_al;
                    ra.b_l.as_mut_slice()[c] = s_bl;
                }
                std::mem::swap(cur, spare);
            }
            // `cur` is now the adjoint of the coefficients over y_j.
            if j == chain.start {
                return &lam.0;
            }
            // Affine step j + 1: Λ_{j} = Λx_{j+1} W_{j+1}, bias += Λx_{j+1} b_{j+1}.
            let lx = chain.lam_aff[j + 1].as_slice();
            let w = &layers[j + 1].weight;
            let pj1 = w.nrows();
            let la = &mut adj.layer[j + 1];
            let lam_adj = cur.as_slice();
            kernels::gemm_tn_acc(rows, pj1, lx, lam_adj, la.weight.as_mut_slice());
            kernels::gemm_tn_acc(rows, pj1, lx, ba, la.bias.as_mut_slice());
            zero_matrix(spare, rows, pj1);
            let lxa = spare.as_mut_slice();
            kernels::gemm_nt_acc(rows, pj1, lam_adj, w.as_slice(), lxa);
            kernels::gemm_nt_acc(rows, pj1, ba, layers[j + 1].bias.as_slice(), lxa);
            std::mem::swap(cur, spare);
            j += 1;
        }
    }

    /// Backward of [`deeppoly`]: accumulates `∂L/∂(input center, generators)` into `in_adj` (if
    /// given) and `∂L/∂(W_k, b_k)` into `layer_adj[k]`. Its intermediate adjoints live in
    /// buffers reused from call to call (per thread).
    pub fn backward(
        &self,
        layers: &[Layer],
        input: &Zonotope,
        out_adj: &ZonotopeAdjoint,
        in_adj: Option<&mut ZonotopeAdjoint>,
        layer_adj: &mut [LayerAdjoint],
    ) {
        BACKWARD_SCRATCH.with(|cell| match cell.try_borrow_mut() {
            Ok(mut scratch) => {
                self.backward_with(layers, input, out_adj, in_adj, layer_adj, &mut scratch)
            }
            // Only a re-entrant call (none today) would find the buffers taken.
            Err(_) => self.backward_with(
                layers,
                input,
                out_adj,
                in_adj,
                layer_adj,
                &mut BackwardScratch::new(),
            ),
        });
    }

    fn backward_with(
        &self,
        layers: &[Layer],
        input: &Zonotope,
        out_adj: &ZonotopeAdjoint,
        in_adj: Option<&mut ZonotopeAdjoint>,
        layer_adj: &mut [LayerAdjoint],
        sc: &mut BackwardScratch,
    ) {
        let nl = layers.len();
        // `x₀` and the chains' results: saved, or recomputed after `release_recomputable`.
        let mut first_x = std::mem::replace(
            &mut sc.first_x,
            Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0)),
        );
        let mut own_signs = std::mem::take(&mut sc.signs);
        if self.released {
            self.recompute_first(layers, input, &mut first_x);
        } else {
            own_signs.fill(self);
        }
        let (first, signs) = if self.released {
            (&first_x, &self.signs)
        } else {
            (&self.first, &own_signs)
        };
        let m = first.num_generators();
        let out_adj = match &self.clip {
            Some((unclipped, s)) => {
                sc.unclipped.reset_like(unclipped);
                unclipped.elementwise_backward(s, out_adj, &mut sc.unclipped);
                &sc.unclipped
            }
            None => out_adj,
        };
        sc.relax.resize_with(nl, || None);
        for (ra, r) in sc.relax.iter_mut().zip(&self.relax) {
            match r {
                Some(r) => {
                    let n = r.a_l.len();
                    let ra = ra.get_or_insert_with(|| RelaxAdjoint {
                        a_l: Vector::zeros(0),
                        b_l: Vector::zeros(0),
                        a_u: Vector::zeros(0),
                        b_u: Vector::zeros(0),
                    });
                    zero_vector(&mut ra.a_l, n);
                    zero_vector(&mut ra.b_l, n);
                    zero_vector(&mut ra.a_u, n);
                    zero_vector(&mut ra.b_u, n);
                }
                None => *ra = None,
            }
        }
        sc.first.reset_like(first);
        let mut adj = Adjoints {
            relax: &mut sc.relax,
            first: &mut sc.first,
            layer: layer_adj,
        };
        // Adjoints of every layer's concrete (lower, upper) bounds.
        let bound_adj = &mut sc.bound_adj;
        bound_adj.resize_with(nl, || (Vector::zeros(0), Vector::zeros(0)));
        for (ba, b) in bound_adj.iter_mut().zip(&self.bounds) {
            zero_vector(&mut ba.0, b.dims());
            zero_vector(&mut ba.1, b.dims());
        }
        // Adjoints of the chain results of layer k ≥ 1 (upper A, upper bias, lower A, lower bias).
        let chain_adj = &mut sc.chain_adj;
        chain_adj.resize_with(self.chains.len(), empty_pair);
        // Their matrices are overwritten: by the output's adjoint (the output chains of
        // `Output::LayerChains`, whose bound step then accumulates onto it), else by the bound
        // step of their layer (`fresh` below).
        for (ca, (cu, _)) in chain_adj.iter_mut().zip(&self.chains) {
            shape_pair(ca, cu.bias.len(), m);
        }
        // Output: center = ½(b_U + b_L), mid = ½(A_U + A_L), r = ½(Σ|A_U − A_L| + b_U − b_L).
        // Assigns every entry of `out`.
        let output_chain_adj = |p: usize, out: &mut ChainPairAdjoint| {
            shape_pair(out, p, m);
            let (au, bu, al, bl) = out;
            let og = out_adj.generators.as_slice();
            let diff_sign = signs.output.as_slice();
            let (aus, als) = (au.as_mut_slice(), al.as_mut_slice());
            // The radius adjoints `og[(m + i)·p + i]` (on the stack for a few rows).
            let mut r_stack = [0.0f64; 16];
            let mut r_heap = Vec::new();
            let r_adj: &mut [f64] = if p <= r_stack.len() {
                &mut r_stack[..p]
            } else {
                r_heap.resize(p, 0.0);
                &mut r_heap
            };
            for i in 0..p {
                r_adj[i] = og[(m + i) * p + i];
                bu[i] = 0.5 * (out_adj.center[i] + r_adj[i]);
                bl[i] = 0.5 * (out_adj.center[i] - r_adj[i]);
            }
            // Column-major p × m, column by column (each entry is computed on its own, so the
            // order of the entries changes no value).
            if p > 0 {
                let cols = og[..p * m]
                    .chunks_exact(p)
                    .zip(diff_sign[..p * m].chunks_exact(p))
                    .zip(aus[..p * m].chunks_exact_mut(p))
                    .zip(als[..p * m].chunks_exact_mut(p));
                for (((oc, sc), uc), lc) in cols {
                    for i in 0..p {
                        let g = 0.5 * oc[i];
                        let s = 0.5 * r_adj[i] * f64::from(sc[i]);
                        uc[i] = g + s;
                        lc[i] = g - s;
                    }
                }
            }
        };
        match &self.output {
            Output::Exact => {
                Zonotope::add_backward(out_adj, adj.first);
            }
            Output::LayerChains => {
                output_chain_adj(self.chains[nl - 2].0.bias.len(), &mut chain_adj[nl - 2]);
            }
            Output::OwnChains => {
                let (cu, cl) = &*self.own;
                let oa = &mut sc.own_adj;
                output_chain_adj(cu.bias.len(), oa);
                self.chain_backward(layers, first, cu, &oa.0, &oa.1, &mut adj, &mut sc.lam);
                self.chain_backward(layers, first, cl, &oa.2, &oa.3, &mut adj, &mut sc.lam);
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
                first.concretize_backward(lo_adj.as_slice(), hi_adj.as_slice(), adj.first);
                bound_adj[k] = (lo_adj, hi_adj);
                break;
            }
            // Bounds of layer k: back-substitution or IBP, whichever was chosen.
            let (ch_lo, ch_hi) = &self.chosen[k];
            let (cu, cl) = &self.chains[k - 1];
            let ca = &mut chain_adj[k - 1];
            let rows = lo_adj.len();
            zero_vector(&mut sc.ibp_c, rows);
            zero_vector(&mut sc.ibp_r, rows);
            let (ibp_c, ibp_r) = (&mut sc.ibp_c, &mut sc.ibp_r);
            for i in 0..rows {
                if ch_hi[i] {
                    ca.1[i] += hi_adj[i];
                } else {
                    ibp_c[i] += hi_adj[i];
                    ibp_r[i] += hi_adj[i];
                }
                if ch_lo[i] {
                    ca.3[i] += lo_adj[i];
                } else {
                    ibp_c[i] += lo_adj[i];
                    ibp_r[i] -= lo_adj[i];
                }
            }
            // `∂/∂A` of the concrete bounds, `±adj·sign(A)` on the rows back-substitution chose
            // (column by column; every entry is updated once, so the order changes nothing).
            let (sua, sla) = (&signs.chains[k - 1].0, &signs.chains[k - 1].1);
            let (a_hi, a_lo) = (ca.0.as_mut_slice(), ca.2.as_mut_slice());
            let (hi_s, lo_s) = (hi_adj.as_slice(), lo_adj.as_slice());
            let fresh = !(matches!(self.output, Output::LayerChains) && k == nl - 1);
            // `rows` as a literal for the common sizes: the helper is inlined into each arm, so
            // its inner loop is unrolled for that row count (the same operations).
            macro_rules! update {
                ($rows:expr) => {
                    bound_rows_adj(
                        $rows, fresh, ch_hi, ch_lo, hi_s, lo_s, sua, sla, a_hi, a_lo, m,
                    )
                };
            }
            kernels::unrolled_for!(rows, update);
            bound_adj[k] = (lo_adj, hi_adj);
            if let Some(ib) = &self.ibp[k] {
                if ibp_c.iter().chain(ibp_r.iter()).any(|v| *v != 0.0) {
                    let w = &layers[k].weight;
                    let la = &mut adj.layer[k];
                    la.bias += &*ibp_c;
                    la.weight.ger(1.0, ibp_c, &ib.mid, 1.0);
                    for i in 0..w.nrows() {
                        for j in 0..w.ncols() {
                            la.weight[(i, j)] += ibp_r[i] * sign(w[(i, j)]) * ib.rad[j];
                        }
                    }
                    let mid_adj = w.transpose() * &*ibp_c;
                    let rad_adj = w.abs().transpose() * &*ibp_r;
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
            let (au, bu, al, bl) = std::mem::replace(&mut chain_adj[k - 1], empty_pair());
            // The chain started from Λ = W_k, bias = b_k. (The lower chain's backward reaches
            // layers below k only, so adding the upper one's part first changes no sum.)
            let lam_u = self.chain_backward(layers, first, cu, &au, &bu, &mut adj, &mut sc.lam);
            adj.layer[k].weight += lam_u;
            let lam_l = self.chain_backward(layers, first, cl, &al, &bl, &mut adj, &mut sc.lam);
            let la = &mut adj.layer[k];
            la.weight += lam_l;
            la.bias += &bu;
            la.bias += &bl;
            chain_adj[k - 1] = (au, bu, al, bl);
        }
        input.affine_map_backward(
            &layers[0].weight,
            adj.first,
            in_adj,
            Some(&mut adj.layer[0].weight),
            Some(&mut adj.layer[0].bias),
        );
        sc.first_x = first_x;
        sc.signs = own_signs;
    }

    /// Recomputes `x₀` after [`DeepPolySaved::release_recomputable`] into `first_x`: its
    /// center and rounding term are kept; its generators are `W₁ G`, the product of
    /// [`Zonotope::affine_sum_into`] (zeroed, then `gemm_acc`; here [`kernels::gemm_set`],
    /// which gives the same values), so the same values bit for bit as the forward's.
    fn recompute_first(&self, layers: &[Layer], input: &Zonotope, first_x: &mut Zonotope) {
        let w = &layers[0].weight;
        let (p, n) = w.shape();
        let m = input.num_generators();
        copy_vector(&mut first_x.center, self.first.center.as_slice());
        copy_vector(&mut first_x.rounding, self.first.rounding.as_slice());
        shape_matrix(&mut first_x.generators, p, m);
        if p > 0 {
            // Overwrites every entry (0 when n = 0): the zeroed buffer plus `gemm_acc` of
            // `affine_sum_into`, bit for bit.
            kernels::gemm_set(
                p,
                n,
                w.as_slice(),
                input.generators.as_slice(),
                first_x.generators.as_mut_slice(),
            );
        }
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
            assert_backward_on_new_scratch_is_the_same(
                &layers,
                &z,
                &fun,
                &saved,
                &fresh_saved,
                case,
            );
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
}
