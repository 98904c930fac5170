//! The sensor thread: subscriptions to the configured topics, admission of each message
//! (age, clock alignment) and its delivery to the driver as a feed sample.

use super::*;
/// The running sensor thread.
pub struct SensorThread {
    pub(crate) stop: Arc<AtomicBool>,
    pub(crate) stats: Arc<Mutex<Vec<TopicStats>>>,
    pub(crate) thread: Option<JoinHandle<()>>,
}

impl SensorThread {
    /// The counters so far.
    pub fn stats(&self) -> Vec<TopicStats> {
        self.stats.lock().map(|s| s.clone()).unwrap_or_default()
    }

    /// Stops the thread and returns the final counters.
    pub fn finish(mut self) -> Vec<TopicStats> {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        self.stats()
    }
}

pub(crate) enum Sub {
    Wrench(Subscription<msg::WrenchStamped>),
    Point(Subscription<msg::PointStamped>),
    Pose(Subscription<msg::PoseStamped>),
}

/// A received sensor message: its header and what it gives.
pub(crate) enum Value {
    Wrench(Vec6),
    Point(Vector3<f64>),
}

impl Sub {
    /// The next message, if any (`Err`: one undecodable).
    fn take(&self) -> Result<Option<(msg::Header, Value)>, ()> {
        let v = |p: msg::Vector3| Vector3::new(p.x, p.y, p.z);
        Ok(match self {
            Sub::Wrench(s) => s.take().map_err(|_| ())?.map(|(m, _)| {
                let (f, t) = (m.wrench.force, m.wrench.torque);
                (
                    m.header,
                    Value::Wrench(Vec6::new(f.x, f.y, f.z, t.x, t.y, t.z)),
                )
            }),
            Sub::Point(s) => s
                .take()
                .map_err(|_| ())?
                .map(|(m, _)| (m.header, Value::Point(v(m.point)))),
            Sub::Pose(s) => s
                .take()
                .map_err(|_| ())?
                .map(|(m, _)| (m.header, Value::Point(v(m.pose.position)))),
        })
    }
}

pub(crate) struct TopicState {
    pub(crate) cfg: TopicSensor,
    pub(crate) sub: Sub,
    pub(crate) aligner: Option<ClockAligner>,
    pub(crate) last: Option<Instant>,
}

/// How far in the future a synchronised stamp may be (clock granularity), ns.
pub(crate) const SYNC_FUTURE_NS: i64 = 2_000_000;

/// What became of one message: the sample to hand over, or the counter to raise.
pub(crate) fn admit(
    t: &mut TopicState,
    header: &msg::Header,
    value: Value,
    (received, received_wall): (Instant, SystemTime),
    (epoch, wall_epoch): (Instant, i64),
    st: &mut TopicStats,
) -> Option<FeedSample> {
    if t.cfg
        .frame_id
        .as_ref()
        .is_some_and(|f| *f != header.frame_id)
    {
        st.wrong_frame += 1;
        return None;
    }
    let reading = match value {
        Value::Wrench(w) if w.iter().all(|v| v.is_finite()) => Reading::Wrench(w),
        Value::Point(p) if p.iter().all(|v| v.is_finite()) => Reading::Position {
            s: match t.cfg.point {
                PointMeaning::ObjectInSensor => -p,
                PointMeaning::ToolRelativeToObject => p,
            },
            lookahead: LookAhead::NONE,
        },
        _ => {
            st.malformed += 1;
            return None;
        }
    };
    if header.stamp.nanosec >= 1_000_000_000 {
        st.malformed += 1;
        return None;
    }
    let stamp = header.stamp.to_ns();
    let captured = match &mut t.aligner {
        None => {
            let age = wall_ns(received_wall) - stamp;
            if age < -SYNC_FUTURE_NS {
                st.future += 1;
                return None;
            }
            if age > ms_to_ns(t.cfg.max_age_ms) {
                st.stale += 1;
                return None;
            }
            received.checked_sub(Duration::from_nanos(age.max(0) as u64))?
        }
        Some(a) => {
            let local = received.duration_since(epoch).as_nanos() as i64;
            let r = a.observe(stamp, local);
            // Reported against the real-time clock.
            st.clock = a.estimate().map(|mut c| {
                c.offset_ns += wall_epoch as f64;
                c
            });
            st.clock_jumps = a.stats().jumps;
            match r {
                Alignment::Capture(c) => {
                    if c >= 0 {
                        epoch + Duration::from_nanos(c as u64)
                    } else {
                        epoch.checked_sub(Duration::from_nanos(c.unsigned_abs()))?
                    }
                }
                Alignment::Settling => {
                    st.settling += 1;
                    return None;
                }
                Alignment::Future => {
                    st.future += 1;
                    return None;
                }
                Alignment::Stale => {
                    st.stale += 1;
                    return None;
                }
            }
        }
    };
    if t.last.is_some_and(|l| captured <= l) {
        st.out_of_order += 1;
        return None;
    }
    t.last = Some(captured);
    Some(FeedSample {
        sensor: t.cfg.sensor,
        captured: captured.min(received),
        received,
        reading,
    })
}

pub(crate) fn sensor_loop(
    mut poll: Poll,
    mut subs: Vec<TopicState>,
    feed: SyncSender<FeedSample>,
    stats: &Mutex<Vec<TopicStats>>,
    stop: &AtomicBool,
) {
    let mut events = Events::with_capacity(16);
    let epoch = Instant::now();
    let wall_epoch = wall_ns(SystemTime::now());
    let mut local: Vec<TopicStats> = stats.lock().map(|s| s.clone()).unwrap_or_default();
    while !stop.load(Ordering::Relaxed) {
        if let Err(e) = poll.poll(&mut events, Some(Duration::from_millis(20)))
            && e.kind() != std::io::ErrorKind::Interrupted
        {
            return;
        }
        // Edge-triggered: drain every subscription.
        let mut changed = false;
        for (t, st) in subs.iter_mut().zip(local.iter_mut()) {
            loop {
                let m = t.sub.take();
                let (received, wall) = (Instant::now(), SystemTime::now());
                let (header, value) = match m {
                    Ok(Some(x)) => x,
                    Ok(None) => break,
                    Err(()) => {
                        st.received += 1;
                        st.malformed += 1;
                        changed = true;
                        break;
                    }
                };
                st.received += 1;
                changed = true;
                if let Some(s) = admit(t, &header, value, (received, wall), (epoch, wall_epoch), st)
                {
                    match feed.try_send(s) {
                        Ok(()) => st.used += 1,
                        Err(TrySendError::Full(_)) => st.dropped += 1,
                        Err(TrySendError::Disconnected(_)) => return,
                    }
                }
            }
        }
        if changed && let Ok(mut s) = stats.lock() {
            s.clone_from(&local);
        }
    }
}
