//! Fixed-size `#[repr(C)]` plain-data messages (docs/RUNTIME.md, "Processes"). The
//! in-process transport passes them by value; the shared-memory one (`cotransport-iceoryx2`)
//! writes them straight into iceoryx2 shared memory under stable type names, so processes
//! built separately still match. Vectors are planar, orientation
//! first: `(θ, x, y)` and `(τ, fx, fy)`. Times are `CLOCK_MONOTONIC` nanoseconds.

use nalgebra::Vector3;

/// Most robots one real-time domain carries (the size of the telemetry arrays).
pub const MAX_RT_ROBOTS: usize = 128;

/// Capacity of a law's rejoin state ([`RobotCommand::law_state`], echoed in
/// [`RobotSample::law_state`]): numbers the law keeps so that a restarted controller resumes
/// where the dead one stopped. Opaque to the plant; each law documents its own layout.
pub const LAW_STATE_LEN: usize = 8;

/// Robot `i`'s sample `y_k,i` at tick `k` (docs/DESIGN.md, "The tick"): its own pose, velocity and the force it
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
    /// The robot (1-based) this sample is for.
    pub robot: u32,
    /// Status bits set by the plant ([`RobotSample::FLAG_SAFE_MODE`], …).
    pub flags: u32,
    /// `CLOCK_MONOTONIC` when the plant published the sample, ns (0 in the simulator).
    pub published_ns: u64,
    /// The run's epoch: the deadline of tick 0, ns (0 in the simulator). A controller in
    /// `wall` time mode measures its time from it.
    pub epoch_ns: u64,
    /// The tick answered by the command the drive applies now (`u64::MAX`: none yet).
    pub applied_answers: u64,
    /// The law state carried by that command: the drive echoes its own controller's last
    /// applied command, so a controller restarted after a crash resumes where it stopped (its
    /// own signal, nothing of another robot).
    pub law_state: [f64; LAW_STATE_LEN],
    /// The integrating channel of the robot's own force sensor, in its contact (wrist) frame:
    /// `I_k = Σ_{j<k} T R(θ_j)ᵀ f_j` over the readings of every earlier sample [N s, N m s].
    /// The drive keeps integrating while the controller is silent, so a controller that comes
    /// back after an outage of any length advances its integral force law exactly over the
    /// samples it never saw (docs/DESIGN.md, "Exact recovery"). Only the robot's own reading.
    pub force_integral_ns: [f64; 3],
    /// The same integral in the world frame, `Σ_{j<k} T f_j` (for the world-frame set point).
    pub force_integral_world_ns: [f64; 3],
}

impl RobotSample {
    /// The plant holds this robot in safe mode (its commands are not applied).
    pub const FLAG_SAFE_MODE: u32 = 1;
    /// The last sample of the run: answer it, then stop.
    pub const FLAG_LAST: u32 = 2;
    /// The run was stopped early (signal, fault): stop without answering.
    pub const FLAG_STOP: u32 = 4;
    /// A warm-up sample before tick 0: exercise every path, answer with
    /// [`RobotCommand::WARMUP`], change no state.
    pub const FLAG_WARMUP: u32 = 8;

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

/// Robot `i`'s command: the applied force `F_i` it asks for, computed from one sample, with
/// the controller's own timing.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct RobotCommand {
    /// The tick of the sample this command answers; on time at tick `k` means `k − 1`.
    pub answers_tick: u64,
    /// `F_i`, world frame `(τ, fx, fy)` [N m, N, N].
    pub force_n: [f64; 3],
    /// The controller's local time the trajectory was evaluated at [s].
    pub t_local_s: f64,
    /// The robot (1-based) sending it.
    pub robot: u32,
    /// Status bits (reserved, zero).
    pub flags: u32,
    /// When the controller woke up for this sample, ns (0 in the simulator).
    pub received_ns: u64,
    /// When the controller sent this command, ns (0 in the simulator).
    pub sent_ns: u64,
    /// The controller's wake-up latency for this sample, ns: after the plant's publish in
    /// lockstep mode, after its own deadline in free mode.
    pub wake_latency_ns: i64,
    /// Heap allocations the controller process made since its warm-up ended.
    pub allocations: u64,
    /// The law's rejoin state after this answer (its own layout, at most [`LAW_STATE_LEN`]
    /// numbers), echoed back in the robot's samples (see [`RobotSample::law_state`]).
    pub law_state: [f64; LAW_STATE_LEN],
}

impl RobotCommand {
    /// `answers_tick` of a warm-up answer (never applied, never recorded).
    pub const WARMUP: u64 = u64::MAX;

    /// A command answering `tick` with force `force`.
    #[inline]
    pub fn new(answers_tick: u64, force: Vector3<f64>) -> Self {
        Self { answers_tick, force_n: force.into(), ..Default::default() }
    }

    /// `F_i` as a vector.
    #[inline]
    pub fn force(&self) -> Vector3<f64> {
        Vector3::from(self.force_n)
    }
}

/// The plant's ground truth and timing at tick `k`, for observers only (the recorder, the
/// monitor); no controller subscribes to it.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantTelemetry {
    /// Tick `k`.
    pub tick: u64,
    /// `t_k` [s].
    pub t_s: f64,
    /// Number of robots in the arrays.
    pub robots: u32,
    /// [`RobotSample`] flags of the run (`FLAG_LAST`, `FLAG_STOP`), and
    /// [`PlantTelemetry::FLAG_NO_GROUND_TRUTH`].
    pub flags: u32,
    /// Load pose `x_c(t_k)` [rad, m, m].
    pub pose: [f64; 3],
    /// Load velocity `ẋ_c(t_k)`.
    pub velocity: [f64; 3],
    /// Deadline of tick `k`, ns.
    pub deadline_ns: u64,
    /// Wake-up latency of tick `k` (actual − scheduled), ns.
    pub wake_latency_ns: i64,
    /// When the plant took the commands at tick `k`, ns.
    pub commands_taken_ns: u64,
    /// When the samples of tick `k` were published, ns.
    pub published_ns: u64,
    /// Compute time of tick `k − 1` (wake to end of its step), ns.
    pub previous_compute_ns: u64,
    /// Ticks so far that started after the next deadline had passed.
    pub overruns: u64,
    /// How far the tick grid has slipped so far (whole periods; docs/DESIGN.md, "Stalls are
    /// the machine's"), ns: deadline of tick `k` = epoch + k T + slip.
    pub slip_ns: u64,
    /// How much this tick was delayed past its grid deadline to give every controller its
    /// period after a stall or an overrun, ns (0 on an undisturbed tick).
    pub stall_delay_ns: u64,
    /// Heap allocations the plant process made since its warm-up ended.
    pub allocations: u64,
    /// Commands applied during `[t_k, t_{k+1})`, per robot.
    pub applied_n: [[f64; 3]; MAX_RT_ROBOTS],
    /// True contact forces `f_i(t_k⁻)`, per robot.
    pub true_force_n: [[f64; 3]; MAX_RT_ROBOTS],
    /// Late commands so far, per robot.
    pub late: [u32; MAX_RT_ROBOTS],
    /// The tick each robot's applied command answered (`u64::MAX`: none yet).
    pub applied_answers: [u64; MAX_RT_ROBOTS],
    /// Commands rejected so far (NaN, infinite or over the actuator limit), per robot.
    pub rejected: [u32; MAX_RT_ROBOTS],
    /// 1 while the robot is in safe mode (its watchdog fired), per robot.
    pub safe: [u8; MAX_RT_ROBOTS],
}

impl PlantTelemetry {
    /// In [`PlantTelemetry::flags`]: the plant has no ground truth (hardware, not a
    /// simulation): the load's pose and velocity and the true forces are NaN (docs/RUNTIME.md,
    /// "Your own hardware").
    pub const FLAG_NO_GROUND_TRUTH: u32 = 1 << 8;
}

impl Default for PlantTelemetry {
    fn default() -> Self {
        Self {
            tick: 0,
            t_s: 0.0,
            robots: 0,
            flags: 0,
            pose: [0.0; 3],
            velocity: [0.0; 3],
            deadline_ns: 0,
            wake_latency_ns: 0,
            commands_taken_ns: 0,
            published_ns: 0,
            previous_compute_ns: 0,
            overruns: 0,
            slip_ns: 0,
            stall_delay_ns: 0,
            allocations: 0,
            applied_n: [[0.0; 3]; MAX_RT_ROBOTS],
            true_force_n: [[0.0; 3]; MAX_RT_ROBOTS],
            late: [0; MAX_RT_ROBOTS],
            applied_answers: [u64::MAX; MAX_RT_ROBOTS],
            rejected: [0; MAX_RT_ROBOTS],
            safe: [0; MAX_RT_ROBOTS],
        }
    }
}

/// One analysed tick as the recorder relays it to monitors (`cotransport monitor`): monitors
/// subscribe to the recorder, never to the real-time processes, so attaching or detaching one
/// makes the plant and the controllers do nothing (no connection set-up, no allocation).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MonitorTick {
    /// Tick `k`.
    pub tick: u64,
    /// `t_k` [s].
    pub t_s: f64,
    /// Number of robots in the arrays.
    pub robots: u32,
    /// The run's flags at this tick ([`RobotSample::FLAG_LAST`], [`RobotSample::FLAG_STOP`]).
    pub flags: u32,
    /// Load pose `x_c(t_k)` [rad, m, m].
    pub pose: [f64; 3],
    /// The nominal desired load pose at `t_k`.
    pub desired: [f64; 3],
    /// ‖p_c − p_des‖ [m].
    pub tracking_error_m: f64,
    /// ‖f_s − f_sd‖ [N].
    pub squeeze_error_n: f64,
    /// The plant's wake-up latency at this tick [ns].
    pub wake_latency_ns: i64,
    /// How far this tick was moved past its deadline to keep the controllers' period [ns]
    /// ([`PlantTelemetry::stall_delay_ns`]).
    pub stall_delay_ns: u64,
    /// How far the tick grid has slipped so far [ns].
    pub slip_ns: u64,
    /// The plant's overruns so far.
    pub overruns: u64,
    /// The plant's heap allocations since its warm-up.
    pub plant_allocations: u64,
    /// Ticks the recorder has missed so far.
    pub recorder_missed: u64,
    /// Per robot: distance of its attachment point from its desired one [m].
    pub position_error_m: [f64; MAX_RT_ROBOTS],
    /// Per robot: magnitude of its contact force (translational part) [N].
    pub force_n: [f64; MAX_RT_ROBOTS],
    /// Per robot: angle of its contact force from its inward normal [deg] (NaN: no force).
    pub contact_angle_deg: [f64; MAX_RT_ROBOTS],
    /// Per robot: its block of the squeeze error, ‖f_s,i − f_sd,i‖ [N].
    pub squeeze_error_robot_n: [f64; MAX_RT_ROBOTS],
    /// Per robot: the round trip of this tick's sample (publish → answer sent) [ns]; −1 when
    /// it was not timed (no answer, or the run's last sample).
    pub round_trip_ns: [i64; MAX_RT_ROBOTS],
    /// Per robot: late commands so far.
    pub late: [u32; MAX_RT_ROBOTS],
    /// Per robot: rejected commands so far.
    pub rejected: [u32; MAX_RT_ROBOTS],
    /// Per robot: 1 while in safe mode.
    pub safe: [u8; MAX_RT_ROBOTS],
}

impl Default for MonitorTick {
    fn default() -> Self {
        Self {
            tick: 0,
            t_s: 0.0,
            robots: 0,
            flags: 0,
            pose: [0.0; 3],
            desired: [0.0; 3],
            tracking_error_m: 0.0,
            squeeze_error_n: 0.0,
            wake_latency_ns: 0,
            stall_delay_ns: 0,
            slip_ns: 0,
            overruns: 0,
            plant_allocations: 0,
            recorder_missed: 0,
            position_error_m: [0.0; MAX_RT_ROBOTS],
            force_n: [0.0; MAX_RT_ROBOTS],
            contact_angle_deg: [f64::NAN; MAX_RT_ROBOTS],
            squeeze_error_robot_n: [0.0; MAX_RT_ROBOTS],
            round_trip_ns: [-1; MAX_RT_ROBOTS],
            late: [0; MAX_RT_ROBOTS],
            rejected: [0; MAX_RT_ROBOTS],
            safe: [0; MAX_RT_ROBOTS],
        }
    }
}

/// A message that travels as its bytes over a byte transport (sockets, Zenoh): the bytes of
/// the `#[repr(C)]` struct, as both ends are the same binary (same layout and endianness).
///
/// # Safety
/// `#[repr(C)]`, `Copy`, no padding (every byte of a value is initialized, so a byte view of
/// it is sound) and every bit pattern a valid value (so bytes from a peer make a valid one).
pub unsafe trait Wire: Copy {
    /// The value's bytes.
    #[inline]
    fn as_bytes(&self) -> &[u8] {
        // SAFETY: `Self: Wire`, so all `size_of::<Self>()` bytes behind `self` are initialized.
        unsafe { std::slice::from_raw_parts((self as *const Self).cast::<u8>(), std::mem::size_of::<Self>()) }
    }

    /// The value whose bytes these are; `None` when the length is not the type's size (a
    /// message of another type or version).
    #[inline]
    fn from_bytes(bytes: &[u8]) -> Option<Self> {
        if bytes.len() != std::mem::size_of::<Self>() {
            return None;
        }
        let mut v = std::mem::MaybeUninit::<Self>::uninit();
        // SAFETY: copies exactly size_of::<Self>() bytes into `v`; every bit pattern is a valid
        // `Self` (`Wire`).
        unsafe {
            std::ptr::copy_nonoverlapping(bytes.as_ptr(), v.as_mut_ptr().cast::<u8>(), bytes.len());
            Some(v.assume_init())
        }
    }
}

// SAFETY: #[repr(C)], fields only u64, u32, i64, f64 and arrays of f64, laid out without
// padding: the sizes below are the sums of the fields' sizes (a new field that brings padding
// breaks the build here), and every bit pattern of those types is valid.
unsafe impl Wire for RobotSample {}
// SAFETY: as above.
unsafe impl Wire for RobotCommand {}
const _: () =
    assert!(std::mem::size_of::<RobotSample>() == 8 + 8 + 3 * 24 + 4 + 4 + 8 + 8 + 8 + 8 * LAW_STATE_LEN + 2 * 24);
const _: () = assert!(std::mem::size_of::<RobotCommand>() == 8 + 24 + 8 + 4 + 4 + 8 + 8 + 8 + 8 + 8 * LAW_STATE_LEN);
