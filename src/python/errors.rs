//! Mapping of core errors to Python exceptions, and argument extraction whose
//! errors name the argument.
//!
//! pyo3 prefixes the name of an argument only to the TypeErrors of its own
//! extraction; an int too large for (or below) the Rust type surfaces as a bare
//! `OverflowError: int too big to convert`. The extractors below turn that
//! into a ValueError that names the argument and its range.

use numpy::PyUntypedArrayMethods;
use pyo3::exceptions::{PyOverflowError, PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyString};
use pyo3::PyErr;

use crate::error::Error;

pyo3::create_exception!(
    snmnn,
    TrainingError,
    PyRuntimeError,
    "Training failed numerically (a loss or weight became non-finite)."
);

impl From<Error> for PyErr {
    fn from(err: Error) -> PyErr {
        match err {
            Error::Diverged { .. } | Error::Numerical(_) => TrainingError::new_err(err.to_string()),
            _ => PyValueError::new_err(err.to_string()),
        }
    }
}

/// The type name of `obj` for messages ("float", "str", ...).
pub(crate) fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "object".into())
}

/// `obj` for a shape or dtype message: "a float32 array of shape [3, 2]" for
/// an array, its type name otherwise.
pub(crate) fn describe(obj: &Bound<'_, PyAny>) -> String {
    if let Ok(arr) = obj.cast::<numpy::PyUntypedArray>() {
        format!("a {} array of shape {:?}", arr.dtype(), arr.shape())
    } else {
        type_name(obj)
    }
}

/// `obj` for a message, shortened to 60 characters.
fn shown(obj: &Bound<'_, PyAny>) -> String {
    let s = obj
        .repr()
        .map(|r| r.to_string())
        .unwrap_or_else(|_| type_name(obj));
    match s.char_indices().nth(60) {
        Some((i, _)) => format!("{}...", &s[..i]),
        None => s,
    }
}

/// An int argument in `[0, max]` (`max` the Rust type's largest value): a
/// TypeError naming `name` for a non-int (a bool or a float included), a
/// ValueError naming it and the range for an int outside it.
fn uint_arg<'py, T: FromPyObjectOwned<'py>>(
    name: &str,
    obj: &Bound<'py, PyAny>,
    max: u64,
) -> PyResult<T> {
    if obj.is_instance_of::<PyBool>() {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected an int, got a bool ({})",
            shown(obj)
        )));
    }
    match obj.extract::<T>() {
        Ok(v) => Ok(v),
        Err(e) => {
            let e: PyErr = e.into();
            if e.is_instance_of::<PyOverflowError>(obj.py()) {
                Err(PyValueError::new_err(format!(
                    "{name}: expected an int in [0, {max}], got {}",
                    shown(obj)
                )))
            } else {
                Err(PyTypeError::new_err(format!(
                    "{name}: expected an int, got {} ({})",
                    type_name(obj),
                    shown(obj)
                )))
            }
        }
    }
}

/// A non-negative int argument that fits in `usize`.
pub(crate) fn usize_arg(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<usize> {
    uint_arg(name, obj, usize::MAX as u64)
}

/// A non-negative int argument that fits in `u64`.
pub(crate) fn u64_arg(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<u64> {
    uint_arg(name, obj, u64::MAX)
}

/// A sequence of non-negative ints; errors name the entry (`name[i]`).
pub(crate) fn usize_list_arg(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<usize>> {
    if obj.is_instance_of::<PyString>() {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected a sequence of ints, got a str ({})",
            shown(obj)
        )));
    }
    let items = obj.try_iter().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected a sequence of ints, got {} ({})",
            type_name(obj),
            shown(obj)
        ))
    })?;
    let mut out = Vec::new();
    for (i, item) in items.enumerate() {
        out.push(usize_arg(&format!("{name}[{i}]"), &item?)?);
    }
    Ok(out)
}

/// [`usize_list_arg`] or None.
pub(crate) fn opt_usize_list_arg(
    name: &str,
    obj: Option<&Bound<'_, PyAny>>,
) -> PyResult<Option<Vec<usize>>> {
    match obj {
        Some(o) if !o.is_none() => usize_list_arg(name, o).map(Some),
        _ => Ok(None),
    }
}

/// A float argument (an int is converted): a TypeError naming `name` for
/// anything else, a ValueError for an int too large for a float64.
pub(crate) fn f64_arg(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<f64> {
    match obj.extract::<f64>() {
        Ok(v) => Ok(v),
        Err(e) if e.is_instance_of::<PyOverflowError>(obj.py()) => Err(PyValueError::new_err(
            format!("{name}: {} is too large for a float64", shown(obj)),
        )),
        Err(_) => Err(PyTypeError::new_err(format!(
            "{name}: expected a float, got {} ({})",
            type_name(obj),
            shown(obj)
        ))),
    }
}

/// [`f64_arg`] or None.
pub(crate) fn opt_f64_arg(name: &str, obj: Option<&Bound<'_, PyAny>>) -> PyResult<Option<f64>> {
    match obj {
        Some(o) if !o.is_none() => f64_arg(name, o).map(Some),
        _ => Ok(None),
    }
}

/// A sequence of floats; errors name the entry (`name[i]`).
pub(crate) fn f64_list_arg(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    if obj.is_instance_of::<PyString>() {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected a sequence of floats, got a str ({})",
            shown(obj)
        )));
    }
    let items = obj.try_iter().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected a sequence of floats, got {} ({})",
            type_name(obj),
            shown(obj)
        ))
    })?;
    let mut out = Vec::new();
    for (i, item) in items.enumerate() {
        out.push(f64_arg(&format!("{name}[{i}]"), &item?)?);
    }
    Ok(out)
}
