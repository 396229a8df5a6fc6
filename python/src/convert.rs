//! Conversions between Python objects and Rust values: errors, NumPy arrays, and option structs
//! through their serde form (so that every field of a Rust options struct is a Python keyword,
//! with the Rust validation message on a bad one).

use std::sync::Mutex;

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::FactorGraphError;

/// A Rust error as a `factorgraph.FactorGraphError` carrying the Rust message.
pub(crate) fn err<E: std::fmt::Display>(e: E) -> PyErr {
    FactorGraphError::new_err(e.to_string())
}

/// The first exception raised by a Python callback (custom residual) while Rust code ran
/// without the GIL; the solver saw `false` ("cannot evaluate here"), the caller re-raises it.
static CALLBACK_ERROR: Mutex<Option<PyErr>> = Mutex::new(None);

/// Records an exception of a Python callback (keeps the first one).
pub(crate) fn record_callback_error(e: PyErr) {
    if let Ok(mut slot) = CALLBACK_ERROR.lock() {
        if slot.is_none() {
            *slot = Some(e);
        }
    }
}

/// Clears the recorded callback exception (before a call into Rust).
pub(crate) fn clear_callback_error() {
    if let Ok(mut slot) = CALLBACK_ERROR.lock() {
        *slot = None;
    }
}

/// Takes the recorded callback exception, if any.
pub(crate) fn take_callback_error() -> Option<PyErr> {
    CALLBACK_ERROR.lock().ok().and_then(|mut s| s.take())
}

/// `Err` with the callback's own exception if one was raised, else `result` (mapped).
pub(crate) fn with_callback_error<T, E: std::fmt::Display>(result: Result<T, E>) -> PyResult<T> {
    if let Some(e) = take_callback_error() {
        return Err(e);
    }
    result.map_err(err)
}

/// Any array-like of floats as a contiguous `Vec<f64>` (NumPy arrays are read directly).
pub(crate) fn vec_f64(obj: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    if let Ok(a) = obj.cast::<PyArray1<f64>>() {
        let r = a.readonly();
        return Ok(match r.as_slice() {
            Ok(s) => s.to_vec(),
            Err(_) => r.as_array().to_vec(),
        });
    }
    if let Ok(v) = obj.extract::<Vec<f64>>() {
        return Ok(v);
    }
    let np = obj.py().import("numpy")?;
    let a = np.call_method1("ascontiguousarray", (obj, "float64"))?;
    let a = a.call_method1("reshape", (-1,))?;
    let a = a.cast::<PyArray1<f64>>()?;
    Ok(a.readonly().as_array().to_vec())
}

/// A fixed-size float array from an array-like, with a clear message on a size mismatch.
pub(crate) fn array_f64<const N: usize>(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<[f64; N]> {
    let v = vec_f64(obj)?;
    v.as_slice().try_into().map_err(|_| {
        FactorGraphError::new_err(format!("{what}: expected {N} values, got {}", v.len()))
    })
}

/// A 2-D array-like as `(rows, cols, row-major values)`; a 1-D one is one row.
pub(crate) fn matrix_f64(obj: &Bound<'_, PyAny>) -> PyResult<(usize, usize, Vec<f64>)> {
    let np = obj.py().import("numpy")?;
    let a = np.call_method1("ascontiguousarray", (obj, "float64"))?;
    let a = if a.getattr("ndim")?.extract::<usize>()? == 1 {
        a.call_method1("reshape", (1, -1))?
    } else {
        a
    };
    let a = a.cast::<PyArray2<f64>>().map_err(|_| {
        FactorGraphError::new_err("expected a 1-D or 2-D array of floats".to_string())
    })?;
    let shape = a.shape();
    let (rows, cols) = (shape[0], shape[1]);
    Ok((
        rows,
        cols,
        a.readonly().as_array().iter().copied().collect(),
    ))
}

/// An `n × 3` array-like as rows of 3-vectors.
pub(crate) fn rows3(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<nalgebra::Vector3<f64>>> {
    let (rows, cols, v) = matrix_f64(obj)?;
    if cols != 3 {
        return Err(FactorGraphError::new_err(format!(
            "{what}: expected an n × 3 array, got {rows} × {cols}"
        )));
    }
    Ok(v.chunks_exact(3)
        .map(|c| nalgebra::Vector3::new(c[0], c[1], c[2]))
        .collect())
}

/// An `n × 2` array-like as rows of 2-vectors.
pub(crate) fn rows2(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<nalgebra::Vector2<f64>>> {
    let (rows, cols, v) = matrix_f64(obj)?;
    if cols != 2 {
        return Err(FactorGraphError::new_err(format!(
            "{what}: expected an n × 2 array, got {rows} × {cols}"
        )));
    }
    Ok(v.chunks_exact(2)
        .map(|c| nalgebra::Vector2::new(c[0], c[1]))
        .collect())
}

/// A 1-D NumPy array (takes the vector: no copy of the data).
pub(crate) fn np1<'py>(py: Python<'py>, v: Vec<f64>) -> Bound<'py, PyArray1<f64>> {
    v.into_pyarray(py)
}

/// A 2-D NumPy array from row-major values.
pub(crate) fn np2<'py>(
    py: Python<'py>,
    rows: usize,
    cols: usize,
    v: Vec<f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let a = Array2::from_shape_vec((rows, cols), v).map_err(err)?;
    Ok(a.into_pyarray(py))
}

/// A 2-D NumPy array from an nalgebra matrix.
pub(crate) fn np_mat<'py, R: nalgebra::Dim, C: nalgebra::Dim, S>(
    py: Python<'py>,
    m: &nalgebra::Matrix<f64, R, C, S>,
) -> PyResult<Bound<'py, PyArray2<f64>>>
where
    S: nalgebra::RawStorage<f64, R, C>,
{
    let (rows, cols) = m.shape();
    let mut v = Vec::with_capacity(rows * cols);
    for r in 0..rows {
        for c in 0..cols {
            v.push(m[(r, c)]);
        }
    }
    np2(py, rows, cols, v)
}

/// A serialisable Rust value as plain Python data (dicts, lists, floats, strings).
pub(crate) fn to_py<'py, T: Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    let s = serde_json::to_string(value).map_err(err)?;
    py.import("json")?.call_method1("loads", (s,))
}

/// `base` with the fields given in `kwargs` replaced (nested dicts merge into nested structs).
///
/// Unknown keys are an error naming the known ones. String values of enum fields may be given
/// in the Rust spelling (`"SparseSchur"`) or in kebab/snake case (`"sparse-schur"`,
/// `"sparse_schur"`).
pub(crate) fn merge_kwargs<T: Serialize + DeserializeOwned>(
    py: Python<'_>,
    base: &T,
    kwargs: Option<&Bound<'_, PyDict>>,
) -> PyResult<T> {
    let mut value = serde_json::to_value(base).map_err(err)?;
    if let Some(kw) = kwargs {
        if !kw.is_empty() {
            let s: String = py.import("json")?.call_method1("dumps", (kw,))?.extract()?;
            let patch: serde_json::Value = serde_json::from_str(&s).map_err(err)?;
            merge(&mut value, patch, "")?;
        }
    }
    serde_json::from_value(value).map_err(err)
}

fn merge(base: &mut serde_json::Value, patch: serde_json::Value, path: &str) -> PyResult<()> {
    use serde_json::Value;
    match (base, patch) {
        (Value::Object(b), Value::Object(p)) => {
            for (k, v) in p {
                let full = if path.is_empty() {
                    k.clone()
                } else {
                    format!("{path}.{k}")
                };
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v, &full)?,
                    None => {
                        let known: Vec<&str> = b.keys().map(String::as_str).collect();
                        return Err(FactorGraphError::new_err(format!(
                            "unknown option `{full}`; known: {}",
                            known.join(", ")
                        )));
                    }
                }
            }
            Ok(())
        }
        (Value::String(old), Value::String(s))
            if old.chars().next().is_some_and(char::is_uppercase) =>
        {
            *old = camel_case(&s);
            Ok(())
        }
        (slot, v) => {
            *slot = v;
            Ok(())
        }
    }
}

/// `sparse-schur` / `sparse_schur` → `SparseSchur`; a name already in camel case is kept.
/// Short aliases: `lm` → `LevenbergMarquardt`, `dense-cholesky` → `DenseNormalCholesky`,
/// `sparse-cholesky` → `SparseNormalCholesky`, `nd` → `NestedDissection`.
pub(crate) fn camel_case(s: &str) -> String {
    match s {
        "lm" => return "LevenbergMarquardt".into(),
        "dense-cholesky" | "dense_cholesky" => return "DenseNormalCholesky".into(),
        "sparse-cholesky" | "sparse_cholesky" => return "SparseNormalCholesky".into(),
        "nd" => return "NestedDissection".into(),
        _ => {}
    }
    if !s.contains(['-', '_']) && s.chars().next().is_some_and(char::is_uppercase) {
        return s.to_string();
    }
    s.split(['-', '_'])
        .map(|w| {
            let mut c = w.chars();
            match c.next() {
                Some(f) => f.to_uppercase().chain(c).collect::<String>(),
                None => String::new(),
            }
        })
        .collect()
}
