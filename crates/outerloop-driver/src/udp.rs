//! The real-time loop over UDP: receive the robot's datagram, let [`DriverCore`] compute, answer
//! to the sender, all within the cycle. Sensor messages ([`crate::sensors::ols1`]) arrive on a
//! second socket and are drained before each robot cycle.
//!
//! - **Source.** Only the configured robot IP and port are accepted; the port is learned from the
//!   first frame unless configured. Other datagrams are counted as foreign and logged.
//! - **Signals.** Every socket call is retried on `EINTR`, so Ctrl-C, SIGTERM and
//!   SIGSTOP/SIGCONT never end the loop; the caller's `stop` flag brakes to rest first.
//! - **Stalls.** When the driver falls behind (a stall, a long page fault) and finds several
//!   robot frames queued, only the newest is answered; the older ones are counted as late
//!   ([`DriverCore::skip_late`]). After `max_late_cycles` late frames in a row the monitor brakes.
//! - **End.** Robot silence for `silence` (counted from the last answered frame: frames of an
//!   unconfirmed session do not count) ends the loop, because there is nobody left to answer;
//!   so does a connect timeout, which also fires while only foreign traffic arrives. After a
//!   stop has braked to rest, the answers hold (carrying the stop element, if configured) for
//!   up to `stop_frames` frames so that the controller ends the session itself (RSI_MOVECORR,
//!   EGM's convergence). The operator's stop ends the loop within [`STOP_WAIT`] when no frame
//!   is being answered.
//!
//! - **In-process sensors.** A bridge thread in the same process (the ROS 2 bridge) hands samples
//!   over through a bounded channel of [`FeedSample`]s stamped with [`Instant`]s; the loop maps
//!   them onto the robot's time base by the last robot frame (its driver time and when it
//!   arrived), so their capture instants are exact to that frame's reception jitter.
//!
//! The caller's `log` callback gets every event; it must not block (push into a bounded channel
//! and write from another thread). The loop allocates nothing after its sockets are set up.

use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use outerloop::clock::{Alignment, ClockAligner};
use outerloop::control::SensorSample;
use outerloop::safety::Cause;

use crate::pipeline::{CycleRecord, DriverCore, Handled, Ignore, IpocUnit, SessionStart};
use crate::robots::kuka_rsi::{MAX_DATAGRAM, RsiError};
use crate::sensors::ols1::{SensorMessage, Stamp};

mod socket;

use socket::{Received, receive, retry};
pub use socket::{
    STOP_WAIT, await_answer, await_answer_frame, await_answer_with, enable_receive_stamps,
    is_timeout, wait_until,
};

/// Where to listen and whom to accept.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UdpConfig {
    /// Address the robot sends to (the controller's `IP_NUMBER`/`PORT`).
    pub listen: SocketAddr,
    /// The only source address accepted for robot datagrams.
    pub robot_ip: IpAddr,
    /// The only source port accepted (`None`: learned from the first frame).
    pub robot_port: Option<u16>,
    /// A learned port is given up for a new one of the robot's IP when it has been silent this
    /// long (a restarted controller interface may send from a new port: abb_libegm answers
    /// each datagram's source, a KRC is reported to take a new port per RSI session); the new
    /// port's frames then go through the session check of any restart. `None`: never (as with
    /// a configured `robot_port`).
    pub new_port_after: Option<Duration>,
    /// Address sensor processes send [`SensorMessage`]s to (`None`: no sensor socket).
    pub sensor_listen: Option<SocketAddr>,
    /// Robot silence after which the loop ends (counted from the last answered frame).
    pub silence: Duration,
    /// How long to wait for the first robot frame (`None`: until it comes).
    pub connect_timeout: Option<Duration>,
    /// Poll the robot socket in a busy loop instead of sleeping: saves the wake-up latency of
    /// every cycle at the price of a whole core (pin the thread to an isolated one).
    pub busy_poll: bool,
    /// Frames answered at rest after a stop (with the stop element, if configured), before the
    /// loop returns (the controller should end the session and fall silent before).
    pub stop_frames: u32,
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
/// the robot's time base (shared by the UDP and the UR loops).
pub(crate) struct Sensors<'f> {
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
    pub(crate) fn new(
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
    pub(crate) fn drain(
        &mut self,
        received: Instant,
        core: &mut DriverCore,
        log: &mut dyn FnMut(Event),
    ) {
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
    pub(crate) fn answered(&mut self, t_ns: i64, received: Instant) {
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
/// began, if any (shared by the UDP and the UR loops).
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
/// stopped it, or a monitor stop halted it (shared by the UDP and the UR loops).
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

/// [`run_with_feed`] without an in-process sensor feed.
pub fn run(
    cfg: &UdpConfig,
    core: &mut DriverCore,
    stop: &AtomicBool,
    log: &mut dyn FnMut(Event),
) -> std::io::Result<RunEnd> {
    run_with_feed(cfg, core, stop, None, log)
}

/// Runs until robot silence or `stop`. On `stop` the monitor brakes first: the loop keeps
/// answering until the command is at rest, then returns.
/// Samples from `feed` (a bridge thread's bounded channel) are drained before each cycle like
/// those of the sensor socket; before the first robot frame there is no time base and they
/// are dropped.
pub fn run_with_feed(
    cfg: &UdpConfig,
    core: &mut DriverCore,
    stop: &AtomicBool,
    feed: Option<&std::sync::mpsc::Receiver<FeedSample>>,
    log: &mut dyn FnMut(Event),
) -> std::io::Result<RunEnd> {
    let robot = UdpSocket::bind(cfg.listen).map_err(|e| bind_error(e, "robot", cfg.listen))?;
    robot.set_nonblocking(true)?;
    let mut sensors = Sensors::new(cfg.sensor_listen, feed)?;
    let mut rx = [0u8; MAX_DATAGRAM];
    let mut next = [0u8; MAX_DATAGRAM];
    let mut tx = [0u8; MAX_DATAGRAM];
    let mut source: Option<SocketAddr> = cfg.robot_port.map(|p| SocketAddr::new(cfg.robot_ip, p));
    let mut connected = false;
    let mut foreign_seen: Option<SocketAddr> = None;
    let mut unit_logged = false;
    let accept = |from: &SocketAddr, source: &Option<SocketAddr>| {
        from.ip() == cfg.robot_ip && source.is_none_or(|s| s.port() == from.port())
    };
    let connect_deadline = cfg.connect_timeout.map(|t| Instant::now() + t);
    let mut last_accepted = Instant::now();
    // Frames answered with the stop element so far.
    let mut stop_sent = 0u32;
    // When the operator's stop was first seen, and the last answered frame.
    let (mut stop_since, mut answered_at): (Option<Instant>, Option<Instant>) = (None, None);
    loop {
        let deadline = if connected {
            Some(last_accepted + cfg.silence)
        } else {
            connect_deadline
        };
        // The operator's stop ends the run within STOP_WAIT when no frame is being answered
        // (before the first frame, frames rejected): there is nothing to brake.
        if stop.load(Ordering::Relaxed) {
            let since = *stop_since.get_or_insert_with(Instant::now);
            if since.elapsed() >= STOP_WAIT && answered_at.is_none_or(|a| a < since) {
                core.stop(Cause::Operator);
                return Ok(RunEnd::StoppedUnanswered);
            }
        }
        let (mut n, from) = match receive(&robot, &mut rx, cfg.busy_poll, deadline, stop)? {
            Received::Datagram(n, from) => (n, from),
            Received::Stop => continue,
            Received::Deadline if !connected => {
                core.stop(Cause::RobotSilent);
                return Ok(RunEnd::NoRobot(foreign_seen));
            }
            Received::Deadline => return Ok(end_on_silence(core, stop, stop_sent)),
        };
        let received = Instant::now();
        // A new port of the robot's IP, after the learned one fell silent: adopted (never while
        // the old one still sends, never for a configured port).
        if let (Some(old), Some(quiet), true) = (source, cfg.new_port_after, connected)
            && cfg.robot_port.is_none()
            && from.ip() == cfg.robot_ip
            && from.port() != old.port()
            && last_accepted.elapsed() >= quiet
        {
            source = Some(from);
            log(Event::NewPort { old, new: from });
        }
        if !accept(&from, &source) {
            core.count_foreign();
            foreign_seen = Some(from);
            log(Event::Foreign(from));
            continue;
        }
        source.get_or_insert(from);
        if !connected {
            connected = true;
            last_accepted = received;
        }
        // Behind? Answer only the newest queued frame; the older ones are late.
        loop {
            match retry(|| robot.recv_from(&mut next)) {
                Ok((m, f)) if accept(&f, &source) => {
                    core.skip_late(&rx[..n]);
                    log(Event::Late {
                        ipoc: core.clock_of(&rx[..n]),
                    });
                    rx[..m].copy_from_slice(&next[..m]);
                    n = m;
                }
                Ok((_, f)) => {
                    core.count_foreign();
                    foreign_seen = Some(f);
                    log(Event::Foreign(f));
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) => return Err(e),
            }
        }
        sensors.drain(received, core, log);
        if stop.load(Ordering::Relaxed) {
            core.stop(Cause::Operator);
        }
        match core.on_robot(&rx[..n], &mut tx) {
            Handled::Answered {
                len,
                record,
                session,
                lost,
            } => {
                retry(|| robot.send_to(&tx[..len], from))?;
                // Only an answered frame renews the silence timer: a stream of rejected
                // frames (an unconfirmed session) ends as silence does.
                last_accepted = received;
                answered_at = Some(received);
                let took = received.elapsed().as_nanos() as u64;
                sensors.answered(record.t_ns, received);
                if !unit_logged && let Some(u) = core.ipoc_unit() {
                    unit_logged = true;
                    log(Event::IpocUnit(u));
                }
                log_answered(core, &record, session, lost, took, log);
                if core.at_rest() {
                    // At rest the answers hold for `stop_frames` more cycles (carrying the
                    // stop element if one is configured), so that the controller ends the
                    // session itself (RSI_MOVECORR's stop element, EGM's convergence) before
                    // the driver falls silent: ending at once raised a communication timeout
                    // on an EGM controller. A monitor stop without a stop element holds until
                    // the robot falls silent.
                    let end = end_at_rest(core, stop);
                    stop_sent += 1;
                    let waits = core.settings().stop_element.is_none() && end == RunEnd::Halted;
                    if stop_sent > cfg.stop_frames && !waits {
                        return Ok(end);
                    }
                }
            }
            Handled::Repeated { len, ipoc } => {
                retry(|| robot.send_to(&tx[..len], from))?;
                last_accepted = received;
                log(Event::Repeated { ipoc });
            }
            Handled::Held { len, ipoc } => {
                // Answered, but not a cycle of the session: the silence timer is not renewed.
                retry(|| robot.send_to(&tx[..len], from))?;
                log(Event::Held { ipoc });
            }
            Handled::Ignored { ipoc, why } => log(Event::Ignored { ipoc, why }),
        }
    }
}
