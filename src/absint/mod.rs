//! Abstract domains for the closed loop: intervals, affine forms, zonotopes, DeepPoly and DeepZ.
//!
//! The shapes (`docs/concepts.md` and `docs/design.md` tell the full story):
//!
//! - [`Interval`] / [`IntervalBox`]: outward-rounded interval arithmetic; S0 and per-step boxes.
//! - [`Zonotope`]: `{ c + G ε + δ : ε ∈ [−1, 1]^m, |δ| ≤ rounding }`. Column `j` of `G` is the
//!   noise symbol `ε_j`; symbols are shared between zonotopes **by column index**, and new symbols
//!   are appended as new columns. `rounding` is a per-row interval term that collects f64
//!   rounding error (it is not a symbol and is never differentiated).
//! - [`AffineForm`]: one coordinate `c + Σ_j a_j ε_j + δ`, the unit of the dynamics expression DAG.
//!   New symbols are drawn from a [`Symbols`] counter.
//! - [`LinearBound`]: the min-range / DeepZ enclosure `f(x) ∈ λx + μ + β ε_new` of a scalar
//!   function over `[l, u]`, with the partial derivatives of `λ, μ, β` in `(l, u)`.
//! - [`deeppoly`](mod@deeppoly) and [`deepz`](mod@deepz): MLP transformers from a state zonotope to an action zonotope
//!   that shares the state's symbols.
//!
//! Gradients: every transformer has a forward that also returns what its backward needs, and a
//! backward that *accumulates* (`+=`) the adjoints of its inputs from the adjoint of its output.
//! Adjoints have the shape of the value (a [`ZonotopeAdjoint`] is center + generators, a
//! [`FormAdjoint`] is center + coefficients). Rounding terms are for soundness only; they carry no
//! adjoint.

// Index loops over rows and columns read like the formulas they implement.
#![allow(clippy::needless_range_loop)]

pub mod affine_form;
pub mod deeppoly;
pub mod deepz;
pub mod interval;
mod kernels;
pub mod nonlinear;
pub mod reduce;
pub mod rounding;
pub mod zonotope;

#[cfg(test)]
pub(crate) mod testutil;

pub use affine_form::{AffineForm, FormAdjoint, ProductSaved, Symbols, UnarySaved};
pub use deeppoly::{deeppoly, DeepPolySaved};
pub use deepz::{deepz, DeepZSaved};

pub use interval::{Interval, IntervalBox};
pub use nonlinear::{LinearBound, UnaryOp};
pub use reduce::Reduction;
pub use zonotope::{ElementwiseSaved, Zonotope, ZonotopeAdjoint};

/// The adjoint of one policy layer's parameters (`∂L/∂W`, `∂L/∂b`).
#[derive(Debug, Clone, PartialEq)]
pub struct LayerAdjoint {
    pub weight: crate::linalg::Matrix,
    pub bias: crate::linalg::Vector,
}

impl LayerAdjoint {
    /// Zero adjoints shaped like `layers`.
    pub fn zeros_like(layers: &[crate::policy::Layer]) -> Vec<LayerAdjoint> {
        layers
            .iter()
            .map(|l| LayerAdjoint {
                weight: crate::linalg::Matrix::zeros(l.weight.nrows(), l.weight.ncols()),
                bias: crate::linalg::Vector::zeros(l.bias.len()),
            })
            .collect()
    }
}

/// Checks that `layers` chain from `input_dim` (and is non-empty).
pub(crate) fn check_layers(
    layers: &[crate::policy::Layer],
    input_dim: usize,
) -> Result<(), AbsintError> {
    if layers.is_empty() {
        return Err(AbsintError::DimensionMismatch {
            what: "network layers (count)",
            expected: 1,
            found: 0,
        });
    }
    let mut d = input_dim;
    for l in layers {
        if l.weight.ncols() != d {
            return Err(AbsintError::DimensionMismatch {
                what: "layer input width",
                expected: d,
                found: l.weight.ncols(),
            });
        }
        if l.bias.len() != l.weight.nrows() {
            return Err(AbsintError::DimensionMismatch {
                what: "layer bias length",
                expected: l.weight.nrows(),
                found: l.bias.len(),
            });
        }
        d = l.weight.nrows();
    }
    Ok(())
}

/// Why an abstract transformer could not produce a sound result.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AbsintError {
    /// A division (or reciprocal) whose divisor range contains zero: the abstraction cannot bound it.
    #[error("a division the abstraction cannot bound: the divisor ranges over [{lo}, {hi}], which contains 0")]
    DivisionByZeroRange { lo: f64, hi: f64 },
    /// A function value overflowed (e.g. `exp` of a range reaching above 709).
    #[error("{what} overflows on the range [{lo}, {hi}]")]
    Overflow {
        what: &'static str,
        lo: f64,
        hi: f64,
    },
    /// Shapes that must agree do not.
    #[error("dimension mismatch in {what}: expected {expected}, found {found}")]
    DimensionMismatch {
        what: &'static str,
        expected: usize,
        found: usize,
    },
    /// The input range of a nonlinear function is NaN or reversed: an earlier step diverged (e.g.
    /// `inf − inf` from extreme but finite weights). The part cannot be bounded.
    #[error(
        "the input range of {what} is [{lo}, {hi}], not an interval (the abstraction diverged)"
    )]
    NotAnInterval {
        what: &'static str,
        lo: f64,
        hi: f64,
    },
    /// A box with `lower > upper` (or NaN) in some dimension.
    #[error("empty box: dimension {dim} has lower {lo} > upper {hi}")]
    EmptyBox { dim: usize, lo: f64, hi: f64 },
}
