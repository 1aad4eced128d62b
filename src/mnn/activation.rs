//! The hidden-level activation: a vectorisable tanh.

use super::kernels::Isa;
#[cfg(target_arch = "x86_64")]
use crate::linalg::copy;

/// ln 2 split for Cody-Waite reduction: LN2_HI has 11 trailing zero bits so
/// n * LN2_HI is exact for |n| < 2^11.
const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
/// 1.5 * 2^52: adding it rounds to the nearest integer (ties to even) and
/// leaves that integer in the low mantissa bits.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

/// r + r^2/2! + ... + r^13/13! in Horner form: the coefficients of the
/// polynomial that [`tanh`] multiplies by r at the end, lowest first.
const TAYLOR: [f64; 13] = [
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
    let mut p = TAYLOR[12];
    for &c in TAYLOR[..12].iter().rev() {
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

/// x = tanh(x) elementwise ([`tanh`] of each value), in AVX-512 vectors
/// when `isa` is [`Isa::Avx512`] (the same operations on every value, so the
/// same bits).
#[inline(always)]
pub(crate) fn tanh_inplace(isa: Isa, x: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx512 {
        // SAFETY: `Isa::Avx512` is only chosen when the CPU runs AVX-512F.
        return unsafe { tanh_inplace_avx512(x) };
    }
    let _ = isa;
    for v in x {
        *v = tanh(*v);
    }
}

/// [`tanh`] of eight values: its operations, in its order, on each lane.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn tanh_avx512(x: std::arch::x86_64::__m512d) -> std::arch::x86_64::__m512d {
    use std::arch::x86_64::{
        _mm512_abs_pd, _mm512_add_epi64, _mm512_add_pd, _mm512_and_si512, _mm512_andnot_si512,
        _mm512_castpd_si512, _mm512_castsi512_pd, _mm512_cmp_pd_mask, _mm512_div_pd,
        _mm512_mask_blend_pd, _mm512_min_pd, _mm512_mul_pd, _mm512_or_si512, _mm512_set1_epi64,
        _mm512_set1_pd, _mm512_slli_epi64, _mm512_sub_epi64, _mm512_sub_pd, _CMP_UNORD_Q,
    };
    let c = _mm512_set1_pd;
    // min(|x|, 20): the second operand (20) where |x| is NaN, as f64::min
    let a = _mm512_min_pd(_mm512_abs_pd(x), c(20.0));
    let z = _mm512_mul_pd(c(2.0), a);
    let shifted = _mm512_add_pd(
        _mm512_mul_pd(z, c(std::f64::consts::LOG2_E)),
        c(ROUND_MAGIC),
    );
    let n = _mm512_sub_pd(shifted, c(ROUND_MAGIC));
    let n_bits = _mm512_sub_epi64(
        _mm512_castpd_si512(shifted),
        _mm512_set1_epi64(ROUND_MAGIC.to_bits() as i64),
    );
    let two_n = _mm512_castsi512_pd(_mm512_slli_epi64::<52>(_mm512_add_epi64(
        n_bits,
        _mm512_set1_epi64(1023),
    )));
    let r = _mm512_sub_pd(
        _mm512_sub_pd(z, _mm512_mul_pd(n, c(LN2_HI))),
        _mm512_mul_pd(n, c(LN2_LO)),
    );
    let mut p = c(TAYLOR[12]);
    for &k in TAYLOR[..12].iter().rev() {
        p = _mm512_add_pd(_mm512_mul_pd(p, r), c(k));
    }
    let m = _mm512_add_pd(
        _mm512_mul_pd(two_n, _mm512_mul_pd(p, r)),
        _mm512_sub_pd(two_n, c(1.0)),
    );
    let q = _mm512_div_pd(m, _mm512_add_pd(m, c(2.0)));
    // copysign(q, x): the magnitude bits of q, the sign bit of x
    let sign = _mm512_set1_epi64(i64::MIN);
    let t = _mm512_castsi512_pd(_mm512_or_si512(
        _mm512_andnot_si512(sign, _mm512_castpd_si512(q)),
        _mm512_and_si512(sign, _mm512_castpd_si512(x)),
    ));
    _mm512_mask_blend_pd(_mm512_cmp_pd_mask::<_CMP_UNORD_Q>(x, x), t, x)
}

/// [`tanh_inplace`] eight values at a time in AVX-512F, the last few
/// through a full vector too (loaded masked, stored plainly to a buffer and
/// copied: a masked store would not forward to the loads that read them
/// next).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn tanh_inplace_avx512(x: &mut [f64]) {
    use std::arch::x86_64::{_mm512_loadu_pd, _mm512_maskz_loadu_pd, _mm512_storeu_pd};
    let mut chunks = x.chunks_exact_mut(8);
    for v in &mut chunks {
        // SAFETY: `v` holds eight f64.
        unsafe { _mm512_storeu_pd(v.as_mut_ptr(), tanh_avx512(_mm512_loadu_pd(v.as_ptr()))) };
    }
    let tail = chunks.into_remainder();
    if !tail.is_empty() {
        let mask = (1u8 << tail.len()) - 1;
        let mut lanes = [0.0f64; 8];
        // SAFETY: the load reads the first tail.len() < 8 values of `tail`
        // (masked); `lanes` holds eight f64.
        unsafe {
            let v = _mm512_maskz_loadu_pd(mask, tail.as_ptr());
            _mm512_storeu_pd(lanes.as_mut_ptr(), tanh_avx512(v));
        }
        copy(tail, &lanes);
    }
}

#[cfg(test)]
mod tanh_tests {
    use super::{tanh, tanh_inplace, Isa};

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

    #[test]
    fn tanh_inplace_is_tanh_of_each_value_in_every_isa() {
        // lengths through whole vectors and every tail, special values
        // in every lane position
        let mut rng = crate::rng::Rng::new(4);
        let special = [
            f64::NAN,
            -f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.0,
            -0.0,
            20.0,
            -20.0,
            19.999_999,
            1e-310,
            -1e-310,
            f64::MIN_POSITIVE,
            1e300,
            0.5,
        ];
        for isa in Isa::available() {
            for len in 0..=40 {
                let x: Vec<f64> = (0..len)
                    .map(|i| match (i + len) % 3 {
                        0 => special[(i * 7 + len) % special.len()],
                        1 => rng.normal() * 3.0,
                        _ => rng.normal() * 1e-3,
                    })
                    .collect();
                let mut got = x.clone();
                tanh_inplace(isa, &mut got);
                for (g, &x) in got.iter().zip(&x) {
                    assert_eq!(
                        g.to_bits(),
                        tanh(x).to_bits(),
                        "{isa:?}, len {len}, x = {x:e}"
                    );
                }
            }
            let x: Vec<f64> = (0..100_000)
                .map(|i| rng.normal() * 10f64.powi(i % 9 - 5))
                .collect();
            let mut got = x.clone();
            tanh_inplace(isa, &mut got);
            for (g, &x) in got.iter().zip(&x) {
                assert_eq!(g.to_bits(), tanh(x).to_bits(), "{isa:?}, x = {x:e}");
            }
        }
    }
}
