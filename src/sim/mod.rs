//! The quadrotor simulator (see SPEC §7).
