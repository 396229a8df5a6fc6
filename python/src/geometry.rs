//! Geometry solvers (`vins::geometry`) and trajectory evaluation (`vins::eval`).
//!
//! Poses are `[p, q_xyzw]` arrays; bearings / normalised image points are `n × 3` arrays
//! (`[x, y, 1]` or unit vectors). Frames as in `vins::geometry`: PnP returns `T_cw`
//! (world → camera), two-view poses are `T_21` (camera 1 → camera 2).

use factorgraph::lie::Se3;
use factorgraph::value::BlockValue;
use nalgebra::{Matrix3, Vector3};
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use vins::eval::evaluation::{evaluate, EvaluationOptions};
use vins::eval::trajectory::Trajectory;
use vins::geometry::ransac::{ransac, RansacOptions};
use vins::geometry::{
    self as geo, CheiralityOptions, EssentialEstimator, IcpOptions, PnPEstimator,
};

use crate::convert::{err, matrix_f64, merge_kwargs, np1, np_mat, rows3, to_py, vec_f64};
use crate::FactorGraphError;

fn pose_array<'py>(py: Python<'py>, pose: &Se3) -> Bound<'py, PyArray1<f64>> {
    np1(py, pose.to_storage().to_vec())
}

fn read_pose(obj: &Bound<'_, PyAny>) -> PyResult<Se3> {
    Se3::read(&vec_f64(obj)?).map_err(err)
}

fn matrix3(obj: &Bound<'_, PyAny>) -> PyResult<Matrix3<f64>> {
    let (r, c, v) = matrix_f64(obj)?;
    if (r, c) != (3, 3) {
        return Err(FactorGraphError::new_err(format!(
            "expected a 3 × 3 matrix, got {r} × {c}"
        )));
    }
    Ok(Matrix3::from_row_slice(&v))
}

/// Correspondences `(x1[i], x2[i])` of two `n × 3` arrays.
fn pairs3(
    x1: &Bound<'_, PyAny>,
    x2: &Bound<'_, PyAny>,
) -> PyResult<Vec<(Vector3<f64>, Vector3<f64>)>> {
    zip_rows3(x1, "x1", x2, "x2")
}

/// Correspondences `(a[i], b[i])` of two `n × 3` arrays named `name_a`, `name_b` (in the
/// error of a length mismatch).
fn zip_rows3(
    a: &Bound<'_, PyAny>,
    name_a: &str,
    b: &Bound<'_, PyAny>,
    name_b: &str,
) -> PyResult<Vec<(Vector3<f64>, Vector3<f64>)>> {
    let (a, b) = (rows3(a, name_a)?, rows3(b, name_b)?);
    if a.len() != b.len() {
        return Err(FactorGraphError::new_err(format!(
            "{name_a} and {name_b} differ in length: {} vs {}",
            a.len(),
            b.len()
        )));
    }
    Ok(a.into_iter().zip(b).collect())
}

fn ransac_options(
    threshold: f64,
    confidence: f64,
    max_iterations: usize,
    seed: u64,
) -> RansacOptions {
    RansacOptions {
        threshold: vins::geometry::InlierThreshold::Residual(threshold),
        confidence,
        max_iterations,
        seed,
        ..Default::default()
    }
}

/// Essential matrices `E` (`x2ᵀ E x1 = 0`) from 5 correspondences (Nistér / Stewénius).
#[pyfunction]
fn essential_five_point<'py>(
    py: Python<'py>,
    x1: &Bound<'py, PyAny>,
    x2: &Bound<'py, PyAny>,
) -> PyResult<Vec<Bound<'py, PyArray2<f64>>>> {
    let es = geo::essential_five_point(&pairs3(x1, x2)?).map_err(err)?;
    es.iter().map(|e| np_mat(py, e)).collect()
}

/// The normalised 8-point essential matrix.
#[pyfunction]
fn essential_8point<'py>(
    py: Python<'py>,
    x1: &Bound<'py, PyAny>,
    x2: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let e = geo::essential_8point(&pairs3(x1, x2)?).map_err(err)?;
    np_mat(py, &e)
}

/// RANSAC over the 5-point solver with Sampson distance `threshold` (normalised units, e.g.
/// `1/f` for one pixel): dict `E`, `inliers` (bool array), `num_inliers`, `iterations`.
#[pyfunction]
#[pyo3(signature = (x1, x2, threshold, confidence = 0.99, max_iterations = 10_000, seed = 0))]
fn essential_ransac<'py>(
    py: Python<'py>,
    x1: &Bound<'py, PyAny>,
    x2: &Bound<'py, PyAny>,
    threshold: f64,
    confidence: f64,
    max_iterations: usize,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let data = pairs3(x1, x2)?;
    let opts = ransac_options(threshold, confidence, max_iterations, seed);
    let r = py
        .detach(|| ransac(&EssentialEstimator, &data, &opts))
        .map_err(err)?;
    let d = PyDict::new(py);
    d.set_item("E", np_mat(py, &r.model.essential)?)?;
    d.set_item("inliers", numpy::IntoPyArray::into_pyarray(r.inliers, py))?;
    d.set_item("num_inliers", r.num_inliers)?;
    d.set_item("iterations", r.iterations)?;
    Ok(d)
}

/// RANSAC for a pixel-space two-view model on `n × 2` correspondences: `model`
/// `"fundamental"` (7/8-point, Sampson distance) or `"homography"` (4-point DLT, transfer
/// error, Huber refit at `threshold`); dict `model` (3 × 3), `inliers`, `num_inliers`,
/// `iterations`.
#[pyfunction]
#[pyo3(signature = (model, x1, x2, threshold, confidence = 0.99, max_iterations = 10_000, seed = 0))]
#[allow(clippy::too_many_arguments)]
fn two_view_ransac<'py>(
    py: Python<'py>,
    model: &str,
    x1: &Bound<'py, PyAny>,
    x2: &Bound<'py, PyAny>,
    threshold: f64,
    confidence: f64,
    max_iterations: usize,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    use crate::convert::rows2;
    let (a, b) = (rows2(x1, "x1")?, rows2(x2, "x2")?);
    if a.len() != b.len() {
        return Err(FactorGraphError::new_err(format!(
            "x1 and x2 differ in length: {} vs {}",
            a.len(),
            b.len()
        )));
    }
    let data: Vec<geo::PointPair> = a.into_iter().zip(b).collect();
    let opts = ransac_options(threshold, confidence, max_iterations, seed);
    let r = match model {
        "fundamental" => py.detach(|| ransac(&geo::FundamentalEstimator, &data, &opts)),
        "homography" => {
            let est = geo::HomographyEstimator {
                huber_scale: threshold,
            };
            py.detach(|| ransac(&est, &data, &opts))
        }
        _ => {
            return Err(FactorGraphError::new_err(format!(
                "unknown model `{model}`; expected `fundamental` or `homography`"
            )))
        }
    }
    .map_err(err)?;
    let d = PyDict::new(py);
    d.set_item("model", np_mat(py, &r.model)?)?;
    d.set_item("inliers", numpy::IntoPyArray::into_pyarray(r.inliers, py))?;
    d.set_item("num_inliers", r.num_inliers)?;
    d.set_item("iterations", r.iterations)?;
    Ok(d)
}

/// The relative pose `T_21` of an essential matrix by cheirality: dict `pose`,
/// `num_in_front`, `in_front`, `median_parallax_deg`.
#[pyfunction]
fn recover_pose<'py>(
    py: Python<'py>,
    e: &Bound<'py, PyAny>,
    x1: &Bound<'py, PyAny>,
    x2: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyDict>> {
    let r = geo::recover_pose(
        &matrix3(e)?,
        &pairs3(x1, x2)?,
        &CheiralityOptions::default(),
    )
    .map_err(err)?;
    let d = PyDict::new(py);
    d.set_item("pose", pose_array(py, &r.pose))?;
    d.set_item("num_in_front", r.num_in_front)?;
    d.set_item("in_front", numpy::IntoPyArray::into_pyarray(r.in_front, py))?;
    d.set_item("median_parallax_deg", r.median_parallax_deg)?;
    Ok(d)
}

/// P3P: up to four poses `T_cw` from 3 world points and their bearings.
#[pyfunction]
fn p3p<'py>(
    py: Python<'py>,
    points_w: &Bound<'py, PyAny>,
    bearings: &Bound<'py, PyAny>,
) -> PyResult<Vec<Bound<'py, PyArray1<f64>>>> {
    let poses = geo::p3p(&zip_rows3(points_w, "points_w", bearings, "bearings")?).map_err(err)?;
    Ok(poses.iter().map(|p| pose_array(py, p)).collect())
}

/// EPnP: the pose `T_cw` from `n ≥ 4` world points and their normalised observations.
#[pyfunction]
fn epnp<'py>(
    py: Python<'py>,
    points_w: &Bound<'py, PyAny>,
    observations: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let p = geo::epnp(&zip_rows3(
        points_w,
        "points_w",
        observations,
        "observations",
    )?)
    .map_err(err)?;
    Ok(pose_array(py, &p))
}

/// RANSAC PnP (P3P samples, LM refit on the inliers), reprojection `threshold` on the
/// normalised image plane: dict `pose` (`T_cw`), `inliers`, `num_inliers`, `iterations`.
#[pyfunction]
#[pyo3(signature = (points_w, observations, threshold, confidence = 0.99, max_iterations = 10_000, seed = 0))]
fn pnp_ransac<'py>(
    py: Python<'py>,
    points_w: &Bound<'py, PyAny>,
    observations: &Bound<'py, PyAny>,
    threshold: f64,
    confidence: f64,
    max_iterations: usize,
    seed: u64,
) -> PyResult<Bound<'py, PyDict>> {
    let data = zip_rows3(points_w, "points_w", observations, "observations")?;
    let opts = ransac_options(threshold, confidence, max_iterations, seed);
    let est = PnPEstimator::default();
    let r = py.detach(|| ransac(&est, &data, &opts)).map_err(err)?;
    let d = PyDict::new(py);
    d.set_item("pose", pose_array(py, &r.model))?;
    d.set_item("inliers", numpy::IntoPyArray::into_pyarray(r.inliers, py))?;
    d.set_item("num_inliers", r.num_inliers)?;
    d.set_item("iterations", r.iterations)?;
    Ok(d)
}

/// Linear (DLT) triangulation of one point seen from `poses` (`T_cw`, `[p, q_xyzw]` each)
/// with observations `n × 3`.
#[pyfunction]
fn triangulate<'py>(
    py: Python<'py>,
    poses: Vec<Bound<'py, PyAny>>,
    observations: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let poses: Vec<Se3> = poses.iter().map(read_pose).collect::<PyResult<_>>()?;
    let x = geo::triangulation::triangulate_dlt(&poses, &rows3(observations, "observations")?)
        .map_err(err)?;
    Ok(np1(py, x.as_slice().to_vec()))
}

fn sim3_dict<'py>(py: Python<'py>, s: &factorgraph::lie::Sim3) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let q = s.rotation;
    d.set_item("rotation", np1(py, vec![q.i, q.j, q.k, q.w]))?;
    d.set_item("rotation_matrix", np_mat(py, &s.rotation_matrix())?)?;
    d.set_item("translation", np1(py, s.translation.as_slice().to_vec()))?;
    d.set_item("scale", s.scale)?;
    Ok(d)
}

/// Kabsch / Umeyama: the rigid (or with `with_scale` similarity) transform `dst ≈ s R src + t`
/// of two `n × 3` point sets; dict `rotation` (`q_xyzw`), `rotation_matrix`, `translation`,
/// `scale`.
#[pyfunction]
#[pyo3(signature = (src, dst, with_scale = false))]
fn umeyama<'py>(
    py: Python<'py>,
    src: &Bound<'py, PyAny>,
    dst: &Bound<'py, PyAny>,
    with_scale: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let s = geo::umeyama(&rows3(src, "src")?, &rows3(dst, "dst")?, with_scale).map_err(err)?;
    sim3_dict(py, &s)
}

/// Point-to-point ICP of `source` onto `target` (`n × 3`, k-d tree correspondences) from
/// `initial` (`[p, q_xyzw]`, default identity): dict `transform`, `iterations`, `rms`,
/// `converged`, `num_correspondences`.
#[pyfunction]
#[pyo3(signature = (source, target, initial = None, max_iterations = 100, max_correspondence_distance = f64::INFINITY))]
fn icp<'py>(
    py: Python<'py>,
    source: &Bound<'py, PyAny>,
    target: &Bound<'py, PyAny>,
    initial: Option<&Bound<'py, PyAny>>,
    max_iterations: usize,
    max_correspondence_distance: f64,
) -> PyResult<Bound<'py, PyDict>> {
    let init = match initial {
        Some(p) => read_pose(p)?,
        None => Se3::identity(),
    };
    let opts = IcpOptions {
        max_iterations,
        max_correspondence_distance,
        ..Default::default()
    };
    let (s, t) = (rows3(source, "source")?, rows3(target, "target")?);
    let r = py
        .detach(|| geo::icp_point_to_point(&s, &t, &init, &opts))
        .map_err(err)?;
    let d = PyDict::new(py);
    d.set_item("transform", pose_array(py, &r.transform))?;
    d.set_item("iterations", r.iterations)?;
    d.set_item("rms", r.rms)?;
    d.set_item("converged", r.converged)?;
    d.set_item("num_correspondences", r.num_correspondences)?;
    Ok(d)
}

fn trajectory(times: &Bound<'_, PyAny>, poses: &Bound<'_, PyAny>) -> PyResult<Trajectory> {
    let t = vec_f64(times)?;
    let (rows, cols, v) = matrix_f64(poses)?;
    if cols != 7 {
        return Err(FactorGraphError::new_err(format!(
            "poses: expected an n × 7 array of [p, q_xyzw], got {rows} × {cols}"
        )));
    }
    let poses: Vec<Se3> = v
        .chunks_exact(7)
        .map(Se3::read)
        .collect::<Result<_, _>>()
        .map_err(err)?;
    Trajectory::new(t, poses).map_err(err)
}

/// Evaluates an estimated trajectory against a reference (`times` (s), `poses` `n × 7`
/// `T_wb` as `[p, q_xyzw]`): association by time, alignment (default SE(3)), ATE and RPE.
/// Keywords override `EvaluationOptions` (`alignment={"method": "Sim3"}`,
/// `rpe={"delta": 10}`, …). Returns a dict with `ate` and `rpe` statistics (`rmse`, `mean`,
/// `median`, …; metres and degrees), `alignment` (`transform`, `scale`), `num_matches`,
/// `path_length_m`, `duration_s`.
#[pyfunction]
#[pyo3(signature = (reference_times, reference_poses, estimate_times, estimate_poses, **options))]
fn evaluate_trajectory<'py>(
    py: Python<'py>,
    reference_times: &Bound<'py, PyAny>,
    reference_poses: &Bound<'py, PyAny>,
    estimate_times: &Bound<'py, PyAny>,
    estimate_poses: &Bound<'py, PyAny>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    let opts: EvaluationOptions = merge_kwargs(py, &EvaluationOptions::default(), options)?;
    let reference = trajectory(reference_times, reference_poses)?;
    let estimate = trajectory(estimate_times, estimate_poses)?;
    let e = py
        .detach(|| evaluate(&reference, &estimate, &opts))
        .map_err(err)?;
    let d = PyDict::new(py);
    let ate = PyDict::new(py);
    ate.set_item("translation", to_py(py, &e.ate.translation)?)?;
    ate.set_item("rotation", to_py(py, &e.ate.rotation)?)?;
    ate.set_item("translation_m", np1(py, e.ate.translation_m.clone()))?;
    ate.set_item("rotation_deg", np1(py, e.ate.rotation_deg.clone()))?;
    d.set_item("ate", ate)?;
    if let Some(rpe) = &e.rpe {
        let r = PyDict::new(py);
        r.set_item("translation", to_py(py, &rpe.translation)?)?;
        r.set_item("rotation", to_py(py, &rpe.rotation)?)?;
        d.set_item("rpe", r)?;
    } else {
        d.set_item("rpe", py.None())?;
    }
    let a = PyDict::new(py);
    a.set_item("transform", pose_array(py, &e.alignment.transform))?;
    a.set_item("scale", e.alignment.scale)?;
    a.set_item("poses_used", e.alignment.poses_used)?;
    d.set_item("alignment", a)?;
    d.set_item("num_matches", e.aligned_estimate.len())?;
    d.set_item("path_length_m", e.path_length_m)?;
    d.set_item("duration_s", e.duration_s)?;
    Ok(d)
}

/// The essential matrix `[t]× R` of a relative pose `T_21`.
#[pyfunction]
fn essential_from_pose<'py>(
    py: Python<'py>,
    pose: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    np_mat(py, &geo::essential_from_pose(&read_pose(pose)?))
}

/// Calibrates a camera from a corner file (`vins::calibration` text format: image size, board,
/// per-view corners) with `model` `"PinholeRadtan"` (default), `"KannalaBrandt"` or `"Mei"`;
/// keywords override `CalibrationOptions`. Returns a dict with `model`, `intrinsic_names`,
/// `intrinsics`, `std_devs`, `rms_px`, `initial_rms_px`, `num_observations`, `iterations`,
/// `termination`, `views` (per view `view`, `camera_from_board` and `rms_px`).
#[pyfunction]
#[pyo3(signature = (corner_file, model = "PinholeRadtan", **options))]
fn calibrate_camera<'py>(
    py: Python<'py>,
    corner_file: std::path::PathBuf,
    model: &str,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    use vins::calibration::{calibrate_kind, CalibrationModelKind, CalibrationOptions, CornerFile};
    let corners = CornerFile::read(&corner_file).map_err(err)?;
    let kind: CalibrationModelKind =
        serde_json::from_value(serde_json::Value::String(crate::convert::camel_case(model)))
            .map_err(|e| FactorGraphError::new_err(format!("unknown model `{model}`: {e}")))?;
    let opts: CalibrationOptions = merge_kwargs(py, &CalibrationOptions::default(), options)?;
    let r = py
        .detach(|| calibrate_kind(kind, &corners, &opts))
        .map_err(err)?;
    let d = PyDict::new(py);
    d.set_item("model", r.model)?;
    d.set_item("intrinsic_names", r.intrinsic_names.clone())?;
    d.set_item("intrinsics", np1(py, r.intrinsics.clone()))?;
    d.set_item("std_devs", np1(py, r.std_devs.clone()))?;
    d.set_item("rms_px", r.rms_px)?;
    d.set_item("initial_rms_px", r.initial_rms_px)?;
    d.set_item("residual_variance", r.residual_variance)?;
    d.set_item("covariance_note", r.covariance_note.clone())?;
    d.set_item("num_observations", r.num_observations)?;
    d.set_item("iterations", r.iterations)?;
    d.set_item("termination", r.termination.clone())?;
    d.set_item("solve_time_s", r.solve_time_s)?;
    let views = pyo3::types::PyList::empty(py);
    for v in &r.views {
        let vd = PyDict::new(py);
        vd.set_item("view", v.view)?;
        vd.set_item("camera_from_board", pose_array(py, &v.camera_from_board))?;
        vd.set_item("rms_px", v.rms_px)?;
        views.append(vd)?;
    }
    d.set_item("views", views)?;
    Ok(d)
}

/// Registers the functions of this module.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let _ = Vector3::<f64>::zeros;
    m.add_function(wrap_pyfunction!(essential_five_point, m)?)?;
    m.add_function(wrap_pyfunction!(essential_8point, m)?)?;
    m.add_function(wrap_pyfunction!(essential_ransac, m)?)?;
    m.add_function(wrap_pyfunction!(essential_from_pose, m)?)?;
    m.add_function(wrap_pyfunction!(recover_pose, m)?)?;
    m.add_function(wrap_pyfunction!(two_view_ransac, m)?)?;
    m.add_function(wrap_pyfunction!(p3p, m)?)?;
    m.add_function(wrap_pyfunction!(epnp, m)?)?;
    m.add_function(wrap_pyfunction!(pnp_ransac, m)?)?;
    m.add_function(wrap_pyfunction!(triangulate, m)?)?;
    m.add_function(wrap_pyfunction!(umeyama, m)?)?;
    m.add_function(wrap_pyfunction!(icp, m)?)?;
    m.add_function(wrap_pyfunction!(evaluate_trajectory, m)?)?;
    m.add_function(wrap_pyfunction!(calibrate_camera, m)?)?;
    Ok(())
}
