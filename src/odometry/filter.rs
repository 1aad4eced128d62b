//! The filter proper: state, covariance, one propagation step and the
//! measurement updates (see the module docs of [`crate::odometry`]).

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

use super::model::Model;
use super::{B, BARO, D, GRAVITY, N, P, SC, SD, V, W};
use crate::error::{Error, Result};

/// A state vector.
pub type Vector = SVector<f64, N>;
/// A state covariance.
pub type Matrix = SMatrix<f64, N, N>;

/// Rows of the process Jacobian that differ from the identity (p and v).
type EBlock = SMatrix<f64, 6, N>;

/// State, covariance and model. All work is on fixed-size matrices: nothing
/// allocates after construction.
#[derive(Debug, Clone)]
pub struct Filter {
    /// The state (module docs: layout).
    pub x: Vector,
    /// Its covariance.
    pub p: Matrix,
    model: Model,
    /// The velocity prior's anchor: the fixes' average over the prior's
    /// reversion time (the last fix with an infinite one); None before the
    /// first fix since the last reset.
    anchor: Option<Vector3<f64>>,
    /// Time propagated since the last fix, s.
    since_fix: f64,
}

fn check_state(x: &Vector, p: &Matrix) -> Result<()> {
    crate::error::check_finite("x0", x.as_slice())?;
    crate::error::check_finite("P0", p.as_slice())?;
    for i in 0..N {
        if p[(i, i)] < 0.0 {
            return Err(Error::invalid(
                "P0",
                format!("diagonal entry {i} is negative ({})", p[(i, i)]),
            ));
        }
        for j in 0..i {
            let (a, b) = (p[(i, j)], p[(j, i)]);
            if (a - b).abs() > 1e-9 * (1.0 + a.abs().max(b.abs())) {
                return Err(Error::invalid(
                    "P0",
                    format!("not symmetric: P[{i}, {j}] = {a} but P[{j}, {i}] = {b}"),
                ));
            }
        }
    }
    Ok(())
}

impl Filter {
    /// A filter at state `x0` with covariance `p0`.
    ///
    /// # Errors
    /// An invalid model field, a non-finite state or covariance, or a
    /// covariance with a negative diagonal or not symmetric.
    pub fn new(model: Model, x0: Vector, p0: Matrix) -> Result<Self> {
        model.check()?;
        check_state(&x0, &p0)?;
        Ok(Filter {
            x: x0,
            p: p0,
            model,
            anchor: None,
            since_fix: 0.0,
        })
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Replaces state and covariance (checked as in [`Filter::new`]).
    pub fn reset(&mut self, x0: Vector, p0: Matrix) -> Result<()> {
        check_state(&x0, &p0)?;
        self.x = x0;
        self.p = p0;
        self.anchor = None;
        self.since_fix = 0.0;
        Ok(())
    }

    /// The velocity prior's anchor (None before the first fix since the last reset).
    pub fn anchor(&self) -> Option<Vector3<f64>> {
        self.anchor
    }

    /// Errors if the state or covariance became non-finite.
    pub fn check_finite(&self) -> Result<()> {
        let ok = self.x.iter().all(|v| v.is_finite()) && self.p.iter().all(|v| v.is_finite());
        if ok {
            Ok(())
        } else {
            Err(Error::Numerical(
                "odometry filter diverged: its state or covariance became non-finite".into(),
            ))
        }
    }

    /// World acceleration (gravity removed) for specific force `f` and attitude `rot`.
    pub fn acceleration(&self, f: &Vector3<f64>, rot: &Matrix3<f64>) -> Vector3<f64> {
        let b = Vector3::new(self.x[B], self.x[B + 1], self.x[B + 2]);
        let mut a = rot * (f - b);
        a[0] -= self.x[D];
        a[1] -= self.x[D + 1];
        a[2] -= GRAVITY;
        a
    }

    /// The rows of F - I belonging to p and v for an interval dt.
    fn e_block(dt: f64, rot: &Matrix3<f64>) -> EBlock {
        let mut e = EBlock::zeros();
        let h = 0.5 * dt * dt;
        for i in 0..3 {
            e[(i, V + i)] = dt;
            for j in 0..3 {
                e[(i, B + j)] = -h * rot[(i, j)];
                e[(3 + i, B + j)] = -dt * rot[(i, j)];
            }
        }
        for i in 0..2 {
            e[(i, D + i)] = -h;
            e[(3 + i, D + i)] = -dt;
        }
        e
    }

    /// The exact process Jacobian F of one interval (for tests and oracles).
    pub fn transition(&self, dt: f64, rot: &Matrix3<f64>) -> Matrix {
        let mut f = Matrix::identity();
        let e = Self::e_block(dt, rot);
        for i in 0..6 {
            for j in 0..N {
                f[(i, j)] += e[(i, j)];
            }
        }
        let phi = self.model.wind_decay(dt);
        for i in 0..2 {
            f[(W + i, W + i)] = phi;
        }
        f
    }

    /// The process noise Q of one interval.
    pub fn process_noise(&self, dt: f64) -> Matrix {
        let mut q = Matrix::zeros();
        self.add_process_noise(&mut q, dt);
        q
    }

    fn add_process_noise(&self, q: &mut Matrix, dt: f64) {
        let n = &self.model.noise;
        for i in 0..3 {
            let qa = n.acc[i] * n.acc[i];
            q[(P + i, P + i)] += qa * dt * dt * dt / 3.0;
            q[(P + i, V + i)] += qa * dt * dt / 2.0;
            q[(V + i, P + i)] += qa * dt * dt / 2.0;
            q[(V + i, V + i)] += qa * dt;
            q[(B + i, B + i)] += n.bias_rw * n.bias_rw * dt;
        }
        for i in 0..2 {
            q[(D + i, D + i)] += n.offset_rw * n.offset_rw * dt;
            q[(W + i, W + i)] += self.model.wind_process_var(dt);
        }
        q[(SD, SD)] += n.drag_scale_rw * n.drag_scale_rw * dt;
        q[(SC, SC)] += n.thrust_scale_rw * n.thrust_scale_rw * dt;
        q[(BARO, BARO)] += n.baro_rw * n.baro_rw * dt;
    }

    /// Propagates over `dt` seconds with the specific force `f` (body, m/s^2)
    /// and attitude `rot` (body -> world) held over the interval.
    pub fn propagate(&mut self, dt: f64, f: &Vector3<f64>, rot: &Matrix3<f64>) {
        let a = self.acceleration(f, rot);
        self.since_fix += dt;
        for i in 0..3 {
            let v = self.x[V + i];
            self.x[P + i] += v * dt + 0.5 * a[i] * dt * dt;
            self.x[V + i] = v + a[i] * dt;
        }
        let phi = self.model.wind_decay(dt);
        for i in 0..2 {
            let mean = self.model.wind_mean[i];
            self.x[W + i] = mean + phi * (self.x[W + i] - mean);
        }
        // P' = F P F^T + Q with F = I + E, E nonzero only in the p and v rows
        let e = Self::e_block(dt, rot);
        let ep = e * self.p; // 6 x N
        let mut fp = self.p;
        for i in 0..6 {
            for j in 0..N {
                fp[(i, j)] += ep[(i, j)];
            }
        }
        let fpe = fp * e.transpose(); // N x 6
        for i in 0..N {
            for j in 0..6 {
                fp[(i, j)] += fpe[(i, j)];
            }
        }
        if phi != 1.0 {
            // F = diag(.., phi on the wind, ..) (I + E): scale the wind rows and columns
            for i in W..W + 2 {
                for j in 0..N {
                    fp[(i, j)] *= phi;
                    fp[(j, i)] *= phi;
                }
            }
        }
        self.add_process_noise(&mut fp, dt);
        // keep the covariance exactly symmetric
        self.p = (fp + fp.transpose()) * 0.5;
    }

    /// A scalar Joseph-form update: innovation `y = z - h(x)`, Jacobian `h`,
    /// noise variance `r`.
    ///
    /// # Errors
    /// The innovation variance h^T P h + r is not positive and finite.
    pub fn update_scalar(&mut self, y: f64, h: &Vector, r: f64) -> Result<()> {
        let ph = self.p * h;
        let s = h.dot(&ph) + r;
        if !(s.is_finite() && s > 0.0 && y.is_finite()) {
            return Err(Error::Numerical(format!(
                "odometry update: innovation {y} with variance {s} (must be positive and finite)"
            )));
        }
        let k = ph / s;
        self.x += k * y;
        // (I - k h^T) P (I - k h^T)^T + r k k^T, in O(N^2)
        let hp = self.p.tr_mul(h); // (h^T P)^T
        let a = self.p - k * hp.transpose();
        let ah = a * h;
        self.p = a - ah * k.transpose() + (k * k.transpose()) * r;
        Ok(())
    }

    /// Fuses the velocity prior after a propagation over `dt`: on each world
    /// axis i with a prior, the pseudo-measurement 0 = v_i + (p_i - a_i) / tau
    /// (a: the anchor; 0 = v_i with an infinite tau or before any fix) with
    /// variance velocity_prior_i^2 / dt (nothing for `dt <= 0`).
    pub fn update_velocity_prior(&mut self, dt: f64) -> Result<()> {
        if dt.is_nan() || dt <= 0.0 {
            return Ok(());
        }
        let prior = self.model.noise.velocity_prior;
        let tau = self.model.noise.velocity_prior_tau;
        let anchor = self.anchor.filter(|_| tau.is_finite());
        for (i, &s) in prior.iter().enumerate() {
            if s <= 0.0 {
                continue;
            }
            match anchor {
                Some(a) => {
                    let y = -(self.x[V + i] + (self.x[P + i] - a[i]) / tau);
                    self.update_pair(V + i, P + i, 1.0 / tau, y, s * s / dt)?;
                }
                None => self.update_state(V + i, -self.x[V + i], s * s / dt)?,
            }
        }
        Ok(())
    }

    /// [`Filter::update_scalar`] for h = e_i (a measurement of state i alone),
    /// without the products with h.
    ///
    /// # Errors
    /// As [`Filter::update_scalar`].
    pub fn update_state(&mut self, i: usize, y: f64, r: f64) -> Result<()> {
        let i = i.min(N - 1);
        let s = self.p[(i, i)] + r;
        if !(s.is_finite() && s > 0.0 && y.is_finite()) {
            return Err(Error::Numerical(format!(
                "odometry update: innovation {y} with variance {s} (must be positive and finite)"
            )));
        }
        let k: Vector = self.p.column(i) / s;
        self.x += k * y;
        // (I - k e_i^T) P (I - k e_i^T)^T + r k k^T
        let hp: Vector = self.p.row(i).transpose();
        let mut a = self.p;
        a.ger(-1.0, &k, &hp, 1.0);
        let ah: Vector = a.column(i).into_owned();
        a.ger(-1.0, &ah, &k, 1.0);
        a.ger(r, &k, &k, 1.0);
        self.p = a;
        Ok(())
    }

    /// [`Filter::update_scalar`] for h = e_i + c e_j (i != j), without the
    /// products with h (the same values to rounding).
    ///
    /// # Errors
    /// As [`Filter::update_scalar`].
    pub fn update_pair(&mut self, i: usize, j: usize, c: f64, y: f64, r: f64) -> Result<()> {
        let (i, j) = (i.min(N - 1), j.min(N - 1));
        let ph: Vector = self.p.column(i) + self.p.column(j) * c;
        let s = ph[i] + c * ph[j] + r;
        if !(s.is_finite() && s > 0.0 && y.is_finite()) {
            return Err(Error::Numerical(format!(
                "odometry update: innovation {y} with variance {s} (must be positive and finite)"
            )));
        }
        let k: Vector = ph / s;
        self.x += k * y;
        // (I - k h^T) P (I - k h^T)^T + r k k^T
        let hp: Vector = (self.p.row(i) + self.p.row(j) * c).transpose();
        let mut a = self.p;
        a.ger(-1.0, &k, &hp, 1.0);
        let ah: Vector = a.column(i) + a.column(j) * c;
        a.ger(-1.0, &ah, &k, 1.0);
        a.ger(r, &k, &k, 1.0);
        self.p = a;
        Ok(())
    }

    /// Air-relative body velocity u = R^T (v - [w; 0]).
    pub fn air_velocity(&self, rot: &Matrix3<f64>) -> Vector3<f64> {
        let vr = Vector3::new(
            self.x[V] - self.x[W],
            self.x[V + 1] - self.x[W + 1],
            self.x[V + 2],
        );
        rot.tr_mul(&vr)
    }

    /// Predicted drag specific force on body axis `j` (0 = x, 1 = y) and the
    /// row the update uses: its Jacobian except in the vertical velocity.
    ///
    /// The prediction has the whole air velocity, v_z included (through the
    /// tilt of the body axis), but the update does not move v_z on it: the
    /// drag model's error is correlated in time (its noise is the white noise
    /// with its low-frequency power, [`super::model::Noise::drag`]), and in the
    /// vertical channel, which has no other velocity measurement without a
    /// barometer, that error accumulated instead of averaging out. Measured
    /// on the shared Crazyflie flights (no barometer), 10 s outages: vertical
    /// end error 0.159 m with the v_z entry, 0.133 m without (0.208 / 0.131 m
    /// with the wind state); Blackbird val 0.665 / 0.662 m; the simulated
    /// flights (barometer) unchanged.
    pub fn drag_axis(&self, j: usize, rot: &Matrix3<f64>, rotor: f64) -> (f64, Vector) {
        let j = j.min(1);
        let u = self.air_velocity(rot);
        let k = self.model.drag_k[j] * rotor;
        let sd = self.x[SD];
        let pred = -sd * k * u[j] + self.x[B + j] + self.model.offsets[j];
        let mut h = Vector::zeros();
        for m in 0..2 {
            h[V + m] = -sd * k * rot[(m, j)];
        }
        for m in 0..2 {
            h[W + m] = sd * k * rot[(m, j)];
        }
        h[SD] = -k * u[j];
        h[B + j] = 1.0;
        (pred, h)
    }

    /// Fuses the drag model on body x then y (sequential scalar updates).
    pub fn update_drag(&mut self, f: &Vector3<f64>, rot: &Matrix3<f64>, rotor: f64) -> Result<()> {
        for j in 0..2 {
            let (pred, h) = self.drag_axis(j, rot, rotor);
            let r = self.model.noise.drag[j];
            self.update_scalar(f[j] - pred, &h, r * r)?;
        }
        Ok(())
    }

    /// Predicted body-z specific force from the thrust model and its Jacobian.
    pub fn thrust_axis(&self, rot: &Matrix3<f64>, s: f64, rotor: f64) -> (f64, Vector) {
        let m = &self.model;
        let u = self.air_velocity(rot);
        let kz = m.thrust_kz * rotor;
        let pred = self.x[SC] * m.thrust_c * s
            + kz * u[2]
            + m.thrust_kh * (u[0] * u[0] + u[1] * u[1])
            + self.x[B + 2]
            + m.offsets[2];
        let mut h = Vector::zeros();
        for i in 0..3 {
            let dv =
                kz * rot[(i, 2)] + 2.0 * m.thrust_kh * (u[0] * rot[(i, 0)] + u[1] * rot[(i, 1)]);
            h[V + i] = dv;
            if i < 2 {
                h[W + i] = -dv;
            }
        }
        h[SC] = m.thrust_c * s;
        h[B + 2] = 1.0;
        (pred, h)
    }

    /// Fuses the thrust model on body z.
    pub fn update_thrust(
        &mut self,
        f_z: f64,
        rot: &Matrix3<f64>,
        s: f64,
        rotor: f64,
    ) -> Result<()> {
        let (pred, h) = self.thrust_axis(rot, s, rotor);
        let r = self.model.noise.thrust;
        self.update_scalar(f_z - pred, &h, r * r)
    }

    /// Fuses a position fix `z` (ENU m) with standard deviation `std` (m) per axis.
    ///
    /// # Errors
    /// `std` not positive and finite, or a numerical failure.
    pub fn update_position(&mut self, z: &Vector3<f64>, std: f64) -> Result<()> {
        if !(std.is_finite() && std > 0.0) {
            return Err(Error::invalid(
                "fix_std",
                format!("must be > 0 and finite, got {std}"),
            ));
        }
        for i in 0..3 {
            self.update_state(P + i, z[i] - self.x[P + i], std * std)?;
        }
        // the anchor averages the fixes over tau: weight 1 - exp(-dt / tau) for a fix dt after the last
        let tau = self.model.noise.velocity_prior_tau;
        self.anchor = Some(match self.anchor {
            Some(a) if tau.is_finite() => a + (z - a) * (1.0 - (-self.since_fix / tau).exp()),
            _ => *z,
        });
        self.since_fix = 0.0;
        Ok(())
    }

    /// Fuses a barometric altitude `z` (m, its start offset removed) against p_z + o.
    pub fn update_baro(&mut self, z: f64) -> Result<()> {
        let mut h = Vector::zeros();
        h[P + 2] = 1.0;
        h[BARO] = 1.0;
        let r = self.model.noise.baro;
        self.update_scalar(z - self.x[P + 2] - self.x[BARO], &h, r * r)
    }

    /// Fuses a body-frame velocity `z` = R^T v (m/s) with covariance `cov`
    /// ((m/s)^2, 3 x 3), whitened by its Cholesky factor, unless its
    /// normalised innovation y^T (R^T P_vv R + cov)^-1 y exceeds `gate`^2
    /// (an innovation gate; `f64::INFINITY` fuses everything).
    ///
    /// Returns whether the measurement was fused.
    ///
    /// # Errors
    /// `cov` is not symmetric positive definite, or a numerical failure.
    pub fn update_body_velocity(
        &mut self,
        z: &Vector3<f64>,
        cov: &Matrix3<f64>,
        rot: &Matrix3<f64>,
        gate: f64,
    ) -> Result<bool> {
        let sym = (cov - cov.transpose()).abs().max();
        if sym.is_nan() || sym > 1e-12 * (1.0 + cov.abs().max()) {
            return Err(Error::invalid(
                "body velocity covariance",
                "must be symmetric and finite",
            ));
        }
        let chol = cov
            .cholesky()
            .ok_or_else(|| Error::invalid("body velocity covariance", "not positive definite"))?;
        if gate.is_finite() {
            let v = Vector3::new(self.x[V], self.x[V + 1], self.x[V + 2]);
            let y = z - rot.tr_mul(&v);
            let pvv = self.p.fixed_view::<3, 3>(V, V).into_owned();
            let s = rot.transpose() * pvv * rot + cov;
            let nis = s
                .cholesky()
                .map(|c| y.dot(&c.solve(&y)))
                .unwrap_or(f64::INFINITY);
            if nis.is_nan() || nis > gate * gate {
                return Ok(false);
            }
        }
        let l_inv = chol
            .l()
            .try_inverse()
            .ok_or_else(|| Error::invalid("body velocity covariance", "not positive definite"))?;
        // whitened measurement rows: z' = L^-1 z against L^-1 R^T v
        let zw = l_inv * z;
        let hw = l_inv * rot.transpose(); // row i: Jacobian wrt v of whitened component i
        for i in 0..3 {
            let mut h = Vector::zeros();
            let mut pred = 0.0;
            for m in 0..3 {
                h[V + m] = hw[(i, m)];
                pred += hw[(i, m)] * self.x[V + m];
            }
            self.update_scalar(zw[i] - pred, &h, 1.0)?;
        }
        Ok(true)
    }
}
