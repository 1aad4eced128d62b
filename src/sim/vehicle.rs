//! Vehicle parameters: mass, inertia, geometry and the rotor constants of
//! Eq. (1), with their validation and the allocation matrix they imply.

use nalgebra::Matrix4;

use crate::error::{check_non_negative, check_positive, Error, Result};

/// Standard gravity, m/s^2.
pub const GRAVITY: f64 = 9.80665;

/// rev/min -> rad/s.
pub const RPM_TO_RAD_S: f64 = std::f64::consts::TAU / 60.0;

/// Rotor layout. See the module documentation of [`crate::sim`] for the
/// numbering of each.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frame {
    /// X frame, PX4 "Quad X" numbering: 1 front-right (CCW), 2 rear-left
    /// (CCW), 3 front-left (CW), 4 rear-right (CW).
    X,
    /// Plus frame in the numbering of the paper's Eq. (1): 1 right, 2 front,
    /// 3 left, 4 rear; 1 and 3 spin CCW, 2 and 4 CW.
    Plus,
}

impl Frame {
    /// Parses `"x"` or `"plus"` (case-insensitive).
    pub fn parse(name: &str) -> Result<Self> {
        match name.to_ascii_lowercase().as_str() {
            "x" => Ok(Frame::X),
            "plus" | "+" => Ok(Frame::Plus),
            _ => Err(Error::invalid(
                "vehicle.frame",
                format!("expected \"x\" or \"plus\", got {name:?}"),
            )),
        }
    }

    /// The name [`Frame::parse`] accepts.
    pub fn name(self) -> &'static str {
        match self {
            Frame::X => "x",
            Frame::Plus => "plus",
        }
    }
}

/// Physical parameters of the quadrotor. SI units; rotor speeds in rev/min
/// where the name says `rpm`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vehicle {
    /// Take-off mass, kg.
    pub mass: f64,
    /// Principal moments of inertia (Jxx, Jyy, Jzz) about the body FLU axes, kg m^2.
    pub inertia: [f64; 3],
    /// Distance from the centre of mass to each rotor axis, m.
    pub arm: f64,
    /// Thrust coefficient K_w: thrust of one rotor = K_w omega^2, N s^2/rad^2.
    pub k_w: f64,
    /// Drag-torque coefficient K_d: reaction torque of one rotor = K_d omega^2, N m s^2/rad^2.
    pub k_d: f64,
    /// First-order time constant of a motor (commanded -> actual speed), s.
    pub motor_tau: f64,
    /// Maximum rotor speed, rev/min (also the log's `omega_max`).
    pub max_rpm: f64,
    /// Idle (minimum while armed) rotor speed, rev/min.
    pub min_rpm: f64,
    /// Linear aerodynamic drag (rotor + body) along the body x, y, z axes,
    /// N per m/s of air-relative velocity.
    pub drag: [f64; 3],
    /// Rotor layout.
    pub frame: Frame,
}

impl Default for Vehicle {
    /// A 1.1 kg 250-size X quad with 5-inch three-blade props on 1950 KV
    /// motors (4S): hover near 14,000 rev/min, thrust-to-weight about 2.9.
    fn default() -> Self {
        Vehicle {
            mass: 1.1,
            inertia: [2.3e-3, 2.9e-3, 4.6e-3],
            arm: 0.125,
            k_w: 1.25e-6,
            k_d: 1.5e-8,
            motor_tau: 0.02,
            max_rpm: 24_000.0,
            min_rpm: 2_000.0,
            drag: [0.25, 0.25, 0.15],
            frame: Frame::X,
        }
    }
}

impl Vehicle {
    /// Checks every parameter and that the vehicle can hover with margin.
    pub fn validate(&self) -> Result<()> {
        check_positive("vehicle.mass", self.mass)?;
        for (i, j) in self.inertia.iter().enumerate() {
            check_positive(&format!("vehicle.inertia[{i}]"), *j)?;
        }
        check_positive("vehicle.arm", self.arm)?;
        check_positive("vehicle.k_w", self.k_w)?;
        check_non_negative("vehicle.k_d", self.k_d)?;
        check_positive("vehicle.motor_tau", self.motor_tau)?;
        check_positive("vehicle.max_rpm", self.max_rpm)?;
        check_non_negative("vehicle.min_rpm", self.min_rpm)?;
        for (i, d) in self.drag.iter().enumerate() {
            check_non_negative(&format!("vehicle.drag[{i}]"), *d)?;
        }
        if self.min_rpm >= self.max_rpm {
            return Err(Error::invalid(
                "vehicle.min_rpm",
                format!(
                    "must be below max_rpm ({}), got {}",
                    self.max_rpm, self.min_rpm
                ),
            ));
        }
        let hover = self.hover_rpm();
        if hover > 0.8 * self.max_rpm {
            return Err(Error::invalid(
                "vehicle",
                format!(
                    "hover needs {hover:.0} rev/min, more than 80% of max_rpm {} \
                     (raise k_w or max_rpm, or lower mass)",
                    self.max_rpm
                ),
            ));
        }
        if hover < self.min_rpm {
            return Err(Error::invalid(
                "vehicle.min_rpm",
                format!(
                    "idle speed {} is above the hover speed {hover:.0} rev/min",
                    self.min_rpm
                ),
            ));
        }
        Ok(())
    }

    /// Rotor speed at which the four rotors together carry the weight,
    /// sqrt(m g / (4 K_w)), rad/s.
    pub fn hover_omega(&self) -> f64 {
        (self.mass * GRAVITY / (4.0 * self.k_w)).sqrt()
    }

    /// [`Vehicle::hover_omega`] in rev/min.
    pub fn hover_rpm(&self) -> f64 {
        self.hover_omega() / RPM_TO_RAD_S
    }

    /// Rotor positions (x forward, y left) in the body frame, m, motor 1..4.
    pub fn rotor_positions(&self) -> [[f64; 2]; 4] {
        let l = self.arm;
        match self.frame {
            Frame::X => {
                let a = l * std::f64::consts::FRAC_1_SQRT_2;
                [[a, -a], [-a, a], [a, a], [-a, -a]]
            }
            Frame::Plus => [[0.0, -l], [l, 0.0], [0.0, l], [-l, 0.0]],
        }
    }

    /// Spin direction of each rotor seen from above: +1 counter-clockwise
    /// (rotor angular velocity along body +z), -1 clockwise. A rotor's
    /// reaction torque on the body is -dir K_d omega^2 about body z.
    pub fn spin_dirs(&self) -> [f64; 4] {
        match self.frame {
            Frame::X => [1.0, 1.0, -1.0, -1.0],
            Frame::Plus => [1.0, -1.0, 1.0, -1.0],
        }
    }

    /// Allocation matrix A with [f_t, tau_x, tau_y, tau_z]^T = A [omega_i^2].
    pub fn allocation(&self) -> Matrix4<f64> {
        let p = self.rotor_positions();
        let d = self.spin_dirs();
        let mut a = Matrix4::zeros();
        for i in 0..4 {
            a[(0, i)] = self.k_w;
            a[(1, i)] = self.k_w * p[i][1];
            a[(2, i)] = -self.k_w * p[i][0];
            a[(3, i)] = -d[i] * self.k_d;
        }
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn default_is_valid_and_hovers_near_14k_rpm() {
        let v = Vehicle::default();
        v.validate().unwrap();
        let hover = v.hover_rpm();
        assert!((13_000.0..15_000.0).contains(&hover), "{hover}");
    }

    #[test]
    fn plus_frame_reproduces_eq1() {
        let v = Vehicle {
            frame: Frame::Plus,
            ..Vehicle::default()
        };
        let a = v.allocation();
        let w2 = nalgebra::Vector4::new(1.0, 2.0, 3.0, 5.0);
        let u = a * w2;
        let (kw, kd, l) = (v.k_w, v.k_d, v.arm);
        assert_relative_eq!(u[0], kw * 11.0, max_relative = 1e-12);
        assert_relative_eq!(u[1], kw * l * (3.0 - 1.0), max_relative = 1e-12);
        assert_relative_eq!(u[2], kw * l * (5.0 - 2.0), max_relative = 1e-12);
        assert_relative_eq!(u[3], kd * (2.0 + 5.0 - 1.0 - 3.0), max_relative = 1e-12);
    }

    #[test]
    fn x_frame_allocation_is_invertible_and_signs_are_px4() {
        let v = Vehicle::default();
        let a = v.allocation();
        assert!(a.try_inverse().is_some());
        // Front-right (1) faster than front-left (3): rolls right (tau_x < 0).
        let u = a * nalgebra::Vector4::new(2.0, 1.0, 1.0, 1.0);
        assert!(u[1] < 0.0 && u[2] < 0.0 && u[3] < 0.0);
    }

    #[test]
    fn validation_names_the_parameter() {
        let v = Vehicle {
            mass: -1.0,
            ..Vehicle::default()
        };
        assert!(v
            .validate()
            .unwrap_err()
            .to_string()
            .contains("vehicle.mass"));
        let heavy = Vehicle {
            mass: 20.0,
            ..Vehicle::default()
        };
        assert!(heavy.validate().is_err());
        assert!(Frame::parse("h").is_err());
    }
}
