//! Small dense kernels on column-major slices, written so the compiler
//! vectorises them and with a fixed order of operations (results do not
//! depend on the vector width the compiler picks).
//!
//! They are `#[inline(always)]` so that a caller compiled for AVX2 (see
//! [`super::avx2_available`]) gets them in AVX2 too, with the same results.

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

/// W = alpha * d x^T: [`ger`] into a zeroed W, bit for bit (each entry
/// 0.0 + (alpha x_j) d_i, so a product of -0.0 gives +0.0 as there), in one
/// pass instead of a fill and an update.
#[inline(always)]
pub fn outer(w: &mut [f64], alpha: f64, d: &[f64], x: &[f64]) {
    let rows = d.len();
    if rows == 0 {
        return;
    }
    for (col, &xj) in w.chunks_exact_mut(rows).zip(x) {
        let s = alpha * xj;
        for (wij, &di) in col.iter_mut().zip(d) {
            *wij = 0.0 + s * di;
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

/// dst = src over their common length (memcpy; never panics).
#[inline(always)]
pub fn copy(dst: &mut [f64], src: &[f64]) {
    let n = dst.len().min(src.len());
    if let (Some(d), Some(s)) = (dst.get_mut(..n), src.get(..n)) {
        d.copy_from_slice(s);
    }
}

/// x *= s.
#[inline(always)]
pub fn scale(x: &mut [f64], s: f64) {
    for v in x {
        *v *= s;
    }
}

/// x /= max(|x|, floor): a unit vector, or `x / floor` when |x| < floor (a
/// zero vector stays zero).
#[inline(always)]
pub fn normalize(x: &mut [f64], floor: f64) {
    let n = dot(x, x).sqrt();
    scale(x, 1.0 / n.max(floor));
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    #[test]
    fn normalize_gives_unit_vectors_and_keeps_zero() {
        let mut x = [3.0, 4.0];
        normalize(&mut x, 1e-12);
        assert!((x[0] - 0.6).abs() < 1e-15 && (x[1] - 0.8).abs() < 1e-15);
        let mut z = [0.0; 3];
        normalize(&mut z, 1e-12);
        assert_eq!(z, [0.0; 3]);
        let mut tiny = [1e-20, 0.0];
        normalize(&mut tiny, 1e-12);
        assert!((tiny[0] - 1e-8).abs() < 1e-22);
    }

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
