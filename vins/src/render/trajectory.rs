//! Smooth trajectories through ground-truth poses, and IMU synthesis along them.

use factorgraph::lie::{exp_so3, log_so3, right_jacobian_inverse_so3, right_jacobian_so3, Se3};
use factors::imu::{ImuNoise, DEFAULT_GRAVITY};
use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dataset::{CameraCalibration, Sequence};
use crate::sim::{ImuSynthesizer, TrajectoryPoint};

/// A C² position / C¹ orientation trajectory through stamped poses `T_wb`:
///
/// * position: a natural cubic spline per axis (analytic velocity and acceleration);
/// * orientation on `[t_i, t_{i+1}]`: `q(t) = q_i · Exp(s(t))` with `s` the cubic Hermite
///   curve in the tangent space at `q_i` from `0` to `δ_i = Log(q_i⁻¹ q_{i+1})`, end slopes
///   `ω_i` and `J_r(δ_i)⁻¹ ω_{i+1}` (`ω_i` the central-difference body rate at knot `i`), so
///   the body rate `ω(t) = J_r(s) ṡ` is continuous and equals `ω_i` at the knots.
///
/// The IMU and the rendered images are both taken from this one curve, so they agree exactly.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseSpline {
    t: Vec<f64>,
    p: Vec<Vector3<f64>>,
    m: Vec<Vector3<f64>>,
    q: Vec<UnitQuaternion<f64>>,
    w: Vec<Vector3<f64>>,
}

impl PoseSpline {
    /// The spline through `(timestamps, poses)`; `None` with fewer than 3 poses or stamps
    /// that do not increase.
    pub fn new(timestamps: &[f64], poses: &[Se3]) -> Option<Self> {
        let n = timestamps.len();
        if n < 3 || poses.len() != n || timestamps.windows(2).any(|w| !(w[1] > w[0])) {
            return None;
        }
        let t = timestamps.to_vec();
        let p: Vec<Vector3<f64>> = poses.iter().map(|x| x.translation).collect();
        // Natural cubic spline: tridiagonal system for the second derivatives (Thomas).
        let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        let mut m = vec![Vector3::zeros(); n];
        let mut c = vec![0.0; n];
        let mut d = vec![Vector3::zeros(); n];
        for i in 1..n - 1 {
            let a = h[i - 1];
            let b = 2.0 * (h[i - 1] + h[i]);
            let cc = h[i];
            let rhs = 6.0 * ((p[i + 1] - p[i]) / h[i] - (p[i] - p[i - 1]) / h[i - 1]);
            let denom = b - a * c[i - 1];
            c[i] = cc / denom;
            d[i] = (rhs - d[i - 1] * a) / denom;
        }
        for i in (1..n - 1).rev() {
            m[i] = d[i] - m[i + 1] * c[i];
        }
        let q: Vec<UnitQuaternion<f64>> = poses.iter().map(|x| x.rotation).collect();
        let inc: Vec<Vector3<f64>> = (0..n - 1)
            .map(|i| log_so3(&(q[i].inverse() * q[i + 1])) / h[i])
            .collect();
        let w = (0..n)
            .map(|i| match i {
                0 => inc[0],
                _ if i == n - 1 => inc[n - 2],
                _ => 0.5 * (inc[i - 1] + inc[i]),
            })
            .collect();
        Some(Self { t, p, m, q, w })
    }

    /// From a [`crate::eval::Trajectory`] (e.g. a EuRoC ground-truth file read with
    /// [`crate::eval::read_trajectory`]).
    pub fn from_trajectory(traj: &crate::eval::Trajectory) -> Option<Self> {
        Self::new(&traj.timestamps, &traj.poses)
    }

    /// First knot time (s).
    pub fn start(&self) -> f64 {
        self.t[0]
    }

    /// Last knot time (s).
    pub fn end(&self) -> f64 {
        self.t[self.t.len() - 1]
    }

    /// The state at `t` (clamped to the knot range).
    pub fn at(&self, t: f64) -> TrajectoryPoint {
        let n = self.t.len();
        let t = t.clamp(self.t[0], self.t[n - 1]);
        let i = match self.t.binary_search_by(|x| x.total_cmp(&t)) {
            Ok(k) => k.min(n - 2),
            Err(k) => k.saturating_sub(1).min(n - 2),
        };
        let h = self.t[i + 1] - self.t[i];
        let a = (self.t[i + 1] - t) / h;
        let b = (t - self.t[i]) / h;
        let (p0, p1, m0, m1) = (self.p[i], self.p[i + 1], self.m[i], self.m[i + 1]);
        let p = p0 * a + p1 * b + (m0 * (a * a * a - a) + m1 * (b * b * b - b)) * (h * h / 6.0);
        let v = (p1 - p0) / h - m0 * ((3.0 * a * a - 1.0) / 6.0 * h)
            + m1 * ((3.0 * b * b - 1.0) / 6.0 * h);
        let acc = m0 * a + m1 * b;
        // Orientation.
        let delta = log_so3(&(self.q[i].inverse() * self.q[i + 1]));
        let s0 = self.w[i];
        let s1 = right_jacobian_inverse_so3(&delta) * self.w[i + 1];
        let u = b;
        let (u2, u3) = (u * u, u * u * u);
        let s =
            s0 * (h * (u3 - 2.0 * u2 + u)) + delta * (-2.0 * u3 + 3.0 * u2) + s1 * (h * (u3 - u2));
        let ds = (s0 * (h * (3.0 * u2 - 4.0 * u + 1.0))
            + delta * (-6.0 * u2 + 6.0 * u)
            + s1 * (h * (3.0 * u2 - 2.0 * u)))
            / h;
        TrajectoryPoint {
            p_wb: p,
            v_wb: v,
            a_w: acc,
            q_wb: self.q[i] * exp_so3(&s),
            omega_b: right_jacobian_so3(&s) * ds,
        }
    }

    /// The pose `T_wb` at `t`.
    pub fn pose(&self, t: f64) -> Se3 {
        let x = self.at(t);
        Se3::new(x.q_wb, x.p_wb)
    }
}

/// Options of [`synthesize_sequence`] (defaults: 200 Hz IMU with EuRoC noise, 20 Hz camera).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SynthesisOptions {
    /// Start time on the trajectory (s).
    pub start: f64,
    /// Length (s).
    pub duration: f64,
    /// IMU rate (Hz).
    pub imu_rate: f64,
    /// Camera rate (Hz); images at every `imu_rate/camera_rate`-th IMU sample.
    pub camera_rate: f64,
    /// IMU noise densities.
    pub noise: ImuNoise,
    /// Initial accelerometer bias.
    pub initial_bias_accel: [f64; 3],
    /// Initial gyroscope bias.
    pub initial_bias_gyro: [f64; 3],
    /// Seed of the noise.
    pub seed: u64,
    /// Absolute time (ns) of the sequence's `t = 0`.
    pub time_origin_ns: i64,
}

impl Default for SynthesisOptions {
    fn default() -> Self {
        Self {
            start: 0.0,
            duration: 10.0,
            imu_rate: 200.0,
            camera_rate: 20.0,
            noise: ImuNoise::euroc(),
            initial_bias_accel: [0.05, -0.04, 0.08],
            initial_bias_gyro: [0.003, -0.002, 0.004],
            seed: 1,
            time_origin_ns: 1_600_000_000_000_000_000,
        }
    }
}

/// IMU samples and ground truth along `trajectory(start + t)` for `t ∈ [0, duration]` (the
/// simulator's sensor model, [`ImuSynthesizer`]), image times every `imu_rate/camera_rate`
/// samples, no feature tracks (the front end makes them from rendered images).
pub fn synthesize_sequence(
    trajectory: impl Fn(f64) -> TrajectoryPoint,
    options: &SynthesisOptions,
    camera: Option<CameraCalibration>,
) -> Sequence {
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let mut imu = ImuSynthesizer::new(
        &options.noise,
        options.imu_rate,
        Vector3::from(options.initial_bias_accel),
        Vector3::from(options.initial_bias_gyro),
        DEFAULT_GRAVITY,
    );
    let n = (options.duration * options.imu_rate).round() as usize;
    let stride = ((options.imu_rate / options.camera_rate).round() as usize).max(1);
    let mut seq = Sequence {
        time_origin_ns: options.time_origin_ns,
        camera,
        imu_noise: Some(options.noise),
        ..Sequence::default()
    };
    for k in 0..=n {
        let t = k as f64 * imu.dt();
        let (sample, truth) = imu.sample(k, &trajectory(options.start + t), &mut rng);
        seq.imu.push(sample);
        seq.ground_truth.push(truth);
        if k % stride == 0 {
            seq.frame_times.push(t);
        }
    }
    seq
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;
    use crate::sim::FigureEight;

    #[test]
    fn spline_reproduces_knots_and_its_derivatives_are_consistent() {
        let fig = FigureEight::default();
        let ts: Vec<f64> = (0..=200).map(|k| k as f64 * 0.05).collect();
        let poses: Vec<Se3> = ts
            .iter()
            .map(|&t| {
                let x = fig.at(t);
                Se3::new(x.q_wb, x.p_wb)
            })
            .collect();
        let s = PoseSpline::new(&ts, &poses).unwrap();
        for k in [0usize, 7, 100, 200] {
            let x = s.at(ts[k]);
            assert!((x.p_wb - poses[k].translation).norm() < 1e-9);
            assert!(x.q_wb.angle_to(&poses[k].rotation) < 1e-9);
        }
        // Numeric derivatives of the spline match its analytic ones.
        let e = 1e-5;
        for &t in &[0.51, 3.333, 7.77] {
            let (a, b, c) = (s.at(t - e), s.at(t), s.at(t + e));
            let v = (c.p_wb - a.p_wb) / (2.0 * e);
            assert!((v - b.v_wb).norm() < 1e-5, "{v} {}", b.v_wb);
            let acc = (c.v_wb - a.v_wb) / (2.0 * e);
            assert!((acc - b.a_w).norm() < 1e-4);
            let w = log_so3(&(a.q_wb.inverse() * c.q_wb)) / (2.0 * e);
            assert!((w - b.omega_b).norm() < 1e-4, "{w} {}", b.omega_b);
            // And they follow the figure-eight closely at 20 Hz knots.
            let f = fig.at(t);
            assert!((b.p_wb - f.p_wb).norm() < 2e-3);
            assert!((b.omega_b - f.omega_b).norm() < 0.05);
        }
    }
}
