//! A counting global allocator: the system allocator plus relaxed counters: the
//! number of allocations, the bytes live and their peak. The `opac` binary and the steady-state
//! memory test install it (`#[global_allocator]`); `opac bench` reports allocations per
//! step from it. Where it is not installed the counters stay at zero
//! ([`installed`] says which).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU64, Ordering::Relaxed};

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static LIVE_BYTES: AtomicI64 = AtomicI64::new(0);
static PEAK_BYTES: AtomicI64 = AtomicI64::new(0);
static SEEN: AtomicBool = AtomicBool::new(false);

/// The system allocator, counted.
pub struct Counting;

// SAFETY: every call is forwarded unchanged to `System`; the counters do not allocate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count(layout.size() as i64);
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count(layout.size() as i64);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE_BYTES.fetch_sub(layout.size() as i64, Relaxed);
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count(new_size as i64 - layout.size() as i64);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// One allocation (or reallocation) that changed the live bytes by `bytes`.
fn count(bytes: i64) {
    ALLOCATIONS.fetch_add(1, Relaxed);
    let live = LIVE_BYTES.fetch_add(bytes, Relaxed) + bytes;
    PEAK_BYTES.fetch_max(live, Relaxed);
    SEEN.store(true, Relaxed);
}

/// Allocations (and reallocations) so far, over all threads.
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Relaxed)
}

/// Bytes allocated and not yet freed, over all threads.
pub fn live_bytes() -> i64 {
    LIVE_BYTES.load(Relaxed)
}

/// The most bytes live at once since the last [`reset_peak`] (or the start).
pub fn peak_live_bytes() -> i64 {
    PEAK_BYTES.load(Relaxed)
}

/// Starts a new peak at the bytes live now; returns them.
pub fn reset_peak() -> i64 {
    let live = LIVE_BYTES.load(Relaxed);
    PEAK_BYTES.store(live, Relaxed);
    live
}

/// Whether [`Counting`] is this program's allocator (it has counted something).
pub fn installed() -> bool {
    SEEN.load(Relaxed)
}

#[cfg(test)]
mod tests {
    use super::*;

    // The library's unit tests run on the counting allocator, so that this one can.
    #[global_allocator]
    static ALLOCATOR: Counting = Counting;

    #[test]
    fn the_peak_is_the_most_held_at_once_since_the_reset() {
        // Far more than the other unit tests, running beside this one, hold at once;
        // zeroed, so the pages are never touched.
        const BIG: i64 = 256 << 20;
        let before = reset_peak();
        let held = vec![0u8; BIG as usize];
        let peak = peak_live_bytes() - before;
        drop(held);
        assert!(installed());
        // Other tests may free meanwhile, so less than all of it is enough.
        assert!(peak >= BIG / 4 * 3, "peak {peak} B while {BIG} B were held");
        // Freed before the reset, the block no longer counts.
        let now = reset_peak();
        assert!(
            peak_live_bytes() - now < BIG / 2,
            "the reset kept the old peak"
        );
    }
}
