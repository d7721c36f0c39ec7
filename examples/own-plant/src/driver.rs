//! The plant program as the driver of a fake robot behind a socket (`fake-robot`, module
//! [`crate::wire`]): hardware whose time is physical. Each tick `read` takes the newest state
//! frame already on the socket (it never waits for one) and `write` sends the command frame;
//! the robot steps on its own clock, unsynchronized with the plant's, as the paper's two DSP
//! boards were.

use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use cotransport_hardware::{GroundTruth, Hardware, HardwareFault, Reading, TimeBase};
use cotransport_kinematics::Planar;

use crate::wire::{encode_command, State, COMMAND_BYTES, MAX_ROBOTS, STATE_BYTES};

/// How long `start` waits for the robot's first state frame.
const FIRST_FRAME: Duration = Duration::from_secs(5);
/// A state older than this many of the robot's steps, while the plant ticks, is a fault: the
/// robot (or its link) is gone.
const STALE_STEPS: u64 = 50;

/// The driver's end of the socket (module docs).
pub struct SocketDrive {
    socket: UnixDatagram,
    robot_path: PathBuf,
    own_path: PathBuf,
    state: State,
    /// The newest frame's step, and for how many reads it has not changed.
    step: u64,
    unchanged_reads: u64,
    frame: [u8; STATE_BYTES],
    command: [u8; COMMAND_BYTES],
}

impl SocketDrive {
    /// The driver of the fake robot listening at `robot`, for `robots` robots; its own end
    /// is `<robot>.driver` (made here, removed when dropped).
    pub fn open(robot: &Path, robots: usize) -> std::io::Result<Self> {
        if robots > MAX_ROBOTS {
            return Err(std::io::Error::other(format!("the fake robot carries at most {MAX_ROBOTS} robots")));
        }
        let own_path = robot.with_extension("driver");
        let _ = std::fs::remove_file(&own_path);
        let socket = UnixDatagram::bind(&own_path)?;
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            robot_path: robot.to_path_buf(),
            own_path,
            state: State::new(robots),
            step: 0,
            unchanged_reads: 0,
            frame: [0; STATE_BYTES],
            command: [0; COMMAND_BYTES],
        })
    }

    /// Takes every frame waiting on the socket, keeping the newest; whether there was one.
    fn drain(&mut self) -> bool {
        let mut got = false;
        while let Ok(n) = self.socket.recv(&mut self.frame) {
            got |= self.state.decode(&self.frame[..n]);
        }
        got
    }
}

impl Drop for SocketDrive {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.own_path);
    }
}

impl Hardware for SocketDrive {
    fn time_base(&self) -> TimeBase {
        TimeBase::Physical
    }

    fn robots(&self) -> usize {
        self.state.readings.len()
    }

    /// The newest state on the socket (never waits); a fault once the robot has sent nothing
    /// new for [`STALE_STEPS`] reads.
    fn read(&mut self, _k: u64, out: &mut [Reading]) -> Result<(), HardwareFault> {
        self.drain();
        if self.state.step == self.step {
            self.unchanged_reads += 1;
            if self.unchanged_reads > STALE_STEPS {
                return Err(HardwareFault { robot: None, what: "the fake robot's state is stale", code: 0 });
            }
        } else {
            (self.step, self.unchanged_reads) = (self.state.step, 0);
        }
        out.copy_from_slice(&self.state.readings);
        Ok(())
    }

    fn write(&mut self, k: u64, forces_n: &[Planar], safe: &[bool]) -> Result<(), HardwareFault> {
        let n = encode_command(k, forces_n, safe, &mut self.command);
        // A full socket buffer drops this command (the robot holds the last): not a fault.
        match self.socket.send_to(&self.command[..n], &self.robot_path) {
            Ok(_) => Ok(()),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Ok(()),
            Err(e) => {
                Err(HardwareFault { robot: None, what: "sending the command", code: e.raw_os_error().unwrap_or(0) })
            }
        }
    }

    /// The fake robot is a simulation behind its socket: it sends its ground truth along.
    fn ground_truth(&self) -> Option<GroundTruth<'_>> {
        Some(GroundTruth { load: &self.state.load, true_forces_n: &self.state.true_forces_n })
    }

    /// Waits (setup, not the loop) for the robot's first state.
    fn read_before_start(&mut self, out: &mut [Reading]) -> Result<(), HardwareFault> {
        self.start()?;
        out.copy_from_slice(&self.state.readings);
        Ok(())
    }

    /// Waits for the robot's first state frame, for [`FIRST_FRAME`].
    fn start(&mut self) -> Result<(), HardwareFault> {
        let until = Instant::now() + FIRST_FRAME;
        while !self.drain() {
            if Instant::now() > until {
                return Err(HardwareFault { robot: None, what: "no state from the fake robot within 5 s", code: 0 });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        self.step = self.state.step;
        Ok(())
    }
}
