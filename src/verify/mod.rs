//! Verification: the rollout safety loss (Def. 4.8), input partitioning, and the TVLG symbolic
//! rollout (Sec. 4.2.2–4.2.3).

pub mod loss;
pub mod partition;
pub mod tvlg;
