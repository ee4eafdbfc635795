//! A byte ring between one producer (the USART's interrupt, or the flash erase loop while interrupts are
//! masked) and one consumer (the main loop). Hand-written rather than `heapless::spsc` because the erase
//! loop runs from RAM and must call nothing in flash: [`Ring::push`] is always inlined into it.

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicUsize, Ordering};

/// Capacity `N - 1` bytes (`N` a power of two).
pub struct Ring<const N: usize> {
    buf: UnsafeCell<[u8; N]>,
    /// Next slot to write; only the producer stores it.
    head: AtomicUsize,
    /// Next slot to read; only the consumer stores it.
    tail: AtomicUsize,
}

// Safety: one producer writes only `buf[head]` before publishing `head`, one consumer reads only
// `buf[tail]` before publishing `tail`; the atomics order the accesses (single core).
unsafe impl<const N: usize> Sync for Ring<N> {}

impl<const N: usize> Ring<N> {
    const MASK: usize = {
        assert!(N.is_power_of_two());
        N - 1
    };

    /// An empty ring.
    pub const fn new() -> Self {
        Self {
            buf: UnsafeCell::new([0; N]),
            head: AtomicUsize::new(0),
            tail: AtomicUsize::new(0),
        }
    }

    /// Adds a byte; false (byte dropped) when full. Producer only.
    #[inline(always)]
    pub fn push(&self, byte: u8) -> bool {
        // Masked, so that the index is provably in bounds (no bounds check: a panic path lives in flash).
        let head = self.head.load(Ordering::Relaxed) & Self::MASK;
        let next = (head + 1) & Self::MASK;
        if next == self.tail.load(Ordering::Acquire) {
            return false;
        }
        // Safety: `head` is the producer's slot, not visible to the consumer until `head` moves on.
        unsafe { (*self.buf.get())[head] = byte };
        self.head.store(next, Ordering::Release);
        true
    }

    /// True when no byte waits. Consumer only.
    pub fn is_empty(&self) -> bool {
        self.tail.load(Ordering::Relaxed) & Self::MASK
            == self.head.load(Ordering::Acquire) & Self::MASK
    }

    /// Moves up to `out.len()` bytes out; returns how many. Consumer only.
    pub fn pop_into(&self, out: &mut [u8]) -> usize {
        let mut tail = self.tail.load(Ordering::Relaxed) & Self::MASK;
        let head = self.head.load(Ordering::Acquire) & Self::MASK;
        let mut n = 0;
        while tail != head && n < out.len() {
            // Safety: slots from `tail` up to `head` were published by the producer and are not written
            // again until `tail` passes them.
            out[n] = unsafe { (*self.buf.get())[tail] };
            tail = (tail + 1) & Self::MASK;
            n += 1;
        }
        self.tail.store(tail, Ordering::Release);
        n
    }
}
