//! The bridge itself (feature `dds`): DDS participant, sensor subscriptions, state publisher.

use std::net::{IpAddr, Ipv4Addr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

use nalgebra::Vector3;
use outerloop::Vec6;
use outerloop::clock::{Alignment, ClockAligner, ClockEstimate};
use outerloop::control::{LookAhead, Reading};
use outerloop::kinematics::Joints;
use outerloop::safety::{Cause, SensorState, Verdict};
use outerloop_driver::pipeline::CycleRecord;
use outerloop_driver::udp::FeedSample;
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::dds::{Context, Node, Publisher, Subscription};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, QosProfile};
use serde::Deserialize;

use crate::msg::{self, MsgType};

mod config;
mod sensor;

use config::topic_name;
pub use config::{
    ClockMode, MAX_TOPIC_LEN, PointMeaning, PublishConfig, Ros2Config, TopicSensor,
    interface_problem, topic_name_problem,
};
pub use sensor::SensorThread;
use sensor::{Sub, TopicState, sensor_loop};

/// What went wrong.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A configuration value is not usable.
    #[error("{field} = {value}: {reason}")]
    Config {
        /// The field (dotted path in the drive config).
        field: String,
        /// Its value.
        value: String,
        /// Why.
        reason: String,
    },
    /// DDS refused something.
    #[error("DDS: {0}")]
    Dds(String),
}

fn config(field: impl Into<String>, value: impl std::fmt::Display, reason: &str) -> Error {
    Error::Config {
        field: field.into(),
        value: value.to_string(),
        reason: reason.to_owned(),
    }
}

fn dds(what: &str, e: impl std::fmt::Debug) -> Error {
    Error::Dds(format!("{what}: {e:?}"))
}

/// Control QoS: best effort, volatile, keep last 1.
pub fn control_qos() -> QosProfile {
    QosProfile::subscription_default()
}

/// A DDS participant on one interface, and the node the bridge's topics belong to.
pub struct Bridge {
    node: Node,
    // Kept alive for the node's lifetime.
    _context: Context,
}

impl Bridge {
    /// Joins `domain_id` on `interface` only, as node `/outerloop/<name>`.
    pub fn new(domain_id: u16, interface: IpAddr, name: &str) -> Result<Self, Error> {
        // An address this machine does not have would leave DDS without an interface to keep
        // to (RustDDS then warns and may use the others): refuse it by name first.
        if let Some(why) = interface_problem(interface) {
            return Err(config("interface", interface, why));
        }
        if let Err(e) = std::net::UdpSocket::bind((interface, 0)) {
            return Err(config(
                "interface",
                interface,
                &format!("not an address of this machine ({e})"),
            ));
        }
        let dp = DomainParticipantBuilder::new(domain_id)
            .with_only_networks([interface])
            .build()
            .map_err(|e| dds("domain participant", e))?;
        let context = Context::from_domain_participant(dp).map_err(|e| dds("context", e))?;
        let node = context
            .new_node(
                NodeName::new("/outerloop", name).map_err(|e| dds("node name", e))?,
                NodeOptions::new().enable_rosout(false),
            )
            .map_err(|e| dds("node", e))?;
        Ok(Bridge {
            node,
            _context: context,
        })
    }

    fn topic(&mut self, name: &str, t: MsgType) -> Result<ros2_client::dds::rustdds::Topic, Error> {
        let (p, n) = t.parts();
        self.node
            .create_topic(
                &topic_name("topic", name)?,
                MessageTypeName::new(p, n),
                &control_qos(),
            )
            .map_err(|e| dds(&format!("topic {name}"), e))
    }

    /// A subscription of type `M` to `topic`.
    pub fn subscribe<M: 'static + serde::de::DeserializeOwned>(
        &mut self,
        topic: &str,
        t: MsgType,
    ) -> Result<Subscription<M>, Error> {
        let tp = self.topic(topic, t)?;
        self.node
            .create_subscription::<M>(&tp, Some(control_qos()))
            .map_err(|e| dds(&format!("subscription {topic}"), e))
    }

    /// A publisher of type `M` on `topic`.
    pub fn advertise<M: serde::Serialize>(
        &mut self,
        topic: &str,
        t: MsgType,
    ) -> Result<Publisher<M>, Error> {
        let tp = self.topic(topic, t)?;
        self.node
            .create_publisher::<M>(&tp, Some(control_qos()))
            .map_err(|e| dds(&format!("publisher {topic}"), e))
    }

    /// Starts the sensor thread: every `[[ros2.sensor]]` of `cfg`, samples into `feed`.
    pub fn sensors(
        &mut self,
        cfg: &Ros2Config,
        feed: SyncSender<FeedSample>,
    ) -> Result<SensorThread, Error> {
        let mut subs = Vec::new();
        for (i, s) in cfg.sensor.iter().enumerate() {
            let field = format!("ros2.sensor.{i}.type");
            let t = MsgType::parse(&s.msg_type)
                .filter(|t| t.is_sensor())
                .ok_or_else(|| config(&field, &s.msg_type, "not a sensor message type"))?;
            let sub = match t {
                MsgType::WrenchStamped => Sub::Wrench(self.subscribe(&s.topic, t)?),
                MsgType::PointStamped => Sub::Point(self.subscribe(&s.topic, t)?),
                _ => Sub::Pose(self.subscribe(&s.topic, t)?),
            };
            let aligner = match s.clock {
                ClockMode::Synchronized => None,
                ClockMode::Estimate => Some(
                    ClockAligner::new(
                        ms_to_ns(s.min_latency_ms),
                        ms_to_ns(s.max_age_ms),
                        s.settle_samples,
                    )
                    .map_err(|e| config(format!("ros2.sensor.{i}"), &s.topic, &e.to_string()))?,
                ),
            };
            subs.push(TopicState {
                cfg: s.clone(),
                sub,
                aligner,
                last: None,
            });
        }
        let stats = Arc::new(Mutex::new(
            cfg.sensor
                .iter()
                .map(|s| TopicStats {
                    topic: s.topic.clone(),
                    ..TopicStats::default()
                })
                .collect::<Vec<_>>(),
        ));
        let stop = Arc::new(AtomicBool::new(false));
        let poll = Poll::new().map_err(|e| dds("poll", e))?;
        for (i, t) in subs.iter_mut().enumerate() {
            let r = poll.registry();
            match &mut t.sub {
                Sub::Wrench(s) => r.register(s, Token(i), Interest::READABLE),
                Sub::Point(s) => r.register(s, Token(i), Interest::READABLE),
                Sub::Pose(s) => r.register(s, Token(i), Interest::READABLE),
            }
            .map_err(|e| dds("poll register", e))?;
        }
        let thread = {
            let (stats, stop) = (stats.clone(), stop.clone());
            std::thread::Builder::new()
                .name("ros2-sensors".into())
                .spawn(move || sensor_loop(poll, subs, feed, &stats, &stop))
                .map_err(|e| dds("thread", e))?
        };
        Ok(SensorThread {
            stop,
            stats,
            thread: Some(thread),
        })
    }

    /// Starts the publishing thread: it publishes each [`Snapshot`] from `rx` (until the
    /// sending side is dropped) as joint states, commands, the desired pose (`fk` of the
    /// requested joints) and diagnostics.
    pub fn publisher(
        &mut self,
        cfg: &PublishConfig,
        fk: Box<dyn Fn(&Joints) -> outerloop::Pose + Send>,
        rx: Receiver<Snapshot>,
    ) -> Result<JoinHandle<u64>, Error> {
        let ns = cfg.namespace.trim_end_matches('/');
        let actual =
            self.advertise::<msg::JointState>(&format!("{ns}/joint_states"), MsgType::JointState)?;
        let commanded = self
            .advertise::<msg::JointState>(&format!("{ns}/joint_commands"), MsgType::JointState)?;
        let desired = self
            .advertise::<msg::PoseStamped>(&format!("{ns}/desired_pose"), MsgType::PoseStamped)?;
        let diag =
            self.advertise::<msg::DiagnosticArray>("/diagnostics", MsgType::DiagnosticArray)?;
        let frame = cfg.frame_id.clone();
        std::thread::Builder::new()
            .name("ros2-publish".into())
            .spawn(move || {
                let mut n = 0u64;
                for s in rx {
                    let header = msg::Header {
                        stamp: msg::Time::from_ns(wall_ns(s.wall)),
                        frame_id: String::new(),
                    };
                    let joints = |q: &Joints| msg::JointState {
                        header: header.clone(),
                        name: (1..=q.len()).map(|j| format!("a{j}")).collect(),
                        position: q.to_vec(),
                        velocity: Vec::new(),
                        effort: Vec::new(),
                    };
                    let x = fk(&s.record.q_request);
                    let (t, r) = (x.translation.vector, x.rotation.quaternion());
                    let pose = msg::PoseStamped {
                        header: msg::Header {
                            frame_id: frame.clone(),
                            ..header.clone()
                        },
                        pose: msg::Pose {
                            position: msg::Vector3 {
                                x: t.x,
                                y: t.y,
                                z: t.z,
                            },
                            orientation: msg::Quaternion {
                                x: r.i,
                                y: r.j,
                                z: r.k,
                                w: r.w,
                            },
                        },
                    };
                    // Publishing is best effort: a failed write loses one snapshot.
                    let _ = actual.publish(joints(&s.record.q_actual));
                    let _ = commanded.publish(joints(&s.record.q_command));
                    let _ = desired.publish(pose);
                    let _ = diag.publish(diagnostics(header, &s));
                    n += 1;
                }
                n
            })
            .map_err(|e| dds("thread", e))
    }
}

fn ms_to_ns(ms: f64) -> i64 {
    (ms * 1e6).round() as i64
}

fn wall_ns(t: SystemTime) -> i64 {
    match t.duration_since(SystemTime::UNIX_EPOCH) {
        Ok(d) => d.as_nanos() as i64,
        Err(e) => -(e.duration().as_nanos() as i64),
    }
}

/// What the cycle hands the publisher.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot {
    /// The PC's real-time clock at the cycle (the messages' stamp).
    pub wall: SystemTime,
    /// The cycle.
    pub record: CycleRecord,
    /// The stop cause, once there is one.
    pub stop: Option<Cause>,
}

/// The driver's state as one diagnostic status: OK while the monitor passes and the sensor is
/// fresh, WARN while it limits or predicts across a gap, ERROR when stopping.
pub fn diagnostics(header: msg::Header, s: &Snapshot) -> msg::DiagnosticArray {
    let r = &s.record;
    let (level, message) = match (r.verdict, s.stop) {
        (Verdict::Stopping(c), _) => (2, format!("stopping: {c}")),
        (_, Some(c)) => (2, format!("stopped: {c}")),
        (Verdict::Limited(c), _) => (1, format!("limited: {c}")),
        (Verdict::Passed, _) => match r.sensor {
            SensorState::Fresh => (0, "running".to_owned()),
            SensorState::Predicting { age_ns } => (
                1,
                format!(
                    "predicting across a sensor gap of {:.1} ms",
                    age_ns as f64 * 1e-6
                ),
            ),
            SensorState::Hold => (1, "holding: no sensor sample".to_owned()),
        },
    };
    let kv = |k: &str, v: String| msg::KeyValue {
        key: k.to_owned(),
        value: v,
    };
    msg::DiagnosticArray {
        header,
        status: vec![msg::DiagnosticStatus {
            level,
            name: "outerloop: drive".to_owned(),
            message,
            hardware_id: String::new(),
            values: vec![
                kv("cycle", r.k.to_string()),
                kv("ipoc", r.ipoc.to_string()),
                kv("t_s", format!("{:.6}", r.t_ns as f64 * 1e-9)),
                kv("following_error_rad", format!("{:.6}", r.following_error)),
                kv("law_failed", r.law_failed.to_string()),
            ],
        }],
    }
}

/// Counters of one sensor topic.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TopicStats {
    /// The topic.
    pub topic: String,
    /// Messages received.
    pub received: u64,
    /// Handed to the cycle.
    pub used: u64,
    /// Learned from while the clock estimate settled.
    pub settling: u64,
    /// Stamped after they were received.
    pub future: u64,
    /// Older than `max_age_ms`.
    pub stale: u64,
    /// Captured no later than the last one used.
    pub out_of_order: u64,
    /// In another `frame_id` than the configured one.
    pub wrong_frame: u64,
    /// Not finite, or a stamp with `nanosec ≥ 1e9`, or undecodable.
    pub malformed: u64,
    /// The channel to the cycle was full.
    pub dropped: u64,
    /// Restarts of the clock estimate after a jump.
    pub clock_jumps: u64,
    /// The clock estimate (with `clock = "estimate"`).
    pub clock: Option<ClockEstimate>,
}

impl std::fmt::Display for TopicStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: {} received, {} used, {} settling, {} future, {} stale, {} out of order, {} wrong frame, {} malformed, {} dropped",
            self.topic,
            self.received,
            self.used,
            self.settling,
            self.future,
            self.stale,
            self.out_of_order,
            self.wrong_frame,
            self.malformed,
            self.dropped
        )?;
        if let Some(c) = self.clock {
            write!(
                f,
                "; clock: reception − stamp {:.3} ms (offset + least latency, on the real-time clock), drift {:.1} ppm, jitter {:.3} ms over {} samples, {} jumps",
                c.offset_ns * 1e-6,
                c.drift_ppm,
                c.jitter_ns * 1e-6,
                c.samples,
                self.clock_jumps
            )?;
        }
        Ok(())
    }
}

/// A message with a header.
pub trait Stamped: serde::Serialize + serde::de::DeserializeOwned + 'static {
    /// Its header.
    fn header(&self) -> &msg::Header;
}

macro_rules! stamped {
    ($($t:ty),*) => {$(
        impl Stamped for $t {
            fn header(&self) -> &msg::Header {
                &self.header
            }
        }
    )*};
}
stamped!(
    msg::WrenchStamped,
    msg::PointStamped,
    msg::PoseStamped,
    msg::JointState,
    msg::DiagnosticArray
);

/// `outerloop ros2-echo`: prints up to `count` messages of `topic` as JSON lines (the topic,
/// the type, the reception instant and the stamp in ns of the real-time clock, the frame and
/// the message), waiting at most `timeout` for all of them. Returns how many came.
pub fn echo(
    bridge: &mut Bridge,
    topic: &str,
    t: MsgType,
    count: usize,
    timeout: Duration,
    out: &mut dyn FnMut(String),
) -> Result<usize, Error> {
    fn typed<M: Stamped>(
        bridge: &mut Bridge,
        topic: &str,
        t: MsgType,
        count: usize,
        timeout: Duration,
        out: &mut dyn FnMut(String),
    ) -> Result<usize, Error> {
        let mut sub = bridge.subscribe::<M>(topic, t)?;
        let mut poll = Poll::new().map_err(|e| dds("poll", e))?;
        poll.registry()
            .register(&mut sub, Token(0), Interest::READABLE)
            .map_err(|e| dds("poll register", e))?;
        let mut events = Events::with_capacity(4);
        let end = Instant::now() + timeout;
        let mut n = 0;
        while n < count {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            if let Err(e) = poll.poll(&mut events, Some(left.min(Duration::from_millis(50))))
                && e.kind() != std::io::ErrorKind::Interrupted
            {
                return Err(dds("poll", e));
            }
            while n < count {
                match sub.take() {
                    Ok(Some((m, _))) => {
                        let line = serde_json::json!({
                            "topic": topic,
                            "type": t.name(),
                            "received_ns": wall_ns(SystemTime::now()),
                            "stamp_ns": m.header().stamp.to_ns(),
                            "frame_id": m.header().frame_id,
                            "message": m,
                        });
                        out(line.to_string());
                        n += 1;
                    }
                    Ok(None) => break,
                    Err(e) => return Err(dds(&format!("undecodable message on {topic}"), e)),
                }
            }
        }
        Ok(n)
    }
    match t {
        MsgType::WrenchStamped => {
            typed::<msg::WrenchStamped>(bridge, topic, t, count, timeout, out)
        }
        MsgType::PointStamped => typed::<msg::PointStamped>(bridge, topic, t, count, timeout, out),
        MsgType::PoseStamped => typed::<msg::PoseStamped>(bridge, topic, t, count, timeout, out),
        MsgType::JointState => typed::<msg::JointState>(bridge, topic, t, count, timeout, out),
        MsgType::DiagnosticArray => {
            typed::<msg::DiagnosticArray>(bridge, topic, t, count, timeout, out)
        }
    }
}

#[cfg(test)]
mod name_tests {
    use super::*;

    #[test]
    fn topic_names_follow_the_ros2_rules_and_say_why_not() {
        for ok in ["/ft_sensor/wrench", "/cam", "/a1/b_2/c"] {
            assert_eq!(topic_name_problem(ok), None, "{ok}");
        }
        for (bad, word) in [
            ("cam", "absolute"),
            ("/a b", "' '"),
            ("/a//b", "empty token"),
            ("/a/", "empty token"),
            ("/", "empty token"),
            ("/1cam", "starts with a digit"),
            ("/a__b", "__"),
            ("/ü", "not allowed"),
        ] {
            let why = topic_name_problem(bad).unwrap_or_default();
            assert!(why.contains(word), "{bad}: {why}");
        }
        let long = format!("/{}", "a".repeat(100_000));
        assert!(topic_name_problem(&long).unwrap().contains("at most 253"));
        let e = topic_name("ros2.sensor.0.topic", &long)
            .unwrap_err()
            .to_string();
        assert!(e.len() < 200, "{e}");
    }

    #[test]
    fn only_unicast_interface_addresses() {
        for bad in ["0.0.0.0", "255.255.255.255", "239.255.0.1", "::", "ff02::1"] {
            assert!(interface_problem(bad.parse().unwrap()).is_some(), "{bad}");
        }
        for ok in ["127.0.0.1", "192.168.1.10", "::1"] {
            assert!(interface_problem(ok.parse().unwrap()).is_none(), "{ok}");
        }
    }
}
