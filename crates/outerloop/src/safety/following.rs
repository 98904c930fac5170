//! The following monitor: is the robot where the commands could have brought it?

use crate::Result;
use crate::error::Error;
use crate::kinematics::{DOF, Joints};

use super::Cause;

/// Most dead-time cycles a [`FollowingMonitor`] models.
pub const MAX_FOLLOWING_DEAD_TIME: usize = crate::feedforward::MAX_LAG_DEAD_TIME;

/// Per joint the lowest and highest of `states`.
fn hull(states: &[Joints; BAND]) -> (Joints, Joints) {
    let mut lo = states[0];
    let mut hi = states[0];
    for s in &states[1..] {
        for j in 0..DOF {
            lo[j] = lo[j].min(s[j]);
            hi[j] = hi[j].max(s[j]);
        }
    }
    (lo, hi)
}

/// Per joint how far `q` is outside the hull of `states` (signed; 0 inside).
fn outside(states: &[Joints; BAND], q: &Joints) -> Joints {
    let (lo, hi) = hull(states);
    std::array::from_fn(|j| {
        if q[j] > hi[j] {
            q[j] - hi[j]
        } else if q[j] < lo[j] {
            q[j] - lo[j]
        } else {
            0.0
        }
    })
}

/// The largest magnitude of `e`.
fn largest(e: &Joints) -> f64 {
    e.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Dead times and lags per side of a [`FollowingMonitor`]'s band grid (0, half, full).
const BAND_STEPS: usize = 3;
/// Models in a [`FollowingMonitor`]'s band.
const BAND: usize = BAND_STEPS * BAND_STEPS;

/// Following monitor: where the robot may be, given what was commanded, against where it says
/// it is. It catches a robot that does not execute the commands as absolute positions: RSI in
/// `#RELATIVE` mode (each correction added to the last: a run-away), a blocked axis, a robot
/// that does not move, a wrong interface mode.
///
/// It judges a band, not a point: a robot anywhere between the ideal response (each command
/// reached by the next frame) and the slowest response the loop model allows is following. The
/// band is the hull of a grid of dead-time + lag models, dead time `{0, ⌊d/2⌋, d}` × lag
/// `{0, τ/2, τ}` of the slow end `(d, τ)`, each `q̂(k+1) = q̂(k) + α·(q_c(k − d) − q̂(k))`,
/// `α = 1 − e^(−T/τ)`, all fed the same commands. A joint farther than its tolerance outside the
/// hull stops the robot. The slow end is the declared or identified loop model widened by its
/// uncertainty (the caller's choice), or for a robot whose loop is not identified yet the
/// commissioning band ([`FollowingMonitor::commissioning`]). A grid is not the exact hull of
/// the model family (a loop between two grid points can leave it for a fast reversal of the
/// commands); the tolerance covers that, and the tests drive robots of random loops inside the
/// family with random commands.
///
/// Beside it runs the relative hypothesis: the same band fed `u = q_start + Σ (q_c − q_start)`;
/// the stop cause says whether the robot stands nearer that band than the absolute one, so a driver can answer a robot in relative mode with zero increments
/// instead of braking corrections it would add up. Allocation-free.
#[derive(Debug, Clone, Copy)]
pub struct FollowingMonitor {
    /// Per band model: dead time (cycles) and lag step `α`.
    models: [(usize, f64); BAND],
    /// Per band model: the modelled position.
    states: [Joints; BAND],
    /// The commands, newest at `head` (a ring of the longest dead time + 1).
    history: [Joints; MAX_FOLLOWING_DEAD_TIME + 1],
    /// The same band under the relative hypothesis: positions, and its commands
    /// `q_start + Σ (q_c − q_start)` in a ring like `history`.
    relative: [Joints; BAND],
    relative_history: [Joints; MAX_FOLLOWING_DEAD_TIME + 1],
    head: usize,
    tolerance: Joints,
    start: Joints,
    sum: Joints,
}

/// Dead time of the commissioning band, s (rounded up to cycles, at most
/// [`MAX_FOLLOWING_DEAD_TIME`]).
pub const COMMISSIONING_DEAD_TIME_S: f64 = 0.1;
/// Lag of the commissioning band, s.
pub const COMMISSIONING_LAG_S: f64 = 0.5;

impl FollowingMonitor {
    /// A monitor whose band reaches from the ideal response to `slow` (the slowest loop the
    /// robot may have) at cycle `cycle_s`, stopping beyond `tolerance` outside it (rad, per
    /// joint).
    pub fn new(
        slow: &crate::feedforward::LagModel,
        cycle_s: f64,
        tolerance: Joints,
    ) -> Result<Self> {
        if slow.dead_time_cycles > MAX_FOLLOWING_DEAD_TIME {
            return Err(Error::InvalidValue {
                field: "dead_time_cycles",
                value: slow.dead_time_cycles as f64,
                reason: "the following monitor models at most 32 dead-time cycles",
            });
        }
        if !(slow.time_constant_s.is_finite() && slow.time_constant_s >= 0.0) {
            return Err(Error::InvalidValue {
                field: "time_constant",
                value: slow.time_constant_s,
                reason: "must be finite and ≥ 0",
            });
        }
        if !(cycle_s.is_finite() && cycle_s > 0.0) {
            return Err(Error::InvalidValue {
                field: "cycle",
                value: cycle_s,
                reason: "must be positive",
            });
        }
        if let Some(t) = tolerance.iter().find(|t| !(t.is_finite() && **t > 0.0)) {
            return Err(Error::InvalidValue {
                field: "tolerance",
                value: *t,
                reason: "every joint's tolerance must be positive and finite",
            });
        }
        let d = slow.dead_time_cycles;
        let tau = slow.time_constant_s;
        let models = std::array::from_fn(|i| {
            let (a, b) = (i / BAND_STEPS, i % BAND_STEPS);
            let dead = d * a / (BAND_STEPS - 1);
            let lag = tau * b as f64 / (BAND_STEPS - 1) as f64;
            (dead, crate::feedforward::lag_alpha(lag, cycle_s))
        });
        let z = [0.0; DOF];
        Ok(FollowingMonitor {
            models,
            states: [z; BAND],
            history: [z; MAX_FOLLOWING_DEAD_TIME + 1],
            relative: [z; BAND],
            relative_history: [z; MAX_FOLLOWING_DEAD_TIME + 1],
            head: 0,
            tolerance,
            start: z,
            sum: z,
        })
    }

    /// The commissioning band at cycle `cycle_s`: from the ideal response to a loop of
    /// [`COMMISSIONING_DEAD_TIME_S`] dead time and [`COMMISSIONING_LAG_S`] lag — slower than any
    /// industrial position loop we know of, so a robot whose loop has not been identified yet
    /// (the excitation that identifies it, a first run) is not stopped for being unlike a model,
    /// while a blocked axis, a robot that does not move and `#RELATIVE` still leave the band
    /// once the commands have moved more than the tolerance.
    pub fn commissioning(cycle_s: f64, tolerance: Joints) -> Result<Self> {
        let cycles = if cycle_s.is_finite() && cycle_s > 0.0 {
            ((COMMISSIONING_DEAD_TIME_S / cycle_s).ceil() as usize).min(MAX_FOLLOWING_DEAD_TIME)
        } else {
            0
        };
        Self::new(
            &crate::feedforward::LagModel {
                dead_time_cycles: cycles,
                time_constant_s: COMMISSIONING_LAG_S,
                rms_error_rad: 0.0,
            },
            cycle_s,
            tolerance,
        )
    }

    /// Starts over with the robot at rest at `q` (a new session).
    pub fn reset(&mut self, q: &Joints) {
        self.start = *q;
        self.states = [*q; BAND];
        self.history = [*q; MAX_FOLLOWING_DEAD_TIME + 1];
        self.relative = [*q; BAND];
        self.relative_history = [*q; MAX_FOLLOWING_DEAD_TIME + 1];
        self.sum = [0.0; DOF];
    }

    /// The band now: per joint the lowest and highest position a loop of the band would be at,
    /// rad.
    pub fn band(&self) -> (Joints, Joints) {
        hull(&self.states)
    }

    /// Per joint how far `q_actual` is outside the band (signed: above its top positive,
    /// below its bottom negative; 0 inside), rad.
    fn outside(&self, q_actual: &Joints) -> Joints {
        outside(&self.states, q_actual)
    }

    /// The largest distance of `q_actual` outside the band over the joints, rad (0: inside).
    pub fn error(&self, q_actual: &Joints) -> f64 {
        largest(&self.outside(q_actual))
    }

    /// Compares the reported joints with the band; the first joint beyond its tolerance
    /// outside it.
    pub fn check(&self, q_actual: &Joints) -> Option<Cause> {
        let excess = self.outside(q_actual);
        let (j, error) = excess
            .into_iter()
            .enumerate()
            .find(|(j, e)| e.abs() > self.tolerance[*j])?;
        // Relative when the robot is nearer the band of the commands added up than the
        // absolute band (summed over the joints). A blocked, still or slow robot is far nearer the absolute band (the
        // relative one runs away from it), so it is not taken for #RELATIVE, whose answer,
        // zero increments, would send an absolute robot back to the start.
        let total = |e: &Joints| e.iter().map(|x| x.abs()).sum::<f64>();
        let relative = total(&outside(&self.relative, q_actual)) < total(&excess);
        Some(Cause::Following {
            joint: j + 1,
            error,
            tolerance: self.tolerance[j],
            relative,
        })
    }

    /// The robot holds `q_command` for the next `cycles` cycles (more than 1 when frames were
    /// lost: the controller keeps the last correction).
    pub fn advance(&mut self, q_command: &Joints, cycles: u64) {
        const N: usize = MAX_FOLLOWING_DEAD_TIME + 1;
        for _ in 0..cycles.min(1000) {
            for j in 0..DOF {
                self.sum[j] += q_command[j] - self.start[j];
            }
            self.head = (self.head + 1) % N;
            self.history[self.head] = *q_command;
            self.relative_history[self.head] = std::array::from_fn(|j| self.start[j] + self.sum[j]);
            for (i, &(d, alpha)) in self.models.iter().enumerate() {
                let at = (self.head + N - d) % N;
                for (s, u) in [
                    (&mut self.states[i], &self.history[at]),
                    (&mut self.relative[i], &self.relative_history[at]),
                ] {
                    for j in 0..DOF {
                        s[j] += alpha * (u[j] - s[j]);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::feedforward::LagModel;
    use crate::feedforward::LagState;

    const DT: f64 = 0.012;

    /// A dead-time + lag robot fed `u`, as the monitor models it.
    fn plant(model: &LagModel) -> impl FnMut(&Joints) -> Joints {
        let mut l = LagState::at(&[0.0; DOF]);
        let alpha = model.alpha(DT);
        let d = model.dead_time_cycles;
        move |u| {
            let q = *l.position();
            l.advance(u, d, alpha);
            q
        }
    }

    fn model(d: usize, tau: f64) -> LagModel {
        LagModel {
            dead_time_cycles: d,
            time_constant_s: tau,
            rms_error_rad: 0.0,
        }
    }

    /// A law that commands 2 mrad beyond wherever the robot is (as eq. 6 does with an offset),
    /// against a robot that adds each correction to the last (RSI #RELATIVE): stopped, and
    /// recognised as relative, within 10 cycles; the same law on an absolute robot passes.
    #[test]
    fn relative_mode_is_caught_and_recognised() {
        for relative in [true, false] {
            let m = model(1, 0.07);
            let mut mon = FollowingMonitor::new(&model(2, 0.06), DT, [0.0175; DOF]).unwrap();
            mon.reset(&[0.0; DOF]);
            let mut robot = plant(&m);
            let mut r = [0.0; DOF];
            let mut q = robot(&r);
            let mut caught = None;
            for k in 0..200 {
                if let Some(c) = mon.check(&q) {
                    caught = Some((k, c));
                    break;
                }
                let cmd: Joints = std::array::from_fn(|j| q[j] + 0.002 * (j + 1) as f64);
                mon.advance(&cmd, 1);
                if relative {
                    for j in 0..DOF {
                        r[j] += cmd[j];
                    }
                } else {
                    r = cmd;
                }
                q = robot(&r);
            }
            if relative {
                let (k, c) = caught.expect("relative mode not caught");
                // The band's ideal edge runs ahead of a run-away for a few cycles more than the
                // old point model did (10): 13 cycles, 0.9° of excess on A6.
                assert!(k <= 15, "caught at cycle {k}");
                assert!(
                    matches!(c, Cause::Following { relative: true, .. }),
                    "{c:?}"
                );
            } else {
                assert!(caught.is_none(), "{caught:?}");
            }
        }
    }

    /// A tiny deterministic generator (xorshift), for the random robots and commands.
    struct Rng(u64);
    impl Rng {
        fn unit(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// Commands of one of four kinds, smooth within 0.5°/cycle: a random walk of the velocity
    /// (a law's corrections), a sinusoid of 0.2–2 Hz (the excitation), steps of up to 0.5° held
    /// for a random while, and a sum of three sinusoids.
    fn commands(kind: usize, rng: &mut Rng, n: usize) -> Vec<Joints> {
        let deg = 1f64.to_radians();
        let mut out = Vec::with_capacity(n);
        let (f, a): (Vec<f64>, Vec<f64>) = (0..3)
            .map(|_| (0.2 + 1.8 * rng.unit(), (1.0 + 4.0 * rng.unit()) * deg))
            .unzip();
        let mut v = [0.0; DOF];
        let mut q = [0.0; DOF];
        let mut hold = 0;
        for k in 0..n {
            let t = k as f64 * DT;
            match kind {
                0 => {
                    for j in 0..DOF {
                        v[j] =
                            (v[j] + (rng.unit() - 0.5) * 0.02 * deg).clamp(-0.3 * deg, 0.3 * deg);
                        q[j] += v[j];
                    }
                }
                1 => q = [a[0] * (std::f64::consts::TAU * f[0] * t).sin(); DOF],
                2 => {
                    if hold == 0 {
                        for j in 0..DOF {
                            q[j] += (rng.unit() - 0.5) * deg;
                        }
                        hold = 1 + (rng.unit() * 30.0) as usize;
                    }
                    hold -= 1;
                }
                _ => {
                    let s: f64 = (0..3)
                        .map(|i| a[i] / 3.0 * (std::f64::consts::TAU * f[i] * t).sin())
                        .sum();
                    q = [s; DOF];
                }
            }
            out.push(q);
        }
        out
    }

    /// Runs `robot` (reported joints from the commands so far) under `cmds` against `mon`;
    /// the first cycle and cause of a stop.
    fn judge(
        mon: &mut FollowingMonitor,
        cmds: &[Joints],
        mut robot: impl FnMut(&Joints) -> Joints,
    ) -> Option<(usize, Cause)> {
        mon.reset(&[0.0; DOF]);
        let mut q = [0.0; DOF];
        for (k, c) in cmds.iter().enumerate() {
            if let Some(cause) = mon.check(&q) {
                return Some((k, cause));
            }
            mon.advance(c, 1);
            q = robot(c);
        }
        None
    }

    /// A dead-time + lag robot whose next frame reports the command just sent when it is ideal
    /// (`d = 0`, `τ = 0`).
    fn robot(d: usize, tau: f64) -> impl FnMut(&Joints) -> Joints {
        let mut l = LagState::at(&[0.0; DOF]);
        let alpha = crate::feedforward::lag_alpha(tau, DT);
        move |u| {
            l.advance(u, d, alpha);
            *l.position()
        }
    }

    /// Never a stop for a robot that follows: 400 robots with a dead time and lag drawn
    /// anywhere in the band (from the ideal one to the slow end, 2 cycles + 60 ms), each under
    /// every kind of command, 1,000 cycles each, at the default tolerance of 0.5°.
    #[test]
    fn a_robot_anywhere_in_the_band_is_never_stopped() {
        let slow = model(2, 0.06);
        let tol = [0.5f64.to_radians(); DOF];
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let mut worst = 0.0f64;
        for case in 0..400 {
            let d = (rng.unit() * 3.0) as usize % 3;
            let tau = rng.unit() * 0.06;
            let cmds = commands(case % 4, &mut rng, 1000);
            let mut mon = FollowingMonitor::new(&slow, DT, tol).unwrap();
            let stop = judge(&mut mon, &cmds, robot(d, tau));
            assert!(
                stop.is_none(),
                "case {case}: d = {d}, τ = {tau:.3} s: {stop:?}"
            );
            // How much of the tolerance it used (for the record: well inside it).
            mon.reset(&[0.0; DOF]);
            let mut r = robot(d, tau);
            let mut q = [0.0; DOF];
            for c in &cmds {
                worst = worst.max(mon.error(&q));
                mon.advance(c, 1);
                q = r(c);
            }
        }
        assert!(
            worst < 0.25f64.to_radians(),
            "worst excursion {:.3}°",
            worst.to_degrees()
        );
    }

    /// The old point monitor's false stop: a robot that applies each correction in one cycle,
    /// judged against a 2-cycle + 60 ms model, under a law's 0.3°/cycle motion — now inside.
    #[test]
    fn an_ideal_robot_follows() {
        let mut mon =
            FollowingMonitor::new(&model(2, 0.06), DT, [0.5f64.to_radians(); DOF]).unwrap();
        let cmds: Vec<Joints> = (0..500)
            .map(|k| [(k as f64 * 0.3).to_radians(); DOF])
            .collect();
        assert!(judge(&mut mon, &cmds, robot(0, 0.0)).is_none());
    }

    /// It still says no: a blocked axis, a robot that does not move, a robot much slower than
    /// the band and #RELATIVE are each stopped under the excitation's sinusoid, the relative one
    /// recognised as such — in the declared band and in the commissioning band.
    #[test]
    fn blocked_still_slow_and_relative_robots_are_stopped() {
        let tol = [0.5f64.to_radians(); DOF];
        let cmds: Vec<Joints> = (0..2000)
            .map(|k| [5f64.to_radians() * (std::f64::consts::TAU * 0.5 * k as f64 * DT).sin(); DOF])
            .collect();
        for commissioning in [false, true] {
            let mon = || {
                if commissioning {
                    FollowingMonitor::commissioning(DT, tol).unwrap()
                } else {
                    FollowingMonitor::new(&model(2, 0.06), DT, tol).unwrap()
                }
            };
            // A2 blocked.
            let mut r = robot(1, 0.03);
            let blocked = judge(&mut mon(), &cmds, |u| {
                let mut q = r(u);
                q[1] = 0.0;
                q
            });
            // None of these three is taken for #RELATIVE (whose answer would send an absolute
            // robot back to its start).
            assert!(
                matches!(
                    blocked,
                    Some((
                        _,
                        Cause::Following {
                            joint: 2,
                            relative: false,
                            ..
                        }
                    ))
                ),
                "{blocked:?}"
            );
            // Not moving at all.
            let still = judge(&mut mon(), &cmds, |_| [0.0; DOF]);
            assert!(
                matches!(
                    still,
                    Some((
                        _,
                        Cause::Following {
                            relative: false,
                            ..
                        }
                    ))
                ),
                "commissioning {commissioning}: {still:?}"
            );
            // Far slower than the band: 4 cycles + 1.5 s more than its slow end.
            let slow = judge(
                &mut mon(),
                &cmds,
                robot(if commissioning { 30 } else { 6 }, 2.0),
            );
            assert!(
                matches!(
                    slow,
                    Some((
                        _,
                        Cause::Following {
                            relative: false,
                            ..
                        }
                    ))
                ),
                "commissioning {commissioning}: {slow:?}"
            );
            // #RELATIVE: each command added to the last.
            let mut sum = [0.0; DOF];
            let mut r = robot(1, 0.03);
            let rel = judge(&mut mon(), &cmds, |u| {
                for j in 0..DOF {
                    sum[j] += u[j];
                }
                r(&sum)
            });
            let (k, c) = rel.expect("relative not caught");
            assert!(
                matches!(c, Cause::Following { relative: true, .. }),
                "{c:?}"
            );
            assert!(k < 100, "relative caught at cycle {k}");
        }
    }

    /// The commissioning band lets the excitation run on loops far from any declared model:
    /// 5 cycles + 0.3 s, and 2 ms cycles with 40 dead cycles capped at 32.
    #[test]
    fn the_commissioning_band_passes_slow_unidentified_loops() {
        let tol = [0.5f64.to_radians(); DOF];
        let cmds: Vec<Joints> = (0..3000)
            .map(|k| [5f64.to_radians() * (std::f64::consts::TAU * 0.5 * k as f64 * DT).sin(); DOF])
            .collect();
        let mut mon = FollowingMonitor::commissioning(DT, tol).unwrap();
        assert!(judge(&mut mon, &cmds, robot(5, 0.3)).is_none());
        assert!(judge(&mut mon, &cmds, robot(0, 0.0)).is_none());
        // The declared band stops the same slow robot (it is far from the model).
        let mut declared = FollowingMonitor::new(&model(2, 0.06), DT, tol).unwrap();
        assert!(judge(&mut declared, &cmds, robot(5, 0.3)).is_some());
        assert!(FollowingMonitor::commissioning(0.002, tol).is_ok());
    }
}
