//! The abstract forward of a policy on a state zonotope, and its backward to the state and to the
//! flat parameters θ (the order of [`Policy::params`]).
//!
//! The action zonotope shares the state's noise symbols (its first columns are the state's), so
//! the closed loop keeps the state–action correlation (algorithms.md §1d). `Linear` is an exact
//! affine map; `Mlp` goes through DeepPoly (default) or DeepZ from `absint`. The policy's own
//! `action_clip` is applied abstractly as well, with the clip enclosure.

use crate::absint::deeppoly::deeppoly_into;
use crate::absint::deepz::deepz_into;
use crate::absint::ops::clip::clip_rows;
use crate::absint::{
    deeppoly, deepz, AbsintError, DeepPolySaved, DeepZSaved, ElementwiseSaved, LayerAdjoint,
    Zonotope, ZonotopeAdjoint,
};
use crate::linalg::{Matrix, Vector};

use super::{Policy, PolicyKind};

/// The abstract domain for MLP policies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PolicyDomain {
    /// Relational bounds with back-substitution to the state's symbols (tighter).
    #[default]
    DeepPoly,
    /// Zonotope layer by layer (cheaper).
    DeepZ,
}

impl PolicyDomain {
    pub fn name(self) -> &'static str {
        match self {
            PolicyDomain::DeepPoly => "deeppoly",
            PolicyDomain::DeepZ => "deepz",
        }
    }
}

/// What the backward of [`Policy::abstract_action`] needs.
// The DeepPoly variant is the large one; a closed loop keeps this enum inside its boxed, pooled
// step state and rewrites it in place (`abstract_action_into`), so boxing the variant would only
// add an allocation and an indirection.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum PolicySaved {
    /// `K z + k`; the unclipped action and the clip's enclosures when the clip was active.
    Linear(Option<(Zonotope, ElementwiseSaved)>),
    DeepPoly(DeepPolySaved),
    DeepZ(DeepZSaved),
    /// A policy with no state dependence and no parameters (`Zero`).
    Constant,
}

impl PolicySaved {
    /// Gives away the parts of the saved state that the backward can recompute from the state
    /// zonotope (DeepPoly: see `DeepPolySaved::release_recomputable`; the backward's result is
    /// the same bit for bit). A taped closed loop calls it on every step to keep the tape small.
    pub fn release_recomputable(&mut self) {
        if let PolicySaved::DeepPoly(s) = self {
            s.release_recomputable();
        }
    }
}

impl Policy {
    /// The action zonotope for every state of `state` (see the module docs).
    pub fn abstract_action(
        &self,
        state: &Zonotope,
        domain: PolicyDomain,
    ) -> Result<(Zonotope, PolicySaved), AbsintError> {
        if state.dims() != self.obs_dim {
            return Err(AbsintError::DimensionMismatch {
                what: "policy input",
                expected: self.obs_dim,
                found: state.dims(),
            });
        }
        match &self.kind {
            PolicyKind::Linear { gain, bias } => {
                let a = state.affine_map(gain, Some(bias));
                match &self.action_clip {
                    Some(clip) => {
                        let (clipped, saved) = clip_rows(&a, clip)?;
                        Ok((clipped, PolicySaved::Linear(Some((a, saved)))))
                    }
                    None => Ok((a, PolicySaved::Linear(None))),
                }
            }
            PolicyKind::Mlp { layers } => match domain {
                PolicyDomain::DeepPoly => {
                    let (a, s) = deeppoly(layers, state, self.action_clip.as_ref())?;
                    Ok((a, PolicySaved::DeepPoly(s)))
                }
                PolicyDomain::DeepZ => {
                    let (a, s) = deepz(layers, state, self.action_clip.as_ref())?;
                    Ok((a, PolicySaved::DeepZ(s)))
                }
            },
            PolicyKind::Zero => Ok((
                Zonotope::new(
                    Vector::zeros(self.act_dim),
                    Matrix::zeros(self.act_dim, state.num_generators()),
                ),
                PolicySaved::Constant,
            )),
            PolicyKind::Uniform { low, high } => {
                // Any action of the box, independent of the state: fresh symbols.
                let m = state.num_generators();
                let p = self.act_dim;
                let mut g = Matrix::zeros(p, m + p);
                for i in 0..p {
                    g[(i, m + i)] = 0.5 * (high[i] - low[i]);
                }
                let c = Vector::from_fn(p, |i, _| 0.5 * (low[i] + high[i]));
                let mut z = Zonotope::new(c, g);
                // Midpoint and radius were rounded: cover the box exactly with a rounding term.
                for i in 0..p {
                    z.rounding[i] =
                        crate::absint::rounding::up(f64::EPSILON * (low[i].abs() + high[i].abs()));
                }
                Ok((z, PolicySaved::Constant))
            }
        }
    }

    /// [`Policy::abstract_action`] into existing buffers: an MLP's transformer writes into
    /// `out` and reuses the buffers of `saved` (when it holds the saved state of the same
    /// domain), so a closed loop allocates nothing per step; the result is the same bit for bit.
    /// Other policies compute a fresh action. On an error, `out` and `saved` hold no meaningful
    /// value.
    pub fn abstract_action_into(
        &self,
        state: &Zonotope,
        domain: PolicyDomain,
        out: &mut Zonotope,
        saved: &mut PolicySaved,
    ) -> Result<(), AbsintError> {
        let PolicyKind::Mlp { layers } = &self.kind else {
            let (a, s) = self.abstract_action(state, domain)?;
            *out = a;
            *saved = s;
            return Ok(());
        };
        if state.dims() != self.obs_dim {
            return Err(AbsintError::DimensionMismatch {
                what: "policy input",
                expected: self.obs_dim,
                found: state.dims(),
            });
        }
        let clip = self.action_clip.as_ref();
        match domain {
            PolicyDomain::DeepPoly => {
                if !matches!(saved, PolicySaved::DeepPoly(_)) {
                    *saved = PolicySaved::DeepPoly(DeepPolySaved::empty());
                }
                if let PolicySaved::DeepPoly(s) = saved {
                    deeppoly_into(layers, state, clip, out, s)?;
                }
            }
            PolicyDomain::DeepZ => {
                if !matches!(saved, PolicySaved::DeepZ(_)) {
                    *saved = PolicySaved::DeepZ(DeepZSaved::empty());
                }
                if let PolicySaved::DeepZ(s) = saved {
                    deepz_into(layers, state, clip, out, s)?;
                }
            }
        }
        Ok(())
    }

    /// Backward of [`Policy::abstract_action`]: accumulates `∂L/∂state` into `state_adj` and
    /// `∂L/∂θ` into `theta_adj` (length [`Policy::num_params`]).
    pub fn abstract_action_backward(
        &self,
        state: &Zonotope,
        saved: &PolicySaved,
        action_adj: &ZonotopeAdjoint,
        state_adj: &mut ZonotopeAdjoint,
        theta_adj: &mut [f64],
    ) {
        let mut layers = Vec::new();
        self.abstract_action_backward_reusing(
            state,
            saved,
            action_adj,
            state_adj,
            theta_adj,
            &mut layers,
        );
    }

    /// [`Policy::abstract_action_backward`] with the MLP layer adjoints in `layer_adj`, a buffer
    /// reused from step to step (zeroed here; its allocations are kept when the shapes match).
    pub fn abstract_action_backward_reusing(
        &self,
        state: &Zonotope,
        saved: &PolicySaved,
        action_adj: &ZonotopeAdjoint,
        state_adj: &mut ZonotopeAdjoint,
        theta_adj: &mut [f64],
        layer_adj: &mut Vec<LayerAdjoint>,
    ) {
        match (&self.kind, saved) {
            (PolicyKind::Linear { gain, bias }, PolicySaved::Linear(clip)) => {
                let mut pre_adj;
                let adj = match clip {
                    Some((unclipped, s)) => {
                        pre_adj = ZonotopeAdjoint::zeros_like(unclipped);
                        unclipped.elementwise_backward(s, action_adj, &mut pre_adj);
                        &pre_adj
                    }
                    None => action_adj,
                };
                let mut w_adj = Matrix::zeros(gain.nrows(), gain.ncols());
                let mut b_adj = Vector::zeros(bias.len());
                state.affine_map_backward(
                    gain,
                    adj,
                    Some(state_adj),
                    Some(&mut w_adj),
                    Some(&mut b_adj),
                );
                let mut k = 0;
                for i in 0..w_adj.nrows() {
                    for j in 0..w_adj.ncols() {
                        theta_adj[k] += w_adj[(i, j)];
                        k += 1;
                    }
                }
                for b in b_adj.iter() {
                    theta_adj[k] += b;
                    k += 1;
                }
            }
            (PolicyKind::Mlp { layers }, PolicySaved::DeepPoly(_) | PolicySaved::DeepZ(_)) => {
                let fits = layer_adj.len() == layers.len()
                    && layer_adj.iter().zip(layers.iter()).all(|(a, l)| {
                        a.weight.shape() == l.weight.shape() && a.bias.len() == l.bias.len()
                    });
                if fits {
                    for a in layer_adj.iter_mut() {
                        a.weight.fill(0.0);
                        a.bias.fill(0.0);
                    }
                } else {
                    *layer_adj = LayerAdjoint::zeros_like(layers);
                }
                match saved {
                    PolicySaved::DeepPoly(s) => {
                        s.backward(layers, state, action_adj, Some(state_adj), layer_adj)
                    }
                    PolicySaved::DeepZ(s) => {
                        s.backward(layers, state, action_adj, Some(state_adj), layer_adj)
                    }
                    _ => {}
                }
                let mut k = 0;
                for la in layer_adj.iter() {
                    for i in 0..la.weight.nrows() {
                        for j in 0..la.weight.ncols() {
                            theta_adj[k] += la.weight[(i, j)];
                            k += 1;
                        }
                    }
                    for b in la.bias.iter() {
                        theta_adj[k] += b;
                        k += 1;
                    }
                }
            }
            _ => {}
        }
    }
}
