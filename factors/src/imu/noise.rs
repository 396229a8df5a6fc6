//! IMU noise model: continuous-time densities and their discretisation.

use serde::{Deserialize, Serialize};

/// Continuous-time IMU noise densities, as in the EuRoC / Kalibr `imu.yaml`.
///
/// | field | Kalibr name | unit |
/// |---|---|---|
/// | `accel_noise_density` σ_a | `accelerometer_noise_density` | m/s²/√Hz |
/// | `gyro_noise_density` σ_g | `gyroscope_noise_density` | rad/s/√Hz |
/// | `accel_random_walk` σ_ba | `accelerometer_random_walk` | m/s³/√Hz |
/// | `gyro_random_walk` σ_bg | `gyroscope_random_walk` | rad/s²/√Hz |
///
/// **Sampling.** White noise of density σ sampled every Δt has the per-sample standard deviation
/// `σ_d = σ/√Δt` ([`ImuNoise::discrete_accel_sigma`]); a bias random walk of density σ_w changes
/// by `σ_w·√Δt` per sample ([`ImuNoise::discrete_accel_bias_step`]).
///
/// **Discretisation in the preintegration** (see
/// [`ImuPreintegration`](super::ImuPreintegration)): the midpoint step between samples `k` and
/// `k+1` uses VINS-Mono's noise Jacobian `G` (15×18, noise vector
/// `[n_a,k, n_g,k, n_a,k+1, n_g,k+1, n_ba, n_bg]`) with the noise covariance
///
/// ```text
/// Q = diag(2σ_a²/Δt·I₃, 2σ_g²/Δt·I₃, 2σ_a²/Δt·I₃, 2σ_g²/Δt·I₃, σ_ba²/Δt·I₃, σ_bg²/Δt·I₃).
/// ```
///
/// `G` puts half of each endpoint's noise into the step (midpoint averaging). VINS-Mono gives
/// each endpoint the variance `ACC_N²` as if the endpoints of consecutive steps were independent;
/// they are in fact the same sample, and independent halves under-state the integrated white
/// noise by a factor of two. With `2σ²/Δt` per endpoint the integrated noise grows as `σ²·Δt`
/// per step, the continuous-time value (and the Monte-Carlo value for i.i.d. samples of standard
/// deviation `σ/√Δt`). The bias columns of `G` are `I·Δt`, so `σ_w²/Δt` gives `σ_w²·Δt` per step,
/// again the continuous-time random walk (VINS-Mono's `ACC_W²` there gives `ACC_W²·Δt²`).
///
/// [`ImuNoise::from_vins_mono`] converts VINS-Mono's configuration values so that this
/// discretisation reproduces VINS-Mono's covariance exactly.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuNoise {
    /// Accelerometer white-noise density σ_a (m/s²/√Hz).
    pub accel_noise_density: f64,
    /// Gyroscope white-noise density σ_g (rad/s/√Hz).
    pub gyro_noise_density: f64,
    /// Accelerometer bias random-walk density σ_ba (m/s³/√Hz).
    pub accel_random_walk: f64,
    /// Gyroscope bias random-walk density σ_bg (rad/s²/√Hz).
    pub gyro_random_walk: f64,
}

impl Default for ImuNoise {
    /// [`ImuNoise::euroc`].
    fn default() -> Self {
        Self::euroc()
    }
}

impl ImuNoise {
    /// The EuRoC ADIS16448 values of `imu0/sensor.yaml`: σ_a = 2.0e-3, σ_g = 1.6968e-4,
    /// σ_ba = 3.0e-3, σ_bg = 1.9393e-5.
    pub const fn euroc() -> Self {
        Self {
            accel_noise_density: 2.0e-3,
            gyro_noise_density: 1.6968e-4,
            accel_random_walk: 3.0e-3,
            gyro_random_walk: 1.9393e-5,
        }
    }

    /// The densities equivalent, under this crate's discretisation at sample period `dt`, to
    /// VINS-Mono's configuration values `acc_n, gyr_n, acc_w, gyr_w` (which VINS-Mono uses as
    /// per-endpoint standard deviations and per-step bias increments per second):
    /// `σ_a = acc_n·√(Δt/2)`, `σ_g = gyr_n·√(Δt/2)`, `σ_ba = acc_w·√Δt`, `σ_bg = gyr_w·√Δt`.
    ///
    /// ```
    /// use factors::imu::ImuNoise;
    /// // VINS-Mono's euroc_config.yaml at 200 Hz.
    /// let n = ImuNoise::from_vins_mono(0.08, 0.004, 0.00004, 2.0e-6, 0.005);
    /// assert!((2.0 * n.accel_noise_density.powi(2) / 0.005 - 0.08f64.powi(2)).abs() < 1e-15);
    /// ```
    pub fn from_vins_mono(acc_n: f64, gyr_n: f64, acc_w: f64, gyr_w: f64, dt: f64) -> Self {
        let white = (0.5 * dt).sqrt();
        let walk = dt.sqrt();
        Self {
            accel_noise_density: acc_n * white,
            gyro_noise_density: gyr_n * white,
            accel_random_walk: acc_w * walk,
            gyro_random_walk: gyr_w * walk,
        }
    }

    /// All four densities multiplied by `factor`.
    pub fn scaled(&self, factor: f64) -> Self {
        Self {
            accel_noise_density: self.accel_noise_density * factor,
            gyro_noise_density: self.gyro_noise_density * factor,
            accel_random_walk: self.accel_random_walk * factor,
            gyro_random_walk: self.gyro_random_walk * factor,
        }
    }

    /// Per-sample accelerometer noise standard deviation `σ_a/√Δt` at sample period `dt`.
    pub fn discrete_accel_sigma(&self, dt: f64) -> f64 {
        self.accel_noise_density / dt.sqrt()
    }

    /// Per-sample gyroscope noise standard deviation `σ_g/√Δt` at sample period `dt`.
    pub fn discrete_gyro_sigma(&self, dt: f64) -> f64 {
        self.gyro_noise_density / dt.sqrt()
    }

    /// Standard deviation of the accelerometer-bias change over `dt`: `σ_ba·√Δt`.
    pub fn discrete_accel_bias_step(&self, dt: f64) -> f64 {
        self.accel_random_walk * dt.sqrt()
    }

    /// Standard deviation of the gyroscope-bias change over `dt`: `σ_bg·√Δt`.
    pub fn discrete_gyro_bias_step(&self, dt: f64) -> f64 {
        self.gyro_random_walk * dt.sqrt()
    }

    /// `true` when all four densities are finite and non-negative.
    pub fn is_valid(&self) -> bool {
        [
            self.accel_noise_density,
            self.gyro_noise_density,
            self.accel_random_walk,
            self.gyro_random_walk,
        ]
        .iter()
        .all(|v| v.is_finite() && *v >= 0.0)
    }
}
