//! The TCP side of the UR driver: the RTDE client (handshake, recipe, whole packages across
//! read timeouts), the reverse interface the URScript program connects to, and the robot
//! interface through which the run loop ([`crate::run`]) answers each RTDE data package.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use outerloop::safety::Cause;

use super::{MAX_PACKAGE, RECIPE, RECIPE_TYPES, REVERSE_LEN, encode_package, header, package};
use crate::pipeline::DriverCore;
use crate::run::{
    Answer, Event, FeedSample, Incoming, Outcome, RobotInterface, RunEnd, Sensors, bind_error,
    drive, end_on_silence,
};

/// Where to connect and listen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UrConfig {
    /// The controller's RTDE address (port 30004).
    pub rtde: SocketAddr,
    /// Where the script connects to (the reverse port, e.g. 0.0.0.0:50001).
    pub reverse_listen: SocketAddr,
    /// OLS1 sensor messages (`None`: no socket).
    pub sensor_listen: Option<SocketAddr>,
    /// RTDE output frequency, Hz (500 e-Series, 125 CB3).
    pub frequency_hz: f64,
    /// Robot silence that ends the run.
    pub silence: Duration,
    /// How long to wait for the controller and the script.
    pub connect_timeout: Duration,
    /// Answers with mode IDLE after a stop came to rest, before the loop returns.
    pub stop_frames: u32,
}

fn io_err(e: impl std::fmt::Display) -> std::io::Error {
    std::io::Error::other(e.to_string())
}

/// Whole RTDE packages from a stream with a read timeout. The bytes of a package that a
/// timeout cuts (TCP may deliver a package in pieces) are kept for the next call, so a timeout
/// never loses the stream's framing; it reads no further than the package's end.
pub(super) struct Packages {
    buf: [u8; MAX_PACKAGE],
    have: usize,
}

impl Packages {
    pub(super) fn new() -> Self {
        Packages {
            buf: [0; MAX_PACKAGE],
            have: 0,
        }
    }

    /// The next whole package (header included); `Ok(None)` at the read timeout.
    pub(super) fn next(&mut self, s: &mut impl Read) -> std::io::Result<Option<&[u8]>> {
        loop {
            let want = if self.have < 3 {
                3
            } else {
                let (size, kind) = header(&self.buf).map_err(io_err)?;
                if !(3..=MAX_PACKAGE).contains(&size) {
                    return Err(io_err(format!(
                        "RTDE package of {size} bytes (type {kind}): not a package this driver reads"
                    )));
                }
                size
            };
            if self.have >= 3 && self.have == want {
                self.have = 0;
                return Ok(Some(&self.buf[..want]));
            }
            match s.read(&mut self.buf[self.have..want]) {
                Ok(0) => return Err(std::io::ErrorKind::UnexpectedEof.into()),
                Ok(n) => self.have += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) if crate::udp::is_timeout(&e) => return Ok(None),
                Err(e) => return Err(e),
            }
        }
    }
}

/// Sends one package and waits (up to `timeout`) for the answer of the same type, skipping
/// text messages; returns the answer's payload.
fn request<'a>(
    s: &mut TcpStream,
    packages: &'a mut Packages,
    kind: u8,
    payload: &[u8],
    timeout: Duration,
) -> std::io::Result<&'a [u8]> {
    let mut out = [0u8; MAX_PACKAGE];
    let n = encode_package(kind, payload, &mut out).map_err(io_err)?;
    s.write_all(&out[..n])?;
    let end = Instant::now() + timeout;
    loop {
        if Instant::now() > end {
            return Err(io_err(format!(
                "RTDE: no answer to '{}' within {timeout:?}",
                kind as char
            )));
        }
        // (Kind and length only: the answer's payload is borrowed again from its buffer.)
        let (answer, size) = match packages.next(s)? {
            Some(p) => (p[2], p.len()),
            None => continue,
        };
        match answer {
            k if k == kind => return Ok(&packages.buf[3..size]),
            package::TEXT_MESSAGE | package::DATA_PACKAGE => {}
            other => {
                return Err(io_err(format!(
                    "RTDE: answer '{}' to '{}'",
                    other as char, kind as char
                )));
            }
        }
    }
}

/// Connects to RTDE, negotiates version 2 and [`RECIPE`] at `frequency_hz`, and starts the
/// stream; returns the stream and the recipe id.
pub fn connect_rtde(
    addr: SocketAddr,
    frequency_hz: f64,
    timeout: Duration,
) -> std::io::Result<(TcpStream, u8)> {
    // The controller may not listen yet (a peer starting, a controller booting): retry.
    let deadline = Instant::now() + timeout;
    let mut s = loop {
        match TcpStream::connect_timeout(&addr, timeout) {
            Ok(s) => break s,
            Err(e)
                if e.kind() == std::io::ErrorKind::ConnectionRefused
                    && Instant::now() < deadline =>
            {
                std::thread::sleep(Duration::from_millis(50));
            }
            Err(e) => return Err(e),
        }
    };
    s.set_nodelay(true)?;
    s.set_read_timeout(Some(Duration::from_millis(100)))?;
    // Each answer ends at a package boundary, so no byte of the stream stays behind here.
    let mut packages = Packages::new();
    let version = &2u16.to_be_bytes();
    let a = request(
        &mut s,
        &mut packages,
        package::REQUEST_PROTOCOL_VERSION,
        version,
        timeout,
    )?;
    if a.first() != Some(&1) {
        return Err(io_err("RTDE: protocol version 2 refused by the controller"));
    }
    let mut p = frequency_hz.to_be_bytes().to_vec();
    p.extend_from_slice(RECIPE.as_bytes());
    let a = request(&mut s, &mut packages, package::SETUP_OUTPUTS, &p, timeout)?;
    let recipe = a.first().copied().unwrap_or(0);
    let types = a
        .get(1..)
        .and_then(|t| std::str::from_utf8(t).ok())
        .unwrap_or("");
    if a.is_empty() || types != RECIPE_TYPES {
        return Err(io_err(format!(
            "RTDE: output recipe {RECIPE} answered with types \"{types}\" (expected {RECIPE_TYPES}; NOT_FOUND: a variable this controller does not have)"
        )));
    }
    let a = request(&mut s, &mut packages, package::START, &[], timeout)?;
    if a.first() != Some(&1) {
        return Err(io_err("RTDE: start refused by the controller"));
    }
    Ok((s, recipe))
}

/// The controller's side of the RTDE handshake, for test peers and benchmarks: answers `V`
/// (version 2 only), `O` (the frequency must be `frequency_hz`; [`RECIPE`] gets recipe 1 and
/// [`RECIPE_TYPES`], anything else `NOT_FOUND`) and `S`; returns the recipe id once started.
pub fn serve_handshake(s: &mut TcpStream, frequency_hz: f64) -> std::io::Result<u8> {
    let (mut packages, mut out) = (Packages::new(), [0u8; MAX_PACKAGE]);
    let recipe = 1u8;
    s.set_read_timeout(None)?;
    loop {
        // Without a read timeout every call returns a whole package.
        let Some(request) = packages.next(s)? else {
            continue;
        };
        let (kind, payload) = (request[2], &request[3..]);
        let mut answer = [0u8; 64];
        let len = match kind {
            package::REQUEST_PROTOCOL_VERSION => {
                answer[0] = u8::from(payload == [0, 2]);
                1
            }
            package::SETUP_OUTPUTS if payload.len() >= 8 => {
                let f = f64::from_be_bytes(payload[..8].try_into().unwrap_or([0; 8]));
                if (f - frequency_hz).abs() > 1e-6 {
                    return Err(io_err(format!(
                        "RTDE frequency {f} Hz asked, this controller runs at {frequency_hz} Hz"
                    )));
                }
                let types = if &payload[8..] == RECIPE.as_bytes() {
                    RECIPE_TYPES.as_bytes()
                } else {
                    b"NOT_FOUND"
                };
                answer[0] = recipe;
                answer[1..1 + types.len()].copy_from_slice(types);
                1 + types.len()
            }
            package::START => {
                answer[0] = 1;
                1
            }
            other => {
                return Err(io_err(format!("RTDE request '{}'", other as char)));
            }
        };
        let n = encode_package(kind, &answer[..len], &mut out).map_err(io_err)?;
        s.write_all(&out[..n])?;
        if kind == package::START {
            return Ok(recipe);
        }
    }
}

/// Runs the driver over RTDE and the reverse interface until robot silence, a completed stop
/// or `stop` (braking to rest first), like [`crate::udp::run_with_feed`] for RSI and EGM.
/// `core` must have been built with a [`Ur`](super::Ur) protocol whose recipe is the one
/// [`connect_rtde`] returned.
pub fn run(
    cfg: &UrConfig,
    rtde: TcpStream,
    core: &mut DriverCore,
    stop: &AtomicBool,
    feed: Option<&std::sync::mpsc::Receiver<FeedSample>>,
    log: &mut dyn FnMut(Event),
) -> std::io::Result<RunEnd> {
    let mut rtde = rtde;
    rtde.set_read_timeout(Some(cfg.silence))?;
    // The script connects when its program starts.
    let listener = TcpListener::bind(cfg.reverse_listen)
        .map_err(|e| bind_error(e, "URScript's reverse connection", cfg.reverse_listen))?;
    listener.set_nonblocking(true)?;
    let deadline = Instant::now() + cfg.connect_timeout;
    let mut packages = Packages::new();
    let reverse = loop {
        match listener.accept() {
            Ok((s, _)) => break s,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                if stop.load(Ordering::Relaxed) {
                    // Nothing was driven yet: the operator's stop ends the wait.
                    core.stop(Cause::Operator);
                    return Ok(RunEnd::StoppedUnanswered);
                }
                if Instant::now() > deadline {
                    core.stop(Cause::RobotSilent);
                    return Ok(RunEnd::NoRobot(None));
                }
                // Keep the RTDE stream drained meanwhile.
                rtde.set_read_timeout(Some(Duration::from_millis(5)))?;
                let _ = packages.next(&mut rtde)?;
            }
            Err(e) => return Err(e),
        }
    };
    rtde.set_read_timeout(Some(cfg.silence))?;
    reverse.set_nonblocking(false)?;
    reverse.set_nodelay(true)?;
    let mut sensors = Sensors::new(cfg.sensor_listen, feed)?;
    let mut robot = UrRobot {
        rtde,
        packages,
        reverse,
        played: false,
    };
    drive(&mut robot, &mut sensors, core, stop, cfg.stop_frames, log)
}

/// The robot over RTDE (frames in) and the reverse interface (set-points out).
struct UrRobot {
    rtde: TcpStream,
    packages: Packages,
    reverse: TcpStream,
    /// Whether the program has been seen playing since the script connected.
    played: bool,
}

impl RobotInterface for UrRobot {
    const MAX_FRAME: usize = MAX_PACKAGE;
    const MAX_ANSWER: usize = REVERSE_LEN;
    const HOLDS_UNTIL_SILENT: bool = false;
    const REPORTS_CLOCK_UNIT: bool = false;

    fn receive(
        &mut self,
        rx: &mut [u8],
        core: &mut DriverCore,
        stop: &AtomicBool,
        stop_sent: u32,
        log: &mut dyn FnMut(Event),
    ) -> std::io::Result<Incoming> {
        // The controller closing RTDE (its program ended, the cable pulled) ends the run as
        // silence does.
        let next = match self.packages.next(&mut self.rtde) {
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::UnexpectedEof
                        | std::io::ErrorKind::ConnectionReset
                        | std::io::ErrorKind::ConnectionAborted
                ) =>
            {
                None
            }
            r => r?,
        };
        let Some(frame) = next else {
            return Ok(Incoming::End(end_on_silence(core, stop, stop_sent)));
        };
        let received = Instant::now();
        if frame[2] != package::DATA_PACKAGE {
            return Ok(Incoming::Skip);
        }
        // The program stopped under the driver while RTDE streams on (a read-timeout halt, a
        // halt after a protective stop, the operator's stop): nobody runs the commands and a
        // restarted program needs a restarted driver. Said at once, by the state's name (a
        // pause is waited out: the frames carry no joints until the program plays again).
        if let Ok(s) = super::decode_state(frame, frame[3]) {
            if s.running() {
                self.played = true;
            } else if self.played
                && matches!(
                    s.runtime_state,
                    super::RUNTIME_STOPPING | super::RUNTIME_STOPPED
                )
            {
                core.stop(Cause::RobotSilent);
                log(Event::Stop {
                    ipoc: (s.timestamp * 1e3).round() as u64,
                    cause: Cause::RobotSilent,
                });
                if stop_sent > 0 {
                    return Ok(Incoming::End(RunEnd::Halted));
                }
                return Err(std::io::Error::other(format!(
                    "the UR program stopped under the driver (runtime_state {}, robot_mode {}, safety_mode {}): a read-timeout halt, a halt after a protective stop or the operator's stop; start the program and `outerloop drive` again",
                    super::runtime_name(s.runtime_state),
                    s.robot_mode,
                    s.safety_mode
                )));
            }
        }
        rx[..frame.len()].copy_from_slice(frame);
        Ok(Incoming::Frame(frame.len(), received))
    }

    fn send(
        &mut self,
        kind: Answer,
        bytes: &[u8],
        core: &mut DriverCore,
        stop_sent: u32,
        log: &mut dyn FnMut(Event),
    ) -> std::io::Result<Outcome> {
        match kind {
            Answer::Cycle { ipoc } => {
                if let Err(e) = self.reverse.write_all(bytes) {
                    // The script ended (its program stopped; the controller stops the arm):
                    // nobody to command. The run ends here — a restarted program needs a
                    // restarted driver, so no command ever continues across a program stop.
                    core.stop(Cause::RobotSilent);
                    log(Event::Stop {
                        ipoc,
                        cause: Cause::RobotSilent,
                    });
                    return if stop_sent > 0 {
                        Ok(Outcome::End(RunEnd::Halted))
                    } else {
                        Err(std::io::Error::new(
                            e.kind(),
                            format!(
                                "the URScript program closed the reverse connection ({e}): its program stopped; start the program and `outerloop drive` again"
                            ),
                        ))
                    };
                }
                Ok(Outcome::Sent)
            }
            Answer::Repeat => {
                let _ = self.reverse.write_all(bytes);
                Ok(Outcome::Sent)
            }
            // Not given by `Ur` (`holds_unconfirmed` is false): an extra message in the
            // reverse stream would put every later set-point a cycle late, so none is sent.
            Answer::Hold => Ok(Outcome::NotSent),
        }
    }
}
