//! The network the abstract transformers consume: dense layers `y = act(W x + b)`, their
//! parameter adjoints, and the shape check every transformer runs first.
//!
//! A policy file stores its MLP as these layers; [`deepz`](mod@super::deepz) and
//! [`deeppoly`](mod@super::deeppoly) run them on zonotopes. Each activation is one of the
//! operators of [`ops`](super::ops) ([`Activation::op`]), whose file gives its value, enclosure
//! and DeepPoly lines.

use super::ops::lines::{Endpoints, Line};
use super::ops::relu::{self, Relu};
use super::ops::tanh::{self, Tanh};
use super::ops::{ScalarOp, UnaryOp};
use super::AbsintError;
use crate::linalg::{Matrix, Vector};
use serde::{Deserialize, Serialize};

/// Activation of an MLP layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    Tanh,
    Relu,
    Linear,
}

impl Activation {
    /// Applies the activation to one pre-activation value.
    pub fn apply(self, x: f64) -> f64 {
        match self {
            Activation::Tanh => Tanh.eval(x),
            Activation::Relu => Relu.eval(x),
            Activation::Linear => x,
        }
    }

    /// The elementwise operator of the activation (`None`: the identity).
    pub fn op(self) -> Option<UnaryOp> {
        match self {
            Activation::Tanh => Some(UnaryOp::Tanh),
            Activation::Relu => Some(UnaryOp::Relu),
            Activation::Linear => None,
        }
    }

    /// The DeepPoly lines of a neuron with pre-activation range `[l, u]`, from its operator's
    /// file, and the endpoint values they were built from.
    #[inline]
    pub(crate) fn deeppoly_relaxation(self, l: f64, u: f64) -> (Endpoints, Line, Line) {
        match self {
            Activation::Tanh => tanh::deeppoly_relaxation(l, u),
            Activation::Relu => relu::deeppoly_relaxation(l, u),
            Activation::Linear => {
                let (lo, hi) = Line::identity();
                (Endpoints::new(|x| (x, 1.0, 0.0), l, u), lo, hi)
            }
        }
    }
}

/// One dense layer `y = act(W x + b)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    pub weight: Matrix,
    pub bias: Vector,
    pub activation: Activation,
}

/// The adjoint of one layer's parameters (`∂L/∂W`, `∂L/∂b`).
#[derive(Debug, Clone, PartialEq)]
pub struct LayerAdjoint {
    pub weight: Matrix,
    pub bias: Vector,
}

impl LayerAdjoint {
    /// Zero adjoints shaped like `layers`.
    pub fn zeros_like(layers: &[Layer]) -> Vec<LayerAdjoint> {
        layers
            .iter()
            .map(|l| LayerAdjoint {
                weight: Matrix::zeros(l.weight.nrows(), l.weight.ncols()),
                bias: Vector::zeros(l.bias.len()),
            })
            .collect()
    }
}

/// Checks that `layers` chain from `input_dim` (and is non-empty).
pub(crate) fn check_layers(layers: &[Layer], input_dim: usize) -> Result<(), AbsintError> {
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
