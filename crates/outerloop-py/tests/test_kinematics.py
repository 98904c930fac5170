"""Robots by name and from URDF: fk against the command, ik round trips, every pose form, and
bad input refused by name."""

import numpy as np
import pytest

import outerloop
from conftest import ROBOTS

NAMES = [n.strip() for n in outerloop.ROBOT_NAMES.split(",")]


def postures(robot, n, seed):
    """`n` postures inside the limits, away from them by 5 %."""
    rng = np.random.default_rng(seed)
    lim = robot.limits
    lo = lim[:, 0] + 0.05 * (lim[:, 1] - lim[:, 0])
    hi = lim[:, 1] - 0.05 * (lim[:, 1] - lim[:, 0])
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    return [rng.uniform(lo, hi) for _ in range(n)]


@pytest.mark.parametrize("name", NAMES)
def test_fk_is_the_commands_fk(name, cli_json):
    robot = outerloop.Robot(name)
    for q in postures(robot, 3, seed=1):
        T = robot.fk(q)
        assert T.shape == (4, 4)
        out = cli_json("fk", "--robot", name, "--json", *[repr(float(v)) for v in np.degrees(q)])
        # The command takes degrees: its joints in rad are ours to rounding.
        q_cli = np.array(out["joints_rad"])
        np.testing.assert_allclose(q_cli, q, atol=1e-12)
        T_cli = outerloop.Robot(name).fk(q_cli)
        np.testing.assert_allclose(T_cli[:3, 3], out["position_m"], atol=1e-12)
        w, x, y, z = out["quaternion_wxyz"]
        p = robot.fk_xyz_quat(q_cli)
        assert np.allclose(p[3:], [w, x, y, z], atol=1e-12) or np.allclose(
            p[3:], [-w, -x, -y, -z], atol=1e-12
        )
        # The rotation block is a rotation.
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_array_equal(T[3], [0, 0, 0, 1])


@pytest.mark.parametrize("name", NAMES)
def test_ik_finds_every_posture_again(name):
    robot = outerloop.Robot(name)
    for q in postures(robot, 20, seed=2):
        T = robot.fk(q)
        sols = robot.ik(T)
        assert sols, "no solution for a reachable pose"
        for s in sols:
            np.testing.assert_allclose(robot.fk(s), T, atol=1e-9)
        # The posture itself is one of them, and the nearest to it comes first.
        near = robot.ik(T, near=q)
        assert np.abs(near[0] - q).max() < 1e-7
        assert np.abs(robot.ik_nearest(T, q) - q).max() < 1e-7
        # The 7-value form is the same pose.
        sols7 = robot.ik(robot.fk_xyz_quat(q), near=q)
        assert np.abs(sols7[0] - q).max() < 1e-7
        assert all(robot.within_limits(s) for s in robot.ik(T, within_limits=True))


def test_a_urdf_chain_is_the_shipped_arm():
    shipped = outerloop.Robot("ur10e")
    urdf = outerloop.Robot(urdf=ROBOTS / "ur10e.urdf", base="base", tip="tool0")
    for q in postures(shipped, 10, seed=3):
        np.testing.assert_allclose(urdf.fk(q), shipped.fk(q), atol=1e-12)
    assert "closed" in urdf.ik_method or "UR" in urdf.ik_method, urdf.ik_method


def test_bad_input_is_refused_by_name(tmp_path):
    robot = outerloop.Robot("kr6-2")
    with pytest.raises(ValueError, match="expected 6 joint values"):
        robot.fk([0.0] * 5)
    with pytest.raises(ValueError, match="q: value NaN is not a finite number"):
        robot.fk([0, 0, float("nan"), 0, 0, 0])
    with pytest.raises(outerloop.OuterloopError, match="not a rotation"):
        robot.ik(np.diag([2.0, 1.0, 1.0, 1.0]))
    with pytest.raises(ValueError, match="norm"):
        robot.ik([1, 0, 1, 2, 0, 0, 0])
    with pytest.raises(ValueError, match="shape"):
        robot.ik(np.zeros(6))
    far = np.eye(4)
    far[:3, 3] = [5.0, 0.0, 0.0]
    with pytest.raises(ValueError):
        robot.ik(far)
    with pytest.raises(ValueError, match="kr6-2"):
        outerloop.Robot("kr7")
    with pytest.raises(ValueError, match="base= and tip="):
        outerloop.Robot(urdf=ROBOTS / "ur10e.urdf")
    missing = tmp_path / "none.urdf"
    with pytest.raises(ValueError, match="none.urdf"):
        outerloop.Robot(urdf=missing, base="base", tip="tool0")
    with pytest.raises(ValueError, match="nolink"):
        outerloop.Robot(urdf=ROBOTS / "ur10e.urdf", base="base", tip="nolink")
