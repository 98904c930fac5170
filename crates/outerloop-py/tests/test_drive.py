"""A Python sensor process feeding a running `outerloop drive` (against the loopback robot
`outerloop-rsi-peer`, whose own camera is switched off): the driver takes every datagram of
`SensorSender` as the law's samples, with the values sent and capture instants from the ages."""

import csv
import subprocess
import threading
import time

import pytest

import outerloop
from conftest import EXPERIMENTS, ROOT, _cli

ROBOT_PORT, SENSOR_PORT = 49262, 49263


def test_a_python_camera_steers_drive(tmp_path):
    exe = _cli()
    peer = exe.with_name("outerloop-rsi-peer")
    if not peer.exists():
        subprocess.run(
            ["cargo", "build", "--locked", "-p", "outerloop-cli", "--bin", "outerloop-rsi-peer"],
            cwd=ROOT,
            check=True,
        )
    log = tmp_path / "drive.csv"
    config = tmp_path / "drive.toml"
    # The example drive config, on ports of its own, with eq. 6 and the log here.
    text = (EXPERIMENTS / "drive_peer.toml").read_text()
    for old, new in [
        ('scenario = "fig5_cable.toml"', f'scenario = "{EXPERIMENTS / "fig5_cable.toml"}"'),
        ('law = "eq19+ff"', 'law = "eq6"'),
        ('"127.0.0.1:49152"', f'"127.0.0.1:{ROBOT_PORT}"'),
        ('"127.0.0.1:49153"', f'"127.0.0.1:{SENSOR_PORT}"'),
        ('file = "../out/drive_peer.csv"', f'file = "{log}"'),
    ]:
        assert old in text, old
        text = text.replace(old, new)
    config.write_text(text)
    drive = subprocess.Popen(
        [str(exe), "drive", str(config)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    sent = []
    stop = threading.Event()

    def camera():
        tx = outerloop.SensorSender(f"127.0.0.1:{SENSOR_PORT}", sensor=0)
        i = 0
        while not stop.is_set():
            s = [0.0001 * (i % 7), 0.0, 0.0]
            tx.send_position(s, age_ns=5_000_000)
            sent.append(s[0])
            i += 1
            time.sleep(0.02)

    time.sleep(1.0)  # the driver binds its sockets
    cam = threading.Thread(target=camera, daemon=True)
    cam.start()
    try:
        peer_run = subprocess.run(
            [str(peer), "--driver", f"127.0.0.1:{ROBOT_PORT}", "--sensor", "none", "--cycles", "300"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        out, err = drive.communicate(timeout=60)
    finally:
        stop.set()
        if drive.poll() is None:
            drive.kill()
    assert peer_run.returncode == 0, peer_run.stderr
    assert drive.returncode == 0, out + err
    with open(log.with_suffix(".samples.csv")) as f:
        rows = [r for r in csv.DictReader(f) if r["sensor"] == "0"]
    # Every field sent while the robot ran reached the law (≈ 3.6 s at 50 Hz), with its value,
    # and its capture instant is the arrival less the age that was sent.
    assert len(rows) > 120, len(rows)
    values = {round(float(r["v1"]), 9) for r in rows}
    assert values <= {round(0.0001 * k, 9) for k in range(7)} and len(values) == 7, values
    for r in rows:
        assert r["kind"] == "position"
        assert int(r["arrival_ns"]) - int(r["capture_ns"]) == 5_000_000
