//! DeepPoly (Singh et al. POPL 2019; ELINA `fppoly`) for MLP policies whose input is a state
//! zonotope (algorithms.md §1a, §1d).
//!
//! **Input.** The state is `s = c + Gε + δ` (a [`Zonotope`]); its noise symbols `ε ∈ [−1, 1]^m`
//! are DeepPoly's input variables. The first affine layer is exactly the zonotope
//! `x₀ = (W₁G)ε + (W₁c + b₁)` (with its rounding term), so back-substitution ends at `ε`.
//!
//! **Neurons.** Every tanh / ReLU neuron `y = g(x)`, `x ∈ [l, u]`, gets a lower and an upper line
//! `a_L x + b_L ≤ y ≤ a_U x + b_U`, chosen by its operator's file
//! ([`ops::tanh`](crate::absint::ops::tanh), [`ops::relu`](crate::absint::ops::relu); on a
//! degenerate range `u − l ≤ 1e-9·(1 + |l| + |u|)` the flat lines `g(l) ≤ y ≤ g(u)`), and
//! widened here by their rounding (`relaxation.rs`).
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
//! `(l, u)` to whichever of back-substitution and IBP was the tighter (`gradient.rs`).
//!
//! The parts, as ELINA splits `fppoly`: this module holds the saved state and runs the forward
//! layer by layer; `affine.rs` the affine layers' f64 errors and interval bounds, `relaxation.rs`
//! the activation layers, `backsubstitution.rs` the chains down to `ε`, `gradient.rs` the
//! backward.

mod affine;
mod backsubstitution;
mod gradient;
mod relaxation;
#[cfg(test)]
mod tests;

use affine::{concrete_affine_error_into, intersect_with_ibp, magnitude_into};
use backsubstitution::Net;
use relaxation::{post_bounds_into, relax_layer_into};

use super::kernels;
use super::network::{check_layers, Activation, Layer};
use super::ops::clip::clip_rows;
use super::ops::lines::{Endpoints, Line};
use super::ops::ElementwiseSaved;
use super::rounding::{gamma, inflate, up, UNIT_ROUNDOFF};
use super::zonotope::{row_bounds, zero_matrix, zero_vector, Zonotope};
use super::{AbsintError, IntervalBox};
use crate::linalg::{Matrix, Vector};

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

impl DeepPolySaved {
    /// Concrete pre-activation bounds of every layer (the last one: the network output).
    pub fn bounds(&self) -> &[IntervalBox] {
        &self.bounds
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
            let ib = s.ibp[k].get_or_insert_with(|| IbpSaved {
                mid: Vector::zeros(0),
                rad: Vector::zeros(0),
            });
            intersect_with_ibp(
                layer,
                &w.post[k - 1],
                concrete,
                bs_lo,
                bs_hi,
                ib,
                &mut w.ibp_center,
                &mut s.bounds[k],
                &mut s.chosen[k],
            );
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
