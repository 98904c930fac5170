use outerloop_sim::laws::{FeedforwardSpec, LawSpec, PredictorKind};
use outerloop_sim::runner::Discard;
use outerloop_sim::scenario::Scenario;
fn main() {
    let mut s = Scenario::paper_cable();
    s.duration_s = 60.0;
    s.metrics.probe = false;
    let b = s.build("<bench>").unwrap();
    let mut law = LawSpec {
        predictor: PredictorKind::Adaptive,
        feedforward: FeedforwardSpec::Identify,
        ..LawSpec::default()
    }
    .build(&s, &b.sim, b.reference, "<bench>", "law")
    .unwrap();
    let n: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse().unwrap())
        .unwrap_or(20);
    let mut v = Vec::new();
    for _ in 0..n {
        let t = std::time::Instant::now();
        let r = b.sim.run_into(law.as_mut(), &mut Discard);
        assert!(r.fault.is_none());
        v.push(t.elapsed().as_secs_f64() * 1e3);
    }
    v.sort_by(f64::total_cmp);
    eprintln!("min {:.2} median {:.2} ms per 60 s", v[0], v[v.len() / 2]);
}
