//! The excitation trajectory of an identification run.

use crate::error::{Error, Result};
use crate::kinematics::{DOF, Joints};

/// Limits the excitation must respect, per joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExcitationLimits {
    /// Lower joint limits, rad.
    pub min: Joints,
    /// Upper joint limits, rad.
    pub max: Joints,
    /// Speed limits, rad/s.
    pub max_speed: Joints,
    /// Acceleration limits, rad/s².
    pub max_accel: Joints,
}

/// A persistently exciting joint trajectory for identification: per joint a multisine of
/// `harmonics` frequencies (Schroeder phases for a low crest factor; interleaved so that no two
/// joints share a frequency), over a fundamental period `duration − 2·ramp`, faded in and out
/// with raised-cosine ramps so that it starts and ends at rest at `q0`. Amplitudes are scaled so
/// that position, speed and acceleration stay within `fraction` of the limits (checked on a
/// fine grid).
#[derive(Debug, Clone, PartialEq)]
pub struct Excitation {
    q0: Joints,
    /// Per joint: (amplitude rad, angular frequency rad/s, phase rad).
    terms: Vec<[(f64, f64, f64); DOF]>,
    duration_s: f64,
    ramp_s: f64,
}

/// The excitation planned ahead of its start pose ([`Excitation::plan`]).
#[derive(Debug, Clone)]
pub struct ExcitationPlan {
    shape: Excitation,
    peaks: (Joints, Joints, Joints),
}

impl ExcitationPlan {
    /// The excitation around `q0` within `limits`, using `fraction` of the tightest room,
    /// speed and acceleration per joint. Cheap (no grid). The same motion as
    /// [`Excitation::new`] up to rounding (its peaks are taken around 0, not `q0`).
    pub fn around(
        &self,
        q0: &Joints,
        limits: &ExcitationLimits,
        fraction: f64,
    ) -> Result<Excitation> {
        check_fraction(fraction)?;
        check_inside(q0, limits)?;
        let mut ex = self.shape.clone();
        ex.q0 = *q0;
        ex.scale(limits, self.peaks, fraction);
        Ok(ex)
    }
}

fn check_fraction(fraction: f64) -> Result<()> {
    if fraction > 0.0 && fraction <= 1.0 {
        Ok(())
    } else {
        Err(Error::InvalidValue {
            field: "excitation",
            value: fraction,
            reason: "fraction in (0, 1], at least one harmonic, positive f_max",
        })
    }
}

fn check_inside(q0: &Joints, limits: &ExcitationLimits) -> Result<()> {
    for j in 0..DOF {
        if !(limits.min[j] < q0[j] && q0[j] < limits.max[j]) {
            return Err(Error::JointLimit {
                joint: j + 1,
                value: q0[j],
                limit: if q0[j] <= limits.min[j] {
                    limits.min[j]
                } else {
                    limits.max[j]
                },
            });
        }
    }
    Ok(())
}

impl Excitation {
    /// Builds an excitation around `q0` (see the type docs); `f_max_hz` is the highest frequency.
    pub fn new(
        q0: &Joints,
        limits: &ExcitationLimits,
        duration_s: f64,
        harmonics: usize,
        f_max_hz: f64,
        fraction: f64,
    ) -> Result<Self> {
        check_fraction(fraction)?;
        let mut ex = Self::unscaled(q0, duration_s, harmonics, f_max_hz)?;
        check_inside(q0, limits)?;
        let peaks = ex.peaks();
        ex.scale(limits, peaks, fraction);
        Ok(ex)
    }

    /// The excitation's shape planned ahead of its start pose (the multisine and its peaks,
    /// the slow part: a 1 ms grid over the whole motion), to be placed around the start pose
    /// by [`ExcitationPlan::around`] within a cycle.
    pub fn plan(duration_s: f64, harmonics: usize, f_max_hz: f64) -> Result<ExcitationPlan> {
        let shape = Self::unscaled(&[0.0; DOF], duration_s, harmonics, f_max_hz)?;
        let peaks = shape.peaks();
        Ok(ExcitationPlan { shape, peaks })
    }

    /// The multisine of unit amplitudes around `q0`.
    fn unscaled(q0: &Joints, duration_s: f64, harmonics: usize, f_max_hz: f64) -> Result<Self> {
        let ramp_s = (0.1 * duration_s).min(2.0);
        if !(duration_s.is_finite() && duration_s > 1.0) {
            return Err(Error::InvalidValue {
                field: "duration_s",
                value: duration_s,
                reason: "excitation needs more than 1 s",
            });
        }
        if harmonics == 0 || f_max_hz.is_nan() || f_max_hz <= 0.0 {
            return Err(Error::InvalidValue {
                field: "excitation",
                value: f_max_hz,
                reason: "fraction in (0, 1], at least one harmonic, positive f_max",
            });
        }
        let period = duration_s - 2.0 * ramp_s;
        let w0 = 2.0 * std::f64::consts::PI / period;
        // Harmonic numbers: joint j gets j+1, j+1+6, ... capped so the highest is f_max.
        let top = ((f_max_hz * 2.0 * std::f64::consts::PI / w0).floor() as usize).max(DOF);
        let m = harmonics.min(top / DOF).max(1);
        let mut terms = vec![[(0.0, 0.0, 0.0); DOF]; m];
        for (i, t) in terms.iter_mut().enumerate() {
            for j in 0..DOF {
                let h = (1 + j + i * DOF) as f64;
                let phase = -std::f64::consts::PI * (i * (i + 1)) as f64 / m as f64;
                t[j] = (1.0, h * w0, phase);
            }
        }
        Ok(Excitation {
            q0: *q0,
            terms,
            duration_s,
            ramp_s,
        })
    }

    /// Scales each joint to the tightest of its limits (`peaks`: [`Excitation::peaks`] of the
    /// unscaled motion), times `fraction`.
    fn scale(&mut self, limits: &ExcitationLimits, peaks: (Joints, Joints, Joints), fraction: f64) {
        let (peak_q, peak_v, peak_a) = peaks;
        let q0 = self.q0;
        for j in 0..DOF {
            let room = (limits.max[j] - q0[j]).min(q0[j] - limits.min[j]);
            let s = [
                room / peak_q[j],
                limits.max_speed[j] / peak_v[j],
                limits.max_accel[j] / peak_a[j],
            ]
            .into_iter()
            .fold(f64::INFINITY, f64::min)
                * fraction;
            for t in self.terms.iter_mut() {
                t[j].0 *= s;
            }
        }
    }

    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        self.duration_s
    }

    /// Joint positions at `t_s` (q0 outside `[0, duration]`).
    pub fn at(&self, t_s: f64) -> Joints {
        self.eval(t_s).0
    }

    /// Largest |q − q0|, |q̇| and |q̈| per joint over a 1 ms grid.
    pub fn peaks(&self) -> (Joints, Joints, Joints) {
        let (mut pq, mut pv, mut pa) = ([0.0f64; DOF], [0.0f64; DOF], [0.0f64; DOF]);
        let steps = (self.duration_s * 1000.0).ceil() as usize;
        for s in 0..=steps {
            let (q, v, a) = self.eval(s as f64 * 1e-3);
            for j in 0..DOF {
                pq[j] = pq[j].max((q[j] - self.q0[j]).abs());
                pv[j] = pv[j].max(v[j].abs());
                pa[j] = pa[j].max(a[j].abs());
            }
        }
        (pq, pv, pa)
    }

    /// Position, velocity and acceleration at `t_s`.
    fn eval(&self, t_s: f64) -> (Joints, Joints, Joints) {
        let (mut q, mut v, mut a) = (self.q0, [0.0; DOF], [0.0; DOF]);
        if !(t_s > 0.0 && t_s < self.duration_s) {
            return (q, v, a);
        }
        // Window w(t): raised cosine up over the first ramp, down over the last.
        let r = self.ramp_s;
        let pi = std::f64::consts::PI;
        let (w, dw, ddw) = if t_s < r {
            let x = pi * t_s / r;
            (
                0.5 - 0.5 * x.cos(),
                0.5 * pi / r * x.sin(),
                0.5 * (pi / r).powi(2) * x.cos(),
            )
        } else if t_s > self.duration_s - r {
            let x = pi * (self.duration_s - t_s) / r;
            (
                0.5 - 0.5 * x.cos(),
                -0.5 * pi / r * x.sin(),
                0.5 * (pi / r).powi(2) * x.cos(),
            )
        } else {
            (1.0, 0.0, 0.0)
        };
        let t = t_s - r;
        for term in &self.terms {
            for j in 0..DOF {
                let (amp, om, ph) = term[j];
                let (s, c) = (om * t + ph).sin_cos();
                let (f, df, ddf) = (amp * s, amp * om * c, -amp * om * om * s);
                q[j] += w * f;
                v[j] += dw * f + w * df;
                a[j] += ddw * f + 2.0 * dw * df + w * ddf;
            }
        }
        (q, v, a)
    }
}
