//! One simulated flight: configuration, the integration loop and its log.

use nalgebra::Vector3;

use super::controller::{Controller, Gains};
use super::dynamics::{Model, State};
use super::sensors::{Biases, NoiseParams, Sensors, Truth};
use super::trajectory::{Pattern, PatternParams, Trajectory};
use super::vehicle::{Vehicle, RPM_TO_RAD_S};
use super::wind::{Wind, WindParams};
use crate::error::{Error, Result};
use crate::rng::Rng;

/// Earth magnetic field near the default origin (13.02 N, 77.57 E, about
/// WMM 2020 values: 0.415 G total, inclination 13 deg down, declination
/// -1.4 deg), world ENU, gauss.
pub const DEFAULT_MAG_FIELD: [f64; 3] = [-0.00986, 0.40424, -0.09335];

/// Everything that defines a flight.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Reference pattern.
    pub pattern: Pattern,
    /// Sizes and speeds of the pattern.
    pub pattern_params: PatternParams,
    /// Flight duration, s.
    pub duration: f64,
    /// Seed of every random stream.
    pub seed: u64,
    /// Output (log) rate, Hz.
    pub rate_hz: f64,
    /// Lowest integration rate, Hz; the actual rate is the smallest integer
    /// multiple of `rate_hz` at or above it.
    pub sim_hz: f64,
    /// Vehicle parameters.
    pub vehicle: Vehicle,
    /// Controller gains.
    pub gains: Gains,
    /// Wind.
    pub wind: WindParams,
    /// Sensor noise.
    pub noise: NoiseParams,
    /// Height of the ENU origin above the ellipsoid (barometer offset), m.
    pub h0: f64,
    /// Earth magnetic field, world ENU, gauss.
    pub mag_field: [f64; 3],
}

impl SimConfig {
    /// Default configuration of `pattern`: 60 s, seed 0, 50 Hz log, 500 Hz integration.
    pub fn new(pattern: Pattern) -> Self {
        SimConfig {
            pattern,
            pattern_params: PatternParams::default(),
            duration: 60.0,
            seed: 0,
            rate_hz: 50.0,
            sim_hz: 500.0,
            vehicle: Vehicle::default(),
            gains: Gains::default(),
            wind: WindParams::default(),
            noise: NoiseParams::default(),
            h0: 920.0,
            mag_field: DEFAULT_MAG_FIELD,
        }
    }

    /// Number of integration steps per output sample.
    pub fn substeps(&self) -> usize {
        (self.sim_hz / self.rate_hz - 1e-9).ceil().max(1.0) as usize
    }

    /// Number of output samples, floor(duration * rate_hz) + 1 (t = 0 included).
    pub fn samples(&self) -> usize {
        (self.duration * self.rate_hz + 1e-9).floor() as usize + 1
    }

    /// Checks every value.
    pub fn validate(&self) -> Result<()> {
        if !(self.duration.is_finite() && self.duration > 0.0) {
            return Err(Error::invalid(
                "duration_s",
                format!("must be positive and finite, got {}", self.duration),
            ));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return Err(Error::invalid(
                "rate_hz",
                format!("must be positive and finite, got {}", self.rate_hz),
            ));
        }
        if !(self.sim_hz.is_finite() && self.sim_hz >= 100.0) {
            return Err(Error::invalid(
                "sim_hz",
                format!("must be at least 100 Hz, got {}", self.sim_hz),
            ));
        }
        if self.duration * self.rate_hz < 1.0 {
            return Err(Error::invalid(
                "duration_s",
                format!(
                    "{} s at {} Hz gives fewer than 2 samples",
                    self.duration, self.rate_hz
                ),
            ));
        }
        let steps = self.duration * self.rate_hz * self.substeps() as f64;
        if steps > 2e9 {
            return Err(Error::invalid(
                "duration_s",
                format!("{steps:.3e} integration steps is too many"),
            ));
        }
        if !self.h0.is_finite() {
            return Err(Error::invalid("origin", "h0 must be finite"));
        }
        if let Some(i) = self.mag_field.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(&format!("mag_field[{i}]"), "must be finite"));
        }
        self.vehicle.validate()?;
        self.pattern_params.validate()?;
        self.wind.validate()?;
        self.noise.validate()
    }
}

/// The log of one flight: N samples at the output rate, flat row-major arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct SimLog {
    /// Number of samples N.
    pub n: usize,
    /// Integration rate actually used, Hz.
    pub sim_hz: f64,
    /// (N,) time, s.
    pub t: Vec<f64>,
    /// (N, 4) ESC rotor speeds, rev/min.
    pub rpm: Vec<f64>,
    /// (N, 3) RTK position, ENU m.
    pub pos: Vec<f64>,
    /// (N, 3) true velocity, ENU m/s.
    pub vel: Vec<f64>,
    /// (N, 4) reported attitude (w, x, y, z).
    pub quat: Vec<f64>,
    /// (N, 3) accelerometer, m/s^2.
    pub acc: Vec<f64>,
    /// (N, 3) gyroscope, rad/s.
    pub gyro: Vec<f64>,
    /// (N,) barometric altitude, m.
    pub baro_alt: Vec<f64>,
    /// (N, 3) magnetometer, gauss.
    pub mag: Vec<f64>,
    /// (N, 3) GPS position, ENU m (held between fixes).
    pub gps_enu: Vec<f64>,
    /// (N, 3) true position, ENU m.
    pub true_pos: Vec<f64>,
    /// (N, 4) true attitude (w, x, y, z).
    pub true_quat: Vec<f64>,
    /// (N, 4) true rotor speeds, rev/min.
    pub true_rpm: Vec<f64>,
    /// (N, 3) true body specific force, m/s^2.
    pub true_acc: Vec<f64>,
    /// (N, 3) true body rate, rad/s.
    pub true_gyro: Vec<f64>,
    /// (N, 3) reference position, ENU m.
    pub ref_pos: Vec<f64>,
    /// (N, 3) wind at the vehicle, ENU m/s.
    pub wind: Vec<f64>,
    /// (N,) barometer drift, m.
    pub baro_drift: Vec<f64>,
    /// Sensor biases drawn for the flight.
    pub biases: Biases,
}

impl SimLog {
    fn with_capacity(n: usize, sim_hz: f64, biases: Biases) -> Self {
        let v = |k: usize| Vec::with_capacity(n * k);
        SimLog {
            n: 0,
            sim_hz,
            t: v(1),
            rpm: v(4),
            pos: v(3),
            vel: v(3),
            quat: v(4),
            acc: v(3),
            gyro: v(3),
            baro_alt: v(1),
            mag: v(3),
            gps_enu: v(3),
            true_pos: v(3),
            true_quat: v(4),
            true_rpm: v(4),
            true_acc: v(3),
            true_gyro: v(3),
            ref_pos: v(3),
            wind: v(3),
            baro_drift: v(1),
            biases,
        }
    }
}

/// Seeds of the independent random streams of one flight.
fn stream_seed(seed: u64, stream: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ stream.wrapping_mul(0xD1B5_4A32_D192_ED03)
}

/// Flies `cfg` and returns its log. Deterministic: the same configuration
/// gives a bitwise-identical log.
///
/// The flight starts in a steady hover at the pattern's start point (level,
/// at rest, rotors at hover speed, heading of the reference); there is no
/// ground-contact model.
///
/// # Errors
/// [`Error::InvalidArgument`] naming a bad parameter; [`Error::Numerical`]
/// if the state ever becomes non-finite.
pub fn simulate(cfg: &SimConfig) -> Result<SimLog> {
    cfg.validate()?;
    let n = cfg.samples();
    let sub = cfg.substeps();
    let dt_out = 1.0 / cfg.rate_hz;
    let dt = dt_out / sub as f64;

    let mut traj_rng = Rng::new(stream_seed(cfg.seed, 1));
    let traj = Trajectory::new(cfg.pattern, cfg.pattern_params, cfg.duration, &mut traj_rng)?;
    let model = Model::new(&cfg.vehicle);
    let mut ctrl = Controller::new(&cfg.vehicle, cfg.gains)?;
    let mut wind = Wind::new(&cfg.wind, dt, Rng::new(stream_seed(cfg.seed, 2)));
    let mut sensors = Sensors::new(
        &cfg.noise,
        cfg.h0,
        Vector3::from(cfg.mag_field),
        stream_seed(cfg.seed, 3),
    );

    let (start, yaw) = traj.start();
    let mut state = State::at_rest(start, yaw, cfg.vehicle.hover_omega());
    let mut log = SimLog::with_capacity(n, sub as f64 * cfg.rate_hz, sensors.biases());

    for k in 0..n {
        let t = k as f64 * dt_out;
        if !state.is_finite() {
            return Err(Error::Numerical(format!(
                "the simulated state became non-finite at t = {t:.3} s"
            )));
        }
        let air = wind.velocity();
        let att = state.attitude();
        let truth = Truth {
            t,
            pos: state.pos,
            att,
            rate: state.rate,
            specific_force: model.specific_force(&state, &air),
            rotor: state.rotor,
        };
        let m = sensors.sample(&truth, if k == 0 { 0.0 } else { dt_out });
        let reference = traj.eval(t);

        log.t.push(t);
        log.rpm.extend_from_slice(&m.rpm);
        log.pos.extend_from_slice(m.rtk.as_slice());
        log.vel.extend_from_slice(state.vel.as_slice());
        log.quat.extend_from_slice(&m.quat);
        log.acc.extend_from_slice(m.acc.as_slice());
        log.gyro.extend_from_slice(m.gyro.as_slice());
        log.baro_alt.push(m.baro);
        log.mag.extend_from_slice(m.mag.as_slice());
        log.gps_enu.extend_from_slice(m.gps.as_slice());
        log.true_pos.extend_from_slice(state.pos.as_slice());
        let mut tq = [att.w, att.i, att.j, att.k];
        if tq[0] < 0.0 {
            tq = tq.map(|c| -c);
        }
        log.true_quat.extend_from_slice(&tq);
        log.true_rpm
            .extend(state.rotor.iter().map(|w| w / RPM_TO_RAD_S));
        log.true_acc
            .extend_from_slice(truth.specific_force.as_slice());
        log.true_gyro.extend_from_slice(state.rate.as_slice());
        log.ref_pos.extend_from_slice(reference.pos.as_slice());
        log.wind.extend_from_slice(air.as_slice());
        log.baro_drift.push(m.baro_drift);
        log.n += 1;

        if k + 1 == n {
            break;
        }
        for j in 0..sub {
            let ts = t + j as f64 * dt;
            let r = traj.eval(ts);
            let cmd = ctrl.update(&state, &r, dt);
            let air = wind.velocity();
            state = model.step_rk4(&state, &cmd, &air, dt);
            wind.step();
        }
    }
    Ok(log)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::vehicle::GRAVITY;

    fn calm(pattern: Pattern, duration: f64) -> SimConfig {
        SimConfig {
            duration,
            wind: WindParams::calm(),
            noise: NoiseParams::none(),
            ..SimConfig::new(pattern)
        }
    }

    fn rows(v: &[f64], k: usize) -> impl Iterator<Item = &[f64]> {
        v.chunks_exact(k)
    }

    #[test]
    fn hover_rpm_matches_sqrt_mg_over_4kw() {
        let cfg = calm(Pattern::Hover, 20.0);
        let log = simulate(&cfg).unwrap();
        let v = cfg.vehicle;
        let expected = (v.mass * GRAVITY / (4.0 * v.k_w)).sqrt() / RPM_TO_RAD_S;
        let last = &log.true_rpm[log.true_rpm.len() - 4..];
        for r in last {
            assert!((r / expected - 1.0).abs() < 1e-3, "{r} vs {expected}");
        }
        let acc_z = log.acc[log.acc.len() - 1];
        assert!((acc_z - GRAVITY).abs() < 1e-3);
        // And it stays where it started.
        let p = &log.true_pos[log.true_pos.len() - 3..];
        assert!((p[2] - cfg.pattern_params.altitude).abs() < 1e-3);
    }

    #[test]
    fn hover_rpm_also_holds_with_wind_and_noise_on_average() {
        let cfg = SimConfig {
            duration: 60.0,
            ..SimConfig::new(Pattern::Hover)
        };
        let log = simulate(&cfg).unwrap();
        let v = cfg.vehicle;
        let expected = v.hover_rpm();
        // In a steady wind the vehicle tilts, so thrust exceeds weight by a little.
        let mean: f64 = log.rpm.iter().sum::<f64>() / log.rpm.len() as f64;
        assert!((mean / expected - 1.0).abs() < 0.01, "{mean} vs {expected}");
    }

    #[test]
    fn circle_tracked_within_10_cm_rms_without_wind() {
        let cfg = calm(Pattern::Circle, 40.0);
        let log = simulate(&cfg).unwrap();
        let p = cfg.pattern_params;
        let skip = ((p.hold_s + p.ramp_s + 2.0) * cfg.rate_hz) as usize;
        let mut se = 0.0;
        let mut count = 0;
        let mut rmin = f64::INFINITY;
        let mut rmax = 0.0f64;
        for (x, r) in rows(&log.true_pos, 3).zip(rows(&log.ref_pos, 3)).skip(skip) {
            let e2: f64 = x.iter().zip(r).map(|(a, b)| (a - b) * (a - b)).sum();
            se += e2;
            count += 1;
            let rad = (x[0] * x[0] + x[1] * x[1]).sqrt();
            rmin = rmin.min(rad);
            rmax = rmax.max(rad);
        }
        let rms = (se / count as f64).sqrt();
        assert!(rms < 0.10, "circle RMS {rms}");
        assert!(rmin > 1.9 && rmax < 2.1, "radius {rmin}..{rmax}");
    }

    #[test]
    fn every_pattern_flies_and_is_deterministic() {
        for pattern in [
            Pattern::Hover,
            Pattern::Circle,
            Pattern::Square,
            Pattern::Figure8,
            Pattern::Random,
        ] {
            let cfg = SimConfig {
                duration: 30.0,
                seed: 11,
                ..SimConfig::new(pattern)
            };
            let a = simulate(&cfg).unwrap();
            let b = simulate(&cfg).unwrap();
            assert_eq!(a, b);
            assert_eq!(a.n, 30 * 50 + 1);
            let mut se = 0.0;
            for (x, r) in rows(&a.true_pos, 3).zip(rows(&a.ref_pos, 3)) {
                se += x.iter().zip(r).map(|(p, q)| (p - q) * (p - q)).sum::<f64>();
            }
            let rms = (se / a.n as f64).sqrt();
            assert!(rms < 0.5, "{pattern:?} tracking RMS {rms}");
            let c = simulate(&SimConfig {
                seed: 12,
                ..cfg.clone()
            })
            .unwrap();
            assert_ne!(a.acc, c.acc);
        }
    }

    #[test]
    fn imu_is_consistent_with_the_trajectory() {
        // Differentiating the true velocity recovers R f + g, the specific force.
        let cfg = SimConfig {
            rate_hz: 500.0,
            noise: NoiseParams::none(),
            duration: 20.0,
            ..SimConfig::new(Pattern::Random)
        };
        let log = simulate(&cfg).unwrap();
        let vel: Vec<&[f64]> = rows(&log.vel, 3).collect();
        let q: Vec<&[f64]> = rows(&log.true_quat, 4).collect();
        let f: Vec<&[f64]> = rows(&log.true_acc, 3).collect();
        let dt = 1.0 / cfg.rate_hz;
        let mut worst = 0.0f64;
        for k in 1..log.n - 1 {
            let a = Vector3::new(
                (vel[k + 1][0] - vel[k - 1][0]) / (2.0 * dt),
                (vel[k + 1][1] - vel[k - 1][1]) / (2.0 * dt),
                (vel[k + 1][2] - vel[k - 1][2]) / (2.0 * dt),
            );
            let att = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                q[k][0], q[k][1], q[k][2], q[k][3],
            ));
            let fw = att.transform_vector(&Vector3::new(f[k][0], f[k][1], f[k][2]));
            let err = (fw - Vector3::new(0.0, 0.0, GRAVITY) - a).norm();
            worst = worst.max(err);
        }
        assert!(worst < 0.05, "worst mismatch {worst} m/s^2");
    }

    #[test]
    fn bad_configuration_is_rejected_with_its_name() {
        let mut cfg = SimConfig::new(Pattern::Hover);
        cfg.rate_hz = 0.0;
        assert!(simulate(&cfg).unwrap_err().to_string().contains("rate_hz"));
        let mut cfg = SimConfig::new(Pattern::Hover);
        cfg.duration = 0.001;
        assert!(simulate(&cfg)
            .unwrap_err()
            .to_string()
            .contains("duration_s"));
        let mut cfg = SimConfig::new(Pattern::Hover);
        cfg.vehicle.k_w = f64::NAN;
        assert!(simulate(&cfg)
            .unwrap_err()
            .to_string()
            .contains("vehicle.k_w"));
    }
}
