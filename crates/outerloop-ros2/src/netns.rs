//! Tests that speak DDS run inside a network namespace of their own, so that no discovery
//! multicast leaves the machine: [`isolated`] runs the calling test again under
//! `unshare -n -r` (a new user and network namespace: only `lo`, brought up with multicast on)
//! and reports its result. Used by this workspace's DDS tests; public so that every crate's
//! tests share it.

use std::process::Command;

/// Set in the environment of the re-run test.
pub const INSIDE: &str = "OUTERLOOP_NETNS";

/// `true` when the caller is already inside the namespace and should run its body. Otherwise
/// re-runs `test` (the test's full path, as `cargo test` prints it) of the current test binary
/// inside a new namespace, panics if it failed there (or did not run), and returns `false`.
/// Where namespaces are unavailable (no `unshare`, or user namespaces disabled) it says so on
/// stderr and returns `false` without running the test: running it outside would multicast on
/// the host's network.
pub fn isolated(test: &str) -> bool {
    if std::env::var_os(INSIDE).is_some() {
        return true;
    }
    let exe = std::env::current_exe().expect("test binary path");
    let out = Command::new("unshare")
        .args([
            "-n",
            "-r",
            "sh",
            "-c",
            "ip link set lo up && ip link set lo multicast on && exec \"$0\" \"$@\"",
        ])
        .arg(&exe)
        .args([
            test,
            "--exact",
            "--nocapture",
            "--test-threads=1",
            "--include-ignored",
        ])
        .env(INSIDE, "1")
        .output();
    let out = match out {
        Ok(o) => o,
        Err(e) => {
            eprintln!(
                "SKIPPED {test}: cannot run unshare ({e}); DDS tests need a network namespace"
            );
            return false;
        }
    };
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    print!("{stdout}");
    eprint!("{stderr}");
    if !out.status.success() && stderr.starts_with("unshare:") {
        eprintln!(
            "SKIPPED {test}: no network namespace here ({})",
            stderr.trim()
        );
        return false;
    }
    assert!(
        out.status.success(),
        "{test} failed inside its network namespace"
    );
    assert!(
        stdout.contains("1 passed"),
        "{test} did not run inside its network namespace"
    );
    false
}
