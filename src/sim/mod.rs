//! MuJoCo 2.2.2 through FFI: an immutable shared [`Model`], per-thread [`Data`], MuJoCo errors
//! as Rust errors and warnings as divergence (see [`error`]), and OSMesa rendering
//! ([`render`]).

pub mod data;
pub mod error;
pub mod ffi;
pub mod model;
pub mod render;

pub use data::{Data, StepStatus};
pub use error::{init, SimError};
pub use model::{Model, ObjKind};
