//! The parameters of a preintegration: noise, gravity and the sensor mounting (GTSAM's
//! `PreintegrationParams`).

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use factorgraph::lie::{hat, Se3};

use super::{storage, ImuBias, ImuError, ImuNoise, ImuSample, DEFAULT_GRAVITY};

/// Everything a preintegration needs besides its samples and biases, shared by
/// [`ImuPreintegration`](super::ImuPreintegration), the IMU factors and
/// [`ImuPropagator`](super::ImuPropagator).
///
/// **Sensor mounting** (GTSAM's `body_P_sensor`): samples and biases are in the sensor frame
/// `s`; `body_from_sensor = T_bs = (R_bs, p_bs)` maps them into the body frame `b` in which the
/// deltas are integrated (GTSAM's `correctMeasurementsBySensorPose`):
///
/// ```text
/// ω_b = R_bs (ω_m − b_g),   a_b = R_bs (a_m − b_a) − ω_b × (ω_b × p_bs)
/// ```
///
/// The second term removes the centripetal acceleration of a sensor mounted at the lever arm
/// `p_bs`; as in GTSAM the tangential term `ω̇_b × p_bs` is neglected. With the default identity
/// the samples are taken as body-frame measurements unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PreintegrationParams {
    /// Noise densities of the sensor.
    pub noise: ImuNoise,
    /// Gravity in the world frame `g_w` (m/s²).
    pub gravity: Vector3<f64>,
    /// `T_bs`, the sensor pose in the body frame, serialised as `[p, q_xyzw]`.
    #[serde(with = "storage::se3_serde")]
    pub body_from_sensor: Se3,
    /// Propagate the covariance and the bias Jacobians with the deltas (needed by the factors
    /// and the bias correction). `false` preintegrates the deltas only, for dead reckoning:
    /// the covariance and bias Jacobians stay zero, so the bias correction is the identity.
    pub propagate_uncertainty: bool,
}

impl Default for PreintegrationParams {
    /// EuRoC noise, [`DEFAULT_GRAVITY`], sensor = body, uncertainty propagated.
    fn default() -> Self {
        Self {
            noise: ImuNoise::euroc(),
            gravity: DEFAULT_GRAVITY,
            body_from_sensor: Se3::identity(),
            propagate_uncertainty: true,
        }
    }
}

impl PreintegrationParams {
    /// The defaults with the noise densities `noise`.
    pub fn with_noise(noise: ImuNoise) -> Self {
        Self {
            noise,
            ..Self::default()
        }
    }

    /// Checks the noise densities, gravity and the mounting for finiteness.
    pub fn validate(&self) -> Result<(), ImuError> {
        if !self.noise.is_valid() {
            return Err(ImuError::InvalidNoise);
        }
        let q = self.body_from_sensor.rotation.quaternion();
        let finite = self.gravity.iter().all(|v| v.is_finite())
            && self
                .body_from_sensor
                .translation
                .iter()
                .all(|v| v.is_finite())
            && q.coords.iter().all(|v| v.is_finite());
        if finite {
            Ok(())
        } else {
            Err(ImuError::InvalidParameters)
        }
    }

    pub(crate) fn mounting(&self) -> SensorMounting {
        let q = self.body_from_sensor.rotation.quaternion();
        let identity = q.i == 0.0 && q.j == 0.0 && q.k == 0.0;
        let p = self.body_from_sensor.translation;
        SensorMounting {
            rotation: (!identity).then(|| {
                self.body_from_sensor
                    .rotation
                    .to_rotation_matrix()
                    .into_inner()
            }),
            lever_arm: (p != Vector3::zeros()).then_some(p),
        }
    }
}

/// A sample mapped into the body frame with the biases removed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BodyMeasurement {
    /// `ω_b` (rad/s).
    pub omega: Vector3<f64>,
    /// `a_b` (m/s²).
    pub accel: Vector3<f64>,
    /// `∂a_b/∂ω_b = [ω_b × p_bs]× + [ω_b]×[p_bs]×`, the derivative of the centripetal term
    /// (`None` without a lever arm).
    pub d_accel_d_omega: Option<Matrix3<f64>>,
}

/// [`PreintegrationParams::body_from_sensor`] in the form the hot loop uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SensorMounting {
    /// `R_bs`, `None` for the identity.
    pub rotation: Option<Matrix3<f64>>,
    /// `p_bs`, `None` for zero.
    pub lever_arm: Option<Vector3<f64>>,
}

impl SensorMounting {
    /// `ω_b = R_bs(ω_m − b_g)`, `a_b = R_bs(a_m − b_a) − ω_b × (ω_b × p_bs)` (biases in the
    /// sensor frame).
    pub fn correct(&self, sample: &ImuSample, bias: &ImuBias) -> BodyMeasurement {
        let (mut omega, mut accel) = (sample.gyro - bias.gyro, sample.accel - bias.accel);
        if let Some(r) = &self.rotation {
            omega = r * omega;
            accel = r * accel;
        }
        let mut d_accel_d_omega = None;
        if let Some(p) = &self.lever_arm {
            let u = omega.cross(p);
            accel -= omega.cross(&u);
            d_accel_d_omega = Some(hat(&u) + hat(&omega) * hat(p));
        }
        BodyMeasurement {
            omega,
            accel,
            d_accel_d_omega,
        }
    }

    /// `∂x/∂b_s = ∂x/∂b_b · R_bs` for a Jacobian or cross-covariance block taken with respect to
    /// body-frame biases.
    pub fn sensor_bias_block(&self, block: Matrix3<f64>) -> Matrix3<f64> {
        match &self.rotation {
            Some(r) => block * r,
            None => block,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imu::Timestamp;
    use nalgebra::UnitQuaternion;

    #[test]
    fn params_round_trip_through_serde_and_validate() {
        let p = PreintegrationParams {
            body_from_sensor: Se3::new(
                UnitQuaternion::from_scaled_axis(Vector3::new(0.1, 0.2, -0.3)),
                Vector3::new(0.01, -0.02, 0.03),
            ),
            ..Default::default()
        };
        assert!(pose_round_trips_through_serde(&p));
        assert!(p.validate().is_ok());
        let bad = PreintegrationParams {
            gravity: Vector3::new(0.0, f64::NAN, 0.0),
            ..Default::default()
        };
        assert_eq!(bad.validate(), Err(ImuError::InvalidParameters));
    }

    /// Reads the `[p, q_xyzw]` serde form of the mounting back through serde's data model.
    fn pose_round_trips_through_serde(p: &PreintegrationParams) -> bool {
        use serde::de::value::{Error, SeqDeserializer};
        let block = storage::write_pose(&p.body_from_sensor);
        let d: SeqDeserializer<_, Error> = SeqDeserializer::new(block.into_iter());
        storage::se3_serde::deserialize(d).is_ok_and(|back| {
            (back.translation - p.body_from_sensor.translation).norm() < 1e-15
                && back.rotation.angle_to(&p.body_from_sensor.rotation) < 1e-15
        })
    }

    #[test]
    fn mounting_matches_the_rigid_body_formula() {
        // A sensor at lever arm p on a body spinning at ω_b feels the centripetal ω×(ω×p).
        let r_bs = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.0, 0.5));
        let p_bs = Vector3::new(0.2, -0.1, 0.05);
        let params = PreintegrationParams {
            body_from_sensor: Se3::new(r_bs, p_bs),
            ..Default::default()
        };
        let m = params.mounting();
        let omega_b = Vector3::new(0.3, -0.4, 1.2);
        let a_b = Vector3::new(0.1, 9.8, -0.2);
        let sample = ImuSample {
            time: Timestamp::from_nanos(0),
            accel: r_bs.inverse() * (a_b + omega_b.cross(&omega_b.cross(&p_bs))),
            gyro: r_bs.inverse() * omega_b,
        };
        let out = m.correct(&sample, &ImuBias::zero());
        assert!((out.omega - omega_b).norm() < 1e-14);
        assert!((out.accel - a_b).norm() < 1e-14);
        // The derivative of the centripetal term, numerically.
        let c = |w: Vector3<f64>| -w.cross(&w.cross(&p_bs));
        let h = 1e-6;
        let Some(d) = out.d_accel_d_omega else {
            panic!("lever arm present")
        };
        for k in 0..3 {
            let mut e = Vector3::zeros();
            e[k] = h;
            let numeric = (c(omega_b + e) - c(omega_b - e)) / (2.0 * h);
            assert!((numeric - d.column(k)).norm() < 1e-9);
        }
        assert_eq!(PreintegrationParams::default().mounting().rotation, None);
    }
}
