//! A counting global allocator for tests and benchmarks, never installed in the fleet's own
//! processes: the system allocator, counting every allocation (and reallocation) per thread
//! — so that tests running in parallel do not count each other's — and per process, with the
//! bytes asked for.
//!
//! Install it where counting is wanted:
//! `#[global_allocator] static A: ipc_types::alloc_count::Counting = ipc_types::alloc_count::Counting;`

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

thread_local! {
    static THREAD: Cell<u64> = const { Cell::new(0) };
}
static ALLOCS: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);

/// The system allocator, counting.
pub struct Counting;

fn bump(size: usize) {
    // `try_with` because the allocator also runs while a thread is torn down.
    let _ = THREAD.try_with(|c| c.set(c.get() + 1));
    ALLOCS.fetch_add(1, Ordering::Relaxed);
    BYTES.fetch_add(size as u64, Ordering::Relaxed);
}

// SAFETY: every call is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        bump(layout.size());
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        bump(layout.size());
        // SAFETY: as above.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, size: usize) -> *mut u8 {
        bump(size);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations made on the calling thread so far.
pub fn thread_count() -> u64 {
    THREAD.with(|c| c.get())
}

/// Allocations and allocated bytes of this process so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Count {
    /// Calls to alloc, alloc_zeroed and realloc.
    pub allocs: u64,
    /// Bytes those calls asked for.
    pub bytes: u64,
}

impl Count {
    /// The counters now.
    pub fn now() -> Count {
        Count {
            allocs: ALLOCS.load(Ordering::Relaxed),
            bytes: BYTES.load(Ordering::Relaxed),
        }
    }

    /// What happened between `earlier` and `self`.
    pub fn since(self, earlier: Count) -> Count {
        Count {
            allocs: self.allocs - earlier.allocs,
            bytes: self.bytes - earlier.bytes,
        }
    }
}
