//! A counting global allocator for tests that measure what a structure really allocates (the
//! memory check's estimates are tested against it): a test binary installs it with
//! `#[global_allocator] static A: Counting = Counting;` and reads [`now`] and [`peak`].

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering::Relaxed};

/// The system allocator, counting the bytes allocated now and at the peak.
pub struct Counting;

static NOW: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

fn grew(n: usize) {
    let now = NOW.fetch_add(n, Relaxed) + n;
    PEAK.fetch_max(now, Relaxed);
}

// SAFETY: every call is passed on to the system allocator unchanged.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(l) };
        if !p.is_null() {
            grew(l.size());
        }
        p
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) };
        NOW.fetch_sub(l.size(), Relaxed);
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, size: usize) -> *mut u8 {
        let q = unsafe { System.realloc(p, l, size) };
        if !q.is_null() {
            // Counted as a fresh block and the old one freed: a moving realloc holds both.
            grew(size);
            NOW.fetch_sub(l.size(), Relaxed);
        }
        q
    }
}

/// Bytes allocated now (through [`Counting`], once installed).
pub fn now() -> usize {
    NOW.load(Relaxed)
}

/// The most bytes allocated at once since the last [`reset_peak`].
pub fn peak() -> usize {
    PEAK.load(Relaxed)
}

/// Start a new peak from what is allocated now.
pub fn reset_peak() {
    PEAK.store(NOW.load(Relaxed), Relaxed);
}

/// Bytes allocated since `from` (a [`now`] taken earlier).
pub fn since(from: usize) -> u64 {
    now().saturating_sub(from) as u64
}
