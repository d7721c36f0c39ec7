//! A counting global allocator: the real-time loops read the count before and after their
//! ticks to prove that they allocate nothing. A binary opts in with
//! `#[global_allocator] static A: CountingAllocator = CountingAllocator;`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static ARMED: AtomicBool = AtomicBool::new(false);
static TRACING: AtomicBool = AtomicBool::new(false);
static TRACED: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static IN_TRACE: Cell<bool> = const { Cell::new(false) };
    // Const-initialized, no destructor: safe to touch from the allocator at any time.
    static THREAD_ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

#[inline]
fn count() {
    ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    let _ = THREAD_ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

/// Allocations traced after [`arm`], at most.
const MAX_TRACED: u64 = 8;

/// Reads `COTRANSPORT_TRACE_ALLOC` from the environment (during setup: reading it allocates).
/// When it is set, the first few allocations after [`arm`] print a backtrace to stderr: the
/// way to find what allocates in a loop that should not.
pub fn init_tracing() {
    TRACING.store(std::env::var_os("COTRANSPORT_TRACE_ALLOC").is_some(), Ordering::Relaxed);
}

/// Called by a loop when its warm-up ends (allocation-free).
#[inline]
pub fn arm() {
    if TRACING.load(Ordering::Relaxed) {
        ARMED.store(true, Ordering::Relaxed);
    }
}

fn trace() {
    if !ARMED.load(Ordering::Relaxed) || TRACED.load(Ordering::Relaxed) >= MAX_TRACED {
        return;
    }
    IN_TRACE.with(|t| {
        if t.get() {
            return;
        }
        t.set(true);
        TRACED.fetch_add(1, Ordering::Relaxed);
        let bt = std::backtrace::Backtrace::force_capture();
        eprintln!("cotransport: allocation after warm-up:\n{bt}");
        t.set(false);
    });
}

/// The system allocator, counting every allocation and reallocation.
pub struct CountingAllocator;

// SAFETY: forwards to the system allocator unchanged.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        trace();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count();
        trace();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        trace();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Allocations so far in this process (zero forever if the binary does not install
/// [`CountingAllocator`]; see [`counting`]).
#[inline]
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::Relaxed)
}

/// Allocations so far on the calling thread: what a loop counts, so that the threads of a
/// network transport beside it (Zenoh's runtime, the plant's bridge) are not charged to it.
#[inline]
pub fn thread_allocations() -> u64 {
    THREAD_ALLOCATIONS.try_with(Cell::get).unwrap_or(0)
}

/// Whether the counting allocator is installed (it allocates once and looks).
pub fn counting() -> bool {
    let before = allocations();
    let v = std::hint::black_box(Vec::<u8>::with_capacity(16));
    drop(v);
    allocations() > before
}
