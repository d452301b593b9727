//! A global allocator that counts every allocation and reallocation, so a test can prove a
//! code path allocates nothing. Install it in the test binary:
//!
//! ```
//! #[global_allocator]
//! static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;
//!
//! fn main() {
//!     let before = alloc_counter::allocations();
//!     let v: Vec<u8> = Vec::with_capacity(16);
//!     assert_eq!(alloc_counter::allocations() - before, 1);
//!     drop(v);
//! }
//! ```
//!
//! That is: compare [`allocations`] before and after the path. The count is per thread: what the
//! calling thread allocated, which is the property a control loop needs (it runs on one
//! thread) and is immune to the test harness allocating on its own threads meanwhile (in CI,
//! under load, libtest's main thread once allocated 4 times inside a measured window).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

thread_local! {
    /// This thread's allocations. Const-initialised: reading it never allocates.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: during thread teardown the slot may be gone; those allocations are not ours.
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

/// The counting allocator (forwards to the system allocator).
#[derive(Debug, Clone, Copy, Default)]
pub struct Counting;

// SAFETY: forwards to the system allocator, only counting calls.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Allocations and reallocations the calling thread has made so far (when [`Counting`] is
/// installed).
#[must_use]
pub fn allocations() -> usize {
    ALLOCATIONS.try_with(Cell::get).unwrap_or(0)
}
