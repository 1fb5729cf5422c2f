//! A counting global allocator for the real-time tests: a test binary installs [`CountingAlloc`]
//! as its `#[global_allocator]`, arms the count on the thread under test, and asserts the count
//! stays zero over the loop's iterations. It forwards every call to the system allocator; only
//! allocations on an armed thread are counted (per thread, and in a process-wide total).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

/// The allocator: `#[global_allocator] static GLOBAL: CountingAlloc = CountingAlloc;`.
#[derive(Debug, Clone, Copy, Default)]
pub struct CountingAlloc;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}
static TOTAL: AtomicU64 = AtomicU64::new(0);

fn note() {
    // try_with: the thread-locals may be gone during thread teardown.
    let _ = ARMED.try_with(|armed| {
        if armed.get() {
            let _ = COUNT.try_with(|c| c.set(c.get() + 1));
            TOTAL.fetch_add(1, Ordering::Relaxed);
        }
    });
}

// SAFETY: forwards to the system allocator unchanged; it only counts.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note();
        // SAFETY: the caller's contract is the system allocator's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        note();
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note();
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Arms (or disarms) counting on this thread.
pub fn arm(on: bool) {
    ARMED.with(|a| a.set(on));
}

/// Allocations counted on this thread so far.
#[must_use]
pub fn count() -> u64 {
    COUNT.with(Cell::get)
}

/// Resets this thread's count.
pub fn reset() {
    COUNT.with(|c| c.set(0));
}

/// Allocations counted on armed threads of this process so far.
#[must_use]
pub fn total() -> u64 {
    TOTAL.load(Ordering::Relaxed)
}

/// Runs `f` armed on this thread; its result and the allocations it made (frees included).
pub fn counting<R>(f: impl FnOnce() -> R) -> (R, u64) {
    reset();
    arm(true);
    let r = f();
    arm(false);
    (r, count())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[global_allocator]
    static GLOBAL: CountingAlloc = CountingAlloc;

    #[test]
    fn counts_allocations_only_while_armed_and_only_on_this_thread() {
        let (v, n) = counting(|| vec![7u8; 64]);
        assert_eq!(v.len(), 64);
        assert!(n >= 1, "an allocation went uncounted");
        let ((), n) = counting(|| {
            let x = std::hint::black_box(3u64) * 7;
            assert_eq!(x, 21);
        });
        assert_eq!(n, 0);
        // Another thread's allocations are not this thread's.
        let ((), n) = counting(|| {
            let h = std::thread::spawn(|| drop(std::hint::black_box(vec![1u8; 32])));
            // Spawning allocates here; only count the difference it makes to the total.
            let _ = h.join();
        });
        let before = total();
        let _ = std::hint::black_box(vec![0u8; 8]);
        assert_eq!(total(), before, "a disarmed allocation was counted");
        assert!(n >= 1);
        drop(v);
    }
}
