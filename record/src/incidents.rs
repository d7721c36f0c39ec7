//! What happened to a run, whoever caused it (docs/DESIGN.md §3, "Stalls are the machine's"):
//! the plant's own lateness, measured apart from the robots' (`timing.plant_stalls`,
//! `timing.own_overruns`, the grid's slip and the real-time factor), and the summary's
//! `incidents` — safe-mode episodes, controller stalls, restarts and plant stalls — derived
//! whether or not a `--fault` was injected.
//!
//! - A **plant stall** is a run of consecutive ticks that the machine delayed (entries of cause
//!   [`StallCause::Machine`] in the plant's report: it woke late, or a tick waited for a core
//!   the machine did not run). Its length is the time the machine took from the plant: the
//!   grid's slip over the episode or, if longer, its latest wake-up (a stall that ended before
//!   the next deadline slips nothing; under `--overrun catch-up` nothing slips at all). Those
//!   longer than one period are incidents. Ticks that the plant's own work delayed are
//!   counted apart ([`OwnOverruns`]).
//! - An **overrun**, on hardware whose time is physical (a drive: the grid never slips), is
//!   such an episode longer than a period: the ticks ran late while the robots kept moving
//!   on the commands they held (the machine's doing or the plant program's, the runtime cannot
//!   tell them apart there: no stall watch runs).
//! - A **controller stall** is a run of more than [`CONTROLLER_STALL_MIN_TICKS`]` − 1`
//!   consecutive late (missing) commands of one robot: a controller that had its period and
//!   did not answer, paused, dead or restarting.
//! - A **safe-mode** episode is a run of ticks in which a robot was in safe mode.
//! - A **restart** spans the launcher's seeing a controller dead to its starting a new one
//!   (in the plant's ticks); a **recorder restart** the same for the recorder.
//!
//! Robot incidents last `(last_tick − first_tick + 1)` periods of simulated time; a plant
//! stall lasts the wall time the machine took. A run with incidents still exits 0: the summary
//! says what happened.
//!
//! [`IncidentTracker`] follows the robots tick by tick, from the recorded series or from the
//! recorder's relay (the monitor): the same episodes either way.

use cotransport_plant::{PlantReport, PlantStall, StallCause};
use serde::{Deserialize, Serialize};

use cotransport_plant::observe::RobotStatus;

/// The kinds of incident.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IncidentKind {
    /// The machine stalled the plant for more than a period.
    PlantStall,
    /// A robot's controller left consecutive commands unanswered.
    ControllerStall,
    /// A robot was in safe mode.
    SafeMode,
    /// The launcher restarted a robot's controller.
    Restart,
    /// The launcher restarted the recorder.
    RecorderRestart,
    /// Hardware whose time does not pause ([`PlantReport::physical_time`]): ticks that started
    /// more than a period late, the robots moving meanwhile on the commands they held.
    Overrun,
}

impl IncidentKind {
    /// The name in the summary.
    pub fn name(self) -> &'static str {
        match self {
            IncidentKind::PlantStall => "plant-stall",
            IncidentKind::ControllerStall => "controller-stall",
            IncidentKind::SafeMode => "safe-mode",
            IncidentKind::Restart => "restart",
            IncidentKind::RecorderRestart => "recorder-restart",
            IncidentKind::Overrun => "overrun",
        }
    }
}

/// One incident (`incidents` in the summary).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Incident {
    /// What.
    pub kind: IncidentKind,
    /// The robot (1-based, as on the command line); absent for the plant and the recorder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<usize>,
    /// Its first tick.
    pub first_tick: u64,
    /// Its last tick.
    pub last_tick: u64,
    /// How long it lasted [ms] (module docs).
    pub duration_ms: f64,
}

impl Incident {
    /// One line for people: `safe-mode robot 2 ticks 2021–2300 (280 ms)`.
    pub fn describe(&self) -> String {
        let who = self.robot.map_or_else(String::new, |r| format!(" robot {r}"));
        let ticks = if self.first_tick == self.last_tick {
            format!("tick {}", self.first_tick)
        } else {
            format!("ticks {}–{}", self.first_tick, self.last_tick)
        };
        format!("{}{who} {ticks} ({})", self.kind.name(), ms(self.duration_ms))
    }
}

/// A duration for people: `0.42 ms`, `83.1 ms`, `1500 ms`.
fn ms(v: f64) -> String {
    if v < 10.0 {
        format!("{v:.2} ms")
    } else if v < 1000.0 {
        format!("{v:.1} ms")
    } else {
        format!("{v:.0} ms")
    }
}

/// The shortest run of consecutive late commands that is a controller stall.
pub const CONTROLLER_STALL_MIN_TICKS: u64 = 3;

/// `incidents` with each controller stall less its ticks inside an overrun of `plant` (an
/// overrun's ticks run back to back: a controller had no period to answer in there, the
/// plant's doing); a remainder shorter than [`CONTROLLER_STALL_MIN_TICKS`] is no stall.
pub fn without_overrun_ticks(incidents: Vec<Incident>, plant: &[Incident], period_s: f64) -> Vec<Incident> {
    let overruns: Vec<(u64, u64)> =
        plant.iter().filter(|p| p.kind == IncidentKind::Overrun).map(|p| (p.first_tick, p.last_tick + 1)).collect();
    let mut out = Vec::with_capacity(incidents.len());
    for i in incidents {
        if i.kind != IncidentKind::ControllerStall {
            out.push(i);
            continue;
        }
        let mut pieces = vec![(i.first_tick, i.last_tick)];
        for &(a, b) in &overruns {
            pieces = pieces
                .into_iter()
                .flat_map(|(f, l)| {
                    let before = (f < a).then(|| (f, l.min(a - 1)));
                    let after = (l > b).then(|| (f.max(b + 1), l));
                    before.into_iter().chain(after)
                })
                .collect();
        }
        for (f, l) in pieces.into_iter().filter(|(f, l)| l - f + 1 >= CONTROLLER_STALL_MIN_TICKS) {
            out.push(Incident { first_tick: f, last_tick: l, duration_ms: (l - f + 1) as f64 * period_s * 1e3, ..i });
        }
    }
    out
}

/// Incidents in the order they began (then by kind and robot).
pub fn sort(incidents: &mut [Incident]) {
    incidents.sort_by_key(|i| (i.first_tick, i.kind, i.robot));
}

/// One robot's open episodes.
#[derive(Clone, Copy, Debug, Default)]
struct RobotTrack {
    /// The last tick seen and the late count then.
    last: Option<(u64, u32)>,
    /// An open safe-mode episode: first and last tick.
    safe: Option<(u64, u64)>,
    /// An open run of late commands: first and last tick.
    late: Option<(u64, u64)>,
}

/// Safe-mode episodes and controller stalls, followed tick by tick from each robot's watchdog
/// status (the series' `safe` and `late` columns, or the relay's). Ticks it does not see (a
/// recorder's gap, a monitor that fell behind) keep an episode open if it is on at both
/// ends, and a late count that grew by the whole gap continues a run of late commands.
#[derive(Clone, Debug)]
pub struct IncidentTracker {
    period_ms: f64,
    robots: Vec<RobotTrack>,
    closed: Vec<Incident>,
}

impl IncidentTracker {
    /// A tracker for `robots` robots and a period of `period_s`.
    pub fn new(robots: usize, period_s: f64) -> Self {
        Self { period_ms: period_s * 1e3, robots: vec![RobotTrack::default(); robots], closed: Vec::new() }
    }

    fn incident(&self, kind: IncidentKind, robot: usize, (first, last): (u64, u64)) -> Incident {
        Incident {
            kind,
            robot: Some(robot + 1),
            first_tick: first,
            last_tick: last,
            duration_ms: (last - first + 1) as f64 * self.period_ms,
        }
    }

    fn close_late(&mut self, robot: usize) {
        if let Some(run) = self.robots[robot].late.take() {
            if run.1 - run.0 + 1 >= CONTROLLER_STALL_MIN_TICKS {
                let i = self.incident(IncidentKind::ControllerStall, robot, run);
                self.closed.push(i);
            }
        }
    }

    fn close_safe(&mut self, robot: usize) {
        if let Some(run) = self.robots[robot].safe.take() {
            let i = self.incident(IncidentKind::SafeMode, robot, run);
            self.closed.push(i);
        }
    }

    /// Robot `robot` (0-based) at `tick` (ticks of a robot come in increasing order; an
    /// older one is ignored).
    pub fn observe(&mut self, robot: usize, tick: u64, status: RobotStatus) {
        let Some(t) = self.robots.get(robot).copied() else { return };
        if t.last.is_some_and(|(k, _)| tick <= k) {
            return;
        }
        if status.safe {
            self.robots[robot].safe = Some((t.safe.map_or(tick, |(first, _)| first), tick));
        } else {
            self.close_safe(robot);
        }
        // The first tick seen (a monitor attached mid-run) only sets the baseline.
        if let Some((prev, late)) = t.last {
            let grew = u64::from(status.late.saturating_sub(late));
            let gap = tick - prev;
            if grew == 0 {
                self.close_late(robot);
            } else if grew >= gap {
                // Every tick since the previous one was late: a run that ended there goes on.
                let first = match t.late {
                    Some((first, last)) if last == prev => first,
                    _ => {
                        self.close_late(robot);
                        prev + 1
                    }
                };
                self.robots[robot].late = Some((first, tick));
            } else {
                // Some of the unseen ticks were late: count the latest ones.
                self.close_late(robot);
                self.robots[robot].late = Some((tick + 1 - grew, tick));
            }
        }
        self.robots[robot].last = Some((tick, status.late));
    }

    /// The incidents so far, those still open included (ending at their latest tick), in the
    /// order they began.
    pub fn incidents(&self) -> Vec<Incident> {
        let mut v = self.clone().finish();
        sort(&mut v);
        v
    }

    /// Closes every open episode at its latest tick; the incidents, unsorted.
    pub fn finish(mut self) -> Vec<Incident> {
        for r in 0..self.robots.len() {
            self.close_safe(r);
            self.close_late(r);
        }
        self.closed
    }
}

/// One plant stall: consecutive ticks the machine delayed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StallEpisode {
    /// Its first tick.
    pub first_tick: u64,
    /// Its last tick.
    pub last_tick: u64,
    /// The time the machine took from the plant (module docs) [ns].
    pub duration_ns: u64,
}

/// The plant stalls in `stalls` (the plant report's entries): the machine's entries grouped
/// into runs of consecutive ticks.
pub fn stall_episodes(stalls: &[PlantStall]) -> Vec<StallEpisode> {
    let mut out: Vec<StallEpisode> = Vec::new();
    // Per open episode: its slip so far and its latest wake-up.
    let (mut slip, mut late) = (0u64, 0u64);
    for s in stalls.iter().filter(|s| s.cause == StallCause::Machine) {
        match out.last_mut() {
            Some(e) if s.tick == e.last_tick + 1 => {
                e.last_tick = s.tick;
                slip += s.delay_ns;
                late = late.max(s.late_ns);
                e.duration_ns = slip.max(late);
            }
            _ => {
                (slip, late) = (s.delay_ns, s.late_ns);
                out.push(StallEpisode { first_tick: s.tick, last_tick: s.tick, duration_ns: slip.max(late) });
            }
        }
    }
    out
}

/// `timing.plant_stalls` in the summary: the machine's stalls of the plant.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct PlantStalls {
    /// Episodes (runs of consecutive delayed ticks).
    pub count: u64,
    /// Their total length [ms].
    pub total_ms: f64,
    /// The longest [ms].
    pub longest_ms: f64,
    /// Every delayed tick: `[tick, how late the plant woke [ms], how far the tick was moved to
    /// keep the controllers' period [ms]]`.
    pub ticks: Vec<(u64, f64, f64)>,
    /// Delayed ticks beyond the report's list (counted, not listed).
    #[serde(default)]
    pub ticks_dropped: u64,
}

/// `timing.own_overruns` in the summary: ticks that the plant's own work delayed.
#[derive(Clone, Debug, PartialEq, Default, Serialize, Deserialize)]
pub struct OwnOverruns {
    /// Such ticks.
    pub count: u64,
    /// How far they moved the grid in all [ms].
    pub total_ms: f64,
}

/// The plant's own timing, apart from the robots' (filled into `timing` by the launcher).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct PlantTiming {
    /// The machine's stalls.
    pub plant_stalls: PlantStalls,
    /// The plant's own overruns.
    pub own_overruns: OwnOverruns,
    /// How far the grid slipped in all [ms].
    pub slip_ms: f64,
    /// Of it, because of the plant's own work [ms].
    pub slip_own_ms: f64,
    /// Wall time over simulated time (1: real time; 1.08: the run took 8 % longer).
    pub real_time_factor: f64,
    /// The stalls, episode by episode.
    pub episodes: Vec<StallEpisode>,
    /// The hardware's time was physical: its long episodes are overruns.
    pub physical_time: bool,
}

impl PlantTiming {
    /// From the plant's report, for a period of `period_ns`.
    pub fn from_report(r: &PlantReport, period_ns: u64) -> Self {
        let ms = |ns: u64| ns as f64 * 1e-6;
        let episodes = stall_episodes(&r.stalls);
        let machine = r.stalls.iter().filter(|s| s.cause == StallCause::Machine);
        let own: Vec<&PlantStall> = r.stalls.iter().filter(|s| s.cause == StallCause::Own).collect();
        let simulated = r.ticks.saturating_mul(period_ns);
        Self {
            plant_stalls: PlantStalls {
                count: episodes.len() as u64,
                total_ms: ms(episodes.iter().map(|e| e.duration_ns).sum()),
                longest_ms: ms(episodes.iter().map(|e| e.duration_ns).max().unwrap_or(0)),
                ticks: machine.map(|s| (s.tick, ms(s.late_ns), ms(s.delay_ns))).collect(),
                ticks_dropped: r.stalls_dropped,
            },
            own_overruns: OwnOverruns { count: own.len() as u64, total_ms: ms(own.iter().map(|s| s.delay_ns).sum()) },
            slip_ms: ms(r.slip_ns),
            slip_own_ms: ms(r.slip_own_ns),
            real_time_factor: if simulated > 0 { r.wall_ns as f64 / simulated as f64 } else { 0.0 },
            episodes,
            physical_time: r.physical_time,
        }
    }

    /// The plant-stall incidents (overruns on physical time): episodes longer than a period
    /// of `period_ns`.
    pub fn incidents(&self, period_ns: u64) -> Vec<Incident> {
        let kind = if self.physical_time { IncidentKind::Overrun } else { IncidentKind::PlantStall };
        self.episodes
            .iter()
            .filter(|e| e.duration_ns > period_ns)
            .map(|e| Incident {
                kind,
                robot: None,
                first_tick: e.first_tick,
                last_tick: e.last_tick,
                duration_ms: e.duration_ns as f64 * 1e-6,
            })
            .collect()
    }
}

/// The plant stalls seen live, from each relayed tick's wake-up latency (a monitor sees no
/// more: a tick that waited for a stalled controller's core shows only in the plant's
/// report): runs of ticks at which the plant woke more than a period late.
#[derive(Clone, Debug, Default)]
pub struct WakeStalls {
    period_ns: i64,
    open: Option<Incident>,
    closed: Vec<Incident>,
}

impl WakeStalls {
    /// For a period of `period_s`.
    pub fn new(period_s: f64) -> Self {
        Self { period_ns: (period_s * 1e9).round() as i64, open: None, closed: Vec::new() }
    }

    /// The plant woke `latency_ns` late for `tick`, which was moved `delay_ns` past its
    /// deadline (to wait for a stalled core, or after a late publish).
    pub fn observe(&mut self, tick: u64, latency_ns: i64, delay_ns: u64) {
        let latency_ns = latency_ns.max(delay_ns as i64);
        let stalled = latency_ns > self.period_ns;
        match &mut self.open {
            Some(i) if stalled && tick == i.last_tick + 1 => {
                i.last_tick = tick;
                i.duration_ms = i.duration_ms.max(latency_ns as f64 * 1e-6);
            }
            _ => {
                self.closed.extend(self.open.take());
                if stalled {
                    self.open = Some(Incident {
                        kind: IncidentKind::PlantStall,
                        robot: None,
                        first_tick: tick,
                        last_tick: tick,
                        duration_ms: latency_ns as f64 * 1e-6,
                    });
                }
            }
        }
    }

    /// The stalls so far, the open one included.
    pub fn incidents(&self) -> impl Iterator<Item = &Incident> {
        self.closed.iter().chain(self.open.as_ref())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn an_overrun_takes_its_ticks_from_the_controller_stalls_within_it() {
        let stall = |first_tick, last_tick| Incident {
            kind: IncidentKind::ControllerStall,
            robot: Some(1),
            first_tick,
            last_tick,
            duration_ms: (last_tick - first_tick + 1) as f64,
        };
        let overrun =
            Incident { kind: IncidentKind::Overrun, robot: None, first_tick: 100, last_tick: 129, duration_ms: 29.0 };
        let kept = without_overrun_ticks(
            vec![stall(101, 130), stall(95, 140), stall(98, 110), stall(10, 20)],
            &[overrun],
            1e-3,
        );
        // 101–130: within the overrun and its next tick, gone; 95–140: the ticks around it;
        // 98–110: two ticks before it, too short; 10–20: untouched.
        let spans: Vec<(u64, u64, f64)> = kept.iter().map(|i| (i.first_tick, i.last_tick, i.duration_ms)).collect();
        assert_eq!(spans, vec![(95, 99, 5.0), (131, 140, 10.0), (10, 20, 11.0)]);
    }

    use super::*;

    fn st(safe: bool, late: u32) -> RobotStatus {
        RobotStatus { safe, late, rejected: 0 }
    }

    #[test]
    fn episodes_of_safe_mode_and_late_commands() {
        let mut t = IncidentTracker::new(2, 1e-3);
        let mut late = 0;
        for k in 0..100u64 {
            // Robot 1: late at 10..=14 (a stall), at 30..=31 (too short), safe at 12..=40.
            if (10..=14).contains(&k) || (30..=31).contains(&k) {
                late += 1;
            }
            t.observe(0, k, st((12..=40).contains(&k), late));
            t.observe(1, k, st(false, 0));
        }
        let mut v = t.finish();
        sort(&mut v);
        assert_eq!(
            v,
            [
                Incident {
                    kind: IncidentKind::ControllerStall,
                    robot: Some(1),
                    first_tick: 10,
                    last_tick: 14,
                    duration_ms: 5.0
                },
                Incident {
                    kind: IncidentKind::SafeMode,
                    robot: Some(1),
                    first_tick: 12,
                    last_tick: 40,
                    duration_ms: 29.0
                },
            ]
        );
    }

    #[test]
    fn gaps_and_open_episodes() {
        let mut t = IncidentTracker::new(1, 1e-3);
        // Late from tick 5 on; ticks 8..=19 unseen but all late; still late and safe at the end.
        for (k, late, safe) in
            [(4, 0, false), (5, 1, false), (6, 2, false), (7, 3, true), (20, 16, true), (21, 17, true)]
        {
            t.observe(0, k, st(safe, late));
        }
        let v = t.incidents();
        assert_eq!(v.len(), 2, "{v:?}");
        assert_eq!((v[0].kind, v[0].first_tick, v[0].last_tick), (IncidentKind::ControllerStall, 5, 21));
        assert_eq!((v[1].kind, v[1].first_tick, v[1].last_tick), (IncidentKind::SafeMode, 7, 21));
        // A gap over which only some ticks were late: the latest of them.
        let mut t = IncidentTracker::new(1, 1e-3);
        for (k, late) in [(0, 0), (10, 4), (11, 4)] {
            t.observe(0, k, st(false, late));
        }
        let v = t.finish();
        assert_eq!((v[0].first_tick, v[0].last_tick), (7, 10));
        // A monitor attached mid-run takes the first late count as its baseline.
        let mut t = IncidentTracker::new(1, 1e-3);
        t.observe(0, 500, st(false, 300));
        t.observe(0, 501, st(false, 300));
        assert!(t.finish().is_empty());
    }

    fn stall(tick: u64, late_us: u64, delay_us: u64, cause: StallCause) -> PlantStall {
        PlantStall { tick, late_ns: late_us * 1000, delay_ns: delay_us * 1000, cause }
    }

    #[test]
    fn plant_stalls_from_the_report() {
        use StallCause::{Machine, Own};
        let r = PlantReport {
            ticks: 3000,
            stalls: vec![
                stall(313, 821, 0, Machine),
                stall(314, 36, 1000, Machine),
                // A stopped plant: it wakes 80 ms late, the next tick waits 80 periods.
                stall(1500, 80_200, 0, Machine),
                stall(1501, 10, 80_000, Machine),
                stall(2000, 0, 1000, Own),
                stall(2500, 250, 0, Machine),
            ],
            slip_ns: 82_000_000,
            slip_own_ns: 1_000_000,
            wall_ns: 3_082_500_000,
            ..Default::default()
        };
        let p = PlantTiming::from_report(&r, 1_000_000);
        assert_eq!(p.plant_stalls.count, 3);
        assert_eq!(p.plant_stalls.longest_ms, 80.2);
        assert!((p.plant_stalls.total_ms - (1.0 + 80.2 + 0.25)).abs() < 1e-9, "{}", p.plant_stalls.total_ms);
        assert_eq!(p.plant_stalls.ticks.len(), 5);
        assert_eq!(p.plant_stalls.ticks[3], (1501, 0.01, 80.0));
        assert_eq!(p.own_overruns, OwnOverruns { count: 1, total_ms: 1.0 });
        assert_eq!((p.slip_ms, p.slip_own_ms), (82.0, 1.0));
        assert!((p.real_time_factor - 1.0275).abs() < 1e-12);
        // Only the 80 ms episode is longer than a period.
        let i = p.incidents(1_000_000);
        assert_eq!(i.len(), 1);
        assert_eq!(
            (i[0].kind, i[0].robot, i[0].first_tick, i[0].last_tick),
            (IncidentKind::PlantStall, None, 1500, 1501)
        );
        assert_eq!(i[0].describe(), "plant-stall ticks 1500–1501 (80.2 ms)");
    }

    #[test]
    fn wake_stalls_seen_live() {
        let mut w = WakeStalls::new(1e-3);
        for (k, l) in [(10, 50_000), (11, 80_000_000), (12, 79_000_000), (13, 20_000), (40, 3_000_000)] {
            w.observe(k, l, 0);
        }
        let v: Vec<_> = w.incidents().map(|i| (i.first_tick, i.last_tick, i.duration_ms)).collect();
        assert_eq!(v, [(11, 12, 80.0), (40, 40, 3.0)]);
    }

    #[test]
    fn a_summary_written_before_incidents_still_reads() {
        let s = cotransport_scenario::Scenario::load("paper-trapezoid").unwrap();
        let mut v = serde_json::to_value(crate::summary::SummaryBuilder::new(&s, "sim").finish()).unwrap();
        assert_eq!(v["incidents"], serde_json::json!([]));
        v.as_object_mut().unwrap().remove("incidents");
        let old: crate::summary::Summary = serde_json::from_value(v).unwrap();
        assert!(old.incidents.is_empty());
    }

    #[test]
    fn incidents_read_and_write_as_the_summary_says() {
        let i = Incident { kind: IncidentKind::Restart, robot: Some(2), first_tick: 1, last_tick: 2, duration_ms: 2.0 };
        let v = serde_json::to_value(i).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"kind": "restart", "robot": 2, "first_tick": 1, "last_tick": 2, "duration_ms": 2.0})
        );
        let p = Incident { kind: IncidentKind::PlantStall, robot: None, ..i };
        assert!(serde_json::to_value(p).unwrap().get("robot").is_none(), "no robot for the plant");
        assert_eq!(serde_json::from_value::<Incident>(serde_json::to_value(p).unwrap()).unwrap(), p);
    }
}
