//! The socket side of the UDP loop: receiving with a stop flag, receive stamps, waiting for
//! an answer.

use super::*;

/// What [`receive`] got.
pub(super) enum Received {
    /// A datagram of this length from this address.
    Datagram(usize, SocketAddr),
    /// The deadline passed.
    Deadline,
    /// The stop flag is up and nothing arrived within [`STOP_POLL`].
    Stop,
}

/// Longest sleep between two looks at the stop flag while waiting for the robot.
pub(super) const STOP_POLL: Duration = Duration::from_millis(50);

/// How long after the operator's stop the loop waits for a robot frame it may answer (brake)
/// before it ends without one (before the first frame, or while frames are rejected).
pub const STOP_WAIT: Duration = Duration::from_millis(500);

/// Receives one datagram from the non-blocking `sock` by `deadline` (`None`: no deadline).
/// Sleeps in the kernel (`poll`) unless `busy_poll`, at most [`STOP_POLL`] at a time, and
/// answers [`Received::Stop`] when `stop` is up and nothing came meanwhile.
pub(super) fn receive(
    sock: &UdpSocket,
    buf: &mut [u8],
    busy_poll: bool,
    deadline: Option<Instant>,
    stop: &AtomicBool,
) -> std::io::Result<Received> {
    let mut look = Instant::now() + STOP_POLL;
    loop {
        match retry(|| sock.recv_from(buf)) {
            Ok((n, from)) => return Ok(Received::Datagram(n, from)),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) => return Err(e),
        }
        let now = Instant::now();
        let left = deadline.map(|d| d.saturating_duration_since(now));
        if left.is_some_and(|l| l.is_zero()) {
            return Ok(Received::Deadline);
        }
        if now >= look {
            if stop.load(Ordering::Relaxed) {
                return Ok(Received::Stop);
            }
            look = now + STOP_POLL;
        }
        if busy_poll {
            std::hint::spin_loop();
        } else {
            let nap = look.saturating_duration_since(now);
            readable::wait(sock, Some(left.map_or(nap, |l| l.min(nap))))?;
        }
    }
}

#[cfg(target_os = "linux")]
#[allow(unsafe_code)]
pub(super) mod readable {
    use std::net::UdpSocket;
    use std::os::fd::AsRawFd;
    use std::time::Duration;

    /// Sleeps until `sock` is readable or `timeout` passed (a signal also wakes it).
    pub fn wait(sock: &UdpSocket, timeout: Option<Duration>) -> std::io::Result<()> {
        let mut fd = libc::pollfd {
            fd: sock.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = timeout.map(|t| libc::timespec {
            tv_sec: t.as_secs() as libc::time_t,
            tv_nsec: t.subsec_nanos() as libc::c_long,
        });
        let tp = ts
            .as_ref()
            .map_or(std::ptr::null(), |t| t as *const libc::timespec);
        // SAFETY: one valid pollfd, a timespec that outlives the call or null, no signal mask.
        let r = unsafe { libc::ppoll(&mut fd, 1, tp, std::ptr::null()) };
        if r < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(e);
            }
        }
        Ok(())
    }
}

#[cfg(not(target_os = "linux"))]
pub(super) mod readable {
    use std::net::UdpSocket;
    use std::time::Duration;

    /// Polls in 100 µs naps (no `ppoll` here).
    pub fn wait(_: &UdpSocket, timeout: Option<Duration>) -> std::io::Result<()> {
        std::thread::sleep(timeout.map_or(Duration::from_micros(100), |t| {
            t.min(Duration::from_micros(100))
        }));
        Ok(())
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
    Ok(await_answer_frame(sock, ipoc, deadline, buf)?.map(|(ak, _)| ak))
}

/// [`await_answer`], also telling whether the answer carried a stop element.
pub fn await_answer_frame(
    sock: &UdpSocket,
    ipoc: u64,
    deadline: Instant,
    buf: &mut [u8],
) -> std::io::Result<Option<([f64; 6], bool)>> {
    await_answer_with(
        sock,
        deadline,
        buf,
        |buf| match crate::robots::kuka_rsi::SensorFrame::decode(buf) {
            Ok(f) if f.ipoc == ipoc => match f.correction {
                crate::robots::kuka_rsi::Correction::Axis(ak) => Some((ak, f.stop)),
                _ => None,
            },
            _ => None,
        },
    )
}

/// [`await_answer`] for any protocol: the first datagram that `answer` accepts (it decodes it
/// and checks it answers the frame sent), if it arrived by `deadline`.
pub fn await_answer_with<T>(
    sock: &UdpSocket,
    deadline: Instant,
    buf: &mut [u8],
    answer: impl Fn(&[u8]) -> Option<T>,
) -> std::io::Result<Option<T>> {
    let wall_deadline =
        std::time::SystemTime::now() + deadline.saturating_duration_since(Instant::now());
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
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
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
pub(super) mod stamped {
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
pub(super) mod stamped {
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
