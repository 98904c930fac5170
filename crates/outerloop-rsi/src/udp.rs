//! The real-time loop over UDP: receive the robot's datagram, let [`DriverCore`] compute, answer
//! to the sender, all within the cycle. Sensor messages ([`crate::sensor_msg`]) arrive on a
//! second socket and are drained before each robot cycle.
//!
//! Datagrams from any address other than the configured robot's are dropped and counted. When
//! the robot falls silent for `silence` the loop ends cleanly, because there is nobody left to
//! answer. The caller's `log` callback gets every event; it must not block (push into a bounded
//! channel and write from another thread). The loop allocates nothing after its sockets are set
//! up.

use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use outerloop::control::SensorSample;
use outerloop::safety::Cause;

use crate::driver::{CycleRecord, DriverCore, Handled};
use crate::sensor_msg::{SensorMessage, Stamp};
use crate::{MAX_DATAGRAM, RsiError};

/// Where to listen and whom to accept.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UdpConfig {
    /// Address the robot sends to (the controller's `IP_NUMBER`/`PORT`).
    pub listen: SocketAddr,
    /// The only source address accepted for robot datagrams.
    pub robot_ip: IpAddr,
    /// Address sensor processes send [`SensorMessage`]s to (`None`: no sensor socket).
    pub sensor_listen: Option<SocketAddr>,
    /// Robot silence after which the loop ends (counted from the first robot frame).
    pub silence: Duration,
    /// How long to wait for the first robot frame (`None`: until it comes).
    pub connect_timeout: Option<Duration>,
}

/// One thing that happened, for the log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// An answered cycle and the time from receipt to answer, ns.
    Cycle(CycleRecord, u64),
    /// A repeated IPOC answered again.
    Repeated,
    /// A robot datagram refused (malformed or out of order).
    Ignored(Option<RsiError>),
    /// A datagram from another address.
    Rejected(SocketAddr),
    /// A sensor message that did not decode.
    BadSensorMessage(RsiError),
}

/// How the loop ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunEnd {
    /// No robot datagram for the configured silence.
    RobotSilent,
    /// The `stop` flag was raised (Ctrl-C, operator); the robot was braked first.
    Stopped,
}

/// Runs until robot silence or `stop`. On `stop` the monitor brakes first: the loop keeps
/// answering until the command is at rest, then returns.
pub fn run(
    cfg: &UdpConfig,
    core: &mut DriverCore,
    stop: &AtomicBool,
    log: &mut dyn FnMut(Event),
) -> std::io::Result<RunEnd> {
    let robot = UdpSocket::bind(cfg.listen)?;
    robot.set_read_timeout(cfg.connect_timeout)?;
    let mut connected = false;
    let sensor = match cfg.sensor_listen {
        Some(a) => {
            let s = UdpSocket::bind(a)?;
            s.set_nonblocking(true)?;
            Some(s)
        }
        None => None,
    };
    let mut rx = [0u8; MAX_DATAGRAM];
    let mut tx = [0u8; MAX_DATAGRAM];
    let mut sx = [0u8; 512];
    // Driver time of the last robot frame and when it arrived, to stamp sensor arrivals.
    let mut clock: Option<(i64, Instant)> = None;
    // While stopping: the previous command and how many cycles we have been braking.
    let mut braking: Option<([f64; 6], u32)> = None;
    loop {
        let (n, from) = match robot.recv_from(&mut rx) {
            Ok(x) => x,
            Err(e) if is_timeout(&e) => {
                core.stop(Cause::External);
                return Ok(RunEnd::RobotSilent);
            }
            Err(e) => return Err(e),
        };
        let received = Instant::now();
        if from.ip() != cfg.robot_ip {
            log(Event::Rejected(from));
            continue;
        }
        if !connected {
            connected = true;
            robot.set_read_timeout(Some(cfg.silence))?;
        }
        if let Some(s) = &sensor {
            while let Ok((m, _)) = s.recv_from(&mut sx) {
                match SensorMessage::decode(&sx[..m]) {
                    Ok(msg) => {
                        let arrival = clock.map_or(0, |(t, at)| {
                            t + received.duration_since(at).as_nanos() as i64
                        });
                        let capture = match msg.stamp {
                            Stamp::Age(a) => Some(arrival - a),
                            Stamp::Ipoc(i) => core.time_of_ipoc_ms(i),
                        };
                        if let Some(capture_ns) = capture {
                            core.on_sensor(SensorSample {
                                sensor: msg.sensor,
                                capture_ns,
                                arrival_ns: arrival.max(capture_ns),
                                reading: msg.reading,
                            });
                        }
                    }
                    Err(e) => log(Event::BadSensorMessage(e)),
                }
            }
        }
        if stop.load(Ordering::Relaxed) {
            core.stop(Cause::External);
        }
        match core.on_robot(&rx[..n], &mut tx) {
            Handled::Answered { len, record } => {
                robot.send_to(&tx[..len], from)?;
                let took = received.elapsed().as_nanos() as u64;
                clock = Some((record.t_ns, received));
                log(Event::Cycle(record, took));
                if stop.load(Ordering::Relaxed) {
                    // Return once the braking command has come to rest (or after 1000 cycles).
                    let (prev, cycles) = braking.unwrap_or((record.q_command, 0));
                    if (cycles > 0 && prev == record.q_command) || cycles >= 1000 {
                        return Ok(RunEnd::Stopped);
                    }
                    braking = Some((record.q_command, cycles + 1));
                }
            }
            Handled::Repeated { len } => {
                robot.send_to(&tx[..len], from)?;
                log(Event::Repeated);
            }
            Handled::Ignored(e) => log(Event::Ignored(e)),
        }
    }
}

/// The robot side of one cycle, for test peers: waits on `sock` until `deadline` for the answer
/// to the frame with `ipoc`; returns its axis correction (rad), or `None` if it came late or not
/// at all. Answers to other IPOCs and undecodable datagrams are skipped.
pub fn await_answer(
    sock: &UdpSocket,
    ipoc: u64,
    deadline: Instant,
    buf: &mut [u8],
) -> std::io::Result<Option<[f64; 6]>> {
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Ok(None);
        }
        sock.set_read_timeout(Some(left))?;
        match sock.recv_from(buf) {
            Ok((m, _)) => {
                if let Ok(f) = crate::SensorFrame::decode(&buf[..m])
                    && f.ipoc == ipoc
                    && let crate::Correction::Axis(ak) = f.correction
                {
                    return Ok(Some(ak));
                }
            }
            Err(e) if is_timeout(&e) => {
                return Ok(None);
            }
            Err(e) => return Err(e),
        }
    }
}

/// Whether a socket error is a read timeout (platforms report either kind).
pub fn is_timeout(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    )
}
