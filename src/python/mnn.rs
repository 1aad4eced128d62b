//! Python bindings of the memory neuron network (`snmnn._core.Mnn`).
//!
//! # Threads
//!
//! The class is `frozen`: no method borrows the Python object mutably, so
//! calls from several threads never fail with "Already borrowed". The network
//! sits behind a read-write lock and the streaming memory behind a mutex of
//! its own:
//!
//! * `predict`, `predict_free`, `step`, `spectral_norms`, `lipschitz_bound`,
//!   `get_params` and `config` only read the network: any number of them run
//!   at once (the long ones with the GIL released), each prediction with a
//!   memory of its own, stored as the streaming memory when it ends.
//! * `fit_epoch`, `fit_epoch_multistep`, `multistep_loss` and `set_params`
//!   change it: each waits for the readers of the moment and runs alone.
//! * `step` and `reset` share the one streaming memory: each call is atomic,
//!   but steps from several threads interleave into one sequence.
//!
//! Locks are always taken network first, memory second, and never held while
//! waiting for the GIL (a holder needs no Python), so no two calls deadlock.

use std::borrow::Cow;
use std::collections::HashSet;
use std::sync::{Mutex, RwLock, TryLockError};

use nalgebra::{DMatrix, DVector};
use numpy::{PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyString};

use super::arrays::vector;
use super::errors::{
    describe, f64_arg, f64_list_arg, opt_f64_arg, opt_usize_list_arg, type_name, u64_arg,
    usize_arg, usize_list_arg,
};
use crate::mnn::{
    AdamConfig, AdamState, Feedback, Mnn, MnnConfig, NormMode, Optimizer, ParamSet, Params,
    RolloutScale, State,
};

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyMnn>()?;
    m.add("MAX_POWER_ITERATIONS", crate::mnn::MAX_POWER_ITERATIONS)?;
    m.add("LOAD_NORM_SLACK", crate::mnn::LOAD_NORM_SLACK)
}

/// Copies a 2-D float64 array (any strides) into a row-major vector after
/// checking its column count; the error names `name` and the expected shape.
/// A float64 (T, `cols`) numpy array `arr`, read-only, and T.
fn rows_view<'py>(
    name: &str,
    arr: &Bound<'py, PyAny>,
    cols: usize,
) -> PyResult<(PyReadonlyArray2<'py, f64>, usize)> {
    let arr: PyReadonlyArray2<'py, f64> = arr.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected a float64 numpy array of shape (T, {cols}), got {}",
            describe(arr)
        ))
    })?;
    let (rows, c) = arr.as_array().dim();
    if c != cols {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape (T, {cols}), got ({rows}, {c})"
        )));
    }
    Ok((arr, rows))
}

/// The values of `arr` row-major: borrowed when it is C-contiguous, else
/// copied (a Fortran-ordered array is contiguous too, but column-major).
fn row_major<'a>(arr: &'a PyReadonlyArray2<'_, f64>) -> Cow<'a, [f64]> {
    let view = arr.as_array();
    match view.to_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(view.iter().copied().collect()),
    }
}

fn rows_of(name: &str, arr: &Bound<'_, PyAny>, cols: usize) -> PyResult<(Vec<f64>, usize)> {
    let (arr, rows) = rows_view(name, arr, cols)?;
    let data: Vec<f64> = arr.as_array().iter().copied().collect();
    Ok((data, rows))
}

fn to_pyarray2<'py>(
    py: Python<'py>,
    data: Vec<f64>,
    rows: usize,
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let arr = numpy::ndarray::Array2::from_shape_vec((rows, cols), data)
        .map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(numpy::IntoPyArray::into_pyarray(arr, py))
}

fn matrix_to_py<'py>(py: Python<'py>, m: &DMatrix<f64>) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (r, c) = m.shape();
    let data: Vec<f64> = (0..r)
        .flat_map(|i| (0..c).map(move |j| (i, j)))
        .map(|ij| m[ij])
        .collect();
    to_pyarray2(py, data, r, c)
}

fn vector_to_py<'py>(py: Python<'py>, v: &DVector<f64>) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v.as_slice())
}

fn get_item<'py>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<Bound<'py, PyAny>> {
    d.get_item(key)?.ok_or_else(|| {
        PyValueError::new_err(format!(
            "weights: missing key '{key}' (expected the keys of weights())"
        ))
    })
}

fn matrix_from_py(d: &Bound<'_, PyDict>, key: &str) -> PyResult<DMatrix<f64>> {
    let obj = get_item(d, key)?;
    let arr: PyReadonlyArray2<'_, f64> = obj.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{key}: expected a 2-D float64 array, got {}",
            describe(&obj)
        ))
    })?;
    let view = arr.as_array();
    let (r, c) = view.dim();
    Ok(DMatrix::from_fn(r, c, |i, j| view[(i, j)]))
}

fn vector_from_py(d: &Bound<'_, PyDict>, key: &str) -> PyResult<DVector<f64>> {
    let obj = get_item(d, key)?;
    let arr: PyReadonlyArray1<'_, f64> = obj.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{key}: expected a 1-D float64 array, got {}",
            describe(&obj)
        ))
    })?;
    Ok(DVector::from_iterator(
        arr.len(),
        arr.as_array().iter().copied(),
    ))
}

fn segments_or_all(segments: Option<Vec<usize>>, rows: usize) -> Vec<usize> {
    segments.unwrap_or_else(|| if rows > 0 { vec![rows] } else { Vec::new() })
}

/// The feedback arguments of the multi-step calls, each error naming its
/// argument.
fn feedback(
    cols: &Bound<'_, PyAny>,
    outputs: &Bound<'_, PyAny>,
    d: &Bound<'_, PyAny>,
    alpha: &Bound<'_, PyAny>,
    beta: &Bound<'_, PyAny>,
) -> PyResult<Feedback> {
    Ok(Feedback {
        cols: usize_list_arg("fb_cols", cols)?,
        outputs: usize_list_arg("fb_out", outputs)?,
        d: f64_list_arg("fb_d", d)?,
        alpha: f64_list_arg("fb_alpha", alpha)?,
        beta: f64_list_arg("fb_beta", beta)?,
    })
}

/// The optimizer `name` with Adam's hyper-parameters (None: the defaults
/// 0.9, 0.999, 1e-8).
fn optimizer(
    name: &str,
    beta1: Option<&Bound<'_, PyAny>>,
    beta2: Option<&Bound<'_, PyAny>>,
    eps: Option<&Bound<'_, PyAny>>,
) -> PyResult<Optimizer> {
    let d = AdamConfig::default();
    let cfg = AdamConfig {
        beta1: opt_f64_arg("beta1", beta1)?.unwrap_or(d.beta1),
        beta2: opt_f64_arg("beta2", beta2)?.unwrap_or(d.beta2),
        eps: opt_f64_arg("eps", eps)?.unwrap_or(d.eps),
    };
    Ok(Optimizer::parse(name, cfg)?)
}

fn poisoned() -> PyErr {
    PyRuntimeError::new_err(
        "the network is unusable: an earlier call panicked while it was being changed",
    )
}

/// The memory neuron network core. Use `snmnn.SNMNN`, which wraps it.
#[pyclass(name = "Mnn", module = "snmnn._core", frozen)]
pub struct PyMnn {
    net: RwLock<Mnn>,
    /// The streaming memory (`step`, `reset`, and where predictions end).
    memory: Mutex<State>,
}

impl PyMnn {
    /// Runs `f` on the network, read-locked, with the GIL released (long
    /// reads: predictions, SVDs).
    fn read<R: Send>(&self, py: Python<'_>, f: impl FnOnce(&Mnn) -> R + Send) -> PyResult<R> {
        py.detach(|| self.net.read().map(|net| f(&net)).map_err(|_| ()))
            .map_err(|()| poisoned())
    }

    /// Runs `f` on the network, read-locked: at once, holding the GIL, when
    /// the lock is free (short reads), else waiting with the GIL released.
    fn read_now<R: Send>(&self, py: Python<'_>, f: impl FnOnce(&Mnn) -> R + Send) -> PyResult<R> {
        match self.net.try_read() {
            Ok(net) => Ok(f(&net)),
            Err(TryLockError::WouldBlock) => self.read(py, f),
            Err(TryLockError::Poisoned(_)) => Err(poisoned()),
        }
    }

    /// Runs `f` on the network, write-locked, with the GIL released; the
    /// streaming memory then follows the network's own state (training
    /// leaves the memory where it ended, as a plain `Mnn` does).
    fn write<R: Send>(&self, py: Python<'_>, f: impl FnOnce(&mut Mnn) -> R + Send) -> PyResult<R> {
        py.detach(|| {
            let mut net = self.net.write().map_err(|_| ())?;
            let out = f(&mut net);
            let mut mem = self.memory.lock().map_err(|_| ())?;
            *mem = net.state();
            Ok(out)
        })
        .map_err(|()| poisoned())
    }

    /// Runs `f` on the network (read-locked) and the streaming memory: at
    /// once when both locks are free, else waiting with the GIL released.
    fn with_memory<R: Send>(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&Mnn, &mut State) -> R + Send,
    ) -> PyResult<R> {
        if let Ok(net) = self.net.try_read() {
            if let Ok(mut mem) = self.memory.try_lock() {
                return Ok(f(&net, &mut mem));
            }
        }
        py.detach(|| {
            let net = self.net.read().map_err(|_| ())?;
            let mut mem = self.memory.lock().map_err(|_| ())?;
            Ok(f(&net, &mut mem))
        })
        .map_err(|()| poisoned())
    }

    /// Runs the prediction `f` on the network (read-locked, GIL released)
    /// with a fresh memory, which becomes the streaming memory when it
    /// succeeds.
    fn predict_with(
        &self,
        py: Python<'_>,
        f: impl FnOnce(&Mnn, &mut State) -> crate::Result<Vec<f64>> + Send,
    ) -> PyResult<Vec<f64>> {
        let out = py
            .detach(|| {
                let net = self.net.read().map_err(|_| None)?;
                let mut mine = net.new_memory();
                let out = f(&net, &mut mine).map_err(Some)?;
                let mut mem = self.memory.lock().map_err(|_| None)?;
                *mem = mine;
                Ok(out)
            })
            .map_err(|e: Option<crate::Error>| e.map(PyErr::from).unwrap_or_else(poisoned))?;
        Ok(out)
    }

    /// X and Y as row-major copies with matching row counts.
    fn xy(
        cfg: &MnnConfig,
        x: &Bound<'_, PyAny>,
        y: &Bound<'_, PyAny>,
    ) -> PyResult<(Vec<f64>, Vec<f64>, usize)> {
        let (xd, rows) = rows_of("X", x, cfg.n_inputs)?;
        let (yd, yrows) = rows_of("Y", y, cfg.n_outputs)?;
        if yrows != rows {
            return Err(PyValueError::new_err(format!(
                "Y: expected shape ({rows}, {}) to match X's {rows} rows, got ({yrows}, {})",
                cfg.n_outputs, cfg.n_outputs
            )));
        }
        Ok((xd, yd, rows))
    }

    fn config_now(&self, py: Python<'_>) -> PyResult<MnnConfig> {
        self.read_now(py, |net| net.config().clone())
    }

    /// A copy of the network (weights and memory), for a binding that runs
    /// it on its own.
    pub(super) fn snapshot(&self, py: Python<'_>) -> PyResult<Mnn> {
        self.read_now(py, |net| net.clone())
    }
}

/// Adds the arrays of `p` to `d` as {prefix}W1.., {prefix}Q1.., {prefix}b1..,
/// {prefix}a0.., {prefix}c.
fn paramset_to_py(
    py: Python<'_>,
    d: &Bound<'_, PyDict>,
    prefix: &str,
    p: &ParamSet,
) -> PyResult<()> {
    for (i, ((w, q), b)) in p.w.iter().zip(&p.q).zip(&p.b).enumerate() {
        let l = i + 1;
        d.set_item(format!("{prefix}W{l}"), matrix_to_py(py, w)?)?;
        d.set_item(format!("{prefix}Q{l}"), matrix_to_py(py, q)?)?;
        d.set_item(format!("{prefix}b{l}"), vector_to_py(py, b))?;
    }
    for (l, a) in p.a.iter().enumerate() {
        d.set_item(format!("{prefix}a{l}"), vector_to_py(py, a))?;
    }
    d.set_item(format!("{prefix}c"), vector_to_py(py, &p.c))
}

fn paramset_from_py(d: &Bound<'_, PyDict>, prefix: &str, n_layers: usize) -> PyResult<ParamSet> {
    let mut p = ParamSet {
        w: Vec::new(),
        q: Vec::new(),
        b: Vec::new(),
        a: Vec::new(),
        c: vector_from_py(d, &format!("{prefix}c"))?,
    };
    for l in 1..=n_layers {
        p.w.push(matrix_from_py(d, &format!("{prefix}W{l}"))?);
        p.q.push(matrix_from_py(d, &format!("{prefix}Q{l}"))?);
        p.b.push(vector_from_py(d, &format!("{prefix}b{l}"))?);
    }
    for l in 0..=n_layers {
        p.a.push(vector_from_py(d, &format!("{prefix}a{l}"))?);
    }
    Ok(p)
}

/// The names of a ParamSet of `n_layers` layers under `prefix`.
fn paramset_keys(prefix: &str, n_layers: usize) -> Vec<String> {
    let mut keys = vec![format!("{prefix}c")];
    for l in 1..=n_layers {
        for m in ["W", "Q", "b"] {
            keys.push(format!("{prefix}{m}{l}"));
        }
    }
    for l in 0..=n_layers {
        keys.push(format!("{prefix}a{l}"));
    }
    keys
}

/// Refuses keys of `params` that `set_params` would not read (a typo or
/// Adam moments without adam_t would otherwise be dropped silently).
fn check_keys(params: &Bound<'_, PyDict>, n_layers: usize) -> PyResult<()> {
    let mut known: HashSet<String> = paramset_keys("", n_layers).into_iter().collect();
    for l in 1..=n_layers {
        known.insert(format!("uW{l}"));
        known.insert(format!("uQ{l}"));
    }
    known.insert("rng".into());
    let with_adam = params.contains("adam_t")?;
    if with_adam {
        known.insert("adam_t".into());
        known.extend(paramset_keys("adam_m.", n_layers));
        known.extend(paramset_keys("adam_v.", n_layers));
    }
    let mut unknown = Vec::new();
    for key in params.keys() {
        let Ok(k) = key.cast::<PyString>() else {
            return Err(PyTypeError::new_err(format!(
                "weights: keys must be str, got {}",
                type_name(&key)
            )));
        };
        let k = k.to_str()?;
        if !known.contains(k) {
            unknown.push(k.to_string());
        }
    }
    if unknown.is_empty() {
        return Ok(());
    }
    unknown.sort();
    let hint = if !with_adam && unknown.iter().any(|k| k.starts_with("adam_")) {
        " (Adam moments need adam_t)"
    } else {
        ""
    };
    let listed: Vec<String> = unknown.iter().map(|k| format!("'{k}'")).collect();
    Err(PyValueError::new_err(format!(
        "weights: unknown keys [{}]{hint}; expected the keys of weights()",
        listed.join(", ")
    )))
}

#[pymethods]
impl PyMnn {
    /// Builds and initialises a network (see `snmnn.SNMNN`).
    #[new]
    #[pyo3(signature = (n_inputs, n_outputs, hidden, gamma, norm, power_iterations, output_memory, seed))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        n_inputs: &Bound<'_, PyAny>,
        n_outputs: &Bound<'_, PyAny>,
        hidden: &Bound<'_, PyAny>,
        gamma: Option<&Bound<'_, PyAny>>,
        norm: &str,
        power_iterations: &Bound<'_, PyAny>,
        output_memory: bool,
        seed: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let cfg = MnnConfig {
            n_inputs: usize_arg("n_inputs", n_inputs)?,
            n_outputs: usize_arg("n_outputs", n_outputs)?,
            hidden: usize_list_arg("hidden", hidden)?,
            gamma: opt_f64_arg("gamma", gamma)?,
            norm: NormMode::parse(norm)?,
            power_iterations: usize_arg("power_iterations", power_iterations)?,
            output_memory,
            seed: u64_arg("seed", seed)?,
        };
        let net = Mnn::new(cfg)?;
        let memory = net.new_memory();
        Ok(PyMnn {
            net: RwLock::new(net),
            memory: Mutex::new(memory),
        })
    }

    /// One epoch of online training; returns the epoch's mean squared error.
    ///
    /// Args:
    ///     X: (T, n_inputs) float64. Y: (T, n_outputs) float64.
    ///     segments: lengths summing to T (memory reset at each), or None.
    ///     lr, lr_memory: learning rates. shuffle: visit segments in a seeded
    ///     random order. epoch: label of a TrainingError.
    ///     optimizer: "sgd" or "adam"; beta1, beta2, eps: Adam's
    ///     hyper-parameters, None for 0.9, 0.999, 1e-8 (the moments persist
    ///     in the parameters).
    #[pyo3(signature = (x, y, segments, lr, lr_memory, shuffle, epoch, *, optimizer="sgd", beta1=None, beta2=None, eps=None))]
    #[allow(clippy::too_many_arguments)]
    fn fit_epoch(
        &self,
        py: Python<'_>,
        x: &Bound<'_, PyAny>,
        y: &Bound<'_, PyAny>,
        segments: Option<&Bound<'_, PyAny>>,
        lr: &Bound<'_, PyAny>,
        lr_memory: &Bound<'_, PyAny>,
        shuffle: bool,
        epoch: &Bound<'_, PyAny>,
        optimizer: &str,
        beta1: Option<&Bound<'_, PyAny>>,
        beta2: Option<&Bound<'_, PyAny>>,
        eps: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<f64> {
        let opt = self::optimizer(optimizer, beta1, beta2, eps)?;
        let (lr, lr_memory) = (f64_arg("lr", lr)?, f64_arg("lr_memory", lr_memory)?);
        let epoch = usize_arg("epoch", epoch)?;
        let segments = opt_usize_list_arg("segments", segments)?;
        let (xd, yd, rows) = Self::xy(&self.config_now(py)?, x, y)?;
        let segs = segments_or_all(segments, rows);
        let loss = self.write(py, |net| {
            net.fit_epoch_with(&xd, &yd, rows, &segs, lr, lr_memory, shuffle, epoch, &opt)
        })??;
        Ok(loss)
    }

    /// One epoch of multi-step training by truncated backpropagation through
    /// time; returns the mean squared error over the windows' steps.
    ///
    /// Windows of `window` steps (clipped to the longest segment) start
    /// every `stride` samples of each segment; the first step of a window
    /// gets the true input, later steps get input column fb_cols[i] =
    /// fb_d[i] * (its previous value) + fb_alpha[i] * y_prev[fb_out[i]] +
    /// fb_beta[i] (standardised units). One update per window, then the
    /// spectral projection.
    ///
    /// Args:
    ///     X: (T, n_inputs) float64. Y: (T, n_outputs) float64.
    ///     segments: lengths summing to T, or None. window, stride: >= 1.
    ///     fb_cols, fb_out: (F,) ints. fb_d, fb_alpha, fb_beta: (F,) floats.
    ///     lr, lr_memory, shuffle, epoch, optimizer, beta1, beta2, eps: as
    ///     fit_epoch.
    #[pyo3(signature = (x, y, segments, window, stride, fb_cols, fb_out, fb_d, fb_alpha, fb_beta, lr, lr_memory, shuffle, epoch, *, optimizer="sgd", beta1=None, beta2=None, eps=None))]
    #[allow(clippy::too_many_arguments)]
    fn fit_epoch_multistep(
        &self,
        py: Python<'_>,
        x: &Bound<'_, PyAny>,
        y: &Bound<'_, PyAny>,
        segments: Option<&Bound<'_, PyAny>>,
        window: &Bound<'_, PyAny>,
        stride: &Bound<'_, PyAny>,
        fb_cols: &Bound<'_, PyAny>,
        fb_out: &Bound<'_, PyAny>,
        fb_d: &Bound<'_, PyAny>,
        fb_alpha: &Bound<'_, PyAny>,
        fb_beta: &Bound<'_, PyAny>,
        lr: &Bound<'_, PyAny>,
        lr_memory: &Bound<'_, PyAny>,
        shuffle: bool,
        epoch: &Bound<'_, PyAny>,
        optimizer: &str,
        beta1: Option<&Bound<'_, PyAny>>,
        beta2: Option<&Bound<'_, PyAny>>,
        eps: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<f64> {
        let opt = self::optimizer(optimizer, beta1, beta2, eps)?;
        let fb = feedback(fb_cols, fb_out, fb_d, fb_alpha, fb_beta)?;
        let (window, stride) = (usize_arg("window", window)?, usize_arg("stride", stride)?);
        let (lr, lr_memory) = (f64_arg("lr", lr)?, f64_arg("lr_memory", lr_memory)?);
        let epoch = usize_arg("epoch", epoch)?;
        let segments = opt_usize_list_arg("segments", segments)?;
        let (xd, yd, rows) = Self::xy(&self.config_now(py)?, x, y)?;
        let segs = segments_or_all(segments, rows);
        let loss = self.write(py, |net| {
            net.fit_epoch_multistep(
                &xd, &yd, rows, &segs, window, stride, &fb, lr, lr_memory, shuffle, epoch, &opt,
            )
        })??;
        Ok(loss)
    }

    /// The multi-step loss of fit_epoch_multistep without any update (same
    /// windows, feedback and warm-up); leaves the memory where the last
    /// window's warm-up run ended.
    #[pyo3(signature = (x, y, segments, window, stride, fb_cols, fb_out, fb_d, fb_alpha, fb_beta))]
    #[allow(clippy::too_many_arguments)]
    fn multistep_loss(
        &self,
        py: Python<'_>,
        x: &Bound<'_, PyAny>,
        y: &Bound<'_, PyAny>,
        segments: Option<&Bound<'_, PyAny>>,
        window: &Bound<'_, PyAny>,
        stride: &Bound<'_, PyAny>,
        fb_cols: &Bound<'_, PyAny>,
        fb_out: &Bound<'_, PyAny>,
        fb_d: &Bound<'_, PyAny>,
        fb_alpha: &Bound<'_, PyAny>,
        fb_beta: &Bound<'_, PyAny>,
    ) -> PyResult<f64> {
        let fb = feedback(fb_cols, fb_out, fb_d, fb_alpha, fb_beta)?;
        let (window, stride) = (usize_arg("window", window)?, usize_arg("stride", stride)?);
        let segments = opt_usize_list_arg("segments", segments)?;
        let (xd, yd, rows) = Self::xy(&self.config_now(py)?, x, y)?;
        let segs = segments_or_all(segments, rows);
        let loss = self.write(py, |net| {
            net.multistep_loss(&xd, &yd, rows, &segs, window, stride, &fb)
        })??;
        Ok(loss)
    }

    /// Closed-loop outputs (T, n_outputs) for X (T, n_inputs): in segment s,
    /// rows before start[s] get the true input, later rows the fed-back
    /// columns (see fit_epoch_multistep). Memory resets at each segment.
    ///
    /// Args:
    ///     X: (T, n_inputs) float64. segments: lengths summing to T, or None.
    ///     start: (n_segments,) ints >= 1, offsets in each segment.
    ///     fb_cols, fb_out, fb_d, fb_alpha, fb_beta: the feedback.
    #[pyo3(signature = (x, segments, start, fb_cols, fb_out, fb_d, fb_alpha, fb_beta))]
    #[allow(clippy::too_many_arguments)]
    fn predict_free<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        segments: Option<&Bound<'py, PyAny>>,
        start: &Bound<'py, PyAny>,
        fb_cols: &Bound<'py, PyAny>,
        fb_out: &Bound<'py, PyAny>,
        fb_d: &Bound<'py, PyAny>,
        fb_alpha: &Bound<'py, PyAny>,
        fb_beta: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let fb = feedback(fb_cols, fb_out, fb_d, fb_alpha, fb_beta)?;
        let start = usize_list_arg("start", start)?;
        let segments = opt_usize_list_arg("segments", segments)?;
        let cfg = self.config_now(py)?;
        let (xd, rows) = rows_of("X", x, cfg.n_inputs)?;
        if rows == 0 {
            return Err(PyValueError::new_err(format!(
                "X: is empty, expected shape (T, {}) with T >= 1",
                cfg.n_inputs
            )));
        }
        let segs = segments_or_all(segments, rows);
        let out = self.predict_with(py, |net, mem| {
            net.predict_free_in(mem, &xd, rows, &segs, &start, &fb)
        })?;
        to_pyarray2(py, out, rows, cfg.n_outputs)
    }

    /// Teacher-forced outputs (T, n_outputs) for X (T, n_inputs).
    #[pyo3(signature = (x, segments=None))]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        segments: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let segments = opt_usize_list_arg("segments", segments)?;
        let cfg = self.config_now(py)?;
        let (arr, rows) = rows_view("X", x, cfg.n_inputs)?;
        if rows == 0 {
            return Err(PyValueError::new_err(format!(
                "X: is empty, expected shape (T, {}) with T >= 1",
                cfg.n_inputs
            )));
        }
        let segs = segments_or_all(segments, rows);
        // a C-contiguous X is read in place
        let xd = row_major(&arr);
        let out = self.predict_with(py, |net, mem| net.predict_in(mem, &xd, rows, &segs))?;
        to_pyarray2(py, out, rows, cfg.n_outputs)
    }

    /// Zeroes the memory (start of a new segment).
    fn reset(&self, py: Python<'_>) -> PyResult<()> {
        let clear = || self.memory.lock().map(|mut m| m.clear()).map_err(|_| ());
        match self.memory.try_lock() {
            Ok(mut m) => {
                m.clear();
                Ok(())
            }
            Err(TryLockError::WouldBlock) => py.detach(clear).map_err(|()| poisoned()),
            Err(TryLockError::Poisoned(_)) => Err(poisoned()),
        }
    }

    /// Dead reckoning of a position estimator from the streaming memory (which
    /// it leaves at the end): row k's input is the previous position
    /// standardised by x_mean, x_std (3,) followed by exo[k] (already
    /// standardised), and its output times y_std plus y_mean (3,) is the next
    /// position (delta: the change). Starts from prev0 (3,); returns (T, 3).
    /// The same bits as calling step once per row from Python, with the GIL
    /// released.
    #[pyo3(signature = (exo, prev0, x_mean, x_std, y_mean, y_std, delta))]
    #[allow(clippy::too_many_arguments)]
    fn rollout<'py>(
        &self,
        py: Python<'py>,
        exo: &Bound<'py, PyAny>,
        prev0: &Bound<'py, PyAny>,
        x_mean: &Bound<'py, PyAny>,
        x_std: &Bound<'py, PyAny>,
        y_mean: &Bound<'py, PyAny>,
        y_std: &Bound<'py, PyAny>,
        delta: bool,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let cfg = self.config_now(py)?;
        let (xd, rows) = rows_of("exo", exo, cfg.n_inputs.saturating_sub(3))?;
        let p0 = vector::<3>("prev0", prev0)?;
        let scale = RolloutScale {
            x_mean: vector::<3>("x_mean", x_mean)?,
            x_std: vector::<3>("x_std", x_std)?,
            y_mean: vector::<3>("y_mean", y_mean)?,
            y_std: vector::<3>("y_std", y_std)?,
        };
        let out = py
            .detach(|| {
                let net = self.net.read().map_err(|_| ())?;
                let mut mem = self.memory.lock().map_err(|_| ())?;
                Ok(net.rollout_in(&mut mem, &xd, rows, &p0, &scale, delta))
            })
            .map_err(|()| poisoned())??;
        to_pyarray2(py, out, rows, 3)
    }

    /// One streaming step: x (n_inputs,) float64 -> y (n_outputs,).
    fn step<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let arr: PyReadonlyArray1<'_, f64> = match x.extract() {
            Ok(a) => a,
            Err(_) => {
                let n_in = self.config_now(py)?.n_inputs;
                return Err(PyTypeError::new_err(format!(
                    "x: expected a float64 numpy array of shape ({n_in},), got {}",
                    describe(x)
                )));
            }
        };
        let xs: Cow<'_, [f64]> = match arr.as_slice() {
            Ok(s) => Cow::Borrowed(s),
            Err(_) => Cow::Owned(arr.as_array().iter().copied().collect()),
        };
        let y = self.with_memory(py, |net, mem| net.step_in(mem, &xs).map(<[f64]>::to_vec))??;
        Ok(PyArray1::from_slice(py, &y))
    }

    /// Exact spectral norms (SVD) as a list of (sigma(W^l), sigma(Q^l)).
    fn spectral_norms(&self, py: Python<'_>) -> PyResult<Vec<(f64, f64)>> {
        Ok(self.read(py, |net| net.spectral_norms())??)
    }

    /// prod_l sigma(W^l) from exact singular values.
    fn lipschitz_bound(&self, py: Python<'_>) -> PyResult<f64> {
        Ok(self.read(py, |net| net.lipschitz_bound())??)
    }

    /// All parameters as a dict of new float64 arrays: W1.., Q1.., b1..,
    /// a0..aL, c, uW1.., uQ1.. (power-iteration vectors) and rng (uint64, 4);
    /// once Adam has been used also adam_t (uint64, 1) and the moments
    /// adam_m.W1.., adam_v.W1.. (one per parameter, same shapes).
    fn get_params<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let p = self.read_now(py, |net| net.params())?;
        let d = PyDict::new(py);
        for (i, ((w, q), b)) in p.w.iter().zip(&p.q).zip(&p.b).enumerate() {
            let l = i + 1;
            d.set_item(format!("W{l}"), matrix_to_py(py, w)?)?;
            d.set_item(format!("Q{l}"), matrix_to_py(py, q)?)?;
            d.set_item(format!("b{l}"), vector_to_py(py, b))?;
        }
        for (l, a) in p.a.iter().enumerate() {
            d.set_item(format!("a{l}"), vector_to_py(py, a))?;
        }
        d.set_item("c", vector_to_py(py, &p.c))?;
        for (i, (uw, uq)) in p.u_w.iter().zip(&p.u_q).enumerate() {
            d.set_item(format!("uW{}", i + 1), vector_to_py(py, uw))?;
            d.set_item(format!("uQ{}", i + 1), vector_to_py(py, uq))?;
        }
        d.set_item("rng", PyArray1::from_slice(py, &p.rng))?;
        if let Some(adam) = &p.adam {
            d.set_item("adam_t", PyArray1::from_slice(py, &[adam.t]))?;
            paramset_to_py(py, &d, "adam_m.", &adam.m)?;
            paramset_to_py(py, &d, "adam_v.", &adam.v)?;
        }
        Ok(d)
    }

    /// Replaces every parameter from a dict shaped like `get_params()` (rng
    /// optional; Adam's state only if adam_t is present, otherwise it is
    /// cleared). A missing or unknown key, a wrong shape or dtype, a
    /// non-finite value, a in [0, 1] violated or a W / Q whose spectral
    /// norm breaks the configured gamma raises; nothing is changed then.
    /// The memory is reset.
    fn set_params(&self, py: Python<'_>, params: &Bound<'_, PyDict>) -> PyResult<()> {
        let n_layers = self.config_now(py)?.n_layers();
        check_keys(params, n_layers)?;
        let mut p = Params {
            w: Vec::new(),
            q: Vec::new(),
            b: Vec::new(),
            a: Vec::new(),
            c: vector_from_py(params, "c")?,
            u_w: Vec::new(),
            u_q: Vec::new(),
            rng: [0; 4],
            adam: None,
        };
        for l in 1..=n_layers {
            p.w.push(matrix_from_py(params, &format!("W{l}"))?);
            p.q.push(matrix_from_py(params, &format!("Q{l}"))?);
            p.b.push(vector_from_py(params, &format!("b{l}"))?);
            p.u_w.push(vector_from_py(params, &format!("uW{l}"))?);
            p.u_q.push(vector_from_py(params, &format!("uQ{l}"))?);
        }
        for l in 0..=n_layers {
            p.a.push(vector_from_py(params, &format!("a{l}"))?);
        }
        let rng = match params.get_item("rng")? {
            Some(obj) => {
                let arr: PyReadonlyArray1<'_, u64> = obj.extract().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "rng: expected a uint64 array of shape (4,), got {}",
                        describe(&obj)
                    ))
                })?;
                let v: Vec<u64> = arr.as_array().iter().copied().collect();
                let rng: [u64; 4] = v
                    .try_into()
                    .map_err(|_| PyValueError::new_err("rng: expected shape (4,)"))?;
                Some(rng)
            }
            None => None,
        };
        if let Some(obj) = params.get_item("adam_t")? {
            let arr: PyReadonlyArray1<'_, u64> = obj.extract().map_err(|_| {
                PyTypeError::new_err(format!(
                    "adam_t: expected a uint64 array of shape (1,), got {}",
                    describe(&obj)
                ))
            })?;
            let t = match arr.as_slice() {
                Ok(&[t]) => t,
                _ => return Err(PyValueError::new_err("adam_t: expected shape (1,)")),
            };
            p.adam = Some(AdamState {
                t,
                m: paramset_from_py(params, "adam_m.", n_layers)?,
                v: paramset_from_py(params, "adam_v.", n_layers)?,
            });
        }
        py.detach(|| {
            let mut net = self.net.write().map_err(|_| None)?;
            p.rng = rng.unwrap_or_else(|| net.rng.state());
            net.set_params(p).map_err(Some)?;
            let mut mem = self.memory.lock().map_err(|_| None)?;
            mem.clear();
            Ok(())
        })
        .map_err(|e: Option<crate::Error>| e.map(PyErr::from).unwrap_or_else(poisoned))
    }

    /// The configuration as a dict of the constructor's arguments.
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let c = self.config_now(py)?;
        let d = PyDict::new(py);
        d.set_item("n_inputs", c.n_inputs)?;
        d.set_item("n_outputs", c.n_outputs)?;
        d.set_item("hidden", c.hidden.clone())?;
        d.set_item("gamma", c.gamma)?;
        d.set_item("norm", c.norm.name())?;
        d.set_item("power_iterations", c.power_iterations)?;
        d.set_item("output_memory", c.output_memory)?;
        d.set_item("seed", c.seed)?;
        Ok(d)
    }
}
