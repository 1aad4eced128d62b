//! Geodetic <-> ECEF, with Vermeille's closed-form inverse.

use std::f64::consts::FRAC_PI_6;

use super::kernels::{
    atan2, div_f_dd, inv_cbrt_pos, two_prod, unit_sin_cos, Dd, Real, CBRT_MAX, CBRT_MIN,
};
use super::Ellipsoid;

/// Geodetic `(lat, lon, h)` (radians, radians, metres) to ECEF `[x, y, z]` (metres).
///
/// `N + h` and the products are formed in double-double arithmetic, so each
/// coordinate is within about one rounding of the exact value for the given
/// sines and cosines (a plain evaluation loses up to ~2e-9 m).
pub fn geodetic_to_ecef(lat: f64, lon: f64, h: f64, ell: &Ellipsoid) -> [f64; 3] {
    let (sin_lat, cos_lat) = unit_sin_cos(lat);
    let (sin_lon, cos_lon) = unit_sin_cos(lon);
    let e2 = ell.e2();
    // N = a / sqrt(1 - e^2 sin^2 lat)
    let w = sin_lat.mul(sin_lat).mul_f(e2).neg().add_f(1.0);
    let n = div_f_dd(ell.a, w.sqrt());
    let r = n.add_f(h).mul(cos_lat);
    let z = n.add(n.mul_f(e2).neg()).add_f(h).mul(sin_lat);
    [r.mul(cos_lon).value(), r.mul(sin_lon).value(), z.value()]
}

/// ECEF `(x, y, z)` (metres) to geodetic `[lat, lon, h]` (radians, radians, metres).
///
/// Latitude follows H. Vermeille, "An analytical method to transform
/// geocentric into geodetic coordinates", J. Geodesy 85 (2011) 105-117: the
/// closed form of the paper's Eq. (ecef_geo), `lat = 2 atan(Z / (D + sqrt(D^2 +
/// Z^2)))`, with its three cases: outside the evolute of the meridian ellipse
/// (every point farther than about 43 km from the centre), inside it (the
/// region around the centre, which the 2002 formula gets wrong), and the
/// singular disc `z = 0, rho <= e^2 a` where the nearest ellipsoid point is not
/// unique (the northern one is returned). Longitude is the paper's
/// `2 atan(Y / (X + sqrt(X^2 + Y^2)))` for `X >= 0` and the equivalent
/// `+-pi - 2 atan(Y / (sqrt(X^2 + Y^2) - X))` for `X < 0`, which avoids the
/// first form's cancellation there; the result is in (-pi, pi].
///
/// Height: with `cos(lat) = D / L`, `sin(lat) = Z / L`, `L = sqrt(D^2 + Z^2)`,
/// `h = rho cos(lat) + z sin(lat) - a sqrt(1 - e^2 sin^2 lat)
///    = (rho D + Z^2 - a sqrt(D^2 + (1 - e^2) Z^2)) / L`,
/// evaluated in double-double arithmetic. The expression is stationary in the
/// latitude (an error `dlat` changes it by `O(a dlat^2)`), so `h` is as exact
/// as the input allows (within 2.3e-10 m of a 40-digit reference from -10 km
/// to 1000 km, where Vermeille's own `(k + e^2 - 1) / k sqrt(D^2 + Z^2)` loses
/// up to ~2e-9 m to the cancellation in `k + e^2 - 1`).
///
/// Never returns NaN for finite input: the poles (`rho = 0`), the equator
/// (`z = 0`) and the centre are all handled (the centre gives `lat = 90 deg,
/// h = -b`).
pub fn ecef_to_geodetic(x: f64, y: f64, z: f64, ell: &Ellipsoid) -> [f64; 3] {
    if ell.is_spherical() {
        return sphere_to_geodetic(x, y, z, ell.a);
    }
    let e2 = ell.e2();
    match outside_evolute(x, y, z, ell.a, e2) {
        (lla, true) => lla,
        _ => near_centre(x, y, z, ell.a, e2),
    }
}

/// ECEF to geodetic on a sphere of radius `a`, where geodetic and geocentric
/// latitude coincide.
#[inline(always)]
pub(crate) fn sphere_to_geodetic(x: f64, y: f64, z: f64, a: f64) -> [f64; 3] {
    let rho2 = two_prod(x, x).add(two_prod(y, y));
    let r = rho2.add(two_prod(z, z)).sqrt();
    [
        atan2(z, rho2.sqrt().value()),
        atan2(y, x),
        r.add_f(-a).value(),
    ]
}

/// The common case of [`ecef_to_geodetic`], branch-free so that several points
/// can be interleaved or vectorised: outside the evolute of the meridian
/// ellipse, by Vermeille's closed form with Cardano's root. The flag is false
/// when the point is not in that case (inside the evolute, on the singular
/// disc, or so far out that the cube root leaves its range); the values are
/// then meaningless and [`near_centre`] must be used.
#[inline(always)]
pub(crate) fn outside_evolute<T: Real>(x: T, y: T, z: T, a: f64, e2: f64) -> ([T; 3], T::Mask) {
    let k = T::splat;
    let e4 = e2 * e2;
    let inv_a = k(1.0 / a);
    let (xa, ya, za) = (x * inv_a, y * inv_a, z * inv_a);
    let p = xa * xa + ya * ya;
    let q = k(1.0 - e2) * za * za;
    let r = (p + q - k(e4)) * k(1.0 / 6.0);
    let s = k(e4) * p * q;
    let evolute = k(8.0) * r * r * r + s;
    // sqrt(s) = e^2 sqrt(p q) from rho, which is needed anyway: one square root fewer.
    let rho2 = two_prod(x, x).add(two_prod(y, y));
    let rho = rho2.hi.sqrt();
    let sqrt_s = k(e2 * (1.0 - e2).sqrt()) * (rho * inv_a) * (z.abs() * inv_a);
    let c = evolute.sqrt() + sqrt_s;
    let ok = T::and(
        evolute.gt(k(0.0)),
        T::and(c.gt(k(CBRT_MIN)), c.lt(k(CBRT_MAX))),
    );
    // l = cbrt(c), and 1 / l without a division.
    let inv_l = inv_cbrt_pos(c);
    let l = c * inv_l * inv_l;
    let m = l + r * inv_l;
    let u = k(1.5) * r * r * inv_l * inv_l + k(0.5) * m * m;
    (finish(x, y, z, rho2, rho, a, e2, u, q), ok)
}

/// From Vermeille's `u` (and `q`) to `[lat, lon, h]`: shared by both cases.
/// `rho2` is `x^2 + y^2` in double-double, `rho` its square root.
///
/// The paper's `D = k rho / (k + e^2)` is never formed: the direction of the
/// ellipsoid normal is `(c, s) = (k rho, g z)`, `g = k + e^2`, proportional to
/// `(D, z)` without the division. `lat = atan2(s, c)`, and the height of
/// [`ecef_to_geodetic`] in that direction is
/// `h = (k rho^2 + g z^2 - a sqrt(c^2 + (1 - e^2) s^2)) / sqrt(c^2 + s^2)`,
/// where `k rho^2`, `c^2 = k^2 rho^2` and `s = g z` are formed from `rho2` in
/// double-double, so that `rho` itself need not be.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn finish<T: Real>(x: T, y: T, z: T, rho2: Dd<T>, rho: T, a: f64, e2: f64, u: T, q: T) -> [T; 3] {
    let c = T::splat;
    let v = (u * u + c(e2 * e2) * q).sqrt();
    // The paper's w = e^2 (u + v - q) / (2 v), k = (u + v) / (sqrt(w^2 + u + v) + w),
    // with the division by 2 v cleared: one division fewer.
    let uv = u + v;
    let nw = c(e2) * (uv - q);
    let two_v = c(2.0) * v;
    let k = uv * two_v / ((nw * nw + two_v * two_v * uv).sqrt() + nw);
    let g = k + c(e2);
    let lat = atan2(g * z, k * rho);
    let krho2 = rho2.mul_f(k);
    let c2 = krho2.mul_f(k);
    let s_dd = two_prod(g, z);
    let s2 = s_dd.mul(s_dd);
    let m = c2
        .add(s2)
        .add(s2.mul_f(c(e2)).neg())
        .sqrt_fast()
        .mul_f(c(a));
    let num = krho2.add(s_dd.mul_f(z)).add(m.neg());
    let l = c2.add(s2).hi.sqrt();
    [lat, atan2(y, x), num.value() / l]
}

/// `x^2 + y^2` in double-double and `hypot(x, y)`, for [`finish`].
fn rho2_rho(x: f64, y: f64) -> (Dd, f64) {
    (two_prod(x, x).add(two_prod(y, y)), x.hypot(y))
}

/// `(1 - e^2) (z / a)^2` at or below which [`near_centre`] takes a point as on
/// the equatorial plane (|z| below about 1e-100 a).
const Q_TINY: f64 = 1e-200;

/// The cases [`outside_evolute`] leaves: inside the evolute (within about
/// 43 km of the centre for WGS-84), the singular disc, extreme magnitudes.
#[cold]
fn near_centre(x: f64, y: f64, z: f64, a: f64, e2: f64) -> [f64; 3] {
    let e4 = e2 * e2;
    let (xa, ya, za) = (x / a, y / a, z / a);
    let p = xa * xa + ya * ya;
    let q = (1.0 - e2) * za * za;
    let r = (p + q - e4) / 6.0;
    let s = e4 * p * q;
    let evolute = 8.0 * r * r * r + s;
    if evolute > 0.0 {
        // Outside the evolute after all, with the cube root out of the fast range.
        let l = (evolute.sqrt() + s.sqrt()).cbrt();
        let m = l + r / l;
        let (rho2, rho) = rho2_rho(x, y);
        let u = 1.5 * r * r / (l * l) + 0.5 * m * m;
        finish(x, y, z, rho2, rho, a, e2, u, q)
    } else if q > Q_TINY {
        // On or inside the evolute (r < 0): the trigonometric root.
        let t = (2.0 / 3.0)
            * s.sqrt()
                .atan2((-evolute).sqrt() + (-8.0 * r * r * r).sqrt());
        let u = -4.0 * r * t.sin() * (FRAC_PI_6 + t).cos();
        let (rho2, rho) = rho2_rho(x, y);
        finish(x, y, z, rho2, rho, a, e2, u, q)
    } else {
        // The singular disc z = 0, p <= e^4: two mirror-image solutions, the
        // northern one is returned. Within 1e-100 a of it (q <= Q_TINY) the
        // root above underflows (to 0 / 0); there the disc's solution on the
        // point's side is the answer to double precision (its latitude is off
        // by O(z / (e^2 a)) rad, its height by z sin(lat) < 1e-93 a).
        let lat = 2.0
            * (e4 - p)
                .max(0.0)
                .sqrt()
                .atan2((e2 * (e2 - p)).max(0.0).sqrt() + ((1.0 - e2) * p).sqrt());
        let lat = if z < 0.0 { -lat } else { lat };
        let (sin_lat, cos_lat) = lat.sin_cos();
        let h = x.hypot(y) * cos_lat - a * (1.0 - e2 * sin_lat * sin_lat).sqrt();
        [lat, atan2(y, x), h]
    }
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
