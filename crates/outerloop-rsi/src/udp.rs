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
    /// Poll the robot socket in a busy loop instead of sleeping in `recv`: saves the wake-up
    /// latency of every cycle at the price of a whole core (pin the thread to an isolated one).
    pub busy_poll: bool,
}

/// Receives one robot datagram, sleeping in the kernel or polling; a `TimedOut` error after
/// `timeout` without one.
fn receive(
    sock: &UdpSocket,
    buf: &mut [u8],
    busy_poll: bool,
    timeout: Option<Duration>,
) -> std::io::Result<(usize, SocketAddr)> {
    if !busy_poll {
        sock.set_read_timeout(timeout)?;
        return sock.recv_from(buf);
    }
    let until = timeout.map(|t| Instant::now() + t);
    loop {
        match sock.recv_from(buf) {
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                if until.is_some_and(|u| Instant::now() >= u) {
                    return Err(std::io::ErrorKind::TimedOut.into());
                }
                std::hint::spin_loop();
            }
            r => return r,
        }
    }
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
    robot.set_nonblocking(cfg.busy_poll)?;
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
        let timeout = if connected {
            Some(cfg.silence)
        } else {
            cfg.connect_timeout
        };
        let (n, from) = match receive(&robot, &mut rx, cfg.busy_poll, timeout) {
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
        connected = true;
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
///
/// On Linux, call [`enable_receive_stamps`] on the socket first: an answer then counts by when
/// the kernel received it, so a peer that the scheduler wakes after the deadline still finds an
/// answer that arrived in time, as a controller with its own real-time clock would. Without
/// stamps an answer still queued at the deadline counts as late.
pub fn await_answer(
    sock: &UdpSocket,
    ipoc: u64,
    deadline: Instant,
    buf: &mut [u8],
) -> std::io::Result<Option<[f64; 6]>> {
    let wall_deadline =
        std::time::SystemTime::now() + deadline.saturating_duration_since(Instant::now());
    let answer = |buf: &[u8]| match crate::SensorFrame::decode(buf) {
        Ok(f) if f.ipoc == ipoc => match f.correction {
            crate::Correction::Axis(ak) => Some(ak),
            _ => None,
        },
        _ => None,
    };
    // Past the deadline the socket is drained without waiting: what the kernel queued before it
    // still counts.
    let mut draining = false;
    let result = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if !draining {
            if left.is_zero() {
                sock.set_nonblocking(true)?;
                draining = true;
            } else {
                sock.set_read_timeout(Some(left))?;
            }
        }
        match stamped::recv(sock, buf) {
            Ok((m, at)) => {
                if let Some(ak) = answer(&buf[..m]) {
                    // After a stall of this process, `recv` may return an answer that came late.
                    let in_time = at.map_or(Instant::now() <= deadline, |a| a <= wall_deadline);
                    break Ok(in_time.then_some(ak));
                }
            }
            Err(e) if is_timeout(&e) && !draining => {}
            Err(e) if is_timeout(&e) => break Ok(None),
            Err(e) => break Err(e),
        }
    };
    if draining {
        sock.set_nonblocking(false)?;
    }
    result
}

/// Waits until `due`: sleeps to 300 µs before it (the usual wake-up latency), then spins. A
/// test peer that spun through the whole cycle would take a core from the driver it tests.
pub fn wait_until(due: Instant) {
    const SPIN: Duration = Duration::from_micros(300);
    let wake = due.checked_sub(SPIN).unwrap_or(due);
    let now = Instant::now();
    if wake > now {
        std::thread::sleep(wake - now);
    }
    while Instant::now() < due {
        std::hint::spin_loop();
    }
}

/// Asks the kernel to stamp every datagram `sock` receives (Linux `SO_TIMESTAMPNS`; elsewhere
/// a no-op), for [`await_answer`].
pub fn enable_receive_stamps(sock: &UdpSocket) -> std::io::Result<()> {
    stamped::enable(sock)
}

#[cfg(target_os = "linux")]
#[allow(unsafe_code)]
mod stamped {
    use std::net::UdpSocket;
    use std::os::fd::AsRawFd;
    use std::time::{Duration, SystemTime};

    pub fn enable(sock: &UdpSocket) -> std::io::Result<()> {
        let on: libc::c_int = 1;
        // SAFETY: a valid socket descriptor and a c_int option value of the given size.
        let r = unsafe {
            libc::setsockopt(
                sock.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_TIMESTAMPNS,
                (&on as *const libc::c_int).cast(),
                size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        if r == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    }

    /// One datagram and, if the socket stamps, when the kernel received it.
    pub fn recv(sock: &UdpSocket, buf: &mut [u8]) -> std::io::Result<(usize, Option<SystemTime>)> {
        let mut iov = libc::iovec {
            iov_base: buf.as_mut_ptr().cast(),
            iov_len: buf.len(),
        };
        // Room for one cmsg with a timespec (and alignment).
        let mut control = [0u64; 8];
        // SAFETY: an all-zero msghdr is a valid empty header; its pointers are set below.
        let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
        msg.msg_iov = &mut iov;
        msg.msg_iovlen = 1;
        msg.msg_control = control.as_mut_ptr().cast();
        msg.msg_controllen = size_of_val(&control) as _;
        // SAFETY: msg points at live buffers of the declared sizes for the duration of the call.
        let n = unsafe { libc::recvmsg(sock.as_raw_fd(), &mut msg, 0) };
        if n < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let mut at = None;
        // SAFETY: the CMSG macros walk the control buffer the kernel filled, within
        // msg_controllen; the timespec is read unaligned.
        unsafe {
            let mut c = libc::CMSG_FIRSTHDR(&msg);
            while !c.is_null() {
                if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                    let ts: libc::timespec =
                        std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<libc::timespec>());
                    at = Some(
                        SystemTime::UNIX_EPOCH + Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32),
                    );
                }
                c = libc::CMSG_NXTHDR(&msg, c);
            }
        }
        Ok((n as usize, at))
    }
}

#[cfg(not(target_os = "linux"))]
mod stamped {
    use std::net::UdpSocket;
    use std::time::SystemTime;

    pub fn enable(_: &UdpSocket) -> std::io::Result<()> {
        Ok(())
    }

    pub fn recv(sock: &UdpSocket, buf: &mut [u8]) -> std::io::Result<(usize, Option<SystemTime>)> {
        sock.recv_from(buf).map(|(n, _)| (n, None))
    }
}

/// Whether a socket error is a read timeout (platforms report either kind).
pub fn is_timeout(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    )
}
