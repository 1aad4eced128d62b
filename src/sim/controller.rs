//! The cascaded flight controller (PX4-like structure):
//!
//! 1. position P -> velocity setpoint (plus the reference velocity);
//! 2. velocity PI -> acceleration setpoint (plus the reference acceleration),
//!    turned into a thrust vector with gravity and a nominal drag
//!    feed-forward, tilt-limited;
//! 3. thrust direction + reference heading -> attitude setpoint; quaternion
//!    attitude P -> body-rate setpoint;
//! 4. body-rate PI with inertia feed-forward -> torque;
//! 5. [`Mixer`] -> rotor speed commands.
//!
//! The controller sees the true state (an ideal state estimator) and runs at
//! the integration rate.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use super::dynamics::State;
use super::motors::Mixer;
use super::trajectory::Reference;
use super::vehicle::{Vehicle, GRAVITY};
use crate::error::Result;

/// Controller gains and limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// Position P gain (x, y, z), 1/s.
    pub pos_p: [f64; 3],
    /// Velocity P gain, 1/s.
    pub vel_p: [f64; 3],
    /// Velocity I gain, 1/s^2.
    pub vel_i: [f64; 3],
    /// Attitude P gain (roll, pitch, yaw), 1/s.
    pub att_p: [f64; 3],
    /// Body-rate P gain, 1/s.
    pub rate_p: [f64; 3],
    /// Body-rate I gain, 1/s^2.
    pub rate_i: [f64; 3],
    /// Largest tilt of the thrust vector, rad.
    pub max_tilt: f64,
    /// Largest body-rate setpoint (roll/pitch, yaw), rad/s.
    pub max_rate: [f64; 2],
    /// Largest position-error correction of the velocity setpoint, m/s.
    pub max_vel_correction: f64,
}

impl Default for Gains {
    fn default() -> Self {
        Gains {
            pos_p: [2.0, 2.0, 3.0],
            vel_p: [4.0, 4.0, 5.0],
            vel_i: [2.0, 2.0, 2.5],
            att_p: [9.0, 9.0, 4.0],
            rate_p: [25.0, 25.0, 12.0],
            rate_i: [5.0, 5.0, 2.0],
            max_tilt: 35f64.to_radians(),
            max_rate: [4.0, 2.0],
            max_vel_correction: 3.0,
        }
    }
}

/// Controller state (integrators) and the vehicle constants it uses.
#[derive(Debug, Clone)]
pub struct Controller {
    g: Gains,
    mass: f64,
    inertia: Vector3<f64>,
    drag: Vector3<f64>,
    mixer: Mixer,
    vel_int: Vector3<f64>,
    rate_int: Vector3<f64>,
}

impl Controller {
    /// A controller for `v` (assumed validated).
    pub fn new(v: &Vehicle, g: Gains) -> Result<Self> {
        Ok(Controller {
            g,
            mass: v.mass,
            inertia: Vector3::from(v.inertia),
            drag: Vector3::from(v.drag),
            mixer: Mixer::new(v)?,
            vel_int: Vector3::zeros(),
            rate_int: Vector3::zeros(),
        })
    }

    /// Rotor speed commands (rad/s) for state `s` to follow `r`; `dt` (s)
    /// is the time until the next call.
    pub fn update(&mut self, s: &State, r: &Reference, dt: f64) -> [f64; 4] {
        let g = &self.g;
        let q = s.attitude();

        // Position and velocity loops.
        let mut corr = (r.pos - s.pos).component_mul(&Vector3::from(g.pos_p));
        let cn = corr.norm();
        if cn > g.max_vel_correction {
            corr *= g.max_vel_correction / cn;
        }
        let vel_err = r.vel + corr - s.vel;
        self.vel_int += vel_err * dt;
        let lim = 2.0; // m/s^2 of integral authority
        self.vel_int = self.vel_int.zip_zip_map(
            &Vector3::from(g.vel_i),
            &Vector3::repeat(lim),
            |x, ki, l| {
                if ki > 0.0 {
                    x.clamp(-l / ki, l / ki)
                } else {
                    0.0
                }
            },
        );
        let acc_sp = r.acc
            + vel_err.component_mul(&Vector3::from(g.vel_p))
            + self.vel_int.component_mul(&Vector3::from(g.vel_i));
        // Nominal drag feed-forward along the reference velocity (still air).
        let drag_world = {
            let rm = q.to_rotation_matrix();
            let d = Matrix3::from_diagonal(&self.drag);
            rm.matrix() * d * rm.matrix().transpose() * r.vel
        };
        let mut f = (acc_sp + Vector3::new(0.0, 0.0, GRAVITY)) * self.mass + drag_world;
        let fz_min = 0.2 * self.mass * GRAVITY;
        f.z = f.z.max(fz_min);
        let horiz = f.xy().norm();
        let max_h = f.z * g.max_tilt.tan();
        if horiz > max_h && horiz > 0.0 {
            let k = max_h / horiz;
            f.x *= k;
            f.y *= k;
        }

        // Attitude setpoint from the thrust direction and heading.
        let b3 = f.normalize();
        let heading = Vector3::new(r.yaw.cos(), r.yaw.sin(), 0.0);
        let b2 = match b3.cross(&heading).try_normalize(1e-9) {
            Some(b2) => b2,
            None => Vector3::new(-r.yaw.sin(), r.yaw.cos(), 0.0),
        };
        let b1 = b2.cross(&b3);
        let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[b1, b2, b3]));
        let q_sp = UnitQuaternion::from_rotation_matrix(&rot);
        let body_z = q.transform_vector(&Vector3::z());
        let thrust = f.dot(&body_z).max(0.0);

        // Attitude loop (quaternion error in the body frame).
        let mut qe = (q.inverse() * q_sp).into_inner();
        if qe.w < 0.0 {
            qe = -qe;
        }
        let mut rate_sp =
            Vector3::new(qe.i, qe.j, qe.k).component_mul(&Vector3::from(g.att_p)) * 2.0;
        rate_sp.x = rate_sp.x.clamp(-g.max_rate[0], g.max_rate[0]);
        rate_sp.y = rate_sp.y.clamp(-g.max_rate[0], g.max_rate[0]);
        rate_sp.z = rate_sp.z.clamp(-g.max_rate[1], g.max_rate[1]);

        // Rate loop with inertia feed-forward.
        let rate_err = rate_sp - s.rate;
        self.rate_int += rate_err * dt;
        self.rate_int = self.rate_int.map(|x| x.clamp(-1.0, 1.0));
        let alpha = rate_err.component_mul(&Vector3::from(g.rate_p))
            + self.rate_int.component_mul(&Vector3::from(g.rate_i));
        let h = self.inertia.component_mul(&s.rate);
        let torque = self.inertia.component_mul(&alpha) + s.rate.cross(&h);
        self.mixer.commands(thrust, &torque)
    }
}
