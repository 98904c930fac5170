//! Robot models from URDF: the shipped files against independent descriptions (UR's published
//! DH table, the OPW closed form), inverse kinematics round trips, and bad files refused by
//! name.

use outerloop_sim::prelude::*;
use std::f64::consts::FRAC_PI_2;

use nalgebra::Isometry3;
use outerloop::kinematics::chain::{DhRow, SerialChain};
use outerloop::kinematics::robot::Robot;
use outerloop_sim::rng::SimRng;
use outerloop_sim::robots::{by_name, from_urdf, shipped_urdf};

/// Position and rotation distance of two poses (m, rad).
fn distance(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = (a.translation.vector - b.translation.vector).norm();
    let r = (a.rotation.inverse() * b.rotation).angle();
    (d, r)
}

/// 1,000 joint vectors within the robot's limits (and within ±π).
fn samples(r: &Robot, seed: u64) -> Vec<[f64; 6]> {
    let mut rng = SimRng::new(seed, 0);
    (0..1000)
        .map(|_| {
            std::array::from_fn(|j| {
                let l = r.limits[j];
                let (lo, hi) = (l.min.max(-3.1), l.max.min(3.1));
                rng.uniform(lo, hi)
            })
        })
        .collect()
}

#[test]
fn the_ur5e_urdf_is_the_published_dh_table() {
    let ur = by_name("ur5e").unwrap();
    // Universal Robots' nominal UR5e DH parameters (standard convention).
    let row = |d: f64, a: f64, alpha: f64| DhRow {
        d,
        a,
        alpha,
        offset: 0.0,
        sign: 1.0,
    };
    let dh = SerialChain::from_dh(
        &[
            row(0.1625, 0.0, FRAC_PI_2),
            row(0.0, -0.425, 0.0),
            row(0.0, -0.3922, 0.0),
            row(0.1333, 0.0, FRAC_PI_2),
            row(0.0997, 0.0, -FRAC_PI_2),
            row(0.0996, 0.0, 0.0),
        ],
        Isometry3::identity(),
    );
    for q in samples(&ur, 1) {
        let (d, r) = distance(&ur.forward(&q), &dh.forward(&q));
        assert!(d < 1e-9 && r < 1e-9, "{q:?}: {d:e} m, {r:e} rad");
    }
    assert_eq!(ur.max_speed, [std::f64::consts::PI; 6]);
    assert!(ur.opw.is_none());
    // The closed form's own forward kinematics is the same table.
    let closed = ur.ur.unwrap();
    for q in samples(&ur, 5) {
        let (d, r) = distance(&closed.forward(&q), &ur.forward(&q));
        assert!(d < 1e-9 && r < 1e-9, "{q:?}: {d:e} m");
    }
}

/// |a| modulo 2π.
fn wrapped(a: f64) -> f64 {
    let d = a.rem_euclid(std::f64::consts::TAU);
    d.min(std::f64::consts::TAU - d)
}

#[test]
fn the_ur_closed_form_finds_every_branch() {
    let ur = by_name("ur5e").unwrap();
    let closed = ur.ur.unwrap();
    let mut total = 0;
    for q in samples(&ur, 6) {
        let x = ur.forward(&q);
        let sols = closed.inverse(&x, q[5]).unwrap();
        total += sols.len();
        // Every solution reaches the pose, and the configuration it came from is among them
        // (joints compared modulo 2π).
        for s in sols.as_slice() {
            let (d, r) = distance(&ur.forward(s), &x);
            assert!(d < 1e-9 && r < 1e-9, "{q:?} → {s:?}: {d:e} m");
        }
        let found = sols
            .as_slice()
            .iter()
            .any(|s| s.iter().zip(&q).all(|(a, b)| wrapped(a - b) < 1e-7));
        assert!(found, "{q:?} not among {:?}", sols.as_slice());
        // On the branch of a configuration 0.01 rad away: that configuration's solution
        // (unless the offset crosses a branch boundary: sin θ3 or sin θ5 near 0, or the two
        // shoulder branches within 0.05 rad of each other near the shoulder singularity).
        let shoulders_apart = sols
            .as_slice()
            .iter()
            .all(|s| (s[0] - q[0]).abs() < 1e-7 || wrapped(s[0] - q[0]) > 0.05);
        if q[2].sin().abs() > 0.05 && q[4].sin().abs() > 0.05 && shoulders_apart {
            let like = q.map(|v| v + 0.01);
            let s = closed.inverse_on_branch(&x, &like).unwrap().unwrap();
            let off = s
                .iter()
                .zip(&q)
                .map(|(a, b)| wrapped(a - b))
                .fold(0.0, f64::max);
            assert!(off < 1e-7, "{q:?}: branch solution {s:?}");
        }
    }
    // Up to 8 solutions a pose; here 7.1 on average (the other shoulder's branches reach
    // less far than the one the configuration came from).
    assert!(total as f64 / 1000.0 > 6.5, "{total}");
    // Out of reach: an error, not a panic.
    let far = nalgebra::Isometry3::translation(3.0, 0.0, 0.5);
    assert!(closed.inverse(&far, 0.0).is_err());
}

#[test]
fn the_irb120_closed_form_is_its_urdf_chain() {
    let abb = by_name("irb120").unwrap();
    let opw = abb.opw.unwrap();
    for q in samples(&abb, 2) {
        let (d, r) = distance(&abb.forward(&q), &opw.forward(&q));
        assert!(d < 1e-9 && r < 1e-9, "{q:?}: {d:e} m, {r:e} rad");
    }
    // Zero: upper arm vertical, forearm horizontal, flange facing forward at
    // x = 0.302 + 0.072, z = 0.29 + 0.27 + 0.07.
    let x = abb.forward(&[0.0; 6]);
    assert!((x.translation.vector - nalgebra::Vector3::new(0.374, 0.0, 0.63)).norm() < 1e-12);
}

/// OPW parameters found from the chain alone: on the IRB 120's URDF and both KUKA chains (the
/// detected closed form equals each chain on 1,000 postures, checked inside `detect`, and agrees
/// with the hand-written parameters' forward kinematics); not on the UR5e (offset wrist) nor on
/// an IRB 120 whose wrist axes miss each other by 1 mm.
#[test]
fn opw_parameters_are_detected_from_a_chain_and_refused_where_they_do_not_apply() {
    use outerloop::kinematics::opw::detect;
    for name in ["irb120", "kr6-2", "kr6-r900-sixx"] {
        let r = by_name(name).unwrap();
        let found = detect(&r.chain).unwrap_or_else(|| panic!("{name}: not detected"));
        let given = r.opw.unwrap();
        for q in samples(&r, 3) {
            let (d, a) = distance(&found.forward(&q), &given.forward(&q));
            assert!(d < 1e-9 && a < 1e-9, "{name} {q:?}: {d:e} m, {a:e} rad");
        }
        eprintln!("{name}: {found:?}");
    }
    assert!(detect(&by_name("ur5e").unwrap().chain).is_none());
    let text = shipped_urdf("irb120").unwrap();
    let robot = from_urdf(text, "irb120.urdf", "base_link", "tool0").unwrap();
    assert!(robot.opw.is_some(), "{}", robot.description);
    assert!(robot.description.contains("OPW closed form"));
    // Joint 5 moved 1 mm up (off axis 4, which runs along x): no spherical wrist, DLS.
    let bent = bend_joint(text, "joint_5", 2, 0.001);
    let robot = from_urdf(&bent, "bent.urdf", "base_link", "tool0").unwrap();
    assert!(robot.opw.is_none(), "{}", robot.description);
    assert!(robot.description.contains("damped least squares"));
    // The UR5e's URDF: the UR closed form, its parameters UR's published DH table.
    let ur = from_urdf(shipped_urdf("ur5e").unwrap(), "ur5e.urdf", "base", "tool0").unwrap();
    let p = ur.ur.unwrap_or_else(|| panic!("{}", ur.description));
    let dh = [p.d1, p.a2, p.a3, p.d4, p.d5, p.d6];
    let published = [0.1625, -0.425, -0.3922, 0.1333, 0.0997, 0.0996];
    for (a, b) in dh.iter().zip(published) {
        assert!((a - b).abs() < 1e-9, "{dh:?}");
    }
    // Along wrist 1's own axis a bend is a longer d4 (still a UR arm, detected); across it, a
    // link offset UR's geometry does not have.
    let longer = bend_joint(shipped_urdf("ur5e").unwrap(), "wrist_2_joint", 2, 0.001);
    let r = from_urdf(&longer, "longer.urdf", "base", "tool0").unwrap();
    assert!(
        (r.ur.unwrap().d4 - (0.1333 + 0.001)).abs() < 1e-9,
        "{}",
        r.description
    );
    let bent = bend_joint(shipped_urdf("ur5e").unwrap(), "wrist_2_joint", 0, 0.001);
    let r = from_urdf(&bent, "bent.urdf", "base", "tool0").unwrap();
    assert!(r.ur.is_none() && r.opw.is_none(), "{}", r.description);
}

/// `text` with the origin of joint `name` moved by `d` along coordinate `axis` (0 x, 2 z).
fn bend_joint(text: &str, name: &str, axis: usize, d: f64) -> String {
    let start = text.find(&format!("<joint name=\"{name}\"")).unwrap();
    let at = start + text[start..].find("xyz=\"").unwrap() + 5;
    let end = at + text[at..].find('"').unwrap();
    let mut v: Vec<f64> = text[at..end]
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    v[axis] += d;
    format!("{}{} {} {}{}", &text[..at], v[0], v[1], v[2], &text[end..])
}

#[test]
fn inverse_kinematics_round_trips_on_every_shipped_arm() {
    for name in [
        "kr6-2",
        "kr6-r900-sixx",
        "irb120",
        "ur5e",
        "irb2400",
        "m10ia",
        "ur10e",
    ] {
        let r = by_name(name).unwrap();
        let mut worst: f64 = 0.0;
        for (i, q) in samples(&r, 3).into_iter().enumerate() {
            // Away from the wrist singularity, from a start 0.05 rad off.
            let (_, jac) = r.jacobian(&q);
            if jac.singular_values().min() < 0.02 {
                continue;
            }
            let x = r.forward(&q);
            let near = q.map(|v| v + if i % 2 == 0 { 0.05 } else { -0.05 });
            let s = r
                .ik_nearest(&x, &near)
                .unwrap_or_else(|e| panic!("{name} {q:?}: {e}"));
            let (d, rot) = distance(&r.forward(&s), &x);
            assert!(d < 1e-9 && rot < 1e-9, "{name} {q:?}: {d:e} m");
            worst = worst.max(
                s.iter()
                    .zip(&q)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max),
            );
            let track = r.ik_track(&x, &near).unwrap();
            assert!(distance(&r.forward(&track), &x).0 < 1e-9);
        }
        assert!(worst < 1e-6, "{name}: another branch, {worst} rad off");
        // Every solution of ik_all reaches the pose.
        let q = samples(&r, 4)[0];
        let x = r.forward(&q);
        let all = r.ik_all(&x).unwrap();
        assert!(!all.is_empty());
        for s in all.as_slice() {
            assert!(distance(&r.forward(s), &x).0 < 1e-9, "{name}: {s:?}");
        }
    }
}

#[test]
fn bad_urdf_files_are_refused_by_name() {
    let ur = shipped_urdf("ur5e").unwrap();
    let cases: Vec<(String, &str, &str, &str)> = vec![
        ("<robot".into(), "base", "tool0", "not a URDF"),
        (ur.into(), "base", "hand", "no link \"hand\""),
        (ur.into(), "tool0", "base", "does not descend"),
        (ur.into(), "base", "wrist_2_link", "has 5 moving joints"),
        (
            ur.replacen("type=\"revolute\"", "type=\"prismatic\"", 1),
            "base",
            "tool0",
            "\"shoulder_pan_joint\" is Prismatic",
        ),
        (
            ur.replacen("velocity=\"3.141592653589793\"", "velocity=\"0\"", 1),
            "base",
            "tool0",
            "limit velocity = 0",
        ),
        (
            ur.replacen("lower=\"-6.283185307179586\"", "lower=\"7\"", 1),
            "base",
            "tool0",
            "need lower < upper",
        ),
        (
            ur.replacen("<axis xyz=\"0 0 1\"/>", "<axis xyz=\"0 0 0\"/>", 1),
            "base",
            "tool0",
            "is not a direction",
        ),
        // Issue 32: nesting, trees, origins; issue 28: mimic joints, revolute without a limit.
        (
            format!("{}{ur}", "<a>".repeat(100_000)),
            "base",
            "tool0",
            "nested deeper than 64",
        ),
        (
            ur.replacen(
                "</robot>",
                "<link name=\"x\"/><joint name=\"j2\" type=\"fixed\"><parent link=\"base\"/><child link=\"shoulder_link\"/></joint></robot>",
                1,
            ),
            "base",
            "tool0",
            "\"shoulder_link\" has 2 parent joints",
        ),
        (
            ur.replacen(
                "</robot>",
                "<link name=\"p\"/><link name=\"q\"/><joint name=\"pq\" type=\"fixed\"><parent link=\"p\"/><child link=\"q\"/></joint><joint name=\"qp\" type=\"fixed\"><parent link=\"q\"/><child link=\"p\"/></joint></robot>",
                1,
            ),
            "base",
            "tool0",
            "form a loop",
        ),
        (
            ur.replacen("<origin xyz=\"0 0 0.1625\"", "<origin xyz=\"0 0 1e308\"", 1),
            "base",
            "tool0",
            "beyond ±1000 m",
        ),
        (
            ur.replacen(
                "<child link=\"forearm_link\"/>",
                "<child link=\"forearm_link\"/><mimic joint=\"shoulder_lift_joint\"/>",
                1,
            ),
            "base",
            "tool0",
            "\"elbow_joint\" is a <mimic> of \"shoulder_lift_joint\"",
        ),
        (
            ur.replacen(
                "<limit lower=\"-6.283185307179586\" upper=\"6.283185307179586\" effort=\"150\" velocity=\"3.141592653589793\"/>",
                "",
                1,
            ),
            "base",
            "tool0",
            "revolute with no <limit> element",
        ),
    ];
    for (text, base, tip, why) in cases {
        let e = from_urdf(&text, "x.urdf", base, tip).unwrap_err();
        assert!(e.starts_with("x.urdf: ") && e.contains(why), "{why}: {e}");
    }
    let e = by_name("ur3").unwrap_err();
    assert!(e.contains("ur5e") && e.contains("kr6-2"), "{e}");
}

#[test]
fn a_scenario_takes_any_arm_from_a_urdf_file() {
    let dir = std::env::temp_dir().join(format!("outerloop-urdf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("arm.urdf"),
        outerloop_sim::robots::shipped_urdf("ur5e").unwrap(),
    )
    .unwrap();
    let cell = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../experiments/fig5_cable_ur5e.toml"
    ))
    .unwrap();
    let file = dir.join("cell.toml");
    let file = file.to_str().unwrap();
    // The UR5e's own file as "any other arm": its UR parameters are detected.
    let text = cell.replace(
        "robot = \"ur5e\"",
        "[robot_urdf]\nfile = \"arm.urdf\"\nbase = \"base\"\ntip = \"tool0\"\n",
    );
    // The table must come after the top-level keys: move it before [plant].
    let text = {
        let (head, rest) = text.split_once("[robot_urdf]").unwrap();
        let (table, tail) = rest.split_once("\n\n").unwrap();
        format!("{head}{tail}").replacen("[plant]", &format!("[robot_urdf]{table}\n\n[plant]"), 1)
    };
    let s = outerloop_sim::scenario::Scenario::parse(&text, file).unwrap();
    let b = s.build(file).unwrap();
    let by_name = outerloop_sim::scenario::Scenario::parse(&cell, file)
        .unwrap()
        .build(file)
        .unwrap();
    let (d, g) = (b.sim.robot.ur.unwrap(), by_name.sim.robot.ur.unwrap());
    for (x, y) in [
        (d.d1, g.d1),
        (d.a2, g.a2),
        (d.a3, g.a3),
        (d.d4, g.d4),
        (d.d5, g.d5),
        (d.d6, g.d6),
    ] {
        assert!((x - y).abs() < 1e-9, "{d:?} vs {g:?}");
    }
    // The start: by name from the model's declared home (KUKA's, as the experiments were
    // found), from the file from the arm's zero posture (issue 28: the KUKA home is no home of
    // other arms); both reach the reference's start pose, within limits with 5° to spare.
    let x0 = b.sim.robot.forward(&by_name.sim.q0);
    for q in [&b.sim.q0, &by_name.sim.q0] {
        let (dp, dr) = distance(&b.sim.robot.forward(q), &x0);
        assert!(dp < 1e-9 && dr < 1e-9, "{q:?}");
        assert!(b.sim.robot.limit_margin(q) >= 5f64.to_radians(), "{q:?}");
    }
    assert!(by_name.sim.robot.home.is_some() && b.sim.robot.home.is_none());
    // Both, or a missing file: refused by field.
    let both = text.replacen("[robot_urdf]", "robot = \"irb120\"\n[robot_urdf]", 1);
    let e = outerloop_sim::scenario::Scenario::parse(&both, file)
        .unwrap()
        .build(file)
        .unwrap_err()
        .to_string();
    assert!(e.contains("robot_urdf") && e.contains("not both"), "{e}");
    let missing = text.replace("arm.urdf", "nosuch.urdf");
    let e = outerloop_sim::scenario::Scenario::parse(&missing, file)
        .unwrap()
        .build(file)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("robot_urdf.file") && e.contains("nosuch.urdf"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_ur5e_names_its_singularities_and_only_there() {
    use outerloop::error::{Error, SingularityKind};
    use outerloop::kinematics::robot::SingularityThresholds;
    let ur = by_name("ur5e").unwrap();
    let th = SingularityThresholds::default();
    let kind = |q: [f64; 6]| match ur.check_singularity(&q, &th) {
        Ok(()) => None,
        Err(Error::Singular { kind, .. }) => Some(kind),
        Err(e) => panic!("{e}"),
    };
    // A regular pose, then the wrist (θ5 = 0) and the stretched elbow (θ3 = 0).
    let regular = [0.3, -1.2, 1.4, -1.5, 1.2, 0.4];
    assert_eq!(kind(regular), None);
    assert_eq!(
        kind([0.3, -1.2, 1.4, -1.5, 0.0, 0.4]),
        Some(SingularityKind::Wrist)
    );
    assert_eq!(
        kind([0.3, -1.2, 0.0, -1.5, 1.2, 0.4]),
        Some(SingularityKind::Elbow)
    );
    // The shoulder: with the elbow folded (θ3 = 2.5) a sweep of θ2 brings the wrist-2 origin
    // over axis 1; there the measure is near zero and the Jacobian is near singular too.
    let closed = ur.ur.unwrap();
    let at = |t2: f64| [0.3, t2, 2.5, 0.2, 1.2, 0.4];
    let (t2, rho) = (0..20_000)
        .map(|i| -std::f64::consts::PI + i as f64 * std::f64::consts::TAU / 20_000.0)
        .map(|t2| (t2, closed.singularity_measures(&at(t2)).2))
        .fold((0.0, f64::INFINITY), |b, x| if x.1 < b.1 { x } else { b });
    assert!(rho < 1e-3, "{rho} m at θ2 = {t2}");
    assert_eq!(kind(at(t2)), Some(SingularityKind::Shoulder));
    // Closed-form measures and the Jacobian agree: near each named singularity the smallest
    // singular value is small, at the regular pose it is not.
    let sigma = |q: [f64; 6]| ur.jacobian(&q).1.singular_values().min();
    assert!(sigma(regular) > 0.05);
    assert!(sigma([0.3, -1.2, 1.4, -1.5, 1e-4, 0.4]) < 1e-3);
    assert!(sigma([0.3, -1.2, 1e-4, -1.5, 1.2, 0.4]) < 1e-3);
    assert!(sigma(at(t2)) < 5e-3, "{}", sigma(at(t2)));
}

/// Issue 28, item 2: the numeric fallback against a closed form as truth. The shipped UR5e with
/// its closed form removed (damped least squares only), on 60 seeded reachable poses: every
/// pose is solved (`ik_all` finds at least one solution, each FK-exact), and the exhaustive
/// nearest to a hint 5°, 20° or 45° off the pose's joints is the closed form's nearest (the
/// same joints to 1e-6 rad, or as near the hint to 1e-9). DLS from the hint alone was wrong
/// in 5 / 14 / 34 % of such cases on a UR10e.
#[test]
fn the_numeric_fallback_solves_and_finds_the_true_nearest() {
    let exact = outerloop_sim::robots::by_name("ur5e").unwrap();
    assert!(exact.ur.is_some(), "the shipped UR5e has its closed form");
    let mut dls = exact.clone();
    dls.ur = None;
    dls.opw = None;
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut unit = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let (mut poses, mut wrong, mut cases) = (0, [0usize; 3], 0);
    while poses < 60 {
        // Joints within ±150° (A3 within ±150° too), away from the wrist singularity.
        let q: [f64; 6] = std::array::from_fn(|_| (unit() * 300.0 - 150.0).to_radians());
        if q[4].sin().abs() < 0.2 || q[2].sin().abs() < 0.2 {
            continue;
        }
        let pose = exact.forward(&q);
        poses += 1;
        let all = dls.ik_all(&pose).expect("a reachable pose is solved");
        assert!(!all.is_empty());
        for s in all.as_slice() {
            let x = dls.forward(s);
            assert!((x.translation.vector - pose.translation.vector).norm() < 1e-8);
            assert!(x.rotation.angle_to(&pose.rotation) < 1e-8);
        }
        for (i, off_deg) in [5.0f64, 20.0, 45.0].into_iter().enumerate() {
            let dir: [f64; 6] = std::array::from_fn(|_| unit() - 0.5);
            let n = dir.iter().map(|v| v * v).sum::<f64>().sqrt();
            let hint: [f64; 6] = std::array::from_fn(|j| q[j] + off_deg.to_radians() * dir[j] / n);
            let (Ok(truth), Ok(found)) = (
                exact.ik_nearest(&pose, &hint),
                dls.ik_nearest_exhaustive(&pose, &hint),
            ) else {
                continue;
            };
            cases += 1;
            let d = |a: &[f64; 6]| {
                a.iter()
                    .zip(&hint)
                    .map(|(x, y)| (x - y).powi(2))
                    .sum::<f64>()
            };
            let same = truth.iter().zip(&found).all(|(a, b)| (a - b).abs() < 1e-6)
                || (d(&truth) - d(&found)).abs() < 1e-9;
            if !same {
                wrong[i] += 1;
            }
        }
    }
    assert!(cases >= 150, "{cases}");
    assert_eq!(
        wrong,
        [0, 0, 0],
        "wrong nearest at 5°, 20°, 45° off ({cases} cases)"
    );
}

/// `urdf` with a `world` link before `base` (a fixed joint `base_origin`) and a `tcp` link
/// after `tip` (a fixed joint `tcp_origin`), each `xyz`/`rpy` as given.
fn framed(urdf: &str, base: &str, tip: &str, base_origin: &str, tcp_origin: &str) -> String {
    let extra = format!(
        r#"  <link name="world"/>
  <link name="tcp"/>
  <joint name="world-base" type="fixed">
    <parent link="world"/><child link="{base}"/>
    <origin {base_origin}/>
  </joint>
  <joint name="tip-tcp" type="fixed">
    <parent link="{tip}"/><child link="tcp"/>
    <origin {tcp_origin}/>
  </joint>
</robot>"#
    );
    urdf.replacen("</robot>", &extra, 1)
}

/// Issue 28, item 1: closed forms found behind constant frames. The shipped IRB 120 (OPW) and
/// UR5e (UR), each mounted on a base turned 30° and offset, on a wall (turned 90° about x), and
/// with a tool frame offset sideways and tilted, or written with rounded constants like a
/// ROS-Industrial GP7 (`rpy="3.1415926 -1.570796 0"`): every variant gets its closed form
/// (not damped least squares), and every closed-form solution of 50 seeded postures is exact
/// through the frames. A chain that is no closed-form arm (a wrist axis tilted by 5°) still
/// gets none.
#[test]
fn closed_forms_are_found_behind_fixed_base_and_tool_frames() {
    let bases = [
        r#"xyz="0 0 0" rpy="0 0 0""#,
        r#"xyz="0.3 -0.2 0.1" rpy="0 0 0.5235987755982988""#,
        r#"xyz="0 1.2 0.8" rpy="1.5707963267948966 0 0""#,
        r#"xyz="0.1 0.2 0.3" rpy="0.2 -0.3 1.1""#,
    ];
    let tools = [
        r#"xyz="0 0 0" rpy="0 0 0""#,
        r#"xyz="0.02 0.01 0.1" rpy="0.1 -0.2 0.3""#,
        r#"xyz="0 0 0.05" rpy="3.1415926 -1.570796 0""#,
    ];
    for name in ["irb120", "ur5e", "irb2400", "m10ia", "ur10e"] {
        let text = shipped_urdf(name).unwrap();
        let (base, tip) = if name.starts_with("ur") {
            ("base", "tool0")
        } else {
            ("base_link", "tool0")
        };
        for (bi, b) in bases.iter().enumerate() {
            for (ti, t) in tools.iter().enumerate() {
                let urdf = framed(text, base, tip, b, t);
                let r = from_urdf(&urdf, "framed.urdf", "world", "tcp").unwrap();
                assert!(
                    r.opw.is_some() || r.ur.is_some(),
                    "{name}, base {bi}, tool {ti}: {}",
                    r.description
                );
                assert_eq!(
                    r.frames.is_identity(),
                    bi == 0 && ti == 0,
                    "{name} {bi} {ti}"
                );
                let mut rng = SimRng::new(7, 1);
                for _ in 0..50 {
                    let q: [f64; 6] = std::array::from_fn(|j| {
                        let l = r.limits[j];
                        rng.uniform(l.min.max(-2.6), l.max.min(2.6))
                    });
                    let x = r.forward(&q);
                    let sols = r.ik_all(&x).unwrap();
                    assert!(!sols.is_empty());
                    for s in sols.as_slice() {
                        let (dp, dr) = distance(&r.forward(s), &x);
                        assert!(dp < 1e-9 && dr < 1e-9, "{name} {bi} {ti}: {dp} m {dr} rad");
                    }
                    let near = r.ik_nearest(&x, &q).unwrap();
                    let (dp, _) = distance(&r.forward(&near), &x);
                    assert!(dp < 1e-9);
                }
            }
        }
    }
    // Not a closed-form arm: A5's axis tilted by 5° (about x) — no closed form, numerics.
    let text = shipped_urdf("irb120").unwrap();
    let i = text.find("name=\"joint_5\"").unwrap();
    let j = i + text[i..].find("<axis").unwrap();
    let k = j + text[j..].find("/>").unwrap();
    let tilted = format!(
        "{}<axis xyz=\"0 {} {}\"{}",
        &text[..j],
        5f64.to_radians().cos(),
        5f64.to_radians().sin(),
        &text[k..]
    );
    let r = from_urdf(&tilted, "tilted.urdf", "base_link", "tool0").unwrap();
    assert!(r.opw.is_none() && r.ur.is_none(), "{}", r.description);
}

/// Issue 28, item 3: a base frame that is a sibling of the arm's root (ROS-Industrial's `base`
/// beside `base_link`, KUKA's $ROBROOT) is reached through the common ancestor: the chain from
/// it is the chain from `base_link` seen from it. A continuous joint without `<limit>` is
/// accepted for kinematics (no speed is needed) and a run on it is refused naming the joint.
#[test]
fn sibling_base_frames_and_continuous_joints_without_limits() {
    let text = shipped_urdf("irb120").unwrap();
    let sibling = text.replacen(
        "</robot>",
        r#"  <link name="base"/>
  <joint name="base_link-base" type="fixed">
    <parent link="base_link"/><child link="base"/>
    <origin xyz="0.1 -0.05 0.2" rpy="0 0 1.5707963267948966"/>
  </joint>
</robot>"#,
        1,
    );
    let root = from_urdf(&sibling, "s.urdf", "base_link", "tool0").unwrap();
    let from_base = from_urdf(&sibling, "s.urdf", "base", "tool0").unwrap();
    let base_in_root = Isometry3::from_parts(
        nalgebra::Translation3::new(0.1, -0.05, 0.2),
        nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, FRAC_PI_2),
    );
    let q = [0.3, -0.4, 0.5, 0.6, -0.7, 0.8];
    let (dp, dr) = distance(
        &from_base.forward(&q),
        &(base_in_root.inverse() * root.forward(&q)),
    );
    assert!(dp < 1e-12 && dr < 1e-12, "{dp} {dr}");
    // Behind its base frame the closed form is still found.
    assert!(from_base.opw.is_some(), "{}", from_base.description);
    // A base hanging from a moving joint (a turntable beside the arm) is refused by name.
    let turntable = sibling.replacen(
        "</robot>",
        r#"  <link name="turntable"/>
  <link name="fixture"/>
  <joint name="table" type="revolute">
    <parent link="base_link"/><child link="turntable"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/>
  </joint>
  <joint name="table-fixture" type="fixed">
    <parent link="turntable"/><child link="fixture"/>
  </joint>
</robot>"#,
        1,
    );
    let e = from_urdf(&turntable, "t.urdf", "fixture", "tool0").unwrap_err();
    assert!(e.contains("by the moving joint \"table\""), "{e}");

    // Continuous A6 without <limit>.
    let ur = shipped_urdf("ur5e").unwrap();
    let i = ur.find("name=\"wrist_3_joint\" type=\"revolute\"").unwrap();
    let lim = i + ur[i..].find("<limit").unwrap();
    let end = lim + ur[lim..].find("/>").unwrap() + 2;
    let cont = format!(
        "{}{}",
        &ur[..lim].replacen(
            "name=\"wrist_3_joint\" type=\"revolute\"",
            "name=\"wrist_3_joint\" type=\"continuous\"",
            1
        ),
        &ur[end..]
    );
    let r = from_urdf(&cont, "c.urdf", "base", "tool0").unwrap();
    assert!(r.max_speed[5].is_nan() && r.max_speed[0] > 0.0);
    assert!(r.ik_all(&r.forward(&q)).is_ok());
}

/// Issue 28, item 4: a default start never lies within 5° of a joint limit: the IRB 120's Fig. 5
/// start has A1 = −30°; with A1's range narrowed to ±31° every solution of the start pose is
/// within 1° of a limit, and the scenario is refused naming `start_joints_deg`; with ±40° the
/// same start is taken.
#[test]
fn a_default_start_keeps_its_distance_from_the_joint_limits() {
    let dir = std::env::temp_dir().join(format!("outerloop-start-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cell = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../experiments/fig5_cable_irb120.toml"
    ))
    .unwrap();
    let urdf = shipped_urdf("irb120").unwrap();
    let text = {
        let t = cell.replace("robot = \"irb120\"\n", "");
        t.replacen(
            "[plant]",
            "[robot_urdf]\nfile = \"arm.urdf\"\nbase = \"base_link\"\ntip = \"tool0\"\n\n[plant]",
            1,
        )
    };
    let file = dir.join("cell.toml");
    let file = file.to_str().unwrap();
    for (deg, ok) in [(31.0f64, false), (40.0, true)] {
        let lim = deg.to_radians();
        let narrowed = urdf.replacen(
            "lower=\"-2.8797932657906435\" upper=\"2.8797932657906435\"",
            &format!("lower=\"{}\" upper=\"{lim}\"", -lim),
            1,
        );
        assert_ne!(narrowed, urdf);
        std::fs::write(dir.join("arm.urdf"), narrowed).unwrap();
        let r = outerloop_sim::scenario::Scenario::parse(&text, file)
            .unwrap()
            .build(file);
        match (ok, r) {
            (true, Ok(b)) => {
                assert!(
                    (b.sim.q0[0].to_degrees() + 30.0).abs() < 1e-6,
                    "{:?}",
                    b.sim.q0
                )
            }
            (false, Err(e)) => {
                let e = e.to_string();
                assert!(
                    e.contains("start_joints_deg") && e.contains("within 5°"),
                    "{e}"
                );
            }
            (ok, r) => panic!("±{deg}°: expected ok = {ok}, got {:?}", r.map(|b| b.sim.q0)),
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 28, item 6: the arms shipped from public descriptions (ROS-Industrial's IRB 2400 and
/// M-10iA, UR's UR10e) against an independent chain product of their published numbers (the
/// xacro's joint origins, UR's DH table), and their closed forms found from the chain.
#[test]
fn the_arms_from_public_descriptions_match_their_published_numbers() {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    let rot = |axis: [f64; 3], q: f64| {
        UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(Vector3::new(axis[0], axis[1], axis[2])),
            q,
        )
    };
    // (origin xyz, axis) per joint, then the tool's rpy: as the xacro writes them (the
    // IRB 2400's tool0 pitch is its 1.57079632679, 4.9e-12 rad short of a quarter turn).
    let irb2400: [([f64; 3], [f64; 3]); 6] = [
        ([0.0, 0.0, 0.0], [0.0, 0.0, 1.0]),
        ([0.1, 0.0, 0.615], [0.0, 1.0, 0.0]),
        ([0.0, 0.0, 0.705], [0.0, 1.0, 0.0]),
        ([0.258, 0.0, 0.135], [1.0, 0.0, 0.0]),
        ([0.497, 0.0, 0.0], [0.0, 1.0, 0.0]),
        ([0.085, 0.0, 0.0], [1.0, 0.0, 0.0]),
    ];
    let m10ia: [([f64; 3], [f64; 3]); 6] = [
        ([0.0, 0.0, 0.45], [0.0, 0.0, 1.0]),
        ([0.15, 0.0, 0.0], [0.0, 1.0, 0.0]),
        ([0.0, 0.0, 0.6], [0.0, -1.0, 0.0]),
        ([0.0, 0.0, 0.2], [-1.0, 0.0, 0.0]),
        ([0.64, 0.0, 0.0], [0.0, -1.0, 0.0]),
        ([0.1, 0.0, 0.0], [-1.0, 0.0, 0.0]),
    ];
    let chain = |j: &[([f64; 3], [f64; 3]); 6], tool: UnitQuaternion<f64>, q: &[f64; 6]| {
        let mut x = Isometry3::identity();
        for (k, (o, a)) in j.iter().enumerate() {
            x *= Isometry3::from_parts(Translation3::new(o[0], o[1], o[2]), rot(*a, q[k]));
        }
        x * Isometry3::from_parts(Translation3::identity(), tool)
    };
    // UR's standard DH for the UR10e.
    let dh = |q: &[f64; 6]| {
        let d = [0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655];
        let a = [0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0];
        let alpha = [
            std::f64::consts::FRAC_PI_2,
            0.0,
            0.0,
            std::f64::consts::FRAC_PI_2,
            -std::f64::consts::FRAC_PI_2,
            0.0,
        ];
        let mut x = Isometry3::identity();
        for k in 0..6 {
            x =
                x * Isometry3::from_parts(
                    Translation3::new(0.0, 0.0, d[k]),
                    rot([0.0, 0.0, 1.0], q[k]),
                ) * Isometry3::from_parts(
                    Translation3::new(a[k], 0.0, 0.0),
                    rot([1.0, 0.0, 0.0], alpha[k]),
                );
        }
        x
    };
    let pi = std::f64::consts::PI;
    for name in ["irb2400", "m10ia", "ur10e"] {
        let r = by_name(name).unwrap();
        assert!(
            r.opw.is_some() || r.ur.is_some(),
            "{name}: {}",
            r.description
        );
        for q in samples(&r, 5) {
            let want = match name {
                "irb2400" => chain(
                    &irb2400,
                    UnitQuaternion::from_euler_angles(0.0, "1.57079632679".parse().unwrap(), 0.0),
                    &q,
                ),
                "m10ia" => chain(
                    &m10ia,
                    UnitQuaternion::from_euler_angles(pi, -pi / 2.0, 0.0),
                    &q,
                ),
                _ => dh(&q),
            };
            let got = r.forward(&q);
            // UR's DH flange frame is the URDF's `tool0` turned; compare positions for the UR,
            // whole poses for the others.
            let (d, rotation) = distance(&got, &want);
            assert!(d < 1e-12, "{name} {q:?}: {d:e} m");
            if name != "ur10e" {
                assert!(rotation < 1e-12, "{name} {q:?}: {rotation:e} rad");
            }
        }
    }
}

/// The KUKA KR 120 R2500 pro as its ROS-Industrial support package describes it
/// (kuka_kr120_support/urdf/kr120r2500pro_macro.xacro expanded by hand, links without meshes):
/// axes 1, 4 and 6 negated, a 41 mm drop to the wrist, `flange` along x and `tool0` turned a
/// quarter turn about y, `base` a sibling frame of `base_link`.
const KR120: &str = r#"<?xml version="1.0"?>
<robot name="kr120r2500pro">
  <link name="base_link"/><link name="link_1"/><link name="link_2"/><link name="link_3"/>
  <link name="link_4"/><link name="link_5"/><link name="link_6"/><link name="flange"/>
  <link name="base"/><link name="tool0"/>
  <joint name="joint_a1" type="revolute">
    <origin xyz="0 0 0.675" rpy="0 0 0"/><parent link="base_link"/><child link="link_1"/>
    <axis xyz="0 0 -1"/><limit effort="0" lower="-3.2288591161895095" upper="3.2288591161895095" velocity="2.722713633111154"/>
  </joint>
  <joint name="joint_a2" type="revolute">
    <origin xyz="0.35 0 0" rpy="0 0 0"/><parent link="link_1"/><child link="link_2"/>
    <axis xyz="0 1 0"/><limit effort="0" lower="-2.705260340591211" upper="0.6108652381980153" velocity="2.722713633111154"/>
  </joint>
  <joint name="joint_a3" type="revolute">
    <origin xyz="1.150 0 0" rpy="0 0 0"/><parent link="link_2"/><child link="link_3"/>
    <axis xyz="0 1 0"/><limit effort="0" lower="-2.2689280275926285" upper="2.6878070480712677" velocity="2.722713633111154"/>
  </joint>
  <joint name="joint_a4" type="revolute">
    <origin xyz="1.0 0 -0.041" rpy="0 0 0"/><parent link="link_3"/><child link="link_4"/>
    <axis xyz="-1 0 0"/><limit effort="0" lower="-6.1086523819801535" upper="6.1086523819801535" velocity="5.759586531581287"/>
  </joint>
  <joint name="joint_a5" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/><parent link="link_4"/><child link="link_5"/>
    <axis xyz="0 1 0"/><limit effort="0" lower="-2.2689280275926285" upper="2.2689280275926285" velocity="5.759586531581287"/>
  </joint>
  <joint name="joint_a6" type="revolute">
    <origin xyz="0 0 0" rpy="0 0 0"/><parent link="link_5"/><child link="link_6"/>
    <axis xyz="-1 0 0"/><limit effort="0" lower="-6.1086523819801535" upper="6.1086523819801535" velocity="10.733774899765127"/>
  </joint>
  <joint name="joint_a6-flange" type="fixed">
    <parent link="link_6"/><child link="flange"/><origin xyz="0.215 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="base_link-base" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/><parent link="base_link"/><child link="base"/>
  </joint>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/><child link="tool0"/><origin xyz="0 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>
</robot>
"#;

/// Issue 28, item 1: the KR 120's first stage has many exact arm fits (mirrored signs and
/// offsets that put the wrist centre in the same places); the one with the lowest residual
/// (by 1e-16) has no matching wrist. Every exact arm fit is a candidate now: the closed form
/// is found from `base_link` and `base`, to `tool0` (as the arm itself) and `flange` (behind a
/// tool frame), and is exact on 50 postures.
#[test]
fn the_kr120_gets_its_closed_form_from_every_frame() {
    for (base, tip) in [
        ("base_link", "tool0"),
        ("base_link", "flange"),
        ("base", "tool0"),
        ("base", "flange"),
    ] {
        let r = from_urdf(KR120, "kr120.urdf", base, tip).unwrap();
        assert!(r.opw.is_some(), "{base} -> {tip}: {}", r.description);
        // To `tool0` the chain is the OPW arm itself (z out of the flange): found without
        // factoring frames out, which is where the mirrored fit used to stop it.
        assert_eq!(r.frames.is_identity(), tip == "tool0", "{base} -> {tip}");
        let mut rng = SimRng::new(3, 1);
        for _ in 0..50 {
            let q: [f64; 6] = std::array::from_fn(|j| {
                let l = r.limits[j];
                rng.uniform(l.min.max(-2.6), l.max.min(2.6))
            });
            let x = r.forward(&q);
            let sols = r.ik_all(&x).unwrap();
            assert!(!sols.is_empty());
            for s in sols.as_slice() {
                let (dp, dr) = distance(&r.forward(s), &x);
                assert!(dp < 1e-9 && dr < 1e-9, "{base} -> {tip}: {dp} m {dr} rad");
            }
        }
    }
}
