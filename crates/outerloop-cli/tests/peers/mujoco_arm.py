"""A six-joint arm simulated by MuJoCo (rigid-body physics nobody here wrote) as a
position-controlled robot, for the identification test of issue 27
(`crates/outerloop-cli/tests/it/physics_plant.rs`).

Each controller cycle the arm's joint positions are read (with Gaussian encoder noise), then the
cycle's commanded joints drive MuJoCo position actuators (a PD servo per joint) over the cycle's
physics steps. The servo gains are set from the arm's joint-space inertia at the start pose so
that every joint is a second-order loop of natural frequency `--omega` and damping `--zeta`
there; away from the start pose, and through the coupling between the joints, it is not: that
is the physics the identification has to cope with. Gravity is compensated (`gravcomp`), as a
robot controller does.

With `--late-fraction`, that share of the cycles' commands arrive after the robot's cycle
began and are taken one cycle later (the robot keeps the previous command), as a PC's answers
do under load: two runs of the same commands then differ as two runs on a real robot do.

Reads `--commands` (CSV with columns q_command_a1_rad..q_command_a6_rad, one row per cycle),
writes `--out` in the log format `outerloop identify` reads (t_s, q_command_*, q_actual_*), and
prints one JSON line with what the model says: the loop's mean delay 2ζ/ω and the inertias.
"""

import argparse
import csv
import json

import mujoco
import numpy as np

XML = """
<mujoco model="arm6">
  <option timestep="0.0005" integrator="implicitfast"/>
  <default>
    <joint type="hinge" damping="0.2" armature="0.05"/>
    <geom type="capsule" size="0.035" contype="0" conaffinity="0"/>
    <position kp="1" ctrlrange="-6.3 6.3"/>
  </default>
  <worldbody>
    <body name="base_link" pos="0 0 0.163" gravcomp="1">
      <joint name="a1" axis="0 0 1"/>
      <geom fromto="0 0 0 0 0 0.08" mass="3.7"/>
      <body name="upper_arm" pos="0 0.138 0.08" gravcomp="1">
        <joint name="a2" axis="0 1 0"/>
        <geom fromto="0 0 0 0.425 0 0" mass="8.39"/>
        <body name="forearm" pos="0.425 -0.131 0" gravcomp="1">
          <joint name="a3" axis="0 1 0"/>
          <geom fromto="0 0 0 0.392 0 0" mass="2.33"/>
          <body name="wrist_1" pos="0.392 0.127 0" gravcomp="1">
            <joint name="a4" axis="0 1 0"/>
            <geom fromto="0 0 0 0 0 0.1" mass="1.22"/>
            <body name="wrist_2" pos="0 0 0.1" gravcomp="1">
              <joint name="a5" axis="0 0 1"/>
              <geom fromto="0 0 0 0 0.1 0" mass="1.22"/>
              <body name="wrist_3" pos="0 0.1 0" gravcomp="1">
                <joint name="a6" axis="0 1 0"/>
                <geom fromto="0 0 0 0 0.06 0" mass="0.19"/>
                <geom type="box" size="0.04 0.04 0.02" pos="0 0.08 0" mass="0.6"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position joint="a1"/><position joint="a2"/><position joint="a3"/>
    <position joint="a4"/><position joint="a5"/><position joint="a6"/>
  </actuator>
</mujoco>
"""

JOINTS = [f"a{j}" for j in range(1, 7)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--commands", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--cycle-ms", type=float, default=2.0)
    ap.add_argument("--noise-rad", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--omega", type=float, default=40.0)
    ap.add_argument("--zeta", type=float, default=0.7)
    ap.add_argument(
        "--late-fraction",
        type=float,
        default=0.0,
        help="share of cycles whose command arrives too late and is taken a cycle later "
        "(the robot keeps the previous one meanwhile): what makes two identical runs differ",
    )
    a = ap.parse_args()

    with open(a.commands, newline="") as f:
        rows = list(csv.DictReader(f))
    qc = np.array([[float(r[f"q_command_{j}_rad"]) for j in JOINTS] for r in rows])

    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    data.qpos[:] = qc[0]
    mujoco.mj_forward(model, data)
    mass = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, mass)
    inertia = np.diag(mass).copy()
    for i in range(6):
        kp = inertia[i] * a.omega**2
        kv = 2.0 * a.zeta * np.sqrt(kp * inertia[i]) - model.dof_damping[i]
        model.actuator_gainprm[i, 0] = kp
        model.actuator_biasprm[i, 1] = -kp
        model.actuator_biasprm[i, 2] = -max(kv, 0.0)

    substeps = int(round(a.cycle_ms * 1e-3 / model.opt.timestep))
    rng = np.random.default_rng(a.seed)
    with open(a.out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            ["t_s"]
            + [f"q_command_{j}_rad" for j in JOINTS]
            + [f"q_actual_{j}_rad" for j in JOINTS]
        )
        applied = qc[0]
        for k, c in enumerate(qc):
            measured = data.qpos[:6] + a.noise_rad * rng.standard_normal(6)
            w.writerow(
                [f"{k * a.cycle_ms * 1e-3:.6f}"]
                + [repr(float(v)) for v in c]
                + [repr(float(v)) for v in measured]
            )
            if rng.random() >= a.late_fraction:
                applied = c
            data.ctrl[:] = applied
            for _ in range(substeps):
                mujoco.mj_step(model, data)
    print(
        json.dumps(
            {
                "mean_delay_s": 2.0 * a.zeta / a.omega,
                "inertia_kg_m2": inertia.tolist(),
                "substeps": substeps,
            }
        )
    )


if __name__ == "__main__":
    main()
