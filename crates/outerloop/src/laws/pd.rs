//! The baseline: the accumulating PD law of eq. (1), hybrid with the reference (eq. 9),
//!
//! ```text
//! x_c(0)  = x_a(0)                                                     (eq. 2)
//! on each new sample:  Δs(k) = s_d − κ̂·s_a(k)                         (sensor frame, measured components)
//!                      c(k)  = c(k−1) + K_p·Δs(k) + K_d·(Δs(k) − Δs(k−1))
//! every cycle:         x_c   = x_r(t_k) shifted by Σ_i u_i·c_i,   q_c = IK(x_c)
//! ```
//!
//! The correction `c` accumulates in the sensor frame along the measured directions `u_i`, so a
//! tool-oriented task frame (the paper's radial component) keeps its meaning while the tool turns.
//! The law runs its update once per sensor sample; between samples it holds `c`.

use nalgebra::Vector3;

use crate::control::{ControlLaw, CycleInput, CycleOutput, Status};
use crate::error::Result;
use crate::kinematics::{Joints, Robot};
use crate::reference::Reference;
use crate::sensing::{AxisFrame, SensorModel};

/// The PD law of eq. (1).
pub struct PdLaw<R> {
    name: String,
    robot: Robot,
    reference: R,
    sensor: SensorModel,
    desired: Vector3<f64>,
    kp: [f64; 3],
    kd: [f64; 3],
    c: [f64; 3],
    prev: Option<[f64; 3]>,
    last_q: Joints,
    profile: Option<crate::reference::Profile>,
    per_cycle: bool,
    newest: Option<[f64; 3]>,
    /// Since when (ns) every cycle's command has been changed by a limiter (see
    /// [`ControlLaw::sent`]); `None`: the last cycle's passed.
    limited_since: Option<i64>,
    /// Whether the last cycle's command was changed.
    limited: bool,
    /// Time of the last accumulated sample, ns.
    last_sample_ns: i64,
}

impl<R: Reference> PdLaw<R> {
    /// A PD law with diagonal gains `kp`, `kd` (per sensor-frame component).
    pub fn new(
        name: impl Into<String>,
        robot: Robot,
        reference: R,
        sensor: SensorModel,
        desired: Vector3<f64>,
        kp: [f64; 3],
        kd: [f64; 3],
    ) -> Self {
        PdLaw {
            name: name.into(),
            robot,
            reference,
            sensor,
            desired,
            kp,
            kd,
            c: [0.0; 3],
            prev: None,
            last_q: [0.0; 6],
            profile: None,
            per_cycle: false,
            newest: None,
            limited_since: None,
            limited: false,
            last_sample_ns: i64::MIN,
        }
    }

    /// The other reading of eq. 1: the update every control cycle with the newest sample,
    /// also when no new one arrived (the same deviation counted again each cycle until the
    /// next sample). Not the default: with the paper's gains it diverges on Fig. 5 (see
    /// docs/scenarios.md).
    pub fn per_cycle(mut self) -> Self {
        self.per_cycle = true;
        self
    }

    /// Follows a time-varying desired sensor value `s_d(t)` (its first three values, the
    /// sensor-frame components) instead of the constant one.
    pub fn with_desired_profile(mut self, profile: crate::reference::Profile) -> Self {
        self.profile = Some(profile);
        self
    }

    /// The accumulated correction along the measured directions, m.
    pub fn correction(&self) -> [f64; 3] {
        self.c
    }
}

impl<R> PdLaw<R> {
    /// `c += K_p·Δs + K_d·(Δs − Δs_prev)` along the measured components.
    fn accumulate(&mut self, ds: [f64; 3]) {
        let prev = self.prev.unwrap_or(ds);
        for i in 0..3 {
            if self.sensor.measured[i] {
                self.c[i] += self.kp[i] * ds[i] + self.kd[i] * (ds[i] - prev[i]);
            }
        }
        self.prev = Some(ds);
    }
}

impl<R: Reference + Send> ControlLaw for PdLaw<R> {
    fn name(&self) -> &str {
        &self.name
    }

    fn reset(&mut self, q0: &Joints, _t0_ns: i64) -> Result<()> {
        self.c = [0.0; 3];
        self.prev = None;
        self.newest = None;
        self.limited_since = None;
        self.limited = false;
        self.last_sample_ns = i64::MIN;
        self.last_q = *q0;
        Ok(())
    }

    fn step(&mut self, input: &CycleInput<'_>, output: &mut CycleOutput) -> Result<()> {
        if let Some(p) = &self.profile {
            let v = p.at(input.t_ns);
            self.desired = Vector3::new(v[0], v[1], v[2]);
        }
        let s_d = self.sensor.desired_m(&self.desired);
        if !self.limited {
            self.limited_since = None;
        }
        self.limited = false;
        // Anti-windup (conditional integration): a limiter that has been shaping since before
        // the last sample has not delivered that update in a whole sample period; a new
        // deviation is then not added to it (while it catches up within a sample period, the
        // law integrates as without a limiter).
        let wound_up = self.limited_since.is_some_and(|t| t <= self.last_sample_ns);
        let mut fresh = false;
        for sample in input.samples {
            if sample.sensor != self.sensor.sensor {
                continue;
            }
            let Some(s) = self.sensor.reading_m(&sample.reading) else {
                continue;
            };
            let ds: [f64; 3] = std::array::from_fn(|i| s_d[i] - s[i]);
            self.newest = Some(ds);
            if !self.per_cycle && !wound_up {
                self.accumulate(ds);
                self.last_sample_ns = input.t_ns;
            } else if wound_up {
                self.prev = Some(ds);
            }
            fresh = true;
        }
        if let (true, Some(ds), false) = (self.per_cycle, self.newest, wound_up) {
            self.accumulate(ds);
            self.last_sample_ns = input.t_ns;
        }
        let x_r = self.reference.pose(input.t_ns);
        // The reference shifted by the accumulated correction along its sensor axes.
        let frame = AxisFrame::of_sensor(&self.sensor.sensor_pose(&x_r));
        let r = self.sensor.frame_coordinates(&x_r, &frame);
        let target: [f64; 3] = std::array::from_fn(|i| r[i] + self.c[i]);
        let x_c = self.sensor.desired_flange(&x_r, &target, &frame);
        let q = self.robot.ik_nearest(&x_c, &self.last_q)?;
        self.last_q = q;
        output.q_command = q;
        output.x_desired = x_c;
        output.status = if fresh || self.prev.is_some() {
            Status::Running
        } else {
            Status::Holding
        };
        Ok(())
    }

    /// Anti-windup: the next sample's deviation is not accumulated while the limiter has not
    /// delivered the request (conditional integration), and IK continues from the sent joints.
    fn sent(&mut self, q_sent: &Joints, t_ns: i64) {
        self.limited = true;
        self.limited_since.get_or_insert(t_ns);
        self.last_q = *q_sent;
    }
}
