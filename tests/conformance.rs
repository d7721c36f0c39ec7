//! One conformance suite for the three transports behind the seam (docs/DESIGN.md, "The
//! tick"): the in-process one the simulator drives, iceoryx2 shared memory, and Zenoh (the
//! controllers over TCP, bridged into the plant's shared memory). The same test bodies run
//! against each: every controller gets only its own robot's samples, in order; nothing is
//! lost in lockstep; a controller reads the newest sample and the plant the newest command;
//! every command reaches the plant for the right robot; closing leaves nothing behind.
//!
//! No real-time process and no SCHED_FIFO: all in this test process. Zenoh delivers
//! asynchronously (a bridge thread forwards), so receipt is polled with a deadline; the
//! synchronous transports must deliver at once.

use std::time::{Duration, Instant};

use cotransport_runtime::inproc::{InProcess, Lane};
use cotransport_runtime::ipc::{self, ControllerPorts, PlantPorts, OBSERVER_BUFFER};
use cotransport_runtime::net::{self, Bridge, ZenohControllerPorts};
use cotransport_runtime::transport::{ControllerTransport, PlantTransport};
use cotransport_runtime::{Domain, RobotCommand, RobotSample};

const ROBOTS: usize = 3;
/// How long an asynchronous transport may take to deliver one message.
const DELIVERY: Duration = Duration::from_secs(10);

/// A plant's end and every robot's controller end of one transport.
trait Fixture {
    type Plant: PlantTransport;
    type Controller: ControllerTransport;
    /// Whatever is sent is there at once (no thread in between).
    const SYNCHRONOUS: bool;
    fn plant(&mut self) -> &mut Self::Plant;
    /// Robot `robot`'s (0-based) controller end.
    fn controller(&mut self, robot: usize) -> &mut Self::Controller;
    /// Closes everything; panics if anything is left behind.
    fn close(self);
}

fn sample(robot: usize, tick: u64) -> RobotSample {
    RobotSample { tick, robot: robot as u32 + 1, t_s: tick as f64 * 1e-3, ..Default::default() }
}

fn command(robot: usize, tick: u64) -> RobotCommand {
    let mut c = RobotCommand::new(tick, [robot as f64, tick as f64, -1.0].into());
    c.robot = robot as u32 + 1;
    c
}

/// Polls `f` until it gives something (at once for a synchronous transport).
fn poll<T>(synchronous: bool, mut f: impl FnMut() -> Option<T>) -> Option<T> {
    let until = Instant::now() + if synchronous { Duration::ZERO } else { DELIVERY };
    loop {
        if let Some(v) = f() {
            return Some(v);
        }
        if Instant::now() >= until {
            return None;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn publish_tick<F: Fixture>(f: &mut F, robots: &[usize], tick: u64) {
    for &i in robots {
        f.plant().publish(i, &sample(i, tick)).unwrap();
    }
    f.plant().wake(false);
    f.plant().wake(true);
}

/// Lockstep: each tick every robot's sample reaches its own controller, in order, and its
/// answer reaches the plant for that robot; nothing is lost, nothing is extra.
fn lockstep_delivers_everything_to_its_own_robot<F: Fixture>(f: &mut F, ticks: u64) {
    let all: Vec<usize> = (0..ROBOTS).collect();
    for k in 0..ticks {
        publish_tick(f, &all, k);
        for i in 0..ROBOTS {
            let s = poll(F::SYNCHRONOUS, || f.controller(i).next_sample().unwrap())
                .unwrap_or_else(|| panic!("robot {}'s sample {k} never reached its controller", i + 1));
            assert_eq!((s.robot, s.tick), (i as u32 + 1, k), "controller {} got another sample", i + 1);
            f.controller(i).send(&command(i, k)).unwrap();
        }
        for i in 0..ROBOTS {
            let c = poll(F::SYNCHRONOUS, || f.plant().take(i).unwrap())
                .unwrap_or_else(|| panic!("robot {}'s answer to {k} never reached the plant", i + 1));
            assert_eq!((c.robot, c.answers_tick), (i as u32 + 1, k), "the plant took another robot's command");
            assert_eq!(c.force_n, command(i, k).force_n);
        }
    }
    for i in 0..ROBOTS {
        assert_eq!(f.controller(i).next_sample().unwrap(), None, "controller {} got an extra sample", i + 1);
        assert_eq!(f.plant().take(i).unwrap(), None, "the plant got an extra command of robot {}", i + 1);
    }
}

/// Samples of one robot reach only its controller; `newest` drains the older ones and gives
/// the newest, in order; the plant's take gives a robot's newest command.
fn newest_wins_and_stays_with_its_robot<F: Fixture>(f: &mut F, from: u64) {
    let robot = 1;
    for k in from..from + 3 {
        publish_tick(f, &[robot], k);
    }
    let mut seen = Vec::new();
    let newest = poll(F::SYNCHRONOUS, || {
        let s = f.controller(robot).newest().unwrap()?;
        seen.push(s.tick);
        (s.tick == from + 2).then_some(s)
    })
    .expect("the newest sample never arrived");
    assert_eq!(newest.robot, robot as u32 + 1);
    assert!(seen.windows(2).all(|w| w[0] < w[1]), "samples out of order: {seen:?}");
    if F::SYNCHRONOUS {
        assert_eq!(seen, [from + 2], "newest() must skip to the newest sample at once");
    }
    assert_eq!(f.controller(robot).next_sample().unwrap(), None);
    for other in (0..ROBOTS).filter(|&i| i != robot) {
        assert_eq!(f.controller(other).next_sample().unwrap(), None, "robot {}'s controller got robot 2's", other + 1);
    }
    f.controller(robot).send(&command(robot, from)).unwrap();
    f.controller(robot).send(&command(robot, from + 1)).unwrap();
    let mut taken = Vec::new();
    poll(F::SYNCHRONOUS, || {
        let c = f.plant().take(robot).unwrap()?;
        taken.push(c.answers_tick);
        (c.answers_tick == from + 1).then_some(())
    })
    .expect("the newest command never reached the plant");
    if F::SYNCHRONOUS {
        assert_eq!(taken, [from + 1], "the plant's take must give the newest command");
    }
    assert!(taken.windows(2).all(|w| w[0] < w[1]), "commands out of order: {taken:?}");
    for other in 0..ROBOTS {
        assert_eq!(f.plant().take(other).unwrap(), None);
    }
}

fn conformance<F: Fixture>(mut f: F) {
    lockstep_delivers_everything_to_its_own_robot(&mut f, 50);
    newest_wins_and_stays_with_its_robot(&mut f, 1000);
    f.close();
}

struct InProcessFixture(InProcess);

impl Fixture for InProcessFixture {
    type Plant = InProcess;
    type Controller = Lane;
    const SYNCHRONOUS: bool = true;
    fn plant(&mut self) -> &mut InProcess {
        &mut self.0
    }
    fn controller(&mut self, robot: usize) -> &mut Lane {
        self.0.lane(robot)
    }
    fn close(self) {}
}

struct ShmFixture {
    domain: Domain,
    plant: PlantPorts,
    controllers: Vec<ControllerPorts>,
    /// Dropped last: a test that fails midway still leaves no file of its domain behind.
    _files: RemovedAtTheEnd,
}

/// Removes a domain's files when dropped (after its ports, which are dropped before it).
struct RemovedAtTheEnd(Domain);

impl Drop for RemovedAtTheEnd {
    fn drop(&mut self) {
        let _ = self.0.remove_files();
    }
}

impl ShmFixture {
    fn open() -> Self {
        let domain = Domain::unique();
        let plant = PlantPorts::create(&domain, ROBOTS, OBSERVER_BUFFER).expect("the plant's services");
        let controllers: Vec<_> = (1..=ROBOTS)
            .map(|r| ControllerPorts::open(&domain, r, Duration::from_secs(5), false).expect("a controller's ports"))
            .collect();
        for c in &controllers {
            c.update_connections();
        }
        plant.update_connections();
        Self { _files: RemovedAtTheEnd(domain.clone()), domain, plant, controllers }
    }
}

impl Fixture for ShmFixture {
    type Plant = PlantPorts;
    type Controller = ControllerPorts;
    const SYNCHRONOUS: bool = true;
    fn plant(&mut self) -> &mut PlantPorts {
        &mut self.plant
    }
    fn controller(&mut self, robot: usize) -> &mut ControllerPorts {
        &mut self.controllers[robot]
    }
    fn close(self) {
        let Self { domain, plant, controllers, _files } = self;
        drop(controllers);
        drop(plant);
        ipc::remove_if_unused(&domain);
        assert_eq!(domain.leftovers(), Vec::<std::path::PathBuf>::new(), "the closed domain left files");
        drop(_files);
    }
}

struct ZenohFixture {
    shm: ShmFixture,
    bridge: Bridge,
    controllers: Vec<ZenohControllerPorts>,
    /// The links' certificates (mutual TLS, as every run's links).
    _certs: tempfile::TempDir,
}

impl ZenohFixture {
    fn open() -> Self {
        let domain = Domain::unique();
        let plant = PlantPorts::create(&domain, ROBOTS, OBSERVER_BUFFER).expect("the plant's services");
        let robots: Vec<usize> = (1..=ROBOTS).collect();
        let endpoint = net::default_endpoint(&domain, false);
        let wait = Duration::from_secs(10);
        let certs = tempfile::tempdir().unwrap();
        let dir = certs.path().join("certs");
        cotransport_certs::make(&dir, &cotransport_certs::MakeOptions::valid_for_days(ROBOTS, Vec::new(), 1)).unwrap();
        let files = |role| cotransport_certs::check(&dir, role).unwrap();
        let plant_security = net::LinkSecurity::plant(files(cotransport_certs::Role::Plant), &domain, &robots);
        let bridge =
            Bridge::start(&domain, &robots, std::slice::from_ref(&endpoint), &plant_security, wait, None, None)
                .expect("the plant's bridge");
        let controllers: Vec<_> = robots
            .iter()
            .map(|&r| {
                ZenohControllerPorts::open(
                    &domain,
                    r,
                    std::slice::from_ref(&endpoint),
                    &net::LinkSecurity::controller(files(cotransport_certs::Role::Robot(r)), &domain, r),
                    wait,
                    false,
                    &Default::default(),
                )
                .expect("a remote controller's ports")
            })
            .collect();
        plant.update_connections();
        let files = RemovedAtTheEnd(domain.clone());
        let shm = ShmFixture { domain, plant, controllers: Vec::new(), _files: files };
        let mut f = Self { shm, bridge, controllers, _certs: certs };
        f.wait_connected();
        f
    }

    /// Until every bridge forwards both ways: a warm-up sample reaches each remote controller
    /// and its answer the plant (the bridges' taps and command ports open as their
    /// controllers are admitted).
    fn wait_connected(&mut self) {
        let until = Instant::now() + DELIVERY * 3;
        for i in 0..ROBOTS {
            loop {
                assert!(Instant::now() < until, "robot {}'s bridge never connected", i + 1);
                let mut s = sample(i, u64::MAX - 1);
                s.flags = RobotSample::FLAG_WARMUP;
                self.shm.plant.publish(i, &s).unwrap();
                self.shm.plant.wake(false);
                self.shm.plant.wake(true);
                self.shm.plant.update_connections();
                std::thread::sleep(Duration::from_millis(20));
                if let Some(got) = self.controllers[i].newest().unwrap() {
                    assert_eq!(got.robot, i as u32 + 1);
                    let mut c = command(i, 0);
                    c.answers_tick = RobotCommand::WARMUP;
                    let answered = poll(false, || {
                        self.controllers[i].send(&c).unwrap();
                        std::thread::sleep(Duration::from_millis(20));
                        self.shm.plant.take(i).unwrap()
                    });
                    if answered.is_some() {
                        break;
                    }
                }
            }
        }
        // Nothing of the handshake stays queued.
        std::thread::sleep(Duration::from_millis(100));
        for i in 0..ROBOTS {
            while self.controllers[i].next_sample().unwrap().is_some() {}
            let _ = self.shm.plant.take(i);
        }
    }
}

impl Fixture for ZenohFixture {
    type Plant = PlantPorts;
    type Controller = ZenohControllerPorts;
    const SYNCHRONOUS: bool = false;
    fn plant(&mut self) -> &mut PlantPorts {
        &mut self.shm.plant
    }
    fn controller(&mut self, robot: usize) -> &mut ZenohControllerPorts {
        &mut self.controllers[robot]
    }
    fn close(self) {
        let Self { shm, bridge, controllers, _certs } = self;
        drop(controllers);
        let reports = bridge.stop();
        assert_eq!(reports.len(), ROBOTS);
        shm.close();
        drop(_certs);
    }
}

#[test]
fn the_in_process_transport_conforms() {
    conformance(InProcessFixture(InProcess::new(ROBOTS, OBSERVER_BUFFER)));
}

#[test]
fn the_iceoryx2_transport_conforms() {
    conformance(ShmFixture::open());
}

#[test]
fn the_zenoh_transport_conforms() {
    conformance(ZenohFixture::open());
}
