//! Sensor simulators: samples stamped with their capture time, delivered in arrival order after a
//! processing delay with jitter.
//!
//! - Camera (visual servoing, Sect. VI): a field every `period`, exposed at `phase + i·period`;
//!   it reports `s_a = R_sᵀ·(x_s − x_o)` (eq. 11) for its measured components, scaled by the true
//!   gain κ (a camera-to-object distance estimate that is off by a factor gives κ ≠ 1), with
//!   noise, a field of view, lost detections and optional look-ahead rows (Sect. IV-C).
//! - Force/torque sensor (Fig. 1, 4): a compliant sensor with 6×6 compliance `C = E_s⁻¹` (eq. 4)
//!   between flange and tool; contact through the environment's stiffness in series with the
//!   sensor's; it reports the wrench in its frame with noise.

use nalgebra::Vector3;
use outerloop::control::{LookAhead, MAX_LOOKAHEAD, Reading, SensorSample};
use outerloop::{Pose, Vec6};

use crate::env::{Contact, Environment};
use crate::rng::SimRng;

pub use outerloop_spec::sensor::{CameraConfig, ForceConfig, SensorConfig, Timing};

/// Contact force on the tool from the undeflected tip position, with the sensor compliance in
/// series with the environment stiffness: returns the force in the base frame (N) and the tip
/// position in the base frame.
pub fn contact_force(
    cfg: &ForceConfig,
    env: &Environment,
    t: f64,
    flange: &Pose,
) -> (Vector3<f64>, Vector3<f64>) {
    let x_bs = flange * cfg.mount;
    let tip = x_bs * nalgebra::Point3::from(cfg.tip_m);
    match env.contact(t, &tip.coords) {
        Some(Contact {
            depth_m,
            normal,
            stiffness_n_m,
        }) => {
            let n_s = x_bs.rotation.inverse() * normal.into_inner();
            let c_tt = cfg.compliance.fixed_view::<3, 3>(0, 0);
            let c_n = n_s.dot(&(c_tt * n_s));
            let f = depth_m / (c_n + 1.0 / stiffness_n_m);
            (normal.into_inner() * f, tip.coords)
        }
        None => (Vector3::zeros(), tip.coords),
    }
}

/// Wrench `[f; τ]` in the sensor frame for a base-frame force acting at the tip.
fn wrench_in_sensor(cfg: &ForceConfig, flange: &Pose, f_base: &Vector3<f64>) -> Vec6 {
    let r = (flange * cfg.mount).rotation.inverse();
    let f = r * f_base;
    let tau = cfg.tip_m.cross(&f);
    Vec6::new(f.x, f.y, f.z, tau.x, tau.y, tau.z)
}

/// The noise-free, undelayed value of the sensor for the flange at `flange` at time `t`: the
/// ground truth the runner measures errors against. Camera: `s = R_sᵀ·(x_s − x_o)` (m);
/// force: the wrench (N, N·m).
pub fn true_reading(
    cfg: &SensorConfig,
    env: &Environment,
    t: f64,
    flange: &Pose,
) -> Option<Reading> {
    match cfg {
        SensorConfig::Camera(c) => {
            let x_bs = flange * c.mount;
            let y_axis = x_bs.rotation * Vector3::y();
            let o = env.object_point(t, &x_bs, &y_axis, 0.0)?;
            let s = x_bs.rotation.inverse() * (x_bs.translation.vector - o);
            Some(Reading::Position {
                s,
                lookahead: LookAhead::NONE,
            })
        }
        SensorConfig::Force(f) => {
            let (force, _) = contact_force(f, env, t, flange);
            Some(Reading::Wrench(wrench_in_sensor(f, flange, &force)))
        }
    }
}

/// A sensor being simulated: its schedule position, pending samples and noise stream.
#[derive(Debug, Clone)]
pub struct SensorSim {
    /// Index in the scenario (copied into every sample).
    pub index: usize,
    /// Configuration.
    pub cfg: SensorConfig,
    next_capture: u64,
    pending: Vec<SensorSample>,
    rng: SimRng,
}

impl SensorSim {
    /// A sensor with its own random stream.
    pub fn new(index: usize, cfg: SensorConfig, rng: SimRng) -> Self {
        SensorSim {
            index,
            cfg,
            next_capture: 0,
            pending: Vec::with_capacity(64),
            rng,
        }
    }

    /// Time of the next capture, ns.
    pub fn next_capture_ns(&self) -> i64 {
        self.cfg.timing().schedule.at(self.next_capture)
    }

    /// Takes the capture due now at `t_ns` with the flange at `flange`; queues the sample for
    /// its arrival time.
    pub fn capture(&mut self, t_ns: i64, env: &Environment, flange: &Pose) {
        let timing = *self.cfg.timing();
        self.next_capture += 1;
        let t = t_ns as f64 * 1e-9;
        let jitter = if timing.jitter_ns > 0 {
            self.rng
                .uniform(-timing.jitter_ns as f64, timing.jitter_ns as f64)
                .round() as i64
        } else {
            0
        };
        let arrival_ns = t_ns + (timing.delay_ns + jitter).max(0);
        let lost = self.rng.chance(timing.loss_probability);
        let reading = if lost {
            Reading::Lost
        } else {
            self.measure(env, t, flange)
        };
        let sample = SensorSample {
            sensor: self.index,
            capture_ns: t_ns + timing.stamp_error_ns,
            arrival_ns,
            reading,
        };
        // Keep pending sorted by arrival (jitter may reorder captures).
        let at = self.pending.partition_point(|s| s.arrival_ns <= arrival_ns);
        self.pending.insert(at, sample);
    }

    fn measure(&mut self, env: &Environment, t: f64, flange: &Pose) -> Reading {
        match &self.cfg {
            SensorConfig::Camera(c) => {
                let x_bs = flange * c.mount;
                let y_axis = x_bs.rotation * Vector3::y();
                let r_inv = x_bs.rotation.inverse();
                let p = x_bs.translation.vector;
                let Some(o) = env.object_point(t, &x_bs, &y_axis, 0.0) else {
                    return Reading::Lost;
                };
                let truth = r_inv * (p - o);
                let mut s = Vector3::zeros();
                for i in 0..3 {
                    if c.measured[i] {
                        s[i] = c.scale * truth[i] + c.noise_std_m * self.rng.normal();
                        // The field limits the image plane (x, y); z is the depth.
                        if i < 2 && s[i].abs() > c.fov_half_width_m {
                            return Reading::Lost;
                        }
                    }
                }
                let mut lookahead = LookAhead::NONE;
                for (row, &a) in c.lookahead_m.iter().take(MAX_LOOKAHEAD).enumerate() {
                    let Some(o_row) = env.object_point(t, &x_bs, &y_axis, a) else {
                        continue;
                    };
                    let v = r_inv * (p + y_axis * a - o_row);
                    let comp = c.measured.iter().position(|&m| m).unwrap_or(0);
                    lookahead.ahead_m[row] = a;
                    lookahead.value_m[row] = c.scale * v[comp] + c.noise_std_m * self.rng.normal();
                    lookahead.len = row + 1;
                }
                Reading::Position { s, lookahead }
            }
            SensorConfig::Force(f) => {
                let (force, _) = contact_force(f, env, t, flange);
                let mut w = wrench_in_sensor(f, flange, &force);
                for i in 0..6 {
                    let scale = if i < 3 { 1.0 } else { 0.01 };
                    w[i] += scale * f.noise_std_n * self.rng.normal();
                }
                Reading::Wrench(w)
            }
        }
    }

    /// The samples captured but not yet arrived, in arrival order.
    pub fn in_flight(&self) -> &[SensorSample] {
        &self.pending
    }

    /// Moves every pending sample that has arrived by `t_ns` to `out`, in arrival order.
    pub fn deliver(&mut self, t_ns: i64, out: &mut Vec<SensorSample>) {
        let n = self.pending.partition_point(|s| s.arrival_ns <= t_ns);
        out.extend(self.pending.drain(..n));
    }
}
