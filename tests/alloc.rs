//! The hot path allocates nothing: the simulator tick (plant sample and step, every law, the
//! centralized baseline) counted by a counting global allocator after warm-up. The count is
//! the test thread's own: the test harness's main thread allocates now and then while a test
//! runs (when it is scheduled late on a loaded machine), and those are not the tick's.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use cotransport_scenario::scenario::LawKind;
use cotransport_scenario::Scenario;
use cotransport_sim::Simulator;

struct Counting;
thread_local! {
    /// This thread's allocations (const-initialised, no destructor: safe inside the allocator).
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count() {
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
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
        let mut s = Scenario::load(name).unwrap();
        s.law = law;
        s.sensor.noise_std_n = 0.01;
        s.sensor.delay_ticks = 3;
        let mut sim = Simulator::new(&s);
        for _ in 0..10 {
            sim.tick(&mut ());
        }
        let (before, first) = (allocations(), sim.plant().tick());
        for _ in 0..2000 {
            sim.tick(&mut ());
        }
        let after = allocations();
        assert_eq!(sim.plant().tick() - first, 2000, "{name}: the ticks counted ran");
        assert_eq!(after - before, 0, "{name} with {law:?}: {} allocations in 2000 ticks", after - before);
        // The counter does count: building a simulator allocates.
        let b = allocations();
        let _ = Simulator::new(&s);
        assert!(allocations() > b);
    }
}
