//! A preintegration shared between its factor and the code that moves its linearisation point.

use std::sync::{Arc, PoisonError, RwLock};

use super::uncertainty::Matrix15;
use super::{
    storage, ImuBias, ImuError, ImuPreintegration, PreintegratedDelta, RelinearizationThresholds,
};

/// What a factor reads at each evaluation.
#[derive(Debug, Clone)]
pub(crate) struct Linearization {
    pub delta: PreintegratedDelta,
    pub sqrt_information: Matrix15,
}

#[derive(Debug)]
struct Inner {
    preintegration: ImuPreintegration,
    linearization: Linearization,
}

/// A shared handle to a preintegration and its linearisation (`Arc<RwLock<…>>`): the
/// [`ImuFactor`](super::ImuFactor) reads the deltas through it at each evaluation, and
/// [`update_bias`](Self::update_bias) re-propagates in place when the bias estimate moves,
/// without removing and re-adding the residual block. Clones share the same preintegration.
///
/// Meant to be driven from an evaluation callback: before each evaluation read the current
/// speed-bias block of frame `i` and call `update_bias` with its biases.
#[derive(Debug, Clone)]
pub struct SharedPreintegration {
    inner: Arc<RwLock<Inner>>,
}

impl SharedPreintegration {
    /// Shares `preintegration`. Fails if it has no uncertainty or its covariance is not positive
    /// definite.
    pub fn new(preintegration: ImuPreintegration) -> Result<Self, ImuError> {
        let linearization = linearize(&preintegration)?;
        Ok(Self {
            inner: Arc::new(RwLock::new(Inner {
                preintegration,
                linearization,
            })),
        })
    }

    /// Re-propagates from the stored samples at `bias` (the biases of frame `i`'s current
    /// estimate) when it is farther from the linearisation point than `thresholds`, and returns
    /// whether it did; below the thresholds the factor keeps its first-order bias correction.
    /// The factor sees either the old or the new linearisation, never a mix.
    pub fn update_bias(
        &self,
        bias: &ImuBias,
        thresholds: &RelinearizationThresholds,
    ) -> Result<bool, ImuError> {
        if !thresholds.exceeded(bias, &self.linearization_bias()) {
            return Ok(false);
        }
        let mut fresh = self.preintegration();
        fresh.repropagate(*bias);
        let linearization = linearize(&fresh)?;
        let mut guard = self.inner.write().unwrap_or_else(PoisonError::into_inner);
        guard.preintegration = fresh;
        guard.linearization = linearization;
        Ok(true)
    }

    /// [`update_bias`](Self::update_bias) with the biases of a speed-bias block
    /// `[v_wb, b_a, b_g]` as the solver stores it (what an evaluation callback reads for frame
    /// `i`).
    pub fn update_from_speed_bias_block(
        &self,
        speed_bias: &[f64],
        thresholds: &RelinearizationThresholds,
    ) -> Result<bool, ImuError> {
        let (_, bias) = storage::read_speed_bias(speed_bias).ok_or(ImuError::InvalidBlockSize {
            expected: storage::SPEED_BIAS_SIZE,
            actual: speed_bias.len(),
        })?;
        self.update_bias(&bias, thresholds)
    }

    /// The current linearisation biases.
    pub fn linearization_bias(&self) -> ImuBias {
        self.read(|l| l.delta.linearization_bias)
    }

    /// A copy of the current preintegration.
    pub fn preintegration(&self) -> ImuPreintegration {
        self.inner
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .preintegration
            .clone()
    }

    /// A copy of the current preintegrated delta.
    pub fn delta(&self) -> PreintegratedDelta {
        self.read(|l| l.delta.clone())
    }

    /// The current whitening matrix `S` (`SᵀS = P⁻¹`).
    pub fn sqrt_information(&self) -> Matrix15 {
        self.read(|l| l.sqrt_information)
    }

    /// Runs `f` on the current linearisation under the read lock. A poisoned lock is recovered:
    /// writers replace the linearisation in one assignment, so it is always whole.
    pub(crate) fn read<R>(&self, f: impl FnOnce(&Linearization) -> R) -> R {
        let guard = self.inner.read().unwrap_or_else(PoisonError::into_inner);
        f(&guard.linearization)
    }
}

fn linearize(preintegration: &ImuPreintegration) -> Result<Linearization, ImuError> {
    if !preintegration.params().propagate_uncertainty {
        return Err(ImuError::UncertaintyNotPropagated);
    }
    let delta = preintegration.delta();
    let sqrt_information = delta.sqrt_information()?;
    Ok(Linearization {
        delta,
        sqrt_information,
    })
}
