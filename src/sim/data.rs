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
    /// Where the constraint matrix's two `njmax × njmax` blocks lie in the data buffer (`None`
    /// when the buffer is not laid out as expected: then every reset is `mj_resetData`).
    square: Option<SquareBlocks>,
}

/// Byte offsets in the data buffer of `efc_AR_colind` (int) and `efc_AR` (f64), the two
/// `njmax × njmax` arrays that make up most of MuJoCo 2.2's data buffer (3 MB of Pusher's with
/// the default `njmax` of 500).
///
/// MuJoCo writes them only as `nefc × nefc` blocks (row `r` of the dense or the uncompressed
/// sparse layout at `r * nefc`, see `mj_projectConstraint`), after `mj_makeConstraint` has
/// raised `maxuse_efc` to `nefc`. So after any stretch of steps since a reset, the entries past
/// the first `maxuse_efc²` are still the zeros the reset left: zeroing those first entries and
/// the rest of the buffer restores exactly the buffer `mj_resetData` makes, without writing the
/// megabytes it would.
#[derive(Debug, Clone, Copy)]
struct SquareBlocks {
    colind: usize,
    ar: usize,
    njmax: usize,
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
            square: None,
        };
        data.square = data.square_blocks();
        data.reset_full()?;
        Ok(data)
    }

    /// The layout of the two square blocks, checked: both inside the buffer, in order, apart.
    fn square_blocks(&self) -> Option<SquareBlocks> {
        let d = self.d();
        // SAFETY: a valid model.
        let njmax = usize::try_from(unsafe { (*self.model.raw()).njmax }).ok()?;
        let (buffer, nbuffer) = (d.buffer as usize, usize::try_from(d.nbuffer).ok()?);
        let colind = (d.efc_AR_colind as usize).checked_sub(buffer)?;
        let ar = (d.efc_AR as usize).checked_sub(buffer)?;
        let cells = njmax.checked_mul(njmax)?;
        let laid_out = colind.checked_add(cells.checked_mul(4)?)? <= ar
            && ar.checked_add(cells.checked_mul(8)?)? <= nbuffer;
        laid_out.then_some(SquareBlocks { colind, ar, njmax })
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

    /// Back to `qpos0`, zero velocity, zero controls, cleared warnings: the data `mj_resetData`
    /// makes, byte for byte (header and buffer), without rewriting the parts of the buffer no
    /// step has touched since the last reset: of the constraint matrix's two `njmax × njmax`
    /// arrays (most of the buffer), only the first `maxuse_efc²` entries, the only ones a step
    /// writes. After an interrupted call, or with an unexpected buffer layout, it is
    /// `mj_resetData` itself.
    pub fn reset(&mut self) -> Result<(), SimError> {
        match self.square {
            Some(blocks) if !self.needs_reset => {
                // SAFETY: a valid, exclusively owned model/data pair, whose buffer layout
                // `square_blocks` checked.
                unsafe { self.reset_in_place(blocks) };
                take_last_warning();
                self.sync_warning_counters();
                Ok(())
            }
            _ => self.reset_full(),
        }
    }

    /// `mj_resetData` itself (it clears the whole data buffer).
    pub fn reset_full(&mut self) -> Result<(), SimError> {
        let (m, d) = (self.model.raw(), self.ptr.as_ptr());
        // SAFETY: valid model/data pair.
        guarded(|| unsafe { ffi::mj_resetData(m, d) })?;
        self.needs_reset = false;
        take_last_warning();
        self.sync_warning_counters();
        Ok(())
    }

    /// What MuJoCo 2.2.2's `mj_resetData` does (engine_io.c, `_resetData` with debug value 0),
    /// with the buffer's `memset` narrowed to what a step can have written.
    ///
    /// # Safety
    /// `blocks` must describe this data's buffer, and no MuJoCo call may have been interrupted
    /// since the last reset.
    unsafe fn reset_in_place(&mut self, blocks: SquareBlocks) {
        let m = &*self.model.raw();
        let d = &mut *self.ptr.as_ptr();
        // The header.
        d.pstack = 0;
        d.maxuse_stack = 0;
        d.maxuse_con = 0;
        let used = usize::try_from(d.maxuse_efc).unwrap_or(0).min(blocks.njmax);
        d.maxuse_efc = 0;
        std::ptr::write_bytes(d.warning.as_mut_ptr(), 0, d.warning.len());
        std::ptr::write_bytes(d.timer.as_mut_ptr(), 0, d.timer.len());
        std::ptr::write_bytes(d.solver.as_mut_ptr(), 0, d.solver.len());
        d.solver_iter = 0;
        d.solver_nnz = 0;
        d.solver_fwdinv = [0.0; 2];
        d.ne = 0;
        d.nf = 0;
        d.nefc = 0;
        d.ncon = 0;
        d.time = 0.0;
        d.energy = [0.0; 2];
        // The buffer: all zeros, the square blocks only where a step can have written them.
        let buffer = d.buffer.cast::<u8>();
        let nbuffer = d.nbuffer as usize;
        let cells = blocks.njmax * blocks.njmax;
        let (colind_end, ar_end) = (blocks.colind + 4 * cells, blocks.ar + 8 * cells);
        std::ptr::write_bytes(buffer, 0, blocks.colind);
        std::ptr::write_bytes(buffer.add(blocks.colind), 0, 4 * used * used);
        std::ptr::write_bytes(buffer.add(colind_end), 0, blocks.ar - colind_end);
        std::ptr::write_bytes(buffer.add(blocks.ar), 0, 8 * used * used);
        std::ptr::write_bytes(buffer.add(ar_end), 0, nbuffer - ar_end);
        // qpos = qpos0; the mocap bodies at their model poses.
        if !m.qpos0.is_null() {
            std::ptr::copy_nonoverlapping(m.qpos0, d.qpos, m.nq as usize);
        }
        if !m.body_mocapid.is_null() {
            for i in 0..m.nbody as usize {
                let id = *m.body_mocapid.add(i);
                if id >= 0 {
                    let id = id as usize;
                    std::ptr::copy_nonoverlapping(
                        m.body_pos.add(3 * i),
                        d.mocap_pos.add(3 * id),
                        3,
                    );
                    std::ptr::copy_nonoverlapping(
                        m.body_quat.add(4 * i),
                        d.mocap_quat.add(4 * id),
                        4,
                    );
                }
            }
        } else {
            for i in 0..m.nmocap as usize {
                *d.mocap_quat.add(4 * i) = 1.0;
            }
        }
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

    /// Resets `data` with [`Data::reset`] and a copy of it with `mj_resetData`; asserts that
    /// both have the same header and buffer, byte for byte. Returns the constraint rows the
    /// steps before had used at most.
    fn reset_and_compare_with_mj_reset_data(data: &mut Data, label: &str) -> i32 {
        let m = data.model().raw();
        // SAFETY: a valid model/data pair; mj_copyData allocates the twin.
        let twin = unsafe { ffi::mj_copyData(std::ptr::null_mut(), m, data.raw()) };
        assert!(!twin.is_null());
        // SAFETY: valid and exclusively owned.
        let used = unsafe { (*data.raw()).maxuse_efc };
        data.reset().unwrap();
        // SAFETY: a valid pair.
        unsafe { ffi::mj_resetData(m, twin) };
        // SAFETY: both valid; the header is the struct up to `buffer`, the buffer `nbuffer`
        // bytes.
        unsafe {
            let (a, b) = (&*data.raw(), &*twin);
            let head = std::mem::offset_of!(ffi::mjData, buffer);
            let bytes = |d: &ffi::mjData| {
                let p = (d as *const ffi::mjData).cast::<u8>();
                std::slice::from_raw_parts(p, head)
            };
            assert!(bytes(a) == bytes(b), "{label}: header differs");
            let buffer = |d: &ffi::mjData| {
                std::slice::from_raw_parts(d.buffer.cast::<u8>(), d.nbuffer as usize)
            };
            assert_eq!(a.nbuffer, b.nbuffer);
            let first = buffer(a).iter().zip(buffer(b)).position(|(x, y)| x != y);
            assert_eq!(first, None, "{label}: buffer differs at byte {first:?}");
            ffi::mj_deleteData(twin);
        }
        used
    }

    #[test]
    fn reset_leaves_the_data_of_mj_reset_data_byte_for_byte_on_every_model() {
        let models = [
            ("hopper.xml", include_str!("../../models/hopper.xml")),
            ("reacher.xml", include_str!("../../models/reacher.xml")),
            ("pusher.xml", include_str!("../../models/pusher.xml")),
            ("thrower.xml", include_str!("../../models/thrower.xml")),
            (
                "double_pendulum.xml",
                include_str!("../../models/double_pendulum.xml"),
            ),
        ];
        for (name, xml) in models {
            let model = Model::load_from_str(name, xml).unwrap();
            let mut data = Data::new(model.clone()).unwrap();
            assert!(
                data.square.is_some(),
                "{name}: the buffer layout is recognised"
            );
            reset_and_compare_with_mj_reset_data(&mut data, &format!("{name} fresh"));
            let nu = model.nu();
            let mut most_rows = 0;
            // A cheap deterministic sequence of controls in [-1, 1]: the arms swing and hit
            // things, the hopper falls over.
            let mut x = 0x9e37_79b9_7f4a_7c15u64;
            for episode in 0..4 {
                for t in 0..300 {
                    let ctrl: Vec<f64> = (0..nu)
                        .map(|_| {
                            x = x
                                .wrapping_mul(6364136223846793005)
                                .wrapping_add(1442695040888963407);
                            (x >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
                        })
                        .collect();
                    data.set_ctrl(&ctrl).unwrap();
                    if episode == 2 && t == 100 {
                        // Diverge: MuJoCo warns and resets the data inside the step; the
                        // episode goes on from there.
                        data.qvel_mut()[0] = 1e300;
                    }
                    data.step().unwrap();
                }
                let label = format!("{name} after episode {episode}");
                most_rows = most_rows.max(reset_and_compare_with_mj_reset_data(&mut data, &label));
            }
            if name != "double_pendulum.xml" && name != "reacher.xml" {
                assert!(most_rows > 0, "{name}: the steps made constraints");
            }
        }
    }
}
