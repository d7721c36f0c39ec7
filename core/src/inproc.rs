//! The in-process transport: the plant and the controllers in one thread, driven one after
//! the other by the simulator (docs/DESIGN.md, "The tick"). It has the semantics of the
//! shared-memory one — one lane per robot, a controller's lane holds only its own robot's
//! samples (a bounded queue, oldest dropped on overflow), the plant reads the newest command
//! of each robot (a one-command buffer) — and no waiting: a wake-up marks the lanes, and
//! [`ControllerTransport::wait_wake`] only reports (and clears) the mark, since the driver runs
//! a controller after the plant has published. Everything is allocated in [`InProcess::new`];
//! no method allocates.

use std::time::Duration;

use crate::message::{PlantTelemetry, RobotCommand, RobotSample};
use crate::transport::{ControllerTransport, PlantTransport, PortError};

/// One robot's lane: its samples (plant → its controller) and its newest command (back).
#[derive(Clone, Debug)]
pub struct Lane {
    /// A ring of samples: `len` of them from `head`.
    ring: Box<[RobotSample]>,
    head: usize,
    len: usize,
    command: Option<RobotCommand>,
    woken: bool,
}

impl Lane {
    fn new(depth: usize) -> Self {
        Self {
            ring: vec![RobotSample::default(); depth].into_boxed_slice(),
            head: 0,
            len: 0,
            command: None,
            woken: false,
        }
    }

    /// Samples waiting for the controller.
    pub fn queued(&self) -> usize {
        self.len
    }

    /// The command the controller sent last and the plant has not taken yet (the simulator
    /// records it: the command as sent, not as the plant applies it a tick later).
    pub fn sent(&self) -> Option<&RobotCommand> {
        self.command.as_ref()
    }

    /// Queues `sample`, dropping the oldest when full.
    #[inline]
    fn push(&mut self, sample: &RobotSample) {
        let depth = self.ring.len();
        if self.len == depth {
            self.head = (self.head + 1) % depth;
            self.len -= 1;
        }
        self.ring[(self.head + self.len) % depth] = *sample;
        self.len += 1;
    }
}

impl ControllerTransport for Lane {
    /// Whether the plant woke this lane since the last call (never blocks: in one thread the
    /// driver runs the controller after the plant).
    #[inline]
    fn wait_wake(&mut self, _timeout: Duration) -> Result<bool, PortError> {
        Ok(std::mem::take(&mut self.woken))
    }

    #[inline]
    fn next_sample(&mut self) -> Result<Option<RobotSample>, PortError> {
        if self.len == 0 {
            return Ok(None);
        }
        let s = self.ring[self.head];
        self.head = (self.head + 1) % self.ring.len();
        self.len -= 1;
        Ok(Some(s))
    }

    #[inline]
    fn take_sample(&mut self, f: impl FnOnce(&RobotSample)) -> Result<bool, PortError> {
        if self.len == 0 {
            return Ok(false);
        }
        f(&self.ring[self.head]);
        self.head = (self.head + 1) % self.ring.len();
        self.len -= 1;
        Ok(true)
    }

    #[inline]
    fn send(&mut self, command: &RobotCommand) -> Result<(), PortError> {
        self.command = Some(*command);
        Ok(())
    }
}

/// The in-process transport of `robots` robots: the plant's end ([`PlantTransport`]) is the
/// whole, a controller's end is its robot's [`Lane`] ([`InProcess::lane`]).
#[derive(Clone, Debug)]
pub struct InProcess {
    lanes: Vec<Lane>,
    telemetry: Option<Box<PlantTelemetry>>,
    telemetry_published: u64,
}

impl InProcess {
    /// `robots` lanes, each queueing up to `depth` samples (at least 1), without a telemetry
    /// reader.
    pub fn new(robots: usize, depth: usize) -> Self {
        Self { lanes: (0..robots).map(|_| Lane::new(depth.max(1))).collect(), telemetry: None, telemetry_published: 0 }
    }

    /// Keeps the newest telemetry ([`InProcess::telemetry`]): the plant then fills and
    /// publishes it each tick.
    pub fn with_telemetry(mut self) -> Self {
        self.telemetry = Some(Box::default());
        self
    }

    /// Starts keeping the newest telemetry ([`InProcess::with_telemetry`], in place).
    pub fn keep_telemetry(&mut self) {
        self.telemetry.get_or_insert_with(Box::default);
    }

    /// Robot `robot`'s (0-based) lane: what its controller holds.
    #[inline]
    pub fn lane(&mut self, robot: usize) -> &mut Lane {
        &mut self.lanes[robot]
    }

    /// Every robot's lane (a centralized controller holds them all).
    #[inline]
    pub fn lanes(&mut self) -> &mut [Lane] {
        &mut self.lanes
    }

    /// The newest telemetry, if kept ([`InProcess::with_telemetry`]) and published.
    pub fn telemetry(&self) -> Option<&PlantTelemetry> {
        self.telemetry.as_deref().filter(|_| self.telemetry_published > 0)
    }

    /// Telemetry samples published.
    pub fn telemetry_published(&self) -> u64 {
        self.telemetry_published
    }
}

impl PlantTransport for InProcess {
    #[inline]
    fn publish(&mut self, robot: usize, sample: &RobotSample) -> Result<(), PortError> {
        self.lanes[robot].push(sample);
        Ok(())
    }

    #[inline]
    fn on_plant_core(&self, _robot: usize) -> bool {
        false
    }

    /// Marks every lane woken (all count as another core's); no system call.
    #[inline]
    fn wake(&mut self, plant_core: bool) -> u32 {
        if !plant_core {
            for lane in &mut self.lanes {
                lane.woken = true;
            }
        }
        0
    }

    #[inline]
    fn take(&mut self, robot: usize) -> Result<Option<RobotCommand>, PortError> {
        Ok(self.lanes[robot].command.take())
    }

    #[inline]
    fn take_with(&mut self, robot: usize, f: impl FnOnce(&RobotCommand)) -> Result<bool, PortError> {
        let lane = &mut self.lanes[robot];
        let Some(c) = &lane.command else { return Ok(false) };
        f(c);
        lane.command = None;
        Ok(true)
    }

    #[inline]
    fn telemetry(&mut self, t: &PlantTelemetry) -> Result<(), PortError> {
        if let Some(kept) = &mut self.telemetry {
            **kept = *t;
            self.telemetry_published += 1;
        }
        Ok(())
    }

    #[inline]
    fn wants_telemetry(&self) -> bool {
        self.telemetry.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lane_drops_its_oldest_sample_when_full() {
        let mut t = InProcess::new(2, 2);
        for k in 0..3 {
            t.publish(1, &RobotSample { tick: k, robot: 2, ..Default::default() }).unwrap();
        }
        assert_eq!(t.lane(0).next_sample().unwrap(), None);
        assert_eq!(t.lane(1).next_sample().unwrap().map(|s| s.tick), Some(1));
        assert_eq!(t.lane(1).next_sample().unwrap().map(|s| s.tick), Some(2));
        assert_eq!(t.lane(1).next_sample().unwrap(), None);
    }
}
