//! The quadrotor simulator (SPEC §7).
//!
//! The paper's Eq. (1) rigid body with first-order motors ([`dynamics`]),
//! rotor thrust K_w omega^2 along body z and drag torque K_d omega^2 about
//! it, linear body/rotor drag against the air ([`wind`]: steady wind plus
//! Dryden-like gusts), a cascaded position/attitude controller
//! ([`controller`], [`motors`]) tracking a reference pattern
//! ([`trajectory`]), classical RK4 at the integration rate (500 Hz by
//! default), and sensor models ([`sensors`]) sampled on the same clock at the
//! output rate ([`flight`]).
//!
//! # Frames
//!
//! World ENU (x east, y north, z up), body FLU (x forward, y left, z up),
//! attitude quaternion (w, x, y, z) rotating body vectors into the world.
//! Rotor speeds omega are rad/s inside the core and rev/min in logs.
//!
//! # Rotor numbering and geometry
//!
//! Default X frame, PX4 "Quad X" numbering (so ESC telemetry is in the order
//! a PX4 log has it), rotors at distance `arm` from the centre on the
//! diagonals, spin seen from above:
//!
//! ```text
//!            front (+x)
//!        3 (CW)    1 (CCW)
//!             \   /
//!   left (+y)   X
//!             /   \
//!        2 (CCW)   4 (CW)
//! ```
//!
//! Motor 1 front-right, 2 rear-left, 3 front-left, 4 rear-right. With
//! a = arm / sqrt(2) and f_i = K_w omega_i^2:
//! tau_x = a (f2 + f3 - f1 - f4), tau_y = a (f2 + f4 - f1 - f3),
//! tau_z = K_d (omega3^2 + omega4^2 - omega1^2 - omega2^2).
//!
//! The `plus` frame reproduces the paper's Eq. (1) exactly: 1 right, 2 front,
//! 3 left, 4 rear; tau_x = K_w l (omega3^2 - omega1^2), tau_y = K_w l
//! (omega4^2 - omega2^2), tau_z = K_d (omega2^2 + omega4^2 - omega1^2 -
//! omega3^2) (1 and 3 spin counter-clockwise).
//!
//! # Start of a flight
//!
//! Every flight starts in a steady hover at the pattern's start point (level,
//! at rest, rotors at the hover speed sqrt(m g / (4 K_w))) and holds it for
//! `hold_s` seconds before the pattern begins. There is no ground model.
//!
//! # Determinism
//!
//! Every random quantity (waypoints, gusts, each sensor's noise and biases)
//! comes from its own [`crate::rng::Rng`] stream derived from the seed, so a
//! configuration gives a bitwise-identical log on every run and platform.

pub mod controller;
pub mod dynamics;
pub mod flight;
pub mod motors;
pub mod sensors;
pub mod trajectory;
pub mod vehicle;
pub mod wind;

pub use controller::Gains;
pub use flight::{simulate, SimConfig, SimLog, DEFAULT_MAG_FIELD};
pub use sensors::{Biases, NoiseParams};
pub use trajectory::{Pattern, PatternParams};
pub use vehicle::{Frame, Vehicle, GRAVITY, RPM_TO_RAD_S};
pub use wind::WindParams;
