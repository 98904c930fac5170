use super::*;
use approx::assert_relative_eq;

const T: i64 = 12_000_000;

fn feed(p: &mut dyn Predictor, f: impl Fn(f64) -> f64, period_ns: i64, until_ns: i64) {
    let mut t = 0;
    while t <= until_ns {
        p.observe(&Observation::at(t, [f(t as f64 * 1e-9), 0.0, 0.0]));
        t += period_ns;
    }
}

/// Runs `p` as a law would: a prediction every cycle, samples of `f` every 20 ms arriving
/// 30 ms late; returns whether the supervised model was in use at the end.
fn run_supervised(p: &mut Supervised, f: impl Fn(f64) -> f64, cycles: i64) -> bool {
    run_supervised_more(p, f, 0, cycles)
}

/// [`run_supervised`] from cycle `from` on (the observations before it already seen).
fn run_supervised_more(p: &mut Supervised, f: impl Fn(f64) -> f64, from: i64, cycles: i64) -> bool {
    let mut out = [[0.0; 3]; 3];
    let (field, delay) = (20_000_000i64, 30_000_000i64);
    let mut next = if from == 0 {
        0
    } else {
        // The first field not yet delivered at cycle `from`.
        ((from - 1) * T - delay) / field * field + field
    };
    for k in from..cycles {
        let t = k * T;
        while next + delay <= t {
            p.observe(&Observation::at(next, [f(next as f64 * 1e-9), 0.0, 0.0]));
            next += field;
        }
        p.predict(t, T, &mut out);
    }
    p.current() == 1
}

#[test]
fn supervised_model_is_used_only_while_it_predicts_better() {
    let sine = |t: f64| 0.03 * (std::f64::consts::TAU * t / 2.0).sin();
    let model = |period_s| MotionModel::new(MotionKind::Oscillation { period_s }, 0.99).unwrap();
    let pair = |period_s| -> Supervised {
        let linear = Extrapolate::linear(3, T, 2).unwrap();
        Supervised::new(vec![Box::new(linear), Box::new(model(period_s))]).unwrap()
    };
    // The right period: the model predicts better and takes over.
    let mut p = pair(2.0);
    assert!(run_supervised(&mut p, sine, 800));
    // A period 30 % off: linear extrapolation stays.
    let mut p = pair(2.6);
    assert!(!run_supervised(&mut p, sine, 800));
    // A constant speed the oscillation model cannot follow: linear stays.
    let mut p = pair(2.0);
    assert!(!run_supervised(&mut p, |t| 0.05 * t, 800));
    // After a reset it starts on the fallback again.
    let mut p = pair(2.0);
    assert!(run_supervised(&mut p, sine, 800));
    p.reset();
    assert_eq!(p.current(), 0);
}

/// Samples of `f` at jittered instants (every 20 ± 6 ms), a few lost.
fn jittered(f: impl Fn(f64) -> f64, until_ns: i64) -> Vec<Observation> {
    let mut v = Vec::new();
    let mut k = 0i64;
    while k * 20_000_000 <= until_ns {
        let t = k * 20_000_000 + ((k * 7919) % 13 - 6) * 1_000_000;
        if k % 11 != 5 {
            v.push(Observation::at(t, [f(t as f64 * 1e-9), 0.0, 0.0]));
        }
        k += 1;
    }
    v
}

#[test]
fn kalman_predicts_its_polynomial_from_asynchronous_samples() {
    let x = [true, false, false];
    let line = |t: f64| 0.9 + 0.05 * t;
    let parabola = |t: f64| 0.9 + 0.05 * t - 0.4 * t * t;
    for (order, f) in [(1, &line as &dyn Fn(f64) -> f64), (2, &parabola)] {
        let mut k = Kalman::new(order, 1e-6, [1e-12; 3], x).unwrap();
        for o in jittered(f, 2_000_000_000) {
            k.observe(&o);
        }
        let mut out = [[0.0; 3]; 3];
        assert!(k.predict(2_100_000_000, 50_000_000, &mut out));
        for (i, o) in out.iter().enumerate() {
            let t = 2.1 + 0.05 * i as f64;
            assert_relative_eq!(o[0], f(t), epsilon = 1e-5);
        }
    }
    // Order 1 cannot follow the parabola: it lags.
    let mut k = Kalman::new(1, 1e-6, [1e-12; 3], x).unwrap();
    for o in jittered(parabola, 2_000_000_000) {
        k.observe(&o);
    }
    let mut out = [[0.0; 3]];
    k.predict(2_100_000_000, 0, &mut out);
    assert!((out[0][0] - parabola(2.1)).abs() > 1e-3);
    // An observation older than the newest is dropped; an unmeasured component is held.
    let before = out;
    k.observe(&Observation::at(1_000_000_000, [5.0, 3.0, 0.0]));
    k.predict(2_100_000_000, 0, &mut out);
    assert_eq!(before, out);
    assert!(Kalman::new(3, 1.0, [1.0; 3], x).is_err());
    assert!(Kalman::new(1, 0.0, [1.0; 3], x).is_err());
    assert!(Kalman::new(1, 1.0, [0.0; 3], x).is_err());
}

/// Runs `p` as a law would on `f` (samples every 20 ms arriving 30 ms late, a prediction
/// each 12 ms cycle) and returns the RMS error of its predictions of `t_k + i·T`, i = 0..=n,
/// after `from_s`.
fn closed_rms(p: &mut dyn Predictor, f: &dyn Fn(f64) -> f64, n: usize, until_s: f64) -> f64 {
    let mut out = vec![[0.0; 3]; n + 1];
    let (mut next, mut sum, mut count) = (0i64, 0.0, 0usize);
    let mut k = 0i64;
    while (k * T) as f64 * 1e-9 < until_s {
        let t = k * T;
        while next + 30_000_000 <= t {
            p.observe(&Observation::at(next, [f(next as f64 * 1e-9), 0.0, 0.0]));
            next += 20_000_000;
        }
        if p.predict(t, T, &mut out) && t as f64 * 1e-9 > 0.5 * until_s {
            for (i, o) in out.iter().enumerate() {
                sum += (o[0] - f((t + i as i64 * T) as f64 * 1e-9)).powi(2);
                count += 1;
            }
        }
        k += 1;
    }
    (sum / count as f64).sqrt()
}

#[test]
fn online_eq19_learns_what_a_fit_on_the_same_motion_finds() {
    let curve =
        |t: f64| 0.02 * (1.3 * t + 0.4).sin() + 0.01 * (3.1 * t).sin() + 0.004 * (7.0 * t).sin();
    let x = [true, false, false];
    let mut online = OnlineExtrapolate::new(x, 4, T, 10, 8, 0.998).unwrap();
    let online_rms = closed_rms(&mut online, &curve, 8, 60.0);
    let mut linear = Extrapolate::linear(4, T, 8).unwrap();
    let linear_rms = closed_rms(&mut linear, &curve, 8, 60.0);
    // The batch fit on this very motion: the best eq. 19 can do.
    let obs: Vec<(i64, Coords)> = (0..3000)
        .map(|i| {
            let t = i as i64 * 20_000_000;
            (t, [curve(t as f64 * 1e-9), 0.0, 0.0])
        })
        .collect();
    let mut fit = Extrapolate::fit(&obs, 4, T, 10, 8, 1e-9).unwrap();
    let fit_rms = closed_rms(&mut fit, &curve, 8, 60.0);
    assert!(
        online_rms < 0.5 * linear_rms && online_rms < 1.5 * fit_rms,
        "online {online_rms:e}, linear {linear_rms:e}, batch fit {fit_rms:e}"
    );
    assert!(OnlineExtrapolate::new(x, 4, T, 0, 8, 0.99).is_err());
    assert!(OnlineExtrapolate::new(x, 4, T, 10, 8, 0.0).is_err());
}

#[test]
fn the_adaptive_bank_chooses_by_the_data() {
    let x = [true, false, false];
    let bank = || adaptive([4e-6; 3], x).unwrap();
    // A still object seen through 2 mm of noise: a smoothing random walk, not an
    // extrapolator (which would amplify the noise).
    let mut rng = 12345u64;
    let mut noise = move || {
        // A small LCG: uniform in ±√3·2 mm (standard deviation 2 mm).
        rng = rng
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * 3f64.sqrt() * 0.002
    };
    let mut p = bank();
    let mut out = [[0.0; 3]; 9];
    for k in 0..2000i64 {
        let t = k * T;
        if k % 2 == 0 && k >= 3 {
            p.observe(&Observation::at(t - 3 * T, [1.0 + noise(), 0.0, 0.0]));
        }
        p.predict(t, T, &mut out);
    }
    assert_eq!(p.current_name(), "kalman-0", "{:?}", p.mean_squares());
    // A fast smooth motion without noise: an extrapolator, not hold.
    let mut p = bank();
    let sine = |t: f64| 0.03 * (6.0 * t).sin();
    let rms = closed_rms(&mut p, &sine, 8, 20.0);
    assert_ne!(p.current_name(), "kalman-0");
    let mut hold = Hold::default();
    // Measured: 0.37× hold (a white-acceleration candidate). The first bank, with eq. 19
    // adapted online and white-jerk candidates up to 10⁴ m²/s⁵, extrapolated harder (below
    // 0.2×) — candidates the certificate cannot vouch for.
    assert!(rms < 0.5 * closed_rms(&mut hold, &sine, 8, 20.0));
}

#[test]
fn track_interpolates_and_keeps_time_order() {
    let mut tr = Track::new(3);
    tr.insert(20, [2.0; 3]);
    tr.insert(0, [0.0; 3]);
    tr.insert(10, [1.0; 3]);
    assert_relative_eq!(tr.at(15).unwrap()[0], 1.5);
    assert_relative_eq!(tr.at(30).unwrap()[0], 3.0); // extrapolated
    assert_relative_eq!(tr.at(-5).unwrap()[0], 0.0); // held
    tr.insert(30, [3.0; 3]); // drops t = 0
    assert_eq!(tr.len(), 3);
    assert_relative_eq!(tr.at(5).unwrap()[0], 1.0);
    tr.insert(5, [9.0; 3]); // older than everything kept: ignored
    assert_relative_eq!(tr.at(10).unwrap()[0], 1.0);
}

#[test]
fn linear_extrapolation_predicts_a_straight_contour_exactly() {
    // A straight contour followed at constant speed: the object coordinate is linear in
    // time, observed every 20 ms with a 30 ms latency grid.
    let line = |t: f64| 0.95 + 0.013 * t;
    let mut p = Extrapolate::linear(4, T, 20).unwrap();
    feed(&mut p, line, 20_000_000, 2_000_000_000);
    let t0 = 2_040_000_000;
    let mut out = [[0.0; 3]; 21];
    assert!(p.predict(t0, T, &mut out));
    for (i, o) in out.iter().enumerate() {
        let t = (t0 + i as i64 * T) as f64 * 1e-9;
        assert_relative_eq!(o[0], line(t), epsilon = 1e-12);
    }
}

#[test]
fn fitted_coefficients_reproduce_linear_extrapolation_on_a_line() {
    let obs: Vec<(i64, Coords)> = (0..500)
        .map(|i| {
            let t = i as i64 * 20_000_000;
            (t, [0.5 + 0.02 * t as f64 * 1e-9, 0.0, 0.0])
        })
        .collect();
    let p = Extrapolate::fit(&obs, 3, T, 1, 5, 0.0).unwrap();
    for (i, k) in p.coefficients().iter().enumerate() {
        assert_relative_eq!(k[0][0], (3 + i) as f64, epsilon = 1e-6);
    }
}

#[test]
fn fitted_extrapolation_beats_hold_on_a_held_out_curve() {
    let curve = |t: f64, ph: f64| 0.02 * (1.3 * t + ph).sin() + 0.01 * (3.1 * t + 2.0 * ph).sin();
    let obs: Vec<(i64, Coords)> = (0..3000)
        .map(|i| {
            let t = i as i64 * 20_000_000;
            (t, [curve(t as f64 * 1e-9, 0.0), 0.0, 0.0])
        })
        .collect();
    let mut ex = Extrapolate::fit(&obs, 4, T, 10, 10, 1e-9).unwrap();
    let mut hold = Hold::default();
    let (mut e_ex, mut e_hold, mut n) = (0.0, 0.0, 0);
    let held_out = |t: f64| curve(t, 1.7);
    let mut t = 0;
    let mut next_obs = 0;
    while t < 40_000_000_000i64 {
        // Observations arrive 30 ms after capture.
        while next_obs * 20_000_000 + 30_000_000 <= t {
            let tc = next_obs * 20_000_000;
            let o = Observation::at(tc, [held_out(tc as f64 * 1e-9), 0.0, 0.0]);
            ex.observe(&o);
            hold.observe(&o);
            next_obs += 1;
        }
        let mut a = [[0.0; 3]; 11];
        let mut b = [[0.0; 3]; 11];
        if ex.predict(t, T, &mut a) && hold.predict(t, T, &mut b) && t > 1_000_000_000 {
            for i in 0..11 {
                let truth = held_out((t + i as i64 * T) as f64 * 1e-9);
                e_ex += (a[i][0] - truth).powi(2);
                e_hold += (b[i][0] - truth).powi(2);
                n += 1;
            }
        }
        t += T;
    }
    let (r_ex, r_hold) = ((e_ex / n as f64).sqrt(), (e_hold / n as f64).sqrt());
    assert!(
        r_ex < 0.1 * r_hold,
        "extrapolation {r_ex:e} vs hold {r_hold:e}"
    );
}

#[test]
fn motion_models_adapt_their_parameters() {
    let mut conv = MotionModel::new(MotionKind::Conveyor, 1.0).unwrap();
    feed(&mut conv, |t| 0.3 + 0.1 * t, 20_000_000, 1_000_000_000);
    let mut out = [[0.0; 3]; 3];
    assert!(conv.predict(1_500_000_000, 500_000_000, &mut out));
    assert_relative_eq!(out[2][0], 0.3 + 0.1 * 2.5, epsilon = 1e-6);

    let g = -9.81;
    let mut par = MotionModel::new(
        MotionKind::Parabola {
            gravity: [g, 0.0, 0.0],
        },
        1.0,
    )
    .unwrap();
    feed(
        &mut par,
        |t| 1.0 + 3.0 * t + 0.5 * g * t * t,
        10_000_000,
        300_000_000,
    );
    par.predict(500_000_000, 0, &mut out[..1]);
    assert_relative_eq!(out[0][0], 1.0 + 1.5 + 0.5 * g * 0.25, epsilon = 1e-4);

    let mut osc = MotionModel::new(MotionKind::Oscillation { period_s: 0.8 }, 0.99).unwrap();
    let f = |t: f64| 0.2 + 0.01 * (std::f64::consts::TAU * t / 0.8 + 0.7).sin();
    feed(&mut osc, f, 20_000_000, 4_000_000_000);
    osc.predict(4_100_000_000, 0, &mut out[..1]);
    assert_relative_eq!(out[0][0], f(4.1), epsilon = 1e-6);
    assert!(MotionModel::new(MotionKind::Conveyor, 0.0).is_err());
}

#[test]
fn an_oscillation_model_estimates_its_period() {
    // Declared 2.0 s, true 2.2 s, 0.2 mm of noise (deterministic pseudo-noise).
    let noise = |t: f64| 2e-4 * ((t * 1e3).sin() * 43758.5453).fract();
    let f = |t: f64| 0.1 + 0.03 * (std::f64::consts::TAU * t / 2.2 + 0.3).sin() + noise(t);
    let model = |estimate: bool| {
        let m = MotionModel::new(MotionKind::Oscillation { period_s: 2.0 }, 0.99).unwrap();
        if estimate {
            m.estimating_period(4e-8).unwrap()
        } else {
            m
        }
    };
    let (mut fixed, mut est) = (model(false), model(true));
    feed(&mut fixed, f, 20_000_000, 10_000_000_000);
    feed(&mut est, f, 20_000_000, 10_000_000_000);
    assert_relative_eq!(est.period_s().unwrap(), 2.2, max_relative = 0.01);
    assert_eq!(fixed.period_s(), Some(2.0));
    // 100 ms ahead: the estimated period predicts, the declared one does not.
    let mut out = [[0.0; 3]];
    est.predict(10_100_000_000, 0, &mut out);
    let e_est = (out[0][0] - f(10.1)).abs();
    fixed.predict(10_100_000_000, 0, &mut out);
    let e_fixed = (out[0][0] - f(10.1)).abs();
    assert!(
        e_est < 1e-3 && e_est < 0.2 * e_fixed,
        "{e_est} vs {e_fixed}"
    );
    // A component that does not oscillate stays still, whatever its period.
    let mut flat = model(true);
    feed(&mut flat, |_| 0.5, 20_000_000, 10_000_000_000);
    flat.predict(10_100_000_000, 0, &mut out);
    assert_relative_eq!(out[0][0], 0.5, epsilon = 1e-8);
    assert!(
        MotionModel::new(MotionKind::Conveyor, 0.9)
            .unwrap()
            .estimating_period(1e-8)
            .is_err()
    );
}

#[test]
fn forgetting_from_the_data_is_slow_while_the_model_fits_and_fast_when_it_does_not() {
    // A conveyor at 12 mm/s that steps to 30 mm/s at 4 s, 0.2 mm of noise.
    let noise = |t: f64| 2e-4 * ((t * 1e3).sin() * 43758.5453).fract();
    let f = |t: f64| {
        let x = if t < 4.0 {
            0.012 * t
        } else {
            0.048 + 0.03 * (t - 4.0)
        };
        x + noise(t)
    };
    let truth = |t: f64| {
        if t < 4.0 {
            0.012 * t
        } else {
            0.048 + 0.03 * (t - 4.0)
        }
    };
    let error_at = |m: &mut MotionModel, until_s: f64| {
        m.reset();
        feed(m, f, 20_000_000, (until_s * 1e9) as i64);
        let mut out = [[0.0; 3]];
        m.predict((until_s * 1e9) as i64 + 50_000_000, 0, &mut out);
        (out[0][0] - truth(until_s + 0.05)).abs()
    };
    let conveyor = |l| MotionModel::new(MotionKind::Conveyor, l).unwrap();
    let mut slow = conveyor(0.998);
    let mut fast = conveyor(0.9);
    let mut data = conveyor(0.99).forgetting_from_data(4e-8).unwrap();
    // Steady: as accurate as the slow factor, better than the fast one.
    let (s, f9, d) = (
        error_at(&mut slow, 3.9),
        error_at(&mut fast, 3.9),
        error_at(&mut data, 3.9),
    );
    assert!(
        d < 2.0 * s.max(2e-5) && d < f9,
        "steady: data {d:e}, slow {s:e}, fast {f9:e}"
    );
    // 0.3 s after the step: recovered like the fast factor, unlike the slow one.
    let (s, f9, d) = (
        error_at(&mut slow, 4.3),
        error_at(&mut fast, 4.3),
        error_at(&mut data, 4.3),
    );
    assert!(
        d < 0.5 * s && d < 2.0 * f9,
        "after: data {d:e}, slow {s:e}, fast {f9:e}"
    );
}

#[test]
fn the_residual_monitor_hands_over_at_a_change_and_not_on_noise() {
    let noise = |t: f64| 2e-4 * ((t * 1e3).sin() * 43758.5453).fract();
    let pair = || {
        let linear = Extrapolate::linear(3, T, 2).unwrap();
        let model = MotionModel::new(MotionKind::Conveyor, 0.998).unwrap();
        Supervised::new(vec![Box::new(linear), Box::new(model)])
            .unwrap()
            .monitored()
    };
    // Steady for 60 s: the model takes over and keeps the task.
    let steady = |t: f64| 0.012 * t + noise(t);
    let mut p = pair();
    assert!(run_supervised(&mut p, steady, 5000));
    // A speed step at 4 s (cycle 333): the monitor hands over within 0.1 s, before the
    // mean squares would.
    let step = |t: f64| if t < 4.0 { 0.012 * t } else { 0.048 + 0.03 * (t - 4.0) } + noise(t);
    let hand_over = |monitored: bool| {
        let mut p = pair();
        p.set_monitored(monitored);
        assert!(run_supervised(&mut p, step, 333));
        (334..500)
            .find(|&k| !run_supervised_more(&mut p, step, k - 1, k))
            .unwrap()
    };
    let (with, without) = (hand_over(true), hand_over(false));
    assert!(with <= 333 + 8 && with < without, "{with} vs {without}");
}

#[test]
fn look_ahead_interpolates_between_rows() {
    let mut p = LookAheadPredictor::default();
    let mut obs = Observation::at(1_000, [0.5, 0.0, 0.0]);
    obs.ahead_len = 2;
    obs.ahead_t_ns[0] = 3_000;
    obs.ahead_o[0] = 0.7;
    obs.ahead_t_ns[1] = 2_000;
    obs.ahead_o[1] = 0.6;
    p.observe(&obs);
    let mut out = [[0.0; 3]; 4];
    assert!(p.predict(1_000, 700, &mut out));
    assert_relative_eq!(out[0][0], 0.5);
    assert_relative_eq!(out[1][0], 0.57, epsilon = 1e-12);
    assert_relative_eq!(out[2][0], 0.64, epsilon = 1e-12);
    assert_relative_eq!(out[3][0], 0.7); // beyond the last row: held
}

#[test]
fn look_ahead_pools_noisy_rows_and_falls_back_behind_the_tool() {
    // A camera moving along a line: o(t) = 0.5 + 0.02·t; each field (every 20 ms) sees the
    // centre and rows 50, 100, 150, 200 ms ahead, each with ±0.2 mm of noise.
    let line = |t: i64| 0.5 + 0.02 * t as f64 * 1e-9;
    let mut rng = 99u64;
    let mut noise = move || {
        rng = rng
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((rng >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * 3f64.sqrt() * 2e-4
    };
    let x = [true, false, false];
    let fallback = Kalman::new(1, 1e-6, [4e-8; 3], x).unwrap();
    let mut p = LookAheadPredictor::new(Some(Box::new(fallback)));
    let (mut sum, mut n) = (0.0, 0);
    for f in 0..100i64 {
        let t = f * 20_000_000;
        let mut obs = Observation::at(t, [line(t) + noise(), 0.0, 0.0]);
        for r in 0..4 {
            let tr = t + (r + 1) * 50_000_000;
            obs.ahead_t_ns[r as usize] = tr;
            obs.ahead_o[r as usize] = line(tr) + noise();
        }
        obs.ahead_len = 4;
        p.observe(&obs);
        let mut out = [[0.0; 3]; 5];
        let t0 = t + 30_000_000;
        assert!(p.predict(t0, T, &mut out));
        if f > 20 {
            for (i, o) in out.iter().enumerate() {
                sum += (o[0] - line(t0 + i as i64 * T)).powi(2);
                n += 1;
            }
        }
    }
    let rms = (sum / n as f64).sqrt();
    assert!(rms < 0.6 * 2e-4, "pooled {rms:e} vs row noise 2e-4");
    // After a reversal every row lies behind: no row ahead, the fallback predicts (here the
    // line continued), not the last row held.
    let t = 100 * 20_000_000;
    let mut obs = Observation::at(t, [line(t), 0.0, 0.0]);
    obs.ahead_len = 0;
    p.observe(&obs);
    let mut out = [[0.0; 3]; 2];
    p.predict(t + 200_000_000, T, &mut out);
    assert!((out[0][0] - line(t + 200_000_000)).abs() < 1e-4, "{out:?}");
    // Without a fallback the furthest estimate is held.
    let mut held = LookAheadPredictor::default();
    held.observe(&obs);
    held.predict(t + 200_000_000, T, &mut out);
    assert_relative_eq!(out[0][0], line(t), epsilon = 1e-12);
}

#[test]
fn reference_path_shifts_the_known_shape() {
    struct Ramp;
    impl KnownPath for Ramp {
        fn coordinates(&self, t: i64) -> Coords {
            [t as f64 * 1e-9, 0.0, 0.0]
        }
    }
    let mut p = ReferencePath::new(Ramp);
    p.observe(&Observation::at(1_000_000_000, [5.0, 0.0, 0.0]));
    let mut out = [[0.0; 3]; 2];
    assert!(p.predict(2_000_000_000, 1_000_000_000, &mut out));
    assert_relative_eq!(out[0][0], 6.0);
    assert_relative_eq!(out[1][0], 7.0);
}

/// A small LCG: uniform in [0, 1).
fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

#[test]
fn regrid_gives_the_full_grid_to_the_bit() {
    // Observations every ~20 ms with jitter, some late (out of order), some repeated
    // (replacing), some older than everything kept; a small capacity so that drops happen;
    // the base advancing by one cycle mostly, sometimes by several, sometimes backwards or
    // off the cycle grid. After every step the moved grid equals a full one.
    for seed in 1..=20u64 {
        let mut rng = seed;
        let cap = 4 + (seed as usize % 5);
        let mut tr = Track::new(cap);
        let mut grid = vec![[0.0; 3]; 1 + seed as usize % 23];
        let mut full = grid.clone();
        let mut last = None;
        let (mut t_obs, mut base) = (0i64, -50 * T);
        let mut stamps = Vec::new();
        for _ in 0..600 {
            let u = lcg(&mut rng);
            if u < 0.55 {
                t_obs += 20_000_000 + ((lcg(&mut rng) - 0.5) * 4e6) as i64;
                tr.insert(t_obs, [lcg(&mut rng), lcg(&mut rng), -lcg(&mut rng)]);
                stamps.push(t_obs);
            } else if u < 0.65 && !stamps.is_empty() {
                // A late one between earlier stamps, or an earlier stamp again.
                let k = (lcg(&mut rng) * stamps.len() as f64) as usize;
                let t = stamps[k] - if lcg(&mut rng) < 0.5 { 0 } else { 7_000_000 };
                tr.insert(t, [lcg(&mut rng); 3]);
            } else if u < 0.7 {
                tr.insert(t_obs - 10_000_000_000, [5.0; 3]);
            }
            let v = lcg(&mut rng);
            base += if v < 0.8 {
                T
            } else if v < 0.9 {
                T * (1 + (lcg(&mut rng) * 30.0) as i64)
            } else if v < 0.95 {
                -3 * T
            } else {
                T / 3
            };
            tr.regrid(last, base, T, &mut grid);
            last = Some(base);
            tr.grid(base, T, &mut full);
            for (j, (a, b)) in grid.iter().zip(&full).enumerate() {
                for c in 0..3 {
                    assert_eq!(a[c].to_bits(), b[c].to_bits(), "seed {seed} j {j}");
                }
            }
        }
    }
}

#[test]
fn kalman_predicts_one_instant_as_its_horizon_holds_it() {
    for order in 0..=2 {
        let mut k = Kalman::new(order, 1e-2, [1e-6; 3], [true, true, false]).unwrap();
        let mut rng = 7u64;
        let mut t = 0;
        for _ in 0..50 {
            t += 20_000_000 + (lcg(&mut rng) * 3e6) as i64;
            k.observe(&Observation::at(t, [lcg(&mut rng), lcg(&mut rng), 0.3]));
        }
        let mut out = [[0.0; 3]; 6];
        let mut scratch = [[0.0; 3]; 6];
        assert!(k.predict(t + 5_000_000, T, &mut out));
        for (i, o) in out.iter().enumerate() {
            let one = k.predict_at(t + 5_000_000, T, i, &mut scratch).unwrap();
            assert_eq!(
                one.map(f64::to_bits),
                o.map(f64::to_bits),
                "order {order} i {i}"
            );
        }
    }
}

/// A candidate that reads the path is judged only on its own predictions: silent (its
/// fallback's answer) where it has no map, it takes over only after [`Supervised::WARM_UP`]
/// errors of its own, from the first of them — and never if it is worse where it speaks.
#[test]
fn a_path_candidate_is_judged_only_where_it_reads_its_map() {
    /// Exact from `from_ns` on (its "map"), a wrong constant before (its "fallback").
    struct Mapped {
        from_ns: i64,
        bias: f64,
        own: bool,
    }
    impl Predictor for Mapped {
        fn name(&self) -> &str {
            "mapped"
        }
        fn reset(&mut self) {}
        fn observe(&mut self, _obs: &Observation) {}
        fn predict(&mut self, t0_ns: i64, dt_ns: i64, out: &mut [Coords]) -> bool {
            self.own = t0_ns >= self.from_ns;
            for (i, o) in out.iter_mut().enumerate() {
                let t = (t0_ns + i as i64 * dt_ns) as f64 * 1e-9;
                *o = if self.own {
                    [(2.0 * t).sin() + self.bias, 0.0, 0.0]
                } else {
                    [5.0, 0.0, 0.0]
                };
            }
            true
        }
        fn uses_path(&self) -> bool {
            true
        }
        fn own_prediction(&self, _i: usize) -> bool {
            self.own
        }
    }
    let bank = |bias: f64| {
        let mut s = adaptive([1e-8; 3], [true, false, false]).unwrap();
        s.push(Box::new(Mapped {
            from_ns: 4_000_000_000,
            bias,
            own: false,
        }))
        .unwrap();
        s
    };
    let mut out = [[0.0; 3]; 9];
    let run = |s: &mut Supervised, out: &mut [Coords], until_s: f64| {
        let mut took = None;
        for k in 0..(until_s * 1e9 / T as f64) as i64 {
            let t = k * T;
            if k % 5 == 0 && k >= 3 {
                let ts = t - 3 * T;
                s.observe(&Observation::at(
                    ts,
                    [(2.0 * ts as f64 * 1e-9).sin(), 0.0, 0.0],
                ));
            }
            s.predict(t, T, out);
            if took.is_none() && s.current_name() == "mapped" {
                took = Some(t);
            }
        }
        took
    };
    // Exact where it speaks: chosen at its WARM_UP-th error of its own (observations 60 ms
    // apart, the first judged ≈ 0.1 s after it speaks), although its fallback's errors before
    // were 5 m (judged on those too, its mean square would take minutes to come down).
    let mut s = bank(0.0);
    let took = run(&mut s, &mut out, 8.0).expect("the map was never chosen");
    assert!(
        (4_000_000_000..4_800_000_000).contains(&took),
        "chosen at {took} ns"
    );
    // 2 cm off where it speaks: never chosen.
    let mut s = bank(0.02);
    assert_eq!(run(&mut s, &mut out, 8.0), None);
}
