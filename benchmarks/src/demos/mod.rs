//! The bundled demos: small problems from Ceres' examples and robotics, each a function that
//! builds, solves and reports. Used by `cargo run --release -p benchmarks --bin demo`, the
//! `examples/` and the tests.

pub mod curve_fitting;
pub mod localization_2d;
pub mod powell;
pub mod registration_3d;

use solvers::Options;

/// Solver options of the demos: Ceres' defaults, with per-iteration output when `verbose`.
pub fn demo_options(verbose: bool) -> Options {
    Options {
        progress_to_stdout: verbose,
        ..Default::default()
    }
}
