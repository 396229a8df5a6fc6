//! Re-linearising IMU factors from an evaluation callback, while they stay in the problem.
//!
//! Each [`SharedPreintegration`] is linked to the speed-bias block `[v_wb, b_a, b_g]` of its
//! frame `i`. Before every evaluation at a new point the solver calls
//! [`ImuRelinearization::prepare_for_evaluation`], which reads the trial biases of each linked
//! block and re-propagates the preintegration when they moved beyond the thresholds (VINS-Mono
//! re-propagates in the same situation, but by rebuilding its factors between solves).

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, PoisonError, RwLock};

use factorgraph::{EvaluationCallback, EvaluationPoint, ParameterBlockId};

use super::{RelinearizationThresholds, SharedPreintegration};

#[derive(Debug, Default)]
struct Links {
    links: RwLock<Vec<(SharedPreintegration, ParameterBlockId)>>,
    repropagations: AtomicUsize,
    failures: AtomicUsize,
}

/// An [`EvaluationCallback`] re-propagating linked IMU preintegrations at the trial biases.
///
/// Clones share their links, so keep one clone to add and remove links (e.g. as a sliding window
/// moves) and register another with `Problem::add_evaluation_callback(Box::new(clone))`.
/// A re-propagation that fails (covariance not positive definite at the trial bias) keeps the
/// previous linearisation and is counted in [`failures`](Self::failures).
#[derive(Debug, Clone, Default)]
pub struct ImuRelinearization {
    shared: Arc<Links>,
    thresholds: RelinearizationThresholds,
}

impl ImuRelinearization {
    /// No links yet; re-propagate beyond `thresholds`.
    pub fn new(thresholds: RelinearizationThresholds) -> Self {
        Self {
            shared: Arc::default(),
            thresholds,
        }
    }

    /// Links `preintegration` to `speed_bias_i`, the speed-bias block of its first frame.
    pub fn link(&self, preintegration: SharedPreintegration, speed_bias_i: ParameterBlockId) {
        self.write().push((preintegration, speed_bias_i));
    }

    /// Removes every link to `speed_bias_i` (its frame left the window).
    pub fn unlink_block(&self, speed_bias_i: ParameterBlockId) {
        self.write().retain(|(_, id)| *id != speed_bias_i);
    }

    /// The number of links.
    pub fn len(&self) -> usize {
        self.shared
            .links
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .len()
    }

    /// Whether there are no links.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// How many re-propagations have run so far.
    pub fn repropagations(&self) -> usize {
        self.shared.repropagations.load(Ordering::Relaxed)
    }

    /// How many re-propagations failed (and kept the previous linearisation).
    pub fn failures(&self) -> usize {
        self.shared.failures.load(Ordering::Relaxed)
    }

    fn write(
        &self,
    ) -> std::sync::RwLockWriteGuard<'_, Vec<(SharedPreintegration, ParameterBlockId)>> {
        self.shared
            .links
            .write()
            .unwrap_or_else(PoisonError::into_inner)
    }
}

impl EvaluationCallback for ImuRelinearization {
    fn prepare_for_evaluation(
        &self,
        point: &EvaluationPoint<'_>,
        _evaluate_jacobians: bool,
        new_point: bool,
    ) {
        if !new_point {
            return;
        }
        let links = self
            .shared
            .links
            .read()
            .unwrap_or_else(PoisonError::into_inner);
        for (preintegration, id) in links.iter() {
            let Some(values) = point.values(*id) else {
                continue;
            };
            match preintegration.update_from_speed_bias_block(values, &self.thresholds) {
                Ok(true) => {
                    self.shared.repropagations.fetch_add(1, Ordering::Relaxed);
                }
                Ok(false) => {}
                Err(_) => {
                    self.shared.failures.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
    }
}
