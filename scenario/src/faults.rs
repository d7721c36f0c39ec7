//! Fault injection: `[[fault]]` tables in a scenario or `--fault KIND:key=value,...` flags.
//!
//! | kind | what | injected by |
//! |---|---|---|
//! | `kill` | SIGKILL robot `robot`'s controller at `at_s` | the launcher, by pid |
//! | `stall` | SIGSTOP it at `at_s`, SIGCONT after `duration_s` | the launcher, by pid |
//! | `delay` | it delays each answer by `by_s` during `[at_s, at_s + duration_s)` | the controller |
//! | `drop` | it drops every `every`-th command during the window | the controller |
//! | `garbage` | it sends `value` (`nan`, `inf`, `-inf`, `huge`) during the window | the controller |
//! | `clock-jump` | its local clock jumps by `by_s` at `at_s` | the controller |
//! | `kill-recorder` | SIGKILL the recorder at `at_s` | the launcher |
//! | `kill-plant` | SIGKILL the plant at `at_s` | the launcher |
//! | `stall-plant` | SIGSTOP the plant at `at_s`, SIGCONT after `duration_s` (what a host stall looks like to it) | the launcher |
//!
//! Controller-side faults act on the samples' ticks, so they are exactly reproducible. The
//! launcher's fire when the plant reaches tick `at_s / period` (its status page; the grid may
//! have slipped behind the wall clock), and a stall lasts `duration_s` of wall time.

use cotransport_controllers::process::{ControllerFault, FaultPlan, Garbage};
use serde::{Deserialize, Serialize};

use crate::input::{ConfigError, RobotId};

/// The kinds of fault.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// SIGKILL a controller.
    Kill,
    /// SIGSTOP a controller for a while.
    Stall,
    /// A controller delays its answers.
    Delay,
    /// A controller drops every k-th command.
    Drop,
    /// A controller sends NaN, ±Inf or a force far beyond the actuator limit.
    Garbage,
    /// A controller's local clock jumps.
    ClockJump,
    /// SIGKILL the recorder.
    KillRecorder,
    /// SIGKILL the plant.
    KillPlant,
    /// SIGSTOP the plant for a while (a host stall, as the plant sees it).
    StallPlant,
    /// SIGSTOP the recorder for a while (it falls behind: its buffers must bridge it).
    StallRecorder,
}

impl FaultKind {
    /// The name in scenario files and flags.
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::Kill => "kill",
            FaultKind::Stall => "stall",
            FaultKind::Delay => "delay",
            FaultKind::Drop => "drop",
            FaultKind::Garbage => "garbage",
            FaultKind::ClockJump => "clock-jump",
            FaultKind::KillRecorder => "kill-recorder",
            FaultKind::KillPlant => "kill-plant",
            FaultKind::StallPlant => "stall-plant",
            FaultKind::StallRecorder => "stall-recorder",
        }
    }

    /// Whether it targets one robot's controller.
    pub fn needs_robot(self) -> bool {
        !matches!(
            self,
            FaultKind::KillRecorder | FaultKind::KillPlant | FaultKind::StallPlant | FaultKind::StallRecorder
        )
    }

    /// Whether the launcher (not the controller) injects it.
    pub fn by_launcher(self) -> bool {
        matches!(
            self,
            FaultKind::Kill
                | FaultKind::Stall
                | FaultKind::KillRecorder
                | FaultKind::KillPlant
                | FaultKind::StallPlant
                | FaultKind::StallRecorder
        )
    }

    /// Whether it stops a process for a while (SIGSTOP, then SIGCONT after `duration_s`).
    pub fn pauses(self) -> bool {
        matches!(self, FaultKind::Stall | FaultKind::StallPlant | FaultKind::StallRecorder)
    }

    const ALL: [FaultKind; 10] = [
        FaultKind::Kill,
        FaultKind::Stall,
        FaultKind::Delay,
        FaultKind::Drop,
        FaultKind::Garbage,
        FaultKind::ClockJump,
        FaultKind::KillRecorder,
        FaultKind::KillPlant,
        FaultKind::StallPlant,
        FaultKind::StallRecorder,
    ];
}

/// The value a `garbage` fault sends: the controllers crate's [`Garbage`], named as in scenario
/// files (`nan`, `inf`, `neg-inf`, `huge`).
#[derive(Serialize, Deserialize)]
#[serde(remote = "Garbage", rename_all = "kebab-case")]
enum GarbageDef {
    Nan,
    Inf,
    NegInf,
    Huge,
}

fn garbage_opt<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<Garbage>, D::Error> {
    #[derive(Deserialize)]
    struct W(#[serde(with = "GarbageDef")] Garbage);
    Ok(Option::<W>::deserialize(d)?.map(|w| w.0))
}

/// A `[[fault]]` table as written.
#[derive(Deserialize, Debug, Clone)]
#[serde(deny_unknown_fields)]
pub struct RawFault {
    kind: FaultKind,
    robot: Option<usize>,
    at_s: f64,
    duration_s: Option<f64>,
    by_s: Option<f64>,
    every: Option<u64>,
    #[serde(default, deserialize_with = "garbage_opt")]
    value: Option<Garbage>,
}

/// A validated fault: one variant per kind, each with only its own settings. Times are in
/// seconds of the run; a window without `duration_s` lasts one instant (garbage) or the rest
/// of the run (delay, drop).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Fault {
    /// SIGKILL `robot`'s controller at `at_s`.
    Kill {
        /// The robot.
        robot: RobotId,
        /// When [s].
        at_s: f64,
    },
    /// SIGSTOP `robot`'s controller at `at_s`, SIGCONT after `duration_s`.
    Stall {
        /// The robot.
        robot: RobotId,
        /// When [s].
        at_s: f64,
        /// How long [s].
        duration_s: f64,
    },
    /// `robot`'s controller delays each answer by `by_s` during the window.
    Delay {
        /// The robot.
        robot: RobotId,
        /// When [s].
        at_s: f64,
        /// How long [s] (`None`: the rest of the run).
        duration_s: Option<f64>,
        /// The delay [s].
        by_s: f64,
    },
    /// `robot`'s controller drops every `every`-th command during the window.
    Drop {
        /// The robot.
        robot: RobotId,
        /// When [s].
        at_s: f64,
        /// How long [s] (`None`: the rest of the run).
        duration_s: Option<f64>,
        /// Every k-th command.
        every: u64,
    },
    /// `robot`'s controller sends `value` during the window.
    Garbage {
        /// The robot.
        robot: RobotId,
        /// When [s].
        at_s: f64,
        /// How long [s] (`None`: one command).
        duration_s: Option<f64>,
        /// What it sends.
        #[serde(with = "GarbageDef")]
        value: Garbage,
    },
    /// `robot`'s local clock jumps by `by_s` at `at_s`.
    ClockJump {
        /// The robot.
        robot: RobotId,
        /// When [s].
        at_s: f64,
        /// The jump [s] (may be negative).
        by_s: f64,
    },
    /// SIGKILL the recorder at `at_s`.
    KillRecorder {
        /// When [s].
        at_s: f64,
    },
    /// SIGKILL the plant at `at_s`.
    KillPlant {
        /// When [s].
        at_s: f64,
    },
    /// SIGSTOP the plant at `at_s`, SIGCONT after `duration_s`.
    StallPlant {
        /// When [s].
        at_s: f64,
        /// How long [s].
        duration_s: f64,
    },
    /// SIGSTOP the recorder at `at_s`, SIGCONT after `duration_s`.
    StallRecorder {
        /// When [s].
        at_s: f64,
        /// How long [s].
        duration_s: f64,
    },
}

/// The process a launcher-side fault hits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Target {
    /// The plant.
    Plant,
    /// The recorder.
    Recorder,
    /// A robot's controller.
    Controller(RobotId),
}

impl Fault {
    /// Its kind.
    pub fn kind(&self) -> FaultKind {
        match self {
            Fault::Kill { .. } => FaultKind::Kill,
            Fault::Stall { .. } => FaultKind::Stall,
            Fault::Delay { .. } => FaultKind::Delay,
            Fault::Drop { .. } => FaultKind::Drop,
            Fault::Garbage { .. } => FaultKind::Garbage,
            Fault::ClockJump { .. } => FaultKind::ClockJump,
            Fault::KillRecorder { .. } => FaultKind::KillRecorder,
            Fault::KillPlant { .. } => FaultKind::KillPlant,
            Fault::StallPlant { .. } => FaultKind::StallPlant,
            Fault::StallRecorder { .. } => FaultKind::StallRecorder,
        }
    }

    /// The robot it hits, for a controller's fault.
    pub fn robot(&self) -> Option<RobotId> {
        match *self {
            Fault::Kill { robot, .. }
            | Fault::Stall { robot, .. }
            | Fault::Delay { robot, .. }
            | Fault::Drop { robot, .. }
            | Fault::Garbage { robot, .. }
            | Fault::ClockJump { robot, .. } => Some(robot),
            _ => None,
        }
    }

    /// When it starts [s of the run].
    pub fn at_s(&self) -> f64 {
        match *self {
            Fault::Kill { at_s, .. }
            | Fault::Stall { at_s, .. }
            | Fault::Delay { at_s, .. }
            | Fault::Drop { at_s, .. }
            | Fault::Garbage { at_s, .. }
            | Fault::ClockJump { at_s, .. }
            | Fault::KillRecorder { at_s }
            | Fault::KillPlant { at_s }
            | Fault::StallPlant { at_s, .. }
            | Fault::StallRecorder { at_s, .. } => at_s,
        }
    }

    /// The tick it starts at, with period `period_s`.
    pub fn at_tick(&self, period_s: f64) -> u64 {
        (self.at_s() / period_s).round() as u64
    }

    /// How long a process is stopped, for the faults that stop one (SIGSTOP, then SIGCONT).
    pub fn pause_s(&self) -> Option<f64> {
        match *self {
            Fault::Stall { duration_s, .. }
            | Fault::StallPlant { duration_s, .. }
            | Fault::StallRecorder { duration_s, .. } => Some(duration_s),
            _ => None,
        }
    }

    /// How long the plant is stopped, for `stall-plant`.
    pub fn plant_pause_s(&self) -> Option<f64> {
        match *self {
            Fault::StallPlant { duration_s, .. } => Some(duration_s),
            _ => None,
        }
    }

    /// The process the launcher signals for it (`None`: the controller injects it itself).
    pub fn target(&self) -> Option<Target> {
        match *self {
            Fault::Kill { robot, .. } | Fault::Stall { robot, .. } => Some(Target::Controller(robot)),
            Fault::KillRecorder { .. } | Fault::StallRecorder { .. } => Some(Target::Recorder),
            Fault::KillPlant { .. } | Fault::StallPlant { .. } => Some(Target::Plant),
            _ => None,
        }
    }
}

impl RawFault {
    /// Checks the table for `robots` robots and a run of `duration_s`; on error returns the key
    /// at fault and the message.
    pub fn validate(&self, robots: usize, duration_s: f64) -> Result<Fault, (&'static str, String)> {
        let k = self.kind;
        let name = k.name();
        if !(self.at_s.is_finite() && self.at_s >= 0.0 && self.at_s < duration_s) {
            return Err((
                "at_s",
                format!("{name}: at_s = {} must lie within the run (0 to {duration_s} s)", self.at_s),
            ));
        }
        match (k.needs_robot(), self.robot) {
            (true, None) => return Err(("kind", format!("{name} needs robot = N (1 to {robots})"))),
            (true, Some(r)) if !(1..=robots).contains(&r) => {
                return Err((
                    "robot",
                    format!("{name}: robot = {r} is out of range, robots are numbered 1 to {robots}"),
                ))
            }
            (false, Some(_)) => return Err(("robot", format!("{name} takes no robot"))),
            _ => {}
        }
        let allowed: &[&str] = match k {
            FaultKind::Kill | FaultKind::KillRecorder | FaultKind::KillPlant => &[],
            FaultKind::Stall | FaultKind::StallPlant | FaultKind::StallRecorder => &["duration_s"],
            FaultKind::Delay => &["duration_s", "by_s"],
            FaultKind::Drop => &["duration_s", "every"],
            FaultKind::Garbage => &["duration_s", "value"],
            FaultKind::ClockJump => &["by_s"],
        };
        for (key, present) in [
            ("duration_s", self.duration_s.is_some()),
            ("by_s", self.by_s.is_some()),
            ("every", self.every.is_some()),
            ("value", self.value.is_some()),
        ] {
            if present && !allowed.contains(&key) {
                return Err((
                    key,
                    format!(
                        "{name} does not take {key} (it takes: {})",
                        if allowed.is_empty() { "robot and at_s only".to_string() } else { allowed.join(", ") }
                    ),
                ));
            }
        }
        if let Some(d) = self.duration_s {
            if !(d.is_finite() && d > 0.0) {
                return Err(("duration_s", format!("{name}: duration_s must be positive and finite; got {d}")));
            }
        }
        if k == FaultKind::Stall && self.duration_s.is_none() {
            return Err(("kind", "stall needs duration_s (how long the controller is stopped)".into()));
        }
        if k == FaultKind::StallPlant && self.duration_s.is_none() {
            return Err(("kind", "stall-plant needs duration_s (how long the plant is stopped)".into()));
        }
        if k == FaultKind::StallRecorder && self.duration_s.is_none() {
            return Err(("kind", "stall-recorder needs duration_s (how long the recorder is stopped)".into()));
        }
        match k {
            FaultKind::Delay => match self.by_s {
                Some(b) if b.is_finite() && b > 0.0 && b < 10.0 => {}
                _ => return Err(("by_s", "delay needs by_s, the delay of each answer, between 0 and 10 s".into())),
            },
            FaultKind::ClockJump => match self.by_s {
                Some(b) if b.is_finite() && b.abs() < 1e4 => {}
                _ => {
                    return Err((
                        "by_s",
                        "clock-jump needs by_s, the jump of the local clock [s] (may be negative)".into(),
                    ))
                }
            },
            FaultKind::Drop => match self.every {
                Some(e) if e >= 1 => {}
                _ => return Err(("every", "drop needs every = k >= 1 (drop every k-th command)".into())),
            },
            _ => {}
        }
        let robot = self.robot.and_then(RobotId::new);
        let at_s = self.at_s;
        // Every kind's own keys were checked above: what is read here is there.
        let (d, by) = (self.duration_s, self.by_s.unwrap_or(0.0));
        let pause = d.unwrap_or(0.0);
        let r = || robot.expect("checked: a controller fault names its robot");
        Ok(match k {
            FaultKind::Kill => Fault::Kill { robot: r(), at_s },
            FaultKind::Stall => Fault::Stall { robot: r(), at_s, duration_s: pause },
            FaultKind::Delay => Fault::Delay { robot: r(), at_s, duration_s: d, by_s: by },
            FaultKind::Drop => Fault::Drop { robot: r(), at_s, duration_s: d, every: self.every.unwrap_or(1) },
            FaultKind::Garbage => {
                Fault::Garbage { robot: r(), at_s, duration_s: d, value: self.value.unwrap_or(Garbage::Nan) }
            }
            FaultKind::ClockJump => Fault::ClockJump { robot: r(), at_s, by_s: by },
            FaultKind::KillRecorder => Fault::KillRecorder { at_s },
            FaultKind::KillPlant => Fault::KillPlant { at_s },
            FaultKind::StallPlant => Fault::StallPlant { at_s, duration_s: pause },
            FaultKind::StallRecorder => Fault::StallRecorder { at_s, duration_s: pause },
        })
    }
}

/// Parses `--fault KIND:key=value,...`, e.g. `kill:robot=2,at=3.0` or
/// `garbage:robot=1,at=2,for=0.1,value=inf` (`at`, `for`, `by` are aliases of `at_s`,
/// `duration_s`, `by_s`).
pub fn parse_flag(spec: &str) -> Result<RawFault, ConfigError> {
    let bad = |problem: String| ConfigError::value(format!("--fault {spec}"), problem);
    let (kind, rest) = spec.split_once(':').unwrap_or((spec, ""));
    let kind = FaultKind::ALL.iter().copied().find(|k| k.name() == kind).ok_or_else(|| {
        bad(format!(
            "unknown kind '{kind}' (kinds: {})",
            FaultKind::ALL.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ")
        ))
    })?;
    let mut f = RawFault { kind, robot: None, at_s: f64::NAN, duration_s: None, by_s: None, every: None, value: None };
    for part in rest.split(',').filter(|p| !p.is_empty()) {
        let (k, v) = part.split_once('=').ok_or_else(|| bad(format!("expected key=value, got '{part}'")))?;
        let num = || v.parse::<f64>().map_err(|_| bad(format!("{k} = '{v}' is not a number")));
        match k {
            "robot" => f.robot = Some(v.parse().map_err(|_| bad(format!("robot = '{v}' is not a robot number")))?),
            "at" | "at_s" => f.at_s = num()?,
            "for" | "duration" | "duration_s" => f.duration_s = Some(num()?),
            "by" | "by_s" => f.by_s = Some(num()?),
            "every" => f.every = Some(v.parse().map_err(|_| bad(format!("every = '{v}' is not a count")))?),
            "value" => {
                f.value = Some(match v {
                    "nan" => Garbage::Nan,
                    "inf" => Garbage::Inf,
                    "-inf" => Garbage::NegInf,
                    "huge" => Garbage::Huge,
                    _ => return Err(bad(format!("value = '{v}' (allowed: nan, inf, -inf, huge)"))),
                })
            }
            other => return Err(bad(format!("unknown key '{other}' (allowed: robot, at, for, by, every, value)"))),
        }
    }
    if f.at_s.is_nan() {
        return Err(bad("at=SECONDS is required".into()));
    }
    Ok(f)
}

/// `robot`'s controller-side faults, in ticks of period `period_s`.
pub fn controller_plan(faults: &[Fault], robot: RobotId, period_s: f64) -> FaultPlan {
    let tick = |s: f64| (s / period_s).round() as u64;
    let window = |at_s: f64, d: Option<f64>| (tick(at_s), d.map_or(u64::MAX, |d| tick(at_s + d)));
    let mut plan = FaultPlan::default();
    for f in faults.iter().filter(|f| f.robot() == Some(robot)) {
        match *f {
            Fault::Delay { at_s, duration_s, by_s, .. } => {
                let (a, b) = window(at_s, duration_s);
                plan.set(ControllerFault::Delay { from: a, to: b, by_ns: (by_s * 1e9) as u64 });
            }
            Fault::Drop { at_s, duration_s, every, .. } => {
                let (a, b) = window(at_s, duration_s);
                plan.set(ControllerFault::Drop { from: a, to: b, every });
            }
            Fault::Garbage { at_s, duration_s, value, .. } => {
                let a = tick(at_s);
                let b = duration_s.map_or(a + 1, |d| tick(at_s + d));
                plan.set(ControllerFault::Garbage { from: a, to: b, value });
            }
            Fault::ClockJump { at_s, by_s, .. } => plan.set(ControllerFault::ClockJump { at: tick(at_s), by_s }),
            _ => {}
        }
    }
    plan
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_parse_and_validate() {
        let r2 = RobotId::new(2).unwrap();
        let f = parse_flag("kill:robot=2,at=3.0").unwrap().validate(3, 10.0).unwrap();
        assert_eq!(f, Fault::Kill { robot: r2, at_s: 3.0 });
        assert_eq!(f.target(), Some(Target::Controller(r2)));
        let g = parse_flag("garbage:robot=1,at=2,for=0.1,value=inf").unwrap().validate(3, 10.0).unwrap();
        assert!(matches!(g, Fault::Garbage { value: Garbage::Inf, duration_s: Some(d), .. } if d == 0.1));
        let p = parse_flag("stall-plant:at=4,for=0.08").unwrap().validate(3, 10.0).unwrap();
        assert_eq!(p, Fault::StallPlant { at_s: 4.0, duration_s: 0.08 });
        assert_eq!((p.robot(), p.pause_s(), p.target()), (None, Some(0.08), Some(Target::Plant)));
        assert!(p.kind().by_launcher() && p.kind().pauses() && !p.kind().needs_robot());
        for (spec, needle) in [
            ("explode:robot=1,at=1", "unknown kind 'explode'"),
            ("kill:robot=1", "at=SECONDS is required"),
            ("kill:robot=1,at=x", "is not a number"),
            ("garbage:robot=1,at=1,value=zero", "allowed: nan, inf, -inf, huge"),
        ] {
            assert!(parse_flag(spec).unwrap_err().to_string().contains(needle), "{spec}");
        }
        for (spec, key) in [
            ("kill:robot=4,at=1", "robot"),
            ("kill:at=1", "kind"),
            ("kill-plant:robot=1,at=1", "robot"),
            ("kill:robot=1,at=20", "at_s"),
            ("stall:robot=1,at=1", "kind"),
            ("delay:robot=1,at=1", "by_s"),
            ("drop:robot=1,at=1,every=0", "every"),
            ("kill:robot=1,at=1,for=2", "duration_s"),
            ("stall-plant:robot=1,at=1,for=0.1", "robot"),
            ("stall-plant:at=1", "kind"),
            ("stall-plant:at=1,for=0", "duration_s"),
            ("stall-plant:at=1,for=0.1,by=2", "by_s"),
            ("stall-plant:at=11,for=0.1", "at_s"),
        ] {
            assert_eq!(parse_flag(spec).unwrap().validate(3, 10.0).unwrap_err().0, key, "{spec}");
        }
    }

    #[test]
    fn controller_plans_are_in_ticks() {
        let faults: Vec<Fault> =
            ["delay:robot=2,at=1,for=0.5,by=0.002", "drop:robot=2,at=2,every=3", "clock-jump:robot=1,at=3,by=0.5"]
                .iter()
                .map(|s| parse_flag(s).unwrap().validate(3, 10.0).unwrap())
                .collect();
        let robot = |n| RobotId::new(n).unwrap();
        let p = controller_plan(&faults, robot(2), 1e-3);
        let all: Vec<_> = p.iter().copied().collect();
        assert_eq!(
            all,
            [
                ControllerFault::Drop { from: 2000, to: u64::MAX, every: 3 },
                ControllerFault::Delay { from: 1000, to: 1500, by_ns: 2_000_000 }
            ]
        );
        let all: Vec<_> = controller_plan(&faults, robot(1), 1e-3).iter().copied().collect();
        assert_eq!(all, [ControllerFault::ClockJump { at: 3000, by_s: 0.5 }]);
        assert_eq!(controller_plan(&faults, robot(3), 1e-3), FaultPlan::default());
    }
}
