//! Serde for the crates' parameter types that a validated [`crate::scenario::Scenario`] holds,
//! so that a run's configuration (`cotransport_run::config::RunConfig`) carries the resolved scenario
//! itself and a child process reads it back without parsing or validating anything again.
//!
//! The crates keep no serde of their own for these plain parameter structs; the mirrors here
//! (serde's "remote" definitions) must list every field, so a field added in a crate is a
//! compile error here, not a value silently lost between processes.

use cotransport_controllers::{GainAdaptation, MotionGains, SetpointFrame, Trajectory};
use cotransport_core::LocalClock;
use cotransport_kinematics::Planar;
use cotransport_plant::{ForceSensorConfig, LoadParams, RobotBody, SafeMode, SafetyConfig};
use nalgebra::Vector2;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A [`Planar`] `(θ, x, y)` as `[θ, x, y]`.
pub mod planar {
    use super::*;

    /// Writes `[θ, x, y]`.
    pub fn serialize<S: Serializer>(v: &Planar, s: S) -> Result<S::Ok, S::Error> {
        [v[0], v[1], v[2]].serialize(s)
    }

    /// Reads `[θ, x, y]`.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Planar, D::Error> {
        let a = <[f64; 3]>::deserialize(d)?;
        Ok(Planar::new(a[0], a[1], a[2]))
    }
}

/// A 2-vector as `[x, y]`.
pub mod vector2 {
    use super::*;

    /// Writes `[x, y]`.
    pub fn serialize<S: Serializer>(v: &Vector2<f64>, s: S) -> Result<S::Ok, S::Error> {
        [v.x, v.y].serialize(s)
    }

    /// Reads `[x, y]`.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vector2<f64>, D::Error> {
        let a = <[f64; 2]>::deserialize(d)?;
        Ok(Vector2::new(a[0], a[1]))
    }
}

/// [`LoadParams`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "LoadParams")]
pub struct LoadParamsDef {
    mass_kg: f64,
    inertia_kg_m2: f64,
    damping_rot_nms: f64,
    damping_lin_nspm: f64,
}

/// [`RobotBody`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "RobotBody")]
pub struct RobotBodyDef {
    #[serde(with = "vector2")]
    attach_m: Vector2<f64>,
    mass_kg: f64,
    inertia_kg_m2: f64,
}

/// [`MotionGains`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "MotionGains")]
pub struct MotionGainsDef {
    #[serde(with = "planar")]
    kp: Planar,
    #[serde(with = "planar")]
    kd: Planar,
}

/// [`LocalClock`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "LocalClock")]
pub struct LocalClockDef {
    offset_s: f64,
    drift: f64,
}

/// [`GainAdaptation`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "GainAdaptation")]
pub struct GainAdaptationDef {
    alpha_per_s: f64,
    beta: f64,
}

/// An optional [`GainAdaptation`].
pub mod adaptation {
    use super::*;

    #[derive(Serialize, Deserialize)]
    struct W(#[serde(with = "GainAdaptationDef")] GainAdaptation);

    /// Writes it, or `null`.
    pub fn serialize<S: Serializer>(v: &Option<GainAdaptation>, s: S) -> Result<S::Ok, S::Error> {
        v.map(W).serialize(s)
    }

    /// Reads it, or `null`.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<GainAdaptation>, D::Error> {
        Ok(Option::<W>::deserialize(d)?.map(|w| w.0))
    }
}

/// [`SetpointFrame`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "SetpointFrame", rename_all = "lowercase")]
pub enum SetpointFrameDef {
    /// The wrist frame.
    Contact,
    /// The world frame.
    World,
}

/// [`Trajectory`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "Trajectory", tag = "kind", rename_all = "lowercase")]
pub enum TrajectoryDef {
    /// Hold a pose.
    Hold {
        /// The pose.
        #[serde(with = "planar")]
        pose: Planar,
    },
    /// A trapezoid.
    Trapezoid {
        /// Start pose.
        #[serde(with = "planar")]
        start: Planar,
        /// Target pose.
        #[serde(with = "planar")]
        target: Planar,
        /// Start time [s].
        start_s: f64,
        /// Length [s].
        duration_s: f64,
        /// Acceleration time [s].
        accel_s: f64,
    },
    /// A circle.
    Circle {
        /// Centre [m].
        #[serde(with = "vector2")]
        centre_m: Vector2<f64>,
        /// Radius [m].
        radius_m: f64,
        /// Lap time [s].
        period_s: f64,
        /// Start time [s].
        start_s: f64,
        /// Start angle [rad].
        start_angle_rad: f64,
        /// Orientation [rad].
        theta_rad: f64,
        /// ±1.
        direction: f64,
    },
}

/// [`ForceSensorConfig`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "ForceSensorConfig")]
pub struct ForceSensorConfigDef {
    noise_std_n: f64,
    bias_n: [f64; 3],
    delay_ticks: usize,
    seed: u64,
}

/// [`SafetyConfig`].
#[derive(Serialize, Deserialize)]
#[serde(remote = "SafetyConfig")]
pub struct SafetyConfigDef {
    watchdog_ticks: u32,
    mode: SafeMode,
    max_force_n: f64,
    max_torque_nm: f64,
    hold_kp: f64,
    hold_kd: f64,
    damping_nspm: f64,
    /// Absent in a run.json written before `comply` existed: its default.
    #[serde(default = "default_comply_max_speed_mps")]
    comply_max_speed_mps: f64,
    /// Absent in a run.json written before it existed: 0, as those runs' drives did (a replay
    /// repeats them exactly).
    #[serde(default)]
    comply_inertia_fraction: f64,
}

/// [`SafetyConfig::comply_max_speed_mps`]'s default.
fn default_comply_max_speed_mps() -> f64 {
    SafetyConfig::default().comply_max_speed_mps
}
