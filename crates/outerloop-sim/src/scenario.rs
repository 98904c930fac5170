//! Scenarios built into simulations: the cell resolved by
//! [`outerloop_spec::scenario::Scenario::resolve`], with the environment built here (contours
//! generated from their seed or read from CSV, blocks, moving objects).

use std::path::Path;

use nalgebra::{Unit, Vector3};

use crate::env::{
    Contour, ContourParams, Cornered, Environment, MAX_SPEED_CHANGES, Motion, WallSide,
};
use crate::laws::ScenarioReference;
use crate::rng::{SimRng, stream};
use crate::runner::Simulation;

pub use outerloop_spec::scenario::*;

/// Everything built from a scenario: the simulation and the reference trajectory.
#[derive(Debug, Clone)]
pub struct Built {
    /// The simulation.
    pub sim: Simulation,
    /// The reference trajectory `x_r(t)`.
    pub reference: ScenarioReference,
}

/// A scenario made into a simulation.
pub trait ScenarioExt {
    /// Validates every field and builds the simulation. `file` names the source in errors and
    /// its folder resolves relative paths.
    fn build(&self, file: &str) -> Result<Built, ScenarioError>;
}

impl ScenarioExt for Scenario {
    fn build(&self, file: &str) -> Result<Built, ScenarioError> {
        let (r, env) = self.resolve(file, |c| build_environment(self, c, file))?;
        let limits = match &self.limits {
            Some(l) => Some(l.to_limits(&r.cell.robot, file, "limits")?),
            None => None,
        };
        let mut sim = Simulation::from_cell(r.cell, env, r.duration_ns, r.metrics);
        sim.limits = limits;
        Ok(Built {
            sim,
            reference: r.reference,
        })
    }
}

fn build_environment(
    s: &Scenario,
    c: &Check<'_>,
    file: &str,
) -> Result<Environment, ScenarioError> {
    let e = &s.environment;
    let v3 = |field: &str, v: [f64; 3]| -> Result<Vector3<f64>, ScenarioError> {
        c.finite(&format!("environment.{field}"), &v)?;
        Ok(Vector3::from(v))
    };
    let stiffness = || e.stiffness(c);
    match e.kind.as_str() {
        "contour" => contour_environment(s, c, file),
        "block" => {
            let n = v3("normal", e.normal)?;
            if n.norm() < 1e-9 {
                return Err(c.err(
                    "environment.normal",
                    format!("{:?}", e.normal),
                    "must be a non-zero vector",
                ));
            }
            Ok(Environment::Block {
                point: v3("point_m", e.point_m)?,
                normal: Unit::new_normalize(n),
                stiffness_n_m: stiffness()?,
            })
        }
        "conveyor" => conveyor(e, c),
        "parabola" => Ok(Environment::Moving(Motion::Parabola {
            p0: v3("point_m", e.point_m)?,
            v0: v3("velocity_m_s", e.velocity_m_s)?,
            gravity: v3("gravity_m_s2", e.gravity_m_s2)?,
        })),
        "oscillation" => Ok(Environment::Moving(Motion::Oscillation {
            centre: v3("point_m", e.point_m)?,
            amplitude: v3("amplitude_vec_m", e.amplitude_vec_m)?,
            period_s: c.positive("environment.period_s", e.period_s)?,
            phase_rad: {
                c.finite("environment.phase_deg", &[e.phase_deg])?;
                e.phase_deg.to_radians()
            },
            period_drift: {
                let r = e.period_drift_s_per_s;
                // The period must stay positive over the run.
                let end = e.period_s + r * s.duration_s;
                if !(r.is_finite() && end > 0.0) {
                    return Err(c.err(
                        "environment.period_drift_s_per_s",
                        r,
                        "must be finite and keep the period positive over the run",
                    ));
                }
                r
            },
        })),
        other => Err(c.err(
            "environment.kind",
            format!("\"{other}\""),
            "use contour, block, conveyor, parabola or oscillation",
        )),
    }
}

/// `environment.kind = "contour"`: a contour from a CSV file or generated (harmonics, corners,
/// steps, a line), with an optional wall along it.
fn contour_environment(
    s: &Scenario,
    c: &Check<'_>,
    file: &str,
) -> Result<Environment, ScenarioError> {
    let e = &s.environment;
    let stiffness = || e.stiffness(c);
    let contour = match &e.csv {
        Some(path) => {
            c.finite("environment.z_m", &[e.z_m])?;
            load_contour_csv(c, file, path, e.z_m)?
        }
        None => {
            let radius_m = c.positive("environment.radius_m", e.radius_m)?;
            let min_w = c.positive("environment.min_wavelength_m", e.min_wavelength_m)?;
            let max_w = c.positive("environment.max_wavelength_m", e.max_wavelength_m)?;
            if max_w < min_w {
                return Err(c.err(
                    "environment.max_wavelength_m",
                    max_w,
                    "must be ≥ min_wavelength_m",
                ));
            }
            if e.components == 0 {
                return Err(c.err("environment.components", 0, "must be ≥ 1"));
            }
            let params = ContourParams {
                radius_m,
                z_m: {
                    c.finite("environment.z_m", &[e.z_m])?;
                    e.z_m
                },
                amplitude_m: c.non_negative("environment.amplitude_m", e.amplitude_m)?,
                min_wavelength_m: min_w,
                max_wavelength_m: max_w,
                smoothness: c.non_negative("environment.smoothness", e.smoothness)?,
                components: e.components,
            };
            let seed = e.contour_seed.unwrap_or(s.seed);
            let mut rng = SimRng::new(seed, stream::CONTOUR);
            match e.shape.as_str() {
                "harmonics" => Contour::generate(&params, &mut rng),
                "triangle" => Contour::cornered(&params, Cornered::Triangle, &mut rng),
                "steps" => Contour::cornered(
                    &params,
                    Cornered::Steps {
                        step_m: c.positive("environment.step_m", e.step_m)?,
                    },
                    &mut rng,
                ),
                "line" => {
                    let normal = rng.uniform(-3.0, 3.0).to_radians();
                    Contour::straight(radius_m, normal, params.z_m, 1.2)
                }
                other => {
                    return Err(c.err(
                        "environment.shape",
                        format!("\"{other}\""),
                        "use harmonics, triangle, steps or line",
                    ));
                }
            }
        }
    };
    let wall = match e.wall.as_str() {
        "none" => None,
        "outside" => Some((WallSide::Outside, stiffness()?)),
        "inside" => Some((WallSide::Inside, stiffness()?)),
        other => {
            return Err(c.err(
                "environment.wall",
                format!("\"{other}\""),
                "use none, outside or inside",
            ));
        }
    };
    if e.wall_to_deg <= e.wall_from_deg {
        return Err(c.err(
            "environment.wall_to_deg",
            e.wall_to_deg,
            "must be greater than wall_from_deg",
        ));
    }
    Ok(Environment::Contour {
        contour,
        wall,
        wall_span_rad: (e.wall_from_deg.to_radians(), e.wall_to_deg.to_radians()),
        sway: if e.sway_m.iter().any(|&a| a != 0.0) {
            c.finite("environment.sway_m", &e.sway_m)?;
            Some((
                Vector3::from(e.sway_m),
                c.positive("environment.sway_period_s", e.sway_period_s)?,
            ))
        } else {
            None
        },
    })
}

/// `environment.kind = "conveyor"`: an object moving at a velocity that changes at given times.
fn conveyor(
    e: &outerloop_spec::scenario::EnvironmentSpec,
    c: &Check<'_>,
) -> Result<Environment, ScenarioError> {
    let v3 = |field: &str, v: [f64; 3]| -> Result<Vector3<f64>, ScenarioError> {
        c.finite(&format!("environment.{field}"), &v)?;
        Ok(Vector3::from(v))
    };
    if e.speed_changes.len() > MAX_SPEED_CHANGES {
        return Err(c.err(
            "environment.speed_changes",
            e.speed_changes.len(),
            "at most 8 velocity changes",
        ));
    }
    let mut changes = [(0.0, Vector3::zeros()); MAX_SPEED_CHANGES];
    let mut last = 0.0;
    for (i, (t, v)) in e.speed_changes.iter().enumerate() {
        if !(t.is_finite() && *t > last) {
            return Err(c.err(
                &format!("environment.speed_changes[{i}]"),
                t,
                "change times must be finite, positive and increasing (s)",
            ));
        }
        last = *t;
        changes[i] = (*t, v3(&format!("speed_changes[{i}]"), *v)?);
    }
    Ok(Environment::Moving(Motion::Conveyor {
        p0: v3("point_m", e.point_m)?,
        velocity: v3("velocity_m_s", e.velocity_m_s)?,
        changes,
        n_changes: e.speed_changes.len(),
    }))
}

fn load_contour_csv(
    c: &Check<'_>,
    file: &str,
    path: &str,
    z_m: f64,
) -> Result<Contour, ScenarioError> {
    let base = Path::new(file).parent().unwrap_or(Path::new("."));
    let full = if Path::new(path).is_absolute() {
        Path::new(path).to_path_buf()
    } else {
        base.join(path)
    };
    let field = "environment.csv";
    crate::input::check(&full, crate::input::Kind::Table)
        .map_err(|e| c.err(field, format!("\"{path}\""), &e))?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_path(&full)
        .map_err(|e| {
            c.err(
                field,
                format!("\"{path}\""),
                &format!("cannot read {}: {e}", full.display()),
            )
        })?;
    let (mut angle, mut radius) = (Vec::new(), Vec::new());
    for (i, rec) in reader.records().enumerate() {
        let line = i + 2;
        let rec =
            rec.map_err(|e| c.err(field, format!("\"{path}\""), &format!("line {line}: {e}")))?;
        let num = |j: usize, name: &str| -> Result<f64, ScenarioError> {
            let s = rec.get(j).unwrap_or("").trim();
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    c.err(
                        field,
                        format!("\"{path}\""),
                        &format!("line {line}: {name} '{s}' is not a finite number"),
                    )
                })
        };
        let a = num(0, "angle_rad")?;
        let r = num(1, "radius_m")?;
        if let Some(&last) = angle.last()
            && a <= last
        {
            return Err(c.err(
                field,
                format!("\"{path}\""),
                &format!("line {line}: angles must increase strictly ({a} after {last})"),
            ));
        }
        if r <= 0.0 {
            return Err(c.err(
                field,
                format!("\"{path}\""),
                &format!("line {line}: radius_m {r} must be > 0"),
            ));
        }
        angle.push(a);
        radius.push(r);
    }
    if angle.len() < 2 {
        return Err(c.err(
            field,
            format!("\"{path}\""),
            "needs at least 2 rows of angle_rad,radius_m",
        ));
    }
    Ok(Contour::from_samples(angle, radius, z_m))
}
