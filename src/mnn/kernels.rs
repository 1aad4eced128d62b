//! Small dense kernels on column-major slices, written so the compiler
//! vectorises them and with a fixed order of operations (results do not
//! depend on the vector width the compiler picks).

/// y += W x, with W (rows x cols) column-major, y (rows), x (cols).
#[inline(always)]
pub fn gemv_add(y: &mut [f64], w: &[f64], x: &[f64]) {
    let rows = y.len();
    if rows == 0 {
        return;
    }
    match rows {
        1 => return gemv_add_small::<1>(y, w, x),
        2 => return gemv_add_small::<2>(y, w, x),
        3 => return gemv_add_small::<3>(y, w, x),
        4 => return gemv_add_small::<4>(y, w, x),
        _ => {}
    }
    for (col, &xj) in w.chunks_exact(rows).zip(x) {
        let col = &col[..rows];
        let y = &mut y[..rows];
        for i in 0..rows {
            y[i] += col[i] * xj;
        }
    }
}

/// Few-row matrices (an output layer) keep their R sums in registers across
/// the columns. Same order of operations per entry as the general case.
#[inline(always)]
fn gemv_add_small<const R: usize>(y: &mut [f64], w: &[f64], x: &[f64]) {
    let Ok(y) = <&mut [f64; R]>::try_from(y) else {
        return;
    };
    let mut acc = *y;
    for (col, &xj) in w.chunks_exact(R).zip(x) {
        let Ok(col) = <&[f64; R]>::try_from(col) else {
            continue;
        };
        for (a, &wij) in acc.iter_mut().zip(col) {
            *a += wij * xj;
        }
    }
    *y = acc;
}

/// y = W^T x, with W (rows x cols) column-major, y (cols), x (rows).
#[inline(always)]
pub fn gemv_t(y: &mut [f64], w: &[f64], x: &[f64]) {
    let rows = x.len();
    if rows == 0 {
        y.fill(0.0);
        return;
    }
    match rows {
        1 => return gemv_t_small::<1>(y, w, x),
        2 => return gemv_t_small::<2>(y, w, x),
        3 => return gemv_t_small::<3>(y, w, x),
        4 => return gemv_t_small::<4>(y, w, x),
        _ => {}
    }
    for (yj, col) in y.iter_mut().zip(w.chunks_exact(rows)) {
        *yj = dot(col, x);
    }
}

/// y_j = sum_i W_ij x_i for few rows, summed in row order (the order
/// [`dot`] uses for fewer than four terms).
#[inline(always)]
fn gemv_t_small<const R: usize>(y: &mut [f64], w: &[f64], x: &[f64]) {
    let Ok(x) = <&[f64; R]>::try_from(x) else {
        return;
    };
    for (yj, col) in y.iter_mut().zip(w.chunks_exact(R)) {
        let Ok(col) = <&[f64; R]>::try_from(col) else {
            continue;
        };
        let mut s = 0.0;
        for (&wij, &xi) in col.iter().zip(x) {
            s += wij * xi;
        }
        *yj = 0.0 + s;
    }
}

/// W += alpha * d x^T for few rows.
#[inline(always)]
fn ger_small<const R: usize>(w: &mut [f64], alpha: f64, d: &[f64], x: &[f64]) {
    let Ok(d) = <&[f64; R]>::try_from(d) else {
        return;
    };
    for (col, &xj) in w.chunks_exact_mut(R).zip(x) {
        let Ok(col) = <&mut [f64; R]>::try_from(col) else {
            continue;
        };
        let s = alpha * xj;
        for (wij, &di) in col.iter_mut().zip(d) {
            *wij += s * di;
        }
    }
}

/// W += alpha * d x^T, with W (rows x cols) column-major, d (rows), x (cols).
#[inline(always)]
pub fn ger(w: &mut [f64], alpha: f64, d: &[f64], x: &[f64]) {
    let rows = d.len();
    if rows == 0 {
        return;
    }
    match rows {
        1 => return ger_small::<1>(w, alpha, d, x),
        2 => return ger_small::<2>(w, alpha, d, x),
        3 => return ger_small::<3>(w, alpha, d, x),
        4 => return ger_small::<4>(w, alpha, d, x),
        _ => {}
    }
    for (col, &xj) in w.chunks_exact_mut(rows).zip(x) {
        let s = alpha * xj;
        for (wij, &di) in col.iter_mut().zip(d) {
            *wij += s * di;
        }
    }
}

/// Dot product with four interleaved partial sums (a fixed order).
#[inline(always)]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for ((s, &xk), &yk) in acc.iter_mut().zip(x).zip(y) {
            *s += xk * yk;
        }
    }
    let mut tail = 0.0;
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        tail += x * y;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// x *= s.
#[inline(always)]
pub fn scale(x: &mut [f64], s: f64) {
    for v in x {
        *v *= s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    #[test]
    fn kernels_match_nalgebra() {
        let mut rng = crate::rng::Rng::new(5);
        for &(r, c) in &[(100, 11), (3, 100), (1, 1), (7, 5), (0, 3), (3, 0)] {
            let w = DMatrix::from_fn(r, c, |_, _| rng.normal());
            let x = DVector::from_fn(c, |_, _| rng.normal());
            let u = DVector::from_fn(r, |_, _| rng.normal());
            let mut y = DVector::from_fn(r, |_, _| rng.normal());
            let want = &y + &w * &x;
            gemv_add(y.as_mut_slice(), w.as_slice(), x.as_slice());
            assert!((y - want).amax() < 1e-12);
            let mut z = DVector::zeros(c);
            gemv_t(z.as_mut_slice(), w.as_slice(), u.as_slice());
            assert!((z - w.transpose() * &u).amax() < 1e-12);
            let mut w2 = w.clone();
            ger(w2.as_mut_slice(), -0.5, u.as_slice(), x.as_slice());
            assert!((w2 - (&w - 0.5 * &u * x.transpose())).amax() < 1e-12);
        }
    }
}

/// ln 2 split for Cody-Waite reduction: LN2_HI has 11 trailing zero bits so
/// n * LN2_HI is exact for |n| < 2^11.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// 1.5 * 2^52: adding it rounds to the nearest integer (ties to even) and
/// leaves that integer in the low mantissa bits.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

/// tanh, accurate to a few units in the last place, branch-free so that a
/// loop over it vectorises (the libm call costs ~80 instructions per value
/// and was a third of an inference step).
///
/// tanh(|x|) = m / (m + 2) with m = expm1(2|x|), and
/// expm1(z) = 2^n p(r) + (2^n - 1), z = n ln 2 + r, |r| <= ln2 / 2, where
/// p(r) = e^r - 1 is its degree-13 Taylor polynomial (truncation < 2e-17
/// relative). |x| is capped at 20, beyond which tanh rounds to 1. NaN
/// propagates.
#[inline(always)]
pub fn tanh(x: f64) -> f64 {
    let a = x.abs().min(20.0);
    let z = 2.0 * a;
    let shifted = z * std::f64::consts::LOG2_E + ROUND_MAGIC;
    let n = shifted - ROUND_MAGIC;
    let n_bits = shifted.to_bits().wrapping_sub(ROUND_MAGIC.to_bits());
    let two_n = f64::from_bits(n_bits.wrapping_add(1023) << 52);
    let r = (z - n * LN2_HI) - n * LN2_LO;
    // Horner form of r + r^2/2! + ... + r^13/13!
    const C: [f64; 13] = [
        1.0,
        1.0 / 2.0,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5040.0,
        1.0 / 40320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
    ];
    let mut p = C[12];
    for &c in C[..12].iter().rev() {
        p = p * r + c;
    }
    p *= r;
    let m = two_n * p + (two_n - 1.0);
    let t = (m / (m + 2.0)).copysign(x);
    if x.is_nan() {
        x
    } else {
        t
    }
}

/// x = tanh(x) elementwise.
#[inline(always)]
pub fn tanh_inplace(x: &mut [f64]) {
    for v in x {
        *v = tanh(*v);
    }
}

#[cfg(test)]
mod tanh_tests {
    use super::tanh;

    fn ulps(a: f64, b: f64) -> u64 {
        if a == b {
            return 0;
        }
        let (ia, ib) = (a.to_bits() as i64, b.to_bits() as i64);
        if (ia < 0) != (ib < 0) {
            return u64::MAX;
        }
        (ia - ib).unsigned_abs()
    }

    #[test]
    fn tanh_matches_libm_to_a_few_ulp() {
        let mut rng = crate::rng::Rng::new(9);
        let mut worst = 0;
        for i in 0..400_000 {
            let x = match i % 4 {
                0 => rng.uniform_range(-25.0, 25.0),
                1 => rng.uniform_range(-1.0, 1.0),
                2 => rng.normal() * 1e-3,
                _ => {
                    10f64.powf(rng.uniform_range(-300.0, 1.5))
                        * if rng.uniform() < 0.5 { -1.0 } else { 1.0 }
                }
            };
            let u = ulps(tanh(x), x.tanh());
            assert!(u <= 4, "x = {x:e}: {} vs {} ({u} ulp)", tanh(x), x.tanh());
            worst = worst.max(u);
        }
        assert!(worst >= 1, "the comparison should be non-trivial");
    }

    #[test]
    fn tanh_special_values() {
        assert_eq!(tanh(0.0), 0.0);
        assert!(tanh(-0.0).is_sign_negative());
        assert_eq!(tanh(f64::INFINITY), 1.0);
        assert_eq!(tanh(f64::NEG_INFINITY), -1.0);
        assert_eq!(tanh(30.0), 1.0);
        assert!(tanh(f64::NAN).is_nan());
        assert_eq!(tanh(f64::MIN_POSITIVE), f64::MIN_POSITIVE);
    }
}
