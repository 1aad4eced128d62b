//! Numerical kernels of the conversions: double-double arithmetic (error-free
//! transformations; products by fused multiply-add, which is exact, so the
//! results do not depend on the platform) and inlinable, branch-free `atan2`
//! and inverse cube root, which keep the per-point loop of the ECEF ->
//! geodetic path free of libm calls.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

/// A double-double number `hi + lo` with `|lo| <= ulp(hi) / 2`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Dd {
    pub hi: f64,
    pub lo: f64,
}

impl Dd {
    #[inline(always)]
    pub fn value(self) -> f64 {
        self.hi + self.lo
    }

    #[inline(always)]
    pub fn neg(self) -> Dd {
        Dd {
            hi: -self.hi,
            lo: -self.lo,
        }
    }

    #[inline(always)]
    pub fn add(self, other: Dd) -> Dd {
        let s = two_sum(self.hi, other.hi);
        fast_two_sum(s.hi, s.lo + self.lo + other.lo)
    }

    #[inline(always)]
    pub fn add_f(self, b: f64) -> Dd {
        let s = two_sum(self.hi, b);
        fast_two_sum(s.hi, s.lo + self.lo)
    }

    #[inline(always)]
    pub fn mul_f(self, b: f64) -> Dd {
        let p = two_prod(self.hi, b);
        fast_two_sum(p.hi, p.lo + self.lo * b)
    }

    #[inline(always)]
    pub fn mul(self, other: Dd) -> Dd {
        let p = two_prod(self.hi, other.hi);
        fast_two_sum(p.hi, p.lo + (self.hi * other.lo + self.lo * other.hi))
    }

    /// Square root; `self` must be >= 0.
    #[inline(always)]
    pub fn sqrt(self) -> Dd {
        let r = self.hi.sqrt();
        if r == 0.0 {
            return Dd { hi: 0.0, lo: 0.0 };
        }
        let p = two_prod(r, r);
        let d = ((self.hi - p.hi) - p.lo) + self.lo;
        fast_two_sum(r, d / (2.0 * r))
    }
}

/// `a / y` in double-double; `y` must be non-zero.
#[inline(always)]
pub(crate) fn div_f_dd(a: f64, y: Dd) -> Dd {
    let q1 = a / y.hi;
    let p = y.mul_f(q1);
    let r = (a - p.hi) - p.lo;
    fast_two_sum(q1, r / y.hi)
}

/// `(sin(angle), cos(angle))` in double-double, rescaled so that `sin^2 +
/// cos^2 = 1` to double-double precision: libm's sine and cosine are each
/// within an ulp, but not of the same point of the unit circle, and that
/// radial mismatch would show up as a height error of up to ~7e-10 m.
#[inline(always)]
pub(crate) fn unit_sin_cos(angle: f64) -> (Dd, Dd) {
    let (s, c) = angle.sin_cos();
    let nu = two_prod(s, s).add(two_prod(c, c)).add_f(-1.0).value();
    let k = -0.5 * nu; // 1 / sqrt(1 + nu) - 1, to first order (nu ~ 1e-16)
    (fast_two_sum(s, s * k), fast_two_sum(c, c * k))
}

/// `a + b` exactly.
#[inline(always)]
pub(crate) fn two_sum(a: f64, b: f64) -> Dd {
    let s = a + b;
    let bb = s - a;
    Dd {
        hi: s,
        lo: (a - (s - bb)) + (b - bb),
    }
}

/// `a + b` exactly, given `|a| >= |b|` (or `a == 0`).
#[inline(always)]
fn fast_two_sum(a: f64, b: f64) -> Dd {
    let s = a + b;
    Dd {
        hi: s,
        lo: b - (s - a),
    }
}

/// `a * b` exactly (for products far from overflow and underflow), by one
/// fused multiply-add: a single instruction where FMA is compiled in (the
/// batch loops enable it when the CPU has it), a correctly rounded libm call
/// otherwise, so the result is the same everywhere.
#[inline(always)]
pub(crate) fn two_prod(a: f64, b: f64) -> Dd {
    let p = a * b;
    Dd {
        hi: p,
        lo: a.mul_add(b, -p),
    }
}

/// Coefficients of `(atan(t) / t - 1) / t^2` as a polynomial in `t^2` on
/// `|t| <= tan(pi / 8)`: a degree-10 Chebyshev interpolant (fitted in 50-digit
/// arithmetic), within 0.51 ulp of atan over the interval.
const ATAN_COEFFS: [f64; 11] = [
    -0.333_333_333_333_333_3,
    0.199_999_999_999_955_2,
    -0.142_857_142_846_665_42,
    0.111_111_110_152_563_61,
    -0.090_909_045_781_239_03,
    0.076_921_831_908_260_87,
    -0.066_645_114_473_819_48,
    0.058_581_489_128_022_1,
    -0.050_854_497_379_402_6,
    0.039_231_658_295_587_19,
    -0.019_176_887_119_062_26,
];

/// `x^(-1/3)` for `x` in [`CBRT_MIN`, `CBRT_MAX`], within about 2 ulp:
/// a bit-level first guess (3.5 % off at worst) then four Newton steps
/// `y += y (1 - x y^3) / 3`, which need no division. Branch-free; outside
/// that range the result is meaningless.
#[inline(always)]
pub(crate) fn inv_cbrt_pos(x: f64) -> f64 {
    let mut y = f64::from_bits(0x553E_F0FF_289D_D796_u64.wrapping_sub(x.to_bits() / 3));
    for _ in 0..4 {
        y += y * (1.0 - x * y * y * y) * (1.0 / 3.0);
    }
    y
}

/// The range over which [`inv_cbrt_pos`] is accurate.
pub(crate) const CBRT_MIN: f64 = 1e-290;
/// See [`CBRT_MIN`].
pub(crate) const CBRT_MAX: f64 = 1e290;

const TAN_PI_8: f64 = 0.414_213_562_373_095_03;

/// `atan(t)` for `|t| <= 1` (larger `|t|` still works, less accurately).
#[inline(always)]
pub(crate) fn atan_unit(t: f64) -> f64 {
    let a = t.abs();
    let reduce = a > TAN_PI_8;
    // atan(a) = pi/4 + atan((a - 1) / (a + 1)) moves a into [-tan(pi/8), 0].
    let w = if reduce { (a - 1.0) / (a + 1.0) } else { a };
    let z = w * w;
    let mut p = ATAN_COEFFS[10];
    for c in ATAN_COEFFS[..10].iter().rev() {
        p = p * z + c;
    }
    let r = w + w * (z * p);
    let r = if reduce { FRAC_PI_4 + r } else { r };
    r.copysign(t)
}

/// `atan2(y, x)` in (-pi, pi] for finite arguments, within about 1 ulp;
/// `atan2(0, 0) = 0` and `atan2(0, -x) = pi`.
#[inline(always)]
pub(crate) fn atan2(y: f64, x: f64) -> f64 {
    let (ax, ay) = (x.abs(), y.abs());
    let swap = ay > ax;
    let (num, den) = if swap { (ax, ay) } else { (ay, ax) };
    let t = if den > 0.0 { num / den } else { 0.0 };
    let mut r = atan_unit(t);
    if swap {
        r = FRAC_PI_2 - r;
    }
    if x < 0.0 {
        r = PI - r;
    }
    if y < 0.0 {
        -r
    } else {
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps(a: f64, b: f64) -> f64 {
        (a - b).abs() / (f64::EPSILON * b.abs().max(f64::MIN_POSITIVE))
    }

    #[test]
    fn atan2_matches_libm_within_two_ulps() {
        let mut rng = crate::rng::Rng::new(7);
        for _ in 0..200_000 {
            let y = rng.uniform_range(-1e7, 1e7);
            let x = rng.uniform_range(-1e7, 1e7);
            let e = ulps(atan2(y, x), y.atan2(x));
            assert!(e <= 2.0, "atan2({y}, {x}): {e} ulps");
        }
        for (y, x) in [
            (0.0, 1.0),
            (1.0, 0.0),
            (0.0, -1.0),
            (-1.0, 0.0),
            (1.0, 1.0),
            (-3.0, -3.0),
        ] {
            assert!((atan2(y, x) - f64::atan2(y, x)).abs() <= 4.0 * f64::EPSILON);
        }
        assert_eq!(atan2(0.0, 0.0), 0.0);
    }

    #[test]
    fn inv_cbrt_matches_libm_within_four_ulps() {
        let mut rng = crate::rng::Rng::new(9);
        for _ in 0..200_000 {
            let x = 10f64.powf(rng.uniform_range(-289.0, 289.0));
            let e = ulps(inv_cbrt_pos(x), 1.0 / x.cbrt());
            assert!(e <= 4.0, "inv_cbrt({x}): {e} ulps");
        }
    }

    #[test]
    fn double_double_products_are_exact() {
        let p = two_prod(1.0 + f64::EPSILON, 1.0 - f64::EPSILON);
        assert_eq!(p.hi, 1.0);
        assert_eq!(p.lo, -f64::EPSILON * f64::EPSILON);
        let s = Dd { hi: 2.0, lo: 0.0 }.sqrt();
        let back = two_prod(s.hi, s.hi).add(Dd {
            hi: 2.0 * s.hi * s.lo,
            lo: 0.0,
        });
        assert!((back.value() - 2.0).abs() < 1e-30 + f64::EPSILON * 1e-15);
    }
}
