//! Stability analysis of the sensed loop (eq. 14): for a plant model, a law, a sensing delay
//! and the miscalibrations κ and Δk, the poles of the discrete closed loop.
//!
//! Everything runs at the control period `T`, one sensor sample per cycle, for one sensed
//! component (the components are decoupled). With `q = z⁻¹`:
//!
//! ```text
//! plant      A(q)·x_a = q^d·B(q)·x_c          dead time d, ZOH-discretised lags τ_f, τ_p
//!            (x_c(k) acts from x_a(k+1) on: an ideal inner loop is x_a(k+1) = x_c(k))
//! sensor     s(k) = x_a(k − D) − x_o          delay D cycles; the law scales it by κ̂
//! eq. 6/13   x_c(k) = X(k − D + δ) − κ·s(k)    δ = assumed − true instant (cycles, may be fractional),
//!                                             X = x_a (measured) or x_c(· − k_Δ) (eq. 16)
//! eq. 1      x_c(k) = x_c(k−1) − κ·[K_p·s(k) + K_d·(s(k) − s(k−1))]
//! ```
//!
//! The characteristic polynomial `Q(q)·A(q) − R(q)·q^d·B(q)` (law `Q·x_c = R·x_a`) gives the
//! poles `z = 1/q`; the loop is stable when all lie inside the unit circle. With the ideal inner
//! loop and δ = 0, eq. 13 reduces to `e(k+1) = (1 − κ)·e(k)`: stable exactly for `0 < κ < 2`.

use crate::error::{Error, Result};

/// The robot's position loop at the control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantModel {
    /// Control period, s.
    pub cycle_s: f64,
    /// Dead time, cycles.
    pub dead_time_cycles: usize,
    /// First lag (built-in filter), s (0: none).
    pub filter_time_constant_s: f64,
    /// Second lag (position loop), s (0: none).
    pub loop_time_constant_s: f64,
    /// Sub-steps per cycle of the lag recursion `f ← f + α_f·(u − f)`, `q ← q + α_p·(f − q)` as
    /// the simulator integrates it ([`crate::certify`]; 1: the cycle-level recursion, which is
    /// the exact ZOH of a single lag). [`analyse`] uses the exact ZOH of both lags and ignores it.
    pub substeps: usize,
}

impl PlantModel {
    /// The ideal inner loop `x_a(k+1) = x_c(k)`.
    pub fn ideal(cycle_s: f64) -> Self {
        PlantModel {
            cycle_s,
            dead_time_cycles: 0,
            filter_time_constant_s: 0.0,
            loop_time_constant_s: 0.0,
            substeps: 1,
        }
    }

    /// `(A, B)` as polynomials in `q` (coefficient `i` of `q^i`), without the dead time.
    fn polynomials(&self) -> (Vec<f64>, Vec<f64>) {
        let t = self.cycle_s;
        let lags: Vec<f64> = [self.filter_time_constant_s, self.loop_time_constant_s]
            .into_iter()
            .filter(|&tau| tau > 0.0)
            .collect();
        match lags.as_slice() {
            [] => (vec![1.0], vec![0.0, 1.0]),
            [tau] => {
                let a = (-t / tau).exp();
                (vec![1.0, -a], vec![0.0, 1.0 - a])
            }
            [tf, tp] => {
                // Exact ZOH of 1/((τf s + 1)(τp s + 1)); nudge equal constants apart.
                let (tf, tp) = if (tf - tp).abs() < 1e-9 * tf {
                    (*tf, tp * (1.0 + 1e-6))
                } else {
                    (*tf, *tp)
                };
                let (af, ap) = ((-t / tf).exp(), (-t / tp).exp());
                let k1 = tf * (af - ap) / (tf - tp);
                let bd0 = 1.0 - af;
                let bd1 = 1.0 - (tf * af - tp * ap) / (tf - tp);
                let c0 = k1 * bd0 - af * bd1;
                (vec![1.0, -(af + ap), af * ap], vec![0.0, bd1, c0])
            }
            _ => unreachable_lags(),
        }
    }
}

fn unreachable_lags() -> (Vec<f64>, Vec<f64>) {
    (vec![1.0], vec![0.0, 1.0])
}

/// The law in the loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopLaw {
    /// Eqs. 6/13 with the measured pose.
    DesiredMeasured,
    /// Eq. 16: the commanded pose `k_delta` cycles earlier stands in for the measured one.
    DesiredCommanded {
        /// `k_Δ`, cycles.
        k_delta: usize,
    },
    /// Eq. 1 with gains.
    Pd {
        /// Proportional gain.
        kp: f64,
        /// Derivative gain.
        kd: f64,
    },
}

/// Result of [`analyse`].
#[derive(Debug, Clone, PartialEq)]
pub struct Analysis {
    /// Largest pole magnitude.
    pub spectral_radius: f64,
    /// `spectral_radius < 1`.
    pub stable: bool,
    /// Degree of the characteristic polynomial.
    pub order: usize,
}

fn add(p: &mut Vec<f64>, i: usize, v: f64) {
    if p.len() <= i {
        p.resize(i + 1, 0.0);
    }
    p[i] += v;
}

fn mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

/// Adds `w·q^(shift)·I_δ` where `I_δ` picks the instant `δ` cycles *later* than `q^shift` by
/// linear interpolation (the law interpolates its pose history the same way).
fn add_interpolated(p: &mut Vec<f64>, shift: f64, w: f64) -> Result<()> {
    // Instant k − shift: delay `shift` cycles, fractional → between floor and ceil.
    if shift < 0.0 {
        return Err(Error::InvalidValue {
            field: "time offset",
            value: -shift,
            reason: "the assumed sensing instant lies after the current cycle",
        });
    }
    let n = shift.floor();
    let f = shift - n;
    add(p, n as usize, w * (1.0 - f));
    if f > 0.0 {
        add(p, n as usize + 1, w * f);
    }
    Ok(())
}

/// Closed-loop poles for `law` on `plant` with sensing delay `delay_cycles`, estimated gain
/// `kappa` and timing error `delta_cycles` (assumed sensing instant minus true one).
pub fn analyse(
    plant: &PlantModel,
    law: LoopLaw,
    delay_cycles: usize,
    kappa: f64,
    delta_cycles: f64,
) -> Result<Analysis> {
    if !(plant.cycle_s > 0.0 && kappa.is_finite() && delta_cycles.is_finite()) {
        return Err(Error::InvalidValue {
            field: "analysis input",
            value: kappa,
            reason: "cycle must be positive, κ and δ finite",
        });
    }
    let (a, b) = plant.polynomials();
    let d = delay_cycles as f64;
    let (mut qpoly, mut rpoly) = (vec![1.0], Vec::new());
    match law {
        LoopLaw::DesiredMeasured => {
            add_interpolated(&mut rpoly, d - delta_cycles, 1.0)?;
            add(&mut rpoly, delay_cycles, -kappa);
        }
        LoopLaw::DesiredCommanded { k_delta } => {
            add_interpolated(&mut qpoly, d - delta_cycles + k_delta as f64, -1.0)?;
            add(&mut rpoly, delay_cycles, -kappa);
        }
        LoopLaw::Pd { kp, kd } => {
            add(&mut qpoly, 1, -1.0);
            add(&mut rpoly, delay_cycles, -kappa * (kp + kd));
            add(&mut rpoly, delay_cycles + 1, kappa * kd);
        }
    }
    let mut qb = vec![0.0; plant.dead_time_cycles];
    qb.extend_from_slice(&b);
    let left = mul(&qpoly, &a);
    let right = mul(&rpoly, &qb);
    let mut c = vec![0.0; left.len().max(right.len())];
    for (i, v) in left.iter().enumerate() {
        c[i] += v;
    }
    for (i, v) in right.iter().enumerate() {
        c[i] -= v;
    }
    while c.len() > 1 && c.last().is_some_and(|v| v.abs() < 1e-300) {
        c.pop();
    }
    let order = c.len() - 1;
    if order == 0 {
        return Ok(Analysis {
            spectral_radius: 0.0,
            stable: true,
            order,
        });
    }
    // Polynomial in z: c0 z^N + c1 z^(N−1) + … + cN, i.e. ascending coefficients c reversed.
    let ascending: Vec<f64> = c.iter().rev().copied().collect();
    let rho = spectral_radius(&ascending);
    Ok(Analysis {
        spectral_radius: rho,
        stable: rho < 1.0,
        order,
    })
}

/// Schur–Cohn–Jury test: are all roots of `Σ p[i]·(r·z)^i` strictly inside the unit circle, i.e.
/// all roots of `p` strictly inside radius `r`? Roots on the circle count as outside.
fn roots_inside(p: &[f64], r: f64, work: &mut Vec<f64>, next: &mut Vec<f64>) -> bool {
    work.clear();
    let mut s = 1.0;
    for &v in p {
        work.push(v * s);
        s *= r;
    }
    while work.len() > 1 {
        let n = work.len() - 1;
        let (lo, hi) = (work[0], work[n]);
        if lo.abs() >= hi.abs() || hi.is_nan() {
            return false;
        }
        // (hi·p(z) − lo·p*(z)) / z: degree n − 1, same roots inside as p by Schur's theorem.
        next.clear();
        next.extend((0..n).map(|i| hi * work[i + 1] - lo * work[n - 1 - i]));
        let scale = next.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        if !(scale > 0.0 && scale.is_finite()) {
            return false;
        }
        work.clear();
        work.extend(next.iter().map(|v| v / scale));
    }
    true
}

/// Largest root magnitude of the polynomial with ascending coefficients `p` (leading one
/// non-zero), by bisection on the radius with [`roots_inside`]; accurate to 1e-12 relative.
/// Unlike an eigenvalue solver this cannot stall on the equal-modulus root sets that delayed
/// loops produce (`z^(D+1) = 1 − κ`).
fn spectral_radius(p: &[f64]) -> f64 {
    let n = p.len() - 1;
    let lead = p[n];
    // Cauchy bound: every root lies within 1 + max |p_i / p_n|.
    let mut hi = 1.0 + p[..n].iter().fold(0.0f64, |m, v| m.max((v / lead).abs()));
    let mut lo = 0.0;
    let (mut work, mut next) = (Vec::with_capacity(p.len()), Vec::with_capacity(p.len()));
    while hi - lo > 1e-12 * hi.max(1e-300) {
        let mid = 0.5 * (lo + hi);
        if roots_inside(p, mid, &mut work, &mut next) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

/// The smallest delay (cycles, searched up to `max_delay`) at which `law` is unstable, or
/// `None` if it is stable throughout.
pub fn critical_delay(
    plant: &PlantModel,
    law: LoopLaw,
    kappa: f64,
    max_delay: usize,
) -> Result<Option<usize>> {
    for d in 0..=max_delay {
        if !analyse(plant, law, d, kappa, 0.0)?.stable {
            return Ok(Some(d));
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ideal_loop_is_stable_exactly_for_kappa_below_two() {
        let p = PlantModel::ideal(0.012);
        for kappa in [0.05, 0.5, 1.0, 1.5, 1.95] {
            let a = analyse(&p, LoopLaw::DesiredMeasured, 0, kappa, 0.0).unwrap();
            assert!(a.stable, "κ = {kappa}: {a:?}");
            assert!((a.spectral_radius - (1.0 - kappa).abs()).abs() < 1e-9);
        }
        for kappa in [2.05, 3.0, -0.1] {
            assert!(
                !analyse(&p, LoopLaw::DesiredMeasured, 0, kappa, 0.0)
                    .unwrap()
                    .stable
            );
        }
    }

    #[test]
    fn known_delay_of_any_size_is_stable_with_the_desired_pose_law() {
        let p = PlantModel {
            cycle_s: 0.012,
            dead_time_cycles: 1,
            filter_time_constant_s: 0.024,
            loop_time_constant_s: 0.044,
            substeps: 1,
        };
        for d in [0, 3, 5, 10, 20, 40] {
            let a = analyse(&p, LoopLaw::DesiredMeasured, d, 1.0, 0.0).unwrap();
            assert!(a.stable, "delay {d}: {a:?}");
        }
        // PD with the paper's gains loses stability as the delay grows.
        let crit = critical_delay(&p, LoopLaw::Pd { kp: 0.3, kd: 0.2 }, 1.0, 40).unwrap();
        assert!(crit.is_some_and(|d| d > 0 && d < 20), "{crit:?}");
    }

    #[test]
    fn radius_of_known_polynomials() {
        // (z − 0.5)(z + 0.8)(z − 0.3) and z⁴ + 0.25 (four roots of modulus 0.5^½).
        let p = [0.12, -0.49, 0.0, 1.0];
        let a = mul(&[-0.5, 1.0], &mul(&[0.8, 1.0], &[-0.3, 1.0]));
        assert!(a.iter().zip(&p).all(|(x, y)| (x - y).abs() < 1e-12));
        assert!((spectral_radius(&a) - 0.8).abs() < 1e-9);
        assert!((spectral_radius(&[0.25, 0.0, 0.0, 0.0, 1.0]) - 0.5f64.sqrt()).abs() < 1e-9);
        // Roots on the unit circle are not inside.
        assert!(!roots_inside(
            &[1.0, 0.0, 1.0],
            1.0,
            &mut Vec::new(),
            &mut Vec::new()
        ));
    }

    #[test]
    fn delayed_ideal_loop_has_the_roots_of_one_minus_kappa() {
        let p = PlantModel::ideal(0.012);
        for d in [1, 3, 5] {
            for kappa in [0.5, 1.9, 2.1] {
                let a = analyse(&p, LoopLaw::DesiredMeasured, d, kappa, 0.0).unwrap();
                let expect = (1.0f64 - kappa).abs().powf(1.0 / (d as f64 + 1.0));
                assert!(
                    (a.spectral_radius - expect).abs() < 1e-6,
                    "{d} {kappa}: {a:?}"
                );
            }
        }
    }

    #[test]
    fn plant_has_unit_dc_gain() {
        for (tf, tp) in [(0.0, 0.0), (0.0, 0.05), (0.024, 0.044), (0.03, 0.03)] {
            let p = PlantModel {
                cycle_s: 0.012,
                dead_time_cycles: 0,
                filter_time_constant_s: tf,
                loop_time_constant_s: tp,
                substeps: 1,
            };
            let (a, b) = p.polynomials();
            let ga: f64 = a.iter().sum();
            let gb: f64 = b.iter().sum();
            assert!((gb / ga - 1.0).abs() < 1e-6, "{tf} {tp}: {}", gb / ga);
        }
    }
}
