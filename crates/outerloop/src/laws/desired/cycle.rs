//! The steps of one cycle of the desired-pose law, in order: pose source, observations,
//! prediction, fusion, desired joints, feedforward, stand-ins.

use super::*;

impl<R: Reference + Send> DesiredPoseLaw<R> {
    /// The pose source before the law acts: the measured pose (eq. 6) or the observer's
    /// estimate enters the history at `t_k`.
    pub(super) fn pose_source_before(&mut self, input: &CycleInput<'_>) -> Result<()> {
        let t_k = input.t_ns;
        match self.cfg.source {
            PoseSource::Measured | PoseSource::MeasuredIgnoringStamp => {
                let q = input.q_actual.ok_or(Error::InvalidValue {
                    field: "q_actual",
                    value: f64::NAN,
                    reason: "the robot reports no actual position; use the commanded or observer pose source",
                })?;
                self.record_pose(t_k, &q)
            }
            PoseSource::Observer(_) => {
                let q = *self.observer.position();
                self.record_pose(t_k, &q)
            }
            PoseSource::Commanded { .. } | PoseSource::Desired { .. } => Ok(()),
        }
    }

    /// Every sample turned into an object observation at its sensing instant (eqs. 13, 18):
    /// the primary sensor's into the predictor, fused sensors' into theirs.
    pub(super) fn observe_samples(&mut self, input: &CycleInput<'_>) {
        let t_k = input.t_ns;
        for s in input.samples {
            if s.sensor == self.sensor.sensor {
                self.observe(s.capture_ns, &s.reading, t_k);
            } else if let Some(mut f) = self.fusion.take() {
                // Taken out for the cycle's frame (`&self`) and put back below.
                for (j, ch) in f.channels.iter_mut().enumerate() {
                    if ch.model.sensor != s.sensor {
                        continue;
                    }
                    if let (Some(th), Reading::Wrench(w)) = (ch.contact_threshold_n, &s.reading) {
                        let touching = (0..3).any(|c| ch.model.measured[c] && w[c].abs() > th);
                        f.contact[j] = touching;
                        if !touching {
                            continue;
                        }
                    }
                    let Some(r) = ch.model.reading_m(&s.reading) else {
                        continue;
                    };
                    let t_s = s.capture_ns + ch.model.time_offset_ns;
                    if let Some(flange) = sensing_pose(self.cfg.source, &self.history, t_s) {
                        // The channel's object point in the primary's frame.
                        let xs = ch.model.sensor_pose(&flange);
                        let p_o = ch.model.object_point(&xs, &r);
                        let (_, frame) = self.observation_frame(t_s, &p_o);
                        let o = ch.model.object_coordinates(&xs, &r, &frame);
                        ch.predictor.observe(&Observation::at(t_s, o));
                        f.last_ns[j] = Some(t_s);
                    }
                }
                self.fusion = Some(f);
            }
        }
    }

    /// The predicted object over the horizon plus the desired sensor value: the sensor-frame
    /// targets of eq. 17, in `coords[..=n_d]` (and the reference poses in `x_ref`). False while
    /// nothing has been observed.
    pub(super) fn predict(&mut self, t_k: i64) -> bool {
        if let Some(p) = &self.profile {
            let v = p.at(t_k);
            self.desired = Vector3::new(v[0], v[1], v[2]);
        }
        let n = self.cfg.n_d + 1;
        let dt = self.cfg.cycle_ns;
        if self.predictor.uses_path() {
            for (i, s) in self.path[..n].iter_mut().enumerate() {
                *s = self
                    .reference
                    .path_position(t_k + i as i64 * dt)
                    .unwrap_or(f64::NAN);
            }
            self.predictor.set_path(&self.path[..n]);
        }
        let have = self.predictor.predict(t_k, dt, &mut self.coords[..n]);
        self.object[..n].copy_from_slice(&self.coords[..n]);
        // The reference is a function of time: the poses of instants the last cycle's horizon
        // held are moved, only the new ones are computed.
        let kept = match self.x_ref_t0 {
            Some(t0) if t_k >= t0 && (t_k - t0) % dt == 0 => {
                n.saturating_sub(((t_k - t0) / dt).try_into().unwrap_or(usize::MAX))
            }
            _ => 0,
        };
        self.x_ref.copy_within(n - kept..n, 0);
        self.frames.copy_within(n - kept..n, 0);
        for i in kept..n {
            let t = t_k + i as i64 * dt;
            self.x_ref[i] = self.reference.pose(t);
            let xs = self.x_ref[i] * self.sensor.mount;
            self.frames[i] = self.travel.extend(t, &xs);
        }
        self.x_ref_t0 = Some(t_k);
        let first = self.coords[0];
        let (x_r0, frame0) = (self.x_ref[0], self.frames[0]);
        let s_d0 = self.effective_desired(have.then_some((&x_r0, &frame0, &first)));
        // The future s_d: the profile's future values, through the same smoothing as the
        // current one (a copy of the smoother run ahead), so that the horizon and the current
        // cycle agree (Sect. IV-D applied to the whole future of s_d).
        let mut ahead = self.smoother;
        let dt_s = dt as f64 * 1e-9;
        for i in 0..n {
            let s_d = match (&self.profile, self.profile_look_ahead && i > 0) {
                (Some(p), true) => {
                    let v = p.at(t_k + i as i64 * dt);
                    let raw = self.sensor.desired_m(&Vector3::new(v[0], v[1], v[2]));
                    match (self.cfg.smoothing, self.smoother_started) {
                        (Some(lim), true) => {
                            for (c, tr) in ahead.iter_mut().enumerate() {
                                tr.step(raw[c], lim.max_speed_m_s, lim.max_accel_m_s2, dt_s);
                            }
                            Vector3::new(ahead[0].x, ahead[1].x, ahead[2].x)
                        }
                        _ => raw,
                    }
                }
                _ => s_d0,
            };
            for c in 0..3 {
                self.coords[i][c] += s_d[c];
            }
        }
        have
    }

    /// Fusion and switching (Sect. V): the fused sensors' targets blended into `coords`.
    /// Returns whether every component is covered and the components now measured, or `None`
    /// without fused sensors.
    pub(super) fn fuse_channels(&mut self, t_k: i64, have: bool) -> Option<(bool, [bool; 3])> {
        let n = self.cfg.n_d + 1;
        let dt = self.cfg.cycle_ns;
        let f = self.fusion.as_mut()?;
        for (j, ch) in f.channels.iter_mut().enumerate() {
            f.ok[j] = ch.predictor.predict(t_k, dt, &mut f.coords[j][..n]) && f.contact[j];
        }
        // Switching stands in the reference where a sensor does not measure.
        if f.switch.is_some() {
            for i in 0..n {
                self.ref_coords[i] = self
                    .sensor
                    .frame_coordinates(&self.x_ref[i], &self.frames[i]);
            }
        }
        let covered = f.blend(
            t_k,
            dt,
            &self.sensor.measured,
            have,
            &mut self.coords[..n],
            &self.ref_coords[..n],
        );
        Some((covered && (have || f.ok.iter().any(|&o| o)), f.mask))
    }

    /// The desired poses of the horizon (eq. 9: the targets along the measured components
    /// `mask`, the reference elsewhere; eq. 21's impedance blend towards the reference) and
    /// their joints by IK, each nearest the previous; `q_future[..=n_d]`. Returns `x_d(k)`.
    pub(super) fn desired_joints(&mut self, have: bool, mask: &[bool; 3]) -> Result<Pose> {
        let n = self.cfg.n_d + 1;
        let mut prev = self.last_q;
        let mut branch = None;
        let mut x_d0 = self.x_ref[0];
        for i in 0..n {
            let x_r = self.x_ref[i];
            let x_d = if have {
                let target = &mut self.coords[i];
                if self.impedance_weight.iter().any(|&w| w > 0.0) {
                    // Eq. 21: blend towards the reference's coordinate along each axis.
                    let r = self.sensor.frame_coordinates(&x_r, &self.frames[i]);
                    for (c, t) in target.iter_mut().enumerate() {
                        let w = self.impedance_weight[c];
                        *t = w * r[c] + (1.0 - w) * *t;
                    }
                }
                self.sensor
                    .place_flange(&x_r, target, mask, &self.frames[i])
            } else {
                x_r
            };
            if i == 0 {
                x_d0 = x_d;
            }
            let q = self.robot.ik_track_next(&x_d, &prev, &mut branch)?;
            self.q_future[i] = q;
            prev = q;
        }
        self.last_q = self.q_future[0];
        Ok(x_d0)
    }

    /// The inner loop's feedforward (eq. 15) on `q_future` (and the desired contact torques),
    /// or `q_c = q_d(k)` without one.
    pub(super) fn feed_forward(&mut self, t_k: i64, output: &mut CycleOutput) {
        let n = self.cfg.n_d + 1;
        // The feedforward reads τ_d(k..=k+horizon) only.
        let n_tau = match (self.contact_tip, &self.feedforward) {
            (Some(tip), Some(ff)) => {
                let m = (ff.horizon() + 1).min(n);
                self.contact_torques(tip, t_k, m);
                m
            }
            _ => 0,
        };
        match self.feedforward.as_mut() {
            Some(ff) => {
                let tau: &[Joints] = &self.tau_future[..n_tau];
                ff.command(&self.q_future, tau, &mut output.q_command);
            }
            None => output.q_command = self.q_future[0],
        }
    }

    /// Pose sources that stand in for the measurement advance on the command: x_c or x_d
    /// enters the history `k_Δ` cycles ahead (eq. 16), the observer steps its loop model.
    pub(super) fn pose_source_after(&mut self, t_k: i64, output: &CycleOutput) -> Result<()> {
        let dt = self.cfg.cycle_ns;
        match self.cfg.source {
            PoseSource::Commanded { k_delta } => {
                let q = output.q_command;
                self.record_pose(t_k + k_delta as i64 * dt, &q)
            }
            PoseSource::Desired { k_delta } => {
                let q = self.q_future[0];
                self.record_pose(t_k + k_delta as i64 * dt, &q)
            }
            PoseSource::Observer(m) => {
                let alpha = m.alpha(dt as f64 * 1e-9);
                self.observer
                    .advance(&output.q_command, m.dead_time_cycles, alpha);
                Ok(())
            }
            PoseSource::Measured | PoseSource::MeasuredIgnoringStamp => Ok(()),
        }
    }
}
