//! The `fk` and `ik` commands: a robot's forward and inverse kinematics at the command line
//! (mm and degrees, `A B C` as Z-Y'-X'' Euler angles; `--json` in SI units).

use anyhow::{Context, Result, bail};
use outerloop::geometry::{pose_from_xyz_abc, xyz_abc_from_pose};
use outerloop::kinematics::{Joints, Robot};
use serde::Serialize;

/// Six values of `what` from the command line, or an error naming how many came.
pub fn six(what: &str, v: &[f64]) -> Result<[f64; 6]> {
    if v.len() != 6 {
        bail!("{what}: expected 6 values, got {}", v.len());
    }
    if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
        bail!("{what}: value {bad} is not a finite number");
    }
    Ok(std::array::from_fn(|i| v[i]))
}

#[derive(Serialize)]
struct PoseOut {
    robot: String,
    frame: &'static str,
    joints_rad: Joints,
    position_m: [f64; 3],
    abc_rad: [f64; 3],
    quaternion_wxyz: [f64; 4],
}

/// `outerloop fk`: prints the flange pose of `robot` at `joints_deg` (or as JSON, SI).
pub fn fk(robot: &Robot, joints_deg: &[f64; 6], json: bool) -> Result<()> {
    let q: Joints = joints_deg.map(f64::to_radians);
    let limits = robot.check_limits(&q);
    let pose = robot.forward(&q);
    let v = xyz_abc_from_pose(&pose);
    if json {
        let r = pose.rotation;
        let out = PoseOut {
            robot: robot.name.clone(),
            frame: "flange (tool0) in robot base",
            joints_rad: q,
            position_m: [v[0], v[1], v[2]],
            abc_rad: [v[3], v[4], v[5]],
            quaternion_wxyz: [r.w, r.i, r.j, r.k],
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "{}: flange pose in the robot base (mm, deg)",
            robot.description
        );
        println!(
            "X {:.3}  Y {:.3}  Z {:.3}  A {:.3}  B {:.3}  C {:.3}",
            tidy(v[0] * 1e3),
            tidy(v[1] * 1e3),
            tidy(v[2] * 1e3),
            tidy(v[3].to_degrees()),
            tidy(v[4].to_degrees()),
            tidy(v[5].to_degrees())
        );
    }
    if let Err(e) = limits {
        eprintln!("warning: {e}");
    }
    Ok(())
}

#[derive(Serialize)]
struct Solution {
    joints_rad: Joints,
    within_limits: bool,
}

#[derive(Serialize)]
struct IkOut {
    robot: String,
    /// How the solutions were found (closed form or damped least squares).
    method: &'static str,
    solutions: Vec<Solution>,
    nearest_rad: Option<Joints>,
}

/// `outerloop ik`: prints every solution for `pose_in` (mm, deg; nearest `near_deg` first).
pub fn ik(robot: &Robot, pose_in: &[f64; 6], near_deg: Option<[f64; 6]>, json: bool) -> Result<()> {
    let p = pose_in;
    let pose = pose_from_xyz_abc(
        p[0] * 1e-3,
        p[1] * 1e-3,
        p[2] * 1e-3,
        p[3].to_radians(),
        p[4].to_radians(),
        p[5].to_radians(),
    );
    // With a hint, the nearest solution is searched first and on its own: a list of all
    // solutions that cannot be made does not hide it.
    let nearest = near_deg
        .map(|n| robot.ik_nearest_exhaustive(&pose, &n.map(f64::to_radians)))
        .transpose()
        .context("nearest solution within limits")?;
    let sols = match (robot.ik_listed(&pose), nearest) {
        (Ok(s), _) => s,
        (Err(e), Some(_)) => {
            eprintln!("note: no list of every solution ({e}); the nearest one follows");
            Vec::new()
        }
        (Err(e), None) => return Err(e).context("inverse kinematics"),
    };
    let solutions: Vec<Solution> = sols
        .into_iter()
        .map(|(joints_rad, within_limits)| Solution {
            joints_rad,
            within_limits,
        })
        .collect();
    if json {
        let out = IkOut {
            robot: robot.name.clone(),
            method: robot.ik_method(),
            solutions,
            nearest_rad: nearest,
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "{}: {} solutions (deg), {}",
        robot.description,
        solutions.len(),
        robot.ik_method()
    );
    println!(
        "{:>3} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}  limits",
        "#", "A1", "A2", "A3", "A4", "A5", "A6"
    );
    for (i, s) in solutions.iter().enumerate() {
        print_row(&format!("{}", i + 1), &s.joints_rad, s.within_limits);
    }
    if let Some(q) = nearest {
        print_row("nearest", &q, true);
    }
    Ok(())
}

fn print_row(label: &str, q: &Joints, ok: bool) {
    let d = q.map(|v| tidy(v.to_degrees()));
    println!(
        "{label:>3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3}  {}",
        d[0],
        d[1],
        d[2],
        d[3],
        d[4],
        d[5],
        if ok { "ok" } else { "outside" }
    );
}

/// Rounding noise below the printed precision shown as 0 rather than "-0.000".
fn tidy(v: f64) -> f64 {
    if v.abs() < 5e-4 { 0.0 } else { v }
}
