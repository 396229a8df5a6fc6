//! BAL and g2o files, and the problems built from them.

use std::collections::BTreeMap;
use std::sync::Arc;

use factorgraph::manifold::{Se2Retraction, Se3Retraction};
use factorgraph::{LossFunction, ParameterBlockId};
use factors::bal::{read_bal as rs_read_bal, write_bal, BalCost, BalProblem};
use factors::pose_graph::g2o::{
    parse_g2o as rs_parse_g2o, read_g2o as rs_read_g2o, to_g2o_string, write_g2o,
};
use factors::pose_graph::{
    build_problem, g2o_chi2, odometry_initialization, sesync_objective, values_from_file,
    BuildOptions, Dimension, Objective, Pose, PoseGraph, PoseValues,
};
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{err, np1, np2, vec_f64};
use crate::loss::PyLoss;
use crate::manifold::{se2_retraction, se3_retraction};
use crate::problem::{PyBlockId, PyProblem};
use crate::FactorGraphError;

/// A bundle-adjustment problem in the BAL format (cameras `[ω, t, f, k1, k2]`, points,
/// observations).
#[pyclass(name = "BalProblem", module = "factorgraph")]
pub(crate) struct PyBalProblem {
    inner: BalProblem,
}

#[pymethods]
impl PyBalProblem {
    /// Number of cameras.
    #[getter]
    fn num_cameras(&self) -> usize {
        self.inner.num_cameras
    }
    /// Number of points.
    #[getter]
    fn num_points(&self) -> usize {
        self.inner.num_points
    }
    /// Number of observations.
    #[getter]
    fn num_observations(&self) -> usize {
        self.inner.num_observations()
    }
    /// The cameras, `num_cameras × 9` (a copy).
    #[getter]
    fn cameras<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let v: Vec<f64> = self.inner.cameras.iter().flatten().copied().collect();
        np2(py, self.inner.cameras.len(), 9, v)
    }
    /// The points, `num_points × 3` (a copy).
    #[getter]
    fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let v: Vec<f64> = self.inner.points.iter().flatten().copied().collect();
        np2(py, self.inner.points.len(), 3, v)
    }
    /// The observations as `(camera_index, point_index, xy)` arrays.
    #[getter]
    #[allow(clippy::type_complexity)]
    fn observations<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(
        Bound<'py, PyArray1<u64>>,
        Bound<'py, PyArray1<u64>>,
        Bound<'py, PyArray2<f64>>,
    )> {
        let o = &self.inner.observations;
        let cams: Vec<u64> = o.iter().map(|o| o.camera as u64).collect();
        let pts: Vec<u64> = o.iter().map(|o| o.point as u64).collect();
        let xy: Vec<f64> = o.iter().flat_map(|o| o.xy).collect();
        Ok((
            numpy::IntoPyArray::into_pyarray(cams, py),
            numpy::IntoPyArray::into_pyarray(pts, py),
            np2(py, o.len(), 2, xy)?,
        ))
    }
    /// `½ Σ ‖r‖²` over all observations (no loss), or `None` if one cannot be evaluated.
    fn cost(&self) -> Option<f64> {
        self.inner.cost()
    }
    /// RMS reprojection error per coordinate.
    fn reprojection_rms(&self) -> Option<f64> {
        self.inner.reprojection_rms()
    }
    /// Normalises the scene (median point at the origin, median distance 100).
    fn normalize(&mut self) {
        self.inner.normalize();
    }
    /// Builds a problem: one camera block (9) per camera, one point block (3) per point, one
    /// Snavely residual per observation with `loss`. Returns `(problem, cameras, points)`.
    #[pyo3(signature = (loss = None, autodiff = false))]
    fn build_problem(
        &self,
        loss: Option<PyRef<'_, PyLoss>>,
        autodiff: bool,
    ) -> PyResult<(PyProblem, Vec<PyBlockId>, Vec<PyBlockId>)> {
        let loss: Option<Arc<dyn LossFunction>> = loss.map(|l| l.inner.clone());
        let cost = if autodiff {
            BalCost::AutoDiff
        } else {
            BalCost::Analytic
        };
        let (problem, cameras, points) = self.inner.build_problem_with(loss, cost).map_err(err)?;
        Ok((
            PyProblem { inner: problem },
            cameras.into_iter().map(PyBlockId).collect(),
            points.into_iter().map(PyBlockId).collect(),
        ))
    }
    /// Copies camera and point values back from a problem built by `build_problem`.
    fn update_from_problem(
        &mut self,
        problem: PyRef<'_, PyProblem>,
        cameras: Vec<PyBlockId>,
        points: Vec<PyBlockId>,
    ) -> PyResult<()> {
        let c: Vec<ParameterBlockId> = cameras.iter().map(|b| b.0).collect();
        let p: Vec<ParameterBlockId> = points.iter().map(|b| b.0).collect();
        self.inner
            .update_from_problem(&problem.inner, &c, &p)
            .map_err(err)
    }
    /// Writes the problem as a BAL file.
    fn write(&self, path: std::path::PathBuf) -> PyResult<()> {
        write_bal(path, &self.inner).map_err(err)
    }
    fn __repr__(&self) -> String {
        format!(
            "BalProblem({} cameras, {} points, {} observations)",
            self.inner.num_cameras,
            self.inner.num_points,
            self.inner.num_observations()
        )
    }
}

/// Reads a BAL file (plain or `.bz2`).
#[pyfunction]
pub(crate) fn read_bal(path: std::path::PathBuf) -> PyResult<PyBalProblem> {
    Ok(PyBalProblem {
        inner: rs_read_bal(path).map_err(err)?,
    })
}

/// A pose graph read from g2o (`VERTEX_SE2/SE3:QUAT`, `EDGE_SE2/SE3:QUAT`, `FIX`).
#[pyclass(name = "PoseGraph", module = "factorgraph")]
pub(crate) struct PyPoseGraph {
    inner: PoseGraph,
}

fn pose_values<'py>(py: Python<'py>, values: &PoseValues) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (id, pose) in values {
        d.set_item(id, np1(py, pose.to_storage()))?;
    }
    Ok(d)
}

fn read_values(dimension: Dimension, values: &Bound<'_, PyDict>) -> PyResult<PoseValues> {
    let mut out = BTreeMap::new();
    for (k, v) in values.iter() {
        let id: usize = k.extract()?;
        let x = vec_f64(&v)?;
        let pose = Pose::read(dimension, &x)
            .map_err(|e| FactorGraphError::new_err(format!("node {id}: {e}")))?;
        out.insert(id, pose);
    }
    Ok(out)
}

#[pymethods]
impl PyPoseGraph {
    /// `2` or `3`.
    #[getter]
    fn dimension(&self) -> PyResult<Option<u8>> {
        Ok(self.inner.dimension().map_err(err)?.map(|d| match d {
            Dimension::Two => 2,
            Dimension::Three => 3,
        }))
    }
    /// Number of vertices in the file.
    #[getter]
    fn num_vertices(&self) -> usize {
        self.inner.vertices.len()
    }
    /// Number of edges.
    #[getter]
    fn num_edges(&self) -> usize {
        self.inner.edges.len()
    }
    /// Every node id (vertices and edge endpoints), sorted.
    fn node_ids(&self) -> Vec<usize> {
        self.inner.node_ids()
    }
    /// The edges as `(from, to, measurement, information)` tuples.
    #[allow(clippy::type_complexity)]
    fn edges<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<
        Vec<(
            usize,
            usize,
            Bound<'py, PyArray1<f64>>,
            Bound<'py, PyArray2<f64>>,
        )>,
    > {
        self.inner
            .edges
            .iter()
            .map(|e| {
                let n = (e.information.len() as f64).sqrt() as usize;
                Ok((
                    e.from,
                    e.to,
                    np1(py, e.measurement.to_storage()),
                    np2(py, n, n, e.information.clone())?,
                ))
            })
            .collect()
    }
    /// Initial values: `"file"` (the vertices; `None` if some node has none) or `"odometry"`
    /// (composing edges along a spanning tree). A dict node id → pose array.
    #[pyo3(signature = (init = "file"))]
    fn initial_values<'py>(
        &self,
        py: Python<'py>,
        init: &str,
    ) -> PyResult<Option<Bound<'py, PyDict>>> {
        let v = match init {
            "file" => values_from_file(&self.inner),
            "odometry" => Some(odometry_initialization(&self.inner).map_err(err)?),
            _ => {
                return Err(FactorGraphError::new_err(format!(
                    "unknown initialisation `{init}`; expected `file` or `odometry`"
                )))
            }
        };
        v.map(|v| pose_values(py, &v)).transpose()
    }
    /// Builds the problem from `values` (default: the file's vertices, else odometry): one
    /// block per node with an edge, one residual per edge, the gauge held constant.
    /// `objective` `"g2o"` or `"sesync"`; `retraction` `"group"` (as the `pose-graph` runner)
    /// or `"decoupled"`.
    #[pyo3(signature = (values = None, objective = "g2o", loss = None, retraction = "group"))]
    fn build_problem(
        &self,
        values: Option<&Bound<'_, PyDict>>,
        objective: &str,
        loss: Option<PyRef<'_, PyLoss>>,
        retraction: &str,
    ) -> PyResult<PyPoseGraphProblem> {
        let dimension = self
            .inner
            .dimension()
            .map_err(err)?
            .ok_or_else(|| FactorGraphError::new_err("empty graph".to_string()))?;
        let values = match values {
            Some(v) => read_values(dimension, v)?,
            None => match values_from_file(&self.inner) {
                Some(v) => v,
                None => odometry_initialization(&self.inner).map_err(err)?,
            },
        };
        let objective = match objective {
            "g2o" => Objective::G2o,
            "sesync" => Objective::SeSync,
            _ => {
                return Err(FactorGraphError::new_err(format!(
                    "unknown objective `{objective}`; expected `g2o` or `sesync`"
                )))
            }
        };
        let loss = match loss {
            None => None,
            Some(l) => Some(l.spec.ok_or_else(|| {
                FactorGraphError::new_err(
                    "pose-graph losses must be one of the Loss(spec) kernels (not scaled/composed)"
                        .to_string(),
                )
            })?),
        };
        let (se2, se3): (Se2Retraction, Se3Retraction) =
            (se2_retraction(retraction)?, se3_retraction(retraction)?);
        let options = BuildOptions {
            objective,
            loss,
            se2_retraction: se2,
            se3_retraction: se3,
        };
        let built = build_problem(&self.inner, &values, &options).map_err(err)?;
        Ok(PyPoseGraphProblem {
            problem: None,
            taken: Some(built.problem),
            node_ids: built.node_ids,
            blocks: built.blocks,
            gauge: built.gauge,
            passive: built.passive,
            dimension,
        })
    }
    /// `½χ²` of the g2o edges at `values`.
    fn g2o_cost(&self, values: &Bound<'_, PyDict>) -> PyResult<f64> {
        let d = self
            .inner
            .dimension()
            .map_err(err)?
            .ok_or_else(|| FactorGraphError::new_err("empty graph".to_string()))?;
        Ok(0.5 * g2o_chi2(&self.inner, &read_values(d, values)?).map_err(err)?)
    }
    /// SE-Sync's objective `F` at `values`.
    fn sesync_objective(&self, values: &Bound<'_, PyDict>) -> PyResult<f64> {
        let d = self
            .inner
            .dimension()
            .map_err(err)?
            .ok_or_else(|| FactorGraphError::new_err("empty graph".to_string()))?;
        sesync_objective(&self.inner, &read_values(d, values)?).map_err(err)
    }
    /// The graph with its vertices replaced by `values`.
    fn with_values(&self, values: &Bound<'_, PyDict>) -> PyResult<PyPoseGraph> {
        let d = self
            .inner
            .dimension()
            .map_err(err)?
            .ok_or_else(|| FactorGraphError::new_err("empty graph".to_string()))?;
        Ok(PyPoseGraph {
            inner: self.inner.with_values(&read_values(d, values)?),
        })
    }
    /// The graph in g2o text.
    fn to_g2o(&self) -> String {
        to_g2o_string(&self.inner)
    }
    /// Writes the graph as g2o.
    fn write(&self, path: std::path::PathBuf) -> PyResult<()> {
        write_g2o(&self.inner, path).map_err(err)
    }
    fn __repr__(&self) -> String {
        format!(
            "PoseGraph({} vertices, {} edges)",
            self.inner.vertices.len(),
            self.inner.edges.len()
        )
    }
}

/// Reads a g2o file.
#[pyfunction]
pub(crate) fn read_g2o(path: std::path::PathBuf) -> PyResult<PyPoseGraph> {
    Ok(PyPoseGraph {
        inner: rs_read_g2o(path).map_err(err)?,
    })
}

/// Parses g2o text.
#[pyfunction]
#[pyo3(signature = (text, name = "<string>"))]
pub(crate) fn parse_g2o(text: &str, name: &str) -> PyResult<PyPoseGraph> {
    Ok(PyPoseGraph {
        inner: rs_parse_g2o(text, name).map_err(err)?,
    })
}

/// A pose-graph problem: `problem`, the node ids and their blocks, read back with `values()`.
#[pyclass(name = "PoseGraphProblem", module = "factorgraph")]
pub(crate) struct PyPoseGraphProblem {
    problem: Option<Py<PyProblem>>,
    taken: Option<factorgraph::Problem>,
    node_ids: Vec<usize>,
    blocks: Vec<ParameterBlockId>,
    gauge: Vec<usize>,
    passive: PoseValues,
    dimension: Dimension,
}

#[pymethods]
impl PyPoseGraphProblem {
    /// The problem (solve it with `factorgraph.solve`).
    #[getter]
    fn problem(&mut self, py: Python<'_>) -> PyResult<Py<PyProblem>> {
        if let Some(p) = &self.problem {
            return Ok(p.clone_ref(py));
        }
        let inner = self.taken.take().unwrap_or_default();
        let p = Py::new(py, PyProblem { inner })?;
        self.problem = Some(p.clone_ref(py));
        Ok(p)
    }
    /// The node ids, in block order.
    #[getter]
    fn node_ids(&self) -> Vec<usize> {
        self.node_ids.clone()
    }
    /// The block of each node, in `node_ids` order.
    #[getter]
    fn blocks(&self) -> Vec<PyBlockId> {
        self.blocks.iter().copied().map(PyBlockId).collect()
    }
    /// The nodes held constant.
    #[getter]
    fn gauge(&self) -> Vec<usize> {
        self.gauge.clone()
    }
    /// The current value of every node: dict id → `[x, y, θ]` or `[p, q_xyzw]`.
    fn values<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let p = self.problem(py)?;
        let p = p.borrow(py);
        let mut out = self.passive.clone();
        for (&id, &block) in self.node_ids.iter().zip(&self.blocks) {
            let x = p.inner.parameter_values(block).map_err(err)?;
            let pose = Pose::read(self.dimension, x)
                .map_err(|e| FactorGraphError::new_err(format!("node {id}: {e}")))?;
            out.insert(id, pose);
        }
        pose_values(py, &out)
    }
}
