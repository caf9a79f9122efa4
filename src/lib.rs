//! marvel: verification-based safe policy synthesis.
pub mod absint;
pub mod benchmark;
pub mod cli;
pub mod dynamics;
pub mod grad;
pub mod linalg;
pub mod policy;
pub mod spec;
pub mod verify;
