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
mod config_yaml;
mod input;

pub use config::{EstimatorConfig, ExtrinsicMode, VisualLoss};
pub use config_yaml::{
    parse_vins_mono_config, read_vins_mono_config, read_vins_mono_config_full, ConfigError,
    ConfigKey, ConfigPart, VinsMonoConfig,
};
pub use input::{InputCounts, InputGuard, InputGuardOptions, InputIssue};
