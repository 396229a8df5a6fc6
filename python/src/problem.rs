//! `Problem`, block ids, manifolds and robust losses.

use std::sync::Arc;

use factorgraph::loss::{
    ArctanLoss, CauchyLoss, ComposedLoss, HuberLoss, LossSpec, ScaledLoss, SoftLOneLoss,
    TolerantLoss, TrivialLoss, TukeyLoss,
};
use factorgraph::manifold::{
    Euclidean, Perturbation, ProductManifold, QuaternionManifold, QuaternionOrder, Se2Manifold,
    Se2Retraction, Se3Manifold, Se3Retraction, SphereManifold, SubsetManifold,
};
use factorgraph::{
    EvaluateOptions, LossFunction, Manifold, ParameterBlockId, Problem, ResidualBlockId,
};
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::convert::{clear_callback_error, err, np1, np2, vec_f64, with_callback_error};
use crate::cost::PyCostFunction;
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

/// A manifold shared between Python objects and Rust problems.
#[derive(Debug)]
struct SharedManifold(Arc<dyn Manifold>);

impl Manifold for SharedManifold {
    fn ambient_size(&self) -> usize {
        self.0.ambient_size()
    }
    fn tangent_size(&self) -> usize {
        self.0.tangent_size()
    }
    fn plus(&self, x: &[f64], delta: &[f64], x_plus_delta: &mut [f64]) -> bool {
        self.0.plus(x, delta, x_plus_delta)
    }
    fn plus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        self.0.plus_jacobian(x, jacobian)
    }
    fn minus(&self, y: &[f64], x: &[f64], y_minus_x: &mut [f64]) -> bool {
        self.0.minus(y, x, y_minus_x)
    }
    fn minus_jacobian(&self, x: &[f64], jacobian: &mut [f64]) -> bool {
        self.0.minus_jacobian(x, jacobian)
    }
}

/// A manifold of a parameter block (`x ⊞ δ`, `y ⊟ x`), built by the static constructors.
#[pyclass(name = "Manifold", module = "factorgraph", frozen)]
pub(crate) struct PyManifold {
    pub inner: Arc<dyn Manifold>,
    name: String,
}

impl PyManifold {
    fn new(inner: impl Manifold + 'static, name: String) -> Self {
        Self {
            inner: Arc::new(inner),
            name,
        }
    }
}

pub(crate) fn se3_retraction(name: &str) -> PyResult<Se3Retraction> {
    match name {
        "group" => Ok(Se3Retraction::Group),
        "decoupled" => Ok(Se3Retraction::Decoupled),
        _ => Err(FactorGraphError::new_err(format!(
            "unknown SE(3) retraction `{name}`; expected `group` or `decoupled`"
        ))),
    }
}

pub(crate) fn se2_retraction(name: &str) -> PyResult<Se2Retraction> {
    match name {
        "group" => Ok(Se2Retraction::Group),
        "decoupled" => Ok(Se2Retraction::Decoupled),
        _ => Err(FactorGraphError::new_err(format!(
            "unknown SE(2) retraction `{name}`; expected `group` or `decoupled`"
        ))),
    }
}

#[pymethods]
impl PyManifold {
    /// `ℝⁿ` with `x ⊞ δ = x + δ`.
    #[staticmethod]
    fn euclidean(size: usize) -> Self {
        Self::new(Euclidean::new(size), format!("euclidean({size})"))
    }

    /// Unit quaternions; `order` `"xyzw"` (Eigen, the default) or `"wxyz"` (Ceres),
    /// `perturbation` `"right"` (`q ⊗ Exp(δ)`, default) or `"left"`.
    #[staticmethod]
    #[pyo3(signature = (order = "xyzw", perturbation = "right"))]
    fn quaternion(order: &str, perturbation: &str) -> PyResult<Self> {
        let o = match order {
            "xyzw" => QuaternionOrder::Xyzw,
            "wxyz" => QuaternionOrder::Wxyz,
            _ => {
                return Err(FactorGraphError::new_err(format!(
                    "unknown quaternion order `{order}`; expected `xyzw` or `wxyz`"
                )))
            }
        };
        let p = match perturbation {
            "right" => Perturbation::Right,
            "left" => Perturbation::Left,
            _ => {
                return Err(FactorGraphError::new_err(format!(
                    "unknown perturbation `{perturbation}`; expected `right` or `left`"
                )))
            }
        };
        Ok(Self::new(
            QuaternionManifold::new(o, p),
            format!("quaternion({order}, {perturbation})"),
        ))
    }

    /// SE(3) poses stored `[p, q_xyzw]` (7, tangent 6); `retraction` `"group"` (`T·Exp(ξ)`)
    /// or `"decoupled"` (`p + δp`, `q ⊗ Exp(δθ)`, VINS-Mono's).
    #[staticmethod]
    #[pyo3(signature = (retraction = "group"))]
    fn se3(retraction: &str) -> PyResult<Self> {
        Ok(Self::new(
            Se3Manifold::new(se3_retraction(retraction)?),
            format!("se3({retraction})"),
        ))
    }

    /// SE(2) poses stored `[x, y, θ]` (3, tangent 3).
    #[staticmethod]
    #[pyo3(signature = (retraction = "group"))]
    fn se2(retraction: &str) -> PyResult<Self> {
        Ok(Self::new(
            Se2Manifold::new(se2_retraction(retraction)?),
            format!("se2({retraction})"),
        ))
    }

    /// The unit sphere `Sⁿ⁻¹ ⊂ ℝⁿ` (tangent `n − 1`).
    #[staticmethod]
    fn sphere(size: usize) -> PyResult<Self> {
        let m = SphereManifold::try_new(size).ok_or_else(|| {
            FactorGraphError::new_err(format!("sphere: ambient size must be ≥ 2, got {size}"))
        })?;
        Ok(Self::new(m, format!("sphere({size})")))
    }

    /// `ℝⁿ` with the coordinates `constant_indices` held fixed.
    #[staticmethod]
    fn subset(size: usize, constant_indices: Vec<usize>) -> PyResult<Self> {
        let m = SubsetManifold::new(size, &constant_indices).ok_or_else(|| {
            FactorGraphError::new_err(format!(
                "subset: indices {constant_indices:?} out of range or repeated for size {size}"
            ))
        })?;
        Ok(Self::new(
            m,
            format!("subset({size}, {constant_indices:?})"),
        ))
    }

    /// The product of manifolds (blocks concatenated).
    #[staticmethod]
    fn product(parts: Vec<PyRef<'_, PyManifold>>) -> Self {
        let names: Vec<&str> = parts.iter().map(|p| p.name.as_str()).collect();
        let name = format!("product({})", names.join(", "));
        let boxed: Vec<Box<dyn Manifold>> = parts
            .iter()
            .map(|p| Box::new(SharedManifold(p.inner.clone())) as Box<dyn Manifold>)
            .collect();
        Self::new(ProductManifold::new(boxed), name)
    }

    /// Ambient (storage) size.
    #[getter]
    fn ambient_size(&self) -> usize {
        self.inner.ambient_size()
    }

    /// Tangent size.
    #[getter]
    fn tangent_size(&self) -> usize {
        self.inner.tangent_size()
    }

    /// `x ⊞ δ`.
    fn plus<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        delta: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (x, d) = (vec_f64(x)?, vec_f64(delta)?);
        self.check(&x, Some(&d))?;
        let mut out = vec![0.0; self.inner.ambient_size()];
        if !self.inner.plus(&x, &d, &mut out) {
            return Err(FactorGraphError::new_err(format!(
                "{}: plus failed",
                self.name
            )));
        }
        Ok(np1(py, out))
    }

    /// `y ⊟ x`.
    fn minus<'py>(
        &self,
        py: Python<'py>,
        y: &Bound<'py, PyAny>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let (y, x) = (vec_f64(y)?, vec_f64(x)?);
        self.check(&x, None)?;
        self.check(&y, None)?;
        let mut out = vec![0.0; self.inner.tangent_size()];
        if !self.inner.minus(&y, &x, &mut out) {
            return Err(FactorGraphError::new_err(format!(
                "{}: minus failed",
                self.name
            )));
        }
        Ok(np1(py, out))
    }

    /// `∂(x ⊞ δ)/∂δ` at `δ = 0` (ambient × tangent).
    fn plus_jacobian<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let x = vec_f64(x)?;
        self.check(&x, None)?;
        let (a, t) = (self.inner.ambient_size(), self.inner.tangent_size());
        let mut out = vec![0.0; a * t];
        if !self.inner.plus_jacobian(&x, &mut out) {
            return Err(FactorGraphError::new_err(format!(
                "{}: plus_jacobian failed",
                self.name
            )));
        }
        np2(py, a, t, out)
    }

    fn __repr__(&self) -> String {
        format!("Manifold.{}", self.name)
    }
}

impl PyManifold {
    fn check(&self, x: &[f64], delta: Option<&[f64]>) -> PyResult<()> {
        if x.len() != self.inner.ambient_size() {
            return Err(FactorGraphError::new_err(format!(
                "{}: expected {} ambient values, got {}",
                self.name,
                self.inner.ambient_size(),
                x.len()
            )));
        }
        if let Some(d) = delta {
            if d.len() != self.inner.tangent_size() {
                return Err(FactorGraphError::new_err(format!(
                    "{}: expected {} tangent values, got {}",
                    self.name,
                    self.inner.tangent_size(),
                    d.len()
                )));
            }
        }
        Ok(())
    }
}

/// A robust loss `ρ(s)` of the squared residual norm `s = ‖r‖²`.
#[pyclass(name = "Loss", module = "factorgraph", frozen)]
pub(crate) struct PyLoss {
    pub inner: Arc<dyn LossFunction>,
    /// The parsed specification, for the kernels [`LossSpec`] covers (pose-graph builders).
    pub spec: Option<LossSpec>,
    name: String,
}

impl PyLoss {
    fn of(inner: impl LossFunction + 'static, spec: Option<LossSpec>, name: String) -> Self {
        Self {
            inner: Arc::new(inner),
            spec,
            name,
        }
    }
}

fn bad_scale(name: &str, a: f64) -> PyErr {
    FactorGraphError::new_err(format!("{name}: scale must be finite and > 0, got {a}"))
}

/// Parses `name[:a[,b]]` (the `--loss` syntax of the runners) into a validated [`LossSpec`].
pub(crate) fn parse_loss_spec(spec: &str) -> PyResult<LossSpec> {
    let fail = |why: String| FactorGraphError::new_err(format!("invalid loss `{spec}`: {why}"));
    let (name, args) = match spec.trim().split_once(':') {
        Some((n, a)) => (n.trim().to_ascii_lowercase(), Some(a)),
        None => (spec.trim().to_ascii_lowercase(), None),
    };
    let mut params = Vec::new();
    for p in args.into_iter().flat_map(|a| a.split(',')) {
        match p.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => params.push(v),
            _ => return Err(fail(format!("`{}` is not a finite number", p.trim()))),
        }
    }
    let arity = |n: usize| {
        if params.len() == n {
            Ok(())
        } else {
            Err(fail(format!(
                "{name} takes {n} parameter(s), got {}",
                params.len()
            )))
        }
    };
    let range = || fail("parameters must be > 0".to_string());
    match name.as_str() {
        "trivial" | "none" => arity(0).map(|()| LossSpec::Trivial),
        "huber" => arity(1).and_then(|()| {
            HuberLoss::try_new(params[0])
                .map(LossSpec::Huber)
                .ok_or_else(range)
        }),
        "soft_l1" | "softl1" => arity(1).and_then(|()| {
            SoftLOneLoss::try_new(params[0])
                .map(LossSpec::SoftLOne)
                .ok_or_else(range)
        }),
        "cauchy" => arity(1).and_then(|()| {
            CauchyLoss::try_new(params[0])
                .map(LossSpec::Cauchy)
                .ok_or_else(range)
        }),
        "arctan" => arity(1).and_then(|()| {
            ArctanLoss::try_new(params[0])
                .map(LossSpec::Arctan)
                .ok_or_else(range)
        }),
        "tukey" => arity(1).and_then(|()| {
            TukeyLoss::try_new(params[0])
                .map(LossSpec::Tukey)
                .ok_or_else(range)
        }),
        "tolerant" => arity(2).and_then(|()| {
            TolerantLoss::try_new(params[0], params[1])
                .map(LossSpec::Tolerant)
                .ok_or_else(range)
        }),
        _ => Err(fail(
            "expected trivial, huber:a, soft_l1:a, cauchy:a, arctan:a, tolerant:a,b or tukey:a"
                .to_string(),
        )),
    }
}

#[pymethods]
impl PyLoss {
    /// From a specification string: `trivial`, `huber:a`, `soft_l1:a`, `cauchy:a`,
    /// `arctan:a`, `tolerant:a,b`, `tukey:a`.
    #[new]
    fn parse(spec: &str) -> PyResult<Self> {
        let s = parse_loss_spec(spec)?;
        Ok(Self {
            inner: s.build_arc(),
            spec: Some(s),
            name: s.to_string(),
        })
    }
    /// `ρ(s) = s`.
    #[staticmethod]
    fn trivial() -> Self {
        Self::of(TrivialLoss, Some(LossSpec::Trivial), "trivial".into())
    }
    /// Huber: `s` for `s ≤ a²`, `2a√s − a²` beyond.
    #[staticmethod]
    fn huber(a: f64) -> PyResult<Self> {
        let l = HuberLoss::try_new(a).ok_or_else(|| bad_scale("huber", a))?;
        Ok(Self::of(l, Some(LossSpec::Huber(l)), format!("huber:{a}")))
    }
    /// Soft L1: `2a²(√(1 + s/a²) − 1)`.
    #[staticmethod]
    fn soft_l1(a: f64) -> PyResult<Self> {
        let l = SoftLOneLoss::try_new(a).ok_or_else(|| bad_scale("soft_l1", a))?;
        Ok(Self::of(
            l,
            Some(LossSpec::SoftLOne(l)),
            format!("soft_l1:{a}"),
        ))
    }
    /// Cauchy: `a² log(1 + s/a²)`.
    #[staticmethod]
    fn cauchy(a: f64) -> PyResult<Self> {
        let l = CauchyLoss::try_new(a).ok_or_else(|| bad_scale("cauchy", a))?;
        Ok(Self::of(
            l,
            Some(LossSpec::Cauchy(l)),
            format!("cauchy:{a}"),
        ))
    }
    /// Arctan: `a atan(s/a)`.
    #[staticmethod]
    fn arctan(a: f64) -> PyResult<Self> {
        let l = ArctanLoss::try_new(a).ok_or_else(|| bad_scale("arctan", a))?;
        Ok(Self::of(
            l,
            Some(LossSpec::Arctan(l)),
            format!("arctan:{a}"),
        ))
    }
    /// Tolerant: `b log(1 + e^{(s−a)/b}) − b log(1 + e^{−a/b})`.
    #[staticmethod]
    fn tolerant(a: f64, b: f64) -> PyResult<Self> {
        let l = TolerantLoss::try_new(a, b).ok_or_else(|| {
            FactorGraphError::new_err(format!("tolerant: need a ≥ 0 and b > 0, got {a}, {b}"))
        })?;
        Ok(Self::of(
            l,
            Some(LossSpec::Tolerant(l)),
            format!("tolerant:{a},{b}"),
        ))
    }
    /// Tukey's biweight with scale `a`.
    #[staticmethod]
    fn tukey(a: f64) -> PyResult<Self> {
        let l = TukeyLoss::try_new(a).ok_or_else(|| bad_scale("tukey", a))?;
        Ok(Self::of(l, Some(LossSpec::Tukey(l)), format!("tukey:{a}")))
    }
    /// `a · ρ(s)` (`inner = None`: `a · s`).
    #[staticmethod]
    #[pyo3(signature = (inner, a))]
    fn scaled(inner: Option<PyRef<'_, PyLoss>>, a: f64) -> PyResult<Self> {
        let name = format!(
            "scaled({}, {a})",
            inner.as_ref().map_or("trivial", |l| l.name.as_str())
        );
        let l = ScaledLoss::try_new(inner.map(|l| l.inner.clone()), a)
            .ok_or_else(|| bad_scale("scaled", a))?;
        Ok(Self::of(l, None, name))
    }
    /// `f(g(s))`.
    #[staticmethod]
    fn composed(f: PyRef<'_, PyLoss>, g: PyRef<'_, PyLoss>) -> Self {
        let name = format!("composed({}, {})", f.name, g.name);
        Self::of(
            ComposedLoss::new(f.inner.clone(), g.inner.clone()),
            None,
            name,
        )
    }
    /// `[ρ(s), ρ'(s), ρ''(s)]`.
    fn evaluate(&self, s: f64) -> [f64; 3] {
        self.inner.evaluate(s)
    }
    fn __repr__(&self) -> String {
        format!("Loss({})", self.name)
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
