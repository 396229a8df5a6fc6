//! Cost functions: the built-in factors, Python residuals, and the gradient checker.

use std::sync::Arc;

use factorgraph::lie::Se3;
use factorgraph::testing::check_cost_function_jacobians;
use factorgraph::value::BlockValue;
use factorgraph::{CostFunction, Jacobians, Manifold, NumericDiffCostFunction, NumericDiffMethod};
use factors::bal::SnavelyReprojection;
use factors::imu::{
    ImuBias, ImuFactor, ImuPreintegration, ImuSample, ImuState, PreintegrationParams, Timestamp,
};
use factors::pose_graph::{
    EuclideanPrior, FourDofEdge, PosePrior2, PosePrior3, RelativePose2Edge, RelativePose3Edge,
};
use factors::vision::{
    PinholeCamera, PinholeFactor, PinholeLandmarkFactor, UnitSphereFactor, UnitSphereTdFactor,
};
use nalgebra::{Vector2, Vector3};
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};

use crate::convert::{
    array_f64, err, matrix_f64, merge_kwargs, np1, np2, np_mat, record_callback_error, to_py,
    vec_f64,
};
use crate::manifold::{se2_retraction, se3_retraction, PyManifold};
use crate::FactorGraphError;

/// A residual `r(x₁, …, x_k)` with its Jacobians: a built-in factor or a Python callable.
#[pyclass(name = "CostFunction", module = "factorgraph", frozen)]
pub(crate) struct PyCostFunction {
    pub inner: Arc<dyn CostFunction>,
    pub name: String,
}

impl PyCostFunction {
    pub(crate) fn of(inner: impl CostFunction + 'static, name: &str) -> Self {
        Self {
            inner: Arc::new(inner),
            name: name.to_string(),
        }
    }
}

#[pymethods]
impl PyCostFunction {
    /// Number of residuals `m`.
    #[getter]
    fn num_residuals(&self) -> usize {
        self.inner.num_residuals()
    }

    /// Ambient size of each parameter block.
    #[getter]
    fn parameter_block_sizes(&self) -> Vec<usize> {
        self.inner.parameter_block_sizes().to_vec()
    }

    /// Tangent sizes when the Jacobians are given in the blocks' tangent spaces, else `None`.
    #[getter]
    fn tangent_sizes(&self) -> Option<Vec<usize>> {
        self.inner.tangent_sizes().map(<[usize]>::to_vec)
    }

    /// Evaluates at `parameters` (one array per block): the residuals, or with
    /// `jacobians=True` the pair `(residuals, [J_1, …, J_k])` (each `m × cols_i`, cols the
    /// tangent size if `tangent_sizes` is set, else the ambient size). Raises if the cost
    /// function cannot be evaluated there.
    #[pyo3(signature = (parameters, jacobians = false))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        parameters: Vec<Bound<'py, PyAny>>,
        jacobians: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let params = self.read_parameters(&parameters)?;
        let refs: Vec<&[f64]> = params.iter().map(Vec::as_slice).collect();
        let m = self.inner.num_residuals();
        let mut r = vec![0.0; m];
        let cols: Vec<usize> = self
            .inner
            .tangent_sizes()
            .unwrap_or(self.inner.parameter_block_sizes())
            .to_vec();
        let mut jac: Vec<Vec<f64>> = cols.iter().map(|&c| vec![0.0; m * c]).collect();
        let ok = if jacobians {
            let mut slots: Vec<Option<&mut [f64]>> =
                jac.iter_mut().map(|j| Some(j.as_mut_slice())).collect();
            self.inner.evaluate(&refs, &mut r, Some(&mut slots))
        } else {
            self.inner.evaluate(&refs, &mut r, None)
        };
        if let Some(e) = crate::convert::take_callback_error() {
            return Err(e);
        }
        if !ok {
            return Err(FactorGraphError::new_err(format!(
                "{}: cannot be evaluated at these parameters",
                self.name
            )));
        }
        let residuals = np1(py, r).into_any();
        if !jacobians {
            return Ok(residuals);
        }
        let list = PyList::empty(py);
        for (j, &c) in jac.into_iter().zip(&cols) {
            list.append(np2(py, m, c, j)?)?;
        }
        Ok(PyTuple::new(py, [residuals, list.into_any()])?.into_any())
    }

    /// Compares the Jacobians with central differences in the blocks' tangent spaces
    /// (`manifolds[i]` for block `i`, `None` = Euclidean); returns a dict with `ok`,
    /// `worst_relative_error` (per block), `evaluation_failed` and `message`.
    #[pyo3(signature = (parameters, manifolds = None, tolerance = 1e-6))]
    fn check_jacobians<'py>(
        &self,
        py: Python<'py>,
        parameters: Vec<Bound<'py, PyAny>>,
        manifolds: Option<Vec<Option<PyRef<'py, PyManifold>>>>,
        tolerance: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let params = self.read_parameters(&parameters)?;
        let refs: Vec<&[f64]> = params.iter().map(Vec::as_slice).collect();
        let manifolds = manifolds.unwrap_or_else(|| (0..params.len()).map(|_| None).collect());
        if manifolds.len() != params.len() {
            return Err(FactorGraphError::new_err(format!(
                "expected {} manifolds (or None), got {}",
                params.len(),
                manifolds.len()
            )));
        }
        let ms: Vec<Option<&dyn Manifold>> = manifolds
            .iter()
            .map(|m| m.as_ref().map(|m| &*m.inner as &dyn Manifold))
            .collect();
        let report = check_cost_function_jacobians(&*self.inner, &ms, &refs, tolerance);
        if let Some(e) = crate::convert::take_callback_error() {
            return Err(e);
        }
        let out = PyDict::new(py);
        out.set_item("ok", report.ok)?;
        out.set_item("worst_relative_error", report.worst_relative_error)?;
        out.set_item("evaluation_failed", report.evaluation_failed)?;
        out.set_item("message", report.message)?;
        Ok(out)
    }

    fn __repr__(&self) -> String {
        format!(
            "CostFunction({}, residuals {}, blocks {:?})",
            self.name,
            self.inner.num_residuals(),
            self.inner.parameter_block_sizes()
        )
    }
}

impl PyCostFunction {
    fn read_parameters(&self, parameters: &[Bound<'_, PyAny>]) -> PyResult<Vec<Vec<f64>>> {
        let sizes = self.inner.parameter_block_sizes();
        if parameters.len() != sizes.len() {
            return Err(FactorGraphError::new_err(format!(
                "{}: expected {} parameter blocks, got {}",
                self.name,
                sizes.len(),
                parameters.len()
            )));
        }
        let mut out = Vec::with_capacity(sizes.len());
        for (k, (p, &n)) in parameters.iter().zip(sizes).enumerate() {
            let v = vec_f64(p)?;
            if v.len() != n {
                return Err(FactorGraphError::new_err(format!(
                    "{}: block {k} has {} values, expected {n}",
                    self.name,
                    v.len()
                )));
            }
            out.push(v);
        }
        Ok(out)
    }
}

/// Calls a Python residual `f(x_1, …, x_k) -> r` with the GIL; an exception is recorded and
/// reported as "cannot evaluate".
fn call_residual(f: &Py<PyAny>, parameters: &[&[f64]], residuals: &mut [f64]) -> bool {
    Python::attach(|py| {
        let result = (|| -> PyResult<bool> {
            let args: Vec<Bound<'_, PyArray1<f64>>> = parameters
                .iter()
                .map(|p| PyArray1::from_slice(py, p))
                .collect();
            let r = f.bind(py).call1(PyTuple::new(py, args)?)?;
            if r.is_none() {
                return Ok(false);
            }
            let v = vec_f64(&r)?;
            if v.len() != residuals.len() {
                return Err(FactorGraphError::new_err(format!(
                    "the residual function returned {} values, expected {}",
                    v.len(),
                    residuals.len()
                )));
            }
            residuals.copy_from_slice(&v);
            Ok(true)
        })();
        result.unwrap_or_else(|e| {
            record_callback_error(e);
            false
        })
    })
}

/// A Python residual with Python Jacobians (ambient coordinates).
struct PythonAnalyticCost {
    residual: Py<PyAny>,
    jacobian: Py<PyAny>,
    num_residuals: usize,
    sizes: Vec<usize>,
}

impl CostFunction for PythonAnalyticCost {
    fn num_residuals(&self) -> usize {
        self.num_residuals
    }
    fn parameter_block_sizes(&self) -> &[usize] {
        &self.sizes
    }
    fn evaluate(
        &self,
        parameters: &[&[f64]],
        residuals: &mut [f64],
        jacobians: Option<Jacobians<'_, '_>>,
    ) -> bool {
        if !call_residual(&self.residual, parameters, residuals) {
            return false;
        }
        let Some(jacobians) = jacobians else {
            return true;
        };
        if jacobians.iter().all(Option::is_none) {
            return true;
        }
        let m = self.num_residuals;
        Python::attach(|py| {
            let result = (|| -> PyResult<bool> {
                let args: Vec<Bound<'_, PyArray1<f64>>> = parameters
                    .iter()
                    .map(|p| PyArray1::from_slice(py, p))
                    .collect();
                let js = self.jacobian.bind(py).call1(PyTuple::new(py, args)?)?;
                if js.is_none() {
                    return Ok(false);
                }
                let js: Vec<Bound<'_, PyAny>> = js.extract()?;
                if js.len() != self.sizes.len() {
                    return Err(FactorGraphError::new_err(format!(
                        "the Jacobian function returned {} matrices, expected {}",
                        js.len(),
                        self.sizes.len()
                    )));
                }
                for (k, (slot, j)) in jacobians.iter_mut().zip(&js).enumerate() {
                    let Some(slot) = slot else { continue };
                    let (rows, cols, v) = matrix_f64(j)?;
                    if rows != m || cols != self.sizes[k] {
                        return Err(FactorGraphError::new_err(format!(
                            "Jacobian {k} is {rows} × {cols}, expected {m} × {}",
                            self.sizes[k]
                        )));
                    }
                    slot.copy_from_slice(&v);
                }
                Ok(true)
            })();
            result.unwrap_or_else(|e| {
                record_callback_error(e);
                false
            })
        })
    }
}

/// A residual written in Python.
///
/// `residual(x_1, …, x_k)` receives one NumPy array per block (ambient coordinates) and
/// returns the `num_residuals` residuals (or `None`: cannot evaluate here). With `jacobian`,
/// `jacobian(x_1, …, x_k)` returns one `num_residuals × size_i` matrix per block (ambient
/// coordinates; the solver chains them through the blocks' manifolds); without it the
/// Jacobians are central (or `method="forward"`) differences, `2·Σ size_i` extra calls.
///
/// Cost: every call crosses into the interpreter and takes the GIL (a few µs plus the
/// callable's own time), and the solver's threads serialise on the GIL; use the built-in
/// factors for large problems.
#[pyfunction]
#[pyo3(signature = (residual, num_residuals, parameter_sizes, jacobian = None, method = "central", relative_step_size = 1e-6))]
pub(crate) fn python_cost_function(
    residual: Py<PyAny>,
    num_residuals: usize,
    parameter_sizes: Vec<usize>,
    jacobian: Option<Py<PyAny>>,
    method: &str,
    relative_step_size: f64,
) -> PyResult<PyCostFunction> {
    if let Some(jacobian) = jacobian {
        return Ok(PyCostFunction::of(
            PythonAnalyticCost {
                residual,
                jacobian,
                num_residuals,
                sizes: parameter_sizes,
            },
            "python(analytic)",
        ));
    }
    let method = match method {
        "central" => NumericDiffMethod::Central,
        "forward" => NumericDiffMethod::Forward,
        _ => {
            return Err(FactorGraphError::new_err(format!(
                "unknown method `{method}`; expected `central` or `forward`"
            )))
        }
    };
    let cost = NumericDiffCostFunction::from_fn(
        num_residuals,
        parameter_sizes,
        method,
        move |p: &[&[f64]], r: &mut [f64]| call_residual(&residual, p, r),
    )
    .with_relative_step_size(relative_step_size);
    Ok(PyCostFunction::of(cost, "python(numeric)"))
}

/// The BAL / Snavely reprojection residual of pixel `observed` (blocks: camera (9) =
/// `[ω, t, f, k1, k2]`, point (3)).
#[pyfunction]
pub(crate) fn snavely_reprojection(observed: &Bound<'_, PyAny>) -> PyResult<PyCostFunction> {
    let xy = array_f64::<2>(observed, "observed")?;
    Ok(PyCostFunction::of(
        SnavelyReprojection::new(xy),
        "snavely_reprojection",
    ))
}

/// The one conversion of a pose measurement `[p, q_xyzw]` for the SE(3) constructors (the
/// single place to change if they take a typed `Se3`).
fn se3_measurement(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Se3> {
    let stored = array_f64::<7>(obj, what)?;
    <Se3 as BlockValue>::read(&stored).map_err(err)
}

/// The relative SE(3) pose edge `T_a⁻¹ T_b ⊖ T_ab` weighted by the 6 × 6 `information`
/// (g2o's order: translation, rotation). Blocks: pose a (7), pose b (7), `[p, q_xyzw]`.
#[pyfunction]
#[pyo3(signature = (measurement, information, retraction = "group"))]
pub(crate) fn relative_pose3_edge(
    measurement: &Bound<'_, PyAny>,
    information: &Bound<'_, PyAny>,
    retraction: &str,
) -> PyResult<PyCostFunction> {
    let m = se3_measurement(measurement, "measurement")?;
    let (_, _, info) = matrix_f64(information)?;
    let e =
        RelativePose3Edge::with_retraction(&m, &info, se3_retraction(retraction)?).map_err(err)?;
    Ok(PyCostFunction::of(e, "relative_pose3_edge"))
}

/// The relative SE(2) pose edge weighted by the 3 × 3 `information`. Blocks: `[x, y, θ]` × 2.
#[pyfunction]
#[pyo3(signature = (measurement, information, retraction = "group"))]
pub(crate) fn relative_pose2_edge(
    measurement: &Bound<'_, PyAny>,
    information: &Bound<'_, PyAny>,
    retraction: &str,
) -> PyResult<PyCostFunction> {
    let m = array_f64::<3>(measurement, "measurement")?;
    let (_, _, info) = matrix_f64(information)?;
    let e =
        RelativePose2Edge::with_retraction(&m, &info, se2_retraction(retraction)?).map_err(err)?;
    Ok(PyCostFunction::of(e, "relative_pose2_edge"))
}

/// A prior on an SE(3) pose `[p, q_xyzw]` with 6 × 6 `information`.
#[pyfunction]
#[pyo3(signature = (pose, information, retraction = "group"))]
pub(crate) fn pose_prior3(
    pose: &Bound<'_, PyAny>,
    information: &Bound<'_, PyAny>,
    retraction: &str,
) -> PyResult<PyCostFunction> {
    let p = se3_measurement(pose, "pose")?;
    let (_, _, info) = matrix_f64(information)?;
    let e = PosePrior3::new(&p, &info, se3_retraction(retraction)?).map_err(err)?;
    Ok(PyCostFunction::of(e, "pose_prior3"))
}

/// A prior on an SE(2) pose `[x, y, θ]` with 3 × 3 `information`.
#[pyfunction]
#[pyo3(signature = (pose, information, retraction = "group"))]
pub(crate) fn pose_prior2(
    pose: &Bound<'_, PyAny>,
    information: &Bound<'_, PyAny>,
    retraction: &str,
) -> PyResult<PyCostFunction> {
    let p = array_f64::<3>(pose, "pose")?;
    let (_, _, info) = matrix_f64(information)?;
    let e = PosePrior2::new(&p, &info, se2_retraction(retraction)?).map_err(err)?;
    Ok(PyCostFunction::of(e, "pose_prior2"))
}

/// A Gaussian prior `‖x − mean‖²_information` on a Euclidean block.
#[pyfunction]
pub(crate) fn euclidean_prior(
    mean: &Bound<'_, PyAny>,
    information: &Bound<'_, PyAny>,
) -> PyResult<PyCostFunction> {
    let m = vec_f64(mean)?;
    let (_, _, info) = matrix_f64(information)?;
    let e = EuclideanPrior::new(&m, &info).map_err(err)?;
    Ok(PyCostFunction::of(e, "euclidean_prior"))
}

/// VINS-Mono's 4-DOF (x, y, z, yaw) pose-graph edge; `kind` `"odometry"` or `"loop_closure"`;
/// `weights` = `[w_x, w_y, w_z, w_yaw]`. Blocks: pose i, pose j, each `[x, y, z, ψ]` (Euclidean).
#[pyfunction]
#[pyo3(signature = (p_ij, yaw_ij, roll_i, pitch_i, weights = [1.0, 1.0, 1.0, 1.0], kind = "odometry"))]
pub(crate) fn four_dof_edge(
    p_ij: [f64; 3],
    yaw_ij: f64,
    roll_i: f64,
    pitch_i: f64,
    weights: [f64; 4],
    kind: &str,
) -> PyResult<PyCostFunction> {
    let e = match kind {
        "odometry" => FourDofEdge::odometry(p_ij, yaw_ij, roll_i, pitch_i, weights),
        "loop_closure" => FourDofEdge::loop_closure(p_ij, yaw_ij, roll_i, pitch_i, weights),
        _ => {
            return Err(FactorGraphError::new_err(format!(
                "unknown kind `{kind}`; expected `odometry` or `loop_closure`"
            )))
        }
    }
    .map_err(err)?;
    Ok(PyCostFunction::of(e, "four_dof_edge"))
}

/// The unit-sphere reprojection factor (VINS-Mono): blocks pose i (7), pose j (7),
/// extrinsic `T_bc` (7), inverse depth (1); tangent sizes `[6, 6, 6, 1]`.
#[pyfunction]
pub(crate) fn unit_sphere_factor(
    ray_i: [f64; 3],
    ray_j: [f64; 3],
    sqrt_information: f64,
) -> PyCostFunction {
    PyCostFunction::of(
        UnitSphereFactor::new(Vector3::from(ray_i), Vector3::from(ray_j), sqrt_information),
        "unit_sphere_factor",
    )
}

/// `unit_sphere_factor` with the camera-IMU time offset `t_d` as a fifth block (1).
#[pyfunction]
pub(crate) fn unit_sphere_td_factor(
    ray_i: [f64; 3],
    ray_j: [f64; 3],
    velocity_i: [f64; 3],
    velocity_j: [f64; 3],
    td_i: f64,
    td_j: f64,
    sqrt_information: f64,
) -> PyCostFunction {
    PyCostFunction::of(
        UnitSphereTdFactor::new(
            Vector3::from(ray_i),
            Vector3::from(ray_j),
            Vector3::from(velocity_i),
            Vector3::from(velocity_j),
            td_i,
            td_j,
            sqrt_information,
        ),
        "unit_sphere_td_factor",
    )
}

/// The pixel reprojection factor of an inverse-depth feature; `camera` = `(fx, fy, cx, cy)`.
/// Blocks as `unit_sphere_factor`.
#[pyfunction]
pub(crate) fn pinhole_factor(
    camera: [f64; 4],
    uv_i: [f64; 2],
    uv_j: [f64; 2],
    pixel_sigma: f64,
) -> PyCostFunction {
    let c = PinholeCamera::new(camera[0], camera[1], camera[2], camera[3]);
    PyCostFunction::of(
        PinholeFactor::new(c, Vector2::from(uv_i), Vector2::from(uv_j), pixel_sigma),
        "pinhole_factor",
    )
}

/// The pixel reprojection factor of a 3-D landmark: blocks pose (7), extrinsic `T_bc` (7),
/// point (3).
#[pyfunction]
pub(crate) fn pinhole_landmark_factor(
    camera: [f64; 4],
    uv: [f64; 2],
    pixel_sigma: f64,
) -> PyCostFunction {
    let c = PinholeCamera::new(camera[0], camera[1], camera[2], camera[3]);
    PyCostFunction::of(
        PinholeLandmarkFactor::new(c, Vector2::from(uv), pixel_sigma),
        "pinhole_landmark_factor",
    )
}

/// Two 1-D arrays (a pose block and a speed-bias block).
type ArrayPair<'py> = (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

/// IMU preintegration between two keyframes (Forster et al., on-manifold; bias-corrected to
/// first order).
#[pyclass(name = "ImuPreintegration", module = "factorgraph", frozen)]
pub(crate) struct PyImuPreintegration {
    inner: ImuPreintegration,
}

#[pymethods]
impl PyImuPreintegration {
    /// From `n ≥ 2` samples: `times` (s), `accel` (n × 3, m/s²), `gyro` (n × 3, rad/s), the
    /// linearisation biases, and `params` overriding fields of `PreintegrationParams`
    /// (`noise`, `gravity`, `body_from_sensor` as `[p, q_xyzw]`, `propagate_uncertainty`).
    #[new]
    #[pyo3(signature = (times, accel, gyro, bias_accel = [0.0; 3], bias_gyro = [0.0; 3], params = None))]
    fn py_new(
        py: Python<'_>,
        times: &Bound<'_, PyAny>,
        accel: &Bound<'_, PyAny>,
        gyro: &Bound<'_, PyAny>,
        bias_accel: [f64; 3],
        bias_gyro: [f64; 3],
        params: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let t = vec_f64(times)?;
        let a = crate::convert::rows3(accel, "accel")?;
        let g = crate::convert::rows3(gyro, "gyro")?;
        if a.len() != t.len() || g.len() != t.len() {
            return Err(FactorGraphError::new_err(format!(
                "times, accel and gyro must have the same length ({}, {}, {})",
                t.len(),
                a.len(),
                g.len()
            )));
        }
        let samples: Vec<ImuSample> = t
            .iter()
            .zip(a.iter().zip(&g))
            .map(|(&time, (&accel, &gyro))| ImuSample {
                time: Timestamp::from_seconds(time),
                accel,
                gyro,
            })
            .collect();
        let params: PreintegrationParams =
            merge_kwargs(py, &PreintegrationParams::default(), params)?;
        let bias = ImuBias {
            accel: Vector3::from(bias_accel),
            gyro: Vector3::from(bias_gyro),
        };
        let inner = ImuPreintegration::from_samples(&samples, bias, params).map_err(err)?;
        Ok(Self { inner })
    }

    /// `Δt` (s).
    #[getter]
    fn sum_dt(&self) -> f64 {
        self.inner.sum_dt()
    }
    /// `Δp_ij` (m).
    #[getter]
    fn delta_position<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        np1(py, self.inner.delta_position().as_slice().to_vec())
    }
    /// `Δv_ij` (m/s).
    #[getter]
    fn delta_velocity<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        np1(py, self.inner.delta_velocity().as_slice().to_vec())
    }
    /// `ΔR_ij` as `q_xyzw`.
    #[getter]
    fn delta_rotation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let q = self.inner.delta_rotation();
        np1(py, vec![q.i, q.j, q.k, q.w])
    }
    /// The 15 × 15 covariance of the deltas (order: see `factors::imu::O_P` …).
    #[getter]
    fn covariance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        np_mat(py, &self.inner.covariance())
    }
    /// The parameters used, as a dict.
    #[getter]
    fn params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, self.inner.params())
    }
    /// Predicts state j from state i (`pose` `[p, q_xyzw]`, `speed_bias` `[v, b_a, b_g]`):
    /// returns `(pose_j, speed_bias_j)`.
    fn predict<'py>(
        &self,
        py: Python<'py>,
        pose: &Bound<'py, PyAny>,
        speed_bias: &Bound<'py, PyAny>,
    ) -> PyResult<ArrayPair<'py>> {
        let s = ImuState::from_blocks(&vec_f64(pose)?, &vec_f64(speed_bias)?).ok_or_else(|| {
            FactorGraphError::new_err("invalid pose (7) or speed-bias (9) block".to_string())
        })?;
        let j = self.inner.predict(&s);
        Ok((
            np1(py, j.pose_block().to_vec()),
            np1(py, j.speed_bias_block().to_vec()),
        ))
    }
    /// The 15-residual IMU factor over pose i (7), speed-bias i (9), pose j (7), speed-bias j
    /// (9).
    fn factor(&self) -> PyResult<PyCostFunction> {
        Ok(PyCostFunction::of(
            ImuFactor::new(&self.inner).map_err(err)?,
            "imu_factor",
        ))
    }
}

/// The IMU factor of a preintegration (see `ImuPreintegration.factor`).
#[pyfunction]
pub(crate) fn imu_factor(
    preintegration: PyRef<'_, PyImuPreintegration>,
) -> PyResult<PyCostFunction> {
    preintegration.factor()
}
