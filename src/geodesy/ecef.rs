//! Geodetic <-> ECEF, with Vermeille's closed-form inverse.

use std::f64::consts::FRAC_PI_6;

use super::Ellipsoid;

/// Geodetic `(lat, lon, h)` (radians, radians, metres) to ECEF `[x, y, z]` (metres).
pub fn geodetic_to_ecef(lat: f64, lon: f64, h: f64, ell: &Ellipsoid) -> [f64; 3] {
    let (sin_lat, cos_lat) = lat.sin_cos();
    let (sin_lon, cos_lon) = lon.sin_cos();
    let e2 = ell.e2();
    let n = ell.a / (1.0 - e2 * sin_lat * sin_lat).sqrt();
    let r = (n + h) * cos_lat;
    [r * cos_lon, r * sin_lon, (n * (1.0 - e2) + h) * sin_lat]
}

/// ECEF `(x, y, z)` (metres) to geodetic `[lat, lon, h]` (radians, radians, metres).
///
/// Latitude follows H. Vermeille, "An analytical method to transform
/// geocentric into geodetic coordinates", J. Geodesy 85 (2011) 105-117: the
/// closed form of the paper's Eq. (ecef_geo), `lat = 2 atan(Z / (D + sqrt(D^2 +
/// Z^2)))`, with its three cases: outside the evolute of the meridian ellipse
/// (every point above about -6300 km height), inside it (the region around the
/// centre, which the 2002 formula gets wrong), and the singular disc `z = 0,
/// rho <= e^2 a` where the nearest ellipsoid point is not unique (the northern
/// one is returned). Longitude is `atan2(y, x)`, which is the paper's
/// `2 atan(Y / (X + sqrt(X^2 + Y^2)))` without its cancellation at `X < 0, Y ~ 0`.
/// Height is computed from the latitude as `rho cos(lat) + z sin(lat) - a sqrt(1
/// - e^2 sin^2 lat)`, which is stationary in the latitude (a latitude error
/// `dlat` changes it only by `O(a dlat^2)`) and so keeps the round trip within
/// a few 1e-10 m where Vermeille's own `(k + e^2 - 1) / k sqrt(D^2 + Z^2)`
/// loses a few 1e-9 m to cancellation in `k + e^2 - 1`.
///
/// Never returns NaN for finite input: the poles (`rho = 0`), the equator
/// (`z = 0`) and the centre are all handled (the centre gives `lat = 90 deg,
/// h = -b`).
pub fn ecef_to_geodetic(x: f64, y: f64, z: f64, ell: &Ellipsoid) -> [f64; 3] {
    let lon = y.atan2(x);
    let rho = x.hypot(y);
    let e2 = ell.e2();
    if e2 == 0.0 {
        // A sphere: geodetic and geocentric latitude coincide.
        return [z.atan2(rho), lon, rho.hypot(z) - ell.a];
    }
    let a = ell.a;
    let e4 = e2 * e2;
    let (xa, ya, za) = (x / a, y / a, z / a);
    let p = xa * xa + ya * ya;
    let q = (1.0 - e2) * za * za;
    let r = (p + q - e4) / 6.0;
    let s = e4 * p * q;
    let evolute = 8.0 * r * r * r + s;
    let lat = if evolute > 0.0 || q != 0.0 {
        let u = if evolute > 0.0 {
            // Outside the evolute: one real root, by Cardano.
            let l = (evolute.sqrt() + s.sqrt()).cbrt();
            let m = l + r / l;
            1.5 * r * r / (l * l) + 0.5 * m * m
        } else {
            // On or inside the evolute (r < 0): the trigonometric root.
            let t = (2.0 / 3.0) * s.sqrt().atan2((-evolute).sqrt() + (-8.0 * r * r * r).sqrt());
            -4.0 * r * t.sin() * (FRAC_PI_6 + t).cos()
        };
        let v = (u * u + e4 * q).sqrt();
        let w = e2 * (u + v - q) / (2.0 * v);
        let k = (u + v) / ((w * w + u + v).sqrt() + w);
        let d = k * rho / (k + e2);
        2.0 * z.atan2(d + d.hypot(z))
    } else {
        // The singular disc z = 0, p <= e^4: two mirror-image solutions.
        2.0 * (e4 - p)
            .max(0.0)
            .sqrt()
            .atan2((e2 * (e2 - p)).max(0.0).sqrt() + ((1.0 - e2) * p).sqrt())
    };
    let (sin_lat, cos_lat) = lat.sin_cos();
    let h = rho * cos_lat + z * sin_lat - a * (1.0 - e2 * sin_lat * sin_lat).sqrt();
    [lat, lon, h]
}

/// Vermeille's own height formula, kept for the accuracy comparison in the tests.
#[cfg(test)]
pub(crate) fn vermeille_height(x: f64, y: f64, z: f64, ell: &Ellipsoid) -> f64 {
    let e2 = ell.e2();
    let e4 = e2 * e2;
    let (xa, ya, za) = (x / ell.a, y / ell.a, z / ell.a);
    let p = xa * xa + ya * ya;
    let q = (1.0 - e2) * za * za;
    let r = (p + q - e4) / 6.0;
    let s = e4 * p * q;
    let l = ((8.0 * r * r * r + s).sqrt() + s.sqrt()).cbrt();
    let m = l + r / l;
    let u = 1.5 * r * r / (l * l) + 0.5 * m * m;
    let v = (u * u + e4 * q).sqrt();
    let w = e2 * (u + v - q) / (2.0 * v);
    let k = (u + v) / ((w * w + u + v).sqrt() + w);
    let d = k * x.hypot(y) / (k + e2);
    (k + e2 - 1.0) / k * d.hypot(z)
}
