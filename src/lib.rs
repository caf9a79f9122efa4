//! marvel: verification-based safe policy synthesis.
pub mod absint;
pub mod linalg;
pub mod policy;
