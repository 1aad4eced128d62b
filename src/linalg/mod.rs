//! Dense linear-algebra kernels shared by the spectral normalisation
//! ([`crate::spectral`]) and the memory neuron network ([`crate::mnn`]):
//! matrix-vector products, the rank-one update, dot products and norms on
//! column-major slices, and the run-time choice of their AVX2 build.
//!
//! One home for them keeps the order of floating-point operations (and so
//! the bit-for-bit determinism of training) defined in one place.

mod dense;
mod simd;

pub use dense::{copy, dot, gemv_add, gemv_t, ger, normalize, outer, scale};
pub use simd::{avx2_available, avx512f_available};
