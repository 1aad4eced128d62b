//! Running the filter over a log's native-rate streams.
//!
//! [`Odometry`] holds the streams of one flight and a [`Filter`] at time
//! `time`, with a cursor on the last native sample whose measurements (drag,
//! thrust, barometer) have been fused (`t[cursor] <= time`). Advancing to a
//! later time propagates through every native sample in between: the IMU
//! sample and attitude of sample i are held over [t_i, t_{i+1}), and at each
//! t_{i+1} reached the measurements of sample i+1 are fused. Times between
//! native samples (a slower output clock) end with a partial interval, so
//! the state does not depend on the output clock except through the
//! discretisation of the random walks' process noise and of the velocity
//! prior (tested below 1e-8).
//!
//! Each propagation over dt is followed by the velocity prior's update (when
//! the model has one).

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use super::filter::{Filter, Matrix, Vector};
use super::model::Model;
use crate::error::{check_finite, Error, Result};

/// The native-rate inputs of one flight: time, specific force, attitude,
/// rotor speeds and (optionally) barometric altitude.
#[derive(Debug, Clone)]
pub struct Streams {
    t: Vec<f64>,
    acc: Vec<[f64; 3]>,
    quat: Vec<[f64; 4]>,
    rpm: Vec<[f64; 4]>,
    baro: Option<Vec<f64>>,
}

fn rows<const K: usize>(name: &str, data: &[f64], n: usize) -> Result<Vec<[f64; K]>> {
    if data.len() != n * K {
        return Err(Error::shape(
            name,
            format!("({n}, {K})"),
            format!("{} values", data.len()),
        ));
    }
    check_finite(name, data)?;
    Ok(data
        .chunks_exact(K)
        .map(|c| {
            let mut r = [0.0; K];
            r.copy_from_slice(c);
            r
        })
        .collect())
}

impl Streams {
    /// Checks and copies the streams (row-major flat slices).
    ///
    /// Args: `t` (n,) s strictly increasing; `acc` (n, 3) m/s^2 body FLU;
    /// `quat` (n, 4) (w, x, y, z) body -> world, unit norm within 1e-3
    /// (renormalised); `rpm` (n, 4) rev/min >= 0; `baro` (n,) m or None.
    ///
    /// # Errors
    /// Wrong lengths, fewer than 2 samples, non-finite values, time not
    /// strictly increasing, a quaternion far from unit norm, a negative
    /// rotor speed.
    pub fn new(
        t: &[f64],
        acc: &[f64],
        quat: &[f64],
        rpm: &[f64],
        baro: Option<&[f64]>,
    ) -> Result<Self> {
        let n = t.len();
        if n < 2 {
            return Err(Error::shape("t", "(n,) with n >= 2", format!("({n},)")));
        }
        check_finite("t", t)?;
        if let Some(i) = t.windows(2).position(|w| w[1] <= w[0]) {
            return Err(Error::invalid(
                "t",
                format!(
                    "must be strictly increasing; t[{i}] = {} is followed by t[{}] = {}",
                    t[i],
                    i + 1,
                    t[i + 1]
                ),
            ));
        }
        let acc = rows::<3>("acc", acc, n)?;
        let mut quat = rows::<4>("quat", quat, n)?;
        for (i, q) in quat.iter_mut().enumerate() {
            normalise_quat(q).map_err(|norm| {
                Error::invalid(
                    "quat",
                    format!("sample {i} has norm {norm}, expected a unit quaternion"),
                )
            })?;
        }
        let rpm = rows::<4>("rpm", rpm, n)?;
        if let Some(i) = rpm.iter().position(|r| r.iter().any(|&v| v < 0.0)) {
            return Err(Error::invalid(
                "rpm",
                format!("sample {i} has a negative rotor speed"),
            ));
        }
        let baro = match baro {
            None => None,
            Some(b) => {
                if b.len() != n {
                    return Err(Error::shape(
                        "baro",
                        format!("({n},)"),
                        format!("({},)", b.len()),
                    ));
                }
                check_finite("baro", b)?;
                Some(b.to_vec())
            }
        };
        Ok(Streams {
            t: t.to_vec(),
            acc,
            quat,
            rpm,
            baro,
        })
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Always false (a stream has at least 2 samples).
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }

    /// The sample times, s.
    pub fn t(&self) -> &[f64] {
        &self.t
    }

    /// Whether a barometer stream is present.
    pub fn has_baro(&self) -> bool {
        self.baro.is_some()
    }

    fn rotation(&self, i: usize) -> Matrix3<f64> {
        rotation(&self.quat[i])
    }

    fn acc(&self, i: usize) -> Vector3<f64> {
        let a = self.acc[i];
        Vector3::new(a[0], a[1], a[2])
    }
}

/// Divides a quaternion by its norm; `Err(norm)` when the norm is more than
/// 1e-3 from 1 (not an attitude) or not finite.
pub(super) fn normalise_quat(q: &mut [f64; 4]) -> std::result::Result<(), f64> {
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !norm.is_finite() || (norm - 1.0).abs() > 1e-3 {
        return Err(norm);
    }
    for v in q.iter_mut() {
        *v /= norm;
    }
    Ok(())
}

/// Fuses one native sample's measurements at the filter's time: the rotor
/// drag and the thrust from the sample's specific force `f`, attitude `rot`
/// and rotor speeds, and its barometric altitude `baro` unless it repeats
/// `last_baro` (a held value, as a loader repeating the last sample gives,
/// is fused once), each as the model enables it.
pub(super) fn fuse_measurements(
    filter: &mut Filter,
    f: &Vector3<f64>,
    rot: &Matrix3<f64>,
    rpm: &[f64; 4],
    baro: Option<f64>,
    last_baro: &mut Option<f64>,
) -> Result<()> {
    let m = filter.model();
    let (use_drag, use_thrust, use_baro) = (m.use_drag, m.use_thrust, m.use_baro);
    if use_drag || use_thrust {
        let (sum_sq, rotor) = m.rotor_terms(rpm);
        if use_drag {
            filter.update_drag(f, rot, rotor)?;
        }
        if use_thrust {
            filter.update_thrust(f[2], rot, sum_sq, rotor)?;
        }
    }
    if use_baro {
        if let Some(b) = baro {
            if *last_baro != Some(b) {
                filter.update_baro(b)?;
                *last_baro = Some(b);
            }
        }
    }
    Ok(())
}

/// Propagates over `dt` > 0 with a held specific force `f` and attitude
/// `rot`, then fuses the velocity prior over `dt` (when the model has one).
pub(super) fn propagate_held(
    filter: &mut Filter,
    dt: f64,
    f: &Vector3<f64>,
    rot: &Matrix3<f64>,
) -> Result<()> {
    filter.propagate(dt, f, rot);
    if filter.model().has_velocity_prior() {
        filter.update_velocity_prior(dt)?;
    }
    Ok(())
}

/// Fuses a position fix `z` (ENU m, finite) with `std` m per axis.
pub(super) fn fuse_fix(filter: &mut Filter, z: &[f64; 3], std: f64) -> Result<()> {
    check_finite("fix", z)?;
    filter.update_position(&Vector3::new(z[0], z[1], z[2]), std)?;
    filter.check_finite()
}

/// The attitude a fraction `a` (0..1) of the way from unit quaternion `q0` to
/// `q1` (the shorter way): the quaternions linearly interpolated and normalised.
pub(super) fn attitude_between(q0: &[f64; 4], q1: &[f64; 4], a: f64) -> Matrix3<f64> {
    let mut q1 = *q1;
    if q0.iter().zip(&q1).map(|(x, y)| x * y).sum::<f64>() < 0.0 {
        q1.iter_mut().for_each(|v| *v = -*v);
    }
    let mut q = [0.0; 4];
    for k in 0..4 {
        q[k] = (1.0 - a) * q0[k] + a * q1[k];
    }
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    q.iter_mut().for_each(|v| *v /= norm);
    rotation(&q)
}

/// Checks a body-velocity measurement's arguments (finite values, a gate > 0).
pub(super) fn check_body(z: &[f64; 3], cov: &[f64; 9], gate: f64) -> Result<()> {
    check_finite("body velocity", z)?;
    check_finite("body velocity covariance", cov)?;
    if gate.is_nan() || gate <= 0.0 {
        return Err(Error::invalid("gate", format!("must be > 0, got {gate}")));
    }
    Ok(())
}

/// Fuses a checked body-frame velocity `z` (m/s) with covariance `cov`
/// (row-major 3 x 3) against the attitude `rot`, unless the innovation gate
/// rejects it (then `rejected` is counted); returns whether it was fused.
pub(super) fn fuse_body(
    filter: &mut Filter,
    z: &[f64; 3],
    cov: &[f64; 9],
    rot: &Matrix3<f64>,
    gate: f64,
    rejected: &mut usize,
) -> Result<bool> {
    let c = Matrix3::from_row_slice(cov);
    let fused = filter.update_body_velocity(&Vector3::new(z[0], z[1], z[2]), &c, rot, gate)?;
    if !fused {
        *rejected += 1;
    }
    filter.check_finite()?;
    Ok(fused)
}

/// Rotation matrix (body -> world) of a unit quaternion (w, x, y, z).
pub fn rotation(q: &[f64; 4]) -> Matrix3<f64> {
    UnitQuaternion::new_unchecked(Quaternion::new(q[0], q[1], q[2], q[3]))
        .to_rotation_matrix()
        .into_inner()
}

/// Body-velocity measurements at output times: (velocity rows, covariance rows, row-major 3 x 3).
pub type BodyRows<'a> = (&'a [[f64; 3]], &'a [[f64; 9]]);

/// One flight's streams and a filter running over them.
#[derive(Debug, Clone)]
pub struct Odometry {
    streams: Streams,
    filter: Filter,
    time: f64,
    cursor: usize,
    last_baro: Option<f64>,
    rejected: usize,
}

impl Odometry {
    /// A filter at the first sample of `streams` with state `x0` and
    /// covariance `p0`; the measurements of sample 0 are fused.
    ///
    /// # Errors
    /// As [`Filter::new`], or a numerical failure in the first updates.
    pub fn new(model: Model, streams: Streams, x0: Vector, p0: Matrix) -> Result<Self> {
        let filter = Filter::new(model, x0, p0)?;
        let time = streams.t[0];
        let mut od = Odometry {
            streams,
            filter,
            time,
            cursor: 0,
            last_baro: None,
            rejected: 0,
        };
        od.fuse_sample(0)?;
        Ok(od)
    }

    /// Back to the first sample with a new state and covariance.
    pub fn reset(&mut self, x0: Vector, p0: Matrix) -> Result<()> {
        self.filter.reset(x0, p0)?;
        self.time = self.streams.t[0];
        self.cursor = 0;
        self.last_baro = None;
        self.rejected = 0;
        self.fuse_sample(0)
    }

    /// The filter's current time, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The last native sample whose measurements are fused.
    pub fn cursor(&self) -> usize {
        self.cursor
    }

    /// Body-velocity measurements rejected by the innovation gate since the last reset.
    pub fn rejected(&self) -> usize {
        self.rejected
    }

    /// The filter (state, covariance, model).
    pub fn filter(&self) -> &Filter {
        &self.filter
    }

    /// The streams.
    pub fn streams(&self) -> &Streams {
        &self.streams
    }

    fn fuse_sample(&mut self, i: usize) -> Result<()> {
        let s = &self.streams;
        let baro = s.baro.as_ref().and_then(|b| b.get(i).copied());
        fuse_measurements(
            &mut self.filter,
            &s.acc(i),
            &s.rotation(i),
            &s.rpm[i],
            baro,
            &mut self.last_baro,
        )
    }

    /// Propagates (and fuses every native sample reached) up to time `t`.
    ///
    /// # Errors
    /// `t` earlier than the filter's time or after the last sample, or a
    /// numerical failure.
    pub fn advance(&mut self, t: f64) -> Result<()> {
        let n = self.streams.len();
        let last = self.streams.t[n - 1];
        if !(t.is_finite() && t >= self.time) {
            return Err(Error::invalid(
                "t",
                format!("cannot advance from {} s back to {t} s", self.time),
            ));
        }
        if t > last + 1e-9 * (1.0 + last.abs()) {
            return Err(Error::invalid(
                "t",
                format!("{t} s is after the last sample ({last} s)"),
            ));
        }
        while self.cursor + 1 < n && self.streams.t[self.cursor + 1] <= t {
            let next = self.streams.t[self.cursor + 1];
            self.step_to(next)?;
            self.cursor += 1;
            self.fuse_sample(self.cursor)?;
        }
        if t > self.time {
            self.step_to(t)?;
        }
        self.filter.check_finite()
    }

    fn step_to(&mut self, t: f64) -> Result<()> {
        let dt = t - self.time;
        if dt > 0.0 {
            let i = self.cursor;
            let rot = self.streams.rotation(i);
            let f = self.streams.acc(i);
            propagate_held(&mut self.filter, dt, &f, &rot)?;
        }
        self.time = t;
        Ok(())
    }

    /// The attitude at the filter's time: the quaternions of the bracketing
    /// samples linearly interpolated and normalised.
    pub fn attitude(&self) -> Matrix3<f64> {
        let s = &self.streams;
        let i = self.cursor;
        let Some(&t1) = s.t.get(i + 1) else {
            return s.rotation(i);
        };
        let t0 = s.t[i];
        let a = ((self.time - t0) / (t1 - t0)).clamp(0.0, 1.0);
        attitude_between(&s.quat[i], &s.quat[i + 1], a)
    }

    /// Fuses a position fix at the filter's time.
    pub fn fuse_position(&mut self, z: &[f64; 3], std: f64) -> Result<()> {
        fuse_fix(&mut self.filter, z, std)
    }

    /// Fuses a body-frame velocity (m/s) with covariance `cov` (row-major 3 x 3)
    /// at the filter's time, against the interpolated attitude, unless the
    /// innovation gate `gate` (standard deviations; infinite: none) rejects it.
    ///
    /// Returns whether it was fused.
    pub fn fuse_body_velocity(&mut self, z: &[f64; 3], cov: &[f64; 9], gate: f64) -> Result<bool> {
        check_body(z, cov, gate)?;
        let rot = self.attitude();
        fuse_body(&mut self.filter, z, cov, &rot, gate, &mut self.rejected)
    }

    /// Runs over output times: at each `times[j]` the filter advances, fuses
    /// `body[j]` (velocity, covariance) if given and the gate `body_gate`
    /// passes it, calls `record(j, filter)`, then fuses `fixes[j]` if
    /// `j < fixes.len()`.
    ///
    /// # Errors
    /// As [`Odometry::advance`] and the updates; `body` of another length
    /// than `times`.
    pub fn run<F: FnMut(usize, &Filter)>(
        &mut self,
        times: &[f64],
        fixes: &[[f64; 3]],
        fix_std: f64,
        body: Option<BodyRows<'_>>,
        body_gate: f64,
        mut record: F,
    ) -> Result<()> {
        if let Some((z, c)) = body {
            if z.len() != times.len() || c.len() != times.len() {
                return Err(Error::shape(
                    "body velocity",
                    format!("{} rows (one per time)", times.len()),
                    format!("{} and {} rows", z.len(), c.len()),
                ));
            }
        }
        for (j, &t) in times.iter().enumerate() {
            self.advance(t)?;
            if let Some((z, c)) = body {
                self.fuse_body_velocity(&z[j], &c[j], body_gate)?;
            }
            record(j, &self.filter);
            if let Some(fix) = fixes.get(j) {
                self.fuse_position(fix, fix_std)?;
            }
        }
        Ok(())
    }
}
