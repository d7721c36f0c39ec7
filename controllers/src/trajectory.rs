//! Desired load trajectories `x_c,des(t)` and a robot's own desired position
//! `x_des,i(t) = φ_i(x_c,des(t))` (kinematically consistent, paper §III-A).

use cotransport_kinematics::{attachment_pose, Planar};
use nalgebra::{Vector2, Vector3};
use std::f64::consts::PI;
use thiserror::Error;

/// A desired load trajectory, evaluated at a robot's local time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Trajectory {
    /// Stay at `pose`.
    Hold {
        /// The pose to hold, `(θ, x, y)`.
        pose: Planar,
    },
    /// A straight line in `(θ, x, y)` from `start` to `target` with a trapezoidal velocity
    /// profile (paper Figs. 4–6): rest until `start_s`, accelerate for `accel_s`, cruise,
    /// decelerate for `accel_s`, arrive at `start_s + duration_s`, then hold.
    Trapezoid {
        /// Pose at rest before the motion.
        start: Planar,
        /// Pose at rest after the motion.
        target: Planar,
        /// Time the motion starts [s].
        start_s: f64,
        /// Length of the motion [s].
        duration_s: f64,
        /// Acceleration (= deceleration) time [s], at most half the duration.
        accel_s: f64,
    },
    /// A circle of the load's position at constant orientation (paper Figs. 7–9): rest at the
    /// start point until `start_s`, then constant angular rate (the velocity steps there).
    Circle {
        /// Centre of the circle [m].
        centre_m: Vector2<f64>,
        /// Radius [m].
        radius_m: f64,
        /// Time of one lap [s].
        period_s: f64,
        /// Time the motion starts [s].
        start_s: f64,
        /// Angle of the start point seen from the centre [rad].
        start_angle_rad: f64,
        /// The load's constant orientation [rad].
        theta_rad: f64,
        /// `+1` counter-clockwise, `−1` clockwise.
        direction: f64,
    },
}

/// Why a trajectory is not usable.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum TrajectoryError {
    /// A duration is not positive or the acceleration phases do not fit.
    #[error("trapezoid needs duration_s > 0 and 0 < accel_s <= duration_s / 2 (got duration_s = {duration_s}, accel_s = {accel_s})")]
    Trapezoid {
        /// Duration given.
        duration_s: f64,
        /// Acceleration time given.
        accel_s: f64,
    },
    /// Radius or period not positive.
    #[error("circle needs radius_m > 0 and period_s > 0 (got radius_m = {radius_m}, period_s = {period_s})")]
    Circle {
        /// Radius given.
        radius_m: f64,
        /// Period given.
        period_s: f64,
    },
    /// A time or pose is NaN or infinite.
    #[error("trajectory parameters must be finite")]
    NotFinite,
}

/// The trapezoidal velocity profile: the fraction `s ∈ [0, 1]` of the way done at time `tau`
/// after the start.
fn trapezoid_fraction(tau: f64, duration: f64, accel: f64) -> f64 {
    if tau <= 0.0 {
        return 0.0;
    }
    if tau >= duration {
        return 1.0;
    }
    let v_max = 1.0 / (duration - accel);
    let a = v_max / accel;
    if tau < accel {
        0.5 * a * tau * tau
    } else if tau <= duration - accel {
        0.5 * a * accel * accel + v_max * (tau - accel)
    } else {
        let rest = duration - tau;
        1.0 - 0.5 * a * rest * rest
    }
}

impl Trajectory {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), TrajectoryError> {
        match *self {
            Trajectory::Hold { pose } => {
                if pose.iter().all(|v| v.is_finite()) {
                    Ok(())
                } else {
                    Err(TrajectoryError::NotFinite)
                }
            }
            Trajectory::Trapezoid { start, target, start_s, duration_s, accel_s } => {
                if !(start.iter().chain(target.iter()).all(|v| v.is_finite()) && start_s.is_finite()) {
                    return Err(TrajectoryError::NotFinite);
                }
                if !(duration_s > 0.0 && accel_s > 0.0 && accel_s <= duration_s / 2.0 && duration_s.is_finite()) {
                    return Err(TrajectoryError::Trapezoid { duration_s, accel_s });
                }
                Ok(())
            }
            Trajectory::Circle { centre_m, radius_m, period_s, start_s, start_angle_rad, theta_rad, .. } => {
                if ![centre_m.x, centre_m.y, start_s, start_angle_rad, theta_rad].iter().all(|v| v.is_finite()) {
                    return Err(TrajectoryError::NotFinite);
                }
                if !(radius_m > 0.0 && period_s > 0.0 && radius_m.is_finite() && period_s.is_finite()) {
                    return Err(TrajectoryError::Circle { radius_m, period_s });
                }
                Ok(())
            }
        }
    }

    /// The desired load pose `x_c,des(t)`.
    pub fn pose(&self, t_s: f64) -> Planar {
        match *self {
            Trajectory::Hold { pose } => pose,
            Trajectory::Trapezoid { start, target, start_s, duration_s, accel_s } => {
                start + (target - start) * trapezoid_fraction(t_s - start_s, duration_s, accel_s)
            }
            Trajectory::Circle { centre_m, radius_m, period_s, start_s, start_angle_rad, theta_rad, direction } => {
                let tau = (t_s - start_s).max(0.0);
                let a = start_angle_rad + direction * 2.0 * PI * tau / period_s;
                Vector3::new(theta_rad, centre_m.x + radius_m * a.cos(), centre_m.y + radius_m * a.sin())
            }
        }
    }

    /// Distance of a load position from the trajectory's geometric path, whatever the timing
    /// [m]: from the held point, the straight segment, or the circle. It separates a lag along
    /// the path from a deviation off it (the asynchronous start's signature, Fig. 10).
    pub fn path_distance(&self, p: &Vector2<f64>) -> f64 {
        match *self {
            Trajectory::Hold { pose } => (p - Vector2::new(pose[1], pose[2])).norm(),
            Trajectory::Trapezoid { start, target, .. } => {
                let a = Vector2::new(start[1], start[2]);
                let d = Vector2::new(target[1], target[2]) - a;
                let len2 = d.norm_squared();
                let u = if len2 > 0.0 { ((p - a).dot(&d) / len2).clamp(0.0, 1.0) } else { 0.0 };
                (p - (a + d * u)).norm()
            }
            Trajectory::Circle { centre_m, radius_m, .. } => ((p - centre_m).norm() - radius_m).abs(),
        }
    }

    /// The time after which the desired pose no longer changes (`∞` for the circle).
    pub fn settle_time_s(&self) -> f64 {
        match *self {
            Trajectory::Hold { .. } => 0.0,
            Trajectory::Trapezoid { start_s, duration_s, .. } => start_s + duration_s,
            Trajectory::Circle { .. } => f64::INFINITY,
        }
    }
}

/// One robot's own desired position: the load trajectory seen through its own attachment,
/// `x_des,i(t) = φ_i(x_c,des(t))`. Each robot knows only its own `r_i`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RobotTrajectory {
    /// The desired load trajectory.
    pub load: Trajectory,
    /// This robot's attachment `r_i` (load frame, robot → centre) [m].
    pub attach_m: Vector2<f64>,
    /// An offset added to the desired position (a deliberately infeasible set point for
    /// squeeze identification, Proposition 2); zero normally.
    pub offset: Planar,
}

impl RobotTrajectory {
    /// The robot's desired pose `x_des,i(t)`.
    #[inline]
    pub fn desired(&self, t_s: f64) -> Planar {
        attachment_pose(&self.load.pose(t_s), &self.attach_m) + self.offset
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trapezoid_is_continuous_and_reaches_target() {
        let tr = Trajectory::Trapezoid {
            start: Vector3::zeros(),
            target: Vector3::new(0.0, 0.3, 0.1),
            start_s: 1.0,
            duration_s: 2.0,
            accel_s: 0.5,
        };
        tr.validate().unwrap();
        assert_eq!(tr.pose(0.5), Vector3::zeros());
        assert!((tr.pose(3.0) - Vector3::new(0.0, 0.3, 0.1)).norm() < 1e-15);
        assert!((tr.pose(2.0) - Vector3::new(0.0, 0.15, 0.05)).norm() < 1e-12, "symmetric midpoint");
        // Off the segment by 0.01 m perpendicular to (3, 1)/√10, and beyond its end.
        let n = Vector2::new(-1.0, 3.0) / 10f64.sqrt();
        assert!((tr.path_distance(&(Vector2::new(0.15, 0.05) + n * 0.01)) - 0.01).abs() < 1e-15);
        assert!((tr.path_distance(&Vector2::new(0.4, 0.1)) - 0.1).abs() < 1e-15);
        let mut last: Planar = tr.pose(0.0);
        let dt = 1e-4;
        let mut vmax: f64 = 0.0;
        for k in 1..40_000 {
            let p: Planar = tr.pose(k as f64 * dt);
            let v: f64 = (p - last).norm() / dt;
            assert!((p - last).norm() < 1e-4, "continuous at {}", k as f64 * dt);
            vmax = vmax.max(v);
            last = p;
        }
        // Cruise speed: distance / (duration − accel).
        let expect: f64 = Vector3::new(0.0, 0.3, 0.1).norm() / 1.5;
        assert!((vmax - expect).abs() < 1e-3, "{vmax} vs {expect}");
        assert!(Trajectory::Trapezoid {
            start: Vector3::zeros(),
            target: Vector3::zeros(),
            start_s: 0.0,
            duration_s: 1.0,
            accel_s: 0.6
        }
        .validate()
        .is_err());
    }

    #[test]
    fn circle_passes_the_start_and_turns_counter_clockwise() {
        let c = Trajectory::Circle {
            centre_m: Vector2::new(0.0, 0.1),
            radius_m: 0.1,
            period_s: 4.0,
            start_s: 1.0,
            start_angle_rad: -PI / 2.0,
            theta_rad: 0.0,
            direction: 1.0,
        };
        assert!(c.pose(0.0).norm() < 1e-15);
        assert!(c.pose(5.0).norm() < 1e-15);
        assert!((c.pose(2.0) - Vector3::new(0.0, 0.1, 0.1)).norm() < 1e-15, "a quarter lap: rightmost point");
        assert!(c.path_distance(&Vector2::new(0.0, 0.25)) - 0.05 < 1e-15);
        assert!(c.path_distance(&Vector2::new(0.1, 0.1)) < 1e-15);
    }
}
