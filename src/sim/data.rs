//! `Data`: the per-thread mutable simulation state (`mjData`) of one [`Model`].

use std::ptr::NonNull;
use std::sync::Arc;

use super::error::{guarded, take_last_warning, SimError};
use super::ffi;
use super::model::Model;

/// What a step reported besides the new state.
#[derive(Debug, Clone, PartialEq)]
pub enum StepStatus {
    /// No MuJoCo warning was raised.
    Ok,
    /// MuJoCo raised a warning (e.g. bad qacc, which makes it reset the state): the
    /// simulation has diverged and its state no longer follows the trajectory.
    Diverged { warning: String },
}

/// Per-thread simulation state. `Send` (it may move to a worker thread) but not `Sync`.
pub struct Data {
    model: Arc<Model>,
    ptr: NonNull<ffi::mjData>,
    /// Warning counters seen so far, to detect new warnings after each step.
    seen: [i32; ffi::mjNWARNING as usize],
    /// Set when a MuJoCo error interrupted a call: the data must be reset before further use.
    needs_reset: bool,
}

// SAFETY: an mjData is owned exclusively by this value; MuJoCo has no thread affinity.
unsafe impl Send for Data {}

const WARNING_NAMES: [&str; ffi::mjNWARNING as usize] = [
    "near-singular inertia matrix",
    "too many contacts",
    "too many constraints",
    "too many visual geoms",
    "bad number in qpos",
    "bad number in qvel",
    "bad number in qacc (unstable simulation)",
    "bad number in ctrl",
];

impl Data {
    /// Allocates fresh data for `model` (state at `qpos0`, zero velocity).
    pub fn new(model: Arc<Model>) -> Result<Data, SimError> {
        // SAFETY: a valid model.
        let raw = guarded(|| unsafe { ffi::mj_makeData(model.raw()) })?;
        let ptr = NonNull::new(raw).ok_or_else(|| SimError::Mujoco("mj_makeData failed".into()))?;
        let mut data = Data {
            model,
            ptr,
            seen: [0; ffi::mjNWARNING as usize],
            needs_reset: false,
        };
        data.reset()?;
        Ok(data)
    }

    /// The model this data belongs to.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// The raw data pointer, for FFI calls.
    pub fn raw(&mut self) -> *mut ffi::mjData {
        self.ptr.as_ptr()
    }

    fn d(&self) -> &ffi::mjData {
        // SAFETY: valid and exclusively owned.
        unsafe { self.ptr.as_ref() }
    }

    /// `mj_resetData`: back to `qpos0`, zero velocity, zero controls, cleared warnings.
    pub fn reset(&mut self) -> Result<(), SimError> {
        let (m, d) = (self.model.raw(), self.ptr.as_ptr());
        // SAFETY: valid model/data pair.
        guarded(|| unsafe { ffi::mj_resetData(m, d) })?;
        self.needs_reset = false;
        take_last_warning();
        self.sync_warning_counters();
        Ok(())
    }

    /// `mj_forward`: recomputes positions, velocities and forces for the current state
    /// (needed after writing qpos/qvel directly, as a reset does).
    pub fn forward(&mut self) -> Result<(), SimError> {
        self.check_usable()?;
        let (m, d) = (self.model.raw(), self.ptr.as_ptr());
        // SAFETY: valid model/data pair.
        guarded(|| unsafe { ffi::mj_forward(m, d) }).inspect_err(|_| self.needs_reset = true)?;
        Ok(())
    }

    /// One physics step (`mj_step`). Reports divergence through MuJoCo's per-data warning
    /// counters, which are exact for this data and unaffected by other threads.
    pub fn step(&mut self) -> Result<StepStatus, SimError> {
        self.check_usable()?;
        let (m, d) = (self.model.raw(), self.ptr.as_ptr());
        // SAFETY: valid model/data pair.
        guarded(|| unsafe { ffi::mj_step(m, d) }).inspect_err(|_| self.needs_reset = true)?;
        Ok(self.new_warning())
    }

    /// `n` physics steps; stops at the first warning.
    pub fn step_n(&mut self, n: usize) -> Result<StepStatus, SimError> {
        for _ in 0..n {
            let status = self.step()?;
            if status != StepStatus::Ok {
                return Ok(status);
            }
        }
        Ok(StepStatus::Ok)
    }

    fn check_usable(&self) -> Result<(), SimError> {
        if self.needs_reset {
            Err(SimError::Invalid(
                "simulation data was interrupted by a MuJoCo error; reset it first".into(),
            ))
        } else {
            Ok(())
        }
    }

    fn sync_warning_counters(&mut self) {
        // SAFETY: valid and exclusively owned.
        let warning = unsafe { self.ptr.as_ref() }.warning;
        for (s, w) in self.seen.iter_mut().zip(warning.iter()) {
            *s = w.number;
        }
    }

    fn new_warning(&mut self) -> StepStatus {
        let mut status = StepStatus::Ok;
        // SAFETY: valid and exclusively owned.
        let counters = unsafe { &self.ptr.as_ref().warning };
        for (i, (seen, counter)) in self.seen.iter_mut().zip(counters.iter()).enumerate() {
            if counter.number != *seen {
                *seen = counter.number;
                // Contact/constraint buffer overflows degrade accuracy but do not make the
                // state meaningless; still, the rollout no longer follows MuJoCo's model, so
                // any warning counts as divergence.
                if status == StepStatus::Ok {
                    let text = take_last_warning().unwrap_or_else(|| WARNING_NAMES[i].to_string());
                    status = StepStatus::Diverged { warning: text };
                }
            }
        }
        status
    }

    /// Simulation time in seconds.
    pub fn time(&self) -> f64 {
        self.d().time
    }

    /// Generalized coordinates (nq).
    pub fn qpos(&self) -> &[f64] {
        // SAFETY: qpos has nq entries.
        unsafe { std::slice::from_raw_parts(self.d().qpos, self.model.nq()) }
    }
    /// Mutable generalized coordinates (nq).
    pub fn qpos_mut(&mut self) -> &mut [f64] {
        let n = self.model.nq();
        // SAFETY: qpos has nq entries, exclusively borrowed through &mut self.
        unsafe { std::slice::from_raw_parts_mut(self.d().qpos, n) }
    }
    /// Generalized velocities (nv).
    pub fn qvel(&self) -> &[f64] {
        // SAFETY: qvel has nv entries.
        unsafe { std::slice::from_raw_parts(self.d().qvel, self.model.nv()) }
    }
    /// Mutable generalized velocities (nv).
    pub fn qvel_mut(&mut self) -> &mut [f64] {
        let n = self.model.nv();
        // SAFETY: qvel has nv entries, exclusively borrowed.
        unsafe { std::slice::from_raw_parts_mut(self.d().qvel, n) }
    }
    /// Constraint forces in joint space (nv).
    pub fn qfrc_constraint(&self) -> &[f64] {
        // SAFETY: qfrc_constraint has nv entries.
        unsafe { std::slice::from_raw_parts(self.d().qfrc_constraint, self.model.nv()) }
    }
    /// Sets the controls. The length must be `nu` and every value finite (MuJoCo would flag a
    /// non-finite control with a warning and zero all controls).
    pub fn set_ctrl(&mut self, ctrl: &[f64]) -> Result<(), SimError> {
        let nu = self.model.nu();
        if ctrl.len() != nu {
            return Err(SimError::Invalid(format!(
                "control has {} values, the model has {nu} actuators",
                ctrl.len()
            )));
        }
        if let Some(i) = ctrl.iter().position(|c| !c.is_finite()) {
            return Err(SimError::Invalid(format!(
                "control {i} is {} (must be finite)",
                ctrl[i]
            )));
        }
        // SAFETY: ctrl has nu entries, exclusively borrowed.
        unsafe { std::slice::from_raw_parts_mut(self.d().ctrl, nu) }.copy_from_slice(ctrl);
        Ok(())
    }
    /// Controls currently applied (nu).
    pub fn ctrl(&self) -> &[f64] {
        // SAFETY: ctrl has nu entries.
        unsafe { std::slice::from_raw_parts(self.d().ctrl, self.model.nu()) }
    }
    /// World position of a body's frame.
    pub fn xpos(&self, body: usize) -> [f64; 3] {
        assert!(body < self.model.nbody(), "body id out of range");
        // SAFETY: xpos has 3*nbody entries.
        unsafe {
            let p = self.d().xpos.add(3 * body);
            [*p, *p.add(1), *p.add(2)]
        }
    }
    /// World position of a body's center of mass (`xipos`, what gym's `get_body_com` returns).
    pub fn body_com(&self, body: usize) -> [f64; 3] {
        assert!(body < self.model.nbody(), "body id out of range");
        // SAFETY: xipos has 3*nbody entries.
        unsafe {
            let p = self.d().xipos.add(3 * body);
            [*p, *p.add(1), *p.add(2)]
        }
    }
    /// World position of a site.
    pub fn site_xpos(&self, site: usize) -> [f64; 3] {
        // SAFETY: the model's nsite bounds the index; site_xpos has 3*nsite entries.
        unsafe {
            assert!(
                site < (*self.model.raw()).nsite as usize,
                "site id out of range"
            );
            let p = self.d().site_xpos.add(3 * site);
            [*p, *p.add(1), *p.add(2)]
        }
    }
}

impl Drop for Data {
    fn drop(&mut self) {
        // SAFETY: we own the data.
        unsafe { ffi::mj_deleteData(self.ptr.as_ptr()) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mujoco_error_inside_the_engine_becomes_an_error_and_the_data_recovers_after_reset() {
        let xml = include_str!("../../models/hopper.xml");
        let model = Model::load_from_str("hopper.xml", xml).unwrap();
        let mut data = Data::new(model).unwrap();
        let d = data.raw();
        // Asking the engine's stack allocator for more than the stack holds makes MuJoCo call
        // mju_error from inside mj_stackAlloc ("Stack overflow"); our handler unwinds out.
        // SAFETY: valid data; the call never returns normally.
        let err = guarded(|| unsafe { ffi::mj_stackAlloc(d, i32::MAX / 2) }).unwrap_err();
        assert!(err.to_string().contains("Stack overflow"), "{err}");
        data.needs_reset = true; // what Data's own wrappers do after an error
        assert!(data.step().is_err(), "unusable until reset");
        data.reset().unwrap();
        assert_eq!(data.step().unwrap(), StepStatus::Ok);
        assert!(data.time() > 0.0);
    }
}
