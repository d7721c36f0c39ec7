//! The hot path allocates nothing: the simulator tick (plant sample and step, every law, the
//! centralized baseline) counted by a counting global allocator after warm-up.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use cotransport::cli::load_scenario;
use cotransport::scenario::LawKind;
use cotransport::Simulator;

struct Counting;
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// One test function: the counter is global to this binary.
#[test]
fn simulator_ticks_allocate_nothing() {
    for (name, law) in [
        ("paper-trapezoid", LawKind::Decentralized),
        ("paper-circle-async-1.0", LawKind::Decentralized),
        ("paper-trapezoid", LawKind::Centralized),
        ("paper-trapezoid", LawKind::LeaderFollower),
        ("identify-rigid", LawKind::Decentralized),
    ] {
        let mut s = load_scenario(name).unwrap();
        s.law = law;
        s.sensor.noise_std_n = 0.01;
        s.sensor.delay_ticks = 3;
        let mut sim = Simulator::new(&s);
        for _ in 0..10 {
            sim.tick(&mut ());
        }
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        for _ in 0..2000 {
            sim.tick(&mut ());
        }
        let after = ALLOCATIONS.load(Ordering::Relaxed);
        assert_eq!(after - before, 0, "{name} with {law:?}: {} allocations in 2000 ticks", after - before);
        // The counter does count: building a simulator allocates.
        let b = ALLOCATIONS.load(Ordering::Relaxed);
        let _ = Simulator::new(&s);
        assert!(ALLOCATIONS.load(Ordering::Relaxed) > b);
    }
}
