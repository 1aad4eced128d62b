//! The fitted coefficients and noise levels of the odometry filter.

use crate::error::{check_non_negative, check_positive, Error, Result};

/// How the drag coefficient depends on the rotor speeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DragModel {
    /// f_xy = -k u_xy: a constant coefficient.
    Linear,
    /// f_xy = -k (omega_mean / omega_ref) u_xy: rotor drag, proportional to
    /// the mean rotor speed (and so the vertical inflow term k_z too).
    Rotor,
}

impl DragModel {
    /// `"linear"` or `"rotor"`.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "linear" => Ok(DragModel::Linear),
            "rotor" => Ok(DragModel::Rotor),
            _ => Err(Error::invalid(
                "drag_model",
                format!("expected \"linear\" or \"rotor\", got {name:?}"),
            )),
        }
    }

    /// The name [`DragModel::parse`] reads.
    pub fn name(self) -> &'static str {
        match self {
            DragModel::Linear => "linear",
            DragModel::Rotor => "rotor",
        }
    }
}

/// Process and measurement noise.
///
/// Random walks are continuous-time densities (the variance grows by
/// density^2 * dt per interval dt); measurement noises are standard
/// deviations of one sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Noise {
    /// Acceleration white noise density on world x, y, z, m/s^2/sqrt(Hz)
    /// (the accelerometer's noise plus what attitude errors add, which is
    /// horizontal).
    pub acc: [f64; 3],
    /// Accelerometer bias random walk, m/s^2/sqrt(s).
    pub bias_rw: f64,
    /// World acceleration offset random walk, m/s^2/sqrt(s).
    pub offset_rw: f64,
    /// Wind random walk, m/s/sqrt(s): the density of the wind's driving
    /// noise (with a finite `wind_tau`, the stationary std of the wind about
    /// its mean is wind_rw sqrt(wind_tau / 2)).
    pub wind_rw: f64,
    /// Correlation time of the wind about `Model::wind_mean`, s: the wind is
    /// a first-order Gauss-Markov process reverting to the mean; infinite: a
    /// random walk (no mean reversion).
    pub wind_tau: f64,
    /// Drag scale random walk, 1/sqrt(s).
    pub drag_scale_rw: f64,
    /// Thrust scale random walk, 1/sqrt(s).
    pub thrust_scale_rw: f64,
    /// Barometer offset random walk, m/sqrt(s).
    pub baro_rw: f64,
    /// Drag measurement noise (body x, y) per IMU sample, m/s^2.
    pub drag: [f64; 2],
    /// Thrust measurement noise (body z) per IMU sample, m/s^2.
    pub thrust: f64,
    /// Barometer noise per sample, m.
    pub baro: f64,
    /// Velocity prior on world x, y, z, m/s sqrt(s): after each propagation
    /// over dt, a pseudo-measurement v_i = 0 with variance
    /// velocity_prior_i^2 / dt (the white noise with the low-frequency power
    /// of the training flights' velocity); 0 = none on that axis.
    pub velocity_prior: [f64; 3],
    /// Reversion time of the velocity prior, s: with an anchor a, the
    /// average of the position fixes over the last tau (exponentially
    /// weighted), its pseudo-measurement is 0 = v_i + (p_i - a_i) / tau (a
    /// vehicle under position control comes back to where it has been);
    /// infinite, or before any fix: 0 = v_i.
    pub velocity_prior_tau: f64,
}

impl Default for Noise {
    fn default() -> Self {
        Noise {
            acc: [0.05; 3],
            bias_rw: 1e-3,
            offset_rw: 1e-3,
            wind_rw: 0.0,
            wind_tau: f64::INFINITY,
            drag_scale_rw: 0.0,
            thrust_scale_rw: 0.0,
            baro_rw: 1e-3,
            drag: [0.5, 0.5],
            thrust: 0.5,
            baro: 0.5,
            velocity_prior: [0.0; 3],
            velocity_prior_tau: f64::INFINITY,
        }
    }
}

/// Everything the filter needs besides its state: rotor-speed normalisation,
/// the fitted rotor-dynamics coefficients, which measurements to fuse, and
/// the noise.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Rotor speed the rotor speeds are divided by in S = sum (omega/omega_max)^2, rev/min.
    pub omega_max: f64,
    /// Mean rotor speed of the training flights (the rotor-drag reference), rev/min.
    pub omega_ref: f64,
    /// Constant or rotor-speed-proportional drag.
    pub drag_model: DragModel,
    /// Drag coefficients k_x, k_y (f = -k u), 1/s.
    pub drag_k: [f64; 2],
    /// Thrust coefficient c (f_z per unit S), m/s^2.
    pub thrust_c: f64,
    /// Vertical inflow coefficient k_z (f_z per unit u_z), 1/s.
    pub thrust_kz: f64,
    /// Horizontal-speed thrust coefficient k_h (f_z per unit u_x^2 + u_y^2), 1/m.
    pub thrust_kh: f64,
    /// Model offsets o_x, o_y, o_z of the drag and thrust fits, m/s^2.
    pub offsets: [f64; 3],
    /// Mean horizontal wind the wind state reverts to (with a finite
    /// `Noise::wind_tau`), ENU m/s.
    pub wind_mean: [f64; 2],
    /// Fuse the drag measurement at every IMU sample.
    pub use_drag: bool,
    /// Fuse the thrust measurement at every IMU sample.
    pub use_thrust: bool,
    /// Fuse the barometer when the streams have one.
    pub use_baro: bool,
    /// Process and measurement noise.
    pub noise: Noise,
}

impl Default for Model {
    fn default() -> Self {
        Model {
            omega_max: 1.0,
            omega_ref: 1.0,
            drag_model: DragModel::Linear,
            drag_k: [0.3, 0.3],
            thrust_c: 1.0,
            thrust_kz: 0.0,
            thrust_kh: 0.0,
            offsets: [0.0; 3],
            wind_mean: [0.0; 2],
            use_drag: true,
            use_thrust: true,
            use_baro: true,
            noise: Noise::default(),
        }
    }
}

fn finite(name: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Error::invalid(name, format!("must be finite, got {v}")))
    }
}

impl Model {
    /// Checks every field's domain; the error names the field.
    pub fn check(&self) -> Result<()> {
        check_positive("omega_max", self.omega_max)?;
        check_positive("omega_ref", self.omega_ref)?;
        for (name, v) in [
            ("drag_k[0]", self.drag_k[0]),
            ("drag_k[1]", self.drag_k[1]),
            ("thrust_c", self.thrust_c),
            ("thrust_kz", self.thrust_kz),
            ("thrust_kh", self.thrust_kh),
            ("offsets[0]", self.offsets[0]),
            ("offsets[1]", self.offsets[1]),
            ("offsets[2]", self.offsets[2]),
            ("wind_mean[0]", self.wind_mean[0]),
            ("wind_mean[1]", self.wind_mean[1]),
        ] {
            finite(name, v)?;
        }
        let n = &self.noise;
        for (name, v) in [
            ("noise.acc[0]", n.acc[0]),
            ("noise.acc[1]", n.acc[1]),
            ("noise.acc[2]", n.acc[2]),
            ("noise.bias_rw", n.bias_rw),
            ("noise.offset_rw", n.offset_rw),
            ("noise.wind_rw", n.wind_rw),
            ("noise.drag_scale_rw", n.drag_scale_rw),
            ("noise.thrust_scale_rw", n.thrust_scale_rw),
            ("noise.baro_rw", n.baro_rw),
            ("noise.velocity_prior[0]", n.velocity_prior[0]),
            ("noise.velocity_prior[1]", n.velocity_prior[1]),
            ("noise.velocity_prior[2]", n.velocity_prior[2]),
        ] {
            check_non_negative(name, v)?;
        }
        if n.velocity_prior_tau.is_nan() || n.velocity_prior_tau <= 0.0 {
            return Err(Error::invalid(
                "noise.velocity_prior_tau",
                format!(
                    "must be > 0 (infinite: no reversion), got {}",
                    n.velocity_prior_tau
                ),
            ));
        }
        if n.wind_tau.is_nan() || n.wind_tau <= 0.0 {
            return Err(Error::invalid(
                "noise.wind_tau",
                format!("must be > 0 (infinite: a random walk), got {}", n.wind_tau),
            ));
        }
        for (name, v) in [
            ("noise.drag[0]", n.drag[0]),
            ("noise.drag[1]", n.drag[1]),
            ("noise.thrust", n.thrust),
            ("noise.baro", n.baro),
        ] {
            check_positive(name, v)?;
        }
        Ok(())
    }

    /// exp(-dt / wind_tau): the wind's mean reversion over dt (1 for a random walk).
    pub fn wind_decay(&self, dt: f64) -> f64 {
        if self.noise.wind_tau.is_finite() {
            (-dt / self.noise.wind_tau).exp()
        } else {
            1.0
        }
    }

    /// The wind's process noise variance per axis over dt: wind_rw^2 dt for a
    /// random walk, wind_rw^2 (wind_tau / 2) (1 - exp(-2 dt / wind_tau)) for a
    /// Gauss-Markov wind (the exact discretisation; the same to first order in dt).
    pub fn wind_process_var(&self, dt: f64) -> f64 {
        let q = self.noise.wind_rw * self.noise.wind_rw;
        let tau = self.noise.wind_tau;
        if tau.is_finite() {
            let phi = self.wind_decay(dt);
            q * 0.5 * tau * (1.0 - phi * phi)
        } else {
            q * dt
        }
    }

    /// Whether any axis has a velocity prior.
    pub fn has_velocity_prior(&self) -> bool {
        self.noise.velocity_prior.iter().any(|&s| s > 0.0)
    }

    /// S = sum_i (rpm_i / omega_max)^2 and the rotor factor (1, or the mean
    /// rotor speed over omega_ref) of one sample of rotor speeds.
    pub fn rotor_terms(&self, rpm: &[f64; 4]) -> (f64, f64) {
        let mut s = 0.0;
        let mut mean = 0.0;
        for &w in rpm {
            let n = w / self.omega_max;
            s += n * n;
            mean += 0.25 * w;
        }
        let r = match self.drag_model {
            DragModel::Linear => 1.0,
            DragModel::Rotor => mean / self.omega_ref,
        };
        (s, r)
    }
}
