//! Run-time choice between the AVX2 build and the portable build of a hot
//! loop.
//!
//! A caller writes its loop once as an `#[inline(always)]` function, adds a
//! `#[target_feature(enable = "avx2")]` twin that only calls it, and
//! dispatches on [`avx2_available`] (detected once per model). The kernels of
//! [`super`] fix their order of operations and no fused multiply-add is
//! enabled, so both builds give bit-identical results (tested for the
//! training and inference loops in `src/mnn/`).

/// Whether this CPU can run code compiled with `target_feature = "avx2"`.
pub fn avx2_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Whether this CPU can run code compiled with `target_feature = "avx512f"`.
pub fn avx512f_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
