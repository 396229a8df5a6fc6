//! One IMU measurement, and the samples of a stream covering an interval.

use nalgebra::Vector3;

use super::{ImuError, Timestamp};

/// One IMU measurement in the sensor frame `s` (the body frame `b` unless
/// [`PreintegrationParams::body_from_sensor`](super::PreintegrationParams) says otherwise).
///
/// Written as a struct literal, so that the two 3-vectors cannot be swapped silently:
///
/// ```
/// use factors::imu::{ImuSample, Timestamp};
/// use nalgebra::Vector3;
/// let s = ImuSample {
///     time: Timestamp::from_nanos(1_403_715_273_262_142_976),
///     accel: Vector3::new(9.087, 0.131, -3.694),
///     gyro: Vector3::new(-0.0021, 0.0175, 0.0775),
/// };
/// assert_eq!(s.time.as_nanos() % 1_000, 976);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Time of the measurement (integer nanoseconds, any origin).
    pub time: Timestamp,
    /// Specific force `a_m = R_wsᵀ(a_w − g_w) + b_a + n_a` (m/s²).
    pub accel: Vector3<f64>,
    /// Angular rate `ω_m = ω_s + b_g + n_g` (rad/s).
    pub gyro: Vector3<f64>,
}

impl ImuSample {
    /// Linear interpolation between `a` and `b` at `time` (`a.time ≤ time ≤ b.time`); the
    /// weight is computed from integer nanoseconds.
    pub fn interpolate(a: &ImuSample, b: &ImuSample, time: Timestamp) -> ImuSample {
        let span = b.time.seconds_since(a.time);
        let s = if span > 0.0 {
            time.seconds_since(a.time) / span
        } else {
            0.0
        };
        ImuSample {
            time,
            accel: a.accel + (b.accel - a.accel) * s,
            gyro: a.gyro + (b.gyro - a.gyro) * s,
        }
    }
}

/// The samples covering `[start, end]` of a time-sorted stream, with the end points linearly
/// interpolated (as VINS-Mono does at image times): the first returned sample is at `start`, the
/// last at `end`, and every sample strictly inside the interval is kept.
///
/// Fails if the stream does not cover the interval or `end ≤ start`.
pub fn samples_between(
    samples: &[ImuSample],
    start: Timestamp,
    end: Timestamp,
) -> Result<Vec<ImuSample>, ImuError> {
    let not_covered = ImuError::IntervalNotCovered {
        start_ns: start.as_nanos(),
        end_ns: end.as_nanos(),
    };
    let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
        return Err(not_covered);
    };
    if end <= start || samples.len() < 2 || start < first.time || end > last.time {
        return Err(not_covered);
    }
    // Index of the last sample at or before `start`.
    let i0 = samples
        .partition_point(|s| s.time <= start)
        .saturating_sub(1);
    let mut out = Vec::new();
    let begin = match samples.get(i0 + 1) {
        Some(next) if samples[i0].time != start => {
            ImuSample::interpolate(&samples[i0], next, start)
        }
        _ => samples[i0],
    };
    out.push(ImuSample {
        time: start,
        ..begin
    });
    let mut k = i0 + 1;
    while k < samples.len() && samples[k].time < end {
        if samples[k].time > start {
            out.push(samples[k]);
        }
        k += 1;
    }
    let finish = match samples.get(k) {
        Some(s) if s.time == end => *s,
        Some(s) if k > 0 => ImuSample::interpolate(&samples[k - 1], s, end),
        _ => return Err(not_covered),
    };
    out.push(finish);
    Ok(out)
}
