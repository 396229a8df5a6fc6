//! Analytic ground-truth trajectories.

use nalgebra::{UnitQuaternion, Vector3};

/// The state of a trajectory at one time, with the derivatives an IMU measures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectoryPoint {
    /// Position of the body in the world.
    pub p_wb: Vector3<f64>,
    /// Velocity in the world frame.
    pub v_wb: Vector3<f64>,
    /// Acceleration in the world frame.
    pub a_w: Vector3<f64>,
    /// Orientation (body to world).
    pub q_wb: UnitQuaternion<f64>,
    /// Angular velocity in the body frame.
    pub omega_b: Vector3<f64>,
}

/// A figure-eight with height and attitude oscillations, excited in all axes:
///
/// ```text
/// p(t) = c + [A_x sin(ωt), A_y sin(2ωt), A_z sin(1.5ωt)],     ω = 2π / period
/// roll = A_φ sin(2ωt + 0.3), pitch = A_θ sin(1.5ωt + 1.1), yaw = ψ₀ + A_ψ sin(ωt)
/// ```
///
/// (`R = R_z(yaw) R_y(pitch) R_x(roll)`), with analytic velocity, acceleration and body rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FigureEight {
    /// Centre `c` (m).
    pub center: Vector3<f64>,
    /// Amplitudes `[A_x, A_y, A_z]` (m).
    pub amplitude: Vector3<f64>,
    /// Period of the eight (s).
    pub period: f64,
    /// Attitude amplitudes `[A_φ, A_θ, A_ψ]` (rad).
    pub attitude_amplitude: Vector3<f64>,
    /// Mean yaw `ψ₀` (rad).
    pub yaw_offset: f64,
}

impl Default for FigureEight {
    fn default() -> Self {
        Self {
            center: Vector3::new(0.0, 0.0, 1.5),
            amplitude: Vector3::new(3.0, 1.5, 0.5),
            period: 10.0,
            attitude_amplitude: Vector3::new(0.2, 0.15, 0.8),
            yaw_offset: 0.0,
        }
    }
}

/// `(a sin(f t + φ), its first and second derivatives)`.
fn sine(a: f64, f: f64, phase: f64, t: f64) -> (f64, f64, f64) {
    let (s, c) = (f * t + phase).sin_cos();
    (a * s, a * f * c, -a * f * f * s)
}

impl FigureEight {
    /// The state at time `t` (s).
    pub fn at(&self, t: f64) -> TrajectoryPoint {
        let w = std::f64::consts::TAU / self.period;
        let axes = [
            sine(self.amplitude.x, w, 0.0, t),
            sine(self.amplitude.y, 2.0 * w, 0.0, t),
            sine(self.amplitude.z, 1.5 * w, 0.0, t),
        ];
        let p = self.center + Vector3::new(axes[0].0, axes[1].0, axes[2].0);
        let v = Vector3::new(axes[0].1, axes[1].1, axes[2].1);
        let a = Vector3::new(axes[0].2, axes[1].2, axes[2].2);
        let (phi, dphi, _) = sine(self.attitude_amplitude.x, 2.0 * w, 0.3, t);
        let (theta, dtheta, _) = sine(self.attitude_amplitude.y, 1.5 * w, 1.1, t);
        let (psi, dpsi, _) = sine(self.attitude_amplitude.z, w, 0.0, t);
        let psi = psi + self.yaw_offset;
        let omega_b = Vector3::new(
            dphi - dpsi * theta.sin(),
            dtheta * phi.cos() + dpsi * phi.sin() * theta.cos(),
            -dtheta * phi.sin() + dpsi * phi.cos() * theta.cos(),
        );
        TrajectoryPoint {
            p_wb: p,
            v_wb: v,
            a_w: a,
            q_wb: UnitQuaternion::from_euler_angles(phi, theta, psi),
            omega_b,
        }
    }
}
