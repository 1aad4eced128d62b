//! snmnn: spectrally normalised memory neuron networks for GPS-denied
//! multirotor position estimation.
//!
//! The crate is a pure-Rust numeric core (no Python in it); the optional
//! `python` feature adds the pyo3 binding layer in `src/python/`, which is the
//! only place that knows about Python.

pub mod aligned;
pub mod attitude;
pub mod error;
pub mod features;
pub mod geodesy;
pub(crate) mod linalg;
pub mod mnn;
pub mod odometry;
pub mod physics;
pub mod rng;
pub mod sim;
pub mod spectral;

#[cfg(feature = "python")]
mod python;

pub use error::{Error, Result};
