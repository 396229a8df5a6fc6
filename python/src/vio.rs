//! The visual-inertial estimator (`vins::estimator`): a whole EuRoC folder as the `vio` runner
//! runs it ([`run_vio`]), a streaming [`PyEstimator`] (push IMU samples and feature frames, read
//! the latest state), and the simulator and EuRoC reader that feed them.
//!
//! Arrays: IMU samples are rows `[t, ax, ay, az, gx, gy, gz]` (s, m/s², rad/s); poses `T_wb`
//! are rows `[t, px, py, pz, qx, qy, qz, qw]` (the TUM layout); a state is
//! `[px, py, pz, qx, qy, qz, qw, vx, vy, vz, bax, bay, baz, bgx, bgy, bgz]` (world frame,
//! gravity on −z, body = IMU).

use std::path::PathBuf;

use benchmarks::vio_support::{
    build_report, crop_sequence, default_config, publish_frames, publish_rate, run_sequence,
    EstimatorOdometry,
};
use factors::imu::{ImuSample, ImuState, Timestamp};
use nalgebra::{Vector2, Vector3};
use numpy::{PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use vins::dataset::{read_euroc, write_euroc, CameraFrame, FeatureObservation, Sequence};
use vins::estimator::{read_vins_mono_config_full, Estimator, EstimatorConfig};
use vins::sim::{replay_euroc, simulate, ReplayConfig, SimConfig};

use crate::convert::{err, merge_kwargs, np1, np2, rows2, rows3, to_py};
use crate::FactorGraphError;

/// `[p, q_xyzw, v, b_a, b_g]` of a state.
fn state_vec(s: &ImuState) -> Vec<f64> {
    let (p, q) = (s.t_wb.translation, s.t_wb.rotation);
    let mut v = vec![p.x, p.y, p.z, q.i, q.j, q.k, q.w];
    v.extend(s.v_wb.iter());
    v.extend(s.bias.accel.iter());
    v.extend(s.bias.gyro.iter());
    v
}

/// The estimator configuration: a VINS-Mono YAML file, else the runner's defaults for the
/// sequence (its `T_bc` and IMU noise densities).
fn configuration(
    config: Option<PathBuf>,
    sequence: Option<&Sequence>,
    vins_mono_noise: bool,
    threads: Option<usize>,
) -> PyResult<EstimatorConfig> {
    let mut c = match (config, sequence) {
        (Some(path), _) => read_vins_mono_config_full(&path).map_err(err)?.config,
        (None, Some(seq)) => default_config(seq, vins_mono_noise).0,
        (None, None) => EstimatorConfig::default(),
    };
    if let Some(n) = threads {
        c.num_threads = n.max(1);
    }
    Ok(c)
}

/// Runs the estimator on a EuRoC folder exactly as the `vio` runner does (same reader, same
/// default configuration, same driver and report) and returns `(trajectory, report)`:
/// the output poses `T_wb` of every segment as an `(N, 8)` array `[t, p, q_xyzw]` (t in s since
/// the sequence origin), and the report as a dict with the runner's JSON keys (`ate_se3_rmse_m`,
/// `scale_error`, `resets`, `realtime_factor`, …).
///
/// `config`: a VINS-Mono YAML file (else EuRoC defaults with the folder's `T_bc` and
/// `imu0/sensor.yaml` noise densities; `vins_mono_noise=True` uses VINS-Mono's values);
/// `time_range=(a, b)`: only data in `[a, b]` s; `simulate_tracks`: replace the feature tracks
/// by tracks simulated along the ground truth (`seed`); `threads`: solver threads (1:
/// deterministic together with `max_solver_time=1e9`: the default 0.04 s wall-time budget of
/// a window solve makes results depend on the machine's load); `rate`: hand the estimator the
/// frames VINS-Mono's publishing rule passes at this rate (Hz, as the runner's `--rate`; default:
/// the `freq` of `config`, else every frame); `**options` override fields of
/// `EstimatorConfig` by their serde names (`max_solver_time`, `window_size`, …). The folder
/// needs feature tracks (`mav0/features0`) or `simulate_tracks`
/// (the image front end is not run from Python).
#[pyfunction]
#[pyo3(signature = (folder, config = None, time_range = None, simulate_tracks = false, seed = 13, threads = None, vins_mono_noise = false, rate = None, **options))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn run_vio<'py>(
    py: Python<'py>,
    folder: PathBuf,
    config: Option<PathBuf>,
    time_range: Option<(f64, f64)>,
    simulate_tracks: bool,
    seed: u64,
    threads: Option<usize>,
    vins_mono_noise: bool,
    rate: Option<f64>,
    options: Option<&Bound<'py, PyDict>>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyAny>)> {
    let rate = publish_rate(rate, config.as_deref()).map_err(err)?;
    let range = match time_range {
        Some((a, b)) if a < b => Some([a, b]),
        Some(_) => {
            return Err(FactorGraphError::new_err(
                "time_range needs (a, b) with a < b",
            ))
        }
        None => None,
    };
    let sequence = py
        .detach(|| -> Result<Sequence, String> {
            let mut sequence = read_euroc(&folder).map_err(|e| e.to_string())?;
            if simulate_tracks {
                let replay = ReplayConfig {
                    seed,
                    time_range: range,
                    ..ReplayConfig::default()
                };
                return Ok(replay_euroc(&sequence, &replay)
                    .map_err(|e| e.to_string())?
                    .sequence);
            }
            if sequence.frames.is_empty() {
                return Err(format!(
                    "{}: no feature tracks (mav0/features0/data.csv); pass simulate_tracks=True \
                     or track the images with the `vio` runner first",
                    folder.display()
                ));
            }
            if let Some(r) = range {
                sequence = crop_sequence(&sequence, r);
            }
            Ok(sequence)
        })
        .map_err(FactorGraphError::new_err)?;
    let config = configuration(config, Some(&sequence), vins_mono_noise, threads)?;
    let config = merge_kwargs(py, &config, options)?;
    let mut sequence = sequence;
    publish_frames(&mut sequence, rate);
    let (run, report) = py
        .detach(|| -> Result<_, String> {
            let estimator = Estimator::new(config).map_err(|e| e.to_string())?;
            let mut odometry = EstimatorOdometry::new(estimator);
            let run = run_sequence(&mut odometry, &sequence, 1.0, &mut |_| {}, &mut |_| {});
            let name = folder.display().to_string();
            let (mut report, _) = build_report(&run, &sequence, &name, simulate_tracks);
            report.publish_rate_hz = rate;
            Ok((run, report))
        })
        .map_err(FactorGraphError::new_err)?;
    let mut rows = Vec::with_capacity(run.poses.len() * 8);
    for p in &run.poses {
        let (t, q) = (p.pose.translation, p.pose.rotation);
        rows.extend([p.t, t.x, t.y, t.z, q.i, q.j, q.k, q.w]);
    }
    Ok((np2(py, run.poses.len(), 8, rows)?, to_py(py, &report)?))
}

/// A sequence as NumPy arrays: `imu` `(N, 7)` `[t, a, ω]`, `ground_truth` `(M, 17)`
/// `[t, state]`, `frames` a list of dicts `{t, ids (K,), uv (K, 2), points (K, 3) [x, y, 1],
/// velocity (K, 2)}`, `t_bc` `[p, q_xyzw]` (if the camera is known).
fn sequence_dict<'py>(py: Python<'py>, seq: &Sequence) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let imu: Vec<f64> = seq
        .imu
        .iter()
        .flat_map(|s| {
            [
                s.time.as_seconds(),
                s.accel.x,
                s.accel.y,
                s.accel.z,
                s.gyro.x,
                s.gyro.y,
                s.gyro.z,
            ]
        })
        .collect();
    d.set_item("imu", np2(py, seq.imu.len(), 7, imu)?)?;
    let gt: Vec<f64> = seq
        .ground_truth
        .iter()
        .flat_map(|g| std::iter::once(g.t).chain(state_vec(&g.state)))
        .collect();
    d.set_item("ground_truth", np2(py, seq.ground_truth.len(), 17, gt)?)?;
    let frames = PyList::empty(py);
    for f in &seq.frames {
        let fd = PyDict::new(py);
        let k = f.observations.len();
        fd.set_item("t", f.t)?;
        let ids: Vec<u64> = f.observations.iter().map(|o| o.feature_id).collect();
        fd.set_item("ids", numpy::IntoPyArray::into_pyarray(ids, py))?;
        let uv: Vec<f64> = f
            .observations
            .iter()
            .flat_map(|o| [o.uv.x, o.uv.y])
            .collect();
        fd.set_item("uv", np2(py, k, 2, uv)?)?;
        let pts: Vec<f64> = f
            .observations
            .iter()
            .flat_map(|o| [o.point.x, o.point.y, o.point.z])
            .collect();
        fd.set_item("points", np2(py, k, 3, pts)?)?;
        let vel: Vec<f64> = f
            .observations
            .iter()
            .flat_map(|o| [o.velocity.x, o.velocity.y])
            .collect();
        fd.set_item("velocity", np2(py, k, 2, vel)?)?;
        frames.append(fd)?;
    }
    d.set_item("frames", frames)?;
    if let Some(cam) = &seq.camera {
        let (p, q) = (cam.t_bc.translation, cam.t_bc.rotation);
        d.set_item("t_bc", np1(py, vec![p.x, p.y, p.z, q.i, q.j, q.k, q.w]))?;
    }
    Ok(d)
}

/// Reads a EuRoC folder (`vins::dataset::read_euroc`) into NumPy arrays (see the module docs
/// and `Estimator`): dict `imu`, `ground_truth`, `frames`, `t_bc`.
#[pyfunction]
pub(crate) fn read_euroc_sequence<'py>(
    py: Python<'py>,
    folder: PathBuf,
) -> PyResult<Bound<'py, PyDict>> {
    let seq = py.detach(|| read_euroc(&folder)).map_err(err)?;
    sequence_dict(py, &seq)
}

/// Simulates a visual-inertial sequence (`vins::sim::simulate`: a figure-eight, 200 Hz IMU with
/// EuRoC noise, 20 Hz camera with 1 px noise, `duration` s, `seed`) and writes it in the EuRoC
/// layout under `folder` (IMU, ground truth, feature tracks, sensor files), the input of
/// [`run_vio`]. Returns the number of frames written.
#[pyfunction]
#[pyo3(signature = (folder, duration = 20.0, seed = 1))]
pub(crate) fn simulate_euroc(
    py: Python<'_>,
    folder: PathBuf,
    duration: f64,
    seed: u64,
) -> PyResult<usize> {
    if !(duration > 0.0 && duration.is_finite()) {
        return Err(FactorGraphError::new_err(
            "duration must be finite and > 0 (s)",
        ));
    }
    py.detach(|| {
        let data = simulate(&SimConfig {
            seed,
            duration,
            ..SimConfig::default()
        });
        write_euroc(&folder, &data.sequence).map(|_| data.sequence.frames.len())
    })
    .map_err(err)
}

/// The monocular visual-inertial estimator, fed sample by sample (as the `vio` runner feeds
/// it: before a frame at `t`, the IMU samples up to and including the first one at or after
/// `t`).
///
/// `Estimator(config=None, t_bc=None, threads=None, **options)`: `config` a VINS-Mono YAML file
/// (else the EuRoC defaults); `t_bc` the camera-to-body extrinsic `[p, q_xyzw]` overriding the
/// configuration's; `**options` override `EstimatorConfig` fields by their serde names.
#[pyclass(name = "Estimator", module = "factorgraph", unsendable)]
pub(crate) struct PyEstimator {
    inner: Estimator,
    latest: Option<ImuState>,
}

#[pymethods]
impl PyEstimator {
    #[new]
    #[pyo3(signature = (config = None, t_bc = None, threads = None, **options))]
    fn new(
        py: Python<'_>,
        config: Option<PathBuf>,
        t_bc: Option<&Bound<'_, PyAny>>,
        threads: Option<usize>,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let c = configuration(config, None, false, threads)?;
        let mut c = merge_kwargs(py, &c, options)?;
        if let Some(pose) = t_bc {
            c.t_bc = <factorgraph::lie::Se3 as factorgraph::value::BlockValue>::read(
                &crate::convert::vec_f64(pose)?,
            )
            .map_err(err)?;
        }
        Ok(Self {
            inner: Estimator::new(c).map_err(err)?,
            latest: None,
        })
    }

    /// One IMU sample at `t` (s): specific force `accel` (m/s²) and rate `gyro` (rad/s).
    /// Returns the IMU-rate propagated state (16-vector, see the module docs) once tracking,
    /// else `None`.
    fn push_imu<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        accel: [f64; 3],
        gyro: [f64; 3],
    ) -> Option<Bound<'py, PyArray1<f64>>> {
        self.inner
            .push_imu(ImuSample {
                time: Timestamp::from_seconds(t),
                accel: Vector3::from(accel),
                gyro: Vector3::from(gyro),
            })
            .map(|s| np1(py, state_vec(&s)))
    }

    /// Many IMU samples, rows `[t, ax, ay, az, gx, gy, gz]` in time order. Returns how many
    /// were pushed.
    fn push_imu_batch(&mut self, samples: PyReadonlyArray2<'_, f64>) -> PyResult<usize> {
        let a = samples.as_array();
        if a.ncols() != 7 {
            return Err(FactorGraphError::new_err(format!(
                "IMU samples need 7 columns [t, ax, ay, az, gx, gy, gz], got {}",
                a.ncols()
            )));
        }
        for r in a.rows() {
            let _ = self.inner.push_imu(ImuSample {
                time: Timestamp::from_seconds(r[0]),
                accel: Vector3::new(r[1], r[2], r[3]),
                gyro: Vector3::new(r[4], r[5], r[6]),
            });
        }
        Ok(a.nrows())
    }

    /// One image's feature tracks at `t` (s): `ids` (K,) track ids, `points` (K, 3)
    /// undistorted normalised points `[x, y, 1]`, optional `uv` (K, 2) pixels and `velocity`
    /// (K, 2) of the normalised points (1/s; zero if omitted). Returns a dict `t`, `status`
    /// (`"waiting (filling window)"`, `"initialising"`, `"tracking"`, …), `tracking`,
    /// `is_keyframe`, `segment` and `state` (16-vector or `None`).
    #[pyo3(signature = (t, ids, points, uv = None, velocity = None))]
    fn push_frame<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        ids: Vec<u64>,
        points: &Bound<'py, PyAny>,
        uv: Option<&Bound<'py, PyAny>>,
        velocity: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let pts = rows3(points, "points")?;
        let k = ids.len();
        let uv = match uv {
            Some(a) => rows2(a, "uv")?,
            None => vec![Vector2::zeros(); k],
        };
        let vel = match velocity {
            Some(a) => rows2(a, "velocity")?,
            None => vec![Vector2::zeros(); k],
        };
        if pts.len() != k || uv.len() != k || vel.len() != k {
            return Err(FactorGraphError::new_err(format!(
                "ids, points, uv and velocity differ in length: {k}, {}, {}, {}",
                pts.len(),
                uv.len(),
                vel.len()
            )));
        }
        let frame = CameraFrame {
            t,
            observations: (0..k)
                .map(|i| FeatureObservation {
                    feature_id: ids[i],
                    uv: uv[i],
                    point: pts[i],
                    velocity: vel[i],
                })
                .collect(),
        };
        let r = self.inner.push_frame(&frame);
        self.latest = r.state;
        let d = PyDict::new(py);
        d.set_item("t", r.t)?;
        d.set_item("status", r.status.to_string())?;
        d.set_item(
            "tracking",
            matches!(r.status, vins::estimator::EstimatorStatus::Tracking),
        )?;
        d.set_item("is_keyframe", r.is_keyframe)?;
        d.set_item("segment", r.segment)?;
        d.set_item("state", r.state.map(|s| np1(py, state_vec(&s))))?;
        Ok(d)
    }

    /// The status (`"waiting (…)"`, `"initialising"`, `"tracking"`).
    #[getter]
    fn status(&self) -> String {
        self.inner.status().to_string()
    }

    /// The trajectory segment (+1 at every reset).
    #[getter]
    fn segment(&self) -> u32 {
        self.inner.segment()
    }

    /// The latest frame's optimised state (16-vector), `None` until tracking.
    #[getter]
    fn latest_state<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.latest.as_ref().map(|s| np1(py, state_vec(s)))
    }

    /// The window's frames: `(K, 17)` rows `[t, state]`.
    fn window_states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let w = self.inner.window_states();
        let v: Vec<f64> = w
            .iter()
            .flat_map(|(t, s)| std::iter::once(*t).chain(state_vec(s)))
            .collect();
        np2(py, w.len(), 17, v)
    }

    /// The current camera-to-body extrinsic `T_bc` `[p, q_xyzw]`.
    #[getter]
    fn extrinsic<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let e = self.inner.extrinsic();
        let (p, q) = (e.translation, e.rotation);
        np1(py, vec![p.x, p.y, p.z, q.i, q.j, q.k, q.w])
    }

    /// The events (initialisation, resets, failures, …) since the last call, as text lines.
    fn drain_events(&mut self) -> Vec<String> {
        self.inner
            .drain_events()
            .into_iter()
            .map(|e| e.to_string())
            .collect()
    }

    fn __repr__(&self) -> String {
        format!(
            "Estimator(status={:?}, segment={})",
            self.inner.status().to_string(),
            self.inner.segment()
        )
    }
}

/// Registers the VIO functions and the `Estimator` class.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyEstimator>()?;
    m.add_function(wrap_pyfunction!(run_vio, m)?)?;
    m.add_function(wrap_pyfunction!(read_euroc_sequence, m)?)?;
    m.add_function(wrap_pyfunction!(simulate_euroc, m)?)?;
    Ok(())
}
