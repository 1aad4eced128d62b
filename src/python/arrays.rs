//! Argument extraction shared by the feature and physics bindings: any
//! float64-convertible array-like (C- or F-ordered, sliced, a list) of an
//! expected shape, borrowed when it is a C-contiguous float64 array and
//! copied into rows otherwise; TypeError / ValueError naming the argument.

use std::borrow::Cow;

use numpy::ndarray::Array2;
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLikeDyn, PyArrayMethods};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use super::errors::describe;

/// A float64 view of an array-like argument (converted when it is not one).
pub(super) type Float<'py> = PyArrayLikeDyn<'py, f64, AllowTypeChange>;

/// `obj` as a float64 array (TypeError naming `name` and the `expected` shape).
pub(super) fn float_array<'py>(
    name: &str,
    obj: &Bound<'py, PyAny>,
    expected: &str,
) -> PyResult<PyArrayLikeDyn<'py, f64, AllowTypeChange>> {
    obj.extract::<PyArrayLikeDyn<'py, f64, AllowTypeChange>>()
        .map_err(|_| {
            PyTypeError::new_err(format!(
                "{name}: expected a float64 array of shape {expected}, got {}",
                describe(obj)
            ))
        })
}

/// The rows of an (M, N) array: borrowed when C-contiguous, else copied.
pub(super) fn rows_of<'a, const N: usize>(
    name: &str,
    arr: &'a Float<'_>,
) -> PyResult<Cow<'a, [[f64; N]]>> {
    let view = arr.as_array();
    if view.ndim() != 2 || view.shape()[1] != N {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape (M, {N}), got {:?}",
            view.shape()
        )));
    }
    if let Some(flat) = view.to_slice() {
        let (rows, rest) = flat.as_chunks::<N>();
        if rest.is_empty() {
            return Ok(Cow::Borrowed(rows));
        }
    }
    let mut out = vec![[0.0; N]; view.shape()[0]];
    for (row, src) in out.iter_mut().zip(view.outer_iter()) {
        for (d, s) in row.iter_mut().zip(src.iter()) {
            *d = *s;
        }
    }
    Ok(Cow::Owned(out))
}

/// The values of an (M,) array: borrowed when contiguous, else copied.
pub(super) fn column_of<'a>(name: &str, arr: &'a Float<'_>) -> PyResult<Cow<'a, [f64]>> {
    let view = arr.as_array();
    if view.ndim() != 1 {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape (M,), got {:?}",
            view.shape()
        )));
    }
    Ok(match view.to_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(view.iter().copied().collect()),
    })
}

/// The rows of an (M, N) array-like, owned.
pub(super) fn rows<const N: usize>(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<[f64; N]>> {
    let arr = float_array(name, obj, &format!("(M, {N})"))?;
    Ok(rows_of::<N>(name, &arr)?.into_owned())
}

/// One (N,) vector (a contiguous float64 array is read as it is: the per-sample
/// calls of the streams take this path).
pub(super) fn vector<const N: usize>(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<[f64; N]> {
    if let Ok(arr) = obj.cast::<PyArray1<f64>>() {
        if let Ok(ro) = arr.try_readonly() {
            if let Ok(Ok(out)) = ro.as_slice().map(<[f64; N]>::try_from) {
                return Ok(out);
            }
        }
    }
    let expected = format!("({N},)");
    let arr = float_array(name, obj, &expected)?;
    let view = arr.as_array();
    if view.shape() != [N] {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape {expected}, got {:?}",
            view.shape()
        )));
    }
    let mut out = [0.0; N];
    for (d, s) in out.iter_mut().zip(view.iter()) {
        *d = *s;
    }
    Ok(out)
}

/// An (M,) array-like of any length, owned.
pub(super) fn column(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    let arr = float_array(name, obj, "(M,)")?;
    Ok(column_of(name, &arr)?.into_owned())
}

/// An (M, C) matrix as row-major values and M (C fixed when given).
pub(super) fn matrix(
    name: &str,
    obj: &Bound<'_, PyAny>,
    cols: usize,
) -> PyResult<(Vec<f64>, usize)> {
    let expected = format!("(M, {cols})");
    let arr = float_array(name, obj, &expected)?;
    let view = arr.as_array();
    if view.ndim() != 2 || view.shape()[1] != cols {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape {expected}, got {:?}",
            view.shape()
        )));
    }
    Ok((view.iter().copied().collect(), view.shape()[0]))
}

/// A new (M, C) float64 array from row-major values.
pub(super) fn to_array2(
    py: Python<'_>,
    data: Vec<f64>,
    cols: usize,
) -> PyResult<Bound<'_, PyArray2<f64>>> {
    let rows = data.len().checked_div(cols).unwrap_or(0);
    let arr = Array2::from_shape_vec((rows, cols), data)
        .map_err(|e| PyValueError::new_err(format!("internal shape error: {e}")))?;
    Ok(arr.into_pyarray(py))
}

/// A new (M, N) float64 array from rows.
pub(super) fn rows_to_array2<const N: usize>(
    py: Python<'_>,
    rows: Vec<[f64; N]>,
) -> PyResult<Bound<'_, PyArray2<f64>>> {
    to_array2(py, rows.into_flattened(), N)
}
