//! The machine's floor under the runtime at N robots: a bare "floor plant" process wakes N
//! bare "floor controller" processes once a tick through the cheapest broadcast, each
//! controller copies its state and writes its reply, and nothing else happens. Whatever the
//! runtime pays above this, at the same N, cores and priorities, is its own cost.
//!
//! One shared-memory region ([`region`]: the tick word, the waiters' counter, per robot a
//! state slot of a [`RobotSample`] and a reply slot of a [`RobotCommand`], each on its own
//! cache lines) is made by the plant, which then forks the controllers (they inherit the
//! mapping and, for [`Broadcast::Eventfd`], their descriptor). Each tick, on an absolute
//! 1 kHz grid (`clock_nanosleep`, never a spin):
//!
//! 1. the plant reads every reply to the previous tick: per reply `stamp − the tick's
//!    broadcast stamp`, per tick the last of them; a reply for another tick (or none) is late;
//! 2. writes every robot's state, stamps `woke_ns`, bumps the tick word and wakes the
//!    controllers ([`wake`]: one `FUTEX_WAKE` when someone waits, or one eventfd or iceoryx2
//!    event per controller);
//! 3. each controller, woken, copies its state and writes its reply with a `CLOCK_MONOTONIC`
//!    stamp and the tick number (release store).
//!
//! Late, as the runtime counts it (docs/DESIGN.md, "Stalls are the machine's"): the floor keeps
//! the runtime's timing contract in its simplest form. A stall watch
//! ([`StallWatch`], one thread per used core above every loop) runs as in the runtime; a reply
//! missing at the next tick whose controller's core was seen stalled meanwhile is
//! [`FloorResult::missing_after_stall`], not late; and a tick whose broadcast came less than
//! half a period before the next deadline (the plant's own stall) slips the grid by whole
//! periods ([`FloorResult::slips`]), as the runtime's default overrun policy does. Every
//! missing reply is also counted plainly ([`FloorResult::missing`]).
//!
//! Every forked controller dies with the plant (`PR_SET_PDEATHSIG`) and is killed and reaped
//! by the plant on every way out ([`Children`]); the region's file is removed on every way out
//! (and [`leftovers`] finds what a killed plant left).

mod region;
mod wake;

use std::time::{Duration, Instant};

use cotransport_runtime::alloc;
use cotransport_runtime::clock::{sleep_until_ns, Grid};
use cotransport_runtime::rt::{self, RtGranted, RtRequest};
use cotransport_runtime::stall::{StallView, StallWatch, StallWatchConfig};
use cotransport_runtime::stats::LatencyHistogram;
use cotransport_runtime::{monotonic_ns, Domain, RobotCommand, RobotSample};
use serde::{Deserialize, Serialize};

pub use region::{leftovers, FILE_PREFIX};
pub use wake::Broadcast;

use region::{Region, RT_FIFO, RT_LOCKED, RT_PINNED, RT_REPORTED};
use wake::{ControllerWake, EventFd, IoxController, IoxPlant, PlantWake};

use crate::BenchError;

/// How long the plant waits for its controllers to be set up, and a controller for its
/// iceoryx2 event.
const SETUP_TIMEOUT: Duration = Duration::from_secs(20);
/// A controller's longest block: it looks at the stop flag this often.
const POLL: Duration = Duration::from_millis(100);
/// How long the plant waits for its controllers to leave before it kills them.
const LEAVE_TIMEOUT: Duration = Duration::from_secs(3);

/// A floor run's settings.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FloorConfig {
    /// The broadcast.
    pub broadcast: Broadcast,
    /// Controllers (1 to [`cotransport_runtime::MAX_RT_ROBOTS`]).
    pub robots: usize,
    /// Recorded ticks.
    pub ticks: u64,
    /// Ticks on the grid before the recorded ones (not recorded).
    pub warmup: u64,
    /// Period, ns.
    pub period_ns: u64,
    /// The plant's real-time setup (applied after the fork, before the first tick).
    pub plant: RtRequest,
    /// The controllers' cores: robot i (1-based) on `controller_cores[(i − 1) % len]`; empty:
    /// unpinned.
    pub controller_cores: Vec<usize>,
    /// The controllers' SCHED_FIFO priority; `None`: normal scheduling.
    pub controller_priority: Option<u8>,
    /// Whether the controllers lock their memory.
    pub controller_lock_memory: bool,
    /// Whether to run the runtime's stall watch on the plant's and the controllers' cores
    /// (one priority above the plant's), so that a reply missing after a stall of its core is
    /// told apart from a late one. Needs pinned controllers; without real time it would see
    /// the machine's ordinary load as stalls.
    pub stall_watch: bool,
}

impl FloorConfig {
    /// `robots` controllers, 5000 ticks at 1 kHz after 200 warm-up ticks, no real-time request.
    pub fn new(broadcast: Broadcast, robots: usize) -> Self {
        Self {
            broadcast,
            robots,
            ticks: 5000,
            warmup: 200,
            period_ns: 1_000_000,
            plant: RtRequest::default(),
            controller_cores: Vec::new(),
            controller_priority: None,
            controller_lock_memory: false,
            stall_watch: false,
        }
    }

    /// The runtime's placement and priorities: plant on `plant_core` at SCHED_FIFO 80, robot i
    /// on `controller_cores[(i − 1) % len]` at SCHED_FIFO 79, memory locked everywhere, the
    /// stall watch on (at 81, as the launcher runs it).
    pub fn runtime_placement(mut self, plant_core: usize, controller_cores: Vec<usize>) -> Self {
        self.plant = RtRequest { core: Some(plant_core), fifo_priority: Some(80), lock_memory: true, require: false };
        self.controller_cores = controller_cores;
        self.controller_priority = Some(79);
        self.controller_lock_memory = true;
        self.stall_watch = true;
        self
    }

    /// Robot `robot`'s (1-based) real-time request.
    pub fn controller_rt(&self, robot: usize) -> RtRequest {
        let core = (!self.controller_cores.is_empty())
            .then(|| self.controller_cores[(robot - 1) % self.controller_cores.len()]);
        RtRequest {
            core,
            fifo_priority: self.controller_priority,
            lock_memory: self.controller_lock_memory,
            require: false,
        }
    }

    fn check(&self) -> Result<(), BenchError> {
        if self.period_ns == 0 || self.ticks == 0 {
            return Err(BenchError::BadConfig("the floor needs a positive period and at least one tick".into()));
        }
        if !(1..=cotransport_runtime::MAX_RT_ROBOTS).contains(&self.robots) {
            return Err(BenchError::BadConfig(format!(
                "the floor runs 1 to {} controllers, not {}",
                cotransport_runtime::MAX_RT_ROBOTS,
                self.robots
            )));
        }
        if self.stall_watch && (self.plant.core.is_none() || self.controller_cores.is_empty()) {
            return Err(BenchError::BadConfig("the stall watch needs a pinned plant and pinned controllers".into()));
        }
        rt::check(&self.plant)?;
        for robot in 1..=self.robots {
            rt::check(&self.controller_rt(robot))?;
        }
        Ok(())
    }
}

/// What a floor run measured (the plant's view).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FloorResult {
    /// The broadcast.
    pub broadcast: Broadcast,
    /// Controllers.
    pub robots: usize,
    /// Period, ns.
    pub period_ns: u64,
    /// Warm-up ticks (not recorded).
    pub warmup: u64,
    /// Recorded ticks.
    pub ticks: u64,
    /// Replies expected: `ticks × robots`.
    pub replies_expected: u64,
    /// Of them, not there (or for another tick) when the plant read them at the next tick.
    pub missing: u64,
    /// Of the missing, those whose controller's core the stall watch saw stalled between the
    /// broadcast and the read: the machine's, not late under the runtime's timing contract.
    pub missing_after_stall: u64,
    /// Missing although the controller's core was not seen stalled (`missing −
    /// missing_after_stall`): late as the runtime counts late commands.
    pub late: u64,
    /// Replies for the right tick that carried another robot's number or tick (a broken
    /// protocol; always 0).
    pub misrouted: u64,
    /// Ticks with at least one missing reply (not in [`FloorResult::last_reply`]).
    pub incomplete_ticks: u64,
    /// Ticks the plant woke up for after the next deadline had passed.
    pub overruns: u64,
    /// Ticks delayed by whole periods because the previous broadcast came less than half a
    /// period before their deadline (the runtime's overrun policy `delay`).
    pub slips: u64,
    /// Stalls the stall watch saw on the watched cores during the run (0 without it).
    pub core_stalls: u64,
    /// The longest of them [ns].
    pub longest_core_stall_ns: u64,
    /// Failed broadcasts (system calls or notifications).
    pub wake_errors: u64,
    /// Per reply: reply stamp − the tick's broadcast stamp.
    #[serde(with = "crate::hist::serde_base64")]
    pub per_reply: LatencyHistogram,
    /// Per complete tick: the last reply (max over robots of reply stamp − broadcast stamp).
    #[serde(with = "crate::hist::serde_base64")]
    pub last_reply: LatencyHistogram,
    /// Per tick: the plant's wake-up latency (woke − deadline).
    #[serde(with = "crate::hist::serde_base64")]
    pub plant_wake: LatencyHistogram,
    /// Per tick: broadcast stamp → the wake call(s) returned (what waking N costs the plant).
    #[serde(with = "crate::hist::serde_base64")]
    pub broadcast_cost: LatencyHistogram,
    /// Heap allocations of the plant during the recorded ticks; `None` when the process does
    /// not count them.
    pub allocations_in_loop: Option<u64>,
    /// What the plant's real-time request got.
    pub granted: RtGranted,
    /// Controllers whose real-time request was granted in full.
    pub controllers_rt_complete: usize,
    /// The region's size [bytes].
    pub region_bytes: usize,
}

impl FloorResult {
    /// JSON, the histograms losslessly encoded ([`crate::hist`]).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a FloorResult serializes")
    }

    /// Reads what [`FloorResult::to_json`] wrote.
    pub fn from_json(text: &str) -> Result<Self, BenchError> {
        Ok(serde_json::from_str(text)?)
    }

    /// `late / replies_expected`: late as the runtime counts it.
    pub fn late_rate(&self) -> f64 {
        self.late as f64 / self.replies_expected.max(1) as f64
    }

    /// `missing / replies_expected`: every reply not there at the next tick.
    pub fn missing_rate(&self) -> f64 {
        self.missing as f64 / self.replies_expected.max(1) as f64
    }
}

/// Forked controllers, killed (`SIGKILL`) and reaped on drop unless they were reaped before.
struct Children {
    /// `(robot, pid)`; pid 0 once reaped.
    pids: Vec<(usize, libc::pid_t)>,
    /// Robots whose controller exited with a failure, and how.
    failed: Vec<(usize, i32)>,
}

impl Children {
    fn with_capacity(n: usize) -> Self {
        Self { pids: Vec::with_capacity(n), failed: Vec::new() }
    }

    /// Forks a controller for `robot` that runs `body` and leaves with its exit code
    /// (`_exit`: nothing of the parent's is dropped or flushed in the child). The child dies
    /// with the forking thread (`PR_SET_PDEATHSIG`).
    fn fork(&mut self, robot: usize, body: impl FnOnce() -> i32) -> Result<(), BenchError> {
        // SAFETY: plain system calls; the child runs `body` and never returns from here.
        let parent = unsafe { libc::getpid() };
        let pid = unsafe { libc::fork() };
        if pid < 0 {
            return Err(BenchError::io(format!("forking controller {robot}"), std::io::Error::last_os_error()));
        }
        if pid == 0 {
            // SAFETY: in the child: set the death signal, check the parent did not already go.
            unsafe {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                if libc::getppid() != parent {
                    libc::_exit(120);
                }
            }
            let code = std::panic::catch_unwind(std::panic::AssertUnwindSafe(body)).unwrap_or(121);
            // SAFETY: leaves the child without running the parent's destructors.
            unsafe { libc::_exit(code) };
        }
        self.pids.push((robot, pid));
        Ok(())
    }

    /// Reaps the children that have exited (non-blocking); records failures.
    fn reap_exited(&mut self) {
        for (robot, pid) in self.pids.iter_mut().filter(|(_, p)| *p > 0) {
            let mut status = 0;
            // SAFETY: our own child.
            if unsafe { libc::waitpid(*pid, &mut status, libc::WNOHANG) } == *pid {
                *pid = 0;
                let code = if libc::WIFEXITED(status) { libc::WEXITSTATUS(status) } else { -libc::WTERMSIG(status) };
                if code != 0 {
                    self.failed.push((*robot, code));
                }
            }
        }
    }

    fn alive(&self) -> usize {
        self.pids.iter().filter(|(_, p)| *p > 0).count()
    }

    /// Waits up to `wait` for every child to exit, reaping them.
    fn reap_within(&mut self, wait: Duration) {
        let t = Instant::now();
        loop {
            self.reap_exited();
            if self.alive() == 0 || t.elapsed() > wait {
                return;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        for (_, pid) in self.pids.iter_mut().filter(|(_, p)| *p > 0) {
            // SAFETY: our own unreaped child, by pid: killed, then reaped.
            unsafe {
                libc::kill(*pid, libc::SIGKILL);
                libc::waitpid(*pid, std::ptr::null_mut(), 0);
            }
            *pid = 0;
        }
    }
}

/// Removes an iceoryx2 domain's files on drop (after the children are gone).
struct DomainFiles(Domain);

impl Drop for DomainFiles {
    fn drop(&mut self) {
        let _ = self.0.remove_files();
    }
}

/// What describes a controller's exit code.
fn exit_reason(code: i32) -> String {
    match code {
        2 => "its real-time setup was refused".into(),
        3 => "its iceoryx2 wake event could not be opened".into(),
        4 => "a wait failed".into(),
        120 => "the plant had gone before it started".into(),
        121 => "it panicked".into(),
        c if c < 0 => format!("killed by signal {}", -c),
        c => format!("exit code {c}"),
    }
}

/// Runs the floor: makes the region, forks `cfg.robots` controllers, applies `cfg.plant`,
/// waits until every controller is set up, runs `cfg.warmup + cfg.ticks` ticks, stops and
/// reaps the controllers and removes every file. Call it from a process with one thread (the
/// controllers are forked; `cotransport bench-peer floor` is one).
pub fn run(cfg: &FloorConfig) -> Result<FloorResult, BenchError> {
    cfg.check()?;
    cotransport_runtime::ipc::quiet_logs();
    // Declared in this order so that they drop in the reverse one: the plant's ports, the
    // children (killed if still there), the domain's files, the descriptors, the region.
    let region = Region::create(cfg.robots)?;
    let fds: Vec<EventFd> = match cfg.broadcast {
        Broadcast::Eventfd => (0..cfg.robots).map(|_| EventFd::new()).collect::<Result<_, _>>()?,
        _ => Vec::new(),
    };
    let domain = (cfg.broadcast == Broadcast::Iceoryx2).then(|| DomainFiles(Domain::unique()));
    let mut children = Children::with_capacity(cfg.robots);
    for robot in 1..=cfg.robots {
        let rt = cfg.controller_rt(robot);
        let (region, fds, domain) = (&region, &fds, &domain);
        children
            .fork(robot, move || controller(region, robot, &rt, cfg.broadcast, fds, domain.as_ref().map(|d| &d.0)))?;
    }
    let mut wake = match (cfg.broadcast, &domain) {
        (Broadcast::Iceoryx2, Some(d)) => PlantWake::Iceoryx2(IoxPlant::open(&d.0, cfg.robots, SETUP_TIMEOUT)?),
        (Broadcast::Eventfd, _) => PlantWake::Eventfd(fds),
        _ => PlantWake::Futex,
    };
    wait_ready(&region, cfg.robots, &mut children)?;
    // Threads only now: the controllers are forked from a process with one thread.
    let watch = start_watch(cfg)?;
    let view = watch.as_ref().map(|w| w.view());
    let slots: Vec<Option<usize>> = (1..=cfg.robots)
        .map(|robot| view.as_ref().and_then(|v| cfg.controller_rt(robot).core.and_then(|c| v.slot(c))))
        .collect();
    let granted = rt::apply(&cfg.plant)?;
    let measured = plant_loop(cfg, &region, &mut wake, Watched { view: view.as_ref(), slots: &slots });
    let (core_stalls, longest_core_stall_ns) = view
        .as_ref()
        .map_or((0, 0), |v| (0..v.cores().len()).map(|s| v.stalls(s)).fold((0, 0), |(n, l), (m, k)| (n + m, l.max(k))));
    drop(watch);
    region.header().control.stop.store(1, std::sync::atomic::Ordering::SeqCst);
    region.header().tick.seq.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
    wake.wake_all_unconditionally(region.header());
    children.reap_within(LEAVE_TIMEOUT);
    let controllers_rt_complete = (0..cfg.robots)
        .filter(|&i| {
            let want = cfg.controller_rt(i + 1);
            let bits = region.reply(i).rt.load(std::sync::atomic::Ordering::Relaxed);
            (want.core.is_none() || bits & RT_PINNED != 0)
                && (want.fifo_priority.is_none() || bits & RT_FIFO != 0)
                && (!want.lock_memory || bits & RT_LOCKED != 0)
        })
        .count();
    if let Some((robot, code)) = children.failed.first() {
        return Err(BenchError::Floor(format!("controller {robot} failed: {}", exit_reason(*code))));
    }
    let m = measured;
    Ok(FloorResult {
        broadcast: cfg.broadcast,
        robots: cfg.robots,
        period_ns: cfg.period_ns,
        warmup: cfg.warmup,
        ticks: cfg.ticks,
        replies_expected: cfg.ticks * cfg.robots as u64,
        missing: m.missing,
        missing_after_stall: m.missing_after_stall,
        late: m.missing - m.missing_after_stall,
        misrouted: m.misrouted,
        incomplete_ticks: m.incomplete_ticks,
        overruns: m.overruns,
        slips: m.slips,
        core_stalls,
        longest_core_stall_ns,
        wake_errors: m.wake_errors,
        per_reply: m.per_reply,
        last_reply: m.last_reply,
        plant_wake: m.plant_wake,
        broadcast_cost: m.broadcast_cost,
        allocations_in_loop: m.allocations,
        granted,
        controllers_rt_complete,
        region_bytes: region.len(),
    })
}

/// The runtime's stall watch on the plant's and the controllers' cores, one priority above
/// the plant (as the launcher runs it), if asked for.
fn start_watch(cfg: &FloorConfig) -> Result<Option<StallWatch>, BenchError> {
    if !cfg.stall_watch {
        return Ok(None);
    }
    let mut cores: Vec<usize> = cfg.plant.core.into_iter().collect();
    cores.extend(&cfg.controller_cores);
    let priority = cfg.plant.fifo_priority.map(|p| p.saturating_add(1).min(99));
    let w = StallWatch::start(&cores, StallWatchConfig::for_period(cfg.period_ns, priority))
        .map_err(|e| BenchError::io("starting the stall watch", e))?;
    Ok(Some(w))
}

/// The stall watch's view and each robot's (0-based) slot in it.
#[derive(Clone, Copy)]
struct Watched<'a> {
    view: Option<&'a StallView>,
    slots: &'a [Option<usize>],
}

impl Watched<'_> {
    /// Whether robot `i`'s core was seen stalled after `since_ns`.
    #[inline]
    fn stalled(&self, i: usize, since_ns: u64, now_ns: u64) -> bool {
        match (self.view, self.slots.get(i).copied().flatten()) {
            (Some(v), Some(slot)) => v.unavailable_after(slot, since_ns, now_ns).is_some(),
            _ => false,
        }
    }
}

/// Waits until every controller has counted itself ready; fails early when one has exited.
fn wait_ready(region: &Region, robots: usize, children: &mut Children) -> Result<(), BenchError> {
    let t = Instant::now();
    while region.header().control.ready.load(std::sync::atomic::Ordering::Acquire) < robots as u32 {
        children.reap_exited();
        if let Some((robot, code)) = children.failed.first() {
            return Err(BenchError::Floor(format!("controller {robot} failed at its setup: {}", exit_reason(*code))));
        }
        if t.elapsed() > SETUP_TIMEOUT {
            return Err(BenchError::Floor(format!(
                "only {} of {robots} controllers were set up after {} s",
                region.header().control.ready.load(std::sync::atomic::Ordering::Acquire),
                SETUP_TIMEOUT.as_secs()
            )));
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    Ok(())
}

/// The plant loop's figures.
struct Measured {
    per_reply: LatencyHistogram,
    last_reply: LatencyHistogram,
    plant_wake: LatencyHistogram,
    broadcast_cost: LatencyHistogram,
    missing: u64,
    missing_after_stall: u64,
    misrouted: u64,
    incomplete_ticks: u64,
    overruns: u64,
    slips: u64,
    wake_errors: u64,
    allocations: Option<u64>,
}

impl Measured {
    fn new() -> Self {
        Self {
            per_reply: LatencyHistogram::new(),
            last_reply: LatencyHistogram::new(),
            plant_wake: LatencyHistogram::new(),
            broadcast_cost: LatencyHistogram::new(),
            missing: 0,
            missing_after_stall: 0,
            misrouted: 0,
            incomplete_ticks: 0,
            overruns: 0,
            slips: 0,
            wake_errors: 0,
            allocations: None,
        }
    }
}

/// Reads every reply to `tick` (broadcast at `stamp_ns`) and, if `record`, records them.
/// Allocation-free.
#[inline]
fn collect(region: &Region, robots: usize, tick: u64, stamp_ns: u64, record: bool, watched: Watched, m: &mut Measured) {
    let mut last = 0_i64;
    let mut missing = 0_u64;
    let now = monotonic_ns();
    for i in 0..robots {
        match region.reply(i).take(tick) {
            Some((c, stamp)) => {
                let ns = stamp as i64 - stamp_ns as i64;
                last = last.max(ns);
                if record {
                    m.per_reply.record_ns(ns);
                    m.misrouted += u64::from(c.robot as usize != i + 1 || c.answers_tick != tick);
                }
            }
            None => {
                missing += 1;
                if record && watched.stalled(i, stamp_ns, now) {
                    m.missing_after_stall += 1;
                }
            }
        }
    }
    if record {
        m.missing += missing;
        if missing == 0 {
            m.last_reply.record_ns(last);
        } else {
            m.incomplete_ticks += 1;
        }
    }
}

/// Writes every robot's state for `tick`. Allocation-free.
#[inline]
fn publish(region: &Region, robots: usize, tick: u64, sample: &mut RobotSample) {
    sample.tick = tick;
    sample.published_ns = monotonic_ns();
    for i in 0..robots {
        sample.robot = i as u32 + 1;
        region.state(i).write(sample);
    }
}

/// The plant's ticks. Nothing in the loop allocates.
fn plant_loop(cfg: &FloorConfig, region: &Region, wake: &mut PlantWake, watched: Watched) -> Measured {
    use std::sync::atomic::Ordering;
    let counting = alloc::counting();
    let mut m = Measured::new();
    let mut grid = Grid::new(monotonic_ns() + cfg.period_ns, cfg.period_ns);
    let mut sample = RobotSample { epoch_ns: grid.epoch_ns, ..Default::default() };
    let total = cfg.warmup + cfg.ticks;
    let mut alloc_base = alloc::allocations();
    let mut stamp = 0_u64;
    let header = region.header();
    for k in 0..total {
        let recorded = k >= cfg.warmup;
        if k == cfg.warmup {
            alloc::arm();
            alloc_base = alloc::allocations();
        }
        // The runtime's rule: the controllers get half a period after a late broadcast.
        let slipped = k > 0 && grid.slip_to(k, stamp + cfg.period_ns / 2);
        let deadline = grid.deadline(k);
        let woke = sleep_until_ns(deadline);
        if k > 0 {
            collect(region, cfg.robots, k - 1, stamp, k > cfg.warmup, watched, &mut m);
        }
        sample.t_s = (k * cfg.period_ns) as f64 * 1e-9;
        publish(region, cfg.robots, k, &mut sample);
        stamp = monotonic_ns();
        header.tick.woke_ns.store(stamp, Ordering::Relaxed);
        header.tick.seq.fetch_add(1, Ordering::SeqCst);
        let failed = wake.wake_all(header).is_err();
        if recorded {
            m.broadcast_cost.record_ns((monotonic_ns() - stamp) as i64);
            m.plant_wake.record_ns(woke as i64 - deadline as i64);
            m.overruns += u64::from(woke >= grid.deadline(k + 1));
            m.slips += u64::from(slipped);
            m.wake_errors += u64::from(failed);
        }
    }
    grid.slip_to(total, stamp + cfg.period_ns / 2);
    sleep_until_ns(grid.deadline(total));
    collect(region, cfg.robots, total - 1, stamp, true, watched, &mut m);
    m.allocations = counting.then(|| alloc::allocations() - alloc_base);
    m
}

/// A forked controller's life: real-time setup, its wake-up, ready, then serve until the stop
/// flag. Returns the process's exit code (0, or what [`exit_reason`] explains).
fn controller(
    region: &Region,
    robot: usize,
    rt: &RtRequest,
    broadcast: Broadcast,
    fds: &[EventFd],
    domain: Option<&Domain>,
) -> i32 {
    use std::sync::atomic::Ordering;
    let Ok(g) = rt::apply(rt) else { return 2 };
    let bits = RT_REPORTED
        | if g.pinned { RT_PINNED } else { 0 }
        | if g.fifo { RT_FIFO } else { 0 }
        | if g.locked { RT_LOCKED } else { 0 };
    let header = region.header();
    let mut wake = match (broadcast, domain) {
        (Broadcast::Iceoryx2, Some(d)) => match IoxController::open(d, robot, SETUP_TIMEOUT) {
            Ok(c) => ControllerWake::Iceoryx2(Box::new(c)),
            Err(_) => return 3,
        },
        (Broadcast::Eventfd, _) => ControllerWake::Eventfd(&fds[robot - 1]),
        _ => ControllerWake::Futex(header.tick.seq.load(Ordering::SeqCst)),
    };
    region.reply(robot - 1).rt.store(bits, Ordering::Relaxed);
    header.control.ready.fetch_add(1, Ordering::Release);
    let code = serve(region, robot, &mut wake);
    drop(wake);
    code
}

/// Answers every broadcast until the stop flag. Allocation-free.
fn serve(region: &Region, robot: usize, wake: &mut ControllerWake<'_>) -> i32 {
    use std::sync::atomic::Ordering;
    let header = region.header();
    let (state, reply) = (region.state(robot - 1), region.reply(robot - 1));
    let mut answered = u64::MAX;
    let mut failures = 0;
    loop {
        let woken = match wake.wait(header, POLL) {
            Ok(w) => w,
            Err(_) => {
                failures += 1;
                if failures > 1000 {
                    return 4;
                }
                false
            }
        };
        if header.control.stop.load(Ordering::Acquire) != 0 {
            return 0;
        }
        if !woken {
            continue;
        }
        let Some(s) = state.read() else { continue };
        if s.tick == answered {
            continue;
        }
        answered = s.tick;
        let received_ns = monotonic_ns();
        let mut c = RobotCommand {
            answers_tick: s.tick,
            robot: s.robot,
            t_local_s: s.t_s,
            received_ns,
            wake_latency_ns: received_ns as i64 - s.published_ns as i64,
            ..Default::default()
        };
        c.sent_ns = monotonic_ns();
        reply.put(&c, c.sent_ns);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The protocol without real time: N = 2 controllers for a few hundred ticks on a slow grid
    /// (10 ms). Every reply that is there is for its own tick and robot, and every reply is
    /// either timed or counted missing. A reply is missing when it is not there at the next
    /// tick — at normal priority, beside the other tests, a stall of the host or of the other
    /// processes can cost one (seen: 1 of 400 in a full run of the suite), so the test does not
    /// ask for none; a broadcast that does not wake the controllers misses every tick.
    fn every_reply_arrives(broadcast: Broadcast) {
        let mut cfg = FloorConfig::new(broadcast, 2);
        cfg.ticks = 200;
        cfg.warmup = 20;
        cfg.period_ns = 10_000_000;
        let r = run(&cfg).unwrap();
        assert_eq!(r.replies_expected, 400);
        assert_eq!(r.misrouted, 0, "{broadcast}: a reply carried another robot or tick");
        assert_eq!(r.per_reply.count() + r.missing, 400, "{broadcast}: every reply timed or missing");
        assert_eq!(r.last_reply.count() + r.incomplete_ticks, 200);
        // No stall watch without real time: every missing reply counts as late.
        assert_eq!(r.late, r.missing);
        assert!(r.missing < 40, "{broadcast}: {} of 400 replies missing: the broadcast does not wake", r.missing);
        assert_eq!(r.controllers_rt_complete, 2);
        assert!(r.per_reply.quantile_ns(0.0) > 0);
        let back = FloorResult::from_json(&r.to_json()).unwrap();
        assert_eq!(back.per_reply.histogram(), r.per_reply.histogram());
    }

    #[test]
    fn futex_broadcast_answers_every_tick() {
        every_reply_arrives(Broadcast::Futex);
    }

    #[test]
    fn eventfd_broadcast_answers_every_tick() {
        every_reply_arrives(Broadcast::Eventfd);
    }

    #[test]
    fn bad_settings_start_nothing() {
        assert!(matches!(run(&FloorConfig::new(Broadcast::Futex, 0)), Err(BenchError::BadConfig(_))));
        assert!(matches!(run(&FloorConfig::new(Broadcast::Futex, 129)), Err(BenchError::BadConfig(_))));
        let mut cfg = FloorConfig::new(Broadcast::Futex, 2);
        cfg.ticks = 0;
        assert!(matches!(run(&cfg), Err(BenchError::BadConfig(_))));
        assert!(matches!("pipe".parse::<Broadcast>(), Err(BenchError::UnknownBroadcast(_))));
        for b in Broadcast::ALL {
            assert_eq!(b.to_string().parse::<Broadcast>().unwrap(), b);
        }
    }
}
