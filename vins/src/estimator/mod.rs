//! The VINS-Mono-class monocular visual-inertial estimator, as a small pipeline of parts with
//! their own options and tests:
//!
//! ```text
//! IMU samples ──► propagator (IMU-rate output)
//!      │
//!      ▼
//! feature tracks ──► feature manager ──► initialiser (static start, SfM, visual-inertial
//!                         │                alignment, extrinsic rotation)
//!                         ▼
//!                  sliding-window optimiser ──► marginalisation policy ──► failure detector
//! ```
//!
//! [`EstimatorConfig`] holds every setting, with EuRoC defaults.

mod config;

pub use config::{EstimatorConfig, ExtrinsicMode, VisualLoss};
