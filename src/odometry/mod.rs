//! The odometry filter (SPEC §11): an extended Kalman filter propagating the
//! IMU at its native rate and corrected by the multirotor's rotor-speed
//! dynamics (rotor drag on body x/y, collective thrust on body z), a
//! barometer, position fixes while they are there, and a learned body-velocity
//! measurement.
//!
//! # Frames and units
//!
//! World ENU (metres, z up), body FLU, attitude quaternion (w, x, y, z)
//! rotating body vectors into the world (the log's attitude: the filter takes
//! it as known). Specific force f (m/s^2, body, about +9.81 on z at rest).
//! g = 9.80665 m/s^2.
//!
//! # State (N = 16)
//!
//! | index | symbol | meaning |
//! |---|---|---|
//! | 0..3 | p | position, ENU m |
//! | 3..6 | v | velocity, ENU m/s |
//! | 6..9 | b | accelerometer bias, body m/s^2 |
//! | 9..11 | d | world horizontal acceleration offset, m/s^2 (a tilt of the attitude reference against gravity) |
//! | 11..13 | w | horizontal wind, ENU m/s |
//! | 13 | s_d | drag scale (multiplies the fitted drag coefficients) |
//! | 14 | s_c | thrust scale (multiplies the fitted thrust coefficient) |
//! | 15 | o | barometer offset, m |
//!
//! # Process model (per IMU interval dt, IMU sample held over it)
//!
//! ```text
//! a  = R (f - b) - g e_z - [d; 0]
//! p' = p + v dt + a dt^2 / 2
//! v' = v + a dt
//! ```
//!
//! and random walks for b, d, s_d, s_c, o. The wind is a random walk, or
//! (finite `wind_tau`) a first-order Gauss-Markov process reverting to the
//! fitted mean wind w_m: w' = w_m + phi (w - w_m), phi = exp(-dt / tau). The
//! model is linear in the state, so its Jacobian F is exact. White acceleration noise of density
//! q_a (per world axis) gives Q_pp = q_a^2 dt^3/3, Q_pv = q_a^2 dt^2/2,
//! Q_vv = q_a^2 dt.
//!
//! # Measurements
//!
//! With the air-relative body velocity u = R^T (v - [w; 0]) and the rotor
//! factor r (1 for the linear drag model; the mean rotor speed over its
//! training mean for the rotor-drag model):
//!
//! ```text
//! drag x, y:  f_j = -s_d k_j r u_j + b_j + o_j                  (j = x, y)
//! thrust z:   f_z = s_c c S + k_z r u_z + k_h (u_x^2 + u_y^2) + b_z + o_z
//! position:   z = p                                           (per axis)
//! barometer:  z = p_z + o
//! body vel.:  z = R^T v                                        (3, full covariance)
//! velocity prior: 0 = v_i + (p_i - a_i) / tau, variance s_i^2 / dt after each
//!                 propagation over dt (0 = v_i for an infinite tau or before any fix)
//! ```
//!
//! The prior's anchor a is the position fixes' exponentially weighted average
//! over the last tau (`Noise::velocity_prior_tau`; a fix dt after the last one
//! weighs 1 - exp(-dt / tau)); it stays where it is while no fix comes, so a
//! vehicle that flies around a place under position control is pulled back
//! towards it during an outage.
//!
//! S = sum_i (omega_i / omega_max)^2; k_j, c, k_z, k_h and the model offsets
//! o_j are fitted on training flights (Python side). Every update is a
//! sequence of scalar Joseph-form updates (a vector measurement with a full
//! covariance is whitened by its Cholesky factor first, which for a linear
//! measurement is exactly the batch update).

mod filter;
mod model;
mod run;
mod step;
#[cfg(test)]
mod tests;

pub use filter::{Filter, Matrix, Vector};
pub use model::{DragModel, Model, Noise};
pub use run::{Odometry, Streams};
pub use step::{BodyVelocity, OdometryStep, Sample};

/// Number of states.
pub const N: usize = 16;
/// Standard gravity, m/s^2.
pub const GRAVITY: f64 = 9.80665;

/// Index of the first position state.
pub const P: usize = 0;
/// Index of the first velocity state.
pub const V: usize = 3;
/// Index of the first accelerometer-bias state.
pub const B: usize = 6;
/// Index of the first world acceleration-offset state.
pub const D: usize = 9;
/// Index of the first wind state.
pub const W: usize = 11;
/// Index of the drag-scale state.
pub const SD: usize = 13;
/// Index of the thrust-scale state.
pub const SC: usize = 14;
/// Index of the barometer-offset state.
pub const BARO: usize = 15;
