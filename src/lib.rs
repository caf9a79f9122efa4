//! marvel: verification-based safe policy synthesis.
pub mod linalg;
pub mod policy;
pub mod sim;
pub mod env;
pub mod rollout;
pub mod io;
pub mod cli;
