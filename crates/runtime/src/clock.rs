//! Local clocks with offset and drift: the skew injection of DESIGN §3. A robot whose clock
//! runs ahead evaluates its desired trajectory early (the paper's asynchronous start,
//! Figs. 10–12); skew is a clock, not a special case in the controllers.

/// A robot's local clock as an affine transform of the reference time:
/// `t_local = (1 + drift) · t + offset`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct LocalClock {
    /// Constant offset, seconds (positive: the robot is ahead).
    pub offset_s: f64,
    /// Relative rate error (1e-6 per ppm; positive: the clock runs fast).
    pub drift: f64,
}

impl LocalClock {
    /// A clock `offset_s` ahead that runs `drift_ppm` parts per million fast.
    pub fn new(offset_s: f64, drift_ppm: f64) -> Self {
        Self { offset_s, drift: drift_ppm * 1e-6 }
    }

    /// The clock's reading at reference time `t_s`.
    #[inline]
    pub fn read(&self, t_s: f64) -> f64 {
        (1.0 + self.drift) * t_s + self.offset_s
    }

    /// Whether this clock is the reference clock itself.
    pub fn is_ideal(&self) -> bool {
        self.offset_s == 0.0 && self.drift == 0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offset_and_drift_transform_the_reference_time() {
        let c = LocalClock::new(0.4, 100.0);
        assert_eq!(c.read(0.0), 0.4);
        assert!((c.read(10.0) - (10.0 * 1.0001 + 0.4)).abs() < 1e-12);
        assert!(LocalClock::default().is_ideal());
        assert_eq!(LocalClock::default().read(3.25), 3.25);
    }
}
