//! marvel: verification-based safe policy synthesis.
pub mod absint;
pub mod benchmark;
pub mod cli;
pub mod dynamics;
pub mod env;
pub mod grad;
pub mod io;
pub mod jobs;
pub mod learn;
pub mod linalg;
pub mod numbers;
pub mod policy;
pub mod rollout;
pub mod sim;
pub mod spec;
pub mod sweep;
pub mod verify;
