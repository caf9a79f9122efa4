//! `Model`: a compiled MJCF model, loaded once, immutable, shared between threads by `Arc`.

use std::ffi::CString;
use std::os::raw::c_char;
use std::path::{Path, PathBuf};
use std::ptr::NonNull;
use std::sync::{Arc, Mutex};

use super::error::{guarded, init, SimError};
use super::ffi;

/// `mj_loadXML` keeps process-global "last XML" state, so loads are serialized.
static LOAD_LOCK: Mutex<()> = Mutex::new(());

/// Kinds of named MuJoCo objects marvel looks up.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObjKind {
    Body,
    Joint,
    Site,
    Geom,
}

impl ObjKind {
    fn raw(self) -> i32 {
        (match self {
            ObjKind::Body => ffi::mjOBJ_BODY,
            ObjKind::Joint => ffi::mjOBJ_JOINT,
            ObjKind::Site => ffi::mjOBJ_SITE,
            ObjKind::Geom => ffi::mjOBJ_GEOM,
        }) as i32
    }
    fn name(self) -> &'static str {
        match self {
            ObjKind::Body => "body",
            ObjKind::Joint => "joint",
            ObjKind::Site => "site",
            ObjKind::Geom => "geom",
        }
    }
}

/// A compiled MuJoCo model (`mjModel`). Immutable after loading: MuJoCo's stepping functions
/// take `const mjModel*`, so one `Model` is shared read-only by every thread's [`super::Data`].
pub struct Model {
    ptr: NonNull<ffi::mjModel>,
    path: PathBuf,
}

// SAFETY: the mjModel is never written after `load` returns (only `const mjModel*` is handed
// to MuJoCo), and MuJoCo documents concurrent read-only use of one model from many threads.
unsafe impl Send for Model {}
unsafe impl Sync for Model {}

/// MuJoCo's numerical integrator (`mjtIntegrator`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Integrator {
    Euler,
    Rk4,
    Implicit,
    /// A value this MuJoCo version does not define.
    Other(u32),
}

/// The physics options of a compiled model ([`Model::physics_options`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhysicsOptions {
    pub integrator: Integrator,
    /// Seconds per physics step.
    pub timestep: f64,
    pub gravity: [f64; 3],
    /// The constraint solver's maximum iterations (MuJoCo's default is 100).
    pub iterations: usize,
}

impl Model {
    /// Loads and compiles the MJCF file at `path`. The loader's error text becomes the error
    /// message, prefixed with the file name.
    pub fn load(path: &Path) -> Result<Arc<Model>, SimError> {
        init()?;
        // Checked here so a missing file gets the OS's words, not the XML parser's, and so
        // the parser is never handed an over-large file or a stream.
        std::fs::File::open(path)
            .and_then(|_| crate::io::input::check_size(path, crate::io::input::MJCF_FILE))
            .map_err(|e| SimError::Load {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
        let c_path =
            CString::new(path.as_os_str().as_encoded_bytes()).map_err(|_| SimError::Load {
                path: path.to_path_buf(),
                message: "the path contains a NUL byte".into(),
            })?;
        Self::compile(path, &c_path, std::ptr::null())
    }

    /// Compiles MJCF text held in memory (the models built into the binary). `name` is the
    /// file name shown in messages; the text is handed to MuJoCo through its virtual file
    /// system, so nothing is read from disk.
    pub fn load_from_str(name: &str, xml: &str) -> Result<Arc<Model>, SimError> {
        init()?;
        let load_err = |message: String| SimError::Load {
            path: PathBuf::from(name),
            message,
        };
        let c_name =
            CString::new(name).map_err(|_| load_err("the name contains a NUL byte".into()))?;
        if name.len() >= ffi::mjMAXVFSNAME as usize {
            return Err(load_err(
                "the name is too long for MuJoCo's virtual file system".into(),
            ));
        }
        let bytes = xml.as_bytes();
        // MuJoCo raises a fatal error for an empty virtual file.
        if bytes.is_empty() {
            return Err(load_err("the model text is empty".into()));
        }
        if bytes.len() as u64 > crate::io::input::MJCF_FILE.limit {
            return Err(load_err(format!(
                "the model text is {} bytes, larger than the limit of {} bytes for a {}",
                bytes.len(),
                crate::io::input::MJCF_FILE.limit,
                crate::io::input::MJCF_FILE.what
            )));
        }
        let mut vfs = zeroed_vfs();
        // SAFETY: a zeroed mjVFS is valid plain data; mj_defaultVFS initialises it.
        unsafe { ffi::mj_defaultVFS(&mut *vfs) };
        // SAFETY: the VFS is initialised; the new file gets `bytes.len()` bytes of storage,
        // which we fill exactly.
        let result = unsafe {
            let make = guarded(|| {
                ffi::mj_makeEmptyFileVFS(&mut *vfs, c_name.as_ptr(), bytes.len() as i32)
            });
            let status = match make {
                Ok(status) => status,
                Err(e) => {
                    ffi::mj_deleteVFS(&mut *vfs);
                    return Err(load_err(e.to_string()));
                }
            };
            let index = ffi::mj_findFileVFS(&*vfs, c_name.as_ptr());
            if status != 0 || index < 0 {
                Err(load_err(
                    "MuJoCo's virtual file system refused the file".into(),
                ))
            } else {
                let dst = vfs.filedata[index as usize] as *mut u8;
                std::ptr::copy_nonoverlapping(bytes.as_ptr(), dst, bytes.len());
                Self::compile(Path::new(name), &c_name, &*vfs)
            }
        };
        // SAFETY: frees the buffers mj_makeEmptyFileVFS allocated.
        unsafe { ffi::mj_deleteVFS(&mut *vfs) };
        result
    }

    fn compile(
        path: &Path,
        c_path: &CString,
        vfs: *const ffi::mjVFS,
    ) -> Result<Arc<Model>, SimError> {
        let load_err = |message: String| SimError::Load {
            path: path.to_path_buf(),
            message,
        };
        let mut err_buf = vec![0 as c_char; 1000];
        let raw = {
            let _guard = LOAD_LOCK.lock().unwrap_or_else(|p| p.into_inner());
            // SAFETY: c_path is NUL-terminated, err_buf has the size we pass, vfs is null or
            // initialised.
            guarded(|| unsafe {
                ffi::mj_loadXML(
                    c_path.as_ptr(),
                    vfs,
                    err_buf.as_mut_ptr(),
                    err_buf.len() as i32,
                )
            })
            .map_err(|e| load_err(e.to_string()))?
        };
        match NonNull::new(raw) {
            Some(ptr) => Ok(Arc::new(Model {
                ptr,
                path: path.to_path_buf(),
            })),
            None => {
                // SAFETY: MuJoCo NUL-terminates the message inside the buffer.
                let text = unsafe { std::ffi::CStr::from_ptr(err_buf.as_ptr()) }
                    .to_string_lossy()
                    .trim()
                    .replace('\n', " ");
                Err(load_err(if text.is_empty() {
                    "MuJoCo could not compile the model".to_string()
                } else {
                    text
                }))
            }
        }
    }

    /// The file this model was loaded from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The raw model, for FFI calls that take `const mjModel*`.
    pub fn raw(&self) -> *const ffi::mjModel {
        self.ptr.as_ptr()
    }

    fn m(&self) -> &ffi::mjModel {
        // SAFETY: the pointer is valid and unaliased-mutably for the model's lifetime.
        unsafe { self.ptr.as_ref() }
    }

    /// Number of generalized coordinates.
    pub fn nq(&self) -> usize {
        self.m().nq as usize
    }
    /// Number of degrees of freedom.
    pub fn nv(&self) -> usize {
        self.m().nv as usize
    }
    /// Number of actuators (controls).
    pub fn nu(&self) -> usize {
        self.m().nu as usize
    }
    /// Number of bodies, including the world body.
    pub fn nbody(&self) -> usize {
        self.m().nbody as usize
    }
    /// Physics timestep in seconds.
    pub fn timestep(&self) -> f64 {
        self.m().opt.timestep
    }

    /// The physics options of `<option>` that decide how the model integrates: integrator,
    /// timestep, gravity and the constraint solver's iteration cap.
    pub fn physics_options(&self) -> PhysicsOptions {
        let opt = &self.m().opt;
        PhysicsOptions {
            integrator: match opt.integrator as u32 {
                x if x == ffi::mjINT_EULER => Integrator::Euler,
                x if x == ffi::mjINT_RK4 => Integrator::Rk4,
                x if x == ffi::mjINT_IMPLICIT => Integrator::Implicit,
                other => Integrator::Other(other),
            },
            timestep: opt.timestep,
            gravity: opt.gravity,
            iterations: opt.iterations.max(0) as usize,
        }
    }

    /// Control range `[low, high]` of each actuator (`(-inf, inf)` when not ctrllimited).
    pub fn ctrl_range(&self) -> Vec<(f64, f64)> {
        let m = self.m();
        (0..self.nu())
            .map(|i| {
                // SAFETY: actuator_ctrllimited has nu entries, actuator_ctrlrange 2*nu.
                unsafe {
                    if *m.actuator_ctrllimited.add(i) != 0 {
                        (
                            *m.actuator_ctrlrange.add(2 * i),
                            *m.actuator_ctrlrange.add(2 * i + 1),
                        )
                    } else {
                        (f64::NEG_INFINITY, f64::INFINITY)
                    }
                }
            })
            .collect()
    }

    /// Initial configuration `qpos0` (nq values).
    pub fn qpos0(&self) -> &[f64] {
        // SAFETY: qpos0 has nq entries and lives as long as the model.
        unsafe { std::slice::from_raw_parts(self.m().qpos0, self.nq()) }
    }

    /// The id of the named object, or an error naming it and the model file.
    pub fn id(&self, kind: ObjKind, name: &str) -> Result<usize, SimError> {
        let c = CString::new(name).map_err(|_| SimError::Invalid(format!("bad name {name:?}")))?;
        // SAFETY: valid model and NUL-terminated name.
        let id = unsafe { ffi::mj_name2id(self.raw(), kind.raw(), c.as_ptr()) };
        if id < 0 {
            Err(SimError::Invalid(format!(
                "model {} has no {} named {name:?}",
                self.path.display(),
                kind.name()
            )))
        } else {
            Ok(id as usize)
        }
    }

    /// A private, mutable copy of this model (for the renderer, which sets the off-screen
    /// buffer size in `vis.global`).
    pub(crate) fn copy_raw(&self) -> Result<NonNull<ffi::mjModel>, SimError> {
        // SAFETY: a null destination asks MuJoCo to allocate the copy.
        let raw = guarded(|| unsafe { ffi::mj_copyModel(std::ptr::null_mut(), self.raw()) })?;
        NonNull::new(raw).ok_or_else(|| SimError::Mujoco("mj_copyModel failed".into()))
    }
}

/// A zeroed `mjVFS` allocated directly on the heap: the struct is about 2 MB (file names are
/// inline arrays), too big for a worker thread's stack.
fn zeroed_vfs() -> Box<ffi::mjVFS> {
    let layout = std::alloc::Layout::new::<ffi::mjVFS>();
    // SAFETY: the layout is non-zero-sized; all-zero bytes are a valid mjVFS (integers, chars
    // and null pointers), and the allocation is handed to Box with the same layout.
    unsafe {
        let ptr = std::alloc::alloc_zeroed(layout) as *mut ffi::mjVFS;
        if ptr.is_null() {
            std::alloc::handle_alloc_error(layout);
        }
        Box::from_raw(ptr)
    }
}

impl Drop for Model {
    fn drop(&mut self) {
        // SAFETY: we own the model; no Data outlives it (each Data holds an Arc<Model>).
        unsafe { ffi::mj_deleteModel(self.ptr.as_ptr()) };
    }
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("path", &self.path)
            .field("nq", &self.nq())
            .field("nv", &self.nv())
            .field("nu", &self.nu())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// MuJoCo's virtual file system raises a fatal error for an empty file: it must come back
    /// as an error, not unwind out of `load_from_str` as an uncaught panic.
    #[test]
    fn empty_model_text_is_an_error_not_an_unwind() {
        let e = Model::load_from_str("empty.xml", "")
            .unwrap_err()
            .to_string();
        assert!(e.contains("the model text is empty"), "{e}");
        let ok = Model::load_from_str("tiny.xml", "<mujoco><worldbody/></mujoco>");
        assert!(ok.is_ok());
    }
}
