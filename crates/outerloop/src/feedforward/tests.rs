//! Unit tests of `feedforward`.

use super::*;

fn limits() -> ExcitationLimits {
    ExcitationLimits {
        min: [-3.0; DOF],
        max: [3.0; DOF],
        max_speed: [2.0; DOF],
        max_accel: [10.0; DOF],
    }
}

#[test]
fn excitation_respects_limits_and_starts_and_ends_at_rest() {
    let q0 = [0.1, -1.5, 1.5, 0.0, 0.5, 0.0];
    let ex = Excitation::new(&q0, &limits(), 30.0, 5, 2.0, 0.8).unwrap();
    let (pq, pv, pa) = ex.peaks();
    for j in 0..DOF {
        assert!(pv[j] <= 0.8 * 2.0 + 1e-9 && pa[j] <= 0.8 * 10.0 + 1e-9);
        assert!(q0[j] + pq[j] <= 3.0 && q0[j] - pq[j] >= -3.0);
        // Some limit is active: the excitation uses the room it has.
        assert!(pv[j] > 0.79 * 2.0 || pa[j] > 0.79 * 10.0 || pq[j] > 0.79 * 1.4);
    }
    assert_eq!(ex.at(0.0), q0);
    let end = ex.at(30.0 - 1e-6);
    assert!(end.iter().zip(&q0).all(|(a, b)| (a - b).abs() < 1e-6));
}

/// The plan made before the first cycle gives the motion `Excitation::new` gives at the
/// start pose (up to rounding: its peaks are measured around 0), and refuses what it
/// refuses.
#[test]
fn a_planned_excitation_is_the_excitation_at_the_start_pose() {
    let q0 = [0.3, -1.2, 1.1, 0.2, -0.4, 0.9];
    let plan = Excitation::plan(20.0, 6, 3.0).unwrap();
    let a = plan.around(&q0, &limits(), 0.5).unwrap();
    let b = Excitation::new(&q0, &limits(), 20.0, 6, 3.0, 0.5).unwrap();
    let mut moved = 0.0f64;
    for k in 0..2000 {
        let t = k as f64 * 0.01;
        let (qa, qb) = (a.at(t), b.at(t));
        for j in 0..DOF {
            assert!((qa[j] - qb[j]).abs() < 1e-12, "t = {t}, A{}", j + 1);
            moved = moved.max((qa[j] - q0[j]).abs());
        }
    }
    assert!(moved > 0.01, "{moved}");
    assert!(plan.around(&[10.0; DOF], &limits(), 0.5).is_err());
    assert!(plan.around(&q0, &limits(), 1.5).is_err());
    assert!(Excitation::plan(0.5, 6, 3.0).is_err());
}

#[test]
fn excitation_rejects_a_start_outside_the_limits() {
    let mut q0 = [0.0; DOF];
    q0[2] = 3.5;
    let e = Excitation::new(&q0, &limits(), 30.0, 5, 2.0, 0.8).unwrap_err();
    assert!(matches!(e, Error::JointLimit { joint: 3, .. }), "{e}");
}

/// Identification recovers a known linear plant: a pure delay of one cycle,
/// `q_a(k+1) = q_c(k)`, whose exact inverse is `K_q1 = 1`, all other gains 0.
#[test]
fn identification_recovers_the_inverse_of_a_one_cycle_delay() {
    let ex = Excitation::new(&[0.0; DOF], &limits(), 20.0, 6, 10.0, 0.5).unwrap();
    let n = 2000;
    let qc: Vec<Joints> = (0..n).map(|k| ex.at(k as f64 * 0.01)).collect();
    let qa: Vec<Joints> = (0..n)
        .map(|k| if k == 0 { qc[0] } else { qc[k - 1] })
        .collect();
    let log = LoopLog {
        q_command: &qc,
        q_actual: &qa,
        tau: None,
    };
    let id = identify(&log, 5, 0.0).unwrap();
    for j in 0..DOF {
        assert!((id.gains.k_q[0][j] - 1.0).abs() < 1e-6, "{:?}", id.gains);
        for i in 1..5 {
            assert!(id.gains.k_q[i][j].abs() < 1e-6, "{:?}", id.gains);
        }
    }
    assert!(id.residual_total_rad() < 1e-9);
    let (best, scan) = identify_best(&log, 5, 0.0, None).unwrap();
    assert_eq!(best.gains.n_d(), 1, "{scan:?}");
}

#[test]
fn identification_needs_excitation_and_consistent_lengths() {
    let qc = vec![[0.0; DOF]; 500];
    let log = LoopLog {
        q_command: &qc,
        q_actual: &qc,
        tau: None,
    };
    assert!(identify(&log, 5, 0.0).is_err());
    let short = LoopLog {
        q_command: &qc[..10],
        ..log
    };
    assert!(identify(&short, 5, 0.0).is_err());
    let ragged = LoopLog {
        q_actual: &qc[..400],
        ..log
    };
    assert!(identify(&ragged, 5, 0.0).is_err());
}

#[test]
fn controller_applies_the_gains() {
    let gains = FeedforwardGains {
        k_q: vec![[2.0; DOF], [-0.5; DOF]],
        k_tau: vec![[-0.01; DOF], [0.0; DOF], [0.0; DOF]],
    };
    let mut ff = JointFeedforward::new(gains).unwrap();
    let qd = [[1.0; DOF], [1.1; DOF], [1.3; DOF]];
    let tau = [[10.0; DOF]; 3];
    let mut out = [0.0; DOF];
    ff.command(&qd, &tau, &mut out);
    let expect = 1.0 + 2.0 * 0.1 - 0.5 * 0.3 - 0.1;
    assert!(out.iter().all(|v| (v - expect).abs() < 1e-12), "{out:?}");
    ff.command(&qd, &[], &mut out);
    assert!(out.iter().all(|v| (v - expect - 0.1).abs() < 1e-12));
    let bad = FeedforwardGains {
        k_q: vec![[f64::NAN; DOF]],
        k_tau: vec![],
    };
    assert!(JointFeedforward::new(bad).is_err());
}

#[test]
fn lag_model_fit_recovers_dead_time_and_lag() {
    let ex = Excitation::new(&[0.0; DOF], &limits(), 20.0, 6, 3.0, 0.5).unwrap();
    let (n, dt, tau, d) = (1500, 0.012, 0.08, 2);
    let qc: Vec<Joints> = (0..n).map(|k| ex.at(k as f64 * dt)).collect();
    let alpha = 1.0 - (-dt / tau).exp();
    let mut qa = vec![qc[0]; n];
    for k in 0..n - 1 {
        for j in 0..DOF {
            qa[k + 1][j] = qa[k][j] + alpha * (qc[k.saturating_sub(d)][j] - qa[k][j]);
        }
    }
    let log = LoopLog {
        q_command: &qc,
        q_actual: &qa,
        tau: None,
    };
    let m = fit_lag_model(&log, dt, 5).unwrap();
    assert_eq!(m.dead_time_cycles, d, "{m:?}");
    assert!((m.time_constant_s - tau).abs() < 1e-4, "{m:?}");
}
