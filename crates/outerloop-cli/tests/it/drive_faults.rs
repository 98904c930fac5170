//! `outerloop drive` against `outerloop-rsi-peer` with the peer's fault switches and signals
//! sent to the driver: what a real KUKA controller and its operator do. Each run is the Fig. 5
//! cell at 12 ms over loopback UDP. The runs are not serialised: each pair of processes
//! spends most of its 12 ms waiting, and measured on the 2-core machine the 17 runs pass four
//! at a time, also with both cores kept busy by two other processes (33 s, not 104 s one
//! after another).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

use crate::common;
use common::{LIMITS, free};

const IPOC0: u64 = 1_000_000;

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("outerloop-faults-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The Fig. 5 cell without its laws, `duration_s` long, with eq. 6.
fn cell(dir: &Path, duration_s: f64) {
    let head = common::fig5_head(duration_s);
    std::fs::write(
        dir.join("cell.toml"),
        format!("{head}[[law]]\nkind = \"desired\"\nname = \"eq6\"\n"),
    )
    .unwrap();
}

struct Run {
    drive: Output,
    peer: Output,
    log: String,
}

impl Run {
    fn stderr(&self) -> String {
        String::from_utf8_lossy(&self.drive.stderr).into_owned()
    }
    fn stdout(&self) -> String {
        String::from_utf8_lossy(&self.drive.stdout).into_owned()
    }
    fn peer_out(&self) -> String {
        String::from_utf8_lossy(&self.peer.stdout).into_owned()
    }
    /// A number after `key` in the peer's summary line.
    fn peer_value(&self, key: &str) -> f64 {
        let s = self.peer_out();
        let rest = &s[s.find(key).unwrap_or_else(|| panic!("{key} in {s}")) + key.len()..];
        rest.split_whitespace()
            .next()
            .unwrap()
            .trim_end_matches(';')
            .parse()
            .unwrap()
    }
    /// The peer's largest per-cycle command change per joint, deg.
    fn peer_steps(&self) -> Vec<f64> {
        let s = self.peer_out();
        let rest = &s[s.find("max command step ").unwrap() + 17..];
        rest.split(" deg")
            .next()
            .unwrap()
            .split(' ')
            .map(|v| v.parse().unwrap())
            .collect()
    }
    /// A count from the driver's end line (`N name`).
    fn count(&self, name: &str) -> u64 {
        let s = self.stdout();
        let i = s
            .find(&format!(" {name}"))
            .unwrap_or_else(|| panic!("{name} in {s}"));
        s[..i].rsplit(' ').next().unwrap().parse().unwrap()
    }
    fn cycles(&self) -> Vec<Vec<String>> {
        self.log
            .lines()
            .filter(|l| !l.starts_with('#'))
            .skip(1)
            .map(|l| l.split(',').map(str::to_owned).collect())
            .collect()
    }
}

/// Starts the driver with `rsi_extra` lines in `[rsi]` and `extra` sections.
fn start_drive(
    dir: &Path,
    rsi_extra: &str,
    patch: &dyn Fn(String) -> String,
) -> (Child, std::net::SocketAddr) {
    let (robot, sensor) = (free(), free());
    std::fs::write(
        dir.join("drive.toml"),
        patch(format!(
            r#"scenario = "cell.toml"
law = "eq6"
[rsi]
listen = "{robot}"
robot_ip = "127.0.0.1"
sensor_listen = "{sensor}"
sen_type = "ImFree"
cycle_ms = 12
silence_ms = 1000
connect_timeout_ms = 20000
{rsi_extra}
{LIMITS}
[watchdog]
expected_ms = 40.0
predict_ms = 500.0
[log]
file = "drive-log.csv"
capacity = 100000
"#
        )),
    )
    .unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_outerloop"))
        .current_dir(dir)
        .args(["drive", "drive.toml"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_millis(400));
    // The sensor port is in the config; the peer needs both.
    (child, robot)
}

fn sensor_of(dir: &Path) -> String {
    let t = std::fs::read_to_string(dir.join("drive.toml")).unwrap();
    let l = t.lines().find(|l| l.starts_with("sensor_listen")).unwrap();
    l.split('"').nth(1).unwrap().to_owned()
}

fn peer(dir: &Path, robot: std::net::SocketAddr, args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_outerloop-rsi-peer"))
        .current_dir(dir)
        .args([
            "cell.toml",
            "--driver",
            &robot.to_string(),
            "--sensor",
            &sensor_of(dir),
        ])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// One run: driver, then the peer with `args`; `during` acts on the driver's process while
/// the peer runs.
fn run(name: &str, rsi_extra: &str, args: &[&str], during: impl FnOnce(u32)) -> Run {
    run_patched(name, rsi_extra, &|t| t, args, during)
}

fn run_patched(
    name: &str,
    rsi_extra: &str,
    patch: &dyn Fn(String) -> String,
    args: &[&str],
    during: impl FnOnce(u32),
) -> Run {
    let dir = temp(name);
    cell(&dir, 6.0);
    let (drive, robot) = start_drive(&dir, rsi_extra, patch);
    let p = peer(&dir, robot, args);
    during(drive.id());
    let peer = p.wait_with_output().unwrap();
    let drive = drive.wait_with_output().unwrap();
    let log = std::fs::read_to_string(dir.join("drive-log.csv")).unwrap_or_default();
    let r = Run { drive, peer, log };
    assert!(
        r.peer.status.success(),
        "peer: {}",
        String::from_utf8_lossy(&r.peer.stderr)
    );
    let _ = std::fs::remove_dir_all(&dir);
    r
}

fn signal(pid: u32, sig: i32) {
    // The `kill` command: no unsafe code in the test.
    let name = match sig {
        2 => "INT",
        15 => "TERM",
        19 => "STOP",
        18 => "CONT",
        _ => unreachable!(),
    };
    assert!(
        Command::new("kill")
            .args([&format!("-{name}"), &pid.to_string()])
            .status()
            .unwrap()
            .success()
    );
}

/// An operator stop: exit status 4, said on the console, and at least two logged cycles
/// braking for it.
fn assert_brakes_for_the_operator(r: &Run) {
    assert_eq!(
        r.drive.status.code(),
        Some(4),
        "{} {}",
        r.stdout(),
        r.stderr()
    );
    assert!(
        r.stdout().contains("stopped by the operator"),
        "{}",
        r.stdout()
    );
    let braking = r
        .cycles()
        .iter()
        .filter(|c| c.iter().any(|v| v.contains("Operator")))
        .count();
    assert!(braking >= 2, "{braking} braking cycles");
}

fn steps_within_limits(r: &Run) {
    let limit = [0.5, 0.5, 0.5, 1.0, 1.0, 1.0];
    for (j, s) in r.peer_steps().iter().enumerate() {
        assert!(
            *s <= limit[j] + 1e-6,
            "A{}: {s}° per cycle; {}",
            j + 1,
            r.peer_out()
        );
    }
}

#[test]
fn restart_with_the_robot_moved_30_degrees_re_anchors_without_a_jump() {
    // The exit status: from the pose moved +30° the law's sweep needs more than
    // max_total_deg = 70° on A1 relative to the new session's start, a monitor stop (3).
    for (gap, moved, status) in [("200", "30", 3), ("200", "-30", 0), ("300", "0", 0)] {
        let r = run(
            "restart",
            "",
            &[
                "--cycles",
                "450",
                "--restart-at",
                "150",
                "--restart-gap-ms",
                gap,
                "--restart-move-deg",
                moved,
            ],
            |_| {},
        );
        assert_eq!(
            r.drive.status.code(),
            Some(status),
            "{moved}: {}",
            r.stderr()
        );
        assert_eq!(
            r.stderr().contains("beyond max_total_deg"),
            status == 3,
            "{}",
            r.stderr()
        );
        assert_eq!(r.count("session(s)"), 2, "{}", r.stdout());
        steps_within_limits(&r);
        assert!(r.log.contains("session start ("), "{}", r.log);
        // Not adopted from one frame: a few frames were rejected first.
        assert!(r.count("rejected") >= 3, "{}", r.stdout());
    }
}

#[test]
fn relative_mode_is_stopped_within_15_cycles_and_held_with_zero_increments() {
    let r = run("relative", "", &["--cycles", "300", "--relative"], |_| {});
    let stop = r
        .log
        .lines()
        .find(|l| l.contains("stop: A"))
        .unwrap_or_else(|| panic!("no stop in the log: {}", r.stderr()));
    let ipoc: u64 = stop
        .trim_start_matches("# ipoc=")
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    // The following band reaches down to the ideal response, which a run-away leaves one or
    // two cycles later than it left the old point model (12 cycles here, was 10).
    assert!(ipoc <= IPOC0 + 15 * 12, "{stop}");
    assert!(stop.contains("#RELATIVE"), "{stop}");
    // Exit status 3: stopped by a monitor (a script can tell it from a finished run).
    assert_eq!(r.drive.status.code(), Some(3), "{}", r.stderr());
    // The console says it as a sentence.
    assert!(
        r.stderr().contains("configure RSI_ON(#ABSOLUTE)"),
        "{}",
        r.stderr()
    );
    // The excursion stays inside the smallest total-correction cap (20°).
    let excursion = r.peer_value("max excursion ");
    assert!(excursion < 20.0, "{}", r.peer_out());
    // After the stop every answer carries zero increments.
    let head: Vec<&str> = r
        .log
        .lines()
        .find(|l| !l.starts_with('#'))
        .unwrap()
        .split(',')
        .collect();
    let ak_a1 = head.iter().position(|h| *h == "ak_a1_rad").unwrap();
    let last = r.cycles().pop().unwrap();
    assert!(
        last[ak_a1..ak_a1 + 6]
            .iter()
            .all(|v| v.parse::<f64>().unwrap() == 0.0),
        "{last:?}"
    );
}

#[test]
fn a_spoofed_frame_and_frames_from_another_port_are_rejected() {
    let r = run(
        "spoof",
        "",
        &[
            "--cycles",
            "300",
            "--spoof-at",
            "100",
            "--foreign-at",
            "150",
        ],
        |_| {},
    );
    assert!(r.drive.status.success(), "{}", r.stderr());
    assert_eq!(r.count("session(s)"), 1, "{}", r.stdout());
    assert!(r.count("rejected") >= 1, "{}", r.stdout());
    assert_eq!(r.count("foreign"), 20, "{}", r.stdout());
    assert_eq!(r.peer_value("foreign answers "), 0.0, "{}", r.peer_out());
    // Every genuine frame answered, no stop.
    assert!(r.cycles().len() >= 295, "{}", r.stdout());
    assert!(!r.log.contains("stop: A"), "{}", r.stderr());
}

#[test]
fn an_ipoc_counting_frames_is_detected_and_time_runs_right() {
    let r = run(
        "count",
        "",
        &["--cycles", "250", "--ipoc-unit", "cycle"],
        |_| {},
    );
    assert!(r.stderr().contains("IPOC unit Cycle"), "{}", r.stderr());
    let rows = r.cycles();
    let last_t: f64 = rows.last().unwrap()[2].parse().unwrap();
    assert!((last_t - 249.0 * 0.012).abs() < 1e-6, "{last_t}");
    // Configured as ms, the same robot is refused at the handshake.
    let r = run(
        "count-ms",
        "ipoc_unit = \"ms\"",
        &["--cycles", "100", "--ipoc-unit", "cycle"],
        |_| {},
    );
    assert!(
        r.stderr().contains("IPOC advances by 1 per frame"),
        "{}",
        r.stderr()
    );
}

#[test]
fn silence_within_the_session_is_bridged_and_counted() {
    let r = run(
        "stall",
        "",
        &["--cycles", "300", "--stall-at", "100", "--stall-ms", "240"],
        |_| {},
    );
    assert!(r.drive.status.success(), "{}", r.stderr());
    assert_eq!(r.count("session(s)"), 1, "{}", r.stdout());
    assert_eq!(r.count("lost"), 20, "{}", r.stdout());
    assert!(r.log.contains("lost 20 frame(s)"), "{}", r.log);
    steps_within_limits(&r);
}

#[test]
fn ctrl_c_and_sigterm_brake_to_rest_and_the_stop_element_ends_movecorr() {
    for sig in [2, 15] {
        let r = run(
            "sigint",
            "stop_element = \"Stop\"",
            &["--cycles", "600", "--stop-element", "Stop"],
            |pid| {
                std::thread::sleep(Duration::from_millis(2500));
                signal(pid, sig);
            },
        );
        assert!(r.log.contains("stop: stopped by the operator"), "{}", r.log);
        assert_brakes_for_the_operator(&r);
        assert!(
            r.peer_out().contains("stopped by element true"),
            "{}",
            r.peer_out()
        );
        steps_within_limits(&r);
    }
}

/// Issue 27: Ctrl-C before the first robot frame ends the run within a second (it waited for
/// the connect timeout, 20 s here), exit status 4, saying that nothing was driven.
#[test]
fn ctrl_c_before_the_first_frame_ends_the_run_at_once() {
    use std::io::BufRead;
    let dir = temp("ctrl-c-idle");
    cell(&dir, 10.0);
    let (mut drive, _robot) = start_drive(&dir, "", &|t| t);
    let mut err = std::io::BufReader::new(drive.stderr.take().unwrap());
    let mut seen = String::new();
    while !seen.contains("waiting for the robot") {
        let mut line = String::new();
        assert!(err.read_line(&mut line).unwrap() > 0, "{seen}");
        seen.push_str(&line);
    }
    let t = std::time::Instant::now();
    signal(drive.id(), 2);
    let status = drive.wait().unwrap();
    let took = t.elapsed();
    let mut out = String::new();
    std::io::Read::read_to_string(&mut drive.stdout.take().unwrap(), &mut out).unwrap();
    assert!(took < Duration::from_secs(1), "{took:?}");
    assert_eq!(status.code(), Some(4), "{out}");
    assert!(out.contains("nothing was driven"), "{out}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sigstop_and_sigcont_do_not_end_the_run() {
    let r = run("sigstop", "", &["--cycles", "400"], |pid| {
        std::thread::sleep(Duration::from_millis(1500));
        signal(pid, 19);
        std::thread::sleep(Duration::from_millis(150));
        signal(pid, 18);
    });
    assert!(r.drive.status.success(), "{} {}", r.stdout(), r.stderr());
    assert!(!r.stdout().contains("socket error"), "{}", r.stdout());
    assert!(r.count("late") >= 5, "{}", r.stdout());
    assert_eq!(r.count("session(s)"), 1, "{}", r.stdout());
    steps_within_limits(&r);
}

#[test]
fn a_wrong_robot_ip_times_out_naming_the_source_seen() {
    let dir = temp("wrong-ip");
    cell(&dir, 6.0);
    let (drive, robot) = start_drive(&dir, "", &|t| {
        t.replace("robot_ip = \"127.0.0.1\"", "robot_ip = \"127.0.0.2\"")
            .replace("connect_timeout_ms = 20000", "connect_timeout_ms = 1500")
    });
    let mut p = peer(&dir, robot, &["--cycles", "300", "--timeout", "1000"]);
    let out = drive.wait_with_output().unwrap();
    let _ = p.kill();
    let _ = p.wait();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("datagrams came from 127.0.0.1:"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_start_pose_beyond_the_total_cap_is_said_as_a_sentence() {
    // A1 may move only 5° from the start: the Fig. 5 sweep needs 60°.
    let r = run_patched(
        "cap",
        "",
        &|t| t.replace("max_total_deg = [70.0,", "max_total_deg = [5.0,"),
        &["--cycles", "300"],
        |_| {},
    );
    let err = r.stderr();
    assert!(
        err.contains("the correction on A1 would be")
            && err.contains("beyond max_total_deg = 5.000°"),
        "{err}"
    );
    assert_eq!(r.drive.status.code(), Some(3), "{err}");
    steps_within_limits(&r);
}

#[test]
fn drive_refuses_an_oracle_predictor_and_parts_learned_on_the_simulated_plant() {
    let dir = temp("refuse");
    cell(&dir, 6.0);
    let text = std::fs::read_to_string(dir.join("cell.toml")).unwrap();
    std::fs::write(
        dir.join("cell.toml"),
        format!(
            "{text}[[law]]\nkind = \"desired\"\nname = \"oracle\"\npredictor = \"reference-path\"\n\
             [[law]]\nkind = \"desired\"\nname = \"ff\"\nfeedforward = \"identify\"\n"
        ),
    )
    .unwrap();
    let (drive, _) = start_drive(&dir, "", &|t| {
        t.replace("law = \"eq6\"", "law = \"oracle\"")
    });
    let out = drive.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("is the oracle") && err.contains("law \"oracle\""),
        "{err}"
    );
    // Even with simulated artifacts allowed, the oracle stays refused.
    let (drive, _) = start_drive(&dir, "", &|t| {
        t.replace(
            "law = \"eq6\"",
            "law = \"oracle\"\nsimulated_artifacts = true",
        )
    });
    let out = drive.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let (drive, _) = start_drive(&dir, "", &|t| t.replace("law = \"eq6\"", "law = \"ff\""));
    let out = drive.wait_with_output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("identifies the scenario's simulated plant"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The same driver core over ABB EGM: an EGM restart after the robot was moved re-anchors
/// without a jump (a few frames rejected first), and Ctrl-C brakes to rest (EGM has no stop
/// element: the braked set-points are held until the driver leaves and the peer's timeout
/// ends the run).
#[test]
fn over_egm_a_restart_re_anchors_and_ctrl_c_brakes_to_rest() {
    let egm = |t: String| format!("protocol = \"egm\"\n{t}");
    let r = run_patched(
        "egm-restart",
        "",
        &egm,
        &[
            "--protocol",
            "egm",
            "--cycles",
            "450",
            "--restart-at",
            "150",
            "--restart-gap-ms",
            "200",
            "--restart-move-deg",
            "30",
        ],
        |_| {},
    );
    // As over RSI: from the moved pose the sweep goes beyond max_total_deg (exit status 3).
    assert_eq!(r.drive.status.code(), Some(3), "{}", r.stderr());
    assert!(r.stderr().contains("ABB EGM"), "{}", r.stderr());
    assert_eq!(r.count("session(s)"), 2, "{}", r.stdout());
    assert!(r.count("rejected") >= 3, "{}", r.stdout());
    steps_within_limits(&r);
    let r = run_patched(
        "egm-sigint",
        "",
        &egm,
        &["--protocol", "egm", "--cycles", "600"],
        |pid| {
            std::thread::sleep(Duration::from_millis(2500));
            signal(pid, 2);
        },
    );
    assert_brakes_for_the_operator(&r);
    steps_within_limits(&r);
}

/// The same driver core over Universal Robots' RTDE and reverse interface: Ctrl-C brakes to
/// rest, then the reverse interface's IDLE mode ends the URScript program (the peer's script
/// reports it), and the driver ends when RTDE closes.
#[test]
fn over_ur_ctrl_c_brakes_to_rest_and_idle_ends_the_script() {
    let r = run_ur("ur-sigint", &["--cycles", "600"], |pid| {
        std::thread::sleep(Duration::from_millis(2500));
        signal(pid, 2);
    });
    assert!(r.stderr().contains("Universal Robots"), "{}", r.stderr());
    assert!(
        r.peer_out().contains("stopped by element true"),
        "{}",
        r.peer_out()
    );
    assert_brakes_for_the_operator(&r);
    steps_within_limits(&r);
}

/// Over UR, a silent spell of the controller and a data package of another recipe are
/// survived: RTDE carries no count of missed cycles (RSI's Delay), so 240 ms of silence start a
/// new session at the robot's pose (confirmed by three packages, which are not answered); the
/// package is counted as malformed and not answered; the run goes on within the limits.
#[test]
fn over_ur_silence_and_a_malformed_package_are_survived() {
    let r = run_ur(
        "ur-faults",
        &[
            "--cycles",
            "300",
            "--stall-at",
            "100",
            "--stall-ms",
            "240",
            "--malformed-at",
            "200",
        ],
        |_| {},
    );
    assert!(r.drive.status.success(), "{} {}", r.stdout(), r.stderr());
    assert_eq!(r.count("malformed"), 1, "{}", r.stdout());
    assert_eq!(r.count("session(s)"), 2, "{}", r.stdout());
    assert_eq!(r.count("rejected"), 3, "{}", r.stdout());
    steps_within_limits(&r);
}

/// Over UR, the URScript program ending mid-run (its reverse connection closed) ends the
/// driver with an error that says so: a restarted program needs a restarted driver, so no
/// command continues across a program stop.
#[test]
fn over_ur_the_program_ending_ends_the_driver_and_says_why() {
    let r = run_ur(
        "ur-script-ends",
        &["--cycles", "300", "--script-ends-at", "150"],
        |_| {},
    );
    assert_eq!(r.drive.status.code(), Some(2), "{}", r.stderr());
    assert!(
        r.stderr()
            .contains("the URScript program closed the reverse connection"),
        "{}",
        r.stderr()
    );
    // Every cycle up to the end is in the log.
    assert!(
        r.cycles().len() >= 149,
        "{} cycles logged",
        r.cycles().len()
    );
    steps_within_limits(&r);
}

/// Issue 27, item 9: over UR, the program stopping while its script stays connected and RTDE
/// streams on (a read-timeout halt, a halt after a protective stop) ends the driver at once
/// with an error that names the state; 1,500 packages used to be ignored without a word, then
/// "robot silent", exit 0.
#[test]
fn over_ur_a_program_stop_while_rtde_streams_ends_the_driver_naming_it() {
    let r = run_ur(
        "ur-program-stops",
        &["--cycles", "300", "--program-stops-at", "150"],
        |_| {},
    );
    assert_eq!(r.drive.status.code(), Some(2), "{}", r.stderr());
    assert!(
        r.stderr()
            .contains("the UR program stopped under the driver (runtime_state STOPPED"),
        "{}",
        r.stderr()
    );
    let cycles = r.cycles().len();
    assert!((149..=152).contains(&cycles), "{cycles} cycles logged");
}

/// [`run_patched`] over UR: the config's `protocol = "ur"` and RTDE port, the peer's RTDE
/// server there, then `args`.
fn run_ur(name: &str, args: &[&str], during: impl FnOnce(u32)) -> Run {
    let rtde = common::free_tcp();
    let ur = |t: String| format!("protocol = \"ur\"\n{t}");
    let addr = rtde.to_string();
    let mut all = vec!["--protocol", "ur", "--rtde-listen", &addr];
    all.extend_from_slice(args);
    run_patched(
        name,
        &format!("rtde_port = {}", rtde.port()),
        &ur,
        &all,
        during,
    )
}

/// Issue 27: the following monitor judges a band from the ideal response to the declared
/// slowest one. A robot that applies each correction in one cycle (both RSI simulators, a
/// third-party peer) was stopped within 0.5 s by the point model of 2 cycles + 60 ms; now it
/// runs to the end. A robot far slower than declared (6 dead cycles, 300 ms) is still stopped,
/// and with nothing declared the commissioning band lets that slow robot run. The ideal robot
/// has no acceleration limit either: the cell's 0.2 s (with the drive's limiter shaping 46 % of
/// the commands) put it 0.49° off the band's ideal end, within 2 % of the tolerance — the band
/// does not model a robot's acceleration limit.
#[test]
fn the_following_band_passes_an_ideal_robot_and_stops_one_slower_than_declared() {
    let declared =
        |t: String| format!("{t}[following]\ndead_time_cycles = 2\ntime_constant_ms = 60.0\n");
    let with_plant = |name: &str, plant: &str, patch: &dyn Fn(String) -> String| {
        let dir = temp(name);
        cell(&dir, 6.0);
        let c = std::fs::read_to_string(dir.join("cell.toml")).unwrap();
        let c = c.replace(
            "dead_time_cycles = 1\nfilter_time_constant_ms = 24.0\nloop_time_constant_ms = 44.0\n",
            plant,
        );
        assert!(c.contains(plant), "{c}");
        let c = if plant == IDEAL {
            c.replace("accel_time_s = 0.2\n", "accel_time_s = 0.001\n")
        } else {
            c
        };
        std::fs::write(dir.join("cell.toml"), c).unwrap();
        let (drive, robot) = start_drive(&dir, "", patch);
        let p = peer(&dir, robot, &["--cycles", "300"]);
        let peer = p.wait_with_output().unwrap();
        let drive = drive.wait_with_output().unwrap();
        let log = std::fs::read_to_string(dir.join("drive-log.csv")).unwrap_or_default();
        let _ = std::fs::remove_dir_all(&dir);
        Run { drive, peer, log }
    };
    const IDEAL: &str =
        "dead_time_cycles = 0\nfilter_time_constant_ms = 0.0\nloop_time_constant_ms = 0.0\n";
    let r = with_plant("band-ideal", IDEAL, &declared);
    assert_eq!(r.drive.status.code(), Some(0), "{}", r.stderr());
    assert!(!r.log.contains("stop:"), "{}", r.log);
    assert!(
        r.stderr()
            .contains("following band from the ideal response to the declared 2 cycles + 60 ms"),
        "{}",
        r.stderr()
    );
    let slow =
        "dead_time_cycles = 6\nfilter_time_constant_ms = 0.0\nloop_time_constant_ms = 300.0\n";
    let r = with_plant("band-slow", slow, &declared);
    assert_eq!(r.drive.status.code(), Some(3), "{}", r.stderr());
    assert!(
        r.log
            .contains("beyond where the commands could have brought it"),
        "{}",
        r.log
    );
    assert!(!r.log.contains("#RELATIVE"), "{}", r.log);
    let r = with_plant("band-commissioning", slow, &|t| t);
    assert_eq!(r.drive.status.code(), Some(0), "{}", r.stderr());
    assert!(
        r.stderr().contains("following band commissioning"),
        "{}",
        r.stderr()
    );
}

/// Issue 31 item 5: a law with a path map saves it beside its log after a drive
/// (`<log stem>.map.toml`, provenance from the robot's run), and the next run's `map_file` may
/// name it; a log whose map would overwrite an input of the run is refused before any socket.
#[test]
fn drive_saves_the_path_map_beside_its_log() {
    let dir = temp("map");
    let head = common::fig5_head(6.0);
    std::fs::write(
        dir.join("cell.toml"),
        format!("{head}[[law]]\nkind = \"desired\"\nname = \"eq6\"\n\n[[law]]\nkind = \"desired\"\nname = \"mapped\"\npredictor = \"adaptive-map\"\n"),
    )
    .unwrap();
    let to_mapped = |t: String| t.replace("law = \"eq6\"", "law = \"mapped\"");
    let (drive, robot) = start_drive(&dir, "", &to_mapped);
    let p = peer(&dir, robot, &["--cycles", "450"]);
    let peer = p.wait_with_output().unwrap();
    let drive = drive.wait_with_output().unwrap();
    assert!(
        peer.status.success(),
        "{}",
        String::from_utf8_lossy(&peer.stderr)
    );
    let out = String::from_utf8_lossy(&drive.stdout);
    assert!(
        out.contains("path map"),
        "{out}\n{}",
        String::from_utf8_lossy(&drive.stderr)
    );
    let saved = std::fs::read_to_string(dir.join("drive-log.map.toml")).unwrap();
    assert!(
        saved.contains("tool = \"outerloop drive")
            && saved.contains("source_kind = \"robot\"")
            && saved.contains("[[bin]]"),
        "{saved}"
    );
    // The next run reads it: its map would be saved over its own input, refused at once.
    std::fs::write(
        dir.join("cell.toml"),
        format!("{head}[[law]]\nkind = \"desired\"\nname = \"mapped\"\npredictor = \"adaptive-map\"\nmap_file = \"drive-log.map.toml\"\n"),
    )
    .unwrap();
    let (drive, _) = start_drive(&dir, "", &to_mapped);
    let drive = drive.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&drive.stderr);
    assert!(
        !drive.status.success() && err.contains("log.file") && err.contains("input of this run"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
