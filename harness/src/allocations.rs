//! Counting heap allocations, to show that the in-process step loop makes none: an allocator
//! that forwards to the system's and counts each thread's allocations. A binary or test installs
//! it with `#[global_allocator] static A: CountingAllocator = CountingAllocator;` and reads
//! [`allocations`] before and after the code it measures (`nash_bench in-process`,
//! `tests/allocation.rs`).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The system allocator, counting.
pub struct CountingAllocator;

thread_local! {
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: the slot is gone while a thread exits.
    let _ = COUNT.try_with(|c| c.set(c.get() + 1));
}

/// Allocations (and reallocations) made by this thread so far, when [`CountingAllocator`] is the
/// global allocator (0 otherwise).
pub fn allocations() -> u64 {
    COUNT.with(Cell::get)
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        System.realloc(ptr, layout, new_size)
    }
}
