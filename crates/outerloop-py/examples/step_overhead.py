"""What a cycle costs from Python: `Law.step` timed against a trivial call into the module,
for a PD law (its Rust step is ≈ 1.1–1.4 µs, `cargo bench -p outerloop --bench law_step -- pd`)
and eq. 6 with a camera sample per call.

    python step_overhead.py
"""
import timeit

import numpy as np

import outerloop

N = 50_000


def per_call(f):
    best = min(timeit.repeat(f, number=N, repeat=5))
    return best / N * 1e6


pd = outerloop.Law(law="pd")
q = np.array(pd.start_joints)
q_list = q.tolist()
pd.reset(q, 0)
t = [0]


def pd_step():
    t[0] += 12_000_000
    pd.step(q, t[0])


def pd_step_list():
    t[0] += 12_000_000
    pd.step(q_list, t[0])


eq6 = outerloop.Law(law="eq6")
eq6.reset(q, 0)
t6 = [0]


def eq6_step_sample():
    t6[0] += 12_000_000
    eq6.step(q, t6[0], [outerloop.Sample.position([0.0005, 0.0, 0.0], t6[0] - 24_000_000)])


sample = outerloop.Sample.position([0.0005, 0.0, 0.0], 0)
print(f"a getter (law.cycles):                {per_call(lambda: pd.cycles):6.2f} µs")
print(f"Sample.position(...):                 {per_call(lambda: outerloop.Sample.position([0.0005, 0.0, 0.0], 0)):6.2f} µs")
print(f"pd.step(q ndarray, t):                {per_call(pd_step):6.2f} µs")
print(f"pd.step(q list, t):                   {per_call(pd_step_list):6.2f} µs")
print(f"eq6.step(q, t, [new Sample]):         {per_call(eq6_step_sample):6.2f} µs")
