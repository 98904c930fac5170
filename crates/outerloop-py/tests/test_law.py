"""A law stepped from Python is the simulator's law, cycle for cycle; a sensor process's
datagrams are the driver's OLS1."""

import socket

import numpy as np
import pytest

import outerloop


@pytest.fixture(scope="module")
def default_run():
    return outerloop.run()


def samples_of(r):
    """The run's delivered samples as `Sample`s, with the cycle they were delivered at."""
    s = r.samples
    out = []
    for j in range(len(s["arrival_ns"])):
        kw = dict(sensor=int(s["sensor"][j]), arrival_ns=int(s["arrival_ns"][j]))
        cap = int(s["capture_ns"][j])
        kind = s["kind"][j]
        if kind == "position":
            out.append(outerloop.Sample.position(s["values"][j][:3], cap, **kw))
        elif kind == "wrench":
            out.append(outerloop.Sample.wrench(s["values"][j], cap, **kw))
        else:
            out.append(outerloop.Sample.lost(cap, **kw))
    return out


def replay(law, r):
    """Steps `law` on the run's measured joints and samples; its commands."""
    samples = samples_of(r)
    j = 0
    cmds = []
    law.reset(law.start_joints, int(r.t_ns[0]))
    for i, t in enumerate(r.t_ns):
        batch = []
        while j < len(samples) and samples[j].arrival_ns <= t:
            batch.append(samples[j])
            j += 1
        cmds.append(law.step(r.q_actual[i], int(t), batch))
    assert j == len(samples)
    return np.array(cmds)


@pytest.mark.parametrize("name", ["pd", "eq6", "eq19+ff", "eq20+ff", "adaptive+ff"])
def test_a_stepped_law_is_the_simulators_law_bit_for_bit(default_run, name):
    r = default_run[name]
    law = outerloop.Law(law=name)
    assert law.name == name
    assert law.cycle_ns == 12_000_000
    np.testing.assert_array_equal(replay(law, r), r.q_command)
    assert law.cycles == len(r.t_s)


def test_a_law_from_its_spec_is_the_same_law(default_run):
    by_name = outerloop.Law(law="eq6")
    spec = by_name.spec
    assert spec["kind"] == "desired" and spec["predictor"] == "hold"
    from_spec = outerloop.Law(law=spec)
    r = default_run["eq6"]
    np.testing.assert_array_equal(replay(from_spec, r), r.q_command)
    # A different spec is a different law.
    other = outerloop.Law(law=dict(spec, kappa=1.5))
    assert np.abs(replay(other, r) - r.q_command).max() > 1e-6


def test_eq6_moves_the_tool_by_the_sensed_deviation():
    robot = outerloop.Robot("kr6-2")
    twins = [outerloop.Law(law="eq6") for _ in range(2)]
    q0 = twins[0].start_joints
    for law in twins:
        law.reset(q0, 0)
        law.step(q0, 0)
        # Holding before any sample.
        assert law.holding
    # The same cycle with a reading of 0 and of 2 mm in the sensor's measured x: the desired
    # poses differ by the 2 mm (eq. 6: x_d = x_a + Δx), and nothing else.
    q = [
        law.step(q0, 12_000_000, [outerloop.Sample.position([s, 0, 0], 0)])
        for law, s in zip(twins, [0.0, 0.002])
    ]
    assert not twins[1].holding
    d = twins[1].x_desired - twins[0].x_desired
    assert np.linalg.norm(d[:3, 3]) == pytest.approx(0.002, rel=1e-9)
    np.testing.assert_allclose(d[:3, :3], 0, atol=1e-12)
    # The command is the desired pose's inverse kinematics (the flange reaches it).
    for law, qc in zip(twins, q):
        np.testing.assert_allclose(robot.fk(qc)[:3, 3], law.x_desired[:3, 3], atol=1e-9)


def test_a_law_refuses_what_cannot_be_a_cycle():
    law = outerloop.Law(law="eq6")
    q0 = law.start_joints
    law.step(q0, 1_000)
    with pytest.raises(ValueError, match="not after the previous cycle"):
        law.step(q0, 1_000)
    with pytest.raises(ValueError, match="capture ≤ arrival ≤ t_ns"):
        law.step(q0, 2_000, [outerloop.Sample.position([0, 0, 0], 5_000)])
    with pytest.raises(ValueError, match="expected 6 joint values"):
        law.step([0.0] * 3, 3_000)
    with pytest.raises(ValueError, match="expected 3 values"):
        outerloop.Sample.position([0.0, 1.0], 0)
    with pytest.raises(ValueError, match='no law named "nope"'):
        outerloop.Law(law="nope")
    with pytest.raises(ValueError, match="law index 17"):
        outerloop.Law(law=17)
    with pytest.raises(ValueError, match="law\\[0\\].predictor"):
        outerloop.Law(law={"kind": "desired", "predictor": "nope"})
    # A robot without measured joints: eq. 16 stands in (the law runs on its commands).
    eq16 = outerloop.Law(law={"kind": "desired", "source": "commanded", "k_delta": 3})
    q = eq16.step(None, 0)
    assert q.shape == (6,)


def test_the_sensor_sender_speaks_ols1():
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(2.0)
    port = rx.getsockname()[1]
    tx = outerloop.SensorSender(f"127.0.0.1:{port}", sensor=1)
    assert tx.address == f"127.0.0.1:{port}"
    n = tx.send_position([0.00123, -0.5, 0.0], age_ns=24_000_000)
    msg = rx.recv(512).decode()
    assert len(msg) == n
    fields = dict(f.split("=") for f in msg.split()[1:])
    assert msg.split()[0] == "OLS1"
    assert fields["sensor"] == "1" and fields["age_ns"] == "24000000"
    assert fields["kind"] == "position"
    assert [float(fields[k]) for k in "xyz"] == [0.00123, -0.5, 0.0]
    tx.send_wrench([1.5, 0, -20.1, 0, 0.01, 0], capture_ipoc_ms=1234.5)
    fields = dict(f.split("=") for f in rx.recv(512).decode().split()[1:])
    assert fields["kind"] == "wrench" and float(fields["fz"]) == -20.1
    assert float(fields["capture_ipoc_ms"]) == 1234.5
    tx.send_lost(age_ns=0)
    assert "kind=lost" in rx.recv(512).decode()
    # format_position gives the very datagram send_position sent.
    assert outerloop.SensorSender.format_position([0.00123, -0.5, 0.0], sensor=1, age_ns=24_000_000) == msg
    with pytest.raises(ValueError, match="cannot be negative"):
        tx.send_position([0, 0, 0], age_ns=-1)
    with pytest.raises(ValueError, match="one of them"):
        tx.send_position([0, 0, 0])
    with pytest.raises(ValueError, match="not a finite number"):
        tx.send_position([0, float("inf"), 0], age_ns=1)
    with pytest.raises(ValueError, match="nohost.invalid"):
        outerloop.SensorSender("nohost.invalid:1")


def test_a_drive_configs_law_is_the_law_drive_runs(tmp_path):
    from conftest import EXPERIMENTS

    config = EXPERIMENTS / "drive_peer.toml"
    law = outerloop.Law.from_drive(config)
    assert law.name == "eq19+ff" and law.cycle_ns == 12_000_000
    # With simulated_artifacts the drive law learns on the same simulated cell as `run`, so it
    # replays the simulator's eq19+ff run exactly.
    r = outerloop.run(EXPERIMENTS / "fig5_cable.toml", laws=["eq19+ff"])["eq19+ff"]
    np.testing.assert_array_equal(replay(law, r), r.q_command)
    # Without them a law that must learn from the robot is refused, saying what to give it.
    text = config.read_text().replace("simulated_artifacts = true", "simulated_artifacts = false")
    text = text.replace('scenario = "fig5_cable.toml"', f'scenario = "{EXPERIMENTS / "fig5_cable.toml"}"')
    own = tmp_path / "robot.toml"
    own.write_text(text)
    with pytest.raises(ValueError, match="feedforward"):
        outerloop.Law.from_drive(own)
