//! The inner loop in the simulator: identification runs of the position loop with an
//! excitation trajectory, tracking of programmed joint paths with and without the feedforward
//! of eq. (15), and the parameter file `outerloop identify` writes and scenarios load.

use std::sync::atomic::{AtomicU64, Ordering};

use outerloop::feedforward::{Excitation, ExcitationLimits, Feedforward, LoopLog};
use outerloop::kinematics::{DOF, Joints, Robot};
use serde::Serialize;

use crate::plant::{PlantConfig, RobotPlant};
use crate::rng::{SimRng, stream};

/// Commanded and actual joints (and the external torque acting) of every cycle of a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointRecord {
    /// `q_c(k)`, rad.
    pub q_command: Vec<Joints>,
    /// `q_a(k)` as reported (with noise), rad.
    pub q_actual: Vec<Joints>,
    /// External joint torque during cycle `k`, N·m.
    pub tau: Vec<Joints>,
}

impl JointRecord {
    /// The record as identification input; `with_tau` includes the torques.
    pub fn log(&self, with_tau: bool) -> LoopLog<'_> {
        LoopLog {
            q_command: &self.q_command,
            q_actual: &self.q_actual,
            tau: with_tau.then_some(&self.tau[..]),
        }
    }
}

/// Drives a fresh plant at rest at `q0` for `cycles` cycles; `command(k, q_a)` returns the
/// command and the external torque for cycle `k`.
pub fn drive(
    cfg: &PlantConfig,
    q0: &Joints,
    seed: u64,
    cycles: usize,
    mut command: impl FnMut(usize, &Joints) -> (Joints, Joints),
) -> JointRecord {
    let mut plant = RobotPlant::new(*cfg, q0, SimRng::new(seed, stream::PLANT));
    let mut rec = JointRecord {
        q_command: Vec::with_capacity(cycles),
        q_actual: Vec::with_capacity(cycles),
        tau: Vec::with_capacity(cycles),
    };
    for k in 0..cycles {
        let qa = plant.measured().unwrap_or_else(|| plant.actual());
        let (qc, tau) = command(k, &qa);
        plant.set_external_torque(&tau);
        rec.q_command.push(qc);
        rec.q_actual.push(qa);
        rec.tau.push(tau);
        plant.advance(&qc);
    }
    rec
}

/// The excitation limits of `robot` on `cfg`: joint limits, speed and acceleration limits.
pub fn excitation_limits(robot: &Robot, cfg: &PlantConfig) -> ExcitationLimits {
    ExcitationLimits {
        min: robot.limits.map(|l| l.min),
        max: robot.limits.map(|l| l.max),
        max_speed: cfg.max_speed,
        max_accel: cfg.max_accel,
    }
}

/// Identification settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IdentifySettings {
    /// Excitation length, s.
    pub duration_s: f64,
    /// Fraction of the speed / acceleration / position room the excitation uses.
    pub fraction: f64,
    /// Highest excitation frequency, Hz.
    pub f_max_hz: f64,
    /// Largest horizon scanned.
    pub max_n_d: usize,
    /// Ridge regularisation.
    pub ridge: f64,
    /// Excite the force term with a random external torque (needs joint compliance).
    pub with_torque: bool,
}

impl Default for IdentifySettings {
    fn default() -> Self {
        IdentifySettings {
            duration_s: 60.0,
            fraction: 0.5,
            f_max_hz: 2.0,
            max_n_d: 20,
            ridge: 1e-9,
            with_torque: false,
        }
    }
}

/// The identification run in the simulator: the excitation trajectory around `q0` commanded
/// open loop (and, with `with_torque`, a smoothly varying external torque of up to
/// `torque_nm` per joint).
pub fn excitation_run(
    robot: &Robot,
    cfg: &PlantConfig,
    q0: &Joints,
    settings: &IdentifySettings,
    torque_nm: f64,
    seed: u64,
    progress: Option<&AtomicU64>,
) -> outerloop::Result<JointRecord> {
    let ex = Excitation::new(
        q0,
        &excitation_limits(robot, cfg),
        settings.duration_s,
        8,
        settings.f_max_hz,
        settings.fraction,
    )?;
    let dt = cfg.cycle_ns as f64 * 1e-9;
    let cycles = (settings.duration_s / dt).ceil() as usize;
    // A second multisine (other harmonics, via another period) as the torque profile.
    let unit = ExcitationLimits {
        min: [-1.0; DOF],
        max: [1.0; DOF],
        max_speed: [1e9; DOF],
        max_accel: [1e9; DOF],
    };
    let torque = Excitation::new(
        &[0.0; DOF],
        &unit,
        settings.duration_s * 0.73,
        8,
        settings.f_max_hz,
        0.9,
    )?;
    let with_torque = settings.with_torque;
    Ok(drive(cfg, q0, seed, cycles, |k, _| {
        if let Some(p) = progress {
            p.fetch_add(1, Ordering::Relaxed);
        }
        let t = k as f64 * dt;
        let tau = if with_torque {
            torque.at(t % torque.duration_s()).map(|v| v * torque_nm)
        } else {
            [0.0; DOF]
        };
        (ex.at(t), tau)
    }))
}

/// RMS and maximum joint error of a tracking run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrackingError {
    /// RMS over all joints and cycles, rad.
    pub rms_rad: f64,
    /// Largest absolute joint error, rad.
    pub max_rad: f64,
    /// Cycles in which the plant saturated.
    pub saturated_cycles: usize,
}

/// Tracks the joint path `path(t)` (s → rad) with external torque `tau(t)` on a fresh plant,
/// commanding `q_d(k)` directly or through `ff` (fed `q_d(k..=k+n_d)` and, if `ff_torque`, the
/// desired contact torques `τ(k..=k+n_d)`). The error is `q_a(k) − q_d(k)` over every cycle.
pub fn track(
    cfg: &PlantConfig,
    seed: u64,
    duration_s: f64,
    path: &dyn Fn(f64) -> Joints,
    tau: &dyn Fn(f64) -> Joints,
    mut ff: Option<&mut dyn Feedforward>,
    ff_torque: bool,
) -> TrackingError {
    let dt = cfg.cycle_ns as f64 * 1e-9;
    let cycles = (duration_s / dt).ceil() as usize;
    let n = ff.as_ref().map_or(0, |f| f.horizon());
    let mut qd = vec![[0.0; DOF]; n + 1];
    let mut td = vec![[0.0; DOF]; n + 1];
    let q0 = path(0.0);
    if let Some(f) = ff.as_mut() {
        f.reset(&q0);
    }
    let mut plant = RobotPlant::new(*cfg, &q0, SimRng::new(seed, stream::PLANT));
    let (mut sum, mut max, mut sat) = (0.0f64, 0.0f64, 0usize);
    for k in 0..cycles {
        let t = k as f64 * dt;
        let qa = plant.actual();
        let want = path(t);
        for j in 0..DOF {
            let e = qa[j] - want[j];
            sum += e * e;
            max = max.max(e.abs());
        }
        for i in 0..=n {
            qd[i] = path(t + i as f64 * dt);
            td[i] = tau(t + i as f64 * dt);
        }
        let mut qc = qd[0];
        if let Some(f) = ff.as_mut() {
            f.command(&qd, if ff_torque { &td } else { &[] }, &mut qc);
        }
        plant.set_external_torque(&td[0]);
        plant.advance(&qc);
        if plant.saturated() {
            sat += 1;
        }
    }
    TrackingError {
        rms_rad: (sum / (cycles * DOF) as f64).sqrt(),
        max_rad: max,
        saturated_cycles: sat,
    }
}

pub use outerloop_spec::inner::{FitStats, InnerLoopParams, ObserverParams};

/// Identifies the inner loop of the simulated `cfg` from an excitation run around `q0`.
pub fn identify_plant(
    robot: &Robot,
    cfg: &PlantConfig,
    q0: &Joints,
    settings: &IdentifySettings,
    seed: u64,
) -> outerloop::Result<(InnerLoopParams, JointRecord)> {
    let torque = if settings.with_torque { 20.0 } else { 0.0 };
    let rec = excitation_run(robot, cfg, q0, settings, torque, seed, None)?;
    let p = InnerLoopParams::fit(
        &rec.log(settings.with_torque),
        cfg.cycle_ns as f64 * 1e-9,
        settings.max_n_d,
        settings.ridge,
        None,
    )?
    .with_provenance(
        "outerloop (feedforward = \"identify\")",
        "an excitation run of the simulated plant",
        "simulation",
        Some(robot.name.as_str()),
    );
    Ok((p, rec))
}
