//! The filter fed one native sample at a time (a live loop: no log behind it).
//!
//! [`OdometryStep`] carries the [`Filter`] at the time of the last sample,
//! that sample's measurements fused, and the sample's specific force and
//! attitude, held until the next one. [`OdometryStep::step`] does for one
//! new sample what [`Odometry::advance`](super::Odometry::advance) does when
//! it reaches a native sample: propagate with the held sample to the new
//! sample's time (and the velocity prior over that interval), then fuse the
//! new sample's rotor drag, thrust and barometer. A position fix for the
//! previous sample is fused first when given, where
//! [`Odometry::run`](super::Odometry::run) fuses one after recording, and a
//! body-velocity measurement of the new sample last, as `run` fuses one
//! before recording (against the sample's attitude, as `run` interpolates
//! it at a native sample's time). The update code is
//! [`Odometry`](super::Odometry)'s own, so a stream of samples gives the
//! offline filter's bits (tested below), and a step allocates nothing: the
//! state is fixed-size.

use nalgebra::{Matrix3, Vector3};

use super::filter::{Filter, Matrix, Vector};
use super::model::Model;
use super::run::{
    attitude_between, check_body, fuse_body, fuse_fix, fuse_measurements, normalise_quat,
    propagate_held, rotation,
};
use crate::error::{check_finite, Error, Result};

/// One native sample, checked: time, specific force, attitude, rotor speeds
/// and (optionally) barometric altitude.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    t: f64,
    acc: Vector3<f64>,
    quat: [f64; 4],
    rot: Matrix3<f64>,
    rpm: [f64; 4],
    baro: Option<f64>,
}

impl Sample {
    /// Checks a sample, as [`Streams::new`](super::Streams::new) checks each
    /// of its rows.
    ///
    /// Args: `t` s; `acc` m/s^2 body FLU; `quat` (w, x, y, z) body -> world,
    /// unit norm within 1e-3 (renormalised); `rpm` rev/min >= 0; `baro` m
    /// (its start offset removed) or None.
    ///
    /// # Errors
    /// A non-finite value, a quaternion far from unit norm, a negative rotor speed.
    pub fn new(
        t: f64,
        acc: [f64; 3],
        quat: [f64; 4],
        rpm: [f64; 4],
        baro: Option<f64>,
    ) -> Result<Self> {
        check_finite("t", &[t])?;
        check_finite("acc", &acc)?;
        check_finite("quat", &quat)?;
        check_finite("rpm", &rpm)?;
        if let Some(b) = baro {
            check_finite("baro", &[b])?;
        }
        let mut q = quat;
        normalise_quat(&mut q).map_err(|norm| {
            Error::invalid(
                "quat",
                format!("has norm {norm}, expected a unit quaternion"),
            )
        })?;
        if rpm.iter().any(|&v| v < 0.0) {
            return Err(Error::invalid(
                "rpm",
                format!("has a negative rotor speed: {rpm:?}"),
            ));
        }
        Ok(Sample {
            t,
            acc: Vector3::new(acc[0], acc[1], acc[2]),
            quat: q,
            rot: rotation(&q),
            rpm,
            baro,
        })
    }

    /// The sample's time, s.
    pub fn t(&self) -> f64 {
        self.t
    }
}

/// A body-frame velocity measurement: velocity (m/s), its covariance
/// (row-major 3 x 3, (m/s)^2) and the innovation gate (standard deviations;
/// infinite: none).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyVelocity {
    /// Velocity, body frame, m/s.
    pub z: [f64; 3],
    /// Covariance, row-major 3 x 3, (m/s)^2.
    pub cov: [f64; 9],
    /// Innovation gate, standard deviations of the normalised innovation.
    pub gate: f64,
}

/// The filter stepped one native sample at a time.
#[derive(Debug, Clone)]
pub struct OdometryStep {
    filter: Filter,
    time: f64,
    acc: Vector3<f64>,
    rot: Matrix3<f64>,
    last_baro: Option<f64>,
    rejected: usize,
}

impl OdometryStep {
    /// A filter at the time of sample `first` with state `x0` and covariance
    /// `p0`; the measurements of `first` are fused (as
    /// [`Odometry::new`](super::Odometry::new) fuses its sample 0).
    ///
    /// # Errors
    /// As [`Filter::new`], or a numerical failure in the first updates.
    pub fn new(model: Model, x0: Vector, p0: Matrix, first: &Sample) -> Result<Self> {
        let filter = Filter::new(model, x0, p0)?;
        let mut s = OdometryStep {
            filter,
            time: first.t,
            acc: first.acc,
            rot: first.rot,
            last_baro: None,
            rejected: 0,
        };
        s.fuse(first)?;
        Ok(s)
    }

    /// Starts again at sample `first` with a new state and covariance (as [`OdometryStep::new`]).
    ///
    /// # Errors
    /// As [`Filter::reset`], or a numerical failure in the first updates.
    pub fn reset(&mut self, x0: Vector, p0: Matrix, first: &Sample) -> Result<()> {
        self.filter.reset(x0, p0)?;
        self.time = first.t;
        self.acc = first.acc;
        self.rot = first.rot;
        self.last_baro = None;
        self.rejected = 0;
        self.fuse(first)
    }

    fn fuse(&mut self, s: &Sample) -> Result<()> {
        fuse_measurements(
            &mut self.filter,
            &s.acc,
            &s.rot,
            &s.rpm,
            s.baro,
            &mut self.last_baro,
        )?;
        self.filter.check_finite()
    }

    /// The time of the last sample, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// The filter (state, covariance, model).
    pub fn filter(&self) -> &Filter {
        &self.filter
    }

    /// Body-velocity measurements rejected by the innovation gate since the last reset.
    pub fn rejected(&self) -> usize {
        self.rejected
    }

    /// Fuses a position fix `z` (ENU m) with `std` m per axis at the last sample's time.
    ///
    /// # Errors
    /// A non-finite fix, `std` not positive, a numerical failure.
    pub fn fuse_position(&mut self, z: &[f64; 3], std: f64) -> Result<()> {
        fuse_fix(&mut self.filter, z, std)
    }

    /// One sample: fuses `fix` (a position, ENU m, and its std, m) at the
    /// last sample's time when given, propagates with the last sample's
    /// specific force and attitude to `s`'s time, fuses `s`'s measurements,
    /// then `body` (`s`'s body velocity) when given and inside its gate; `s`
    /// is held for the next step.
    ///
    /// The arguments are checked before the state changes.
    ///
    /// # Errors
    /// `s` not after the last sample, a non-finite fix or a `std` not
    /// positive, a non-finite body velocity or covariance or a gate not
    /// positive, or a numerical failure (the state is then not usable:
    /// start again with [`OdometryStep::reset`]).
    pub fn step(
        &mut self,
        s: &Sample,
        fix: Option<(&[f64; 3], f64)>,
        body: Option<&BodyVelocity>,
    ) -> Result<()> {
        self.check(s, fix, body)?;
        if let Some((z, std)) = fix {
            self.fuse_position(z, std)?;
        }
        propagate_held(&mut self.filter, s.t - self.time, &self.acc, &self.rot)?;
        self.time = s.t;
        self.acc = s.acc;
        self.rot = s.rot;
        self.fuse(s)?;
        if let Some(b) = body {
            // the attitude at a native sample's time, as Odometry::attitude interpolates it
            let rot = attitude_between(&s.quat, &s.quat, 0.0);
            fuse_body(
                &mut self.filter,
                &b.z,
                &b.cov,
                &rot,
                b.gate,
                &mut self.rejected,
            )?;
        }
        Ok(())
    }

    /// The argument checks of [`OdometryStep::step`], without stepping: a
    /// caller that must not start other work (a network's step) on a sample
    /// the filter would refuse checks it first.
    ///
    /// # Errors
    /// As [`OdometryStep::step`]'s argument errors.
    pub fn check(
        &self,
        s: &Sample,
        fix: Option<(&[f64; 3], f64)>,
        body: Option<&BodyVelocity>,
    ) -> Result<()> {
        if s.t <= self.time {
            // finite: checked by Sample::new
            return Err(Error::invalid(
                "t",
                format!(
                    "must be after the last sample's time ({} s), got {} s",
                    self.time, s.t
                ),
            ));
        }
        if let Some((z, std)) = fix {
            check_finite("fix", z)?;
            if !(std.is_finite() && std > 0.0) {
                return Err(Error::invalid(
                    "fix_std",
                    format!("must be > 0 and finite, got {std}"),
                ));
            }
        }
        if let Some(b) = body {
            check_body(&b.z, &b.cov, b.gate)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::odometry::{Odometry, Streams, N};

    /// The filter tests' model with the barometer switched as asked and a velocity prior.
    fn model(baro: bool) -> Model {
        let mut m = crate::odometry::tests::model();
        m.use_baro = baro;
        m.noise.velocity_prior = [0.5, 0.5, 0.3];
        m
    }

    /// Native streams, row-major: (t, acc, quat, rpm, baro).
    type Flight = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>);

    /// A wobbling, accelerating flight's native streams, 200 Hz.
    fn flight(n: usize) -> Flight {
        let (mut t, mut acc, mut quat, mut rpm, mut baro) =
            (vec![], vec![], vec![], vec![], vec![]);
        for i in 0..n {
            let s = i as f64 * 0.005;
            t.push(1.0 + s);
            acc.extend([
                0.3 * (3.0 * s).sin(),
                -0.2 * (2.0 * s).cos(),
                9.7 + 0.1 * s.sin(),
            ]);
            let (r, p, y) = (0.05 * (s * 1.3).sin(), -0.04 * s.cos(), 0.2 * s);
            let q = nalgebra::UnitQuaternion::from_euler_angles(r, p, y);
            // a norm slightly off 1: both paths renormalise it
            quat.extend([q.w * 1.0002, q.i * 1.0002, q.j * 1.0002, q.k * 1.0002]);
            rpm.extend([
                15000.0 + 300.0 * s.sin(),
                15100.0,
                14900.0 + 50.0 * s,
                15050.0,
            ]);
            // held for two samples now and then, as a slower barometer is
            baro.push(0.5 + 0.1 * ((i / 2) as f64 * 0.01).sin());
        }
        (t, acc, quat, rpm, baro)
    }

    fn x0() -> Vector {
        let mut x = Vector::zeros();
        x[0] = 1.0;
        x[3] = 0.4;
        x[13] = 1.0;
        x[14] = 1.0;
        x
    }

    fn p0() -> Matrix {
        Matrix::from_diagonal(&Vector::from_fn(|i, _| 0.01 + 0.001 * i as f64))
    }

    fn sample(data: &Flight, i: usize, baro: bool) -> Sample {
        let (t, acc, quat, rpm, b) = data;
        let a = [acc[3 * i], acc[3 * i + 1], acc[3 * i + 2]];
        let q = [
            quat[4 * i],
            quat[4 * i + 1],
            quat[4 * i + 2],
            quat[4 * i + 3],
        ];
        let r = [rpm[4 * i], rpm[4 * i + 1], rpm[4 * i + 2], rpm[4 * i + 3]];
        Sample::new(t[i], a, q, r, baro.then(|| b[i])).unwrap()
    }

    #[test]
    fn stepping_samples_is_the_offline_run_bit_for_bit() {
        let n = 400;
        let data = flight(n);
        // a body velocity at every sample, now and then far off (the gate rejects those)
        let z: Vec<[f64; 3]> = (0..n)
            .map(|i| {
                let off = if i % 37 == 5 { 3.0 } else { 0.0 };
                [0.4 + 0.01 * (i as f64).sin() + off, -0.02, 0.01]
            })
            .collect();
        let c: Vec<[f64; 9]> = (0..n)
            .map(|i| {
                let v = 0.01 + 1e-4 * i as f64;
                [v, 0.002, 0.0, 0.002, v, 0.001, 0.0, 0.001, 2.0 * v]
            })
            .collect();
        let gate = 3.0;
        for (baro, with_body) in [(false, false), (true, false), (false, true), (true, true)] {
            let (t, acc, quat, rpm, b) = &data;
            let streams = Streams::new(t, acc, quat, rpm, baro.then_some(b.as_slice())).unwrap();
            let mut off = Odometry::new(model(baro), streams, x0(), p0()).unwrap();
            let fixes: Vec<[f64; 3]> = (0..n).map(|i| [1.0 + 0.01 * i as f64, 0.0, 0.5]).collect();
            let body = |a: usize, e: usize| with_body.then(|| (&z[a..e], &c[a..e]));
            let mut offline = Vec::new();
            // fixes while the position is there (first half), then dead reckoning
            off.run(
                &t[1..n / 2],
                &fixes[1..n / 2],
                0.02,
                body(1, n / 2),
                gate,
                |_, f| offline.push(f.x),
            )
            .unwrap();
            off.run(&t[n / 2..], &[], 0.02, body(n / 2, n), gate, |_, f| {
                offline.push(f.x)
            })
            .unwrap();
            let mut on =
                OdometryStep::new(model(baro), x0(), p0(), &sample(&data, 0, baro)).unwrap();
            let mut online = Vec::new();
            for i in 1..n {
                let fix = (1..n / 2)
                    .contains(&(i - 1))
                    .then_some((&fixes[i - 1], 0.02));
                let bv = BodyVelocity {
                    z: z[i],
                    cov: c[i],
                    gate,
                };
                on.step(&sample(&data, i, baro), fix, with_body.then_some(&bv))
                    .unwrap();
                online.push(on.filter().x);
            }
            assert_eq!(online.len(), offline.len());
            for (a, b) in online.iter().zip(&offline) {
                assert_eq!(a, b, "baro {baro}, body {with_body}");
            }
            assert_eq!(on.filter().p, off.filter().p);
            assert_eq!(on.time(), off.time());
            assert_eq!(on.rejected(), off.rejected());
            assert_eq!(on.rejected() > 0, with_body);
        }
    }

    #[test]
    fn reset_is_a_new_filter() {
        let data = flight(20);
        let mut a = OdometryStep::new(model(true), x0(), p0(), &sample(&data, 0, true)).unwrap();
        for i in 1..10 {
            a.step(&sample(&data, i, true), None, None).unwrap();
        }
        a.reset(x0(), p0(), &sample(&data, 10, true)).unwrap();
        let mut b = OdometryStep::new(model(true), x0(), p0(), &sample(&data, 10, true)).unwrap();
        for i in 11..20 {
            a.step(&sample(&data, i, true), None, None).unwrap();
            b.step(&sample(&data, i, true), None, None).unwrap();
        }
        assert_eq!(a.filter().x, b.filter().x);
        assert_eq!(a.filter().p, b.filter().p);
    }

    #[test]
    fn bad_samples_and_steps_are_errors_that_leave_the_state() {
        let q = [1.0, 0.0, 0.0, 0.0];
        let g = [0.0, 0.0, 9.8];
        assert!(Sample::new(0.0, g, q, [1.0; 4], None).is_ok());
        assert!(Sample::new(f64::NAN, g, q, [1.0; 4], None).is_err());
        assert!(Sample::new(0.0, [0.0, f64::INFINITY, 9.8], q, [1.0; 4], None).is_err());
        assert!(Sample::new(0.0, g, [0.5, 0.0, 0.0, 0.0], [1.0; 4], None).is_err());
        assert!(Sample::new(0.0, g, [f64::NAN, 0.0, 0.0, 0.0], [1.0; 4], None).is_err());
        assert!(Sample::new(0.0, g, q, [1.0, -1.0, 1.0, 1.0], None).is_err());
        assert!(Sample::new(0.0, g, q, [1.0; 4], Some(f64::NAN)).is_err());
        let s0 = Sample::new(0.0, g, q, [1.0; 4], None).unwrap();
        let mut f = OdometryStep::new(model(false), x0(), p0(), &s0).unwrap();
        let before = (f.filter().x, f.filter().p, f.time());
        let s1 = Sample::new(0.01, g, q, [1.0; 4], None).unwrap();
        for (s, fix) in [
            (&s0, None),                                // not after the last sample
            (&s1, Some((&[0.0, f64::NAN, 0.0], 0.02))), // a NaN fix
            (&s1, Some((&[0.0, 0.0, 0.0], 0.0))),       // a zero std
            (&s1, Some((&[0.0, 0.0, 0.0], f64::NAN))),  // a NaN std
        ] {
            assert!(matches!(
                f.step(s, fix, None),
                Err(Error::InvalidArgument { .. } | Error::NonFinite { .. })
            ));
            assert_eq!((f.filter().x, f.filter().p, f.time()), before);
        }
        let nan_body = BodyVelocity {
            z: [0.0, f64::NAN, 0.0],
            cov: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            gate: 3.0,
        };
        let no_gate = BodyVelocity {
            gate: 0.0,
            z: [0.0; 3],
            ..nan_body
        };
        for body in [&nan_body, &no_gate] {
            assert!(f.step(&s1, None, Some(body)).is_err());
            assert_eq!((f.filter().x, f.filter().p, f.time()), before);
        }
        f.step(&s1, Some((&[0.0, 0.0, 0.0], 0.02)), None).unwrap();
        assert_eq!(f.time(), 0.01);
        assert_eq!(f.filter().x.len(), N);
    }
}
