//! The one place that reads and writes the parameter-block storage of the IMU module:
//! pose blocks `[p_wb, q_wb (x, y, z, w)]` (7, the layout of `Se3Manifold`) and speed-bias
//! blocks `[v_wb, b_a, b_g]` (9).

use nalgebra::Vector3;

use factorgraph::lie::Se3;
use factorgraph::value::{BlockValue, SpeedBias};

use super::ImuBias;

/// Size of a pose block.
pub(crate) const POSE_SIZE: usize = 7;
/// Size of a speed-bias block.
pub(crate) const SPEED_BIAS_SIZE: usize = 9;

/// Reads a pose block (≥ 7 values; the first 7 are read) through
/// [`BlockValue`](factorgraph::value::BlockValue), which normalises the quaternion; `None` for a
/// short slice or a zero or non-finite entry.
pub(crate) fn read_pose(x: &[f64]) -> Option<Se3> {
    Se3::read(x.get(..POSE_SIZE)?).ok()
}

/// Writes a pose block.
pub(crate) fn write_pose(pose: &Se3) -> [f64; POSE_SIZE] {
    pose.to_storage()
}

/// Reads a speed-bias block (≥ 9 values; the first 9 are read) as `(v_wb, biases)`; `None` for a
/// short slice or a non-finite entry.
pub(crate) fn read_speed_bias(x: &[f64]) -> Option<(Vector3<f64>, ImuBias)> {
    let sb = SpeedBias::read(x.get(..SPEED_BIAS_SIZE)?).ok()?;
    Some((
        sb.v_wb,
        ImuBias {
            accel: sb.bias_accel,
            gyro: sb.bias_gyro,
        },
    ))
}

/// Writes a speed-bias block.
pub(crate) fn write_speed_bias(v_wb: &Vector3<f64>, bias: &ImuBias) -> [f64; SPEED_BIAS_SIZE] {
    let mut out = [0.0; SPEED_BIAS_SIZE];
    out[..3].copy_from_slice(v_wb.as_slice());
    out[3..6].copy_from_slice(bias.accel.as_slice());
    out[6..].copy_from_slice(bias.gyro.as_slice());
    out
}

/// Reads a 3-vector block (gravity), `None` for a short slice.
pub(crate) fn read_vector3(x: &[f64]) -> Option<Vector3<f64>> {
    (x.len() >= 3).then(|| Vector3::new(x[0], x[1], x[2]))
}

/// Serde of an [`Se3`] as its pose block `[p, q_xyzw]`.
pub(crate) mod se3_serde {
    use factorgraph::lie::Se3;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub(crate) fn serialize<S: Serializer>(pose: &Se3, s: S) -> Result<S::Ok, S::Error> {
        super::write_pose(pose).serialize(s)
    }

    pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Se3, D::Error> {
        let x = <[f64; super::POSE_SIZE]>::deserialize(d)?;
        super::read_pose(&x)
            .ok_or_else(|| serde::de::Error::custom("pose quaternion is zero or not finite"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    #[test]
    fn pose_and_speed_bias_blocks_round_trip() {
        let pose = Se3::new(
            UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.2, 1.0)),
            Vector3::new(1.0, 2.0, 3.0),
        );
        let back = read_pose(&write_pose(&pose));
        assert!(
            back.is_some_and(|b| (b.translation - pose.translation).norm() == 0.0
                && b.rotation.angle_to(&pose.rotation) < 1e-15)
        );
        // Unnormalised storage is normalised on read; a zero quaternion is rejected.
        let mut raw = write_pose(&pose);
        raw[3..].iter_mut().for_each(|c| *c *= 3.0);
        assert!(read_pose(&raw).is_some_and(|b| b.rotation.angle_to(&pose.rotation) < 1e-15));
        assert!(read_pose(&[0.0; 7]).is_none());
        assert!(read_pose(&[0.0; 6]).is_none());
        let bias = ImuBias {
            accel: Vector3::new(0.1, 0.2, 0.3),
            gyro: Vector3::new(-0.01, 0.02, -0.03),
        };
        let v = Vector3::new(4.0, 5.0, 6.0);
        assert_eq!(
            read_speed_bias(&write_speed_bias(&v, &bias)),
            Some((v, bias))
        );
        assert!(read_speed_bias(&[0.0; 8]).is_none());
    }
}
