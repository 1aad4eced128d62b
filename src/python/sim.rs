//! Python bindings of the quadrotor simulator (`crate::sim`).

use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::sim::{
    simulate as simulate_core, Frame, NoiseParams, Pattern, PatternParams, SimConfig, SimLog,
    Vehicle, WindParams, DEFAULT_MAG_FIELD,
};

const VEHICLE_KEYS: [&str; 10] = [
    "mass",
    "inertia",
    "arm",
    "k_w",
    "k_d",
    "motor_tau",
    "max_rpm",
    "min_rpm",
    "drag",
    "frame",
];
const WIND_KEYS: [&str; 3] = ["mean", "gust_std", "gust_tau"];
const PATTERN_KEYS: [&str; 11] = [
    "altitude",
    "radius",
    "side",
    "speed",
    "ramp_s",
    "pause_s",
    "hold_s",
    "area",
    "alt_min",
    "alt_max",
    "max_speed",
];

fn number(section: &str, key: &str, v: &Bound<'_, PyAny>) -> PyResult<f64> {
    v.extract::<f64>().map_err(|_| {
        PyTypeError::new_err(format!(
            "{section}{key}: expected a number, got {}",
            type_name(v)
        ))
    })
}

fn triple(section: &str, key: &str, v: &Bound<'_, PyAny>) -> PyResult<[f64; 3]> {
    let values: Vec<f64> = v.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{section}{key}: expected a sequence of 3 numbers, got {}",
            type_name(v)
        ))
    })?;
    <[f64; 3]>::try_from(values.as_slice()).map_err(|_| {
        PyValueError::new_err(format!(
            "{section}{key}: expected 3 numbers, got {}",
            values.len()
        ))
    })
}

fn type_name(v: &Bound<'_, PyAny>) -> String {
    v.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".to_string())
}

fn unknown(section: &str, key: &str, known: &[&str]) -> PyErr {
    PyTypeError::new_err(format!(
        "{section}: unknown option {key:?}; known options: {}",
        known.join(", ")
    ))
}

/// Calls `f(key, value)` for every item of `d`; keys must be strings.
fn for_each(
    section: &str,
    d: Option<&Bound<'_, PyDict>>,
    mut f: impl FnMut(&str, &Bound<'_, PyAny>) -> PyResult<()>,
) -> PyResult<()> {
    let Some(d) = d else { return Ok(()) };
    for (k, v) in d.iter() {
        let key: String = k.extract().map_err(|_| {
            PyTypeError::new_err(format!(
                "{section}: option names must be strings, got {}",
                type_name(&k)
            ))
        })?;
        f(&key, &v)?;
    }
    Ok(())
}

fn parse_vehicle(d: Option<&Bound<'_, PyDict>>) -> PyResult<Vehicle> {
    let mut v = Vehicle::default();
    let s = "vehicle.";
    for_each("vehicle", d, |key, val| {
        match key {
            "mass" => v.mass = number(s, key, val)?,
            "inertia" => v.inertia = triple(s, key, val)?,
            "arm" => v.arm = number(s, key, val)?,
            "k_w" => v.k_w = number(s, key, val)?,
            "k_d" => v.k_d = number(s, key, val)?,
            "motor_tau" => v.motor_tau = number(s, key, val)?,
            "max_rpm" => v.max_rpm = number(s, key, val)?,
            "min_rpm" => v.min_rpm = number(s, key, val)?,
            "drag" => v.drag = triple(s, key, val)?,
            "frame" => {
                let name: String = val.extract().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "vehicle.frame: expected a str, got {}",
                        type_name(val)
                    ))
                })?;
                v.frame = Frame::parse(&name)?;
            }
            _ => return Err(unknown("vehicle", key, &VEHICLE_KEYS)),
        }
        Ok(())
    })?;
    Ok(v)
}

fn parse_wind(d: Option<&Bound<'_, PyDict>>, base: WindParams) -> PyResult<WindParams> {
    let mut w = base;
    let s = "wind.";
    for_each("wind", d, |key, val| {
        match key {
            "mean" => w.mean = triple(s, key, val)?,
            "gust_std" => w.gust_std = triple(s, key, val)?,
            "gust_tau" => w.gust_tau = number(s, key, val)?,
            _ => return Err(unknown("wind", key, &WIND_KEYS)),
        }
        Ok(())
    })?;
    Ok(w)
}

fn parse_noise(d: Option<&Bound<'_, PyDict>>, base: NoiseParams) -> PyResult<NoiseParams> {
    let mut n = base;
    for_each("noise", d, |key, val| {
        let x = number("noise.", key, val)?;
        if n.set(key, x) {
            Ok(())
        } else {
            let known: Vec<&str> = NoiseParams::default()
                .fields()
                .iter()
                .map(|(k, _)| *k)
                .collect();
            Err(unknown("noise", key, &known))
        }
    })?;
    Ok(n)
}

fn parse_pattern(d: Option<&Bound<'_, PyDict>>) -> PyResult<PatternParams> {
    let mut p = PatternParams::default();
    for_each("simulate()", d, |key, val| {
        let slot = match key {
            "altitude" => &mut p.altitude,
            "radius" => &mut p.radius,
            "side" => &mut p.side,
            "speed" => &mut p.speed,
            "ramp_s" => &mut p.ramp_s,
            "pause_s" => &mut p.pause_s,
            "hold_s" => &mut p.hold_s,
            "area" => &mut p.area,
            "alt_min" => &mut p.alt_min,
            "alt_max" => &mut p.alt_max,
            "max_speed" => &mut p.max_speed,
            _ => return Err(unknown("simulate()", key, &PATTERN_KEYS)),
        };
        *slot = number("", key, val)?;
        Ok(())
    })?;
    Ok(p)
}

fn vehicle_dict<'py>(py: Python<'py>, v: &Vehicle) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("mass", v.mass)?;
    d.set_item("inertia", v.inertia.to_vec())?;
    d.set_item("arm", v.arm)?;
    d.set_item("k_w", v.k_w)?;
    d.set_item("k_d", v.k_d)?;
    d.set_item("motor_tau", v.motor_tau)?;
    d.set_item("max_rpm", v.max_rpm)?;
    d.set_item("min_rpm", v.min_rpm)?;
    d.set_item("drag", v.drag.to_vec())?;
    d.set_item("frame", v.frame.name())?;
    Ok(d)
}

fn wind_dict<'py>(py: Python<'py>, w: &WindParams) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("mean", w.mean.to_vec())?;
    d.set_item("gust_std", w.gust_std.to_vec())?;
    d.set_item("gust_tau", w.gust_tau)?;
    Ok(d)
}

fn noise_dict<'py>(py: Python<'py>, n: &NoiseParams) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in n.fields() {
        d.set_item(k, v)?;
    }
    Ok(d)
}

fn pattern_dict<'py>(py: Python<'py>, p: &PatternParams) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let values = [
        p.altitude,
        p.radius,
        p.side,
        p.speed,
        p.ramp_s,
        p.pause_s,
        p.hold_s,
        p.area,
        p.alt_min,
        p.alt_max,
        p.max_speed,
    ];
    for (k, v) in PATTERN_KEYS.iter().zip(values) {
        d.set_item(*k, v)?;
    }
    Ok(d)
}

fn matrix<'py>(
    py: Python<'py>,
    name: &str,
    v: Vec<f64>,
    n: usize,
    k: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let a = Array2::from_shape_vec((n, k), v)
        .map_err(|e| PyValueError::new_err(format!("{name}: internal shape error: {e}")))?;
    Ok(a.into_pyarray(py).into_any())
}

fn log_dict<'py>(py: Python<'py>, log: SimLog) -> PyResult<Bound<'py, PyDict>> {
    let n = log.n;
    let d = PyDict::new(py);
    d.set_item("t", PyArray1::from_vec(py, log.t))?;
    d.set_item("rpm", matrix(py, "rpm", log.rpm, n, 4)?)?;
    d.set_item("pos", matrix(py, "pos", log.pos, n, 3)?)?;
    d.set_item("vel", matrix(py, "vel", log.vel, n, 3)?)?;
    d.set_item("quat", matrix(py, "quat", log.quat, n, 4)?)?;
    d.set_item("acc", matrix(py, "acc", log.acc, n, 3)?)?;
    d.set_item("gyro", matrix(py, "gyro", log.gyro, n, 3)?)?;
    d.set_item("baro_alt", PyArray1::from_vec(py, log.baro_alt))?;
    d.set_item("mag", matrix(py, "mag", log.mag, n, 3)?)?;
    d.set_item("gps_enu", matrix(py, "gps_enu", log.gps_enu, n, 3)?)?;
    d.set_item("true_pos", matrix(py, "true_pos", log.true_pos, n, 3)?)?;
    d.set_item("true_quat", matrix(py, "true_quat", log.true_quat, n, 4)?)?;
    d.set_item("true_rpm", matrix(py, "true_rpm", log.true_rpm, n, 4)?)?;
    d.set_item("true_acc", matrix(py, "true_acc", log.true_acc, n, 3)?)?;
    d.set_item("true_gyro", matrix(py, "true_gyro", log.true_gyro, n, 3)?)?;
    d.set_item("ref_pos", matrix(py, "ref_pos", log.ref_pos, n, 3)?)?;
    d.set_item("wind", matrix(py, "wind", log.wind, n, 3)?)?;
    d.set_item("baro_drift", PyArray1::from_vec(py, log.baro_drift))?;
    let b = log.biases;
    d.set_item("acc_bias", b.acc.as_slice().to_vec())?;
    d.set_item("gyro_bias", b.gyro.as_slice().to_vec())?;
    d.set_item("mag_bias", b.mag.as_slice().to_vec())?;
    d.set_item("sim_hz", log.sim_hz)?;
    Ok(d)
}

fn config_dict<'py>(py: Python<'py>, cfg: &SimConfig) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("vehicle", vehicle_dict(py, &cfg.vehicle)?)?;
    d.set_item("wind", wind_dict(py, &cfg.wind)?)?;
    d.set_item("noise", noise_dict(py, &cfg.noise)?)?;
    d.set_item("pattern", pattern_dict(py, &cfg.pattern_params)?)?;
    d.set_item("mag_field", cfg.mag_field.to_vec())?;
    d.set_item("hover_rpm", cfg.vehicle.hover_rpm())?;
    Ok(d)
}

/// Simulates one quadrotor flight (see `snmnn.simulate` for the options).
///
/// Args:
///     pattern: "hover", "circle", "square", "figure8" or "random".
///     duration_s: flight length, s (> 0).
///     seed: seed of every random stream (>= 0).
///     rate_hz: output rate, Hz.
///     sim_hz: lowest integration (RK4) rate, Hz (>= 100); the rate used is
///         the smallest multiple of rate_hz at or above it.
///     h0: barometer offset (origin height), m.
///     vehicle, wind, noise, pattern_opts: partial overrides of the defaults
///         (`sim_defaults()` lists every key); unknown keys raise TypeError.
///     calm: no wind at all (the wind dict then overrides the calm values).
///     noiseless: no sensor noise or bias (noise then overrides).
///     mag_field: Earth field, world ENU, gauss (3,).
///
/// Returns:
///     dict of numpy float64 arrays, N samples: t (N,), rpm (N, 4) rev/min,
///     pos (N, 3) RTK ENU m, vel (N, 3), quat (N, 4) (w, x, y, z), acc (N, 3)
///     m/s^2, gyro (N, 3) rad/s, baro_alt (N,) m, mag (N, 3) gauss, gps_enu
///     (N, 3) m, the truth (true_pos, true_quat, true_rpm, true_acc,
///     true_gyro, ref_pos, wind, baro_drift), the drawn biases, sim_hz, and
///     `config`, the effective parameters.
#[pyfunction]
#[pyo3(signature = (pattern, duration_s, seed, *, rate_hz = 50.0, sim_hz = 500.0, h0 = 920.0,
                    vehicle = None, wind = None, noise = None, pattern_opts = None,
                    calm = false, noiseless = false, mag_field = None))]
#[allow(clippy::too_many_arguments)]
fn simulate<'py>(
    py: Python<'py>,
    pattern: &str,
    duration_s: f64,
    seed: u64,
    rate_hz: f64,
    sim_hz: f64,
    h0: f64,
    vehicle: Option<&Bound<'py, PyDict>>,
    wind: Option<&Bound<'py, PyDict>>,
    noise: Option<&Bound<'py, PyDict>>,
    pattern_opts: Option<&Bound<'py, PyDict>>,
    calm: bool,
    noiseless: bool,
    mag_field: Option<[f64; 3]>,
) -> PyResult<Bound<'py, PyDict>> {
    let mut cfg = SimConfig::new(Pattern::parse(pattern)?);
    cfg.duration = duration_s;
    cfg.seed = seed;
    cfg.rate_hz = rate_hz;
    cfg.sim_hz = sim_hz;
    cfg.h0 = h0;
    cfg.vehicle = parse_vehicle(vehicle)?;
    let wind_base = if calm {
        WindParams::calm()
    } else {
        WindParams::default()
    };
    cfg.wind = parse_wind(wind, wind_base)?;
    let base = if noiseless {
        NoiseParams::none()
    } else {
        NoiseParams::default()
    };
    cfg.noise = parse_noise(noise, base)?;
    cfg.pattern_params = parse_pattern(pattern_opts)?;
    cfg.mag_field = mag_field.unwrap_or(DEFAULT_MAG_FIELD);
    cfg.validate()?;
    let run = cfg.clone();
    let log = py.detach(move || simulate_core(&run))?;
    let d = log_dict(py, log)?;
    d.set_item("config", config_dict(py, &cfg)?)?;
    Ok(d)
}

/// Default parameters of the simulator.
///
/// Returns:
///     dict with "vehicle", "wind", "noise" and "pattern" dicts (every key the
///     corresponding `simulate` option accepts, with its default), and
///     "mag_field" (3,) gauss, "patterns" (the pattern names).
#[pyfunction]
fn sim_defaults(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let cfg = SimConfig::new(Pattern::Hover);
    let d = config_dict(py, &cfg)?;
    d.set_item("patterns", Pattern::NAMES.to_vec())?;
    Ok(d)
}

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(sim_defaults, m)?)?;
    Ok(())
}
