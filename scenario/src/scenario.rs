//! Scenario files: TOML read with serde (`deny_unknown_fields`), then validated. Every error
//! names the file, line and column, what is wrong and what is allowed (exit code 2 at the CLI).
//!
//! A scenario fixes the period, the duration, the load, the robots, the contact model, the
//! gains, the squeeze set point, the trajectory, per-robot clock skew and the sensor model.
//! See `scenarios/paper-trapezoid.toml` for a commented example of every section.

use std::ops::Range;
use std::path::{Path, PathBuf};

use cotransport_controllers::{
    CentralizedSqueezeLaw, DecentralizedLaw, ForceGains, GainAdaptation, IntegralForceLaw, LeaderFollowerLaw,
    MotionGains, RobotLaw, RobotTrajectory, Role, SetpointFrame, Trajectory,
};
use cotransport_core::LocalClock;
use cotransport_kinematics::{ring, ContactModel, Grasp, GraspDefect, Planar};
use cotransport_plant::{
    ForceSensor, ForceSensorConfig, LoadParams, LoadState, Plant, PlantModel, RobotBody, SafetyConfig, SafetyGate,
};
use nalgebra::{DVector, Vector2, Vector3};
use serde::{Deserialize, Serialize};

pub use crate::input::ScenarioError;
use crate::wire;

/// Which control scheme the robots run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum LawKind {
    /// The paper's decentralized motion (14) and force (20) control.
    #[default]
    Decentralized,
    /// Centralized squeeze control (18): one controller sees all forces and knows `A`.
    Centralized,
    /// One leader position-controlled, the others force-compliant.
    LeaderFollower,
}

impl LawKind {
    /// The scenario-file name.
    pub fn name(self) -> &'static str {
        match self {
            LawKind::Decentralized => "decentralized",
            LawKind::Centralized => "centralized",
            LawKind::LeaderFollower => "leader-follower",
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The file's shape (serde). Field names carry their units.

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: Option<String>,
    #[serde(default)]
    description: String,
    #[serde(default = "default_period_ms")]
    period_ms: f64,
    duration_s: f64,
    #[serde(default = "one")]
    substeps: u32,
    #[serde(default)]
    law: LawKind,
    #[serde(default = "one_usize")]
    leader: usize,
    load: RawLoad,
    #[serde(default)]
    contact: RawContact,
    robots: RawRobots,
    gains: RawGains,
    squeeze: RawSqueeze,
    trajectory: RawTrajectory,
    #[serde(default)]
    skew: Vec<RawSkew>,
    #[serde(default)]
    sensor: RawSensor,
    #[serde(default)]
    identify: RawIdentify,
    #[serde(default)]
    runtime: RawRuntime,
    #[serde(default)]
    safety: RawSafety,
    #[serde(default)]
    fault: Vec<crate::faults::RawFault>,
    #[serde(default)]
    supervision: RawSupervision,
}

/// `[safety]`: the plant's watchdog and actuator limits.
#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawSafety {
    watchdog_ticks: Option<u32>,
    mode: Option<cotransport_plant::SafeMode>,
    max_force_n: Option<f64>,
    max_torque_nm: Option<f64>,
    hold_kp: Option<f64>,
    hold_kd: Option<f64>,
    damping_nspm: Option<f64>,
    comply_max_speed_mps: Option<f64>,
    comply_inertia_fraction: Option<f64>,
}

/// `[supervision]`: what the launcher does when a controller or the recorder dies.
#[derive(Deserialize, Serialize, Default, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RawSupervision {
    /// `"never"` or `"on-failure"`.
    pub restart: Option<RestartPolicy>,
    /// Restarts allowed per controller.
    pub max_restarts: Option<u32>,
    /// Wait before a restart [s].
    pub backoff_s: Option<f64>,
}

/// Whether the launcher restarts a dead controller.
#[derive(Deserialize, serde::Serialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// A dead controller stays dead (its robot stays in safe mode).
    Never,
    /// A controller that exits with an error or is killed is restarted.
    #[default]
    OnFailure,
}

fn default_period_ms() -> f64 {
    1.0
}
fn one() -> u32 {
    1
}
fn one_usize() -> usize {
    1
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLoad {
    mass_kg: f64,
    inertia_kg_m2: f64,
    #[serde(default)]
    damping_rot_nms: f64,
    #[serde(default)]
    damping_lin_nspm: f64,
    #[serde(default)]
    initial_pose: [f64; 3],
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawContact {
    #[serde(default)]
    model: ContactModel,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRobots {
    mass_kg: f64,
    #[serde(default)]
    inertia_kg_m2: Option<f64>,
    ring: Option<RawRing>,
    attach_m: Option<Vec<[f64; 2]>>,
}

#[derive(Deserialize, Serialize, Clone, Copy, Debug)]
#[serde(deny_unknown_fields)]
struct RawRing {
    count: usize,
    radius_m: f64,
    #[serde(default)]
    phase_rad: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGains {
    kp: f64,
    kd: f64,
    kf: f64,
    kp_rot: Option<f64>,
    kd_rot: Option<f64>,
    adaptation: Option<RawAdaptation>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAdaptation {
    alpha_per_s: f64,
    beta: f64,
}

#[derive(Deserialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
enum RawFrame {
    #[default]
    Contact,
    World,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSqueeze {
    magnitude_n: Option<f64>,
    vectors_n: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    frame: RawFrame,
}

#[derive(Deserialize, Clone, Copy, PartialEq, Eq, Debug)]
#[serde(rename_all = "lowercase")]
enum RawKind {
    Hold,
    Trapezoid,
    Circle,
}

#[derive(Deserialize, Clone, Copy, PartialEq, Eq, Debug, Default)]
#[serde(rename_all = "lowercase")]
enum RawDirection {
    #[default]
    Ccw,
    Cw,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTrajectory {
    kind: RawKind,
    target: Option<[f64; 3]>,
    start_s: Option<f64>,
    duration_s: Option<f64>,
    accel_s: Option<f64>,
    centre_m: Option<[f64; 2]>,
    radius_m: Option<f64>,
    period_s: Option<f64>,
    #[serde(default)]
    direction: RawDirection,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSkew {
    robot: usize,
    #[serde(default)]
    offset_s: f64,
    #[serde(default)]
    drift_ppm: f64,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawSensor {
    #[serde(default)]
    noise_std_n: f64,
    #[serde(default)]
    bias_n: [f64; 3],
    #[serde(default)]
    delay_ticks: usize,
    #[serde(default)]
    seed: u64,
}

/// `[runtime]`: how `cotransport run` places and drives the processes.
#[derive(Deserialize, Serialize, Default, Clone, Debug, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RawRuntime {
    /// `"lockstep"` or `"free"`.
    pub mode: Option<RunMode>,
    /// `"sample"` or `"wall"`.
    pub time: Option<TimeMode>,
    /// Core of the plant.
    pub plant_core: Option<usize>,
    /// Cores of the controllers (assigned round-robin).
    pub controller_cores: Option<Vec<usize>>,
    /// SCHED_FIFO priority of the plant.
    pub plant_priority: Option<u8>,
    /// SCHED_FIFO priority of the controllers.
    pub controller_priority: Option<u8>,
    /// `"iceoryx2"` or `"zenoh"` (every controller over the network).
    pub transport: Option<cotransport_core::transport::TransportKind>,
    /// Robots whose controllers talk Zenoh, the others iceoryx2.
    pub zenoh_robots: Option<Vec<usize>>,
    /// The plant's Zenoh endpoints.
    pub listen: Option<Vec<String>>,
    /// The endpoint Zenoh controllers connect to (`{robot}` replaced).
    pub connect: Option<String>,
    /// The Zenoh links' certificates (a directory `cotransport certs` made).
    pub certs: Option<std::path::PathBuf>,
}

impl RestartPolicy {
    /// Every policy, for a command line's choices.
    pub const ALL: [Self; 2] = [Self::Never, Self::OnFailure];

    /// The name used in scenario files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Never => "never",
            Self::OnFailure => "on-failure",
        }
    }
}

/// How controllers are woken (docs/DESIGN.md, "The tick").
#[derive(Deserialize, serde::Serialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum RunMode {
    /// Controllers wake on the plant's event.
    #[default]
    Lockstep,
    /// Each controller has its own periodic timer.
    Free,
}

impl RunMode {
    /// Every mode, for a command line's choices.
    pub const ALL: [Self; 2] = [Self::Lockstep, Self::Free];

    /// The name used in summaries.
    pub fn name(self) -> &'static str {
        match self {
            RunMode::Lockstep => "lockstep",
            RunMode::Free => "free",
        }
    }

    /// The controller loop's mode for a run in this mode with period `period_ns`: a
    /// free-running controller's own grid starts half a period after the plant's deadlines
    /// (docs/DESIGN.md, "The tick"). The one place the file's vocabulary becomes the loop's.
    pub fn controller_mode(self, period_ns: u64) -> cotransport_controllers::config::Mode {
        use cotransport_controllers::config::Mode;
        match self {
            RunMode::Lockstep => Mode::Lockstep,
            RunMode::Free => Mode::Free { phase_ns: period_ns / 2 },
        }
    }
}

/// Which time a controller's clock transforms (docs/DESIGN.md, "The tick").
#[derive(Deserialize, serde::Serialize, Clone, Copy, Debug, PartialEq, Eq, Default)]
#[serde(rename_all = "lowercase")]
pub enum TimeMode {
    /// The sample's simulated time.
    #[default]
    Sample,
    /// `CLOCK_MONOTONIC` since the run's epoch.
    Wall,
}

impl TimeMode {
    /// Every time source, for a command line's choices.
    pub const ALL: [Self; 2] = [Self::Sample, Self::Wall];

    /// The name used in summaries and messages.
    pub fn name(self) -> &'static str {
        match self {
            TimeMode::Sample => "sample",
            TimeMode::Wall => "wall",
        }
    }
}

/// The file's and the command line's `time` as the controller loop's time source.
impl From<TimeMode> for cotransport_controllers::config::TimeSource {
    fn from(t: TimeMode) -> Self {
        match t {
            TimeMode::Sample => Self::Sample,
            TimeMode::Wall => Self::Wall,
        }
    }
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawIdentify {
    setpoints: Option<usize>,
    sigma_m: Option<f64>,
    seed: Option<u64>,
    threshold: Option<f64>,
}

// ---------------------------------------------------------------------------------------------
// The validated scenario.

/// One robot as the scenario sets it up.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobotSpec {
    /// Its body and attachment.
    #[serde(with = "wire::RobotBodyDef")]
    pub body: RobotBody,
    /// Its PD gains (per axis; zero rotational gains for a point contact).
    #[serde(with = "wire::MotionGainsDef")]
    pub motion: MotionGains,
    /// Its squeeze set point `f_sd,i` in the set point's frame.
    #[serde(with = "wire::planar")]
    pub setpoint_n: Planar,
    /// Its local clock (skew injection).
    #[serde(with = "wire::LocalClockDef")]
    pub clock: LocalClock,
}

/// Settings of squeeze identification (`cotransport identify`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct IdentifySettings {
    /// Number of random infeasible set points `K`.
    pub setpoints: usize,
    /// Standard deviation `σ` of the set-point perturbation [m, and rad for a rigid grasp].
    pub sigma_m: f64,
    /// Seed of the perturbations.
    pub seed: u64,
    /// Relative singular-value threshold for the dimension.
    pub threshold: f64,
}

/// A validated scenario: everything a run needs. It serializes whole (a run's configuration
/// carries it to every process: `cotransport_run::config::RunConfig`).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Scenario {
    /// Short name (the file stem unless set).
    pub name: String,
    /// Free text.
    pub description: String,
    /// Where it was read from.
    pub source: Option<PathBuf>,
    /// The text it was read from.
    pub text: String,
    /// Period `T` [s].
    pub period_s: f64,
    /// Run length [s].
    pub duration_s: f64,
    /// RK4 substeps per period.
    pub substeps: u32,
    /// Contact model.
    pub contact: ContactModel,
    /// Load parameters.
    #[serde(with = "wire::LoadParamsDef")]
    pub load: LoadParams,
    /// Initial load pose (at rest).
    #[serde(with = "wire::planar")]
    pub initial_pose: Planar,
    /// The robots.
    pub robots: Vec<RobotSpec>,
    /// Nominal integral force gain `k_f` [1/s].
    pub kf_per_s: f64,
    /// Gain adaptation (§III-B.1), if on.
    #[serde(with = "wire::adaptation")]
    pub adaptation: Option<GainAdaptation>,
    /// The squeeze set point's frame.
    #[serde(with = "wire::SetpointFrameDef")]
    pub frame: SetpointFrame,
    /// The control scheme.
    pub law: LawKind,
    /// The leader (0-based) for leader/follower.
    pub leader: usize,
    /// The desired load trajectory.
    #[serde(with = "wire::TrajectoryDef")]
    pub trajectory: Trajectory,
    /// The force-sensor model.
    #[serde(with = "wire::ForceSensorConfigDef")]
    pub sensor: ForceSensorConfig,
    /// Identification settings.
    pub identify: IdentifySettings,
    /// Real-time placement and modes (`[runtime]`); flags override.
    pub runtime: RawRuntime,
    /// The plant's watchdog and actuator limits (`[safety]`).
    #[serde(with = "wire::SafetyConfigDef")]
    pub safety: SafetyConfig,
    /// Faults to inject (`[[fault]]`).
    pub faults: Vec<crate::faults::Fault>,
    /// Supervision (`[supervision]`); flags override.
    pub supervision: RawSupervision,
    ring: Option<RawRing>,
}

/// One step of a key path in the file, for locating an error.
#[derive(Clone, Debug)]
enum Seg {
    Key(&'static str),
    Index(usize),
}

use Seg::{Index as I, Key as K};

/// A semantic error at a key path.
struct Bad {
    path: Vec<Seg>,
    message: String,
}

fn bad(path: &[Seg], message: impl Into<String>) -> Bad {
    Bad { path: path.to_vec(), message: message.into() }
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

/// The byte span of the value at `path` (or of the deepest part of it that exists).
fn locate(text: &str, path: &[Seg]) -> Range<usize> {
    let Ok(root) = toml::de::DeTable::parse(text) else {
        return 0..0;
    };
    let mut span = 0..0;
    let root = toml::de::DeValue::Table(root.into_inner());
    let mut cur = &root;
    for seg in path {
        let next = match seg {
            Seg::Key(k) => cur.get(*k),
            Seg::Index(i) => cur.get(*i),
        };
        match next {
            Some(v) => {
                span = v.span();
                cur = v.get_ref();
            }
            None => break,
        }
    }
    span
}

fn finite_positive(path: &[Seg], v: f64, what: &str) -> Result<(), Bad> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(path, format!("{what} must be a positive, finite number; got {v}")))
    }
}

fn finite_non_negative(path: &[Seg], v: f64, what: &str) -> Result<(), Bad> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(bad(path, format!("{what} must be zero or positive and finite; got {v}")))
    }
}

fn finite(path: &[Seg], v: f64, what: &str) -> Result<(), Bad> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(bad(path, format!("{what} must be a finite number; got {v}")))
    }
}

/// The most robots a scenario may have (the runtime starts one process per robot).
pub const MAX_ROBOTS: usize = 1024;

impl Scenario {
    /// Loads a scenario by path or shipped name (`cotransport scenarios` lists those).
    pub fn load(arg: &str) -> Result<Self, ScenarioError> {
        let path = Path::new(arg);
        if path.exists() || arg.ends_with(".toml") || arg.contains('/') {
            return Self::from_file(path);
        }
        match crate::builtin::get(arg) {
            Some(text) => Self::parse(text, &format!("scenarios/{arg}.toml"), arg),
            None => Err(ScenarioError::Override(format!(
                "no scenario file '{arg}' and no shipped scenario of that name; `cotransport scenarios` lists them: {}",
                crate::builtin::SCENARIOS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
            ))),
        }
    }

    /// Reads and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ScenarioError::Io { path: path.display().to_string(), source })?;
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let mut s = Self::parse(&text, &path.display().to_string(), &stem)?;
        s.source = Some(path.to_path_buf());
        Ok(s)
    }

    /// Parses and validates scenario text; `file` names it in errors, `default_name` is used
    /// when the text sets no `name`.
    pub fn parse(text: &str, file: &str, default_name: &str) -> Result<Self, ScenarioError> {
        let raw: RawScenario = toml::from_str(text).map_err(|e| {
            let (line, column) = e.span().map_or((1, 1), |s| line_col(text, s.start));
            ScenarioError::Invalid { file: file.to_string(), line, column, message: e.message().trim().to_string() }
        })?;
        Self::validate(raw, text, default_name).map_err(|b| {
            let (line, column) = line_col(text, locate(text, &b.path).start);
            ScenarioError::Invalid { file: file.to_string(), line, column, message: b.message }
        })
    }

    /// `period_ms`, `duration_s`, `substeps`; the period [s].
    fn check_timing(raw: &RawScenario) -> Result<f64, Bad> {
        finite_positive(&[K("period_ms")], raw.period_ms, "period_ms (the loop period in milliseconds)")?;
        if raw.period_ms > 1000.0 {
            return Err(bad(&[K("period_ms")], format!("period_ms must be at most 1000; got {}", raw.period_ms)));
        }
        let period_s = raw.period_ms * 1e-3;
        finite_positive(&[K("duration_s")], raw.duration_s, "duration_s (the run length in seconds)")?;
        if raw.duration_s < 2.0 * period_s {
            return Err(bad(&[K("duration_s")], "duration_s must cover at least two periods"));
        }
        if !(1..=1000).contains(&raw.substeps) {
            return Err(bad(&[K("substeps")], format!("substeps must be between 1 and 1000; got {}", raw.substeps)));
        }
        Ok(period_s)
    }

    /// `[load]`: its parameters and initial pose.
    fn check_load(l: &RawLoad) -> Result<(LoadParams, Planar), Bad> {
        finite_positive(&[K("load"), K("mass_kg")], l.mass_kg, "the load's mass_kg")?;
        finite_positive(&[K("load"), K("inertia_kg_m2")], l.inertia_kg_m2, "the load's inertia_kg_m2")?;
        finite_non_negative(&[K("load"), K("damping_rot_nms")], l.damping_rot_nms, "damping_rot_nms")?;
        finite_non_negative(&[K("load"), K("damping_lin_nspm")], l.damping_lin_nspm, "damping_lin_nspm")?;
        for (k, v) in l.initial_pose.iter().enumerate() {
            finite(&[K("load"), K("initial_pose"), I(k)], *v, "initial_pose")?;
        }
        let load = LoadParams {
            mass_kg: l.mass_kg,
            inertia_kg_m2: l.inertia_kg_m2,
            damping_rot_nms: l.damping_rot_nms,
            damping_lin_nspm: l.damping_lin_nspm,
        };
        let initial_pose = Vector3::from(l.initial_pose);
        Ok((load, initial_pose))
    }

    /// `[robots]`: the attachment points (the grasp checked) and the robots' inertia.
    fn check_robots(r: &RawRobots, contact: ContactModel) -> Result<(Vec<Vector2<f64>>, f64), Bad> {
        finite_positive(&[K("robots"), K("mass_kg")], r.mass_kg, "the robots' mass_kg")?;
        let inertia = r.inertia_kg_m2.unwrap_or(0.005);
        finite_positive(&[K("robots"), K("inertia_kg_m2")], inertia, "the robots' inertia_kg_m2")?;
        let attach: Vec<Vector2<f64>> = match (&r.ring, &r.attach_m) {
            (Some(_), Some(_)) => {
                return Err(bad(&[K("robots"), K("attach_m")], "give either robots.ring or robots.attach_m, not both"))
            }
            (None, None) => {
                return Err(bad(
                    &[K("robots")],
                    "the robots need positions: robots.ring = { count, radius_m, phase_rad } or robots.attach_m = [[x, y], ...]",
                ))
            }
            (Some(ring_cfg), None) => {
                if !(2..=MAX_ROBOTS).contains(&ring_cfg.count) {
                    return Err(bad(
                        &[K("robots"), K("ring"), K("count")],
                        format!("a ring needs between 2 and {MAX_ROBOTS} robots; got {}", ring_cfg.count),
                    ));
                }
                finite_positive(&[K("robots"), K("ring"), K("radius_m")], ring_cfg.radius_m, "ring radius_m")?;
                finite(&[K("robots"), K("ring"), K("phase_rad")], ring_cfg.phase_rad, "ring phase_rad")?;
                ring(ring_cfg.count, ring_cfg.radius_m, ring_cfg.phase_rad)
            }
            (None, Some(list)) => {
                if !(2..=MAX_ROBOTS).contains(&list.len()) {
                    return Err(bad(
                        &[K("robots"), K("attach_m")],
                        format!("at least two robots (at most {MAX_ROBOTS}) are needed to hold a load; got {}", list.len()),
                    ));
                }
                for (i, a) in list.iter().enumerate() {
                    for (k, v) in a.iter().enumerate() {
                        finite(&[K("robots"), K("attach_m"), I(i), I(k)], *v, "attach_m")?;
                    }
                    if let Some(j) = list[..i].iter().position(|b| b == a) {
                        return Err(bad(
                            &[K("robots"), K("attach_m"), I(i)],
                            format!("robots {} and {} are attached at the same point {:?}; each robot needs its own", j + 1, i + 1, a),
                        ));
                    }
                }
                list.iter().map(|a| Vector2::new(a[0], a[1])).collect()
            }
        };
        let grasp = Grasp { contact, attach_m: attach.clone() };
        match grasp.check() {
            Ok(()) => {}
            Err(GraspDefect::TooFewRobots(_)) => unreachable!("checked above"),
            Err(GraspDefect::Singular(rc)) => {
                return Err(bad(
                    &[K("robots")],
                    format!("the grasp is degenerate (AᵀA has reciprocal condition {rc:.1e}): the robots cannot control the load's rotation and translation; spread the attachment points"),
                ))
            }
        }
        if attach.iter().any(|a| a.norm() < 1e-9) {
            return Err(bad(&[K("robots")], "a robot is attached at the load centre: its contact normal is undefined"));
        }

        Ok((attach, inertia))
    }

    /// `[gains]`: checked for the period; the gain adaptation, if on.
    fn check_gains(g: &RawGains, contact: ContactModel, period_s: f64) -> Result<Option<GainAdaptation>, Bad> {
        finite_positive(&[K("gains"), K("kp")], g.kp, "gains.kp (N/m)")?;
        finite_positive(&[K("gains"), K("kd")], g.kd, "gains.kd (N s/m)")?;
        finite_non_negative(&[K("gains"), K("kf")], g.kf, "gains.kf (1/s)")?;
        if g.kf * period_s >= 1.0 {
            return Err(bad(
                &[K("gains"), K("kf")],
                format!(
                    "gains.kf = {} is too large for the period: the discrete integral law needs kf·T < 1 (kf < {})",
                    g.kf,
                    1.0 / period_s
                ),
            ));
        }
        if contact == ContactModel::Point && (g.kp_rot.is_some() || g.kd_rot.is_some()) {
            return Err(bad(&[K("gains"), K("kp_rot")], "kp_rot and kd_rot apply to the rigid contact model only"));
        }
        if let Some(v) = g.kp_rot {
            finite_positive(&[K("gains"), K("kp_rot")], v, "gains.kp_rot (N m/rad)")?;
        }
        if let Some(v) = g.kd_rot {
            finite_positive(&[K("gains"), K("kd_rot")], v, "gains.kd_rot (N m s/rad)")?;
        }
        let adaptation = match &g.adaptation {
            None => None,
            Some(a) => {
                finite_non_negative(&[K("gains"), K("adaptation"), K("alpha_per_s")], a.alpha_per_s, "alpha_per_s")?;
                finite_non_negative(&[K("gains"), K("adaptation"), K("beta")], a.beta, "beta")?;
                Some(GainAdaptation { alpha_per_s: a.alpha_per_s, beta: a.beta })
            }
        };

        Ok(adaptation)
    }

    /// `[squeeze]`: the set point's frame and every robot's set point.
    fn check_squeeze(
        sq: &RawSqueeze,
        attach: &[Vector2<f64>],
        contact: ContactModel,
    ) -> Result<(SetpointFrame, Vec<Planar>), Bad> {
        let n = attach.len();
        let frame = match sq.frame {
            RawFrame::Contact => SetpointFrame::Contact,
            RawFrame::World => SetpointFrame::World,
        };
        let setpoints: Vec<Planar> = match (sq.magnitude_n, &sq.vectors_n) {
            (Some(_), Some(_)) => {
                return Err(bad(
                    &[K("squeeze"), K("vectors_n")],
                    "give either squeeze.magnitude_n or squeeze.vectors_n, not both",
                ))
            }
            (None, None) => return Err(bad(
                &[K("squeeze")],
                "the squeeze set point is missing: squeeze.magnitude_n (along the inward normals) or squeeze.vectors_n",
            )),
            (Some(m), None) => {
                finite(&[K("squeeze"), K("magnitude_n")], m, "squeeze.magnitude_n")?;
                // Along the inward normal r̂_i of the load frame. In the contact frame it turns
                // with the wrist; in the world frame it is held as the normal of an unrotated
                // load, whatever the load's angle (the option that fails once it rotates).
                attach
                    .iter()
                    .map(|a| {
                        let d = a.normalize() * m;
                        Vector3::new(0.0, d.x, d.y)
                    })
                    .collect()
            }
            (None, Some(list)) => {
                if list.len() != n {
                    return Err(bad(
                        &[K("squeeze"), K("vectors_n")],
                        format!("squeeze.vectors_n has {} vectors for {n} robots; give one per robot", list.len()),
                    ));
                }
                let dof = contact.dof();
                let mut out = Vec::with_capacity(n);
                for (i, v) in list.iter().enumerate() {
                    if v.len() != dof {
                        return Err(bad(
                            &[K("squeeze"), K("vectors_n"), I(i)],
                            format!(
                                "a {} contact takes {dof} components per robot ({}); robot {} has {}",
                                contact.name(),
                                if dof == 2 { "[fx, fy]" } else { "[torque, fx, fy]" },
                                i + 1,
                                v.len()
                            ),
                        ));
                    }
                    for (k, c) in v.iter().enumerate() {
                        finite(&[K("squeeze"), K("vectors_n"), I(i), I(k)], *c, "squeeze.vectors_n")?;
                    }
                    let mut p = Vector3::zeros();
                    for (k, c) in v.iter().enumerate() {
                        p[3 - dof + k] = *c;
                    }
                    out.push(p);
                }
                out
            }
        };

        Ok((frame, setpoints))
    }

    /// `[trajectory]`: the desired load trajectory from `initial_pose`.
    fn check_trajectory(t: &RawTrajectory, initial_pose: Planar) -> Result<Trajectory, Bad> {
        let tp = |key: &'static str| vec![K("trajectory"), K(key)];
        let need = |v: Option<f64>, key: &'static str| {
            v.ok_or_else(|| {
                bad(&[K("trajectory")], format!("trajectory kind = \"{:?}\" needs {key}", t.kind).to_lowercase())
            })
        };
        let allowed: &[&str] = match t.kind {
            RawKind::Hold => &[],
            RawKind::Trapezoid => &["target", "start_s", "duration_s", "accel_s"],
            RawKind::Circle => &["centre_m", "radius_m", "period_s", "start_s", "direction"],
        };
        let given: [(&'static str, bool); 8] = [
            ("target", t.target.is_some()),
            ("start_s", t.start_s.is_some()),
            ("duration_s", t.duration_s.is_some()),
            ("accel_s", t.accel_s.is_some()),
            ("centre_m", t.centre_m.is_some()),
            ("radius_m", t.radius_m.is_some()),
            ("period_s", t.period_s.is_some()),
            ("direction", t.direction != RawDirection::Ccw),
        ];
        for (key, present) in given {
            if present && !allowed.contains(&key) {
                return Err(bad(
                    &tp(key),
                    format!(
                        "trajectory.{key} does not apply to kind = \"{}\" (it takes: {})",
                        format!("{:?}", t.kind).to_lowercase(),
                        if allowed.is_empty() { "nothing else".to_string() } else { allowed.join(", ") }
                    ),
                ));
            }
        }
        let trajectory = match t.kind {
            RawKind::Hold => Trajectory::Hold { pose: initial_pose },
            RawKind::Trapezoid => Trajectory::Trapezoid {
                start: initial_pose,
                target: Vector3::from(t.target.ok_or_else(|| {
                    bad(&[K("trajectory")], "trajectory kind = \"trapezoid\" needs target = [theta, x, y]")
                })?),
                start_s: t.start_s.unwrap_or(0.0),
                duration_s: need(t.duration_s, "duration_s")?,
                accel_s: need(t.accel_s, "accel_s")?,
            },
            RawKind::Circle => {
                let c = t
                    .centre_m
                    .ok_or_else(|| bad(&[K("trajectory")], "trajectory kind = \"circle\" needs centre_m = [x, y]"))?;
                let centre = Vector2::new(c[0], c[1]);
                let radius = need(t.radius_m, "radius_m")?;
                let offset = Vector2::new(initial_pose[1], initial_pose[2]) - centre;
                if (offset.norm() - radius).abs() > 1e-3 {
                    return Err(bad(
                        &tp("centre_m"),
                        format!(
                            "the load starts at ({:.3}, {:.3}) m, {:.4} m from the centre, but radius_m = {radius}: the circle must pass through the start",
                            initial_pose[1],
                            initial_pose[2],
                            offset.norm()
                        ),
                    ));
                }
                Trajectory::Circle {
                    centre_m: centre,
                    radius_m: radius,
                    period_s: need(t.period_s, "period_s")?,
                    start_s: t.start_s.unwrap_or(0.0),
                    start_angle_rad: offset.y.atan2(offset.x),
                    theta_rad: initial_pose[0],
                    direction: if t.direction == RawDirection::Ccw { 1.0 } else { -1.0 },
                }
            }
        };
        trajectory.validate().map_err(|e| bad(&[K("trajectory")], e.to_string()))?;

        Ok(trajectory)
    }

    /// `[[skew]]`: the local clock of each of the `n` robots.
    fn check_skew(skew: &[RawSkew], n: usize) -> Result<Vec<LocalClock>, Bad> {
        let mut clocks = vec![LocalClock::default(); n];
        let mut seen = vec![None; n];
        for (j, s) in skew.iter().enumerate() {
            let p = |key| vec![K("skew"), I(j), K(key)];
            if !(1..=n).contains(&s.robot) {
                return Err(bad(
                    &p("robot"),
                    format!("skew.robot = {} is out of range: robots are numbered 1 to {n}", s.robot),
                ));
            }
            if let Some(prev) = seen[s.robot - 1] {
                return Err(bad(
                    &p("robot"),
                    format!(
                        "robot {} has two [[skew]] tables (number {} and {}); merge them",
                        s.robot,
                        prev + 1,
                        j + 1
                    ),
                ));
            }
            seen[s.robot - 1] = Some(j);
            finite(&p("offset_s"), s.offset_s, "skew.offset_s")?;
            if !(s.drift_ppm.is_finite() && s.drift_ppm.abs() < 1e5) {
                return Err(bad(
                    &p("drift_ppm"),
                    format!("skew.drift_ppm must be finite and below 1e5 in magnitude; got {}", s.drift_ppm),
                ));
            }
            clocks[s.robot - 1] = LocalClock::new(s.offset_s, s.drift_ppm);
        }

        Ok(clocks)
    }

    /// `[sensor]`: the force-sensor model.
    fn check_sensor(sn: &RawSensor) -> Result<ForceSensorConfig, Bad> {
        finite_non_negative(&[K("sensor"), K("noise_std_n")], sn.noise_std_n, "sensor.noise_std_n")?;
        for (k, v) in sn.bias_n.iter().enumerate() {
            finite(&[K("sensor"), K("bias_n"), I(k)], *v, "sensor.bias_n")?;
        }
        if sn.delay_ticks > 1000 {
            return Err(bad(&[K("sensor"), K("delay_ticks")], "sensor.delay_ticks must be at most 1000"));
        }
        let sensor = ForceSensorConfig {
            noise_std_n: sn.noise_std_n,
            bias_n: sn.bias_n,
            delay_ticks: sn.delay_ticks,
            seed: sn.seed,
        };

        Ok(sensor)
    }

    /// `[identify]`: the identification settings.
    fn check_identify(id: &RawIdentify) -> Result<IdentifySettings, Bad> {
        let identify = IdentifySettings {
            setpoints: id.setpoints.unwrap_or(45),
            sigma_m: id.sigma_m.unwrap_or(0.005),
            seed: id.seed.unwrap_or(1),
            threshold: id.threshold.unwrap_or(cotransport_controllers::identify::RELATIVE_THRESHOLD),
        };
        if identify.setpoints == 0 || identify.setpoints > 10_000 {
            return Err(bad(&[K("identify"), K("setpoints")], "identify.setpoints must be between 1 and 10000"));
        }
        finite_positive(&[K("identify"), K("sigma_m")], identify.sigma_m, "identify.sigma_m")?;
        if !(identify.threshold > 0.0 && identify.threshold < 1.0) {
            return Err(bad(&[K("identify"), K("threshold")], "identify.threshold must be strictly between 0 and 1"));
        }

        Ok(identify)
    }

    /// `[runtime]`: what can be checked without the machine (the launcher checks the rest).
    fn check_runtime(runtime: &RawRuntime) -> Result<(), Bad> {
        for (key, p) in
            [("plant_priority", runtime.plant_priority), ("controller_priority", runtime.controller_priority)]
        {
            if let Some(p) = p {
                if !(1..=99).contains(&p) {
                    return Err(bad(
                        &[K("runtime"), K(key)],
                        format!("runtime.{key} = {p}: SCHED_FIFO priorities run from 1 to 99"),
                    ));
                }
            }
        }
        if runtime.controller_cores.as_ref().is_some_and(|c| c.is_empty()) {
            return Err(bad(
                &[K("runtime"), K("controller_cores")],
                "runtime.controller_cores must list at least one core",
            ));
        }

        Ok(())
    }

    /// `[safety]`: the plant's watchdog and actuator limits.
    fn check_safety(sf: &RawSafety) -> Result<SafetyConfig, Bad> {
        let d = SafetyConfig::default();
        let safety = SafetyConfig {
            watchdog_ticks: sf.watchdog_ticks.unwrap_or(d.watchdog_ticks),
            mode: sf.mode.unwrap_or(d.mode),
            max_force_n: sf.max_force_n.unwrap_or(d.max_force_n),
            max_torque_nm: sf.max_torque_nm.unwrap_or(d.max_torque_nm),
            hold_kp: sf.hold_kp.unwrap_or(d.hold_kp),
            hold_kd: sf.hold_kd.unwrap_or(d.hold_kd),
            damping_nspm: sf.damping_nspm.unwrap_or(d.damping_nspm),
            comply_max_speed_mps: sf.comply_max_speed_mps.unwrap_or(d.comply_max_speed_mps),
            comply_inertia_fraction: sf.comply_inertia_fraction.unwrap_or(d.comply_inertia_fraction),
        };
        if !(0.0..1.0).contains(&safety.comply_inertia_fraction) {
            return Err(bad(
                &[K("safety"), K("comply_inertia_fraction")],
                "safety.comply_inertia_fraction must be in [0, 1) (a share of the robot's own mass, below 1 for margin)",
            ));
        }
        if !(1..=10_000).contains(&safety.watchdog_ticks) {
            return Err(bad(&[K("safety"), K("watchdog_ticks")], "safety.watchdog_ticks must be between 1 and 10000"));
        }
        for (key, v) in [
            ("max_force_n", safety.max_force_n),
            ("max_torque_nm", safety.max_torque_nm),
            ("hold_kp", safety.hold_kp),
            ("hold_kd", safety.hold_kd),
            ("damping_nspm", safety.damping_nspm),
            ("comply_max_speed_mps", safety.comply_max_speed_mps),
        ] {
            finite_positive(&[K("safety"), K(key)], v, &format!("safety.{key}"))?;
        }
        Ok(safety)
    }

    /// `[[fault]]`: every fault, for `n` robots and a run of `duration_s`.
    fn check_faults(
        fault: &[crate::faults::RawFault],
        n: usize,
        duration_s: f64,
    ) -> Result<Vec<crate::faults::Fault>, Bad> {
        let mut faults = Vec::with_capacity(fault.len());
        for (j, f) in fault.iter().enumerate() {
            faults.push(f.validate(n, duration_s).map_err(|(key, msg)| bad(&[K("fault"), I(j), K(key)], msg))?);
        }
        Ok(faults)
    }

    /// `[supervision]`.
    fn check_supervision(sup: &RawSupervision) -> Result<(), Bad> {
        if let Some(b) = sup.backoff_s {
            finite_non_negative(&[K("supervision"), K("backoff_s")], b, "supervision.backoff_s")?;
        }
        if sup.max_restarts.is_some_and(|m| m > 1000) {
            return Err(bad(&[K("supervision"), K("max_restarts")], "supervision.max_restarts must be at most 1000"));
        }

        Ok(())
    }

    /// The validated scenario from its raw tables: each section is checked by its own
    /// function, every error located at its key.
    fn validate(raw: RawScenario, text: &str, default_name: &str) -> Result<Self, Bad> {
        let period_s = Self::check_timing(&raw)?;
        let (load, initial_pose) = Self::check_load(&raw.load)?;
        let contact = raw.contact.model;
        let r = &raw.robots;
        let (attach, inertia) = Self::check_robots(r, contact)?;
        let n = attach.len();
        let g = &raw.gains;
        let adaptation = Self::check_gains(g, contact, period_s)?;
        let (frame, setpoints) = Self::check_squeeze(&raw.squeeze, &attach, contact)?;
        let trajectory = Self::check_trajectory(&raw.trajectory, initial_pose)?;
        let clocks = Self::check_skew(&raw.skew, n)?;
        let sensor = Self::check_sensor(&raw.sensor)?;
        if raw.law == LawKind::LeaderFollower && !(1..=n).contains(&raw.leader) {
            return Err(bad(
                &[K("leader")],
                format!("leader = {} is out of range: robots are numbered 1 to {n}", raw.leader),
            ));
        }

        let identify = Self::check_identify(&raw.identify)?;
        Self::check_runtime(&raw.runtime)?;
        let safety = Self::check_safety(&raw.safety)?;
        let faults = Self::check_faults(&raw.fault, n, raw.duration_s)?;
        Self::check_supervision(&raw.supervision)?;

        let motion = |a: &Vector2<f64>| {
            let r2 = a.norm_squared();
            let (kp_rot, kd_rot) = match contact {
                ContactModel::Point => (0.0, 0.0),
                ContactModel::Rigid => (g.kp_rot.unwrap_or(g.kp * r2), g.kd_rot.unwrap_or(g.kd * r2)),
            };
            MotionGains { kp: Vector3::new(kp_rot, g.kp, g.kp), kd: Vector3::new(kd_rot, g.kd, g.kd) }
        };
        let robots = attach
            .iter()
            .zip(&setpoints)
            .zip(&clocks)
            .map(|((a, sp), clock)| RobotSpec {
                body: RobotBody { attach_m: *a, mass_kg: r.mass_kg, inertia_kg_m2: inertia },
                motion: motion(a),
                setpoint_n: *sp,
                clock: *clock,
            })
            .collect();

        Ok(Scenario {
            name: raw.name.unwrap_or_else(|| default_name.to_string()),
            description: raw.description,
            source: None,
            text: text.to_string(),
            period_s,
            duration_s: raw.duration_s,
            substeps: raw.substeps,
            contact,
            load,
            initial_pose,
            robots,
            kf_per_s: g.kf,
            adaptation,
            frame,
            law: raw.law,
            leader: raw.leader - 1,
            trajectory,
            sensor,
            identify,
            runtime: raw.runtime.clone(),
            safety,
            faults,
            supervision: raw.supervision.clone(),
            ring: r.ring,
        })
    }

    /// Number of ticks the run takes: `round(duration / T)`.
    pub fn ticks(&self) -> u64 {
        (self.duration_s / self.period_s).round() as u64
    }

    /// Sets the run length (`--duration`).
    pub fn set_duration(&mut self, seconds: f64) -> Result<(), ScenarioError> {
        if !(seconds.is_finite() && seconds >= 2.0 * self.period_s) {
            return Err(ScenarioError::Override(format!(
                "--duration {seconds}: must be a finite number of seconds covering at least two periods ({} s)",
                2.0 * self.period_s
            )));
        }
        self.duration_s = seconds;
        Ok(())
    }

    /// Replaces the robots by a generated ring of `count` (`--robots N`): the scenario's ring
    /// radius and phase (or the mean attachment radius), the first robot's mass and gains, the
    /// same squeeze magnitude along the inward normals. Skew of robots beyond `count` is an error.
    pub fn with_ring(&mut self, count: usize) -> Result<(), ScenarioError> {
        if !(2..=MAX_ROBOTS).contains(&count) {
            return Err(ScenarioError::Override(format!(
                "--robots {count}: between 2 and {MAX_ROBOTS} robots are allowed"
            )));
        }
        for (i, r) in self.robots.iter().enumerate() {
            if i >= count && !r.clock.is_ideal() {
                return Err(ScenarioError::Override(format!(
                    "--robots {count}: the scenario skews robot {}, which a ring of {count} does not have",
                    i + 1
                )));
            }
        }
        let (radius, phase) = match self.ring {
            Some(r) => (r.radius_m, r.phase_rad),
            None => (self.robots.iter().map(|r| r.body.attach_m.norm()).sum::<f64>() / self.robots.len() as f64, 0.3),
        };
        let magnitude = self.robots[0].setpoint_n.fixed_rows::<2>(1).norm()
            * self.robots[0].setpoint_n.fixed_rows::<2>(1).dot(&self.robots[0].body.attach_m).signum();
        let template = self.robots[0];
        let old = std::mem::take(&mut self.robots);
        self.robots = ring(count, radius, phase)
            .into_iter()
            .enumerate()
            .map(|(i, a)| {
                let d = a.normalize() * magnitude;
                let scale = a.norm_squared() / template.body.attach_m.norm_squared();
                RobotSpec {
                    body: RobotBody { attach_m: a, ..template.body },
                    motion: MotionGains {
                        kp: Vector3::new(template.motion.kp[0] * scale, template.motion.kp[1], template.motion.kp[2]),
                        kd: Vector3::new(template.motion.kd[0] * scale, template.motion.kd[1], template.motion.kd[2]),
                    },
                    setpoint_n: Vector3::new(0.0, d.x, d.y),
                    clock: old.get(i).map_or_else(LocalClock::default, |r| r.clock),
                }
            })
            .collect();
        self.ring = Some(RawRing { count, radius_m: radius, phase_rad: phase });
        self.name = format!("{}-ring{count}", self.name);
        Ok(())
    }

    /// Sets robot `robot`'s (1-based) clock skew (`--skew`).
    pub fn set_skew(&mut self, robot: usize, clock: LocalClock) -> Result<(), ScenarioError> {
        let n = self.robots.len();
        let r = self.robots.get_mut(robot.wrapping_sub(1)).ok_or_else(|| {
            ScenarioError::Override(format!("--skew robot={robot}: out of range, robots are numbered 1 to {n}"))
        })?;
        r.clock = clock;
        Ok(())
    }

    /// Replaces every robot's squeeze set point (contact frame), e.g. one built from an
    /// identified basis.
    pub fn set_setpoints(&mut self, setpoints: &[Planar]) {
        for (r, s) in self.robots.iter_mut().zip(setpoints) {
            r.setpoint_n = *s;
        }
    }

    /// The grasp geometry.
    pub fn grasp(&self) -> Grasp {
        Grasp { contact: self.contact, attach_m: self.robots.iter().map(|r| r.body.attach_m).collect() }
    }

    /// The plant, at rest at the initial pose.
    pub fn plant(&self) -> Plant {
        let model = PlantModel::new(self.contact, self.load, self.robots.iter().map(|r| r.body).collect())
            .expect("validated scenario");
        Plant::new(
            model,
            LoadState { pose: self.initial_pose, velocity: Vector3::zeros() },
            self.period_s,
            self.substeps,
            ForceSensor::new(self.robots.len(), self.sensor),
        )
        .expect("validated scenario")
    }

    /// The plant's watchdog for this scenario's robots.
    pub fn safety_gate(&self) -> SafetyGate {
        let bodies: Vec<RobotBody> = self.robots.iter().map(|r| r.body).collect();
        SafetyGate::new(self.safety, self.contact.mask(), &bodies, self.period_s)
    }

    /// Robot `i`'s (0-based) own desired trajectory.
    pub fn robot_trajectory(&self, i: usize) -> RobotTrajectory {
        RobotTrajectory { load: self.trajectory, attach_m: self.robots[i].body.attach_m, offset: Vector3::zeros() }
    }

    fn force_law(&self, i: usize) -> IntegralForceLaw {
        IntegralForceLaw::new(
            ForceGains {
                kf_per_s: self.kf_per_s,
                setpoint_n: self.robots[i].setpoint_n,
                frame: self.frame,
                adaptation: self.adaptation,
            },
            self.period_s,
        )
    }

    /// The law robot `i` (0-based) runs on its own, for a decentralized scheme. `None` for the
    /// centralized baseline, which is one controller for all robots.
    pub fn robot_law(&self, i: usize) -> Option<RobotLaw> {
        let trajectory = self.robot_trajectory(i);
        let motion = self.robots[i].motion;
        match self.law {
            LawKind::Decentralized => {
                Some(RobotLaw::Decentralized(DecentralizedLaw { trajectory, motion, force: Some(self.force_law(i)) }))
            }
            LawKind::LeaderFollower => Some(RobotLaw::LeaderFollower(LeaderFollowerLaw {
                role: if i == self.leader { Role::Leader } else { Role::Follower },
                trajectory,
                motion,
                force: self.force_law(i),
            })),
            LawKind::Centralized => None,
        }
    }

    /// The centralized squeeze controller (18), for `law = "centralized"`.
    pub fn centralized_law(&self) -> CentralizedSqueezeLaw {
        let n = self.robots.len();
        CentralizedSqueezeLaw::new(
            self.grasp(),
            (0..n).map(|i| self.robot_trajectory(i)).collect(),
            self.robots.iter().map(|r| r.motion).collect(),
            self.kf_per_s,
            &self.robots.iter().map(|r| r.setpoint_n).collect::<Vec<_>>(),
            self.period_s,
        )
    }

    /// Robot `i`'s squeeze set point in the world at wrist angle `theta`.
    pub fn setpoint_world(&self, i: usize, theta: f64) -> Planar {
        match self.frame {
            SetpointFrame::Contact => cotransport_kinematics::to_world(theta, &self.robots[i].setpoint_n),
            SetpointFrame::World => self.robots[i].setpoint_n,
        }
    }

    /// The stacked set point (contact frame, coupled components).
    pub fn stacked_setpoint(&self) -> DVector<f64> {
        self.grasp().stack(&self.robots.iter().map(|r| r.setpoint_n).collect::<Vec<_>>())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
duration_s = 1.0
[load]
mass_kg = 1.0
inertia_kg_m2 = 0.005
[robots]
mass_kg = 1.5
ring = { count = 3, radius_m = 0.1, phase_rad = 0.3 }
[gains]
kp = 200.0
kd = 40.0
kf = 5.0
[squeeze]
magnitude_n = 10.0
[trajectory]
kind = "hold"
"#;

    fn err(text: &str) -> (usize, usize, String) {
        match Scenario::parse(text, "t.toml", "t") {
            Err(ScenarioError::Invalid { line, column, message, .. }) => (line, column, message),
            Err(e) => panic!("unexpected {e}"),
            Ok(_) => panic!("accepted:\n{text}"),
        }
    }

    #[test]
    fn minimal_scenario_parses_with_defaults() {
        let s = Scenario::parse(MINIMAL, "t.toml", "t").unwrap();
        assert_eq!(s.robots.len(), 3);
        assert_eq!(s.period_s, 1e-3);
        assert_eq!(s.ticks(), 1000);
        assert_eq!(s.contact, ContactModel::Point);
        assert_eq!(s.robots[0].motion.kp, Vector3::new(0.0, 200.0, 200.0));
        // 10 N along the inward normal of robot 1, r̂_1 = −(cos 0.3, sin 0.3).
        assert!(
            (s.robots[0].setpoint_n - Vector3::new(0.0, -10.0 * 0.3f64.cos(), -10.0 * 0.3f64.sin())).norm() < 1e-12
        );
    }

    #[test]
    fn typo_is_located_and_lists_the_allowed_keys() {
        let (line, col, msg) = err(&MINIMAL.replace("mass_kg = 1.5", "mas_kg = 1.5"));
        assert_eq!((line, col), (7, 1));
        assert!(msg.contains("unknown field `mas_kg`") && msg.contains("mass_kg"), "{msg}");
    }

    #[test]
    fn wrong_type_is_located() {
        let (line, _, msg) = err(&MINIMAL.replace("kp = 200.0", "kp = \"stiff\""));
        assert_eq!(line, 10);
        assert!(msg.contains("invalid type") || msg.contains("expected"), "{msg}");
    }

    #[test]
    fn bad_values_are_located_and_explained() {
        let (line, col, msg) = err(&MINIMAL.replace("mass_kg = 1.0", "mass_kg = -1.0"));
        assert_eq!((line, col), (4, 11));
        assert!(msg.contains("positive"), "{msg}");
        let (line, _, msg) = err(&MINIMAL.replace("kd = 40.0", "kd = nan"));
        assert_eq!(line, 11);
        assert!(msg.contains("kd"), "{msg}");
        let (line, _, msg) = err(&MINIMAL.replace("count = 3", "count = 1"));
        assert_eq!(line, 8);
        assert!(msg.contains("between 2"), "{msg}");
        let (_, _, msg) = err(&MINIMAL.replace("kf = 5.0", "kf = 5000.0"));
        assert!(msg.contains("kf·T < 1"), "{msg}");
        let (_, _, msg) = err(&format!("{MINIMAL}\n[contact]\nmodel = \"sticky\"\n"));
        assert!(msg.contains("point") && msg.contains("rigid"), "{msg}");
        // The drive cancelling its whole mass (or more) would be unstable.
        for beta in ["1.0", "-0.1", "nan"] {
            let (_, _, msg) = err(&format!("{MINIMAL}\n[safety]\ncomply_inertia_fraction = {beta}\n"));
            assert!(msg.contains("comply_inertia_fraction must be in [0, 1)"), "{beta}: {msg}");
        }
    }

    #[test]
    fn degenerate_and_duplicate_robots_are_refused() {
        let two_same = MINIMAL
            .replace("ring = { count = 3, radius_m = 0.1, phase_rad = 0.3 }", "attach_m = [[0.1, 0.0], [0.1, 0.0]]");
        let (line, _, msg) = err(&two_same);
        assert_eq!(line, 8);
        assert!(msg.contains("same point"), "{msg}");
        let skew = format!("{MINIMAL}\n[[skew]]\nrobot = 2\noffset_s = 0.4\n[[skew]]\nrobot = 2\n");
        let (line, _, msg) = err(&skew);
        assert_eq!(line, 22);
        assert!(msg.contains("two [[skew]]"), "{msg}");
        let (_, _, msg) = err(&format!("{MINIMAL}\n[[skew]]\nrobot = 4\n"));
        assert!(msg.contains("1 to 3"), "{msg}");
    }

    #[test]
    fn trajectory_keys_must_fit_the_kind() {
        let (_, _, msg) = err(&MINIMAL.replace("kind = \"hold\"", "kind = \"hold\"\nradius_m = 0.1"));
        assert!(msg.contains("does not apply"), "{msg}");
        let (_, _, msg) =
            err(&MINIMAL.replace("kind = \"hold\"", "kind = \"trapezoid\"\nduration_s = 1.0\naccel_s = 0.5"));
        assert!(msg.contains("needs target"), "{msg}");
        let (_, _, msg) = err(&MINIMAL
            .replace("kind = \"hold\"", "kind = \"circle\"\ncentre_m = [0.0, 0.5]\nradius_m = 0.1\nperiod_s = 4.0"));
        assert!(msg.contains("must pass through the start"), "{msg}");
    }

    #[test]
    fn ring_override_keeps_the_squeeze_and_checks_skew() {
        let mut s = Scenario::parse(MINIMAL, "t.toml", "t").unwrap();
        s.with_ring(8).unwrap();
        assert_eq!(s.robots.len(), 8);
        let f: Vec<Planar> = (0..8).map(|i| s.setpoint_world(i, 0.0)).collect();
        assert!(s.grasp().net_wrench(0.0, &f).norm() < 1e-12);
        assert!((f[3].norm() - 10.0).abs() < 1e-12);
        let mut skewed =
            Scenario::parse(&format!("{MINIMAL}\n[[skew]]\nrobot = 3\noffset_s = 1.0\n"), "t", "t").unwrap();
        assert!(skewed.with_ring(2).is_err());
        assert!(skewed.set_skew(4, LocalClock::default()).is_err());
    }
}
