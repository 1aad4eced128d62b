//! Geodetic <-> ECEF, with Vermeille's closed-form inverse.

use std::f64::consts::{FRAC_PI_6, PI};

use super::kernels::{
    atan2, atan_unit, div_f_dd, inv_cbrt_pos, two_prod, unit_sin_cos, Dd, Real, CBRT_MAX, CBRT_MIN,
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
    let e2 = ell.e2();
    if e2 == 0.0 {
        return sphere_to_geodetic(x, y, z, ell.a);
    }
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
    let rho_dd = two_prod(x, x).add(two_prod(y, y)).sqrt();
    let sqrt_s = k(e2 * (1.0 - e2).sqrt()) * (rho_dd.value() * inv_a) * (z.abs() * inv_a);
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
    (finish(x, y, z, rho_dd, a, e2, u, q), ok)
}

/// From Vermeille's `u` (and `q`) to `[lat, lon, h]`: shared by both cases.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn finish<T: Real>(x: T, y: T, z: T, rho_dd: Dd<T>, a: f64, e2: f64, u: T, q: T) -> [T; 3] {
    let c = T::splat;
    let v = (u * u + c(e2 * e2) * q).sqrt();
    let w = c(e2) * (u + v - q) / (c(2.0) * v);
    let k = (u + v) / ((w * w + u + v).sqrt() + w);
    let rho = rho_dd.value();
    let d = k * rho / (k + c(e2));
    let l = (d * d + z * z).sqrt();
    // The paper's lat = 2 atan(Z / (D + sqrt(D^2 + Z^2))); |Z / (D + L)| <= 1.
    let lat = c(2.0) * atan_unit(z / (d + l));
    // h = (rho D + Z^2 - a sqrt(D^2 + (1 - e^2) Z^2)) / L, see ecef_to_geodetic.
    let z2 = two_prod(z, z);
    let m = two_prod(d, d)
        .add(z2)
        .add(z2.mul_f(c(e2)).neg())
        .sqrt()
        .mul_f(c(a));
    let num = rho_dd.mul_f(d).add(z2).add(m.neg());
    [lat, longitude(x, y, rho), num.value() / l]
}

/// `atan2(y, x)` in (-pi, pi] given `rho = hypot(x, y)`: the paper's
/// `2 atan(y / (x + rho))` for `x >= 0`, and `+-pi - 2 atan(y / (rho - x))`
/// for `x < 0`, where the first form would cancel. One division, `|t| <= 1`.
#[inline(always)]
fn longitude<T: Real>(x: T, y: T, rho: T) -> T {
    let c = T::splat;
    let den = rho + x.abs();
    let t = T::select(den.gt(c(0.0)), y / den, c(0.0));
    let half = c(2.0) * atan_unit(t);
    let pi = T::select(y.lt(c(0.0)), c(-PI), c(PI));
    T::select(x.lt(c(0.0)), pi - half, half)
}

fn rho_dd(x: f64, y: f64) -> Dd {
    two_prod(x, x).add(two_prod(y, y)).sqrt()
}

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
        finish(
            x,
            y,
            z,
            rho_dd(x, y),
            a,
            e2,
            1.5 * r * r / (l * l) + 0.5 * m * m,
            q,
        )
    } else if q != 0.0 {
        // On or inside the evolute (r < 0): the trigonometric root.
        let t = (2.0 / 3.0)
            * s.sqrt()
                .atan2((-evolute).sqrt() + (-8.0 * r * r * r).sqrt());
        let u = -4.0 * r * t.sin() * (FRAC_PI_6 + t).cos();
        finish(x, y, z, rho_dd(x, y), a, e2, u, q)
    } else {
        // The singular disc z = 0, p <= e^4: two mirror-image solutions, the
        // northern one is returned.
        let lat = 2.0
            * (e4 - p)
                .max(0.0)
                .sqrt()
                .atan2((e2 * (e2 - p)).max(0.0).sqrt() + ((1.0 - e2) * p).sqrt());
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
