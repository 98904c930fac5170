//! Calibration of the sensor gain κ̂ and time offset Δt̂ (eq. 13) from a recorded run over a
//! *static* object.
//!
//! Method: for a static object the coordinate `o = u·x_s(t_c + Δt) − κ̂·s` (eq. 18) must be the
//! same for every sample. For a trial offset `Δt` the gain enters linearly, so
//! `u·x_s(t_c + Δt) = o + κ̂·s` is a straight-line fit of the sensor position against the
//! reading: the slope is κ̂ and the residual measures how inconsistent that offset is. A wrong
//! offset leaves a residual shaped like the sensor's velocity, a wrong gain one shaped like its
//! displacement, so with motion along the measured direction both are identifiable. The offset
//! is found by a grid search followed by golden-section refinement of the residual.
//!
//! The run must move the sensor along the measured direction (e.g. a slow oscillation) relative
//! to the object.

use crate::control::SensorSample;
use crate::error::{Error, Result};
use crate::history::PoseHistory;
use crate::kinematics::{Joints, Robot};
use crate::sensing::SensorModel;

/// Result of [`calibrate_gain_and_offset`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// Gain to configure as `SensorModel::kappa` (readings are multiplied by it).
    pub kappa: f64,
    /// Offset to configure as `SensorModel::time_offset_ns` (true instant − stamp), ns.
    pub time_offset_ns: i64,
    /// RMS residual of the object coordinate at the optimum, m.
    pub residual_m: f64,
    /// Samples used.
    pub samples: usize,
}

/// Fits κ̂ and Δt̂ (searched within `±max_offset_ns`) for the first measured component of
/// `model` from logged cycles `(t, q_actual)` and the samples of the sensor.
pub fn calibrate_gain_and_offset(
    robot: &Robot,
    model: &SensorModel,
    cycles: &[(i64, Joints)],
    samples: &[SensorSample],
    max_offset_ns: i64,
) -> Result<Calibration> {
    let c = model
        .measured
        .iter()
        .position(|&m| m)
        .ok_or(Error::InvalidValue {
            field: "measured",
            value: 0.0,
            reason: "the sensor model measures no component",
        })?;
    let mut history = PoseHistory::new(cycles.len().max(2));
    for (t, q) in cycles {
        let _ = history.push(*t, robot.forward(q));
    }
    // Readings at unit gain.
    let unit = SensorModel {
        kappa: 1.0,
        ..*model
    };
    let data: Vec<(i64, f64)> = samples
        .iter()
        .filter(|s| s.sensor == model.sensor)
        .filter_map(|s| unit.reading_m(&s.reading).map(|r| (s.capture_ns, r[c])))
        .collect();
    if data.len() < 10 {
        return Err(Error::InvalidValue {
            field: "samples",
            value: data.len() as f64,
            reason: "need at least 10 detections",
        });
    }
    let fit = |offset: i64| -> Option<(f64, f64, usize)> {
        let (mut n, mut sx, mut sy, mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for &(t, s) in &data {
            let Ok(x) = history.at(t + offset) else {
                continue;
            };
            let xs = model.sensor_pose(&x);
            let u = xs.rotation * nalgebra::Vector3::ith(c, 1.0);
            let p = u.dot(&xs.translation.vector);
            n += 1.0;
            sx += s;
            sy += p;
            sxx += s * s;
            sxy += s * p;
            syy += p * p;
        }
        if n < 10.0 {
            return None;
        }
        let vx = sxx - sx * sx / n;
        if vx <= 0.0 {
            return None;
        }
        let slope = (sxy - sx * sy / n) / vx;
        let vy = syy - sy * sy / n;
        let res = ((vy - slope * slope * vx).max(0.0) / n).sqrt();
        Some((slope, res, n as usize))
    };
    // Coarse grid, then golden section on the best bracket.
    let steps = 100;
    let step = (2 * max_offset_ns / steps).max(1);
    let mut best: Option<(i64, f64)> = None;
    let mut t = -max_offset_ns;
    while t <= max_offset_ns {
        if let Some((_, r, _)) = fit(t)
            && best.is_none_or(|b| r < b.1)
        {
            best = Some((t, r));
        }
        t += step;
    }
    let (t0, _) = best.ok_or(Error::InvalidValue {
        field: "samples",
        value: 0.0,
        reason: "no offset within range leaves enough samples inside the log (or the sensor did not move)",
    })?;
    let eval = |x: f64| fit(x.round() as i64).map_or(f64::INFINITY, |f| f.1);
    let offset = crate::numeric::golden_min(eval, (t0 - step) as f64, (t0 + step) as f64, 1_000.0)
        .round() as i64;
    let (slope, residual, n) = fit(offset).ok_or(Error::InvalidValue {
        field: "samples",
        value: offset as f64,
        reason: "refined offset leaves too few samples",
    })?;
    Ok(Calibration {
        kappa: slope,
        time_offset_ns: offset,
        residual_m: residual,
        samples: n,
    })
}
