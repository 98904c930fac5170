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
    let model = fit_lag_model(&log, 0.01, 5).unwrap();
    let (best, scan) = identify_best(&log, &model, 0.01, 5, 0.0, None).unwrap();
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

/// A plant written here, independently of the simulator: per joint a dead time of whole
/// cycles, then either two first-order lags (`Lags(τ1, τ2)`, a KRC-like loop) or a
/// second-order servo (`Servo(ω, ζ)`), integrated on 20 substeps per cycle; the actual
/// position is read at the start of each cycle with Gaussian noise `σ`.
#[derive(Clone, Copy, Debug)]
enum Loop {
    Lags(f64, f64),
    Servo(f64, f64),
}

#[derive(Clone, Copy, Debug)]
struct Plant {
    cycle_s: f64,
    dead: usize,
    kind: Loop,
}

impl Plant {
    /// The loop's mean delay (the first moment of its impulse response), s.
    fn mean_delay_s(&self) -> f64 {
        self.dead as f64 * self.cycle_s
            + match self.kind {
                Loop::Lags(a, b) => a + b,
                Loop::Servo(w, z) => 2.0 * z / w,
            }
    }

    fn run(&self, qc: &[Joints], noise: f64, seed: u64) -> Vec<Joints> {
        let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        let mut uniform = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let mut gauss = move || {
            let (u, v) = (uniform(), uniform());
            (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
        };
        let sub = 20;
        let h = self.cycle_s / sub as f64;
        let (mut s1, mut s2, mut v) = (qc[0], qc[0], [0.0; DOF]);
        let mut qa = vec![[0.0; DOF]; qc.len()];
        for k in 0..qc.len() {
            for j in 0..DOF {
                qa[k][j] = s2[j] + noise * gauss();
            }
            let u = qc[k.saturating_sub(self.dead)];
            for _ in 0..sub {
                for j in 0..DOF {
                    match self.kind {
                        Loop::Lags(a, b) => {
                            s1[j] += (1.0 - (-h / a).exp()) * (u[j] - s1[j]);
                            s2[j] += (1.0 - (-h / b).exp()) * (s1[j] - s2[j]);
                        }
                        Loop::Servo(w, z) => {
                            v[j] += h * (w * w * (u[j] - s2[j]) - 2.0 * z * w * v[j]);
                            s2[j] += h * v[j];
                        }
                    }
                }
            }
        }
        qa
    }

    /// RMS of `q_a − q_d` (noise-free) when `gains` feed a path the excitation never took
    /// (two sines per joint, faded in), after its first 3 s.
    fn tracking_rms(&self, gains: &FeedforwardGains) -> f64 {
        let n = (12.0 / self.cycle_s) as usize;
        let n_d = gains.n_d();
        let qd: Vec<Joints> = (0..n + n_d)
            .map(|k| {
                let t = k as f64 * self.cycle_s;
                let fade = 1.0 - (-t).exp();
                std::array::from_fn(|j| {
                    fade * (0.2 * ((0.7 + 0.13 * j as f64) * t).sin()
                        + 0.05 * (2.3 * t + j as f64).sin())
                })
            })
            .collect();
        let mut ff = JointFeedforward::new(gains.clone()).unwrap();
        let qc: Vec<Joints> = (0..n)
            .map(|k| {
                let mut out = [0.0; DOF];
                ff.command(&qd[k..=k + n_d], &[], &mut out);
                out
            })
            .collect();
        let qa = self.run(&qc, 0.0, 0);
        let from = (3.0 / self.cycle_s) as usize;
        let e: f64 = (from..n)
            .flat_map(|k| (0..DOF).map(move |j| (k, j)))
            .map(|(k, j)| (qa[k][j] - qd[k][j]).powi(2))
            .sum();
        (e / ((n - from) * DOF) as f64).sqrt()
    }
}

/// Identification on independent plants with measurement noise (issue 27): the recommended
/// horizon is the same (within one) on repeated runs that differ only in their noise, the
/// loop model's dead time is the same and its mean delay the plant's (within a cycle + 5 %),
/// and the instrumented feedforward tracks an unseen path below half the noise level — and,
/// where least-squares gains of the same horizon do not, at least 1.5 × better than they (the
/// bias this fit removes; measured 4–200 × at σ = 1e-5 rad; at σ = 1e-4 rad on 12 ms logs the
/// long horizons' variance makes it 0.3–1.5 × least squares, both below the noise).
/// Noise-free, it tracks to 10 µrad (measured 0.4–3.6 µrad; one horizon too short leaves
/// 30–300 µrad).
fn identification_is_repeatable_and_unbiased_on(plant: Plant) {
    let ex = Excitation::new(
        &[0.0; DOF],
        &ExcitationLimits {
            min: [-3.0; DOF],
            max: [3.0; DOF],
            max_speed: [1.0; DOF],
            max_accel: [5.0; DOF],
        },
        20.0,
        6,
        2.0,
        0.5,
    )
    .unwrap();
    let n = (20.0 / plant.cycle_s) as usize;
    let qc: Vec<Joints> = (0..n).map(|k| ex.at(k as f64 * plant.cycle_s)).collect();
    for noise in [0.0, 1e-5, 1e-4] {
        let mut picks = Vec::new();
        for seed in 0..if noise > 0.0 { 3 } else { 1 } {
            let qa = plant.run(&qc, noise, seed);
            let log = LoopLog {
                q_command: &qc,
                q_actual: &qa,
                tau: None,
            };
            let model = fit_lag_model(&log, plant.cycle_s, 10).unwrap();
            let (fit, scan) = identify_best(&log, &model, plant.cycle_s, 20, 1e-9, None).unwrap();
            let n_d = fit.gains.n_d();
            let delay = model.dead_time_cycles as f64 * plant.cycle_s + model.time_constant_s;
            assert!(
                (delay - plant.mean_delay_s()).abs() <= plant.cycle_s + 0.05 * plant.mean_delay_s(),
                "{plant:?} σ {noise}: {model:?} vs mean delay {}",
                plant.mean_delay_s()
            );
            let tracking = plant.tracking_rms(&fit.gains);
            if noise == 0.0 {
                assert!(
                    tracking < 1e-5,
                    "{plant:?}: {tracking:e}, n_d {n_d}, {scan:?}"
                );
            } else {
                let plain = plant.tracking_rms(&identify(&log, n_d, 1e-9).unwrap().gains);
                assert!(
                    tracking < 0.5 * noise && (tracking < plain / 1.5 || plain < 0.5 * noise),
                    "{plant:?} σ {noise} seed {seed}: n_d {n_d} tracks to {tracking:e}, least squares {plain:e}"
                );
            }
            picks.push((n_d, model.dead_time_cycles));
        }
        let (lo, hi) = picks
            .iter()
            .fold((usize::MAX, 0), |(l, h), p| (l.min(p.0), h.max(p.0)));
        assert!(hi - lo <= 1, "{plant:?} σ {noise}: {picks:?}");
        assert!(
            picks.iter().all(|p| p.1 == picks[0].1),
            "{plant:?} σ {noise}: {picks:?}"
        );
    }
}

#[test]
fn identification_is_repeatable_and_unbiased_on_a_krc_like_loop_at_12_ms() {
    identification_is_repeatable_and_unbiased_on(Plant {
        cycle_s: 0.012,
        dead: 1,
        kind: Loop::Lags(0.024, 0.044),
    });
}

#[test]
fn identification_is_repeatable_and_unbiased_on_a_krc_like_loop_at_4_ms() {
    identification_is_repeatable_and_unbiased_on(Plant {
        cycle_s: 0.004,
        dead: 1,
        kind: Loop::Lags(0.024, 0.044),
    });
}

#[test]
fn identification_is_repeatable_and_unbiased_on_a_second_order_servo_at_2_ms() {
    identification_is_repeatable_and_unbiased_on(Plant {
        cycle_s: 0.002,
        dead: 1,
        kind: Loop::Servo(30.0, 0.7),
    });
}

#[test]
fn identification_is_repeatable_and_unbiased_on_a_second_order_servo_at_12_ms() {
    identification_is_repeatable_and_unbiased_on(Plant {
        cycle_s: 0.012,
        dead: 1,
        kind: Loop::Servo(25.0, 0.8),
    });
}
