//! Fusion of several sensors into one object estimate and the switch between them (Sect. V).

use super::*;

/// A further sensor fused into the object estimate (Sect. V).
pub struct FusionChannel {
    /// Its sensor model (measured axes aligned with the primary sensor's).
    pub model: SensorModel,
    /// Its predictor (its own rate and delay).
    pub predictor: Box<dyn Predictor>,
    /// Declared measurement variance per sensor-frame component, m².
    pub variance_m2: [f64; 3],
    /// Its desired sensor value `s_d` (m, or N for force sensors), sensor-frame x, y, z.
    pub desired: Vector3<f64>,
    /// A force sensor's contact threshold, N: a reading below it along every measured
    /// component carries no information about the surface (out of contact) and is not an
    /// observation; the channel then has no weight until contact returns. `None`: every
    /// reading counts (cameras).
    pub contact_threshold_n: Option<f64>,
}

pub(super) struct Fusion {
    pub(super) primary_variance_m2: [f64; 3],
    pub(super) channels: Vec<FusionChannel>,
    /// Per channel: `s_d` in metres minus its mount offset from the primary sensor, per
    /// primary sensor-frame axis: the channel's target for the primary sensor frame is
    /// `o + offset`.
    pub(super) offset: Vec<[f64; 3]>,
    pub(super) coords: Vec<Vec<Coords>>,
    pub(super) ok: Vec<bool>,
    /// Per channel: whether its newest sample saw contact (always true without a threshold).
    pub(super) contact: Vec<bool>,
    /// Components measured by the primary sensor or any channel.
    pub(super) mask: [bool; 3],
    /// Switching instead of fusion: `(start, ramp)` in ns; the primary's weight falls from 1 to
    /// 0 over the ramp and the (single) channel's rises.
    pub(super) switch: Option<(i64, i64)>,
    /// Declared rate at which an estimate ages, m/s (0: weights from the noise alone).
    pub(super) aging_m_per_s: f64,
    /// Sensing instant of the primary's and of each channel's newest observation, ns.
    pub(super) last_primary_ns: Option<i64>,
    pub(super) last_ns: Vec<Option<i64>>,
}

/// The C²-continuous blend `b(s) = 10s³ − 15s⁴ + 6s⁵` of the switch from `at` over `ramp`:
/// 0 before, 1 after, with zero slope and curvature at both ends.
pub(super) fn switch_weight(t_ns: i64, at_ns: i64, ramp_ns: i64) -> f64 {
    if t_ns <= at_ns {
        0.0
    } else if ramp_ns == 0 || t_ns >= at_ns + ramp_ns {
        1.0
    } else {
        let s = (t_ns - at_ns) as f64 / ramp_ns as f64;
        s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
    }
}

impl Fusion {
    /// Inverse of the variance of an estimate at `t_ns` whose newest observation is from
    /// `last_ns`: the declared noise plus `(aging · age)²`.
    pub(super) fn weight(&self, variance_m2: f64, last_ns: Option<i64>, t_ns: i64) -> f64 {
        let age_s = last_ns.map_or(0.0, |l| (t_ns - l).max(0) as f64 * 1e-9);
        let drift = self.aging_m_per_s * age_s;
        1.0 / (variance_m2 + drift * drift)
    }

    /// Replaces the primary's targets `targets[i]` (primary sensor-frame coordinates, valid if
    /// `have`) by the weighted targets of all sensors, per component of the mask. Fusion weighs
    /// the sensors that measure a component by inverse variance; switching weighs the primary
    /// by `1 − b` and the channel by `b`, and a sensor that does not measure a component stands
    /// for the reference's coordinate `reference[i][c]` there (read only when switching).
    /// Returns whether every masked component of the current cycle got a weight.
    pub(super) fn blend(
        &mut self,
        t_k: i64,
        dt_ns: i64,
        primary_measured: &[bool; 3],
        have: bool,
        targets: &mut [Coords],
        reference: &[Coords],
    ) -> bool {
        let blend = self.switch.map(|(at, ramp)| switch_weight(t_k, at, ramp));
        let mut covered = true;
        for (i, target) in targets.iter_mut().enumerate() {
            let t_i = t_k + i as i64 * dt_ns;
            for c in (0..3).filter(|&c| self.mask[c]) {
                let (mut w_sum, mut t_sum) = (0.0, 0.0);
                let w = blend.map_or_else(
                    || self.weight(self.primary_variance_m2[c], self.last_primary_ns, t_i),
                    |b| 1.0 - b,
                );
                if primary_measured[c] {
                    if have {
                        w_sum += w;
                        t_sum += w * target[c];
                    }
                } else if blend.is_some() {
                    w_sum += w;
                    t_sum += w * reference[i][c];
                }
                for (j, ch) in self.channels.iter().enumerate() {
                    let w = blend
                        .unwrap_or_else(|| self.weight(ch.variance_m2[c], self.last_ns[j], t_i));
                    if ch.model.measured[c] {
                        if self.ok[j] {
                            w_sum += w;
                            t_sum += w * (self.coords[j][i][c] + self.offset[j][c]);
                        }
                    } else if blend.is_some() {
                        w_sum += w;
                        t_sum += w * reference[i][c];
                    }
                }
                if w_sum > 0.0 {
                    target[c] = t_sum / w_sum;
                } else if i == 0 {
                    covered = false;
                }
            }
        }
        covered
    }
}
