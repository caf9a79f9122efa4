//! The closed loop `F[π]` (Def. 4.1): one step is `s' = F(s, clip(π(s)))`, concretely and on
//! zonotopes; and the symbolic rollout (Def. 4.3) that records every step's interval box.
//!
//! One abstract step from the state zonotope `Z_t` (columns = noise symbols):
//! 1. `U = π^D(Z_t)`: the policy's abstract forward (shares `Z_t`'s symbols, may append new ones);
//! 2. the actuator limits of the benchmark clip `U` (skipped when `U`'s box already lies inside:
//!    the clip is then the identity, and no symbol is spent);
//! 3. `Z' = F^D(Z_t, U)`: the dynamics' abstract step;
//! 4. Girard order reduction of `Z'` to at most `n·order` generators;
//! 5. `S_{t+1} = γ_I(Z_{t+1})`, the interval concretization (rounded outward).
//!
//! A linear policy `u = Kx + k` (without its own clip) on linear dynamics `x' = Ax + Bu + c` runs
//! steps 1–3 as one map by `M = A + BK`, `d = Bk + c` ([`FusedLinear`], in [`super::step`] with
//! the other pieces the fast path and the TVLG step share) whenever the actuator
//! clip does not act: the same set up to rounding (the f64 errors of `M` and `d` enter the
//! rounding term, so it is sound for the exact closed loop, and so does the worst-case error of
//! the concrete two-stage f64 step `u = fl(Kx + k)`, `fl(c + Ax + Bu)`, so it is sound for the
//! simulated one), and one product instead of two. Such a loop's rollout first runs the fused
//! kernel of [`super::linear_loop`] (the same steps on flat buffers, bit-identical boxes) for as
//! long as its steps are fused steps, and continues here from where the kernel stopped.

use crate::absint::ops::clip::clip_rows;
use crate::absint::rounding::{down, inflate, up};
use crate::absint::zonotope::{set_columns, Scratch};
use crate::absint::{ElementwiseSaved, IntervalBox, Reduction, Zonotope, ZonotopeAdjoint};
use crate::dynamics::{Dynamics, SystemDynamics, SystemSaved};
use crate::linalg::{Matrix, Vector};
use crate::policy::{Policy, PolicyDomain, PolicyKind, PolicySaved};
use crate::spec::Property;

use super::linear_loop::{LinearLoop, LinearLoopTape};
use super::step::{symbolize_rounding, FusedLinear};
use super::step_boxes::StepBoxes;
use super::VerifyError;

/// Default Girard order ρ: at most `n·ρ` generators after each step (algorithms.md §2 suggests
/// ρ ≈ 20 for small n).
pub const DEFAULT_ORDER: usize = 20;

/// Most zonotopes kept in one thread's [`recycle_tape`] pool.
const POOL_CAPACITY: usize = 4096;

thread_local! {
    /// Zonotopes whose buffers a taped rollout can reuse (filled by [`recycle_tape`]): training
    /// runs thousands of rollouts of the same shapes, and a step that writes into a recycled
    /// zonotope of the right shape allocates nothing. Per thread, so rayon workers never share.
    static ZONOTOPE_POOL: std::cell::RefCell<Vec<Zonotope>> =
        const { std::cell::RefCell::new(Vec::new()) };
    /// The saved states of general steps (policy abstraction, actuator clip, dynamics) and of
    /// order reductions, for the same reuse: an MLP's DeepPoly or DeepZ state is dozens of small
    /// matrices, whose allocation would cost more than the arithmetic.
    // Boxed because `StepMaps::General` holds the box: pooling boxes keeps that allocation too.
    #[allow(clippy::vec_box)]
    static MAPS_POOL: std::cell::RefCell<Vec<Box<GeneralMaps>>> =
        const { std::cell::RefCell::new(Vec::new()) };
    static REDUCTION_POOL: std::cell::RefCell<Vec<ReducedFrom>> =
        const { std::cell::RefCell::new(Vec::new()) };
    /// The column map of the step being reduced: its kept columns are written here, in one hot
    /// buffer, and a taped step keeps only its few boxed columns ([`ReducedFrom`]).
    static REDUCTION_SCRATCH: std::cell::RefCell<Reduction> =
        const { std::cell::RefCell::new(Reduction {
            kept: Vec::new(),
            boxed: Vec::new(),
            input_columns: 0,
        }) };
}

/// A zonotope from this thread's pool (an empty one when the pool is empty).
fn pooled_zonotope() -> Zonotope {
    ZONOTOPE_POOL
        .with(|p| p.borrow_mut().pop())
        .unwrap_or_else(|| Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0)))
}

/// Saved general-step buffers from this thread's pool (fresh ones when the pool is empty).
/// Their contents are stale: every field is overwritten by [`ClosedLoop::general_maps`].
fn pooled_maps() -> Box<GeneralMaps> {
    MAPS_POOL.with(|p| p.borrow_mut().pop()).unwrap_or_else(|| {
        let empty = || Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0));
        Box::new(GeneralMaps {
            policy_saved: PolicySaved::Constant,
            actuator_clip: None,
            action: empty(),
            dynamics_saved: SystemSaved::Linear,
        })
    })
}

/// A reduction buffer from this thread's pool.
fn pooled_reduction() -> ReducedFrom {
    REDUCTION_POOL
        .with(|p| p.borrow_mut().pop())
        .unwrap_or_else(|| ReducedFrom {
            boxed: Vec::new(),
            input_columns: 0,
            dims: 0,
            boxed_signs: Vec::new(),
        })
}

/// Hands the buffers of one step's saved state to this thread's pools.
fn recycle_step(maps: StepMaps, reduced_from: Option<ReducedFrom>) {
    if let StepMaps::General(g) = maps {
        MAPS_POOL.with(|p| {
            let mut pool = p.borrow_mut();
            if pool.len() < POOL_CAPACITY {
                pool.push(g);
            }
        });
    }
    if let Some(r) = reduced_from {
        REDUCTION_POOL.with(|p| {
            let mut pool = p.borrow_mut();
            if pool.len() < POOL_CAPACITY {
                pool.push(r);
            }
        });
    }
}

/// Hands a zonotope's buffers to this thread's pool.
fn recycle_zonotope(z: Zonotope) {
    ZONOTOPE_POOL.with(|p| {
        let mut pool = p.borrow_mut();
        if pool.len() < POOL_CAPACITY {
            pool.push(z);
        }
    });
}

/// Hands the buffers of a finished tape (states, saved policy and dynamics states, reductions)
/// to this thread's pools, for the next rollout to reuse (see `ZONOTOPE_POOL`). Dropping a
/// tape instead is always correct; this only saves the allocations.
///
/// The entries go back last step first, so that the pools (stacks) hand out step 0's buffers
/// first: a backward sweep reads the tape from its last step to step 0, so step 0's buffers are
/// the ones most recently in the cache, and the next rollout's first steps write into them
/// (handed out in the other order, every step's writes would go to the coldest buffers).
pub fn recycle_tape(tape: Vec<StepTape>) {
    for entry in tape.into_iter().rev() {
        recycle_zonotope(entry.state);
        recycle_step(entry.maps, entry.reduced_from);
    }
}

/// A policy deployed on known dynamics, with the abstract-domain settings.
#[derive(Debug, Clone)]
pub struct ClosedLoop<'a> {
    pub dynamics: &'a SystemDynamics,
    pub policy: &'a Policy,
    /// Actuator limits `(low, high)` applied to every action.
    pub action_bounds: Option<(Vector, Vector)>,
    pub domain: PolicyDomain,
    /// Girard order ρ. Any value is accepted: one so large that `n·ρ` overflows means that no
    /// step is ever reduced.
    pub order: usize,
}

/// Everything the backward of one abstract step needs.
#[derive(Debug, Clone)]
pub struct StepTape {
    /// `Z_t`.
    pub state: Zonotope,
    /// How `F^D(Z_t, U)` was computed from `Z_t`.
    pub maps: StepMaps,
    /// Columns of `F^D(Z_t, U)` before its rounding terms became generators.
    pub dynamics_columns: usize,
    /// The order reduction of `F^D(Z_t, U)` (rounding symbolized); `None` when the reduction
    /// was the identity (then nothing is stored or copied).
    pub reduced_from: Option<ReducedFrom>,
}

/// What the backward of one step's Girard reduction reads: the boxed columns (the kept ones
/// are the others, in order) and the signs of the boxed entries, one byte each. The unreduced
/// zonotope itself (≈ n·(n·ρ + n + p) numbers) and the list of kept columns (≈ n·ρ indices) are
/// not kept: their buffers are reused at once, which keeps a taped rollout's saved state small
/// enough for the cache, and the forward writes them into the same hot buffers every step.
#[derive(Debug, Clone)]
pub struct ReducedFrom {
    /// [`Reduction::boxed`] (ascending).
    pub boxed: Vec<usize>,
    /// [`Reduction::input_columns`].
    pub input_columns: usize,
    /// Rows of the reduced zonotope.
    pub dims: usize,
    /// [`Reduction::boxed_signs_into`] of the unreduced zonotope.
    pub boxed_signs: Vec<i8>,
}

#[cfg(test)]
impl StepTape {
    /// Bytes of heap this step's saved state holds (buffer capacities; a DeepPoly policy's
    /// saved state in full, other policies' only their action), for the tape-size tests.
    pub(crate) fn heap_bytes(&self) -> usize {
        let zon = |z: &Zonotope| {
            8 * (z.center.data.as_vec().capacity()
                + z.generators.data.as_vec().capacity()
                + z.rounding.data.as_vec().capacity())
        };
        let maps = match &self.maps {
            StepMaps::General(g) => {
                std::mem::size_of::<GeneralMaps>()
                    + zon(&g.action)
                    + g.actuator_clip.as_ref().map_or(0, |(z, _)| zon(z))
                    + match &g.policy_saved {
                        PolicySaved::DeepPoly(s) => s.heap_bytes(),
                        _ => 0,
                    }
            }
            StepMaps::FusedLinear => 0,
        };
        let reduction = self
            .reduced_from
            .as_ref()
            .map_or(0, |r| 8 * r.boxed.capacity() + r.boxed_signs.capacity());
        zon(&self.state) + maps + reduction
    }
}

/// The policy and dynamics part of a taped step.
#[derive(Debug, Clone)]
pub enum StepMaps {
    /// Policy abstraction, actuator clip, dynamics step. Boxed: the saved state of a policy
    /// abstraction is large, and the enum is moved a few times per step, so the small fused
    /// variant would otherwise pay for copying it.
    General(Box<GeneralMaps>),
    /// One map by the rollout's [`FusedLinear`] (the actuator clip did not act).
    FusedLinear,
}

/// The saved state of a general (unfused) step.
#[derive(Debug, Clone)]
pub struct GeneralMaps {
    pub policy_saved: PolicySaved,
    /// The policy's action before the actuator clip, and the clip's enclosures when it acted.
    pub actuator_clip: Option<(Zonotope, ElementwiseSaved)>,
    /// The action fed to the dynamics.
    pub action: Zonotope,
    pub dynamics_saved: SystemSaved,
}

/// A symbolic rollout: the boxes `S_0 … S_T'` (and, when taped, each step's saved state).
#[derive(Debug, Clone)]
pub struct SymbolicRollout {
    /// `S_0` is the box of the initial zonotope (it contains the given S0 box).
    pub boxes: StepBoxes,
    /// The initial zonotope `Z_0`.
    pub initial: Zonotope,
    /// The fused kernel of a linear loop, when it applies (see [`ClosedLoop::symbolic_rollout`]).
    pub kernel: Option<LinearLoop>,
    /// The kernel's tape of steps `0 … kernel_steps − 1` (when taped).
    pub kernel_tape: LinearLoopTape,
    /// Steps computed by the kernel (they come first).
    pub kernel_steps: usize,
    /// One entry per step after the kernel's when taped (empty otherwise): entry `e` is step
    /// `kernel_steps + e`.
    pub tape: Vec<StepTape>,
    /// The last zonotope `Z_T'` (its box is the last of `boxes`).
    pub last: Zonotope,
    /// Step at which φ_reach was first met, when the rollout stopped there.
    pub reached_at: Option<usize>,
    /// The fused closed-loop map the steps used where their tape says so.
    pub fused: Option<FusedLinear>,
}

/// Whether every row's concretization `c_i ± (Σ_j |G_ij| + rounding_i)` (rounded outward as in
/// `Zonotope::concretize`) lies inside `[low_i, high_i]`. Allocation-free: it runs every step.
fn rows_inside(z: &Zonotope, (low, high): &(Vector, Vector)) -> bool {
    let m = z.num_generators();
    let mut sums = Scratch::new(z.dims());
    let sums = sums.get();
    z.abs_row_sums_into(sums);
    (0..z.dims()).all(|i| {
        let s = sums[i];
        let r = up(inflate(s, m) + z.rounding[i]);
        low[i] <= down(z.center[i] - r) && up(z.center[i] + r) <= high[i]
    })
}

impl ClosedLoop<'_> {
    /// Checks that policy, dynamics and bounds fit together.
    pub fn check(&self) -> Result<(), VerifyError> {
        let (n, p) = (self.dynamics.state_dim(), self.dynamics.action_dim());
        self.policy
            .check_dims(n, p)
            .map_err(|e| VerifyError::Policy(e.to_string()))?;
        if let Some((l, h)) = &self.action_bounds {
            if l.len() != p || h.len() != p {
                return Err(VerifyError::Policy(format!(
                    "action bounds have {} entries, the system takes {p} actions",
                    l.len()
                )));
            }
        }
        Ok(())
    }

    /// One concrete step of `F[π]`.
    pub fn concrete_step(&self, state: &[f64], next: &mut [f64]) {
        let mut action = vec![0.0; self.dynamics.action_dim()];
        self.policy.mean_action(state, &mut action);
        if let Some((l, h)) = &self.action_bounds {
            for (i, a) in action.iter_mut().enumerate() {
                *a = a.clamp(l[i], h[i]);
            }
        }
        self.dynamics.step(state, &action, next);
    }

    /// The concrete rollout `s_0, …, s_T` from one initial state.
    pub fn concrete_rollout(&self, s0: &[f64], horizon: usize) -> Vec<Vec<f64>> {
        let mut states = vec![s0.to_vec()];
        for _ in 0..horizon {
            let mut next = vec![0.0; s0.len()];
            self.concrete_step(states.last().map_or(s0, |s| s.as_slice()), &mut next);
            states.push(next);
        }
        states
    }

    /// The fused map of a linear policy without its own clip on linear dynamics, else `None`.
    pub fn fused_linear(&self) -> Option<FusedLinear> {
        let (SystemDynamics::Linear(lin), PolicyKind::Linear { gain, bias }) =
            (self.dynamics, &self.policy.kind)
        else {
            return None;
        };
        let fits = gain.shape() == (lin.b.ncols(), lin.a.ncols())
            && bias.len() == lin.b.ncols()
            && lin.c.len() == lin.a.nrows();
        // A policy that does not fit takes the general path, which reports the mismatch.
        if self.policy.action_clip.is_some() || !fits {
            return None;
        }
        let (m, m_err) = Zonotope::fused_matrix(&lin.a, &lin.b, gain);
        let column = |v: &Vector| Matrix::from_column_slice(v.len(), 1, v.as_slice());
        let (d, d_err) = Zonotope::fused_matrix(&column(&lin.c), &lin.b, &column(bias));
        Some(FusedLinear {
            m,
            m_err,
            d: d.column(0).into_owned(),
            d_err: d_err.column(0).into_owned(),
            b: lin.b.clone(),
            abs_a: lin.a.abs(),
            abs_b: lin.b.abs(),
            abs_k: gain.abs(),
            abs_bias: bias.abs(),
            abs_c: lin.c.abs(),
        })
    }

    /// One abstract step `Z_t ↦ Z_{t+1}`; returns the tape entry too when `taped`. With
    /// `fused` (from [`ClosedLoop::fused_linear`]) the step is one map whenever the actuator
    /// clip does not act; `action` is a reused buffer for the action of that check.
    pub fn abstract_step(
        &self,
        state: Zonotope,
        fused: Option<&FusedLinear>,
        action: &mut Zonotope,
        taped: bool,
    ) -> Result<(Zonotope, Option<StepTape>), VerifyError> {
        let mut spare = Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0));
        self.abstract_step_reusing(state, fused, action, &mut spare, taped)
    }

    /// [`ClosedLoop::abstract_step`] that builds a fused step's result in the buffers of
    /// `spare`, and, untaped, hands `state`'s buffers back in `spare` (an untaped rollout then
    /// allocates no zonotope per step).
    fn abstract_step_reusing(
        &self,
        state: Zonotope,
        fused: Option<&FusedLinear>,
        action: &mut Zonotope,
        spare: &mut Zonotope,
        taped: bool,
    ) -> Result<(Zonotope, Option<StepTape>), VerifyError> {
        let (mut unreduced, maps) = match (fused, &self.policy.kind) {
            (Some(f), PolicyKind::Linear { gain, bias })
                if self.action_bounds.as_ref().is_none_or(|bounds| {
                    Zonotope::affine_sum_into(&[(gain, &state)], Some(bias), action);
                    rows_inside(action, bounds)
                }) =>
            {
                let empty = Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0));
                let mut next = match std::mem::replace(spare, empty) {
                    z if z.dims() == 0 => pooled_zonotope(),
                    z => z,
                };
                state.affine_map_uncertain_into(
                    &f.m,
                    &f.m_err,
                    Some(&f.d),
                    Some(&f.d_err),
                    &mut next,
                );
                f.add_concrete_error(&state, &mut next);
                (next, StepMaps::FusedLinear)
            }
            _ => {
                let empty = Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0));
                let mut next = match std::mem::replace(spare, empty) {
                    z if z.dims() == 0 => pooled_zonotope(),
                    z => z,
                };
                let maps = self.general_maps(&state, &mut next, taped)?;
                (next, maps)
            }
        };
        let dynamics_columns = unreduced.num_generators();
        symbolize_rounding(&mut unreduced);
        let (next, reduced_from) =
            if unreduced.num_generators() <= unreduced.dims().saturating_mul(self.order.max(1)) {
                (unreduced, None)
            } else {
                let mut next = pooled_zonotope();
                let reduced_from = REDUCTION_SCRATCH.with(|cell| {
                    let reduction = &mut *cell.borrow_mut();
                    unreduced.reduce_girard_into(self.order, &mut next, reduction);
                    taped.then(|| {
                        let mut r = pooled_reduction();
                        r.boxed.clone_from(&reduction.boxed);
                        r.input_columns = reduction.input_columns;
                        r.dims = unreduced.dims();
                        reduction.boxed_signs_into(&unreduced, &mut r.boxed_signs);
                        r
                    })
                });
                recycle_zonotope(unreduced);
                (next, reduced_from)
            };
        let tape = if taped {
            Some(StepTape {
                state,
                maps,
                dynamics_columns,
                reduced_from,
            })
        } else {
            *spare = state;
            recycle_step(maps, reduced_from);
            None
        };
        Ok((next, tape))
    }

    /// Steps 1–3 of the module docs: policy abstraction, actuator clip, dynamics (into
    /// `unreduced`). The saved state is built in recycled buffers ([`MAPS_POOL`]); `taped`, the
    /// policy's saved state gives away what its backward recomputes (a smaller tape).
    fn general_maps(
        &self,
        state: &Zonotope,
        unreduced: &mut Zonotope,
        taped: bool,
    ) -> Result<StepMaps, VerifyError> {
        let mut maps = pooled_maps();
        let GeneralMaps {
            policy_saved,
            actuator_clip,
            action,
            dynamics_saved,
        } = &mut *maps;
        self.policy
            .abstract_action_into(state, self.domain, action, policy_saved)?;
        if taped {
            policy_saved.release_recomputable();
        }
        *actuator_clip = None;
        if let Some(bounds) = &self.action_bounds {
            if !rows_inside(action, bounds) {
                let (clipped, saved) = clip_rows(action, bounds)?;
                let unclipped = std::mem::replace(action, clipped);
                *actuator_clip = Some((unclipped, saved));
            }
        }
        match self.dynamics {
            SystemDynamics::Linear(lin) => {
                lin.abstract_step_into(state, action, unreduced);
                *dynamics_saved = SystemSaved::Linear;
            }
            dynamics => {
                let (z, saved) = dynamics.abstract_step(state, action)?;
                *unreduced = z;
                *dynamics_saved = saved;
            }
        }
        Ok(StepMaps::General(maps))
    }

    /// The symbolic rollout from the box `s0` for up to `horizon` steps, stopping at the first
    /// step whose box satisfies `stop_at` (φ_reach), if given. A box with a NaN bound ends the
    /// rollout with an error (the abstraction diverged; nothing can be claimed).
    pub fn symbolic_rollout(
        &self,
        s0: &IntervalBox,
        horizon: usize,
        stop_at: Option<&Property>,
        taped: bool,
    ) -> Result<SymbolicRollout, VerifyError> {
        self.symbolic_rollout_with(s0, horizon, stop_at, taped, true)
    }

    /// The fused kernel of this loop ([`LinearLoop`]): a linear policy without its own clip on
    /// linear dynamics, of the dimensions the kernel is compiled for.
    pub fn linear_loop(&self, fused: Option<&FusedLinear>) -> Option<LinearLoop> {
        match (fused, &self.policy.kind) {
            (Some(f), PolicyKind::Linear { gain, bias }) => {
                LinearLoop::new(f, gain, bias, self.action_bounds.as_ref(), self.order)
            }
            _ => None,
        }
    }

    /// [`ClosedLoop::symbolic_rollout`]; `use_kernel: false` runs every step on the general
    /// (reference) path, which the tests compare the kernel against.
    ///
    /// With `use_kernel` and a [`LinearLoop`] kernel, the kernel runs the first steps (as many as
    /// the reference would take as fused steps, normally all), and the general loop continues
    /// from its last state. Both compute the same boxes bit for bit.
    pub(crate) fn symbolic_rollout_with(
        &self,
        s0: &IntervalBox,
        horizon: usize,
        stop_at: Option<&Property>,
        taped: bool,
        use_kernel: bool,
    ) -> Result<SymbolicRollout, VerifyError> {
        let initial = Zonotope::from_box(s0);
        let mut boxes = StepBoxes::with_capacity(initial.dims(), horizon + 1);
        boxes.push_box(&initial.concretize());
        let mut reached_at = None;
        let fused = self.fused_linear();
        let stop_at = stop_at.map(Property::compile);
        let kernel = if use_kernel {
            self.linear_loop(fused.as_ref())
        } else {
            None
        };
        let mut kernel_tape = LinearLoopTape::default();
        let (mut z, kernel_steps) = match &kernel {
            Some(k) => {
                let run = k.rollout(
                    &initial,
                    horizon,
                    stop_at.as_ref(),
                    taped.then_some(&mut kernel_tape),
                    &mut boxes,
                )?;
                if run.reached {
                    reached_at = Some(run.steps);
                }
                (run.last, run.steps)
            }
            None => (initial.clone(), 0),
        };
        let general_steps = if reached_at.is_some() {
            0
        } else {
            horizon - kernel_steps
        };
        let mut tape = Vec::with_capacity(if taped { general_steps } else { 0 });
        let mut action = Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0));
        let mut spare = Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0));
        // One box buffer for every step's concretization (the boxes are stored flat).
        let mut b = IntervalBox {
            lower: Vector::zeros(0),
            upper: Vector::zeros(0),
        };
        for t in kernel_steps + 1..=kernel_steps + general_steps {
            let (next, entry) =
                self.abstract_step_reusing(z, fused.as_ref(), &mut action, &mut spare, taped)?;
            if let Some(e) = entry {
                tape.push(e);
            }
            next.concretize_into(&mut b);
            if b.lower.iter().chain(b.upper.iter()).any(|v| v.is_nan()) {
                return Err(VerifyError::Diverged { step: t });
            }
            let stop = stop_at
                .as_ref()
                .is_some_and(|r| r.holds_on_box(b.lower.as_slice(), b.upper.as_slice()));
            boxes.push_box(&b);
            z = next;
            if stop {
                reached_at = Some(t);
                break;
            }
        }
        Ok(SymbolicRollout {
            boxes,
            initial,
            kernel,
            kernel_tape,
            kernel_steps,
            tape,
            last: z,
            reached_at,
            fused,
        })
    }

    /// Backward of one taped step: from `∂L/∂Z_{t+1}` to `∂L/∂Z_t` (accumulated into
    /// `state_adj`) and `∂L/∂θ` (accumulated into `theta_adj`). `scratch` holds the intermediate
    /// adjoints; pass the same one for every step of a sweep so nothing is allocated per step.
    /// `fused` is the rollout's [`SymbolicRollout::fused`].
    pub fn abstract_step_backward(
        &self,
        tape: &StepTape,
        next_adj: &ZonotopeAdjoint,
        state_adj: &mut ZonotopeAdjoint,
        theta_adj: &mut [f64],
        fused: Option<&FusedLinear>,
        scratch: &mut StepAdjoints,
    ) {
        // `∂L/∂F^D(Z_t, U)`: through the order reduction, without the adjoint of the rounding
        // generators (they are constants).
        let unreduced_adj = &mut scratch.unreduced;
        match &tape.reduced_from {
            Some(r) => {
                // Sets every entry (no zeroing pass needed).
                Reduction::backward_from_boxed(
                    r.dims,
                    r.input_columns,
                    &r.boxed,
                    &r.boxed_signs,
                    next_adj,
                    unreduced_adj,
                );
            }
            None => {
                // Same shapes every step: copy into the buffers instead of reallocating.
                if unreduced_adj.center.len() == next_adj.center.len()
                    && unreduced_adj.generators.shape() == next_adj.generators.shape()
                {
                    unreduced_adj.center.copy_from(&next_adj.center);
                    unreduced_adj.generators.copy_from(&next_adj.generators);
                } else {
                    unreduced_adj.center.clone_from(&next_adj.center);
                    unreduced_adj.generators.clone_from(&next_adj.generators);
                }
            }
        }
        if unreduced_adj.generators.ncols() > tape.dynamics_columns {
            set_columns(&mut unreduced_adj.generators, tape.dynamics_columns);
        }
        let (policy_saved, actuator_clip, action, dynamics_saved) = match &tape.maps {
            StepMaps::General(g) => (
                &g.policy_saved,
                &g.actuator_clip,
                &g.action,
                &g.dynamics_saved,
            ),
            StepMaps::FusedLinear => {
                let f = fused.expect("a fused step is taped only by a rollout with a fused map");
                let (n, p) = (f.m.nrows(), f.b.ncols());
                if scratch.m_adj.shape() != (n, n) {
                    scratch.m_adj = Matrix::zeros(n, n);
                    scratch.d_adj = Vector::zeros(n);
                }
                scratch.m_adj.fill(0.0);
                scratch.d_adj.fill(0.0);
                tape.state.affine_map_backward(
                    &f.m,
                    unreduced_adj,
                    Some(state_adj),
                    Some(&mut scratch.m_adj),
                    Some(&mut scratch.d_adj),
                );
                // θ = (K row-major, k), as `Policy::params`: ∂K = Bᵀ∂M, ∂k = Bᵀ∂d.
                let (b, m_adj, d_adj) = (&f.b, &scratch.m_adj, &scratch.d_adj);
                for i in 0..p {
                    for j in 0..n {
                        theta_adj[i * n + j] +=
                            (0..n).map(|r| b[(r, i)] * m_adj[(r, j)]).sum::<f64>();
                    }
                    theta_adj[p * n + i] += (0..n).map(|r| b[(r, i)] * d_adj[r]).sum::<f64>();
                }
                return;
            }
        };
        let action_adj = &mut scratch.action;
        action_adj.reset_like(action);
        self.dynamics.abstract_step_backward(
            &tape.state,
            action,
            dynamics_saved,
            unreduced_adj,
            state_adj,
            action_adj,
        );
        let policy_adj = match actuator_clip {
            Some((unclipped, saved)) => {
                scratch.unclipped.reset_like(unclipped);
                unclipped.elementwise_backward(saved, action_adj, &mut scratch.unclipped);
                &scratch.unclipped
            }
            None => action_adj,
        };
        self.policy.abstract_action_backward_reusing(
            &tape.state,
            policy_saved,
            policy_adj,
            state_adj,
            theta_adj,
            &mut scratch.layers,
        );
    }
}

/// Reusable intermediate adjoints of [`ClosedLoop::abstract_step_backward`].
#[derive(Debug, Clone)]
pub struct StepAdjoints {
    unreduced: ZonotopeAdjoint,
    action: ZonotopeAdjoint,
    unclipped: ZonotopeAdjoint,
    m_adj: Matrix,
    d_adj: Vector,
    /// The MLP layers' parameter adjoints of one step.
    layers: Vec<crate::absint::LayerAdjoint>,
}

impl Default for StepAdjoints {
    fn default() -> StepAdjoints {
        StepAdjoints {
            unreduced: ZonotopeAdjoint::zeros(0, 0),
            action: ZonotopeAdjoint::zeros(0, 0),
            unclipped: ZonotopeAdjoint::zeros(0, 0),
            m_adj: Matrix::zeros(0, 0),
            d_adj: Vector::zeros(0),
            layers: Vec::new(),
        }
    }
}
