//! The engine of the certificate: the loop's schedule over one common period of cycle and
//! sensor, its state (law, plant, pending samples) and the monodromy matrix whose spectral
//! radius decides.

use super::*;

pub(super) fn gcd(a: i64, b: i64) -> i64 {
    if b == 0 { a.abs() } else { gcd(b, a % b) }
}

pub(super) fn div_floor(a: i64, b: i64) -> i64 {
    a.div_euclid(b)
}

pub(super) fn div_ceil(a: i64, b: i64) -> i64 {
    -(-a).div_euclid(b)
}

/// The schedule of captures, deliveries and history entries (independent of the state).
pub(super) struct Schedule {
    pub(super) t: i64,
    pub(super) p: i64,
    pub(super) phase: i64,
    pub(super) delay: i64,
    /// Stamp error plus the law's time offset: `t_s = t_n + shift`.
    pub(super) shift: i64,
    /// Newest pose-history entry after the pose of cycle `k` is recorded is at `t_k + lead·T`
    /// (0 for the measured pose and the observer, `k_Δ − 1` for eq. 16's stand-ins, whose
    /// entry of cycle `k` is written after the command).
    pub(super) lead: i64,
    pub(super) ignore_stamp: bool,
}

impl Schedule {
    pub(super) fn capture_time(&self, n: i64) -> i64 {
        self.phase + n * self.p
    }
    pub(super) fn stamp(&self, n: i64) -> i64 {
        self.capture_time(n) + self.shift
    }
    /// Captures with `t_n ≤ t`.
    pub(super) fn captured_by(&self, t: i64) -> i64 {
        div_floor(t - self.phase, self.p) + 1
    }
    /// Captures delivered by cycle `k` (arrival ≤ t_k).
    pub(super) fn delivered_by(&self, k: i64) -> i64 {
        self.captured_by(k * self.t - self.delay)
    }
    /// The cycle that delivers capture `n`.
    pub(super) fn delivery_cycle(&self, n: i64) -> i64 {
        div_ceil(self.capture_time(n) + self.delay, self.t)
    }
    /// Newest history time when cycle `k` forms its observations.
    pub(super) fn newest_entry(&self, k: i64) -> i64 {
        (k + self.lead) * self.t
    }
    /// Whether the law can use capture `n` (its sensing instant is not after the newest pose).
    pub(super) fn used(&self, n: i64) -> bool {
        self.ignore_stamp || self.stamp(n) <= self.newest_entry(self.delivery_cycle(n))
    }
}

/// The state of the linear loop. Every history is newest first.
#[derive(Debug, Clone)]
pub(super) struct State {
    /// `x_c(k − 1 − m)`.
    pub(super) cmd: Vec<f64>,
    pub(super) f: f64,
    pub(super) q: f64,
    /// Pose history values, `xh[m]` at `newest − m·T`.
    pub(super) xh: Vec<f64>,
    /// Captured, not yet delivered (oldest first).
    pub(super) pending: Vec<f64>,
    /// Used observations, newest first, and their capture numbers.
    pub(super) obs: Vec<f64>,
    /// Eq. 1: previous sample value (eq. 1 only; a state the law never writes would count
    /// as an eigenvalue 1).
    pub(super) y_prev: Vec<f64>,
    /// Eq. 1 per cycle: the newest sample value.
    pub(super) y_new: Vec<f64>,
    /// Observer value (observer only).
    pub(super) ob: Vec<f64>,
}

impl State {
    pub(super) fn flatten(&self, out: &mut Vec<f64>) {
        out.clear();
        out.extend_from_slice(&self.cmd);
        out.push(self.f);
        out.push(self.q);
        out.extend_from_slice(&self.xh);
        out.extend_from_slice(&self.pending);
        out.extend_from_slice(&self.obs);
        out.extend_from_slice(&self.y_prev);
        out.extend_from_slice(&self.y_new);
        out.extend_from_slice(&self.ob);
    }
}

/// The analysed loop with its buffer sizes.
pub(super) struct Engine<'m> {
    pub(super) m: &'m LoopModel,
    pub(super) s: Schedule,
    pub(super) n_cycles: usize,
    pub(super) k0: i64,
    pub(super) len_cmd: usize,
    pub(super) len_xh: usize,
    pub(super) len_obs: usize,
    pub(super) alpha_f: f64,
    pub(super) alpha_p: f64,
    pub(super) alpha_o: f64,
    pub(super) d_obs: usize,
}

impl<'m> Engine<'m> {
    pub(super) fn new(m: &'m LoopModel) -> Result<Self> {
        let pl = &m.plant;
        let t = (pl.cycle_s * 1e9).round() as i64;
        let sen = &m.sensor;
        check_model(m, t)?;
        let period = t / gcd(t, sen.period_ns) * sen.period_ns;
        let n_cycles = (period / t) as usize;
        if n_cycles > MAX_PERIOD_CYCLES {
            return Err(invalid(
                "sensor period",
                sen.period_ns as f64 * 1e-6,
                "cycle and sensor period have no common period within 2000 cycles: round the period (ms) so that the two share one",
            ));
        }
        let (s, d_obs, alpha_o, k_delta) = schedule(m, t);
        let shift = s.shift;
        // Far enough from the start that every history is in steady state.
        let k0 =
            (n_cycles as i64) * (1 + (sen.delay_ns.abs() + shift.abs() + 4 * period) / period) + 64;
        let (back, obs_need) = history_needs(m, &s, k0, n_cycles)?;
        let pd = matches!(m.law, LawModel::Pd { .. });
        let len_xh = if pd { 0 } else { (back.max(0) as usize) + 3 };
        let len_cmd = pl.dead_time_cycles.max(d_obs).max(k_delta) + 2;
        let len_obs = if pd { 0 } else { obs_need };
        let pending_max = (sen.delay_ns / sen.period_ns) as usize + 2;
        if len_cmd + len_xh + len_obs + pending_max + 4 > MAX_STATE {
            return Err(invalid(
                "loop state",
                (len_cmd + len_xh + len_obs) as f64,
                "too many cycles of history to analyse (delay, k_Δ or eq. 19's window too long)",
            ));
        }
        let h = pl.cycle_s / pl.substeps as f64;
        Ok(Engine {
            m,
            s,
            n_cycles,
            k0,
            len_cmd,
            len_xh,
            len_obs,
            alpha_f: alpha(pl.filter_time_constant_s, h),
            alpha_p: alpha(pl.loop_time_constant_s, h),
            alpha_o,
            d_obs,
        })
    }

    pub(super) fn zero_state(&self) -> State {
        let pd = matches!(self.m.law, LawModel::Pd { .. });
        let per_cycle = matches!(
            self.m.law,
            LawModel::Pd {
                per_cycle: true,
                ..
            }
        );
        let observer = matches!(
            self.m.law,
            LawModel::Desired(DesiredModel {
                source: PoseSource::Observer(_),
                ..
            })
        );
        let pending = (self.s.delivered_by(self.k0 - 1)..self.s.captured_by(self.k0 * self.s.t))
            .map(|_| 0.0)
            .collect();
        State {
            cmd: vec![0.0; self.len_cmd],
            f: 0.0,
            q: 0.0,
            xh: vec![0.0; self.len_xh],
            pending,
            obs: vec![0.0; self.len_obs],
            y_prev: vec![0.0; usize::from(pd)],
            y_new: vec![0.0; usize::from(per_cycle)],
            ob: vec![0.0; usize::from(observer)],
        }
    }

    pub(super) fn unflatten(&self, v: &[f64], st: &mut State) {
        let mut i = 0;
        let mut take = |dst: &mut [f64]| {
            dst.copy_from_slice(&v[i..i + dst.len()]);
            i += dst.len();
        };
        take(&mut st.cmd);
        let mut two = [0.0; 2];
        take(&mut two);
        st.f = two[0];
        st.q = two[1];
        take(&mut st.xh);
        take(&mut st.pending);
        take(&mut st.obs);
        take(&mut st.y_prev);
        take(&mut st.y_new);
        take(&mut st.ob);
    }

    /// `X(t)` from the pose history at cycle `k` (linear between entries).
    pub(super) fn pose_at(&self, st: &State, k: i64, t_s: i64) -> f64 {
        if self.s.ignore_stamp {
            return st.xh[0];
        }
        let t = self.s.t;
        let newest = self.s.newest_entry(k);
        let back = (newest - t_s) as f64 / t as f64;
        let m = back.floor().max(0.0) as usize;
        let w = back - m as f64;
        let a = st.xh[m.min(self.len_xh - 1)];
        let b = st.xh[(m + 1).min(self.len_xh - 1)];
        a + w * (b - a)
    }

    /// Observation value at `t` as the law's track interpolates it (linear between
    /// observations, extrapolated from the newest two after the newest).
    pub(super) fn track_at(&self, st: &State, newest_n: i64, t: i64) -> f64 {
        // Used observations, newest first: their capture numbers.
        let mut n = newest_n;
        let mut slot = 0usize;
        let mut prev: Option<(usize, i64)> = None;
        while slot < self.len_obs {
            if self.s.used(n) {
                let ts = self.s.stamp(n);
                if ts <= t {
                    // Bracket: this one and the newer one (or the two newest when t is after
                    // the newest).
                    return match prev {
                        Some((ps, pn)) => {
                            let (t0, t1) = (ts as f64, self.s.stamp(pn) as f64);
                            let w = (t as f64 - t0) / (t1 - t0);
                            st.obs[slot] + w * (st.obs[ps] - st.obs[slot])
                        }
                        None => {
                            // After the newest: extrapolate from the newest two.
                            let mut m = n - 1;
                            while !self.s.used(m) {
                                m -= 1;
                            }
                            if self.len_obs < 2 {
                                return st.obs[0];
                            }
                            let (t0, t1) = (self.s.stamp(m) as f64, ts as f64);
                            let w = (t as f64 - t0) / (t1 - t0);
                            st.obs[1] + w * (st.obs[0] - st.obs[1])
                        }
                    };
                }
                prev = Some((slot, n));
                slot += 1;
            }
            n -= 1;
        }
        // Older than the stored window: the oldest value (sized so that this does not occur).
        st.obs[self.len_obs - 1]
    }

    /// Newest used capture delivered by cycle `k`.
    pub(super) fn newest_used(&self, k: i64) -> i64 {
        let mut n = self.s.delivered_by(k) - 1;
        while !self.s.used(n) {
            n -= 1;
        }
        n
    }

    /// One cycle `k` of the law and the plant; with `open`, the command is given instead of
    /// the law's and the observations formed are recorded (the loop cut at the command).
    pub(super) fn cycle(
        &self,
        st: &mut State,
        k: i64,
        scratch: &mut Vec<f64>,
        subs: &mut Vec<f64>,
        mut open: Option<&mut Open>,
    ) {
        let law = &self.m.law;
        let g = self.m.sensor.gain * law.kappa();
        let source = match law {
            LawModel::Desired(d) => Some(d.source),
            LawModel::Pd { .. } => None,
        };
        // 1. The pose of this cycle enters the history.
        match source {
            Some(PoseSource::Measured | PoseSource::MeasuredIgnoringStamp) => {
                st.xh.rotate_right(1);
                st.xh[0] = st.q;
            }
            Some(PoseSource::Observer(_)) => {
                st.xh.rotate_right(1);
                st.xh[0] = st.ob[0];
            }
            _ => {}
        }
        // 2. Deliveries, oldest first.
        let mut c = self.deliver(st, k, g, open.as_deref_mut());
        // 3.–5. Desired values over the horizon and the command.
        if let LawModel::Pd {
            kp,
            kd,
            per_cycle: true,
            ..
        } = law
        {
            let y = st.y_new[0];
            c -= g * (kp * y + kd * (y - st.y_prev[0]));
            st.y_prev[0] = y;
        }
        let (x_c, x_d0) = match (law, open) {
            (_, Some(open)) => (open.command, open.command),
            (LawModel::Pd { .. }, None) => (c, c),
            (LawModel::Desired(d), None) => {
                self.predict(st, k, d, scratch, subs);
                d.command(scratch)
            }
        };
        st.cmd.rotate_right(1);
        st.cmd[0] = x_c;
        match source {
            Some(PoseSource::Commanded { .. }) => {
                st.xh.rotate_right(1);
                st.xh[0] = x_c;
            }
            Some(PoseSource::Desired { .. }) => {
                st.xh.rotate_right(1);
                st.xh[0] = x_d0;
            }
            Some(PoseSource::Observer(_)) => {
                st.ob[0] += self.alpha_o * (st.cmd[self.d_obs] - st.ob[0]);
            }
            _ => {}
        }
        // 6. The plant through (t_k, t_k+1], captures on its sub-step trajectory.
        self.advance_plant(st, k, subs);
    }

    /// The samples delivered at cycle `k`, oldest first: eq. 1's correction of the last
    /// command (returned), or the desired-pose law's observations (eq. 18).
    fn deliver(&self, st: &mut State, k: i64, g: f64, mut open: Option<&mut Open>) -> f64 {
        let law = &self.m.law;
        let (lo, hi) = (self.s.delivered_by(k - 1), self.s.delivered_by(k));
        let mut c = st.cmd[0];
        for n in lo..hi {
            let y = st.pending.remove(0);
            match law {
                LawModel::Pd {
                    per_cycle: true, ..
                } => st.y_new[0] = y,
                LawModel::Pd { kp, kd, .. } => {
                    c -= g * (kp * y + kd * (y - st.y_prev[0]));
                    st.y_prev[0] = y;
                }
                LawModel::Desired(_) => {
                    if self.s.used(n) {
                        let o = self.pose_at(st, k, self.s.stamp(n)) - g * y;
                        st.obs.rotate_right(1);
                        st.obs[0] = o;
                        if let Some(open) = open.as_deref_mut() {
                            open.observations.push((n, o));
                        }
                    }
                }
            }
        }
        c
    }

    /// The predicted object over the horizon `k..=k + n_d` into `scratch` (hold or eq. 19).
    fn predict(
        &self,
        st: &State,
        k: i64,
        d: &DesiredModel,
        scratch: &mut Vec<f64>,
        subs: &mut Vec<f64>,
    ) {
        let t = self.s.t;
        let n = d.n_d + 1;
        scratch.clear();
        let newest = self.newest_used(k);
        match &d.predictor {
            PredictorModel::Hold => scratch.resize(n, st.obs[0]),
            PredictorModel::Extrapolate {
                latency_cycles,
                k: coeffs,
            } => {
                let base = (k - *latency_cycles as i64) * t;
                let n_p = coeffs.iter().map(Vec::len).max().unwrap_or(0);
                let g0 = self.track_at(st, newest, base);
                subs.clear();
                for j in 1..=n_p {
                    subs.push(self.track_at(st, newest, base - j as i64 * t));
                }
                let last = coeffs.len() - 1;
                for i in 0..n {
                    let row = &coeffs[i.min(last)];
                    let mut v = g0;
                    for (j, kij) in row.iter().enumerate() {
                        v += kij * (g0 - subs[j]);
                    }
                    scratch.push(v);
                }
            }
        }
    }

    /// The plant through `(t_k, t_k+1]` in sub-steps, and the captures on its trajectory.
    fn advance_plant(&self, st: &mut State, k: i64, subs: &mut Vec<f64>) {
        let t = self.s.t;
        let u = st.cmd[self.m.plant.dead_time_cycles];
        let sub = self.m.plant.substeps;
        subs.clear();
        subs.push(st.q);
        for _ in 0..sub {
            st.f += self.alpha_f * (u - st.f);
            st.q += self.alpha_p * (st.f - st.q);
            subs.push(st.q);
        }
        let (t_k, t_next) = (k * t, (k + 1) * t);
        for n in self.s.captured_by(t_k)..self.s.captured_by(t_next) {
            let frac = (self.s.capture_time(n) - t_k) as f64 / t as f64;
            let x = frac * sub as f64;
            let i = (x.floor() as usize).min(sub - 1);
            let w = x - i as f64;
            st.pending.push(subs[i] + w * (subs[i + 1] - subs[i]));
        }
    }

    /// The monodromy matrix over one common period.
    pub(super) fn monodromy(&self) -> nalgebra::DMatrix<f64> {
        let mut st = self.zero_state();
        let mut v = Vec::new();
        st.flatten(&mut v);
        let n = v.len();
        let mut m = nalgebra::DMatrix::<f64>::zeros(n, n);
        let (mut scratch, mut subs) = (Vec::new(), Vec::new());
        let mut basis = vec![0.0; n];
        for col in 0..n {
            basis.fill(0.0);
            basis[col] = 1.0;
            self.unflatten(&basis, &mut st);
            for k in self.k0..self.k0 + self.n_cycles as i64 {
                self.cycle(&mut st, k, &mut scratch, &mut subs, None);
            }
            st.flatten(&mut v);
            debug_assert_eq!(v.len(), n);
            for (row, x) in v.iter().enumerate() {
                m[(row, col)] = *x;
            }
        }
        m
    }
}

/// The loop model's values the analysis needs in range: cycle, sub-steps, time constants,
/// sensor period and delay, gains, at most 64 samples per cycle.
fn check_model(m: &LoopModel, t: i64) -> Result<()> {
    let (pl, sen) = (&m.plant, &m.sensor);
    if t <= 0 {
        return Err(invalid(
            "cycle",
            pl.cycle_s,
            "must be positive (at least 1 ns)",
        ));
    }
    if pl.substeps == 0 || pl.substeps > 1000 {
        return Err(invalid(
            "substeps",
            pl.substeps as f64,
            "must be in 1..=1000",
        ));
    }
    if !(pl.filter_time_constant_s >= 0.0 && pl.loop_time_constant_s >= 0.0) {
        return Err(invalid(
            "plant time constant",
            pl.filter_time_constant_s.min(pl.loop_time_constant_s),
            "must be ≥ 0",
        ));
    }
    if sen.period_ns <= 0 || sen.delay_ns < 0 {
        return Err(invalid(
            "sensor period / delay",
            sen.period_ns as f64,
            "the period must be positive and the delay ≥ 0",
        ));
    }
    if !(sen.gain.is_finite() && m.law.kappa().is_finite()) {
        return Err(invalid(
            "gain",
            sen.gain,
            "κ̂ and the sensor gain must be finite",
        ));
    }
    if sen.period_ns.saturating_mul(64) < t {
        return Err(invalid(
            "sensor period",
            sen.period_ns as f64 * 1e-6,
            "more than 64 samples per cycle: a law sees only the newest; give the period it delivers at",
        ));
    }
    Ok(())
}

/// The sample schedule of the law's pose source, and the observer's dead time and gain and
/// `k_Δ` (`(schedule, d_obs, alpha_o, k_delta)`).
fn schedule(m: &LoopModel, t: i64) -> (Schedule, usize, f64, usize) {
    let (pl, sen) = (&m.plant, &m.sensor);
    let (shift, lead, ignore_stamp, d_obs, alpha_o, k_delta) = match &m.law {
        LawModel::Pd { .. } => (0, 0, false, 0, 0.0, 0),
        LawModel::Desired(d) => {
            let shift = sen.stamp_error_ns + d.time_offset_ns;
            match d.source {
                PoseSource::Measured => (shift, 0, false, 0, 0.0, 0),
                PoseSource::MeasuredIgnoringStamp => (shift, 0, true, 0, 0.0, 0),
                PoseSource::Commanded { k_delta } | PoseSource::Desired { k_delta } => {
                    (shift, k_delta as i64 - 1, false, 0, 0.0, k_delta)
                }
                PoseSource::Observer(m) => {
                    (shift, 0, false, m.dead_time_cycles, m.alpha(pl.cycle_s), 0)
                }
            }
        }
    };
    let s = Schedule {
        t,
        p: sen.period_ns,
        phase: sen.phase_ns,
        delay: sen.delay_ns,
        shift,
        lead,
        ignore_stamp,
    };
    (s, d_obs, alpha_o, k_delta)
}

/// How far back the pose history and how many used observations the law reads in one period
/// from `k0` (`(back cycles, observations)`); refused if no sample is ever usable.
fn history_needs(m: &LoopModel, s: &Schedule, k0: i64, n_cycles: usize) -> Result<(i64, usize)> {
    let t = s.t;
    let shift = s.shift;
    // Pose history: back to the oldest sensing instant read in a period, plus the
    // interpolation neighbour.
    let mut back = 0i64;
    let (mut obs_need, mut any) = (1usize, false);
    for k in k0..k0 + n_cycles as i64 {
        let hi = s.delivered_by(k);
        let lo = s.delivered_by(k - 1);
        for n in lo..hi {
            if s.used(n) {
                any = true;
                back = back.max(div_ceil(s.newest_entry(k) - s.stamp(n), t));
            }
        }
        if let LawModel::Desired(DesiredModel {
            predictor:
                PredictorModel::Extrapolate {
                    latency_cycles,
                    k: coeffs,
                },
            ..
        }) = &m.law
        {
            let n_p = coeffs.iter().map(Vec::len).max().unwrap_or(0) as i64;
            let oldest_query = (k - *latency_cycles as i64 - n_p) * t;
            // Used observations at or after the oldest query, plus the one below it.
            let newest_n = hi - 1;
            let mut count = 0usize;
            let mut n = newest_n;
            while n >= newest_n - 100_000 {
                if s.used(n) {
                    count += 1;
                    if s.stamp(n) <= oldest_query && count >= 2 {
                        break;
                    }
                }
                n -= 1;
            }
            obs_need = obs_need.max(count + 1);
        }
    }
    if !any && !matches!(m.law, LawModel::Pd { .. }) {
        return Err(invalid(
            "sensing instant",
            shift as f64 * 1e-6,
            "no sample is ever usable: every sensing instant lies after the newest pose the law has when the sample arrives",
        ));
    }
    Ok((back, obs_need))
}

/// Largest eigenvalue magnitude of a square matrix, as the limit `‖Mᵏ‖^(1/k)` (Gelfand) by
/// repeated squaring with normalisation, `k = 2⁶⁰`. Unlike a QR eigenvalue iteration this cannot
/// stall on the equal-modulus eigenvalue sets delayed loops produce, and a Jordan block of size
/// `n` biases it by only `(n − 1)·ln k / k`.
pub(super) fn matrix_radius(mut m: nalgebra::DMatrix<f64>) -> f64 {
    if m.nrows() == 0 {
        return 0.0;
    }
    if m.iter().any(|v| !v.is_finite()) {
        return f64::INFINITY;
    }
    let mut log_rho = 0.0;
    let mut weight = 1.0;
    for _ in 0..=60 {
        let c = m.amax();
        if c == 0.0 {
            return 0.0;
        }
        m /= c;
        log_rho += weight * c.ln();
        weight *= 0.5;
        m = &m * &m;
    }
    log_rho.exp()
}
