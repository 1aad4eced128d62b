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
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx2 {
        // SAFETY: `Isa::Avx2` is only chosen when the CPU runs AVX2.
        return unsafe { tanh_inplace_avx2(x) };
    }
    let _ = isa;
    for v in x {
        *v = tanh(*v);
    }
}

/// Vectors of eight values whose polynomials [`tanh_inplace_avx512`]
/// evaluates side by side: 2 x 7 of the 32 registers for p and r.
#[cfg(target_arch = "x86_64")]
const GROUP: usize = 7;

/// [`tanh_inplace`] in AVX-512F: [`tanh`]'s operations, in its order, on
/// every lane, [`GROUP`] vectors (56 values) at a time.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn tanh_inplace_avx512(x: &mut [f64]) {
    for chunk in x.chunks_mut(8 * GROUP) {
        tanh_group_avx512(chunk);
    }
}

/// [`tanh`] of up to 8 [`GROUP`] values, stage by stage across the vectors.
///
/// Each value's 13 polynomial steps depend one on the next (a multiply,
/// then an add); one vector at a time, the scheduler holds only two or three
/// vectors' chains and the adders wait. Interleaving the vectors' steps
/// keeps seven chains going. The polynomial is written in assembly because
/// the compiler's scheduler otherwise puts the chains back one after the
/// other; it is the same multiply and add (no fused multiply-add) as the
/// rest. The last values go through whole vectors too (loaded masked,
/// stored plainly to a buffer and copied: a masked store would not forward
/// to the loads that read them next).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn tanh_group_avx512(x: &mut [f64]) {
    use std::arch::x86_64::{
        __m512d, _mm512_abs_pd, _mm512_add_epi64, _mm512_add_pd, _mm512_and_si512,
        _mm512_andnot_si512, _mm512_castpd_si512, _mm512_castsi512_pd, _mm512_cmp_pd_mask,
        _mm512_div_pd, _mm512_mask_blend_pd, _mm512_maskz_loadu_pd, _mm512_min_pd, _mm512_mul_pd,
        _mm512_or_si512, _mm512_set1_epi64, _mm512_set1_pd, _mm512_setzero_pd, _mm512_slli_epi64,
        _mm512_storeu_pd, _mm512_sub_epi64, _mm512_sub_pd, _CMP_UNORD_Q,
    };
    let c = _mm512_set1_pd;
    let len = x.len();
    let lanes = |g: usize| len.saturating_sub(8 * g).min(8);
    let mut v: [__m512d; GROUP] = [_mm512_setzero_pd(); GROUP];
    let mut r = v;
    let mut two_n = v;
    for g in 0..GROUP {
        let n = lanes(g);
        if n > 0 {
            let mask = (((1u16 << n) - 1) & 0xff) as u8;
            // SAFETY: the masked load reads the n values of x from 8 g on.
            v[g] = unsafe { _mm512_maskz_loadu_pd(mask, x.as_ptr().add(8 * g)) };
        }
        // min(|x|, 20): the second operand (20) where |x| is NaN, as f64::min
        let z = _mm512_mul_pd(c(2.0), _mm512_min_pd(_mm512_abs_pd(v[g]), c(20.0)));
        let shifted = _mm512_add_pd(
            _mm512_mul_pd(z, c(std::f64::consts::LOG2_E)),
            c(ROUND_MAGIC),
        );
        let k = _mm512_sub_pd(shifted, c(ROUND_MAGIC));
        let k_bits = _mm512_sub_epi64(
            _mm512_castpd_si512(shifted),
            _mm512_set1_epi64(ROUND_MAGIC.to_bits() as i64),
        );
        two_n[g] = _mm512_castsi512_pd(_mm512_slli_epi64::<52>(_mm512_add_epi64(
            k_bits,
            _mm512_set1_epi64(1023),
        )));
        r[g] = _mm512_sub_pd(
            _mm512_sub_pd(z, _mm512_mul_pd(k, c(LN2_HI))),
            _mm512_mul_pd(k, c(LN2_LO)),
        );
    }
    let mut p = [c(TAYLOR[12]); GROUP];
    for &t in TAYLOR[..12].iter().rev() {
        // SAFETY: register-only arithmetic (vmulpd, vaddpd) on AVX-512F
        // registers, which this function's target feature provides.
        unsafe {
            std::arch::asm!(
            "vmulpd {p0}, {p0}, {r0}",
            "vmulpd {p1}, {p1}, {r1}",
            "vmulpd {p2}, {p2}, {r2}",
            "vmulpd {p3}, {p3}, {r3}",
            "vmulpd {p4}, {p4}, {r4}",
            "vmulpd {p5}, {p5}, {r5}",
            "vmulpd {p6}, {p6}, {r6}",
            "vaddpd {p0}, {p0}, {c}",
            "vaddpd {p1}, {p1}, {c}",
            "vaddpd {p2}, {p2}, {c}",
            "vaddpd {p3}, {p3}, {c}",
            "vaddpd {p4}, {p4}, {c}",
            "vaddpd {p5}, {p5}, {c}",
            "vaddpd {p6}, {p6}, {c}",
            p0 = inout(zmm_reg) p[0],
            p1 = inout(zmm_reg) p[1],
            p2 = inout(zmm_reg) p[2],
            p3 = inout(zmm_reg) p[3],
            p4 = inout(zmm_reg) p[4],
            p5 = inout(zmm_reg) p[5],
            p6 = inout(zmm_reg) p[6],
            r0 = in(zmm_reg) r[0],
            r1 = in(zmm_reg) r[1],
            r2 = in(zmm_reg) r[2],
            r3 = in(zmm_reg) r[3],
            r4 = in(zmm_reg) r[4],
            r5 = in(zmm_reg) r[5],
            r6 = in(zmm_reg) r[6],
            c = in(zmm_reg) c(t),
                options(pure, nomem, nostack),
            );
        }
    }
    let sign = _mm512_set1_epi64(i64::MIN);
    for g in 0..GROUP {
        let n = lanes(g);
        if n == 0 {
            continue;
        }
        let m = _mm512_add_pd(
            _mm512_mul_pd(two_n[g], _mm512_mul_pd(p[g], r[g])),
            _mm512_sub_pd(two_n[g], c(1.0)),
        );
        let q = _mm512_div_pd(m, _mm512_add_pd(m, c(2.0)));
        // copysign(q, x): the magnitude bits of q, the sign bit of x
        let t = _mm512_castsi512_pd(_mm512_or_si512(
            _mm512_andnot_si512(sign, _mm512_castpd_si512(q)),
            _mm512_and_si512(sign, _mm512_castpd_si512(v[g])),
        ));
        let t = _mm512_mask_blend_pd(_mm512_cmp_pd_mask::<_CMP_UNORD_Q>(v[g], v[g]), t, v[g]);
        if n == 8 {
            // SAFETY: x holds eight values from 8 g on.
            unsafe { _mm512_storeu_pd(x.as_mut_ptr().add(8 * g), t) };
        } else {
            let mut out = [0.0f64; 8];
            // SAFETY: `out` holds eight f64.
            unsafe { _mm512_storeu_pd(out.as_mut_ptr(), t) };
            if let Some(dst) = x.get_mut(8 * g..8 * g + n) {
                copy(dst, &out);
            }
        }
    }
}

/// Vectors of four values whose polynomials [`tanh_inplace_avx2`] evaluates
/// side by side: 13 of the 16 registers for p, one for the coefficient
/// (r is read from memory by each multiply).
#[cfg(target_arch = "x86_64")]
const GROUP_AVX2: usize = 13;

/// [`tanh_inplace`] in AVX2: [`tanh`]'s operations, in its order, on every
/// lane, [`GROUP_AVX2`] vectors (52 values) at a time; the last values
/// through a zero-padded buffer.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn tanh_inplace_avx2(x: &mut [f64]) {
    const N: usize = 4 * GROUP_AVX2;
    let mut chunks = x.chunks_exact_mut(N);
    for chunk in &mut chunks {
        if let Ok(chunk) = <&mut [f64; N]>::try_from(chunk) {
            tanh_group_avx2(chunk);
        }
    }
    let tail = chunks.into_remainder();
    if !tail.is_empty() {
        let mut buf = [0.0f64; N];
        copy(&mut buf[..tail.len()], tail);
        tanh_group_avx2(&mut buf);
        copy(tail, &buf[..tail.len()]);
    }
}

/// [`tanh`] of [`GROUP_AVX2`] vectors of four values, stage by stage across
/// the vectors. Each value's 13 polynomial steps depend one on the next (a
/// multiply, then an add); the polynomial is written in assembly, as in
/// [`tanh_group_avx512`], so that the 13 chains stay interleaved (the
/// compiler's scheduler puts them back one after the other), with r a
/// memory operand of each multiply so that the chains fit the 16 registers.
/// The same multiply and add (no fused multiply-add) as the rest.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn tanh_group_avx2(x: &mut [f64; 4 * GROUP_AVX2]) {
    use std::arch::x86_64::{
        __m256d, _mm256_add_epi64, _mm256_add_pd, _mm256_and_pd, _mm256_andnot_pd,
        _mm256_blendv_pd, _mm256_castpd_si256, _mm256_castsi256_pd, _mm256_cmp_pd, _mm256_div_pd,
        _mm256_loadu_pd, _mm256_min_pd, _mm256_mul_pd, _mm256_or_pd, _mm256_set1_epi64x,
        _mm256_set1_pd, _mm256_setzero_pd, _mm256_slli_epi64, _mm256_storeu_pd, _mm256_sub_epi64,
        _mm256_sub_pd, _CMP_UNORD_Q,
    };
    let c = _mm256_set1_pd;
    let sign = c(-0.0);
    let mut v: [__m256d; GROUP_AVX2] = [_mm256_setzero_pd(); GROUP_AVX2];
    let mut r = v;
    let mut two_n = v;
    for g in 0..GROUP_AVX2 {
        // SAFETY: x holds 4 GROUP_AVX2 values; this reads 4 g .. 4 g + 4.
        v[g] = unsafe { _mm256_loadu_pd(x.as_ptr().add(4 * g)) };
        // min(|x|, 20): the second operand (20) where |x| is NaN, as f64::min
        let z = _mm256_mul_pd(c(2.0), _mm256_min_pd(_mm256_andnot_pd(sign, v[g]), c(20.0)));
        let shifted = _mm256_add_pd(
            _mm256_mul_pd(z, c(std::f64::consts::LOG2_E)),
            c(ROUND_MAGIC),
        );
        let k = _mm256_sub_pd(shifted, c(ROUND_MAGIC));
        let k_bits = _mm256_sub_epi64(
            _mm256_castpd_si256(shifted),
            _mm256_set1_epi64x(ROUND_MAGIC.to_bits() as i64),
        );
        two_n[g] = _mm256_castsi256_pd(_mm256_slli_epi64::<52>(_mm256_add_epi64(
            k_bits,
            _mm256_set1_epi64x(1023),
        )));
        r[g] = _mm256_sub_pd(
            _mm256_sub_pd(z, _mm256_mul_pd(k, c(LN2_HI))),
            _mm256_mul_pd(k, c(LN2_LO)),
        );
    }
    let mut p = [c(TAYLOR[12]); GROUP_AVX2];
    let rp = r.as_ptr();
    for &t in TAYLOR[..12].iter().rev() {
        // SAFETY: vmulpd with the 13 vectors of `r` (read through `rp`,
        // 32-byte steps within the array) and vaddpd, on AVX registers,
        // which this function's target feature provides.
        unsafe {
            std::arch::asm!(
            "vmulpd {p0}, {p0}, ymmword ptr [{rp}]",
            "vmulpd {p1}, {p1}, ymmword ptr [{rp} + 32]",
            "vmulpd {p2}, {p2}, ymmword ptr [{rp} + 64]",
            "vmulpd {p3}, {p3}, ymmword ptr [{rp} + 96]",
            "vmulpd {p4}, {p4}, ymmword ptr [{rp} + 128]",
            "vmulpd {p5}, {p5}, ymmword ptr [{rp} + 160]",
            "vmulpd {p6}, {p6}, ymmword ptr [{rp} + 192]",
            "vmulpd {p7}, {p7}, ymmword ptr [{rp} + 224]",
            "vmulpd {p8}, {p8}, ymmword ptr [{rp} + 256]",
            "vmulpd {p9}, {p9}, ymmword ptr [{rp} + 288]",
            "vmulpd {p10}, {p10}, ymmword ptr [{rp} + 320]",
            "vmulpd {p11}, {p11}, ymmword ptr [{rp} + 352]",
            "vmulpd {p12}, {p12}, ymmword ptr [{rp} + 384]",
            "vaddpd {p0}, {p0}, {c}",
            "vaddpd {p1}, {p1}, {c}",
            "vaddpd {p2}, {p2}, {c}",
            "vaddpd {p3}, {p3}, {c}",
            "vaddpd {p4}, {p4}, {c}",
            "vaddpd {p5}, {p5}, {c}",
            "vaddpd {p6}, {p6}, {c}",
            "vaddpd {p7}, {p7}, {c}",
            "vaddpd {p8}, {p8}, {c}",
            "vaddpd {p9}, {p9}, {c}",
            "vaddpd {p10}, {p10}, {c}",
            "vaddpd {p11}, {p11}, {c}",
            "vaddpd {p12}, {p12}, {c}",
            p0 = inout(ymm_reg) p[0],
            p1 = inout(ymm_reg) p[1],
            p2 = inout(ymm_reg) p[2],
            p3 = inout(ymm_reg) p[3],
            p4 = inout(ymm_reg) p[4],
            p5 = inout(ymm_reg) p[5],
            p6 = inout(ymm_reg) p[6],
            p7 = inout(ymm_reg) p[7],
            p8 = inout(ymm_reg) p[8],
            p9 = inout(ymm_reg) p[9],
            p10 = inout(ymm_reg) p[10],
            p11 = inout(ymm_reg) p[11],
            p12 = inout(ymm_reg) p[12],
            rp = in(reg) rp,
            c = in(ymm_reg) c(t),
                options(pure, readonly, nostack),
            );
        }
    }
    for g in 0..GROUP_AVX2 {
        let m = _mm256_add_pd(
            _mm256_mul_pd(two_n[g], _mm256_mul_pd(p[g], r[g])),
            _mm256_sub_pd(two_n[g], c(1.0)),
        );
        let q = _mm256_div_pd(m, _mm256_add_pd(m, c(2.0)));
        // copysign(q, x): the magnitude bits of q, the sign bit of x
        let t = _mm256_or_pd(_mm256_andnot_pd(sign, q), _mm256_and_pd(sign, v[g]));
        let t = _mm256_blendv_pd(t, v[g], _mm256_cmp_pd::<_CMP_UNORD_Q>(v[g], v[g]));
        // SAFETY: x holds 4 GROUP_AVX2 values; this writes 4 g .. 4 g + 4.
        unsafe { _mm256_storeu_pd(x.as_mut_ptr().add(4 * g), t) };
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
