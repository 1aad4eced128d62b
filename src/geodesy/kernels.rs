//! Numerical kernels of the conversions, written once over [`Real`]: plain
//! `f64` for the scalar functions and [`Lanes`] (several points in the lanes
//! of one value, which the compiler turns into AVX2 instructions in the batch
//! loop) for the vectorised ones. Both give bit-identical results: every
//! operation is a correctly rounded IEEE operation or a select.
//!
//! * double-double arithmetic (error-free transformations; products by fused
//!   multiply-add, which is exact, so results do not depend on the platform);
//! * branch-free `atan2` and inverse cube root, which keep the per-point ECEF
//!   -> geodetic path free of libm calls.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};
use std::ops::{Add, Div, Mul, Neg, Sub};

/// A floating-point value or a vector of them, with lane-wise operations.
pub(crate) trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// Per-lane booleans.
    type Mask: Copy;
    fn splat(v: f64) -> Self;
    fn sqrt(self) -> Self;
    /// `self * b + c` with one rounding.
    fn mul_add(self, b: Self, c: Self) -> Self;
    fn abs(self) -> Self;
    fn gt(self, other: Self) -> Self::Mask;
    fn lt(self, other: Self) -> Self::Mask;
    fn eq(self, other: Self) -> Self::Mask;
    fn and(a: Self::Mask, b: Self::Mask) -> Self::Mask;
    /// `a` where `mask`, else `b`.
    fn select(mask: Self::Mask, a: Self, b: Self) -> Self;
    /// `x^(-1/3)` to 3.5 %, from the bits (positive normal `x`).
    fn inv_cbrt_guess(self) -> Self;
    /// `1 / x` to 12.5 %, from the bits (positive normal `x`).
    fn recip_guess(self) -> Self;
}

impl Real for f64 {
    type Mask = bool;
    #[inline(always)]
    fn splat(v: f64) -> f64 {
        v
    }
    #[inline(always)]
    fn sqrt(self) -> f64 {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn mul_add(self, b: f64, c: f64) -> f64 {
        f64::mul_add(self, b, c)
    }
    #[inline(always)]
    fn abs(self) -> f64 {
        f64::abs(self)
    }
    #[inline(always)]
    fn gt(self, other: f64) -> bool {
        self > other
    }
    #[inline(always)]
    fn lt(self, other: f64) -> bool {
        self < other
    }
    #[inline(always)]
    fn eq(self, other: f64) -> bool {
        self == other
    }
    #[inline(always)]
    fn and(a: bool, b: bool) -> bool {
        a & b
    }
    #[inline(always)]
    fn select(mask: bool, a: f64, b: f64) -> f64 {
        if mask {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn inv_cbrt_guess(self) -> f64 {
        f64::from_bits(0x553E_F0FF_289D_D796_u64.wrapping_sub(self.to_bits() / 3))
    }
    #[inline(always)]
    fn recip_guess(self) -> f64 {
        f64::from_bits(0x7FDE_6238_22FC_16E6_u64.wrapping_sub(self.to_bits()))
    }
}

/// `L` `f64` lanes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Lanes<const L: usize>(pub [f64; L]);

impl<const L: usize> Lanes<L> {
    #[inline(always)]
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        let mut r = self.0;
        for x in r.iter_mut() {
            *x = f(*x);
        }
        Lanes(r)
    }

    #[inline(always)]
    fn zip(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut r = self.0;
        for (x, y) in r.iter_mut().zip(o.0) {
            *x = f(*x, y);
        }
        Lanes(r)
    }

    #[inline(always)]
    fn test(self, o: Self, f: impl Fn(f64, f64) -> bool) -> [bool; L] {
        let mut r = [false; L];
        for ((m, x), y) in r.iter_mut().zip(self.0).zip(o.0) {
            *m = f(x, y);
        }
        r
    }
}

macro_rules! lane_op {
    ($tr:ident, $m:ident, $op:tt) => {
        impl<const L: usize> $tr for Lanes<L> {
            type Output = Self;
            #[inline(always)]
            fn $m(self, o: Self) -> Self {
                self.zip(o, |a, b| a $op b)
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);
lane_op!(Div, div, /);

impl<const L: usize> Neg for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|a| -a)
    }
}

impl<const L: usize> Real for Lanes<L> {
    type Mask = [bool; L];
    #[inline(always)]
    fn splat(v: f64) -> Self {
        Lanes([v; L])
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        let mut r = self.0;
        for ((x, y), z) in r.iter_mut().zip(b.0).zip(c.0) {
            *x = x.mul_add(y, z);
        }
        Lanes(r)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        self.map(f64::abs)
    }
    #[inline(always)]
    fn gt(self, o: Self) -> [bool; L] {
        self.test(o, |a, b| a > b)
    }
    #[inline(always)]
    fn lt(self, o: Self) -> [bool; L] {
        self.test(o, |a, b| a < b)
    }
    #[inline(always)]
    fn eq(self, o: Self) -> [bool; L] {
        self.test(o, |a, b| a == b)
    }
    #[inline(always)]
    fn and(a: [bool; L], b: [bool; L]) -> [bool; L] {
        let mut r = a;
        for (x, y) in r.iter_mut().zip(b) {
            *x &= y;
        }
        r
    }
    #[inline(always)]
    fn select(mask: [bool; L], a: Self, b: Self) -> Self {
        let mut r = b.0;
        for ((x, y), m) in r.iter_mut().zip(a.0).zip(mask) {
            if m {
                *x = y;
            }
        }
        Lanes(r)
    }
    #[inline(always)]
    fn inv_cbrt_guess(self) -> Self {
        self.map(<f64 as Real>::inv_cbrt_guess)
    }
    #[inline(always)]
    fn recip_guess(self) -> Self {
        self.map(<f64 as Real>::recip_guess)
    }
}

/// A double-double number `hi + lo` with `|lo| <= ulp(hi) / 2`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Dd<T = f64> {
    pub hi: T,
    pub lo: T,
}

impl<T: Real> Dd<T> {
    #[inline(always)]
    pub fn value(self) -> T {
        self.hi + self.lo
    }

    #[inline(always)]
    pub fn neg(self) -> Dd<T> {
        Dd {
            hi: -self.hi,
            lo: -self.lo,
        }
    }

    #[inline(always)]
    pub fn add(self, other: Dd<T>) -> Dd<T> {
        let s = two_sum(self.hi, other.hi);
        fast_two_sum(s.hi, s.lo + self.lo + other.lo)
    }

    #[inline(always)]
    pub fn add_f(self, b: T) -> Dd<T> {
        let s = two_sum(self.hi, b);
        fast_two_sum(s.hi, s.lo + self.lo)
    }

    #[inline(always)]
    pub fn mul_f(self, b: T) -> Dd<T> {
        let p = two_prod(self.hi, b);
        fast_two_sum(p.hi, p.lo + self.lo * b)
    }

    #[inline(always)]
    pub fn mul(self, other: Dd<T>) -> Dd<T> {
        let p = two_prod(self.hi, other.hi);
        fast_two_sum(p.hi, p.lo + (self.hi * other.lo + self.lo * other.hi))
    }

    /// Square root; `self` must be >= 0.
    #[inline(always)]
    pub fn sqrt(self) -> Dd<T> {
        let r = self.hi.sqrt();
        let p = two_prod(r, r);
        let d = ((self.hi - p.hi) - p.lo) + self.lo;
        let zero = T::splat(0.0);
        let corr = T::select(r.eq(zero), zero, d / (T::splat(2.0) * r));
        fast_two_sum(r, corr)
    }

    /// Square root like [`Dd::sqrt`], but the correction term `d / (2 r)`
    /// (about `ulp(r) / 2`) uses `1 / r` to 3e-4 from [`recip_approx`]
    /// instead of a division: its relative error is then below 1e-19, far
    /// below what any caller keeps, and the divider is spared.
    #[inline(always)]
    pub fn sqrt_fast(self) -> Dd<T> {
        let r = self.hi.sqrt();
        let p = two_prod(r, r);
        let d = ((self.hi - p.hi) - p.lo) + self.lo;
        let zero = T::splat(0.0);
        let corr = T::select(r.eq(zero), zero, d * recip_approx(r) * T::splat(0.5));
        fast_two_sum(r, corr)
    }
}

/// `1 / x` to a relative 3e-4 for positive normal `x` (finite for `x` from
/// 1e-300 to 1e300): the bit-level guess and two Newton steps, no division.
#[inline(always)]
pub(crate) fn recip_approx<T: Real>(x: T) -> T {
    let two = T::splat(2.0);
    let mut y = x.recip_guess();
    for _ in 0..2 {
        y = y * (-x).mul_add(y, two);
    }
    y
}

/// `a / y` in double-double; `y` must be non-zero.
#[inline(always)]
pub(crate) fn div_f_dd<T: Real>(a: T, y: Dd<T>) -> Dd<T> {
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
pub(crate) fn two_sum<T: Real>(a: T, b: T) -> Dd<T> {
    let s = a + b;
    let bb = s - a;
    Dd {
        hi: s,
        lo: (a - (s - bb)) + (b - bb),
    }
}

/// `a + b` exactly, given `|a| >= |b|` (or `a == 0`).
#[inline(always)]
fn fast_two_sum<T: Real>(a: T, b: T) -> Dd<T> {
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
pub(crate) fn two_prod<T: Real>(a: T, b: T) -> Dd<T> {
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
pub(crate) fn inv_cbrt_pos<T: Real>(x: T) -> T {
    let mut y = x.inv_cbrt_guess();
    let (one, third) = (T::splat(1.0), T::splat(1.0 / 3.0));
    for _ in 0..4 {
        y = y + y * (one - x * y * y * y) * third;
    }
    y
}

/// The range over which [`inv_cbrt_pos`] is accurate.
pub(crate) const CBRT_MIN: f64 = 1e-290;
/// See [`CBRT_MIN`].
pub(crate) const CBRT_MAX: f64 = 1e290;

const TAN_PI_8: f64 = 0.414_213_562_373_095_03;

/// `atan(w)` for `|w| <= tan(pi / 8)`, by the polynomial of [`ATAN_COEFFS`].
#[inline(always)]
fn atan_reduced<T: Real>(w: T) -> T {
    let z = w * w;
    // Horner with fused multiply-adds: one instruction per step where FMA is
    // compiled in (the batch loops), identical results elsewhere.
    let mut p = T::splat(ATAN_COEFFS[10]);
    for c in ATAN_COEFFS[..10].iter().rev() {
        p = p.mul_add(z, T::splat(*c));
    }
    (w * z).mul_add(p, w)
}

/// `atan2(y, x)` in (-pi, pi] for finite arguments, within about 1 ulp;
/// `atan2(0, 0) = 0` and `atan2(0, -x) = pi`.
///
/// One division: the octant reduction `atan(t) = pi/4 + atan((t - 1) / (t + 1))`
/// of `t = num / den` is applied to the numerator and denominator first,
/// `(num - den) / (num + den)`, which also rounds once fewer.
#[inline(always)]
pub(crate) fn atan2<T: Real>(y: T, x: T) -> T {
    let (ax, ay) = (x.abs(), y.abs());
    let zero = T::splat(0.0);
    let swap = ay.gt(ax);
    let num = T::select(swap, ax, ay);
    let den = T::select(swap, ay, ax);
    // 0 <= num <= den; reduce where num / den > tan(pi / 8).
    let reduce = num.gt(T::splat(TAN_PI_8) * den);
    let n = T::select(reduce, num - den, num);
    let d = T::select(reduce, num + den, den);
    let w = T::select(d.gt(zero), n / d, zero);
    let r = atan_reduced(w);
    let r = T::select(reduce, T::splat(FRAC_PI_4) + r, r);
    let r = T::select(swap, T::splat(FRAC_PI_2) - r, r);
    let r = T::select(x.lt(zero), T::splat(PI) - r, r);
    T::select(y.lt(zero), -r, r)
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
        for _ in 0..100_000 {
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
        for _ in 0..100_000 {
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
