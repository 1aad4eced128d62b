//! The network's hot loops: forms of [`crate::linalg::gemv_add`] and
//! [`crate::linalg::gemv_t`] that give the same results bit for bit, and the
//! run-time choice of the instruction set they are compiled for.
//!
//! Every output value is computed by the same operations in the same order as
//! in [`crate::linalg`]; only the order in which independent values are
//! computed changes: rows in register blocks across all the columns of a
//! matrix-vector product (instead of the whole output vector loaded and
//! stored once per column), two to four rows in one AVX2 vector, four
//! columns of W^T x at a time. No fused multiply-add is used, so every
//! instruction set gives the same bits ([`Isa`]).

use crate::linalg;

/// The instruction set a network's loops run in, detected at run time. The
/// results are bit-identical in all of them (tested): the loops fix their
/// order of operations and never fuse a multiply and an add.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Isa {
    /// Baseline x86-64 (SSE2) or another architecture.
    Portable,
    /// AVX2 (256-bit vectors).
    Avx2,
    /// AVX-512F (512-bit vectors) for the hidden levels of inference: their
    /// matrix-vector rows ([`affine`]) and tanh
    /// ([`super::activation::tanh_inplace`]); the rest as [`Isa::Avx2`].
    /// Training stays AVX2 ([`Isa::training`]).
    Avx512,
}

impl Isa {
    /// The widest instruction set this CPU runs.
    pub(crate) fn detect() -> Self {
        if linalg::avx2_available() {
            if linalg::avx512f_available() {
                return Isa::Avx512;
            }
            return Isa::Avx2;
        }
        Isa::Portable
    }

    /// Whether the loops run in AVX2 ([`Isa::Avx2`] and wider).
    #[inline(always)]
    pub(crate) fn avx2(self) -> bool {
        self >= Isa::Avx2
    }

    /// The instruction set training runs in: at most AVX2. AVX-512 code
    /// lowers the core's clock for the code around it too, and training's
    /// optimizer and backward pass, most of its time, gain nothing from it:
    /// measured with the forward step in AVX-512, one-step Adam training of
    /// the 11-100-3 network ran 6 % slower (benches/README.md).
    #[inline(always)]
    pub(crate) fn training(self) -> Self {
        self.min(Isa::Avx2)
    }

    /// Every instruction set this CPU runs, narrowest first (for tests).
    #[cfg(test)]
    pub(crate) fn available() -> Vec<Self> {
        let best = Isa::detect();
        [Isa::Portable, Isa::Avx2, Isa::Avx512]
            .into_iter()
            .filter(|&i| i <= best)
            .collect()
    }
}

/// Runs `$body` (an expression calling `#[inline(always)]` code) compiled for
/// the instruction set `$isa`: the body becomes an `#[inline(always)]`
/// closure inlined into a `#[target_feature]` function.
macro_rules! with_isa {
    ($isa:expr, $body:expr) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx2")]
            #[inline]
            unsafe fn avx2<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            match $isa {
                // SAFETY: `Isa::Avx2` and `Isa::Avx512` are only chosen
                // when the CPU was detected to run AVX2 (`Isa::detect`).
                $crate::mnn::kernels::Isa::Avx2 | $crate::mnn::kernels::Isa::Avx512 => unsafe {
                    avx2(
                        #[inline(always)]
                        || $body,
                    )
                },
                $crate::mnn::kernels::Isa::Portable => $body,
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = $isa;
            $body
        }
    }};
}
pub(crate) use with_isa;

/// Rows per register block of [`affine`].
const BLOCK: usize = 32;

/// acc (B rows starting at `i0`) += sum over columns j of W[., j] x_j, in
/// column order, W (rows x x.len()) column-major.
#[inline(always)]
fn block_gemv<const B: usize>(acc: &mut [f64; B], w: &[f64], rows: usize, i0: usize, x: &[f64]) {
    for (j, &xj) in x.iter().enumerate() {
        let Some(col) = w.get(j * rows + i0..j * rows + i0 + B) else {
            return;
        };
        let Ok(col) = <&[f64; B]>::try_from(col) else {
            return;
        };
        for (a, &wij) in acc.iter_mut().zip(col) {
            *a += wij * xj;
        }
    }
}

/// Rows `i0..i0 + B` of out = init + W x + Q r (see [`affine`]).
#[inline(always)]
fn affine_block<const B: usize>(
    out: &mut [f64],
    init: Option<&[f64]>,
    w: &[f64],
    x: &[f64],
    q: Option<(&[f64], &[f64])>,
    i0: usize,
) {
    let rows = out.len();
    let mut acc = [0.0f64; B];
    if let Some(b) = init.and_then(|b| b.get(i0..i0 + B)) {
        acc.copy_from_slice(b);
    }
    block_gemv(&mut acc, w, rows, i0, x);
    if let Some((q, r)) = q {
        block_gemv(&mut acc, q, rows, i0, r);
    }
    if let Some(o) = out.get_mut(i0..i0 + B) {
        o.copy_from_slice(&acc);
    }
}

/// out = init + W x (+ Q r), W (rows x x.len()) and Q (rows x r.len())
/// column-major, rows = out.len(); `init` None is zero.
///
/// Each entry is summed in the order of [`linalg::copy`] of `init` (or
/// zeros) followed by [`linalg::gemv_add`] of W x and then of Q r: the
/// initial value, then the columns of W, then those of Q, left to right.
///
/// With `isa` AVX2, two to four rows run as one vector per column.
#[inline(always)]
pub(crate) fn affine(
    isa: Isa,
    out: &mut [f64],
    init: Option<&[f64]>,
    w: &[f64],
    x: &[f64],
    q: Option<(&[f64], &[f64])>,
) {
    let rows = out.len();
    #[cfg(target_arch = "x86_64")]
    if isa.avx2()
        && (2..=4).contains(&rows)
        && w.len() >= rows * x.len()
        && init.is_none_or(|b| b.len() >= rows)
        && q.is_none_or(|(q, r)| q.len() >= rows * r.len())
    {
        // SAFETY: AVX2 was detected (`isa.avx2()`); lengths checked above.
        return unsafe { affine_small_avx2::<1>(out, init, w, x, q) };
    }
    let _ = isa;
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx512
        && rows >= 8
        && w.len() >= rows * x.len()
        && init.is_none_or(|b| b.len() >= rows)
        && q.is_none_or(|(q, r)| q.len() >= rows * r.len())
    {
        // SAFETY: AVX-512F was detected (`Isa::Avx512`); lengths checked
        // above.
        return unsafe { affine_avx512(out, init, w, x, q) };
    }
    if rows <= 4 {
        // few rows (an output layer): the sums stay in registers already
        match init {
            Some(b) => linalg::copy(out, b),
            None => out.fill(0.0),
        }
        linalg::gemv_add(out, w, x);
        if let Some((q, r)) = q {
            linalg::gemv_add(out, q, r);
        }
        return;
    }
    let mut i0 = 0;
    while i0 + BLOCK <= rows {
        affine_block::<BLOCK>(out, init, w, x, q, i0);
        i0 += BLOCK;
    }
    while i0 + 8 <= rows {
        affine_block::<8>(out, init, w, x, q, i0);
        i0 += 8;
    }
    while i0 + 4 <= rows {
        affine_block::<4>(out, init, w, x, q, i0);
        i0 += 4;
    }
    while i0 < rows {
        affine_block::<1>(out, init, w, x, q, i0);
        i0 += 1;
    }
}

/// Vectors of eight rows in one block of [`affine_avx512`]: 12 sums, a
/// column vector and the broadcast input in registers (of 32), and enough
/// independent sums to keep the adders busy.
#[cfg(target_arch = "x86_64")]
const BLOCK_VECTORS: usize = 12;

/// [`affine`] in AVX-512: blocks of [`BLOCK_VECTORS`] vectors of eight
/// rows, the last block as many vectors as the rows left need, its last
/// vector masked to the rows there are; each lane summed in the order of
/// [`affine_block`]. The caller checks that `init` has out.len() values and
/// W, Q out.len() per column of x, r.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn affine_avx512(
    out: &mut [f64],
    init: Option<&[f64]>,
    w: &[f64],
    x: &[f64],
    q: Option<(&[f64], &[f64])>,
) {
    let rows = out.len();
    let mut i0 = 0;
    while i0 < rows {
        let left = rows - i0;
        let vectors = left.div_ceil(8).min(BLOCK_VECTORS);
        let last = (left - 8 * (vectors - 1)).min(8);
        let mask = (((1u16 << last) - 1) & 0xff) as u8;
        macro_rules! block {
            ($($v:literal)*) => {
                match vectors {
                    // SAFETY: rows i0 .. i0 + 8 (V - 1) + last <= rows.
                    $($v => unsafe { block_avx512::<$v>(out, init, w, x, q, i0, mask) },)*
                    _ => return,
                }
            };
        }
        block!(1 2 3 4 5 6 7 8 9 10 11 12);
        i0 += 8 * vectors;
    }
}

/// Rows i0 .. i0 + 8 (V - 1) + (the lanes of `last`) of [`affine`] in V
/// AVX-512 vectors: init, then + W[., j] x_j for every column in order,
/// then the columns of Q (a product then a sum, never fused). The last
/// vector loads and stores only the lanes of `last`. The caller checks that
/// those rows lie within out.len() and the lengths of [`affine_avx512`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn block_avx512<const V: usize>(
    out: &mut [f64],
    init: Option<&[f64]>,
    w: &[f64],
    x: &[f64],
    q: Option<(&[f64], &[f64])>,
    i0: usize,
    last: u8,
) {
    use std::arch::x86_64::{
        __m512d, _mm512_add_pd, _mm512_mask_storeu_pd, _mm512_maskz_loadu_pd, _mm512_mul_pd,
        _mm512_set1_pd, _mm512_setzero_pd, _mm512_storeu_pd,
    };
    let rows = out.len();
    let mask = |v: usize| if v + 1 == V { last } else { 0xff };
    let mut acc: [__m512d; V] = [_mm512_setzero_pd(); V];
    // SAFETY (all loads and stores): the masked lanes of rows i0 .. of
    // `out`, `init` and of every column of W (Q), within them as the caller
    // checked.
    if let Some(b) = init {
        for (v, a) in acc.iter_mut().enumerate() {
            *a = unsafe { _mm512_maskz_loadu_pd(mask(v), b.as_ptr().add(i0 + 8 * v)) };
        }
    }
    // the columns of m times u, in order (a macro rather than a closure,
    // which the compiler left out of line with the sums behind a pointer)
    macro_rules! add_columns {
        ($m:expr, $u:expr) => {
            for (j, &uj) in $u.iter().enumerate() {
                let uv = _mm512_set1_pd(uj);
                for (v, a) in acc.iter_mut().enumerate() {
                    let p = $m.as_ptr().wrapping_add(j * rows + i0 + 8 * v);
                    let col = unsafe { _mm512_maskz_loadu_pd(mask(v), p) };
                    *a = _mm512_add_pd(*a, _mm512_mul_pd(col, uv));
                }
            }
        };
    }
    add_columns!(w, x);
    if let Some((q, r)) = q {
        add_columns!(q, r);
    }
    // plain stores but for the last vector: a masked store does not forward
    // to the loads that read `out` next (tanh)
    for (v, a) in acc.iter().enumerate() {
        let p = out.as_mut_ptr().wrapping_add(i0 + 8 * v);
        if v + 1 < V || last == 0xff {
            unsafe { _mm512_storeu_pd(p, *a) };
        } else {
            unsafe { _mm512_mask_storeu_pd(p, last, *a) };
        }
    }
}

/// The lanes of a vector that hold `rows` (2 to 4) values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn row_mask(rows: usize) -> std::arch::x86_64::__m256i {
    let lane = |i: usize| if i < rows { -1i64 } else { 0 };
    std::arch::x86_64::_mm256_setr_epi64x(lane(0), lane(1), lane(2), lane(3))
}

/// [`affine`] of `steps` inputs through the same W and Q: `out` (steps x
/// rows), `x` (steps x x.len() / steps) and `r` (steps x r.len() / steps)
/// row-major, every step's rows exactly as [`affine`] gives them.
///
/// With `isa` AVX2, two to four rows and [`STEPS`] steps, the steps' sums
/// run side by side: each output's additions form one chain whose order the
/// bits fix (2 N additions for an N-wide level below, each waiting on the
/// last), and [`STEPS`] of them interleaved keep the adders busy where one
/// leaves them waiting. Otherwise one step after another.
#[inline(always)]
pub(crate) fn affine_steps(
    isa: Isa,
    out: &mut [f64],
    steps: usize,
    init: Option<&[f64]>,
    w: &[f64],
    x: &[f64],
    q: Option<(&[f64], &[f64])>,
) {
    if steps == 0 {
        return;
    }
    let (rows, cols) = (out.len() / steps, x.len() / steps);
    let r_cols = q.map_or(0, |(_, r)| r.len() / steps);
    #[cfg(target_arch = "x86_64")]
    if isa.avx2()
        && steps == STEPS
        && (2..=4).contains(&rows)
        && out.len() == steps * rows
        && x.len() == steps * cols
        && w.len() >= rows * cols
        && init.is_none_or(|b| b.len() >= rows)
        && q.is_none_or(|(q, r)| r.len() == steps * r_cols && q.len() >= rows * r_cols)
    {
        // SAFETY: AVX2 was detected (`isa.avx2()`); lengths checked above.
        return unsafe { affine_small_avx2::<STEPS>(out, init, w, x, q) };
    }
    let outs = out.chunks_exact_mut(rows.max(1));
    let xs = x.chunks_exact(cols.max(1));
    for (s, (o, xk)) in outs.zip(xs).enumerate() {
        let qk = q.and_then(|(q, r)| Some((q, r.get(s * r_cols..(s + 1) * r_cols)?)));
        affine(isa, o, init, w, xk, qk);
    }
}

/// Steps whose sums [`affine_steps`] interleaves.
pub(crate) const STEPS: usize = 4;

/// [`affine`] for 2 to 4 rows of `S` steps ([`affine_steps`]): each step's
/// rows in one vector, each lane summed in the order of
/// [`linalg::gemv_add`], the steps' vectors side by side. The caller checks
/// that `out` holds S rows-value steps, `x` and `r` S equal steps, `init`
/// `rows` values and W, Q `rows` per column of a step of x, r.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn affine_small_avx2<const S: usize>(
    out: &mut [f64],
    init: Option<&[f64]>,
    w: &[f64],
    x: &[f64],
    q: Option<(&[f64], &[f64])>,
) {
    use std::arch::x86_64::{
        __m256d, _mm256_add_pd, _mm256_maskload_pd, _mm256_mul_pd, _mm256_set1_pd,
        _mm256_setzero_pd, _mm256_storeu_pd,
    };
    let rows = out.len() / S;
    let mask = row_mask(rows);
    // SAFETY (all loads and stores): masked to `rows` lanes, within `out`,
    // `init` and the first rows * cols (rows * r_cols) values of W (Q);
    // step s of x (r) is x[s cols..(s + 1) cols], as the caller checked.
    let start = match init {
        Some(b) => unsafe { _mm256_maskload_pd(b.as_ptr(), mask) },
        None => _mm256_setzero_pd(),
    };
    let mut acc: [__m256d; S] = [start; S];
    let mut add = |m: &[f64], v: &[f64]| {
        let cols = v.len() / S;
        for j in 0..cols {
            let col = unsafe { _mm256_maskload_pd(m.as_ptr().add(j * rows), mask) };
            for (s, a) in acc.iter_mut().enumerate() {
                let vj = unsafe { *v.get_unchecked(s * cols + j) };
                *a = _mm256_add_pd(*a, _mm256_mul_pd(col, _mm256_set1_pd(vj)));
            }
        }
    };
    add(w, x);
    if let Some((q, r)) = q {
        add(q, r);
    }
    // a plain store and a copy: a masked store would not forward to the
    // loads that read `out` next
    for (o, a) in out.chunks_exact_mut(rows).zip(&acc) {
        let mut lanes = [0.0f64; 4];
        // SAFETY: `lanes` holds four f64.
        unsafe { _mm256_storeu_pd(lanes.as_mut_ptr(), *a) };
        linalg::copy(o, &lanes);
    }
}

/// `out_a` = W_a x_a and `out_b` = W_b x_b ([`affine`] without `init` or
/// Q), bit for bit. Two to four rows each, the same shapes and `isa` AVX2:
/// the two products side by side, each row's additions a chain whose order
/// the bits fix, so that two chains keep the adders busy where one leaves
/// them waiting (the power iterations of an output layer's W and Q).
/// Otherwise one after the other.
#[inline(always)]
pub(crate) fn affine_pair(
    isa: Isa,
    (out_a, w_a, x_a): (&mut [f64], &[f64], &[f64]),
    (out_b, w_b, x_b): (&mut [f64], &[f64], &[f64]),
) {
    let rows = out_a.len();
    #[cfg(target_arch = "x86_64")]
    if isa.avx2()
        && (2..=4).contains(&rows)
        && out_b.len() == rows
        && x_b.len() == x_a.len()
        && w_a.len() >= rows * x_a.len()
        && w_b.len() >= rows * x_b.len()
    {
        // SAFETY: AVX2 was detected (`isa.avx2()`); lengths checked above.
        return unsafe { affine_pair_avx2(out_a, w_a, x_a, out_b, w_b, x_b) };
    }
    affine(isa, out_a, None, w_a, x_a, None);
    affine(isa, out_b, None, w_b, x_b, None);
}

/// [`affine_pair`] in AVX2: each product's rows in one vector, summed over
/// the columns in order as [`linalg::gemv_add`]. The caller checks the
/// lengths.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn affine_pair_avx2(
    out_a: &mut [f64],
    w_a: &[f64],
    x_a: &[f64],
    out_b: &mut [f64],
    w_b: &[f64],
    x_b: &[f64],
) {
    use std::arch::x86_64::{
        _mm256_add_pd, _mm256_maskload_pd, _mm256_mul_pd, _mm256_set1_pd, _mm256_setzero_pd,
        _mm256_storeu_pd,
    };
    let rows = out_a.len();
    let mask = row_mask(rows);
    let (mut acc_a, mut acc_b) = (_mm256_setzero_pd(), _mm256_setzero_pd());
    for (j, (&xa, &xb)) in x_a.iter().zip(x_b).enumerate() {
        // SAFETY: masked to `rows` lanes of column j, within the first
        // rows * cols values of W_a and W_b (the caller's check).
        unsafe {
            let ca = _mm256_maskload_pd(w_a.as_ptr().add(j * rows), mask);
            let cb = _mm256_maskload_pd(w_b.as_ptr().add(j * rows), mask);
            acc_a = _mm256_add_pd(acc_a, _mm256_mul_pd(ca, _mm256_set1_pd(xa)));
            acc_b = _mm256_add_pd(acc_b, _mm256_mul_pd(cb, _mm256_set1_pd(xb)));
        }
    }
    for (o, a) in [(out_a, acc_a), (out_b, acc_b)] {
        let mut lanes = [0.0f64; 4];
        // SAFETY: `lanes` holds four f64.
        unsafe { _mm256_storeu_pd(lanes.as_mut_ptr(), a) };
        linalg::copy(o, &lanes);
    }
}

/// A matrix of [`affine_rescaled`]: its values, column-major, and the factor
/// they are multiplied by in place before the product (None: left as they
/// are).
pub(crate) type Rescaled<'a> = (&'a mut [f64], Option<f64>);

/// W *= c_W and Q *= c_Q in place (each when its factor is set), then out =
/// init + W x (+ Q r) of the scaled values: [`linalg::scale`] of each
/// followed by [`affine`], bit for bit, in one pass over W and Q (a
/// projection's rescaling left to the training step that reads the weights
/// next).
///
/// Without a factor set, [`affine`] itself. With `isa` AVX2: rows past
/// four in register blocks as [`affine`]'s, each value scaled, stored and
/// multiplied while in a register; two to four rows (one chain of additions
/// per row) with the columns scaled in a register or read back scaled, and
/// each matrix's scaled values stored during the other's chain. Otherwise
/// (portable, and AVX-512, which training does not run in) the scaling and
/// then [`affine`].
#[inline(always)]
pub(crate) fn affine_rescaled(
    isa: Isa,
    out: &mut [f64],
    init: Option<&[f64]>,
    (w, cw): Rescaled<'_>,
    x: &[f64],
    q: Option<(Rescaled<'_>, &[f64])>,
) {
    if cw.is_none() && q.as_ref().is_none_or(|((_, cq), _)| cq.is_none()) {
        // nothing to scale: the product alone
        return affine(isa, out, init, w, x, q.map(|((q, _), r)| (&*q, r)));
    }
    let rows = out.len();
    let fits = w.len() >= rows * x.len()
        && init.is_none_or(|b| b.len() >= rows)
        && q.as_ref()
            .is_none_or(|((q, _), r)| q.len() >= rows * r.len());
    #[cfg(target_arch = "x86_64")]
    if isa.avx2() && (2..=4).contains(&rows) && fits {
        // SAFETY: AVX2 was detected (`isa.avx2()`); lengths checked above.
        return unsafe { affine_small_rescaled_avx2(out, init, (w, cw), x, q) };
    }
    #[cfg(target_arch = "x86_64")]
    if isa.avx2() && rows > 4 && fits {
        // SAFETY: AVX2 was detected (`isa.avx2()`); lengths checked above.
        return unsafe { affine_rescaled_avx2(out, init, (w, cw), x, q) };
    }
    if let Some(c) = cw {
        linalg::scale(w, c);
    }
    let q = q.map(|((q, cq), r)| {
        if let Some(c) = cq {
            linalg::scale(q, c);
        }
        (&*q, r)
    });
    affine(isa, out, init, w, x, q)
}

/// [`affine_rescaled`] for more than four rows in AVX2: blocks of up to
/// eight vectors of four rows, their sums in registers across the columns
/// of W and then of Q, each column's vector scaled, stored and multiplied
/// while in a register; the rows past the last multiple of four one at a
/// time. The caller checks the lengths of [`affine_rescaled`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn affine_rescaled_avx2(
    out: &mut [f64],
    init: Option<&[f64]>,
    (w, cw): Rescaled<'_>,
    x: &[f64],
    mut q: Option<(Rescaled<'_>, &[f64])>,
) {
    let rows = out.len();
    let mut i0 = 0;
    while i0 + 4 <= rows {
        let v = ((rows - i0) / 4).min(8);
        macro_rules! block {
            ($($b:literal)*) => {
                match v {
                    // SAFETY: rows i0 .. i0 + 4 v <= rows of every column.
                    $($b => unsafe {
                        rescaled_block::<$b>(out, init, (&mut *w, cw), x, q.as_mut(), i0)
                    },)*
                    _ => return,
                }
            };
        }
        block!(1 2 3 4 5 6 7 8);
        i0 += 4 * v;
    }
    for i in i0..rows {
        let mut acc = init.and_then(|b| b.get(i)).copied().unwrap_or(0.0);
        let mut add = |(m, c): (&mut [f64], Option<f64>), v: &[f64]| {
            for (j, &vj) in v.iter().enumerate() {
                if let Some(wij) = m.get_mut(j * rows + i) {
                    if let Some(c) = c {
                        *wij *= c;
                    }
                    acc += *wij * vj;
                }
            }
        };
        add((&mut *w, cw), x);
        if let Some(((q, cq), r)) = q.as_mut() {
            add((&mut **q, *cq), r);
        }
        if let Some(o) = out.get_mut(i) {
            *o = acc;
        }
    }
}

/// Rows i0 .. i0 + 4 V of [`affine_rescaled_avx2`]. The caller checks that
/// they are rows of every column of W and Q and of `out` and `init`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn rescaled_block<const V: usize>(
    out: &mut [f64],
    init: Option<&[f64]>,
    w: Rescaled<'_>,
    x: &[f64],
    q: Option<&mut (Rescaled<'_>, &[f64])>,
    i0: usize,
) {
    use std::arch::x86_64::{__m256d, _mm256_loadu_pd, _mm256_setzero_pd, _mm256_storeu_pd};
    let rows = out.len();
    let mut acc: [__m256d; V] = [_mm256_setzero_pd(); V];
    if let Some(b) = init {
        for (k, a) in acc.iter_mut().enumerate() {
            // SAFETY: rows i0 + 4 k .. i0 + 4 k + 4 of `init` (the caller's check).
            *a = unsafe { _mm256_loadu_pd(b.as_ptr().add(i0 + 4 * k)) };
        }
    }
    // SAFETY: rows i0 .. i0 + 4 V of every column (the caller's check).
    unsafe {
        rescaled_columns(&mut acc, w, rows, i0, x);
        if let Some(((q, cq), r)) = q {
            rescaled_columns(&mut acc, (&mut **q, *cq), rows, i0, r);
        }
    }
    for (k, a) in acc.iter().enumerate() {
        // SAFETY: rows i0 + 4 k .. + 4 of `out` (the caller's check).
        unsafe { _mm256_storeu_pd(out.as_mut_ptr().add(i0 + 4 * k), *a) };
    }
}

/// acc += sum over the columns j of (M[., j] *= c) v_j for rows i0 .. i0 +
/// 4 V of M (rows x v.len(), column-major), in column order ([`rescaled_block`]).
/// The caller checks that those rows are in every column.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn rescaled_columns<const V: usize>(
    acc: &mut [std::arch::x86_64::__m256d; V],
    (m, c): Rescaled<'_>,
    rows: usize,
    i0: usize,
    v: &[f64],
) {
    use std::arch::x86_64::{
        _mm256_add_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_set1_pd, _mm256_storeu_pd,
    };
    let p = m.as_mut_ptr();
    let mut a = *acc;
    match c {
        Some(c) => {
            let cv = _mm256_set1_pd(c);
            for (j, &vj) in v.iter().enumerate() {
                let vj = _mm256_set1_pd(vj);
                for (k, a) in a.iter_mut().enumerate() {
                    // SAFETY: rows i0 + 4 k .. + 4 of column j (the caller's check).
                    unsafe {
                        let e = p.add(j * rows + i0 + 4 * k);
                        let wv = _mm256_mul_pd(_mm256_loadu_pd(e), cv);
                        _mm256_storeu_pd(e, wv);
                        *a = _mm256_add_pd(*a, _mm256_mul_pd(wv, vj));
                    }
                }
            }
        }
        None => {
            for (j, &vj) in v.iter().enumerate() {
                let vj = _mm256_set1_pd(vj);
                for (k, a) in a.iter_mut().enumerate() {
                    // SAFETY: as above.
                    unsafe {
                        let wv = _mm256_loadu_pd(p.add(j * rows + i0 + 4 * k));
                        *a = _mm256_add_pd(*a, _mm256_mul_pd(wv, vj));
                    }
                }
            }
        }
    }
    *acc = a;
}

/// [`affine_rescaled`] for 2 to 4 rows in AVX2: [`affine_small_avx2`] of
/// one step, each sum one chain of additions that leaves the other units
/// idle, so the scaling is done in its gaps: W's columns are scaled in a
/// register for the chain over W while Q's scaled values are stored, four
/// columns at a time, and then W's are stored during the chain over Q,
/// which reads Q's from memory. The caller checks that `init` has `rows`
/// values and W, Q `rows` per column of x, r.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn affine_small_rescaled_avx2(
    out: &mut [f64],
    init: Option<&[f64]>,
    (w, cw): Rescaled<'_>,
    x: &[f64],
    q: Option<(Rescaled<'_>, &[f64])>,
) {
    use std::arch::x86_64::{_mm256_maskload_pd, _mm256_setzero_pd, _mm256_storeu_pd};
    let rows = out.len();
    let mask = row_mask(rows);
    // SAFETY: masked to `rows` lanes of `init` (the caller's check).
    let mut acc = match init {
        Some(b) => unsafe { _mm256_maskload_pd(b.as_ptr(), mask) },
        None => _mm256_setzero_pd(),
    };
    // SAFETY (both): W and Q hold `rows` values per column of x and r (the
    // caller's check).
    match q {
        Some(((q, cq), r)) => unsafe {
            acc = small_columns(acc, (w, cw), rows, x, (q, cq));
            acc = small_columns(acc, (q, None), rows, r, (w, cw));
        },
        None => unsafe {
            acc = small_columns(acc, (w, cw), rows, x, (&mut [], None));
            if let Some(c) = cw {
                linalg::scale(w, c);
            }
        },
    }
    let mut lanes = [0.0f64; 4];
    // SAFETY: `lanes` holds four f64.
    unsafe { _mm256_storeu_pd(lanes.as_mut_ptr(), acc) };
    linalg::copy(out, &lanes);
}

/// acc + sum over the columns j of (c M[., j]) v_j (c = 1: M as it is), M
/// (rows, 2 to 4, x v.len()) column-major, each column one vector, M only
/// read; meanwhile `other` *= its factor, 4 `rows` values for each four
/// columns of M (then the rest). The caller checks that M has `rows`
/// values per column of v.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn small_columns(
    mut acc: std::arch::x86_64::__m256d,
    (m, c): (&[f64], Option<f64>),
    rows: usize,
    v: &[f64],
    (other, co): Rescaled<'_>,
) -> std::arch::x86_64::__m256d {
    use std::arch::x86_64::{
        _mm256_add_pd, _mm256_loadu_pd, _mm256_maskload_pd, _mm256_mul_pd, _mm256_set1_pd,
        _mm256_storeu_pd,
    };
    let mask = row_mask(rows);
    let p = m.as_ptr();
    let cv = c.map(|c| _mm256_set1_pd(c));
    let ov = co.map(|c| _mm256_set1_pd(c));
    let o = other.as_mut_ptr();
    let mut scaled = 0;
    let col = |j: usize| {
        // SAFETY: masked to the `rows` values of column j (the caller's check).
        let col = unsafe { _mm256_maskload_pd(p.add(j * rows), mask) };
        match cv {
            Some(cv) => _mm256_mul_pd(col, cv),
            None => col,
        }
    };
    let mut j = 0;
    while j + 4 <= v.len() {
        if let Some(ov) = ov {
            if scaled + 4 * rows <= other.len() {
                for k in 0..rows {
                    // SAFETY: values scaled + 4 k .. + 4 < other.len().
                    unsafe {
                        let e = o.add(scaled + 4 * k);
                        _mm256_storeu_pd(e, _mm256_mul_pd(_mm256_loadu_pd(e), ov));
                    }
                }
                scaled += 4 * rows;
            }
        }
        for t in 0..4 {
            // SAFETY: j + t < v.len().
            let vj = _mm256_set1_pd(unsafe { *v.get_unchecked(j + t) });
            acc = _mm256_add_pd(acc, _mm256_mul_pd(col(j + t), vj));
        }
        j += 4;
    }
    for (j, &vj) in v.iter().enumerate().skip(j) {
        acc = _mm256_add_pd(acc, _mm256_mul_pd(col(j), _mm256_set1_pd(vj)));
    }
    if let (Some(c), Some(rest)) = (co, other.get_mut(scaled..)) {
        linalg::scale(rest, c);
    }
    acc
}

/// y = W^T x, with W (rows x cols) column-major, y (cols), x (rows): the
/// results of [`linalg::gemv_t`] bit for bit. With `isa` AVX2: for more
/// than four rows, up to twelve columns at a time, each column's four
/// partial sums in one vector as [`linalg::dot`] keeps them (x loaded once
/// for all of them); for three rows (an output layer, three contiguous
/// values a column), four columns at a time, their products spread to one
/// vector per row by blends and permutes and summed in row order.
#[inline(always)]
pub(crate) fn gemv_t(isa: Isa, y: &mut [f64], w: &[f64], x: &[f64]) {
    #[cfg(target_arch = "x86_64")]
    if isa.avx2() && x.len() > 4 {
        // SAFETY: `isa.avx2()` only when the CPU runs AVX2.
        return unsafe { gemv_t_avx2(y, w, x) };
    }
    #[cfg(target_arch = "x86_64")]
    if isa.avx2() {
        if let Ok(x3) = <&[f64; 3]>::try_from(x) {
            // SAFETY: as above.
            return unsafe { gemv_t3_avx2(y, w, x3) };
        }
    }
    let _ = isa;
    linalg::gemv_t(y, w, x)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn gemv_t_avx2(y: &mut [f64], w: &[f64], x: &[f64]) {
    let rows = x.len();
    if rows == 0 {
        return linalg::gemv_t(y, w, x);
    }
    let cols = y.len().min(w.len() / rows);
    let mut j = 0;
    while j < cols {
        let left = cols - j;
        macro_rules! block {
            ($($b:literal)*) => {
                match left.min(12) {
                    // SAFETY: columns j .. j + B <= cols of W and y.
                    $($b => unsafe { gemv_t_block::<$b>(y, w, x, j) },)*
                    _ => return,
                }
            };
        }
        block!(1 2 3 4 5 6 7 8 9 10 11 12);
        j += left.min(12);
    }
}

/// Columns j .. j + B of [`gemv_t_avx2`]: B vectors of four partial sums
/// over the rows in chunks of four, then each column's
/// (s0 + s1) + (s2 + s3) + tail, as [`linalg::dot`]. The caller checks
/// that j + B <= y.len() and (j + B) x.len() <= w.len().
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn gemv_t_block<const B: usize>(y: &mut [f64], w: &[f64], x: &[f64], j: usize) {
    use std::arch::x86_64::{
        __m256d, _mm256_add_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_setzero_pd, _mm256_storeu_pd,
    };
    let rows = x.len();
    let chunks = rows / 4;
    let mut acc: [__m256d; B] = [_mm256_setzero_pd(); B];
    for i in 0..chunks {
        // SAFETY: 4 i + 3 < rows = x.len(), and column j + c < j + B spans
        // (j + c) rows .. (j + c + 1) rows <= w.len() (the caller's check).
        unsafe {
            let xv = _mm256_loadu_pd(x.as_ptr().add(4 * i));
            for (c, a) in acc.iter_mut().enumerate() {
                let wv = _mm256_loadu_pd(w.as_ptr().add((j + c) * rows + 4 * i));
                *a = _mm256_add_pd(*a, _mm256_mul_pd(wv, xv));
            }
        }
    }
    for (c, a) in acc.iter().enumerate() {
        let mut l = [0.0f64; 4];
        // SAFETY: `l` holds four f64.
        unsafe { _mm256_storeu_pd(l.as_mut_ptr(), *a) };
        let col = w.get((j + c) * rows..(j + c + 1) * rows).unwrap_or(&[]);
        let mut tail = 0.0;
        for (wi, xi) in col.iter().zip(x).skip(4 * chunks) {
            tail += wi * xi;
        }
        if let Some(yj) = y.get_mut(j + c) {
            *yj = (l[0] + l[1]) + (l[2] + l[3]) + tail;
        }
    }
}

/// A three-row column-major matrix's twelve values of four columns in three
/// vectors hold the rows 0 1 2 0 | 1 2 0 1 | 2 0 1 2: `v` (one value per
/// row) laid out the same way.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn by_row3(v: &[f64; 3]) -> [std::arch::x86_64::__m256d; 3] {
    use std::arch::x86_64::_mm256_setr_pd;
    let [v0, v1, v2] = *v;
    [
        _mm256_setr_pd(v0, v1, v2, v0),
        _mm256_setr_pd(v1, v2, v0, v1),
        _mm256_setr_pd(v2, v0, v1, v2),
    ]
}

/// [`gemv_t`] of a three-row W: y_j = 0 + (((0 + w0j x0) + w1j x1) + w2j x2)
/// as [`linalg::gemv_t`]'s few-row loop, four columns (twelve contiguous
/// values) at a time, the columns left over through that loop.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn gemv_t3_avx2(y: &mut [f64], w: &[f64], x: &[f64; 3]) {
    use std::arch::x86_64::{
        _mm256_add_pd, _mm256_blend_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_permute4x64_pd,
        _mm256_setzero_pd, _mm256_storeu_pd,
    };
    let cols = y.len().min(w.len() / 3);
    let xv = by_row3(x);
    let zero = _mm256_setzero_pd();
    let mut j = 0;
    while j + 4 <= cols {
        // SAFETY: values 3 j .. 3 j + 12 of w (j + 4 <= cols <= w.len() / 3)
        // and y[j .. j + 4] (cols <= y.len()).
        unsafe {
            let p = w.as_ptr().add(3 * j);
            // products of columns a b c d by row r: a0 a1 a2 b0 | b1 b2 c0 c1 | c2 d0 d1 d2
            let v0 = _mm256_mul_pd(_mm256_loadu_pd(p), xv[0]);
            let v1 = _mm256_mul_pd(_mm256_loadu_pd(p.add(4)), xv[1]);
            let v2 = _mm256_mul_pd(_mm256_loadu_pd(p.add(8)), xv[2]);
            // row 0: a0 d0 c0 b0 -> a0 b0 c0 d0
            let r0 = _mm256_blend_pd::<0b0010>(_mm256_blend_pd::<0b0100>(v0, v1), v2);
            let r0 = _mm256_permute4x64_pd::<0b01_10_11_00>(r0);
            // row 1: b1 a1 d1 c1 -> a1 b1 c1 d1
            let r1 = _mm256_blend_pd::<0b0100>(_mm256_blend_pd::<0b1001>(v0, v1), v2);
            let r1 = _mm256_permute4x64_pd::<0b10_11_00_01>(r1);
            // row 2: c2 b2 a2 d2 -> a2 b2 c2 d2
            let r2 = _mm256_blend_pd::<0b1001>(_mm256_blend_pd::<0b0010>(v0, v1), v2);
            let r2 = _mm256_permute4x64_pd::<0b11_00_01_10>(r2);
            let s = _mm256_add_pd(_mm256_add_pd(_mm256_add_pd(zero, r0), r1), r2);
            _mm256_storeu_pd(y.as_mut_ptr().add(j), _mm256_add_pd(zero, s));
        }
        j += 4;
    }
    if let (Some(y), Some(w)) = (y.get_mut(j..cols), w.get(3 * j..3 * cols)) {
        linalg::gemv_t(y, w, x);
    }
}

/// W += alpha d x^T ([`linalg::ger`]), or with `ASSIGN` W = alpha d x^T
/// ([`linalg::outer`]), bit for bit. With `isa` AVX2 a three-row W (an
/// output layer), which is contiguous three values a column, runs four
/// columns (twelve values, three vectors) at a time: alpha x_j for four
/// columns in one vector, spread to the rows by permutes; the columns left
/// over go through the linalg code.
#[inline(always)]
pub(crate) fn ger<const ASSIGN: bool>(isa: Isa, w: &mut [f64], alpha: f64, d: &[f64], x: &[f64]) {
    #[cfg(target_arch = "x86_64")]
    if isa.avx2() {
        if let Ok(d3) = <&[f64; 3]>::try_from(d) {
            // SAFETY: `isa.avx2()` only when the CPU runs AVX2.
            return unsafe { ger3_avx2::<ASSIGN>(w, alpha, d3, x) };
        }
    }
    let _ = isa;
    if ASSIGN {
        linalg::outer(w, alpha, d, x)
    } else {
        linalg::ger(w, alpha, d, x)
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn ger3_avx2<const ASSIGN: bool>(w: &mut [f64], alpha: f64, d: &[f64; 3], x: &[f64]) {
    use std::arch::x86_64::{
        _mm256_add_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_permute4x64_pd, _mm256_set1_pd,
        _mm256_setzero_pd, _mm256_storeu_pd,
    };
    let cols = x.len().min(w.len() / 3);
    let dv = by_row3(d);
    let av = _mm256_set1_pd(alpha);
    let mut j = 0;
    while j + 4 <= cols {
        // SAFETY: columns j .. j + 4 of x, and values 3 j .. 3 j + 12 of w
        // (j + 4 <= cols <= w.len() / 3).
        unsafe {
            // alpha x_j (as the scalar code: the product, then by each d_i)
            let s = _mm256_mul_pd(av, _mm256_loadu_pd(x.as_ptr().add(j)));
            // s0 s0 s0 s1 | s1 s1 s2 s2 | s2 s3 s3 s3
            let sv = [
                _mm256_permute4x64_pd::<0x40>(s),
                _mm256_permute4x64_pd::<0xA5>(s),
                _mm256_permute4x64_pd::<0xFE>(s),
            ];
            for (k, (sk, dk)) in sv.iter().zip(&dv).enumerate() {
                let p = w.as_mut_ptr().add(3 * j + 4 * k);
                let base = if ASSIGN {
                    _mm256_setzero_pd()
                } else {
                    _mm256_loadu_pd(p)
                };
                _mm256_storeu_pd(p, _mm256_add_pd(base, _mm256_mul_pd(*sk, *dk)));
            }
        }
        j += 4;
    }
    if let (Some(w), Some(x)) = (w.get_mut(3 * j..3 * cols), x.get(j..cols)) {
        if ASSIGN {
            linalg::outer(w, alpha, d, x);
        } else {
            linalg::ger(w, alpha, d, x);
        }
    }
}

/// W += alpha d x^T and then y = W^T u: [`ger`] followed by [`gemv_t`] of
/// the updated W, bit for bit, in one pass over W (an SGD step and the
/// first quarter of the power iteration that follows it). W is rows x
/// cols column-major with rows = d.len() = u.len() and cols = x.len() =
/// y.len().
///
/// With `isa` AVX2 and more than four rows, four columns at a time: each
/// chunk of four rows is updated, stored and multiplied by u while in a
/// register, its products summed into the column's four partial sums as
/// [`linalg::dot`] keeps them. Other shapes run the two kernels one after
/// the other.
#[inline(always)]
pub(crate) fn ger_gemv_t(
    isa: Isa,
    w: &mut [f64],
    alpha: f64,
    (d, x): (&[f64], &[f64]),
    (y, u): (&mut [f64], &[f64]),
) {
    #[cfg(target_arch = "x86_64")]
    if isa.avx2()
        && d.len() > 4
        && u.len() == d.len()
        && y.len() == x.len()
        && w.len() == d.len() * x.len()
    {
        // SAFETY: AVX2 was detected (`isa.avx2()`); lengths checked above.
        return unsafe { ger_gemv_t_avx2(w, alpha, d, x, y, u) };
    }
    ger::<false>(isa, w, alpha, d, x);
    gemv_t(isa, y, w, u);
}

/// [`ger_gemv_t`] in AVX2, blocks of up to four columns. The caller checks
/// the lengths (rows = d.len() = u.len() > 4, w.len() = rows x.len(),
/// y.len() = x.len()).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn ger_gemv_t_avx2(w: &mut [f64], alpha: f64, d: &[f64], x: &[f64], y: &mut [f64], u: &[f64]) {
    let cols = x.len();
    let mut j = 0;
    while j < cols {
        let b = (cols - j).min(4);
        // SAFETY: columns j .. j + b <= cols of W, x and y.
        match b {
            4 => unsafe { ger_gemv_t_block::<4>(w, alpha, d, x, y, u, j) },
            3 => unsafe { ger_gemv_t_block::<3>(w, alpha, d, x, y, u, j) },
            2 => unsafe { ger_gemv_t_block::<2>(w, alpha, d, x, y, u, j) },
            _ => unsafe { ger_gemv_t_block::<1>(w, alpha, d, x, y, u, j) },
        }
        j += b;
    }
}

/// Columns j .. j + B of [`ger_gemv_t_avx2`]: w_ij += (alpha x_j) d_i as
/// [`linalg::ger`], then y_j = (s0 + s1) + (s2 + s3) + tail of the updated
/// column times u as [`linalg::dot`]. The caller checks that j + B <=
/// x.len() = y.len() and the lengths of [`ger_gemv_t_avx2`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn ger_gemv_t_block<const B: usize>(
    w: &mut [f64],
    alpha: f64,
    d: &[f64],
    x: &[f64],
    y: &mut [f64],
    u: &[f64],
    j: usize,
) {
    use std::arch::x86_64::{
        __m256d, _mm256_add_pd, _mm256_loadu_pd, _mm256_mul_pd, _mm256_set1_pd, _mm256_setzero_pd,
        _mm256_storeu_pd,
    };
    let rows = d.len();
    let chunks = rows / 4;
    let mut s = [0.0f64; B];
    for (c, sc) in s.iter_mut().enumerate() {
        *sc = alpha * x.get(j + c).copied().unwrap_or(0.0);
    }
    let sv: [__m256d; B] = s.map(|sc| _mm256_set1_pd(sc));
    let mut acc: [__m256d; B] = [_mm256_setzero_pd(); B];
    let p = w.as_mut_ptr();
    for i in 0..chunks {
        // SAFETY: 4 i + 3 < rows = d.len() = u.len(), and column j + c < j +
        // B spans (j + c) rows .. (j + c + 1) rows <= w.len() (the caller's
        // check).
        unsafe {
            let dv = _mm256_loadu_pd(d.as_ptr().add(4 * i));
            let uv = _mm256_loadu_pd(u.as_ptr().add(4 * i));
            for c in 0..B {
                let q = p.add((j + c) * rows + 4 * i);
                let wn = _mm256_add_pd(_mm256_loadu_pd(q), _mm256_mul_pd(sv[c], dv));
                _mm256_storeu_pd(q, wn);
                acc[c] = _mm256_add_pd(acc[c], _mm256_mul_pd(wn, uv));
            }
        }
    }
    for (c, (a, &sc)) in acc.iter().zip(&s).enumerate() {
        let mut l = [0.0f64; 4];
        // SAFETY: `l` holds four f64.
        unsafe { _mm256_storeu_pd(l.as_mut_ptr(), *a) };
        let col = w
            .get_mut((j + c) * rows..(j + c + 1) * rows)
            .unwrap_or(&mut []);
        let mut tail = 0.0;
        for ((wi, &di), &ui) in col.iter_mut().zip(d).zip(u).skip(4 * chunks) {
            *wi += sc * di;
            tail += *wi * ui;
        }
        if let Some(yj) = y.get_mut(j + c) {
            *yj = (l[0] + l[1]) + (l[2] + l[3]) + tail;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn kernels_match_linalg_bit_for_bit() {
        let mut rng = crate::rng::Rng::new(11);
        for &(r, c) in &[
            (100, 11),
            (3, 100),
            (1, 1),
            (7, 5),
            (37, 9),
            (9, 37),
            (64, 3),
            (33, 2),
            (5, 0),
            (0, 4),
            (4, 17),
            (3, 1),
            (3, 4),
            (3, 7),
            (3, 13),
            (12, 25),
            (8, 30),
        ] {
            let w: Vec<f64> = (0..r * c).map(|_| rng.normal()).collect();
            let q: Vec<f64> = (0..r * c).map(|_| rng.normal()).collect();
            let x: Vec<f64> = (0..c).map(|_| rng.normal()).collect();
            let m: Vec<f64> = (0..c).map(|_| rng.normal()).collect();
            let b: Vec<f64> = (0..r).map(|_| rng.normal()).collect();
            let u: Vec<f64> = (0..r).map(|_| rng.normal() * 1e-3).collect();
            for isa in Isa::available() {
                let mut want = vec![0.0; c];
                linalg::gemv_t(&mut want, &w, &u);
                let mut got = vec![f64::NAN; c];
                gemv_t(isa, &mut got, &w, &u);
                assert_eq!(bits(&got), bits(&want), "gemv_t {r}x{c} {isa:?}");
                let mut want = b.clone();
                linalg::gemv_add(&mut want, &w, &x);
                linalg::gemv_add(&mut want, &q, &m);
                let mut got = vec![f64::NAN; r];
                with_isa!(isa, affine(isa, &mut got, Some(&b), &w, &x, Some((&q, &m))));
                assert_eq!(bits(&got), bits(&want), "affine {r}x{c} {isa:?}");
                let mut want = vec![0.0; r];
                linalg::gemv_add(&mut want, &w, &x);
                with_isa!(isa, affine(isa, &mut got, None, &w, &x, None));
                assert_eq!(bits(&got), bits(&want), "gemv {r}x{c} {isa:?}");
                let mut want_b = vec![0.0; r];
                linalg::gemv_add(&mut want_b, &q, &m);
                let mut got_b = vec![f64::NAN; r];
                got.fill(f64::NAN);
                with_isa!(
                    isa,
                    affine_pair(isa, (&mut got, &w, &x), (&mut got_b, &q, &m))
                );
                assert_eq!(bits(&got), bits(&want), "affine_pair a {r}x{c} {isa:?}");
                assert_eq!(bits(&got_b), bits(&want_b), "affine_pair b {r}x{c} {isa:?}");
            }
        }
    }

    #[test]
    fn affine_rescaled_is_the_scaling_then_affine_bit_for_bit() {
        // every block width and row tail of more than four rows, the one-
        // vector shapes of two to four rows with whole groups of four
        // columns and every tail, W and Q of different widths, each factor
        // set or not, with and without init and Q, in every ISA
        let mut rng = crate::rng::Rng::new(12);
        let factors = [None, Some(0.7316), Some(1.0 + 1e-15)];
        for &(r, c, cr) in &[
            (100, 11, 11),
            (3, 100, 100),
            (3, 7, 5),
            (2, 9, 4),
            (4, 13, 13),
            (1, 6, 6),
            (5, 3, 3),
            (37, 9, 2),
            (64, 4, 4),
            (43, 1, 1),
            (3, 0, 3),
        ] {
            let w0: Vec<f64> = (0..r * c).map(|_| rng.normal()).collect();
            let q0: Vec<f64> = (0..r * cr).map(|_| rng.normal()).collect();
            let x: Vec<f64> = (0..c).map(|_| rng.normal()).collect();
            let m: Vec<f64> = (0..cr).map(|_| rng.normal()).collect();
            let b: Vec<f64> = (0..r).map(|_| rng.normal()).collect();
            for isa in Isa::available() {
                for (cw, cq) in factors
                    .iter()
                    .flat_map(|&a| factors.iter().map(move |&b| (a, b)))
                {
                    for (init, with_q) in
                        [(Some(&b[..]), true), (None, true), (Some(&b[..]), false)]
                    {
                        let (mut w_want, mut q_want) = (w0.clone(), q0.clone());
                        if let Some(f) = cw {
                            linalg::scale(&mut w_want, f);
                        }
                        if let (Some(f), true) = (cq, with_q) {
                            linalg::scale(&mut q_want, f);
                        }
                        let mut want = vec![f64::NAN; r];
                        let qa = with_q.then_some((&q_want[..], &m[..]));
                        with_isa!(isa, affine(isa, &mut want, init, &w_want, &x, qa));
                        let (mut w, mut q) = (w0.clone(), q0.clone());
                        let mut got = vec![f64::NAN; r];
                        let qa = with_q.then_some(((&mut q[..], cq), &m[..]));
                        with_isa!(
                            isa,
                            affine_rescaled(isa, &mut got, init, (&mut w, cw), &x, qa)
                        );
                        let what = format!("{r}x{c}+{cr} {isa:?} {cw:?} {cq:?} {with_q}");
                        assert_eq!(bits(&got), bits(&want), "out {what}");
                        assert_eq!(bits(&w), bits(&w_want), "W {what}");
                        assert_eq!(bits(&q), bits(&q_want), "Q {what}");
                    }
                }
            }
        }
    }

    #[test]
    fn ger_matches_linalg_bit_for_bit() {
        // three rows through whole blocks of four columns and every tail,
        // other row counts through the portable code; zeros of both signs
        let mut rng = crate::rng::Rng::new(12);
        for &(r, c) in &[
            (3, 100),
            (3, 0),
            (3, 1),
            (3, 3),
            (3, 4),
            (3, 5),
            (3, 7),
            (2, 9),
            (4, 6),
            (100, 11),
        ] {
            let w0: Vec<f64> = (0..r * c)
                .map(|i| if i % 5 == 0 { -0.0 } else { rng.normal() })
                .collect();
            let mut d: Vec<f64> = (0..r).map(|_| rng.normal()).collect();
            let x: Vec<f64> = (0..c)
                .map(|i| if i % 3 == 1 { -0.0 } else { rng.normal() })
                .collect();
            if let Some(d0) = d.first_mut() {
                *d0 = 0.0;
            }
            for isa in Isa::available() {
                for alpha in [-1e-3, 1.0] {
                    let mut want = w0.clone();
                    linalg::ger(&mut want, alpha, &d, &x);
                    let mut got = w0.clone();
                    with_isa!(isa, ger::<false>(isa, &mut got, alpha, &d, &x));
                    assert_eq!(bits(&got), bits(&want), "ger {r}x{c} {isa:?}");
                    let mut want = vec![0.0; r * c];
                    linalg::ger(&mut want, alpha, &d, &x);
                    let mut got = vec![f64::NAN; r * c];
                    with_isa!(isa, ger::<true>(isa, &mut got, alpha, &d, &x));
                    assert_eq!(bits(&got), bits(&want), "outer {r}x{c} {isa:?}");
                }
            }
        }
    }

    #[test]
    fn ger_gemv_t_matches_the_two_kernels_bit_for_bit() {
        // every block width and row tail, the three-row and portable paths,
        // zeros of both signs
        let mut rng = crate::rng::Rng::new(13);
        for &(r, c) in &[
            (100, 11),
            (5, 1),
            (6, 2),
            (7, 3),
            (8, 4),
            (9, 5),
            (13, 9),
            (3, 100),
            (4, 6),
            (2, 3),
            (64, 0),
        ] {
            let w0: Vec<f64> = (0..r * c)
                .map(|i| if i % 7 == 0 { -0.0 } else { rng.normal() })
                .collect();
            let d: Vec<f64> = (0..r)
                .map(|i| if i == 1 { 0.0 } else { rng.normal() })
                .collect();
            let x: Vec<f64> = (0..c).map(|_| rng.normal()).collect();
            let u: Vec<f64> = (0..r).map(|_| rng.normal()).collect();
            for isa in Isa::available() {
                let mut want_w = w0.clone();
                let mut want_y = vec![f64::NAN; c];
                with_isa!(isa, ger::<false>(isa, &mut want_w, -1e-3, &d, &x));
                with_isa!(isa, gemv_t(isa, &mut want_y, &want_w, &u));
                let mut got_w = w0.clone();
                let mut got_y = vec![f64::NAN; c];
                with_isa!(
                    isa,
                    ger_gemv_t(isa, &mut got_w, -1e-3, (&d, &x), (&mut got_y, &u))
                );
                assert_eq!(bits(&got_w), bits(&want_w), "W {r}x{c} {isa:?}");
                assert_eq!(bits(&got_y), bits(&want_y), "y {r}x{c} {isa:?}");
            }
        }
    }

    #[test]
    fn signed_zeros_follow_linalg() {
        // 0.0 + (-0.0) = +0.0: the zero start of a product is kept
        let w = [-0.0; 40];
        let x = [1.0; 4];
        for isa in Isa::available() {
            for rows in [10, 3] {
                let mut got = vec![f64::NAN; rows];
                affine(isa, &mut got, None, &w[..rows * 4], &x, None);
                let mut want = vec![0.0; rows];
                linalg::gemv_add(&mut want, &w[..rows * 4], &x);
                assert_eq!(bits(&got), bits(&want));
                let b = vec![-0.0; rows];
                affine(isa, &mut got, Some(&b), &w[..rows * 4], &x, None);
                assert!(got.iter().all(|v| v.is_sign_negative()));
            }
            // W^T x of negative zeros: +0.0 as linalg gives it
            for rows in [3, 8] {
                let x = vec![1.0; rows];
                let mut got = vec![f64::NAN; 40 / rows];
                gemv_t(isa, &mut got, &w[..rows * (40 / rows)], &x);
                let mut want = vec![f64::NAN; 40 / rows];
                linalg::gemv_t(&mut want, &w[..rows * (40 / rows)], &x);
                assert_eq!(bits(&got), bits(&want), "gemv_t {rows} rows {isa:?}");
            }
        }
    }
}
