//! A scenario resolved into its cell: robot, plant, sensors, task, start posture.

use std::path::Path;

use nalgebra::{Matrix6, Vector3};
use outerloop::geometry::pose_from_xyz_abc;
use outerloop::kinematics::{Joints, Robot};
use outerloop::reference::{ArcSweep, ArcSweepParams, Fixed, Reference};
use outerloop::{Pose, Vec6};

use crate::cell::Cell;
use crate::laws::ScenarioReference;
use crate::plant::{MAX_DEAD_TIME, MAX_SUBSTEPS, PlantConfig};
use crate::sensor::{CameraConfig, ForceConfig, SensorConfig, Timing};
use crate::task::{MetricsConfig, Task, TaskSwitch};
use crate::time::{Periodic, ns_from_ms};

use super::*;

fn mount(s: &SensorSpec) -> Pose {
    let a = s.mount_abc_deg.map(f64::to_radians);
    pose_from_xyz_abc(
        s.mount_xyz_m[0],
        s.mount_xyz_m[1],
        s.mount_xyz_m[2],
        a[0],
        a[1],
        a[2],
    )
}

/// The least distance from a joint limit a default start keeps, rad (5°).
const START_MARGIN: f64 = 5.0 * std::f64::consts::PI / 180.0;

/// The default start posture for the reference pose `x0`: the inverse kinematics nearest the
/// arm's home (an arm from a URDF: its zero posture); if that lies within 5° of a joint limit,
/// the solution within limits farthest from them. Refused naming the joint when every
/// solution lies within 5° of a limit (give `start_joints_deg`).
fn default_start(robot: &Robot, x0: &Pose, c: &Check<'_>) -> Result<Joints, ScenarioError> {
    let home = robot.home.unwrap_or([0.0; 6]);
    let near = robot
        .ik_nearest(x0, &home)
        .map_err(|e| c.err("reference", "", &format!("start pose not reachable: {e}")))?;
    if robot.limit_margin(&near) >= START_MARGIN {
        return Ok(near);
    }
    let best = robot
        .ik_all(x0)
        .ok()
        .into_iter()
        .flat_map(|s| s.as_slice().to_vec())
        .filter_map(|q| robot.within_turns(&q))
        .chain(std::iter::once(near))
        .max_by(|a, b| robot.limit_margin(a).total_cmp(&robot.limit_margin(b)))
        .unwrap_or(near);
    if robot.limit_margin(&best) < START_MARGIN {
        let j = (0..6)
            .min_by(|&a, &b| {
                let m =
                    |i: usize| (best[i] - robot.limits[i].min).min(robot.limits[i].max - best[i]);
                m(a).total_cmp(&m(b))
            })
            .unwrap_or(0);
        return Err(c.err(
            "start_joints_deg",
            "(default)",
            &format!(
                "every inverse-kinematics solution of the reference's start pose lies within 5° of a joint limit (the best: A{} at {:.1}°): give start_joints_deg",
                j + 1,
                best[j].to_degrees()
            ),
        ));
    }
    Ok(best)
}

impl Scenario {
    /// Validates every field and resolves the cell. `file` names the source in errors and its
    /// folder resolves relative paths. `world` builds what the caller adds to the cell (the
    /// simulator: its environment), validated after the reference and before the sensors as it
    /// always was, so a file with several errors names the same one first.
    pub fn resolve<W>(
        &self,
        file: &str,
        world: impl FnOnce(&Check<'_>) -> Result<W, ScenarioError>,
    ) -> Result<(Resolved, W), ScenarioError> {
        crate::limits::check(self, file)?;
        crate::limits::check_work(self, 1, file)?;
        let c = Check::new(file);
        for (i, l) in self.law.iter().enumerate() {
            let name = l.display_name();
            if let Some(j) = self.law[..i].iter().position(|m| m.display_name() == name) {
                return Err(c.err(
                    &format!("law[{i}].name"),
                    format!("\"{name}\""),
                    &format!("law[{j}] has that name already: names must be unique (give `name`)"),
                ));
            }
        }
        let robot = self.resolve_robot(&c, file)?;
        let duration_s = c.positive("duration_s", self.duration_s)?;

        let plant = self.resolve_plant(&c, &robot)?;

        let reference = self.resolve_reference(&c)?;

        let world = world(&c)?;
        let contact_stiffness_n_m = self.environment.contact_stiffness(&c)?;
        let sensors = self.build_sensors(&c)?;

        let t = &self.task;
        if t.sensor >= sensors.len() {
            return Err(c.err(
                "task.sensor",
                t.sensor,
                &format!("only {} sensor(s) defined", sensors.len()),
            ));
        }
        let (components, switch) = self.resolve_task(&c, &sensors)?;

        let m = &self.metrics;
        let metrics = MetricsConfig {
            startup_ns: ns_from_ms(c.non_negative("metrics.startup_s", m.startup_s)? * 1e3),
            divergence_m: c.positive("metrics.divergence_m", m.divergence_m)?,
            probe: m.probe,
            probe_m: c.positive("metrics.probe_m", m.probe_m)?,
            probe_decay: c.positive("metrics.probe_decay", m.probe_decay)?,
        };

        let q0 = match self.start_joints_deg {
            Some(q) => {
                c.finite("start_joints_deg", &q)?;
                let q: Joints = q.map(f64::to_radians);
                robot.check_limits(&q).map_err(|e| {
                    c.err(
                        "start_joints_deg",
                        format!("{:?}", self.start_joints_deg.unwrap_or_default()),
                        &e.to_string(),
                    )
                })?;
                q
            }
            None => default_start(&robot, &reference.pose(0), &c)?,
        };

        let profile = self.resolve_profile(&c)?;
        Ok((
            Resolved {
                cell: Cell {
                    robot,
                    plant,
                    sensors,
                    task: Task {
                        sensor: t.sensor,
                        components,
                        desired: Vec6::from(t.desired),
                        profile,
                        switch,
                    },
                    q0,
                    seed: self.seed,
                    contact_stiffness_n_m,
                },
                reference,
                duration_ns: ns_from_ms(duration_s * 1e3),
                metrics,
            },
            world,
        ))
    }

    /// The robot: a shipped model by name or a URDF's chain (not both), every joint with a speed.
    fn resolve_robot(&self, c: &Check<'_>, file: &str) -> Result<Robot, ScenarioError> {
        let robot: Robot = match &self.robot_urdf {
            Some(_) if self.robot != Scenario::default().robot => {
                return Err(c.err(
                    "robot_urdf",
                    format!("with robot = \"{}\"", self.robot),
                    "give robot (a model's name) or robot_urdf (a file's chain), not both",
                ));
            }
            Some(u) => {
                let base = Path::new(file).parent().unwrap_or(Path::new("."));
                let path = base.join(&u.file);
                let text = crate::input::read_text(&path, crate::input::Kind::Urdf)
                    .map_err(|e| c.err("robot_urdf.file", format!("\"{}\"", u.file), &e))?;
                crate::robots::from_urdf(&text, &path.display().to_string(), &u.base, &u.tip)
                    .map_err(|e| c.err("robot_urdf", format!("\"{}\"", u.file), &e))?
            }
            None => crate::robots::by_name(&self.robot)
                .map_err(|e| c.err("robot", format!("\"{}\"", self.robot), &e))?,
        };
        // A URDF's continuous joint without <limit> has no speed: fk/ik need none, a run does.
        if let Some(j) = robot.unknown_speed_joint() {
            return Err(c.err(
                "robot_urdf",
                format!("A{}", j + 1),
                &format!(
                    "joint {} has no speed limit (a continuous joint without <limit velocity=…>): a run needs every joint's speed",
                    j + 1
                ),
            ));
        }
        Ok(robot)
    }

    /// `[plant]`: the simulated position loop of `robot`.
    fn resolve_plant(&self, c: &Check<'_>, robot: &Robot) -> Result<PlantConfig, ScenarioError> {
        let p = &self.plant;
        let cycle_ns = ns_from_ms(c.positive("plant.cycle_ms", p.cycle_ms)?);
        if cycle_ns < 100_000 {
            return Err(c.err("plant.cycle_ms", p.cycle_ms, "must be at least 0.1 ms"));
        }
        if p.dead_time_cycles > MAX_DEAD_TIME {
            return Err(c.err(
                "plant.dead_time_cycles",
                p.dead_time_cycles,
                &format!("at most {MAX_DEAD_TIME}"),
            ));
        }
        if !(1..=MAX_SUBSTEPS).contains(&p.substeps) {
            return Err(c.err(
                "plant.substeps",
                p.substeps,
                &format!("must be in 1..={MAX_SUBSTEPS}"),
            ));
        }
        let speed_scale = c.positive("plant.speed_scale", p.speed_scale)?;
        let accel_time = c.positive("plant.accel_time_s", p.accel_time_s)?;
        c.finite(
            "plant.joint_compliance_rad_per_nm",
            &p.joint_compliance_rad_per_nm,
        )?;
        if let Some(v) = p.joint_compliance_rad_per_nm.iter().find(|v| **v < 0.0) {
            return Err(c.err("plant.joint_compliance_rad_per_nm", v, "must be ≥ 0"));
        }
        let max_speed = robot.max_speed.map(|v| v * speed_scale);
        Ok(PlantConfig {
            cycle_ns,
            dead_time_cycles: p.dead_time_cycles,
            filter_time_constant_s: c
                .non_negative("plant.filter_time_constant_ms", p.filter_time_constant_ms)?
                * 1e-3,
            loop_time_constant_s: c
                .non_negative("plant.loop_time_constant_ms", p.loop_time_constant_ms)?
                * 1e-3,
            substeps: p.substeps,
            max_speed,
            max_accel: max_speed.map(|v| v / accel_time),
            noise_std_rad: c.non_negative("plant.noise_std_rad", p.noise_std_rad)?,
            joint_compliance: p.joint_compliance_rad_per_nm,
            reports_actual: p.reports_actual,
        })
    }

    /// `[reference]`: the path of the unsensed components.
    fn resolve_reference(&self, c: &Check<'_>) -> Result<ScenarioReference, ScenarioError> {
        let r = &self.reference;
        c.finite("reference.tool_abc_deg", &r.tool_abc_deg)?;
        let abc = r.tool_abc_deg.map(f64::to_radians);
        let orientation0 = pose_from_xyz_abc(0.0, 0.0, 0.0, abc[0], abc[1], abc[2]).rotation;
        Ok(match r.kind.as_str() {
            "arc" => ScenarioReference::Arc(
                ArcSweep::new(&ArcSweepParams {
                    radius_m: r.radius_m,
                    height_m: r.height_m,
                    speed_m_s: r.speed_m_s,
                    angle_min_rad: r.angle_min_deg.to_radians(),
                    angle_max_rad: r.angle_max_deg.to_radians(),
                    reversal_s: r.reversal_s,
                    orientation0,
                })
                .map_err(|e| match e {
                    outerloop::Error::InvalidValue {
                        field,
                        value,
                        reason,
                    } => {
                        let (field, value) = match field {
                            "angle_max_rad" => ("angle_max_deg", value.to_degrees()),
                            f => (f, value),
                        };
                        c.err(&format!("reference.{field}"), value, reason)
                    }
                    other => c.err("reference", "", &other.to_string()),
                })?,
            ),
            "fixed" => {
                c.finite("reference.xyz_m", &r.xyz_m)?;
                let mut x = pose_from_xyz_abc(0.0, 0.0, 0.0, abc[0], abc[1], abc[2]);
                x.translation.vector = Vector3::from(r.xyz_m);
                ScenarioReference::Fixed(Fixed(x))
            }
            other => {
                return Err(c.err("reference.kind", format!("\"{other}\""), "use arc or fixed"));
            }
        })
    }

    /// `[task]`: the sensed components (a camera's positions only) and the switch to another
    /// sensor.
    fn resolve_task(
        &self,
        c: &Check<'_>,
        sensors: &[SensorConfig],
    ) -> Result<([bool; 6], Option<TaskSwitch>), ScenarioError> {
        let t = &self.task;
        c.finite("task.desired", &t.desired)?;
        let components = c.components(
            "task.components",
            &t.components,
            &["x", "y", "z", "rx", "ry", "rz"],
        )?;
        if matches!(sensors[t.sensor], SensorConfig::Camera(_))
            && components[3..].iter().any(|&b| b)
        {
            return Err(c.err(
                "task.components",
                format!("{:?}", t.components),
                "a camera measures positions only (x, y, z)",
            ));
        }

        let switch = match &t.switch {
            None => None,
            Some(w) => {
                if w.to_sensor >= sensors.len() || w.to_sensor == t.sensor {
                    return Err(c.err(
                        "task.switch.to_sensor",
                        w.to_sensor,
                        "must name another sensor of the scenario",
                    ));
                }
                if !t.desired_profile.is_empty() {
                    return Err(c.err(
                        "task.switch",
                        "",
                        "a switched task cannot also have a desired_profile",
                    ));
                }
                c.finite("task.switch.to_desired", &w.to_desired)?;
                let at_s = c.non_negative("task.switch.at_s", w.at_s)?;
                let components = c.components(
                    "task.switch.to_components",
                    &w.to_components,
                    &["x", "y", "z", "rx", "ry", "rz"],
                )?;
                if components[3..].iter().any(|&b| b) {
                    return Err(c.err(
                        "task.switch.to_components",
                        format!("{:?}", w.to_components),
                        "a switched task steers positions or forces only (x, y, z)",
                    ));
                }
                Some(TaskSwitch {
                    at_ns: ns_from_ms(at_s * 1e3),
                    sensor: w.to_sensor,
                    components,
                    desired: Vec6::from(w.to_desired),
                })
            }
        };

        Ok((components, switch))
    }

    /// `task.desired_profile`: the desired sensor value over time.
    fn resolve_profile(
        &self,
        c: &Check<'_>,
    ) -> Result<Option<outerloop::reference::Profile>, ScenarioError> {
        let t = &self.task;
        Ok(if t.desired_profile.is_empty() {
            None
        } else {
            let points: Vec<(i64, [f64; 6])> = t
                .desired_profile
                .iter()
                .map(|(ts, v)| (ns_from_ms(ts * 1e3), *v))
                .collect();
            Some(outerloop::reference::Profile::new(&points).map_err(|e| {
                c.err(
                    "task.desired_profile",
                    format!("{} points", points.len()),
                    &e.to_string(),
                )
            })?)
        })
    }

    fn build_sensors(&self, c: &Check<'_>) -> Result<Vec<SensorConfig>, ScenarioError> {
        if self.sensor.is_empty() {
            return Err(c.err("sensor", "[]", "define at least one [[sensor]]"));
        }
        let mut out = Vec::with_capacity(self.sensor.len());
        for (i, s) in self.sensor.iter().enumerate() {
            let f = |name: &str| format!("sensor[{i}].{name}");
            let period_ns = ns_from_ms(c.positive(&f("period_ms"), s.period_ms)?);
            let timing = Timing {
                schedule: Periodic {
                    period_ns,
                    phase_ns: ns_from_ms(c.non_negative(&f("phase_ms"), s.phase_ms)?),
                },
                delay_ns: ns_from_ms(c.non_negative(&f("delay_ms"), s.delay_ms)?),
                jitter_ns: ns_from_ms(c.non_negative(&f("jitter_ms"), s.jitter_ms)?),
                loss_probability: c.probability(&f("loss_probability"), s.loss_probability)?,
                stamp_error_ns: {
                    c.finite(&f("stamp_error_ms"), &[s.stamp_error_ms])?;
                    ns_from_ms(s.stamp_error_ms)
                },
            };
            if timing.jitter_ns > timing.delay_ns {
                return Err(c.err(
                    &f("jitter_ms"),
                    s.jitter_ms,
                    "must not exceed delay_ms (no sample can arrive before it is taken)",
                ));
            }
            c.finite(&f("mount_xyz_m"), &s.mount_xyz_m)?;
            c.finite(&f("mount_abc_deg"), &s.mount_abc_deg)?;
            let noise = c.non_negative(&f("noise_std"), s.noise_std)?;
            match s.kind.as_str() {
                "camera" => {
                    let m = c.components(&f("measured"), &s.measured, &["x", "y", "z"])?;
                    if s.lookahead_m.len() > outerloop::control::MAX_LOOKAHEAD {
                        return Err(c.err(
                            &f("lookahead_m"),
                            s.lookahead_m.len(),
                            &format!("at most {} rows", outerloop::control::MAX_LOOKAHEAD),
                        ));
                    }
                    c.finite(&f("lookahead_m"), &s.lookahead_m)?;
                    c.finite(&f("standoff_m"), &s.standoff_m)?;
                    if let Some(k) = (0..3).find(|&k| m[k] && s.standoff_m[k] != 0.0) {
                        return Err(c.err(
                            &f(&format!("standoff_m[{k}]")),
                            s.standoff_m[k],
                            &format!(
                                "is along the measured axis {}: the reading says where the object is there; give the standoff along the unmeasured axes only",
                                ["x", "y", "z"][k]
                            ),
                        ));
                    }
                    out.push(SensorConfig::Camera(CameraConfig {
                        timing,
                        mount: mount(s),
                        measured: [m[0], m[1], m[2]],
                        scale: c.positive(&f("scale"), s.scale)?,
                        noise_std_m: noise,
                        fov_half_width_m: c.positive(&f("fov_half_width_m"), s.fov_half_width_m)?,
                        lookahead_m: s.lookahead_m.clone(),
                        standoff_m: Vector3::from(s.standoff_m),
                    }));
                }
                "force" => {
                    c.finite(&f("tip_m"), &s.tip_m)?;
                    let mut diag = [0.0; 6];
                    for k in 0..3 {
                        diag[k] = c.positive(&f("compliance_m_per_n"), s.compliance_m_per_n[k])?;
                        diag[k + 3] =
                            c.positive(&f("compliance_rad_per_nm"), s.compliance_rad_per_nm[k])?;
                    }
                    out.push(SensorConfig::Force(Box::new(ForceConfig {
                        timing,
                        mount: mount(s),
                        tip_m: Vector3::from(s.tip_m),
                        compliance: Matrix6::from_diagonal(&Vec6::from(diag)),
                        noise_std_n: noise,
                    })));
                }
                other => {
                    return Err(c.err(&f("kind"), format!("\"{other}\""), "use camera or force"));
                }
            }
        }
        Ok(out)
    }
}
