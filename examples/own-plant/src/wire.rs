//! The fake robot's frames on its socket (a Unix datagram socket; little-endian): the robot's
//! state, sent every period of its own clock, and the driver's command, sent every tick of the
//! plant's. Encoded into and decoded from fixed buffers: nothing allocates.

use cotransport_hardware::{LoadState, Reading};
use cotransport_kinematics::Planar;

/// The most robots a frame carries.
pub const MAX_ROBOTS: usize = 16;
/// A state frame's largest size [bytes].
pub const STATE_BYTES: usize = 24 + MAX_ROBOTS * (9 + 3) * 8 + 6 * 8;
/// A command frame's largest size [bytes].
pub const COMMAND_BYTES: usize = 16 + MAX_ROBOTS * 4 * 8;

const STATE: u32 = 0x4654_5343; // "CSTF"
const COMMAND: u32 = 0x4654_4343; // "CCTF"

/// The robot's state at one period of its clock: every robot's reading, and the ground truth
/// it has as a simulation (the load, the true forces).
#[derive(Clone, Debug, Default)]
pub struct State {
    /// The robot's own period count.
    pub step: u64,
    pub readings: Vec<Reading>,
    pub load: LoadState,
    pub true_forces_n: Vec<Planar>,
}

struct Writer<'a> {
    buf: &'a mut [u8],
    at: usize,
}

impl Writer<'_> {
    fn u32(&mut self, v: u32) {
        self.buf[self.at..self.at + 4].copy_from_slice(&v.to_le_bytes());
        self.at += 4;
    }
    fn u64(&mut self, v: u64) {
        self.buf[self.at..self.at + 8].copy_from_slice(&v.to_le_bytes());
        self.at += 8;
    }
    fn f64s(&mut self, v: &[f64]) {
        for x in v {
            self.buf[self.at..self.at + 8].copy_from_slice(&x.to_le_bytes());
            self.at += 8;
        }
    }
}

struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn u32(&mut self) -> Option<u32> {
        let v = u32::from_le_bytes(self.buf.get(self.at..self.at + 4)?.try_into().ok()?);
        self.at += 4;
        Some(v)
    }
    fn u64(&mut self) -> Option<u64> {
        let v = u64::from_le_bytes(self.buf.get(self.at..self.at + 8)?.try_into().ok()?);
        self.at += 8;
        Some(v)
    }
    fn f64s(&mut self, out: &mut [f64]) -> Option<()> {
        for o in out {
            *o = f64::from_le_bytes(self.buf.get(self.at..self.at + 8)?.try_into().ok()?);
            self.at += 8;
        }
        Some(())
    }
}

impl State {
    /// A state for `robots` robots, zero.
    pub fn new(robots: usize) -> Self {
        Self {
            step: 0,
            readings: vec![Reading::default(); robots],
            load: LoadState::default(),
            true_forces_n: vec![Planar::zeros(); robots],
        }
    }

    /// Encodes it into `buf`; the frame's length.
    pub fn encode(&self, buf: &mut [u8; STATE_BYTES]) -> usize {
        let mut w = Writer { buf, at: 0 };
        w.u32(STATE);
        w.u32(self.readings.len() as u32);
        w.u64(self.step);
        w.u64(self.readings.first().map_or(0, |r| r.measured_ns));
        for r in &self.readings {
            w.f64s(&r.position);
            w.f64s(&r.velocity);
            w.f64s(&r.force_n);
        }
        w.f64s(self.load.pose.as_slice());
        w.f64s(self.load.velocity.as_slice());
        for f in &self.true_forces_n {
            w.f64s(f.as_slice());
        }
        w.at
    }

    /// Decodes `frame` into `self` (its robot count must be this state's); false for a frame
    /// that is not a state of as many robots.
    pub fn decode(&mut self, frame: &[u8]) -> bool {
        self.try_decode(frame).is_some()
    }

    fn try_decode(&mut self, frame: &[u8]) -> Option<()> {
        let mut r = Reader { buf: frame, at: 0 };
        if r.u32()? != STATE || r.u32()? as usize != self.readings.len() {
            return None;
        }
        self.step = r.u64()?;
        let measured_ns = r.u64()?;
        for o in self.readings.iter_mut() {
            r.f64s(&mut o.position)?;
            r.f64s(&mut o.velocity)?;
            r.f64s(&mut o.force_n)?;
            o.measured_ns = measured_ns;
        }
        r.f64s(self.load.pose.as_mut_slice())?;
        r.f64s(self.load.velocity.as_mut_slice())?;
        for f in self.true_forces_n.iter_mut() {
            r.f64s(f.as_mut_slice())?;
        }
        Some(())
    }
}

/// Encodes the driver's command for tick `k` (every robot's force and safe flag) into `buf`;
/// the frame's length.
pub fn encode_command(k: u64, forces_n: &[Planar], safe: &[bool], buf: &mut [u8; COMMAND_BYTES]) -> usize {
    let mut w = Writer { buf, at: 0 };
    w.u32(COMMAND);
    w.u32(forces_n.len() as u32);
    w.u64(k);
    for (f, s) in forces_n.iter().zip(safe) {
        w.f64s(f.as_slice());
        w.f64s(&[if *s { 1.0 } else { 0.0 }]);
    }
    w.at
}

/// Decodes a command frame into `forces_n` (as many robots); its tick, or `None` for a frame
/// that is not a command of as many robots.
pub fn decode_command(frame: &[u8], forces_n: &mut [Planar]) -> Option<u64> {
    let mut r = Reader { buf: frame, at: 0 };
    if r.u32()? != COMMAND || r.u32()? as usize != forces_n.len() {
        return None;
    }
    let k = r.u64()?;
    let mut safe = [0.0];
    for f in forces_n.iter_mut() {
        r.f64s(f.as_mut_slice())?;
        r.f64s(&mut safe)?;
    }
    Some(k)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_come_back_as_they_went() {
        let mut s = State::new(3);
        s.step = 42;
        s.readings[1].position = [0.1, 0.2, 0.3];
        s.readings[2].force_n = [0.0, -9.5, 2.5];
        s.readings.iter_mut().for_each(|r| r.measured_ns = 7);
        s.load.pose = Planar::new(0.01, 0.3, 0.1);
        s.true_forces_n[0] = Planar::new(0.0, 1.0, 2.0);
        let mut buf = [0u8; STATE_BYTES];
        let n = s.encode(&mut buf);
        let mut back = State::new(3);
        assert!(back.decode(&buf[..n]));
        assert_eq!(
            (back.step, &back.readings, back.load, &back.true_forces_n),
            (42, &s.readings, s.load, &s.true_forces_n)
        );
        assert!(!State::new(2).decode(&buf[..n]), "another robot count is refused");
        let forces = [Planar::new(0.0, 1.0, -1.0), Planar::new(0.0, 2.0, 3.0)];
        let mut cbuf = [0u8; COMMAND_BYTES];
        let n = encode_command(9, &forces, &[false, true], &mut cbuf);
        let mut got = [Planar::zeros(); 2];
        assert_eq!(decode_command(&cbuf[..n], &mut got), Some(9));
        assert_eq!(got, forces);
        assert_eq!(decode_command(&buf[..10], &mut got), None, "a state is not a command");
    }
}
