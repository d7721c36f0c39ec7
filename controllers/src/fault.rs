//! The controller-side injected faults (docs/FAULTS.md) as wrappers, so that a controller's
//! tick ([`crate::task::ControllerTask::step`]) has no fault in it: [`FaultyTransport`]
//! garbles, drops or delays the commands sent through it, [`JumpingClock`] is a local clock
//! that jumps. Both follow a [`FaultPlan`] by sample tick; neither allocates.

use std::time::Duration;

use cotransport_core::transport::{ControllerTransport, PortError, Sent};
use cotransport_core::{monotonic_ns, LocalClock, RobotCommand, RobotSample};

/// What a `garbage` fault sends.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Garbage {
    /// NaN.
    Nan,
    /// +∞.
    Inf,
    /// −∞.
    NegInf,
    /// 1e6 N.
    Huge,
}

impl Garbage {
    /// The value sent in every component.
    pub fn value(self) -> f64 {
        match self {
            Garbage::Nan => f64::NAN,
            Garbage::Inf => f64::INFINITY,
            Garbage::NegInf => f64::NEG_INFINITY,
            Garbage::Huge => 1e6,
        }
    }
}

/// One fault a controller injects into its own answers, by sample tick; a window is
/// `[from, to)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ControllerFault {
    /// Send garbage instead of the command.
    Garbage {
        /// First tick.
        from: u64,
        /// First tick after.
        to: u64,
        /// What is sent.
        value: Garbage,
    },
    /// Drop every `every`-th command of the window.
    Drop {
        /// First tick.
        from: u64,
        /// First tick after.
        to: u64,
        /// Every how many commands one is dropped.
        every: u64,
    },
    /// Delay every answer by `by_ns` after its wake-up (late commands).
    Delay {
        /// First tick.
        from: u64,
        /// First tick after.
        to: u64,
        /// The delay [ns].
        by_ns: u64,
    },
    /// From tick `at` on, the local clock reads `by_s` seconds more.
    ClockJump {
        /// First tick.
        at: u64,
        /// The jump [s].
        by_s: f64,
    },
}

impl ControllerFault {
    /// Its slot in a [`FaultPlan`]: one per kind, in the order they act on a command.
    fn slot(&self) -> usize {
        match self {
            ControllerFault::Garbage { .. } => 0,
            ControllerFault::Drop { .. } => 1,
            ControllerFault::Delay { .. } => 2,
            ControllerFault::ClockJump { .. } => 3,
        }
    }
}

/// The faults of one controller (none normally): at most one of each kind, as the scenario
/// gives them (a later one of a kind replaces the earlier). `Copy`, so that it fits in the
/// controller's settings.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct FaultPlan {
    slots: [Option<ControllerFault>; 4],
}

impl FaultPlan {
    /// Adds `fault`, replacing the plan's fault of the same kind.
    pub fn set(&mut self, fault: ControllerFault) {
        self.slots[fault.slot()] = Some(fault);
    }

    /// The faults, in the order they act on a command (garbage, drop, delay; the clock jump last).
    pub fn iter(&self) -> impl Iterator<Item = &ControllerFault> {
        self.slots.iter().flatten()
    }

    /// No fault.
    pub fn is_empty(&self) -> bool {
        self.iter().next().is_none()
    }

    /// The clock jump, if any: `(from tick, by seconds)`.
    fn clock_jump(&self) -> Option<(u64, f64)> {
        self.iter().find_map(|f| match *f {
            ControllerFault::ClockJump { at, by_s } => Some((at, by_s)),
            _ => None,
        })
    }
}

/// A transport that injects a [`FaultPlan`]'s command faults into the commands sent through
/// it (the answer of sample `answers_tick`; warm-up answers pass untouched): garbage replaces
/// the force, a drop withholds the command ([`Sent::Withheld`]), a delay sleeps until
/// `received_ns` + the delay and stamps `sent_ns` again (on `CLOCK_MONOTONIC`, the clock it
/// sleeps on). Counts every fault applied ([`Self::faulted`]).
#[derive(Debug)]
pub struct FaultyTransport<T> {
    inner: T,
    plan: FaultPlan,
    /// Commands in the drop window so far.
    in_drop_window: u64,
    faulted: u64,
}

impl<T: ControllerTransport> FaultyTransport<T> {
    /// `inner`, faulted by `plan`.
    pub fn new(inner: T, plan: FaultPlan) -> Self {
        Self { inner, plan, in_drop_window: 0, faulted: 0 }
    }

    /// Commands dropped, delayed or garbled so far (one command can count more than once).
    pub fn faulted(&self) -> u64 {
        self.faulted
    }

    /// The plan's faults on `c`; `false`: it is dropped.
    #[inline]
    fn inject(&mut self, c: &mut RobotCommand) -> bool {
        let tick = c.answers_tick;
        if tick == RobotCommand::WARMUP {
            return true;
        }
        for f in self.plan.slots.iter().flatten() {
            match *f {
                ControllerFault::Garbage { from, to, value } if (from..to).contains(&tick) => {
                    c.force_n = [value.value(); 3];
                    self.faulted += 1;
                }
                ControllerFault::Drop { from, to, every } if (from..to).contains(&tick) => {
                    self.in_drop_window += 1;
                    if self.in_drop_window.is_multiple_of(every) {
                        self.faulted += 1;
                        return false;
                    }
                }
                ControllerFault::Delay { from, to, by_ns } if (from..to).contains(&tick) => {
                    cotransport_core::clock::sleep_until_ns(c.received_ns + by_ns);
                    c.sent_ns = monotonic_ns();
                    self.faulted += 1;
                }
                _ => {}
            }
        }
        true
    }
}

impl<T: ControllerTransport> ControllerTransport for FaultyTransport<T> {
    #[inline]
    fn wait_wake(&mut self, timeout: Duration) -> Result<bool, PortError> {
        self.inner.wait_wake(timeout)
    }
    #[inline]
    fn next_sample(&mut self) -> Result<Option<RobotSample>, PortError> {
        self.inner.next_sample()
    }
    #[inline]
    fn take_sample(&mut self, f: impl FnOnce(&RobotSample)) -> Result<bool, PortError> {
        self.inner.take_sample(f)
    }
    #[inline]
    fn newest(&mut self) -> Result<Option<RobotSample>, PortError> {
        self.inner.newest()
    }
    #[inline]
    fn send(&mut self, command: &RobotCommand) -> Result<(), PortError> {
        self.send_answer(command).map(|_| ())
    }
    #[inline]
    fn send_answer(&mut self, command: &RobotCommand) -> Result<Sent, PortError> {
        let mut c = *command;
        if !self.inject(&mut c) {
            return Ok(Sent::Withheld);
        }
        self.inner.send_answer(&c)
    }
}

/// A controller's local clock with the plan's clock jump: from sample tick `at` on, it reads
/// `by_s` seconds more (docs/FAULTS.md); without one, the plain clock.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct JumpingClock {
    clock: LocalClock,
    jump: Option<(u64, f64)>,
}

impl JumpingClock {
    /// `clock`, jumping as `plan` says.
    pub fn new(clock: LocalClock, plan: &FaultPlan) -> Self {
        Self { clock, jump: plan.clock_jump() }
    }

    /// The reading for sample `tick` at reference time `t_s`.
    #[inline]
    pub fn read(&self, tick: u64, t_s: f64) -> f64 {
        let jump = self.jump.filter(|&(at, _)| tick >= at).map_or(0.0, |(_, by)| by);
        jump + self.clock.read(t_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_later_fault_of_a_kind_replaces_the_earlier() {
        let mut p = FaultPlan::default();
        assert!(p.is_empty());
        p.set(ControllerFault::Delay { from: 1, to: 2, by_ns: 3 });
        p.set(ControllerFault::ClockJump { at: 5, by_s: 0.5 });
        p.set(ControllerFault::Delay { from: 4, to: 5, by_ns: 6 });
        let all: Vec<_> = p.iter().copied().collect();
        assert_eq!(
            all,
            [ControllerFault::Delay { from: 4, to: 5, by_ns: 6 }, ControllerFault::ClockJump { at: 5, by_s: 0.5 }]
        );
    }

    #[test]
    fn the_clock_jumps_from_its_tick_on() {
        let mut p = FaultPlan::default();
        p.set(ControllerFault::ClockJump { at: 10, by_s: 0.3 });
        let c = JumpingClock::new(LocalClock::new(0.25, 0.0), &p);
        assert_eq!(c.read(9, 1.0), 1.25);
        assert_eq!(c.read(10, 1.0), 1.25 + 0.3);
        assert_eq!(JumpingClock::new(LocalClock::new(0.25, 0.0), &FaultPlan::default()).read(10, 1.0), 1.25);
    }

    /// Keeps what reaches the plant.
    #[derive(Default)]
    struct Wire(Vec<RobotCommand>);

    impl ControllerTransport for Wire {
        fn wait_wake(&mut self, _: Duration) -> Result<bool, PortError> {
            Ok(false)
        }
        fn next_sample(&mut self) -> Result<Option<RobotSample>, PortError> {
            Ok(None)
        }
        fn send(&mut self, c: &RobotCommand) -> Result<(), PortError> {
            self.0.push(*c);
            Ok(())
        }
    }

    #[test]
    fn garbage_and_drops_act_in_their_windows_only() {
        let mut p = FaultPlan::default();
        p.set(ControllerFault::Garbage { from: 2, to: 4, value: Garbage::Huge });
        p.set(ControllerFault::Drop { from: 3, to: 9, every: 2 });
        let mut t = FaultyTransport::new(Wire::default(), p);
        let mut sent = Vec::new();
        for tick in (0..10).chain([RobotCommand::WARMUP]) {
            sent.push(t.send_answer(&RobotCommand { answers_tick: tick, force_n: [1.0; 3], ..Default::default() }));
        }
        let withheld: Vec<_> = (0..10).filter(|&k| sent[k as usize] == Ok(Sent::Withheld)).collect();
        assert_eq!(withheld, [4, 6, 8], "every second command of ticks 3..9");
        let forces: Vec<_> = t.inner.0.iter().map(|c| (c.answers_tick, c.force_n[0])).collect();
        assert_eq!(
            forces,
            [(0, 1.0), (1, 1.0), (2, 1e6), (3, 1e6), (5, 1.0), (7, 1.0), (9, 1.0), (RobotCommand::WARMUP, 1.0)]
        );
        assert_eq!(t.faulted(), 2 + 3);
    }
}
