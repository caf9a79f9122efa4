//! Learning policies on known dynamics: the NPG baseline, Marvel's CEGIS loop (paper Sec. 4.1.3),
//! and the run directory both write to.

pub mod cegis;
pub mod kl_step;
pub mod marvel_loop;
pub mod native_env;
pub mod npg;
pub mod plot;
pub mod policy_init;
pub mod run_dir;
pub mod start_policy;
pub mod train;
pub mod training;
pub mod unknown;
pub mod unknown_parts;

pub use native_env::{BenchmarkEnv, Episode};
pub use training::{PolicyShape, RewardSpec, TrainingSpec};
