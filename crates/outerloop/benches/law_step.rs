//! `law_step`: one control step of every law (n_p = 10, n_d = 20: 21 inverse kinematics per
//! step for the desired-pose laws) on the synthetic cell of `tests/common/rig.rs`; and
//! `feedforward_step`: eq. (15) with n_d = 20 and the force term.

use criterion::{Criterion, criterion_group, criterion_main};
use outerloop::feedforward::Feedforward;

#[path = "../tests/common/rig.rs"]
mod rig;

fn law_step(c: &mut Criterion) {
    let cell = rig::rig();
    let mut g = c.benchmark_group("law_step");
    for mut law in rig::laws(&cell, 20) {
        let mut d = rig::Driver::new(&cell, law.as_mut());
        for _ in 0..300 {
            d.step(&cell, law.as_mut());
        }
        let name = law.name().to_owned();
        g.bench_function(name, |b| {
            b.iter(|| {
                // The arc sweeps back and forth, so the driver can run indefinitely.
                d.step(&cell, law.as_mut());
            })
        });
    }
    g.finish();
}

fn feedforward_step(c: &mut Criterion) {
    let mut ff = rig::feedforward(20);
    let qd: Vec<_> = (0..21).map(|i| [0.01 * i as f64; 6]).collect();
    let tau = [[1.0; 6]; 21];
    let mut out = [0.0; 6];
    c.bench_function("feedforward_step", |b| {
        b.iter(|| {
            ff.command(std::hint::black_box(&qd), &tau, &mut out);
            std::hint::black_box(out);
        })
    });
}

criterion_group!(benches, law_step, feedforward_step);
criterion_main!(benches);
