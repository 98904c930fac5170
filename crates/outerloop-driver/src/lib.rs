//! Robot drivers for outerloop: a law drives a robot that only offers a positional interface.
//!
//! ```text
//! robots::<protocol> ──decode──► pipeline::DriverCore (sessions, robot clock, law.step,
//!   safety and following monitors, sensor watchdog, braking stop) ──encode──► robots::<protocol>
//! sensors::{ols1, netft} ──samples with capture instants──► pipeline (queued per cycle)
//! udp (RSI, EGM) / robots::ur (RTDE + reverse interface over TCP): the socket loops
//! ```
//!
//! - [`pipeline`]: the protocol-neutral cycle: one robot frame in, one answer out, no sockets,
//!   no allocation after construction. It knows the [`robots::Protocol`] trait only.
//! - [`robots`]: one adapter per protocol — [`robots::kuka_rsi`] (KUKA RSI, XML over UDP),
//!   [`robots::abb_egm`] (ABB EGM joint mode, protobuf over UDP), [`robots::ur`] (Universal
//!   Robots, RTDE and the reverse interface over TCP).
//! - [`sensors`]: sensor feeds — [`sensors::ols1`] (the OLS1 sample datagram any sensor process
//!   can send), [`sensors::netft`] (an ATI Net F/T bridged to OLS1).
//! - [`udp`]: the real-time UDP loop (robot and sensor sockets, signals, the log's events).
//! - [`wire`]: what the text codecs share (refusals naming the offending text, fixed buffers).

pub mod pipeline;
pub mod robots;
pub mod run;
pub mod sensors;
pub mod udp;
pub mod wire;

pub use pipeline::RobotFrame;
