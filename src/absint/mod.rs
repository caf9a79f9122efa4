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
//! - [`ops`]: every nonlinear operator in one file each, with the same meanings side by side
//!   (value, derivative, f64 error, interval range, the min-range / DeepZ enclosure
//!   [`LinearBound`] `f(x) ∈ λx + μ + β ε_new` with its partial derivatives, DeepPoly lines for
//!   the activations), and the transformers that apply them to zonotopes and affine forms.
//! - [`network`]: the dense layers the network transformers consume.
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
pub mod network;
pub mod ops;
pub mod reduce;
pub mod rounding;
pub mod zonotope;

#[cfg(test)]
pub(crate) mod testutil;

pub use affine_form::{AffineForm, FormAdjoint, Symbols};
pub use deeppoly::{deeppoly, DeepPolySaved};
pub use deepz::{deepz, DeepZSaved};

pub use interval::{Interval, IntervalBox};
pub use network::{Activation, Layer, LayerAdjoint};
pub use ops::division::DivSaved;
pub use ops::product::ProductSaved;
pub use ops::{ElementwiseSaved, LinearBound, ScalarOp, UnaryOp, UnarySaved};
pub use reduce::Reduction;
pub use zonotope::{Zonotope, ZonotopeAdjoint};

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
