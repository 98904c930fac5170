//! The robot over UDP (KUKA RSI, ABB EGM) for the run loop ([`crate::run`]): receive the
//! robot's datagram, let [`DriverCore`] compute, answer to the sender, all within the cycle.
//! Sensor messages ([`crate::sensors::ols1`]) arrive on a second socket and are drained before
//! each robot cycle.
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

use outerloop::safety::Cause;

use crate::pipeline::DriverCore;
use crate::robots::kuka_rsi::MAX_DATAGRAM;
use crate::run::{
    Answer, Incoming, Outcome, RobotInterface, Sensors, bind_error, drive, end_on_silence, retry,
};
pub use crate::run::{Event, FeedSample, RunEnd};

mod socket;

use socket::{Received, receive};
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
    /// Address sensor processes send [`crate::sensors::ols1::SensorMessage`]s to (`None`: no sensor socket).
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
    let socket = UdpSocket::bind(cfg.listen).map_err(|e| bind_error(e, "robot", cfg.listen))?;
    socket.set_nonblocking(true)?;
    let mut sensors = Sensors::new(cfg.sensor_listen, feed)?;
    let mut robot = UdpRobot {
        cfg,
        socket,
        next: [0; MAX_DATAGRAM],
        source: cfg.robot_port.map(|p| SocketAddr::new(cfg.robot_ip, p)),
        from: None,
        connected: false,
        foreign_seen: None,
        connect_deadline: cfg.connect_timeout.map(|t| Instant::now() + t),
        last_accepted: Instant::now(),
        received: Instant::now(),
        stop_since: None,
        answered_at: None,
    };
    drive(&mut robot, &mut sensors, core, stop, cfg.stop_frames, log)
}

/// The robot over UDP (RSI, EGM): the source filter, the newest queued frame, the silence and
/// connect deadlines, the operator's stop while nothing is answered.
struct UdpRobot<'c> {
    cfg: &'c UdpConfig,
    socket: UdpSocket,
    /// A queued datagram read while looking for the newest.
    next: [u8; MAX_DATAGRAM],
    /// The robot's address (its port learned from the first frame unless configured).
    source: Option<SocketAddr>,
    /// Where the frame being answered came from.
    from: Option<SocketAddr>,
    connected: bool,
    foreign_seen: Option<SocketAddr>,
    connect_deadline: Option<Instant>,
    /// The last answered frame's reception (the silence timer).
    last_accepted: Instant,
    /// The reception of the frame being answered.
    received: Instant,
    /// When the operator's stop was first seen, and the last answered frame.
    stop_since: Option<Instant>,
    answered_at: Option<Instant>,
}

impl UdpRobot<'_> {
    fn accept(&self, from: &SocketAddr) -> bool {
        from.ip() == self.cfg.robot_ip && self.source.is_none_or(|s| s.port() == from.port())
    }

    fn foreign(&mut self, from: SocketAddr, core: &mut DriverCore, log: &mut dyn FnMut(Event)) {
        core.count_foreign();
        self.foreign_seen = Some(from);
        log(Event::Foreign(from));
    }
}

impl RobotInterface for UdpRobot<'_> {
    const MAX_FRAME: usize = MAX_DATAGRAM;
    const MAX_ANSWER: usize = MAX_DATAGRAM;
    const HOLDS_UNTIL_SILENT: bool = true;
    const REPORTS_CLOCK_UNIT: bool = true;

    fn receive(
        &mut self,
        rx: &mut [u8],
        core: &mut DriverCore,
        stop: &AtomicBool,
        stop_sent: u32,
        log: &mut dyn FnMut(Event),
    ) -> std::io::Result<Incoming> {
        let cfg = self.cfg;
        let deadline = if self.connected {
            Some(self.last_accepted + cfg.silence)
        } else {
            self.connect_deadline
        };
        // The operator's stop ends the run within STOP_WAIT when no frame is being answered
        // (before the first frame, frames rejected): there is nothing to brake.
        if stop.load(Ordering::Relaxed) {
            let since = *self.stop_since.get_or_insert_with(Instant::now);
            if since.elapsed() >= STOP_WAIT && self.answered_at.is_none_or(|a| a < since) {
                core.stop(Cause::Operator);
                return Ok(Incoming::End(RunEnd::StoppedUnanswered));
            }
        }
        let (mut n, from) = match receive(&self.socket, rx, cfg.busy_poll, deadline, stop)? {
            Received::Datagram(n, from) => (n, from),
            Received::Stop => return Ok(Incoming::Skip),
            Received::Deadline if !self.connected => {
                core.stop(Cause::RobotSilent);
                return Ok(Incoming::End(RunEnd::NoRobot(self.foreign_seen)));
            }
            Received::Deadline => return Ok(Incoming::End(end_on_silence(core, stop, stop_sent))),
        };
        let received = Instant::now();
        // A new port of the robot's IP, after the learned one fell silent: adopted (never while
        // the old one still sends, never for a configured port).
        if let (Some(old), Some(quiet), true) = (self.source, cfg.new_port_after, self.connected)
            && cfg.robot_port.is_none()
            && from.ip() == cfg.robot_ip
            && from.port() != old.port()
            && self.last_accepted.elapsed() >= quiet
        {
            self.source = Some(from);
            log(Event::NewPort { old, new: from });
        }
        if !self.accept(&from) {
            self.foreign(from, core, log);
            return Ok(Incoming::Skip);
        }
        self.source.get_or_insert(from);
        if !self.connected {
            self.connected = true;
            self.last_accepted = received;
        }
        // Behind? Answer only the newest queued frame; the older ones are late.
        loop {
            match retry(|| self.socket.recv_from(&mut self.next)) {
                Ok((m, f)) if self.accept(&f) => {
                    core.skip_late(&rx[..n]);
                    log(Event::Late {
                        ipoc: core.clock_of(&rx[..n]),
                    });
                    rx[..m].copy_from_slice(&self.next[..m]);
                    n = m;
                }
                Ok((_, f)) => self.foreign(f, core, log),
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) => return Err(e),
            }
        }
        self.from = Some(from);
        self.received = received;
        Ok(Incoming::Frame(n, received))
    }

    fn send(
        &mut self,
        kind: Answer,
        bytes: &[u8],
        _core: &mut DriverCore,
        _stop_sent: u32,
        _log: &mut dyn FnMut(Event),
    ) -> std::io::Result<Outcome> {
        let Some(to) = self.from else {
            return Ok(Outcome::NotSent);
        };
        retry(|| self.socket.send_to(bytes, to))?;
        match kind {
            // Only an answered frame renews the silence timer: a stream of rejected frames
            // (an unconfirmed session) ends as silence does.
            Answer::Cycle { .. } => {
                self.last_accepted = self.received;
                self.answered_at = Some(self.received);
            }
            Answer::Repeat => self.last_accepted = self.received,
            // Answered, but not a cycle of the session: the silence timer is not renewed.
            Answer::Hold => {}
        }
        Ok(Outcome::Sent)
    }
}
