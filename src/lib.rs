//! marvel: verification-based safe policy synthesis.
pub mod absint;
pub mod linalg;
pub mod policy;
pub mod spec;
pub mod dynamics;
pub mod benchmark;
pub mod grad;
pub mod verify;
pub mod cli;
