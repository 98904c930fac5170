//! The `outerloop` command.
//!
//! Units at this edge follow the KUKA pendant (mm and degrees, `A B C` as Z-Y'-X'' Euler
//! angles); `--json` prints SI units (m, rad) for machines. Inside, everything is SI.

use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use outerloop::geometry::{pose_from_xyz_abc, xyz_abc_from_pose};
use outerloop::kinematics::models;
use outerloop::kinematics::{Joints, Robot};
use serde::Serialize;

#[derive(Parser)]
#[command(
    name = "outerloop",
    version,
    about = "Sensor-based control of position-controlled industrial robots (Lange & Hirzinger)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Forward kinematics: flange pose for joint values A1..A6 (degrees).
    Fk {
        /// Robot model (kr6-2, kr6-r900-sixx).
        #[arg(long, default_value = "kr6-2")]
        robot: String,
        /// Print SI units (m, rad) as JSON.
        #[arg(long)]
        json: bool,
        /// Joint values A1 A2 A3 A4 A5 A6 in degrees (controller convention).
        #[arg(num_args = 6, value_names = ["A1", "A2", "A3", "A4", "A5", "A6"], allow_negative_numbers = true, required = true)]
        joints_deg: Vec<f64>,
    },
    /// Inverse kinematics: every joint solution for a flange pose X Y Z (mm) A B C (degrees).
    Ik {
        /// Robot model (kr6-2, kr6-r900-sixx).
        #[arg(long, default_value = "kr6-2")]
        robot: String,
        /// Print SI units (m, rad) as JSON.
        #[arg(long)]
        json: bool,
        /// Also report the solution within limits nearest these joints (six values, degrees,
        /// comma-separated), e.g. `--near 0,-90,90,0,0,0`.
        #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
        near: Option<Vec<f64>>,
        /// Flange pose X Y Z (mm) A B C (degrees) in the robot base frame.
        #[arg(num_args = 6, value_names = ["X", "Y", "Z", "A", "B", "C"], allow_negative_numbers = true, required = true)]
        pose: Vec<f64>,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Fk {
            robot,
            json,
            joints_deg,
        } => fk(&load_robot(&robot)?, &six("joints", &joints_deg)?, json),
        Command::Ik {
            robot,
            json,
            near,
            pose,
        } => {
            let near = near.map(|n| six("--near", &n)).transpose()?;
            ik(&load_robot(&robot)?, &six("pose", &pose)?, near, json)
        }
    }
}

fn load_robot(name: &str) -> Result<Robot> {
    models::by_name(name).context("--robot")
}

fn six(what: &str, v: &[f64]) -> Result<[f64; 6]> {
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
    robot: &'static str,
    frame: &'static str,
    joints_rad: Joints,
    position_m: [f64; 3],
    abc_rad: [f64; 3],
    quaternion_wxyz: [f64; 4],
}

fn fk(robot: &Robot, joints_deg: &[f64; 6], json: bool) -> Result<()> {
    let q: Joints = joints_deg.map(f64::to_radians);
    let limits = robot.check_limits(&q);
    let pose = robot.forward(&q);
    let v = xyz_abc_from_pose(&pose);
    if json {
        let r = pose.rotation;
        let out = PoseOut {
            robot: robot.name,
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
    robot: &'static str,
    solutions: Vec<Solution>,
    nearest_rad: Option<Joints>,
}

fn ik(robot: &Robot, pose_in: &[f64; 6], near_deg: Option<[f64; 6]>, json: bool) -> Result<()> {
    let p = pose_in;
    let pose = pose_from_xyz_abc(
        p[0] * 1e-3,
        p[1] * 1e-3,
        p[2] * 1e-3,
        p[3].to_radians(),
        p[4].to_radians(),
        p[5].to_radians(),
    );
    let sols = robot.ik_all(&pose).context("inverse kinematics")?;
    let solutions: Vec<Solution> = sols
        .as_slice()
        .iter()
        .map(|q| Solution {
            joints_rad: *q,
            within_limits: robot.check_limits(q).is_ok(),
        })
        .collect();
    let nearest = near_deg
        .map(|n| robot.ik_nearest(&pose, &n.map(f64::to_radians)))
        .transpose()
        .context("nearest solution within limits")?;
    if json {
        let out = IkOut {
            robot: robot.name,
            solutions,
            nearest_rad: nearest,
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!("{}: {} solutions (deg)", robot.description, solutions.len());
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
