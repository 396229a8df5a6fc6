//! Calibration of a camera from views of a planar chessboard: Zhang's closed form, per-view
//! planar poses, joint Levenberg–Marquardt refinement on the project's solver, standard
//! deviations from the covariance scaled by the residual variance.

use super::factor::CalibrationModel;
use super::zhang::{normalize_pixel, zhang_intrinsics};
use super::{
    CalibrationError, CalibrationModelKind, CalibrationOptions, CalibrationResult, CornerFile,
    ViewResult,
};
use crate::camera::{KannalaBrandt, Mei, PinholeRadtan};
use crate::geometry::{homography_dlt, planar_pnp, PlanarPnPOptions, PointObservation, PointPair};
use factorgraph::lie::{exp_so3, log_so3, Se3};
use factorgraph::{ParameterBlockId, Problem};
use nalgebra::{Vector2, Vector3};
use solvers::{Covariance, CovarianceAlgorithm, CovarianceOptions, Options};
use std::time::Instant;

/// Calibrates `kind` from the corners of a file (see [`calibrate`]).
pub fn calibrate_kind(
    kind: CalibrationModelKind,
    corners: &CornerFile,
    options: &CalibrationOptions,
) -> Result<CalibrationResult, CalibrationError> {
    match kind {
        CalibrationModelKind::PinholeRadtan => calibrate::<PinholeRadtan>(corners, options),
        CalibrationModelKind::KannalaBrandt => calibrate::<KannalaBrandt>(corners, options),
        CalibrationModelKind::Mei => calibrate::<Mei>(corners, options),
    }
}

/// A used view: its number and its `(board point, pixel)` pairs.
struct ViewData {
    view: usize,
    ids: Vec<usize>,
    points: Vec<Vector3<f64>>,
    pixels: Vec<Vector2<f64>>,
}

/// Calibrates the camera model `M`:
///
/// 1. per view (at least [`CalibrationOptions::min_corners_per_view`] corners) the DLT
///    homography board → pixels; Zhang's closed form gives `fx, fy, cx, cy`
///    ([`zhang_intrinsics`]);
/// 2. per view, [`planar_pnp()`] on `K⁻¹`-normalised corners gives `T_cb` (the homography
///    decomposition, not refined on its own: step 3 refines every pose);
/// 3. all intrinsics of `M` (started by [`ProjectionModel::from_pinhole`](crate::camera::ProjectionModel::from_pinhole))
///    and all poses are refined jointly on `½ Σ ‖π(T_cb X; θ) − uv‖²` with
///    [`solvers::solve`];
/// 4. `σ̂² = Σr²/(m − n)` and `std(θ_i) = √(σ̂² [(JᵀJ)⁻¹]_ii)` from [`Covariance`] (dense SVD;
///    this is what OpenCV's `calibrateCameraExtended` reports).
pub fn calibrate<M: CalibrationModel>(
    corners: &CornerFile,
    options: &CalibrationOptions,
) -> Result<CalibrationResult, CalibrationError> {
    let start_all = Instant::now();
    options.validate()?;
    let board = corners.board;
    let views: Vec<ViewData> = corners
        .views
        .iter()
        .filter(|v| v.corners.len() >= options.min_corners_per_view)
        .map(|v| ViewData {
            view: v.view,
            ids: v.corners.iter().map(|c| c.id).collect(),
            points: v.corners.iter().map(|c| board.point(c.id)).collect(),
            pixels: v.corners.iter().map(|c| c.uv).collect(),
        })
        .collect();
    if views.is_empty() {
        return Err(CalibrationError::NotEnoughData(format!(
            "no view with at least {} corners",
            options.min_corners_per_view
        )));
    }
    // 1. Homographies and Zhang's intrinsics.
    let mut homographies = Vec::with_capacity(views.len());
    for v in &views {
        let pairs: Vec<PointPair> = v
            .points
            .iter()
            .zip(&v.pixels)
            .map(|(p, uv)| (Vector2::new(p.x, p.y), *uv))
            .collect();
        homographies.push(homography_dlt(&pairs)?);
    }
    let k = zhang_intrinsics(&homographies, corners.image_size)?;
    // 2. Per-view poses.
    let mut poses = Vec::with_capacity(views.len());
    for v in &views {
        let observations: Vec<PointObservation> = v
            .points
            .iter()
            .zip(&v.pixels)
            .map(|(x, p)| (*x, normalize_pixel(k, p.x, p.y)))
            .collect();
        // The homography decomposition only: the joint refinement below moves every pose
        // anyway, and a per-view LM to 1e-14 cost first was a fifth of the whole calibration
        // (measured 21 M of 146 M instructions at OpenCV's stopping rule, same result to 1e-10).
        let pnp_options = PlanarPnPOptions {
            refine: false,
            ..PlanarPnPOptions::default()
        };
        let pose = planar_pnp(&observations, &pnp_options)?.pose;
        poses.push(pose);
    }
    // 3. Joint refinement.
    let camera0 = M::from_pinhole(k.0, k.1, k.2, k.3, corners.image_size);
    let mut problem = Problem::new();
    let intrinsics = problem.add_parameter_block(camera0.intrinsics());
    let mut pose_blocks: Vec<ParameterBlockId> = Vec::with_capacity(views.len());
    for (v, pose) in views.iter().zip(&poses) {
        let w = log_so3(&pose.rotation);
        let t = pose.translation;
        let block = problem.add_parameter_block(&[w.x, w.y, w.z, t.x, t.y, t.z]);
        pose_blocks.push(block);
        for (p, uv) in v.points.iter().zip(&v.pixels) {
            problem
                .add_residual_block_arc(M::reprojection_cost(*p, *uv), None, &[intrinsics, block])
                .map_err(|e| CalibrationError::Solver(e.to_string()))?;
        }
    }
    let num_obs: usize = views.iter().map(|v| v.points.len()).sum();
    let initial_cost = problem
        .evaluate(&Default::default())
        .map_err(|e| CalibrationError::Solver(e.to_string()))?
        .cost;
    let solver_options = Options {
        linear_solver: options.linear_solver,
        max_iterations: options.max_iterations,
        function_tolerance: options.function_tolerance,
        parameter_tolerance: options.parameter_tolerance,
        gradient_tolerance: options.gradient_tolerance,
        num_threads: 1,
        ..Options::default()
    };
    let t0 = Instant::now();
    let summary = solvers::solve(&mut problem, &solver_options)
        .map_err(|e| CalibrationError::Solver(e.to_string()))?;
    let solve_time_s = t0.elapsed().as_secs_f64();

    // Residuals per view.
    let theta = problem
        .parameter_values(intrinsics)
        .map_err(|e| CalibrationError::Solver(e.to_string()))?
        .to_vec();
    let camera = M::from_intrinsics(&theta, corners.image_size)?;
    let mut total = 0.0;
    let mut view_results = Vec::with_capacity(views.len());
    for (v, block) in views.iter().zip(&pose_blocks) {
        let x = problem
            .parameter_values(*block)
            .map_err(|e| CalibrationError::Solver(e.to_string()))?;
        let pose = Se3::new(
            exp_so3(&Vector3::new(x[0], x[1], x[2])),
            Vector3::new(x[3], x[4], x[5]),
        );
        let mut residuals = Vec::with_capacity(v.points.len());
        let mut sum = 0.0;
        for ((id, p), uv) in v.ids.iter().zip(&v.points).zip(&v.pixels) {
            let q = pose.act(p);
            let r = match M::project_generic(camera.intrinsics(), &[q.x, q.y, q.z]) {
                Some([u, w]) => Vector2::new(u - uv.x, w - uv.y),
                None => Vector2::new(f64::INFINITY, f64::INFINITY),
            };
            sum += r.norm_squared();
            residuals.push((*id, r));
        }
        total += sum;
        view_results.push(ViewResult {
            view: v.view,
            camera_from_board: pose,
            residuals,
            rms_px: (sum / v.points.len() as f64).sqrt(),
        });
    }
    let m = 2 * num_obs;
    let n = M::NUM_INTRINSICS + 6 * views.len();
    let residual_variance = if m > n {
        total / (m - n) as f64
    } else {
        f64::NAN
    };
    // 4. Standard deviations.
    let mut covariance_note = None;
    let std_devs = if options.covariance {
        if m <= n {
            return Err(CalibrationError::NotEnoughData(format!(
                "{m} residuals for {n} parameters"
            )));
        }
        match Covariance::compute(
            &problem,
            &[(intrinsics, intrinsics)],
            &CovarianceOptions {
                algorithm: CovarianceAlgorithm::DenseSvd,
                ..CovarianceOptions::default()
            },
        ) {
            Ok(cov) => {
                let c = cov.block(intrinsics, intrinsics).ok_or_else(|| {
                    CalibrationError::Covariance("intrinsics block missing".into())
                })?;
                (0..M::NUM_INTRINSICS)
                    .map(|i| (c[(i, i)] * residual_variance).sqrt())
                    .collect()
            }
            // Unobservable intrinsics (e.g. MEI's ξ on a narrow field of view): the estimate
            // stands, its uncertainty is unbounded.
            Err(e) => {
                covariance_note = Some(e.to_string());
                vec![f64::INFINITY; M::NUM_INTRINSICS]
            }
        }
    } else {
        Vec::new()
    };
    Ok(CalibrationResult {
        model: camera.model_name(),
        intrinsic_names: camera.intrinsic_names().to_vec(),
        intrinsics: theta,
        std_devs,
        views: view_results,
        rms_px: (total / num_obs as f64).sqrt(),
        initial_rms_px: (2.0 * initial_cost / num_obs as f64).sqrt(),
        residual_variance,
        covariance_note,
        num_observations: num_obs,
        iterations: summary.num_iterations(),
        termination: summary.message.clone(),
        solve_time_s,
        total_time_s: start_all.elapsed().as_secs_f64(),
    })
}
