//! The one run loop of every robot protocol: receive the robot's frame, hand it and the
//! sensors' samples to [`DriverCore`], answer, log — the same cycle for RSI and EGM over UDP
//! ([`crate::udp`]) and for UR over RTDE and its reverse interface
//! ([`crate::robots::ur::run`]). What differs between them is how a frame is received and an
//! answer sent, behind [`RobotInterface`]; the loop itself names no protocol.
//!
//! One cycle ([`drive`]): [`RobotInterface::receive`] (the newest frame, or why there is none
//! to answer, or why the run ends) → [`Sensors::drain`] (OLS1 datagrams and the in-process
//! feed onto the robot's time base) → the operator's stop → [`DriverCore::on_robot`] (decode,
//! session, law, monitors, encode) → [`RobotInterface::send`] → the log. After a stop has
//! braked to rest, the answers hold for `stop_frames` more frames (carrying the stop element if
//! one is configured), so that the controller ends the session itself before the driver falls
//! silent; an interface that [`holds until silent`](RobotInterface::HOLDS_UNTIL_SILENT) keeps
//! answering a monitor stop without a stop element until the robot falls silent.
//!
//! The caller's `log` callback gets every event; it must not block (push into a bounded channel
//! and write from another thread). The loop allocates nothing.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use outerloop::clock::{Alignment, ClockAligner};
use outerloop::control::SensorSample;
use outerloop::safety::Cause;

use crate::pipeline::{CycleRecord, DriverCore, Handled, Ignore, IpocUnit, SessionStart};
use crate::robots::kuka_rsi::RsiError;
use crate::sensors::ols1::{SensorMessage, Stamp};

/// Retries `f` while it fails with `EINTR` (a signal arrived during the call).
pub(crate) fn retry<T>(mut f: impl FnMut() -> std::io::Result<T>) -> std::io::Result<T> {
    loop {
        match f() {
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            r => return r,
        }
    }
}

/// One thing that happened, for the log. (Records inline: boxing would allocate in the cycle.)
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// An answered cycle and the time from receipt to answer, ns.
    Cycle(CycleRecord, u64),
    /// A session began (RSI_ON): the reference the corrections count from.
    Session(SessionStart),
    /// The IPOC unit, at the handshake.
    IpocUnit(IpocUnit),
    /// Robot frames never received before this IPOC.
    Lost {
        /// The IPOC after the gap.
        ipoc: u64,
        /// Frames missing.
        frames: u64,
    },
    /// A frame of an unconfirmed new session answered with a hold.
    Held {
        /// The IPOC.
        ipoc: u64,
    },
    /// A repeated IPOC answered again.
    Repeated {
        /// The IPOC.
        ipoc: u64,
    },
    /// A robot frame skipped because a newer one was queued (the driver was behind).
    Late {
        /// Its IPOC, if it decoded.
        ipoc: Option<u64>,
    },
    /// A robot datagram not answered.
    Ignored {
        /// Its IPOC, if it had one.
        ipoc: Option<u64>,
        /// Why.
        why: Ignore,
    },
    /// A datagram from another address than the robot's.
    Foreign(SocketAddr),
    /// The robot's IP sends from a new source port after its port fell silent (a restarted
    /// interface): adopted, its frames then start a session as any restart does.
    NewPort {
        /// The port given up.
        old: SocketAddr,
        /// The port adopted.
        new: SocketAddr,
    },
    /// A sensor message that did not decode.
    BadSensorMessage(RsiError),
    /// A sensor sample handed to the driver (logged beside the cycles).
    Sample(SensorSample),
    /// The monitor began to stop the robot.
    Stop {
        /// The IPOC of the cycle.
        ipoc: u64,
        /// Why.
        cause: Cause,
    },
}

/// How the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunEnd {
    /// No robot datagram for the configured silence.
    RobotSilent,
    /// The `stop` flag was raised (Ctrl-C, operator); the robot was braked first.
    Stopped,
    /// The `stop` flag was raised while no robot frame was being answered (before the first
    /// frame, or while the frames of an unconfirmed session were rejected, or the robot fell
    /// silent before braking completed): nothing was driven after the stop.
    StoppedUnanswered,
    /// A monitor stop braked to rest and the stop element was sent (RSI_MOVECORR ended).
    Halted,
    /// The law's motion completed and the robot came to rest (with the stop element sent, if
    /// one is configured).
    Finished,
    /// No frame from the robot within the connect timeout; the last foreign source seen, if any.
    NoRobot(Option<SocketAddr>),
}

/// A sensor sample from a bridge thread in this process, stamped on the monotonic clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeedSample {
    /// Sensor index.
    pub sensor: usize,
    /// The capture instant.
    pub captured: Instant,
    /// When the bridge received it.
    pub received: Instant,
    /// The reading.
    pub reading: outerloop::control::Reading,
}

/// A robot frame received this much later than the robot clock's envelope does not enter it
/// (a stall), ns.
const ROBOT_FRAME_MAX_AGE_NS: i64 = 50_000_000;

/// Signed nanoseconds from `from` to `to`.
fn signed_ns(from: Instant, to: Instant) -> i64 {
    match to.checked_duration_since(from) {
        Some(d) => d.as_nanos() as i64,
        None => -(from.duration_since(to).as_nanos() as i64),
    }
}

/// The sensor inputs of a robot loop: the OLS1 socket and the in-process feed, stamped onto
/// the robot's time base.
pub struct Sensors<'f> {
    socket: Option<UdpSocket>,
    buf: [u8; 512],
    feed: Option<&'f std::sync::mpsc::Receiver<FeedSample>>,
    /// Driver time of the last robot frame and when it arrived, to stamp sensor arrivals.
    clock: Option<(i64, Instant)>,
    /// The robot's clock against this PC's monotonic one, for the in-process feed: the lower
    /// envelope of the frames' (driver time, reception) (outerloop::clock), refitted per frame.
    epoch: Instant,
    robot_clock: ClockAligner,
    robot_clock_ok: bool,
}

/// A bind failure that names the socket and its address (the OS says only "Address already in
/// use").
pub(crate) fn bind_error(e: std::io::Error, what: &str, addr: SocketAddr) -> std::io::Error {
    std::io::Error::new(
        e.kind(),
        format!("cannot listen for the {what} on {addr}: {e}"),
    )
}

impl<'f> Sensors<'f> {
    /// Binds the OLS1 socket (if any).
    pub fn new(
        listen: Option<SocketAddr>,
        feed: Option<&'f std::sync::mpsc::Receiver<FeedSample>>,
    ) -> std::io::Result<Self> {
        let socket = match listen {
            Some(a) => {
                let s = UdpSocket::bind(a).map_err(|e| bind_error(e, "sensor (OLS1)", a))?;
                s.set_nonblocking(true)?;
                Some(s)
            }
            None => None,
        };
        Ok(Sensors {
            socket,
            buf: [0; 512],
            feed,
            clock: None,
            epoch: Instant::now(),
            robot_clock: ClockAligner::new(0, ROBOT_FRAME_MAX_AGE_NS, 1)
                .map_err(|e| std::io::Error::other(e.to_string()))?,
            robot_clock_ok: false,
        })
    }

    /// Hands every sample that has come since the last cycle to `core` (the robot frame of
    /// this cycle arrived at `received`).
    pub fn drain(&mut self, received: Instant, core: &mut DriverCore, log: &mut dyn FnMut(Event)) {
        if let Some(s) = &self.socket {
            while let Ok((m, _)) = retry(|| s.recv_from(&mut self.buf)) {
                match SensorMessage::decode(&self.buf[..m]) {
                    Ok(msg) => {
                        let arrival = self.clock.map_or(0, |(t, at)| {
                            t + received.duration_since(at).as_nanos() as i64
                        });
                        let capture = match msg.stamp {
                            Stamp::Age(a) => Some(arrival - a),
                            Stamp::Ipoc(i) => core.time_of_ipoc(i),
                        };
                        if let Some(capture_ns) = capture {
                            let sample = SensorSample {
                                sensor: msg.sensor,
                                capture_ns,
                                arrival_ns: arrival.max(capture_ns),
                                reading: msg.reading,
                            };
                            core.on_sensor(sample);
                            log(Event::Sample(sample));
                        }
                    }
                    Err(e) => log(Event::BadSensorMessage(e)),
                }
            }
        }
        if let Some(feed) = self.feed {
            while let Ok(f) = feed.try_recv() {
                let Some((t, at)) = self.clock else { continue };
                // On the robot's clock by the envelope of the frames' receptions (a frame
                // received late does not shift it), else by the last frame.
                let robot_time = |i: Instant| {
                    let local = signed_ns(self.epoch, i);
                    self.robot_clock
                        .to_sensor(local)
                        .filter(|_| self.robot_clock_ok)
                        .unwrap_or(t + signed_ns(at, i))
                };
                let capture_ns = robot_time(f.captured);
                let sample = SensorSample {
                    sensor: f.sensor,
                    capture_ns,
                    arrival_ns: robot_time(f.received).max(capture_ns),
                    reading: f.reading,
                };
                core.on_sensor(sample);
                log(Event::Sample(sample));
            }
        }
    }

    /// The frame with driver time `t_ns`, received at `received`, was answered: the time base
    /// for the next samples. After the answer went out, the robot clock's envelope is refitted
    /// (a late frame stays out of it; a clock that jumped falls back to the last frame until
    /// the envelope has started over).
    pub fn answered(&mut self, t_ns: i64, received: Instant) {
        self.clock = Some((t_ns, received));
        if self.feed.is_some() {
            self.robot_clock_ok = !matches!(
                self.robot_clock
                    .observe(t_ns, signed_ns(self.epoch, received)),
                Alignment::Future
            );
        }
    }
}

/// Logs an answered cycle: its session start and lost frames, the cycle, and the stop it
/// began, if any.
pub(crate) fn log_answered(
    core: &mut DriverCore,
    record: &CycleRecord,
    session: Option<SessionStart>,
    lost: u64,
    took_ns: u64,
    log: &mut dyn FnMut(Event),
) {
    if let Some(s) = session {
        log(Event::Session(s));
    }
    if lost > 0 {
        log(Event::Lost {
            ipoc: record.ipoc,
            frames: lost,
        });
    }
    log(Event::Cycle(*record, took_ns));
    if let Some(cause) = core.take_stop_cause() {
        log(Event::Stop {
            ipoc: record.ipoc,
            cause,
        });
    }
}

/// How a run whose command has braked to rest ends: the law's motion finished, the operator
/// stopped it, or a monitor stop halted it.
pub(crate) fn end_at_rest(core: &DriverCore, stop: &AtomicBool) -> RunEnd {
    if core.stop_cause() == Some(Cause::Finished) {
        RunEnd::Finished
    } else if stop.load(Ordering::Relaxed) {
        RunEnd::Stopped
    } else {
        RunEnd::Halted
    }
}

/// How a run ends when the robot falls silent after `stop_sent` answers asked the controller
/// to end the session: stopped by the operator, finished or halted once that request went
/// out, else plain silence. The core stops (robot silent) either way.
pub(crate) fn end_on_silence(core: &mut DriverCore, stop: &AtomicBool, stop_sent: u32) -> RunEnd {
    let finished = core.stop_cause() == Some(Cause::Finished);
    let at_rest = core.at_rest();
    core.stop(Cause::RobotSilent);
    if stop.load(Ordering::Relaxed) {
        if at_rest {
            RunEnd::Stopped
        } else {
            RunEnd::StoppedUnanswered
        }
    } else if stop_sent == 0 {
        RunEnd::RobotSilent
    } else if finished {
        RunEnd::Finished
    } else {
        RunEnd::Halted
    }
}

/// What [`RobotInterface::receive`] got.
pub enum Incoming {
    /// A robot frame of this length in the buffer, received at this instant.
    Frame(usize, Instant),
    /// Nothing to answer this time (a datagram of another address, a package without joints,
    /// the operator's stop while waiting); the loop receives again.
    Skip,
    /// The run ends.
    End(RunEnd),
}

/// What an answer is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Answer {
    /// A cycle of the session (robot frame `ipoc`).
    Cycle {
        /// The frame's IPOC.
        ipoc: u64,
    },
    /// The answer of a repeated frame, again.
    Repeat,
    /// A hold for a frame of an unconfirmed session.
    Hold,
}

/// What became of an answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// It went out.
    Sent,
    /// The interface does not send this kind (UR sends no holds: an extra message in the
    /// reverse stream would put every later set-point a cycle late).
    NotSent,
    /// The robot cannot take it: the run ends.
    End(RunEnd),
}

/// A robot connection as the run loop sees it: how a frame comes in and an answer goes out.
pub trait RobotInterface {
    /// Largest robot frame received.
    const MAX_FRAME: usize;
    /// Largest answer.
    const MAX_ANSWER: usize;
    /// At rest after a monitor stop without a stop element, answer until the robot falls
    /// silent instead of ending after `stop_frames` (RSI, EGM: the controller ends the
    /// session).
    const HOLDS_UNTIL_SILENT: bool;
    /// Log the robot clock's unit found at the handshake (RSI's IPOC, EGM's sequence clock;
    /// UR's clock is the controller's timestamp, whose unit is known).
    const REPORTS_CLOCK_UNIT: bool;

    /// Waits for the next robot frame to answer and copies it into `rx` (at most
    /// [`Self::MAX_FRAME`] bytes). `stop_sent` answers at rest have gone out so far.
    fn receive(
        &mut self,
        rx: &mut [u8],
        core: &mut DriverCore,
        stop: &AtomicBool,
        stop_sent: u32,
        log: &mut dyn FnMut(Event),
    ) -> std::io::Result<Incoming>;

    /// Sends `bytes`, the answer of kind `kind` to the frame last received.
    fn send(
        &mut self,
        kind: Answer,
        bytes: &[u8],
        core: &mut DriverCore,
        stop_sent: u32,
        log: &mut dyn FnMut(Event),
    ) -> std::io::Result<Outcome>;
}

/// The largest frame and answer of any interface.
const MAX_BUFFER: usize = 4096;

/// Runs `robot` until it ends the run, robot silence, a completed stop or `stop` (braking to
/// rest first); `sensors` are drained before every cycle.
pub fn drive<I: RobotInterface>(
    robot: &mut I,
    sensors: &mut Sensors<'_>,
    core: &mut DriverCore,
    stop: &AtomicBool,
    stop_frames: u32,
    log: &mut dyn FnMut(Event),
) -> std::io::Result<RunEnd> {
    let mut rx = [0u8; MAX_BUFFER];
    let mut tx = [0u8; MAX_BUFFER];
    let (rx, tx) = (&mut rx[..I::MAX_FRAME], &mut tx[..I::MAX_ANSWER]);
    // Answers sent at rest so far.
    let mut stop_sent = 0u32;
    let mut unit_logged = false;
    loop {
        let (n, received) = match robot.receive(rx, core, stop, stop_sent, log)? {
            Incoming::Frame(n, at) => (n, at),
            Incoming::Skip => continue,
            Incoming::End(end) => return Ok(end),
        };
        sensors.drain(received, core, log);
        if stop.load(Ordering::Relaxed) {
            core.stop(Cause::Operator);
        }
        match core.on_robot(&rx[..n], tx) {
            Handled::Answered {
                len,
                record,
                session,
                lost,
            } => {
                let kind = Answer::Cycle { ipoc: record.ipoc };
                if let Outcome::End(end) = robot.send(kind, &tx[..len], core, stop_sent, log)? {
                    return Ok(end);
                }
                let took = received.elapsed().as_nanos() as u64;
                sensors.answered(record.t_ns, received);
                if I::REPORTS_CLOCK_UNIT
                    && !unit_logged
                    && let Some(u) = core.ipoc_unit()
                {
                    unit_logged = true;
                    log(Event::IpocUnit(u));
                }
                log_answered(core, &record, session, lost, took, log);
                if core.at_rest() {
                    let end = end_at_rest(core, stop);
                    stop_sent += 1;
                    let waits = I::HOLDS_UNTIL_SILENT
                        && core.settings().stop_element.is_none()
                        && end == RunEnd::Halted;
                    if stop_sent > stop_frames && !waits {
                        return Ok(end);
                    }
                }
            }
            Handled::Repeated { len, ipoc } => {
                if let Outcome::End(end) =
                    robot.send(Answer::Repeat, &tx[..len], core, stop_sent, log)?
                {
                    return Ok(end);
                }
                log(Event::Repeated { ipoc });
            }
            Handled::Held { len, ipoc } => {
                match robot.send(Answer::Hold, &tx[..len], core, stop_sent, log)? {
                    Outcome::Sent => log(Event::Held { ipoc }),
                    Outcome::NotSent => log(Event::Ignored {
                        ipoc: Some(ipoc),
                        why: Ignore::Rejected,
                    }),
                    Outcome::End(end) => return Ok(end),
                }
            }
            Handled::Ignored { ipoc, why } => log(Event::Ignored { ipoc, why }),
        }
    }
}
