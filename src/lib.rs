//! marvel: verification-based safe policy synthesis.
pub mod cli;
pub mod env;
pub mod io;
pub mod linalg;
pub mod policy;
pub mod rollout;
pub mod sim;
