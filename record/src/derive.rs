//! The series (`load.csv`, `robots.csv`) of a real-time run, derived from its bag after the run
//! (docs/RECORDING.md, "The series come from the bag"). The bag holds every number the series
//! show — each robot's sample, the command that answered it, the plant's telemetry with the
//! load's pose, the applied commands and the watchdog status — so the live recorder writes only
//! the bag, and the series' text (at 128 robots, a third of what recording a tick cost) is made
//! here, from what the bag kept, through the same analysis and the same writer as the
//! simulator's. A run's recorder derives them when it ends; `cotransport clean` does for a
//! recorder that was killed, from the parts it rescued.

use std::collections::BTreeMap;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use cotransport_core::RobotSample;
use cotransport_kinematics::Planar;
use cotransport_plant::observe::{RobotStatus, TickView};
use cotransport_plant::LoadState;
use cotransport_scenario::scenario::Scenario;
use nalgebra::Vector3;

use crate::bag::{sample_from_msg, BagError, TELEMETRY_TOPIC};
use crate::ros2::{self, PlantTelemetryMsg, RobotCommandMsg, RobotState, RobotTruth};
use crate::summary::RunRecorder;

/// How long, in ticks' simulated time, a whole tick waits for the command that answered it
/// before it is written [s]: the recorder writes what it drains together, a command a tick or
/// two after the sample it answers, and a late one within its watchdog.
const ANSWER_WAIT_S: f64 = 1.0;

/// How far behind the newest telemetry an incomplete tick may stay held [s]: twice the longest
/// `--record-buffer` (60 s). The recorder writes each drain's telemetry before its states, so a
/// drain after a long pause holds telemetry up to a buffer's length ahead of the states that
/// complete a tick; a tick is written once every robot's states have passed it (or it is this
/// far behind), never while its states may still come.
const INCOMPLETE_WAIT_S: f64 = 120.0;

/// What the bag held of one tick.
#[derive(Clone, Debug)]
struct HeldTick {
    /// The telemetry's load pose and velocity, and per robot its truth entry.
    telemetry: Option<(f64, LoadState, Vec<RobotTruth>)>,
    /// Each robot's sample.
    states: Vec<Option<RobotSample>>,
    /// Each robot's local time, from the command that answered this tick's sample.
    t_local_s: Vec<Option<f64>>,
}

impl HeldTick {
    fn new(robots: usize) -> Self {
        Self { telemetry: None, states: vec![None; robots], t_local_s: vec![None; robots] }
    }
}

/// What [`series_from_bag`] wrote.
#[derive(Clone, Debug)]
pub struct DerivedSeries {
    /// Ticks written (each whole: its telemetry and every robot's sample were in the bag).
    pub ticks: u64,
    /// Ticks the bag held only in part (some of their messages never reached it), not written:
    /// the run's series miss them, as the recorder's count of missed ticks does.
    pub partial: u64,
    /// Messages that came after their tick was written (a tick two parts hold, or a command
    /// later than [`ANSWER_WAIT_S`]), not used.
    pub ignored: u64,
    /// The last tick written.
    pub last_tick: Option<u64>,
    /// CPU time of the thread that wrote the text [ns].
    pub writer_cpu_ns: u64,
}

/// Writes `load.csv` and `robots.csv` in `dir` from the bag files `paths` (a run's parts, in
/// order) of a run of `scenario` in `mode`: every tick whose telemetry and samples the bag holds,
/// in tick order, each once. A tick two parts hold (a restarted recorder's part starts with what
/// the services replayed to it, the same messages) keeps its first. A robot's local time is the
/// one its controller sent with the command answering the tick's sample, else (no command in
/// the bag) its clock model's reading; the live recorder, which stops waiting for a command two
/// ticks on, takes the clock model's for a late one, which the two agree on unless the
/// controller's clock was faulted (`clock-jump`) or reads the wall (`time = wall`).
///
/// The files are written beside and renamed into place once whole: an error leaves the series
/// that were there (if any) as they were.
pub fn series_from_bag(
    paths: &[PathBuf],
    scenario: &Scenario,
    mode: &str,
    dir: &Path,
) -> Result<DerivedSeries, BagError> {
    let staging = dir.join(".series-from-bag");
    let _ = std::fs::remove_dir_all(&staging);
    std::fs::create_dir_all(&staging).map_err(|source| BagError::Io { path: staging.clone(), source })?;
    let derived = write_series(paths, scenario, mode, &staging).and_then(|d| {
        for name in ["load.csv", "robots.csv"] {
            std::fs::rename(staging.join(name), dir.join(name))
                .map_err(|source| BagError::Io { path: dir.join(name), source })?;
        }
        Ok(d)
    });
    let _ = std::fs::remove_dir_all(&staging);
    derived
}

/// [`series_from_bag`] into `dir` as it goes.
fn write_series(paths: &[PathBuf], scenario: &Scenario, mode: &str, dir: &Path) -> Result<DerivedSeries, BagError> {
    let n = scenario.robots.len();
    let io_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| BagError::Io { path, source }
    };
    let mut rec = RunRecorder::new(scenario, mode, Some(dir)).map_err(io_err(&dir.join("robots.csv")))?;
    let ticks_of = |s: f64| (s / scenario.period_s).ceil() as u64;
    let (answer_wait, incomplete_wait) = (ticks_of(ANSWER_WAIT_S), ticks_of(INCOMPLETE_WAIT_S));
    let mut out = Emitter {
        rec: &mut rec,
        scenario,
        robots: n,
        next: 0,
        ticks: 0,
        partial: 0,
        ignored: 0,
        last: None,
        view: ViewBuffers::default(),
    };
    let mut held: BTreeMap<u64, HeldTick> = BTreeMap::new();
    // Per robot, the newest tick of its samples so far.
    let mut newest_state: Vec<Option<u64>> = vec![None; n];
    for path in paths {
        let file = std::fs::File::open(path).map_err(io_err(path))?;
        for m in mcap::io::MessageReader::new(BufReader::with_capacity(1 << 20, file)) {
            let m =
                m.map_err(|source| BagError::Mcap { path: path.clone(), context: "reading a message".into(), source })?;
            out.message(&mut held, &mut newest_state, path, &m.channel.topic, &m.data, (answer_wait, incomplete_wait))?;
        }
    }
    out.emit_until(&mut held, u64::MAX);
    let (ticks, partial, ignored, last_tick) = (out.ticks, out.partial, out.ignored, out.last);
    let (_, writer_cpu_ns) = rec.finish_counting().map_err(io_err(&dir.join("robots.csv")))?;
    Ok(DerivedSeries { ticks, partial, ignored, last_tick, writer_cpu_ns })
}

/// Hands the held ticks to the analysis and the series in tick order.
struct Emitter<'a> {
    rec: &'a mut RunRecorder,
    scenario: &'a Scenario,
    robots: usize,
    /// Ticks before it are written (or were partial): their late messages are ignored.
    next: u64,
    ticks: u64,
    partial: u64,
    ignored: u64,
    last: Option<u64>,
    /// The tick view's per-robot arrays, reused from tick to tick.
    view: ViewBuffers,
}

/// A tick view's per-robot arrays.
#[derive(Default)]
struct ViewBuffers {
    samples: Vec<RobotSample>,
    applied: Vec<Planar>,
    status: Vec<RobotStatus>,
    t_local_s: Vec<f64>,
}

impl Emitter<'_> {
    /// The entry of `tick`, unless it is written already.
    fn slot<'h>(&self, held: &'h mut BTreeMap<u64, HeldTick>, tick: u64) -> Option<&'h mut HeldTick> {
        (tick >= self.next).then(|| held.entry(tick).or_insert_with(|| HeldTick::new(self.robots)))
    }

    /// Takes one message of the bag (`topic`, CDR `data`, from the file `path`) into the held
    /// ticks, and writes the ticks that are whole or given up on (`waits`: the answer wait and
    /// the incomplete wait, in ticks).
    fn message(
        &mut self,
        held: &mut BTreeMap<u64, HeldTick>,
        newest_state: &mut [Option<u64>],
        path: &Path,
        topic: &str,
        data: &[u8],
        (answer_wait, incomplete_wait): (u64, u64),
    ) -> Result<(), BagError> {
        let n = self.robots;
        let (is_state, is_command) = (topic.ends_with("/state"), topic.ends_with("/command"));
        if !(is_state || is_command || topic == TELEMETRY_TOPIC) {
            return Ok(());
        }
        let what = if is_state {
            ros2::ROBOT_STATE
        } else if is_command {
            ros2::ROBOT_COMMAND
        } else {
            ros2::PLANT_TELEMETRY
        };
        let bad = |source| BagError::BadMessage { path: path.to_path_buf(), topic: topic.to_string(), what, source };
        let robot_index = |robot: u32, kind| {
            (robot as usize).checked_sub(1).filter(|&i| i < n).ok_or_else(|| BagError::UnknownRobot {
                path: path.to_path_buf(),
                kind,
                robot,
                robots: n,
            })
        };
        if is_state {
            let s = sample_from_msg(&ros2::decode::<RobotState<'_>>(data).map_err(bad)?);
            let i = robot_index(s.robot, "state")?;
            newest_state[i] = Some(newest_state[i].map_or(s.tick, |t| t.max(s.tick)));
            match self.slot(held, s.tick) {
                Some(t) => drop(t.states[i].get_or_insert(s)),
                None => self.ignored += 1,
            }
        } else if is_command {
            let c: RobotCommandMsg<'_> = ros2::decode(data).map_err(bad)?;
            let i = robot_index(c.robot, "command")?;
            match self.slot(held, c.answers_tick) {
                Some(t) => drop(t.t_local_s[i].get_or_insert(c.t_local_s)),
                None => self.ignored += 1,
            }
        } else {
            let t: PlantTelemetryMsg<'_, Vec<RobotTruth>> = ros2::decode(data).map_err(bad)?;
            if t.robots.len() != n {
                return Err(BagError::TelemetryRobots {
                    path: path.to_path_buf(),
                    tick: t.tick,
                    found: t.robots.len(),
                    robots: n,
                });
            }
            let load = LoadState { pose: Vector3::from(t.pose), velocity: Vector3::from(t.velocity) };
            let tick = t.tick;
            match self.slot(held, tick) {
                Some(h) => drop(h.telemetry.get_or_insert((t.t_s, load, t.robots))),
                None => self.ignored += 1,
            }
            // Whole once every robot's samples have passed it and its answers had their
            // time; given up on (partial) once far behind.
            let states_past = newest_state.iter().map(|t| t.map_or(0, |t| t + 1)).min().unwrap_or(0);
            let whole_until = states_past.min(tick.saturating_sub(answer_wait));
            self.emit_until(held, whole_until.max(tick.saturating_sub(incomplete_wait)));
        }
        Ok(())
    }

    /// Writes every held tick before `end`, in order.
    fn emit_until(&mut self, held: &mut BTreeMap<u64, HeldTick>, end: u64) {
        while let Some(entry) = held.first_entry().filter(|e| *e.key() < end) {
            let (tick, h) = entry.remove_entry();
            self.next = tick + 1;
            let (Some((t_s, load, truth)), true) = (h.telemetry, h.states.iter().all(Option::is_some)) else {
                self.partial += 1;
                continue;
            };
            let v = &mut self.view;
            v.samples.clear();
            v.samples.extend(h.states.into_iter().flatten());
            v.applied.clear();
            v.applied.extend(truth.iter().map(|r| Vector3::from(r.applied_n)));
            v.status.clear();
            v.status.extend(truth.iter().map(|r| RobotStatus { safe: r.safe, late: r.late, rejected: r.rejected }));
            v.t_local_s.clear();
            let clocks = self.scenario.robots.iter().map(|r| r.clock);
            v.t_local_s.extend(h.t_local_s.iter().zip(clocks).map(|(t, c)| t.unwrap_or_else(|| c.read(t_s))));
            self.rec.record(&TickView {
                tick,
                t_s,
                load: &load,
                samples: &v.samples,
                applied: &v.applied,
                t_local_s: &v.t_local_s,
                sent: &[],
                status: &v.status,
                telemetry: None,
            });
            self.ticks += 1;
            self.last = Some(tick);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bag::BagWriter;
    use crate::table::Table;
    use cotransport_core::{PlantTelemetry, RobotCommand};

    fn sample(robot: u32, tick: u64, x: f64) -> RobotSample {
        RobotSample { tick, t_s: tick as f64 * 1e-3, robot, position: [0.0, x, 0.1], ..Default::default() }
    }

    fn telemetry(tick: u64, robots: u32) -> PlantTelemetry {
        PlantTelemetry { tick, t_s: tick as f64 * 1e-3, robots, ..Default::default() }
    }

    fn command(robot: u32, tick: u64, t_local_s: f64) -> RobotCommand {
        RobotCommand { answers_tick: tick, robot, t_local_s, ..Default::default() }
    }

    /// Every whole tick once, in order, whatever the parts' order; a tick missing a robot's
    /// sample is not written; a robot's local time is its controller's where it answered; a
    /// message that comes more than the window after later ticks' telemetry is dropped.
    #[test]
    fn every_whole_tick_once_in_tick_order_with_the_controllers_local_time() {
        let s = Scenario::load("paper-trapezoid").unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path();
        let (a, b) = (dir.join("recording.mcap"), dir.join("recording.2.mcap"));
        let late_tick = 4_500;
        let mut w = BagWriter::create(&a, &s, &[]).unwrap();
        for k in (0..=10).rev() {
            // Tick 10: the telemetry, not every robot's sample.
            w.telemetry(&telemetry(k, 3)).unwrap();
            for r in 1..=if k == 10 { 2 } else { 3 } {
                w.state(&sample(r, k, 0.3)).unwrap();
            }
            w.command(&command(2, k, k as f64 * 1e-3 + 0.5)).unwrap();
        }
        w.finish().unwrap();
        let mut w = BagWriter::create(&b, &s, &[]).unwrap();
        for k in (9..=late_tick).filter(|&k| k != 10) {
            // Tick 9 again, with another position: the first part's is kept.
            w.telemetry(&telemetry(k, 3)).unwrap();
            (1..=3).for_each(|r| w.state(&sample(r, k, 0.31)).unwrap());
        }
        // Robot 1's answer to tick 3 long after: no longer counted. Robot 3's to tick 4 000: in time.
        w.command(&command(1, 3, 9.0)).unwrap();
        w.command(&command(3, 4_000, 9.0)).unwrap();
        w.finish().unwrap();
        let d = series_from_bag(&[a, b], &s, "lockstep", dir).unwrap();
        assert_eq!((d.ticks, d.partial, d.last_tick), (late_tick, 1, Some(late_tick)));
        assert_eq!(d.ignored, 1, "robot 1's answer to tick 3, after tick 3 was written");
        let load = Table::read(&dir.join("load.csv")).unwrap();
        let expect: Vec<f64> = (0..=late_tick).filter(|&k| k != 10).map(|k| k as f64).collect();
        assert_eq!(load.col("tick"), expect.as_slice());
        let robots = Table::read(&dir.join("robots.csv")).unwrap();
        assert_eq!(robots.rows(), 3 * expect.len());
        let row = |tick: usize, robot: usize| 3 * expect.iter().position(|&k| k == tick as f64).unwrap() + robot - 1;
        let (x, t_local) = (robots.col("x_x"), robots.col("t_local_s"));
        assert_eq!(x[row(9, 1)], 0.3, "the first part's tick 9");
        assert_eq!(x[row(11, 1)], 0.31);
        assert_eq!(t_local[row(5, 2)], 0.005 + 0.5, "robot 2's controller's local time");
        assert_eq!(t_local[row(5, 1)], 0.005, "robot 1's clock model (no skew, no answer)");
        assert_eq!(t_local[row(3, 1)], 0.003, "an answer past its wait is not used");
        assert_eq!(t_local[row(4_000, 3)], 9.0, "an answer within the window counts");
    }

    /// A drain after a long pause: the recorder writes its telemetry (here 6 s of ticks) before
    /// its states. Every tick is whole all the same: none is written while its states may come.
    #[test]
    fn a_long_drain_with_its_telemetry_first_loses_no_tick() {
        let s = Scenario::load("paper-trapezoid").unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("recording.mcap");
        let mut w = BagWriter::create(&path, &s, &[]).unwrap();
        let ticks = 6_000;
        (0..ticks).for_each(|k| w.telemetry(&telemetry(k, 3)).unwrap());
        (0..ticks).for_each(|k| (1..=3).for_each(|r| w.state(&sample(r, k, 0.3)).unwrap()));
        w.finish().unwrap();
        let d = series_from_bag(&[path], &s, "lockstep", tmp.path()).unwrap();
        assert_eq!((d.ticks, d.partial, d.ignored), (ticks, 0, 0));
        assert!(!tmp.path().join(".series-from-bag").exists(), "its staging directory is gone");
    }

    /// A bag that cannot be read leaves the series that were there.
    #[test]
    fn an_unreadable_bag_leaves_the_series_as_they_were() {
        let s = Scenario::load("paper-trapezoid").unwrap();
        let tmp = tempfile::tempdir().unwrap();
        std::fs::write(tmp.path().join("robots.csv"), "before\n").unwrap();
        std::fs::write(tmp.path().join("recording.mcap"), b"not an mcap file").unwrap();
        assert!(series_from_bag(&[tmp.path().join("recording.mcap")], &s, "lockstep", tmp.path()).is_err());
        assert_eq!(std::fs::read_to_string(tmp.path().join("robots.csv")).unwrap(), "before\n");
        assert!(!tmp.path().join(".series-from-bag").exists());
    }
}
