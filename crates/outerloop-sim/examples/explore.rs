//! scratch
use outerloop_sim::laws::LawSpec;
use outerloop_sim::scenario::Scenario;

fn main() {
    let mut s = Scenario::paper_cable();
    s.duration_s = 30.0;
    let b = s.build("x").unwrap();
    let specs = vec![
        LawSpec { kind: "reference".into(), ..Default::default() },
        LawSpec { kind: "pd".into(), ..Default::default() },
        LawSpec { kind: "desired".into(), name: Some("eq6".into()), ..Default::default() },
        LawSpec { kind: "desired".into(), name: Some("eq6-nostamp".into()), source: "ignore-stamp".into(), ..Default::default() },
        LawSpec { kind: "desired".into(), name: Some("eq19".into()), predictor: "extrapolate".into(), ..Default::default() },
        LawSpec { kind: "desired".into(), name: Some("eq19-lat".into()), predictor: "extrapolate".into(), latency_cycles: 11, ..Default::default() },
        LawSpec { kind: "desired".into(), name: Some("linear".into()), predictor: "linear".into(), ..Default::default() },
        LawSpec { kind: "desired".into(), name: Some("eq20".into()), predictor: "reference-path".into(), ..Default::default() },
        LawSpec { kind: "desired".into(), name: Some("eq16".into()), source: "commanded".into(), ..Default::default() },
        LawSpec { kind: "desired".into(), name: Some("observer".into()), source: "observer".into(), ..Default::default() },
        LawSpec { kind: "desired".into(), name: Some("kappa2".into()), kappa: 2.0, ..Default::default() },
        LawSpec { kind: "desired".into(), name: Some("smooth".into()), smoothing: true, ..Default::default() },
    ];
    for spec in specs {
        let t = std::time::Instant::now();
        let mut law = spec.build(&s, &b.sim, b.reference, "x", "law").unwrap();
        let r = b.sim.run(law.as_mut());
        let m = &r.summary;
        println!("{:12} rms {:8.4} mm max {:8.4} mm stable {} probe {:?} sat {} fault {:?} ({:?})", m.law, m.rms_error_m*1e3, m.max_error_m*1e3, m.stable, m.probe_ratio.map(|p| (p*1e3).round()/1e3), m.saturated_cycles, m.fault, t.elapsed());
    }
}
#[allow(dead_code)]
fn analysis() {}
