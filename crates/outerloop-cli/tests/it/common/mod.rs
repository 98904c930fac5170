//! What the driver tests share: a free UDP port, the Fig. 5 cell without its laws, the safety
//! limits of the peer examples.

#![allow(dead_code)]

/// A free loopback UDP address, never one this process handed out before (the tests run
/// concurrently: a port released here and not yet bound by its user could otherwise be
/// handed to another test).
pub fn free() -> std::net::SocketAddr {
    unused(|| std::net::UdpSocket::bind("127.0.0.1:0").and_then(|s| s.local_addr()))
}

/// A free loopback TCP address, as [`free`].
pub fn free_tcp() -> std::net::SocketAddr {
    unused(|| std::net::TcpListener::bind("127.0.0.1:0").and_then(|s| s.local_addr()))
}

fn unused(bind: impl Fn() -> std::io::Result<std::net::SocketAddr>) -> std::net::SocketAddr {
    static GIVEN: std::sync::Mutex<Vec<u16>> = std::sync::Mutex::new(Vec::new());
    let mut given = GIVEN.lock().unwrap_or_else(|e| e.into_inner());
    loop {
        let a = bind().unwrap();
        if !given.contains(&a.port()) {
            given.push(a.port());
            return a;
        }
    }
}

/// The Fig. 5 scenario without its laws, `duration_s` long.
pub fn fig5_head(duration_s: f64) -> String {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../experiments/fig5_cable.toml"
    ))
    .unwrap();
    base.split("[[law]]").next().unwrap().replace(
        "duration_s = 30.0",
        &format!("duration_s = {duration_s:.1}"),
    )
}

/// `[limits]` of experiments/drive_peer.toml.
pub const LIMITS: &str = r#"[limits]
max_step_deg = [0.5, 0.5, 0.5, 1.0, 1.0, 1.0]
max_total_deg = [70.0, 20.0, 20.0, 30.0, 30.0, 30.0]
speed_fraction = 0.5
accel_time_s = 0.2
workspace_min_mm = [-1500.0, -1500.0, 200.0]
workspace_max_mm = [1500.0, 1500.0, 1500.0]
"#;

/// `[limits]` wide enough that only the robot's speed shapes an eq. 6 run of the Fig. 5 cell
/// (as in the in-process comparisons).
pub const WIDE_LIMITS: &str = r#"[limits]
max_step_deg = [10.0, 10.0, 10.0, 10.0, 10.0, 10.0]
max_total_deg = [90.0, 90.0, 90.0, 90.0, 90.0, 90.0]
speed_fraction = 1.0
accel_time_s = 0.0001
workspace_min_mm = [-3000.0, -3000.0, -3000.0]
workspace_max_mm = [3000.0, 3000.0, 3000.0]
"#;

/// The `outerloop` binary.
pub fn bin() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_outerloop"))
}

/// A fresh scratch folder for test `name`.
pub fn temp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("outerloop-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A drive config for law `eq6` of `cell.toml`, the robot on `robot`: `top` (top-level lines,
/// e.g. `protocol = "ur"`), `rsi` (more `[rsi]` lines), the `[limits]` table, the watchdog
/// (ms), then `tail` (more tables). Log `drive-log.csv`.
pub fn drive_toml(
    robot: std::net::SocketAddr,
    top: &str,
    rsi: &str,
    limits: &str,
    (expected_ms, predict_ms): (f64, f64),
    tail: &str,
) -> String {
    format!(
        r#"scenario = "cell.toml"
law = "eq6"
{top}[rsi]
listen = "{robot}"
robot_ip = "127.0.0.1"
sen_type = "ImFree"
silence_ms = 1000
connect_timeout_ms = 30000
{rsi}{limits}[watchdog]
expected_ms = {expected_ms:.1}
predict_ms = {predict_ms:.1}
[log]
file = "drive-log.csv"
capacity = 100000
{tail}"#
    )
}
