//! A global allocator that puts every block of 256 bytes or more on a
//! 64-byte (cache-line) boundary.
//!
//! The network's hot loops read and write its weight matrices in 32-byte
//! AVX2 vectors. The system allocator gives 16-byte alignment, so about half
//! of those vectors straddle two cache lines, and each such load or store
//! costs two: measured on the 11-100-3 network (`cargo test --release --lib
//! time_parts -- --ignored --nocapture`, best of ten alternating runs of a
//! build with and one without the feature), one SGD step took 2.51 µs with
//! the system allocator's alignment and 2.42 µs with this one; the SGD step
//! alone 0.47 and 0.37 µs. The results are the same bits; only where the
//! values lie in memory changes.
//!
//! The crate registers it as the global allocator with its default feature
//! `aligned-alloc`, so the Python extension, the tests and the criterion
//! benches all run with it. A Rust program that has an allocator of its own
//! depends on snmnn with `default-features = false` (and may wrap its own
//! allocator the same way).

use std::alloc::{GlobalAlloc, Layout, System};

/// The alignment of large blocks: a cache line.
pub const LINE: usize = 64;

/// Blocks of at least this many bytes are [`LINE`]-aligned. Smaller ones
/// (a step's input and output, short-lived) are left to the system
/// allocator's fast path: an aligned block costs more to allocate, which
/// made a Python `step()` call 10 % slower when every block of 64 bytes or
/// more was aligned.
pub const LARGE: usize = 256;

/// The [`System`] allocator with blocks of [`LARGE`] bytes or more aligned
/// to [`LINE`] bytes (see the module's documentation).
#[derive(Debug, Clone, Copy, Default)]
pub struct CacheAligned;

/// The layout a request is served with: at least [`LINE`]-aligned when it
/// asks for [`LARGE`] bytes or more, unchanged otherwise.
fn served(layout: Layout) -> Layout {
    if layout.size() >= LARGE && layout.align() < LINE {
        // fails only for a size within LINE of isize::MAX: served as asked
        Layout::from_size_align(layout.size(), LINE).unwrap_or(layout)
    } else {
        layout
    }
}

// SAFETY: every block is served by `System` with the layout `served` gives,
// and handed back to `System` with that same layout: `served` depends only
// on the size and alignment the caller passes, which `GlobalAlloc` requires
// to be those the block was allocated (or last reallocated) with.
unsafe impl GlobalAlloc for CacheAligned {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: `served` keeps the size non-zero as the caller's is.
        unsafe { System.alloc(served(layout)) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as in `alloc`.
        unsafe { System.alloc_zeroed(served(layout)) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` or `realloc` with this layout, so
        // from `System` with `served(layout)`.
        unsafe { System.dealloc(ptr, served(layout)) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let old = served(layout);
        let Ok(wanted) = Layout::from_size_align(new_size, layout.align()) else {
            return std::ptr::null_mut();
        };
        let new = served(wanted);
        if new.align() == old.align() {
            // SAFETY: `ptr` is a `System` block of layout `old`; `System`
            // keeps the alignment `old.align()` for the new size.
            return unsafe { System.realloc(ptr, old, new_size) };
        }
        // SAFETY: a new block of the new layout; the old one's first
        // min(old, new) bytes copied into it, then the old one freed with
        // the layout it was served with.
        unsafe {
            let moved = System.alloc(new);
            if !moved.is_null() {
                std::ptr::copy_nonoverlapping(ptr, moved, old.size().min(new_size));
                System.dealloc(ptr, old);
            }
            moved
        }
    }
}

#[cfg(feature = "aligned-alloc")]
#[global_allocator]
static ALLOC: CacheAligned = CacheAligned;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg(feature = "aligned-alloc")]
    fn large_blocks_are_line_aligned() {
        for n in [32usize, 33, 64, 100, 1100, 4096] {
            let v: Vec<f64> = vec![1.0; n];
            let addr = v.as_ptr() as usize;
            assert_eq!(addr % LINE, 0, "{n} values at {addr:#x}");
        }
        let m = nalgebra::DMatrix::<f64>::zeros(100, 11);
        assert_eq!(m.as_ptr() as usize % LINE, 0);
    }

    #[test]
    #[cfg(feature = "aligned-alloc")]
    fn growing_and_shrinking_keep_the_values_and_the_alignment() {
        // across the LARGE threshold both ways, and within each side
        let mut v: Vec<u8> = Vec::new();
        for i in 0..5000u32 {
            v.push((i % 251) as u8);
            if v.capacity() >= LARGE {
                assert_eq!(v.as_ptr() as usize % LINE, 0, "len {}", v.len());
            }
        }
        assert!(v.iter().enumerate().all(|(i, &b)| b == (i % 251) as u8));
        v.truncate(10);
        v.shrink_to_fit();
        assert_eq!(v, (0..10u8).collect::<Vec<_>>());
        v.extend(std::iter::repeat_n(7u8, 300));
        v.shrink_to_fit();
        assert_eq!(v.as_ptr() as usize % LINE, 0);
        assert_eq!(v.len(), 310);
        assert!(v.iter().skip(10).all(|&b| b == 7));
    }

    #[test]
    fn over_aligned_requests_keep_their_alignment() {
        #[repr(align(128))]
        struct Wide([u8; 128]);
        let b = Box::new(Wide([3; 128]));
        assert_eq!(&*b as *const Wide as usize % 128, 0);
        assert_eq!(b.0[127], 3);
    }
}
