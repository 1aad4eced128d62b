//! PX4's map projection (`lib/geo`, `MapProjection`), used by EKF2 to turn a
//! GPS fix into local metres and back.

use std::f64::consts::PI;

/// The sphere radius PX4 projects on (`CONSTANTS_RADIUS_OF_EARTH`), metres.
pub const PX4_EARTH_RADIUS: f64 = 6_371_000.0;

/// PX4's azimuthal-equidistant projection on a sphere of radius
/// [`PX4_EARTH_RADIUS`] about a reference point: `project` gives local
/// `[north x, east y]` metres, `reproject` inverts it.
///
/// This follows PX4's `MapProjection::project` / `reproject` in double
/// precision (PX4 rounds the local metres to `float`; this does not), with two
/// guards PX4 lacks: the `asin` argument of `reproject` is clamped to [-1, 1]
/// so rounding cannot give NaN, and the longitude is wrapped to (-pi, pi].
/// The edge cases are PX4's: at the reference point the scale `c / sin(c)` is
/// 1; at the antipode (`c = pi`) the direction is undefined and the result is
/// whatever finite point the formula gives (distance `pi R`); a reference at
/// a pole works because no division by `cos(lat0)` happens.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapProjection {
    lat0: f64,
    lon0: f64,
    sin_lat0: f64,
    cos_lat0: f64,
}

impl MapProjection {
    /// The projection about `(lat0, lon0)`, radians.
    pub fn new(lat0: f64, lon0: f64) -> Self {
        let (sin_lat0, cos_lat0) = lat0.sin_cos();
        MapProjection {
            lat0,
            lon0,
            sin_lat0,
            cos_lat0,
        }
    }

    /// The reference `[lat0, lon0]`, radians.
    pub fn reference(&self) -> [f64; 2] {
        [self.lat0, self.lon0]
    }

    /// `(lat, lon)` (radians) to local `[north x, east y]` (metres).
    pub fn project(&self, lat: f64, lon: f64) -> [f64; 2] {
        let (sin_lat, cos_lat) = lat.sin_cos();
        let (sin_dlon, cos_dlon) = (lon - self.lon0).sin_cos();
        let arg = (self.sin_lat0 * sin_lat + self.cos_lat0 * cos_lat * cos_dlon).clamp(-1.0, 1.0);
        let c = arg.acos();
        let k = if c.abs() > 0.0 { c / c.sin() } else { 1.0 };
        [
            k * (self.cos_lat0 * sin_lat - self.sin_lat0 * cos_lat * cos_dlon) * PX4_EARTH_RADIUS,
            k * cos_lat * sin_dlon * PX4_EARTH_RADIUS,
        ]
    }

    /// Local `(x north, y east)` (metres) to `[lat, lon]` (radians).
    pub fn reproject(&self, x: f64, y: f64) -> [f64; 2] {
        let x_rad = x / PX4_EARTH_RADIUS;
        let y_rad = y / PX4_EARTH_RADIUS;
        let c = x_rad.hypot(y_rad);
        if c.abs() > 0.0 {
            let (sin_c, cos_c) = c.sin_cos();
            let lat = (cos_c * self.sin_lat0 + x_rad * sin_c * self.cos_lat0 / c)
                .clamp(-1.0, 1.0)
                .asin();
            let lon = self.lon0
                + (y_rad * sin_c).atan2(c * self.cos_lat0 * cos_c - x_rad * self.sin_lat0 * sin_c);
            [lat, wrap_pi(lon)]
        } else {
            [self.lat0, self.lon0]
        }
    }
}

/// Wraps an angle to (-pi, pi].
fn wrap_pi(angle: f64) -> f64 {
    if angle > -PI && angle <= PI {
        return angle;
    }
    let wrapped = (angle + PI).rem_euclid(2.0 * PI) - PI;
    if wrapped == -PI {
        PI
    } else {
        wrapped
    }
}
