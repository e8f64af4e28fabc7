//! numpy arrays in and out: the checks every array argument goes through (shape and dtype, with a
//! `ValueError` naming the expected shape) and the arrays results are returned as.
//!
//! In: a float32 C-contiguous array is used in place (no copy); a strided one is made contiguous;
//! a non-array (a list) is converted with the dtype asked for; an array of another dtype is an
//! error (grove's states are float32, and a silent cast would round float64 states). Integer and
//! boolean vectors are converted (copied: they are `[B]`).
//!
//! Out: new arrays that own their data (`Vec`s handed to numpy without a copy).

use numpy::ndarray::Array2;
use numpy::prelude::*;
use numpy::{PyArray1, PyArray2, PyArrayDescr, PyArrayDyn, PyReadonlyArray2, PyUntypedArray};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyString};

/// The `numpy` module (imported once).
pub fn numpy(py: Python<'_>) -> PyResult<&Bound<'_, PyModule>> {
    static NUMPY: PyOnceLock<Py<PyModule>> = PyOnceLock::new();
    NUMPY
        .get_or_try_init(py, || py.import("numpy").map(Bound::unbind))
        .map(|m| m.bind(py))
}

/// `numpy.asarray(obj)` (with `dtype` when given) as an untyped array.
fn as_array<'py>(
    obj: &Bound<'py, PyAny>,
    dtype: Option<&str>,
    what: &str,
    expected: &dyn Fn() -> String,
) -> PyResult<Bound<'py, PyUntypedArray>> {
    if let Ok(a) = obj.cast::<PyUntypedArray>() {
        return Ok(a.clone());
    }
    let py = obj.py();
    let kwargs = PyDict::new(py);
    if let Some(d) = dtype {
        kwargs.set_item("dtype", d)?;
    }
    let arr = numpy(py)?
        .call_method("asarray", (obj,), Some(&kwargs))
        .map_err(|e| {
            PyValueError::new_err(format!(
                "{what} must be an array {}; could not convert {}: {e}",
                expected(),
                type_name(obj)
            ))
        })?;
    arr.cast_into::<PyUntypedArray>()
        .map_err(|_| PyTypeError::new_err(format!("{what}: numpy.asarray gave no array")))
}

/// `shape` as `2, 3` (for messages; made only when one is).
fn dims_text(shape: &[usize]) -> String {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    dims.join(", ")
}

/// The name of an object's type, for messages.
pub fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// An array's shape written as numpy writes it: `(3, 4)`.
fn shape_text(a: &Bound<'_, PyUntypedArray>) -> String {
    let dims: Vec<String> = a.shape().iter().map(|d| d.to_string()).collect();
    match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    }
}

fn dtype_text(d: &Bound<'_, PyArrayDescr>) -> String {
    d.str()
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// A float32 `[rows, cols]` array, borrowed read-only (in place when it is C-contiguous float32).
/// `rows: None` accepts any row count. `symbols` names the shape (`[B, S]`).
pub fn f32_matrix<'py>(
    obj: &Bound<'py, PyAny>,
    what: &str,
    symbols: &str,
    rows: Option<usize>,
    cols: usize,
) -> PyResult<PyReadonlyArray2<'py, f32>> {
    let py = obj.py();
    let expected = || match rows {
        Some(r) => format!("of float32 with shape {symbols} = [{r}, {cols}]"),
        None => format!("of float32 with shape {symbols} = [*, {cols}]"),
    };
    let arr = as_array(obj, Some("float32"), what, &expected)?;
    let dtype = arr.dtype();
    if !dtype.is_equiv_to(&numpy::dtype::<f32>(py)) {
        return Err(PyValueError::new_err(format!(
            "{what} must be an array {}; got dtype {}: pass `{what}.astype(numpy.float32)`",
            expected(),
            dtype_text(&dtype)
        )));
    }
    let shape = arr.shape();
    let fits = shape.len() == 2 && shape[1] == cols && rows.is_none_or(|r| shape[0] == r);
    if !fits {
        return Err(PyValueError::new_err(format!(
            "{what} must be an array {}; got shape {}",
            expected(),
            shape_text(&arr)
        )));
    }
    let arr = if arr.is_c_contiguous() {
        arr
    } else {
        numpy(py)?
            .call_method1("ascontiguousarray", (arr,))?
            .cast_into::<PyUntypedArray>()
            .map_err(|_| PyTypeError::new_err(format!("{what}: not an array")))?
    };
    let typed = arr
        .cast_into::<PyArray2<f32>>()
        .map_err(|_| PyTypeError::new_err(format!("{what} must be float32")))?;
    typed
        .try_readonly()
        .map_err(|e| PyValueError::new_err(format!("{what}: {e}")))
}

/// Checks that `arr` is a `[n]` vector whose dtype kind is one of `kinds` (numpy's `dtype.kind`);
/// errors name `what`, the `expected` form and, for a wrong dtype, `dtype_hint`.
fn check_vector(
    arr: &Bound<'_, PyUntypedArray>,
    what: &str,
    n: usize,
    kinds: &[u8],
    expected: &dyn Fn() -> String,
    dtype_hint: &str,
) -> PyResult<()> {
    let dtype = arr.dtype();
    if !kinds.contains(&dtype.kind()) {
        return Err(PyValueError::new_err(format!(
            "{what} must be an array {}; got dtype {}{dtype_hint}",
            expected(),
            dtype_text(&dtype)
        )));
    }
    if arr.shape() != [n] {
        return Err(PyValueError::new_err(format!(
            "{what} must be an array {}; got shape {}",
            expected(),
            shape_text(arr)
        )));
    }
    Ok(())
}

/// A `[n]` vector of non-negative integers (any integer dtype) as `u32`, each below `bound`;
/// `index_name` names an entry in errors (`tree`, `env`).
pub fn index_vector(
    obj: &Bound<'_, PyAny>,
    what: &str,
    n: usize,
    bound: usize,
    index_name: &str,
) -> PyResult<Vec<u32>> {
    let expected = || format!("of integers with shape [{n}]");
    let arr = as_array(obj, None, what, &expected)?;
    check_vector(&arr, what, n, b"iu", &expected, "")?;
    let wide = arr.call_method1("astype", ("int64",))?;
    let wide = wide
        .cast_into::<PyArray1<i64>>()
        .map_err(|_| PyTypeError::new_err(format!("{what}: not an integer array")))?;
    let ro = wide.readonly();
    let values = ro
        .as_slice()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    let mut out = Vec::with_capacity(n);
    for (i, &v) in values.iter().enumerate() {
        if v < 0 || v as u64 >= bound as u64 {
            return Err(PyValueError::new_err(format!(
                "{what}[{i}] = {v} is out of range for {index_name} {i}: valid values are 0..{bound}"
            )));
        }
        out.push(v as u32);
    }
    Ok(out)
}

/// A `[n]` boolean vector (dtype bool; a list is converted).
pub fn bool_vector(obj: &Bound<'_, PyAny>, what: &str, n: usize) -> PyResult<Vec<bool>> {
    let expected = || format!("of bool with shape [{n}]");
    let arr = as_array(obj, Some("bool"), what, &expected)?;
    let hint = format!(": pass `{what}.astype(bool)`");
    check_vector(&arr, what, n, b"b", &expected, &hint)?;
    arr.call_method0("tolist")?.extract::<Vec<bool>>()
}

/// A floating-point array returned by Python code (an evaluator): any float dtype, converted to
/// contiguous float32, with exactly `shape`; copied into `out`.
pub fn copy_float_output(
    obj: &Bound<'_, PyAny>,
    what: &str,
    symbols: &str,
    shape: &[usize],
    out: &mut [f32],
) -> PyResult<()> {
    let py = obj.py();
    let expected = || format!("of floats with shape {symbols} = [{}]", dims_text(shape));
    let arr = as_array(obj, None, what, &expected)?;
    let dtype = arr.dtype();
    if dtype.kind() != b'f' {
        return Err(PyValueError::new_err(format!(
            "{what} must be an array {}; got dtype {}",
            expected(),
            dtype_text(&dtype)
        )));
    }
    if arr.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "{what} must be an array {}; got shape {}",
            expected(),
            shape_text(&arr)
        )));
    }
    // The common case (a C-contiguous float32 array: what a NumPy or torch callback returns)
    // is read in place: no conversion call, no reshape (a few microseconds per output, per wave).
    if let Ok(f) = arr.cast::<PyArrayDyn<f32>>()
        && f.is_c_contiguous()
        && let Ok(ro) = f.try_readonly()
        && let Ok(values) = ro.as_slice()
    {
        out.copy_from_slice(values);
        return Ok(());
    }
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", "float32")?;
    let c = numpy(py)?.call_method("ascontiguousarray", (arr,), Some(&kwargs))?;
    let c = c
        .cast_into::<PyUntypedArray>()
        .map_err(|_| PyTypeError::new_err(format!("{what}: not an array")))?;
    // A 0-d or n-d array: view it flat.
    let flat = c.call_method1("reshape", (-1,))?;
    let flat = flat
        .cast_into::<PyArray1<f32>>()
        .map_err(|_| PyTypeError::new_err(format!("{what}: not float32 after conversion")))?;
    let ro = flat.readonly();
    let values = ro
        .as_slice()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    out.copy_from_slice(values);
    Ok(())
}

/// A boolean array returned by Python code (a model's legal actions): dtype bool (an integer
/// array is read as nonzero = true), with exactly `shape`; copied into `out`.
pub fn copy_bool_output(
    obj: &Bound<'_, PyAny>,
    what: &str,
    symbols: &str,
    shape: &[usize],
    out: &mut [bool],
) -> PyResult<()> {
    let expected = || format!("of bool with shape {symbols} = [{}]", dims_text(shape));
    let arr = as_array(obj, None, what, &expected)?;
    if !b"biu".contains(&arr.dtype().kind()) {
        return Err(PyValueError::new_err(format!(
            "{what} must be an array {}; got dtype {}",
            expected(),
            dtype_text(&arr.dtype())
        )));
    }
    if arr.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "{what} must be an array {}; got shape {}",
            expected(),
            shape_text(&arr)
        )));
    }
    let flat = arr
        .call_method1("astype", ("uint8",))?
        .call_method1("reshape", (-1,))?;
    let flat = flat
        .cast_into::<PyArray1<u8>>()
        .map_err(|_| PyTypeError::new_err(format!("{what}: not an array after conversion")))?;
    let ro = flat.readonly();
    let values = ro
        .as_slice()
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    for (o, &v) in out.iter_mut().zip(values) {
        *o = v != 0;
    }
    Ok(())
}

/// A `[n]` array owning `v`.
pub fn vec1<'py, T: numpy::Element>(py: Python<'py>, v: Vec<T>) -> Bound<'py, PyAny> {
    PyArray1::from_vec(py, v).into_any()
}

/// A `[rows, cols]` array owning `v` (`rows * cols` values, row-major).
pub fn vec2<'py, T: numpy::Element>(
    py: Python<'py>,
    v: Vec<T>,
    rows: usize,
    cols: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let a = Array2::from_shape_vec((rows, cols), v)
        .map_err(|e| PyValueError::new_err(format!("internal shape error: {e}")))?;
    Ok(PyArray2::from_owned_array(py, a).into_any())
}

/// `json.loads(text)`.
pub fn json_loads<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?
        .call_method1("loads", (PyString::new(py, text),))
}

/// `json.dumps(obj)` (for dict arguments that become serde values).
pub fn json_dumps(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<String> {
    let py = obj.py();
    py.import("json")?
        .call_method1("dumps", (obj,))
        .map_err(|e| {
            PyTypeError::new_err(format!(
                "{what} must be JSON-like (a dict of numbers, strings, lists, dicts): {e}"
            ))
        })?
        .extract::<String>()
}
