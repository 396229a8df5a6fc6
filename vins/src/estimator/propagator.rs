//! IMU-rate output between images (VINS-Mono's `update()` / `fastPredictIMU`): after every
//! window solve the latest optimised state is re-propagated through the IMU samples received
//! since its frame, then every new sample moves it on by one midpoint step
//! ([`ImuPropagator`]).

use factors::imu::{ImuPropagator, ImuSample, ImuState, PreintegrationParams, Timestamp};

/// The IMU-rate output state.
#[derive(Debug, Clone)]
pub struct OutputPropagator {
    params: PreintegrationParams,
    inner: Option<ImuPropagator>,
}

impl OutputPropagator {
    /// No state yet.
    pub fn new(params: PreintegrationParams) -> Self {
        Self {
            params,
            inner: None,
        }
    }

    /// Forgets the state (a reset).
    pub fn clear(&mut self) {
        self.inner = None;
    }

    /// Restarts from `state`, valid at `time` (the latest frame, IMU clock), and re-propagates
    /// it through the buffered samples after `time` (`samples` sorted; the sample at `time` is
    /// interpolated).
    pub fn restart(&mut self, state: ImuState, time: Timestamp, samples: &[ImuSample]) {
        let i = samples.partition_point(|s| s.time <= time);
        let start = match (
            i.checked_sub(1).and_then(|k| samples.get(k)),
            samples.get(i),
        ) {
            (Some(a), Some(b)) => ImuSample::interpolate(a, b, time),
            (Some(a), None) => ImuSample { time, ..*a },
            (None, Some(b)) => ImuSample { time, ..*b },
            (None, None) => {
                self.inner = None;
                return;
            }
        };
        let mut p = ImuPropagator::new(state, start, self.params);
        for s in &samples[i..] {
            p.push(s);
        }
        self.inner = Some(p);
    }

    /// Propagates to `sample`; `None` until a state exists.
    pub fn push(&mut self, sample: &ImuSample) -> Option<ImuState> {
        self.inner.as_mut().map(|p| *p.push(sample))
    }

    /// The current state and its time.
    pub fn state(&self) -> Option<(Timestamp, ImuState)> {
        self.inner.as_ref().map(|p| (p.time(), *p.state()))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::sim::{simulate, SimConfig};

    #[test]
    fn propagated_output_follows_the_truth_between_frames() {
        let sim = SimConfig {
            duration: 1.0,
            ..Default::default()
        };
        let data = simulate(&sim);
        let imu = &data.sequence.imu;
        let params = factors::imu::PreintegrationParams {
            gravity: sim.gravity,
            ..Default::default()
        };
        let mut out = OutputPropagator::new(params);
        assert!(out.push(&imu[0]).is_none());
        let t0 = 0.2;
        let x0 = data.ground_truth_at(t0).unwrap().state;
        // Samples up to 0.25 s buffered; then two more pushed.
        let k = imu.partition_point(|s| s.time <= Timestamp::from_seconds(0.25));
        out.restart(x0, Timestamp::from_seconds(t0), &imu[..k]);
        out.push(&imu[k]);
        let x = out.push(&imu[k + 1]).unwrap();
        let gt = data.sequence.ground_truth[k + 1].state;
        assert!(
            (x.t_wb.translation - gt.t_wb.translation).norm() < 2e-3,
            "{}",
            (x.t_wb.translation - gt.t_wb.translation).norm()
        );
        assert_eq!(out.state().unwrap().0, imu[k + 1].time);
    }
}
