//! The shared driver core speaking ABB EGM, end to end without sockets: the simulator's robot
//! sends `EgmRobot` messages (its measured joints, EGM's states) and applies the absolute joint
//! set-points of the `EgmSensor` answers; the trajectory equals the in-process run of the same
//! law. EGM's states (stopped, motors off) are not answered and a restart re-anchors; lost and
//! malformed messages are counted, never fatal.

use outerloop::control::{ControlLaw, CycleInput, CycleOutput, Status};
use outerloop::kinematics::Joints;
use outerloop::safety::SensorWatchdog;
use outerloop_driver::pipeline::{DriverCore, DriverSettings, Handled, Ignore};
use outerloop_driver::robots::abb_egm::{
    self as egm, Egm, MCI_RUNNING, MCI_STOPPED, MOTORS_ON, MessageType, RobotMessage,
    decode_sensor, encode_robot,
};
use outerloop_sim::prelude::*;
use outerloop_sim::runner::Simulation;
use outerloop_sim::scenario::Scenario;

mod common;

/// The Fig. 5 cell at EGM's 4 ms.
fn scenario(duration_s: f64) -> (Scenario, Simulation, outerloop_sim::laws::ScenarioReference) {
    let mut s = Scenario::paper_cable();
    s.duration_s = duration_s;
    s.metrics.probe = false;
    s.plant.cycle_ms = 4.0;
    s.plant.substeps = 4;
    let b = s.build("<test>").unwrap();
    (s, b.sim, b.reference)
}

use common::{generous, scenario_eq6 as law};

fn core(s: &Scenario, sim: &Simulation, r: outerloop_sim::laws::ScenarioReference) -> DriverCore {
    DriverCore::with_protocol(
        Box::new(Egm::new(4)),
        law(s, sim, r),
        generous(sim.robot.clone()),
        SensorWatchdog::new(30_000_000, 300_000_000).unwrap(),
        0,
        DriverSettings::new("", sim.plant.cycle_ns),
    )
    .unwrap()
}

/// One `EgmRobot` of cycle `k` at joints `q`.
fn message(k: u64, q: Joints, mci: u8) -> Vec<u8> {
    let mut buf = [0u8; egm::MAX_DATAGRAM];
    let n = encode_robot(
        &RobotMessage {
            seqno: Some(k as u32),
            tm_ms: Some(1_000 + 4 * k as u32),
            mtype: MessageType::Data,
            feedback: Some(q),
            motor_state: MOTORS_ON,
            mci_state: mci,
            ..RobotMessage::default()
        },
        &mut buf,
    )
    .unwrap();
    buf[..n].to_vec()
}

/// The robot side of EGM wrapped as a law for the simulator's runner.
struct ThroughEgm {
    core: DriverCore,
    sen: [u8; egm::MAX_DATAGRAM],
}

impl ControlLaw for ThroughEgm {
    fn name(&self) -> &str {
        "through-egm"
    }
    fn reset(&mut self, _q0: &Joints, _t0: i64) -> outerloop::Result<()> {
        self.core.restart();
        Ok(())
    }
    fn step(&mut self, input: &CycleInput<'_>, output: &mut CycleOutput) -> outerloop::Result<()> {
        for s in input.samples {
            self.core.on_sensor(*s);
        }
        let q = input.q_actual.unwrap();
        let m = message(input.k, q, MCI_RUNNING);
        let Handled::Answered { len, .. } = self.core.on_robot(&m, &mut self.sen) else {
            panic!("cycle {} not answered", input.k);
        };
        let ans = decode_sensor(&self.sen[..len]).unwrap();
        assert_eq!(ans.mtype, MessageType::Correction);
        assert_eq!(ans.tm_ms, 1_000 + 4 * input.k as u32);
        output.q_command = ans.joints.unwrap();
        output.x_desired = self.core.law_output().x_desired;
        output.status = Status::Running;
        Ok(())
    }
}

#[test]
fn trajectory_through_egm_equals_the_in_process_run() {
    let (s, sim, r) = scenario(10.0);
    let mut direct = law(&s, &sim, r);
    let a = sim.run(direct.as_mut());
    let mut through = ThroughEgm {
        core: core(&s, &sim, r),
        sen: [0; egm::MAX_DATAGRAM],
    };
    let b = sim.run(&mut through);
    // The set-points travel in degrees: equal to the rounding of rad → deg → rad.
    common::assert_same_trajectory(&a, &b, 2400);
}

#[test]
fn egm_states_losses_and_garbage_are_survived() {
    let (s, sim, r) = scenario(1.0);
    let mut c = core(&s, &sim, r);
    let q0 = sim.q0;
    let mut sen = [0u8; egm::MAX_DATAGRAM];
    let mut answered = 0;
    let mut sessions = Vec::new();
    let mut cut = 0;
    for k in 0..600u64 {
        let m = match k {
            // EGM stopped (RAPID between EGMRunJoint calls): no joints for the core.
            200..=299 => message(k, q0, MCI_STOPPED),
            // Every 17th message lost, every 23rd cut short.
            _ if k % 17 == 5 => continue,
            _ if k % 23 == 7 => {
                cut += 1;
                message(k, q0, MCI_RUNNING)[..9].to_vec()
            }
            _ => message(k, q0, MCI_RUNNING),
        };
        match c.on_robot(&m, &mut sen) {
            Handled::Answered { len, session, .. } => {
                answered += 1;
                let a = decode_sensor(&sen[..len]).unwrap();
                assert!(a.joints.unwrap().iter().all(|v| v.is_finite()));
                if let Some(st) = session {
                    sessions.push((k, st.cause));
                }
            }
            Handled::Ignored { why, .. } => {
                // Rejected: the frames confirming a new session before it is adopted.
                assert!(
                    matches!(
                        why,
                        Ignore::MissingJoints | Ignore::Malformed(_) | Ignore::Rejected
                    ),
                    "{why:?}"
                );
            }
            Handled::Repeated { .. } | Handled::Held { .. } => {}
        }
    }
    let st = c.stats();
    // A message cut short is malformed, or (cut at a field boundary) valid protobuf without
    // its joints: either way not a cycle.
    assert_eq!(st.missing_joints + st.malformed, 100 + cut, "{st:?}");
    assert!(st.malformed >= 10 && st.lost >= 30, "{st:?}");
    assert!(answered > 400);
    // The first message starts a session; EGM running again after 0.4 s starts another once
    // three more frames confirm it (no single frame is adopted as a new session).
    assert_eq!(sessions.first().map(|s| s.0), Some(0));
    assert!(
        sessions.iter().any(|s| (300..310).contains(&s.0)),
        "{sessions:?}"
    );
}

/// A robot that sends no `tm`: its sequence number counts cycles, so time still runs right;
/// a message with neither is malformed.
#[test]
fn without_tm_the_sequence_number_is_the_clock() {
    let (s, sim, r) = scenario(1.0);
    let mut c = core(&s, &sim, r);
    let mut sen = [0u8; egm::MAX_DATAGRAM];
    let mut buf = [0u8; egm::MAX_DATAGRAM];
    let mut times = Vec::new();
    for k in 0..50u64 {
        let n = encode_robot(
            &RobotMessage {
                seqno: Some(7 + k as u32),
                tm_ms: None,
                mtype: MessageType::Data,
                feedback: Some(sim.q0),
                motor_state: MOTORS_ON,
                mci_state: MCI_RUNNING,
                ..RobotMessage::default()
            },
            &mut buf,
        )
        .unwrap();
        assert_eq!(egm::decode_robot(&buf[..n]).unwrap().tm_ms, None);
        if let Handled::Answered { record, .. } = c.on_robot(&buf[..n], &mut sen) {
            times.push(record.t_ns);
        }
    }
    assert_eq!(times.len(), 50);
    assert!(
        times.windows(2).all(|w| w[1] - w[0] == 4_000_000),
        "{times:?}"
    );
    // Neither tm nor seqno: refused as malformed.
    let bare = [0x0a, 0x02, 0x18, 0x02];
    assert!(matches!(
        c.on_robot(&bare, &mut sen),
        Handled::Ignored {
            why: Ignore::Malformed(_),
            ..
        }
    ));
}

/// One `EgmRobot` with its own header fields.
fn message_at(seqno: u32, tm_ms: u32, q: Joints) -> Vec<u8> {
    let mut buf = [0u8; egm::MAX_DATAGRAM];
    let n = encode_robot(
        &RobotMessage {
            seqno: Some(seqno),
            tm_ms: Some(tm_ms),
            mtype: MessageType::Data,
            feedback: Some(q),
            motor_state: MOTORS_ON,
            mci_state: MCI_RUNNING,
            ..RobotMessage::default()
        },
        &mut buf,
    )
    .unwrap();
    buf[..n].to_vec()
}

/// Issue 27: an EGM restart is the sequence number starting again at 0 — seen even when it
/// comes 40 ms later at the same pose (within the session gap, which the clock alone would
/// call the same session); and the 32-bit `tm` wrapping after 49.7 days is not a restart.
#[test]
fn egm_sequence_zero_starts_a_session_and_a_tm_wrap_does_not() {
    use outerloop_driver::pipeline::SessionCause;
    let (s, sim, r) = scenario(1.0);
    let q0 = sim.q0;
    let run = |frames: &[(u32, u32)]| {
        let mut c = core(&s, &sim, r);
        let mut starts = Vec::new();
        let mut sen = [0u8; egm::MAX_DATAGRAM];
        for (k, &(seq, tm)) in frames.iter().enumerate() {
            if let Handled::Answered {
                session: Some(st), ..
            } = c.on_robot(&message_at(seq, tm, q0), &mut sen)
            {
                starts.push((k, st.cause));
            }
        }
        (c, starts)
    };
    // 50 messages, 40 ms of silence, then EGM again from sequence 0, tm going on.
    let mut frames: Vec<(u32, u32)> = (0..50).map(|k| (k, 1_000 + 4 * k)).collect();
    frames.extend((0..20).map(|k| (k, 1_000 + 4 * 50 + 40 + 4 * k)));
    let (c, starts) = run(&frames);
    assert_eq!(starts.len(), 2, "{starts:?}");
    assert_eq!(starts[1].1, SessionCause::Declared, "{starts:?}");
    // Confirmed after confirm_frames more messages of the new sequence.
    assert_eq!(
        starts[1].0,
        50 + c.settings().confirm_frames as usize,
        "{starts:?}"
    );
    // tm runs through 2^32: one session, nothing rejected.
    let frames: Vec<(u32, u32)> = (0..60)
        .map(|k| (k + 1, (u32::MAX - 4 * 30).wrapping_add(4 * k)))
        .collect();
    let (c, starts) = run(&frames);
    assert_eq!(starts.len(), 1, "{starts:?}");
    assert_eq!(c.stats().rejected, 0, "{:?}", c.stats());
    assert_eq!(c.stats().cycles, 60, "{:?}", c.stats());
}

/// Over UR the frames of an unconfirmed new session get no answer: the reverse interface is a
/// stream the script reads one message per cycle, and a hold answer would put every later
/// set-point a cycle late (the UR procedure test then identified 105.6 ms instead of 94).
#[test]
fn over_ur_an_unconfirmed_session_is_not_answered() {
    use outerloop_driver::robots::ur::{State, Ur, encode_state};
    let (s, sim, r) = scenario(1.0);
    let mut c = DriverCore::with_protocol(
        Box::new(Ur {
            recipe: 1,
            read_timeout_ms: 100,
        }),
        law(&s, &sim, r),
        generous(sim.robot.clone()),
        SensorWatchdog::new(30_000_000, 300_000_000).unwrap(),
        0,
        DriverSettings::new("", sim.plant.cycle_ns),
    )
    .unwrap();
    let mut sen = [0u8; 64];
    let mut buf = [0u8; 256];
    let mut handled = Vec::new();
    // 50 cycles at 4 ms, 300 ms of silence, then the program plays again.
    for k in 0..60u32 {
        let t = if k < 50 { 4 * k } else { 4 * k + 300 };
        let n = encode_state(
            &State {
                recipe: 1,
                timestamp: 10.0 + f64::from(t) * 1e-3,
                actual_q: sim.q0,
                target_q: sim.q0,
                robot_mode: 7,
                safety_mode: 1,
                runtime_state: 2,
            },
            &mut buf,
        )
        .unwrap();
        handled.push(c.on_robot(&buf[..n], &mut sen));
    }
    let confirm = c.settings().confirm_frames as usize;
    for h in &handled[50..50 + confirm] {
        assert!(
            matches!(
                h,
                Handled::Ignored {
                    why: Ignore::Rejected,
                    ..
                }
            ),
            "{h:?}"
        );
    }
    assert!(
        matches!(
            handled[50 + confirm],
            Handled::Answered {
                session: Some(_),
                ..
            }
        ),
        "{:?}",
        handled[50 + confirm]
    );
}
