//! `Manifold`: the built-in manifolds, shared between Python objects and Rust problems.

use std::sync::Arc;

use factorgraph::manifold::{
    Euclidean, Perturbation, ProductManifold, QuaternionManifold, QuaternionOrder, Se2Manifold,
    Se2Retraction, Se3Manifold, Se3Retraction, SphereManifold, SubsetManifold,
};
use factorgraph::Manifold;
use numpy::{PyArray1, PyArray2};
use pyo3::prelude::*;

use crate::convert::{np1, np2, vec_f64};
use crate::FactorGraphError;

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
    pub(crate) name: String,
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
