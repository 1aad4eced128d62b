//! Control allocation: collective thrust and body torque -> rotor speed
//! commands, within the motors' idle and maximum speeds.

use nalgebra::{Matrix4, Vector3, Vector4};

use super::vehicle::{Vehicle, RPM_TO_RAD_S};
use crate::error::{Error, Result};

/// Inverts the allocation matrix of Eq. (1) and saturates the result.
#[derive(Debug, Clone)]
pub struct Mixer {
    inv: Matrix4<f64>,
    min_sq: f64,
    max_sq: f64,
}

impl Mixer {
    /// The mixer of `v` (assumed validated).
    pub fn new(v: &Vehicle) -> Result<Self> {
        let inv = v
            .allocation()
            .try_inverse()
            .ok_or_else(|| Error::invalid("vehicle", "the rotor allocation matrix is singular"))?;
        let min = v.min_rpm * RPM_TO_RAD_S;
        let max = v.max_rpm * RPM_TO_RAD_S;
        Ok(Mixer {
            inv,
            min_sq: min * min,
            max_sq: max * max,
        })
    }

    /// Rotor speed commands (rad/s) for collective thrust `thrust` (N) and
    /// body torque `torque` (N m). When a rotor would leave its range the yaw
    /// torque is dropped first (roll, pitch and thrust keep priority), then
    /// each rotor is clamped.
    pub fn commands(&self, thrust: f64, torque: &Vector3<f64>) -> [f64; 4] {
        let mut w2 = self.inv * Vector4::new(thrust, torque.x, torque.y, torque.z);
        let out_of_range =
            |w2: &Vector4<f64>| w2.iter().any(|&u| u < self.min_sq || u > self.max_sq);
        if out_of_range(&w2) {
            w2 = self.inv * Vector4::new(thrust, torque.x, torque.y, 0.0);
        }
        let mut cmd = [0.0; 4];
        for (c, u) in cmd.iter_mut().zip(w2.iter()) {
            *c = u.clamp(self.min_sq, self.max_sq).sqrt();
        }
        cmd
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn unsaturated_commands_reproduce_the_wrench() {
        let v = Vehicle::default();
        let mix = Mixer::new(&v).unwrap();
        let tau = Vector3::new(0.05, -0.03, 0.004);
        let cmd = mix.commands(12.0, &tau);
        let w2 = Vector4::from_iterator(cmd.iter().map(|w| w * w));
        let u = v.allocation() * w2;
        assert_relative_eq!(u[0], 12.0, max_relative = 1e-9);
        assert_relative_eq!(u[1], tau.x, max_relative = 1e-9);
        assert_relative_eq!(u[2], tau.y, max_relative = 1e-9);
        assert_relative_eq!(u[3], tau.z, max_relative = 1e-9);
    }

    #[test]
    fn saturation_keeps_commands_in_range() {
        let v = Vehicle::default();
        let mix = Mixer::new(&v).unwrap();
        let max = v.max_rpm * RPM_TO_RAD_S;
        let min = v.min_rpm * RPM_TO_RAD_S;
        for cmd in [
            mix.commands(100.0, &Vector3::zeros()),
            mix.commands(-5.0, &Vector3::new(1.0, 1.0, 1.0)),
            mix.commands(10.0, &Vector3::new(0.0, 0.0, 5.0)),
        ] {
            for c in cmd {
                assert!(c >= min - 1e-9 && c <= max + 1e-9, "{c}");
            }
        }
    }
}
