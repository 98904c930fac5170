//! The ROS 2 message types the bridge speaks, laid out field for field as their `.msg`
//! definitions (CDR follows the declaration order), with the type names DDS matches on.

use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, `0..1e9`.
    pub nanosec: u32,
}

impl Time {
    /// Nanoseconds since the clock's epoch.
    pub fn to_ns(self) -> i64 {
        i64::from(self.sec) * 1_000_000_000 + i64::from(self.nanosec)
    }

    /// From nanoseconds since the clock's epoch.
    pub fn from_ns(ns: i64) -> Self {
        Time {
            sec: ns.div_euclid(1_000_000_000) as i32,
            nanosec: ns.rem_euclid(1_000_000_000) as u32,
        }
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Capture instant (sensor data) or publication instant.
    pub stamp: Time,
    /// The frame the data are expressed in.
    pub frame_id: String,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Point` (same layout as a vector).
pub type Point = Vector3;

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

/// `geometry_msgs/msg/Wrench`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Wrench {
    /// Force, N.
    pub force: Vector3,
    /// Torque, N·m.
    pub torque: Vector3,
}

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct WrenchStamped {
    /// Header.
    pub header: Header,
    /// The wrench.
    pub wrench: Wrench,
}

/// `geometry_msgs/msg/PointStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PointStamped {
    /// Header.
    pub header: Header,
    /// The point, m.
    pub point: Point,
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position, m.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Header.
    pub header: Header,
    /// The pose.
    pub pose: Pose,
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Header.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions, rad.
    pub position: Vec<f64>,
    /// Velocities, rad/s (empty: not given).
    pub velocity: Vec<f64>,
    /// Efforts, N·m (empty: not given).
    pub effort: Vec<f64>,
}

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// 0 OK, 1 WARN, 2 ERROR, 3 STALE.
    pub level: u8,
    /// Component name.
    pub name: String,
    /// Human-readable state.
    pub message: String,
    /// Hardware identifier.
    pub hardware_id: String,
    /// Values.
    pub values: Vec<KeyValue>,
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// Header.
    pub header: Header,
    /// Statuses.
    pub status: Vec<DiagnosticStatus>,
}

/// The message types the bridge knows, by their ROS 2 names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MsgType {
    /// `geometry_msgs/msg/WrenchStamped`.
    WrenchStamped,
    /// `geometry_msgs/msg/PointStamped`.
    PointStamped,
    /// `geometry_msgs/msg/PoseStamped`.
    PoseStamped,
    /// `sensor_msgs/msg/JointState`.
    JointState,
    /// `diagnostic_msgs/msg/DiagnosticArray`.
    DiagnosticArray,
}

impl MsgType {
    /// Every type, for error messages.
    pub const ALL: [MsgType; 5] = [
        MsgType::WrenchStamped,
        MsgType::PointStamped,
        MsgType::PoseStamped,
        MsgType::JointState,
        MsgType::DiagnosticArray,
    ];

    /// `(package, type)`.
    pub fn parts(self) -> (&'static str, &'static str) {
        match self {
            MsgType::WrenchStamped => ("geometry_msgs", "WrenchStamped"),
            MsgType::PointStamped => ("geometry_msgs", "PointStamped"),
            MsgType::PoseStamped => ("geometry_msgs", "PoseStamped"),
            MsgType::JointState => ("sensor_msgs", "JointState"),
            MsgType::DiagnosticArray => ("diagnostic_msgs", "DiagnosticArray"),
        }
    }

    /// `package/msg/Type`.
    pub fn name(self) -> String {
        let (p, t) = self.parts();
        format!("{p}/msg/{t}")
    }

    /// Parses `package/msg/Type` (or `package/Type`).
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|t| {
            let (p, n) = t.parts();
            s == t.name() || s == format!("{p}/{n}")
        })
    }

    /// Whether it carries a sensor sample.
    pub fn is_sensor(self) -> bool {
        matches!(
            self,
            MsgType::WrenchStamped | MsgType::PointStamped | MsgType::PoseStamped
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_convert_both_ways_also_before_the_epoch() {
        for ns in [
            0i64,
            1,
            999_999_999,
            1_000_000_000,
            -1,
            -1_500_000_000,
            1_765_000_000_123_456_789,
        ] {
            let t = Time::from_ns(ns);
            assert!(t.nanosec < 1_000_000_000);
            assert_eq!(t.to_ns(), ns);
        }
    }

    #[test]
    fn type_names_parse_in_both_spellings_and_nothing_else() {
        assert_eq!(
            MsgType::parse("geometry_msgs/msg/WrenchStamped"),
            Some(MsgType::WrenchStamped)
        );
        assert_eq!(
            MsgType::parse("sensor_msgs/JointState"),
            Some(MsgType::JointState)
        );
        assert_eq!(MsgType::parse("geometry_msgs/msg/Wrench"), None);
        assert_eq!(MsgType::parse("WrenchStamped"), None);
    }
}
