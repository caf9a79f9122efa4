//! The fused symbolic-rollout kernel of a linear policy `u = Kx + k` on linear dynamics
//! `x' = Ax + Bu + c`: one pass per step over flat buffers.
//!
//! The reference step of such a loop
//! ([`ClosedLoop::abstract_step`](super::ClosedLoop::abstract_step) with its [`FusedLinear`]
//! map, which the two share through [`super::step`]) builds the action zonotope `K Z + k` to
//! check that the actuator clip does not act, maps `Z` by `M = A + BK` with the error bounds of
//! `M` and `d = Bk + c`, adds the error bound of the concrete two-stage f64 step, turns large
//! rounding terms into generators, and concretizes. At n = 4 that is a few hundred flops, and the reference spends
//! several times more on the small objects around them (nalgebra matrices, scratch buffers,
//! a `Vec` per box). This kernel does **the same floating-point operations in the same order**,
//! on buffers reused from step to step: the row sums `Σ_j |G_ij|` of a state are computed once
//! (by the previous step's concretization) and serve the action check, the map's error bound,
//! the concrete error bound and the next concretization. Its boxes are therefore bit-identical
//! to the reference's (the tests check it on thousands of random systems), and every soundness
//! argument of the reference (doubled γ terms, outward rounding) carries over unchanged.
//!
//! The kernel runs the rollout as long as its steps are the reference's fused steps. At the first
//! step where the actuator clip would act, or where the Girard order reduction could be needed,
//! it hands the state over to the general loop, which continues from there (see
//! [`ClosedLoop::symbolic_rollout`](super::ClosedLoop::symbolic_rollout)). Its tape
//! ([`LinearLoopTape`]) keeps every state's center and generators in two flat buffers;
//! `LinearLoop::backward` is the reverse sweep over them.
//!
//! The kernel is compiled for every state dimension n ≤ [`MAX_STATES`] and action dimension
//! p ≤ [`MAX_ACTIONS`] (fixed-size arrays, unrolled loops); larger loops take the general path.
//! The error-bound factors that depend only on n, p and the generator count (`γ` terms) are
//! computed once per generator count instead of once per use.

// Index loops over rows and columns read like the formulas they implement (as in `absint`).
#![allow(clippy::needless_range_loop)]

use crate::absint::rounding::{down, gamma, inflate_by, inflate_factor, up, ETA};
use crate::absint::zonotope::{row_bounds, sign};
use crate::absint::{Zonotope, ZonotopeAdjoint};
use crate::linalg::{Matrix, Vector};
use crate::spec::CompiledProperty;

use super::step::{FusedLinear, ROUNDING_TO_SYMBOLS};
use super::step_boxes::StepBoxes;
use super::VerifyError;

/// Largest state dimension the kernel is compiled for.
pub const MAX_STATES: usize = 8;
/// Largest action dimension the kernel is compiled for.
pub const MAX_ACTIONS: usize = 3;

/// Calls `$f::<N, P>$args` for the loop's `n ≤ MAX_STATES`, `p ≤ MAX_ACTIONS`.
macro_rules! dispatch {
    ($n:expr, $p:expr, $f:ident, $args:tt) => {
        match $p {
            1 => dispatch!(@n 1, $n, $f, $args),
            2 => dispatch!(@n 2, $n, $f, $args),
            3 => dispatch!(@n 3, $n, $f, $args),
            _ => unreachable!("LinearLoop::new checks p ≤ MAX_ACTIONS"),
        }
    };
    (@n $P:literal, $n:expr, $f:ident, $args:tt) => {
        match $n {
            1 => $f::<1, $P> $args,
            2 => $f::<2, $P> $args,
            3 => $f::<3, $P> $args,
            4 => $f::<4, $P> $args,
            5 => $f::<5, $P> $args,
            6 => $f::<6, $P> $args,
            7 => $f::<7, $P> $args,
            8 => $f::<8, $P> $args,
            _ => unreachable!("LinearLoop::new checks n ≤ MAX_STATES"),
        }
    };
}

/// The constants of the fused kernel: flat, column-major copies of the closed loop's matrices.
#[derive(Debug, Clone)]
pub struct LinearLoop {
    n: usize,
    p: usize,
    /// `M` (n × n) and `|M_err|`.
    m: Vec<f64>,
    m_err_abs: Vec<f64>,
    /// `d` (n) and `|d_err|`.
    d: Vec<f64>,
    d_err_abs: Vec<f64>,
    /// The policy `K` (p × n) and `k` (p).
    gain: Vec<f64>,
    bias: Vec<f64>,
    /// `B` (n × p), for `∂K = Bᵀ∂M`.
    b: Vec<f64>,
    /// `|A|`, `|B|`, `|K|`, `|k|`, `|c|`.
    abs_a: Vec<f64>,
    abs_b: Vec<f64>,
    abs_k: Vec<f64>,
    abs_bias: Vec<f64>,
    abs_c: Vec<f64>,
    /// Actuator limits.
    bounds: Option<(Vec<f64>, Vec<f64>)>,
    /// Most generators a state may have without a Girard reduction (`n·order`).
    cap: usize,
}

/// The kernel's tape: step `t`'s state `Z_t` (center, generators) for every step it ran.
#[derive(Debug, Clone, Default)]
pub struct LinearLoopTape {
    centers: Vec<f64>,
    generators: Vec<f64>,
    /// Start of `Z_t`'s generators in `generators`, and their count.
    columns: Vec<(usize, usize)>,
}

impl LinearLoopTape {
    /// Number of taped steps.
    pub fn steps(&self) -> usize {
        self.columns.len()
    }
}

/// How the kernel's part of a rollout ended.
#[derive(Debug, Clone)]
pub struct KernelRun {
    /// Steps computed (boxes `S_1 … S_steps` were appended).
    pub steps: usize,
    /// Whether the box of the last step satisfied the stop property.
    pub reached: bool,
    /// `Z_steps`.
    pub last: Zonotope,
}

/// The constants as fixed-size arrays (`[col][row]` for matrices).
struct Fixed<const N: usize, const P: usize> {
    m: [[f64; N]; N],
    m_err_abs: [[f64; N]; N],
    d: [f64; N],
    d_err_abs: [f64; N],
    gain: [[f64; P]; N],
    bias: [f64; P],
    abs_a: [[f64; N]; N],
    abs_b: [[f64; N]; P],
    abs_k: [[f64; P]; N],
    abs_bias: [f64; P],
    abs_c: [f64; N],
    bounds: Option<([f64; P], [f64; P])>,
    cap: usize,
    /// γ factors of the concrete-step error (independent of the generator count).
    gu: f64,
    gx: f64,
    inflate_t: f64,
    inflate_prop: f64,
    inflate_terms: f64,
    inflate_one: f64,
}

/// The γ factors that depend on the generator count `m` (see `Zonotope::affine_sum_into` and
/// `Zonotope::concretize`), computed once per `m`.
#[derive(Clone, Copy)]
struct ColumnFactors {
    m: usize,
    g_n: f64,
    fac: f64,
    tiny: f64,
    tiny_concrete: f64,
    inflate_m: f64,
    inflate_m2: f64,
    concretize: f64,
}

impl ColumnFactors {
    fn new(n: usize, m: usize) -> ColumnFactors {
        let n_total = n + 1;
        let tiny = (n_total * (m + 1) + 1) as f64 * ETA;
        ColumnFactors {
            m,
            g_n: gamma(n_total),
            fac: 1.0 + 2.0 * gamma(n_total * (m + 2) + 4),
            tiny,
            tiny_concrete: tiny + n_total as f64 * ETA,
            inflate_m: inflate_factor(m),
            inflate_m2: inflate_factor(m + 2),
            concretize: 1.0 + gamma(m + 2),
        }
    }
}

fn array<const K: usize>(v: &[f64]) -> [f64; K] {
    let mut out = [0.0; K];
    out.copy_from_slice(&v[..K]);
    out
}

/// A column-major `rows × cols` matrix as `cols` arrays of `rows`.
fn columns<const R: usize, const C: usize>(v: &[f64]) -> [[f64; R]; C] {
    let mut out = [[0.0; R]; C];
    for (o, col) in out.iter_mut().zip(v.chunks_exact(R)) {
        o.copy_from_slice(col);
    }
    out
}

/// A zonotope in the kernel's buffers, with its row sums `s_i = Σ_j |G_ij|`.
struct State<const N: usize> {
    c: [f64; N],
    g: Vec<f64>,
    r: [f64; N],
    s: [f64; N],
    m: usize,
}

impl<const N: usize> State<N> {
    fn from_zonotope(z: &Zonotope, capacity: usize) -> State<N> {
        let mut g = Vec::with_capacity(capacity.max(z.generators.len()));
        g.extend_from_slice(z.generators.as_slice());
        let mut s = [0.0; N];
        for col in g.chunks_exact(N) {
            for i in 0..N {
                s[i] += col[i].abs();
            }
        }
        State {
            c: array(z.center.as_slice()),
            g,
            r: array(z.rounding.as_slice()),
            s,
            m: z.num_generators(),
        }
    }

    fn to_zonotope(&self) -> Zonotope {
        Zonotope {
            center: Vector::from_column_slice(&self.c),
            generators: Matrix::from_column_slice(N, self.m, &self.g[..N * self.m]),
            rounding: Vector::from_column_slice(&self.r),
        }
    }
}

/// The columns of a column-major buffer with `N` rows, as arrays.
#[inline(always)]
fn cols<const N: usize>(g: &[f64]) -> impl Iterator<Item = &[f64; N]> {
    g.chunks_exact(N)
        .map(|c| c.try_into().expect("chunks_exact yields N elements"))
}

/// [`cols`], mutable.
#[inline(always)]
fn cols_mut<const N: usize>(g: &mut [f64]) -> impl Iterator<Item = &mut [f64; N]> {
    g.chunks_exact_mut(N)
        .map(|c| c.try_into().expect("chunks_exact yields N elements"))
}

impl LinearLoop {
    /// The kernel of `fused` with the policy `gain`, `bias`, the actuator limits and the Girard
    /// order of the closed loop; `None` for dimensions it is not compiled for.
    pub(crate) fn new(
        fused: &FusedLinear,
        gain: &Matrix,
        bias: &Vector,
        bounds: Option<&(Vector, Vector)>,
        order: usize,
    ) -> Option<LinearLoop> {
        let (n, p) = (fused.m.nrows(), gain.nrows());
        if !(1..=MAX_STATES).contains(&n) || !(1..=MAX_ACTIONS).contains(&p) {
            return None;
        }
        let flat = |m: &Matrix| m.as_slice().to_vec();
        let vec = |v: &Vector| v.as_slice().to_vec();
        Some(LinearLoop {
            n,
            p,
            m: flat(&fused.m),
            m_err_abs: fused.m_err.iter().map(|x| x.abs()).collect(),
            d: vec(&fused.d),
            d_err_abs: fused.d_err.iter().map(|x| x.abs()).collect(),
            gain: flat(gain),
            bias: vec(bias),
            b: flat(&fused.b),
            abs_a: flat(&fused.abs_a),
            abs_b: flat(&fused.abs_b),
            abs_k: flat(&fused.abs_k),
            abs_bias: vec(&fused.abs_bias),
            abs_c: vec(&fused.abs_c),
            bounds: bounds.map(|(l, h)| (vec(l), vec(h))),
            cap: n.saturating_mul(order.max(1)),
        })
    }

    fn fixed<const N: usize, const P: usize>(&self) -> Fixed<N, P> {
        let (n, p) = (N, P);
        Fixed {
            m: columns(&self.m),
            m_err_abs: columns(&self.m_err_abs),
            d: array(&self.d),
            d_err_abs: array(&self.d_err_abs),
            gain: columns(&self.gain),
            bias: array(&self.bias),
            abs_a: columns(&self.abs_a),
            abs_b: columns(&self.abs_b),
            abs_k: columns(&self.abs_k),
            abs_bias: array(&self.abs_bias),
            abs_c: array(&self.abs_c),
            bounds: self.bounds.as_ref().map(|(l, h)| (array(l), array(h))),
            cap: self.cap,
            gu: gamma(n + 1),
            gx: gamma(n + p + 1),
            inflate_t: inflate_factor(2 * n + 1),
            inflate_prop: inflate_factor(2 * p),
            inflate_terms: inflate_factor(2 * (n + p) + 1),
            inflate_one: inflate_factor(1),
        }
    }

    /// Runs the rollout from `initial` for up to `horizon` steps, appending each step's box to
    /// `boxes` and, with `tape`, each step's state to it. Stops after the first box satisfying
    /// `stop_at`, or before the first step the reference would not take fused (see the module
    /// docs). A NaN bound is an error, as in the reference.
    pub(crate) fn rollout(
        &self,
        initial: &Zonotope,
        horizon: usize,
        stop_at: Option<&CompiledProperty>,
        tape: Option<&mut LinearLoopTape>,
        boxes: &mut StepBoxes,
    ) -> Result<KernelRun, VerifyError> {
        dispatch!(
            self.n,
            self.p,
            rollout_fixed,
            (self, initial, horizon, stop_at, tape, boxes)
        )
    }

    /// The reverse sweep over the kernel's steps: `adj` is `∂L/∂Z_steps` on entry (every
    /// contribution of later steps and of box `steps` included) and `∂L/∂Z_0` on return;
    /// `box_grads` holds `(∂L/∂lower_t, ∂L/∂upper_t)` of box `t` at `2·n·t` (the layout of
    /// `rollout_loss_flat_grad`); `∂L/∂θ` (θ = K row-major, then k) is accumulated into
    /// `theta_adj`. The same chain rule as the reference's fused-step backward, but `∂L/∂M`
    /// and `∂L/∂d` are summed over the steps before one product by `Bᵀ`.
    pub(crate) fn backward(
        &self,
        tape: &LinearLoopTape,
        adj: &mut ZonotopeAdjoint,
        box_grads: &[f64],
        theta_adj: &mut [f64],
    ) {
        if tape.steps() > 0 {
            dispatch!(
                self.n,
                self.p,
                backward_fixed,
                (self, tape, adj, box_grads, theta_adj)
            )
        }
    }
}

/// [`LinearLoop::rollout`] for `n = N`, `p = P`: compiled with AVX where the CPU has it (wider
/// vectors for the same IEEE operations: without FMA contraction, which Rust never applies on
/// its own, the results are bit-identical), else for the baseline target.
fn rollout_fixed<const N: usize, const P: usize>(
    kernel: &LinearLoop,
    initial: &Zonotope,
    horizon: usize,
    stop_at: Option<&CompiledProperty>,
    tape: Option<&mut LinearLoopTape>,
    boxes: &mut StepBoxes,
) -> Result<KernelRun, VerifyError> {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU supports AVX (checked just above).
        return unsafe { rollout_avx::<N, P>(kernel, initial, horizon, stop_at, tape, boxes) };
    }
    rollout_body::<N, P>(kernel, initial, horizon, stop_at, tape, boxes)
}

/// [`rollout_body`] compiled with AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn rollout_avx<const N: usize, const P: usize>(
    kernel: &LinearLoop,
    initial: &Zonotope,
    horizon: usize,
    stop_at: Option<&CompiledProperty>,
    tape: Option<&mut LinearLoopTape>,
    boxes: &mut StepBoxes,
) -> Result<KernelRun, VerifyError> {
    rollout_body::<N, P>(kernel, initial, horizon, stop_at, tape, boxes)
}

/// The body of [`rollout_fixed`].
#[inline(always)]
fn rollout_body<const N: usize, const P: usize>(
    kernel: &LinearLoop,
    initial: &Zonotope,
    horizon: usize,
    stop_at: Option<&CompiledProperty>,
    mut tape: Option<&mut LinearLoopTape>,
    boxes: &mut StepBoxes,
) -> Result<KernelRun, VerifyError> {
    let k = kernel.fixed::<N, P>();
    let capacity = N * k.cap.min(1 << 12);
    let mut cur = State::<N>::from_zonotope(initial, capacity);
    let mut next = State::<N> {
        c: [0.0; N],
        g: Vec::with_capacity(capacity),
        r: [0.0; N],
        s: [0.0; N],
        m: 0,
    };
    if let Some(t) = tape.as_deref_mut() {
        t.centers.reserve(N * horizon);
        t.generators.reserve(N * cur.m * horizon);
        t.columns.reserve(horizon);
    }
    let mut factors = ColumnFactors::new(N, cur.m);
    let mut steps = 0;
    let mut reached = false;
    while steps < horizon {
        if factors.m != cur.m {
            factors = ColumnFactors::new(N, cur.m);
        }
        if !step(&k, &factors, &cur, &mut next) {
            break;
        }
        if let Some(t) = tape.as_deref_mut() {
            t.centers.extend_from_slice(&cur.c);
            t.columns.push((t.generators.len(), cur.m));
            t.generators.extend_from_slice(&cur.g[..N * cur.m]);
        }
        std::mem::swap(&mut cur, &mut next);
        steps += 1;
        // Concretization (`Zonotope::concretize`): `s` already holds `Σ_j |G_ij|`.
        let fac = if cur.m == factors.m {
            factors.concretize
        } else {
            1.0 + gamma(cur.m + 2)
        };
        let (mut lower, mut upper) = ([0.0; N], [0.0; N]);
        let mut nan = false;
        for i in 0..N {
            let (lo, hi) = row_bounds(cur.c[i], cur.s[i], cur.r[i], fac);
            lower[i] = lo;
            upper[i] = hi;
            nan |= lo.is_nan() | hi.is_nan();
        }
        if nan {
            return Err(VerifyError::Diverged { step: steps });
        }
        boxes.push(&lower, &upper);
        if stop_at.is_some_and(|r| r.holds_on_box(&lower, &upper)) {
            reached = true;
            break;
        }
    }
    Ok(KernelRun {
        steps,
        reached,
        last: cur.to_zonotope(),
    })
}

/// `W · col` for `W` stored by columns (`w[q]` is column `q`), summed over `q` in increasing
/// order for every row: the order of the reference's affine sums, so the result is bit-identical.
#[inline(always)]
fn times_column<const R: usize, const N: usize>(w: &[[f64; R]; N], col: &[f64; N]) -> [f64; R] {
    let mut acc = [0.0; R];
    for q in 0..N {
        for i in 0..R {
            acc[i] += w[q][i] * col[q];
        }
    }
    acc
}

/// One step `cur ↦ next`: the same operations in the same order as the reference (the
/// comments name the reference function each part mirrors). False when the reference would not
/// take a fused step here (the clip acts, or a reduction may be needed): then the general loop
/// takes over from `cur`.
#[inline(always)]
fn step<const N: usize, const P: usize>(
    k: &Fixed<N, P>,
    f: &ColumnFactors,
    cur: &State<N>,
    next: &mut State<N>,
) -> bool {
    let m = cur.m;
    if m > k.cap {
        return false;
    }
    let (c, e, s) = (&cur.c, &cur.r, &cur.s);
    let g = &cur.g[..N * m];
    let mut cs = [0.0; N];
    for q in 0..N {
        cs[q] = c[q].abs() + s[q];
    }

    // 1. The actuator check (`affine_sum_into(K Z + k)` then `rows_inside`).
    if let Some((low, high)) = &k.bounds {
        let mut gsum = [0.0; P];
        for col in cols::<N>(g) {
            let acc = times_column(&k.gain, col);
            for i in 0..P {
                gsum[i] += acc[i].abs();
            }
        }
        for i in 0..P {
            let (mut cu, mut abs, mut prop) = (k.bias[i], k.bias[i].abs(), 0.0);
            for q in 0..N {
                let w = k.gain[q][i];
                let wa = w.abs();
                cu += w * c[q];
                abs += wa * cs[q];
                prop += wa * e[q];
            }
            let rounding =
                up(((2.0 * f.g_n) * abs + (1.0 + f.g_n) * prop) * f.fac + f.tiny_concrete);
            let r = up(inflate_by(gsum[i], f.inflate_m) + rounding);
            if !(low[i] <= down(cu - r) && up(cu + r) <= high[i]) {
                return false;
            }
        }
    }

    // 2. The fused map (`affine_map_uncertain_into` by M, M_err, d, d_err), with the next
    //    state's row sums accumulated on the way.
    next.m = m;
    next.g.clear();
    next.g.resize(N * m, 0.0);
    let mut s_next = [0.0; N];
    for (col, out) in cols::<N>(g).zip(cols_mut::<N>(&mut next.g)) {
        let acc = times_column(&k.m, col);
        for i in 0..N {
            s_next[i] += acc[i].abs();
        }
        *out = acc;
    }
    let mut ce = [0.0; N];
    for q in 0..N {
        ce[q] = cs[q] + e[q];
    }
    let mut c_next = k.d;
    let mut abs = [0.0; N];
    let mut prop = k.d_err_abs;
    for i in 0..N {
        abs[i] = k.d[i].abs();
    }
    for q in 0..N {
        for i in 0..N {
            prop[i] += k.m_err_abs[q][i] * ce[q];
        }
    }
    for q in 0..N {
        for i in 0..N {
            let w = k.m[q][i];
            let wa = w.abs();
            c_next[i] += w * c[q];
            abs[i] += wa * cs[q];
            prop[i] += wa * e[q];
        }
    }
    let mut r_next = [0.0; N];
    for i in 0..N {
        r_next[i] = up((f.g_n * abs[i] + prop[i]) * f.fac + f.tiny);
    }

    // 3. The error of the concrete two-stage f64 step (`FusedLinear::add_concrete_error`).
    let mut x = [0.0; N];
    for j in 0..N {
        x[j] = inflate_by(ce[j], f.inflate_m2);
    }
    let (mut eu, mut u) = ([0.0; P], [0.0; P]);
    for i in 0..P {
        let mut kx = 0.0;
        for j in 0..N {
            kx += k.abs_k[j][i] * x[j];
        }
        let t = inflate_by(k.abs_bias[i] + kx, k.inflate_t);
        eu[i] = up(k.gu * t + (N + 1) as f64 * ETA);
        u[i] = up(t + eu[i]);
    }
    for r in 0..N {
        let (mut prop, mut ax, mut bu) = (0.0, 0.0, 0.0);
        for i in 0..P {
            prop += k.abs_b[i][r] * eu[i];
        }
        for j in 0..N {
            ax += k.abs_a[j][r] * x[j];
        }
        for i in 0..P {
            bu += k.abs_b[i][r] * u[i];
        }
        let terms = k.abs_c[r] + ax + bu;
        let err = inflate_by(prop, k.inflate_prop)
            + inflate_by(k.gx * inflate_by(terms, k.inflate_terms), k.inflate_one);
        r_next[r] = up(r_next[r] + up(err + (N + P + 1) as f64 * ETA));
    }

    // 4. Large rounding terms become generators (`symbolize_rounding`); the reference then
    //    reduces above `n·order` generators, which the kernel leaves to the general loop.
    let large = (0..N).any(|i| r_next[i] > ROUNDING_TO_SYMBOLS * (c_next[i].abs() + s_next[i]));
    if large {
        if m + N > k.cap {
            return false;
        }
        next.g.resize(N * (m + N), 0.0);
        for i in 0..N {
            next.g[(m + i) * N + i] = r_next[i];
            s_next[i] += r_next[i];
            r_next[i] = 0.0;
        }
        next.m = m + N;
    }
    next.c = c_next;
    next.r = r_next;
    next.s = s_next;
    true
}

/// [`LinearLoop::backward`] for `n = N`, `p = P`, with AVX where the CPU has it (see
/// [`rollout_fixed`]).
fn backward_fixed<const N: usize, const P: usize>(
    kernel: &LinearLoop,
    tape: &LinearLoopTape,
    adj: &mut ZonotopeAdjoint,
    box_grads: &[f64],
    theta_adj: &mut [f64],
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU supports AVX (checked just above).
        return unsafe { backward_avx::<N, P>(kernel, tape, adj, box_grads, theta_adj) };
    }
    backward_body::<N, P>(kernel, tape, adj, box_grads, theta_adj)
}

/// [`backward_body`] compiled with AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn backward_avx<const N: usize, const P: usize>(
    kernel: &LinearLoop,
    tape: &LinearLoopTape,
    adj: &mut ZonotopeAdjoint,
    box_grads: &[f64],
    theta_adj: &mut [f64],
) {
    backward_body::<N, P>(kernel, tape, adj, box_grads, theta_adj)
}

/// The body of [`backward_fixed`].
#[inline(always)]
fn backward_body<const N: usize, const P: usize>(
    kernel: &LinearLoop,
    tape: &LinearLoopTape,
    adj: &mut ZonotopeAdjoint,
    box_grads: &[f64],
    theta_adj: &mut [f64],
) {
    let mm: [[f64; N]; N] = columns(&kernel.m);
    let steps = tape.steps();
    let mut a_c: [f64; N] = array(adj.center.as_slice());
    let mut a_g = adj.generators.as_slice().to_vec();
    let mut a_m = adj.generators.ncols();
    let mut b_g: Vec<f64> = Vec::with_capacity(a_g.len().max(N * tape.columns[0].1));
    let mut m_adj = [[0.0; N]; N];
    let mut d_adj = [0.0; N];
    for t in (0..steps).rev() {
        let (offset, m) = tape.columns[t];
        let c_t: [f64; N] = array(&tape.centers[t * N..(t + 1) * N]);
        let g_t = &tape.generators[offset..offset + N * m];
        // Through the map: the output adjoint's first m columns (the rest belong to the
        // rounding terms turned into symbols, which are constants).
        let mz = m.min(a_m);
        b_g.clear();
        b_g.resize(N * m, 0.0);
        let mut b_c = [0.0; N];
        for q in 0..N {
            let mut acc = 0.0;
            for i in 0..N {
                acc += mm[q][i] * a_c[i];
            }
            b_c[q] = acc;
            d_adj[q] += a_c[q];
        }
        for ((ac, gc), bc) in cols::<N>(&a_g[..N * mz])
            .zip(cols::<N>(g_t))
            .zip(cols_mut::<N>(&mut b_g))
        {
            for q in 0..N {
                let mut acc = 0.0;
                for i in 0..N {
                    acc += mm[q][i] * ac[i];
                }
                bc[q] = acc;
                // ∂L/∂M_iq += Σ_j ∂L/∂G'_ij G_qj
                for i in 0..N {
                    m_adj[q][i] += ac[i] * gc[q];
                }
            }
        }
        for q in 0..N {
            for i in 0..N {
                m_adj[q][i] += a_c[i] * c_t[q];
            }
        }
        // Box t's gradient through the concretization of Z_t.
        let (dl, du) = box_grads[2 * N * t..2 * N * (t + 1)].split_at(N);
        if dl.iter().chain(du.iter()).any(|&v| v != 0.0) {
            let mut diff = [0.0; N];
            for i in 0..N {
                b_c[i] += dl[i] + du[i];
                diff[i] = du[i] - dl[i];
            }
            for (bc, gc) in cols_mut::<N>(&mut b_g).zip(cols::<N>(g_t)) {
                for i in 0..N {
                    bc[i] += diff[i] * sign(gc[i]);
                }
            }
        }
        a_c = b_c;
        std::mem::swap(&mut a_g, &mut b_g);
        a_m = m;
    }
    // θ = (K row-major, k): ∂K = Bᵀ ∂M, ∂k = Bᵀ ∂d.
    let b: [[f64; N]; P] = columns(&kernel.b);
    for i in 0..P {
        for j in 0..N {
            let mut acc = 0.0;
            for r in 0..N {
                acc += b[i][r] * m_adj[j][r];
            }
            theta_adj[i * N + j] += acc;
        }
        let mut acc = 0.0;
        for r in 0..N {
            acc += b[i][r] * d_adj[r];
        }
        theta_adj[P * N + i] += acc;
    }
    adj.center = Vector::from_column_slice(&a_c);
    a_g.truncate(N * a_m);
    adj.generators = Matrix::from_vec(N, a_m, a_g);
}
