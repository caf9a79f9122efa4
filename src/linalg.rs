//! The one matrix vocabulary of marvel: nalgebra's dynamically sized matrices and vectors.
//!
//! Every module speaks in these aliases so that a state, a generator matrix or a policy gain
//! reads the same everywhere.

/// A dense column vector of `f64` (a state, an action, a zonotope center).
pub type Vector = nalgebra::DVector<f64>;
/// A dense matrix of `f64` (a gain `K`, a dynamics matrix `A`, a generator matrix).
pub type Matrix = nalgebra::DMatrix<f64>;
