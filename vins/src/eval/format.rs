//! Trajectory file formats and their detection from the header and the columns.
//!
//! | format | columns | time | rotation |
//! |---|---|---|---|
//! | [`Tum`](TrajectoryFormat::Tum) | `t x y z qx qy qz qw`, whitespace | s | `q_wb` xyzw |
//! | [`RpgWithId`](TrajectoryFormat::RpgWithId) | `id t x y z qx qy qz qw` (rpg `stamped_groundtruth.txt` with ids) | s | xyzw |
//! | [`OpenVinsCovariance`](TrajectoryFormat::OpenVinsCovariance) | TUM + 12 covariance entries (OpenVINS `ov_eval`) | s | xyzw |
//! | [`EurocGroundTruth`](TrajectoryFormat::EurocGroundTruth) | `t,px,py,pz,qw,qx,qy,qz,vx,vy,vz,bwx,bwy,bwz,bax,bay,baz` csv | ns | wxyz |
//! | [`EurocPose`](TrajectoryFormat::EurocPose) | `t,px,py,pz,qw,qx,qy,qz` csv (ASL pose) | ns | wxyz |
//! | [`Kitti`](TrajectoryFormat::Kitti) | 12 numbers: the 3×4 matrix `[R_wb | p_wb]` row-major, no stamps | index | matrix |
//!
//! rpg's `stamped_traj_estimate.txt` and `stamped_groundtruth.txt` without ids, and OpenVINS'
//! ground truth `.txt`, are [`Tum`](TrajectoryFormat::Tum).

use std::fmt;
use std::str::FromStr;

use super::error::EvalError;

/// A trajectory file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TrajectoryFormat {
    /// TUM RGB-D: `t x y z qx qy qz qw` (s), space separated.
    Tum,
    /// rpg_trajectory_evaluation ground truth with an id column: `id t x y z qx qy qz qw`.
    RpgWithId,
    /// OpenVINS estimate with covariance: TUM columns followed by 6 orientation and 6 position
    /// covariance entries (ignored).
    OpenVinsCovariance,
    /// EuRoC `state_groundtruth_estimate0/data.csv`: ns, position, `q_wxyz`, velocity, biases.
    EurocGroundTruth,
    /// EuRoC/ASL pose csv: ns, position, `q_wxyz`.
    EurocPose,
    /// KITTI odometry poses: 3×4 row-major matrices, one per line, no stamps.
    Kitti,
}

impl TrajectoryFormat {
    /// Every format, in detection order.
    pub const ALL: [TrajectoryFormat; 6] = [
        TrajectoryFormat::Tum,
        TrajectoryFormat::RpgWithId,
        TrajectoryFormat::OpenVinsCovariance,
        TrajectoryFormat::EurocGroundTruth,
        TrajectoryFormat::EurocPose,
        TrajectoryFormat::Kitti,
    ];

    /// The short name used on the command line (`tum`, `rpg-id`, `openvins`, `euroc-gt`,
    /// `euroc-pose`, `kitti`).
    pub fn name(self) -> &'static str {
        match self {
            TrajectoryFormat::Tum => "tum",
            TrajectoryFormat::RpgWithId => "rpg-id",
            TrajectoryFormat::OpenVinsCovariance => "openvins",
            TrajectoryFormat::EurocGroundTruth => "euroc-gt",
            TrajectoryFormat::EurocPose => "euroc-pose",
            TrajectoryFormat::Kitti => "kitti",
        }
    }

    /// Number of columns of a data row.
    pub fn columns(self) -> usize {
        match self {
            TrajectoryFormat::Tum => 8,
            TrajectoryFormat::RpgWithId => 9,
            TrajectoryFormat::OpenVinsCovariance => 20,
            TrajectoryFormat::EurocGroundTruth => 17,
            TrajectoryFormat::EurocPose => 8,
            TrajectoryFormat::Kitti => 12,
        }
    }

    /// `true` for the comma-separated formats.
    pub fn is_csv(self) -> bool {
        matches!(
            self,
            TrajectoryFormat::EurocGroundTruth | TrajectoryFormat::EurocPose
        )
    }

    /// Detects the format from the comment header (if any) and the first data row.
    ///
    /// Comma-separated rows are EuRoC (17 columns: ground truth, 8: pose); whitespace-separated
    /// rows are TUM (8), rpg with ids (9, or a header starting with `id`), KITTI (12) or
    /// OpenVINS with covariance (20). Returns a human-readable reason on failure.
    pub fn detect(header: Option<&str>, first_row: &str) -> Result<TrajectoryFormat, String> {
        let csv = first_row.contains(',');
        let columns = if csv {
            first_row.split(',').count()
        } else {
            first_row.split_whitespace().count()
        };
        let header_has_id = header
            .map(|h| {
                h.trim_start_matches('#')
                    .split_whitespace()
                    .next()
                    .is_some_and(|w| w.eq_ignore_ascii_case("id"))
            })
            .unwrap_or(false);
        match (csv, columns) {
            (true, 17) => Ok(TrajectoryFormat::EurocGroundTruth),
            (true, 8) => Ok(TrajectoryFormat::EurocPose),
            (false, 8) => Ok(TrajectoryFormat::Tum),
            (false, 9) if header.is_none() || header_has_id => Ok(TrajectoryFormat::RpgWithId),
            (false, 12) => Ok(TrajectoryFormat::Kitti),
            (false, 20) => Ok(TrajectoryFormat::OpenVinsCovariance),
            (csv, n) => Err(format!(
                "{n} {} columns",
                if csv {
                    "comma-separated"
                } else {
                    "space-separated"
                }
            )),
        }
    }
}

impl fmt::Display for TrajectoryFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for TrajectoryFormat {
    type Err = EvalError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let lower = s.to_ascii_lowercase();
        let found = match lower.as_str() {
            "tum" | "rpg" => Some(TrajectoryFormat::Tum),
            "euroc" | "asl-gt" => Some(TrajectoryFormat::EurocGroundTruth),
            "asl" | "asl-pose" => Some(TrajectoryFormat::EurocPose),
            "ov" => Some(TrajectoryFormat::OpenVinsCovariance),
            _ => TrajectoryFormat::ALL
                .into_iter()
                .find(|f| f.name() == lower),
        };
        found.ok_or_else(|| EvalError::UnknownFormatName(s.to_string()))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn detects_every_format() {
        use TrajectoryFormat::*;
        let tum = "1.0 0 0 0 0 0 0 1";
        assert_eq!(
            TrajectoryFormat::detect(Some("# time x y z qx qy qz qw"), tum),
            Ok(Tum)
        );
        assert_eq!(
            TrajectoryFormat::detect(None, "0 1.0 0 0 0 0 0 0 1"),
            Ok(RpgWithId)
        );
        assert_eq!(
            TrajectoryFormat::detect(
                Some("# id timestamp tx ty tz qx qy qz qw"),
                "0 1.0 0 0 0 0 0 0 1"
            ),
            Ok(RpgWithId)
        );
        let ov = format!("{tum} {}", ["0"; 12].join(" "));
        assert_eq!(TrajectoryFormat::detect(None, &ov), Ok(OpenVinsCovariance));
        let gt = format!("1403715273262142976,{}", ["0.5"; 16].join(","));
        assert_eq!(
            TrajectoryFormat::detect(Some("#time(ns),px"), &gt),
            Ok(EurocGroundTruth)
        );
        assert_eq!(
            TrajectoryFormat::detect(None, "1, 0, 0, 0, 1, 0, 0, 0"),
            Ok(EurocPose)
        );
        assert_eq!(
            TrajectoryFormat::detect(None, "1 0 0 0 0 1 0 0 0 0 1 0"),
            Ok(Kitti)
        );
        assert!(TrajectoryFormat::detect(None, "1 2 3").is_err());
    }

    #[test]
    fn names_round_trip() {
        for f in TrajectoryFormat::ALL {
            assert_eq!(f.name().parse::<TrajectoryFormat>().unwrap(), f);
        }
        assert!("xyz".parse::<TrajectoryFormat>().is_err());
    }
}
