//! Wind: a steady mean plus Dryden-like gusts.
//!
//! Each gust component is a first-order Gauss-Markov process (the shape of
//! the Dryden longitudinal spectrum, with correlation time `gust_tau` = L/V),
//! stationary with standard deviation `gust_std` per axis, discretised
//! exactly per integration step. The vehicle feels the wind through the
//! linear drag of [`super::dynamics`].

use nalgebra::Vector3;

use crate::error::{Error, Result};
use crate::rng::Rng;

/// Wind parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindParams {
    /// Steady wind, world ENU, m/s (the velocity of the air, not its origin).
    pub mean: [f64; 3],
    /// Standard deviation of the gusts along east, north, up, m/s.
    pub gust_std: [f64; 3],
    /// Correlation time of the gusts, s.
    pub gust_tau: f64,
}

impl Default for WindParams {
    /// A mild steady breeze (about 1.1 m/s towards east-north-east) with light gusts.
    fn default() -> Self {
        WindParams {
            mean: [1.0, 0.5, 0.0],
            gust_std: [0.3, 0.3, 0.1],
            gust_tau: 2.0,
        }
    }
}

impl WindParams {
    /// No wind at all.
    pub fn calm() -> Self {
        WindParams {
            mean: [0.0; 3],
            gust_std: [0.0; 3],
            gust_tau: 1.0,
        }
    }

    /// Checks every value.
    pub fn validate(&self) -> Result<()> {
        for (i, m) in self.mean.iter().enumerate() {
            if !m.is_finite() {
                return Err(Error::invalid(
                    &format!("wind.mean[{i}]"),
                    format!("must be finite, got {m}"),
                ));
            }
        }
        for (i, s) in self.gust_std.iter().enumerate() {
            if !(s.is_finite() && *s >= 0.0) {
                return Err(Error::invalid(
                    &format!("wind.gust_std[{i}]"),
                    format!("must be >= 0, got {s}"),
                ));
            }
        }
        if !(self.gust_tau.is_finite() && self.gust_tau > 0.0) {
            return Err(Error::invalid(
                "wind.gust_tau",
                format!("must be positive, got {}", self.gust_tau),
            ));
        }
        Ok(())
    }
}

/// The wind process, advanced once per integration step.
#[derive(Debug, Clone)]
pub struct Wind {
    mean: Vector3<f64>,
    gust: Vector3<f64>,
    phi: f64,
    drive: Vector3<f64>,
    rng: Rng,
}

impl Wind {
    /// Wind for steps of `dt` seconds; the gusts start in their stationary distribution.
    pub fn new(p: &WindParams, dt: f64, mut rng: Rng) -> Self {
        let std = Vector3::from(p.gust_std);
        let phi = (-dt / p.gust_tau).exp();
        let gust = Vector3::new(rng.normal(), rng.normal(), rng.normal()).component_mul(&std);
        Wind {
            mean: Vector3::from(p.mean),
            gust,
            phi,
            drive: std * (1.0 - phi * phi).sqrt(),
            rng,
        }
    }

    /// The air velocity now, m/s (world ENU).
    pub fn velocity(&self) -> Vector3<f64> {
        self.mean + self.gust
    }

    /// Advances the gusts by one step.
    pub fn step(&mut self) {
        let n = Vector3::new(self.rng.normal(), self.rng.normal(), self.rng.normal());
        self.gust = self.gust * self.phi + self.drive.component_mul(&n);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gusts_have_the_configured_spread_and_correlation() {
        let p = WindParams::default();
        let dt = 0.01;
        let mut w = Wind::new(&p, dt, Rng::new(1));
        let n = 400_000;
        let (mut s, mut s2, mut lag) = (0.0, 0.0, 0.0);
        let k = (p.gust_tau / dt) as usize;
        let mut hist = vec![0.0; k];
        let mut lag_n = 0usize;
        for i in 0..n {
            w.step();
            let g = w.velocity().x - p.mean[0];
            s += g;
            s2 += g * g;
            if i >= k {
                lag += g * hist[i % k];
                lag_n += 1;
            }
            hist[i % k] = g;
        }
        let nf = n as f64;
        let var = s2 / nf - (s / nf).powi(2);
        assert!(
            (var.sqrt() - p.gust_std[0]).abs() < 0.03,
            "std {}",
            var.sqrt()
        );
        // Autocorrelation at one correlation time is about 1/e.
        let rho = lag / lag_n as f64 / var;
        assert!((rho - (-1.0f64).exp()).abs() < 0.08, "rho {rho}");
        assert!(WindParams { gust_tau: 0.0, ..p }.validate().is_err());
    }
}
