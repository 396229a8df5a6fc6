//! `solve`, solver options and summary, covariance, marginalisation.

use std::sync::OnceLock;
use std::time::Instant;

use factorgraph::ParameterBlockId;
use numpy::PyArray2;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use solvers::{
    Covariance, CovarianceOptions, MarginalPrior, MarginalizationOptions, Options, Summary,
};

use crate::convert::{
    clear_callback_error, err, merge_kwargs, np1, np2, np_mat, to_py, with_callback_error,
};
use crate::cost::PyCostFunction;
use crate::problem::{PyBlockId, PyProblem, PyResidualId};
use crate::FactorGraphError;

/// Solver options: every field of the Rust `solvers::Options` is a keyword and an attribute
/// (`max_iterations`, `function_tolerance`, `linear_solver="SparseSchur"` or
/// `"sparse-schur"`, `trust_region_strategy="Dogleg"`, `num_threads`, …).
#[pyclass(name = "SolverOptions", module = "factorgraph")]
#[derive(Clone)]
pub(crate) struct PyOptions {
    pub inner: Options,
}

#[pymethods]
impl PyOptions {
    #[new]
    #[pyo3(signature = (**kwargs))]
    fn py_new(py: Python<'_>, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let inner = merge_kwargs(py, &Options::default(), kwargs)?;
        inner.validate().map_err(err)?;
        Ok(Self { inner })
    }

    /// The options as a dict (the Rust serde form).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_py(py, &self.inner)
    }

    /// The groups of blocks of the elimination ordering (Schur solvers eliminate the first
    /// group), e.g. `[points, cameras]`; `None` chooses automatically.
    fn set_ordering(&mut self, groups: Option<Vec<Vec<PyBlockId>>>) {
        self.inner.linear_solver_ordering = groups.map(|g| {
            g.into_iter()
                .map(|v| v.into_iter().map(|b| b.0).collect())
                .collect()
        });
    }

    fn __getattr__<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
        let d = to_py(py, &self.inner)?;
        d.get_item(name).map_err(|_| {
            pyo3::exceptions::PyAttributeError::new_err(format!(
                "SolverOptions has no field `{name}`"
            ))
        })
    }

    fn __setattr__(&mut self, py: Python<'_>, name: &str, value: Bound<'_, PyAny>) -> PyResult<()> {
        let kw = PyDict::new(py);
        kw.set_item(name, value)?;
        let inner: Options = merge_kwargs(py, &self.inner, Some(&kw))?;
        let ordering = self.inner.linear_solver_ordering.take();
        self.inner = Options {
            linear_solver_ordering: ordering,
            ..inner
        };
        Ok(())
    }

    fn __repr__(&self) -> String {
        format!("SolverOptions({:?})", self.inner)
    }
}

/// What the solver did: the fields of the Rust `solvers::Summary` as attributes
/// (`initial_cost`, `final_cost`, `termination`, `iterations`, `times`, …), `str()` the
/// brief report and `full_report()` Ceres' full one.
#[pyclass(name = "Summary", module = "factorgraph", frozen)]
pub(crate) struct PySummary {
    pub inner: Summary,
    /// Wall time of the Rust `solvers::solve` call (s), measured inside the binding.
    call_time_s: f64,
    fields: OnceLock<Py<PyAny>>,
}

#[pymethods]
impl PySummary {
    /// The multi-line report (Ceres' `FullReport`).
    fn full_report(&self) -> String {
        self.inner.full_report()
    }
    /// `½ Σ ρ(‖r‖²)` before.
    #[getter]
    fn initial_cost(&self) -> f64 {
        self.inner.initial_cost
    }
    /// `½ Σ ρ(‖r‖²)` after.
    #[getter]
    fn final_cost(&self) -> f64 {
        self.inner.final_cost
    }
    /// `CONVERGENCE`, `NO_CONVERGENCE`, `FAILURE`, `USER_SUCCESS` or `USER_FAILURE`.
    #[getter]
    fn termination(&self) -> &'static str {
        self.inner.termination.name()
    }
    /// Why it stopped.
    #[getter]
    fn message(&self) -> &str {
        &self.inner.message
    }
    /// Number of iterations (iteration 0, the initial evaluation, not counted).
    #[getter]
    fn num_iterations(&self) -> usize {
        self.inner.num_iterations()
    }
    /// Whether the final values are usable.
    fn is_solution_usable(&self) -> bool {
        self.inner.is_solution_usable()
    }
    /// Total time in the solver (s).
    #[getter]
    fn total_time_s(&self) -> f64 {
        self.inner.times.total_s
    }
    /// Wall time of the Rust `solvers::solve` call (s), measured by the binding around it
    /// (includes the thread pool's set-up and tear-down, which `total_time_s` does not); a
    /// `time.perf_counter()` interval around `solve()` minus this is the binding's overhead.
    #[getter]
    fn call_time_s(&self) -> f64 {
        self.call_time_s
    }
    /// The summary as a dict (the Rust serde form).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        Ok(self.fields(py)?.bind(py).clone())
    }
    fn __getattr__<'py>(&self, py: Python<'py>, name: &str) -> PyResult<Bound<'py, PyAny>> {
        self.fields(py)?.bind(py).get_item(name).map_err(|_| {
            pyo3::exceptions::PyAttributeError::new_err(format!("Summary has no field `{name}`"))
        })
    }
    fn __str__(&self) -> String {
        self.inner.to_string()
    }
    fn __repr__(&self) -> String {
        format!("Summary({})", self.inner)
    }
}

impl PySummary {
    fn fields<'py>(&self, py: Python<'py>) -> PyResult<&Py<PyAny>> {
        if let Some(f) = self.fields.get() {
            return Ok(f);
        }
        let d = to_py(py, &self.inner)?.unbind();
        Ok(self.fields.get_or_init(|| d))
    }
}

/// Solves `problem` in place (the GIL is released while Rust runs; Python residuals take it
/// back per evaluation). Raises `FactorGraphError` with the Rust message on invalid options or
/// problem, and re-raises the first exception of a Python residual.
#[pyfunction]
#[pyo3(signature = (problem, options = None))]
pub(crate) fn solve(
    py: Python<'_>,
    mut problem: PyRefMut<'_, PyProblem>,
    options: Option<PyRef<'_, PyOptions>>,
) -> PyResult<PySummary> {
    let default;
    let options = match &options {
        Some(o) => &o.inner,
        None => {
            default = Options::default();
            &default
        }
    };
    clear_callback_error();
    let p = &mut problem.inner;
    let (result, call_time_s) = py.detach(|| {
        let start = Instant::now();
        let result = solvers::solve(p, options);
        (result, start.elapsed().as_secs_f64())
    });
    let summary = with_callback_error(result)?;
    Ok(PySummary {
        inner: summary,
        call_time_s,
        fields: OnceLock::new(),
    })
}

/// Covariance blocks in the blocks' tangent spaces.
#[pyclass(name = "Covariance", module = "factorgraph", frozen)]
pub(crate) struct PyCovariance {
    inner: Covariance,
}

#[pymethods]
impl PyCovariance {
    /// `C_ab` of the unscaled covariance `(JᵀJ)⁻¹` (`b` defaults to `a`).
    #[pyo3(signature = (a, b = None))]
    fn block<'py>(
        &self,
        py: Python<'py>,
        a: PyBlockId,
        b: Option<PyBlockId>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let b = b.unwrap_or(a);
        let m = self.inner.block(a.0, b.0).ok_or_else(|| {
            FactorGraphError::new_err(format!(
                "block ({a:?}, {b:?}) was not requested",
                a = a.0,
                b = b.0
            ))
        })?;
        np_mat(py, &m)
    }
    /// `C_ab` scaled by the residual variance `σ̂² = 2·cost / (m − n)`.
    #[pyo3(signature = (a, b = None))]
    fn scaled_block<'py>(
        &self,
        py: Python<'py>,
        a: PyBlockId,
        b: Option<PyBlockId>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let b = b.unwrap_or(a);
        let m = self.inner.scaled_block(a.0, b.0).ok_or_else(|| {
            FactorGraphError::new_err(
                "block not requested, or no residual degrees of freedom".to_string(),
            )
        })?;
        np_mat(py, &m)
    }
    /// The numerical rank of `J`.
    #[getter]
    fn rank(&self) -> usize {
        self.inner.rank()
    }
    /// The tangent dimension of the variable blocks.
    #[getter]
    fn dimension(&self) -> usize {
        self.inner.dimension()
    }
    /// `σ̂²`, if defined.
    #[getter]
    fn residual_variance(&self) -> Option<f64> {
        self.inner.residual_variance()
    }
}

/// Computes covariance blocks at the problem's current values: `blocks` is a list of ids
/// (diagonal blocks) or of `(a, b)` pairs; keywords override `CovarianceOptions`
/// (`algorithm="DenseSvd"`, `pseudo_inverse`, `null_space_tolerance`, `apply_loss`).
#[pyfunction]
#[pyo3(signature = (problem, blocks, **options))]
pub(crate) fn covariance(
    py: Python<'_>,
    problem: PyRef<'_, PyProblem>,
    blocks: Vec<Bound<'_, PyAny>>,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyCovariance> {
    let opts: CovarianceOptions = merge_kwargs(py, &CovarianceOptions::default(), options)?;
    let mut pairs: Vec<(ParameterBlockId, ParameterBlockId)> = Vec::with_capacity(blocks.len());
    for b in &blocks {
        if let Ok(id) = b.extract::<PyBlockId>() {
            pairs.push((id.0, id.0));
        } else {
            let (x, y): (PyBlockId, PyBlockId) = b.extract()?;
            pairs.push((x.0, y.0));
        }
    }
    clear_callback_error();
    let p = &problem.inner;
    let inner = with_callback_error(py.detach(|| Covariance::compute(p, &pairs, &opts)))?;
    Ok(PyCovariance { inner })
}

/// A Gaussian prior on the kept blocks left by marginalising others:
/// `r = J (x ⊟ x₀) + r₀` with `JᵀJ` the Schur complement.
#[pyclass(name = "MarginalPrior", module = "factorgraph", frozen)]
pub(crate) struct PyMarginalPrior {
    inner: MarginalPrior,
}

#[pymethods]
impl PyMarginalPrior {
    /// The blocks the prior is over, in its column order.
    #[getter]
    fn kept_blocks(&self) -> Vec<PyBlockId> {
        self.inner
            .kept_blocks()
            .iter()
            .copied()
            .map(PyBlockId)
            .collect()
    }
    /// `J` (rank × tangent dimension).
    #[getter]
    fn sqrt_information<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        np2(
            py,
            self.inner.rank(),
            self.inner.tangent_dimension(),
            self.inner.sqrt_information().to_vec(),
        )
    }
    /// `JᵀJ` (tangent dimension square).
    #[getter]
    fn information<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let n = self.inner.tangent_dimension();
        np2(py, n, n, self.inner.information())
    }
    /// `r₀`.
    #[getter]
    fn residual<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray1<f64>> {
        np1(py, self.inner.residual_at_linearization_point().to_vec())
    }
    /// The rank of the prior (number of residuals).
    #[getter]
    fn rank(&self) -> usize {
        self.inner.rank()
    }
    /// The tangent dimension removed.
    #[getter]
    fn removed_dimension(&self) -> usize {
        self.inner.removed_dimension()
    }
    /// The prior as a cost function over `kept_blocks`.
    fn cost_function(&self) -> PyCostFunction {
        PyCostFunction::of(self.inner.clone(), "marginal_prior")
    }
}

/// Marginalises `to_remove` out of the problem at its current values (the problem is not
/// changed); keywords override `MarginalizationOptions`.
#[pyfunction]
#[pyo3(signature = (problem, to_remove, **options))]
pub(crate) fn marginalize(
    py: Python<'_>,
    problem: PyRef<'_, PyProblem>,
    to_remove: Vec<PyBlockId>,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<PyMarginalPrior> {
    let opts: MarginalizationOptions =
        merge_kwargs(py, &MarginalizationOptions::default(), options)?;
    let ids: Vec<ParameterBlockId> = to_remove.iter().map(|b| b.0).collect();
    clear_callback_error();
    let p = &problem.inner;
    let inner = with_callback_error(py.detach(|| solvers::marginalize(p, &ids, &opts)))?;
    Ok(PyMarginalPrior { inner })
}

/// One sliding-window step: marginalise `to_remove`, remove those blocks (and their residual
/// blocks) and add the prior; returns `(prior, residual_id or None)`.
#[pyfunction]
#[pyo3(signature = (problem, to_remove, **options))]
pub(crate) fn marginalize_in_place(
    py: Python<'_>,
    mut problem: PyRefMut<'_, PyProblem>,
    to_remove: Vec<PyBlockId>,
    options: Option<&Bound<'_, PyDict>>,
) -> PyResult<(PyMarginalPrior, Option<PyResidualId>)> {
    let opts: MarginalizationOptions =
        merge_kwargs(py, &MarginalizationOptions::default(), options)?;
    let ids: Vec<ParameterBlockId> = to_remove.iter().map(|b| b.0).collect();
    clear_callback_error();
    let p = &mut problem.inner;
    let step = with_callback_error(py.detach(|| solvers::marginalize_in_place(p, &ids, &opts)))?;
    Ok((
        PyMarginalPrior { inner: step.prior },
        step.residual.map(PyResidualId),
    ))
}
