//! `Problem` and its block ids.

use factorgraph::{EvaluateOptions, Manifold, ParameterBlockId, Problem, ResidualBlockId};
use numpy::PyArray1;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{clear_callback_error, err, np1, vec_f64, with_callback_error};
use crate::cost::PyCostFunction;
use crate::loss::PyLoss;
use crate::manifold::PyManifold;
use crate::FactorGraphError;

/// The id of a parameter block (stays valid while the block exists).
#[pyclass(name = "ParameterBlockId", module = "factorgraph", frozen, eq, hash)]
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) struct PyBlockId(pub ParameterBlockId);

#[pymethods]
impl PyBlockId {
    /// The slot index.
    #[getter]
    fn index(&self) -> usize {
        self.0.index()
    }
    fn __repr__(&self) -> String {
        format!("ParameterBlockId({})", self.0.index())
    }
}

/// The id of a residual block.
#[pyclass(name = "ResidualBlockId", module = "factorgraph", frozen, eq, hash)]
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) struct PyResidualId(pub ResidualBlockId);

#[pymethods]
impl PyResidualId {
    /// The slot index.
    #[getter]
    fn index(&self) -> usize {
        self.0.index()
    }
    fn __repr__(&self) -> String {
        format!("ResidualBlockId({})", self.0.index())
    }
}

/// A non-linear least-squares problem `min_x ½ Σᵢ ρᵢ(‖rᵢ(x)‖²)` over parameter blocks.
///
/// Values are stored once, in the problem; `values(id)` returns a copy (NumPy), because the
/// storage moves when blocks are added.
#[pyclass(name = "Problem", module = "factorgraph")]
#[derive(Default)]
pub(crate) struct PyProblem {
    pub inner: Problem,
}

#[pymethods]
impl PyProblem {
    #[new]
    fn py_new() -> Self {
        Self::default()
    }

    /// Adds a block holding a copy of `values`, optionally on `manifold`; returns its id.
    #[pyo3(signature = (values, manifold = None))]
    fn add_parameter_block(
        &mut self,
        values: &Bound<'_, PyAny>,
        manifold: Option<PyRef<'_, PyManifold>>,
    ) -> PyResult<PyBlockId> {
        let v = vec_f64(values)?;
        if let Some(m) = &manifold {
            if m.inner.ambient_size() != v.len() {
                return Err(FactorGraphError::new_err(format!(
                    "manifold {} has ambient size {}, the block {} values",
                    m.name,
                    m.inner.ambient_size(),
                    v.len()
                )));
            }
        }
        let id = self.inner.add_parameter_block(&v);
        if let Some(m) = manifold {
            self.inner
                .set_manifold_arc(id, Some(m.inner.clone()))
                .map_err(err)?;
        }
        Ok(PyBlockId(id))
    }

    /// Sets (or with `None` clears) the manifold of a block.
    #[pyo3(signature = (block, manifold))]
    fn set_manifold(
        &mut self,
        block: PyBlockId,
        manifold: Option<PyRef<'_, PyManifold>>,
    ) -> PyResult<()> {
        self.inner
            .set_manifold_arc(block.0, manifold.map(|m| m.inner.clone()))
            .map_err(err)
    }

    /// Adds a residual block `ρ(‖r(x_1, …, x_k)‖²)` over `blocks`; returns its id.
    #[pyo3(signature = (cost, blocks, loss = None))]
    fn add_residual_block(
        &mut self,
        cost: PyRef<'_, PyCostFunction>,
        blocks: Vec<PyBlockId>,
        loss: Option<PyRef<'_, PyLoss>>,
    ) -> PyResult<PyResidualId> {
        let ids: Vec<ParameterBlockId> = blocks.iter().map(|b| b.0).collect();
        self.inner
            .add_residual_block_arc(cost.inner.clone(), loss.map(|l| l.inner.clone()), &ids)
            .map(PyResidualId)
            .map_err(err)
    }

    /// Removes a block and every residual block using it.
    fn remove_parameter_block(&mut self, block: PyBlockId) -> PyResult<()> {
        self.inner.remove_parameter_block(block.0).map_err(err)
    }

    /// Removes a residual block.
    fn remove_residual_block(&mut self, residual: PyResidualId) -> PyResult<()> {
        self.inner.remove_residual_block(residual.0).map_err(err)
    }

    /// Holds a block fixed.
    fn set_constant(&mut self, block: PyBlockId) -> PyResult<()> {
        self.inner.set_constant(block.0).map_err(err)
    }

    /// Lets a block vary again.
    fn set_variable(&mut self, block: PyBlockId) -> PyResult<()> {
        self.inner.set_variable(block.0).map_err(err)
    }

    /// Whether a block is held fixed.
    fn is_constant(&self, block: PyBlockId) -> PyResult<bool> {
        self.inner.is_constant(block.0).map_err(err)
    }

    /// Lower bound of coordinate `index` of a block.
    fn set_lower_bound(&mut self, block: PyBlockId, index: usize, value: f64) -> PyResult<()> {
        self.inner
            .set_lower_bound(block.0, index, value)
            .map_err(err)
    }

    /// Upper bound of coordinate `index` of a block.
    fn set_upper_bound(&mut self, block: PyBlockId, index: usize, value: f64) -> PyResult<()> {
        self.inner
            .set_upper_bound(block.0, index, value)
            .map_err(err)
    }

    /// `(lower, upper)` of coordinate `index` (±inf when unbounded).
    fn bounds(&self, block: PyBlockId, index: usize) -> PyResult<(f64, f64)> {
        self.inner.bounds(block.0, index).map_err(err)
    }

    /// A copy of a block's values.
    fn values<'py>(
        &self,
        py: Python<'py>,
        block: PyBlockId,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let v = self.inner.parameter_values(block.0).map_err(err)?;
        Ok(PyArray1::from_slice(py, v))
    }

    /// Overwrites a block's values.
    fn set_values(&mut self, block: PyBlockId, values: &Bound<'_, PyAny>) -> PyResult<()> {
        let v = vec_f64(values)?;
        self.inner.set_parameter_values(block.0, &v).map_err(err)
    }

    /// Ambient size of a block.
    fn parameter_block_size(&self, block: PyBlockId) -> PyResult<usize> {
        self.inner.parameter_block_size(block.0).map_err(err)
    }

    /// Tangent size of a block.
    fn parameter_block_tangent_size(&self, block: PyBlockId) -> PyResult<usize> {
        self.inner
            .parameter_block_tangent_size(block.0)
            .map_err(err)
    }

    /// Whether the block exists.
    fn has_parameter_block(&self, block: PyBlockId) -> bool {
        self.inner.has_parameter_block(block.0)
    }

    /// The ids of all parameter blocks, in slot order.
    fn parameter_block_ids(&self) -> Vec<PyBlockId> {
        self.inner.parameter_block_ids().map(PyBlockId).collect()
    }

    /// The ids of all residual blocks, in slot order.
    fn residual_block_ids(&self) -> Vec<PyResidualId> {
        self.inner.residual_block_ids().map(PyResidualId).collect()
    }

    /// Number of parameter blocks.
    #[getter]
    fn num_parameter_blocks(&self) -> usize {
        self.inner.num_parameter_blocks()
    }

    /// Number of scalar parameters.
    #[getter]
    fn num_parameters(&self) -> usize {
        self.inner.num_parameters()
    }

    /// Number of residual blocks.
    #[getter]
    fn num_residual_blocks(&self) -> usize {
        self.inner.num_residual_blocks()
    }

    /// Number of scalar residuals.
    #[getter]
    fn num_residuals(&self) -> usize {
        self.inner.num_residuals()
    }

    /// `½ Σ ρ(‖r‖²)` at the current values.
    #[pyo3(signature = (apply_loss = true))]
    fn cost(&self, py: Python<'_>, apply_loss: bool) -> PyResult<f64> {
        let options = EvaluateOptions {
            apply_loss,
            residuals: false,
            ..Default::default()
        };
        clear_callback_error();
        let problem = &self.inner;
        with_callback_error(py.detach(|| problem.evaluate(&options))).map(|e| e.cost)
    }

    /// Evaluates at the current values: a dict with `cost`, `residuals`, and with
    /// `jacobian=True` also `gradient` and `jacobian` as a CSR triple
    /// `(data, indices, indptr, shape)` in the variable blocks' tangent spaces
    /// (`scipy.sparse.csr_matrix(jacobian[:3], shape=jacobian[3])`).
    #[pyo3(signature = (apply_loss = true, jacobian = false))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        apply_loss: bool,
        jacobian: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        let options = EvaluateOptions {
            apply_loss,
            residuals: true,
            gradient: jacobian,
            jacobian,
            ..Default::default()
        };
        clear_callback_error();
        let problem = &self.inner;
        let e = with_callback_error(py.detach(|| problem.evaluate(&options)))?;
        let out = PyDict::new(py);
        out.set_item("cost", e.cost)?;
        out.set_item("residuals", np1(py, e.residuals))?;
        if jacobian {
            out.set_item("gradient", np1(py, e.gradient))?;
            let j = e.jacobian.to_csr();
            let shape = j.shape();
            let (indptr, indices, data) = j.into_raw_storage();
            let indptr: Vec<i64> = indptr.into_iter().map(|v| v as i64).collect();
            let indices: Vec<i64> = indices.into_iter().map(|v| v as i64).collect();
            out.set_item(
                "jacobian",
                (
                    np1(py, data),
                    numpy::IntoPyArray::into_pyarray(indices, py),
                    numpy::IntoPyArray::into_pyarray(indptr, py),
                    shape,
                ),
            )?;
        }
        Ok(out)
    }

    fn __repr__(&self) -> String {
        format!(
            "Problem({} parameter blocks, {} residual blocks)",
            self.inner.num_parameter_blocks(),
            self.inner.num_residual_blocks()
        )
    }
}
