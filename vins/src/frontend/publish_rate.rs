//! The rate at which tracked frames are handed to the estimator (VINS-Mono's `freq`).
//!
//! VINS-Mono tracks every image but publishes features at `freq` Hz (10 Hz for EuRoC's 20 Hz
//! camera): a frame is published while the published count since the reference time `t₀`
//! stays at or below the rate, `round(n / (t − t₀)) ≤ freq`. When the achieved rate is within
//! 1 % of `freq`, `t₀` moves to the current frame and the count restarts, so the rule never
//! drifts over long runs. A gap of more than 1 s or a time going backwards restarts the rule
//! (VINS-Mono's "unstable camera stream" reset).

use serde::{Deserialize, Serialize};

/// Largest gap between frames (s) before the rule restarts.
const MAX_FRAME_GAP_S: f64 = 1.0;

/// Decides which frames are published at a target rate (see the module header).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PublishRate {
    rate_hz: f64,
    reference_time: Option<f64>,
    last_time: f64,
    published: u64,
}

impl PublishRate {
    /// A gate publishing at `rate_hz`; `rate_hz ≤ 0` or not finite publishes every frame
    /// (VINS-Mono's `freq: 0`).
    pub fn new(rate_hz: f64) -> Self {
        Self {
            rate_hz: if rate_hz.is_finite() && rate_hz > 0.0 {
                rate_hz
            } else {
                0.0
            },
            reference_time: None,
            last_time: f64::NEG_INFINITY,
            published: 0,
        }
    }

    /// The target rate (Hz); 0 when every frame is published.
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// Whether the frame at time `t` (s) is published. Call once per frame, in time order.
    pub fn accept(&mut self, t: f64) -> bool {
        if self.rate_hz == 0.0 {
            return true;
        }
        if !t.is_finite() {
            return false;
        }
        let restart = match self.reference_time {
            None => true,
            Some(_) => t < self.last_time || t - self.last_time > MAX_FRAME_GAP_S,
        };
        self.last_time = t;
        if restart {
            self.reference_time = Some(t);
            self.published = 1;
            return true;
        }
        let t0 = self.reference_time.unwrap_or(t);
        let span = t - t0;
        if span <= 0.0 {
            return false;
        }
        let achieved = self.published as f64 / span;
        if achieved.round() > self.rate_hz {
            return false;
        }
        if (achieved - self.rate_hz).abs() < 0.01 * self.rate_hz {
            self.reference_time = Some(t);
            self.published = 0;
        }
        self.published += 1;
        true
    }
}

impl Default for PublishRate {
    /// Every frame is published.
    fn default() -> Self {
        Self::new(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn published(rate: f64, times: impl Iterator<Item = f64>) -> Vec<f64> {
        let mut gate = PublishRate::new(rate);
        times.filter(|&t| gate.accept(t)).collect()
    }

    #[test]
    fn halves_a_20_hz_stream_at_10_hz() {
        let times = (0..400).map(|i| 1403715273.262 + i as f64 * 0.05);
        let out = published(10.0, times);
        assert_eq!(out.len(), 200);
        for pair in out.windows(2) {
            assert!((pair[1] - pair[0] - 0.1).abs() < 1e-6, "{pair:?}");
        }
    }

    #[test]
    fn keeps_the_rate_on_a_jittered_stream() {
        // 20 Hz with ±4 ms jitter for 60 s: the published rate stays at 10 Hz ± 1 %.
        let mut state = 12345u64;
        let times: Vec<f64> = (0..1200)
            .map(|i| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let u = (state >> 11) as f64 / (1u64 << 53) as f64;
                i as f64 * 0.05 + (u - 0.5) * 0.008
            })
            .collect();
        let out = published(10.0, times.iter().copied());
        let rate = (out.len() - 1) as f64 / (out[out.len() - 1] - out[0]);
        assert!((rate - 10.0).abs() < 0.1, "rate {rate}");
    }

    #[test]
    fn zero_rate_publishes_everything_and_gaps_restart() {
        assert_eq!(published(0.0, (0..7).map(|i| i as f64)).len(), 7);
        assert_eq!(published(f64::NAN, (0..7).map(|i| i as f64)).len(), 7);
        // After a 2 s gap and after time going backwards the next frame is published.
        let mut gate = PublishRate::new(10.0);
        assert!(gate.accept(0.0));
        assert!(!gate.accept(0.05));
        assert!(gate.accept(2.05));
        assert!(gate.accept(1.0));
        assert!(!gate.accept(f64::INFINITY));
        // A duplicated timestamp is not published twice.
        let mut gate = PublishRate::new(10.0);
        assert!(gate.accept(5.0));
        assert!(!gate.accept(5.0));
    }
}
