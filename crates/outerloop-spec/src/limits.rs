//! The documented range of every numeric scenario field, checked before anything is built, and
//! the bound on the work a run may do.
//!
//! One walk over the scenario as serialised (so a field added to a spec is covered the day it is
//! added: a field missing from [`RANGES`] must still be finite and within ±[`DEFAULT_BOUND`]).
//! A value outside its range is refused with the field (with its array index), the value, the
//! range and the unit. docs/scenarios.md has the same ranges in its "range" column (test
//! `scenario_reference_documents_every_field`).

use crate::error::ScenarioError;
use crate::scenario::Scenario;

/// The range of one field, by its path without array indices (`sensor.delay_ms`).
#[derive(Debug, Clone, Copy)]
pub struct Range {
    /// Dotted path, array indices left out.
    pub path: &'static str,
    /// Smallest value.
    pub min: f64,
    /// Whether `min` itself is excluded (`> min`).
    pub min_open: bool,
    /// Largest value (`f64::INFINITY` where infinity means something, e.g. a rigid wall).
    pub max: f64,
}

const fn r(path: &'static str, min: f64, max: f64) -> Range {
    Range {
        path,
        min,
        min_open: false,
        max,
    }
}

const fn pos(path: &'static str, max: f64) -> Range {
    Range {
        path,
        min: 0.0,
        min_open: true,
        max,
    }
}

/// Bound of a field without an entry in [`RANGES`].
pub const DEFAULT_BOUND: f64 = 1e6;

/// Most control cycles one run may simulate, summed over its laws. The log streams to disk as
/// the run goes (memory holds 56 bytes per cycle and law running), so this bounds the log's
/// size (≈ 370 bytes per cycle and law with the samples: 1.5·10⁶ cycles are 0.55 GB) and the
/// time (≈ 13 s for one hour of five laws at 12 ms, 70 MB of memory): 10⁶ cycles are 3.3 h of
/// the 12 ms cycle or 1.1 h of the 4 ms cycle for one law. Run fewer laws at once
/// (`outerloop compare --laws`) or a shorter `duration_s`.
pub const MAX_CYCLES_TOTAL: f64 = 1.5e6;

/// Every numeric field's range (SI units unless the name says otherwise).
pub const RANGES: &[Range] = &[
    pos("duration_s", 86_400.0),
    r("start_joints_deg", -360.0, 360.0),
    r("plant.cycle_ms", 0.1, 1000.0),
    r("plant.dead_time_cycles", 0.0, 64.0),
    r("plant.filter_time_constant_ms", 0.0, 10_000.0),
    r("plant.loop_time_constant_ms", 0.0, 10_000.0),
    r("plant.substeps", 1.0, 64.0),
    pos("plant.speed_scale", 1000.0),
    r("plant.accel_time_s", 0.001, 100.0),
    r("plant.noise_std_rad", 0.0, 0.1),
    r("plant.joint_compliance_rad_per_nm", 0.0, 1.0),
    r("reference.xyz_m", -10.0, 10.0),
    r("reference.radius_m", 0.05, 10.0),
    r("reference.height_m", -10.0, 10.0),
    r("reference.speed_m_s", 1e-4, 10.0),
    r("reference.angle_min_deg", -360.0, 360.0),
    r("reference.angle_max_deg", -360.0, 360.0),
    r("reference.reversal_s", 0.0, 100.0),
    r("reference.tool_abc_deg", -360.0, 360.0),
    r("environment.radius_m", 0.05, 10.0),
    r("environment.z_m", -10.0, 10.0),
    r("environment.amplitude_m", 0.0, 1.0),
    r("environment.min_wavelength_m", 0.001, 1000.0),
    r("environment.max_wavelength_m", 0.001, 1000.0),
    r("environment.smoothness", 0.0, 10.0),
    r("environment.components", 1.0, 1000.0),
    pos("environment.step_m", 1.0),
    r("environment.stiffness_n_m", 0.0, f64::INFINITY),
    r("environment.wall_from_deg", -180.0, 180.0),
    r("environment.wall_to_deg", -180.0, 180.0),
    r("environment.point_m", -10.0, 10.0),
    r("environment.normal", -1000.0, 1000.0),
    r("environment.velocity_m_s", -10.0, 10.0),
    r("environment.gravity_m_s2", -100.0, 100.0),
    r("environment.amplitude_vec_m", -10.0, 10.0),
    r("environment.period_s", 0.001, 10_000.0),
    r("environment.phase_deg", -3600.0, 3600.0),
    r("environment.period_drift_s_per_s", -10.0, 10.0),
    r("environment.speed_changes", -86_400.0, 86_400.0),
    r("environment.sway_m", -1.0, 1.0),
    r("environment.sway_period_s", 0.001, 10_000.0),
    r("sensor.period_ms", 0.1, 60_000.0),
    r("sensor.phase_ms", 0.0, 86_400_000.0),
    r("sensor.delay_ms", 0.0, 60_000.0),
    r("sensor.jitter_ms", 0.0, 60_000.0),
    r("sensor.loss_probability", 0.0, 1.0),
    r("sensor.stamp_error_ms", -10_000.0, 10_000.0),
    r("sensor.mount_xyz_m", -10.0, 10.0),
    r("sensor.mount_abc_deg", -360.0, 360.0),
    r("sensor.scale", 0.001, 1000.0),
    r("sensor.noise_std", 0.0, 10_000.0),
    pos("sensor.fov_half_width_m", 10.0),
    r("sensor.lookahead_m", -10.0, 10.0),
    r("sensor.standoff_m", -10.0, 10.0),
    r("sensor.tip_m", -10.0, 10.0),
    r("sensor.compliance_m_per_n", 0.0, 1.0),
    r("sensor.compliance_rad_per_nm", 0.0, 10.0),
    r("task.sensor", 0.0, 64.0),
    r("task.desired", -1e6, 1e6),
    r("task.desired_profile", -1e6, 1e6),
    r("task.switch.to_sensor", 0.0, 64.0),
    r("task.switch.at_s", 0.0, 86_400.0),
    r("task.switch.to_desired", -1e6, 1e6),
    r("metrics.startup_s", 0.0, 86_400.0),
    pos("metrics.divergence_m", 1000.0),
    r("metrics.probe_m", 0.0, 1.0),
    r("metrics.probe_decay", 0.0, 1.0),
    r("law.kp", 0.0, 100.0),
    r("law.kd", 0.0, 100.0),
    pos("law.kappa", 100.0),
    r("law.time_offset_ms", -10_000.0, 10_000.0),
    r("law.k_delta", 0.0, 1000.0),
    r("law.observer_dead_time_cycles", 0.0, 64.0),
    r("law.observer_time_constant_ms", 0.0, 10_000.0),
    r("law.n_d", 0.0, 500.0),
    r("law.n_p", 1.0, 16.0),
    r("law.latency_cycles", 0.0, 1000.0),
    r("law.fit_duration_s", 1.0, 3600.0),
    r("law.ridge", 0.0, 1000.0),
    pos("law.map_bin_m", 1.0),
    r("law.map_command_limit", 2.0, 1e6),
    pos("law.forgetting", 1.0),
    pos("law.period_s", 10_000.0),
    r("law.gravity_m_s2", -100.0, 100.0),
    pos("law.smoothing_max_speed_m_s", 100.0),
    pos("law.smoothing_max_accel_m_s2", 10_000.0),
    r("law.identify_duration_s", 1.0, 3600.0),
    r("law.identify_max_n_d", 1.0, 50.0),
    r("law.fuse", 0.0, 64.0),
    r("law.fuse_desired", -1e6, 1e6),
    r("law.fusion_aging_m_per_s", 0.0, 100.0),
    r("law.sensor", 0.0, 64.0),
    r("law.switch_ramp_s", 0.0, 3600.0),
    r("law.impedance_n_per_m", 0.0, 1e9),
];

/// The range of `path` (array indices left out), if listed.
pub fn range_of(path: &str) -> Option<&'static Range> {
    RANGES.iter().find(|r| r.path == path)
}

impl Range {
    /// The range as written in the docs and errors, e.g. `0.1 … 1000` or `> 0 … 10`.
    pub fn describe(&self) -> String {
        let max = if self.max.is_infinite() {
            "inf".to_owned()
        } else {
            self.max.to_string()
        };
        if self.min_open {
            format!("> {} … {max}", self.min)
        } else {
            format!("{} … {max}", self.min)
        }
    }

    fn admits(&self, v: f64) -> bool {
        let above = if self.min_open {
            v > self.min
        } else {
            v >= self.min
        };
        !v.is_nan() && above && v <= self.max && (v.is_finite() || self.max.is_infinite())
    }
}

/// Checks one value against the range of the field at `path` (a command-line flag that
/// stands for a scenario field); the error is the range, e.g. `must be in 0 … 100`.
pub fn check_value(path: &str, v: f64) -> Result<(), String> {
    match range_of(path) {
        Some(r) if r.admits(v) => Ok(()),
        Some(r) => Err(format!("must be in {}", r.describe())),
        None if v.is_finite() && v.abs() <= DEFAULT_BOUND => Ok(()),
        None => Err(format!("must be finite and within ±{DEFAULT_BOUND:e}")),
    }
}

/// The number of control cycles of one law's run of `s`.
pub fn cycles(s: &Scenario) -> f64 {
    s.duration_s / (s.plant.cycle_ms * 1e-3)
}

/// Checks every numeric field of `s` against its range; the error names the field as written
/// (`sensor[1].delay_ms`, `law[0].kp[2]`), the value and the range.
pub fn check(s: &Scenario, file: &str) -> Result<(), ScenarioError> {
    let v = toml::Value::try_from(s).map_err(|e| ScenarioError {
        file: file.to_owned(),
        field: "(scenario)".into(),
        value: String::new(),
        reason: format!("cannot be checked: {e}"),
    })?;
    walk(&v, &mut String::new(), &mut String::new(), file)
}

fn walk(
    v: &toml::Value,
    shown: &mut String,
    key: &mut String,
    file: &str,
) -> Result<(), ScenarioError> {
    let number = match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    };
    if let Some(x) = number {
        // Seeds are any integer.
        if key.ends_with("seed") {
            return Ok(());
        }
        let (ok, range) = match range_of(key) {
            Some(r) => (r.admits(x), r.describe()),
            None => (
                x.is_finite() && x.abs() <= DEFAULT_BOUND,
                format!("-{DEFAULT_BOUND:e} … {DEFAULT_BOUND:e}"),
            ),
        };
        if !ok {
            return Err(ScenarioError {
                file: file.to_owned(),
                field: shown.clone(),
                value: x.to_string(),
                reason: format!("out of range: must be {range}"),
            });
        }
        return Ok(());
    }
    match v {
        toml::Value::Table(t) => {
            for (k, x) in t {
                let (s0, k0) = (shown.len(), key.len());
                if !shown.is_empty() {
                    shown.push('.');
                    key.push('.');
                }
                shown.push_str(k);
                key.push_str(k);
                walk(x, shown, key, file)?;
                shown.truncate(s0);
                key.truncate(k0);
            }
        }
        toml::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                let s0 = shown.len();
                shown.push_str(&format!("[{i}]"));
                walk(x, shown, key, file)?;
                shown.truncate(s0);
            }
        }
        _ => {}
    }
    Ok(())
}

/// Refuses a run of `laws` laws over `s` above [`MAX_CYCLES_TOTAL`] cycles.
pub fn check_work(s: &Scenario, laws: usize, file: &str) -> Result<(), ScenarioError> {
    let cycles = cycles(s);
    let total = cycles * laws.max(1) as f64;
    if total > MAX_CYCLES_TOTAL {
        return Err(ScenarioError {
            file: file.to_owned(),
            field: "duration_s".into(),
            value: s.duration_s.to_string(),
            reason: format!(
                "{cycles:.0} cycles × {laws} laws = {total:.2e} cycles, above the bound of {MAX_CYCLES_TOTAL:.1e} (the logs are held in memory until written, ≈ 0.6 kB per cycle and law): run fewer laws at once (`outerloop compare --laws`) or a shorter duration_s"
            ),
        });
    }
    Ok(())
}
