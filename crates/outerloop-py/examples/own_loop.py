"""A law inside your own loop: here the loop replays the simulator's measured joints and
camera samples, so the commands must equal the simulator's to the bit. On a robot, the joints
come from its interface and the samples from your sensor, stamped at capture."""
import numpy as np

import outerloop

run = outerloop.run(laws=["adaptive+ff"])["adaptive+ff"]
law = outerloop.Law(law="adaptive+ff")  # built exactly as `outerloop run` builds it
law.reset(law.start_joints, 0)

s = run.samples
j, worst = 0, 0.0
for k, t_ns in enumerate(run.t_ns):
    arrived = []
    while j < len(s["arrival_ns"]) and s["arrival_ns"][j] <= t_ns:
        cap, arr = int(s["capture_ns"][j]), int(s["arrival_ns"][j])
        if s["kind"][j] == "position":
            arrived.append(outerloop.Sample.position(s["values"][j][:3], cap, arrival_ns=arr))
        else:
            arrived.append(outerloop.Sample.lost(cap, arrival_ns=arr))
        j += 1
    q_command = law.step(run.q_actual[k], int(t_ns), arrived)  # rad, one cycle of the core
    worst = max(worst, float(np.abs(q_command - run.q_command[k]).max()))
print(f"{law.cycles} cycles stepped from Python; largest difference to the simulator: {worst} rad")
assert worst == 0.0, "the stepped law is not the simulator's"
