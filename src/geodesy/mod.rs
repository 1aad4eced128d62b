//! WGS-84 geodesy (SPEC §5): geodetic <-> ECEF, local ENU / NED frames about
//! an origin, and PX4's spherical azimuthal-equidistant map projection.
//!
//! Everything here works in radians and metres. Frames:
//!
//! * geodetic: `[lat, lon, h]`, latitude and longitude in radians, height in
//!   metres above the ellipsoid;
//! * ECEF: `[x, y, z]` metres, x through (0, 0), z through the north pole;
//! * ENU: `[east, north, up]` metres about an origin `(lat0, lon0, h0)`;
//! * NED: `[north, east, down]` metres about the same origin.
//!
//! The scalar functions below never fail (garbage in, garbage out, but never a
//! panic); the slice-level functions in [`batch`] validate their input and
//! return [`crate::Result`].
//!
//! One domain rule for every entry point of [`batch`]: every value is finite,
//! latitudes are within [-90, 90] deg, and every length in metres (ECEF, ENU,
//! NED and map coordinates, heights, the origin's height, the ellipsoid's
//! semi-major axis) has a magnitude of at most [`MAX_METRES`] (1e20 m, far
//! beyond any orbit); the semi-major axis is also at least
//! [`MIN_SEMI_MAJOR_AXIS`] (1 m). Within that domain no conversion returns
//! NaN or infinity (the squares and cubes inside the closed-form inverse stay
//! far from overflow: they would reach it for coordinates of about 1e50
//! semi-major axes).

pub mod batch;
mod ecef;
mod kernels;
mod local;
mod px4;

pub use batch::{AngleUnit, Conversion, Transform};
pub use ecef::{ecef_to_geodetic, geodetic_to_ecef};
pub use local::{
    ecef_to_enu, ecef_to_ned, enu_to_ecef, enu_to_geodetic, enu_to_ned, geodetic_to_enu,
    geodetic_to_ned, ned_to_ecef, ned_to_enu, ned_to_geodetic, LocalFrame,
};
pub use px4::{MapProjection, PX4_EARTH_RADIUS};

use crate::error::{Error, Result};

/// Largest accepted magnitude of any length in metres: coordinates, heights,
/// the origin's height and the semi-major axis (1e20 m, far beyond any orbit).
pub const MAX_METRES: f64 = 1e20;

/// Smallest accepted semi-major axis, metres.
pub const MIN_SEMI_MAJOR_AXIS: f64 = 1.0;

/// `e^2` below which ECEF -> geodetic takes an ellipsoid as its sphere
/// ([`Ellipsoid::is_spherical`]). Vermeille's quantities underflow there (for
/// f = 9e-146, `e^4 q` and `r^3` near the polar axis are 0, and his root is 0 /
/// 0), while the sphere's latitude and height differ from the ellipsoid's by
/// at most about `e^2` rad and `e^2 a`: below 1e-40 rad and 1e-40 a, far
/// below the rounding of either.
pub const SPHERICAL_E2: f64 = 1e-40;

/// An ellipsoid of revolution given by its semi-major axis `a` (metres) and
/// flattening `f` (`f = 0` is a sphere of radius `a`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipsoid {
    /// Semi-major (equatorial) axis, metres.
    pub a: f64,
    /// Flattening `(a - b) / a`, dimensionless, in `[0, 1)`.
    pub f: f64,
}

impl Ellipsoid {
    /// WGS-84: a = 6378137 m, 1/f = 298.257223563.
    pub const WGS84: Ellipsoid = Ellipsoid {
        a: 6_378_137.0,
        f: 1.0 / 298.257_223_563,
    };

    /// GRS-80: a = 6378137 m, 1/f = 298.257222100882711 (from J2), which
    /// differs from WGS-84 by 0.1 mm in the semi-minor axis.
    pub const GRS80: Ellipsoid = Ellipsoid {
        a: 6_378_137.0,
        f: 1.0 / 298.257_222_100_882_7,
    };

    /// A sphere of the given radius (metres).
    pub fn sphere(radius: f64) -> Ellipsoid {
        Ellipsoid { a: radius, f: 0.0 }
    }

    /// Semi-minor (polar) axis `a (1 - f)`, metres.
    pub fn b(&self) -> f64 {
        self.a * (1.0 - self.f)
    }

    /// First eccentricity squared `e^2 = f (2 - f)`.
    pub fn e2(&self) -> f64 {
        self.f * (2.0 - self.f)
    }

    /// Whether ECEF -> geodetic takes this ellipsoid as its sphere of radius
    /// `a`: `e^2` below [`SPHERICAL_E2`].
    pub fn is_spherical(&self) -> bool {
        self.e2() < SPHERICAL_E2
    }

    /// Prime-vertical radius of curvature `N(lat) = a / sqrt(1 - e^2 sin^2 lat)`, metres.
    pub fn prime_vertical_radius(&self, lat: f64) -> f64 {
        let s = lat.sin();
        self.a / (1.0 - self.e2() * s * s).sqrt()
    }

    /// Checks that `a` is within [[`MIN_SEMI_MAJOR_AXIS`], [`MAX_METRES`]]
    /// metres and `f` is finite in `[0, 1)`.
    pub fn validate(&self) -> Result<()> {
        if !(MIN_SEMI_MAJOR_AXIS..=MAX_METRES).contains(&self.a) {
            return Err(Error::invalid(
                "ellipsoid",
                format!(
                    "semi-major axis a must be within [{MIN_SEMI_MAJOR_AXIS}, {MAX_METRES:e}] m, got {}",
                    self.a
                ),
            ));
        }
        if !(self.f.is_finite() && (0.0..1.0).contains(&self.f)) {
            return Err(Error::invalid(
                "ellipsoid",
                format!("flattening f must be finite and in [0, 1), got {}", self.f),
            ));
        }
        Ok(())
    }
}

impl Default for Ellipsoid {
    fn default() -> Self {
        Ellipsoid::WGS84
    }
}

#[cfg(test)]
mod tests;
