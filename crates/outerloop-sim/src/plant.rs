//! The robot's own position loop as a black box: commanded joints `q_c` in every cycle, actual
//! joints `q_a` out.
//!
//! Per joint, integrated with `substeps` sub-steps of `h = T/substeps` inside each interface
//! cycle `T`:
//!
//! ```text
//! u(k)      = q_c(k − d)                                dead time d cycles
//! f ← f + (1 − e^(−h/τ_f))·(u − f)                      built-in command filter
//! v* = (1 − e^(−h/τ_p))·(f − q)/h                       position loop (first-order lag τ_p)
//! v  = clamp(v*, v_prev ± a_max·h, ±v_max)              acceleration and velocity saturation
//! q ← q + v·h
//! q_a = q + C_j·τ_ext + noise                           deflection under contact torque
//! ```
//!
//! Unsaturated, a step of `q_c` appears after `d` cycles and its mean delay (the area between
//! step and response) is `d·T + τ_f + τ_p`: the "time constant" of the paper's KR 6 with KRC1,
//! ≈ 80 ms at 12 ms, which the defaults split as 12 ms dead time + 24 ms filter + 44 ms loop.
//! The paper gives only the total; the split is our assumption.

use outerloop::kinematics::{DOF, Joints};

use crate::rng::SimRng;

pub use outerloop_spec::plant::{MAX_DEAD_TIME, MAX_SUBSTEPS, PlantConfig};

/// The simulated position loop of all six joints.
#[derive(Debug, Clone)]
pub struct RobotPlant {
    cfg: PlantConfig,
    h: f64,
    alpha_f: f64,
    alpha_p: f64,
    /// Ring of the last `d + 1` commands.
    queue: [Joints; MAX_DEAD_TIME + 1],
    head: usize,
    filt: Joints,
    q: Joints,
    v: Joints,
    deflection: Joints,
    /// Joint positions (with deflection) at each sub-step of the last cycle, 0..=substeps.
    trace: [Joints; MAX_SUBSTEPS + 1],
    saturated: bool,
    rng: SimRng,
}

impl RobotPlant {
    /// A plant at rest at `q0`. `cfg` must have been validated (see
    /// [`crate::scenario`]): `substeps` in `1..=MAX_SUBSTEPS`, dead time ≤ `MAX_DEAD_TIME`.
    pub fn new(cfg: PlantConfig, q0: &Joints, rng: SimRng) -> Self {
        let substeps = cfg.substeps.clamp(1, MAX_SUBSTEPS);
        let cfg = PlantConfig {
            substeps,
            dead_time_cycles: cfg.dead_time_cycles.min(MAX_DEAD_TIME),
            ..cfg
        };
        let h = cfg.cycle_ns as f64 * 1e-9 / substeps as f64;
        let alpha = |tau: f64| outerloop::feedforward::lag_alpha(tau, h);
        RobotPlant {
            cfg,
            h,
            alpha_f: alpha(cfg.filter_time_constant_s),
            alpha_p: alpha(cfg.loop_time_constant_s),
            queue: [*q0; MAX_DEAD_TIME + 1],
            head: 0,
            filt: *q0,
            q: *q0,
            v: [0.0; DOF],
            deflection: [0.0; DOF],
            trace: [*q0; MAX_SUBSTEPS + 1],
            saturated: false,
            rng,
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &PlantConfig {
        &self.cfg
    }

    /// Sets the external joint torque (N·m) acting from now on; the joints deflect by
    /// `C_j·τ` (quasi-static).
    pub fn set_external_torque(&mut self, tau: &Joints) {
        for j in 0..DOF {
            self.deflection[j] = self.cfg.joint_compliance[j] * tau[j];
        }
    }

    /// Runs one interface cycle with the command `q_c` received at its start.
    pub fn advance(&mut self, q_command: &Joints) {
        let d = self.cfg.dead_time_cycles;
        self.head = (self.head + 1) % (d + 1);
        self.queue[self.head] = *q_command;
        // The command that leaves the dead-time line now is the oldest in the ring.
        let u = self.queue[(self.head + 1) % (d + 1)];
        self.trace[0] = self.actual();
        let h = self.h;
        let a: Joints = std::array::from_fn(|j| self.cfg.max_accel[j] * h);
        let vmax = self.cfg.max_speed;
        // The speed command of the position loop: `alpha_p / h` per unit of position error.
        let gain = self.alpha_p / h;
        let mut saturated = false;
        for s in 1..=self.cfg.substeps {
            for j in 0..DOF {
                self.filt[j] += self.alpha_f * (u[j] - self.filt[j]);
                let v_star = gain * (self.filt[j] - self.q[j]);
                let v = clamp(v_star, self.v[j] - a[j], self.v[j] + a[j]);
                let v = clamp(v, -vmax[j], vmax[j]);
                saturated |= v != v_star;
                self.v[j] = v;
                self.q[j] += v * h;
            }
            self.trace[s] = self.actual();
        }
        self.saturated = saturated;
    }

    /// Displaces the joints by `dq` (rad) as an external push would; the position loop then
    /// pulls them back towards the command. Used by the runner's stability probe.
    pub fn displace(&mut self, dq: &Joints) {
        for j in 0..DOF {
            self.q[j] += dq[j];
        }
    }

    /// Puts the robot at rest at `q` with every internal state there (an operator moved it
    /// while the interface was off).
    pub fn rest_at(&mut self, q: &Joints) {
        self.queue = [*q; MAX_DEAD_TIME + 1];
        self.filt = *q;
        self.q = *q;
        self.v = [0.0; DOF];
        self.trace = [*q; MAX_SUBSTEPS + 1];
    }

    /// True joint positions now (with deflection, without measurement noise).
    pub fn actual(&self) -> Joints {
        std::array::from_fn(|j| self.q[j] + self.deflection[j])
    }

    /// Joint velocities now, rad/s.
    pub fn velocity(&self) -> Joints {
        self.v
    }

    /// What the interface reports now: `None` if it reports no actual positions.
    pub fn measured(&mut self) -> Option<Joints> {
        if !self.cfg.reports_actual {
            return None;
        }
        let mut q = self.actual();
        if self.cfg.noise_std_rad > 0.0 {
            for v in &mut q {
                *v += self.cfg.noise_std_rad * self.rng.normal();
            }
        }
        Some(q)
    }

    /// True joints at fraction `s ∈ [0, 1]` of the last cycle (linear between sub-steps).
    pub fn actual_within_last_cycle(&self, s: f64) -> Joints {
        let n = self.cfg.substeps;
        let x = (s.clamp(0.0, 1.0)) * n as f64;
        let i = (x.floor() as usize).min(n - 1);
        let w = x - i as f64;
        let (a, b) = (&self.trace[i], &self.trace[i + 1]);
        std::array::from_fn(|j| a[j] + w * (b[j] - a[j]))
    }

    /// Whether any joint hit its velocity or acceleration limit during the last cycle.
    pub fn saturated(&self) -> bool {
        self.saturated
    }
}

/// `x.clamp(lo, hi)` (NaN stays NaN) without its check that `lo ≤ hi`, which holds here
/// (`a`, `vmax` ≥ 0 are validated): the plant's inner loop runs 72 times per cycle.
fn clamp(x: f64, lo: f64, hi: f64) -> f64 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use outerloop::kinematics::models::kr6_2;

    fn step_response(cfg: PlantConfig, step: f64, cycles: usize) -> Vec<f64> {
        let q0 = [0.0; DOF];
        let mut p = RobotPlant::new(cfg, &q0, SimRng::new(1, 1));
        let cmd = [step, 0.0, 0.0, 0.0, 0.0, 0.0];
        let mut out = vec![p.measured().unwrap()[0]];
        for _ in 0..cycles {
            p.advance(&cmd);
            out.push(p.measured().unwrap()[0]);
        }
        out
    }

    /// Dead time and mean delay identified from the sampled step response, as a user would:
    /// the dead time is the last sample still at rest; the mean delay is the area between step
    /// and response (trapezoidal rule on the cycle samples).
    fn identify(y: &[f64], step: f64, t: f64) -> (usize, f64) {
        let dead = y.iter().position(|&v| v.abs() > 1e-12).unwrap() - 1;
        let area: f64 = y
            .windows(2)
            .map(|w| t * (step - 0.5 * (w[0] + w[1])))
            .sum::<f64>()
            / step;
        (dead, area)
    }

    #[test]
    fn step_response_gives_back_dead_time_and_time_constant_within_2_percent() {
        let r = kr6_2();
        for (d, tf, tp) in [(1, 0.024, 0.044), (3, 0.0, 0.080), (0, 0.010, 0.030)] {
            let cfg = PlantConfig {
                dead_time_cycles: d,
                filter_time_constant_s: tf,
                loop_time_constant_s: tp,
                ..PlantConfig::krc1(&r)
            };
            let step = 1e-3; // small: no saturation
            let y = step_response(cfg, step, 200);
            let (dead, area) = identify(&y, step, 0.012);
            assert_eq!(dead, d, "dead time for {cfg:?}");
            let lag = area - d as f64 * 0.012;
            let rel = (lag - (tf + tp)).abs() / (tf + tp);
            assert!(rel < 0.02, "lag {lag} vs {} ({rel:.4})", tf + tp);
            let total = (area - cfg.time_constant_s()).abs() / cfg.time_constant_s();
            assert!(total < 0.02);
        }
    }

    #[test]
    fn velocity_and_acceleration_limits_are_honoured() {
        let r = kr6_2();
        let cfg = PlantConfig::krc1(&r);
        let mut p = RobotPlant::new(cfg, &[0.0; DOF], SimRng::new(1, 1));
        let big = [1.0; DOF]; // rad: far beyond what one cycle allows
        let mut prev_v = [0.0; DOF];
        let mut saturated_cycles = 0;
        for _ in 0..200 {
            p.advance(&big);
            saturated_cycles += p.saturated() as usize;
            let v = p.velocity();
            for j in 0..DOF {
                assert!(v[j].abs() <= cfg.max_speed[j] * (1.0 + 1e-12));
                // Over one cycle the speed changes by at most a_max·T.
                assert!((v[j] - prev_v[j]).abs() <= cfg.max_accel[j] * 0.012 * (1.0 + 1e-9));
            }
            prev_v = v;
        }
        assert!(saturated_cycles > 10);
        // A1 of the KR 6/2 reaches its 156°/s limit on the way to 1 rad.
        let mut p = RobotPlant::new(cfg, &[0.0; DOF], SimRng::new(1, 1));
        let mut vmax: f64 = 0.0;
        for _ in 0..200 {
            p.advance(&big);
            vmax = vmax.max(p.velocity()[0].abs());
        }
        assert!((vmax - cfg.max_speed[0]).abs() < 1e-9, "{vmax}");
    }

    #[test]
    fn no_actual_position_and_noise_options() {
        let r = kr6_2();
        let mut cfg = PlantConfig::krc1(&r);
        cfg.reports_actual = false;
        let mut p = RobotPlant::new(cfg, &[0.0; DOF], SimRng::new(1, 1));
        assert_eq!(p.measured(), None);
        cfg.reports_actual = true;
        cfg.noise_std_rad = 1e-4;
        let mut p = RobotPlant::new(cfg, &[0.0; DOF], SimRng::new(1, 1));
        let n = 20_000;
        let mut sum2 = 0.0;
        for _ in 0..n {
            sum2 += p.measured().unwrap()[2].powi(2);
        }
        let std = (sum2 / n as f64).sqrt();
        assert!((std - 1e-4).abs() < 3e-6, "{std}");
    }

    #[test]
    fn deflection_follows_external_torque() {
        let r = kr6_2();
        let mut cfg = PlantConfig::krc1(&r);
        cfg.joint_compliance = [1e-5; DOF];
        let mut p = RobotPlant::new(cfg, &[0.0; DOF], SimRng::new(1, 1));
        p.set_external_torque(&[100.0, 0.0, -50.0, 0.0, 0.0, 0.0]);
        let a = p.actual();
        assert!((a[0] - 1e-3).abs() < 1e-15 && (a[2] + 5e-4).abs() < 1e-15);
    }

    #[test]
    fn trace_interpolates_within_the_cycle() {
        let r = kr6_2();
        let cfg = PlantConfig {
            dead_time_cycles: 0,
            filter_time_constant_s: 0.0,
            ..PlantConfig::krc1(&r)
        };
        let mut p = RobotPlant::new(cfg, &[0.0; DOF], SimRng::new(1, 1));
        p.advance(&[1e-3; DOF]);
        let start = p.actual_within_last_cycle(0.0);
        let end = p.actual_within_last_cycle(1.0);
        let mid = p.actual_within_last_cycle(0.5);
        assert_eq!(start, [0.0; DOF]);
        assert_eq!(end, p.actual());
        assert!(mid[0] > 0.0 && mid[0] < end[0]);
    }
}
