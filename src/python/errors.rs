//! Mapping of core errors to Python exceptions.

use pyo3::exceptions::{PyRuntimeError, PyValueError};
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
