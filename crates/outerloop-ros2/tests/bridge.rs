//! The sensor bridge over real DDS on loopback, each test in a network namespace of its own:
//! a publisher in this process, the bridge's feed checked sample by sample.

#![cfg(feature = "dds")]

use std::net::{IpAddr, Ipv4Addr};
use std::sync::mpsc::{Receiver, sync_channel};
use std::time::{Duration, Instant, SystemTime};

use outerloop::control::Reading;
use outerloop_driver::udp::FeedSample;
use outerloop_ros2::msg::{Header, MsgType, Time, Vector3, Wrench, WrenchStamped};
use outerloop_ros2::netns::isolated;
use outerloop_ros2::{Bridge, ClockMode, PointMeaning, Ros2Config, TopicSensor, TopicStats};

const LO: IpAddr = IpAddr::V4(Ipv4Addr::LOCALHOST);

fn wall_ns() -> i64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as i64
}

fn sensor(topic: &str, clock: ClockMode, min_latency_ms: f64) -> TopicSensor {
    TopicSensor {
        topic: topic.to_owned(),
        msg_type: "geometry_msgs/msg/WrenchStamped".to_owned(),
        sensor: 0,
        frame_id: Some("ft".to_owned()),
        clock,
        min_latency_ms,
        max_age_ms: 200.0,
        settle_samples: 3,
        point: PointMeaning::ObjectInSensor,
    }
}

/// The bridge's config with `/ft/wrench` as its one sensor.
fn one_topic(clock: ClockMode, min_latency_ms: f64) -> Ros2Config {
    Ros2Config {
        domain_id: 0,
        interface: LO,
        sensor: vec![sensor("/ft/wrench", clock, min_latency_ms)],
        publish: None,
    }
}

/// `a − b`, s (signed).
fn seconds(a: Instant, b: Instant) -> f64 {
    if a > b {
        (a - b).as_secs_f64()
    } else {
        -(b - a).as_secs_f64()
    }
}

fn wrench(index: usize, stamp_ns: i64, frame: &str) -> WrenchStamped {
    WrenchStamped {
        header: Header {
            stamp: Time::from_ns(stamp_ns),
            frame_id: frame.to_owned(),
        },
        wrench: Wrench {
            force: Vector3 {
                x: index as f64,
                y: 0.0,
                z: -20.0,
            },
            torque: Vector3::default(),
        },
    }
}

/// Publishes until the bridge has handed over a first sample (discovery), then `n` messages
/// every 10 ms from `stamp(i, instant)`; returns the instant each message was sent and the
/// feed's samples.
fn exchange(
    cfg: &Ros2Config,
    n: usize,
    stamp: &mut dyn FnMut(usize, Instant) -> (i64, &'static str),
) -> (Vec<Instant>, Vec<FeedSample>, Vec<TopicStats>) {
    let mut publisher = Bridge::new(0, LO, "test_publisher").unwrap();
    let p = publisher
        .advertise::<WrenchStamped>(&cfg.sensor[0].topic, MsgType::WrenchStamped)
        .unwrap();
    let mut receiver = Bridge::new(0, LO, "test_bridge").unwrap();
    let (tx, rx): (_, Receiver<FeedSample>) = sync_channel(4096);
    let thread = receiver.sensors(cfg, tx).unwrap();
    // Discovery: a message every 20 ms until one is received (counted as the run's warm-up).
    let t0 = Instant::now();
    while thread.stats()[0].received == 0 {
        assert!(t0.elapsed() < Duration::from_secs(20), "no discovery");
        let _ = p.publish(wrench(usize::MAX, wall_ns() - 1_000_000_000_000, "warmup"));
        std::thread::sleep(Duration::from_millis(20));
    }
    let warm = thread.stats()[0].clone();
    let mut sent = Vec::new();
    for i in 0..n {
        let at = Instant::now();
        let (s, frame) = stamp(i, at);
        p.publish(wrench(i, s, frame)).unwrap();
        sent.push(at);
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(200));
    let mut stats = thread.finish();
    // The warm-up messages are wrongly framed: not part of what is measured.
    stats[0].received -= warm.received;
    stats[0].wrong_frame -= warm.wrong_frame;
    (sent, rx.try_iter().collect(), stats)
}

fn index(s: &FeedSample) -> usize {
    match s.reading {
        Reading::Wrench(w) => w[0] as usize,
        r => panic!("{r:?}"),
    }
}

#[test]
fn synchronized_stamps_become_capture_instants_within_a_millisecond() {
    if !isolated("synchronized_stamps_become_capture_instants_within_a_millisecond") {
        return;
    }
    let cfg = one_topic(ClockMode::Synchronized, 0.0);
    // Captured 5 ms before sending, on this PC's clock.
    let (sent, got, stats) = exchange(&cfg, 100, &mut |_, _| (wall_ns() - 5_000_000, "ft"));
    assert!(got.len() >= 95, "{} of 100: {}", got.len(), stats[0]);
    let mut worst = 0f64;
    for s in &got {
        let truth = sent[index(s)] - Duration::from_millis(5);
        worst = worst.max(seconds(s.captured, truth).abs());
        assert!(s.received >= s.captured);
    }
    eprintln!("worst capture error {:.3} ms; {}", worst * 1e3, stats[0]);
    assert!(worst < 1e-3, "{worst}");
}

#[test]
fn a_sensor_clock_37_ms_off_drifting_50_ppm_is_aligned_within_a_millisecond() {
    if !isolated("a_sensor_clock_37_ms_off_drifting_50_ppm_is_aligned_within_a_millisecond") {
        return;
    }
    let cfg = one_topic(ClockMode::Estimate, 2.0);
    // The sensor's clock: 37 ms ahead of this PC's and 50 ppm fast; each sample is captured
    // 2 ms (the declared minimum latency) + 0…1 ms before it is sent.
    let origin = Instant::now();
    let base = wall_ns();
    let mut truth = Vec::new();
    let (_, got, stats) = exchange(&cfg, 300, &mut |i, at| {
        let extra = Duration::from_micros((i as u64 * 7919) % 1000);
        let capture = at - Duration::from_millis(2) - extra;
        truth.push(capture);
        let since = capture.duration_since(origin).as_nanos() as f64;
        let stamp = base + 37_000_000 + (since * (1.0 + 50e-6)) as i64;
        (stamp, "ft")
    });
    assert!(got.len() >= 280, "{} of 300: {}", got.len(), stats[0]);
    let err = |s: &FeedSample| seconds(s.captured, truth[index(s)]);
    // Settled after the first second (100 samples).
    let worst = got
        .iter()
        .filter(|s| index(s) >= 100)
        .map(|s| err(s).abs())
        .fold(0.0, f64::max);
    assert!(stats[0].clock.is_some(), "{}", stats[0]);
    eprintln!(
        "worst capture error after settling {:.3} ms; {}",
        worst * 1e3,
        stats[0]
    );
    assert!(worst < 1e-3, "{worst}");
    // Over 3 s the drift (150 µs in all) is within DDS's transit jitter on a loaded machine:
    // shown, not asserted (the unit tests of outerloop::clock measure it).
}

#[test]
fn future_stale_wrongly_framed_and_reordered_messages_are_counted_and_not_used() {
    if !isolated("future_stale_wrongly_framed_and_reordered_messages_are_counted_and_not_used") {
        return;
    }
    let cfg = one_topic(ClockMode::Synchronized, 0.0);
    // A cycle of 5: good, 1 s in the future, 10 s old, another frame, older than the last good.
    let mut last_good = 0i64;
    let (_, got, stats) = exchange(&cfg, 100, &mut |i, _| {
        let now = wall_ns() - 1_000_000;
        match i % 5 {
            0 => {
                last_good = now;
                (now, "ft")
            }
            1 => (now + 1_000_000_000, "ft"),
            2 => (now - 10_000_000_000, "ft"),
            3 => (now, "camera"),
            _ => (last_good - 1_000_000, "ft"),
        }
    });
    let s = &stats[0];
    eprintln!("{s}");
    assert!(
        got.iter().all(|g| index(g).is_multiple_of(5)),
        "only the good ones"
    );
    assert!(s.received >= 95, "{s}");
    for (n, what) in [
        (s.future, "future"),
        (s.stale, "stale"),
        (s.wrong_frame, "wrong frame"),
        (s.out_of_order, "out of order"),
    ] {
        assert!((18..=21).contains(&n), "{what}: {n} of 20; {s}");
    }
    assert_eq!(s.used as usize, got.len());
}

/// An interface address this machine does not have is refused before DDS starts (no
/// participant, no packet).
#[test]
fn an_interface_that_is_not_this_machines_is_refused_by_name() {
    let e = match Bridge::new(0, "192.0.2.1".parse().unwrap(), "t") {
        Err(e) => e.to_string(),
        Ok(_) => panic!("192.0.2.1 accepted"),
    };
    assert!(
        e.starts_with("interface = 192.0.2.1: not an address of this machine"),
        "{e}"
    );
}

#[test]
fn config_errors_name_the_field_and_value() {
    let ok = one_topic(ClockMode::Synchronized, 0.0);
    ok.validate(250.0).unwrap();
    type Change = Box<dyn Fn(&mut Ros2Config)>;
    let cases: Vec<(Change, &str)> = vec![
        (Box::new(|c| c.domain_id = 300), "ros2.domain_id = 300"),
        (
            Box::new(|c| c.sensor[0].topic = "ft".into()),
            "ros2.sensor.0.topic = \"ft\"",
        ),
        (
            Box::new(|c| c.sensor[0].msg_type = "geometry_msgs/msg/Wrench".into()),
            "ros2.sensor.0.type",
        ),
        (
            Box::new(|c| c.sensor[0].max_age_ms = f64::NAN),
            "ros2.sensor.0.max_age_ms = NaN",
        ),
        (
            Box::new(|c| c.sensor[0].min_latency_ms = 3.0),
            "ros2.sensor.0.min_latency_ms = 3: only with clock",
        ),
        (
            Box::new(|c| {
                c.sensor[0].clock = ClockMode::Estimate;
                c.sensor[0].min_latency_ms = 500.0
            }),
            "ros2.sensor.0.min_latency_ms = 500",
        ),
        (
            Box::new(|c| c.sensor[0].settle_samples = 0),
            "ros2.sensor.0.settle_samples = 0",
        ),
        (
            Box::new(|c| {
                let s = c.sensor[0].clone();
                c.sensor.push(s)
            }),
            "ros2.sensor.1.topic = \"/ft/wrench\": already ros2.sensor.0's",
        ),
    ];
    for (change, want) in cases {
        let mut c = ok.clone();
        change(&mut c);
        let e = c.validate(250.0).unwrap_err().to_string();
        assert!(e.starts_with(want), "{e} (wanted {want})");
    }
}
