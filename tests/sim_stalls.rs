//! What the simulator running the real loops buys (docs/DESIGN.md, "The lifecycle"): its
//! stepped clock injects the machine's stalls, and the plant loop's own timing contract
//! (docs/DESIGN.md, "Stalls are the machine's") answers them, in one thread, exactly:
//!
//! - a stalled plant delays its ticks and leaves the series the fault-free ones;
//! - a stalled controller core delays the tick that waits for its answer, and no command is late;
//! - a paused controller (its core runs on) is late for exactly the ticks it missed, goes to safe
//!   mode after the watchdog's 20, and is back on the first answer (docs/DESIGN.md, "Safe mode
//!   keeps the grasp" and "Exact recovery").

use cotransport_plant::StallCause;
use cotransport_scenario::Scenario;
use cotransport_sim::{InjectedStall, Observer, Simulator, TickView};

/// The paper's trapezoid; its load moves from 1 s to 3 s.
fn trapezoid() -> Scenario {
    Scenario::load("paper-trapezoid").unwrap()
}

const PERIOD_NS: u64 = 1_000_000;

/// Every tick's samples and applied commands, bit for bit, and every robot's watchdog status.
#[derive(Default)]
struct Ticks {
    ticks: Vec<u64>,
    bits: Vec<u64>,
    safe: Vec<Vec<bool>>,
}

impl Observer for Ticks {
    fn observe(&mut self, v: &TickView<'_>) {
        self.ticks.push(v.tick);
        for (s, a) in v.samples.iter().zip(v.applied) {
            let numbers = s.position.iter().chain(&s.velocity).chain(&s.force_n).copied().chain(a.iter().copied());
            self.bits.extend(numbers.map(f64::to_bits));
        }
        self.safe.push(v.status.iter().map(|st| st.safe).collect());
    }
}

/// Runs `sim` to its end; what it showed.
fn run(mut sim: Simulator) -> (Simulator, Ticks) {
    let mut t = Ticks::default();
    sim.run(&mut t);
    (sim, t)
}

#[test]
fn a_stalled_plant_delays_its_ticks_and_leaves_the_series_fault_free() {
    let s = trapezoid();
    let (clean, expected) = run(Simulator::new(&s));
    assert!(clean.plant_report().stalls.is_empty());
    // Mid-move: 200 ms from half a period before tick 1 701's deadline.
    let stall = InjectedStall::Plant { at_ns: 1_700_500_000, for_ns: 200_000_000 };
    let (sim, got) = run(Simulator::with_stalls(&s, vec![stall]));
    let r = sim.plant_report();
    assert_eq!(got.ticks, expected.ticks, "every tick, once, in order");
    assert!(got.bits == expected.bits, "the series differ from the fault-free ones");
    assert_eq!(r.late, vec![0, 0, 0], "no command is late");
    // Tick 1 701 woke 199.5 ms late; tick 1 702 moved half a period past that late publish.
    assert_eq!(r.stalls.len(), 2, "{:?}", r.stalls);
    assert_eq!((r.stalls[0].tick, r.stalls[0].late_ns, r.stalls[0].cause), (1701, 199_500_000, StallCause::Machine));
    assert_eq!((r.stalls[1].tick, r.stalls[1].delay_ns, r.stalls[1].cause), (1702, 199_000_000, StallCause::Machine));
    assert_eq!(r.slip_ns, 199_000_000, "the grid slipped by whole periods");
    assert_eq!(r.slip_own_ns, 0, "none of it is the plant's own");
}

#[test]
fn a_stalled_controller_core_delays_the_tick_and_no_command_is_late() {
    let s = trapezoid();
    let (_, expected) = run(Simulator::new(&s));
    // Robot 2's core is not run for 5.3 ms from sample 1 700's publish: it cannot answer it.
    let stall = InjectedStall::ControllerCore { robot: 1, at_ns: 1_700 * PERIOD_NS, for_ns: 5_300_000 };
    let (sim, got) = run(Simulator::with_stalls(&s, vec![stall]));
    let r = sim.plant_report();
    assert!(got.bits == expected.bits, "the series differ from the fault-free ones");
    assert_eq!(r.late, vec![0, 0, 0], "the stall watch saw the core stalled: nobody is late");
    // Tick 1 701 waits, a period at a time, until one period after the core came back
    // (at 1 705.3 ms): its take at 1 706 ms finds the answer.
    assert_eq!(r.stalls.len(), 1, "{:?}", r.stalls);
    let st = r.stalls[0];
    assert_eq!((st.tick, st.late_ns, st.delay_ns, st.cause), (1701, 0, 5 * PERIOD_NS, StallCause::Machine));
    assert_eq!(r.slip_ns, 5 * PERIOD_NS);
    let c = &sim.controller_reports()[1];
    assert_eq!((c.answered, c.caught_up, c.bridged), (s.ticks(), 0, 0), "it answered every sample");
}

/// Robot 2's controller paused for `k` periods from sample 1 700's publish (mid-move), its core
/// running on: the plant sees a controller that had its period and did not answer.
fn paused(k: u64) -> (Simulator, Ticks) {
    let stall = InjectedStall::Controller { robot: 1, at_ns: 1_700 * PERIOD_NS, for_ns: k * PERIOD_NS };
    run(Simulator::with_stalls(&trapezoid(), vec![stall]))
}

#[test]
fn a_controller_paused_for_k_periods_is_late_k_minus_one_times_then_safe_then_back() {
    let k = 50;
    let (sim, got) = paused(k);
    let r = sim.plant_report();
    // It does not run at the publishes of samples 1 700 … 1 749; back at 1 750 ms, before that
    // tick's take, it answers sample 1 749 (its queue holds the newest) in time for tick 1 750.
    // So the answers to samples 1 700 … 1 748 never come: ticks 1 701 … 1 749 are late.
    assert_eq!(r.late, vec![0, k as u32 - 1, 0]);
    assert!(r.stalls.is_empty(), "a paused process is not the machine's: nothing waits for it");
    // The watchdog: late for more than 20 ticks is safe mode, from the 21st late tick (1 721)
    // to the last one (1 749); the first on-time answer ends it.
    assert_eq!(r.safe_entries, vec![0, 1, 0]);
    let safe: Vec<u64> = got.ticks.iter().zip(&got.safe).filter(|(_, st)| st[1]).map(|(t, _)| *t).collect();
    assert_eq!(safe, (1721..1750).collect::<Vec<u64>>(), "safe mode for exactly the ticks past the watchdog");
    assert!(got.safe.iter().all(|st| !st[0] && !st[2]), "the others never go to safe mode");
    // The recovery: the law advanced over the 49 samples it never saw from the sensor's
    // integral, and it answered every other sample.
    let c = &sim.controller_reports()[1];
    assert_eq!(c.bridged, k - 1);
    assert_eq!(c.answered + c.bridged, s_ticks());
}

#[test]
fn a_controller_paused_within_the_watchdog_is_late_but_never_safe() {
    let k = 15;
    let (sim, got) = paused(k);
    let r = sim.plant_report();
    assert_eq!(r.late, vec![0, k as u32 - 1, 0]);
    assert_eq!(
        r.safe_entries,
        vec![0, 0, 0],
        "14 late ticks are within the watchdog's 20: the held command bridges them"
    );
    assert!(got.safe.iter().all(|st| st.iter().all(|s| !s)));
    assert_eq!(sim.controller_reports()[1].bridged, k - 1);
}

fn s_ticks() -> u64 {
    trapezoid().ticks()
}
