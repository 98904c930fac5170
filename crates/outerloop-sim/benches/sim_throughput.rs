//! `cargo bench -p outerloop-sim --bench sim_throughput`: the paper's cable scenario (KR 6/2
//! plant with 12 sub-steps, camera at 20 ms, IK every cycle) run for 60 simulated seconds
//! (5,000 cycles of 12 ms). Multiply the time by 60 for one simulated hour (aim: < 1 s).

use criterion::{Criterion, criterion_group, criterion_main};
use outerloop::laws::FollowReference;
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
            let r = b.sim.run(&mut law);
            assert!(r.summary.fault.is_none());
            r.summary.cycles
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
