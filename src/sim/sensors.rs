//! Sensor models, sampled at the output rate on the simulator's clock.
//!
//! Every noise below is white Gaussian per output sample with the standard
//! deviation named, independent per axis; every bias is drawn once per
//! flight from N(0, std^2) per axis and held (the drawn values are reported).
//!
//! * ESC telemetry: rotor speed in rev/min + `rpm_std` noise, rounded to a
//!   multiple of `rpm_quantum` (0 = no rounding), never negative.
//! * IMU: accelerometer = true body specific force + bias (`acc_bias_std`) +
//!   noise (`acc_std`); gyroscope = true body rate + bias (`gyro_bias_std`) +
//!   noise (`gyro_std`). Instantaneous samples (no anti-alias averaging).
//! * Attitude (what an onboard estimator reports): the true attitude turned
//!   by a small random body-frame rotation, each angle N(0, `att_std^2`).
//! * Barometer: h0 + up + drift + noise (`baro_std`); the drift is a
//!   Gauss-Markov process with stationary std `baro_drift_std` and
//!   correlation time `baro_drift_tau`.
//! * Magnetometer: the Earth field rotated into the body frame + hard-iron
//!   bias (`mag_bias_std`) + noise (`mag_std`), gauss.
//! * RTK position: true position + noise (`rtk_std`, metres).
//! * GPS (local ENU metres here; converted to latitude, longitude, height by
//!   the caller): a new fix at `gps_rate` Hz, held between fixes, equal to
//!   the true position + a slowly wandering error (Gauss-Markov, stationary
//!   std `gps_wander_h` horizontally and `gps_wander_v` vertically,
//!   correlation time `gps_wander_tau`) + white noise (`gps_std_h`,
//!   `gps_std_v`). A fix is taken at the first output sample at or after its
//!   epoch; no latency is modelled.

use nalgebra::{UnitQuaternion, Vector3};

use super::vehicle::RPM_TO_RAD_S;
use crate::error::{Error, Result};
use crate::rng::Rng;

/// Noise and bias parameters of every sensor (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseParams {
    /// ESC rpm noise, rev/min.
    pub rpm_std: f64,
    /// ESC rpm resolution, rev/min (0 = none).
    pub rpm_quantum: f64,
    /// Accelerometer white noise, m/s^2.
    pub acc_std: f64,
    /// Accelerometer turn-on bias spread, m/s^2.
    pub acc_bias_std: f64,
    /// Gyroscope white noise, rad/s.
    pub gyro_std: f64,
    /// Gyroscope turn-on bias spread, rad/s.
    pub gyro_bias_std: f64,
    /// Attitude error of the reported quaternion, rad per axis.
    pub att_std: f64,
    /// Barometer white noise, m.
    pub baro_std: f64,
    /// Barometer drift spread, m.
    pub baro_drift_std: f64,
    /// Barometer drift correlation time, s.
    pub baro_drift_tau: f64,
    /// Magnetometer white noise, gauss.
    pub mag_std: f64,
    /// Magnetometer hard-iron bias spread, gauss.
    pub mag_bias_std: f64,
    /// RTK position white noise, m.
    pub rtk_std: f64,
    /// GPS horizontal white noise, m.
    pub gps_std_h: f64,
    /// GPS vertical white noise, m.
    pub gps_std_v: f64,
    /// GPS horizontal wandering-error spread, m.
    pub gps_wander_h: f64,
    /// GPS vertical wandering-error spread, m.
    pub gps_wander_v: f64,
    /// GPS wandering-error correlation time, s.
    pub gps_wander_tau: f64,
    /// GPS fix rate, Hz.
    pub gps_rate: f64,
}

impl Default for NoiseParams {
    fn default() -> Self {
        NoiseParams {
            rpm_std: 20.0,
            rpm_quantum: 10.0,
            acc_std: 0.05,
            acc_bias_std: 0.05,
            gyro_std: 0.005,
            gyro_bias_std: 0.002,
            att_std: 0.003,
            baro_std: 0.1,
            baro_drift_std: 0.3,
            baro_drift_tau: 120.0,
            mag_std: 0.003,
            mag_bias_std: 0.01,
            rtk_std: 0.01,
            gps_std_h: 0.3,
            gps_std_v: 0.5,
            gps_wander_h: 1.0,
            gps_wander_v: 1.5,
            gps_wander_tau: 60.0,
            gps_rate: 5.0,
        }
    }
}

impl NoiseParams {
    /// Noise-free, bias-free sensors (the GPS still updates at `gps_rate`).
    pub fn none() -> Self {
        NoiseParams {
            rpm_std: 0.0,
            rpm_quantum: 0.0,
            acc_std: 0.0,
            acc_bias_std: 0.0,
            gyro_std: 0.0,
            gyro_bias_std: 0.0,
            att_std: 0.0,
            baro_std: 0.0,
            baro_drift_std: 0.0,
            mag_std: 0.0,
            mag_bias_std: 0.0,
            rtk_std: 0.0,
            gps_std_h: 0.0,
            gps_std_v: 0.0,
            gps_wander_h: 0.0,
            gps_wander_v: 0.0,
            ..NoiseParams::default()
        }
    }

    /// `(name, value)` of every field, in declaration order.
    pub fn fields(&self) -> [(&'static str, f64); 19] {
        [
            ("rpm_std", self.rpm_std),
            ("rpm_quantum", self.rpm_quantum),
            ("acc_std", self.acc_std),
            ("acc_bias_std", self.acc_bias_std),
            ("gyro_std", self.gyro_std),
            ("gyro_bias_std", self.gyro_bias_std),
            ("att_std", self.att_std),
            ("baro_std", self.baro_std),
            ("baro_drift_std", self.baro_drift_std),
            ("baro_drift_tau", self.baro_drift_tau),
            ("mag_std", self.mag_std),
            ("mag_bias_std", self.mag_bias_std),
            ("rtk_std", self.rtk_std),
            ("gps_std_h", self.gps_std_h),
            ("gps_std_v", self.gps_std_v),
            ("gps_wander_h", self.gps_wander_h),
            ("gps_wander_v", self.gps_wander_v),
            ("gps_wander_tau", self.gps_wander_tau),
            ("gps_rate", self.gps_rate),
        ]
    }

    /// Sets the field `name`; false if there is no such field.
    pub fn set(&mut self, name: &str, value: f64) -> bool {
        let slot = match name {
            "rpm_std" => &mut self.rpm_std,
            "rpm_quantum" => &mut self.rpm_quantum,
            "acc_std" => &mut self.acc_std,
            "acc_bias_std" => &mut self.acc_bias_std,
            "gyro_std" => &mut self.gyro_std,
            "gyro_bias_std" => &mut self.gyro_bias_std,
            "att_std" => &mut self.att_std,
            "baro_std" => &mut self.baro_std,
            "baro_drift_std" => &mut self.baro_drift_std,
            "baro_drift_tau" => &mut self.baro_drift_tau,
            "mag_std" => &mut self.mag_std,
            "mag_bias_std" => &mut self.mag_bias_std,
            "rtk_std" => &mut self.rtk_std,
            "gps_std_h" => &mut self.gps_std_h,
            "gps_std_v" => &mut self.gps_std_v,
            "gps_wander_h" => &mut self.gps_wander_h,
            "gps_wander_v" => &mut self.gps_wander_v,
            "gps_wander_tau" => &mut self.gps_wander_tau,
            "gps_rate" => &mut self.gps_rate,
            _ => return false,
        };
        *slot = value;
        true
    }

    /// Checks every value: all >= 0 and finite; time constants and the GPS rate > 0.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in self.fields() {
            let strictly = matches!(name, "baro_drift_tau" | "gps_wander_tau" | "gps_rate");
            let ok = v.is_finite() && if strictly { v > 0.0 } else { v >= 0.0 };
            if !ok {
                let need = if strictly { "> 0" } else { ">= 0" };
                return Err(Error::invalid(
                    &format!("noise.{name}"),
                    format!("must be {need} and finite, got {v}"),
                ));
            }
        }
        Ok(())
    }
}

/// The true quantities sensors measure at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Time, s.
    pub t: f64,
    /// Position, ENU m.
    pub pos: Vector3<f64>,
    /// Attitude, body -> world.
    pub att: UnitQuaternion<f64>,
    /// Body rate, rad/s.
    pub rate: Vector3<f64>,
    /// Body specific force, m/s^2.
    pub specific_force: Vector3<f64>,
    /// Rotor speeds, rad/s.
    pub rotor: [f64; 4],
}

/// One sample of every sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// ESC rotor speeds, rev/min.
    pub rpm: [f64; 4],
    /// Accelerometer, m/s^2 body.
    pub acc: Vector3<f64>,
    /// Gyroscope, rad/s body.
    pub gyro: Vector3<f64>,
    /// Reported attitude (w, x, y, z), body -> world.
    pub quat: [f64; 4],
    /// Barometric altitude, m.
    pub baro: f64,
    /// Magnetometer, gauss body.
    pub mag: Vector3<f64>,
    /// RTK position, ENU m.
    pub rtk: Vector3<f64>,
    /// GPS position, ENU m (held between fixes).
    pub gps: Vector3<f64>,
    /// The barometer drift now (truth), m.
    pub baro_drift: f64,
}

/// The constant biases drawn for one flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biases {
    /// Accelerometer bias, m/s^2.
    pub acc: Vector3<f64>,
    /// Gyroscope bias, rad/s.
    pub gyro: Vector3<f64>,
    /// Magnetometer hard-iron bias, gauss.
    pub mag: Vector3<f64>,
}

/// The sensor suite with its random state. Each sensor draws from its own
/// stream, so changing one sensor's noise leaves the others' samples alone.
#[derive(Debug, Clone)]
pub struct Sensors {
    p: NoiseParams,
    h0: f64,
    field: Vector3<f64>,
    biases: Biases,
    baro_drift: f64,
    gps_err: Vector3<f64>,
    gps_fix: Vector3<f64>,
    next_fix: f64,
    fix_index: u64,
    last_fix_t: f64,
    rng: [Rng; 8],
}

fn normal3(rng: &mut Rng) -> Vector3<f64> {
    Vector3::new(rng.normal(), rng.normal(), rng.normal())
}

/// One step of a stationary Gauss-Markov process.
fn gauss_markov(x: f64, std: f64, tau: f64, dt: f64, rng: &mut Rng) -> f64 {
    let phi = (-dt / tau).exp();
    x * phi + std * (1.0 - phi * phi).max(0.0).sqrt() * rng.normal()
}

impl Sensors {
    /// Sensors with noise `p`, barometer offset `h0` (m) and Earth field
    /// `field` (world ENU, gauss); `seed` fixes every random stream.
    pub fn new(p: &NoiseParams, h0: f64, field: Vector3<f64>, seed: u64) -> Self {
        let mut rng: [Rng; 8] = std::array::from_fn(|i| {
            Rng::new(seed ^ (0x5E45_0000_0000_0000 + i as u64 * 0x9E37_79B9))
        });
        let [bias_rng, drift_rng, gps_rng, ..] = &mut rng;
        let biases = Biases {
            acc: normal3(bias_rng) * p.acc_bias_std,
            gyro: normal3(bias_rng) * p.gyro_bias_std,
            mag: normal3(bias_rng) * p.mag_bias_std,
        };
        let baro_drift = p.baro_drift_std * drift_rng.normal();
        let gps_err = normal3(gps_rng).component_mul(&Vector3::new(
            p.gps_wander_h,
            p.gps_wander_h,
            p.gps_wander_v,
        ));
        Sensors {
            p: *p,
            h0,
            field,
            biases,
            baro_drift,
            gps_err,
            gps_fix: Vector3::zeros(),
            next_fix: 0.0,
            fix_index: 0,
            last_fix_t: 0.0,
            rng,
        }
    }

    /// The biases drawn for this flight.
    pub fn biases(&self) -> Biases {
        self.biases
    }

    /// Samples every sensor at `x`; `dt` is the time since the previous sample.
    pub fn sample(&mut self, x: &Truth, dt: f64) -> Measurement {
        let p = self.p;
        let [_, drift_rng, gps_rng, rpm_rng, imu_rng, att_rng, baro_mag_rng, pos_rng] =
            &mut self.rng;

        let mut rpm = [0.0; 4];
        for (out, w) in rpm.iter_mut().zip(x.rotor.iter()) {
            let mut r = w / RPM_TO_RAD_S + p.rpm_std * rpm_rng.normal();
            if p.rpm_quantum > 0.0 {
                r = (r / p.rpm_quantum).round() * p.rpm_quantum;
            }
            *out = r.max(0.0);
        }

        let acc = x.specific_force + self.biases.acc + normal3(imu_rng) * p.acc_std;
        let gyro = x.rate + self.biases.gyro + normal3(imu_rng) * p.gyro_std;

        let q = if p.att_std > 0.0 {
            x.att * UnitQuaternion::from_scaled_axis(normal3(att_rng) * p.att_std)
        } else {
            x.att
        };
        let mut quat = [q.w, q.i, q.j, q.k];
        if quat[0] < 0.0 {
            quat = quat.map(|c| -c);
        }

        if dt > 0.0 {
            self.baro_drift = gauss_markov(
                self.baro_drift,
                p.baro_drift_std,
                p.baro_drift_tau,
                dt,
                drift_rng,
            );
        }
        let baro = self.h0 + x.pos.z + self.baro_drift + p.baro_std * baro_mag_rng.normal();
        let mag = x.att.inverse_transform_vector(&self.field)
            + self.biases.mag
            + normal3(baro_mag_rng) * p.mag_std;

        let rtk = x.pos + normal3(pos_rng) * p.rtk_std;

        if x.t >= self.next_fix - 1e-9 {
            let since = x.t - self.last_fix_t;
            if self.fix_index > 0 && since > 0.0 {
                let tau = p.gps_wander_tau;
                self.gps_err = Vector3::new(
                    gauss_markov(self.gps_err.x, p.gps_wander_h, tau, since, gps_rng),
                    gauss_markov(self.gps_err.y, p.gps_wander_h, tau, since, gps_rng),
                    gauss_markov(self.gps_err.z, p.gps_wander_v, tau, since, gps_rng),
                );
            }
            let white = normal3(gps_rng).component_mul(&Vector3::new(
                p.gps_std_h,
                p.gps_std_h,
                p.gps_std_v,
            ));
            self.gps_fix = x.pos + self.gps_err + white;
            self.last_fix_t = x.t;
            self.fix_index += 1;
            // Epochs on a fixed grid, so the fix rate does not drift with the output rate.
            let period = 1.0 / p.gps_rate;
            self.next_fix = ((x.t / period + 1e-9).floor() + 1.0) * period;
        }

        Measurement {
            rpm,
            acc,
            gyro,
            quat,
            baro,
            mag,
            rtk,
            gps: self.gps_fix,
            baro_drift: self.baro_drift,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(t: f64) -> Truth {
        Truth {
            t,
            pos: Vector3::new(1.0, 2.0, 3.0),
            att: UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7),
            rate: Vector3::new(0.1, 0.0, -0.2),
            specific_force: Vector3::new(0.3, -0.1, 9.7),
            rotor: [1500.0, 1400.0, 1450.0, 1550.0],
        }
    }

    fn std_of(v: &[f64]) -> f64 {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0)).sqrt()
    }

    #[test]
    fn white_noise_has_the_configured_spread() {
        let p = NoiseParams::default();
        let field = Vector3::new(0.0, 0.4, -0.1);
        let mut s = Sensors::new(&p, 900.0, field, 3);
        let b = s.biases();
        let n = 20_000;
        let (mut acc, mut gyro, mut mag, mut rtk) = (vec![], vec![], vec![], vec![]);
        let x0 = truth(0.0);
        let mut fixes = 0;
        let mut last_gps = Vector3::zeros();
        for k in 0..n {
            let x = truth(k as f64 * 0.02);
            let m = s.sample(&x, 0.02);
            acc.push(m.acc.x - x0.specific_force.x - b.acc.x);
            gyro.push(m.gyro.y - x0.rate.y - b.gyro.y);
            mag.push(m.mag.z - x0.att.inverse_transform_vector(&field).z - b.mag.z);
            rtk.push(m.rtk.x - x0.pos.x);
            for r in m.rpm {
                assert_eq!((r / p.rpm_quantum).round() * p.rpm_quantum, r);
            }
            if m.gps != last_gps {
                fixes += 1;
                last_gps = m.gps;
            }
        }
        for (got, want) in [
            (std_of(&acc), p.acc_std),
            (std_of(&gyro), p.gyro_std),
            (std_of(&mag), p.mag_std),
            (std_of(&rtk), p.rtk_std),
        ] {
            assert!((got / want - 1.0).abs() < 0.04, "std {got} vs {want}");
        }
        // 400 s at 5 Hz.
        assert_eq!(fixes, 2000);
    }

    #[test]
    fn noise_free_sensors_read_truth() {
        let field = Vector3::new(0.01, 0.4, -0.1);
        let mut s = Sensors::new(&NoiseParams::none(), 10.0, field, 0);
        let x = truth(0.0);
        let m = s.sample(&x, 0.0);
        assert!((m.acc - x.specific_force).norm() < 1e-15);
        assert!((m.rtk - x.pos).norm() < 1e-15);
        assert!((m.gps - x.pos).norm() < 1e-15);
        assert!((m.baro - 13.0).abs() < 1e-12);
        assert!((x.att.transform_vector(&m.mag) - field).norm() < 1e-12);
        assert!((m.rpm[0] - 1500.0 / RPM_TO_RAD_S).abs() < 1e-9);
    }

    #[test]
    fn set_and_validate_name_the_field() {
        let mut p = NoiseParams::default();
        assert!(p.set("acc_std", 0.2));
        assert_eq!(p.acc_std, 0.2);
        assert!(!p.set("bogus", 1.0));
        p.set("gps_rate", 0.0);
        assert!(p
            .validate()
            .unwrap_err()
            .to_string()
            .contains("noise.gps_rate"));
    }
}
