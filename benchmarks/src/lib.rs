//! Shared helpers of the command-line runners, examples and benches.
#![warn(missing_docs)]

pub mod bal_support;
pub mod cli;
pub mod demos;
pub mod pose_graph_support;
pub mod traj_eval_support;
pub mod vio_support;
