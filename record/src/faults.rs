//! What became of the faults injected into a run (`faults` in the summary), measured from its
//! series by the launcher (docs/FAULTS.md).

use cotransport_scenario::RobotId;
use serde::{Deserialize, Serialize};

/// What happened to one injected fault (`faults` in the summary).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FaultOutcome {
    /// The fault's kind.
    pub kind: String,
    /// Its robot, for controller faults.
    pub robot: Option<RobotId>,
    /// The tick it was injected at.
    pub injected_tick: Option<u64>,
    /// The first tick the system saw it: a missing or rejected command at the plant, the
    /// recorder's or plant's death at the launcher. `null` when nothing could see it (a
    /// clock jump leaves the commands valid and on time).
    pub detected_tick: Option<u64>,
    /// The first tick its robot was in safe mode, if it got there.
    pub safe_tick: Option<u64>,
    /// The first tick from which everything was back to normal (commands applied on time, no
    /// safe mode; a restarted recorder recording), or `null`.
    pub recovered_tick: Option<u64>,
    /// Restarts of the process it hit.
    pub restarts: u32,
    /// Largest distance of the load from its desired position from the injection to 1 s after
    /// the recovery (or the end) [m]; `null` (NaN) without ground truth.
    #[serde(deserialize_with = "crate::summary::null_as_nan")]
    pub peak_tracking_error_m: f64,
    /// Largest ‖f_i − f_sd,i‖ over the robots in the same window [N].
    pub peak_force_error_n: f64,
    /// Ticks the recording lacks because of it.
    pub ticks_lost: u64,
}
