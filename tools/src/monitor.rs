//! `cotransport monitor [DOMAIN]`: a live terminal dashboard of a running domain.
//!
//! The monitor is an observer like the recorder: an iceoryx2 node named `monitor` with
//! read-only subscriptions to every robot's state and command services and to the plant's
//! telemetry (never a publisher, never an event listener, so the plant and the controllers do
//! nothing for it but append to one more subscriber queue). It runs at normal priority, off
//! the plant's core, drains its queues every 20 ms and redraws several times a second:
//! each robot's position error, contact force, contact angle, squeeze error, late and
//! rejected commands, safe-mode flag and round trip; the load's path against the desired one;
//! the plant's wake-up latency and tick. When the run ends it says so, releases the domain
//! and keeps the last picture until `q`.
//!
//! The same screen shows a finished run from its run directory (`--from RUN_DIR`), and
//! `--batch` prints plain-text frames instead of the dashboard (for scripts, logs and tests).

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use cotransport_kinematics::Planar;
use cotransport_runtime::ipc::{self, RelaySubscriber};
use cotransport_runtime::stats::{read_interval_log, LatencyHistogram, Percentiles};
use cotransport_runtime::{Domain, MonitorTick, RobotSample};
use nalgebra::Vector3;
use ratatui::backend::TestBackend;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style, Stylize};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType, LineGauge, Paragraph, Row, Table};
use ratatui::{Frame, Terminal};

use cotransport_record::incidents::{Incident, IncidentTracker, WakeStalls};
use cotransport_record::relay::RobotFigures;
use cotransport_record::summary::Table as SeriesTable;
use cotransport_run::supervisor::{list_domains, RunDescriptor};
use cotransport_scenario::scenario::Scenario;
use cotransport_scenario::UsageError;
use cotransport_sim::RobotStatus;

/// What `cotransport monitor` shows and how (the binary parses its flags into these).
#[derive(Debug, Clone)]
pub struct MonitorOptions {
    /// The domain to attach to (`None`: the newest running one).
    pub domain: Option<String>,
    /// Show a finished run from its run directory instead of a live domain.
    pub from: Option<PathBuf>,
    /// Screen refresh interval [ms].
    pub interval_ms: u64,
    /// Plain-text frames on stdout (one per interval, until the run ends) instead of the
    /// dashboard.
    pub batch: bool,
    /// With `batch`, only the last frame (when the run ends).
    pub last_only: bool,
    /// Frame size of `batch`, `COLUMNSxROWS`.
    pub size: String,
    /// How long to wait for a named domain to start, and for its recorder's relay [s].
    pub wait: f64,
}

/// Most load-path points kept for the plot (one every 10 ms of run time).
const PATH_POINTS: usize = 20_000;
/// Run time between two kept load-path points [s].
const PATH_EVERY_S: f64 = 0.01;

/// One robot's line on the dashboard.
#[derive(Clone, Debug, Default)]
pub struct RobotPanel {
    /// Distance of its attachment point from its desired one, now [m].
    pub position_error_m: f64,
    /// … and its largest since the monitor attached [m].
    pub position_error_max_m: f64,
    /// Magnitude of its contact force (translational part) [N].
    pub force_n: f64,
    /// Angle of its contact force from its inward normal [deg] (NaN: no force).
    pub contact_angle_deg: f64,
    /// … and its largest [deg].
    pub contact_angle_max_deg: f64,
    /// ‖f_s,i − f_sd,i‖, its block of the squeeze error [N].
    pub squeeze_error_n: f64,
    /// … and its largest [N].
    pub squeeze_error_max_n: f64,
    /// Late (missing) commands so far.
    pub late: u32,
    /// Rejected commands so far.
    pub rejected: u32,
    /// In safe mode now.
    pub safe: bool,
    /// Its round trips seen by the monitor (publish of the sample → send of the answer).
    pub round_trip: LatencyHistogram,
}

/// What the run is doing, as the monitor sees it.
#[derive(Clone, Debug, PartialEq)]
pub enum RunState {
    /// Attached, no tick seen yet (the plant is warming up).
    Waiting,
    /// Ticks are coming.
    Running,
    /// Nothing relayed for this long [s], and the likely reason.
    Silent(f64, String),
    /// The run is over (or this is a recording): why.
    Ended(String),
}

/// Everything the dashboard shows, fed tick by tick from a live domain or a recording.
#[derive(Clone, Debug)]
pub struct MonitorState {
    /// What is shown: the domain id or the run directory.
    pub source: String,
    /// Scenario name.
    pub scenario: String,
    /// Run mode (`lockstep`, `free`, `sim`).
    pub mode: String,
    /// Ticks the run will have.
    pub ticks_total: u64,
    /// Loop period [s].
    pub period_s: f64,
    /// Per robot.
    pub robots: Vec<RobotPanel>,
    /// Newest tick shown.
    pub tick: u64,
    /// Its time `t_k` [s].
    pub t_s: f64,
    /// First tick the monitor saw.
    pub first_tick: Option<u64>,
    /// Ticks analysed.
    pub ticks_seen: u64,
    /// Ticks the monitor missed (it fell behind, or a message was lost).
    pub missed: u64,
    /// The plant's wake-up latencies seen.
    pub plant_wake: LatencyHistogram,
    /// Every robot's round trips seen.
    pub round_trip_all: LatencyHistogram,
    /// The plant's overrun count.
    pub overruns: u64,
    /// The plant's heap allocations since its warm-up.
    pub plant_allocations: u64,
    /// Load pose `(θ, x, y)`.
    pub load: [f64; 3],
    /// Nominal desired load pose.
    pub desired: [f64; 3],
    /// ‖p_c − p_des‖ now [m].
    pub tracking_error_m: f64,
    /// … and its largest [m].
    pub tracking_error_max_m: f64,
    /// ‖f_s − f_sd‖ now [N].
    pub squeeze_error_n: f64,
    /// The load's path seen, `(x, y)`.
    pub path: Vec<(f64, f64)>,
    /// The desired path over the whole run, `(x, y)`.
    pub desired_path: Vec<(f64, f64)>,
    /// The run's state.
    pub state: RunState,
    /// Safe-mode episodes and controller stalls seen so far.
    pub tracker: IncidentTracker,
    /// Plant stalls seen so far (from the plant's wake-ups).
    pub wake_stalls: WakeStalls,
    /// A finished run's incidents, from its summary (they replace what was seen).
    pub recorded_incidents: Option<Vec<Incident>>,
    mask: Planar,
    last_path_t: f64,
}

impl MonitorState {
    /// An empty dashboard for `scenario`.
    pub fn new(scenario: &Scenario, source: &str, mode: &str) -> Self {
        let ticks = scenario.ticks();
        let samples = 400;
        let desired_path = (0..=samples)
            .map(|k| {
                let p = scenario.trajectory.pose(scenario.duration_s * k as f64 / samples as f64);
                (p[1], p[2])
            })
            .collect();
        Self {
            source: source.into(),
            scenario: scenario.name.clone(),
            mode: mode.into(),
            ticks_total: ticks,
            period_s: scenario.period_s,
            robots: vec![RobotPanel::default(); scenario.robots.len()],
            tick: 0,
            t_s: 0.0,
            first_tick: None,
            ticks_seen: 0,
            missed: 0,
            plant_wake: LatencyHistogram::new(),
            round_trip_all: LatencyHistogram::new(),
            overruns: 0,
            plant_allocations: 0,
            load: scenario.initial_pose.into(),
            desired: scenario.trajectory.pose(0.0).into(),
            tracking_error_m: 0.0,
            tracking_error_max_m: 0.0,
            squeeze_error_n: 0.0,
            path: Vec::new(),
            desired_path,
            state: RunState::Waiting,
            tracker: IncidentTracker::new(scenario.robots.len(), scenario.period_s),
            wake_stalls: WakeStalls::new(scenario.period_s),
            recorded_incidents: None,
            mask: scenario.contact.mask(),
            last_path_t: f64::NEG_INFINITY,
        }
    }

    fn robot(&mut self, i: usize, tick: u64, f: RobotFigures, status: RobotStatus) {
        let p = &mut self.robots[i];
        p.position_error_m = f.position_error_m;
        p.force_n = f.force_n;
        p.contact_angle_deg = f.contact_angle_deg;
        p.squeeze_error_n = f.squeeze_error_n;
        // Maxima over samples k ≥ 2, as in the summary (samples 0 and 1 carry f = 0).
        if tick >= 2 {
            p.position_error_max_m = p.position_error_max_m.max(f.position_error_m);
            if f.contact_angle_deg.is_finite() {
                p.contact_angle_max_deg = p.contact_angle_max_deg.max(f.contact_angle_deg);
            }
            p.squeeze_error_max_n =
                if f.squeeze_error_n.is_nan() { f64::NAN } else { p.squeeze_error_max_n.max(f.squeeze_error_n) };
        }
        p.late = status.late;
        p.rejected = status.rejected;
        p.safe = status.safe;
        self.tracker.observe(i, tick, status);
    }

    /// The incidents: a finished run's from its summary, else those seen so far (the open ones
    /// up to now), in the order they began. Seen live, a plant stall is a wake-up more than a
    /// period late; the summary also has the ticks that waited for a stalled controller's core.
    pub fn incidents(&self) -> Vec<Incident> {
        if let Some(v) = &self.recorded_incidents {
            return v.clone();
        }
        let mut v = self.tracker.incidents();
        v.extend(self.wake_stalls.incidents().copied());
        cotransport_record::incidents::sort(&mut v);
        v
    }

    /// Takes in one tick relayed by the recorder (a live run).
    pub fn observe_relay(&mut self, m: &MonitorTick) {
        let n = (m.robots as usize).min(self.robots.len());
        for i in 0..n {
            let f = RobotFigures {
                position_error_m: m.position_error_m[i],
                force_n: m.force_n[i],
                contact_angle_deg: m.contact_angle_deg[i],
                squeeze_error_n: m.squeeze_error_robot_n[i],
            };
            let status = RobotStatus { safe: m.safe[i] != 0, late: m.late[i], rejected: m.rejected[i] };
            self.robot(i, m.tick, f, status);
            if m.round_trip_ns[i] >= 0 {
                self.robots[i].round_trip.record_ns(m.round_trip_ns[i]);
                self.round_trip_all.record_ns(m.round_trip_ns[i]);
            }
        }
        self.plant_wake.record_ns(m.wake_latency_ns);
        self.wake_stalls.observe(m.tick, m.wake_latency_ns, m.stall_delay_ns);
        self.overruns = m.overruns;
        self.plant_allocations = m.plant_allocations;
        self.load_at(m.tick, m.t_s, &m.pose, &m.desired, m.tracking_error_m, m.squeeze_error_n);
    }

    fn load_at(&mut self, tick: u64, t_s: f64, pose: &[f64; 3], desired: &[f64; 3], tracking_m: f64, squeeze_n: f64) {
        if self.first_tick.is_none() {
            self.first_tick = Some(tick);
        }
        self.state = RunState::Running;
        self.tick = tick;
        self.t_s = t_s;
        self.ticks_seen += 1;
        self.load = *pose;
        self.desired = *desired;
        self.tracking_error_m = tracking_m;
        if tick >= 2 {
            // NaN (a plant without ground truth) stays NaN: unknown, not the maximum's 0.
            self.tracking_error_max_m =
                if tracking_m.is_nan() { f64::NAN } else { self.tracking_error_max_m.max(tracking_m) };
        }
        self.squeeze_error_n = squeeze_n;
        let drawable = pose[1].is_finite() && pose[2].is_finite();
        if drawable && t_s - self.last_path_t >= PATH_EVERY_S - 1e-9 && self.path.len() < PATH_POINTS {
            self.path.push((pose[1], pose[2]));
            self.last_path_t = t_s;
        }
    }

    /// The dashboard of a finished run, from its run directory (`load.csv`, `robots.csv`,
    /// `timing.hlog` and its summary): every tick is replayed, so maxima run over the run.
    pub fn from_run_dir(dir: &Path) -> Result<Self> {
        let summary = cotransport_record::summary::Summary::read_run_dir(dir)?;
        let scenario = run_scenario(dir)?;
        let mut st = Self::new(&scenario, &dir.display().to_string(), &summary.mode);
        let load = SeriesTable::read(&dir.join("load.csv")).context("reading load.csv")?;
        let robots = SeriesTable::read(&dir.join("robots.csv")).context("reading robots.csv")?;
        let n = st.robots.len();
        if robots.rows() != load.rows() * n {
            bail!(
                "{}: robots.csv has {} rows for {} ticks of {n} robots (a different scenario?)",
                dir.display(),
                robots.rows(),
                load.rows()
            );
        }
        let c = |t: &SeriesTable, name: &str| t.col(name).to_vec();
        let (rx, ry, rth) = (c(&robots, "x_x"), c(&robots, "x_y"), c(&robots, "x_theta"));
        let (dx, dy, dth) = (c(&robots, "xdes_x"), c(&robots, "xdes_y"), c(&robots, "xdes_theta"));
        let (ft, fx, fy) = (c(&robots, "f_tau"), c(&robots, "f_x"), c(&robots, "f_y"));
        let (st_, sx, sy) = (c(&robots, "fs_tau"), c(&robots, "fs_x"), c(&robots, "fs_y"));
        let (dt, dfx, dfy) = (c(&robots, "fsd_tau"), c(&robots, "fsd_x"), c(&robots, "fsd_y"));
        let (ang, safe, late, rej) =
            (c(&robots, "contact_angle_deg"), c(&robots, "safe"), c(&robots, "late"), c(&robots, "rejected"));
        let (tick, t) = (c(&load, "tick"), c(&load, "t_s"));
        let (lth, lx, ly) = (c(&load, "theta"), c(&load, "x"), c(&load, "y"));
        let (ldth, ldx, ldy) = (c(&load, "theta_des"), c(&load, "x_des"), c(&load, "y_des"));
        let (trk, sq) = (c(&load, "tracking_error_m"), c(&load, "squeeze_error_n"));
        for k in 0..load.rows() {
            for i in 0..n {
                let j = k * n + i;
                let status = RobotStatus { safe: safe[j] != 0.0, late: late[j] as u32, rejected: rej[j] as u32 };
                let f = RobotFigures::new(
                    &[rth[j], rx[j], ry[j]],
                    &[dth[j], dx[j], dy[j]],
                    &[ft[j], fx[j], fy[j]],
                    if k >= 2 { ang[j] } else { f64::NAN },
                    &Vector3::new(st_[j], sx[j], sy[j]),
                    &Vector3::new(dt[j], dfx[j], dfy[j]),
                    &st.mask,
                );
                st.robot(i, tick[k] as u64, f, status);
            }
            st.load_at(tick[k] as u64, t[k], &[lth[k], lx[k], ly[k]], &[ldth[k], ldx[k], ldy[k]], trk[k], sq[k]);
        }
        if let Ok(text) = std::fs::read(dir.join("timing.hlog")) {
            for (tag, h) in read_interval_log(&text).context("reading timing.hlog")? {
                match tag.as_str() {
                    "plant_wake" => st.plant_wake = h,
                    "round_trip" => st.round_trip_all = h,
                    "round_trip_first" if n > 0 => st.robots[0].round_trip = h,
                    _ => {}
                }
            }
        }
        st.ticks_total = summary.ticks;
        st.recorded_incidents = Some(summary.incidents.clone());
        st.overruns = summary.timing.as_ref().map_or(0, |t| t.overruns);
        st.state =
            RunState::Ended(format!("recorded run, {} ticks, {} late commands", summary.ticks, summary.late_commands));
        Ok(st)
    }
}

/// The scenario of a run directory: the launcher's descriptor (`run.json`, with every
/// override), else the saved `scenario.toml`.
fn run_scenario(dir: &Path) -> Result<Scenario> {
    if let Ok(text) = std::fs::read_to_string(dir.join("run.json")) {
        let d: RunDescriptor = serde_json::from_str(&text).with_context(|| format!("{}/run.json", dir.display()))?;
        return Ok(d.scenario()?);
    }
    let text = std::fs::read_to_string(dir.join("scenario.toml"))
        .with_context(|| format!("{} has no scenario.toml", dir.display()))?;
    Ok(Scenario::parse(&text, &dir.join("scenario.toml").display().to_string(), "run")?)
}

/// No relayed tick for this long: look whether the run is still alive.
const SILENT_AFTER: Duration = Duration::from_millis(1500);

/// A live domain, observed through its recorder's relay of analysed ticks
/// ([`cotransport_runtime::ipc::RelayPublisher`]): the monitor never subscribes to the
/// real-time processes themselves.
pub struct LiveFeed {
    domain: Domain,
    relay: RelaySubscriber,
    last_tick: Option<u64>,
    last_message: Instant,
    ended: Option<String>,
}

impl LiveFeed {
    /// Attaches to `domain`, waiting up to `wait` for its recorder's relay.
    pub fn attach(domain: &Domain, wait: Duration) -> Result<Self> {
        let relay = RelaySubscriber::open(domain, wait).with_context(|| {
            format!(
                "attaching to domain {} (its recorder relays the ticks; at most {} monitors at once)",
                domain.id(),
                ipc::MAX_MONITORS
            )
        })?;
        Ok(Self { domain: domain.clone(), relay, last_tick: None, last_message: Instant::now(), ended: None })
    }

    /// Takes in every relayed tick. `Some(reason)` once the run is over.
    pub fn poll(&mut self, st: &mut MonitorState) -> Result<Option<String>> {
        let (last_tick, ended) = (&mut self.last_tick, &mut self.ended);
        let mut got = false;
        self.relay
            .drain(|m| {
                got = true;
                if last_tick.is_some_and(|l| m.tick <= l) {
                    return; // a restarted recorder's overlap
                }
                if let Some(l) = *last_tick {
                    st.missed += m.tick - l - 1;
                }
                *last_tick = Some(m.tick);
                st.observe_relay(m);
                if m.flags & RobotSample::FLAG_STOP != 0 {
                    *ended = Some(format!(
                        "the run was stopped at tick {} (a signal, a fault, or the plant is gone)",
                        m.tick
                    ));
                } else if m.flags & RobotSample::FLAG_LAST != 0 {
                    *ended = Some(format!("the run finished: {} ticks", m.tick + 1));
                }
            })
            .context("reading the recorder's relay")?;
        if got {
            self.last_message = Instant::now();
        }
        if let Some(why) = self.ended.clone() {
            return Ok(Some(why));
        }
        let silent = self.last_message.elapsed();
        if silent > SILENT_AFTER {
            let alive = |who: &str| ipc::nodes(&self.domain).iter().any(|(name, alive)| *alive && name == who);
            match (alive("plant"), alive("recorder")) {
                (false, false) => {
                    return Ok(Some(format!(
                        "the run is gone (nothing for {:.1} s, no live plant or recorder){}",
                        silent.as_secs_f64(),
                        if st.ticks_seen > 0 { format!("; last tick {}", st.tick) } else { String::new() }
                    )))
                }
                (true, false) => st.state = RunState::Silent(silent.as_secs_f64(), "the recorder is down".into()),
                (_, true) if st.ticks_seen == 0 => st.state = RunState::Waiting,
                (_, true) => st.state = RunState::Silent(silent.as_secs_f64(), "the plant stalled?".into()),
            }
        }
        Ok(None)
    }
}

fn us(v: f64) -> String {
    if v >= 10_000.0 {
        format!("{:.1}m", v / 1e3)
    } else if v >= 100.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.1}")
    }
}

fn percentile_spans(p: &Percentiles) -> String {
    if p.count == 0 {
        return "—".into();
    }
    format!("p50 {}  p99 {}  p99.9 {}  max {}", us(p.p50), us(p.p99), us(p.p999), us(p.max))
}

/// Draws the dashboard.
pub fn draw(f: &mut Frame<'_>, st: &MonitorState) {
    let n = st.robots.len() as u16;
    let [header, robots, incidents, bottom, footer] = Layout::vertical([
        Constraint::Length(4),
        Constraint::Length((n + 3).min(16)),
        Constraint::Length(SHOWN_INCIDENTS as u16 + 2),
        Constraint::Min(8),
        Constraint::Length(1),
    ])
    .areas(f.area());
    draw_header(f, header, st);
    draw_robots(f, robots, st);
    draw_incidents(f, incidents, st);
    let [chart, side] = Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(bottom);
    draw_path(f, chart, st);
    draw_plant(f, side, st);
    let help = match &st.state {
        RunState::Ended(_) => " q quit · the run is over: the domain is released, this is its last picture",
        _ => " q quit · read-only observer (iceoryx2 node 'monitor'), off the plant's core",
    };
    f.render_widget(Paragraph::new(help).dark_gray(), footer);
}

fn draw_header(f: &mut Frame<'_>, area: Rect, st: &MonitorState) {
    let (state, color) = match &st.state {
        RunState::Waiting => ("waiting for the first tick".to_string(), Color::Yellow),
        RunState::Running => ("running".to_string(), Color::Green),
        RunState::Silent(s, why) => (format!("nothing for {s:.1} s ({why})"), Color::Red),
        RunState::Ended(why) => (format!("ended — {why}"), Color::Cyan),
    };
    let block = Block::bordered().title(Line::from(vec![
        Span::raw(" cotransport monitor · "),
        Span::styled(st.source.clone(), Style::new().bold()),
        Span::raw(format!(" · {} · {} · {} robots ", st.scenario, st.mode, st.robots.len())),
    ]));
    let inner = block.inner(area);
    f.render_widget(block, area);
    let [l1, l2] = Layout::vertical([Constraint::Length(1), Constraint::Length(1)]).areas(inner);
    let line = Line::from(vec![Span::raw(format!(
        "tick {} / {}   t = {:.3} s   ticks seen {} (from tick {})   missed {}",
        st.tick,
        st.ticks_total,
        st.t_s,
        st.ticks_seen,
        st.first_tick.map_or("—".into(), |t| t.to_string()),
        st.missed
    ))]);
    f.render_widget(Paragraph::new(line), l1);
    let ratio = if st.ticks_total > 0 { ((st.tick + 1) as f64 / st.ticks_total as f64).clamp(0.0, 1.0) } else { 0.0 };
    f.render_widget(
        LineGauge::default()
            .filled_style(Style::new().fg(color))
            .label(Span::styled(
                format!("{:>3.0} % {state} ", ratio * 100.0),
                Style::new().fg(color).add_modifier(Modifier::BOLD),
            ))
            .ratio(ratio),
        l2,
    );
}

fn draw_robots(f: &mut Frame<'_>, area: Rect, st: &MonitorState) {
    let header = Row::new([
        "robot",
        "pos err mm",
        "max",
        "|f| N",
        "angle °",
        "max",
        "squeeze err N",
        "max",
        "late",
        "rejected",
        "mode",
        "rt p50 µs",
        "p99",
        "max",
    ])
    .style(Style::new().bold());
    let rows = st.robots.iter().enumerate().map(|(i, r)| {
        let rt = r.round_trip.percentiles();
        let rtc = |v: f64| if rt.count == 0 { "—".to_string() } else { us(v) };
        let angle = |a: f64| if a.is_finite() { format!("{a:.2}") } else { "—".into() };
        let mode =
            if r.safe { Span::styled("SAFE", Style::new().fg(Color::Red).bold()) } else { Span::raw("ok").green() };
        let late = if r.late > 0 { Span::raw(r.late.to_string()).yellow() } else { Span::raw("0") };
        let rej = if r.rejected > 0 { Span::raw(r.rejected.to_string()).red() } else { Span::raw("0") };
        Row::new(vec![
            Line::from((i + 1).to_string()),
            Line::from(format!("{:.3}", r.position_error_m * 1e3)),
            Line::from(format!("{:.3}", r.position_error_max_m * 1e3)),
            Line::from(format!("{:.2}", r.force_n)),
            Line::from(angle(r.contact_angle_deg)),
            Line::from(angle(r.contact_angle_max_deg)),
            Line::from(format!("{:.3}", r.squeeze_error_n)),
            Line::from(format!("{:.3}", r.squeeze_error_max_n)),
            Line::from(late),
            Line::from(rej),
            Line::from(mode),
            Line::from(rtc(rt.p50)),
            Line::from(rtc(rt.p99)),
            Line::from(rtc(rt.max)),
        ])
    });
    let widths = [
        Constraint::Length(5),
        Constraint::Length(10),
        Constraint::Length(8),
        Constraint::Length(7),
        Constraint::Length(7),
        Constraint::Length(6),
        Constraint::Length(13),
        Constraint::Length(7),
        Constraint::Length(6),
        Constraint::Length(8),
        Constraint::Length(5),
        Constraint::Length(9),
        Constraint::Length(6),
        Constraint::Length(6),
    ];
    let more = if st.robots.len() > 13 { format!(" (first 13 of {})", st.robots.len()) } else { String::new() };
    f.render_widget(
        Table::new(rows, widths).header(header).block(Block::bordered().title(format!(" robots{more} "))),
        area,
    );
}

/// The latest incidents the dashboard lists.
const SHOWN_INCIDENTS: usize = 3;

fn draw_incidents(f: &mut Frame<'_>, area: Rect, st: &MonitorState) {
    let all = st.incidents();
    let lines: Vec<Line> = if all.is_empty() {
        vec![Line::from("none so far").green()]
    } else {
        all.iter().rev().take(SHOWN_INCIDENTS).map(|i| Line::from(i.describe()).yellow()).collect()
    };
    let title = match all.len() {
        0 => " incidents ".to_string(),
        n if n > SHOWN_INCIDENTS => format!(" incidents: {n}, the latest {SHOWN_INCIDENTS} "),
        n => format!(" incidents: {n} "),
    };
    f.render_widget(Paragraph::new(lines).block(Block::bordered().title(title)), area);
}

fn draw_path(f: &mut Frame<'_>, area: Rect, st: &MonitorState) {
    let here = (st.load[1], st.load[2]);
    let pts = st.desired_path.iter().chain(&st.path).chain(std::iter::once(&here));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in pts.filter(|(x, y)| x.is_finite() && y.is_finite()) {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    let pad = |a: f64, b: f64| {
        let m = ((b - a) * 0.08).max(0.01);
        [a - m, b + m]
    };
    let (xb, yb) = if x0.is_finite() { (pad(x0, x1), pad(y0, y1)) } else { ([-1.0, 1.0], [-1.0, 1.0]) };
    // Nothing to draw for a load that is not known (a plant without ground truth).
    let now: &[(f64, f64)] =
        if st.load[1].is_finite() && st.load[2].is_finite() { &[(st.load[1], st.load[2])] } else { &[] };
    let target = [(st.desired[1], st.desired[2])];
    let data = vec![
        Dataset::default()
            .name("desired")
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(Color::DarkGray))
            .data(&st.desired_path),
        Dataset::default()
            .name("load")
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(Color::Cyan))
            .data(&st.path),
        Dataset::default().name("desired now").marker(Marker::Dot).style(Style::new().fg(Color::Yellow)).data(&target),
        Dataset::default().name("load now").marker(Marker::Block).style(Style::new().fg(Color::Magenta)).data(now),
    ];
    let label = |v: f64| Span::raw(format!("{v:.2}"));
    let chart = Chart::new(data)
        .block(Block::bordered().title(" load path (x, y) [m] vs desired "))
        .x_axis(Axis::default().bounds(xb).labels([label(xb[0]), label((xb[0] + xb[1]) / 2.0), label(xb[1])]))
        .y_axis(Axis::default().bounds(yb).labels([label(yb[0]), label((yb[0] + yb[1]) / 2.0), label(yb[1])]))
        .legend_position(Some(ratatui::widgets::LegendPosition::TopLeft))
        .hidden_legend_constraints((Constraint::Ratio(1, 2), Constraint::Ratio(1, 2)));
    f.render_widget(chart, area);
}

fn draw_plant(f: &mut Frame<'_>, area: Rect, st: &MonitorState) {
    let key = |k: &str| Span::styled(format!("{k:<16}"), Style::new().bold());
    let lines = vec![
        Line::from(vec![key("wake-up [µs]"), Span::raw(percentile_spans(&st.plant_wake.percentiles()))]),
        Line::from(vec![key("round trip [µs]"), Span::raw(percentile_spans(&st.round_trip_all.percentiles()))]),
        Line::from(vec![
            key("plant"),
            Span::raw(format!("overruns {}   allocations {}", st.overruns, st.plant_allocations)),
        ]),
        Line::from(""),
        Line::from(vec![
            key("load (θ, x, y)"),
            Span::raw(if st.load.iter().all(|v| v.is_finite()) {
                format!("{:+.4} rad  {:+.4} m  {:+.4} m", st.load[0], st.load[1], st.load[2])
            } else {
                "unknown: the plant has no ground truth".into()
            }),
        ]),
        Line::from(vec![
            key("desired"),
            Span::raw(format!("{:+.4} rad  {:+.4} m  {:+.4} m", st.desired[0], st.desired[1], st.desired[2])),
        ]),
        Line::from(vec![
            key("tracking error"),
            Span::raw(if st.tracking_error_m.is_nan() {
                "unknown".into()
            } else {
                format!("{:.3} mm (max {:.3} mm)", st.tracking_error_m * 1e3, st.tracking_error_max_m * 1e3)
            }),
        ]),
        Line::from(vec![
            key("squeeze error"),
            Span::raw(if st.squeeze_error_n.is_nan() {
                "unknown".into()
            } else {
                format!("{:.3e} N", st.squeeze_error_n)
            }),
        ]),
    ];
    f.render_widget(Paragraph::new(lines).block(Block::bordered().title(" plant and load ")), area);
}

/// The dashboard as plain text, `cols` × `rows` (for `--batch` and tests).
pub fn render_text(st: &MonitorState, cols: u16, rows: u16) -> String {
    let mut t = Terminal::new(TestBackend::new(cols, rows)).expect("test backend");
    t.draw(|f| draw(f, st)).expect("draw");
    let buf = t.backend().buffer();
    let mut out = String::with_capacity((cols as usize + 1) * rows as usize * 2);
    for y in 0..rows {
        let mut line = String::new();
        for x in 0..cols {
            line.push_str(buf[(x, y)].symbol());
        }
        out.push_str(line.trim_end());
        out.push('\n');
    }
    out
}

fn parse_size(s: &str) -> Result<(u16, u16)> {
    let bad = || UsageError(format!("--size {s}: expected COLUMNSxROWS, e.g. 120x36 (at least 80x24)"));
    let (c, r) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (c, r): (u16, u16) = (c.trim().parse().map_err(|_| bad())?, r.trim().parse().map_err(|_| bad())?);
    if c < 80 || r < 24 {
        return Err(bad().into());
    }
    Ok((c, r))
}

/// The domain to attach to: the one named (waiting up to `wait` for its launcher to describe
/// it, so a monitor may be started before the run), else the newest running one.
fn pick_domain(name: Option<&str>, wait: Duration) -> Result<(Domain, RunDescriptor)> {
    let domain = match name {
        Some(id) => Domain::named(id).map_err(|e| UsageError(format!("domain '{id}': {e}")))?,
        None => {
            let running: Vec<_> = list_domains().into_iter().filter(|d| d.state == "running").collect();
            let Some(d) = running.into_iter().find(|d| d.scenario.is_some()) else {
                return Err(UsageError(
                    "no running domain to attach to (start one with `cotransport run`; `cotransport domains` lists them)"
                        .into(),
                )
                .into());
            };
            Domain::named(&d.domain).map_err(|e| UsageError(e.to_string()))?
        }
    };
    let t = Instant::now();
    while name.is_some() && RunDescriptor::read(&domain).is_none() && t.elapsed() < wait {
        std::thread::sleep(Duration::from_millis(20));
    }
    let desc = RunDescriptor::read(&domain).ok_or_else(|| {
        UsageError(format!(
            "domain {} has no run descriptor ({}) after {:.0} s: it is not running, or was not started by `cotransport run` (`cotransport domains` lists the running ones)",
            domain.id(),
            domain.root().join("run.json").display(),
            wait.as_secs_f64()
        ))
    })?;
    Ok((domain, desc))
}

/// Keeps the monitor off the plant's core (when the machine has another).
fn keep_off(core: Option<usize>) {
    let cores = cotransport_runtime::rt::cores();
    let Some(core) = core.filter(|&c| c < cores && cores > 1) else { return };
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes within it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for c in (0..cores).filter(|&c| c != core) {
            libc::CPU_SET(c, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

/// `cotransport monitor`.
pub fn main(a: &MonitorOptions) -> Result<ExitCode> {
    let size = parse_size(&a.size)?;
    if !(a.wait.is_finite() && a.wait >= 0.0) {
        return Err(UsageError(format!("--wait {}: must be a number of seconds ≥ 0", a.wait)).into());
    }
    let batch = a.batch || !std::io::stdout().is_terminal();
    if let Some(dir) = &a.from {
        let st = MonitorState::from_run_dir(dir)?;
        return if batch { print_frame(&st, size).map(|_| ExitCode::SUCCESS) } else { interactive(st, None, a) };
    }
    ipc::quiet_logs();
    let (domain, desc) = pick_domain(a.domain.as_deref(), Duration::from_secs_f64(a.wait))?;
    let scenario =
        desc.scenario().with_context(|| format!("the scenario of domain {} ({})", domain.id(), desc.name))?;
    keep_off(desc.plant_core);
    let feed = LiveFeed::attach(&domain, Duration::from_secs_f64(a.wait))?;
    let st = MonitorState::new(&scenario, domain.id(), &desc.mode);
    if batch {
        batch_loop(st, feed, a, size)
    } else {
        interactive(st, Some(feed), a)
    }
}

fn print_frame(st: &MonitorState, (cols, rows): (u16, u16)) -> Result<()> {
    let mut out = std::io::stdout().lock();
    out.write_all(render_text(st, cols, rows).as_bytes())?;
    out.flush()?;
    Ok(())
}

fn batch_loop(mut st: MonitorState, feed: LiveFeed, a: &MonitorOptions, size: (u16, u16)) -> Result<ExitCode> {
    cotransport_run::processes::catch_stop_signals();
    let interval = Duration::from_millis(a.interval_ms);
    let mut feed = Some(feed);
    let mut last = Instant::now();
    while let Some(f) = feed.as_mut() {
        if let Some(why) = f.poll(&mut st)? {
            st.state = RunState::Ended(why);
            feed = None; // releases the domain
        }
        if cotransport_run::processes::stop_requested() {
            break;
        }
        if feed.is_some() && !a.last_only && last.elapsed() >= interval {
            print_frame(&st, size)?;
            last = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    print_frame(&st, size)?;
    Ok(ExitCode::SUCCESS)
}

fn interactive(mut st: MonitorState, mut feed: Option<LiveFeed>, a: &MonitorOptions) -> Result<ExitCode> {
    use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
    let interval = Duration::from_millis(a.interval_ms);
    let mut terminal =
        ratatui::try_init().context("starting the terminal dashboard (use --batch without a terminal)")?;
    let result = (|| -> Result<()> {
        let mut last = Instant::now() - interval;
        loop {
            if let Some(f) = feed.as_mut() {
                match f.poll(&mut st) {
                    Ok(Some(why)) => {
                        st.state = RunState::Ended(why);
                        feed = None;
                    }
                    Ok(None) => {}
                    Err(e) => {
                        st.state = RunState::Ended(format!("lost the domain: {e:#}"));
                        feed = None;
                    }
                }
            }
            if last.elapsed() >= interval {
                terminal.draw(|f| draw(f, &st))?;
                last = Instant::now();
            }
            if event::poll(Duration::from_millis(20))? {
                if let Event::Key(k) = event::read()? {
                    let ctrl_c = k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
                    if k.kind == KeyEventKind::Press && (matches!(k.code, KeyCode::Char('q') | KeyCode::Esc) || ctrl_c)
                    {
                        return Ok(());
                    }
                }
            }
        }
    })();
    ratatui::restore();
    result.map(|_| ExitCode::SUCCESS)
}
