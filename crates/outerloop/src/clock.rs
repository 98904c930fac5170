//! Mapping a sensor's time stamps onto the controller's clock.
//!
//! The method is stable "as long as the time instant of sensing is known" (eq. 12). A sensor
//! on another clock (a ROS 2 node's `header.stamp`, a camera's own counter) stamps its capture
//! instant `s` on *its* clock; the controller receives the sample at `r` on *its* clock. With the
//! sensor clock running at rate `1 + ε` and offset `θ`,
//!
//! ```text
//! r − s = θ + ε·s + d,     d ≥ d_min ≥ 0   (d: capture-to-reception latency)
//! ```
//!
//! so the points `(s, r − s)` lie above a straight line, the *lower envelope*, whose height is
//! `θ + d_min` and whose slope is the drift `ε`. [`ClockAligner`] keeps the last
//! [`ClockAligner::WINDOW`] points and fits that line as a linear programme: the highest line
//! below every point at the window's mean stamp (Moon, Skelly & Towsley's skew estimator),
//! which is the edge of the points' lower convex hull spanning the mean. Until the stamps span
//! [`ClockAligner::MIN_SPAN_NS`] the drift cannot be told and the envelope is flat (the least
//! `r − s` so far), so the aligner maps from its `settle`-th sample on. A capture instant is
//! then `s + envelope(s) − d_min` on the controller's clock.
//!
//! **What cannot be known:** one-way time stamps cannot tell a clock offset from a constant
//! latency. `d_min` — the least capture-to-reception time (exposure and processing for a camera,
//! filtering for a force sensor, transport) — is declared by the user; an error in it is a
//! constant error in every capture instant, which is exactly the time offset Δt of eq. 13 that
//! `outerloop::calibrate` identifies from a run over a static object. What the aligner
//! guarantees is the rest: after it settles, the mapped instant is within the envelope's
//! estimation error (a few µs to tens of µs with a few hundred samples of millisecond jitter;
//! see the tests) of `true capture + (d_min,true − d_min,declared)`, whatever the offset and
//! however the clocks drift (tens to hundreds of ppm).
//!
//! Samples stamped in the future (below the envelope by more than [`ClockAligner::FUTURE_NS`])
//! or older than `max_age_ns` are refused and counted, and never enter the fit. A clock that
//! jumps (an NTP step on the sensor's host) shows as [`ClockAligner::JUMP_COUNT`] refused
//! samples in a row that agree with each other: the aligner then starts over.
//!
//! Everything is preallocated at construction; `observe` and `to_local` do not allocate.

use crate::error::{Error, Result};

/// One step of [`ClockAligner::observe`]: what became of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Alignment {
    /// The sample is usable: its capture instant on the local clock, ns.
    Capture(i64),
    /// The aligner has seen fewer than `settle` samples; the sample is learned from, not used.
    Settling,
    /// Stamped after it was received (beyond the tolerance): refused.
    Future,
    /// Older than `max_age_ns` when received: refused.
    Stale,
}

/// The aligner's current estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockEstimate {
    /// Height of the envelope at the newest stamp, `θ + ε·s + d_min` (local − sensor), ns.
    pub offset_ns: f64,
    /// Drift ε of the local clock against the sensor's, parts per million.
    pub drift_ppm: f64,
    /// Median height of the window's points above the envelope (the latency jitter), ns.
    pub jitter_ns: f64,
    /// Points in the window.
    pub samples: usize,
}

/// Counters of refused samples and restarts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClockStats {
    /// Samples used (mapped to a capture instant).
    pub used: u64,
    /// Samples learned from while settling.
    pub settling: u64,
    /// Samples refused as stamped in the future.
    pub future: u64,
    /// Samples refused as too old.
    pub stale: u64,
    /// Restarts after a clock jump.
    pub jumps: u64,
}

/// Online estimate of a sensor clock's offset and drift against the local clock, from the
/// lower envelope of `(stamp, reception − stamp)`. See the module documentation.
#[derive(Debug, Clone)]
pub struct ClockAligner {
    min_latency_ns: i64,
    max_age_ns: i64,
    settle: usize,
    /// Ring of `(stamp − origin, reception − stamp)`, s.
    ring: Box<[(f64, f64)]>,
    head: usize,
    len: usize,
    /// Sorted copy and hull, reused.
    scratch: Box<[(f64, f64)]>,
    hull: Box<[(f64, f64)]>,
    origin: Option<i64>,
    /// Envelope `height + slope·(x − at)`, s; valid once fitted.
    line: Option<(f64, f64, f64)>,
    /// Refused-in-a-row run that agrees with itself (offset of its first sample, s).
    jump_run: usize,
    jump_offset: f64,
    newest: f64,
    stats: ClockStats,
}

impl ClockAligner {
    /// Points kept for the fit.
    pub const WINDOW: usize = 512;
    /// Least span of stamps before the drift is fitted (a flat envelope below it), ns.
    pub const MIN_SPAN_NS: i64 = 500_000_000;
    /// How far below the envelope a point may lie before it counts as stamped in the future:
    /// the envelope's own movement between fits, ns.
    pub const FUTURE_NS: i64 = 2_000_000;
    /// Refused samples in a row, agreeing within [`ClockAligner::FUTURE_NS`], that mean the
    /// sensor's clock jumped.
    pub const JUMP_COUNT: usize = 20;

    /// An aligner for a sensor whose least capture-to-reception latency is `min_latency_ns`,
    /// refusing samples older than `max_age_ns`, mapping once `settle` samples (1 to
    /// [`ClockAligner::WINDOW`]) are in.
    pub fn new(min_latency_ns: i64, max_age_ns: i64, settle: usize) -> Result<Self> {
        if min_latency_ns < 0 {
            return Err(Error::InvalidValue {
                field: "min_latency",
                value: min_latency_ns as f64 * 1e-6,
                reason: "must be zero or positive (ms)",
            });
        }
        if max_age_ns <= min_latency_ns {
            return Err(Error::InvalidValue {
                field: "max_age",
                value: max_age_ns as f64 * 1e-6,
                reason: "must exceed the minimum latency (ms)",
            });
        }
        if !(1..=Self::WINDOW).contains(&settle) {
            return Err(Error::InvalidValue {
                field: "settle",
                value: settle as f64,
                reason: "must be in 1..=512 samples",
            });
        }
        let z = vec![(0.0, 0.0); Self::WINDOW].into_boxed_slice();
        Ok(Self {
            min_latency_ns,
            max_age_ns,
            settle,
            ring: z.clone(),
            head: 0,
            len: 0,
            scratch: z.clone(),
            hull: z,
            origin: None,
            line: None,
            jump_run: 0,
            jump_offset: 0.0,
            newest: 0.0,
            stats: ClockStats::default(),
        })
    }

    /// Forgets everything learned (after a reconnect of the sensor, say).
    pub fn reset(&mut self) {
        self.len = 0;
        self.head = 0;
        self.origin = None;
        self.line = None;
        self.jump_run = 0;
    }

    /// Counters so far.
    pub fn stats(&self) -> ClockStats {
        self.stats
    }

    /// The current estimate, once fitted.
    pub fn estimate(&self) -> Option<ClockEstimate> {
        let (h, b, at) = self.line?;
        let mut above = [0.0f64; Self::WINDOW];
        for (i, (x, d)) in self.points().enumerate() {
            above[i] = d - (h + b * (x - at));
        }
        let above = &mut above[..self.len];
        above.sort_unstable_by(f64::total_cmp);
        Some(ClockEstimate {
            offset_ns: (h + b * (self.newest - at)) * 1e9,
            drift_ppm: b * 1e6,
            jitter_ns: above[above.len() / 2] * 1e9,
            samples: self.len,
        })
    }

    fn points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        let start = (self.head + Self::WINDOW - self.len) % Self::WINDOW;
        (0..self.len).map(move |i| self.ring[(start + i) % Self::WINDOW])
    }

    /// The envelope's height at relative stamp `x`, s.
    fn envelope(&self, x: f64) -> Option<f64> {
        self.line.map(|(h, b, at)| h + b * (x - at))
    }

    /// Takes one sample stamped `stamp_ns` on the sensor's clock and received at `received_ns`
    /// on the local clock.
    pub fn observe(&mut self, stamp_ns: i64, received_ns: i64) -> Alignment {
        let origin = *self.origin.get_or_insert(stamp_ns);
        let x = (stamp_ns - origin) as f64 * 1e-9;
        let d = (received_ns - stamp_ns) as f64 * 1e-9;
        if let Some(e) = self.envelope(x) {
            let future = d < e - Self::FUTURE_NS as f64 * 1e-9;
            let stale = d - e + self.min_latency_ns as f64 * 1e-9 > self.max_age_ns as f64 * 1e-9;
            if future || stale {
                // A clock jump: refused samples in a row at one new offset.
                if self.jump_run > 0 && (d - self.jump_offset).abs() < Self::FUTURE_NS as f64 * 1e-9
                {
                    self.jump_run += 1;
                } else {
                    self.jump_run = 1;
                    self.jump_offset = d;
                }
                if self.jump_run >= Self::JUMP_COUNT {
                    self.stats.jumps += 1;
                    self.reset();
                    return self.observe(stamp_ns, received_ns);
                }
                return if future {
                    self.stats.future += 1;
                    Alignment::Future
                } else {
                    self.stats.stale += 1;
                    Alignment::Stale
                };
            }
        }
        self.jump_run = 0;
        self.ring[self.head] = (x, d);
        self.head = (self.head + 1) % Self::WINDOW;
        self.len = (self.len + 1).min(Self::WINDOW);
        self.newest = if self.len == 1 { x } else { self.newest.max(x) };
        self.fit();
        if self.len < self.settle {
            self.stats.settling += 1;
            return Alignment::Settling;
        }
        match self.to_local(stamp_ns) {
            Some(c) => {
                self.stats.used += 1;
                Alignment::Capture(c)
            }
            None => {
                self.stats.settling += 1;
                Alignment::Settling
            }
        }
    }

    fn span(&self) -> (f64, f64) {
        self.points()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (x, _)| {
                (lo.min(x), hi.max(x))
            })
    }

    /// The local instant of a capture stamped `stamp_ns` on the sensor's clock, once fitted.
    pub fn to_local(&self, stamp_ns: i64) -> Option<i64> {
        let origin = self.origin?;
        let x = (stamp_ns - origin) as f64 * 1e-9;
        let e = self.envelope(x)?;
        Some(stamp_ns + (e * 1e9).round() as i64 - self.min_latency_ns)
    }

    /// The inverse of [`ClockAligner::to_local`] without the least latency: the stamp on the
    /// sensor's clock of an event the local clock saw at `local_ns` with the envelope's latency
    /// (for a clock whose messages are sent at their stamps, such as a robot's frames).
    pub fn to_sensor(&self, local_ns: i64) -> Option<i64> {
        let origin = self.origin?;
        let (h, b, at) = self.line?;
        // local = s + h + b·(x − at) with x = (s − origin) in s: solve for x.
        let l = (local_ns - origin) as f64 * 1e-9;
        let x = (l - h + b * at) / (1.0 + b);
        Some(origin + (x * 1e9).round() as i64)
    }

    /// Refits the envelope: the lower hull of the window, and its edge over the mean stamp
    /// (flat at the lowest point while the span is short).
    fn fit(&mut self) {
        let n = self.len;
        let (lo, hi) = self.span();
        if (hi - lo) * 1e9 < Self::MIN_SPAN_NS as f64 {
            let low = self
                .points()
                .fold((0.0, f64::INFINITY), |m, p| if p.1 < m.1 { p } else { m });
            self.line = Some((low.1, 0.0, low.0));
            return;
        }
        let start = (self.head + Self::WINDOW - n) % Self::WINDOW;
        for i in 0..n {
            self.scratch[i] = self.ring[(start + i) % Self::WINDOW];
        }
        let pts = &mut self.scratch[..n];
        pts.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        let mean = pts.iter().map(|p| p.0).sum::<f64>() / n as f64;
        // Andrew's monotone chain, lower half.
        let mut m = 0usize;
        for &p in pts.iter() {
            if m > 0 && self.hull[m - 1].0 == p.0 {
                continue; // same stamp: the lower point came first
            }
            while m >= 2 {
                let (a, b) = (self.hull[m - 2], self.hull[m - 1]);
                let cross = (b.0 - a.0) * (p.1 - a.1) - (b.1 - a.1) * (p.0 - a.0);
                if cross <= 0.0 {
                    m -= 1;
                } else {
                    break;
                }
            }
            self.hull[m] = p;
            m += 1;
        }
        let hull = &self.hull[..m];
        self.line = Some(if m == 1 {
            (hull[0].1, 0.0, hull[0].0)
        } else {
            let j = hull
                .windows(2)
                .position(|w| w[1].0 >= mean)
                .unwrap_or(m - 2);
            let (a, b) = (hull[j], hull[j + 1]);
            ((a.1), (b.1 - a.1) / (b.0 - a.0), a.0)
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sensor clock `offset` ahead and `drift` fast, latency `d_min` + exponential jitter.
    fn run(
        offset_ns: f64,
        drift: f64,
        d_min_ns: i64,
        declared_ns: i64,
        n: usize,
    ) -> (ClockAligner, f64) {
        let mut a = ClockAligner::new(declared_ns, 500_000_000, 64).unwrap();
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut worst: f64 = 0.0;
        for i in 0..n {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            let u = (state >> 11) as f64 / (1u64 << 53) as f64;
            let jitter = -1e6 * (1.0 - u).ln(); // mean 1 ms
            let capture = 1_000_000_000 + i as i64 * 10_000_000; // 100 Hz
            let stamp = (capture as f64 * (1.0 + drift) + offset_ns) as i64;
            let received = capture + d_min_ns + jitter as i64;
            if let Alignment::Capture(c) = a.observe(stamp, received)
                && i > n / 2
            {
                worst = worst.max((c - capture).abs() as f64);
            }
        }
        (a, worst)
    }

    #[test]
    fn offset_and_drift_are_recovered_to_well_under_a_millisecond() {
        let (a, worst) = run(37e6, 50e-6, 3_000_000, 3_000_000, 2000);
        eprintln!("worst {worst} ns, {:?}", a.estimate());
        let e = a.estimate().unwrap();
        assert!(worst < 100_000.0, "worst capture error {worst} ns");
        assert!((e.drift_ppm + 50.0).abs() < 5.0, "drift {}", e.drift_ppm);
        assert!(e.jitter_ns > 3e5 && e.jitter_ns < 1.2e6, "{e:?}");
    }

    #[test]
    fn a_wrong_declared_latency_shows_as_that_constant_error() {
        // 2 ms declared too little: every capture 2 ms late, nothing else.
        let (_, worst) = run(-5e6, -80e-6, 5_000_000, 3_000_000, 2000);
        assert!((worst - 2e6).abs() < 150_000.0, "{worst}");
    }

    #[test]
    fn to_sensor_inverts_the_envelope() {
        let mut a = ClockAligner::new(0, 500_000_000, 1).unwrap();
        for i in 0..300i64 {
            let s = i * 10_000_000;
            a.observe(s, s + 3_000_000 + s / 20_000 + (i % 3) * 100_000);
        }
        for s in [0i64, 1_234_567_890, 2_990_000_000] {
            let local = a.to_local(s).unwrap();
            assert!((a.to_sensor(local).unwrap() - s).abs() <= 1, "{s}");
        }
    }

    #[test]
    fn future_stale_and_jumps_are_refused_and_recovered() {
        let mut a = ClockAligner::new(0, 200_000_000, 16).unwrap();
        let mut k = 0i64;
        let mut step = |a: &mut ClockAligner, stamp_shift: i64, late: i64| {
            k += 10_000_000;
            a.observe(k + stamp_shift, k + 1_000_000 + late)
        };
        for _ in 0..100 {
            step(&mut a, 0, 0);
        }
        assert!(matches!(step(&mut a, 0, 0), Alignment::Capture(_)));
        assert_eq!(step(&mut a, 1_000_000_000, 0), Alignment::Future);
        assert_eq!(step(&mut a, -5_000_000_000, 0), Alignment::Stale);
        assert_eq!(step(&mut a, 0, 300_000_000), Alignment::Stale);
        assert!(matches!(step(&mut a, 0, 0), Alignment::Capture(_)));
        // The sensor's clock steps back 3 s for good.
        let mut outcomes = Vec::new();
        for _ in 0..200 {
            outcomes.push(step(&mut a, -3_000_000_000, 0));
        }
        assert_eq!(a.stats().jumps, 1);
        assert!(
            outcomes[..ClockAligner::JUMP_COUNT - 1]
                .iter()
                .all(|o| *o == Alignment::Stale)
        );
        match outcomes.last().unwrap() {
            // The new envelope: 3 s + the 1 ms latency, declared as 0.
            Alignment::Capture(c) => assert!((c - (k + 1_000_000)).abs() < 10, "{c} vs {k}"),
            o => panic!("{o:?}"),
        }
    }

    #[test]
    fn maps_from_the_settle_th_sample_with_a_flat_envelope_until_the_span_allows_a_drift() {
        let mut a = ClockAligner::new(0, 100_000_000, 10).unwrap();
        // Latency 5 µs + 3 µs on odd samples; within 0.1 s the envelope is the least one.
        for i in 0..100i64 {
            let r = i * 1_000_000 + 5_000 + (i % 2) * 3_000;
            match a.observe(i * 1_000_000, r) {
                Alignment::Settling => assert!(i < 9, "{i}"),
                Alignment::Capture(c) => {
                    assert!(i >= 9);
                    assert_eq!(c, i * 1_000_000 + 5_000);
                }
                o => panic!("{o:?}"),
            }
        }
        assert_eq!(a.estimate().unwrap().drift_ppm, 0.0);
        assert!(ClockAligner::new(-1, 10, 10).is_err());
        assert!(ClockAligner::new(5, 5, 10).is_err());
        assert!(ClockAligner::new(0, 5, 0).is_err());
    }
}
