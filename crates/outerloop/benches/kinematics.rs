//! `cargo bench -p outerloop --bench kinematics`: FK, Jacobian, IK (all solutions and nearest)
//! on the KUKA KR 6/2, with `rs-opw-kinematics` measured side by side on the same poses.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use outerloop::kinematics::models::kr6_2;
use outerloop::kinematics::{DlsOptions, Joints};

/// A fixed spread of configurations within the KR 6/2 limits (deterministic).
fn configurations() -> Vec<Joints> {
    let robot = kr6_2();
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..64)
        .map(|_| {
            std::array::from_fn(|j| {
                let l = robot.limits[j];
                l.min + (l.max - l.min) * next()
            })
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let robot = kr6_2();
    let qs = configurations();
    let poses: Vec<_> = qs.iter().map(|q| robot.forward(q)).collect();
    let mut g = c.benchmark_group("kinematics");
    let mut i = 0usize;
    let mut pick = || {
        i = (i + 1) % qs.len();
        i
    };
    g.bench_function("fk_chain", |b| {
        b.iter(|| robot.forward(black_box(&qs[pick()])))
    });
    g.bench_function("fk_opw_closed_form", |b| {
        b.iter(|| robot.opw.unwrap().forward(black_box(&qs[pick()])))
    });
    g.bench_function("jacobian", |b| {
        b.iter(|| robot.jacobian(black_box(&qs[pick()])))
    });
    g.bench_function("ik_all", |b| {
        b.iter(|| robot.ik_all(black_box(&poses[pick()])))
    });
    g.bench_function("ik_nearest", |b| {
        b.iter(|| {
            let k = pick();
            robot.ik_nearest(black_box(&poses[k]), black_box(&qs[k]))
        })
    });
    g.bench_function("ik_track", |b| {
        b.iter(|| {
            let k = pick();
            robot.ik_track(black_box(&poses[k]), black_box(&qs[k]))
        })
    });
    g.bench_function("ik_dls_from_nearby", |b| {
        b.iter(|| {
            let k = pick();
            let start: Joints = std::array::from_fn(|j| qs[k][j] + 0.01);
            robot
                .chain
                .inverse_dls(black_box(&poses[k]), &start, &DlsOptions::default())
        })
    });

    // The same work with rs-opw-kinematics (allocates a Vec per inverse call).
    {
        use rs_opw_kinematics::kinematic_traits::Kinematics;
        use rs_opw_kinematics::kinematics_impl::OPWKinematics;
        use rs_opw_kinematics::parameters::opw_kinematics::Parameters;
        let p = robot.opw.unwrap();
        let other = OPWKinematics::new(Parameters {
            a1: p.a1,
            a2: p.a2,
            b: p.b,
            c1: p.c1,
            c2: p.c2,
            c3: p.c3,
            c4: p.c4,
            offsets: p.offsets,
            sign_corrections: p.signs.map(|s| s as i8),
            ..Parameters::new()
        });
        let their_poses: Vec<_> = qs.iter().map(|q| other.forward(q)).collect();
        g.bench_function("rs_opw_fk", |b| {
            b.iter(|| other.forward(black_box(&qs[pick()])))
        });
        g.bench_function("rs_opw_ik_all", |b| {
            b.iter(|| other.inverse(black_box(&their_poses[pick()])))
        });
        g.bench_function("rs_opw_ik_continuing", |b| {
            b.iter(|| {
                let k = pick();
                other.inverse_continuing(black_box(&their_poses[k]), black_box(&qs[k]))
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
