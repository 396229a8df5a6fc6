//! # vins — a VINS-Mono-style visual-inertial estimator
//!
//! Built on `factorgraph`, `solvers` and `factors`.
#![warn(missing_docs)]
pub mod calibration;
pub mod camera;
pub mod dataset;
pub mod estimator;
pub mod eval;
pub mod frontend;
pub mod geometry;
pub mod image;
pub mod loop_closure;
pub mod render;
pub mod sim;
pub mod types;
