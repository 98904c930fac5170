//! The desired-pose law of the paper (eqs. 6, 9, 10, 16–20): every cycle the desired pose is
//! *computed* from the actual pose at the sensing instant and the sensed deviation, not
//! accumulated.
//!
//! ```text
//! on each sample (capture t_c, reading s_a):
//!     t_s  = t_c + Δt̂                                   assumed sensing instant (eq. 13)
//!     x_s  = X(t_s)·mount                               sensor pose at t_s from the pose source
//!     x_o  = x_s − Σ u_i·κ̂·s_a,i                        the object point (eq. 18)
//!     o_i  = c_i(x_o)                                   its coordinates in the reference sensor
//!                                                       frame (frame.rs: not from the base origin)
//!     predictor.observe(t_s, o)
//! every cycle k, for i = 0..n_d:
//!     ô(t_k + iT)       = predictor                     (hold, eq. 19, eq. 20, model, look-ahead)
//!     x_d(k+i)          = x_r(k+i) with c_i(x_s,d) = ô_i + s_d,i   (eqs. 9, 17)
//!     q_d(k+i)          = IK(x_d(k+i)) nearest q_d(k+i−1)
//! q_c(k) = feedforward(q_d(k..k+n_d))                   (eq. 15; without one: q_c = q_d(k), eq. 5)
//! ```
//!
//! The pose source `X(t)` is the measured actual pose interpolated at `t` (eq. 6 with the known
//! sensing instant), the measured pose of the current cycle ignoring the stamp (what an unknown
//! delay costs), the commanded pose `x_c(t − k_Δ·T)` (eq. 16), or a model-based observer of the
//! actual joints driven by the commands (Sect. III-B).

use nalgebra::Vector3;

use crate::control::{ControlLaw, CycleInput, CycleOutput, MAX_LOOKAHEAD, Reading, Status};
use crate::error::{Error, Result};
use crate::feedforward::{Feedforward, LagModel, LagState};
use crate::geometry::Pose;
use crate::history::PoseHistory;
use crate::kinematics::{DOF, Joints, Robot};
use crate::predict::{Coords, Predictor};
use crate::reference::Reference;
use crate::safety::Tracker;
use crate::sensing::{AxisFrame, Observation, SensorModel};

mod cycle;
mod frame;
mod fusion;

use frame::Travel;

use fusion::Fusion;
pub use fusion::FusionChannel;

/// Where the law takes the robot pose at the sensing instant from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PoseSource {
    /// Measured actual pose, interpolated at the sensing instant (eq. 6 with the stamp).
    Measured,
    /// Measured actual pose of the current cycle, ignoring the stamp.
    MeasuredIgnoringStamp,
    /// Commanded pose `k_delta` cycles before the sensing instant (eq. 16).
    Commanded {
        /// `k_Δ`, cycles (≈ the robot's time constant).
        k_delta: usize,
    },
    /// The desired pose `x_d(t − k_Δ·T)` — the input of the feedforward — stands in: with a
    /// feedforward that makes the robot ideal, `x_a ≈ x_d` (`k_Δ` = the residual lag, often 0).
    /// With a feedforward, eq. 16's `x_c` leads `x_a` by the feedforward's phase advance and
    /// the loop through it can be unstable (see docs/experiments.md, Fig. 6).
    Desired {
        /// `k_Δ`, cycles.
        k_delta: usize,
    },
    /// Observer: the loop model `q̂(k+1) = q̂(k) + α·(q_c(k−d) − q̂(k))`, `α = 1 − e^(−T/τ)`
    /// ([`LagModel`], as `identify` fits it; its `rms_error_rad` is not used).
    Observer(LagModel),
}

/// Most observer dead-time cycles.
pub const MAX_OBSERVER_DEAD_TIME: usize = crate::feedforward::MAX_LAG_DEAD_TIME;

/// Limits of the set-point smoothing of Sect. IV-D.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Smoothing {
    /// Largest rate of change of the effective `s_d`, m/s.
    pub max_speed_m_s: f64,
    /// Largest acceleration of the effective `s_d`, m/s².
    pub max_accel_m_s2: f64,
}

/// Counters of a law's run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LawStats {
    /// Samples turned into observations.
    pub used: u64,
    /// Samples without a detection.
    pub lost: u64,
    /// Samples whose sensing instant was outside the pose history.
    pub out_of_history: u64,
}

/// The flange pose the law assumes at the sensing instant `t_s`: interpolated from the history,
/// or the newest entry when the stamp is ignored.
fn sensing_pose(source: PoseSource, history: &PoseHistory, t_s: i64) -> Option<Pose> {
    match source {
        PoseSource::MeasuredIgnoringStamp => history.newest(),
        _ => history.at(t_s).ok(),
    }
}

/// Settings of [`DesiredPoseLaw`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesiredPoseConfig {
    /// Control period, ns.
    pub cycle_ns: i64,
    /// Future cycles `n_d` computed each cycle (0: only the current one).
    pub n_d: usize,
    /// Pose source at the sensing instant.
    pub source: PoseSource,
    /// Length of the pose history, s (must exceed the largest sensing delay).
    pub history_s: f64,
    /// Optional smoothing of the desired sensor value (Sect. IV-D).
    pub smoothing: Option<Smoothing>,
}

/// The desired-pose law (see the module docs).
pub struct DesiredPoseLaw<R> {
    name: String,
    robot: Robot,
    reference: R,
    sensor: SensorModel,
    desired: Vector3<f64>,
    cfg: DesiredPoseConfig,
    predictor: Box<dyn Predictor>,
    feedforward: Option<Box<dyn Feedforward>>,
    history: PoseHistory,
    /// The observer's loop model (Sect. III-B), the one recursion of [`LagState`].
    observer: LagState,
    coords: Vec<Coords>,
    /// The predicted object over the horizon, before the desired value is added.
    object: Vec<Coords>,
    /// Reference poses of the horizon, and their primary sensor-frame coordinates (switching
    /// only).
    x_ref: Vec<Pose>,
    /// The instant of `x_ref[0]`, when `x_ref` holds the horizon from it.
    x_ref_t0: Option<i64>,
    /// The coordinate frames of the horizon's instants (frame.rs).
    frames: Vec<AxisFrame>,
    /// The reference's path coordinate at the horizon's instants (NaN: none).
    path: Vec<f64>,
    travel: Travel,
    /// The reference sensor's poses by instant ([`frame::PoseCache`]).
    poses: std::cell::RefCell<frame::PoseCache>,
    ref_coords: Vec<Coords>,
    q_future: Vec<Joints>,
    last_q: Joints,
    smoother: [Tracker; 3],
    smoother_started: bool,
    /// Eq. 21: weight of the reference per component, `E_d / (E_d + 1/C)` (0: pure force or
    /// sensor control, the default).
    impedance_weight: [f64; 3],
    /// Time-varying desired sensor value (Sect. V), overriding `desired` each cycle.
    profile: Option<crate::reference::Profile>,
    profile_look_ahead: bool,
    fusion: Option<Fusion>,
    /// Tool tip in the sensor frame, m, when the feedforward's force term gets the desired
    /// contact torques.
    contact_tip: Option<Vector3<f64>>,
    tau_future: Vec<Joints>,
    stats: LawStats,
}

impl<R: Reference> DesiredPoseLaw<R> {
    /// A law named `name` for `robot` following `reference` in the unsensed components, steered
    /// by the sensor `sensor` towards the desired sensor value `desired` (m, or N for force
    /// sensors), predicting with `predictor`.
    pub fn new(
        name: impl Into<String>,
        robot: Robot,
        reference: R,
        sensor: SensorModel,
        desired: Vector3<f64>,
        predictor: Box<dyn Predictor>,
        cfg: DesiredPoseConfig,
    ) -> Result<Self> {
        if cfg.cycle_ns <= 0 {
            return Err(Error::InvalidValue {
                field: "cycle_ns",
                value: cfg.cycle_ns as f64,
                reason: "must be positive",
            });
        }
        if !(cfg.history_s.is_finite() && cfg.history_s > 0.0) {
            return Err(Error::InvalidValue {
                field: "history_s",
                value: cfg.history_s,
                reason: "must be positive",
            });
        }
        if let PoseSource::Observer(m) = cfg.source
            && (m.dead_time_cycles > MAX_OBSERVER_DEAD_TIME
                || m.time_constant_s.is_nan()
                || m.time_constant_s < 0.0)
        {
            return Err(Error::InvalidValue {
                field: "observer",
                value: m.time_constant_s,
                reason: "dead time at most 32 cycles, time constant ≥ 0",
            });
        }
        let extra = match cfg.source {
            PoseSource::Commanded { k_delta } | PoseSource::Desired { k_delta } => k_delta,
            _ => 0,
        };
        let capacity = (cfg.history_s * 1e9 / cfg.cycle_ns as f64).ceil() as usize + extra + 4;
        Ok(DesiredPoseLaw {
            name: name.into(),
            robot,
            reference,
            sensor,
            desired,
            cfg,
            predictor,
            feedforward: None,
            history: PoseHistory::new(capacity),
            observer: LagState::at(&[0.0; DOF]),
            coords: vec![[0.0; 3]; cfg.n_d + 1],
            object: vec![[0.0; 3]; cfg.n_d + 1],
            x_ref: vec![Pose::identity(); cfg.n_d + 1],
            x_ref_t0: None,
            frames: vec![AxisFrame::of_sensor(&Pose::identity()); cfg.n_d + 1],
            path: vec![f64::NAN; cfg.n_d + 1],
            travel: Travel::new(capacity + cfg.n_d + 2),
            poses: std::cell::RefCell::new(frame::PoseCache::new()),
            ref_coords: vec![[0.0; 3]; cfg.n_d + 1],
            q_future: vec![[0.0; DOF]; cfg.n_d + 1],
            last_q: [0.0; DOF],
            smoother: [Tracker::default(); 3],
            smoother_started: false,
            impedance_weight: [0.0; 3],
            profile: None,
            profile_look_ahead: false,
            fusion: None,
            contact_tip: None,
            tau_future: vec![[0.0; DOF]; cfg.n_d + 1],
            stats: LawStats::default(),
        })
    }

    /// Adds the inner loop's feedforward (eq. 15). Its horizon must not exceed `n_d` (the
    /// future desired joints the law computes).
    pub fn with_feedforward(mut self, ff: Box<dyn Feedforward>) -> Result<Self> {
        if ff.horizon() > self.cfg.n_d {
            return Err(Error::InvalidValue {
                field: "n_d",
                value: self.cfg.n_d as f64,
                reason: "smaller than the feedforward's horizon: raise n_d",
            });
        }
        self.feedforward = Some(ff);
        Ok(self)
    }

    /// Impedance (eq. 21): `E_d·(x_d − x_r) + (f − f_d) = 0` along each measured direction, with
    /// the desired elasticity `e_d` (N/m per sensor-frame component) and the sensor model's
    /// compliance `C`. Combined with the contact `f = (x − x_o)/C`, the desired position is the
    /// weighted mean `x_d = w·x_r + (1 − w)·(x_o + s_d)`, `w = E_d/(E_d + 1/C)`: `E_d = 0` is
    /// force control to the desired force, `E_d → ∞` position control on the reference; in
    /// between the tool yields like a spring of stiffness `E_d` around the reference.
    pub fn with_impedance(mut self, e_d_n_per_m: [f64; 3]) -> Result<Self> {
        for c in 0..3 {
            let e = e_d_n_per_m[c];
            let comp = self.sensor.compliance_m_per_n[c];
            if !(e.is_finite() && e >= 0.0) {
                return Err(Error::InvalidValue {
                    field: "impedance",
                    value: e,
                    reason: "desired elasticity must be finite and ≥ 0 (N/m)",
                });
            }
            if e > 0.0 && comp <= 0.0 {
                return Err(Error::InvalidValue {
                    field: "impedance",
                    value: e,
                    reason: "needs a force sensor model with a compliance along that component",
                });
            }
            self.impedance_weight[c] = impedance_weight(e, comp);
        }
        Ok(self)
    }

    /// Feeds the feedforward's force term (eq. 15) with the desired contact torques
    /// `τ_d(k+i) = J(q_d(k+i))ᵀ·w_d`: the desired force `f_d` (the force sensor's desired value
    /// along its measured components, N, following a profile if one is set) acting on the tool
    /// at `tip_m` (sensor frame, m), as a wrench at the flange. This is what the joints feel in
    /// the desired contact, so a compliant arm is pre-deflected for it. Without this call the
    /// force term gets no torques.
    pub fn with_contact_torque(mut self, tip_m: Vector3<f64>) -> Result<Self> {
        if self.sensor.compliance_m_per_n.iter().all(|&c| c == 0.0) {
            return Err(Error::InvalidValue {
                field: "contact torque",
                value: 0.0,
                reason: "needs a force sensor model (with a compliance)",
            });
        }
        if !tip_m.iter().all(|v| v.is_finite()) {
            return Err(Error::InvalidValue {
                field: "contact torque tip",
                value: f64::NAN,
                reason: "must be finite",
            });
        }
        self.contact_tip = Some(tip_m);
        Ok(self)
    }

    /// Fills `tau_future[..n]` from `q_future` (see [`Self::with_contact_torque`]). The force
    /// at each horizon is the one its target implies: the target's offset from the predicted
    /// object, read back through the sensor's compliance (`s = −C·f`). That is `f_d` for force
    /// control and the eq. 21 equilibrium force with an impedance, whose target lies between
    /// `f_d`'s and the reference.
    fn contact_torques(&mut self, tip: Vector3<f64>, t_k: i64, n: usize) {
        let dt = self.cfg.cycle_ns;
        for i in 0..n {
            let f_d = match (&self.profile, self.profile_look_ahead && i > 0) {
                (Some(p), true) => {
                    let v = p.at(t_k + i as i64 * dt);
                    Vector3::new(v[0], v[1], v[2])
                }
                _ => self.desired,
            };
            let (target, object) = (self.coords[i], self.object[i]);
            let compliance = self.sensor.compliance_m_per_n;
            let f_s =
                Vector3::from_fn(
                    |c, _| match (self.sensor.measured[c], compliance[c] > 0.0) {
                        (false, _) => 0.0,
                        (true, true) => -(target[c] - object[c]) / compliance[c],
                        (true, false) => f_d[c],
                    },
                );
            let (flange, jac) = self.robot.jacobian(&self.q_future[i]);
            let xs = flange * self.sensor.mount;
            let f = xs.rotation * f_s;
            let arm = xs.transform_point(&tip.into()).coords - flange.translation.vector;
            let m = arm.cross(&f);
            let w = crate::geometry::Vec6::new(f.x, f.y, f.z, m.x, m.y, m.z);
            let tau = jac.transpose() * w;
            self.tau_future[i] = std::array::from_fn(|j| tau[j]);
        }
    }

    /// Follows a time-varying desired sensor value `s_d(t)` (Sect. V); its first three values are
    /// the sensor-frame components (m, or N for force sensors). With `look_ahead` the future
    /// desired poses use `s_d(t_k + i·T)`, so the feedforward sees the profile coming; without,
    /// every horizon uses the current value (the simpler alternative).
    pub fn with_desired_profile(
        mut self,
        profile: crate::reference::Profile,
        look_ahead: bool,
    ) -> Self {
        self.profile = Some(profile);
        self.profile_look_ahead = look_ahead;
        self
    }

    /// Fuses further sensors into the object estimate (Sect. V): every cycle each sensor's
    /// prediction is weighted by the inverse of its declared variance, per component (the
    /// primary sensor has `primary_variance_m2`). No weight depends on the robot's dynamics.
    /// The channels' measured axes must be those of the primary sensor (same mount orientation).
    pub fn with_fusion(
        mut self,
        primary_variance_m2: [f64; 3],
        channels: Vec<FusionChannel>,
    ) -> Result<Self> {
        for v in primary_variance_m2
            .iter()
            .chain(channels.iter().flat_map(|c| c.variance_m2.iter()))
        {
            if !(v.is_finite() && *v > 0.0) {
                return Err(Error::InvalidValue {
                    field: "variance",
                    value: *v,
                    reason: "every declared variance must be positive",
                });
            }
        }
        for c in &channels {
            if c.model.mount.rotation.angle_to(&self.sensor.mount.rotation) > 1e-9 {
                return Err(Error::InvalidValue {
                    field: "fusion",
                    value: c.model.sensor as f64,
                    reason: "a fused sensor must be mounted with the primary sensor's orientation",
                });
            }
        }
        let n = self.cfg.n_d + 1;
        let primary = self.sensor.mount;
        let offset = channels
            .iter()
            .map(|ch| {
                let s_d = ch.model.desired_m(&ch.desired);
                let d = primary.rotation.inverse()
                    * (ch.model.mount.translation.vector - primary.translation.vector);
                std::array::from_fn(|c| s_d[c] - d[c])
            })
            .collect();
        let mut mask = self.sensor.measured;
        for ch in &channels {
            for (m, c) in mask.iter_mut().zip(ch.model.measured) {
                *m |= c;
            }
        }
        self.fusion = Some(Fusion {
            primary_variance_m2,
            coords: channels.iter().map(|_| vec![[0.0; 3]; n]).collect(),
            ok: vec![false; channels.len()],
            contact: vec![true; channels.len()],
            offset,
            mask,
            last_ns: vec![None; channels.len()],
            channels,
            switch: None,
            aging_m_per_s: 0.0,
            last_primary_ns: None,
        });
        Ok(self)
    }

    /// Lets fused estimates age (after [`Self::with_fusion`]): each sensor's weight becomes
    /// `1/(σ² + (a·age)²)`, where `age` is the time from its newest observation to the instant
    /// predicted and `a` (m/s) a declared rate at which an estimate loses accuracy, such as the
    /// object's unpredicted speed. Like the noise it describes the sensors and the task, not the
    /// robot. Without it a slow, accurate sensor outweighs a fresh one however old its estimate.
    pub fn with_fusion_aging(mut self, a_m_per_s: f64) -> Result<Self> {
        let Some(f) = self.fusion.as_mut().filter(|f| f.switch.is_none()) else {
            return Err(Error::InvalidValue {
                field: "fusion aging",
                value: a_m_per_s,
                reason: "needs fused sensors (with_fusion)",
            });
        };
        if !(a_m_per_s.is_finite() && a_m_per_s >= 0.0) {
            return Err(Error::InvalidValue {
                field: "fusion aging",
                value: a_m_per_s,
                reason: "must be finite and ≥ 0 (m/s)",
            });
        }
        f.aging_m_per_s = a_m_per_s;
        Ok(self)
    }

    /// Switches during motion from the primary sensor to `channel` (Sect. V): from `at_ns` the
    /// target of the desired pose blends from the primary's (its object estimate plus its
    /// `s_d`) to the channel's (plus the channel's `s_d`) over `ramp_ns` with the C² weight
    /// `10s³ − 15s⁴ + 6s⁵` (0: an instant switch). The two may measure different components: a
    /// sensor that does not measure a component stands for the reference there, so a component
    /// only the primary measures returns smoothly to the reference trajectory, and one only the
    /// channel measures leaves it smoothly.
    pub fn with_switch(mut self, channel: FusionChannel, at_ns: i64, ramp_ns: i64) -> Result<Self> {
        if ramp_ns < 0 {
            return Err(Error::InvalidValue {
                field: "switch ramp",
                value: ramp_ns as f64 * 1e-9,
                reason: "must be ≥ 0 s",
            });
        }
        let v = channel.variance_m2;
        self = self.with_fusion(v, vec![channel])?;
        if let Some(f) = self.fusion.as_mut() {
            f.switch = Some((at_ns, ramp_ns));
        }
        Ok(self)
    }

    /// Changes the desired sensor value `s_d` (a time-varying target, Sect. V).
    pub fn set_desired(&mut self, desired: Vector3<f64>) {
        self.desired = desired;
    }

    /// Counters of the current run.
    pub fn stats(&self) -> LawStats {
        self.stats
    }

    /// The future desired joints of the last cycle, `q_d(k..k+n_d)`.
    pub fn future_joints(&self) -> &[Joints] {
        &self.q_future
    }

    fn observe(&mut self, capture_ns: i64, reading: &Reading, t_k: i64) {
        let Some(s) = self.sensor.reading_m(reading) else {
            self.stats.lost += 1;
            return;
        };
        let t_s = capture_ns + self.sensor.time_offset_ns;
        let Some(flange) = sensing_pose(self.cfg.source, &self.history, t_s) else {
            self.stats.out_of_history += 1;
            return;
        };
        let xs = self.sensor.sensor_pose(&flange);
        let (tau, frame) = self.observation_frame(t_s, &self.sensor.object_point(&xs, &s));
        let o = self.sensor.object_coordinates(&xs, &s, &frame);
        let mut obs = Observation::at(t_s, o);
        if self.predictor.uses_path() {
            obs.path_m = self.reference.path_position(tau).unwrap_or(f64::NAN);
        }
        if let Reading::Position { lookahead, .. } = reading
            && lookahead.len > 0
        {
            self.look_ahead(&mut obs, &xs, lookahead, tau, t_k);
        }
        self.predictor.observe(&obs);
        if let Some(f) = self.fusion.as_mut() {
            f.last_primary_ns = Some(t_s);
        }
        self.stats.used += 1;
    }

    /// Maps look-ahead rows to the instants the sensor will be there and to the object
    /// coordinate it will measure then. A row at distance `a` along the sensor's y axis is the
    /// point `p = x_s + a·y − κ̂·v·u` (`u` the measured axis, `v` the row's value); the reference
    /// says when the sensor's origin will have moved by `a` along that y axis from where it was
    /// at the observation's reference instant `tau` (scanned cycle by cycle up to the law's
    /// horizon, so a row behind the tool becomes a row ahead after a reversal, and a row is
    /// timed by the reference's actual speed through the reversal, not by the speed at the
    /// capture); the coordinate is `p`'s in the reference sensor frame of that instant (on a
    /// curved path the axis turns: measured along the capture's axis, a row 40 mm ahead on a
    /// 1 m arc would be 0.8 mm off). Rows the sensor does not reach within the horizon are left
    /// out.
    fn look_ahead(
        &self,
        obs: &mut Observation,
        xs: &Pose,
        rows: &crate::control::LookAhead,
        tau: i64,
        t_k: i64,
    ) {
        let Some(c) = self.sensor.measured.iter().position(|&m| m) else {
            return;
        };
        let dt = self.cfg.cycle_ns;
        let with_path = self.predictor.uses_path();
        let y = xs.rotation * Vector3::y();
        let u = xs.rotation * Vector3::ith(c, 1.0);
        let start = self.reference_sensor(tau).translation.vector;
        let end = t_k + (self.cfg.n_d as i64 + 2) * dt;
        // d(t): the reference sensor's displacement along y since the reference instant.
        let (mut t0, mut d0) = (tau, 0.0);
        let mut found = [false; MAX_LOOKAHEAD];
        let mut n = 0;
        while t0 < end && n < rows.len {
            let t1 = (t0 + dt).min(end);
            let x1 = self.reference_sensor(t1);
            let d1 = y.dot(&(x1.translation.vector - start));
            for r in 0..rows.len {
                let a = rows.ahead_m[r];
                if found[r] || a == 0.0 || (a - d0) * (a - d1) > 0.0 || d1 == d0 {
                    continue;
                }
                found[r] = true;
                let w = (a - d0) / (d1 - d0);
                let t_r = t0 + (w * (t1 - t0) as f64) as i64;
                let x_r = self.reference_sensor(t_r);
                let p = xs.translation.vector + y * a - u * (self.sensor.kappa * rows.value_m[r]);
                obs.ahead_t_ns[n] = t_r;
                obs.ahead_o[n] = self.travel.frame(t_r, &x_r).coordinate(c, &p);
                if with_path {
                    obs.ahead_path_m[n] = self.reference.path_position(t_r).unwrap_or(f64::NAN);
                }
                n += 1;
            }
            (t0, d0) = (t1, d1);
        }
        obs.ahead_len = n;
    }

    fn record_pose(&mut self, t_ns: i64, q: &Joints) -> Result<()> {
        let x = self.robot.forward(q);
        self.history.push(t_ns, x)
    }

    fn effective_desired(
        &mut self,
        first_target: Option<(&Pose, &AxisFrame, &Coords)>,
    ) -> Vector3<f64> {
        let s_d = self.sensor.desired_m(&self.desired);
        let Some(lim) = self.cfg.smoothing else {
            return s_d;
        };
        if !self.smoother_started {
            // Start so that the first target equals the reference: no initial step.
            let Some((xr, frame, o)) = first_target else {
                return s_d;
            };
            let r = self.sensor.frame_coordinates(xr, frame);
            for i in 0..3 {
                self.smoother[i] = Tracker {
                    x: r[i] - o[i],
                    v: 0.0,
                };
            }
            self.smoother_started = true;
        }
        let dt = self.cfg.cycle_ns as f64 * 1e-9;
        for i in 0..3 {
            self.smoother[i].step(s_d[i], lim.max_speed_m_s, lim.max_accel_m_s2, dt);
        }
        Vector3::new(self.smoother[0].x, self.smoother[1].x, self.smoother[2].x)
    }
}

impl<R: Reference + Send> ControlLaw for DesiredPoseLaw<R> {
    fn name(&self) -> &str {
        &self.name
    }

    fn map_state(&self) -> Option<crate::predict::MapState> {
        self.predictor.map_state()
    }

    fn reset(&mut self, q0: &Joints, t0_ns: i64) -> Result<()> {
        self.history.clear();
        self.x_ref_t0 = None;
        let xs0 = self.reference_sensor(t0_ns);
        self.travel.restart(t0_ns, &xs0);
        self.predictor.reset();
        if let Some(f) = self.fusion.as_mut() {
            for ch in f.channels.iter_mut() {
                ch.predictor.reset();
            }
            f.last_primary_ns = None;
            f.last_ns.fill(None);
        }
        self.stats = LawStats::default();
        self.smoother_started = false;
        self.last_q = *q0;
        self.observer = LagState::at(q0);
        if let Some(ff) = self.feedforward.as_mut() {
            ff.reset(q0);
        }
        // The robot rested at q0 before the start: samples taken just before t0 find it.
        let lead = match self.cfg.source {
            PoseSource::Commanded { k_delta } | PoseSource::Desired { k_delta } => {
                k_delta as i64 * self.cfg.cycle_ns
            }
            _ => 0,
        };
        let span = (self.cfg.history_s * 1e9) as i64;
        self.record_pose(t0_ns - span, q0)?;
        if lead > 0 {
            self.record_pose(t0_ns + lead, q0)?;
        }
        Ok(())
    }

    fn step(&mut self, input: &CycleInput<'_>, output: &mut CycleOutput) -> Result<()> {
        // The paper's data path, one block per equation.
        let t_k = input.t_ns;
        self.pose_source_before(input)?; // X(t_k) into the history (eq. 6 / observer)
        self.observe_samples(input); // o = c(X(t_s)·mount − u·κ̂·s) (eqs. 13, 18)
        let mut have = self.predict(t_k); // x̂_o(k..k+n_d) (Sect. IV) + s_d (eq. 17)
        let mut mask = self.sensor.measured;
        if let Some((covered, m)) = self.fuse_channels(t_k, have) {
            // fusion / switching (Sect. V)
            have = covered;
            mask = m;
        }
        let x_d0 = self.desired_joints(have, &mask)?; // eqs. 9, 21; IK
        self.feed_forward(t_k, output); // eq. 15
        output.x_desired = x_d0;
        output.status = if have {
            Status::Running
        } else {
            Status::Holding
        };
        self.pose_source_after(t_k, output) // eq. 16 stand-ins, observer
    }
}

/// Eq. 21: the reference's weight `w = E_d/(E_d + 1/C)` of a desired elasticity `e_d` (N/m)
/// against a sensor of compliance `compliance` (m/N); 0 without an elasticity. The law's and
/// the certificate's one formula.
pub fn impedance_weight(e_d: f64, compliance: f64) -> f64 {
    if e_d > 0.0 {
        e_d / (e_d + 1.0 / compliance)
    } else {
        0.0
    }
}
