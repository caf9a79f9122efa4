//! Linear dynamics `x' = A x + B u + c` in discrete time, built directly or by discretizing a
//! continuous system `ẋ = A x + B u + c` with an Euler step or exactly (matrix exponential).

use super::{Dynamics, DynamicsError};
use crate::absint::{Zonotope, ZonotopeAdjoint};
use crate::linalg::{Matrix, Vector};

/// How a continuous-time linear system becomes a discrete step of length `dt`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Discretization {
    /// `x' = x + dt (A x + B u + c)`: what VRL's `Environment(continuous=True)` does.
    Euler,
    /// Zero-order hold on `u`: `x' = e^{A dt} x + (∫₀^dt e^{A τ} dτ)(B u + c)`, computed as one
    /// matrix exponential of the augmented matrix `[[A, B, c], [0, 0, 0]] dt`.
    Exact,
}

/// A discrete-time linear system `x' = A x + B u + c`.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearDynamics {
    pub a: Matrix,
    pub b: Matrix,
    pub c: Vector,
}

impl LinearDynamics {
    /// The discrete system `x' = A x + B u + c`. The shapes are checked by the caller
    /// (`bench::Benchmark` reports them against the file's fields).
    pub fn discrete(a: Matrix, b: Matrix, c: Vector) -> LinearDynamics {
        LinearDynamics { a, b, c }
    }

    /// Discretizes `ẋ = A x + B u + c` with step `dt`.
    pub fn continuous(
        a: &Matrix,
        b: &Matrix,
        c: &Vector,
        dt: f64,
        method: Discretization,
    ) -> LinearDynamics {
        let n = a.nrows();
        let m = b.ncols();
        match method {
            Discretization::Euler => LinearDynamics {
                a: Matrix::identity(n, n) + a * dt,
                b: b * dt,
                c: c * dt,
            },
            Discretization::Exact => {
                let k = n + m + 1;
                let mut aug = Matrix::zeros(k, k);
                aug.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
                aug.view_mut((0, n), (n, m)).copy_from(&(b * dt));
                aug.view_mut((0, n + m), (n, 1)).copy_from(&(c * dt));
                let e = expm(&aug);
                LinearDynamics {
                    a: e.view((0, 0), (n, n)).into_owned(),
                    b: e.view((0, n), (n, m)).into_owned(),
                    c: e.view((0, n + m), (n, 1)).column(0).into_owned(),
                }
            }
        }
    }
}

impl LinearDynamics {
    /// The abstract step `A z + B u + c` into `out`, whose buffers are reused (a closed loop
    /// runs it every step); the same zonotope as [`Dynamics::abstract_step`].
    pub fn abstract_step_into(&self, state: &Zonotope, action: &Zonotope, out: &mut Zonotope) {
        Zonotope::affine_sum_into(&[(&self.a, state), (&self.b, action)], Some(&self.c), out);
    }
}

impl Dynamics for LinearDynamics {
    type Saved = ();

    fn state_dim(&self) -> usize {
        self.a.nrows()
    }

    fn action_dim(&self) -> usize {
        self.b.ncols()
    }

    fn step(&self, state: &[f64], action: &[f64], next: &mut [f64]) {
        let n = self.state_dim();
        for (i, out) in next.iter_mut().enumerate().take(n) {
            let mut sum = self.c[i];
            for (j, s) in state.iter().enumerate() {
                sum += self.a[(i, j)] * s;
            }
            for (j, u) in action.iter().enumerate() {
                sum += self.b[(i, j)] * u;
            }
            *out = sum;
        }
    }

    /// `A Z + B U + c`: exact on the shared symbols, plus the rounding bound of the products.
    fn abstract_step(
        &self,
        state: &Zonotope,
        action: &Zonotope,
    ) -> Result<(Zonotope, ()), DynamicsError> {
        let mut out = Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0));
        self.abstract_step_into(state, action, &mut out);
        Ok((out, ()))
    }

    fn abstract_step_backward(
        &self,
        state: &Zonotope,
        action: &Zonotope,
        _saved: &(),
        next_adj: &ZonotopeAdjoint,
        state_adj: &mut ZonotopeAdjoint,
        action_adj: &mut ZonotopeAdjoint,
    ) {
        state.affine_map_backward(&self.a, next_adj, Some(state_adj), None, None);
        action.affine_map_backward(&self.b, next_adj, Some(action_adj), None, None);
    }
}

/// Matrix exponential by scaling and squaring with a Taylor series: the matrix is scaled by 2^-s
/// until its 1-norm is below 1/2, the series is summed to 20 terms (truncation error far below
/// f64 precision at that norm), then squared s times. Benchmark systems are small (n ≤ ~12), so
/// this simple method is accurate and fast enough.
pub fn expm(m: &Matrix) -> Matrix {
    let n = m.nrows();
    let norm = (0..n)
        .map(|j| m.column(j).iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let mut s = 0i32;
    while norm / 2f64.powi(s) > 0.5 && s < 60 {
        s += 1;
    }
    let scaled = m / 2f64.powi(s);
    let mut result = Matrix::identity(n, n);
    let mut term = Matrix::identity(n, n);
    for k in 1..=20 {
        term = &term * &scaled / k as f64;
        result += &term;
    }
    for _ in 0..s {
        result = &result * &result;
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expm_of_a_rotation_generator_is_the_rotation() {
        let w = 0.7;
        let m = Matrix::from_row_slice(2, 2, &[0.0, -w, w, 0.0]);
        let e = expm(&m);
        let expected = Matrix::from_row_slice(2, 2, &[w.cos(), -w.sin(), w.sin(), w.cos()]);
        assert!((e - expected).abs().max() < 1e-14);
    }

    #[test]
    fn exact_discretization_of_a_double_integrator_matches_closed_form() {
        // ẋ = v, v̇ = u: x' = x + dt v + dt²/2 u, v' = v + dt u.
        let a = Matrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = Matrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let c = Vector::zeros(2);
        let dt = 0.1;
        let d = LinearDynamics::continuous(&a, &b, &c, dt, Discretization::Exact);
        assert!((d.a[(0, 1)] - dt).abs() < 1e-15);
        assert!((d.b[(0, 0)] - dt * dt / 2.0).abs() < 1e-15);
        assert!((d.b[(1, 0)] - dt).abs() < 1e-15);
        let e = LinearDynamics::continuous(&a, &b, &c, dt, Discretization::Euler);
        assert_eq!(e.b[(0, 0)], 0.0);
        assert_eq!(e.a[(0, 1)], dt);
    }
}
