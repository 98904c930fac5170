//! Universal Robots: the robot's state over **RTDE** (TCP, port 30004) and joint set-points
//! over a **reverse interface** (a TCP connection that a URScript program on the controller
//! opens to this PC and reads fixed-size messages from), as Universal Robots' own
//! `ur_robot_driver` does.
//!
//! - **RTDE** (protocol version 2): every package is `uint16 size` (including the 3-byte
//!   header, big-endian), `uint8 type`, payload. The client requests version 2 (`V`), sets up
//!   an output recipe at a frequency (`O`: a `double` frequency and the comma-separated
//!   variable names; the answer is the recipe id and the comma-separated types, `NOT_FOUND`
//!   for an unknown name) and starts (`S`). The controller then sends a data package (`U`:
//!   recipe id, then the values big-endian) every cycle: 500 Hz on e-Series, 125 Hz on CB3. The
//!   recipe here is [`RECIPE`]: `timestamp` (s since the controller started), `actual_q`,
//!   `target_q` (rad), `robot_mode`, `safety_mode` (INT32) and `runtime_state` (UINT32).
//! - **Reverse interface**: 8 big-endian `int32` per message — the read timeout the script
//!   uses for its next read (ms), the six joint targets × 10⁶ (rad), the control mode
//!   (`1` SERVOJ; `0` IDLE ends the program). The script shipped with outerloop
//!   (`crates/outerloop-driver/ur/outerloop_servoj.script`) applies each target with `servoj`
//!   for one cycle and stops the arm when a read times out or the mode is IDLE.
//!
//! The robot's clock for the driver core is the RTDE `timestamp` in ms (the IPOC of RSI); the
//! joints count only while the robot runs normally (`robot_mode` RUNNING, `safety_mode`
//! NORMAL or REDUCED, `runtime_state` PLAYING): otherwise the frame has no joints and is not
//! answered, and when the program plays again a new session starts at the robot's pose.
//! Decoding and encoding of the cycle's messages are allocation-free.

mod connection;

pub use connection::{UrConfig, connect_rtde, run, serve_handshake};

use outerloop::kinematics::{DOF, Joints};

use crate::pipeline::RobotFrame;
use crate::robots::{Protocol, WireError};

/// RTDE package types.
pub mod package {
    /// Request protocol version.
    pub const REQUEST_PROTOCOL_VERSION: u8 = b'V';
    /// Text message.
    pub const TEXT_MESSAGE: u8 = b'M';
    /// Data package.
    pub const DATA_PACKAGE: u8 = b'U';
    /// Set up outputs.
    pub const SETUP_OUTPUTS: u8 = b'O';
    /// Start.
    pub const START: u8 = b'S';
    /// Pause.
    pub const PAUSE: u8 = b'P';
}

/// The output recipe the driver asks for.
pub const RECIPE: &str = "timestamp,actual_q,target_q,robot_mode,safety_mode,runtime_state";
/// Its types, as the controller answers them.
pub const RECIPE_TYPES: &str = "DOUBLE,VECTOR6D,VECTOR6D,INT32,INT32,UINT32";
/// Bytes of one data package of [`RECIPE`] (header, recipe id, values).
pub const DATA_PACKAGE_LEN: usize = 3 + 1 + 8 + 48 + 48 + 4 + 4 + 4;
/// Bytes of one reverse-interface message.
pub const REVERSE_LEN: usize = 32;
/// Joint values on the reverse interface are multiplied by this.
pub const JOINT_MULT: f64 = 1e6;
/// Control mode SERVOJ.
pub const MODE_SERVOJ: i32 = 1;
/// Control mode IDLE (the shipped script ends on it).
pub const MODE_IDLE: i32 = 0;
/// `robot_mode` RUNNING.
pub const ROBOT_MODE_RUNNING: i32 = 7;
/// `safety_mode` NORMAL and REDUCED.
pub const SAFETY_NORMAL: [i32; 2] = [1, 2];
/// `runtime_state` PLAYING.
pub const RUNTIME_PLAYING: u32 = 2;
/// `runtime_state` STOPPING.
pub const RUNTIME_STOPPING: u32 = 0;
/// `runtime_state` STOPPED: no program runs.
pub const RUNTIME_STOPPED: u32 = 1;

/// The name of a `runtime_state` value.
pub fn runtime_name(state: u32) -> &'static str {
    match state {
        0 => "STOPPING",
        1 => "STOPPED",
        2 => "PLAYING",
        3 => "PAUSING",
        4 => "PAUSED",
        5 => "RESUMING",
        _ => "unknown",
    }
}
/// The largest RTDE package this side reads.
pub const MAX_PACKAGE: usize = 4096;

/// What is wrong with a UR message.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum UrError {
    /// Fewer bytes than the message needs.
    #[error("UR {what}: {len} bytes, needs {need}")]
    Truncated {
        /// Which message.
        what: &'static str,
        /// Bytes there.
        len: usize,
        /// Bytes needed.
        need: usize,
    },
    /// Another package type than expected.
    #[error("RTDE package type {found} ('{}'), expected {expected} ('{}')", *found as char, *expected as char)]
    Type {
        /// Found.
        found: u8,
        /// Expected.
        expected: u8,
    },
    /// A data package of another recipe.
    #[error("RTDE data package of recipe {found}, expected {expected}")]
    Recipe {
        /// Found.
        found: u8,
        /// Expected.
        expected: u8,
    },
    /// A value that is not finite or out of range.
    #[error("UR {what}: value {value} is not usable")]
    Value {
        /// Which value.
        what: &'static str,
        /// It.
        value: f64,
    },
}

/// One RTDE data package of [`RECIPE`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct State {
    /// Recipe id.
    pub recipe: u8,
    /// Controller time, s.
    pub timestamp: f64,
    /// Measured joints, rad.
    pub actual_q: Joints,
    /// Target joints, rad.
    pub target_q: Joints,
    /// Robot mode (7 RUNNING).
    pub robot_mode: i32,
    /// Safety mode (1 NORMAL, 2 REDUCED).
    pub safety_mode: i32,
    /// Runtime state (2 PLAYING).
    pub runtime_state: u32,
}

impl State {
    /// Whether the arm runs a program normally, so that its joints may be commanded.
    pub fn running(&self) -> bool {
        self.robot_mode == ROBOT_MODE_RUNNING
            && SAFETY_NORMAL.contains(&self.safety_mode)
            && self.runtime_state == RUNTIME_PLAYING
    }
}

fn be_f64(b: &[u8]) -> f64 {
    f64::from_be_bytes(b[..8].try_into().unwrap_or([0; 8]))
}

fn be_i32(b: &[u8]) -> i32 {
    i32::from_be_bytes(b[..4].try_into().unwrap_or([0; 4]))
}

/// The header of an RTDE package: `(size, type)`.
pub fn header(b: &[u8]) -> Result<(usize, u8), UrError> {
    if b.len() < 3 {
        return Err(UrError::Truncated {
            what: "RTDE header",
            len: b.len(),
            need: 3,
        });
    }
    Ok((usize::from(u16::from_be_bytes([b[0], b[1]])), b[2]))
}

/// Writes an RTDE package of `kind` with `payload` into `out`; returns its length.
pub fn encode_package(kind: u8, payload: &[u8], out: &mut [u8]) -> Result<usize, UrError> {
    let n = 3 + payload.len();
    if n > out.len() || n > usize::from(u16::MAX) {
        return Err(UrError::Truncated {
            what: "RTDE output buffer",
            len: out.len(),
            need: n,
        });
    }
    out[..2].copy_from_slice(&(n as u16).to_be_bytes());
    out[2] = kind;
    out[3..n].copy_from_slice(payload);
    Ok(n)
}

/// Decodes a data package of [`RECIPE`] (a whole package, header included).
pub fn decode_state(b: &[u8], recipe: u8) -> Result<State, UrError> {
    let (size, kind) = header(b)?;
    if kind != package::DATA_PACKAGE {
        return Err(UrError::Type {
            found: kind,
            expected: package::DATA_PACKAGE,
        });
    }
    if size < DATA_PACKAGE_LEN || b.len() < DATA_PACKAGE_LEN {
        return Err(UrError::Truncated {
            what: "RTDE data package",
            len: b.len().min(size),
            need: DATA_PACKAGE_LEN,
        });
    }
    if b[3] != recipe {
        return Err(UrError::Recipe {
            found: b[3],
            expected: recipe,
        });
    }
    let v = &b[4..];
    let six = |o: usize| -> Joints { std::array::from_fn(|j| be_f64(&v[o + 8 * j..])) };
    let s = State {
        recipe,
        timestamp: be_f64(v),
        actual_q: six(8),
        target_q: six(56),
        robot_mode: be_i32(&v[104..]),
        safety_mode: be_i32(&v[108..]),
        runtime_state: u32::from_be_bytes(v[112..116].try_into().unwrap_or([0; 4])),
    };
    if !(s.timestamp.is_finite() && s.timestamp >= 0.0 && s.timestamp < 1e9) {
        return Err(UrError::Value {
            what: "timestamp",
            value: s.timestamp,
        });
    }
    if let Some(q) = s
        .actual_q
        .iter()
        .chain(&s.target_q)
        .find(|q| !q.is_finite())
    {
        return Err(UrError::Value {
            what: "joint",
            value: *q,
        });
    }
    Ok(s)
}

/// Encodes a data package of [`RECIPE`] (what the controller sends; for test peers).
pub fn encode_state(s: &State, out: &mut [u8]) -> Result<usize, UrError> {
    let mut p = [0u8; DATA_PACKAGE_LEN - 3];
    p[0] = s.recipe;
    p[1..9].copy_from_slice(&s.timestamp.to_be_bytes());
    for j in 0..DOF {
        p[9 + 8 * j..17 + 8 * j].copy_from_slice(&s.actual_q[j].to_be_bytes());
        p[57 + 8 * j..65 + 8 * j].copy_from_slice(&s.target_q[j].to_be_bytes());
    }
    p[105..109].copy_from_slice(&s.robot_mode.to_be_bytes());
    p[109..113].copy_from_slice(&s.safety_mode.to_be_bytes());
    p[113..117].copy_from_slice(&s.runtime_state.to_be_bytes());
    encode_package(package::DATA_PACKAGE, &p, out)
}

/// One reverse-interface message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// The read timeout the script uses next, ms.
    pub read_timeout_ms: i32,
    /// Joint targets, rad.
    pub q: Joints,
    /// Control mode ([`MODE_SERVOJ`], [`MODE_IDLE`]).
    pub mode: i32,
}

/// Encodes a reverse-interface message (32 bytes).
pub fn encode_command(c: &Command, out: &mut [u8]) -> Result<usize, UrError> {
    if out.len() < REVERSE_LEN {
        return Err(UrError::Truncated {
            what: "reverse output buffer",
            len: out.len(),
            need: REVERSE_LEN,
        });
    }
    let mut w = [0i32; 8];
    w[0] = c.read_timeout_ms;
    for j in 0..DOF {
        let v = (c.q[j] * JOINT_MULT).round();
        if !(v.is_finite() && v.abs() < f64::from(i32::MAX)) {
            return Err(UrError::Value {
                what: "joint target",
                value: c.q[j],
            });
        }
        w[1 + j] = v as i32;
    }
    w[7] = c.mode;
    for (i, v) in w.iter().enumerate() {
        out[4 * i..4 * i + 4].copy_from_slice(&v.to_be_bytes());
    }
    Ok(REVERSE_LEN)
}

/// Decodes a reverse-interface message (what the script reads; for test peers).
pub fn decode_command(b: &[u8]) -> Result<Command, UrError> {
    if b.len() < REVERSE_LEN {
        return Err(UrError::Truncated {
            what: "reverse message",
            len: b.len(),
            need: REVERSE_LEN,
        });
    }
    let w: [i32; 8] = std::array::from_fn(|i| be_i32(&b[4 * i..]));
    Ok(Command {
        read_timeout_ms: w[0],
        q: std::array::from_fn(|j| f64::from(w[1 + j]) / JOINT_MULT),
        mode: w[7],
    })
}

/// Universal Robots over RTDE + reverse interface: decodes an RTDE data package of the
/// negotiated recipe, encodes the reverse message (absolute targets, SERVOJ; IDLE once a
/// stop has braked to rest).
#[derive(Debug, Clone, PartialEq)]
pub struct Ur {
    /// The recipe id the controller assigned.
    pub recipe: u8,
    /// The read timeout sent to the script, ms (it stops the arm when no message came).
    pub read_timeout_ms: i32,
}

impl Protocol for Ur {
    fn decode(&mut self, datagram: &[u8]) -> Result<RobotFrame, WireError> {
        let s = decode_state(datagram, self.recipe)?;
        let running = s.running();
        Ok(RobotFrame {
            ipoc: (s.timestamp * 1000.0).round() as u64,
            actual_pose: None,
            setpoint_pose: None,
            actual_joints: running.then_some(s.actual_q),
            setpoint_joints: running.then_some(s.target_q),
            delay: None,
            session_start: false,
        })
    }
    /// The reverse interface is a stream the script reads one message per cycle (and so does
    /// the test peer): a hold answer to a frame of an unconfirmed session would put every
    /// later set-point a cycle late.
    fn holds_unconfirmed(&self) -> bool {
        false
    }
    fn encode(
        &mut self,
        _ipoc: u64,
        command: &Joints,
        _ak: &Joints,
        stop: bool,
        out: &mut [u8],
    ) -> Result<usize, WireError> {
        Ok(encode_command(
            &Command {
                read_timeout_ms: self.read_timeout_ms,
                q: *command,
                mode: if stop { MODE_IDLE } else { MODE_SERVOJ },
            },
            out,
        )?)
    }
}

#[cfg(test)]
mod tests {
    use std::io::Read;

    use super::connection::Packages;
    use super::*;

    /// A stream that hands out its bytes in the given pieces, a read timeout between pieces.
    struct Pieces {
        data: Vec<u8>,
        cuts: Vec<usize>,
        at: usize,
        timeout_next: bool,
    }

    impl Read for Pieces {
        fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
            if std::mem::replace(&mut self.timeout_next, false) {
                return Err(std::io::ErrorKind::WouldBlock.into());
            }
            if self.at == self.data.len() {
                return Err(std::io::ErrorKind::WouldBlock.into());
            }
            let end = self
                .cuts
                .iter()
                .copied()
                .find(|&c| c > self.at)
                .unwrap_or(self.data.len());
            let n = out.len().min(end - self.at);
            out[..n].copy_from_slice(&self.data[self.at..self.at + n]);
            self.at += n;
            self.timeout_next = self.at == end;
            Ok(n)
        }
    }

    #[test]
    fn a_read_timeout_inside_a_package_keeps_the_framing() {
        // Three packages (text, data, text), cut at every position once, the cut followed by
        // a timeout: each call returns a whole package or None, and the three come out whole.
        let mut data = Vec::new();
        let mut wanted = Vec::new();
        for (kind, payload) in [
            (package::TEXT_MESSAGE, &b"hello"[..]),
            (package::DATA_PACKAGE, &[7u8; 40][..]),
            (package::TEXT_MESSAGE, &b"!"[..]),
        ] {
            let mut out = [0u8; MAX_PACKAGE];
            let n = encode_package(kind, payload, &mut out).unwrap();
            wanted.push(out[..n].to_vec());
            data.extend_from_slice(&out[..n]);
        }
        for cut in 1..data.len() {
            let mut s = Pieces {
                data: data.clone(),
                cuts: vec![cut, cut + 1, cut + 2],
                at: 0,
                timeout_next: false,
            };
            let mut packages = Packages::new();
            let mut got = Vec::new();
            for _ in 0..20 {
                if let Some(p) = packages.next(&mut s).unwrap() {
                    got.push(p.to_vec());
                }
            }
            assert_eq!(got, wanted, "cut at {cut}");
        }
        // A closed stream is an error, not silence.
        let mut packages = Packages::new();
        let mut closed: &[u8] = &[0, 9];
        assert!(packages.next(&mut closed).is_err());
    }

    fn state() -> State {
        State {
            recipe: 1,
            timestamp: 1234.566,
            actual_q: [0.1, -1.2, 1.3, -0.4, 1.5, -3.1],
            target_q: [0.11, -1.21, 1.31, -0.41, 1.51, -3.11],
            robot_mode: ROBOT_MODE_RUNNING,
            safety_mode: 1,
            runtime_state: RUNTIME_PLAYING,
        }
    }

    #[test]
    fn data_packages_round_trip_and_refuse_what_is_not_one() {
        let mut b = [0u8; 256];
        let n = encode_state(&state(), &mut b).unwrap();
        assert_eq!(n, DATA_PACKAGE_LEN);
        assert_eq!(decode_state(&b[..n], 1).unwrap(), state());
        assert!(matches!(
            decode_state(&b[..n], 2),
            Err(UrError::Recipe { found: 1, .. })
        ));
        for cut in 0..n {
            assert!(decode_state(&b[..cut], 1).is_err(), "{cut}");
        }
        let mut t = b;
        t[2] = b'M';
        assert!(matches!(
            decode_state(&t[..n], 1),
            Err(UrError::Type { .. })
        ));
        let nan = State {
            timestamp: f64::NAN,
            ..state()
        };
        encode_state(&nan, &mut b).unwrap();
        assert!(matches!(
            decode_state(&b[..n], 1),
            Err(UrError::Value { .. })
        ));
    }

    #[test]
    fn reverse_messages_carry_micro_radians_and_refuse_what_does_not_fit() {
        let mut b = [0u8; 32];
        let c = Command {
            read_timeout_ms: 20,
            q: [
                0.1234567,
                -3.0,
                0.0,
                std::f64::consts::TAU,
                -std::f64::consts::TAU,
                1e-7,
            ],
            mode: MODE_SERVOJ,
        };
        assert_eq!(encode_command(&c, &mut b).unwrap(), 32);
        let d = decode_command(&b).unwrap();
        for j in 0..6 {
            assert!((d.q[j] - c.q[j]).abs() <= 0.5e-6, "{j}");
        }
        assert_eq!((d.read_timeout_ms, d.mode), (20, MODE_SERVOJ));
        assert_eq!(&b[..4], &20i32.to_be_bytes());
        let bad = Command {
            q: [f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0],
            ..c
        };
        assert!(encode_command(&bad, &mut b).is_err());
        let far = Command {
            q: [3000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ..c
        };
        assert!(encode_command(&far, &mut b).is_err());
        assert!(decode_command(&b[..31]).is_err());
    }

    #[test]
    fn a_robot_not_running_normally_has_no_joints_for_the_core() {
        let mut p = Ur {
            recipe: 1,
            read_timeout_ms: 20,
        };
        let mut b = [0u8; 256];
        for (mode, safety, runtime, has) in [
            (ROBOT_MODE_RUNNING, 1, RUNTIME_PLAYING, true),
            (ROBOT_MODE_RUNNING, 2, RUNTIME_PLAYING, true),
            (5, 1, RUNTIME_PLAYING, false),                  // idle
            (ROBOT_MODE_RUNNING, 3, RUNTIME_PLAYING, false), // protective stop
            (ROBOT_MODE_RUNNING, 1, 3, false),               // paused
        ] {
            let s = State {
                robot_mode: mode,
                safety_mode: safety,
                runtime_state: runtime,
                ..state()
            };
            let n = encode_state(&s, &mut b).unwrap();
            let f = p.decode(&b[..n]).unwrap();
            assert_eq!(f.ipoc, 1_234_566);
            assert_eq!(f.actual_joints.is_some(), has, "{mode} {safety} {runtime}");
        }
        let n = p.encode(0, &[0.0; 6], &[0.0; 6], true, &mut b).unwrap();
        assert_eq!(decode_command(&b[..n]).unwrap().mode, MODE_IDLE);
    }
}
