//! Integer-nanosecond timestamps (EuRoC's `#timestamp (ns)`).

use serde::{Deserialize, Serialize};

/// A point in time in integer nanoseconds, on any origin (EuRoC's absolute Unix-epoch
/// nanoseconds work as they are).
///
/// Intervals are taken in integers first and converted to seconds afterwards
/// ([`Timestamp::seconds_since`]), so a 5 ms step of a `1.4·10¹⁸` ns timestamp is exact; as an
/// `f64` in seconds the same timestamp would only resolve about 0.24 µs.
///
/// ```
/// use factors::imu::Timestamp;
/// let a = Timestamp::from_nanos(1_403_715_273_262_142_976);
/// let b = Timestamp::from_nanos(1_403_715_273_267_142_912);
/// assert!((b.seconds_since(a) - 4.999936e-3).abs() < 1e-18);
/// assert_eq!(Timestamp::from_seconds(0.005).as_nanos(), 5_000_000);
/// ```
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default, Serialize, Deserialize,
)]
pub struct Timestamp {
    nanos: i64,
}

impl Timestamp {
    /// The timestamp `nanos` (ns).
    pub const fn from_nanos(nanos: i64) -> Self {
        Self { nanos }
    }

    /// The timestamp `seconds` (s), rounded to the nearest nanosecond (saturating outside the
    /// `i64` range; NaN gives 0).
    pub fn from_seconds(seconds: f64) -> Self {
        Self {
            nanos: (seconds * 1e9).round() as i64,
        }
    }

    /// The timestamp in nanoseconds.
    pub const fn as_nanos(self) -> i64 {
        self.nanos
    }

    /// The timestamp in seconds (loses precision for large absolute times; prefer
    /// [`seconds_since`](Self::seconds_since)).
    pub fn as_seconds(self) -> f64 {
        self.nanos as f64 * 1e-9
    }

    /// `self − earlier` in seconds, computed in integer nanoseconds first.
    pub fn seconds_since(self, earlier: Timestamp) -> f64 {
        self.nanos.saturating_sub(earlier.nanos) as f64 * 1e-9
    }
}
