# The plant's ground truth and timing at tick k, for observers (docs/DESIGN.md, "Timing
# semantics"). Log time and header.stamp: t_k = k T. In the simulator the CLOCK_MONOTONIC stamps
# are its mock clock's (simulated time) where it sets them, 0 elsewhere.

# stamp: t_k; frame_id: "world".
std_msgs/Header header
# Tick k.
uint64 tick
# Simulated time t_k = k T [s].
float64 t_s
# Run flags: 2 last tick of the run, 4 run stopped early, 256 the plant has no ground truth
# (hardware: the pose, the velocity and the true forces are then NaN).
uint32 flags
# x_c(t_k): the load's pose (theta, x, y) [rad, m, m]; NaN without ground truth.
float64[3] pose
# The load's velocity (theta, x, y) [rad/s, m/s, m/s].
float64[3] velocity
# CLOCK_MONOTONIC deadline of tick k [ns].
uint64 deadline_ns
# Wake-up latency of tick k, actual minus scheduled [ns].
int64 wake_latency_ns
# CLOCK_MONOTONIC when the plant took the commands at tick k [ns].
uint64 commands_taken_ns
# CLOCK_MONOTONIC when the samples of tick k were published [ns].
uint64 published_ns
# Compute time of tick k - 1, wake to the end of its step [ns].
uint64 previous_compute_ns
# Ticks so far that started after the next deadline had passed.
uint64 overruns
# How far the tick grid has slipped so far, in whole periods [ns]: the deadline of tick k is
# epoch + k T + slip_ns (docs/DESIGN.md, "Stalls are the machine's").
uint64 slip_ns
# How much this tick was delayed past its grid deadline to give every controller its period
# after a stall or an overrun [ns]; 0 on an undisturbed tick.
uint64 stall_delay_ns
# Heap allocations the plant process made since its warm-up ended.
uint64 allocations
# Per-robot truth, one entry per robot of the run, in robot order.
RobotTruth[] robots
