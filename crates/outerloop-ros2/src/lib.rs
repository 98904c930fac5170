//! ROS 2 for outerloop, without a ROS installation: DDS from the pure-Rust `ros2-client`
//! (RustDDS).
//!
//! - **Sensors in** ([`Bridge::sensors`]): subscriptions to `geometry_msgs/msg/WrenchStamped`,
//!   `PointStamped` and `PoseStamped` topics, each the sensor of a given index. Each message's
//!   `header.stamp` becomes a capture instant on this process's monotonic clock — directly when
//!   the stamps are on this PC's clock ([`ClockMode::Synchronized`]: the same host, PTP or
//!   chrony), or through [`outerloop::clock::ClockAligner`]'s online offset-and-drift estimate
//!   ([`ClockMode::Estimate`]). The samples go to the driver's cycle through a bounded channel
//!   of [`FeedSample`]s (`std::sync::mpsc::sync_channel`: preallocated, `try_send` never
//!   blocks nor allocates), where `udp::run_with_feed` puts them on the robot's time base.
//!   Refused messages are counted by cause ([`TopicStats`]): wrong `frame_id`, non-finite
//!   values, stamped in the future or older than `max_age_ms`, older than the last one used
//!   (out of order), and dropped because the cycle had not taken the previous ones.
//! - **State out** ([`Bridge::publisher`]): `sensor_msgs/msg/JointState` (actual and
//!   commanded), the desired flange pose as `PoseStamped` and the driver's state and stop
//!   cause as `diagnostic_msgs/msg/DiagnosticArray` on `/diagnostics`, from snapshots the
//!   cycle hands over at a set rate (`try_send`; a busy publisher loses snapshots, never time).
//! - **QoS** for control: best effort, volatile, keep last 1 — a late sample is worth nothing
//!   and a retransmission would only delay the next one. Publishers are best effort too, so
//!   that a slow subscriber can never stall the publishing thread.
//! - **Network**: the participant uses only the configured interface (default loopback) for
//!   discovery, multicast and the locators it advertises, so by default no DDS packet leaves
//!   the machine. A camera or F/T node on another host needs that host's interface address
//!   configured (and multicast on it, or the peers' addresses in their own configuration).

//!
//! The DDS stack is behind the feature `dds` (the command line's `ros2` feature turns it on):
//! without it only the message types ([`msg`]) and the test namespace ([`netns`]) are built.

pub mod msg;
pub mod netns;

#[cfg(feature = "dds")]
mod bridge;
#[cfg(feature = "dds")]
pub use bridge::*;
