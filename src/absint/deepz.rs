//! DeepZ (Singh et al. NeurIPS 2018): an MLP run layer by layer on zonotopes.
//!
//! Each dense layer is an exact [`Zonotope::affine_map`]; each tanh / ReLU layer is the
//! elementwise enclosure of its operator in [`ops`](super::ops) (tanh slope `min(g'(l), g'(u))`,
//! ReLU the chord `u/(u − l)` in the mixed case), which appends one new symbol per neuron. The
//! output shares the input's symbols: with m input columns and hidden nonlinear neurons
//! `h_1 + … + h_k`, it has `m + Σ h_i` columns (`+ p` with the output clip), in that order.
//!
//! This is the cheaper, usually looser alternative to [`deeppoly`](mod@super::deeppoly); both take
//! and return the same shapes so a closed loop can switch between them.

use super::network::{check_layers, Layer, LayerAdjoint};
use super::ops::clip::clip_rows;
use super::ops::{ElementwiseSaved, UnaryOp};
use super::zonotope::{Zonotope, ZonotopeAdjoint};
use super::AbsintError;
use crate::linalg::Vector;

/// What [`deepz`]'s backward needs: every intermediate zonotope and enclosure.
#[derive(Debug, Clone)]
pub struct DeepZSaved {
    /// Pre-activation zonotope of every nonlinear layer (for a linear layer, whose backward
    /// needs none, whatever an earlier call left in the buffer).
    pub pre: Vec<Zonotope>,
    /// Post-activation zonotope of every layer but the last (the next layer's input).
    pub post: Vec<Zonotope>,
    /// The enclosures of every nonlinear layer (`None` for linear ones).
    pub act: Vec<Option<ElementwiseSaved>>,
    /// The unclipped output and the clip's enclosures, when clipping.
    pub clip: Option<(Zonotope, ElementwiseSaved)>,
    /// The elementwise ops of the current layer (a reused buffer, not read by the backward).
    ops: Vec<UnaryOp>,
}

impl DeepZSaved {
    /// Nothing saved yet: the buffers for [`deepz_into`].
    pub fn empty() -> DeepZSaved {
        DeepZSaved {
            pre: Vec::new(),
            post: Vec::new(),
            act: Vec::new(),
            clip: None,
            ops: Vec::new(),
        }
    }
}

/// DeepZ image of the state zonotope `input` under the MLP `layers`, optionally clipped to
/// `clip = (low, high)`. Errors on shapes that do not chain.
pub fn deepz(
    layers: &[Layer],
    input: &Zonotope,
    clip: Option<&(Vector, Vector)>,
) -> Result<(Zonotope, DeepZSaved), AbsintError> {
    let mut out = Zonotope::new(Vector::zeros(0), crate::linalg::Matrix::zeros(0, 0));
    let mut saved = DeepZSaved::empty();
    deepz_into(layers, input, clip, &mut out, &mut saved)?;
    Ok((out, saved))
}

/// [`deepz`] into existing buffers: `out` and `saved` (from an earlier call, of any shapes)
/// keep their allocations, so a closed loop that runs it every step allocates nothing once the
/// shapes have settled. The result is the same bit for bit as [`deepz`]'s (every buffer is
/// overwritten or zeroed before it is read). On an error, `out` and `saved` hold no
/// meaningful value.
pub fn deepz_into(
    layers: &[Layer],
    input: &Zonotope,
    clip: Option<&(Vector, Vector)>,
    out: &mut Zonotope,
    saved: &mut DeepZSaved,
) -> Result<(), AbsintError> {
    check_layers(layers, input.dims())?;
    let nl = layers.len();
    let empty = || Zonotope::new(Vector::zeros(0), crate::linalg::Matrix::zeros(0, 0));
    saved.pre.resize_with(nl, empty);
    saved.post.resize_with(nl.saturating_sub(1), empty);
    saved.act.resize_with(nl, || None);
    // The last layer writes into `out`, or into the unclipped buffer when clipping.
    let mut unclipped = match (clip, saved.clip.take()) {
        (Some(_), Some((z, _))) => Some(z),
        (Some(_), None) => Some(empty()),
        (None, _) => None,
    };
    for (k, layer) in layers.iter().enumerate() {
        let (done, rest) = saved.post.split_at_mut(k);
        let x_in = if k == 0 { input } else { &done[k - 1] };
        let target = if k + 1 < nl {
            &mut rest[0]
        } else {
            unclipped.as_mut().unwrap_or(&mut *out)
        };
        match layer.activation.op() {
            Some(op) => {
                let x = &mut saved.pre[k];
                Zonotope::affine_sum_into(&[(&layer.weight, x_in)], Some(&layer.bias), x);
                saved.ops.clear();
                saved.ops.resize(x.dims(), op);
                let act = saved.act[k].get_or_insert_with(|| ElementwiseSaved {
                    bounds: Vec::new(),
                    first_symbol: 0,
                });
                x.elementwise_into(&saved.ops, target, act)?;
            }
            None => {
                // A linear layer's output is its pre-activation; its backward never reads
                // `pre[k]`.
                Zonotope::affine_sum_into(&[(&layer.weight, x_in)], Some(&layer.bias), target);
                saved.act[k] = None;
            }
        }
    }
    saved.clip = None;
    if let (Some(c), Some(unclipped)) = (clip, unclipped) {
        let (clipped, s) = clip_rows(&unclipped, c)?;
        *out = clipped;
        saved.clip = Some((unclipped, s));
    }
    Ok(())
}

thread_local! {
    /// Adjoint buffers that [`DeepZSaved::backward`] reuses from call to call: a closed loop runs
    /// it once per step with the same shapes, and allocating two adjoints per layer and step
    /// cost more than the layer's products. Per thread, so rayon workers never share.
    static ADJOINT_POOL: std::cell::RefCell<Vec<ZonotopeAdjoint>> =
        const { std::cell::RefCell::new(Vec::new()) };
}

/// A zero adjoint shaped like `z`, in a buffer from [`ADJOINT_POOL`] when there is one.
fn pooled_adjoint(z: &Zonotope) -> ZonotopeAdjoint {
    match ADJOINT_POOL.with(|p| p.borrow_mut().pop()) {
        Some(mut a) => {
            a.reset_like(z);
            a
        }
        None => ZonotopeAdjoint::zeros_like(z),
    }
}

/// Hands `a` back to [`ADJOINT_POOL`] (a few per thread at most).
fn recycle_adjoint(a: ZonotopeAdjoint) {
    ADJOINT_POOL.with(|p| {
        let mut pool = p.borrow_mut();
        if pool.len() < 8 {
            pool.push(a);
        }
    });
}

impl DeepZSaved {
    /// Backward of [`deepz`]: accumulates `∂L/∂(input center, generators)` into `in_adj` (if
    /// given) and `∂L/∂(W_k, b_k)` into `layer_adj[k]`.
    pub fn backward(
        &self,
        layers: &[Layer],
        input: &Zonotope,
        out_adj: &ZonotopeAdjoint,
        in_adj: Option<&mut ZonotopeAdjoint>,
        layer_adj: &mut [LayerAdjoint],
    ) {
        // `∂L/∂(layer output)`, owned once a backward has produced it (`owned`), and the
        // pre-activation adjoint of the current layer; both pooled buffers.
        let mut owned: Option<ZonotopeAdjoint> = None;
        let mut pre_adj: Option<ZonotopeAdjoint> = None;
        if let Some((unclipped, s)) = &self.clip {
            let mut a = pooled_adjoint(unclipped);
            unclipped.elementwise_backward(s, out_adj, &mut a);
            owned = Some(a);
        }
        let mut in_adj = in_adj;
        for k in (0..layers.len()).rev() {
            let adj = owned.as_ref().unwrap_or(out_adj);
            if let Some(s) = &self.act[k] {
                let x = &self.pre[k];
                let mut a = match pre_adj.take() {
                    Some(mut a) => {
                        a.reset_like(x);
                        a
                    }
                    None => pooled_adjoint(x),
                };
                x.elementwise_backward(s, adj, &mut a);
                pre_adj = Some(a);
            }
            let x_adj = match (&self.act[k], &pre_adj) {
                (Some(_), Some(a)) => a,
                _ => adj,
            };
            let la = &mut layer_adj[k];
            if k == 0 {
                input.affine_map_backward(
                    &layers[0].weight,
                    x_adj,
                    in_adj.as_deref_mut(),
                    Some(&mut la.weight),
                    Some(&mut la.bias),
                );
                break;
            }
            let x_in = &self.post[k - 1];
            let mut next = pooled_adjoint(x_in);
            x_in.affine_map_backward(
                &layers[k].weight,
                x_adj,
                Some(&mut next),
                Some(&mut la.weight),
                Some(&mut la.bias),
            );
            if let Some(old) = owned.replace(next) {
                recycle_adjoint(old);
            }
        }
        for a in owned.into_iter().chain(pre_adj) {
            recycle_adjoint(a);
        }
    }
}
