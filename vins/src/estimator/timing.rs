//! Wall time per pipeline stage.

use serde::{Deserialize, Serialize};

/// Count, total and maximum wall time (ms) of one stage.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct StageStats {
    /// Number of runs.
    pub count: u64,
    /// Total (ms).
    pub total_ms: f64,
    /// Longest run (ms).
    pub max_ms: f64,
}

impl StageStats {
    /// Records one run of `ms`.
    pub fn record(&mut self, ms: f64) {
        self.count += 1;
        self.total_ms += ms;
        self.max_ms = self.max_ms.max(ms);
    }

    /// Mean (ms), 0 before the first run.
    pub fn mean_ms(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.total_ms / self.count as f64
        }
    }
}

/// Per-stage timings of the estimator.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct StageTimings {
    /// Input handling: IMU buffering, checks, preintegration of a new frame.
    pub input: StageStats,
    /// Feature manager: adding the frame, triangulation, outlier removal.
    pub feature_manager: StageStats,
    /// Initialisation attempts.
    pub initialization: StageStats,
    /// Window solves (building the visual part + the solver).
    pub solve: StageStats,
    /// Of the solves: building the visual part.
    pub solve_build: StageStats,
    /// Of the solves: the solver's preprocessing.
    pub solve_preprocess: StageStats,
    /// Of the solves: residual and Jacobian evaluations.
    pub solve_evaluation: StageStats,
    /// Of the solves: linear solves.
    pub solve_linear: StageStats,
    /// Solver iterations per solve (the "ms" fields hold iteration counts).
    pub solve_iterations: StageStats,
    /// Marginalisation (both kinds).
    pub marginalization: StageStats,
    /// Re-propagation of the IMU-rate output after a solve.
    pub propagation: StageStats,
    /// Motion-only BA of the newest frame (when enabled).
    pub motion_only_ba: StageStats,
    /// Covariance of the newest pose (when enabled).
    pub covariance: StageStats,
    /// Whole `push_frame` calls.
    pub frame_total: StageStats,
}

impl std::fmt::Display for StageTimings {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let rows = [
            ("input", &self.input),
            ("feature manager", &self.feature_manager),
            ("initialisation", &self.initialization),
            ("solve", &self.solve),
            ("  build visual", &self.solve_build),
            ("  preprocess", &self.solve_preprocess),
            ("  evaluation", &self.solve_evaluation),
            ("  linear solver", &self.solve_linear),
            ("  iterations (#)", &self.solve_iterations),
            ("marginalisation", &self.marginalization),
            ("propagation", &self.propagation),
            ("motion-only BA", &self.motion_only_ba),
            ("covariance", &self.covariance),
            ("frame total", &self.frame_total),
        ];
        for (name, s) in rows {
            writeln!(
                f,
                "{name:16} {:6} runs, mean {:8.3} ms, max {:8.3} ms, total {:9.1} ms",
                s.count,
                s.mean_ms(),
                s.max_ms,
                s.total_ms
            )?;
        }
        Ok(())
    }
}
