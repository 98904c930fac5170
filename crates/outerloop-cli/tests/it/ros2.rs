//! `drive` steered from a ROS 2 topic, over real DDS on loopback, each test inside a network
//! namespace of its own (no DDS packet leaves the machine): `outerloop-rsi-peer` simulates the
//! Fig. 5 cell and publishes its camera's samples as `PointStamped` on a sensor clock of its
//! own; `drive` aligns that clock and steers; `ros2-echo` reads what `drive` publishes.

#![cfg(feature = "ros2")]

use crate::common;

use outerloop_sim::prelude::*;
use std::path::Path;
use std::process::{Child, Command, Output};
use std::time::Duration;

use common::{bin, fig5_head, free, temp};
use outerloop_ros2::netns::isolated;

/// The Fig. 5 cell (eq. 6 + hold), `duration_s` long, and a drive config whose camera is the
/// ROS 2 topic `/camera/cable` with the `[ros2.sensor]` lines `clock`.
fn cell(out: &Path, duration_s: f64, clock: &str) -> std::net::SocketAddr {
    let head = fig5_head(duration_s);
    std::fs::write(
        out.join("cell.toml"),
        format!("{head}[[law]]\nkind = \"desired\"\nname = \"eq6\"\n"),
    )
    .unwrap();
    let robot = free();
    let limits = common::WIDE_LIMITS;
    std::fs::write(
        out.join("drive.toml"),
        common::drive_toml(
            robot,
            "",
            "",
            limits,
            (40.0, 300.0),
            &format!(
                "[ros2]\n[ros2.publish]\nrate_hz = 50.0\n[[ros2.sensor]]\ntopic = \"/camera/cable\"\ntype = \"geometry_msgs/msg/PointStamped\"\nframe_id = \"camera\"\n{clock}\n"
            ),
        ),
    )
    .unwrap();
    robot
}

fn drive(out: &Path) -> Child {
    let d = bin()
        .current_dir(out)
        .args(["drive", "drive.toml"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // DDS discovery of the peer's topic happens while the peer starts.
    std::thread::sleep(Duration::from_millis(500));
    d
}

fn peer(out: &Path, robot: std::net::SocketAddr, extra: &[&str]) -> Output {
    let p = Command::new(env!("CARGO_BIN_EXE_outerloop-rsi-peer"))
        .current_dir(out)
        .args([
            "cell.toml",
            "--driver",
            &robot.to_string(),
            "--sensor",
            "none",
        ])
        .args([
            "--out",
            "peer.csv",
            "--ros2-topic",
            "/camera/cable",
            "--ros2-frame",
            "camera",
        ])
        .args(extra)
        .output()
        .unwrap();
    assert!(p.status.success(), "{}", String::from_utf8_lossy(&p.stderr));
    p
}

/// `ros2-echo`'s output, one JSON value per line.
fn json_lines(stdout: &[u8]) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// RMS of the peer's ground-truth error after the scenario's 2 s start-up, m.
fn peer_rms(out: &Path) -> f64 {
    let mut r = csv::Reader::from_path(out.join("peer.csv")).unwrap();
    let e: Vec<f64> = r
        .records()
        .map(|r| r.unwrap())
        .filter(|r| r[1].parse::<f64>().unwrap() >= 2.0)
        .map(|r| r[r.len() - 1].parse().unwrap())
        .collect();
    (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt()
}

#[test]
fn drive_steers_from_a_ros2_topic_on_a_clock_37_ms_off_drifting_50_ppm() {
    if !isolated("ros2::drive_steers_from_a_ros2_topic_on_a_clock_37_ms_off_drifting_50_ppm") {
        return;
    }
    let out = temp("drift");
    // The camera's least latency: 24 ms delay − 2 ms jitter (the scenario's sensor).
    let robot = cell(&out, 5.0, "clock = \"estimate\"\nmin_latency_ms = 22.0");
    let d = drive(&out);
    let echo = bin()
        .args(["ros2-echo", "--topic", "/outerloop/joint_states"])
        .args([
            "--type",
            "sensor_msgs/msg/JointState",
            "--count",
            "5",
            "--timeout-s",
            "20",
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let p = peer(
        &out,
        robot,
        &[
            "--ros2-clock-offset-ms",
            "37",
            "--ros2-clock-drift-ppm",
            "50",
        ],
    );
    let d_out = d.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&d_out.stderr).to_string();
    assert!(d_out.status.success(), "{stderr}");
    let peer_out = String::from_utf8_lossy(&p.stdout).to_string();
    // What drive published reached ros2-echo.
    let e = echo.wait_with_output().unwrap();
    assert!(
        e.status.success(),
        "ros2-echo: {}",
        String::from_utf8_lossy(&e.stderr)
    );
    let lines = json_lines(&e.stdout);
    assert_eq!(lines.len(), 5);
    for l in &lines {
        assert_eq!(l["message"]["name"].as_array().unwrap().len(), 6, "{l}");
        assert_eq!(l["type"], "sensor_msgs/msg/JointState");
    }
    // The capture instants the law used against the simulator's.
    let s = outerloop_sim::scenario::Scenario::load(&out.join("cell.toml")).unwrap();
    let b = s.build("cell.toml").unwrap();
    let mut law = s.law[0]
        .build(&s, &b.sim, b.reference, "cell.toml", "law")
        .unwrap();
    let direct = b.sim.run(law.as_mut());
    let truth: Vec<i64> = direct.samples.iter().map(|s| s.capture_ns).collect();
    let used =
        outerloop_sim::output::read_samples(&out.join("drive-log.samples.csv"), None).unwrap();
    assert!(
        used.len() > 200,
        "{} samples used of 250; {stderr}",
        used.len()
    );
    let mut worst = 0i64;
    let mut by_second = [0i64; 6];
    for u in used.iter().filter(|u| u.capture_ns > 1_000_000_000) {
        let i = truth.partition_point(|&t| t < u.capture_ns);
        let near = [i.saturating_sub(1), i.min(truth.len() - 1)]
            .into_iter()
            .map(|j| u.capture_ns - truth[j])
            .min_by_key(|e| e.abs())
            .unwrap();
        worst = worst.max(near.abs());
        let sec = (u.capture_ns / 1_000_000_000) as usize;
        if by_second[sec.min(5)].abs() < near.abs() {
            by_second[sec.min(5)] = near;
        }
    }
    eprintln!(
        "signed worst capture error per second (µs): {:?}",
        by_second.map(|e| e / 1000)
    );
    let (rms_bridge, rms_direct) = (peer_rms(&out), {
        let e: Vec<f64> = direct
            .rows
            .iter()
            .filter(|r| r.t_ns >= 2_000_000_000)
            .map(|r| r.error_m)
            .collect();
        (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt()
    });
    eprintln!(
        "capture instants within {:.3} ms of the simulator's; RMS error through the bridge {:.4} mm, in-process {:.4} mm; peer: {peer_out}",
        worst as f64 * 1e-6,
        rms_bridge * 1e3,
        rms_direct * 1e3
    );
    assert!(worst < 1_000_000, "worst capture error {worst} ns");
    assert!(
        (rms_bridge / rms_direct - 1.0).abs() < 0.10,
        "{rms_bridge} vs {rms_direct}"
    );
    let log = std::fs::read_to_string(out.join("drive-log.csv")).unwrap();
    let line = log
        .lines()
        .find(|l| l.starts_with("# ros2 sensor /camera/cable"))
        .unwrap_or_else(|| panic!("no ros2 line in the log; {stderr}"));
    // None stale; a sample refused as future is safe (not used) and happens under load while
    // the clock aligner's early envelope is extrapolated (1 of 243 once in `.ci/run` on 2
    // busy cores): at most 1 % of them.
    let count = |what: &str| -> u64 {
        line.split(", ")
            .find_map(|f| f.strip_suffix(what))
            .and_then(|n| n.trim().rsplit(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no \"{what}\" count in {line}"))
    };
    let received: u64 = line
        .split(": ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no received count in {line}"));
    assert_eq!(count(" stale"), 0, "{line}");
    assert!(count(" future") * 100 <= received.max(200), "{line}");
    assert!(line.contains("drift"), "{line}");
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn a_silent_topic_stops_the_robot_by_the_watchdog() {
    if !isolated("ros2::a_silent_topic_stops_the_robot_by_the_watchdog") {
        return;
    }
    let out = temp("silent");
    let robot = cell(&out, 6.0, "clock = \"synchronized\"");
    let d = drive(&out);
    // Silent from 2.4 s (cycle 200) on.
    let _ = peer(&out, robot, &["--ros2-silent-at", "200"]);
    let d_out = d.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&d_out.stderr).to_string();
    // Exit status 3: stopped by the watchdog.
    assert_eq!(d_out.status.code(), Some(3), "{stderr}");
    let log = std::fs::read_to_string(out.join("drive-log.csv")).unwrap();
    // The time of the last cycle logged before the watchdog's stop line.
    let (mut t_stop, mut stop) = (f64::NAN, None);
    for l in log.lines() {
        if l.starts_with("# ") && l.contains("stop") && l.contains("silent for longer") {
            stop = Some(l);
            break;
        }
        if let Some(t) = l.split(',').nth(2).and_then(|v| v.parse::<f64>().ok())
            && !l.starts_with('#')
        {
            t_stop = t;
        }
    }
    let stop = stop.unwrap_or_else(|| panic!("no watchdog stop; {stderr}"));
    // Silent from 2.4 s: the stop comes after the watchdog's 40 + 300 ms.
    eprintln!("watchdog stop at t = {t_stop:.3} s: {stop}");
    assert!((2.7..3.0).contains(&t_stop), "{t_stop}");
    std::fs::remove_dir_all(&out).unwrap();
}

/// A ROS 2 node that is not ours — CycloneDDS's Python binding publishing WrenchStamped under
/// ROS 2's wire names — reaches `ros2-echo`. Needs `pip install cyclonedds`.
#[test]
#[ignore = "needs the cyclonedds Python package (pip install cyclonedds)"]
fn a_cyclonedds_node_reaches_ros2_echo() {
    if !isolated("ros2::a_cyclonedds_node_reaches_ros2_echo") {
        return;
    }
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peers/cyclone_wrench.py");
    let mut py = Command::new("python3")
        .args([script, "/ft/wrench", "1000"])
        .spawn()
        .unwrap();
    let e = bin()
        .args(["ros2-echo", "--topic", "/ft/wrench"])
        .args(["--type", "geometry_msgs/msg/WrenchStamped", "--count", "5"])
        .args(["--timeout-s", "20"])
        .output()
        .unwrap();
    let _ = py.kill();
    let _ = py.wait();
    assert!(e.status.success(), "{}", String::from_utf8_lossy(&e.stderr));
    let lines = json_lines(&e.stdout);
    assert_eq!(lines.len(), 5);
    for l in &lines {
        assert_eq!(l["frame_id"], "ft", "{l}");
        assert_eq!(l["message"]["wrench"]["force"]["z"], -20.0, "{l}");
        let (stamp, received) = (
            l["stamp_ns"].as_i64().unwrap(),
            l["received_ns"].as_i64().unwrap(),
        );
        assert!((0..1_000_000_000).contains(&(received - stamp)), "{l}");
    }
    eprintln!("{}", String::from_utf8_lossy(&e.stdout));
}

/// The same foreign node feeds `drive`: the block-press cell's force sensor is a CycloneDDS
/// node reporting a constant −10 N (half the desired −20 N); eq. 6 steers from it, pressing
/// down until the safety monitor's total-correction cap stops the arm. Needs
/// `pip install cyclonedds`.
#[test]
#[ignore = "needs the cyclonedds Python package (pip install cyclonedds)"]
fn a_cyclonedds_force_node_steers_drive() {
    if !isolated("ros2::a_cyclonedds_force_node_steers_drive") {
        return;
    }
    let out = temp("cyclone-drive");
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../experiments/block_press.toml"
    ))
    .unwrap();
    let head = base
        .split("[[law]]")
        .next()
        .unwrap()
        .replace("duration_s = 10.0", "duration_s = 4.0");
    std::fs::write(
        out.join("cell.toml"),
        format!("{head}[[law]]\nkind = \"desired\"\nname = \"eq6\"\n"),
    )
    .unwrap();
    let robot = free();
    std::fs::write(
        out.join("drive.toml"),
        common::drive_toml(
            robot,
            "",
            "",
            common::LIMITS,
            (60.0, 300.0),
            "[[ros2.sensor]]\ntopic = \"/ft/wrench\"\ntype = \"geometry_msgs/msg/WrenchStamped\"\nframe_id = \"ft\"\n",
        ),
    )
    .unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peers/cyclone_wrench.py");
    let mut py = Command::new("python3")
        .args([script, "/ft/wrench", "100000", "-10.0"])
        .spawn()
        .unwrap();
    let d = bin()
        .current_dir(&out)
        .args(["drive", "drive.toml", "--allow-uncertified"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    let p = Command::new(env!("CARGO_BIN_EXE_outerloop-rsi-peer"))
        .current_dir(&out)
        .args([
            "cell.toml",
            "--driver",
            &robot.to_string(),
            "--sensor",
            "none",
        ])
        .output()
        .unwrap();
    let d = d.wait_with_output().unwrap();
    let _ = py.kill();
    let _ = py.wait();
    let stderr = String::from_utf8_lossy(&d.stderr).to_string();
    // Exit status 3: the total-correction cap braked the press.
    assert_eq!(d.status.code(), Some(3), "{stderr}");
    let log = std::fs::read_to_string(out.join("drive-log.csv")).unwrap();
    let line = log
        .lines()
        .find(|l| l.starts_with("# ros2 sensor /ft/wrench"))
        .unwrap_or_else(|| panic!("{stderr}"));
    let used: u64 = line
        .split(", ")
        .find(|f| f.ends_with(" used"))
        .and_then(|f| f.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!(used > 100, "{line}");
    let peer = String::from_utf8_lossy(&p.stdout).to_string();
    let excursion: f64 = peer
        .split("max excursion ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("{peer}"));
    eprintln!("{line}\npeer: {peer}");
    assert!(excursion > 1.0, "the arm did not move: {peer}");
    std::fs::remove_dir_all(&out).unwrap();
}
