//! The controller side of UR's RTDE and reverse interface.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use outerloop::kinematics::Joints;
use outerloop_driver::robots::ur;

/// The two connections.
pub struct Link {
    rtde: TcpStream,
    reverse: TcpStream,
    recipe: u8,
    buf: [u8; 256],
    /// The driver closed RTDE (it ended).
    pub driver_gone: bool,
    /// The program stopped (`runtime_state` STOPPED is streamed from now on).
    pub stopped: bool,
}

impl Link {
    /// Serves RTDE's handshake on `listen`, then connects to the driver's reverse port.
    pub fn open(listen: SocketAddr, reverse: SocketAddr, cycle_ms: u64) -> Result<Self> {
        let l = TcpListener::bind(listen).with_context(|| format!("--rtde-listen {listen}"))?;
        let (mut rtde, _) = l.accept().context("RTDE accept")?;
        rtde.set_nodelay(true)?;
        let recipe =
            ur::serve_handshake(&mut rtde, 1000.0 / cycle_ms as f64).context("RTDE handshake")?;
        // The program starts: the script connects back.
        let deadline = Instant::now() + Duration::from_secs(30);
        let reverse = loop {
            match TcpStream::connect(reverse) {
                Ok(s) => break s,
                Err(_) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                Err(e) => return Err(e).context(format!("reverse port {reverse}")),
            }
        };
        reverse.set_nodelay(true)?;
        // The program's own start-up before its first servoj (the driver meanwhile reads
        // and drops the RTDE stream while it waits for this connection).
        std::thread::sleep(Duration::from_millis(100));
        Ok(Link {
            rtde,
            reverse,
            recipe,
            buf: [0; 256],
            driver_gone: false,
            stopped: false,
        })
    }

    /// Sends the cycle's state (RTDE timestamp = `ipoc` ms).
    pub fn send_state(&mut self, ipoc: u64, q: &Joints, target: &Joints) -> Result<()> {
        let n = ur::encode_state(
            &ur::State {
                recipe: self.recipe,
                timestamp: ipoc as f64 * 1e-3,
                actual_q: *q,
                target_q: *target,
                robot_mode: ur::ROBOT_MODE_RUNNING,
                safety_mode: 1,
                runtime_state: if self.stopped {
                    ur::RUNTIME_STOPPED
                } else {
                    ur::RUNTIME_PLAYING
                },
            },
            &mut self.buf,
        )?;
        match self.rtde.write_all(&self.buf[..n]) {
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::BrokenPipe
                        | std::io::ErrorKind::ConnectionReset
                        | std::io::ErrorKind::ConnectionAborted
                ) =>
            {
                self.driver_gone = true;
                Ok(())
            }
            r => Ok(r?),
        }
    }

    /// The program stops: the script's connection closes.
    pub fn end_script(&mut self) {
        let _ = self.reverse.shutdown(std::net::Shutdown::Both);
    }

    /// A data package of a recipe the driver did not set up.
    pub fn send_foreign_recipe(&mut self, ipoc: u64) -> Result<()> {
        let recipe = self.recipe;
        self.recipe = recipe.wrapping_add(1);
        let r = self.send_state(ipoc, &[0.0; 6], &[0.0; 6]);
        self.recipe = recipe;
        r
    }

    /// The newest set-point that came by `deadline` (and whether its mode is IDLE).
    pub fn await_command(&mut self, deadline: Instant) -> Result<Option<(Joints, bool)>> {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Ok(None);
        }
        self.reverse.set_read_timeout(Some(left))?;
        let mut m = [0u8; ur::REVERSE_LEN];
        match self.reverse.read_exact(&mut m) {
            // One set-point per state sent: the answer of this cycle is in.
            Ok(()) => {
                let c = ur::decode_command(&m)?;
                Ok(Some((c.q, c.mode == ur::MODE_IDLE)))
            }
            // Late, or the script's connection gone (ended by --script-ends-at).
            Err(e)
                if outerloop_driver::udp::is_timeout(&e)
                    || matches!(
                        e.kind(),
                        std::io::ErrorKind::UnexpectedEof
                            | std::io::ErrorKind::ConnectionReset
                            | std::io::ErrorKind::NotConnected
                    ) =>
            {
                Ok(None)
            }
            Err(e) => Err(e.into()),
        }
    }
}
