//! `[limits]`: the safety limits of the command stream in the units of the pendant (degrees,
//! millimetres), shared by the drive config (the limits `drive` enforces) and the scenario (the
//! same limiter in the simulated loop, so a design sees the shaping a robot run will have).

use outerloop::kinematics::{DOF, Robot};
use outerloop::safety::SafetyLimits;
use serde::{Deserialize, Serialize};

use crate::error::ScenarioError;

/// `[limits]`: degrees and millimetres, as on the pendant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsSpec {
    /// Largest command step per cycle, deg, per joint.
    #[serde(deserialize_with = "crate::exact::array")]
    pub max_step_deg: [f64; DOF],
    /// Largest correction from the start pose, deg, per joint.
    #[serde(deserialize_with = "crate::exact::array")]
    pub max_total_deg: [f64; DOF],
    /// Fraction of the robot model's joint speeds allowed.
    pub speed_fraction: f64,
    /// Time to reach the allowed speed at the acceleration limit, s.
    pub accel_time_s: f64,
    /// Workspace box of the flange, lower corner, mm.
    #[serde(deserialize_with = "crate::exact::array")]
    pub workspace_min_mm: [f64; 3],
    /// Upper corner, mm.
    #[serde(deserialize_with = "crate::exact::array")]
    pub workspace_max_mm: [f64; 3],
}

impl LimitsSpec {
    /// The limits in SI units for `robot` (its joint speeds scaled by `speed_fraction`); errors
    /// name `file` and the field under `section` (`limits`).
    pub fn to_limits(
        &self,
        robot: &Robot,
        file: &str,
        section: &str,
    ) -> Result<SafetyLimits, ScenarioError> {
        let err = |field: &str, value: String, reason: &str| ScenarioError {
            file: file.to_owned(),
            field: format!("{section}.{field}"),
            value,
            reason: reason.to_owned(),
        };
        if !(self.speed_fraction > 0.0 && self.speed_fraction <= 1.0) {
            return Err(err(
                "speed_fraction",
                self.speed_fraction.to_string(),
                "must be in (0, 1]",
            ));
        }
        if !(self.accel_time_s > 0.0 && self.accel_time_s <= 60.0) {
            return Err(err(
                "accel_time_s",
                self.accel_time_s.to_string(),
                "must be in (0, 60] s",
            ));
        }
        for (field, v) in [
            ("max_step_deg", &self.max_step_deg),
            ("max_total_deg", &self.max_total_deg),
        ] {
            if let Some((j, x)) = v
                .iter()
                .enumerate()
                .find(|(_, x)| !(x.is_finite() && **x > 0.0 && **x <= 360.0))
            {
                return Err(err(
                    &format!("{field}[{j}]"),
                    x.to_string(),
                    "every joint's limit must be in (0, 360] deg",
                ));
            }
        }
        for (field, v) in [
            ("workspace_min_mm", &self.workspace_min_mm),
            ("workspace_max_mm", &self.workspace_max_mm),
        ] {
            if let Some((i, x)) = v
                .iter()
                .enumerate()
                .find(|(_, x)| !(x.is_finite() && x.abs() <= 1e6))
            {
                return Err(err(
                    &format!("{field}[{i}]"),
                    x.to_string(),
                    "must be finite, within ±1e6 mm",
                ));
            }
        }
        if let Some(i) = (0..3).find(|&i| self.workspace_min_mm[i] >= self.workspace_max_mm[i]) {
            return Err(err(
                &format!("workspace_min_mm[{i}]"),
                self.workspace_min_mm[i].to_string(),
                &format!(
                    "must lie below workspace_max_mm[{i}] = {}",
                    self.workspace_max_mm[i]
                ),
            ));
        }
        if let Some(j) = robot.unknown_speed_joint() {
            return Err(err(
                "speed_fraction",
                self.speed_fraction.to_string(),
                &format!(
                    "the robot's joint {} has no speed limit to take a fraction of (a URDF continuous joint without <limit velocity=…>)",
                    j + 1
                ),
            ));
        }
        let max_speed = robot.max_speed.map(|v| v * self.speed_fraction);
        let limits = SafetyLimits {
            max_step: self.max_step_deg.map(f64::to_radians),
            max_total: self.max_total_deg.map(f64::to_radians),
            max_speed,
            max_accel: max_speed.map(|v| v / self.accel_time_s),
            workspace_min: self.workspace_min_mm.map(|v| v * 1e-3),
            workspace_max: self.workspace_max_mm.map(|v| v * 1e-3),
        };
        limits.validate().map_err(|e| ScenarioError {
            file: file.to_owned(),
            field: section.to_owned(),
            value: "…".into(),
            reason: e.to_string(),
        })?;
        Ok(limits)
    }
}
