//! The one error type of the numeric core.

/// Everything a caller of the core can get wrong, and the numerical failures
/// the core detects instead of returning garbage.
#[non_exhaustive]
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// An array has the wrong shape or length.
    #[error("{name}: expected shape {expected}, got {got}")]
    Shape {
        name: String,
        expected: String,
        got: String,
    },
    /// An argument is outside its domain (a negative gain, latitude > 90 deg, ...).
    #[error("{name}: {reason}")]
    InvalidArgument { name: String, reason: String },
    /// An input contains NaN or infinity.
    #[error("{name}: non-finite value (NaN or inf) at flat index {index}")]
    NonFinite { name: String, index: usize },
    /// Training produced a non-finite loss or weight.
    #[error("training diverged in epoch {epoch} at sample {sample}: the loss or a weight became non-finite")]
    Diverged { epoch: usize, sample: usize },
    /// Any other numerical failure (a solver that did not converge, ...).
    #[error("numerical failure: {0}")]
    Numerical(String),
}

/// Result alias used across the core.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// Shorthand for [`Error::Shape`].
    pub fn shape(name: &str, expected: impl Into<String>, got: impl Into<String>) -> Self {
        Error::Shape {
            name: name.to_string(),
            expected: expected.into(),
            got: got.into(),
        }
    }

    /// Shorthand for [`Error::InvalidArgument`].
    pub fn invalid(name: &str, reason: impl Into<String>) -> Self {
        Error::InvalidArgument {
            name: name.to_string(),
            reason: reason.into(),
        }
    }
}

/// Returns an error naming `name` and the first non-finite entry of `values`.
pub fn check_finite(name: &str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Error::NonFinite {
            name: name.to_string(),
            index,
        }),
        None => Ok(()),
    }
}

/// Returns an error naming `name` unless `v` is finite and > 0.
pub fn check_positive(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            name,
            format!("must be positive and finite, got {v}"),
        ))
    }
}

/// Returns an error naming `name` unless `v` is finite and >= 0.
pub fn check_non_negative(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            name,
            format!("must be >= 0 and finite, got {v}"),
        ))
    }
}
