//! The recorder process (`cotransport record`): an unprivileged observer that subscribes to
//! every robot's state and command and to the plant's telemetry, and writes the MCAP
//! recording (`recording.mcap`), the same time series and summary as the simulator
//! (`load.csv`, `robots.csv`, `summary.json`), and the timing figures (`timing.json`,
//! `timing.hlog`). It never slows the loop: it runs at normal priority, drains deep
//! subscriber buffers every few milliseconds, and what it misses is counted, not waited for.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use cotransport_kinematics::Planar;
use cotransport_plant::LoadState;
use cotransport_runtime::clock::thread_cpu_ns;
use cotransport_runtime::ipc::{ObserverPorts, RelayPublisher, TransportError};
use cotransport_runtime::rt::RtRequest;
use cotransport_runtime::stats::LatencyHistogram;
use cotransport_runtime::status::PlantStatus;
use cotransport_runtime::{Domain, MonitorTick, PlantTelemetry, RobotCommand, RobotSample};
use nalgebra::Vector3;

use cotransport_record::bag::{BagError, BagWriter};
use cotransport_record::summary::RecorderSummary;
use cotransport_record::summary::RunRecorder;
use cotransport_record::timing::{Allocations, RecorderStats, Timing, TIMING_HEADER};
use cotransport_scenario::scenario::Scenario;
use cotransport_scenario::ConfigError;

use crate::config::{Placement, RunConfig};
use crate::lifecycle::{run_process, Lifecycle};
use crate::processes::{
    apply_real_time, catch_stop_signals, config_domain, die_with_parent, on_signal, stop_requested, RECORDER_NICE,
};
use cotransport_sim::{RobotStatus, TickView};

/// The run's bag, written on a thread of its own (`bag`): the recorder's thread drains the
/// subscribers and assembles the ticks, this one encodes and writes every message (at 128
/// robots, 260 000 messages a second: the recorder's largest cost, docs/BENCHMARKS.md). Jobs
/// are taken in order, so the file holds the messages as the recorder saw them; the first
/// error stops the file, not the run (it is reported at the end).
struct Recording {
    jobs: Option<std::sync::mpsc::SyncSender<BagJob>>,
    /// Inboxes and drawn ticks' samples the bag thread is done with, for the next ones.
    spare: std::sync::mpsc::Receiver<Inbox>,
    spare_samples: std::sync::mpsc::Receiver<Vec<RobotSample>>,
    thread: Option<std::thread::JoinHandle<(BagWriter, Option<BagError>)>>,
    /// The bag thread's CPU time so far [ns].
    cpu_ns: std::sync::Arc<std::sync::atomic::AtomicU64>,
    /// Ticks between two frames of the drawn topics ([`BagWriter::visual_every`]).
    visual_every: u64,
    path: PathBuf,
}

/// Batches the bag thread may hold before the recorder waits for it (a batch is one drain,
/// every 2 ms or more).
const BAG_QUEUE_BATCHES: usize = 256;

/// What the bag thread is asked to write.
enum BagJob {
    /// One drain's messages.
    Messages(Inbox),
    /// The drawn topics of a complete tick: the load's pose and every robot's sample.
    Visuals { tick: u64, load: [f64; 3], samples: Vec<RobotSample> },
    /// An event of the run.
    Event { tick: u64, t_s: f64, kind: String, robot: Option<u32>, text: String },
}

impl Recording {
    /// Starts the bag thread over `bag`.
    fn start(bag: BagWriter, path: &Path) -> Result<Self> {
        let (jobs, inbox) = std::sync::mpsc::sync_channel::<BagJob>(BAG_QUEUE_BATCHES);
        let (recycle, spare) = std::sync::mpsc::sync_channel::<Inbox>(4);
        let (recycle_samples, spare_samples) = std::sync::mpsc::sync_channel::<Vec<RobotSample>>(4);
        let cpu_ns = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let cpu = cpu_ns.clone();
        let visual_every = bag.visual_every();
        let thread = std::thread::Builder::new()
            .name("bag".into())
            .spawn(move || {
                let mut bag = bag;
                let mut error: Option<BagError> = None;
                while let Ok(job) = inbox.recv() {
                    if error.is_none() {
                        if let Err(e) = write_job(&mut bag, &job) {
                            error = Some(e);
                        }
                    }
                    match job {
                        BagJob::Messages(batch) => {
                            let _ = recycle.try_send(batch);
                        }
                        BagJob::Visuals { samples, .. } => {
                            let _ = recycle_samples.try_send(samples);
                        }
                        BagJob::Event { .. } => {}
                    }
                    cpu.store(thread_cpu_ns(), std::sync::atomic::Ordering::Relaxed);
                }
                (bag, error)
            })
            .context("starting the recorder's bag thread")?;
        Ok(Self {
            jobs: Some(jobs),
            spare,
            spare_samples,
            thread: Some(thread),
            cpu_ns,
            visual_every,
            path: path.into(),
        })
    }

    /// An empty inbox (one the bag thread is done with, when there is one).
    fn inbox(&self) -> Inbox {
        let mut inbox = self.spare.try_recv().unwrap_or_default();
        inbox.clear();
        inbox
    }

    /// Hands `job` to the bag thread. A thread that is gone (it panicked) is found at
    /// [`Recording::finish`].
    fn send(&self, job: BagJob) {
        if let Some(jobs) = self.jobs.as_ref() {
            let _ = jobs.send(job);
        }
    }

    fn messages(&self, inbox: Inbox) {
        self.send(BagJob::Messages(inbox));
    }

    fn visuals(&self, tick: u64, load: &[f64; 3], samples: &[RobotSample]) {
        if tick.is_multiple_of(self.visual_every) {
            // A buffer the bag thread gave back: no allocation once two or three are in use.
            let mut copy = self.spare_samples.try_recv().unwrap_or_default();
            copy.clear();
            copy.extend_from_slice(samples);
            self.send(BagJob::Visuals { tick, load: *load, samples: copy });
        }
    }

    fn event(&self, tick: u64, period_s: f64, kind: &str, robot: Option<u32>, text: &str) {
        let (kind, text) = (kind.to_string(), text.to_string());
        self.send(BagJob::Event { tick, t_s: tick as f64 * period_s, kind, robot, text });
    }

    /// The bag thread's CPU time so far [ns].
    fn cpu_ns(&self) -> u64 {
        self.cpu_ns.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Waits for the bag thread to write what it was given, finishes the file and returns the
    /// messages in it, the first error and the bag thread's CPU time [ns].
    fn finish(mut self) -> (u64, Option<BagError>, u64) {
        self.jobs = None;
        let joined = self.thread.take().map(|t| t.join());
        let cpu_ns = self.cpu_ns();
        let Some(Ok((bag, error))) = joined else {
            let source = std::io::Error::other("the recorder's bag thread panicked");
            return (0, Some(BagError::Flush { path: self.path.clone(), source }), cpu_ns);
        };
        let messages = bag.messages();
        let finished = bag.finish();
        (messages, error.or(finished.err()), cpu_ns)
    }
}

impl Drop for Recording {
    /// A recorder that ends on an error still lets the bag thread write what it was given.
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Writes one job of the bag thread.
fn write_job(bag: &mut BagWriter, job: &BagJob) -> Result<(), BagError> {
    match job {
        BagJob::Messages(batch) => {
            batch.telemetry.iter().try_for_each(|t| bag.telemetry(t))?;
            batch.states.iter().try_for_each(|(_, x)| bag.state(x))?;
            batch.commands.iter().try_for_each(|(_, c)| bag.command(c))?;
            bag.roll_if_full().map(|_| ())
        }
        BagJob::Visuals { tick, load, samples } => bag.visuals(*tick, load, samples),
        BagJob::Event { tick, t_s, kind, robot, text } => bag.event(*tick, *t_s, kind, *robot, text),
    }
}

/// The recorder's CPU time by phase so far [ns].
#[derive(Default)]
struct PhaseCpu {
    drain: u64,
    /// The bag thread's.
    bag: u64,
    assemble: u64,
    flush: u64,
    /// Deriving the series from the bag after the run (both threads), not part of a tick's.
    series_after: u64,
}

impl PhaseCpu {
    fn summary(&self, ticks: u64) -> cotransport_record::timing::RecorderCpu {
        let ms = |ns: u64| ns as f64 / 1e6;
        let all = self.drain + self.bag + self.assemble + self.flush;
        cotransport_record::timing::RecorderCpu {
            drain_ms: ms(self.drain),
            bag_ms: ms(self.bag),
            assemble_ms: ms(self.assemble),
            series_after_run_ms: ms(self.series_after),
            flush_ms: ms(self.flush),
            per_tick_us: all as f64 / 1e3 / ticks.max(1) as f64,
        }
    }
}

/// One tick being assembled.
struct Pending {
    telemetry: Option<Box<PlantTelemetry>>,
    states: Vec<Option<RobotSample>>,
    commands: Vec<Option<RobotCommand>>,
}

impl Pending {
    fn new(n: usize) -> Self {
        Self { telemetry: None, states: vec![None; n], commands: vec![None; n] }
    }
    fn complete(&self) -> bool {
        self.telemetry.is_some() && self.states.iter().all(Option::is_some)
    }
}

/// Per-run timing histograms built from the message stamps.
#[derive(Default)]
struct Histograms {
    plant_wake: LatencyHistogram,
    plant_compute: LatencyHistogram,
    round_trip: LatencyHistogram,
    /// Robot 1's round trip alone: the first robot woken each tick (the closest analogue of a
    /// two-process ping-pong; the others also queue behind the robots woken before them).
    round_trip_first: LatencyHistogram,
    command_read: LatencyHistogram,
    controller_wake: LatencyHistogram,
    controller_compute: LatencyHistogram,
}

/// Options of the recorder.
pub struct RecorderOptions<'a> {
    /// The domain to observe.
    pub domain: Domain,
    /// The run directory.
    pub dir: &'a Path,
    /// Where the large files (series, recording) are written during the run, then moved to
    /// `dir` (a RAM file system: disk writes can stall the real-time vCPU, docs/BENCHMARKS.md, "Measured reasons in the code").
    /// `None` writes them to `dir` directly.
    pub stage: Option<&'a Path>,
    /// Which recorder of the run this is (1; 2, 3, … after restarts).
    pub instance: u32,
    /// The scenario (with every override applied).
    pub scenario: &'a Scenario,
    /// Mode name for the summary (`lockstep`, `free`).
    pub mode: &'a str,
    /// How long to wait for the plant's services.
    pub connect_wait: Duration,
    /// No telemetry for this long after the start means the plant is gone, unless its
    /// process is still there (a paused plant is waited for).
    pub plant_timeout: Duration,
    /// Called once the recorder is connected, before it creates its files (the launcher's
    /// recorder catches SIGTERM from then on: before, it has nothing to finish).
    pub connected: fn(),
    /// Asked every few milliseconds: whether to stop before the run's last tick, and why.
    pub stop: Box<dyn Fn() -> Option<Stop>>,
    /// Where to serve the live view (Foxglove's WebSocket protocol), if anywhere.
    pub foxglove: Option<std::net::SocketAddr>,
    /// The size a bag file grows to before the next [MiB] (0: one file).
    pub bag_split_mib: u64,
}

/// Simulated time between two live messages of a per-tick topic (`/robot/<i>/state`,
/// `/robot/<i>/command`, `/plant/telemetry`): 10 ms, 100 Hz. A viewer's plots need no more, and
/// at 128 robots every tick would be ~60 MB/s through a WebSocket. The topics tools draw go
/// live at their recorded rate ([`cotransport_record::bag::VISUAL_PERIOD_S`]); the recording
/// itself is never throttled.
pub const LIVE_PERIOD_S: f64 = 0.01;

/// The live view as the bag writer's tap: every message of the drawn topics and events, the
/// per-tick topics every [`LIVE_PERIOD_S`]; never blocks (the server drops for a viewer that
/// is behind).
struct LiveTap {
    server: cotransport_live::LiveServer,
    /// Per channel: it is a per-tick topic, throttled.
    per_tick: Vec<bool>,
    live_period_ns: u64,
}

impl cotransport_record::bag::Tap for LiveTap {
    fn wanted(&self, channel: usize) -> bool {
        self.server.wanted(channel)
    }

    fn offer(&self, channel: usize, log_time_ns: u64, data: &[u8]) {
        if !self.per_tick.get(channel).copied().unwrap_or(false) || log_time_ns.is_multiple_of(self.live_period_ns) {
            self.server.offer(channel, log_time_ns, data);
        }
    }
}

/// Starts the live view on `addr` for the bag's channels.
fn live_tap(addr: std::net::SocketAddr, bag: &BagWriter, period_s: f64) -> Result<LiveTap> {
    let channels = bag.channels();
    let per_tick = channels.iter().map(|c| c.every_tick).collect();
    let specs = channels
        .into_iter()
        .map(|c| cotransport_live::ChannelSpec {
            topic: c.topic,
            schema_name: c.type_name.to_string(),
            schema_encoding: cotransport_record::bag::SCHEMA_ENCODING.to_string(),
            schema: c.definition,
            encoding: cotransport_record::bag::MESSAGE_ENCODING.to_string(),
        })
        .collect();
    let server = cotransport_live::LiveServer::start(addr, "cotransport", specs)?;
    let period_ns = (period_s * 1e9).round() as u64;
    let live_period_ns = ((LIVE_PERIOD_S * 1e9) as u64 / period_ns.max(1)).max(1) * period_ns.max(1);
    Ok(LiveTap { server, per_tick, live_period_ns })
}

/// Why a recorder stops before the run's last tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    /// Its launcher is gone (the kernel's SIGTERM on the parent's death, or a new parent):
    /// it records what it holds, finishes its files (series flushed, MCAP summary) and moves
    /// them into the run directory, as at the run's end.
    Orphaned,
    /// SIGTERM while the launcher lives: it records what it holds and finishes its files
    /// where they are (staged), then exits with an error; the launcher starts the next
    /// recorder, which appends.
    Asked,
}

/// Assembles ticks from the three streams (telemetry, states, commands), which arrive in
/// any order and may lose samples, and hands complete ticks, in order, to the run recorder.
struct Assembler<'a> {
    s: &'a Scenario,
    n: usize,
    pending: BTreeMap<u64, Pending>,
    /// The next tick to finalize.
    next: u64,
    highest_telemetry: Option<u64>,
    /// Per tick: when its commands were taken (the command-read latency of tick − 1) and the
    /// plant compute of tick − 1.
    taken_at: BTreeMap<u64, (u64, u64)>,
    /// Per-tick timing (`timing.csv`), for the budget check.
    timing_csv: Option<std::io::BufWriter<std::fs::File>>,
    last_late_total: u64,
    /// The run's final telemetry (flag LAST or STOP): no later tick will come, so the
    /// commands of the last ticks are waited for only briefly (a stopped run answers none).
    final_seen: Option<(bool, Instant)>,
    last_telemetry: Option<Box<PlantTelemetry>>,
    /// Per robot: the newest command's allocation count and how many commands came.
    command_allocs: Vec<(u64, u64)>,
    finished: bool,
    /// A rejoining recorder starts after the last tick its predecessor wrote.
    start_after: Option<u64>,
    started: bool,
    status: Vec<RobotStatus>,
    stats: RecorderStats,
    h: Histograms,
    samples: Vec<RobotSample>,
    applied: Vec<Planar>,
    t_local: Vec<f64>,
    /// This tick's round trip per robot (−1: not timed), for the relay.
    round_trips: Vec<i64>,
    /// The relay of analysed ticks to monitors.
    relay: Option<Relay>,
    /// No message will come any more: every complete tick is recorded without waiting.
    closing: bool,
    /// The recorder's CPU by phase, as of the last snapshot.
    cpu: Option<cotransport_record::timing::RecorderCpu>,
}

/// The recorder's relay to monitors, and the tick it fills.
struct Relay {
    publisher: RelayPublisher,
    tick: Box<MonitorTick>,
    mask: Planar,
}

/// What one pass of the recorder took from the streams, before it works through it.
#[derive(Default)]
struct Inbox {
    telemetry: Vec<PlantTelemetry>,
    states: Vec<(usize, RobotSample)>,
    commands: Vec<(usize, RobotCommand)>,
}

impl Inbox {
    fn clear(&mut self) {
        self.telemetry.clear();
        self.states.clear();
        self.commands.clear();
    }
}

/// How far the run must be past a tick before its missing parts are given up on.
const GIVE_UP_TICKS: u64 = 200;

impl<'a> Assembler<'a> {
    fn new(s: &'a Scenario, timing_csv: Option<std::io::BufWriter<std::fs::File>>) -> Self {
        let n = s.robots.len();
        Self {
            timing_csv,
            last_late_total: 0,
            s,
            n,
            pending: BTreeMap::new(),
            next: 0,
            highest_telemetry: None,
            taken_at: BTreeMap::new(),
            final_seen: None,
            last_telemetry: None,
            command_allocs: vec![(0, 0); n],
            finished: false,
            start_after: None,
            started: false,
            status: vec![RobotStatus::default(); n],
            stats: RecorderStats::default(),
            h: Histograms::default(),
            samples: vec![RobotSample::default(); n],
            applied: vec![Vector3::zeros(); n],
            t_local: vec![0.0; n],
            round_trips: vec![-1; n],
            relay: None,
            closing: false,
            cpu: None,
        }
    }

    fn slot(&mut self, tick: u64) -> Option<&mut Pending> {
        let n = self.n;
        (tick >= self.next).then(|| self.pending.entry(tick).or_insert_with(|| Pending::new(n)))
    }

    fn telemetry(&mut self, t: &PlantTelemetry) {
        if !self.started {
            // The first tick this recorder assembles: the first it sees (0 from the start), or
            // after a restart the one after the last tick written (the ticks in between, lost
            // with the dead recorder, are counted as missed).
            self.started = true;
            self.next = self.start_after.map_or(t.tick, |last| last + 1);
            self.pending = self.pending.split_off(&self.next);
        }
        self.highest_telemetry = Some(self.highest_telemetry.map_or(t.tick, |h| h.max(t.tick)));
        if t.flags & (RobotSample::FLAG_LAST | RobotSample::FLAG_STOP) != 0 {
            self.final_seen = Some((t.flags & RobotSample::FLAG_STOP != 0, Instant::now()));
        }
        self.taken_at.insert(t.tick, (t.commands_taken_ns, t.previous_compute_ns));
        if let Some(p) = self.slot(t.tick) {
            p.telemetry = Some(Box::new(*t));
        }
    }

    fn state(&mut self, robot: usize, x: &RobotSample) {
        if let Some(p) = self.slot(x.tick) {
            p.states[robot] = Some(*x);
        }
    }

    fn command(&mut self, robot: usize, c: &RobotCommand) {
        let (_, count) = self.command_allocs[robot];
        self.command_allocs[robot] = (c.allocations, count + 1);
        if let Some(p) = self.slot(c.answers_tick) {
            p.commands[robot] = Some(*c);
        }
    }

    fn past(&self, tick: u64) -> bool {
        self.highest_telemetry.is_some_and(|t| t >= tick + GIVE_UP_TICKS) || self.final_seen.is_some()
    }

    fn flush_timing(&mut self) -> std::io::Result<()> {
        use std::io::Write;
        match self.timing_csv.as_mut() {
            Some(w) => w.flush(),
            None => Ok(()),
        }
    }

    /// Hands every tick that is ready, in order, to `rec`; pushes what changed in the robots'
    /// watchdog status to `events`.
    fn finalize(
        &mut self,
        rec: &mut RunRecorder,
        out: &mut Recording,
        events: &mut Vec<(u64, &'static str, Option<u32>, String)>,
    ) {
        if !self.started {
            return;
        }
        while !self.finished {
            let Some(p) = self.pending.get(&self.next) else {
                // Every message of this tick was lost (the recorder fell behind by more than its
                // buffers): once the run is well past it, count it and move on.
                if self.closing && self.pending.is_empty() {
                    return;
                }
                if !self.past(self.next) && !self.closing {
                    return;
                }
                let resume = self.pending.keys().next().copied().unwrap_or(self.next + 1).max(self.next + 1);
                self.stats.missed += resume - self.next;
                while self.next < resume {
                    self.taken_at.remove(&self.next.saturating_sub(1));
                    self.next += 1;
                }
                continue;
            };
            // Wait for the next tick's telemetry too (it stamps when this tick's commands were
            // read), unless this was the last.
            let next_known = self.highest_telemetry.is_some_and(|t| t > self.next) || self.final_seen.is_some();
            let answered_or_given_up = next_known && p.commands.iter().all(Option::is_some)
                || self.highest_telemetry.is_some_and(|t| t >= self.next + 2)
                || self.final_seen.is_some_and(|(stopped, at)| stopped || at.elapsed() > Duration::from_millis(200))
                || self.closing;
            let complete = p.complete();
            let ready = if complete { answered_or_given_up } else { self.past(self.next) || self.closing };
            if !ready {
                return;
            }
            let p = self.pending.remove(&self.next).expect("present");
            if complete {
                self.record(rec, out, &p, events);
            } else {
                self.stats.missed += 1;
            }
            // Keep this tick's entry: the next tick's row reads it as "tick − 1"'s compute.
            self.taken_at.remove(&self.next.saturating_sub(1));
            self.next += 1;
        }
    }

    fn record(
        &mut self,
        rec: &mut RunRecorder,
        out: &mut Recording,
        p: &Pending,
        events: &mut Vec<(u64, &'static str, Option<u32>, String)>,
    ) {
        let t = p.telemetry.as_ref().expect("complete");
        let next_tick = self.taken_at.get(&(self.next + 1)).copied();
        let taken_next = next_tick.map(|(taken, _)| taken);
        let round_trip_max = self.take_robots(p, t, taken_next);
        self.h.plant_wake.record_ns(t.wake_latency_ns);
        if self.next > 0 {
            self.h.plant_compute.record_ns(t.previous_compute_ns as i64);
        }
        let late_total: u64 = t.late[..self.n].iter().map(|&l| l as u64).sum();
        let woke = t.deadline_ns as i64 + t.wake_latency_ns;
        let tick = cotransport_runtime::budget::TickTiming {
            tick: self.next,
            wake_ns: t.wake_latency_ns,
            before_publish_ns: t.published_ns as i64 - woke,
            round_trip_max_ns: round_trip_max,
            plant_compute_ns: next_tick.map_or(0, |(_, c)| c as i64),
            late: (late_total - self.last_late_total) as u32,
        };
        self.last_late_total = late_total;
        if let Some(w) = self.timing_csv.as_mut() {
            use std::io::Write;
            let _ = writeln!(
                w,
                "{},{},{},{},{},{}",
                tick.tick,
                tick.wake_ns,
                tick.before_publish_ns,
                tick.round_trip_max_ns,
                tick.plant_compute_ns,
                tick.late
            );
        }
        self.status_events(t, events);
        let load = LoadState { pose: Vector3::from(t.pose), velocity: Vector3::from(t.velocity) };
        out.visuals(self.next, &t.pose, &self.samples);
        let row = rec.record(&TickView {
            tick: self.next,
            t_s: t.t_s,
            load: &load,
            samples: &self.samples,
            applied: &self.applied,
            t_local_s: &self.t_local,
            // The commands go to the MCAP file as they arrive, not through the analysis.
            sent: &[],
            status: &self.status,
            telemetry: Some(t),
        });
        if let Some(r) = self.relay.as_mut() {
            cotransport_record::relay::fill_relay_tick(
                &mut r.tick,
                &row,
                &r.mask,
                t,
                &self.round_trips,
                self.stats.missed,
            );
            // A monitor is a convenience: the recording never waits for or fails on one.
            let _ = r.publisher.publish(&r.tick);
        }
        self.stats.ticks_recorded += 1;
        if t.flags & (RobotSample::FLAG_LAST | RobotSample::FLAG_STOP) != 0 {
            self.finished = true;
        }
        self.last_telemetry = p.telemetry.clone();
    }

    /// The tick's robots from its messages: each one's sample, applied command and local time
    /// for the analysis, and the round trips (and the controllers' wake-up and compute) into the
    /// histograms; `taken_next`: when the plant took the commands, from the next tick's
    /// telemetry. Returns the tick's largest round trip [ns].
    fn take_robots(&mut self, p: &Pending, t: &PlantTelemetry, taken_next: Option<u64>) -> i64 {
        let mut round_trip_max = 0i64;
        for (i, ((sample, applied), t_local)) in
            self.samples.iter_mut().zip(&mut self.applied).zip(&mut self.t_local).enumerate()
        {
            *sample = p.states[i].expect("complete");
            *applied = Vector3::from(t.applied_n[i]);
            *t_local = p.commands[i].map_or_else(|| self.s.robots[i].clock.read(t.t_s), |c| c.t_local_s);
            self.round_trips[i] = -1;
            // The answer to the run's last sample is never applied and waits behind the
            // plant's teardown: it is recorded, but not timed.
            let last = t.flags & (RobotSample::FLAG_LAST | RobotSample::FLAG_STOP) != 0;
            if let Some(c) = p.commands[i].as_ref().filter(|_| !last) {
                let rt = c.sent_ns as i64 - sample.published_ns as i64;
                self.round_trips[i] = rt;
                round_trip_max = round_trip_max.max(rt);
                self.h.round_trip.record_ns(rt);
                if i == 0 {
                    self.h.round_trip_first.record_ns(rt);
                }
                self.h.controller_wake.record_ns(c.wake_latency_ns);
                self.h.controller_compute.record_ns(c.sent_ns as i64 - c.received_ns as i64);
                if let Some(taken) = taken_next {
                    self.h.command_read.record_ns(taken as i64 - sample.published_ns as i64);
                }
            }
        }
        round_trip_max
    }

    /// What changed in the robots' watchdog status at this tick, as events: a robot into and
    /// out of safe mode, its first rejected command, its late commands (the first, then at
    /// growing intervals).
    fn status_events(&mut self, t: &PlantTelemetry, events: &mut Vec<(u64, &'static str, Option<u32>, String)>) {
        for (i, st) in self.status.iter_mut().enumerate() {
            let now = RobotStatus { safe: t.safe[i] != 0, late: t.late[i], rejected: t.rejected[i] };
            let robot = Some(i as u32 + 1);
            if now.safe && !st.safe {
                events.push((
                    self.next,
                    "safe-mode",
                    robot,
                    format!("robot {} in safe mode ({} commands missing)", i + 1, now.late),
                ));
            }
            if !now.safe && st.safe {
                events.push((self.next, "recovered", robot, format!("robot {} left safe mode", i + 1)));
            }
            if now.rejected > st.rejected && st.rejected == 0 {
                events.push((
                    self.next,
                    "rejected",
                    robot,
                    format!(
                        "robot {}: a command was rejected (NaN, infinite, over the limit, or naming another robot)",
                        i + 1
                    ),
                ));
            }
            if now.late > st.late && (st.late == 0 || now.late > st.late + 100 * (st.late / 100 + 1)) {
                events.push((self.next, "late", robot, format!("robot {}: {} late commands so far", i + 1, now.late)));
            }
            *st = now;
        }
    }

    /// No message will come any more (the recorder stops, or the plant is gone): records every
    /// complete tick it holds at once (the commands of the last ones never come), counts the
    /// incomplete ones as missed, and tells the monitors.
    fn close(
        &mut self,
        rec: &mut RunRecorder,
        out: &mut Recording,
        events: &mut Vec<(u64, &'static str, Option<u32>, String)>,
    ) {
        self.closing = true;
        self.finalize(rec, out, events);
        self.abandon();
    }

    /// The plant is gone: what is incomplete is counted as missed, and the monitors are told.
    fn abandon(&mut self) {
        if let Some(r) = self.relay.as_mut() {
            r.tick.flags |= RobotSample::FLAG_STOP;
            let _ = r.publisher.publish(&r.tick);
        }
        self.stats.missed += self.pending.values().filter(|p| p.telemetry.is_some()).count() as u64;
        self.pending.clear();
    }

    fn timing(&self) -> Timing {
        let last = self.last_telemetry.as_deref().copied().unwrap_or_default();
        let warmup = crate::config::WARMUP_TICKS;
        let counted = self.stats.ticks_recorded.saturating_sub(warmup + 1).max(1);
        let h = &self.h;
        Timing {
            plant_wake_latency_us: h.plant_wake.percentiles(),
            plant_compute_us: h.plant_compute.percentiles(),
            round_trip_us: h.round_trip.percentiles(),
            command_read_us: h.command_read.percentiles(),
            controller_wake_latency_us: h.controller_wake.percentiles(),
            controller_compute_us: h.controller_compute.percentiles(),
            allocations_per_tick: Allocations {
                plant: last.allocations as f64 / counted as f64,
                controller_max: self
                    .command_allocs
                    .iter()
                    .map(|&(a, answered)| a as f64 / answered.saturating_sub(warmup).max(1) as f64)
                    .fold(0.0, f64::max),
            },
            rt_granted: false,
            overruns: last.overruns,
            late_per_robot: last.late[..self.n].to_vec(),
            recorder_cpu: self.cpu.clone(),
            ..Default::default()
        }
    }
}

impl Histograms {
    fn tagged(&self) -> [(&'static str, &LatencyHistogram); 7] {
        [
            ("plant_wake", &self.plant_wake),
            ("plant_compute", &self.plant_compute),
            ("round_trip", &self.round_trip),
            ("round_trip_first", &self.round_trip_first),
            ("command_read", &self.command_read),
            ("controller_wake", &self.controller_wake),
            ("controller_compute", &self.controller_compute),
        ]
    }
}

/// Writes `text` to `path` through a temporary file and a rename, so a reader (or a kill)
/// never sees half a file.
fn write_atomic(path: &Path, text: &[u8]) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))
}

/// Writes this instance's timing snapshot: `timing.<instance>.json` and `.hlog` in `dir`.
fn snapshot(dir: &Path, instance: u32, seconds: f64, a: &Assembler<'_>) -> Result<Timing> {
    let timing = a.timing();
    write_atomic(
        &dir.join(format!("timing.{instance}.json")),
        (serde_json::to_string_pretty(&timing)? + "\n").as_bytes(),
    )?;
    let mut log = Vec::new();
    cotransport_runtime::stats::write_interval_log(&mut log, seconds, &a.h.tagged())?;
    write_atomic(&dir.join(format!("timing.{instance}.hlog")), &log)?;
    Ok(timing)
}

/// `cotransport record`: records the run of `cfg` into `out`, staging its large files in
/// `stage` if given ([`RecorderProcess`]'s steps).
pub fn record_main(cfg: &RunConfig, out: &Path, stage: Option<&Path>, instance: u32) -> Result<ExitCode> {
    run_process(RecorderProcess { cfg, out, stage, instance })
}

/// The recorder process of the run `cfg`: records the run until its last tick (or the plant's
/// end), then writes the summary.
///
/// Every instance writes its own part of the bag; a later instance (the launcher restarted a
/// dead recorder) starts its part after the last tick the earlier parts hold whole. The one
/// that ends the run writes the series from every part (cotransport_record::derive). Every
/// instance writes a timing snapshot every second, so a killed recorder loses only its last
/// moments (and the bag's last unfinished chunk, which `cotransport clean` cannot read back).
///
/// Its steps ([`Lifecycle`]): set up (the signals, the domain, the run directory, its
/// priority), connect to the plant's services, warm up (its files, [`RecorderFiles::open`], and
/// the monitors' relay: the warm-up samples themselves it skips), run until the plant's last
/// tick or a stop ([`record_until_done`]), report: write what is left ([`finish_recording`]).
pub struct RecorderProcess<'a> {
    cfg: &'a RunConfig,
    out: &'a Path,
    stage: Option<&'a Path>,
    instance: u32,
}

/// The recorder set up: what it records, and how.
pub struct RecorderSetUp<'a>(RecorderOptions<'a>);

/// The recorder connected to the plant's services.
pub struct RecorderConnected<'a> {
    o: RecorderOptions<'a>,
    ports: ObserverPorts,
}

/// The recorder with its files open.
pub struct RecorderReady<'a> {
    c: RecorderConnected<'a>,
    files: RecorderFiles<'a>,
}

/// What the recording came to: its files, to finish, and why it stopped early if it did.
pub struct RecorderOutcome<'a> {
    r: RecorderReady<'a>,
    stopped: Option<Stop>,
}

/// The recorder's parent, to tell the launcher's death (a new parent) from a stop.
static PARENT: std::sync::atomic::AtomicI32 = std::sync::atomic::AtomicI32::new(0);

impl<'a> Lifecycle for RecorderProcess<'a> {
    type SetUp = RecorderSetUp<'a>;
    type Connected = RecorderConnected<'a>;
    type Ready = RecorderReady<'a>;
    type Outcome = RecorderOutcome<'a>;

    /// The launcher's death (SIGTERM from the kernel, or a new parent) and a SIGTERM of its own
    /// stop the recorder cleanly once it records: it records what it holds and finishes its
    /// files. (While it connects, SIGTERM ends it at once: there is nothing to finish.)
    fn set_up(self) -> Result<RecorderSetUp<'a>> {
        // SAFETY: getppid has no preconditions.
        PARENT.store(unsafe { libc::getppid() }, std::sync::atomic::Ordering::Relaxed);
        die_with_parent(libc::SIGTERM);
        // SAFETY: setting a signal disposition; the recorder ends with the run, not the terminal.
        unsafe { libc::signal(libc::SIGINT, libc::SIG_IGN) };
        let (cfg, out) = (self.cfg, self.out);
        let (s, placement) = (&cfg.scenario, &cfg.placement);
        let domain = config_domain(cfg)?;
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        recorder_priority(placement)?;
        Ok(RecorderSetUp(RecorderOptions {
            domain,
            dir: out,
            stage: self.stage,
            instance: self.instance,
            scenario: s,
            mode: placement.mode.name(),
            connect_wait: Duration::from_secs_f64(cfg.connect_timeout_s),
            plant_timeout: Duration::from_secs_f64(cfg.plant_timeout_s.max(3.0)),
            connected: catch_recorder_signals,
            stop: Box::new(stop_or_orphaned),
            foxglove: placement.foxglove,
            bag_split_mib: placement.bag_split_mib,
        }))
    }

    /// The plant's services (no plant is the run's wiring: exit 2).
    fn connect(RecorderSetUp(o): RecorderSetUp<'a>) -> Result<RecorderConnected<'a>> {
        let ports = ObserverPorts::open(&o.domain, "recorder", o.scenario.robots.len(), o.connect_wait).map_err(
            |e| match e {
                t @ TransportError::NoPlant { .. } => anyhow::Error::new(ConfigError::Wiring(t)),
                t => anyhow::Error::new(t),
            },
        )?;
        (o.connected)();
        Ok(RecorderConnected { o, ports })
    }

    /// Its files, then the monitors' relay (without one, the recording is not affected).
    fn warm_up(c: RecorderConnected<'a>) -> Result<RecorderReady<'a>> {
        let mut files = RecorderFiles::open(&c.o)?;
        if let Ok(publisher) = RelayPublisher::create(&c.ports, &c.o.domain).inspect_err(|e| {
            eprintln!("warning: no relay for monitors ({e}); the recording is not affected");
        }) {
            files.assembler.relay = Some(Relay { publisher, tick: Box::default(), mask: c.o.scenario.contact.mask() });
        }
        Ok(RecorderReady { c, files })
    }

    fn run(mut r: RecorderReady<'a>) -> Result<RecorderOutcome<'a>> {
        let stopped = record_until_done(&r.c.o, &r.c.ports, &mut r.files)?;
        Ok(RecorderOutcome { r, stopped })
    }

    fn report(o: RecorderOutcome<'a>) -> Result<ExitCode> {
        let RecorderOutcome { r: RecorderReady { c: RecorderConnected { o, ports }, files }, stopped } = o;
        finish_recording(&o, files, stopped)?;
        drop(ports);
        Ok(ExitCode::SUCCESS)
    }
}

/// Once connected, SIGINT, SIGTERM and SIGHUP stop the recorder cleanly: the kernel sends
/// SIGHUP (then SIGCONT) to a stopped recorder whose launcher died, its process group orphaned.
/// SIGINT stays ignored (the terminal's Ctrl-C would stop it).
fn catch_recorder_signals() {
    catch_stop_signals();
    // SAFETY: setting signal dispositions to a handler that only stores to atomics.
    unsafe {
        libc::signal(libc::SIGINT, libc::SIG_IGN);
        libc::signal(libc::SIGHUP, on_signal as *const () as libc::sighandler_t);
    }
}

/// Whether to stop before the run's last tick: the launcher died (a new parent) or asked.
fn stop_or_orphaned() -> Option<Stop> {
    // SAFETY: getppid has no preconditions.
    if unsafe { libc::getppid() } != PARENT.load(std::sync::atomic::Ordering::Relaxed) {
        Some(Stop::Orphaned)
    } else {
        stop_requested().then_some(Stop::Asked)
    }
}

/// The recorder's priority: normal scheduling at the highest share (nice −20), so that a loaded
/// machine's normal-priority programs cannot starve it and it stays below the kernel's own
/// softirq and I/O threads, which a SCHED_FIFO recorder starved (docs/RUNTIME.md, "Real time and
/// placement"); SCHED_FIFO only when `--recorder-priority` asks.
fn recorder_priority(placement: &Placement) -> Result<()> {
    if placement.recorder_priority.is_some() {
        let req =
            RtRequest { core: None, fifo_priority: placement.recorder_priority, lock_memory: false, require: false };
        apply_real_time(&req, "recorder")?;
        return Ok(());
    }
    // SAFETY: plain system call on this process.
    if unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, RECORDER_NICE) } != 0 {
        eprintln!(
            "warning: recorder: nice {RECORDER_NICE} refused ({}); normal priority",
            std::io::Error::last_os_error()
        );
    }
    Ok(())
}

/// What a recorder writes into: the analysis, the bag's part, the assembler (with the timing
/// series) and where they go.
struct RecorderFiles<'a> {
    /// Where the files are written during the run (the staging directory, or the run directory).
    work: PathBuf,
    rec: RunRecorder,
    out: Recording,
    assembler: Assembler<'a>,
    timing_path: PathBuf,
    cpu: PhaseCpu,
}

impl<'a> RecorderFiles<'a> {
    /// The staging directory (if any) and its note of the run directory, the bag's part, the
    /// live view's tap, `timing.csv` and the assembler; a restarted recorder's part starts
    /// after what its predecessors' parts hold.
    fn open(o: &RecorderOptions<'a>) -> Result<Self> {
        let s = o.scenario;
        let work = o.stage.unwrap_or(o.dir).to_path_buf();
        std::fs::create_dir_all(o.dir).with_context(|| format!("creating {}", o.dir.display()))?;
        if let Some(stage) = o.stage {
            // In /dev/shm, which every user may write to: the user's own private directory, and
            // in it the run's, which names the run directory its files belong to (a rescue after
            // a crash moves them there).
            if o.domain.stage_dir() == stage {
                o.domain.create_stage_dir()?;
            } else {
                cotransport_runtime::domain::private_dir(stage)?;
            }
            let dir = std::fs::canonicalize(o.dir).with_context(|| format!("resolving {}", o.dir.display()))?;
            let marker = stage.join(crate::domains::DESTINATION);
            std::fs::write(&marker, format!("{}\n", dir.display()))
                .with_context(|| format!("writing {}", marker.display()))?;
        }
        let rejoin = o.instance > 1;
        // The analysis feeds the monitors and the summary; the series' text is derived from the
        // bag when the run ends (cotransport_record::derive), not made while the loops run.
        let rec = RunRecorder::new(s, o.mode, None)?;
        // The bag's earlier parts end where their writer died (the repair keeps complete chunks
        // only): this part starts after the last tick they hold whole, from the history the
        // services replay to a new subscriber.
        let resume_after = if rejoin {
            // A killed predecessor's timing.csv may end in half a row.
            crate::domains::repair_timing(&work)
                .with_context(|| format!("repairing {} before appending", work.join("timing.csv").display()))?;
            let earlier: Vec<PathBuf> = cotransport_record::bag::bag_files(&work)
                .with_context(|| format!("reading {}", work.display()))?
                .into_iter()
                .filter(|p| {
                    let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
                    cotransport_record::bag::part_of(name).is_some_and(|(instance, _)| instance < o.instance)
                })
                .collect();
            cotransport_record::bag::last_tick_held(&earlier, s.robots.len(), s.period_s)
        } else {
            None
        };
        let out = open_bag(o, &work)?;
        let timing_path = work.join("timing.csv");
        let timing_csv = if rejoin && timing_path.exists() {
            std::fs::OpenOptions::new().append(true).open(&timing_path)
        } else {
            std::fs::File::create(&timing_path)
        }
        .with_context(|| format!("opening {}", timing_path.display()))?;
        let mut timing_csv = std::io::BufWriter::new(timing_csv);
        if !rejoin || timing_path.metadata().map(|m| m.len() == 0).unwrap_or(true) {
            use std::io::Write;
            writeln!(timing_csv, "{TIMING_HEADER}").with_context(|| format!("writing {}", timing_path.display()))?;
        }
        let mut assembler = Assembler::new(s, Some(timing_csv));
        assembler.start_after = resume_after;
        Ok(Self { work, rec, out, assembler, timing_path, cpu: PhaseCpu::default() })
    }
}

/// The bag's part of this recorder instance, with the live view's tap if one is asked for.
fn open_bag(o: &RecorderOptions<'_>, work: &Path) -> Result<Recording> {
    let s = o.scenario;
    let mcap_path = work.join(cotransport_record::bag::file_name(o.instance));
    let (period, instance) = (s.period_s.to_string(), o.instance.to_string());
    let mut bag = BagWriter::create(
        &mcap_path,
        s,
        &[
            ("scenario", s.name.as_str()),
            ("domain", o.domain.id()),
            ("mode", o.mode),
            ("period_s", period.as_str()),
            ("recorder_instance", instance.as_str()),
            ("scenario_toml", s.text.as_str()),
        ],
    )
    .with_context(|| format!("creating {}", mcap_path.display()))?;
    if o.bag_split_mib > 0 {
        bag.split_files(o.bag_split_mib << 20, o.instance);
    }
    if let Some(addr) = o.foxglove {
        // The launcher checked the address before the start; a port taken since is said, and
        // the recording goes on without its live view.
        match live_tap(addr, &bag, s.period_s) {
            Ok(tap) => bag.set_tap(Box::new(tap)),
            Err(e) => eprintln!("warning: no live view: {e:#}; the recording is not affected"),
        }
    }
    Recording::start(bag, &mcap_path)
}

/// The faults planned for a run, as the events logged at their ticks, in tick order.
fn planned_faults(s: &Scenario) -> Vec<(u64, String)> {
    let mut planned: Vec<(u64, String)> = s
        .faults
        .iter()
        .map(|f| {
            let robot = f.robot().map_or(String::new(), |r| format!(" of robot {r}"));
            (f.at_tick(s.period_s), format!("{}{robot} injected", f.kind().name()))
        })
        .collect();
    planned.sort();
    planned
}

/// Takes everything waiting in the subscribers into a fresh inbox — a copy of each message,
/// every stream within microseconds of the others — and says whether anything came. Behind
/// (paused, starved of CPU), the recorder then loses whole ticks (the oldest, beyond its
/// buffers) and records the others whole; working through one stream while the others were
/// being overwritten left every tick of its backlog incomplete, and it never caught up. A
/// restarted recorder skips what the bag's earlier parts hold (`resume_after`): the history the
/// services replay to it is not recorded twice.
fn drain(ports: &ObserverPorts, n: usize, resume_after: Option<u64>, inbox: &mut Inbox) -> bool {
    let new = |tick: u64| resume_after.is_none_or(|last| tick > last);
    let mut got = false;
    let _ = ports.drain_telemetry(usize::MAX, |t| {
        got = true;
        if t.flags & RobotSample::FLAG_WARMUP == 0 && new(t.tick) {
            inbox.telemetry.push(*t);
        }
    });
    for i in 0..n {
        let _ = ports.drain_states(i, usize::MAX, |x| {
            got = true;
            if x.flags & RobotSample::FLAG_WARMUP == 0 && new(x.tick) {
                inbox.states.push((i, *x));
            }
        });
        let _ = ports.drain_commands(i, usize::MAX, |c| {
            got = true;
            // A command that names another robot than its service's is the plant's to reject
            // (its telemetry counts it, `/events` says so); the bag's channels are per robot,
            // so it is not recorded (a rogue peer's all-zero command once made the whole
            // recording unreadable: robot 0 has no channel).
            let addressed = c.robot as usize == i + 1;
            if addressed && c.answers_tick != RobotCommand::WARMUP && new(c.answers_tick) {
                inbox.commands.push((i, *c));
            }
        });
    }
    got
}

/// Logs the planned faults due by tick `next` and the watchdog's events to the bag's `/events`.
fn log_events(
    out: &mut Recording,
    planned: &mut Vec<(u64, String)>,
    events: &mut Vec<(u64, &'static str, Option<u32>, String)>,
    next: u64,
    period_s: f64,
) {
    while planned.first().is_some_and(|(k, _)| *k <= next) {
        let (k, text) = planned.remove(0);
        out.event(k, period_s, "fault", None, &text);
    }
    for (k, kind, robot, text) in events.drain(..) {
        out.event(k, period_s, kind, robot, &text);
    }
}

/// The recorder's loop: every 2 ms, drains the subscribers, assembles and records the ticks
/// that are whole, logs the planned faults and the watchdog's events, and writes a timing
/// snapshot every second; until the plant's last tick, a stop (returned), or the plant's end
/// (a paused plant is waited for).
fn record_until_done(
    o: &RecorderOptions<'_>,
    ports: &ObserverPorts,
    f: &mut RecorderFiles<'_>,
) -> Result<Option<Stop>> {
    let (s, n) = (o.scenario, o.scenario.robots.len());
    let (a, rec, out, cpu) = (&mut f.assembler, &mut f.rec, &mut f.out, &mut f.cpu);
    let mut planned = planned_faults(s);
    let (mut last_activity, mut last_flush, mut last_snapshot) = (Instant::now(), Instant::now(), Instant::now());
    let mut events: Vec<(u64, &'static str, Option<u32>, String)> = Vec::new();
    let mut status: Option<PlantStatus> = None;
    while !a.finished {
        std::thread::sleep(Duration::from_millis(2));
        // Asked before the drain: what reached the buffers until now is recorded.
        let stop = (o.stop)();
        let t0 = thread_cpu_ns();
        let mut inbox = out.inbox();
        let got = drain(ports, n, a.start_after, &mut inbox);
        let t1 = thread_cpu_ns();
        cpu.drain += t1 - t0;
        inbox.telemetry.iter().for_each(|t| a.telemetry(t));
        inbox.states.iter().for_each(|(i, x)| a.state(*i, x));
        inbox.commands.iter().for_each(|(i, c)| a.command(*i, c));
        // The bag thread writes them; the drawn topics and events of the ticks they complete
        // follow them there.
        out.messages(inbox);
        if got {
            last_activity = Instant::now();
        }
        if stop.is_some() {
            a.close(rec, out, &mut events);
        }
        a.finalize(rec, out, &mut events);
        cpu.assemble += thread_cpu_ns() - t1;
        log_events(out, &mut planned, &mut events, a.next, s.period_s);
        if let Some(why) = stop {
            let text = match why {
                Stop::Orphaned => "the launcher is gone: the recorder finished its files",
                Stop::Asked => "the recorder was stopped (SIGTERM): its files end here",
            };
            out.event(a.next, s.period_s, "recorder-stop", None, text);
            return Ok(Some(why));
        }
        let t3 = thread_cpu_ns();
        if last_flush.elapsed() > Duration::from_millis(50) {
            a.flush_timing().with_context(|| format!("writing {}", f.timing_path.display()))?;
            last_flush = Instant::now();
        }
        if last_snapshot.elapsed() > Duration::from_secs(1) {
            cpu.bag = out.cpu_ns();
            a.cpu = Some(cpu.summary(a.stats.ticks_recorded));
            snapshot(&f.work, o.instance, s.duration_s, a)?;
            last_snapshot = Instant::now();
        }
        cpu.flush += thread_cpu_ns() - t3;
        if !a.finished && last_activity.elapsed() > o.plant_timeout {
            // A paused plant (its process stopped, its host stalled) is waited for; only a
            // plant that is gone ends the recording.
            if status.is_none() {
                status = PlantStatus::open(&o.domain);
            }
            if status.as_ref().is_some_and(PlantStatus::plant_alive) {
                last_activity = Instant::now();
                continue;
            }
            a.close(rec, out, &mut events);
            for (k, kind, robot, text) in events.drain(..) {
                out.event(k, s.period_s, kind, robot, &text);
            }
            out.event(a.next, s.period_s, "plant-lost", None, "no telemetry: the plant is gone");
            break;
        }
    }
    Ok(None)
}

/// After the loop: the bag's part finished, the timing snapshot, and — unless the launcher
/// stopped this recorder to start the next one — the series from every part of the bag, the
/// files moved into the run directory, the bag's `metadata.yaml`, the summary and the timing
/// figures. A bag that could not be written whole is an error after all of that.
fn finish_recording(o: &RecorderOptions<'_>, f: RecorderFiles<'_>, stopped: Option<Stop>) -> Result<PathBuf> {
    let s = o.scenario;
    let RecorderFiles { work, mut rec, out, assembler: mut a, mut cpu, timing_path } = f;
    a.flush_timing().with_context(|| format!("writing {}", timing_path.display()))?;
    let (messages, bag_error, bag_cpu_ns) = out.finish();
    a.stats.mcap_messages = messages;
    cpu.bag = bag_cpu_ns;
    a.cpu = Some(cpu.summary(a.stats.ticks_recorded));
    let timing = snapshot(&work, o.instance, s.duration_s, &a)?;
    rec.summary_mut().add_late(timing.late_per_robot.iter().map(|&l| l as u64).sum());
    let mut summary = rec.finish().with_context(|| format!("analysing the run in {}", work.display()))?;
    if stopped == Some(Stop::Asked) {
        // The launcher lives and starts the next recorder, which writes the next part of the bag
        // and, at the run's end, the series from every part.
        anyhow::bail!(
            "stopped by SIGTERM: {} ends at tick {} and stays in {} for the next recorder",
            cotransport_record::bag::file_name(o.instance),
            a.next.saturating_sub(1),
            work.display()
        );
    }
    // The series from the bag, every part of it (a restarted recorder's too), now that the loops
    // are done (docs/RECORDING.md, "The series come from the bag").
    let t0 = thread_cpu_ns();
    let parts = cotransport_record::bag::bag_files(&work).with_context(|| format!("reading {}", work.display()))?;
    // A killed predecessor's part ends mid-chunk: its complete chunks are what it kept.
    crate::domains::repair_bag_parts(&parts)
        .with_context(|| format!("repairing the bag's parts in {}", work.display()))?;
    let derived = cotransport_record::derive::series_from_bag(&parts, s, o.mode, &work)
        .with_context(|| format!("writing the series in {} from the bag", work.display()))?;
    cpu.series_after = thread_cpu_ns() - t0 + derived.writer_cpu_ns;
    a.cpu = Some(cpu.summary(a.stats.ticks_recorded));
    let timing = snapshot(&work, o.instance, s.duration_s, &a)?;
    if let Some(stage) = o.stage {
        crate::domains::unstage(stage, o.dir)?;
    }
    // The bag's parts are all in the run directory now: list them, as rosbag2 lists a split bag.
    let (period, robots, truth) =
        (s.period_s.to_string(), s.robots.len().to_string(), summary.ground_truth.to_string());
    cotransport_record::bag::write_metadata(
        o.dir,
        &[
            ("scenario", s.name.as_str()),
            ("mode", o.mode),
            ("period_s", period.as_str()),
            ("robots", robots.as_str()),
            ("ground_truth", truth.as_str()),
        ],
    )
    .with_context(|| format!("writing the bag's metadata.yaml in {}", o.dir.display()))?;
    summary.timing = Some(timing.clone());
    summary.recorder = Some(RecorderSummary {
        ticks_recorded: a.stats.ticks_recorded,
        missed: a.stats.missed,
        mcap_messages: Some(a.stats.mcap_messages),
        ..RecorderSummary::default()
    });
    cotransport_record::output::write_summary(o.dir, None, &summary)?;
    if o.instance <= 1 {
        let (json, hlog) = (o.dir.join("timing.json"), o.dir.join("timing.hlog"));
        std::fs::write(&json, serde_json::to_string_pretty(&timing)? + "\n")
            .with_context(|| format!("writing {}", json.display()))?;
        let mut log = std::fs::File::create(&hlog).with_context(|| format!("creating {}", hlog.display()))?;
        cotransport_runtime::stats::write_interval_log(&mut log, s.duration_s, &a.h.tagged())
            .with_context(|| format!("writing {}", hlog.display()))?;
    }
    if let Some(e) = bag_error {
        // The error names the file it failed on: with a split bag, not always the first.
        return Err(anyhow::Error::new(e).context(format!(
            "the bag's part of recorder {} in {} is incomplete",
            o.instance,
            o.dir.display()
        )));
    }
    Ok(o.dir.join("summary.json"))
}
