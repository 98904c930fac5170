//! The `[ros2]` section of a drive configuration: its types, defaults and checks (topic
//! names, interfaces).

use super::*;
pub(crate) fn loopback() -> IpAddr {
    IpAddr::V4(Ipv4Addr::LOCALHOST)
}

/// The `[ros2]` section of a drive configuration.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2Config {
    /// DDS domain (`ROS_DOMAIN_ID`), 0..=232.
    #[serde(default)]
    pub domain_id: u16,
    /// The one network interface DDS uses, by its address (default 127.0.0.1: nothing leaves
    /// the machine).
    #[serde(default = "loopback")]
    pub interface: IpAddr,
    /// Sensor topics.
    #[serde(default)]
    pub sensor: Vec<TopicSensor>,
    /// Publishing of the driver's state (off without this table).
    pub publish: Option<PublishConfig>,
}

/// How a topic's stamps relate to this PC's clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClockMode {
    /// `header.stamp` is on this PC's real-time clock (same host, or PTP/chrony-synchronised).
    Synchronized,
    /// The sensor's clock is its own: offset and drift are estimated online.
    Estimate,
}

/// What a point or pose message gives.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointMeaning {
    /// The sensed object in the sensor frame (what a detector publishes): the reading is its
    /// negative, the tool relative to the object (eq. 11), with the sensor frame's origin at
    /// the tool point.
    ObjectInSensor,
    /// Already the tool relative to the object in the sensor frame (eq. 11).
    ToolRelativeToObject,
}

pub(crate) fn synchronized() -> ClockMode {
    ClockMode::Synchronized
}
pub(crate) fn object_in_sensor() -> PointMeaning {
    PointMeaning::ObjectInSensor
}
pub(crate) fn default_max_age() -> f64 {
    200.0
}
pub(crate) fn default_settle() -> usize {
    3
}

/// One `[[ros2.sensor]]`: a topic that is a sensor of the law.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopicSensor {
    /// Absolute topic name, e.g. `/ft_sensor/wrench`.
    pub topic: String,
    /// `geometry_msgs/msg/WrenchStamped`, `…/PointStamped` or `…/PoseStamped`.
    #[serde(rename = "type")]
    pub msg_type: String,
    /// The scenario's sensor index it feeds.
    #[serde(default)]
    pub sensor: usize,
    /// The `header.frame_id` expected (the sensor's mount frame); messages in another frame
    /// are refused. Unset: any.
    pub frame_id: Option<String>,
    /// `synchronized` (default) or `estimate`.
    #[serde(default = "synchronized")]
    pub clock: ClockMode,
    /// With `estimate`: the least time from capture to reception, ms (see
    /// `outerloop::clock`: it cannot be measured from the stamps; calibrate the rest).
    #[serde(default)]
    pub min_latency_ms: f64,
    /// Messages older than this when received are refused, ms.
    #[serde(default = "default_max_age")]
    pub max_age_ms: f64,
    /// With `estimate`: samples learned from before the first is used.
    #[serde(default = "default_settle")]
    pub settle_samples: usize,
    /// For points and poses: `object_in_sensor` (default) or `tool_relative_to_object`.
    #[serde(default = "object_in_sensor")]
    pub point: PointMeaning,
}

pub(crate) fn default_rate() -> f64 {
    50.0
}
pub(crate) fn default_namespace() -> String {
    "/outerloop".to_owned()
}
pub(crate) fn default_frame() -> String {
    "base".to_owned()
}

/// `[ros2.publish]`: what the driver publishes.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PublishConfig {
    /// Publications per second (at most the robot's cycle rate).
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// Namespace of `joint_states`, `joint_commands` and `desired_pose`.
    #[serde(default = "default_namespace")]
    pub namespace: String,
    /// `frame_id` of the desired pose (the robot's base).
    #[serde(default = "default_frame")]
    pub frame_id: String,
}

/// Longest topic name accepted (DDS names are at most 256 characters, with `rt/` before).
pub const MAX_TOPIC_LEN: usize = 253;

/// Why `topic` is not an absolute ROS 2 topic name, in words (`None`: it is one): `/` then
/// tokens of ASCII letters, digits and `_` separated by single `/`, no token starting with a
/// digit, no `__`, no trailing `/`, at most [`MAX_TOPIC_LEN`] characters.
pub fn topic_name_problem(topic: &str) -> Option<String> {
    if !topic.starts_with('/') {
        return Some("must be an absolute topic name (starting with /)".into());
    }
    if topic.len() > MAX_TOPIC_LEN {
        return Some(format!(
            "is {} characters long: a topic name has at most {MAX_TOPIC_LEN}",
            topic.len()
        ));
    }
    if let Some((i, c)) = topic
        .char_indices()
        .find(|(_, c)| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '/'))
    {
        return Some(format!(
            "the character {c:?} (at {i}) is not allowed: a ROS 2 name has tokens of letters, digits and _ separated by /"
        ));
    }
    if topic.len() == 1 || topic.ends_with('/') || topic.contains("//") {
        return Some("has an empty token (a trailing / or //)".into());
    }
    if let Some(t) = topic[1..]
        .split('/')
        .find(|t| t.starts_with(|c: char| c.is_ascii_digit()))
    {
        return Some(format!("the token \"{t}\" starts with a digit"));
    }
    if topic.contains("__") {
        return Some("contains __ (repeated underscores are reserved)".into());
    }
    None
}

pub(crate) fn topic_name(field: &str, topic: &str) -> Result<Name, Error> {
    let shown = || {
        let cut: String = topic.chars().take(40).collect();
        if cut.len() < topic.len() {
            format!("\"{cut}…\"")
        } else {
            format!("\"{topic}\"")
        }
    };
    if let Some(why) = topic_name_problem(topic) {
        return Err(config(field, shown(), &why));
    }
    Name::parse(topic).map_err(|e| config(field, shown(), &format!("not a ROS 2 name ({e:?})")))
}

/// Why `a` cannot be the one interface DDS uses, if it cannot: the docs ask for a unicast
/// address of this PC (0.0.0.0 would be every interface, a broadcast or multicast address
/// none).
pub fn interface_problem(a: IpAddr) -> Option<&'static str> {
    if a.is_unspecified() {
        return Some(
            "is the unspecified address (every interface): give one address of this machine",
        );
    }
    if a.is_multicast() {
        return Some("is a multicast address: give a unicast address of this machine");
    }
    if let IpAddr::V4(v4) = a
        && v4.is_broadcast()
    {
        return Some("is the broadcast address: give a unicast address of this machine");
    }
    None
}

impl Ros2Config {
    /// Checks every field; `cycle_hz` is the robot's cycle rate.
    pub fn validate(&self, cycle_hz: f64) -> Result<(), Error> {
        if let Some(why) = interface_problem(self.interface) {
            return Err(config("ros2.interface", self.interface, why));
        }
        if self.domain_id > 232 {
            return Err(config(
                "ros2.domain_id",
                self.domain_id,
                "must be in 0..=232",
            ));
        }
        for (i, s) in self.sensor.iter().enumerate() {
            let f = |name: &str| format!("ros2.sensor.{i}.{name}");
            topic_name(&f("topic"), &s.topic)?;
            let t = MsgType::parse(&s.msg_type).filter(|t| t.is_sensor());
            if t.is_none() {
                return Err(config(
                    f("type"),
                    format!("\"{}\"", s.msg_type),
                    "must be geometry_msgs/msg/WrenchStamped, PointStamped or PoseStamped",
                ));
            }
            if !(s.max_age_ms.is_finite() && s.max_age_ms > 0.0 && s.max_age_ms <= 10_000.0) {
                return Err(config(
                    f("max_age_ms"),
                    s.max_age_ms,
                    "must be in (0, 10000] ms",
                ));
            }
            if !(s.min_latency_ms.is_finite()
                && s.min_latency_ms >= 0.0
                && s.min_latency_ms < s.max_age_ms)
            {
                return Err(config(
                    f("min_latency_ms"),
                    s.min_latency_ms,
                    "must be in [0, max_age_ms) ms",
                ));
            }
            if s.clock == ClockMode::Synchronized && s.min_latency_ms != 0.0 {
                return Err(config(
                    f("min_latency_ms"),
                    s.min_latency_ms,
                    "only with clock = \"estimate\" (synchronised stamps are the capture instants)",
                ));
            }
            if !(1..=ClockAligner::WINDOW).contains(&s.settle_samples) {
                return Err(config(
                    f("settle_samples"),
                    s.settle_samples,
                    "must be in 1..=512",
                ));
            }
            if let Some(j) = self.sensor[..i].iter().position(|o| o.topic == s.topic) {
                return Err(config(
                    f("topic"),
                    format!("\"{}\"", s.topic),
                    &format!("already ros2.sensor.{j}'s"),
                ));
            }
        }
        if let Some(p) = &self.publish {
            if !(p.rate_hz.is_finite() && p.rate_hz > 0.0 && p.rate_hz <= cycle_hz) {
                return Err(config(
                    "ros2.publish.rate_hz",
                    p.rate_hz,
                    &format!("must be in (0, {cycle_hz}] (the robot's cycle rate)"),
                ));
            }
            topic_name("ros2.publish.namespace", &format!("{}/x", p.namespace))?;
        }
        Ok(())
    }
}
