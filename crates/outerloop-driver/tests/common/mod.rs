//! The driver used by the UDP tests and the round-trip benchmark: eq. 6 holding a fixed pose of
//! the KR 6/2 against one camera, with moderate safety limits.

#![allow(dead_code)]

use nalgebra::Vector3;
use outerloop::kinematics::{DOF, Joints, models::kr6_2};
use outerloop::laws::{DesiredPoseConfig, DesiredPoseLaw, PoseSource};
use outerloop::predict::Hold;
use outerloop::reference::Fixed;
use outerloop::safety::{SafetyLimits, SafetyMonitor, SensorWatchdog};
use outerloop::sensing::SensorModel;
use outerloop_driver::pipeline::{DriverCore, DriverSettings};
use outerloop_sim::prelude::*;

/// The start (and held) joints.
pub const Q0: Joints = [0.0, -1.4, 1.6, 0.0, 0.9, 0.0];

/// The RSI driver at `cycle_ms` with `watchdog` on sensor 0.
pub fn eq6_driver(cycle_ms: u64, watchdog: SensorWatchdog) -> DriverCore {
    eq6_driver_over(None, cycle_ms, watchdog)
}

/// [`eq6_driver`] speaking `protocol` (`None`: RSI).
pub fn eq6_driver_over(
    protocol: Option<Box<dyn outerloop_driver::robots::Protocol>>,
    cycle_ms: u64,
    watchdog: SensorWatchdog,
) -> DriverCore {
    let robot = kr6_2();
    let x0 = robot.forward(&Q0);
    let law = DesiredPoseLaw::new(
        "eq6",
        robot.clone(),
        Fixed(x0),
        SensorModel::position(0, outerloop::Pose::identity(), [true, false, false]),
        Vector3::zeros(),
        Box::new(Hold::default()),
        DesiredPoseConfig {
            cycle_ns: cycle_ms as i64 * 1_000_000,
            n_d: 0,
            source: PoseSource::Measured,
            history_s: 2.0,
            smoothing: None,
        },
    )
    .unwrap();
    let limits = SafetyLimits {
        max_step: [0.01; DOF],
        max_total: [0.2; DOF],
        max_speed: robot.max_speed,
        max_accel: robot.max_speed.map(|v| v / 0.2),
        workspace_min: [-2.0, -2.0, 0.0],
        workspace_max: [2.0, 2.0, 2.0],
    };
    let settings = DriverSettings::new("ImFree", cycle_ms as i64 * 1_000_000);
    let protocol = protocol.unwrap_or_else(|| {
        Box::new(outerloop_driver::robots::kuka_rsi::Rsi {
            sen_type: "ImFree".into(),
            stop_element: None,
        })
    });
    DriverCore::with_protocol(
        protocol,
        Box::new(law),
        Box::new(move |q| SafetyMonitor::new(robot.clone(), limits, q)),
        watchdog,
        0,
        settings,
    )
    .unwrap()
}

/// The scenario's law `eq6` (hold, no feedforward), as the loopback tests run it.
pub fn scenario_eq6(
    s: &outerloop_sim::scenario::Scenario,
    sim: &outerloop_sim::runner::Simulation,
    r: outerloop_sim::laws::ScenarioReference,
) -> Box<dyn outerloop::control::ControlLaw + Send> {
    outerloop_sim::laws::LawSpec::Desired(outerloop_sim::laws::DesiredSpec {
        name: Some("eq6".into()),
        ..Default::default()
    })
    .build(s, sim, r, "<test>", "law")
    .unwrap()
}

/// Safety limits wide enough never to act on the loopback tests' trajectories.
pub fn generous(robot: outerloop::kinematics::Robot) -> outerloop_driver::pipeline::MonitorFactory {
    Box::new(move |q0: &Joints| {
        SafetyMonitor::new(
            robot.clone(),
            SafetyLimits {
                max_step: [1.0; DOF],
                max_total: [3.0; DOF],
                max_speed: [100.0; DOF],
                max_accel: [1e7; DOF],
                workspace_min: [-3.0; 3],
                workspace_max: [3.0; 3],
            },
            q0,
        )
    })
}

/// Asserts that run `b` (through a protocol) has the trajectory of run `a` (in process) to
/// 1 µm, at least `min_rows` cycles long, and ended stable.
pub fn assert_same_trajectory(
    a: &outerloop_sim::runner::RunResult,
    b: &outerloop_sim::runner::RunResult,
    min_rows: usize,
) {
    assert_eq!(a.rows.len(), b.rows.len());
    assert!(a.rows.len() > min_rows);
    let worst = a
        .rows
        .iter()
        .zip(&b.rows)
        .map(|(x, y)| (x.x_actual - y.x_actual).norm())
        .fold(0.0, f64::max);
    assert!(worst < 1e-6, "largest trajectory difference {worst} m");
    assert!(b.summary.fault.is_none() && b.summary.stable);
}
