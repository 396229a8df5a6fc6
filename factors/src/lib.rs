//! # factors — plug-in residuals built only on `factorgraph`'s public API
//!
//! Bundle adjustment (BAL), pose graphs, IMU preintegration and visual projection factors
//! arrive here issue by issue.
#![warn(missing_docs)]
pub mod bal;
pub mod imu;
pub mod pose_graph;
pub mod vision;
