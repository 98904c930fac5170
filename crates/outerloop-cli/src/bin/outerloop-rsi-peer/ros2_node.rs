//! The peer's sensor node: publishes samples at their arrival instants from its own thread.

use std::sync::mpsc::{Sender, channel};
use std::time::Instant;

use anyhow::Result;
use outerloop::control::Reading;
use outerloop_ros2::Bridge;
use outerloop_ros2::msg::{self, MsgType};

/// Sends `(due, stamp_ns, reading)` to the publishing thread.
pub fn start(topic: &str, frame: &str, force: bool) -> Result<Sender<(Instant, i64, Reading)>> {
    let mut b = Bridge::new(0, std::net::IpAddr::from([127, 0, 0, 1]), "peer_sensor")
        .map_err(|e| anyhow::anyhow!("--ros2-topic {topic}: {e}"))?;
    let (tx, rx) = channel::<(Instant, i64, Reading)>();
    let frame = frame.to_owned();
    let header = move |ns: i64| msg::Header {
        stamp: msg::Time::from_ns(ns),
        frame_id: frame.clone(),
    };
    let v = |x: f64, y: f64, z: f64| msg::Vector3 { x, y, z };
    if force {
        let p = b
            .advertise::<msg::WrenchStamped>(topic, MsgType::WrenchStamped)
            .map_err(|e| anyhow::anyhow!("--ros2-topic {topic}: {e}"))?;
        std::thread::spawn(move || {
            let _keep = b;
            for (due, stamp, r) in rx {
                outerloop_driver::udp::wait_until(due);
                if let Reading::Wrench(w) = r {
                    let _ = p.publish(msg::WrenchStamped {
                        header: header(stamp),
                        wrench: msg::Wrench {
                            force: v(w[0], w[1], w[2]),
                            torque: v(w[3], w[4], w[5]),
                        },
                    });
                }
            }
        });
    } else {
        let p = b
            .advertise::<msg::PointStamped>(topic, MsgType::PointStamped)
            .map_err(|e| anyhow::anyhow!("--ros2-topic {topic}: {e}"))?;
        std::thread::spawn(move || {
            let _keep = b;
            for (due, stamp, r) in rx {
                outerloop_driver::udp::wait_until(due);
                if let Reading::Position { s, .. } = r {
                    let _ = p.publish(msg::PointStamped {
                        header: header(stamp),
                        point: v(-s.x, -s.y, -s.z),
                    });
                }
            }
        });
    }
    Ok(tx)
}

/// The peer's sensor as a ROS 2 topic (`--ros2-topic`): each sample published once, at its
/// arrival instant, stamped on a sensor clock of its own (offset and drift from the flags).
pub struct Feed {
    tx: Sender<(Instant, i64, Reading)>,
    published: std::collections::HashSet<(usize, i64)>,
    /// The real-time clock at the run's start (the sensor clock's reference), ns.
    wall0: i64,
}

impl Feed {
    /// The feed of `a.ros2_topic` for the task sensor of `sim` (none without the flag).
    pub fn start(a: &super::Args, sim: &outerloop_sim::runner::Simulation) -> Result<Option<Self>> {
        let Some(t) = &a.ros2_topic else {
            return Ok(None);
        };
        if a.restart_at.is_some() || a.stall_at.is_some() {
            anyhow::bail!("--ros2-topic: not with --restart-at or --stall-at");
        }
        let force = matches!(
            sim.sensors.get(sim.task.sensor),
            Some(outerloop_sim::sensor::SensorConfig::Force(_))
        );
        Ok(Some(Feed {
            tx: start(t, &a.ros2_frame, force)?,
            published: Default::default(),
            wall0: 0,
        }))
    }

    /// Takes the real-time clock as the sensor clock's reference (at the run's `t0`).
    pub fn begin(&mut self) {
        self.wall0 = std::time::SystemTime::now()
            .duration_since(std::time::SystemTime::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as i64);
    }

    /// Publishes the samples of cycle `k` (at `t_k`) and those arriving before the next
    /// cycle, each once, unless the topic fell silent (`--ros2-silent-at`).
    pub fn publish(
        &mut self,
        a: &super::Args,
        (k, t_k, cycle_ns): (u64, i64, i64),
        t0: Instant,
        samples: &[outerloop::control::SensorSample],
        stepper: &outerloop_sim::runner::Stepper<'_>,
    ) {
        if a.ros2_silent_at.is_some_and(|s| k >= s) {
            return;
        }
        let next = t_k + cycle_ns;
        let due: Vec<outerloop::control::SensorSample> = samples
            .iter()
            .chain(stepper.in_flight().filter(|s| s.arrival_ns <= next))
            .copied()
            .collect();
        for s in due {
            if matches!(s.reading, Reading::Lost)
                || !self.published.insert((s.sensor, s.capture_ns))
            {
                continue;
            }
            let stamp = self.wall0
                + (a.ros2_clock_offset_ms * 1e6) as i64
                + (s.capture_ns as f64 * (1.0 + a.ros2_clock_drift_ppm * 1e-6)) as i64;
            let at = t0 + std::time::Duration::from_nanos(s.arrival_ns.max(0) as u64);
            let _ = self.tx.send((at, stamp, s.reading));
        }
    }
}
