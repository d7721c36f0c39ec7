//! Fixed-size `#[repr(C)]` plain-data messages (DESIGN §2). The simulator passes them by value;
//! the real-time runtime writes them straight into shared memory. Vectors are planar,
//! orientation first: `(θ, x, y)` and `(τ, fx, fy)`.

use nalgebra::Vector3;

/// Robot `i`'s sample `y_k,i` at tick `k` (DESIGN §3): its own pose, velocity and the force it
/// exerts on the load, `f_i(t_k⁻)` (zero before the first step). Nothing of any other robot.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct RobotSample {
    /// Tick `k` this sample belongs to.
    pub tick: u64,
    /// Simulated time of the sample, `t_k = k T`, in seconds.
    pub t_s: f64,
    /// `x_i(t_k)`: wrist orientation and attachment position `(θ_i, x, y)` [rad, m, m].
    pub position: [f64; 3],
    /// `ẋ_i(t_k)` [rad/s, m/s, m/s].
    pub velocity: [f64; 3],
    /// `f_i(t_k⁻)` as the robot's force sensor reads it, world frame `(τ, fx, fy)` [N m, N, N].
    pub force_n: [f64; 3],
    /// Status bits set by the plant ([`RobotSample::FLAG_SAFE_MODE`], …).
    pub flags: u32,
    /// Padding, always zero (keeps the layout explicit).
    pub reserved: u32,
    /// `CLOCK_MONOTONIC` when the plant published the sample, ns (0 in the simulator).
    pub published_ns: u64,
}

impl RobotSample {
    /// The plant holds this robot in safe mode (its commands are not applied).
    pub const FLAG_SAFE_MODE: u32 = 1;

    /// `x_i` as a vector.
    #[inline]
    pub fn position(&self) -> Vector3<f64> {
        Vector3::from(self.position)
    }

    /// `ẋ_i` as a vector.
    #[inline]
    pub fn velocity(&self) -> Vector3<f64> {
        Vector3::from(self.velocity)
    }

    /// `f_i` as a vector.
    #[inline]
    pub fn force(&self) -> Vector3<f64> {
        Vector3::from(self.force_n)
    }
}

/// Robot `i`'s command: the applied force `F_i` it asks for, computed from one sample.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct RobotCommand {
    /// The tick of the sample this command answers; on time at tick `k` means `k − 1`.
    pub answers_tick: u64,
    /// `F_i`, world frame `(τ, fx, fy)` [N m, N, N].
    pub force_n: [f64; 3],
    /// `CLOCK_MONOTONIC` when the controller received the sample, ns (0 in the simulator).
    pub received_ns: u64,
    /// `CLOCK_MONOTONIC` when the controller sent the command, ns (0 in the simulator).
    pub sent_ns: u64,
}

impl RobotCommand {
    /// A command answering `tick` with force `force`.
    #[inline]
    pub fn new(answers_tick: u64, force: Vector3<f64>) -> Self {
        Self { answers_tick, force_n: force.into(), received_ns: 0, sent_ns: 0 }
    }

    /// `F_i` as a vector.
    #[inline]
    pub fn force(&self) -> Vector3<f64> {
        Vector3::from(self.force_n)
    }
}
