//! The inner loop's claims (eq. 15): the identified feedforward turns the lagging KR 6 / KRC1
//! position loop into a nearly ideal robot on a path it was not identified on, and its force
//! term compensates the deflection under contact.

use outerloop::feedforward::JointFeedforward;
use outerloop::kinematics::{DOF, Joints, models::kr6_2};
use outerloop_sim::inner::{IdentifySettings, InnerLoopParams, identify_plant, track};
use outerloop_sim::plant::PlantConfig;

const Q0: Joints = [0.0, -1.2, 1.6, 0.0, 0.9, 0.0];

/// A fast programmed path not used for identification: point-to-point moves with quintic
/// profiles through fixed waypoints, each at 60 % of the joint's speed limit and within its
/// acceleration limit.
fn ptp_path(cfg: &PlantConfig) -> impl Fn(f64) -> Joints {
    let offsets: [[f64; DOF]; 5] = [
        [0.0; DOF],
        [0.6, 0.3, -0.4, 0.8, -0.5, 1.0],
        [-0.4, -0.2, 0.3, -0.6, 0.4, -0.8],
        [0.3, 0.4, 0.2, 0.5, 0.3, 0.6],
        [0.0; DOF],
    ];
    let mut segments = Vec::new();
    for w in offsets.windows(2) {
        // Quintic: peak speed 1.875·Δ/T, peak acceleration 5.77·Δ/T².
        let t = (0..DOF)
            .map(|j| {
                let d = (w[1][j] - w[0][j]).abs();
                (1.875 * d / (0.6 * cfg.max_speed[j]))
                    .max((5.77 * d / (0.6 * cfg.max_accel[j])).sqrt())
            })
            .fold(0.3, f64::max);
        segments.push((w[0], w[1], t));
    }
    move |t: f64| {
        let mut t = t - 0.5;
        let mut q = Q0;
        for &(a, b, len) in &segments {
            let s = (t / len).clamp(0.0, 1.0);
            let h = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s);
            if t < len || std::ptr::eq(&segments.last().unwrap().0, &a) {
                for j in 0..DOF {
                    q[j] = Q0[j] + a[j] + h * (b[j] - a[j]);
                }
                return q;
            }
            t -= len;
        }
        q
    }
}

fn no_torque(_: f64) -> Joints {
    [0.0; DOF]
}

#[test]
fn learned_feedforward_cuts_the_joint_error_tenfold_on_an_unseen_fast_path() {
    let robot = kr6_2();
    let cfg = PlantConfig::krc1(&robot);
    let (params, _) = identify_plant(&robot, &cfg, &Q0, &IdentifySettings::default(), 7).unwrap();
    let path = ptp_path(&cfg);
    let duration = 6.0;
    let plain = track(&cfg, 1, duration, &path, &no_torque, None, false);
    let mut ff = params.feedforward().unwrap();
    let with = track(&cfg, 1, duration, &path, &no_torque, Some(&mut ff), false);
    eprintln!(
        "n_d {}: joint error RMS {:.3e} rad without, {:.3e} rad with feedforward ({:.1}x); max {:.3e} / {:.3e}; saturated {} / {}",
        params.n_d,
        plain.rms_rad,
        with.rms_rad,
        plain.rms_rad / with.rms_rad,
        plain.max_rad,
        with.max_rad,
        plain.saturated_cycles,
        with.saturated_cycles
    );
    assert!(
        with.rms_rad * 10.0 <= plain.rms_rad,
        "{plain:?} vs {with:?}"
    );
    assert!(params.n_d >= 2 && params.n_d <= 20, "{params:?}");
    // The observer model sees the loop's ≈ 80 ms: dead time + lag.
    let total = params.observer.dead_time_cycles as f64 * 12.0 + params.observer.time_constant_ms;
    assert!((total - 80.0).abs() < 12.0, "{:?}", params.observer);
}

#[test]
fn parameter_file_round_trips() {
    let robot = kr6_2();
    let cfg = PlantConfig::krc1(&robot);
    let settings = IdentifySettings {
        duration_s: 20.0,
        max_n_d: 8,
        ..IdentifySettings::default()
    };
    let (params, _) = identify_plant(&robot, &cfg, &Q0, &settings, 7).unwrap();
    let dir = std::env::temp_dir().join(format!("outerloop-params-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("params.toml");
    std::fs::write(&file, params.to_toml()).unwrap();
    let back = InnerLoopParams::load(&file).unwrap();
    assert_eq!(back.n_d, params.n_d);
    for (a, b) in back.k_q.iter().flatten().zip(params.k_q.iter().flatten()) {
        assert!((a - b).abs() <= 1e-12 * a.abs().max(1.0));
    }
    std::fs::write(
        &file,
        "cycle_ms = 12.0\nn_d = 3\nk_q = [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]]\n",
    )
    .unwrap();
    let e = InnerLoopParams::load(&file).unwrap_err();
    assert!(e.contains("params.toml") && e.contains("observer"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// With joint compliance and a contact force, the deflection error of the plain feedforward
/// is cut to at most a fifth by the force term (fitted from a run with varying contact torque).
#[test]
fn force_term_compensates_the_deflection_under_contact() {
    let robot = kr6_2();
    let mut cfg = PlantConfig::krc1(&robot);
    cfg.joint_compliance = [2e-4, 3e-4, 3e-4, 1e-3, 1e-3, 1e-3];
    let settings = IdentifySettings {
        with_torque: true,
        ..IdentifySettings::default()
    };
    let (params, _) = identify_plant(&robot, &cfg, &Q0, &settings, 7).unwrap();
    assert_eq!(params.k_tau.len(), params.n_d + 1);
    let path = ptp_path(&cfg);
    // A contact that builds up and varies: up to ~15 N·m per joint.
    let tau = |t: f64| -> Joints {
        let s = (t / 1.5).min(1.0);
        std::array::from_fn(|j| 15.0 * s * (0.6 + 0.4 * (0.7 * t + j as f64).sin()))
    };
    let mut ff: JointFeedforward = params.feedforward().unwrap();
    let without = track(&cfg, 1, 6.0, &path, &tau, Some(&mut ff), false);
    let with = track(&cfg, 1, 6.0, &path, &tau, Some(&mut ff), true);
    eprintln!(
        "contact: joint error RMS {:.3e} rad without force term, {:.3e} rad with ({:.1}x)",
        without.rms_rad,
        with.rms_rad,
        without.rms_rad / with.rms_rad
    );
    assert!(
        with.rms_rad * 5.0 <= without.rms_rad,
        "{without:?} vs {with:?}"
    );
}
