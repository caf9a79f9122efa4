//! MuJoCo's process-global error and warning hooks, turned into Rust errors and per-thread
//! warning text.
//!
//! # Why unwinding
//!
//! In MuJoCo 2.2.2 `mju_error` calls `mju_user_error(msg)` and, if that handler *returns*,
//! `mju_error` returns to its caller, which then carries on with a state MuJoCo considers
//! impossible (a failed stack allocation returns a dangling pointer, for instance). The
//! default handler (null hook) prints, waits for Enter and calls `exit(1)`. So a handler must
//! not return. MuJoCo's own Python bindings solve this by throwing a C++ exception from the
//! handler through the C frames of the engine; marvel does the Rust equivalent:
//!
//! * `mujoco_error_handler` is an `extern "C-unwind"` function that starts an unwind with a
//!   [`MujocoFatal`] payload (`std::panic::resume_unwind`, so the panic hook prints nothing);
//! * every imported MuJoCo function is declared `"C-unwind"` (see `build.rs`), which is what
//!   makes unwinding through those frames defined behaviour; the engine is C compiled with
//!   unwind tables (`.eh_frame`) and its frames hold no destructors, so unwinding through them
//!   is equivalent to a `longjmp`, which MuJoCo documents as the intended use of the hook;
//! * every call that can raise an error goes through [`guarded`], which catches exactly that
//!   payload (other panics are resumed) and returns [`SimError::Mujoco`]. The unwind stays on
//!   the thread that called MuJoCo, so this is thread-safe with one `Data` per thread.
//!
//! After an error the `mjData` involved may hold a half-finished step (its stack pointer is not
//! restored), so `Data` marks itself as needing a reset (`mj_resetData` restores it).
//!
//! Inputs are also validated before they reach MuJoCo (file existence, control length and
//! finiteness), so in normal use the handler never fires.
//!
//! # Warnings
//!
//! MuJoCo counts warnings per `mjData` in `d->warning[mjNWARNING]`; `Data::step` reads those
//! counters after each step, which is thread-safe and is how a rollout is marked diverged. The
//! global warning hook only keeps the most recent message text in a thread-local, so that the
//! divergence can be reported with MuJoCo's own words; nothing is printed.

use std::cell::RefCell;
use std::ffi::CStr;
use std::os::raw::c_char;
use std::panic::{self, AssertUnwindSafe};
use std::path::PathBuf;
use std::sync::OnceLock;

use super::ffi;

/// Errors from the simulator layer.
#[derive(Debug, Clone, thiserror::Error)]
pub enum SimError {
    /// The linked libmujoco is not the version the bindings were generated for.
    #[error(
        "libmujoco version mismatch: the library reports {library} but marvel was built against the MuJoCo {header} headers; install libmujoco 2.2.2 (Debian package libmujoco-dev)"
    )]
    VersionMismatch { library: i32, header: i32 },
    /// An MJCF file could not be read or compiled.
    #[error("cannot load MJCF model {}: {message}", path.display())]
    Load { path: PathBuf, message: String },
    /// MuJoCo raised a fatal error (its `mju_error`).
    #[error("MuJoCo error: {0}")]
    Mujoco(String),
    /// A caller passed something MuJoCo must not see.
    #[error("{0}")]
    Invalid(String),
    /// OSMesa / OpenGL set-up failed.
    #[error("rendering: {0}")]
    Render(String),
}

/// Unwind payload carrying MuJoCo's fatal error message.
#[derive(Debug)]
pub struct MujocoFatal(pub String);

thread_local! {
    static LAST_WARNING: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// Takes (and clears) the text of the most recent MuJoCo warning raised on this thread.
pub fn take_last_warning() -> Option<String> {
    LAST_WARNING.with(|w| w.borrow_mut().take())
}

fn message_from(msg: *const c_char) -> String {
    if msg.is_null() {
        return "(no message)".to_string();
    }
    // SAFETY: MuJoCo passes a NUL-terminated C string that lives for the call.
    unsafe { CStr::from_ptr(msg) }
        .to_string_lossy()
        .into_owned()
}

/// The replacement for MuJoCo's fatal error handler: never returns, unwinds to [`guarded`].
unsafe extern "C-unwind" fn mujoco_error_handler(msg: *const c_char) {
    let text = message_from(msg);
    panic::resume_unwind(Box::new(MujocoFatal(text)));
}

/// The replacement for MuJoCo's warning handler: remembers the text for this thread.
unsafe extern "C-unwind" fn mujoco_warning_handler(msg: *const c_char) {
    let text = message_from(msg);
    LAST_WARNING.with(|w| *w.borrow_mut() = Some(text));
}

/// Checks the library version and installs the hooks, once per process. Every entry point
/// into MuJoCo (`Model::load`, the renderer) calls it first.
pub fn init() -> Result<(), SimError> {
    static INIT: OnceLock<Result<(), SimError>> = OnceLock::new();
    INIT.get_or_init(|| {
        // SAFETY: mj_version has no preconditions.
        check_version(unsafe { ffi::mj_version() }, ffi::mjVERSION_HEADER as i32)?;
        // SAFETY: the hooks are plain function-pointer globals; they are written once here,
        // under the OnceLock, before any other MuJoCo call of this process can run.
        unsafe {
            ffi::mju_user_error = Some(mujoco_error_handler);
            ffi::mju_user_warning = Some(mujoco_warning_handler);
        }
        Ok(())
    })
    .clone()
}

/// Refuses a library whose version differs from the headers the bindings came from: the
/// struct layouts (mjModel, mjData) change between MuJoCo versions.
pub fn check_version(library: i32, header: i32) -> Result<(), SimError> {
    if library == header {
        Ok(())
    } else {
        Err(SimError::VersionMismatch { library, header })
    }
}

/// Runs `f` (which calls into MuJoCo) and turns a MuJoCo fatal error into [`SimError::Mujoco`].
pub fn guarded<T>(f: impl FnOnce() -> T) -> Result<T, SimError> {
    match panic::catch_unwind(AssertUnwindSafe(f)) {
        Ok(v) => Ok(v),
        Err(payload) => match payload.downcast::<MujocoFatal>() {
            Ok(fatal) => Err(SimError::Mujoco(fatal.0)),
            Err(other) => panic::resume_unwind(other),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mujoco_fatal_error_becomes_rust_error_and_process_survives() {
        init().unwrap();
        let msg = std::ffi::CString::new("synthetic failure 42").unwrap();
        // SAFETY: mju_error only reads the message; our handler unwinds out of it.
        let r = guarded(|| unsafe { ffi::mju_error(msg.as_ptr()) });
        match r {
            Err(SimError::Mujoco(m)) => assert!(m.contains("synthetic failure 42"), "{m}"),
            other => panic!("expected a MuJoCo error, got {other:?}"),
        }
        // A second error on the same thread still works (nothing was left poisoned).
        let r2 = guarded(|| unsafe { ffi::mju_error(msg.as_ptr()) });
        assert!(matches!(r2, Err(SimError::Mujoco(_))));
    }

    #[test]
    fn the_linked_library_is_2_2_2_and_other_versions_are_refused() {
        init().unwrap();
        // SAFETY: no preconditions.
        assert_eq!(unsafe { ffi::mj_version() }, 222);
        assert!(check_version(222, 222).is_ok());
        let msg = check_version(231, 222).unwrap_err().to_string();
        assert!(
            msg.contains("231") && msg.contains("222") && msg.contains("libmujoco"),
            "{msg}"
        );
    }

    #[test]
    fn warning_text_is_kept_per_thread() {
        init().unwrap();
        let msg = std::ffi::CString::new("synthetic warning").unwrap();
        // SAFETY: mju_warning only reads the message.
        unsafe { ffi::mju_warning(msg.as_ptr()) };
        assert_eq!(take_last_warning().as_deref(), Some("synthetic warning"));
        assert_eq!(take_last_warning(), None);
        let other = std::thread::spawn(take_last_warning).join().unwrap();
        assert_eq!(other, None);
    }
}
