//! The fused symbolic-rollout kernel of a linear policy `u = Kx + k` on linear dynamics
//! `x' = Ax + Bu + c`: one pass per step over flat buffers.
//!
//! The reference step of such a loop ([`ClosedLoop::abstract_step`] with its
//! [`FusedLinear`] map) builds the action zonotope `K Z + k` to check that the actuator clip
//! does not act, maps `Z` by `M = A + BK` with the error bounds of `M` and `d = Bk + c`, adds
//! the error bound of the concrete two-stage f64 step, turns large rounding terms into
//! generators, and concretizes. At n = 4 that is a few hundred flops, and the reference spends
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
//! [`ClosedLoop::symbolic_rollout`]). Its tape ([`LinearLoopTape`]) keeps every state's center
//! and generators in two flat buffers; [`LinearLoop::backward`] is the reverse sweep over them.

use crate::absint::rounding::{down, gamma, inflate, up, ETA};
use crate::absint::{Zonotope, ZonotopeAdjoint};
use crate::linalg::{Matrix, Vector};
use crate::spec::CompiledProperty;

use super::closed_loop::{FusedLinear, ROUNDING_TO_SYMBOLS};
use super::step_boxes::StepBoxes;
use super::VerifyError;

/// The constants of the fused kernel (flat, column-major copies of the closed loop's matrices).
#[derive(Debug, Clone)]
pub struct LinearLoop {
    n: usize,
    p: usize,
    /// `M` (n × n) and its error bound `M_err`.
    m: Vec<f64>,
    m_err: Vec<f64>,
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
    n: usize,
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

    fn push(&mut self, state: &FlatZonotope) {
        self.n = state.c.len();
        self.centers.extend_from_slice(&state.c);
        self.columns.push((self.generators.len(), state.m));
        self.generators
            .extend_from_slice(&state.g[..state.c.len() * state.m]);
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

/// A zonotope in the kernel's buffers, with its row sums `s_i = Σ_j |G_ij|`.
#[derive(Debug, Clone, Default)]
struct FlatZonotope {
    c: Vec<f64>,
    g: Vec<f64>,
    r: Vec<f64>,
    s: Vec<f64>,
    m: usize,
}

impl FlatZonotope {
    fn from_zonotope(z: &Zonotope) -> FlatZonotope {
        let n = z.dims();
        let m = z.num_generators();
        let g = z.generators.as_slice().to_vec();
        let mut s = vec![0.0; n];
        if n > 0 {
            for col in g.chunks_exact(n) {
                for (si, x) in s.iter_mut().zip(col) {
                    *si += x.abs();
                }
            }
        }
        FlatZonotope {
            c: z.center.as_slice().to_vec(),
            g,
            r: z.rounding.as_slice().to_vec(),
            s,
            m,
        }
    }

    fn to_zonotope(&self) -> Zonotope {
        let n = self.c.len();
        Zonotope {
            center: Vector::from_column_slice(&self.c),
            generators: Matrix::from_column_slice(n, self.m, &self.g[..n * self.m]),
            rounding: Vector::from_column_slice(&self.r),
        }
    }
}

/// What one kernel step found.
enum StepResult {
    /// `next` holds `Z_{t+1}`.
    Done,
    /// The reference would not take a fused step here (the clip acts, or a reduction may be
    /// needed): the general loop takes over from `Z_t`.
    HandOver,
}

impl LinearLoop {
    /// The kernel of `fused` with the policy `gain`, `bias`, the actuator limits and the Girard
    /// order of the closed loop.
    pub(crate) fn new(
        fused: &FusedLinear,
        gain: &Matrix,
        bias: &Vector,
        bounds: Option<&(Vector, Vector)>,
        order: usize,
    ) -> LinearLoop {
        let n = fused.m.nrows();
        let flat = |m: &Matrix| m.as_slice().to_vec();
        let vec = |v: &Vector| v.as_slice().to_vec();
        LinearLoop {
            n,
            p: gain.nrows(),
            m: flat(&fused.m),
            m_err: flat(&fused.m_err),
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
        mut tape: Option<&mut LinearLoopTape>,
        boxes: &mut StepBoxes,
    ) -> Result<KernelRun, VerifyError> {
        let mut cur = FlatZonotope::from_zonotope(initial);
        let mut next = FlatZonotope {
            c: vec![0.0; self.n],
            g: Vec::with_capacity(self.n * self.cap.min(1 << 16)),
            r: vec![0.0; self.n],
            s: vec![0.0; self.n],
            m: 0,
        };
        let mut lower = vec![0.0; self.n];
        let mut upper = vec![0.0; self.n];
        let mut steps = 0;
        let mut reached = false;
        while steps < horizon {
            let result = match self.n {
                1 => self.step::<1>(&cur, &mut next),
                2 => self.step::<2>(&cur, &mut next),
                3 => self.step::<3>(&cur, &mut next),
                4 => self.step::<4>(&cur, &mut next),
                5 => self.step::<5>(&cur, &mut next),
                6 => self.step::<6>(&cur, &mut next),
                _ => self.step::<0>(&cur, &mut next),
            };
            if let StepResult::HandOver = result {
                break;
            }
            if let Some(t) = tape.as_deref_mut() {
                t.push(&cur);
            }
            std::mem::swap(&mut cur, &mut next);
            steps += 1;
            // Concretization (`Zonotope::concretize`): `s` already holds `Σ_j |G_ij|`.
            let fac = 1.0 + gamma(cur.m + 2);
            for i in 0..self.n {
                let (lo, hi) =
                    crate::absint::zonotope::row_bounds(cur.c[i], cur.s[i], cur.r[i], fac);
                lower[i] = lo;
                upper[i] = hi;
            }
            if lower.iter().chain(upper.iter()).any(|v| v.is_nan()) {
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

    /// One step `cur ↦ next`, the same operations in the same order as the reference (the
    /// comments name the reference function each part mirrors). `N > 0` is the state
    /// dimension known at compile time (the loops unroll); `N = 0` reads it from `self`.
    fn step<const N: usize>(&self, cur: &FlatZonotope, next: &mut FlatZonotope) -> StepResult {
        let n = if N > 0 { N } else { self.n };
        let p = self.p;
        let m = cur.m;
        let (c, g, e, s) = (&cur.c[..n], &cur.g[..n * m], &cur.r[..n], &cur.s[..n]);
        let n_total = n + 1;
        // `affine_sum_impl`'s error factors for n + 1 terms over m generators.
        let g_n = gamma(n_total);
        let fac = 1.0 + 2.0 * gamma(n_total * (m + 2) + 4);
        let tiny = (n_total * (m + 1) + 1) as f64 * ETA;

        // 1. The actuator check (`affine_sum_into(K Z + k)` then `rows_inside`).
        if let Some((low, high)) = &self.bounds {
            let k = &self.gain[..p * n];
            for i in 0..p {
                let mut gsum = 0.0;
                for col in g.chunks_exact(n) {
                    let mut acc = 0.0;
                    for q in 0..n {
                        acc += k[q * p + i] * col[q];
                    }
                    gsum += acc.abs();
                }
                let (mut cu, mut abs, mut prop) = (self.bias[i], self.bias[i].abs(), 0.0);
                for q in 0..n {
                    let w = k[q * p + i];
                    let wa = w.abs();
                    cu += w * c[q];
                    abs += wa * (c[q].abs() + s[q]);
                    prop += wa * e[q];
                }
                let rounding =
                    up(((2.0 * g_n) * abs + (1.0 + g_n) * prop) * fac
                        + (tiny + n_total as f64 * ETA));
                let r = up(inflate(gsum, m) + rounding);
                if !(low[i] <= down(cu - r) && up(cu + r) <= high[i]) {
                    return StepResult::HandOver;
                }
            }
        }

        // 2. The fused map (`affine_map_uncertain_into` by M, M_err, d, d_err), with the next
        //    state's row sums accumulated on the way.
        let mm = &self.m[..n * n];
        next.m = m;
        next.g.clear();
        next.g.resize(n * m, 0.0);
        next.s[..n].fill(0.0);
        for (col, out) in g.chunks_exact(n).zip(next.g.chunks_exact_mut(n)) {
            for i in 0..n {
                let mut acc = 0.0;
                for q in 0..n {
                    acc += mm[q * n + i] * col[q];
                }
                out[i] = acc;
                next.s[i] += acc.abs();
            }
        }
        let me = &self.m_err[..n * n];
        for i in 0..n {
            let (mut ci, mut abs) = (self.d[i], self.d[i].abs());
            let mut prop = self.d_err_abs[i];
            for q in 0..n {
                prop += me[q * n + i].abs() * (c[q].abs() + s[q] + e[q]);
            }
            for q in 0..n {
                let w = mm[q * n + i];
                let wa = w.abs();
                ci += w * c[q];
                abs += wa * (c[q].abs() + s[q]);
                prop += wa * e[q];
            }
            next.c[i] = ci;
            next.r[i] = up((g_n * abs + prop) * fac + tiny);
        }

        // 3. The error of the concrete two-stage f64 step (`FusedLinear::add_concrete_error`).
        let mut x_buf = [0.0f64; 16];
        let mut x_heap = Vec::new();
        let x: &mut [f64] = if n <= 16 {
            &mut x_buf[..n]
        } else {
            x_heap.resize(n, 0.0);
            &mut x_heap
        };
        for j in 0..n {
            x[j] = inflate(c[j].abs() + s[j] + e[j], m + 2);
        }
        let (gu, gx) = (gamma(n + 1), gamma(n + p + 1));
        let mut eu_buf = [0.0f64; 8];
        let mut u_buf = [0.0f64; 8];
        let (mut eu_heap, mut u_heap) = (Vec::new(), Vec::new());
        let (eu, u): (&mut [f64], &mut [f64]) = if p <= 8 {
            (&mut eu_buf[..p], &mut u_buf[..p])
        } else {
            eu_heap.resize(p, 0.0);
            u_heap.resize(p, 0.0);
            (&mut eu_heap, &mut u_heap)
        };
        for i in 0..p {
            let mut kx = 0.0;
            for j in 0..n {
                kx += self.abs_k[j * p + i] * x[j];
            }
            let t = inflate(self.abs_bias[i] + kx, 2 * n + 1);
            eu[i] = up(gu * t + (n + 1) as f64 * ETA);
            u[i] = up(t + eu[i]);
        }
        for r in 0..n {
            let (mut prop, mut ax, mut bu) = (0.0, 0.0, 0.0);
            for i in 0..p {
                prop += self.abs_b[i * n + r] * eu[i];
            }
            for j in 0..n {
                ax += self.abs_a[j * n + r] * x[j];
            }
            for i in 0..p {
                bu += self.abs_b[i * n + r] * u[i];
            }
            let terms = self.abs_c[r] + ax + bu;
            let err = inflate(prop, 2 * p) + inflate(gx * inflate(terms, 2 * (n + p) + 1), 1);
            next.r[r] = up(next.r[r] + up(err + (n + p + 1) as f64 * ETA));
        }

        // 4. Large rounding terms become generators (`symbolize_rounding`); the reference then
        //    reduces above `n·order` generators, which the kernel leaves to the general loop.
        let large = (0..n).any(|i| next.r[i] > ROUNDING_TO_SYMBOLS * (next.c[i].abs() + next.s[i]));
        if large {
            if m + n > self.cap {
                return StepResult::HandOver;
            }
            next.g.resize(n * (m + n), 0.0);
            for i in 0..n {
                next.g[(m + i) * n + i] = next.r[i];
                next.s[i] += next.r[i];
                next.r[i] = 0.0;
            }
            next.m = m + n;
        }
        StepResult::Done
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
        let (n, p) = (self.n, self.p);
        let steps = tape.steps();
        if steps == 0 {
            return;
        }
        let mut a_c = adj.center.as_slice().to_vec();
        let mut a_g = adj.generators.as_slice().to_vec();
        let mut a_m = adj.generators.ncols();
        let mut b_c = vec![0.0; n];
        let mut b_g: Vec<f64> = Vec::with_capacity(a_g.len().max(n * tape.columns[0].1));
        let mut m_adj = vec![0.0; n * n];
        let mut d_adj = vec![0.0; n];
        let mm = &self.m[..n * n];
        for t in (0..steps).rev() {
            let (offset, m) = tape.columns[t];
            let c_t = &tape.centers[t * n..(t + 1) * n];
            let g_t = &tape.generators[offset..offset + n * m];
            // Through the map: the output adjoint's first m columns (the rest belong to the
            // rounding terms turned into symbols, which are constants).
            let mz = m.min(a_m);
            b_g.clear();
            b_g.resize(n * m, 0.0);
            for q in 0..n {
                let mut acc = 0.0;
                for i in 0..n {
                    acc += mm[q * n + i] * a_c[i];
                }
                b_c[q] = acc;
                d_adj[q] += a_c[q];
            }
            for j in 0..mz {
                let ac = &a_g[j * n..(j + 1) * n];
                let gc = &g_t[j * n..(j + 1) * n];
                let bc = &mut b_g[j * n..(j + 1) * n];
                for q in 0..n {
                    let mut acc = 0.0;
                    for i in 0..n {
                        acc += mm[q * n + i] * ac[i];
                    }
                    bc[q] = acc;
                    // ∂L/∂M_iq += Σ_j ∂L/∂G'_ij G_qj
                    for i in 0..n {
                        m_adj[q * n + i] += ac[i] * gc[q];
                    }
                }
            }
            for q in 0..n {
                for i in 0..n {
                    m_adj[q * n + i] += a_c[i] * c_t[q];
                }
            }
            // Box t's gradient through the concretization of Z_t.
            let (dl, du) = box_grads[2 * n * t..2 * n * (t + 1)].split_at(n);
            if dl.iter().chain(du.iter()).any(|&v| v != 0.0) {
                for i in 0..n {
                    b_c[i] += dl[i] + du[i];
                }
                for (bc, gc) in b_g.chunks_exact_mut(n).zip(g_t.chunks_exact(n)) {
                    for i in 0..n {
                        bc[i] += (du[i] - dl[i]) * crate::absint::zonotope::sign(gc[i]);
                    }
                }
            }
            std::mem::swap(&mut a_c, &mut b_c);
            std::mem::swap(&mut a_g, &mut b_g);
            a_m = m;
        }
        // θ = (K row-major, k): ∂K = Bᵀ ∂M, ∂k = Bᵀ ∂d.
        for i in 0..p {
            for j in 0..n {
                let mut acc = 0.0;
                for r in 0..n {
                    acc += self.b[i * n + r] * m_adj[j * n + r];
                }
                theta_adj[i * n + j] += acc;
            }
            let mut acc = 0.0;
            for r in 0..n {
                acc += self.b[i * n + r] * d_adj[r];
            }
            theta_adj[p * n + i] += acc;
        }
        adj.center = Vector::from_vec(a_c);
        adj.generators = Matrix::from_vec(n, a_m, a_g);
    }
}
