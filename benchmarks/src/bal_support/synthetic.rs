//! Synthetic BAL-style bundle-adjustment problems of any size.
//!
//! Scene: cameras move along a circle (a gentle vertical spiral) of circumference
//! `num_cameras × camera_spacing`, each looking outward (with a small random yaw/pitch/roll);
//! the points lie in a band beyond the circle, at lateral distances `min_depth..max_depth`.
//! Because the circle grows with the number of cameras, every point is seen by a bounded
//! number of cameras (about ten with the defaults) and the number of observations grows
//! linearly with the number of points — the sparsity of real BA problems.
//!
//! Each point is created in the view frustum of a random camera (so every camera sees about
//! the same number of points), then tested against all cameras that may see it: in front, inside
//! the image (`±half_width × ±half_height` pixels), closer than `max_distance`. Points seen by
//! fewer than two cameras are dropped. Observations get Gaussian pixel noise `noise_px`; the
//! start is perturbed by rotation, translation and point noise. Everything is deterministic for
//! a given seed.

use factorgraph::lie::Se3;
use factors::bal::{angle_axis_to_matrix, project, BalObservation, BalProblem};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};
use serde::{Deserialize, Serialize};

/// Parameters of [`generate`]. Lengths in metres, angles in radians.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SyntheticOptions {
    /// Number of cameras.
    pub num_cameras: usize,
    /// Number of points to try to create (points seen by fewer than two cameras are dropped,
    /// so the result may have slightly fewer).
    pub num_points: usize,
    /// RNG seed.
    pub seed: u64,
    /// Standard deviation of the pixel noise of the observations.
    pub noise_px: f64,
    /// Standard deviation of the angle-axis perturbation of the start, per component.
    pub rotation_noise: f64,
    /// Standard deviation of the translation perturbation of the start, per component.
    pub translation_noise: f64,
    /// Standard deviation of the point perturbation of the start, per component.
    pub point_noise: f64,
    /// Distance between consecutive cameras along the trajectory.
    pub camera_spacing: f64,
    /// Nearest depth of a point from the camera that creates it.
    pub min_depth: f64,
    /// Farthest depth of a point from the camera that creates it.
    pub max_depth: f64,
    /// A camera sees points up to this distance.
    pub max_distance: f64,
    /// Focal length (pixels); each camera gets `focal_px · (1 ± 5 %)`.
    pub focal_px: f64,
    /// Half the image width, pixels.
    pub half_width_px: f64,
    /// Half the image height, pixels.
    pub half_height_px: f64,
}

impl Default for SyntheticOptions {
    fn default() -> Self {
        Self {
            num_cameras: 20,
            num_points: 2000,
            seed: 1,
            noise_px: 0.5,
            rotation_noise: 2e-3,
            translation_noise: 0.02,
            point_noise: 0.05,
            camera_spacing: 1.0,
            min_depth: 4.0,
            max_depth: 12.0,
            max_distance: 16.0,
            focal_px: 500.0,
            half_width_px: 320.0,
            half_height_px: 240.0,
        }
    }
}

/// A generated problem: the perturbed start with noisy observations, and the ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticBal {
    /// Observations (with pixel noise) and the perturbed starting values.
    pub problem: BalProblem,
    /// The true cameras and points (same observations).
    pub ground_truth: BalProblem,
}

/// Errors of [`generate`]: options that cannot produce a problem.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SyntheticError {
    /// An option is out of range.
    #[error("invalid synthetic BAL option: {0}")]
    InvalidOption(String),
}

/// `(Rᵀ·v)` for a row-major rotation matrix.
fn transpose_mul(r: &[[f64; 3]; 3], v: &[f64; 3]) -> [f64; 3] {
    [
        r[0][0] * v[0] + r[1][0] * v[1] + r[2][0] * v[2],
        r[0][1] * v[0] + r[1][1] * v[1] + r[2][1] * v[2],
        r[0][2] * v[0] + r[1][2] * v[1] + r[2][2] * v[2],
    ]
}

/// The angle-axis vector of a rotation matrix (row-major), robust near 0 and π.
fn matrix_to_angle_axis(r: &[[f64; 3]; 3]) -> [f64; 3] {
    let q = nalgebra::UnitQuaternion::from_matrix(&nalgebra::Matrix3::new(
        r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
    ));
    let v = q.scaled_axis();
    [v[0], v[1], v[2]]
}

/// Generates a problem; see the [module documentation](self).
///
/// ```
/// use benchmarks::bal_support::synthetic::{generate, SyntheticOptions};
/// let s = generate(&SyntheticOptions { num_cameras: 5, num_points: 200, ..Default::default() }).unwrap();
/// assert_eq!(s.problem.num_cameras, 5);
/// assert!(s.problem.num_observations() >= 2 * s.problem.num_points);
/// ```
pub fn generate(options: &SyntheticOptions) -> Result<SyntheticBal, SyntheticError> {
    let o = options;
    let positive = [
        ("camera_spacing", o.camera_spacing),
        ("min_depth", o.min_depth),
        ("focal_px", o.focal_px),
        ("half_width_px", o.half_width_px),
        ("half_height_px", o.half_height_px),
    ];
    for (name, v) in positive {
        if !(v > 0.0 && v.is_finite()) {
            return Err(SyntheticError::InvalidOption(format!(
                "{name} must be positive, got {v}"
            )));
        }
    }
    for (name, v) in [
        ("noise_px", o.noise_px),
        ("rotation_noise", o.rotation_noise),
        ("translation_noise", o.translation_noise),
        ("point_noise", o.point_noise),
    ] {
        if !(v >= 0.0 && v.is_finite()) {
            return Err(SyntheticError::InvalidOption(format!(
                "{name} must be non-negative, got {v}"
            )));
        }
    }
    if !(o.max_depth > o.min_depth && o.max_distance >= o.max_depth && o.max_distance.is_finite()) {
        return Err(SyntheticError::InvalidOption(format!(
            "need min_depth < max_depth <= max_distance, got {} / {} / {}",
            o.min_depth, o.max_depth, o.max_distance
        )));
    }
    if o.num_cameras < 2 {
        return Err(SyntheticError::InvalidOption(format!(
            "need at least 2 cameras, got {}",
            o.num_cameras
        )));
    }
    let n = o.num_cameras;
    let mut rng = ChaCha8Rng::seed_from_u64(o.seed);

    // ---- cameras ------------------------------------------------------------------------
    let radius = (n as f64 * o.camera_spacing / std::f64::consts::TAU).max(3.0);
    let mut poses = Vec::with_capacity(n);
    let mut cameras = Vec::with_capacity(n);
    for i in 0..n {
        let phi = std::f64::consts::TAU * i as f64 / n as f64;
        let (s, c) = phi.sin_cos();
        let height = 0.5 * (3.0 * phi).sin();
        let center = [radius * c, radius * s, height];
        // Camera axes in the world: forward (outward, jittered), right, up. BAL cameras look
        // along −z, so the camera's z axis is −forward.
        let yaw = phi + rng.random_range(-0.15..0.15);
        let pitch: f64 = rng.random_range(-0.05..0.05);
        let forward = [
            yaw.cos() * pitch.cos(),
            yaw.sin() * pitch.cos(),
            pitch.sin(),
        ];
        let up0 = [0.0, 0.0, 1.0];
        let right = normalize(cross(&forward, &up0));
        let up = cross(&right, &forward);
        let roll: f64 = rng.random_range(-0.05..0.05);
        let (sr, cr) = roll.sin_cos();
        let x_axis = add(scale(&right, cr), scale(&up, sr));
        let y_axis = add(scale(&up, cr), scale(&right, -sr));
        let z_axis = scale(&forward, -1.0);
        let r_cw = [x_axis, y_axis, z_axis];
        let w = matrix_to_angle_axis(&r_cw);
        let r = angle_axis_to_matrix(&w);
        let t = scale(&mat_mul_vec(&r, &center), -1.0);
        let f = o.focal_px * rng.random_range(0.95..1.05);
        let k1 = rng.random_range(-0.08..-0.02);
        let k2 = rng.random_range(0.0..0.01);
        cameras.push([w[0], w[1], w[2], t[0], t[1], t[2], f, k1, k2]);
        // T_cw (world to camera): x_c = R_cw x_w + t.
        let r_cw = nalgebra::Matrix3::from_fn(|i, j| r[i][j]);
        poses.push(Se3::from_matrix_parts(r_cw, Vector3::from(t)));
    }

    // Cameras farther apart in index than `window` cannot both see a point.
    let chord =
        |delta: usize| 2.0 * radius * (std::f64::consts::PI * delta as f64 / n as f64).sin();
    let reach = 2.0 * o.max_distance;
    let window = (1..=n / 2).find(|&d| chord(d) > reach).unwrap_or(n);

    // ---- points and observations ---------------------------------------------------------
    let noise =
        Normal::new(0.0, o.noise_px).map_err(|e| SyntheticError::InvalidOption(e.to_string()))?;
    let mut points = Vec::with_capacity(o.num_points);
    let mut observations = Vec::with_capacity(o.num_points * 8);
    let mut seen: Vec<(usize, [f64; 2])> = Vec::new();
    for _ in 0..o.num_points {
        let home = rng.random_range(0..n);
        let cam = &cameras[home];
        // A random pixel (inside a 90 % margin) at a random depth, back-projected.
        let u = rng.random_range(-0.9..0.9) * o.half_width_px;
        let v = rng.random_range(-0.9..0.9) * o.half_height_px;
        let depth = rng.random_range(o.min_depth..o.max_depth);
        let Some(pc) = unproject(cam, [u, v], depth) else {
            continue;
        };
        let x: [f64; 3] = poses[home]
            .inverse_transform_point(&Vector3::from(pc))
            .into();

        seen.clear();
        let candidates: Box<dyn Iterator<Item = usize>> = if 2 * window + 1 >= n {
            Box::new(0..n)
        } else {
            Box::new((0..=2 * window).map(|k| (home + n + k - window) % n))
        };
        for j in candidates {
            let pose = &poses[j];
            let dist2 = (Vector3::from(x) - pose.center()).norm_squared();
            let pc = pose.transform_point(&Vector3::from(x));
            if pc[2] > -0.5 || dist2 > o.max_distance * o.max_distance {
                continue;
            }
            if let Some(uv) = project(&cameras[j], &x) {
                if uv[0].abs() <= o.half_width_px && uv[1].abs() <= o.half_height_px {
                    seen.push((j, uv));
                }
            }
        }
        if seen.len() < 2 {
            continue;
        }
        let point = points.len();
        points.push(x);
        for &(camera, uv) in &seen {
            observations.push(BalObservation {
                camera,
                point,
                xy: [
                    uv[0] + noise.sample(&mut rng),
                    uv[1] + noise.sample(&mut rng),
                ],
            });
        }
    }
    // BAL files list observations by camera within each point; solvers do not care, but keep
    // them sorted by (camera, point) like the real datasets.
    observations.sort_by_key(|o| (o.camera, o.point));

    let ground_truth = BalProblem {
        num_cameras: n,
        num_points: points.len(),
        observations,
        cameras,
        points,
    };
    let mut problem = ground_truth.clone();
    let gauss = |rng: &mut ChaCha8Rng, sigma: f64| -> f64 {
        let z: f64 = StandardNormal.sample(rng);
        sigma * z
    };
    for c in &mut problem.cameras {
        // Perturb the pose as a rigid motion: rotation noise on ω and centre noise; keeps
        // the start in front of the cameras.
        let r = angle_axis_to_matrix(&[c[0], c[1], c[2]]);
        let center = scale(&transpose_mul(&r, &[c[3], c[4], c[5]]), -1.0);
        for v in &mut c[..3] {
            *v += gauss(&mut rng, o.rotation_noise);
        }
        let center = [
            center[0] + gauss(&mut rng, o.translation_noise),
            center[1] + gauss(&mut rng, o.translation_noise),
            center[2] + gauss(&mut rng, o.translation_noise),
        ];
        let r = angle_axis_to_matrix(&[c[0], c[1], c[2]]);
        let t = scale(&mat_mul_vec(&r, &center), -1.0);
        c[3..6].copy_from_slice(&t);
    }
    for p in &mut problem.points {
        for v in p.iter_mut() {
            *v += gauss(&mut rng, o.point_noise);
        }
    }
    Ok(SyntheticBal {
        problem,
        ground_truth,
    })
}

/// The camera-frame point at `depth` (BAL: `P.z = −depth`) that projects to pixel `uv`,
/// inverting the radial distortion by fixed-point iteration.
fn unproject(camera: &[f64; 9], uv: [f64; 2], depth: f64) -> Option<[f64; 3]> {
    let (f, k1, k2) = (camera[6], camera[7], camera[8]);
    let target = [uv[0] / f, uv[1] / f];
    let mut p = target;
    for _ in 0..50 {
        let r2 = p[0] * p[0] + p[1] * p[1];
        let d = 1.0 + r2 * (k1 + k2 * r2);
        if d.is_nan() || d <= 0.1 {
            return None;
        }
        p = [target[0] / d, target[1] / d];
    }
    // p = −P.xy / P.z = P.xy / depth.
    Some([p[0] * depth, p[1] * depth, -depth])
}

fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn normalize(a: [f64; 3]) -> [f64; 3] {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    [a[0] / n, a[1] / n, a[2] / n]
}

fn scale(a: &[f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn mat_mul_vec(r: &[[f64; 3]; 3], v: &[f64; 3]) -> [f64; 3] {
    [
        r[0][0] * v[0] + r[0][1] * v[1] + r[0][2] * v[2],
        r[1][0] * v[0] + r[1][1] * v[1] + r[1][2] * v[2],
        r[2][0] * v[0] + r[2][1] * v[1] + r[2][2] * v[2],
    ]
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_consistent() {
        let options = SyntheticOptions {
            num_cameras: 30,
            num_points: 1500,
            seed: 3,
            ..Default::default()
        };
        let a = generate(&options).unwrap();
        let b = generate(&options).unwrap();
        assert_eq!(a, b);
        let p = &a.problem;
        p.check().unwrap();
        assert!(p.num_points > 1200, "{} points kept", p.num_points);
        let per_point = p.num_observations() as f64 / p.num_points as f64;
        assert!(
            (2.0..40.0).contains(&per_point),
            "{per_point} observations per point"
        );
        // Every camera sees points.
        let mut per_camera = vec![0usize; p.num_cameras];
        for o in &p.observations {
            per_camera[o.camera] += 1;
        }
        assert!(per_camera.iter().all(|&c| c > 20), "{per_camera:?}");
        // Ground truth reprojects to the noise level.
        let rms = a.ground_truth.reprojection_rms().unwrap();
        assert!(
            (rms - options.noise_px).abs() < 0.1 * options.noise_px,
            "rms {rms}"
        );
        // The start is worse.
        assert!(p.reprojection_rms().unwrap() > 3.0 * rms);
        // A different seed differs.
        let c = generate(&SyntheticOptions { seed: 4, ..options }).unwrap();
        assert_ne!(a.problem.points, c.problem.points);
    }

    #[test]
    fn large_trajectories_keep_observations_per_point_bounded() {
        let options = SyntheticOptions {
            num_cameras: 500,
            num_points: 5000,
            ..Default::default()
        };
        let s = generate(&options).unwrap();
        let per_point = s.problem.num_observations() as f64 / s.problem.num_points as f64;
        assert!((2.0..30.0).contains(&per_point), "{per_point}");
    }

    #[test]
    fn rejects_bad_options() {
        assert!(generate(&SyntheticOptions {
            num_cameras: 1,
            ..Default::default()
        })
        .is_err());
        assert!(generate(&SyntheticOptions {
            noise_px: -1.0,
            ..Default::default()
        })
        .is_err());
        assert!(generate(&SyntheticOptions {
            max_depth: 1.0,
            ..Default::default()
        })
        .is_err());
    }
}
