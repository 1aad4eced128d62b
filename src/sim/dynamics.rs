//! The rigid body of the paper's Eq. (1) with first-order motors, and its RK4
//! integrator.
//!
//! State: position and velocity (world ENU), attitude quaternion (body FLU ->
//! world), body angular rate, and the four rotor speeds (rad/s). With R the
//! body-to-world rotation and omega_i the rotor speeds:
//!
//! ```text
//! x' = v
//! m v' = -m g e_z + R e_z K_w sum(omega_i^2) - R D R^T (v - w)
//! q' = q (x) (0, Omega) / 2
//! J Omega' = tau - Omega x J Omega,   tau = sum r_i x (0, 0, K_w omega_i^2) - sum dir_i K_d omega_i^2 e_z
//! omega_i' = (omega_cmd_i - omega_i) / tau_m
//! ```
//!
//! with D the diagonal body-frame linear drag and w the wind (world). Rotor
//! gyroscopic and rotor-inertia reaction torques are not modelled.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::vehicle::{Vehicle, GRAVITY};

/// The simulated state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Position, world ENU, m.
    pub pos: Vector3<f64>,
    /// Velocity, world ENU, m/s.
    pub vel: Vector3<f64>,
    /// Attitude quaternion, body FLU -> world ENU (kept at unit norm).
    pub att: Quaternion<f64>,
    /// Body angular rate, rad/s.
    pub rate: Vector3<f64>,
    /// Actual rotor speeds, rad/s.
    pub rotor: [f64; 4],
}

impl State {
    /// At rest at `pos`, level, heading `yaw` (rad from east), rotors at `rotor` rad/s.
    pub fn at_rest(pos: Vector3<f64>, yaw: f64, rotor: f64) -> Self {
        let att = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw).into_inner();
        State {
            pos,
            vel: Vector3::zeros(),
            att,
            rate: Vector3::zeros(),
            rotor: [rotor; 4],
        }
    }

    /// The attitude as a unit quaternion.
    pub fn attitude(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::new_normalize(self.att)
    }

    /// True if every component is finite.
    pub fn is_finite(&self) -> bool {
        self.pos.iter().all(|v| v.is_finite())
            && self.vel.iter().all(|v| v.is_finite())
            && self.att.coords.iter().all(|v| v.is_finite())
            && self.rate.iter().all(|v| v.is_finite())
            && self.rotor.iter().all(|v| v.is_finite())
    }

    fn add_scaled(&self, d: &State, h: f64) -> State {
        let mut rotor = self.rotor;
        for (r, dr) in rotor.iter_mut().zip(d.rotor.iter()) {
            *r += h * dr;
        }
        State {
            pos: self.pos + d.pos * h,
            vel: self.vel + d.vel * h,
            att: self.att + d.att * h,
            rate: self.rate + d.rate * h,
            rotor,
        }
    }
}

/// Eq. (1) with the parameters of one vehicle, precomputed for the hot loop.
#[derive(Debug, Clone)]
pub struct Model {
    mass: f64,
    inertia: Vector3<f64>,
    inv_inertia: Vector3<f64>,
    k_w: f64,
    k_d: f64,
    pos: [[f64; 2]; 4],
    dirs: [f64; 4],
    drag: Vector3<f64>,
    inv_tau: f64,
}

/// Forces and torques acting on the body at one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wrench {
    /// Total rotor thrust along body +z, N.
    pub thrust: f64,
    /// Rotor torque about the body axes, N m.
    pub torque: Vector3<f64>,
    /// Aerodynamic drag force in the body frame, N.
    pub drag_body: Vector3<f64>,
}

impl Model {
    /// The model of `v` (assumed validated).
    pub fn new(v: &Vehicle) -> Self {
        let inertia = Vector3::from(v.inertia);
        Model {
            mass: v.mass,
            inertia,
            inv_inertia: inertia.map(|j| 1.0 / j),
            k_w: v.k_w,
            k_d: v.k_d,
            pos: v.rotor_positions(),
            dirs: v.spin_dirs(),
            drag: Vector3::from(v.drag),
            inv_tau: 1.0 / v.motor_tau,
        }
    }

    /// Mass, kg.
    pub fn mass(&self) -> f64 {
        self.mass
    }

    /// Principal inertia, kg m^2.
    pub fn inertia(&self) -> Vector3<f64> {
        self.inertia
    }

    /// Thrust, rotor torque and drag at state `s` in wind `wind` (world, m/s).
    pub fn wrench(&self, s: &State, q: &UnitQuaternion<f64>, wind: &Vector3<f64>) -> Wrench {
        let mut thrust = 0.0;
        let mut torque = Vector3::zeros();
        for i in 0..4 {
            let w = s.rotor[i];
            let f = self.k_w * w * w.abs();
            thrust += f;
            torque.x += self.pos[i][1] * f;
            torque.y -= self.pos[i][0] * f;
            torque.z -= self.dirs[i] * self.k_d * w * w.abs();
        }
        let air_body = q.inverse_transform_vector(&(s.vel - wind));
        let drag_body = -self.drag.component_mul(&air_body);
        Wrench {
            thrust,
            torque,
            drag_body,
        }
    }

    /// Specific force (non-gravitational acceleration) in the body frame,
    /// m/s^2: what an ideal accelerometer reads (about +g on z in hover).
    pub fn specific_force(&self, s: &State, wind: &Vector3<f64>) -> Vector3<f64> {
        let q = s.attitude();
        let w = self.wrench(s, &q, wind);
        (Vector3::new(0.0, 0.0, w.thrust) + w.drag_body) / self.mass
    }

    /// Time derivative of `s` with rotor commands `cmd` (rad/s) held.
    pub fn derivative(&self, s: &State, cmd: &[f64; 4], wind: &Vector3<f64>) -> State {
        let q = s.attitude();
        let w = self.wrench(s, &q, wind);
        let f_body = Vector3::new(0.0, 0.0, w.thrust) + w.drag_body;
        let acc = q.transform_vector(&f_body) / self.mass - Vector3::new(0.0, 0.0, GRAVITY);
        let omega = s.rate;
        let h = self.inertia.component_mul(&omega);
        let rate_dot = (w.torque - omega.cross(&h)).component_mul(&self.inv_inertia);
        let att_dot = s.att * Quaternion::new(0.0, omega.x, omega.y, omega.z) * 0.5;
        let mut rotor = [0.0; 4];
        for i in 0..4 {
            rotor[i] = (cmd[i] - s.rotor[i]) * self.inv_tau;
        }
        State {
            pos: s.vel,
            vel: acc,
            att: att_dot,
            rate: rate_dot,
            rotor,
        }
    }

    /// One classical fourth-order Runge-Kutta step of length `dt` (s) with
    /// `cmd` and `wind` held; the quaternion is renormalised afterwards.
    pub fn step_rk4(&self, s: &State, cmd: &[f64; 4], wind: &Vector3<f64>, dt: f64) -> State {
        let k1 = self.derivative(s, cmd, wind);
        let k2 = self.derivative(&s.add_scaled(&k1, 0.5 * dt), cmd, wind);
        let k3 = self.derivative(&s.add_scaled(&k2, 0.5 * dt), cmd, wind);
        let k4 = self.derivative(&s.add_scaled(&k3, dt), cmd, wind);
        let h = dt / 6.0;
        let mut next = s
            .add_scaled(&k1, h)
            .add_scaled(&k2, 2.0 * h)
            .add_scaled(&k3, 2.0 * h)
            .add_scaled(&k4, h);
        let n = next.att.norm();
        if n > 0.0 {
            next.att /= n;
        }
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn no_drag() -> Vehicle {
        Vehicle {
            drag: [0.0; 3],
            ..Vehicle::default()
        }
    }

    #[test]
    fn free_fall_with_motors_off_accelerates_at_g() {
        let m = Model::new(&no_drag());
        let calm = Vector3::zeros();
        let mut s = State::at_rest(Vector3::new(0.0, 0.0, 100.0), 0.3, 0.0);
        let dt = 0.002;
        let n = 1000;
        for _ in 0..n {
            s = m.step_rk4(&s, &[0.0; 4], &calm, dt);
        }
        let t = dt * n as f64;
        assert_relative_eq!(s.vel.z, -GRAVITY * t, max_relative = 1e-9);
        assert_relative_eq!(s.pos.z, 100.0 - 0.5 * GRAVITY * t * t, max_relative = 1e-9);
        assert!(s.vel.xy().norm() < 1e-12);
        // An accelerometer in free fall reads zero.
        assert!(m.specific_force(&s, &calm).norm() < 1e-12);
        // With the default drag the fall starts at g and then slows.
        let md = Model::new(&Vehicle::default());
        let s0 = State::at_rest(Vector3::zeros(), 0.0, 0.0);
        let d0 = md.derivative(&s0, &[0.0; 4], &calm);
        assert_relative_eq!(d0.vel.z, -GRAVITY, max_relative = 1e-12);
        let d1 = md.derivative(&s, &[0.0; 4], &calm);
        assert!(d1.vel.z > -GRAVITY);
    }

    #[test]
    fn hover_speed_balances_weight() {
        let v = Vehicle::default();
        let m = Model::new(&v);
        let w = v.hover_omega();
        assert_relative_eq!(
            w,
            (v.mass * GRAVITY / (4.0 * v.k_w)).sqrt(),
            max_relative = 1e-15
        );
        let s = State::at_rest(Vector3::zeros(), 1.0, w);
        let d = m.derivative(&s, &[w; 4], &Vector3::zeros());
        assert!(d.vel.norm() < 1e-12);
        assert!(d.rate.norm() < 1e-9);
        assert_relative_eq!(
            m.specific_force(&s, &Vector3::zeros()).z,
            GRAVITY,
            max_relative = 1e-12
        );
    }

    #[test]
    fn torque_free_tumble_conserves_energy_and_angular_momentum() {
        let m = Model::new(&no_drag());
        let calm = Vector3::zeros();
        let mut s = State::at_rest(Vector3::new(0.0, 0.0, 50.0), 0.0, 0.0);
        s.vel = Vector3::new(3.0, -1.0, 8.0);
        s.rate = Vector3::new(4.0, -7.0, 2.5);
        let j = m.inertia();
        let energy = |s: &State| {
            0.5 * m.mass() * s.vel.norm_squared()
                + m.mass() * GRAVITY * s.pos.z
                + 0.5 * s.rate.dot(&j.component_mul(&s.rate))
        };
        let momentum = |s: &State| s.attitude().transform_vector(&j.component_mul(&s.rate));
        let (e0, l0) = (energy(&s), momentum(&s));
        let horizontal0 = s.vel.xy();
        for _ in 0..2000 {
            s = m.step_rk4(&s, &[0.0; 4], &calm, 0.002);
        }
        assert_relative_eq!(energy(&s), e0, max_relative = 1e-8);
        assert!((momentum(&s) - l0).norm() < 1e-8 * l0.norm());
        assert!((s.vel.xy() - horizontal0).norm() < 1e-12);
        // The body really tumbled: the attitude moved far from level.
        assert!(s.attitude().angle() > 0.5);
    }

    #[test]
    fn thrust_work_equals_energy_gain_without_drag() {
        // Equal rotor speeds on a tilted vehicle: no torque, thrust along body z.
        let v = no_drag();
        let m = Model::new(&v);
        let calm = Vector3::zeros();
        let w = 1.2 * v.hover_omega();
        let mut s = State::at_rest(Vector3::zeros(), 0.0, w);
        s.att = UnitQuaternion::from_euler_angles(0.2, -0.1, 0.4).into_inner();
        let e = |s: &State| 0.5 * m.mass() * s.vel.norm_squared() + m.mass() * GRAVITY * s.pos.z;
        let e0 = e(&s);
        let mut work = 0.0;
        let dt = 0.001;
        let f = s
            .attitude()
            .transform_vector(&Vector3::new(0.0, 0.0, 4.0 * v.k_w * w * w));
        for _ in 0..1000 {
            let next = m.step_rk4(&s, &[w; 4], &calm, dt);
            // Constant world-frame force: work is exactly f . displacement.
            work += f.dot(&(next.pos - s.pos));
            s = next;
        }
        assert!(s.rate.norm() < 1e-9);
        assert_relative_eq!(e(&s) - e0, work, max_relative = 1e-8);
        // Linear momentum: m dv = (f - m g e_z) t.
        let impulse = (f - Vector3::new(0.0, 0.0, m.mass() * GRAVITY)) * 1.0;
        assert!((s.vel * m.mass() - impulse).norm() < 1e-9);
    }

    #[test]
    fn motors_follow_first_order_lag() {
        let v = Vehicle::default();
        let m = Model::new(&v);
        let mut s = State::at_rest(Vector3::zeros(), 0.0, 0.0);
        let cmd = [1000.0; 4];
        let dt = 0.0005;
        let n = (v.motor_tau / dt).round() as usize;
        for _ in 0..n {
            s = m.step_rk4(&s, &cmd, &Vector3::zeros(), dt);
        }
        let expected = 1000.0 * (1.0 - (-1.0f64).exp());
        assert_relative_eq!(s.rotor[0], expected, max_relative = 1e-6);
    }
}
