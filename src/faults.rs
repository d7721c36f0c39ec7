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

/// The value a `garbage` fault sends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum GarbageValue {
    /// NaN in every component.
    Nan,
    /// +∞.
    Inf,
    /// −∞.
    NegInf,
    /// 1e6 N, far beyond any actuator.
    Huge,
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
    value: Option<GarbageValue>,
}

/// A validated fault.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    /// What.
    pub kind: FaultKind,
    /// The robot (1-based), for controller faults.
    pub robot: Option<usize>,
    /// When [s of the run].
    pub at_s: f64,
    /// For how long [s] (stall, delay, drop, garbage; `None`: one instant, or the rest of the run
    /// for delay and drop).
    pub duration_s: Option<f64>,
    /// How much [s] (delay, clock-jump).
    pub by_s: Option<f64>,
    /// Every k-th command (drop).
    pub every: Option<u64>,
    /// What (garbage).
    pub value: Option<GarbageValue>,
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
        Ok(Fault {
            kind: k,
            robot: self.robot,
            at_s: self.at_s,
            duration_s: self.duration_s,
            by_s: self.by_s,
            every: self.every,
            value: if k == FaultKind::Garbage { Some(self.value.unwrap_or(GarbageValue::Nan)) } else { None },
        })
    }
}

/// Parses `--fault KIND:key=value,...`, e.g. `kill:robot=2,at=3.0` or
/// `garbage:robot=1,at=2,for=0.1,value=inf` (`at`, `for`, `by` are aliases of `at_s`,
/// `duration_s`, `by_s`).
pub fn parse_flag(spec: &str) -> Result<RawFault, String> {
    let (kind, rest) = spec.split_once(':').unwrap_or((spec, ""));
    let kind = FaultKind::ALL.iter().copied().find(|k| k.name() == kind).ok_or_else(|| {
        format!(
            "--fault {spec}: unknown kind '{kind}' (kinds: {})",
            FaultKind::ALL.iter().map(|k| k.name()).collect::<Vec<_>>().join(", ")
        )
    })?;
    let mut f = RawFault { kind, robot: None, at_s: f64::NAN, duration_s: None, by_s: None, every: None, value: None };
    for part in rest.split(',').filter(|p| !p.is_empty()) {
        let (k, v) = part.split_once('=').ok_or_else(|| format!("--fault {spec}: expected key=value, got '{part}'"))?;
        let num = || v.parse::<f64>().map_err(|_| format!("--fault {spec}: {k} = '{v}' is not a number"));
        match k {
            "robot" => {
                f.robot = Some(v.parse().map_err(|_| format!("--fault {spec}: robot = '{v}' is not a robot number"))?)
            }
            "at" | "at_s" => f.at_s = num()?,
            "for" | "duration" | "duration_s" => f.duration_s = Some(num()?),
            "by" | "by_s" => f.by_s = Some(num()?),
            "every" => f.every = Some(v.parse().map_err(|_| format!("--fault {spec}: every = '{v}' is not a count"))?),
            "value" => {
                f.value = Some(match v {
                    "nan" => GarbageValue::Nan,
                    "inf" => GarbageValue::Inf,
                    "-inf" => GarbageValue::NegInf,
                    "huge" => GarbageValue::Huge,
                    _ => return Err(format!("--fault {spec}: value = '{v}' (allowed: nan, inf, -inf, huge)")),
                })
            }
            other => {
                return Err(format!(
                    "--fault {spec}: unknown key '{other}' (allowed: robot, at, for, by, every, value)"
                ))
            }
        }
    }
    if f.at_s.is_nan() {
        return Err(format!("--fault {spec}: at=SECONDS is required"));
    }
    Ok(f)
}

/// The controller-side faults of robot `robot` (1-based), in ticks of period `period_s`.
pub fn controller_plan(faults: &[Fault], robot: usize, period_s: f64) -> FaultPlan {
    let tick = |s: f64| (s / period_s).round() as u64;
    let window = |f: &Fault| {
        let from = tick(f.at_s);
        let to = f.duration_s.map_or(u64::MAX, |d| tick(f.at_s + d));
        (from, to)
    };
    let mut plan = FaultPlan::default();
    for f in faults.iter().filter(|f| f.robot == Some(robot)) {
        match f.kind {
            FaultKind::Delay => {
                let (a, b) = window(f);
                plan.set(ControllerFault::Delay { from: a, to: b, by_ns: (f.by_s.unwrap_or(0.0) * 1e9) as u64 });
            }
            FaultKind::Drop => {
                let (a, b) = window(f);
                plan.set(ControllerFault::Drop { from: a, to: b, every: f.every.unwrap_or(1) });
            }
            FaultKind::Garbage => {
                let a = tick(f.at_s);
                let b = f.duration_s.map_or(a + 1, |d| tick(f.at_s + d));
                let g = match f.value.unwrap_or(GarbageValue::Nan) {
                    GarbageValue::Nan => Garbage::Nan,
                    GarbageValue::Inf => Garbage::Inf,
                    GarbageValue::NegInf => Garbage::NegInf,
                    GarbageValue::Huge => Garbage::Huge,
                };
                plan.set(ControllerFault::Garbage { from: a, to: b, value: g });
            }
            FaultKind::ClockJump => {
                plan.set(ControllerFault::ClockJump { at: tick(f.at_s), by_s: f.by_s.unwrap_or(0.0) })
            }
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
        let f = parse_flag("kill:robot=2,at=3.0").unwrap().validate(3, 10.0).unwrap();
        assert_eq!((f.kind, f.robot, f.at_s), (FaultKind::Kill, Some(2), 3.0));
        let g = parse_flag("garbage:robot=1,at=2,for=0.1,value=inf").unwrap().validate(3, 10.0).unwrap();
        assert_eq!(g.value, Some(GarbageValue::Inf));
        let p = parse_flag("stall-plant:at=4,for=0.08").unwrap().validate(3, 10.0).unwrap();
        assert_eq!((p.kind, p.robot, p.at_s, p.duration_s), (FaultKind::StallPlant, None, 4.0, Some(0.08)));
        assert!(p.kind.by_launcher() && p.kind.pauses() && !p.kind.needs_robot());
        for (spec, needle) in [
            ("explode:robot=1,at=1", "unknown kind 'explode'"),
            ("kill:robot=1", "at=SECONDS is required"),
            ("kill:robot=1,at=x", "is not a number"),
            ("garbage:robot=1,at=1,value=zero", "allowed: nan, inf, -inf, huge"),
        ] {
            assert!(parse_flag(spec).unwrap_err().contains(needle), "{spec}");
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
        let p = controller_plan(&faults, 2, 1e-3);
        let all: Vec<_> = p.iter().copied().collect();
        assert_eq!(
            all,
            [
                ControllerFault::Drop { from: 2000, to: u64::MAX, every: 3 },
                ControllerFault::Delay { from: 1000, to: 1500, by_ns: 2_000_000 }
            ]
        );
        let all: Vec<_> = controller_plan(&faults, 1, 1e-3).iter().copied().collect();
        assert_eq!(all, [ControllerFault::ClockJump { at: 3000, by_s: 0.5 }]);
        assert_eq!(controller_plan(&faults, 3, 1e-3), FaultPlan::default());
    }
}
