//! The `[ros2]` section at run time: the sensor thread feeding the cycle, the publisher fed by it.

use std::path::Path;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;
use std::time::SystemTime;

use anyhow::Result;
use outerloop::safety::Cause;
use outerloop_driver::udp::{Event, FeedSample};
use outerloop_ros2::msg::MsgType;
use outerloop_ros2::{Bridge, SensorThread, Snapshot};

use super::{DriveConfig, field_err};

/// Samples the sensor thread may queue for the cycle (a few cycles' worth).
const FEED_CAPACITY: usize = 64;

/// The running bridge (inactive without `[ros2]`).
#[derive(Default)]
pub struct Run {
    /// The cycle's end of the sensor channel (taken by the loop).
    pub feed: Option<Receiver<FeedSample>>,
    sensors: Option<SensorThread>,
    publish: Option<SyncSender<Snapshot>>,
    publisher: Option<JoinHandle<u64>>,
    every: u64,
    stop: Option<Cause>,
    offered: u64,
    lost: u64,
    _bridge: Option<Bridge>,
}

/// Validates `[ros2]` against the scenario's sensors and starts its threads.
pub fn start(
    config: &Path,
    cfg: &DriveConfig,
    force_sensors: &[bool],
    cycle_ns: i64,
    robot: outerloop::kinematics::Robot,
) -> Result<Run> {
    let Some(r) = &cfg.ros2 else {
        return Ok(Run::default());
    };
    let cycle_hz = 1e9 / cycle_ns as f64;
    r.validate(cycle_hz)
        .map_err(|e| anyhow::anyhow!("{}: {e}", config.display()))?;
    // An excitation run has no sensors: its topics are not subscribed.
    let sensors: Vec<_> = if force_sensors.is_empty() {
        Vec::new()
    } else {
        r.sensor.clone()
    };
    for (i, s) in sensors.iter().enumerate() {
        let Some(&force) = force_sensors.get(s.sensor) else {
            return Err(field_err(
                config,
                &format!("ros2.sensor.{i}.sensor"),
                s.sensor,
                &format!("the scenario has {} sensor(s)", force_sensors.len()),
            ));
        };
        let wrench = MsgType::parse(&s.msg_type) == Some(MsgType::WrenchStamped);
        if wrench != force {
            return Err(field_err(
                config,
                &format!("ros2.sensor.{i}.type"),
                format!("\"{}\"", s.msg_type),
                &format!(
                    "the scenario's sensor {} is a {}: it needs {}",
                    s.sensor,
                    if force { "force sensor" } else { "camera" },
                    if force {
                        "geometry_msgs/msg/WrenchStamped"
                    } else {
                        "geometry_msgs/msg/PointStamped or PoseStamped"
                    }
                ),
            ));
        }
    }
    let mut bridge = Bridge::new(r.domain_id, r.interface, "drive")
        .map_err(|e| anyhow::anyhow!("{}: [ros2]: {e}", config.display()))?;
    let mut run = Run::default();
    if !sensors.is_empty() {
        let (tx, rx) = sync_channel(FEED_CAPACITY);
        let only = outerloop_ros2::Ros2Config {
            sensor: sensors,
            ..r.clone()
        };
        run.sensors = Some(
            bridge
                .sensors(&only, tx)
                .map_err(|e| anyhow::anyhow!("{}: [ros2]: {e}", config.display()))?,
        );
        run.feed = Some(rx);
    }
    if let Some(p) = &r.publish {
        let (tx, rx) = sync_channel(4);
        run.publisher = Some(
            bridge
                .publisher(p, Box::new(move |q| robot.forward(q)), rx)
                .map_err(|e| anyhow::anyhow!("{}: [ros2]: {e}", config.display()))?,
        );
        run.publish = Some(tx);
        run.every = ((cycle_hz / p.rate_hz).round() as u64).max(1);
    }
    run._bridge = Some(bridge);
    Ok(run)
}

impl Run {
    /// Offers one event of the cycle to the publisher (never blocks, never allocates).
    pub fn offer(&mut self, e: &Event) {
        let Some(tx) = &self.publish else { return };
        match e {
            Event::Stop { cause, .. } => self.stop = Some(*cause),
            Event::Cycle(r, _) if r.k % self.every == 0 || self.stop.is_some() => {
                self.offered += 1;
                let s = Snapshot {
                    wall: SystemTime::now(),
                    record: *r,
                    stop: self.stop,
                };
                if tx.try_send(s).is_err() {
                    self.lost += 1;
                }
            }
            _ => {}
        }
    }

    /// Stops the threads; one line per topic and one for the publisher.
    pub fn finish(&mut self) -> Vec<String> {
        let mut lines: Vec<String> = self
            .sensors
            .take()
            .map(|t| t.finish().iter().map(|s| format!("sensor {s}")).collect())
            .unwrap_or_default();
        self.publish = None;
        if let Some(p) = self.publisher.take() {
            let n = p.join().unwrap_or(0);
            lines.push(format!(
                "published {n} snapshots of {} offered ({} lost: the publisher was busy)",
                self.offered, self.lost
            ));
        }
        lines
    }
}
