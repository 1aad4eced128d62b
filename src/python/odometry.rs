//! Python bindings of the odometry filter (`snmnn._core.Odometry` over a
//! log's streams, `snmnn._core.OdometryStep` one sample at a time).

use numpy::ndarray::{Array1, Array2, Array3};
use numpy::PyReadonlyArray3;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use super::arrays::vector;
use super::errors::describe;
use crate::odometry::{
    BodyVelocity, DragModel, Filter, Matrix, Model, Noise, Odometry, OdometryStep, Sample, Streams,
    Vector, N,
};

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyOdometry>()?;
    m.add_class::<PyOdometryStep>()?;
    m.add("ODOMETRY_STATES", N)?;
    Ok(())
}

const MODEL_KEYS: [&str; 13] = [
    "omega_max",
    "omega_ref",
    "drag_model",
    "drag_k",
    "thrust_c",
    "thrust_kz",
    "thrust_kh",
    "offsets",
    "wind_mean",
    "use_drag",
    "use_thrust",
    "use_baro",
    "noise",
];
const NOISE_KEYS: [&str; 13] = [
    "acc",
    "bias_rw",
    "offset_rw",
    "wind_rw",
    "wind_tau",
    "drag_scale_rw",
    "thrust_scale_rw",
    "baro_rw",
    "drag",
    "thrust",
    "baro",
    "velocity_prior",
    "velocity_prior_tau",
];

fn number(key: &str, v: &Bound<'_, PyAny>) -> PyResult<f64> {
    if v.is_instance_of::<pyo3::types::PyBool>() {
        return Err(PyTypeError::new_err(format!(
            "model[{key:?}]: expected a number, got bool"
        )));
    }
    v.extract::<f64>().map_err(|_| {
        PyTypeError::new_err(format!(
            "model[{key:?}]: expected a number, got {}",
            describe(v)
        ))
    })
}

fn numbers<const K: usize>(key: &str, v: &Bound<'_, PyAny>) -> PyResult<[f64; K]> {
    let values: Vec<f64> = v.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "model[{key:?}]: expected a sequence of {K} numbers, got {}",
            describe(v)
        ))
    })?;
    <[f64; K]>::try_from(values.as_slice()).map_err(|_| {
        PyValueError::new_err(format!(
            "model[{key:?}]: expected {K} numbers, got {}",
            values.len()
        ))
    })
}

fn flag(key: &str, v: &Bound<'_, PyAny>) -> PyResult<bool> {
    v.extract::<bool>().map_err(|_| {
        PyTypeError::new_err(format!(
            "model[{key:?}]: expected a bool, got {}",
            describe(v)
        ))
    })
}

fn noise_from(d: &Bound<'_, PyDict>) -> PyResult<Noise> {
    let mut n = Noise::default();
    for (k, v) in d.iter() {
        let key: String = k.extract()?;
        let name = format!("noise.{key}");
        match key.as_str() {
            "acc" => n.acc = numbers::<3>(&name, &v)?,
            "bias_rw" => n.bias_rw = number(&name, &v)?,
            "offset_rw" => n.offset_rw = number(&name, &v)?,
            "wind_rw" => n.wind_rw = number(&name, &v)?,
            "wind_tau" => n.wind_tau = number(&name, &v)?,
            "velocity_prior" => n.velocity_prior = numbers::<3>(&name, &v)?,
            "velocity_prior_tau" => n.velocity_prior_tau = number(&name, &v)?,
            "drag_scale_rw" => n.drag_scale_rw = number(&name, &v)?,
            "thrust_scale_rw" => n.thrust_scale_rw = number(&name, &v)?,
            "baro_rw" => n.baro_rw = number(&name, &v)?,
            "drag" => n.drag = numbers::<2>(&name, &v)?,
            "thrust" => n.thrust = number(&name, &v)?,
            "baro" => n.baro = number(&name, &v)?,
            _ => {
                return Err(PyTypeError::new_err(format!(
                    "model['noise']: unknown key {key:?}; known keys: {}",
                    NOISE_KEYS.join(", ")
                )))
            }
        }
    }
    Ok(n)
}

/// A [`Model`] from a dict (missing keys keep their defaults; unknown keys are errors).
fn model_from(d: &Bound<'_, PyDict>) -> PyResult<Model> {
    let mut m = Model::default();
    for (k, v) in d.iter() {
        let key: String = k
            .extract()
            .map_err(|_| PyTypeError::new_err("model: keys must be strings"))?;
        match key.as_str() {
            "omega_max" => m.omega_max = number(&key, &v)?,
            "omega_ref" => m.omega_ref = number(&key, &v)?,
            "drag_model" => {
                let name: String = v.extract().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "model['drag_model']: expected a str, got {}",
                        describe(&v)
                    ))
                })?;
                m.drag_model = DragModel::parse(&name)?;
            }
            "drag_k" => m.drag_k = numbers::<2>(&key, &v)?,
            "thrust_c" => m.thrust_c = number(&key, &v)?,
            "thrust_kz" => m.thrust_kz = number(&key, &v)?,
            "thrust_kh" => m.thrust_kh = number(&key, &v)?,
            "offsets" => m.offsets = numbers::<3>(&key, &v)?,
            "wind_mean" => m.wind_mean = numbers::<2>(&key, &v)?,
            "use_drag" => m.use_drag = flag(&key, &v)?,
            "use_thrust" => m.use_thrust = flag(&key, &v)?,
            "use_baro" => m.use_baro = flag(&key, &v)?,
            "noise" => {
                let nd = v.cast::<PyDict>().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "model['noise']: expected a dict, got {}",
                        describe(&v)
                    ))
                })?;
                m.noise = noise_from(nd)?;
            }
            _ => {
                return Err(PyTypeError::new_err(format!(
                    "model: unknown key {key:?}; known keys: {}",
                    MODEL_KEYS.join(", ")
                )))
            }
        }
    }
    m.check()?;
    Ok(m)
}

fn model_to<'py>(py: Python<'py>, m: &Model) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("omega_max", m.omega_max)?;
    d.set_item("omega_ref", m.omega_ref)?;
    d.set_item("drag_model", m.drag_model.name())?;
    d.set_item("drag_k", m.drag_k.to_vec())?;
    d.set_item("thrust_c", m.thrust_c)?;
    d.set_item("thrust_kz", m.thrust_kz)?;
    d.set_item("thrust_kh", m.thrust_kh)?;
    d.set_item("offsets", m.offsets.to_vec())?;
    d.set_item("wind_mean", m.wind_mean.to_vec())?;
    d.set_item("use_drag", m.use_drag)?;
    d.set_item("use_thrust", m.use_thrust)?;
    d.set_item("use_baro", m.use_baro)?;
    let n = &m.noise;
    let nd = PyDict::new(py);
    nd.set_item("acc", n.acc.to_vec())?;
    nd.set_item("bias_rw", n.bias_rw)?;
    nd.set_item("offset_rw", n.offset_rw)?;
    nd.set_item("wind_rw", n.wind_rw)?;
    nd.set_item("wind_tau", n.wind_tau)?;
    nd.set_item("drag_scale_rw", n.drag_scale_rw)?;
    nd.set_item("thrust_scale_rw", n.thrust_scale_rw)?;
    nd.set_item("baro_rw", n.baro_rw)?;
    nd.set_item("drag", n.drag.to_vec())?;
    nd.set_item("thrust", n.thrust)?;
    nd.set_item("baro", n.baro)?;
    nd.set_item("velocity_prior", n.velocity_prior.to_vec())?;
    nd.set_item("velocity_prior_tau", n.velocity_prior_tau)?;
    d.set_item("noise", nd)?;
    Ok(d)
}

/// A 1-D float64 array of length `n` (None: any length) as a Vec.
fn vec1(name: &str, obj: &Bound<'_, PyAny>, n: Option<usize>) -> PyResult<Vec<f64>> {
    let arr: PyReadonlyArray1<'_, f64> = obj.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected a 1-D float64 numpy array, got {}",
            describe(obj)
        ))
    })?;
    let view = arr.as_array();
    if let Some(n) = n {
        if view.len() != n {
            return Err(PyValueError::new_err(format!(
                "{name}: expected shape ({n},), got ({},)",
                view.len()
            )));
        }
    }
    Ok(view.iter().copied().collect())
}

/// A 2-D float64 array of shape (n, cols) (n None: any) as row-major values and its rows.
fn rows2(
    name: &str,
    obj: &Bound<'_, PyAny>,
    n: Option<usize>,
    cols: usize,
) -> PyResult<(Vec<f64>, usize)> {
    let want = n.map_or("n".to_string(), |n| n.to_string());
    let arr: PyReadonlyArray2<'_, f64> = obj.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected a float64 numpy array of shape ({want}, {cols}), got {}",
            describe(obj)
        ))
    })?;
    let view = arr.as_array();
    let (r, c) = view.dim();
    if c != cols || n.is_some_and(|n| n != r) {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape ({want}, {cols}), got ({r}, {c})"
        )));
    }
    Ok((view.iter().copied().collect(), r))
}

fn points<const K: usize>(flat: &[f64]) -> Vec<[f64; K]> {
    flat.chunks_exact(K)
        .map(|c| {
            let mut p = [0.0; K];
            p.copy_from_slice(c);
            p
        })
        .collect()
}

fn state_from(x0: &Bound<'_, PyAny>, p0: &Bound<'_, PyAny>) -> PyResult<(Vector, Matrix)> {
    let x = vec1("x0", x0, Some(N))?;
    let (p, _) = rows2("P0", p0, Some(N), N)?;
    Ok((Vector::from_column_slice(&x), Matrix::from_row_slice(&p)))
}

/// (x (16,), P (16, 16)) of a filter as new arrays.
fn state_to<'py>(py: Python<'py>, f: &Filter) -> PyResult<Bound<'py, PyTuple>> {
    let x = Array1::from_iter(f.x.iter().copied()).into_pyarray(py);
    let p = Array2::from_shape_fn((N, N), |(i, j)| f.p[(i, j)]).into_pyarray(py);
    PyTuple::new(py, [x.into_any(), p.into_any()])
}

/// One checked sample from the arguments of `OdometryStep`'s methods.
fn sample_from(
    t: f64,
    acc: &Bound<'_, PyAny>,
    quat: &Bound<'_, PyAny>,
    rpm: &Bound<'_, PyAny>,
    baro: Option<f64>,
) -> PyResult<Sample> {
    let acc = vector::<3>("acc", acc)?;
    let quat = vector::<4>("quat", quat)?;
    let rpm = vector::<4>("rpm", rpm)?;
    Ok(Sample::new(t, acc, quat, rpm, baro)?)
}

/// A (3, 3) float64 array as row-major values.
fn matrix3(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<[f64; 9]> {
    let (v, _) = rows2(name, obj, Some(3), 3)?;
    let mut out = [0.0; 9];
    out.copy_from_slice(&v);
    Ok(out)
}

fn fixed<const K: usize>(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<[f64; K]> {
    let v = vec1(name, obj, Some(K))?;
    let mut out = [0.0; K];
    out.copy_from_slice(&v);
    Ok(out)
}

/// The odometry filter over one flight's native-rate streams. Use
/// `snmnn.odometry.OdometryEstimator`, which wraps it.
#[pyclass(name = "Odometry", module = "snmnn._core")]
pub struct PyOdometry {
    inner: Odometry,
}

#[pymethods]
impl PyOdometry {
    /// Args:
    ///     model: dict of the filter model (see `snmnn.odometry`).
    ///     t: (n,) float64 seconds, strictly increasing.
    ///     acc: (n, 3) float64 specific force, body FLU, m/s^2.
    ///     quat: (n, 4) float64 attitude (w, x, y, z), body -> world.
    ///     rpm: (n, 4) float64 rotor speeds, rev/min.
    ///     baro: (n,) float64 barometric altitude, m (start offset removed), or None.
    ///     x0: (16,) float64 initial state. P0: (16, 16) float64 its covariance.
    #[new]
    #[pyo3(signature = (model, t, acc, quat, rpm, baro, x0, p0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        model: &Bound<'_, PyDict>,
        t: &Bound<'_, PyAny>,
        acc: &Bound<'_, PyAny>,
        quat: &Bound<'_, PyAny>,
        rpm: &Bound<'_, PyAny>,
        baro: Option<&Bound<'_, PyAny>>,
        x0: &Bound<'_, PyAny>,
        p0: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let model = model_from(model)?;
        let t = vec1("t", t, None)?;
        let n = t.len();
        let (acc, _) = rows2("acc", acc, Some(n), 3)?;
        let (quat, _) = rows2("quat", quat, Some(n), 4)?;
        let (rpm, _) = rows2("rpm", rpm, Some(n), 4)?;
        let baro = baro.map(|b| vec1("baro", b, Some(n))).transpose()?;
        let (x0, p0) = state_from(x0, p0)?;
        let inner = py.detach(|| {
            let streams = Streams::new(&t, &acc, &quat, &rpm, baro.as_deref())?;
            Odometry::new(model, streams, x0, p0)
        })?;
        Ok(PyOdometry { inner })
    }

    /// The model as a dict (the constructor's `model` with every key).
    fn model<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        model_to(py, self.inner.filter().model())
    }

    /// Back to the first sample with state `x0` (16,) and covariance `P0` (16, 16).
    fn reset(
        &mut self,
        py: Python<'_>,
        x0: &Bound<'_, PyAny>,
        p0: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let (x0, p0) = state_from(x0, p0)?;
        py.detach(|| self.inner.reset(x0, p0))?;
        Ok(())
    }

    /// The filter's time, s.
    #[getter]
    fn time(&self) -> f64 {
        self.inner.time()
    }

    /// The last native sample whose measurements are fused.
    #[getter]
    fn cursor(&self) -> usize {
        self.inner.cursor()
    }

    /// Number of native samples.
    fn __len__(&self) -> usize {
        self.inner.streams().len()
    }

    /// (x (16,), P (16, 16)) at the filter's time.
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        state_to(py, self.inner.filter())
    }

    /// Propagates (fusing every native sample reached) to time `t` (s).
    fn advance(&mut self, py: Python<'_>, t: f64) -> PyResult<()> {
        py.detach(|| self.inner.advance(t))?;
        Ok(())
    }

    /// Fuses a position fix `z` (3,) ENU m with standard deviation `std` m per axis.
    fn fuse_position(&mut self, z: &Bound<'_, PyAny>, std: f64) -> PyResult<()> {
        let z = fixed::<3>("z", z)?;
        self.inner.fuse_position(&z, std)?;
        Ok(())
    }

    /// Fuses a body-frame velocity `z` (3,) m/s with covariance `cov` (3, 3)
    /// (m/s)^2 unless its normalised innovation exceeds `gate`^2; returns
    /// whether it was fused.
    #[pyo3(signature = (z, cov, gate=f64::INFINITY))]
    fn fuse_body_velocity(
        &mut self,
        z: &Bound<'_, PyAny>,
        cov: &Bound<'_, PyAny>,
        gate: f64,
    ) -> PyResult<bool> {
        let z = fixed::<3>("z", z)?;
        let cov = matrix3("cov", cov)?;
        Ok(self.inner.fuse_body_velocity(&z, &cov, gate)?)
    }

    /// Body-velocity measurements rejected by the gate since the last reset.
    #[getter]
    fn rejected(&self) -> usize {
        self.inner.rejected()
    }

    /// Runs over output times (see `Odometry::run` of the core).
    ///
    /// At each `times[j]` (K,) s: advance, fuse `body[j]` (K, 3) m/s with
    /// `body_cov[j]` (K, 3, 3) if given and within the innovation gate
    /// `body_gate` (standard deviations), record, then fuse `fixes[j]`
    /// (M, 3) ENU m if j < M with `fix_std` m.
    ///
    /// Returns:
    ///     (K, 3) positions recorded; with `record_state`, the tuple
    ///     (positions, states (K, 16), covariances (K, 16, 16)).
    #[pyo3(signature = (times, fixes=None, fix_std=0.01, body=None, body_cov=None, body_gate=f64::INFINITY, record_state=false))]
    #[allow(clippy::too_many_arguments)]
    fn run<'py>(
        &mut self,
        py: Python<'py>,
        times: &Bound<'py, PyAny>,
        fixes: Option<&Bound<'py, PyAny>>,
        fix_std: f64,
        body: Option<&Bound<'py, PyAny>>,
        body_cov: Option<&Bound<'py, PyAny>>,
        body_gate: f64,
        record_state: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let times = vec1("times", times, None)?;
        let k = times.len();
        let fixes = match fixes {
            Some(f) => points::<3>(&rows2("fixes", f, None, 3)?.0),
            None => Vec::new(),
        };
        if fixes.len() > k {
            return Err(PyValueError::new_err(format!(
                "fixes: expected at most {k} rows (one per time), got {}",
                fixes.len()
            )));
        }
        let body = match (body, body_cov) {
            (None, None) => None,
            (Some(z), Some(c)) => {
                let z = points::<3>(&rows2("body", z, Some(k), 3)?.0);
                let arr: PyReadonlyArray3<'_, f64> = c.extract().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "body_cov: expected a float64 numpy array of shape ({k}, 3, 3), got {}",
                        describe(c)
                    ))
                })?;
                let view = arr.as_array();
                if view.dim() != (k, 3, 3) {
                    return Err(PyValueError::new_err(format!(
                        "body_cov: expected shape ({k}, 3, 3), got {:?}",
                        view.dim()
                    )));
                }
                let flat: Vec<f64> = view.iter().copied().collect();
                Some((z, points::<9>(&flat)))
            }
            _ => {
                return Err(PyValueError::new_err(
                    "body and body_cov: give both or neither",
                ))
            }
        };
        let inner = &mut self.inner;
        let (pos, states, covs) = py.detach(|| {
            let mut pos = Array2::<f64>::zeros((k, 3));
            let mut states = Array2::<f64>::zeros((if record_state { k } else { 0 }, N));
            let mut covs = Array3::<f64>::zeros((if record_state { k } else { 0 }, N, N));
            let body_ref = body.as_ref().map(|(z, c)| (z.as_slice(), c.as_slice()));
            inner
                .run(&times, &fixes, fix_std, body_ref, body_gate, |j, f| {
                    for i in 0..3 {
                        pos[(j, i)] = f.x[i];
                    }
                    if record_state {
                        for a in 0..N {
                            states[(j, a)] = f.x[a];
                            for b in 0..N {
                                covs[(j, a, b)] = f.p[(a, b)];
                            }
                        }
                    }
                })
                .map(|()| (pos, states, covs))
        })?;
        let pos: Bound<'py, PyArray2<f64>> = pos.into_pyarray(py);
        if record_state {
            let s: Bound<'py, PyArray2<f64>> = states.into_pyarray(py);
            let c: Bound<'py, PyArray3<f64>> = covs.into_pyarray(py);
            Ok(PyTuple::new(py, [pos.into_any(), s.into_any(), c.into_any()])?.into_any())
        } else {
            Ok(pos.into_any())
        }
    }
}

/// The odometry filter fed one native sample at a time (the live loop's).
/// Use `snmnn.odometry.OdometryEstimator.stream()`, which wraps it.
///
/// Each `step` does for its sample what `Odometry` does when it reaches a
/// native sample of a log: propagate with the previous sample's specific
/// force and attitude to this sample's time, then fuse this sample's rotor
/// drag, thrust and barometer (a fix for the previous sample first, when
/// given): over the same samples it gives `Odometry.run`'s bits.
#[pyclass(name = "OdometryStep", module = "snmnn._core")]
pub struct PyOdometryStep {
    inner: OdometryStep,
}

#[pymethods]
impl PyOdometryStep {
    /// Args:
    ///     model: dict of the filter model (see `snmnn.odometry`).
    ///     t: the first sample's time, s.
    ///     acc: (3,) float64 its specific force, body FLU, m/s^2.
    ///     quat: (4,) float64 its attitude (w, x, y, z), body -> world.
    ///     rpm: (4,) float64 its rotor speeds, rev/min.
    ///     baro: its barometric altitude, m (start offset removed), or None.
    ///     x0: (16,) float64 initial state. P0: (16, 16) float64 its covariance.
    #[new]
    #[pyo3(signature = (model, t, acc, quat, rpm, baro, x0, p0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        model: &Bound<'_, PyDict>,
        t: f64,
        acc: &Bound<'_, PyAny>,
        quat: &Bound<'_, PyAny>,
        rpm: &Bound<'_, PyAny>,
        baro: Option<f64>,
        x0: &Bound<'_, PyAny>,
        p0: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let model = model_from(model)?;
        let first = sample_from(t, acc, quat, rpm, baro)?;
        let (x0, p0) = state_from(x0, p0)?;
        let inner = py.detach(|| OdometryStep::new(model, x0, p0, &first))?;
        Ok(PyOdometryStep { inner })
    }

    /// Starts again at a first sample (the constructor's arguments) with
    /// state `x0` (16,) and covariance `P0` (16, 16).
    #[pyo3(signature = (x0, p0, t, acc, quat, rpm, baro=None))]
    #[allow(clippy::too_many_arguments)]
    fn reset(
        &mut self,
        py: Python<'_>,
        x0: &Bound<'_, PyAny>,
        p0: &Bound<'_, PyAny>,
        t: f64,
        acc: &Bound<'_, PyAny>,
        quat: &Bound<'_, PyAny>,
        rpm: &Bound<'_, PyAny>,
        baro: Option<f64>,
    ) -> PyResult<()> {
        let first = sample_from(t, acc, quat, rpm, baro)?;
        let (x0, p0) = state_from(x0, p0)?;
        let inner = &mut self.inner;
        py.detach(|| inner.reset(x0, p0, &first))?;
        Ok(())
    }

    /// The model as a dict (the constructor's `model` with every key).
    fn model<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        model_to(py, self.inner.filter().model())
    }

    /// The last sample's time, s.
    #[getter]
    fn time(&self) -> f64 {
        self.inner.time()
    }

    /// (x (16,), P (16, 16)) at the last sample.
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        state_to(py, self.inner.filter())
    }

    /// Body-velocity measurements rejected by the gate since the last reset.
    #[getter]
    fn rejected(&self) -> usize {
        self.inner.rejected()
    }

    /// One sample: fuses `fix` (3,) ENU m with `fix_std` m per axis at the
    /// last sample's time when given, propagates to `t` (s, after the last
    /// sample) with the last sample's specific force and attitude, fuses
    /// this sample's measurements (arguments as the constructor's), then
    /// this sample's body velocity `body` (3,) m/s with `body_cov` (3, 3)
    /// (m/s)^2 when given, unless its normalised innovation exceeds
    /// `body_gate`^2 (counted in `rejected`).
    ///
    /// Returns:
    ///     (3,) float64 the position at `t`, ENU m.
    ///
    /// Raises:
    ///     ValueError: a wrong shape, a non-finite value, a quaternion far
    ///         from unit norm, a negative rotor speed, `t` not after the last
    ///         sample, `fix_std` or `body_gate` not positive, `body` without
    ///         `body_cov` (the state is left as it was). TypeError: an
    ///         argument that is not an array of numbers.
    /// Checks a sample's arguments as `step` does (without the body
    /// velocity) and changes nothing: for a caller that must not start other
    /// work on a sample `step` would refuse.
    ///
    /// Raises:
    ///     ValueError, TypeError: as `step`.
    #[pyo3(signature = (t, acc, quat, rpm, baro=None, fix=None, fix_std=0.01))]
    #[allow(clippy::too_many_arguments)]
    fn check(
        &self,
        t: f64,
        acc: &Bound<'_, PyAny>,
        quat: &Bound<'_, PyAny>,
        rpm: &Bound<'_, PyAny>,
        baro: Option<f64>,
        fix: Option<&Bound<'_, PyAny>>,
        fix_std: f64,
    ) -> PyResult<()> {
        let s = sample_from(t, acc, quat, rpm, baro)?;
        let fix = fix.map(|f| vector::<3>("fix", f)).transpose()?;
        Ok(self
            .inner
            .check(&s, fix.as_ref().map(|z| (z, fix_std)), None)?)
    }

    #[pyo3(signature = (t, acc, quat, rpm, baro=None, fix=None, fix_std=0.01, body=None, body_cov=None, body_gate=f64::INFINITY))]
    #[allow(clippy::too_many_arguments)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        acc: &Bound<'py, PyAny>,
        quat: &Bound<'py, PyAny>,
        rpm: &Bound<'py, PyAny>,
        baro: Option<f64>,
        fix: Option<&Bound<'py, PyAny>>,
        fix_std: f64,
        body: Option<&Bound<'py, PyAny>>,
        body_cov: Option<&Bound<'py, PyAny>>,
        body_gate: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let s = sample_from(t, acc, quat, rpm, baro)?;
        let fix = fix.map(|f| vector::<3>("fix", f)).transpose()?;
        let body = match (body, body_cov) {
            (None, None) => None,
            (Some(z), Some(c)) => Some(BodyVelocity {
                z: vector::<3>("body", z)?,
                cov: matrix3("body_cov", c)?,
                gate: body_gate,
            }),
            _ => {
                return Err(PyValueError::new_err(
                    "body and body_cov: give both or neither",
                ))
            }
        };
        let inner = &mut self.inner;
        let pos = py.detach(|| {
            inner
                .step(&s, fix.as_ref().map(|z| (z, fix_std)), body.as_ref())
                .map(|()| {
                    let x = &inner.filter().x;
                    [x[0], x[1], x[2]]
                })
        })?;
        Ok(PyArray1::from_slice(py, &pos))
    }
}
