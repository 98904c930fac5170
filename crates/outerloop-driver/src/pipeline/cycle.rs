//! The steps of one robot frame inside [`DriverCore::on_robot`]: decode, sequence the
//! session, note what the robot took, step the law, judge, classify, start a session.

use std::ops::ControlFlow::{self, Break, Continue};

use outerloop::control::CycleInput;
use outerloop::kinematics::{DOF, Joints};
use outerloop::safety::{Cause, SensorState, Verdict};

use super::*;

impl DriverCore {
    /// Decodes a robot datagram into its frame and measured joints, or the answer to give.
    pub(super) fn decode_frame(
        &mut self,
        datagram: &[u8],
    ) -> ControlFlow<Handled, (RobotFrame, Joints)> {
        let frame = match self.protocol.decode(datagram) {
            Ok(f) => f,
            Err(e) => {
                self.stats.malformed += 1;
                return Break(Handled::Ignored {
                    ipoc: None,
                    why: Ignore::Malformed(e),
                });
            }
        };
        if let Some(d) = frame.delay {
            self.stats.robot_delay = d;
        }
        let Some(q_actual) = frame.actual_joints else {
            self.stats.missing_joints += 1;
            return Break(Handled::Ignored {
                ipoc: Some(frame.ipoc),
                why: Ignore::MissingJoints,
            });
        };
        Continue((frame, q_actual))
    }

    /// Places the frame in the robot's IPOC sequence: the session it starts (if any) and the
    /// frames lost before it, or the answer to give instead of a cycle (a repeated IPOC, a
    /// reordered frame, a frame of an unconfirmed new session).
    pub(super) fn sequence(
        &mut self,
        frame: &RobotFrame,
        q_actual: &Joints,
        answer: &mut [u8],
    ) -> ControlFlow<Handled, (Option<SessionStart>, u64)> {
        let mut session = None;
        let mut lost = 0;
        if self.base.is_none() {
            session = Some(self.start_session(frame, q_actual, SessionCause::First, 0));
        } else {
            if frame.ipoc == self.last_ipoc {
                self.stats.duplicates += 1;
                let (command, ak) = (self.last_command, self.last_ak);
                return Break(
                    match self
                        .protocol
                        .encode(frame.ipoc, &command, &ak, false, answer)
                    {
                        Ok(len) => Handled::Repeated {
                            len,
                            ipoc: frame.ipoc,
                        },
                        Err(e) => Handled::Ignored {
                            ipoc: Some(frame.ipoc),
                            why: Ignore::Malformed(e),
                        },
                    },
                );
            }
            if !self.handshake_done && frame.ipoc > self.last_ipoc && self.candidate.is_none() {
                self.handshake(frame.ipoc - self.last_ipoc);
            }
            let tpc = self.ticks_per_cycle().max(1);
            match self.classify(frame, q_actual, tpc) {
                Step::Continue { gap } => {
                    self.candidate = None;
                    lost = gap.saturating_sub(1);
                    self.stats.lost += lost;
                    if let Some(f) = self.following.as_mut() {
                        // The controller held the last correction through the lost frames.
                        f.advance(&self.last_command, lost);
                    }
                }
                Step::Reordered => {
                    self.stats.reordered += 1;
                    return Break(Handled::Ignored {
                        ipoc: Some(frame.ipoc),
                        why: Ignore::Reordered,
                    });
                }
                Step::Suspect(cause) => {
                    let c = match self.candidate {
                        Some(c) if frame.ipoc == c.last_ipoc + tpc => Candidate {
                            last_ipoc: frame.ipoc,
                            frames: c.frames + 1,
                            cause: c.cause,
                        },
                        _ => Candidate {
                            last_ipoc: frame.ipoc,
                            frames: 1,
                            cause,
                        },
                    };
                    if c.frames <= self.cfg.confirm_frames {
                        self.candidate = Some(c);
                        self.stats.rejected += 1;
                        if !self.protocol.holds_unconfirmed() {
                            return Break(Handled::Ignored {
                                ipoc: Some(frame.ipoc),
                                why: Ignore::Rejected,
                            });
                        }
                        return Break(
                            match self.protocol.encode(
                                frame.ipoc,
                                q_actual,
                                &[0.0; DOF],
                                false,
                                answer,
                            ) {
                                Ok(len) => Handled::Held {
                                    len,
                                    ipoc: frame.ipoc,
                                },
                                Err(e) => Handled::Ignored {
                                    ipoc: Some(frame.ipoc),
                                    why: Ignore::Malformed(e),
                                },
                            },
                        );
                    }
                    self.candidate = None;
                    // Time goes on: by the robot's clock when it went forward.
                    let t = if frame.ipoc > self.last_ipoc {
                        self.time_of(frame.ipoc).unwrap_or(0)
                    } else {
                        self.time_of(self.last_ipoc).unwrap_or(0) + self.cfg.cycle_ns
                    };
                    session = Some(self.start_session(frame, q_actual, c.cause, t));
                }
            }
        }
        Continue((session, lost))
    }

    /// The IPOC and `Delay` of a frame taken into the session (`started`: it began one): an
    /// answer the robot counted late was not taken, and the next command steps from the one it
    /// holds.
    pub(super) fn note_taken(&mut self, frame: &RobotFrame, started: bool, lost: u64) {
        if !started {
            self.last_ipoc = frame.ipoc;
        }
        // An answer the robot counted late (its `Delay` went up by more than the frames lost on
        // the way here, which it counts too) was not taken: it holds the command of the last
        // answer it took, and the next command must step from there.
        if !started {
            let counted = match (frame.delay, self.last_delay) {
                (Some(now), Some(before)) if now > before => u64::from(now - before),
                _ => 0,
            };
            if counted > lost {
                if let Some(m) = self.monitor.as_mut() {
                    m.held_at(&self.taken);
                }
            } else {
                self.taken = self.last_command;
            }
        }
        if frame.delay.is_some() {
            self.last_delay = frame.delay;
        }
    }

    /// Delivers the samples that arrived by now and steps the law at `t_ns`; whether it failed.
    pub(super) fn step_law(&mut self, t_ns: i64, q_actual: &Joints) -> bool {
        let q_actual = *q_actual;
        // Deliver the samples that have arrived by now, in arrival order.
        let mut n = 0;
        for i in 0..self.n_pending {
            if let Some(s) = self.pending[i].take() {
                if s.sensor == self.sensor {
                    self.watchdog.sample(s.arrival_ns);
                }
                self.batch[n] = s;
                n += 1;
            }
        }
        self.n_pending = 0;
        let samples = &mut self.batch[..n];
        samples.sort_unstable_by_key(|s| (s.arrival_ns, s.sensor, s.capture_ns));
        let input = CycleInput {
            k: self.stats.cycles,
            t_ns,
            q_actual: Some(q_actual),
            samples,
        };
        self.law.step(&input, &mut self.out).is_err()
            || self.out.q_command.iter().any(|v| !v.is_finite())
    }

    /// The safety verdict on the law's request: the following monitor, lateness, the law's
    /// failure or end, and the sensor watchdog stop the monitor, which shapes the command.
    /// Returns the command, the verdict, the sensor state, the following error and the
    /// following monitor's own finding.
    pub(super) fn judge(
        &mut self,
        q_actual: &Joints,
        q_request: &Joints,
        t_ns: i64,
        law_failed: bool,
    ) -> (Joints, Verdict, SensorState, f64, Option<Cause>) {
        let q_actual = *q_actual;
        let sensor = self.watchdog.state(t_ns);
        // The robot must be where the commands so far should have brought it.
        let following = self.following.as_ref().and_then(|f| f.check(&q_actual));
        let following_error = self
            .following
            .as_ref()
            .map_or(f64::NAN, |f| f.error(&q_actual));
        let late = (self.late_run >= self.cfg.max_late_cycles).then_some(Cause::Late {
            cycles: self.late_run,
        });
        self.late_run = 0;
        let (q_command, verdict) = match self.monitor.as_mut() {
            Some(m) => {
                let external = following.or(late).or(if law_failed {
                    Some(Cause::LawFailed)
                } else if self.law.finished() {
                    Some(Cause::Finished)
                } else if sensor == SensorState::Hold {
                    Some(Cause::SensorLost)
                } else {
                    None
                });
                if let Some(c) = external {
                    m.stop(c);
                }
                m.step(q_request, self.cfg.cycle_ns as f64 * 1e-9)
            }
            None => (self.reference, Verdict::Stopping(Cause::StartPose)),
        };
        (q_command, verdict, sensor, following_error, following)
    }

    /// The first IPOC step of the run fixes or checks the unit.
    pub(super) fn handshake(&mut self, step: u64) {
        self.handshake_done = true;
        let cycle_ms = (self.cfg.cycle_ns / 1_000_000) as u64;
        if self.unit.is_none() {
            self.unit = Some(if step == 1 && cycle_ms != 1 {
                IpocUnit::Cycle
            } else {
                IpocUnit::Ms
            });
        }
        let expected = self.ticks_per_cycle();
        if step != expected
            && let Some(m) = self.monitor.as_mut()
        {
            m.stop(Cause::Handshake { step, expected });
        }
    }

    pub(super) fn classify(&self, frame: &RobotFrame, q_actual: &Joints, tpc: u64) -> Step {
        // A frame that continues an unconfirmed new sequence belongs to it (a declared session
        // start may continue the old clock, and its next frames look like the old session's).
        if let Some(c) = self.candidate
            && frame.ipoc == c.last_ipoc + tpc
        {
            return Step::Suspect(c.cause);
        }
        if frame.session_start {
            return Step::Suspect(SessionCause::Declared);
        }
        if frame.ipoc < self.last_ipoc {
            return if self.last_ipoc - frame.ipoc <= REORDER_WINDOW * tpc {
                Step::Reordered
            } else {
                Step::Suspect(SessionCause::IpocBack)
            };
        }
        let gap = (frame.ipoc - self.last_ipoc).div_ceil(tpc);
        if gap < 2 {
            return Step::Continue { gap };
        }
        if let (Some(now), Some(before)) = (frame.delay, self.last_delay)
            && now < before
        {
            return Step::Suspect(SessionCause::DelayReset);
        }
        if let Some(f) = &self.following {
            // Where the robot should be after holding the last command through the gap.
            let mut expect = *f;
            expect.advance(&self.last_command, gap - 1);
            if expect.check(q_actual).is_some() {
                return Step::Suspect(SessionCause::Moved);
            }
        }
        if gap > self.cfg.session_gap_cycles {
            // The controller counts every unanswered frame; if it did, it is the same session.
            let counted = match (frame.delay, self.last_delay) {
                (Some(now), Some(before)) => u64::from(now - before) + 1 >= gap,
                _ => false,
            };
            if !counted {
                return Step::Suspect(SessionCause::IpocGap(gap));
            }
        }
        Step::Continue { gap }
    }

    pub(super) fn start_session(
        &mut self,
        frame: &RobotFrame,
        q_actual: &Joints,
        cause: SessionCause,
        t_ns: i64,
    ) -> SessionStart {
        let (reference, setpoint) = match (self.cfg.ak_reference, frame.setpoint_joints) {
            (AkReference::Actual, _) | (_, None) => (*q_actual, false),
            (_, Some(sp)) => (sp, true),
        };
        let first = self.base.is_none();
        self.base = Some((frame.ipoc, t_ns));
        self.last_ipoc = frame.ipoc;
        self.reference = reference;
        self.last_command = reference;
        self.last_ak = [0.0; DOF];
        self.taken = reference;
        self.stats.sessions += 1;
        self.stop_reported = false;
        let mut monitor = (self.cfg.ak_reference != AkReference::Setpoint || setpoint)
            .then(|| (self.make_monitor)(&reference).ok())
            .flatten();
        if self.law.reset(q_actual, t_ns).is_err() {
            monitor = None;
        }
        // A stop holds across sessions: a controller that restarts the interface after a stop
        // finds the robot held where it stands until the operator restarts the driver.
        if let (Some(m), Some(c)) = (monitor.as_mut(), self.latched) {
            m.stop(c);
        }
        self.monitor = monitor;
        if let Some(f) = self.following.as_mut() {
            f.reset(q_actual);
        }
        if first {
            // The prediction window also covers the wait for the first sample.
            self.watchdog.sample(0);
        }
        SessionStart {
            ipoc: frame.ipoc,
            cause,
            reference,
            setpoint,
        }
    }
}

/// How a frame relates to the current session.
pub(super) enum Step {
    /// Next in the sequence after `gap` cycles (1: none lost).
    Continue { gap: u64 },
    /// Older than the newest.
    Reordered,
    /// Possibly a new session.
    Suspect(SessionCause),
}
