//! A certificate for a law whose predictor switches among candidates (`predictor =
//! "adaptive"`, a supervised bank): a small-gain argument that holds under *arbitrary*
//! switching, whatever the supervisor decides and however often.
//!
//! # The argument
//!
//! Cut the loop of one sensed component at the command (the notation of [`super`]):
//!
//! ```text
//! o  = G·x_c + w           G: command → observations (plant, sensor, eq. 13/18 with κ̂, the
//!                             pose source); w: what the object and the reference contribute
//! x_c(k) = Q_σ(k)(o)(k)    Q_j = eq. 15 ∘ eq. 21 ∘ candidate j, σ(k) the candidate in use
//! ```
//!
//! Every candidate sees the same observations whether it is in use or not (the bank feeds them
//! all), so at each cycle the command is row `k` of one of the fixed linear maps `Q_j` applied
//! to `o`, and through `o = G·x_c + w`, row `k` of `Q_j∘G` applied to the past commands plus
//! `Q_j(w)(k)`. If, after some cycle `K`, every row of every `Q_j∘G` has an absolute sum below
//! `γ < 1`, then for every switching sequence, chosen by the supervisor or by an adversary, the
//! commands after `K` obey `max_{K<m≤k} |x_c(m)| ≤ (max_j ‖Q_j‖·max|w| + C·max_{m≤K}|x_c(m)|)
//! / (1 − γ)`, and the first `K` cycles, finitely many rows each with a finite sum, amplify
//! by a bounded factor: the loop is finite-gain ℓ∞ stable (bounded object motion, reference
//! and noise give bounded commands and errors). The candidates are run from their reset, as
//! the law starts them, and their loops measured once periodic: in the steady state a command
//! one common period `N` of cycle and sensor later has the same response one period later, so
//! the responses to unit commands at the `N` phases of one period are the whole kernel, and
//! `γ` is its largest row sum. The start-up (the first `K` cycles) is not bounded. This
//! is the small-gain theorem applied to the one switched operator `x_c ↦ Q_σ(G·x_c)`; it is
//! tighter than the product of the two gains `max_j ‖Q_j‖ · ‖G‖` (also reported, as the
//! command → observation gain), because an extrapolating candidate amplifies what changes fast
//! while `G`'s residual coupling is smooth.
//!
//! With `κ̂ = κ`, exact stamps and the measured pose, the observations hardly depend on the
//! robot's motion (eq. 12): `G` is only the difference between the pose history's linear
//! interpolation between cycles and the plant's motion within a cycle (on the Fig. 5 cell an ℓ∞
//! gain of 0.025), and a bank of moderate candidates is stable. A gain error `1 − κ̂·g` or a
//! stamp error closes the loop through the predictor; the certificate gives the κ̂ range in
//! which `γ < 1` (the gain is convex in κ̂: one interval).
//!
//! # What it assumes, what it bounds
//!
//! - Each candidate is linear in the observation values for the schedule of the cell (the
//!   timing of captures, deliveries and cycles): checked numerically, not taken from the
//!   candidate's word — its commands for the sum of two random observation sequences must be
//!   the sum of its commands for each, its response to a random command sequence the
//!   superposition of its impulse responses, and to zero input zero. Kalman candidates are
//!   (their covariances do not depend on the data), fixed eq. 19 and hold are; eq. 19 adapted
//!   online and the motion models are not, and a bank with one is not certified by this
//!   argument (it would need the adapted coefficients projected onto a set whose every member
//!   passes, which the online estimator does not do).
//! - A candidate that reads the reference's path ([`Predictor::uses_path`]: the path map) is
//!   not probed — at rest its response is not its response — but bounded, for every reference
//!   motion: it is linear in the observation values with weights that depend on where they
//!   were taken, and it states ([`Predictor::observation_gain`], enforced by the map's reading)
//!   how much a command formed from its horizon by eq. 15's weights `c_i`
//!   ([`super::horizon_coefficients`]) weighs them in absolute sum, for every cycle
//!   ([`Predictor::command_gain`]): `b·Σ_i |c_i|` for one whose every predicted value weighs
//!   them by at most `b` ([`Predictor::observation_gain`]), the limit for a map that keeps its
//!   commands within one at run time ([`Predictor::limit_command_gain`]: eq. 15's alternating
//!   gains, which the product does not see cancel, are checked by the map on its readings each
//!   cycle, and its horizon smoothed where they would not). Times `(1 − w)` (eq. 21), and
//!   every observation weighs the past commands by at most `γ_G` (`G`'s row sum, measured as
//!   below), so the candidate's row sums are at most the product. The bound is taken on the
//!   candidate's word (the map's own tests check it on random data, by impulses).
//! - The responses are measured from the middle of a finite window (4 s, doubled up to
//!   [`MAX_PROBE_S`]) to its end; the window is long enough when the same commands one period
//!   later answer the same (the sum of the differences below 1e-6 of a row sum: settled, and
//!   the gain widened by that much) and the responses' last half carries below 1e-9 of their
//!   weight (the memory fits; checked, else not certified).
//! - The same small-signal, unsaturated loop as [`super`]: saturation, jitter and losses are
//!   outside it (callers say so).
//! - Small gain is sufficient, not necessary: a "no" means "not shown stable", and for the
//!   worst switching sequence; the switching the supervisor actually does is kinder. Measured
//!   against the spectral radius on 90 fixed-candidate loops (test
//!   `small_gain_never_calls_a_loop_stable_that_the_spectral_radius_calls_unstable`): 86
//!   stable, 78 of them certified here, no unstable one certified.

use super::{DesiredModel, Engine, LawModel, LoopModel, Open, invalid};
use crate::error::Result;
use crate::laws::PoseSource;
use crate::predict::Predictor;
use crate::sensing::Observation;

/// Longest probe of a candidate, s (its window doubles from 4 s up to this while its memory is
/// longer than the window).
pub const MAX_PROBE_S: f64 = 32.0;

/// Result of [`certify_switched`].
#[derive(Debug, Clone, PartialEq)]
pub struct SwitchedCertificate {
    /// The largest ℓ∞ gain of the loop `Q_j∘G` around any candidate `j` (and any joint's
    /// feedforward) at the configured κ̂, in the candidates' periodic steady state: below 1,
    /// stable under any switching.
    pub loop_gain: f64,
    /// The candidate with that gain.
    pub worst_candidate: String,
    /// `γ_G` alone: the ℓ∞ gain from the command to the observations.
    pub command_gain: f64,
    /// `loop_gain < 1`.
    pub stable: bool,
    /// Smallest κ̂ of the range around the configured one where the loop gain stays below 1.
    pub kappa_min: Option<f64>,
    /// Largest κ̂ of that range.
    pub kappa_max: Option<f64>,
    /// Largest extra unknown sensing delay (the true capture earlier than its stamp) that keeps
    /// the loop gain below 1, ms, to 10 % (capped at [`super::DELAY_SEARCH_MS`]; `None`: not
    /// stable without one).
    pub delay_margin_ms: Option<f64>,
}

/// The command-to-observation kernel of `model`'s loop, split by κ̂: the observation is
/// `A·x_c − κ̂·g·B·x_c`.
struct LoopKernel {
    /// Per impulse phase (a command at cycle `k0 + phase`), the responses of the used
    /// observations in capture order: `(capture number, A, A − B)` (the second at `κ̂·g = 1`).
    responses: Vec<Vec<(i64, f64, f64)>>,
    /// Captures per common period.
    captures_per_period: i64,
    /// Cycles per common period.
    n_cycles: i64,
    /// The cycle of phase 0.
    k0: i64,
    /// The sensor's true gain `g`.
    gain: f64,
}

impl LoopKernel {
    fn new(model: &LoopModel) -> Result<LoopKernel> {
        let d = desired(model)?;
        if matches!(d.source, PoseSource::Desired { .. }) {
            return Err(invalid(
                "pose source",
                0.0,
                "the desired pose as the pose source is not analysed under switching (it is the predictor's output, not the command)",
            ));
        }
        // A: κ̂ = 0; A − B: κ̂·g = 1.
        let at = |kappa: f64| LoopModel {
            law: model.law.with_kappa(kappa),
            ..model.clone()
        };
        let g = model.sensor.gain;
        if g == 0.0 {
            return Err(invalid("gain", g, "the sensor's gain must not be zero"));
        }
        let a = Self::responses(&at(0.0))?;
        let ab = Self::responses(&at(1.0 / g))?;
        let e = Engine::new(model)?;
        let captures_per_period = e.n_cycles as i64 * e.s.t / e.s.p;
        let responses = a
            .into_iter()
            .zip(ab)
            .map(|(ra, rab)| {
                ra.into_iter()
                    .zip(rab)
                    .map(|((n, va), (_, vab))| (n, va, vab))
                    .collect()
            })
            .collect();
        Ok(LoopKernel {
            responses,
            captures_per_period,
            n_cycles: e.n_cycles as i64,
            k0: e.k0,
            gain: g,
        })
    }

    /// The observations' responses to a unit command at each cycle of one common period.
    fn responses(model: &LoopModel) -> Result<Vec<Vec<(i64, f64)>>> {
        let e = Engine::new(model)?;
        let pl = &model.plant;
        let t = pl.cycle_s;
        let observer = match desired(model)?.source {
            PoseSource::Observer(m) => m.time_constant_s + m.dead_time_cycles as f64 * t,
            _ => 0.0,
        };
        let lags = pl.filter_time_constant_s + pl.loop_time_constant_s + observer;
        // Long enough for the lags to decay by e^-40 and the delays to pass.
        let span = e.s.delay.abs() + e.s.shift.abs();
        let h = pl.dead_time_cycles
            + 4
            + (40.0 * lags / t).ceil() as usize
            + (span / e.s.t) as usize
            + 2 * e.n_cycles;
        if h.saturating_mul(e.n_cycles) > 20_000_000 {
            return Err(invalid(
                "loop state",
                h as f64,
                "the loop's memory is too long to measure its kernel (lags far longer than the cycle)",
            ));
        }
        let mut out = Vec::with_capacity(e.n_cycles);
        let (mut scratch, mut subs) = (Vec::new(), Vec::new());
        for phase in 0..e.n_cycles as i64 {
            let mut st = e.zero_state();
            let mut open = Open {
                command: 0.0,
                observations: Vec::new(),
            };
            for k in e.k0..e.k0 + (h + e.n_cycles) as i64 {
                open.command = if k == e.k0 + phase { 1.0 } else { 0.0 };
                e.cycle(&mut st, k, &mut scratch, &mut subs, Some(&mut open));
            }
            // The last period must have decayed.
            let total: f64 = open.observations.iter().map(|(_, v)| v.abs()).sum();
            let tail_from = open
                .observations
                .len()
                .saturating_sub((e.n_cycles as i64 * e.s.t / e.s.p).max(1) as usize);
            let tail: f64 = open.observations[tail_from..]
                .iter()
                .map(|(_, v)| v.abs())
                .sum();
            if tail > 1e-9 * total.max(1e-300) && total > 0.0 {
                return Err(invalid(
                    "loop state",
                    tail / total,
                    "the loop's response to a command did not decay within the window measured",
                ));
            }
            out.push(open.observations);
        }
        Ok(out)
    }

    /// `(A, A − B)` of capture `n`'s observation for a command at cycle `m` (the kernel of a
    /// command one period later is the same, one period of captures later).
    fn at(&self, n: i64, m: i64) -> (f64, f64) {
        let phase = (m - self.k0).rem_euclid(self.n_cycles);
        let periods = (m - self.k0 - phase) / self.n_cycles;
        let n = n - periods * self.captures_per_period;
        let r = &self.responses[phase as usize];
        match r.binary_search_by_key(&n, |x| x.0) {
            Ok(i) => (r[i].1, r[i].2),
            Err(_) => (0.0, 0.0),
        }
    }

    /// `γ_G` at κ̂: the largest sum over all commands of the absolute responses of one
    /// observation (observations of one class, their capture number modulo a period, share
    /// their kernel up to a shift).
    fn gain(&self, kappa: f64) -> f64 {
        let c = kappa * self.gain;
        let classes = self.captures_per_period.max(1);
        let mut sums = vec![0.0; classes as usize];
        for r in &self.responses {
            for &(n, va, vab) in r {
                sums[n.rem_euclid(classes) as usize] += ((1.0 - c) * va + c * vab).abs();
            }
        }
        sums.into_iter().fold(0.0, f64::max)
    }
}

/// A candidate's loop as the certificate bounds it.
enum CandidateLoop {
    /// Probed on the law's schedule at rest ([`Composite`]).
    Probed(Composite),
    /// A candidate that reads the reference's path ([`Predictor::uses_path`]: its response at
    /// rest is not its response while the reference moves) bounded by the product of its
    /// command weight for each law's eq. 15 weights ([`Predictor::command_gain`], for every
    /// reference motion, times eq. 21's `1 − w`) and `γ_G`: per law, the first.
    Bounded(Vec<f64>),
}

impl CandidateLoop {
    /// The candidate's loop in `model`'s loop (`loop_kernel` its `G`): probed, or bounded if it
    /// reads the path.
    fn new(
        model: &LoopModel,
        loop_kernel: &LoopKernel,
        laws: &[&DesiredModel],
        cand: &mut dyn Predictor,
        c: usize,
    ) -> Result<CandidateLoop> {
        if !cand.uses_path() {
            return Composite::new(model, loop_kernel, laws, cand, c).map(CandidateLoop::Probed);
        }
        let bounds: Option<Vec<f64>> = laws
            .iter()
            .map(|l| {
                cand.command_gain(&super::horizon_coefficients(&l.k_q, l.n_d))
                    .filter(|b| b.is_finite() && *b >= 0.0)
                    .map(|b| b * (1.0 - l.impedance_weight).abs())
            })
            .collect();
        match bounds {
            Some(b) => Ok(CandidateLoop::Bounded(b)),
            None => Err(crate::Error::Candidate {
                name: cand.name().to_owned(),
                value: f64::NAN,
                reason: "it reads the reference's path (its response at rest is not its response) and bounds no gain over the observations",
            }),
        }
    }

    /// The loop gain of law `l` at `κ̂·g = cg`.
    fn gain(&self, l: usize, cg: f64, loop_kernel: &LoopKernel) -> f64 {
        match self {
            CandidateLoop::Probed(k) => k.gain(l, cg),
            CandidateLoop::Bounded(per_law) => per_law[l] * loop_kernel.gain(cg / loop_kernel.gain),
        }
    }
}

/// The worst candidate's loop gain over the `laws` laws at `κ̂·g = cg`, and its index.
fn worst_of(
    loops: &[CandidateLoop],
    laws: usize,
    loop_kernel: &LoopKernel,
    cg: f64,
) -> (f64, usize) {
    let mut w = (0.0f64, 0usize);
    for (j, k) in loops.iter().enumerate() {
        for l in 0..laws {
            let v = k.gain(l, cg, loop_kernel);
            if v > w.0 {
                w = (v, j);
            }
        }
    }
    w
}

/// `n` numbers in [−0.5, 0.5) from `seed` (xorshift; the same every run).
fn uniform(mut seed: u64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|_| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        })
        .collect()
}

fn desired(model: &LoopModel) -> Result<&DesiredModel> {
    match &model.law {
        LawModel::Desired(d) => Ok(d),
        LawModel::Pd { .. } => Err(invalid(
            "law",
            0.0,
            "a switched predictor belongs to the desired-pose law",
        )),
    }
}

/// A candidate run on the law's schedule: the used observations in delivery order, each
/// `(delivery cycle, capture number, stamp)`, over `cycles` cycles, and the commands of every
/// law in `laws` from the candidate's predictions (component `c`).
struct Probe<'a> {
    timeline: Vec<(i64, i64, i64)>,
    cycles: usize,
    t: i64,
    c: usize,
    laws: &'a [&'a DesiredModel],
    horizon: Vec<[f64; 3]>,
    values: Vec<f64>,
}

impl<'a> Probe<'a> {
    fn new(e: &Engine, cycles: usize, c: usize, laws: &'a [&'a DesiredModel]) -> Self {
        let mut timeline = Vec::new();
        for k in 0..cycles as i64 {
            for n in e.s.delivered_by(k - 1).max(0)..e.s.delivered_by(k) {
                if e.s.used(n) {
                    timeline.push((k, n, e.s.stamp(n)));
                }
            }
        }
        let n = laws.first().map_or(0, |l| l.n_d) + 1;
        Probe {
            timeline,
            cycles,
            t: e.s.t,
            c,
            laws,
            horizon: vec![[0.0; 3]; n],
            values: vec![0.0; n],
        }
    }

    /// From cycle `from` on (the candidate as it stands), the commands of every law,
    /// `out[(k − from)·laws + l]`, for observation values `input(index, capture number)`.
    fn run(
        &mut self,
        cand: &mut dyn Predictor,
        from: usize,
        input: &dyn Fn(usize, i64) -> f64,
        out: &mut Vec<f64>,
    ) {
        out.clear();
        let c = self.c;
        let mut i = self.timeline.partition_point(|x| x.0 < from as i64);
        for k in from as i64..self.cycles as i64 {
            while i < self.timeline.len() && self.timeline[i].0 == k {
                let mut o = [0.0; 3];
                o[c] = input(i, self.timeline[i].1);
                cand.observe(&Observation::at(self.timeline[i].2, o));
                i += 1;
            }
            let have = cand.predict(k * self.t, self.t, &mut self.horizon);
            for law in self.laws {
                out.push(if have {
                    for (v, h) in self.values.iter_mut().zip(&self.horizon) {
                        *v = h[c];
                    }
                    law.command(&mut self.values).0
                } else {
                    0.0
                });
            }
        }
    }

    /// One cycle `k` of `cand` with zero observations (those delivered at `k`, then the
    /// prediction); whether it predicted anything but zero.
    fn step_zero(&mut self, cand: &mut dyn Predictor, k: usize) -> bool {
        let lo = self.timeline.partition_point(|x| x.0 < k as i64);
        for x in self.timeline[lo..].iter().take_while(|x| x.0 == k as i64) {
            cand.observe(&Observation::at(x.2, [0.0; 3]));
        }
        cand.predict(k as i64 * self.t, self.t, &mut self.horizon)
            && self.horizon.iter().flatten().any(|v| *v != 0.0)
    }
}

/// One candidate's loop `Q_j∘G` from the commands back to the commands in its periodic steady
/// state, measured on the law's schedule from the candidate's reset: the responses of the
/// commands of law `l` to a unit command at each phase of one common period of cycle and sensor
/// (`N` cycles), through `A` and through `A − B`. In the steady state a command one period
/// later has the same response one period later, so these `N` responses are the whole kernel.
struct Composite {
    /// Cycles per common period, `N`.
    period: usize,
    /// `resp[l][p][j]`: `(A, A − B)` of law `l`'s command `j` cycles after a unit command at
    /// phase `p`.
    resp: Vec<Vec<Vec<(f64, f64)>>>,
}

impl Composite {
    /// Runs candidate `cand` on component `c` (checked linear, settled and within its
    /// memory; the window doubles up to [`MAX_PROBE_S`] until it is).
    fn new(
        model: &LoopModel,
        loop_kernel: &LoopKernel,
        laws: &[&DesiredModel],
        cand: &mut dyn Predictor,
        c: usize,
    ) -> Result<Composite> {
        let e = Engine::new(model)?;
        let name = cand.name().to_owned();
        let fail = |value: f64, reason: &'static str| crate::Error::Candidate {
            name: name.clone(),
            value,
            reason,
        };
        let period = e.n_cycles;
        let mut window_s = 4.0f64;
        loop {
            let cycles = (window_s / model.plant.cycle_s).ceil() as usize;
            if cycles < 16 * period {
                if window_s * 2.0 > MAX_PROBE_S {
                    return Err(fail(
                        period as f64,
                        "the common period of cycle and sensor is too long for the longest probe",
                    ));
                }
                window_s *= 2.0;
                continue;
            }
            let probe = Probe::new(&e, cycles, c, laws);
            if probe.timeline.len() < 2 {
                return Err(invalid(
                    "sensor period",
                    e.s.p as f64 * 1e-6,
                    "fewer than two observations in the probe window",
                ));
            }
            let mut w = Window::new(probe, cand, cycles, period, &fail)?;
            let (resp, later) = w.responses(cand, loop_kernel, laws.len());
            w.check_linear(cand, loop_kernel, &resp, &fail)?;
            cand.reset();
            let (drift, long, total) = settling(&resp, &later, w.len, period);
            if drift <= STEADY * total / period as f64 && long <= 1e-9 * total {
                return Ok(Composite { period, resp });
            }
            if window_s * 2.0 > MAX_PROBE_S {
                return Err(if long > 1e-9 * total {
                    fail(long / total, "its memory is longer than the longest probe")
                } else {
                    fail(
                        drift / total,
                        "it has not settled to a periodic steady state within the longest probe",
                    )
                });
            }
            window_s *= 2.0;
        }
    }

    /// The steady loop gain of law `l` through this candidate at `κ̂·g = cg`: the largest sum
    /// over all past commands of the absolute response of one command (a row of `Q_j∘G`),
    /// widened by the tolerance of the steady-state check.
    fn gain(&self, l: usize, cg: f64) -> f64 {
        let n = self.period;
        let mut worst = 0.0f64;
        for q in 0..n {
            // Row phase q: the command j cycles back has phase (q − j) mod N.
            let mut sum = 0.0;
            for j in 0..self.resp[l][0].len() {
                let p = (q + n - j % n) % n;
                if let Some(&(a, ab)) = self.resp[l][p].get(j) {
                    sum += ((1.0 - cg) * a + cg * ab).abs();
                }
            }
            worst = worst.max(sum);
        }
        worst * (1.0 + STEADY)
    }
}

/// Relative change of the largest row sum from one period to the next below which the
/// candidate's loop counts as settled (and by which its gain is widened).
const STEADY: f64 = 1e-6;

/// Whether `cand`'s commands for the sum of two random observation sequences are the sum of
/// its commands for each, over 2 s of `model`'s schedule (a necessary condition of linearity,
/// cheap; [`Composite::new`] checks it again on the kernel).
fn superposes(
    model: &LoopModel,
    law: &DesiredModel,
    cand: &mut dyn Predictor,
    c: usize,
) -> Result<()> {
    let e = Engine::new(model)?;
    let cycles = (2.0 / model.plant.cycle_s).ceil() as usize;
    let laws = [law];
    let mut probe = Probe::new(&e, cycles, c, &laws);
    let n = (e.s.delivered_by(cycles as i64) + 1).max(0) as usize;
    let (x, y) = (
        uniform(0x2545_f491_4f6c_dd1d, n),
        uniform(0x9e37_79b9_7f4a_7c15, n),
    );
    let mut run = |input: &dyn Fn(usize, i64) -> f64| {
        let mut out = Vec::with_capacity(cycles);
        cand.reset();
        probe.run(cand, 0, input, &mut out);
        out
    };
    let rx = run(&|_, n| x[n as usize]);
    let ry = run(&|_, n| y[n as usize]);
    let rxy = run(&|_, n| x[n as usize] + y[n as usize]);
    cand.reset();
    let scale = rx
        .iter()
        .chain(&ry)
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(1e-12);
    let worst = (0..rx.len())
        .map(|k| (rxy[k] - rx[k] - ry[k]).abs() / scale)
        .fold(0.0, f64::max);
    if worst <= 1e-7 {
        Ok(())
    } else {
        Err(crate::Error::Candidate {
            name: cand.name().to_owned(),
            value: worst,
            reason: "its commands for the sum of two observation sequences are not the sum of its commands for each (not linear)",
        })
    }
}

/// `γ_G` of `model` at its κ̂: the ℓ∞ gain from the command to the observations. Zero when
/// the observations do not depend on the motion at all (κ̂ = κ, exact stamps, every capture on
/// a cycle instant): then no candidate closes a loop and the law is stable whatever its
/// candidates, at no cost (plant margins use it).
pub fn command_gain(model: &LoopModel) -> Result<f64> {
    Ok(LoopKernel::new(model)?.gain(model.law.kappa()))
}

/// The unknown delay a stable switched law tolerates (the true captures earlier than their
/// stamps; stamps and arrivals as before, so the candidates see the same schedule; only G
/// changes), ms: doubling from 1 ms, then bisected to 10 %, capped at
/// [`super::DELAY_SEARCH_MS`]. `cg` is κ̂ times the command gain.
fn switched_delay_margin(
    first: &LoopModel,
    laws: &[&DesiredModel],
    candidates: &mut [Box<dyn Predictor>],
    c: usize,
    cg: f64,
) -> Result<f64> {
    let mut stable_with = |ms: f64| -> Result<bool> {
        let m = super::with_unknown_delay(first, (ms * 1e6).round() as i64);
        let lk = LoopKernel::new(&m)?;
        for cand in candidates.iter_mut() {
            let k = CandidateLoop::new(&m, &lk, laws, cand.as_mut(), c)?;
            if (0..laws.len()).any(|l| k.gain(l, cg, &lk) >= 1.0) {
                return Ok(false);
            }
        }
        Ok(true)
    };
    let mut good = 0.0f64;
    let mut next = 1.0f64;
    Ok(loop {
        if next > super::DELAY_SEARCH_MS {
            break super::DELAY_SEARCH_MS;
        }
        if !stable_with(next)? {
            let mut bad = next;
            while bad - good > 0.1 * bad.max(1.0) {
                let mid = 0.5 * (good + bad);
                if stable_with(mid)? {
                    good = mid;
                } else {
                    bad = mid;
                }
            }
            break good;
        }
        good = next;
        next *= 2.0;
    })
}

/// Certifies `models` (desired-pose laws of one component `c` on one sensor timing and
/// plant, differing in their feedforward or eq. 21 weight: a law's joints; their predictor
/// field ignored) with a predictor that switches among `candidates` (see the module docs); the
/// certificate of the worst; with `delay_margin`, also the unknown delay it tolerates (each step
/// of that search a whole certificate).
pub fn certify_switched(
    models: &[LoopModel],
    candidates: &mut [Box<dyn Predictor>],
    c: usize,
    delay_margin: bool,
) -> Result<SwitchedCertificate> {
    let Some(first) = models.first() else {
        return Err(invalid("models", 0.0, "no loop to certify"));
    };
    let laws: Vec<&DesiredModel> = models.iter().map(desired).collect::<Result<_>>()?;
    if models.iter().any(|m| {
        m.sensor != first.sensor
            || m.plant != first.plant
            || m.law.kappa() != first.law.kappa()
            || desired(m).is_ok_and(|d| d.n_d != laws[0].n_d || d.source != laws[0].source)
    }) {
        return Err(invalid(
            "models",
            models.len() as f64,
            "certified together only on one sensor timing, plant, κ̂, pose source and horizon",
        ));
    }
    // A cheap test of every probed candidate first, so that a nonlinear one is named at once.
    for cand in candidates.iter_mut().filter(|c| !c.uses_path()) {
        superposes(first, laws[0], cand.as_mut(), c)?;
    }
    let loop_kernel = LoopKernel::new(first)?;
    let names: Vec<String> = candidates.iter().map(|c| c.name().to_owned()).collect();
    let loops: Vec<CandidateLoop> = candidates
        .iter_mut()
        .map(|cand| CandidateLoop::new(first, &loop_kernel, &laws, cand.as_mut(), c))
        .collect::<Result<_>>()?;
    let g = loop_kernel.gain;
    // The worst candidate and law at κ̂·g = cg.
    let worst = |cg: f64| worst_of(&loops, laws.len(), &loop_kernel, cg);
    let kappa = first.law.kappa();
    let (gain, j) = worst(kappa * g);
    let stable = gain < 1.0;
    let (mut kappa_min, mut kappa_max) = (None, None);
    if stable {
        // The gain is convex in κ̂ (a norm of an affine function): one interval, within
        // which κ̂·g stays in (0, 2) (beyond, even an ideal loop is unstable).
        let edge = |good: f64, bad: f64| {
            let (mut good, mut bad) = (good, bad);
            while (bad - good).abs() > 1e-4 * good.abs().max(bad.abs()).max(1e-9) {
                let mid = 0.5 * (good + bad);
                if worst(mid * g).0 < 1.0 {
                    good = mid;
                } else {
                    bad = mid;
                }
            }
            good
        };
        kappa_min = Some(edge(kappa, 0.0));
        kappa_max = Some(edge(kappa, 2.0 / g));
    }
    let worst_candidate = names[j].clone();
    let command_gain = loop_kernel.gain(kappa);
    drop(loops);
    // Unknown delay: the true captures earlier than their stamps say (stamps and arrivals as
    // before, so the candidates see the same schedule; only G changes): doubling from 1 ms,
    // then bisected to 10 %.
    let delay_margin_ms = if stable && delay_margin {
        Some(switched_delay_margin(
            first,
            &laws,
            candidates,
            c,
            kappa * g,
        )?)
    } else {
        None
    };
    Ok(SwitchedCertificate {
        loop_gain: gain,
        worst_candidate,
        command_gain,
        stable,
        kappa_min,
        kappa_max,
        delay_margin_ms,
    })
}

mod window;
use window::{Window, settling};

#[cfg(test)]
mod tests;
