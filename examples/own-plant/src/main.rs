//! `own-plant`: a plant program — the run's robots and load behind cotransport's hardware
//! interface ([`Hardware`]), run as the real-time plant process by
//! [`cotransport_run::plant_program::main`]. `cotransport run --plant-program PATH` starts it
//! in place of the built-in plant; the runtime does the rest (the tick grid, the watchdog,
//! the integrating force channel, the telemetry, the recording).
//!
//! Two models, picked by `OWN_PLANT_MODEL` in its environment:
//! - `paper` (the default): the paper's load model, the plant crate's own physics behind the
//!   interface ([`PaperModel`]) — a run identical to the built-in plant's, and to the
//!   simulator's when no command is late;
//! - `compliant`: compliant grasps ([`compliant::CompliantGrasp`]), a model that is not the
//!   paper's: each robot a mass of its own, holding the load through a spring and a damper;
//! - `fake:SOCKET`: the driver of a fake robot behind a socket ([`driver::SocketDrive`]; the
//!   `fake-robot` program, this example's second binary), whose clock never pauses: hardware
//!   with physical time.
//!
//! `OWN_PLANT_GROUND_TRUTH=none` hides the model's ground truth (the load's pose, the true
//! forces) from the runtime, as real robots have none: the summary's load figures are then
//! null, and the recording says so.
//!
//! Its readings have the ranges of [`SENSOR_LIMITS`] (a rated force sensor, a workspace): the
//! runtime checks every reading against them.
//!
//! `OWN_PLANT_FAULT` makes it a bad drive, to see what the runtime does with one:
//! `nan:K` reads NaN from tick K on (a broken sensor: a hardware fault, the run stops with an
//! emergency stop; `nan:0`, before the start too: the run does not start); `range:K` reads a
//! force beyond the sensor's range at tick K (the same); `write:K` fails tick K's write (a bus
//! error: the same);
//! `stall:K:MS` blocks MS milliseconds in tick K's write (an overrun); `robots:N` says it
//! drives N robots, whatever the scenario has (refused at the start).

use anyhow::Result;
use cotransport_hardware::{GroundTruth, Hardware, HardwareFault, Reading, ReadingLimits, TimeBase};
use cotransport_kinematics::{ContactModel, Planar};
use cotransport_plant::Plant;
use cotransport_run::RunConfig;
use cotransport_scenario::ConfigError;
use own_plant::{compliant, driver};

/// Counts allocations, so that the run's report proves the loop allocation-free (required).
#[global_allocator]
static ALLOCATOR: cotransport_runtime::alloc::CountingAllocator = cotransport_runtime::alloc::CountingAllocator;

/// The environment variable that picks the model (`paper` or `compliant`).
const ENV_MODEL: &str = "OWN_PLANT_MODEL";

/// The paper's load model (eqs. (1)–(9), RK4, the scenario's force sensor) through the
/// interface: the plant crate's physics functions, in their floating-point order.
#[derive(Clone)]
struct PaperModel(Plant);

impl Hardware for PaperModel {
    fn time_base(&self) -> TimeBase {
        TimeBase::Simulated
    }

    fn robots(&self) -> usize {
        self.0.model().robots().len()
    }

    fn read(&mut self, _k: u64, out: &mut [Reading]) -> Result<(), HardwareFault> {
        self.0.read_into(out);
        Ok(())
    }

    fn write(&mut self, _k: u64, forces_n: &[Planar], _safe: &[bool]) -> Result<(), HardwareFault> {
        self.0.step(forces_n);
        Ok(())
    }

    fn ground_truth(&self) -> Option<GroundTruth<'_>> {
        Some(GroundTruth { load: self.0.state(), true_forces_n: self.0.true_forces() })
    }

    /// From a copy: the sensor's noise is drawn for the run's readings only.
    fn read_before_start(&mut self, out: &mut [Reading]) -> Result<(), HardwareFault> {
        self.clone().0.read_into(out);
        Ok(())
    }

    fn rehearse(&mut self, forces_n: &[Planar]) {
        self.clone().0.step(forces_n);
    }
}

/// The ranges of this example's readings: a force sensor rated ±50 N m and ±2 kN, a workspace
/// of ±10 m, speeds below 10 m/s (and 10 rad/s); any angle.
const SENSOR_LIMITS: ReadingLimits = ReadingLimits {
    position: [f64::INFINITY, 10.0, 10.0],
    velocity: [10.0, 10.0, 10.0],
    force_n: [50.0, 2000.0, 2000.0],
};

/// The environment variable that injects a fault (module docs).
const ENV_FAULT: &str = "OWN_PLANT_FAULT";

/// A fault a bad drive would have (module docs).
#[derive(Clone, Copy, Debug)]
enum Fault {
    None,
    NanFrom(u64),
    OutOfRange(u64),
    WriteFails(u64),
    Stall { tick: u64, ms: u64 },
    Robots(usize),
}

impl Fault {
    fn from_env() -> Result<Self> {
        let Ok(spec) = std::env::var(ENV_FAULT) else { return Ok(Fault::None) };
        let bad = || {
            ConfigError::value(
                format!("{ENV_FAULT}={spec}"),
                "the faults are nan:TICK, range:TICK, write:TICK, stall:TICK:MS and robots:N",
            )
        };
        let parts: Vec<&str> = spec.split(':').collect();
        let num = |s: &str| s.parse::<u64>().map_err(|_| bad());
        Ok(match parts.as_slice() {
            ["nan", k] => Fault::NanFrom(num(k)?),
            ["range", k] => Fault::OutOfRange(num(k)?),
            ["write", k] => Fault::WriteFails(num(k)?),
            ["stall", k, ms] => Fault::Stall { tick: num(k)?, ms: num(ms)? },
            ["robots", n] => Fault::Robots(num(n)? as usize),
            _ => return Err(bad().into()),
        })
    }
}

/// The environment variable that hides the ground truth (module docs).
const ENV_TRUTH: &str = "OWN_PLANT_GROUND_TRUTH";

/// The model with its fault.
struct Drive {
    model: Box<dyn Hardware>,
    fault: Fault,
    /// The model's ground truth is passed on.
    truth: bool,
}

impl Hardware for Drive {
    fn time_base(&self) -> TimeBase {
        self.model.time_base()
    }

    fn robots(&self) -> usize {
        match self.fault {
            Fault::Robots(n) => n,
            _ => self.model.robots(),
        }
    }

    fn reading_limits(&self) -> ReadingLimits {
        SENSOR_LIMITS
    }

    fn read(&mut self, k: u64, out: &mut [Reading]) -> Result<(), HardwareFault> {
        self.model.read(k, out)?;
        match self.fault {
            Fault::NanFrom(from) if k >= from => out[0].force_n[1] = f64::NAN,
            Fault::OutOfRange(at) if k == at => out[1].force_n[2] = 2500.0,
            _ => {}
        }
        Ok(())
    }

    fn write(&mut self, k: u64, forces_n: &[Planar], safe: &[bool]) -> Result<(), HardwareFault> {
        match self.fault {
            Fault::Stall { tick, ms } if k == tick => std::thread::sleep(std::time::Duration::from_millis(ms)),
            Fault::WriteFails(tick) if k == tick => {
                return Err(HardwareFault { robot: Some(2), what: "the drive refused the set point", code: 5 })
            }
            _ => {}
        }
        self.model.write(k, forces_n, safe)
    }

    fn ground_truth(&self) -> Option<GroundTruth<'_>> {
        self.model.ground_truth().filter(|_| self.truth)
    }

    fn read_before_start(&mut self, out: &mut [Reading]) -> Result<(), HardwareFault> {
        self.model.read_before_start(out)?;
        if let Fault::NanFrom(0) = self.fault {
            out[0].force_n[1] = f64::NAN;
        }
        Ok(())
    }

    fn rehearse(&mut self, forces_n: &[Planar]) {
        self.model.rehearse(forces_n)
    }
}

/// The run's drive: its model from the scenario and `OWN_PLANT_MODEL`, its fault from
/// `OWN_PLANT_FAULT`, its ground truth kept unless `OWN_PLANT_GROUND_TRUTH=none`.
fn drive(cfg: &RunConfig) -> Result<Drive> {
    let truth = match std::env::var(ENV_TRUTH).as_deref() {
        Err(_) | Ok("model") => true,
        Ok("none") => false,
        Ok(other) => {
            return Err(ConfigError::value(
                format!("{ENV_TRUTH}={other}"),
                "\"none\" hides it, \"model\" (the default) keeps it",
            )
            .into())
        }
    };
    Ok(Drive { model: model(cfg)?, fault: Fault::from_env()?, truth })
}

/// The run's model, from the scenario and `OWN_PLANT_MODEL`.
fn model(cfg: &RunConfig) -> Result<Box<dyn Hardware>> {
    let s = &cfg.scenario;
    match std::env::var(ENV_MODEL).as_deref() {
        Err(_) | Ok("paper") => Ok(Box::new(PaperModel(s.plant()))),
        Ok("compliant") if s.contact == ContactModel::Point => {
            Ok(Box::new(compliant::CompliantGrasp::new(s, compliant::Springs::default())))
        }
        Ok("compliant") => Err(ConfigError::value(
            "OWN_PLANT_MODEL=compliant",
            "the compliant model holds the load at points (contact model \"point\"); this scenario's grasp is rigid",
        )
        .into()),
        Ok(fake) if fake.starts_with("fake:") => {
            let socket = std::path::Path::new(&fake["fake:".len()..]);
            let drive = driver::SocketDrive::open(socket, s.robots.len()).map_err(|e| {
                ConfigError::value(format!("{ENV_MODEL}={fake}"), format!("cannot open the driver's socket: {e}"))
            })?;
            Ok(Box::new(drive))
        }
        Ok(other) => Err(ConfigError::value(
            format!("{ENV_MODEL}={other}"),
            "the models are \"paper\", \"compliant\" and \"fake:SOCKET\"",
        )
        .into()),
    }
}

fn main() -> std::process::ExitCode {
    cotransport_run::plant_program::main(drive)
}
