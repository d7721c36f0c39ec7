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
//! `OWN_PLANT_FAULT` makes it a bad drive, to see what the runtime does with one:
//! `nan:K` reads NaN from tick K on (a broken sensor: a hardware fault, the run stops with an
//! emergency stop); `stall:K:MS` blocks MS milliseconds in tick K's write (an overrun).

use anyhow::Result;
use cotransport_hardware::{GroundTruth, Hardware, HardwareFault, Reading, TimeBase};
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

/// The environment variable that injects a fault (module docs).
const ENV_FAULT: &str = "OWN_PLANT_FAULT";

/// A fault a bad drive would have (module docs).
#[derive(Clone, Copy, Debug)]
enum Fault {
    None,
    NanFrom(u64),
    Stall { tick: u64, ms: u64 },
}

impl Fault {
    fn from_env() -> Result<Self> {
        let Ok(spec) = std::env::var(ENV_FAULT) else { return Ok(Fault::None) };
        let bad = || ConfigError::value(format!("{ENV_FAULT}={spec}"), "the faults are nan:TICK and stall:TICK:MS");
        let parts: Vec<&str> = spec.split(':').collect();
        let num = |s: &str| s.parse::<u64>().map_err(|_| bad());
        Ok(match parts.as_slice() {
            ["nan", k] => Fault::NanFrom(num(k)?),
            ["stall", k, ms] => Fault::Stall { tick: num(k)?, ms: num(ms)? },
            _ => return Err(bad().into()),
        })
    }
}

/// The model with its fault.
struct Drive {
    model: Box<dyn Hardware>,
    fault: Fault,
}

impl Hardware for Drive {
    fn time_base(&self) -> TimeBase {
        self.model.time_base()
    }

    fn robots(&self) -> usize {
        self.model.robots()
    }

    fn read(&mut self, k: u64, out: &mut [Reading]) -> Result<(), HardwareFault> {
        self.model.read(k, out)?;
        if matches!(self.fault, Fault::NanFrom(from) if k >= from) {
            out[0].force_n[1] = f64::NAN;
        }
        Ok(())
    }

    fn write(&mut self, k: u64, forces_n: &[Planar], safe: &[bool]) -> Result<(), HardwareFault> {
        if let Fault::Stall { tick, ms } = self.fault {
            if k == tick {
                std::thread::sleep(std::time::Duration::from_millis(ms));
            }
        }
        self.model.write(k, forces_n, safe)
    }

    fn ground_truth(&self) -> Option<GroundTruth<'_>> {
        self.model.ground_truth()
    }

    fn read_before_start(&mut self, out: &mut [Reading]) -> Result<(), HardwareFault> {
        self.model.read_before_start(out)
    }

    fn rehearse(&mut self, forces_n: &[Planar]) {
        self.model.rehearse(forces_n)
    }
}

/// The run's drive: its model from the scenario and `OWN_PLANT_MODEL`, its fault from
/// `OWN_PLANT_FAULT`.
fn drive(cfg: &RunConfig) -> Result<Drive> {
    Ok(Drive { model: model(cfg)?, fault: Fault::from_env()? })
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
