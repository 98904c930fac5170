//! The driver's cycle logic end to end without sockets: the simulator's robot talks RSI to
//! [`DriverCore`] (every `<Rob>` encoded, every `<Sen>` decoded and applied as the robot does),
//! and the trajectory equals the in-process run of the same law; and the faults of the driver
//! issue each give their documented safe behaviour with a complete record.

use outerloop::control::{ControlLaw, CycleInput, CycleOutput, Reading, SensorSample, Status};
use outerloop::kinematics::{DOF, Joints};
use outerloop::safety::{Cause, SafetyLimits, SafetyMonitor, SensorState, SensorWatchdog, Verdict};
use outerloop_driver::RobotFrame;
use outerloop_driver::pipeline::{CycleRecord, DriverCore, DriverSettings, Handled};
use outerloop_driver::robots::kuka_rsi::{Correction, MAX_DATAGRAM, SensorFrame};
use outerloop_sim::prelude::*;
use outerloop_sim::runner::Simulation;
use outerloop_sim::scenario::Scenario;

mod common;

#[path = "../../outerloop/tests/common/alloc.rs"]
mod alloc;

const IPOC0: u64 = 4_208_163_541;

fn scenario(duration_s: f64) -> (Scenario, Simulation, outerloop_sim::laws::ScenarioReference) {
    let mut s = Scenario::paper_cable();
    s.duration_s = duration_s;
    s.metrics.probe = false;
    let b = s.build("<test>").unwrap();
    (s, b.sim, b.reference)
}

use common::{generous, scenario_eq6 as law};

/// The robot side of RSI wrapped as a law for the simulator's runner: it encodes the cycle as
/// `<Rob>`, hands it to the driver, decodes `<Sen>` and applies AK to its start pose.
struct ThroughRsi {
    core: DriverCore,
    start: Option<Joints>,
    rob: [u8; MAX_DATAGRAM],
    sen: [u8; MAX_DATAGRAM],
    cycle_ms: u64,
}

impl ControlLaw for ThroughRsi {
    fn name(&self) -> &str {
        "through-rsi"
    }
    fn reset(&mut self, _q0: &Joints, _t0: i64) -> outerloop::Result<()> {
        self.core.restart();
        self.start = None;
        Ok(())
    }
    fn step(&mut self, input: &CycleInput<'_>, output: &mut CycleOutput) -> outerloop::Result<()> {
        for s in input.samples {
            self.core.on_sensor(*s);
        }
        let q = input.q_actual.unwrap();
        let start = *self.start.get_or_insert(q);
        let frame = RobotFrame {
            ipoc: IPOC0 + input.k * self.cycle_ms,
            actual_joints: Some(q),
            ..RobotFrame::default()
        };
        let n = frame.encode(&mut self.rob).unwrap();
        let Handled::Answered { len, .. } = self.core.on_robot(&self.rob[..n], &mut self.sen)
        else {
            panic!("cycle {} not answered", input.k);
        };
        let ans = SensorFrame::decode(&self.sen[..len]).unwrap();
        assert_eq!(ans.ipoc, frame.ipoc);
        let Correction::Axis(ak) = ans.correction else {
            panic!("AK expected")
        };
        output.q_command = std::array::from_fn(|j| start[j] + ak[j]);
        output.x_desired = self.core.law_output().x_desired;
        output.status = Status::Running;
        Ok(())
    }
}

#[test]
fn trajectory_through_rsi_equals_the_in_process_run() {
    let (s, sim, r) = scenario(20.0);
    let mut direct = law(&s, &sim, r);
    let a = sim.run(direct.as_mut());
    let core = DriverCore::new(
        law(&s, &sim, r),
        generous(sim.robot.clone()),
        SensorWatchdog::new(30_000_000, 300_000_000).unwrap(),
        0,
        DriverSettings::new("ImFree", sim.plant.cycle_ns),
    )
    .unwrap();
    let mut through = ThroughRsi {
        core,
        start: None,
        rob: [0; MAX_DATAGRAM],
        sen: [0; MAX_DATAGRAM],
        cycle_ms: (sim.plant.cycle_ns / 1_000_000) as u64,
    };
    let b = sim.run(&mut through);
    common::assert_same_trajectory(&a, &b, 1600);
}

/// A cell driven directly through the core: frames from a fixed pose with a camera sample every
/// 20 ms; `faults` decides per cycle what the robot sends.
fn drive(
    cycles: u64,
    mut frame_for: impl FnMut(u64, &[u8]) -> Vec<Vec<u8>>,
    sensor_gap: Option<(i64, i64)>,
) -> (DriverCore, Vec<Handled>) {
    let (s, sim, r) = scenario(1.0);
    let mut core = DriverCore::new(
        law(&s, &sim, r),
        generous(sim.robot.clone()),
        SensorWatchdog::new(30_000_000, 300_000_000).unwrap(),
        0,
        DriverSettings::new("ImFree", sim.plant.cycle_ns),
    )
    .unwrap();
    let q0 = sim.q0;
    let mut out = Vec::new();
    let mut rob = [0u8; MAX_DATAGRAM];
    let mut sen = [0u8; MAX_DATAGRAM];
    for k in 0..cycles {
        let t = k as i64 * 12_000_000;
        let silent = sensor_gap.is_some_and(|(a, b)| t >= a && t < b);
        if k % 2 == 0 && !silent {
            core.on_sensor(SensorSample {
                sensor: 0,
                capture_ns: t - 12_000_000,
                arrival_ns: t,
                reading: Reading::Position {
                    s: nalgebra::Vector3::new(0.001, 0.0, 0.0),
                    lookahead: outerloop::control::LookAhead::NONE,
                },
            });
        }
        let n = RobotFrame {
            ipoc: IPOC0 + k * 12,
            actual_joints: Some(q0),
            ..RobotFrame::default()
        }
        .encode(&mut rob)
        .unwrap();
        for d in frame_for(k, &rob[..n]) {
            out.push(core.on_robot(&d, &mut sen));
        }
    }
    (core, out)
}

#[test]
fn lost_duplicated_reordered_malformed_and_nan_frames_are_counted_never_fatal() {
    let mut rng = 12345u64;
    let mut held: Option<Vec<u8>> = None;
    let (core, handled) = drive(
        2000,
        |_, frame| {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let r = (rng >> 33) % 100;
            match r {
                0..=9 => Vec::new(),                             // 10 % lost
                10..=12 => vec![frame.to_vec(), frame.to_vec()], // duplicated
                13..=15 => {
                    // held back and delivered after the next one (reordered)
                    let prev = held.replace(frame.to_vec());
                    prev.into_iter().collect()
                }
                16 => vec![b"<Rob><IPOC>12".to_vec()],
                17 => {
                    let s = String::from_utf8(frame.to_vec()).unwrap();
                    vec![s.replacen("A3=\"", "A3=\"NaN", 1).into_bytes()]
                }
                _ => {
                    let mut v: Vec<Vec<u8>> = held.take().into_iter().collect();
                    v.insert(0, frame.to_vec());
                    v
                }
            }
        },
        None,
    );
    let st = core.stats();
    assert!(st.lost > 100, "{st:?}");
    assert!(st.duplicates > 20 && st.reordered > 10, "{st:?}");
    assert!(st.malformed > 20, "{st:?}");
    // Every new cycle was answered and none stopped the robot.
    let answered: Vec<_> = handled
        .iter()
        .filter_map(|h| match h {
            Handled::Answered { record, .. } => Some(*record),
            _ => None,
        })
        .collect();
    assert_eq!(answered.len() as u64, st.cycles);
    assert!(
        answered
            .iter()
            .all(|r| !matches!(r.verdict, Verdict::Stopping(_)))
    );
    assert!(
        answered
            .windows(2)
            .all(|w| w[1].k == w[0].k + 1 && w[1].ipoc > w[0].ipoc)
    );
}

#[test]
fn sensor_dropout_of_500_ms_predicts_then_brakes_to_hold() {
    let (_, handled) = drive(
        200,
        |_, f| vec![f.to_vec()],
        Some((600_000_000, 1_100_000_000)),
    );
    let recs: Vec<_> = handled
        .iter()
        .filter_map(|h| match h {
            Handled::Answered { record, .. } => Some(*record),
            _ => None,
        })
        .collect();
    assert_eq!(recs.len(), 200);
    let at = |t_ms: i64| recs.iter().find(|r| r.t_ns >= t_ms * 1_000_000).unwrap();
    assert_eq!(at(500).sensor, SensorState::Fresh);
    assert!(matches!(at(700).sensor, SensorState::Predicting { .. }));
    assert!(!matches!(at(700).verdict, Verdict::Stopping(_)));
    assert_eq!(at(1000).sensor, SensorState::Hold);
    assert!(matches!(
        at(1000).verdict,
        Verdict::Stopping(Cause::SensorLost)
    ));
    // Once stopped it stays stopped, even after the sensor returns, and comes to rest.
    let last = recs.last().unwrap();
    assert!(matches!(last.verdict, Verdict::Stopping(_)));
    let prev = &recs[recs.len() - 2];
    assert!(
        last.q_command
            .iter()
            .zip(&prev.q_command)
            .all(|(a, b)| (a - b).abs() < 1e-12)
    );
}

/// Settings with the following monitor on (the KRC1 loop's dead time and an approximate lag).
fn watched(cycle_ns: i64) -> DriverSettings {
    let mut cfg = DriverSettings::new("ImFree", cycle_ns);
    cfg.following = Some(outerloop_driver::pipeline::FollowingSettings {
        band: outerloop_driver::pipeline::FollowingBand::UpTo(outerloop::feedforward::LagModel {
            dead_time_cycles: 2,
            time_constant_s: 0.06,
            rms_error_rad: 0.0,
        }),
        tolerance: [0.5f64.to_radians(); DOF],
    });
    cfg
}

/// The simulated robot through the codec and the core, frames built by `frame` from
/// (k, q_actual, reference of the session); returns the records. `restart_at`: the robot's
/// session restarts there after 30 silent cycles with A1 moved by 30° (IPOC continues).
/// `stop_at`: the operator stops the run at that cycle.
fn session_run(
    cycles: u64,
    restart_at: Option<u64>,
    relative: bool,
    stop_at: Option<u64>,
) -> (DriverCore, Vec<CycleRecord>, Vec<Joints>) {
    let (s, sim, r) = scenario(cycles as f64 * 0.012);
    let robot = sim.robot.clone();
    // The example drive config's limits (half the robot's speed, 0.2 s to reach it).
    let limits = SafetyLimits {
        max_step: [0.5f64.to_radians(); DOF],
        max_total: [70f64.to_radians(); DOF],
        max_speed: robot.max_speed.map(|v| 0.5 * v),
        max_accel: robot.max_speed.map(|v| 0.5 * v / 0.2),
        workspace_min: [-3.0; 3],
        workspace_max: [3.0; 3],
    };
    let mut core = DriverCore::new(
        law(&s, &sim, r),
        Box::new(move |q0: &Joints| SafetyMonitor::new(robot.clone(), limits, q0)),
        SensorWatchdog::new(30_000_000, 300_000_000).unwrap(),
        0,
        watched(sim.plant.cycle_ns),
    )
    .unwrap();
    let mut stepper = sim.stepper();
    let mut start = stepper.actual();
    let mut command = start;
    let (mut rob, mut sen) = ([0u8; MAX_DATAGRAM], [0u8; MAX_DATAGRAM]);
    let mut recs = Vec::new();
    let mut commands = Vec::new();
    let mut shift = 0;
    let mut held = Vec::new();
    for k in 0..cycles {
        if stop_at == Some(k) {
            core.stop(Cause::Operator);
        }
        if restart_at == Some(k) {
            for _ in 0..30 {
                let _ = stepper.input();
                stepper.advance(&command);
            }
            let mut to = command;
            to[0] += 30f64.to_radians();
            stepper.rest_at(&to);
            start = to;
            command = to;
            shift += 30;
        }
        let input = stepper.input();
        for smp in input.samples {
            core.on_sensor(*smp);
        }
        let q = input.q_actual.unwrap();
        let n = RobotFrame {
            ipoc: IPOC0 + (k + shift) * 12,
            actual_joints: Some(q),
            setpoint_joints: Some(command),
            ..RobotFrame::default()
        }
        .encode(&mut rob)
        .unwrap();
        let handled = core.on_robot(&rob[..n], &mut sen);
        if let Handled::Held { len, ipoc } = handled {
            // A frame of the unconfirmed new session: answered, with zero correction.
            let f = SensorFrame::decode(&sen[..len]).unwrap();
            assert_eq!(f.ipoc, ipoc);
            assert_eq!(f.correction, Correction::Axis([0.0; DOF]), "{ipoc}");
            held.push(k);
        }
        if let Handled::Answered { len, record, .. } = handled {
            let Correction::Axis(ak) = SensorFrame::decode(&sen[..len]).unwrap().correction else {
                panic!()
            };
            command = if relative {
                std::array::from_fn(|j| command[j] + ak[j])
            } else {
                std::array::from_fn(|j| start[j] + ak[j])
            };
            recs.push(record);
        }
        commands.push(command);
        stepper.advance(&command);
    }
    // Only the frames of a new session before it is confirmed are held.
    let expected: Vec<u64> = restart_at.map_or(Vec::new(), |k| (k..k + 3).collect());
    assert_eq!(held, expected);
    (core, recs, commands)
}

#[test]
fn a_restarted_session_with_the_robot_moved_is_re_anchored_and_ramps_in() {
    let (core, recs, commands) = session_run(400, Some(150), false, None);
    assert_eq!(core.stats().sessions, 2, "{:?}", core.stats());
    assert_eq!(core.stats().rejected, 3, "{:?}", core.stats());
    // The robot's command never moves by more than the monitor's step cap in one cycle,
    // except across the operator's own 30° move.
    let worst = commands
        .windows(2)
        .enumerate()
        .filter(|(k, _)| *k + 1 != 150)
        .map(|(_, w)| (w[1][0] - w[0][0]).abs())
        .fold(0.0, f64::max);
    assert!(
        worst <= 0.5f64.to_radians() + 1e-9,
        "largest A1 step {worst} rad"
    );
    let stop = recs
        .iter()
        .find(|r| matches!(r.verdict, Verdict::Stopping(_)));
    assert!(stop.is_none(), "{stop:?}");
}

#[test]
fn relative_mode_is_caught_by_the_following_monitor_in_process() {
    let (_, recs, commands) = session_run(60, None, true, None);
    let k = recs
        .iter()
        .position(|r| {
            matches!(
                r.verdict,
                Verdict::Stopping(Cause::Following { relative: true, .. })
            )
        })
        .expect("not caught");
    // The band's ideal edge lets a run-away go one or two cycles longer than the old point
    // model did (caught at 10; now 11, A5 11.1° from the start against 9.5°); the issue's
    // measure, A1, stays within 5° of the start (2.5°).
    assert!(k <= 15, "caught at cycle {k}");
    let excursion = commands
        .iter()
        .map(|q| (q[0] - commands[0][0]).abs().to_degrees())
        .fold(0.0, f64::max);
    assert!(excursion < 5.0, "A1 {excursion}° from the start");
    // The same law on an absolute robot passes the monitor.
    let (_, recs, _) = session_run(400, None, false, None);
    assert!(
        recs.iter()
            .all(|r| !matches!(r.verdict, Verdict::Stopping(_)))
    );
    let worst = recs.iter().map(|r| r.following_error).fold(0.0, f64::max);
    assert!(worst < 0.5f64.to_radians(), "following error {worst}");
}

/// Issue 27: a stop holds across sessions. Stopped by the operator at cycle 50, the robot is
/// then moved 30° and its interface restarted (cycle 150): the new session starts stopped and
/// the robot stays where it was put; without the earlier stop the same restart drives on
/// (`a_restarted_session_with_the_robot_moved_is_re_anchored_and_ramps_in`).
#[test]
fn a_stop_holds_across_a_restarted_session() {
    let (core, recs, commands) = session_run(400, Some(150), false, Some(50));
    assert_eq!(core.stats().sessions, 2, "{:?}", core.stats());
    let after: Vec<_> = recs.iter().filter(|r| r.k >= 150).collect();
    assert!(!after.is_empty());
    assert!(
        after
            .iter()
            .all(|r| matches!(r.verdict, Verdict::Stopping(Cause::Operator))),
        "{:?}",
        after
            .iter()
            .find(|r| !matches!(r.verdict, Verdict::Stopping(_)))
    );
    // Held at the pose it was moved to: no command after the restart moves A1 by more than
    // the robot's own settling.
    let at_restart = commands[153][0];
    let drift = commands[153..]
        .iter()
        .map(|q| (q[0] - at_restart).abs())
        .fold(0.0, f64::max);
    assert!(drift < 1e-3, "A1 moved {drift} rad after the restart");
}

/// Issue 27: a robot in #RELATIVE that is stopped for another cause before the following
/// monitor has caught the mode (here the operator, at cycle 3) is not braked away: braking
/// with absolute corrections would be added up (48° on A1 against a third-party peer). The
/// monitor keeps judging while braking, sees the relative motion, and every later answer
/// carries zero increments; the console hears of it after the stop.
#[test]
fn a_relative_robot_stopped_for_another_cause_is_held_with_zero_increments() {
    let (mut core, recs, commands) = session_run(400, None, true, Some(3));
    let start = commands[0];
    let excursion = commands
        .iter()
        .map(|q| (q[0] - start[0]).abs().to_degrees())
        .fold(0.0, f64::max);
    assert!(excursion < 5.0, "A1 went {excursion}° from the start");
    assert!(core.holds_increments());
    let last = recs.last().unwrap();
    assert_eq!(last.ak, [0.0; 6], "{last:?}");
    assert_eq!(core.take_stop_cause(), Some(Cause::Operator));
    assert!(matches!(
        core.take_stop_cause(),
        Some(Cause::Following { relative: true, .. })
    ));
    assert_eq!(core.take_stop_cause(), None);
    // The same operator stop on an absolute robot brakes to rest and never holds increments.
    let (core, recs, _) = session_run(400, None, false, Some(3));
    assert!(!core.holds_increments());
    assert!(recs.iter().all(|r| r.ak != [0.0; 6] || r.k == 0));
}

#[test]
fn the_driver_cycle_allocates_nothing() {
    let (s, sim, r) = scenario(1.0);
    let mut core = DriverCore::new(
        law(&s, &sim, r),
        generous(sim.robot.clone()),
        SensorWatchdog::new(30_000_000, 300_000_000).unwrap(),
        0,
        watched(sim.plant.cycle_ns),
    )
    .unwrap();
    let (mut rob, mut sen) = ([0u8; MAX_DATAGRAM], [0u8; MAX_DATAGRAM]);
    let frame = |k: u64, rob: &mut [u8]| {
        RobotFrame {
            ipoc: IPOC0 + k * 12,
            actual_joints: Some(sim.q0),
            setpoint_joints: Some(sim.q0),
            delay: Some(0),
            ..RobotFrame::default()
        }
        .encode(rob)
        .unwrap()
    };
    for k in 0..10 {
        let n = frame(k, &mut rob);
        core.on_robot(&rob[..n], &mut sen);
    }
    let (allocs, ()) = alloc::allocations(|| {
        for k in 10..300 {
            let n = frame(k, &mut rob);
            core.on_robot(&rob[..n], &mut sen);
            if k % 50 == 0 {
                core.skip_late(&rob[..n]);
            }
        }
    });
    assert_eq!(allocs, 0);
}

/// A law that asks A1 to move twice the step limit every cycle.
struct Ramp {
    q: Joints,
    step: f64,
}

impl ControlLaw for Ramp {
    fn name(&self) -> &str {
        "ramp"
    }
    fn reset(&mut self, q0: &Joints, _t0_ns: i64) -> outerloop::Result<()> {
        self.q = *q0;
        Ok(())
    }
    fn step(
        &mut self,
        _input: &outerloop::control::CycleInput<'_>,
        output: &mut outerloop::control::CycleOutput,
    ) -> outerloop::Result<()> {
        self.q[0] += self.step;
        output.q_command = self.q;
        Ok(())
    }
}

/// An answer the robot counts late is not taken: the robot holds the command before it, and the
/// next command must be at most one step from *that* (before, it was two steps away: a late
/// answer doubled the step the robot saw, 0.52° against a 0.5° limit under load).
#[test]
fn after_a_late_answer_the_next_command_steps_from_what_the_robot_holds() {
    let (_, sim, _) = scenario(2.0);
    let robot = sim.robot.clone();
    let max_step = 0.5f64.to_radians();
    let limits = SafetyLimits {
        max_step: [max_step; DOF],
        max_total: [179f64.to_radians(); DOF],
        max_speed: [100.0; DOF],
        max_accel: [1e4; DOF],
        workspace_min: [-3.0; 3],
        workspace_max: [3.0; 3],
    };
    let mut core = DriverCore::new(
        Box::new(Ramp {
            q: sim.q0,
            step: 2.0 * max_step,
        }),
        Box::new(move |q0: &Joints| SafetyMonitor::new(robot.clone(), limits, q0)),
        // No sensor in this test: a watchdog that does not mind.
        SensorWatchdog::new(10_000_000_000, 20_000_000_000).unwrap(),
        0,
        DriverSettings::new("ImFree", sim.plant.cycle_ns),
    )
    .unwrap();
    let (mut rob, mut sen) = ([0u8; MAX_DATAGRAM], [0u8; MAX_DATAGRAM]);
    let start = sim.q0;
    let mut held = start;
    let mut delay = 0u32;
    let mut biggest = 0.0f64;
    let mut missed = 0;
    for k in 0..100u64 {
        let n = RobotFrame {
            ipoc: IPOC0 + k * 12,
            actual_joints: Some(held),
            setpoint_joints: Some(held),
            delay: Some(delay),
            ..RobotFrame::default()
        }
        .encode(&mut rob)
        .unwrap();
        let Handled::Answered { len, record, .. } = core.on_robot(&rob[..n], &mut sen) else {
            panic!("cycle {k} not answered")
        };
        assert!(
            !matches!(record.verdict, Verdict::Stopping(_)),
            "{k}: {:?}",
            record.verdict
        );
        let Correction::Axis(ak) = SensorFrame::decode(&sen[..len]).unwrap().correction else {
            panic!()
        };
        // Every 7th answer (and two in a row at 50, 51) arrives too late and is not taken.
        if k % 7 == 3 || k == 50 || k == 51 {
            delay += 1;
            missed += 1;
            continue;
        }
        let taken: Joints = std::array::from_fn(|j| start[j] + ak[j]);
        biggest = biggest.max((taken[0] - held[0]).abs());
        held = taken;
    }
    assert!(missed > 10);
    assert!(
        biggest <= max_step + 1e-9,
        "the robot saw a step of {:.4}° (limit 0.5°)",
        biggest.to_degrees()
    );
    // It still moved: the ramp was followed at the step limit between the late answers.
    let moved = (held[0] - start[0]).to_degrees();
    assert!(moved > 0.5 * 70.0, "moved {moved}°");
}
