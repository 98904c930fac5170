//! `cargo bench -p outerloop-sim --bench sim_throughput`: the paper's cable scenario (KR 6/2
//! plant with 12 sub-steps, camera at 20 ms, IK every cycle) run for 60 simulated seconds
//! (5,000 cycles of 12 ms), with the reference alone and with the recommended law (eq. 6 +
//! `predictor = "adaptive"` + eq. 15, identified once before timing). Multiply the time by 60
//! for one simulated hour (aim: < 1 s; measured 16.1 ms, 0.96 s per hour, on the 2-core VM of
//! 2026-12-17; 28.7 ms before issue 15's speed work). The log goes to a `Discard` sink:
//! `outerloop run` streams it to disk as the run goes, so holding it is not part of the
//! simulation's cost.

use criterion::{Criterion, criterion_group, criterion_main};
use outerloop::laws::FollowReference;
use outerloop_sim::laws::{
    DesiredSpec, FeedforwardSpec, IdentifySpec, LawSpec, PredictorKind, PredictorSpec,
};
use outerloop_sim::prelude::*;
use outerloop_sim::runner::Discard;
use outerloop_sim::scenario::Scenario;

fn bench(c: &mut Criterion) {
    let mut s = Scenario::paper_cable();
    s.duration_s = 60.0;
    s.metrics.probe = false;
    let b = s.build("<bench>").unwrap();
    let mut g = c.benchmark_group("sim_throughput");
    g.sample_size(20);
    g.bench_function("fig5_cable_60s_follow_reference", |bench| {
        bench.iter(|| {
            let mut law = FollowReference::new(b.sim.robot.clone(), b.reference);
            let s = b.sim.run_into(&mut law, &mut Discard);
            assert!(s.fault.is_none());
            s.cycles
        })
    });
    let mut recommended = LawSpec::Desired(DesiredSpec {
        predictor: PredictorSpec::of(PredictorKind::Adaptive),
        feedforward: FeedforwardSpec::Identify(IdentifySpec::default()),
        ..DesiredSpec::default()
    })
    .build(&s, &b.sim, b.reference, "<bench>", "law")
    .unwrap();
    g.bench_function("fig5_cable_60s_adaptive_ff", |bench| {
        bench.iter(|| {
            let s = b.sim.run_into(recommended.as_mut(), &mut Discard);
            assert!(s.fault.is_none());
            s.cycles
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
