//! `Loss`: the robust losses and their spec strings.

use std::sync::Arc;

use factorgraph::loss::{
    ArctanLoss, CauchyLoss, ComposedLoss, HuberLoss, LossSpec, ScaledLoss, SoftLOneLoss,
    TolerantLoss, TrivialLoss, TukeyLoss,
};
use factorgraph::LossFunction;
use pyo3::prelude::*;

use crate::FactorGraphError;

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
