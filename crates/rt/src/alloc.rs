//! A counting global allocator with a pre-allocated block pool for the real-time loop.
//!
//! iceoryx2 0.10 heap-allocates one small shared-state block (an `Arc`) per loaned sample,
//! so a publishing loop would call malloc once per period. While the pool is armed
//! ([`arm_pool`]), small requests are served from a static, pre-faulted pool through a
//! lock-free free list (O(1), no system call, no lock) and returned to it on free; only a
//! request the pool cannot serve reaches the system allocator, and that is counted in
//! [`allocation_count`] — the number a loop must keep at zero.
//!
//! The unsafe here stays (issue 26): `GlobalAlloc` is an unsafe trait whose methods hand out
//! raw memory; no crate offers a counting pool allocator with this no-syscall guarantee.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

static SYSTEM_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static POOL_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static POOL_ARMED: AtomicBool = AtomicBool::new(false);

const BLOCK: usize = 256;
const BLOCKS: usize = 256;
const NIL: u32 = u32::MAX;

#[repr(C, align(64))]
struct Pool {
    blocks: UnsafeCell<[[u8; BLOCK]; BLOCKS]>,
    next: [AtomicU64; BLOCKS],
}

// SAFETY: blocks are handed out exclusively through the lock-free free list below.
unsafe impl Sync for Pool {}

#[allow(clippy::declare_interior_mutable_const)]
const ZERO: AtomicU64 = AtomicU64::new(NIL as u64);
static POOL: Pool = Pool {
    blocks: UnsafeCell::new([[0; BLOCK]; BLOCKS]),
    next: [ZERO; BLOCKS],
};
/// Head of the free list: (ABA tag << 32) | index.
static HEAD: AtomicU64 = AtomicU64::new(NIL as u64);
static INIT: AtomicBool = AtomicBool::new(false);

fn pool_range() -> (usize, usize) {
    let start = POOL.blocks.get() as usize;
    (start, start + BLOCK * BLOCKS)
}

fn push(index: u32) {
    let mut head = HEAD.load(Ordering::Acquire);
    loop {
        POOL.next[index as usize].store(head & 0xffff_ffff, Ordering::Relaxed);
        let new = ((head >> 32).wrapping_add(1) << 32) | index as u64;
        match HEAD.compare_exchange_weak(head, new, Ordering::AcqRel, Ordering::Acquire) {
            Ok(_) => return,
            Err(h) => head = h,
        }
    }
}

fn pop() -> Option<u32> {
    let mut head = HEAD.load(Ordering::Acquire);
    loop {
        let index = (head & 0xffff_ffff) as u32;
        if index == NIL {
            return None;
        }
        let next = POOL.next[index as usize].load(Ordering::Relaxed);
        let new = ((head >> 32).wrapping_add(1) << 32) | next;
        match HEAD.compare_exchange_weak(head, new, Ordering::AcqRel, Ordering::Acquire) {
            Ok(_) => return Some(index),
            Err(h) => head = h,
        }
    }
}

/// Fill the free list and touch every block (so they are resident before mlockall'd loops
/// run), then serve small allocations from the pool until [`disarm_pool`].
pub fn arm_pool() {
    if !INIT.swap(true, Ordering::AcqRel) {
        for i in (0..BLOCKS as u32).rev() {
            // SAFETY: pre-faulting a block nobody owns yet.
            unsafe {
                core::ptr::write_volatile((pool_range().0 + i as usize * BLOCK) as *mut u8, 0)
            };
            push(i);
        }
    }
    POOL_ARMED.store(true, Ordering::Release);
}

/// Stop serving new allocations from the pool (blocks in use are still freed into it).
pub fn disarm_pool() {
    POOL_ARMED.store(false, Ordering::Release);
}

/// The system allocator, counting every call that reaches it, with the loop pool in front.
pub struct CountingAllocator;

// SAFETY: pool blocks are 256-byte, 64-aligned-start slots handed out once each; everything
// else is forwarded to System unchanged.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if POOL_ARMED.load(Ordering::Relaxed) && layout.size() <= BLOCK && layout.align() <= 64 {
            if let Some(i) = pop() {
                POOL_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
                return (pool_range().0 + i as usize * BLOCK) as *mut u8;
            }
        }
        SYSTEM_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        let (start, end) = pool_range();
        let p = ptr as usize;
        if p >= start && p < end {
            push(((p - start) / BLOCK) as u32);
        } else {
            unsafe { System.dealloc(ptr, layout) }
        }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let (start, end) = pool_range();
        let p = ptr as usize;
        if p >= start && p < end {
            if new_size <= BLOCK {
                return ptr;
            }
            // Move out of the pool.
            let Ok(new_layout) = Layout::from_size_align(new_size, layout.align()) else {
                return core::ptr::null_mut();
            };
            let new = unsafe { self.alloc(new_layout) };
            if !new.is_null() {
                unsafe { core::ptr::copy_nonoverlapping(ptr, new, layout.size().min(new_size)) };
                push(((p - start) / BLOCK) as u32);
            }
            return new;
        }
        SYSTEM_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Calls that reached the system allocator so far (allocations and reallocations), if
/// [`CountingAllocator`] is the global allocator; otherwise always 0.
pub fn allocation_count() -> u64 {
    SYSTEM_ALLOCATIONS.load(Ordering::Relaxed)
}

/// Small allocations served from the pre-allocated pool so far.
pub fn pool_allocation_count() -> u64 {
    POOL_ALLOCATIONS.load(Ordering::Relaxed)
}
