//! What a run leaves behind, the same for the simulator and the real-time recorder: per-tick
//! analysis (desired pose, set points, contact angle, squeeze component), the time series as
//! CSV, and the summary JSON.
//!
//! Files in a run directory:
//! - `load.csv`: one row per tick: `tick, t_s`, the load pose and velocity, the nominal desired
//!   pose (a robot with no skew), the tracking error, the deviation from the desired path and
//!   the squeeze error.
//! - `robots.csv`: one row per tick and robot (1-based `robot`): its sample (`x`, `v`, `f`),
//!   the command applied during the step (`cmd`), its set point turned to the world (`fsd`),
//!   its desired pose at its local time (`xdes`), the contact-angle deviation, its block of the
//!   squeeze component (`fs`), its local time, and its watchdog status (`safe`, and the
//!   `late` and `rejected` commands so far).
//! - `summary.json`: see [`Summary`].
//!
//! Numbers are written in the shortest form that reads back to the same `f64` (zmij, the same text as ryu), so two
//! runs that computed the same numbers write the same bytes.

use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::Path;

use cotransport_core::transport::BridgeReport;
use cotransport_core::RobotSample;
use cotransport_kinematics::{inward_normal, Grasp, Planar};
use cotransport_plant::LoadState;
use cotransport_scenario::RobotId;
use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

use crate::faults::FaultOutcome;
use crate::incidents::Incident;
pub use crate::table::Table;
use crate::timing::Timing;
use cotransport_plant::observe::{Observer, TickView};
use cotransport_scenario::scenario::Scenario;

/// Header of `load.csv`.
pub const LOAD_HEADER: &str =
    "tick,t_s,theta,x,y,theta_dot,x_dot,y_dot,theta_des,x_des,y_des,tracking_error_m,path_deviation_m,squeeze_error_n";
/// Header of `robots.csv`.
pub const ROBOTS_HEADER: &str = "tick,t_s,robot,x_theta,x_x,x_y,v_theta,v_x,v_y,f_tau,f_x,f_y,cmd_tau,cmd_x,cmd_y,fsd_tau,fsd_x,fsd_y,xdes_theta,xdes_x,xdes_y,contact_angle_deg,fs_tau,fs_x,fs_y,t_local_s,safe,late,rejected";

/// One robot's analysed signals at one tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RobotRow {
    /// Its sample.
    pub sample: RobotSample,
    /// The command applied during `[t_k, t_{k+1})`.
    pub applied: Planar,
    /// Its set point in the world at its wrist angle.
    pub setpoint_world: Planar,
    /// Its desired pose at its local time.
    pub desired: Planar,
    /// Angle between its sampled force and its inward normal [deg] (NaN for a zero force).
    pub contact_angle_deg: f64,
    /// Its block of the squeeze component `f_s` of the stacked sampled force.
    pub squeeze: Planar,
    /// Its local time [s].
    pub t_local_s: f64,
    /// Its watchdog status.
    pub status: cotransport_plant::observe::RobotStatus,
}

/// The analysed tick.
#[derive(Clone, Copy, Debug)]
pub struct TickRow<'a> {
    /// Tick `k`.
    pub tick: u64,
    /// `t_k` [s].
    pub t_s: f64,
    /// The load.
    pub load: LoadState,
    /// The nominal desired load pose at `t_k`.
    pub desired: Planar,
    /// ‖p_c − p_des‖ [m].
    pub tracking_error_m: f64,
    /// ‖f_s − f_sd‖ over the stacked coupled components [N].
    pub squeeze_error_n: f64,
    /// Distance of the load from the desired geometric path [m].
    pub path_deviation_m: f64,
    /// Per robot.
    pub robots: &'a [RobotRow],
}

/// Turns what crossed the wires at a tick into the quantities the paper plots. Knows the whole
/// scenario (it is an observer, never a controller).
#[derive(Clone, Debug)]
pub struct Analysis {
    scenario: Scenario,
    grasp: Grasp,
    mask: Planar,
    force: Vec<Planar>,
    squeeze: Vec<Planar>,
    rows: Vec<RobotRow>,
}

impl Analysis {
    /// The analysis for `scenario`.
    pub fn new(scenario: &Scenario) -> Self {
        let n = scenario.robots.len();
        Self {
            grasp: scenario.grasp(),
            mask: scenario.contact.mask(),
            scenario: scenario.clone(),
            force: vec![Vector3::zeros(); n],
            squeeze: vec![Vector3::zeros(); n],
            rows: vec![RobotRow::default(); n],
        }
    }

    /// Analyses one tick.
    pub fn analyse(&mut self, v: &TickView<'_>) -> TickRow<'_> {
        let theta = v.load.pose[0];
        for (f, s) in self.force.iter_mut().zip(v.samples) {
            *f = s.force();
        }
        self.grasp.squeeze_component_into(theta, &self.force, &mut self.squeeze);
        let mut sq_err2 = 0.0;
        for (i, row) in self.rows.iter_mut().enumerate() {
            let s = &v.samples[i];
            let wrist = s.position[0];
            let f = s.force();
            let fsd = self.scenario.setpoint_world(i, wrist);
            let normal = inward_normal(wrist, &self.scenario.robots[i].body.attach_m);
            let ft = Vector2::new(f[1], f[2]);
            // atan2 of the cross and dot products: accurate near 0° (acos is not).
            let angle =
                if ft.norm() > 0.0 { ft.perp(&normal).abs().atan2(ft.dot(&normal)).to_degrees() } else { f64::NAN };
            sq_err2 += (self.squeeze[i] - fsd.component_mul(&self.mask)).norm_squared();
            *row = RobotRow {
                sample: *s,
                applied: v.applied[i],
                setpoint_world: fsd,
                desired: self.scenario.robot_trajectory(i).desired(v.t_local_s[i]),
                contact_angle_deg: angle,
                squeeze: self.squeeze[i],
                t_local_s: v.t_local_s[i],
                status: v.status[i],
            };
        }
        let desired = self.scenario.trajectory.pose(v.t_s);
        TickRow {
            tick: v.tick,
            t_s: v.t_s,
            load: *v.load,
            desired,
            tracking_error_m: (v.load.pose.fixed_rows::<2>(1) - desired.fixed_rows::<2>(1)).norm(),
            squeeze_error_n: sq_err2.sqrt(),
            path_deviation_m: self.scenario.trajectory.path_distance(&Vector2::new(v.load.pose[1], v.load.pose[2])),
            robots: &self.rows,
        }
    }
}

/// What the recorder of a real-time run saw (`recorder` in the summary), as the launcher
/// completes it from the series it finds (docs/DESIGN.md, "Lose nothing").
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct RecorderSummary {
    /// Ticks written to the series.
    pub ticks_recorded: u64,
    /// Ticks the plant ran (absent when the recorder wrote its own summary).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ticks_run: Option<u64>,
    /// Ticks that ran but are not in the series.
    pub missed: u64,
    /// The missing ticks as inclusive ranges `[first, last]`.
    #[serde(default)]
    pub gaps: Vec<[u64; 2]>,
    /// Restarts of the recorder (absent when the recorder wrote its own summary).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restarts: Option<u32>,
    /// Messages in the MCAP file(s) (`null` when a rescued recording could not be counted).
    pub mcap_messages: Option<u64>,
}

/// Where the controllers over Zenoh were reached (`transport` in the summary; docs/ZENOH.md).
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct TransportSummary {
    /// The robots whose controllers ran over Zenoh.
    pub zenoh_robots: Vec<RobotId>,
    /// The plant's listening endpoints.
    pub listen: Vec<String>,
    /// The endpoint each remote controller connected to.
    pub connect: Vec<String>,
    /// What each robot's bridge forwarded.
    pub bridges: Vec<BridgeReport>,
    /// Whether the links were mutual TLS with access control by identity (`false`:
    /// `--insecure`, plain TCP that admits any peer; docs/ZENOH.md, "Nobody gets in"). Absent
    /// in a summary from before the links were secured: they were plain TCP then.
    #[serde(default)]
    pub secure: bool,
}

/// The run summary (`summary.json`): the same keys for simulated and real-time runs. Maxima
/// run over all robots and over samples `k ≥ 2` (samples 0 and 1 carry `f = 0`). The figures
/// of the load (its final pose, the tracking error, the path deviation, the squeeze error,
/// which needs the load's angle) need a plant that knows it; without its ground truth
/// (`ground_truth: false`: hardware, docs/RUNTIME.md "Your own hardware") they are `null`
/// (NaN in memory), and the figures of the robots' own readings remain.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// `sim`, or the real-time mode (`lockstep`, `free`).
    pub mode: String,
    /// Control scheme.
    pub law: String,
    /// Contact model.
    pub contact_model: String,
    /// Number of robots.
    pub robots: usize,
    /// Period [s].
    pub period_s: f64,
    /// Ticks run.
    pub ticks: u64,
    /// Commands that did not answer the previous sample in time (all robots).
    pub late_commands: u64,
    /// Load pose `[θ, x, y]` at the last sample.
    #[serde(deserialize_with = "null_as_nan3")]
    pub final_load_pose: [f64; 3],
    /// Nominal desired pose at the last sample.
    pub final_desired_pose: [f64; 3],
    /// Largest ‖p_c − p_des‖ [m].
    #[serde(deserialize_with = "null_as_nan")]
    pub max_tracking_error_m: f64,
    /// ‖p_c − p_des‖ at the last sample [m].
    #[serde(deserialize_with = "null_as_nan")]
    pub final_tracking_error_m: f64,
    /// RMS of ‖p_c − p_des‖ [m].
    #[serde(deserialize_with = "null_as_nan")]
    pub rms_tracking_error_m: f64,
    /// Largest distance of the load from the desired geometric path, whatever the timing [m].
    #[serde(deserialize_with = "null_as_nan")]
    pub max_path_deviation_m: f64,
    /// Largest angle between a sampled contact force and its inward normal [deg].
    pub max_contact_angle_deg: f64,
    /// Largest ‖f_i − f_sd,i‖ [N].
    pub max_force_error_n: f64,
    /// Largest ‖f_i − f_sd,i‖ at the last sample [N].
    pub final_force_error_n: f64,
    /// Largest ‖f_s − f_sd‖ [N].
    #[serde(deserialize_with = "null_as_nan")]
    pub max_squeeze_error_n: f64,
    /// ‖f_s − f_sd‖ at the last sample [N].
    #[serde(deserialize_with = "null_as_nan")]
    pub final_squeeze_error_n: f64,
    /// The plant knew the load (a simulation): `false` for hardware without ground truth,
    /// whose load figures are then `null` (type docs).
    #[serde(default = "complete_by_default")]
    pub ground_truth: bool,
    /// Real-time timing figures (absent for the simulator).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timing: Option<Timing>,
    /// What the recorder saw (absent for the simulator).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recorder: Option<RecorderSummary>,
    /// The injected faults and what became of them (absent without faults).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub faults: Option<Vec<FaultOutcome>>,
    /// Robots whose controllers ran over Zenoh and what their bridges forwarded (absent when
    /// every controller used iceoryx2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transport: Option<TransportSummary>,
    /// What happened to the run, injected or not: safe-mode episodes, controller stalls,
    /// restarts, plant stalls (see [`crate::incidents`]), in the order they began. A summary
    /// written before incidents were derived reads as none.
    #[serde(default)]
    pub incidents: Vec<Incident>,
    /// Every tick that ran is in the series (`false`: the recorder missed some, listed in
    /// `recorder.gaps`; every figure above then covers only the recorded ticks).
    #[serde(default = "complete_by_default")]
    pub complete: bool,
    /// Why the run ended before its last planned tick, when it did: its launcher died and
    /// `cotransport clean` rebuilt this summary from the rescued series (`ticks` is then the
    /// ticks run up to the death; the ticks after it were never run, never recorded).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interrupted: Option<String>,
}

fn complete_by_default() -> bool {
    true
}

/// A figure that may be unknown: `null` (how serde_json writes NaN) reads as NaN.
pub(crate) fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// [`null_as_nan`] for a pose.
fn null_as_nan3<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 3], D::Error> {
    Ok(<[Option<f64>; 3]>::deserialize(d)?.map(|v| v.unwrap_or(f64::NAN)))
}

/// The ranges `[first, last]` of the ticks `0 .. ticks_run` that are not in `recorded` (the
/// series' tick column, ascending), in order.
pub fn missing_ranges(recorded: &[f64], ticks_run: u64) -> Vec<[u64; 2]> {
    let mut runs = Vec::new();
    recorded.iter().for_each(|&t| crate::series::extend_runs(&mut runs, t as u64));
    crate::series::missing_from_runs(&runs, ticks_run)
}

impl Summary {
    /// The summary of the run directory `dir` (its `summary.json`). A directory that is not a
    /// run's is a usage error (exit 2) that says which directories are.
    pub fn read_run_dir(dir: &Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(dir.join("summary.json")).map_err(|e| {
            cotransport_scenario::UsageError(format!(
                "{} is not a run directory ({e} reading its summary.json; `cotransport run` and `cotransport sim` make them, see --out)",
                dir.display()
            ))
        })?;
        Ok(serde_json::from_str(&text).map_err(|e| {
            cotransport_scenario::UsageError(format!(
                "{}/summary.json is not a cotransport summary: {e}",
                dir.display()
            ))
        })?)
    }
}

/// Accumulates the summary tick by tick.
#[derive(Clone, Debug)]
pub struct SummaryBuilder {
    s: Summary,
    sum_sq: f64,
    counted: u64,
}

impl SummaryBuilder {
    /// An empty summary for `scenario` run in `mode`.
    pub fn new(scenario: &Scenario, mode: &str) -> Self {
        Self {
            s: Summary {
                scenario: scenario.name.clone(),
                mode: mode.to_string(),
                law: scenario.law.name().to_string(),
                contact_model: scenario.contact.name().to_string(),
                robots: scenario.robots.len(),
                period_s: scenario.period_s,
                ticks: 0,
                late_commands: 0,
                final_load_pose: [0.0; 3],
                final_desired_pose: [0.0; 3],
                max_tracking_error_m: 0.0,
                final_tracking_error_m: 0.0,
                rms_tracking_error_m: 0.0,
                max_path_deviation_m: 0.0,
                max_contact_angle_deg: 0.0,
                max_force_error_n: 0.0,
                final_force_error_n: 0.0,
                max_squeeze_error_n: 0.0,
                final_squeeze_error_n: 0.0,
                ground_truth: true,
                timing: None,
                recorder: None,
                faults: None,
                transport: None,
                incidents: Vec::new(),
                complete: true,
                interrupted: None,
            },
            sum_sq: 0.0,
            counted: 0,
        }
    }

    /// Adds one analysed tick.
    pub fn add(&mut self, row: &TickRow<'_>) {
        let s = &mut self.s;
        s.ticks += 1;
        // A plant without ground truth gives the load as NaN (docs/RUNTIME.md, "Your own hardware").
        s.ground_truth &= row.load.pose.iter().all(|v| v.is_finite());
        s.final_load_pose = row.load.pose.into();
        s.final_desired_pose = row.desired.into();
        s.final_tracking_error_m = row.tracking_error_m;
        s.final_squeeze_error_n = row.squeeze_error_n;
        s.final_force_error_n =
            row.robots.iter().map(|r| (r.sample.force() - r.setpoint_world).norm()).fold(0.0, f64::max);
        if row.tick < 2 {
            return;
        }
        self.counted += 1;
        self.sum_sq += row.tracking_error_m * row.tracking_error_m;
        s.max_tracking_error_m = s.max_tracking_error_m.max(row.tracking_error_m);
        s.max_squeeze_error_n = s.max_squeeze_error_n.max(row.squeeze_error_n);
        s.max_path_deviation_m = s.max_path_deviation_m.max(row.path_deviation_m);
        s.max_force_error_n = s.max_force_error_n.max(s.final_force_error_n);
        for r in row.robots {
            if r.contact_angle_deg.is_finite() {
                s.max_contact_angle_deg = s.max_contact_angle_deg.max(r.contact_angle_deg);
            }
        }
    }

    /// Counts late commands.
    pub fn add_late(&mut self, n: u64) {
        self.s.late_commands += n;
    }

    /// The summary so far.
    pub fn finish(&self) -> Summary {
        let mut s = self.s.clone();
        if self.counted > 0 {
            s.rms_tracking_error_m = (self.sum_sq / self.counted as f64).sqrt();
        }
        if !s.ground_truth {
            // Unknown, not zero (the maxima skip NaN).
            let nan = f64::NAN;
            s.final_load_pose = [nan; 3];
            (s.max_tracking_error_m, s.final_tracking_error_m, s.rms_tracking_error_m) = (nan, nan, nan);
            s.max_path_deviation_m = nan;
            (s.max_squeeze_error_n, s.final_squeeze_error_n) = (nan, nan);
        }
        s
    }
}

fn put(w: &mut impl Write, buf: &mut zmij::Buffer, v: f64) -> io::Result<()> {
    w.write_all(b",")?;
    if v.is_finite() {
        w.write_all(buf.format_finite(v).as_bytes())
    } else {
        write!(w, "{v}")
    }
}

fn put3(w: &mut impl Write, buf: &mut zmij::Buffer, v: &[f64]) -> io::Result<()> {
    v.iter().try_for_each(|x| put(w, buf, *x))
}

/// Streams the time series to `load.csv` and `robots.csv` (the simulator's as it runs, a
/// real-time run's from its bag after the run: [`crate::derive`]). The text is made on a thread of
/// its own (`series`): the analysed ticks are copied into recycled buffers and handed over, so
/// the recorder's own thread does not format them (at 128 robots, 3 700 numbers a tick: the
/// largest part of the recorder's work, docs/BENCHMARKS.md). Its errors surface at the next
/// call after them.
pub struct SeriesWriter {
    jobs: Option<std::sync::mpsc::SyncSender<SeriesJob>>,
    free: std::sync::mpsc::Receiver<OwnedTick>,
    thread: Option<std::thread::JoinHandle<io::Result<()>>>,
    cpu_ns: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

/// Ticks the series thread may hold before the recorder waits for it.
const SERIES_QUEUE_TICKS: usize = 64;

/// What the series thread is asked to do.
enum SeriesJob {
    /// Write this tick (the buffer comes back on the free queue).
    Tick(OwnedTick),
    /// Push what is buffered to the files.
    Flush,
}

/// An analysed tick copied out of the analysis's buffers: its numbers (a [`TickRow`] whose
/// robots are left out) and its robots' rows.
struct OwnedTick {
    numbers: TickRow<'static>,
    robots: Vec<RobotRow>,
}

impl OwnedTick {
    fn copy_from(&mut self, row: &TickRow<'_>) {
        self.numbers = TickRow { robots: &[], ..*row };
        self.robots.clear();
        self.robots.extend_from_slice(row.robots);
    }

    fn row(&self) -> TickRow<'_> {
        TickRow { robots: &self.robots, ..self.numbers }
    }
}

impl SeriesWriter {
    /// Creates both files in `dir` (which must exist).
    pub fn create(dir: &Path) -> io::Result<Self> {
        let mut load = BufWriter::with_capacity(1 << 16, File::create(dir.join("load.csv"))?);
        let mut robots = BufWriter::with_capacity(1 << 18, File::create(dir.join("robots.csv"))?);
        writeln!(load, "{LOAD_HEADER}")?;
        writeln!(robots, "{ROBOTS_HEADER}")?;
        Self::spawn(load, robots)
    }

    fn spawn(mut load: BufWriter<File>, mut robots: BufWriter<File>) -> io::Result<Self> {
        let (jobs, inbox) = std::sync::mpsc::sync_channel::<SeriesJob>(SERIES_QUEUE_TICKS);
        let (recycle, free) = std::sync::mpsc::sync_channel::<OwnedTick>(SERIES_QUEUE_TICKS + 1);
        let cpu_ns = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let cpu = cpu_ns.clone();
        let thread = std::thread::Builder::new().name("series".into()).spawn(move || -> io::Result<()> {
            let (mut b, mut int) = (zmij::Buffer::new(), itoa::Buffer::new());
            while let Ok(job) = inbox.recv() {
                let done = match job {
                    SeriesJob::Tick(t) => {
                        let r = write_tick(&mut load, &mut robots, &mut b, &mut int, &t.row());
                        // A full free queue: the recorder holds enough buffers already.
                        let _ = recycle.try_send(t);
                        r
                    }
                    SeriesJob::Flush => load.flush().and_then(|()| robots.flush()),
                };
                cpu.store(cotransport_core::clock::thread_cpu_ns(), std::sync::atomic::Ordering::Relaxed);
                done?;
            }
            load.flush()?;
            robots.flush()
        })?;
        Ok(Self { jobs: Some(jobs), free, thread: Some(thread), cpu_ns })
    }

    /// The series thread's CPU time so far [ns] (as of the last tick it took).
    pub fn cpu_ns(&self) -> u64 {
        self.cpu_ns.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// The series thread's error, once it has stopped on one.
    fn failure(&mut self) -> io::Error {
        self.jobs = None;
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(Err(e))) => e,
            Some(Err(_)) => io::Error::other("the series thread panicked"),
            _ => io::Error::other("the series thread has stopped"),
        }
    }

    fn send(&mut self, job: SeriesJob) -> io::Result<()> {
        match self.jobs.as_ref().map(|j| j.send(job).is_ok()) {
            Some(true) => Ok(()),
            _ => Err(self.failure()),
        }
    }

    /// Pushes what is buffered to the files (a recorder flushes every few milliseconds, so a
    /// killed one loses at most the last moments): asked of the series thread, after the
    /// ticks handed to it before.
    pub fn flush(&mut self) -> io::Result<()> {
        self.send(SeriesJob::Flush)
    }

    /// Writes one analysed tick (copied; the series thread formats it).
    pub fn write(&mut self, row: &TickRow<'_>) -> io::Result<()> {
        let mut t = self
            .free
            .try_recv()
            .unwrap_or_else(|_| OwnedTick { numbers: TickRow { robots: &[], ..*row }, robots: Vec::new() });
        t.copy_from(row);
        self.send(SeriesJob::Tick(t))
    }

    /// Writes what is queued and flushes both files; the series thread's CPU time [ns].
    pub fn finish(mut self) -> io::Result<u64> {
        self.jobs = None;
        match self.thread.take().map(|t| t.join()) {
            Some(Ok(r)) => r.map(|()| self.cpu_ns()),
            Some(Err(_)) => Err(io::Error::other("the series thread panicked")),
            None => Ok(self.cpu_ns()),
        }
    }
}

impl Drop for SeriesWriter {
    /// The thread ends with its writer: what was queued is written.
    fn drop(&mut self) {
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One analysed tick as text: its line of `load.csv`, its robots' lines of `robots.csv`.
fn write_tick(
    load: &mut impl Write,
    robots: &mut impl Write,
    b: &mut zmij::Buffer,
    int: &mut itoa::Buffer,
    row: &TickRow<'_>,
) -> io::Result<()> {
    let w = load;
    w.write_all(int.format(row.tick).as_bytes())?;
    put(w, b, row.t_s)?;
    put3(w, b, row.load.pose.as_slice())?;
    put3(w, b, row.load.velocity.as_slice())?;
    put3(w, b, row.desired.as_slice())?;
    put(w, b, row.tracking_error_m)?;
    put(w, b, row.path_deviation_m)?;
    put(w, b, row.squeeze_error_n)?;
    w.write_all(b"\n")?;
    let w = robots;
    for (i, r) in row.robots.iter().enumerate() {
        w.write_all(int.format(row.tick).as_bytes())?;
        put(w, b, row.t_s)?;
        w.write_all(b",")?;
        w.write_all(int.format(i + 1).as_bytes())?;
        put3(w, b, &r.sample.position)?;
        put3(w, b, &r.sample.velocity)?;
        put3(w, b, &r.sample.force_n)?;
        put3(w, b, r.applied.as_slice())?;
        put3(w, b, r.setpoint_world.as_slice())?;
        put3(w, b, r.desired.as_slice())?;
        put(w, b, r.contact_angle_deg)?;
        put3(w, b, r.squeeze.as_slice())?;
        put(w, b, r.t_local_s)?;
        w.write_all(if r.status.safe { b",1," } else { b",0," })?;
        w.write_all(int.format(r.status.late).as_bytes())?;
        w.write_all(b",")?;
        w.write_all(int.format(r.status.rejected).as_bytes())?;
        w.write_all(b"\n")?;
    }
    Ok(())
}

/// An observer that analyses every tick, summarizes it and (optionally) writes the series.
pub struct RunRecorder {
    analysis: Analysis,
    summary: SummaryBuilder,
    writer: Option<SeriesWriter>,
    error: Option<io::Error>,
}

impl RunRecorder {
    /// A recorder for `scenario`; with `dir`, the series go to files there.
    pub fn new(scenario: &Scenario, mode: &str, dir: Option<&Path>) -> io::Result<Self> {
        Ok(Self {
            analysis: Analysis::new(scenario),
            summary: SummaryBuilder::new(scenario, mode),
            writer: dir.map(SeriesWriter::create).transpose()?,
            error: None,
        })
    }

    /// Flushes the series files.
    pub fn flush(&mut self) -> io::Result<()> {
        match self.writer.as_mut() {
            Some(w) => w.flush(),
            None => Ok(()),
        }
    }

    /// The summary builder (to add late commands or timing).
    pub fn summary_mut(&mut self) -> &mut SummaryBuilder {
        &mut self.summary
    }

    /// Flushes the files and returns the summary.
    pub fn finish(self) -> io::Result<Summary> {
        self.finish_counting().map(|(s, _)| s)
    }

    /// [`RunRecorder::finish`], and the series thread's CPU time over the whole run [ns] (0
    /// without series), counted once it has written everything.
    pub fn finish_counting(self) -> io::Result<(Summary, u64)> {
        if let Some(e) = self.error {
            return Err(e);
        }
        let cpu = match self.writer {
            Some(w) => w.finish()?,
            None => 0,
        };
        Ok((self.summary.finish(), cpu))
    }
}

impl RunRecorder {
    /// Analyses one tick, adds it to the summary and the series, and returns it analysed.
    pub fn record(&mut self, view: &TickView<'_>) -> TickRow<'_> {
        let row = self.analysis.analyse(view);
        self.summary.add(&row);
        if let (Some(w), None) = (self.writer.as_mut(), self.error.as_ref()) {
            if let Err(e) = w.write(&row) {
                self.error = Some(e);
            }
        }
        row
    }
}

impl Observer for RunRecorder {
    fn observe(&mut self, view: &TickView<'_>) {
        self.record(view);
    }
}

/// Recomputes a run's summary from its series files: the same numbers the streaming summary
/// gives, also for a run whose recorder was restarted (its rows then have a gap). Late
/// commands are the last row's counts. Row by row ([`crate::series::read_series`]).
pub fn summary_from_series(scenario: &Scenario, mode: &str, dir: &Path) -> io::Result<Summary> {
    crate::series::read_series(scenario, mode, dir).map(|p| p.summary)
}

#[cfg(test)]
mod missing_tests {
    use super::missing_ranges;

    #[test]
    fn missing_ticks_are_listed_as_ranges() {
        let t = |v: &[u64]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
        assert_eq!(missing_ranges(&t(&[0, 1, 2, 3]), 4), Vec::<[u64; 2]>::new());
        assert_eq!(missing_ranges(&t(&[2, 3, 7, 9]), 12), vec![[0, 1], [4, 6], [8, 8], [10, 11]]);
        assert_eq!(missing_ranges(&t(&[]), 3), vec![[0, 2]]);
        // Ticks past the run (a recorder never reports such, but a stray one does not count).
        assert_eq!(missing_ranges(&t(&[0, 1, 5]), 2), Vec::<[u64; 2]>::new());
    }
}

#[cfg(test)]
mod unknown_tests {
    use super::*;

    /// A summary without ground truth writes its load figures as `null` and reads them back
    /// as NaN (the other figures as they were); one from before `ground_truth` reads as true.
    #[test]
    fn unknown_load_figures_go_out_as_null_and_come_back_as_nan() {
        let s = cotransport_scenario::Scenario::load("paper-trapezoid").unwrap();
        let mut b = SummaryBuilder::new(&s, "lockstep");
        b.s.ground_truth = false;
        b.s.max_force_error_n = 0.25;
        let sm = b.finish();
        let text = serde_json::to_string(&sm).unwrap();
        assert!(
            text.contains("\"final_load_pose\":[null,null,null]") && text.contains("\"max_tracking_error_m\":null")
        );
        let back: Summary = serde_json::from_str(&text).unwrap();
        assert!(!back.ground_truth && back.final_tracking_error_m.is_nan() && back.final_load_pose[2].is_nan());
        assert!(back.max_squeeze_error_n.is_nan() && back.max_force_error_n == 0.25);
        let old = text.replace("\"ground_truth\":false,", "");
        assert!(serde_json::from_str::<Summary>(&old).unwrap().ground_truth);
    }
}
