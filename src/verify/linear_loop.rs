//! An allocation-free symbolic rollout (and its reverse sweep) for the most common closed loop:
//! linear dynamics `x' = A x + B u + c` under a linear policy `u = K x + k` (no policy clip).
//!
//! It computes exactly the transformers of the generic path — `U = K Z + k` and
//! `Z' = A Z + B U + c` as `Zonotope::affine_sum_into` defines them (same centers, generators and
//! rounding bound `γ_{N+2}(Σ|W||c| + Σ|W| S) + |W| e + N(m+1)η`, inflated), the rounding-to-symbols
//! rule, and `Zonotope::concretize` — on flat buffers reused across steps, so a 200-step rollout
//! does no allocation beyond its output boxes. Only summation order may differ from nalgebra's,
//! which the rounding bound covers (it holds for any order). When a step would need anything
//! else (an actuator clip that acts, an order reduction), [`LinearLoop::rollout`] returns `None`
//! and the caller runs the generic path from the start. The tests check both paths agree.

// Index loops here spell out the matrix formulas (row i, column j) over several arrays at once.
#![allow(clippy::needless_range_loop)]

use crate::absint::rounding::{down, gamma, inflate, up, ETA};
use crate::absint::{IntervalBox, Zonotope};
use crate::dynamics::SystemDynamics;
use crate::linalg::{Matrix, Vector};
use crate::policy::PolicyKind;
use crate::spec::Property;

use super::closed_loop::{ClosedLoop, ROUNDING_TO_SYMBOLS};

/// The matrices of a linear closed loop.
pub struct LinearLoop<'a> {
    a: &'a Matrix,
    b: &'a Matrix,
    c: &'a Vector,
    k: &'a Matrix,
    kb: &'a Vector,
    bounds: Option<&'a (Vector, Vector)>,
    order: usize,
}

/// A zonotope on flat buffers: `g` is column-major `n × m`.
#[derive(Debug, Clone, Default)]
struct Flat {
    center: Vec<f64>,
    g: Vec<f64>,
    m: usize,
    rounding: Vec<f64>,
}

/// What the reverse sweep needs: every step's state and action (flat, appended).
#[derive(Debug, Default)]
pub struct LinearTape {
    /// Per step `t`: offset of `Z_t`'s generators in `g`, columns of `Z_t`, and the columns the
    /// dynamics produced (the next state has `n` more when its rounding became generators).
    steps: Vec<(usize, usize, usize)>,
    centers: Vec<f64>,
    g: Vec<f64>,
    /// The last state (its box is the last box).
    last: Flat,
}

impl<'a> LinearLoop<'a> {
    /// The fast path of `cl`, if it is a linear loop.
    pub fn of(cl: &'a ClosedLoop<'_>) -> Option<LinearLoop<'a>> {
        let SystemDynamics::Linear(d) = cl.dynamics else {
            return None;
        };
        let PolicyKind::Linear { gain, bias } = &cl.policy.kind else {
            return None;
        };
        if cl.policy.action_clip.is_some() {
            return None;
        }
        Some(LinearLoop {
            a: &d.a,
            b: &d.b,
            c: &d.c,
            k: gain,
            kb: bias,
            bounds: cl.action_bounds.as_ref(),
            order: cl.order.max(1),
        })
    }

    /// `out = Σ_t W_t z_t + bias` with `affine_sum_into`'s rounding bound; `out.m` is the widest
    /// input's column count.
    fn affine_sum(terms: &[(&Matrix, &Flat)], bias: &Vector, out: &mut Flat) {
        let p = bias.len();
        let m = terms.iter().map(|t| t.1.m).max().unwrap_or(0);
        out.center.clear();
        out.center.extend_from_slice(bias.as_slice());
        out.g.clear();
        out.g.resize(p * m, 0.0);
        out.m = m;
        out.rounding.clear();
        out.rounding.resize(p, 0.0);
        let mut n_total = 1usize;
        // abs_c, abs_g, prop accumulate in out.rounding via three passes into a small stack array.
        let mut acc = [[0.0f64; 3]; 16];
        let mut heap;
        let acc: &mut [[f64; 3]] = if p <= 16 {
            &mut acc[..p]
        } else {
            heap = vec![[0.0f64; 3]; p];
            &mut heap[..]
        };
        for (i, a) in acc.iter_mut().enumerate() {
            a[0] = bias[i].abs();
        }
        for (w, z) in terms {
            let nz = z.center.len();
            n_total += nz;
            // Column-major: W[(i, k)] = ws[k * p + i].
            let ws = w.as_slice();
            for kk in 0..nz {
                let ck = z.center[kk];
                let col = &z.g[kk..];
                let mut sk = 0.0;
                for j in 0..z.m {
                    sk += col[j * nz].abs();
                }
                let ek = z.rounding[kk];
                for i in 0..p {
                    let wik = ws[kk * p + i];
                    out.center[i] += wik * ck;
                    let wa = wik.abs();
                    acc[i][0] += wa * ck.abs();
                    acc[i][1] += wa * sk;
                    acc[i][2] += wa * ek;
                }
            }
            for j in 0..z.m {
                for kk in 0..nz {
                    let gkj = z.g[j * nz + kk];
                    if gkj != 0.0 {
                        let wcol = &ws[kk * p..(kk + 1) * p];
                        let gcol = &mut out.g[j * p..(j + 1) * p];
                        for (o, wik) in gcol.iter_mut().zip(wcol) {
                            *o += wik * gkj;
                        }
                    }
                }
            }
        }
        let gm = gamma(n_total + 2);
        let tiny = (n_total * (m + 1)) as f64 * ETA;
        for i in 0..p {
            let err = gm * (acc[i][0] + acc[i][1]) + acc[i][2] + tiny;
            out.rounding[i] = inflate(err, n_total + 4);
        }
    }

    /// `Zonotope::concretize` of a flat zonotope.
    fn concretize(z: &Flat) -> IntervalBox {
        let n = z.center.len();
        let mut lower = Vector::zeros(n);
        let mut upper = Vector::zeros(n);
        for i in 0..n {
            let mut s = 0.0;
            for j in 0..z.m {
                s += z.g[j * n + i].abs();
            }
            let r = up(inflate(s, z.m) + z.rounding[i]);
            lower[i] = down(z.center[i] - r);
            upper[i] = up(z.center[i] + r);
        }
        IntervalBox { lower, upper }
    }

    /// Whether `u`'s box lies inside the actuator limits (no clip needed).
    fn inside(&self, u: &Flat) -> bool {
        let Some((low, high)) = self.bounds else {
            return true;
        };
        let p = u.center.len();
        (0..p).all(|i| {
            let mut s = 0.0;
            for j in 0..u.m {
                s += u.g[j * p + i].abs();
            }
            let r = up(inflate(s, u.m) + u.rounding[i]);
            low[i] <= down(u.center[i] - r) && up(u.center[i] + r) <= high[i]
        })
    }

    /// The rounding-to-symbols rule of `closed_loop::symbolize_rounding`.
    fn symbolize(z: &mut Flat) -> bool {
        let n = z.center.len();
        let large = (0..n).any(|i| {
            let mag = z.center[i].abs() + (0..z.m).map(|j| z.g[j * n + i].abs()).sum::<f64>();
            z.rounding[i] > ROUNDING_TO_SYMBOLS * mag
        });
        if !large {
            return false;
        }
        let m = z.m;
        z.g.resize((m + n) * n, 0.0);
        for i in 0..n {
            z.g[(m + i) * n + i] = z.rounding[i];
            z.rounding[i] = 0.0;
        }
        z.m = m + n;
        true
    }

    /// The symbolic rollout from `s0`: the boxes `S_0 … S_T'`, the step where φ_reach was met and
    /// the last zonotope; `None` if a step leaves the fast path. With `tape`, records what the
    /// reverse sweep needs.
    pub fn rollout(
        &self,
        s0: &IntervalBox,
        horizon: usize,
        stop_at: Option<&Property>,
        mut tape: Option<&mut LinearTape>,
    ) -> Option<(Vec<IntervalBox>, Option<usize>, Zonotope)> {
        let n = s0.dims();
        // `Zonotope::from_box`.
        let mut z = Flat {
            center: (0..n).map(|i| 0.5 * (s0.lower[i] + s0.upper[i])).collect(),
            g: vec![0.0; n * n],
            m: n,
            rounding: vec![0.0; n],
        };
        for i in 0..n {
            let c = z.center[i];
            z.g[i * n + i] = up(s0.upper[i] - c).max(up(c - s0.lower[i]));
        }
        let mut u = Flat::default();
        let mut next = Flat::default();
        let mut boxes = Vec::with_capacity(horizon + 1);
        boxes.push(Self::concretize(&z));
        if let Some(t) = tape.as_deref_mut() {
            t.steps.clear();
            t.centers.clear();
            t.g.clear();
        }
        let mut reached_at = None;
        for step in 1..=horizon {
            Self::affine_sum(&[(self.k, &z)], self.kb, &mut u);
            if !self.inside(&u) {
                return None;
            }
            Self::affine_sum(&[(self.a, &z), (self.b, &u)], self.c, &mut next);
            let dyn_cols = next.m;
            Self::symbolize(&mut next);
            if next.m > n * self.order {
                return None;
            }
            if let Some(t) = tape.as_deref_mut() {
                t.steps.push((t.g.len(), z.m, dyn_cols));
                t.centers.extend_from_slice(&z.center);
                t.g.extend_from_slice(&z.g[..n * z.m]);
            }
            let b = Self::concretize(&next);
            if b.lower.iter().chain(b.upper.iter()).any(|v| v.is_nan()) {
                return None;
            }
            let stop =
                stop_at.is_some_and(|r| r.box_loss(b.lower.as_slice(), b.upper.as_slice()) == 0.0);
            boxes.push(b);
            std::mem::swap(&mut z, &mut next);
            if stop {
                reached_at = Some(step);
                break;
            }
        }
        let n_cols = z.m;
        let last = Zonotope {
            center: Vector::from_column_slice(&z.center),
            generators: Matrix::from_column_slice(n, n_cols, &z.g[..n * n_cols]),
            rounding: Vector::from_column_slice(&z.rounding),
        };
        if let Some(t) = tape {
            t.last = z;
        }
        Some((boxes, reached_at, last))
    }

    /// The reverse sweep: from the loss gradient w.r.t. every box (`box_grads[t] = (∂L/∂lower_t,
    /// ∂L/∂upper_t)`) to `∂L/∂θ` (`K` row-major, then `k`) and `∂L/∂(S0 center, radius)`.
    pub fn backward(
        &self,
        tape: &LinearTape,
        box_grads: &[(Vec<f64>, Vec<f64>)],
        theta: &mut [f64],
    ) -> (Vec<f64>, Vec<f64>) {
        let n = self.a.nrows();
        let p = self.k.nrows();
        let sign = |x: f64| {
            if x > 0.0 {
                1.0
            } else if x < 0.0 {
                -1.0
            } else {
                0.0
            }
        };
        let steps = tape.steps.len();
        // Adjoint of Z_{t+1}: center and generators (column-major, `adj_m` columns).
        let mut adj_c = vec![0.0; n];
        let mut adj_g: Vec<f64> = vec![0.0; n * tape.last.m];
        let mut adj_m = tape.last.m;
        let concretize_backward =
            |c: &mut [f64],
             g: &mut [f64],
             zg: &[f64],
             m: usize,
             (dl, du): &(Vec<f64>, Vec<f64>)| {
                for i in 0..n {
                    c[i] += dl[i] + du[i];
                }
                for j in 0..m {
                    for i in 0..n {
                        g[j * n + i] += (du[i] - dl[i]) * sign(zg[j * n + i]);
                    }
                }
            };
        concretize_backward(
            &mut adj_c,
            &mut adj_g,
            &tape.last.g,
            tape.last.m,
            &box_grads[steps],
        );
        let mut u_adj_c = vec![0.0; p];
        let mut u_adj_g: Vec<f64> = Vec::new();
        let mut in_c = vec![0.0; n];
        let mut in_g: Vec<f64> = Vec::new();
        for t in (0..steps).rev() {
            let (off, m, dyn_cols) = tape.steps[t];
            let zc = &tape.centers[t * n..(t + 1) * n];
            let zg = &tape.g[off..off + n * m];
            // Rounding generators carry no adjoint: only the first `dyn_cols` (= m) columns.
            let cols = dyn_cols.min(adj_m);
            // Z' = A Z + B U + c  ⇒  U_adj = Bᵀ Z'_adj, Z_adj = Aᵀ Z'_adj.
            in_c.iter_mut().for_each(|v| *v = 0.0);
            in_g.clear();
            in_g.resize(n * m, 0.0);
            u_adj_c.iter_mut().for_each(|v| *v = 0.0);
            u_adj_g.clear();
            u_adj_g.resize(p * m, 0.0);
            for i in 0..n {
                let gc = adj_c[i];
                for kk in 0..n {
                    in_c[kk] += self.a[(i, kk)] * gc;
                }
                for q in 0..p {
                    u_adj_c[q] += self.b[(i, q)] * gc;
                }
            }
            for j in 0..cols {
                for i in 0..n {
                    let gij = adj_g[j * n + i];
                    if gij == 0.0 {
                        continue;
                    }
                    for kk in 0..n {
                        in_g[j * n + kk] += self.a[(i, kk)] * gij;
                    }
                    for q in 0..p {
                        u_adj_g[j * p + q] += self.b[(i, q)] * gij;
                    }
                }
            }
            // U = K Z + k  ⇒  Z_adj += Kᵀ U_adj, K_adj += U_adj_c zcᵀ + U_adj_G zGᵀ, k_adj += U_adj_c.
            for q in 0..p {
                let gq = u_adj_c[q];
                for kk in 0..n {
                    in_c[kk] += self.k[(q, kk)] * gq;
                    theta[q * n + kk] += gq * zc[kk];
                }
                theta[p * n + q] += gq;
            }
            for j in 0..m {
                for q in 0..p {
                    let gq = u_adj_g[j * p + q];
                    if gq == 0.0 {
                        continue;
                    }
                    for kk in 0..n {
                        in_g[j * n + kk] += self.k[(q, kk)] * gq;
                        theta[q * n + kk] += gq * zg[j * n + kk];
                    }
                }
            }
            concretize_backward(&mut in_c, &mut in_g, zg, m, &box_grads[t]);
            std::mem::swap(&mut adj_c, &mut in_c);
            std::mem::swap(&mut adj_g, &mut in_g);
            adj_m = m;
        }
        // Z_0 = from_box: ∂L/∂center = adj_c, ∂L/∂radius_i = adj_G[i, i].
        let radius = (0..n).map(|i| adj_g[i * n + i]).collect();
        (adj_c, radius)
    }
}
