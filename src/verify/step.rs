//! The pieces of one closed-loop step that its three implementations share: the general step
//! ([`closed_loop`](mod@super::closed_loop)), the fused kernel of a linear policy on linear
//! dynamics ([`super::linear_loop`]) and the TVLG step ([`super::tvlg`]). Each piece is defined
//! once here: the fused map [`FusedLinear`] of a linear loop with the error bounds of its f64
//! computation (general step and kernel), and the rule that turns large rounding terms into
//! generators ([`symbolize_rounding`], [`ROUNDING_TO_SYMBOLS`]; all three).

use crate::absint::rounding::{gamma, inflate, up, ETA};
use crate::absint::zonotope::{set_columns, Scratch};
use crate::absint::Zonotope;
use crate::linalg::{Matrix, Vector};

/// Relative size of a row's rounding term (w.r.t. `|c_i| + Σ_j |G_ij|`) above which the rounding
/// terms become generators (step 4 of [`closed_loop`](mod@super::closed_loop)'s module docs).
pub const ROUNDING_TO_SYMBOLS: f64 = 1e-9;

/// Turns the rounding terms of `z` into fresh generators if some row's term is large (see the
/// docs of [`closed_loop`](mod@super::closed_loop)). Returns whether it did. The set is
/// unchanged.
pub fn symbolize_rounding(z: &mut Zonotope) -> bool {
    let (n, m) = z.generators.shape();
    let mut sums = Scratch::new(n);
    let sums = sums.get();
    z.abs_row_sums_into(sums);
    let large = (0..n).any(|i| {
        let mag = z.center[i].abs() + sums[i];
        z.rounding[i] > ROUNDING_TO_SYMBOLS * mag
    });
    if !large {
        return false;
    }
    // Growing in place (the same matrix as `resize_horizontally`) uses the spare capacity of
    // a recycled buffer instead of reallocating.
    set_columns(&mut z.generators, m + n);
    for i in 0..n {
        z.generators[(i, m + i)] = z.rounding[i];
        z.rounding[i] = 0.0;
    }
    true
}

/// A linear policy `u = Kx + k` on linear dynamics `x' = Ax + Bu + c` as one affine map
/// `x' = Mx + d`, `M = A + BK`, `d = Bk + c`, with entrywise bounds on the f64 errors of `M` and
/// `d` (so [`Zonotope::affine_map_uncertain_into`] is sound for the exact closed loop).
#[derive(Debug, Clone)]
pub struct FusedLinear {
    pub m: Matrix,
    pub m_err: Matrix,
    pub d: Vector,
    pub d_err: Vector,
    /// `B`, to chain `∂M`, `∂d` to `∂K = Bᵀ∂M`, `∂k = Bᵀ∂d`.
    pub(super) b: Matrix,
    /// `|A|`, `|B|`, `|K|`, `|k|`, `|c|`: for the error of the concrete two-stage step.
    pub(super) abs_a: Matrix,
    pub(super) abs_b: Matrix,
    pub(super) abs_k: Matrix,
    pub(super) abs_bias: Vector,
    pub(super) abs_c: Vector,
}

impl FusedLinear {
    /// Adds to `next.rounding` a bound on how far the f64 concrete step lands from the exact
    /// fused map, for every concrete state `x` of `state`. The concrete step
    /// ([`ClosedLoop::concrete_step`](super::ClosedLoop::concrete_step)) computes
    /// `u = fl(Kx + k)` (a dot product of `n + 1` terms, off by `E_u ≤ γ_{n+1}(|k| + |K||x|)`)
    /// and then `x' = fl(c + Ax + Bu)` (`n + p + 1` terms), so
    /// `|x' − ((A + BK)x + Bk + c)| ≤ |B|E_u + γ_{n+p+1}(|c| + |A||x| + |B||u|)`, with
    /// `|x| ≤ |c_z| + Σ|G| + rounding` from the zonotope and `|u| ≤ |k| + |K||x| + E_u`.
    pub(super) fn add_concrete_error(&self, state: &Zonotope, next: &mut Zonotope) {
        let (n, p) = (self.abs_a.ncols(), self.abs_b.ncols());
        let m = state.num_generators();
        let mut x_s = Scratch::new(n);
        let x = x_s.get();
        let g = state.generators.as_slice();
        for (j, xj) in x.iter_mut().enumerate() {
            let s: f64 = (0..m).map(|k| g[k * n + j].abs()).sum();
            *xj = inflate(state.center[j].abs() + s + state.rounding[j], m + 2);
        }
        let (gu, gx) = (gamma(n + 1), gamma(n + p + 1));
        let mut eu_s = Scratch::new(p);
        let mut u_s = Scratch::new(p);
        let (eu, u) = (eu_s.get(), u_s.get());
        for i in 0..p {
            let t: f64 = self.abs_bias[i] + (0..n).map(|j| self.abs_k[(i, j)] * x[j]).sum::<f64>();
            let t = inflate(t, 2 * n + 1);
            eu[i] = up(gu * t + (n + 1) as f64 * ETA);
            u[i] = up(t + eu[i]);
        }
        for r in 0..n {
            let prop: f64 = (0..p).map(|i| self.abs_b[(r, i)] * eu[i]).sum();
            let terms: f64 = self.abs_c[r]
                + (0..n).map(|j| self.abs_a[(r, j)] * x[j]).sum::<f64>()
                + (0..p).map(|i| self.abs_b[(r, i)] * u[i]).sum::<f64>();
            let e = inflate(prop, 2 * p) + inflate(gx * inflate(terms, 2 * (n + p) + 1), 1);
            next.rounding[r] = up(next.rounding[r] + up(e + (n + p + 1) as f64 * ETA));
        }
    }
}
