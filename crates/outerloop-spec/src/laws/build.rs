//! Building a law: its predictor and its pose source from the spec and what it learned.

use nalgebra::Vector3;
use outerloop::control::ControlLaw;
use outerloop::laws::{
    DesiredPoseConfig, DesiredPoseLaw, FollowReference, FusionChannel, PdLaw, PoseSource, Smoothing,
};
use outerloop::predict::{
    Extrapolate, Hold, LookAheadPredictor, MotionKind, MotionModel, Predictor, Supervised,
};
use outerloop::sensing::SensorModel;

use crate::cell::Cell;
use crate::error::ScenarioError;
use crate::learn::World;
use crate::sensor::SensorConfig;
use crate::task::TaskSwitch;

use super::*;

/// The eq. 20 oracle of a world for a sensor model (see [`World::oracle`]).
pub(crate) type Oracle<'a> = dyn Fn(&SensorModel) -> Result<Box<dyn Predictor>, String> + 'a;

/// The error of field `f` of the law at `field` (e.g. `law[2]`) in `file`: value `v`, `reason`.
pub(crate) fn law_error(
    file: &str,
    field: &str,
    f: &str,
    v: String,
    reason: &str,
) -> ScenarioError {
    ScenarioError {
        file: file.to_owned(),
        field: format!("{field}.{f}"),
        value: v,
        reason: reason.to_owned(),
    }
}

/// What a further sensor's channel of a desired-pose law is built from.
struct Channels<'a> {
    /// The law (its horizon set).
    spec: &'a DesiredSpec,
    prepared: &'a Prepared,
    cell: &'a Cell,
    oracle: &'a Oracle<'a>,
    /// The law's primary sensor.
    primary: usize,
    kappa: f64,
    file: &'a str,
    field: &'a str,
}

impl Channels<'_> {
    /// Sensor `j` as a further channel (field `f` in errors): the law's predictor (fitted on
    /// that sensor for eq. 19), weighted by its declared noise variance.
    fn channel(
        &self,
        f: &str,
        j: usize,
        components: &[bool; 6],
        desired: &[f64],
    ) -> Result<FusionChannel, ScenarioError> {
        let (cell, primary) = (self.cell, self.primary);
        let err = |f: &str, v: String, reason: &str| law_error(self.file, self.field, f, v, reason);
        if j >= cell.sensors.len() || j == primary {
            return Err(err(
                f,
                j.to_string(),
                "must name another sensor of the scenario",
            ));
        }
        let mut model = sensor_model_of(cell, j, components);
        model.kappa = self.kappa;
        Ok(FusionChannel {
            model,
            predictor: self.spec.predictor(
                self.prepared.channel(j),
                cell,
                self.oracle,
                &model,
                self.prepared,
                (self.file, self.field),
            )?,
            variance_m2: noise_variance(cell, j),
            desired: Vector3::new(desired[0], desired[1], desired[2]),
            // Out of contact a force sensor says nothing about the surface: below three noise
            // deviations a reading is not an observation.
            contact_threshold_n: match &cell.sensors[j] {
                SensorConfig::Force(f) => Some(3.0 * f.noise_std_n),
                SensorConfig::Camera(_) => None,
            },
        })
    }
}

impl Sensing {
    /// The law's primary sensor and its model (κ̂ and Δt̂ applied), after checking the fields
    /// every sensor-driven kind shares.
    pub(crate) fn primary_model(
        &self,
        cell: &Cell,
        file: &str,
        field: &str,
    ) -> Result<(usize, SensorModel), ScenarioError> {
        let err = |f: &str, v: String, reason: &str| law_error(file, field, f, v, reason);
        if !(self.kappa.is_finite() && self.kappa > 0.0) {
            return Err(err("kappa", self.kappa.to_string(), "must be positive"));
        }
        if !self.time_offset_ms.is_finite() {
            return Err(err(
                "time_offset_ms",
                self.time_offset_ms.to_string(),
                "must be finite",
            ));
        }
        let primary = self.sensor.unwrap_or(cell.task.sensor);
        if primary >= cell.sensors.len() {
            return Err(err(
                "sensor",
                primary.to_string(),
                "the scenario has no sensor with this index",
            ));
        }
        let mut model = sensor_model_of(cell, primary, &cell.task.components);
        model.kappa = self.kappa;
        model.time_offset_ns = (self.time_offset_ms * 1e6).round() as i64;
        Ok((primary, model))
    }
}

impl LawSpec {
    /// Builds the law on `cell` from what [`LawSpec::prepare`] learned (no scenario: everything
    /// learned is in `prepared`); `world` offers the oracle predictor, if it has one.
    pub fn build_prepared(
        &self,
        prepared: &Prepared,
        cell: &Cell,
        reference: ScenarioReference,
        world: &dyn World,
        file: &str,
        field: &str,
    ) -> Result<Box<dyn ControlLaw + Send>, ScenarioError> {
        let err = |f: &str, v: String, reason: &str| law_error(file, field, f, v, reason);
        let name = self.display_name();
        let oracle = |m: &SensorModel| world.oracle(reference, m);
        let desired = Vector3::new(
            cell.task.desired[0],
            cell.task.desired[1],
            cell.task.desired[2],
        );
        let robot = cell.robot.clone();
        match self {
            LawSpec::Reference(_) => Ok(Box::new(Named(
                name,
                FollowReference::new(robot, reference),
            ))),
            LawSpec::Pd(pd) => {
                let (primary, model) = pd.sensing.primary_model(cell, file, field)?;
                if primary == cell.task.sensor && cell.task.switch.is_some() {
                    return Err(err(
                        "kind",
                        "\"pd\"".into(),
                        "the PD law follows one sensor and cannot switch: set its sensor = i",
                    ));
                }
                for (f, v) in [("kp", pd.kp), ("kd", pd.kd)] {
                    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
                        return Err(err(f, x.to_string(), "must be finite"));
                    }
                }
                let mut law = PdLaw::new(name, robot, reference, model, desired, pd.kp, pd.kd);
                if pd.pd_per_cycle {
                    law = law.per_cycle();
                }
                Ok(match cell.task.profile {
                    Some(p) => Box::new(law.with_desired_profile(p)),
                    None => Box::new(law),
                })
            }
            LawSpec::Desired(d) => {
                d.check_on(cell)
                    .map_err(|e| err(&e.field, e.value, &e.reason))?;
                let (primary, model) = d.sensing.primary_model(cell, file, field)?;
                // The task's switch applies to laws that follow the task's sensor.
                let switch = cell.task.switch.filter(|_| primary == cell.task.sensor);
                d.build_desired(
                    prepared,
                    cell,
                    (reference, &oracle),
                    (primary, model),
                    (desired, switch),
                    (file, field),
                )
            }
        }
    }
}

impl DesiredSpec {
    /// The predictor of the primary sensor exactly as [`LawSpec::build_prepared`] builds it (at
    /// the law's horizon), for a certificate; an eq. 20 oracle is not offered (`Err`).
    pub fn primary_predictor(
        &self,
        prepared: &Prepared,
        cell: &Cell,
    ) -> Result<Box<dyn Predictor>, String> {
        let (primary, _) = self
            .sensing
            .primary_model(cell, "certificate", "law")
            .map_err(|e| e.to_string())?;
        self.sensor_predictor(prepared, cell, primary, &cell.task.components)
    }

    /// The predictor of sensor `j` (the primary, a fused sensor, or the one a task switches to,
    /// with its counted `components`) exactly as the law builds it, for a certificate.
    pub fn sensor_predictor(
        &self,
        prepared: &Prepared,
        cell: &Cell,
        j: usize,
        components: &[bool; 6],
    ) -> Result<Box<dyn Predictor>, String> {
        let (primary, primary_model) = self
            .sensing
            .primary_model(cell, "certificate", "law")
            .map_err(|e| e.to_string())?;
        let (model, extrapolation) = if j == primary {
            (primary_model, prepared.extrapolation.as_ref())
        } else {
            if j >= cell.sensors.len() {
                return Err(format!("no sensor {j}"));
            }
            let mut m = sensor_model_of(cell, j, components);
            m.kappa = self.sensing.kappa;
            (m, prepared.channel(j))
        };
        let (_, n_d) = self.source_and_horizon(prepared);
        let spec = DesiredSpec {
            n_d,
            ..self.clone()
        };
        let oracle = |_: &SensorModel| Err("the oracle is not certified".to_owned());
        spec.predictor(
            extrapolation,
            cell,
            &oracle,
            &model,
            prepared,
            ("certificate", "law"),
        )
        .map_err(|e| e.to_string())
    }

    /// [`LawSpec::build_prepared`] for a desired-pose law: its predictor, fusion or switch,
    /// profile, impedance and feedforward.
    fn build_desired(
        &self,
        prepared: &Prepared,
        cell: &Cell,
        (reference, oracle): (ScenarioReference, &Oracle<'_>),
        (primary, model): (usize, SensorModel),
        (desired, switch): (Vector3<f64>, Option<TaskSwitch>),
        (file, field): (&str, &str),
    ) -> Result<Box<dyn ControlLaw + Send>, ScenarioError> {
        let err = |f: &str, v: String, reason: &str| law_error(file, field, f, v, reason);
        let name = self
            .name
            .clone()
            .unwrap_or_else(|| LawKind::Desired.to_string());
        let robot = cell.robot.clone();
        let params = prepared.inner.clone();
        let (source, n_d) = self.source_and_horizon(prepared);
        let spec = DesiredSpec {
            n_d,
            ..self.clone()
        };
        let mut predictor = spec.predictor(
            prepared.extrapolation.as_ref(),
            cell,
            &oracle,
            &model,
            prepared,
            (file, field),
        )?;
        if let Some(m) = &prepared.map {
            let named = self.predictor.map().and_then(|s| s.map_file.as_deref());
            let value = format!("\"{}\"", named.unwrap_or_default());
            let loaded = predictor
                .load_map(m)
                .map_err(|e| err("map_file", value.clone(), &e.to_string()))?;
            if !loaded {
                return Err(err(
                    "map_file",
                    value,
                    "the law's predictor holds no path map",
                ));
            }
        }
        let smoothing = self.smoothing.map(|s| Smoothing {
            max_speed_m_s: s.smoothing_max_speed_m_s,
            max_accel_m_s2: s.smoothing_max_accel_m_s2,
        });
        let cfg = DesiredPoseConfig {
            cycle_ns: cell.plant.cycle_ns,
            n_d,
            source,
            history_s: 2.0,
            smoothing,
        };
        let mut law = DesiredPoseLaw::new(name, robot, reference, model, desired, predictor, cfg)
            .map_err(|e| err("kind", "\"desired\"".into(), &e.to_string()))?;
        let c = Channels {
            spec: &spec,
            prepared,
            cell,
            oracle,
            primary,
            kappa: self.sensing.kappa,
            file,
            field,
        };
        law = self.with_fused(law, &c, primary, desired, &err)?;
        if let Some(w) = switch {
            law = self.with_switched(law, &c, w, &err)?;
        }
        if let Some(p) = cell.task.profile {
            law = law.with_desired_profile(p, self.profile_look_ahead);
        }
        if let Some(e) = self.impedance_n_per_m {
            law = law
                .with_impedance(e)
                .map_err(|er| err("impedance_n_per_m", format!("{e:?}"), &er.to_string()))?;
        }
        if let Some(p) = params {
            let ff_err = |e: outerloop::Error| {
                err(
                    "feedforward",
                    format!("\"{}\"", self.feedforward),
                    &e.to_string(),
                )
            };
            law = p
                .feedforward()
                .and_then(|ff| law.with_feedforward(Box::new(ff)))
                .map_err(ff_err)?;
            // A force term and a force sensor: feed it the desired contact torques.
            if let (true, false, SensorConfig::Force(f)) = (
                self.contact_torque,
                p.k_tau.is_empty(),
                &cell.sensors[primary],
            ) {
                law = law.with_contact_torque(f.tip_m).map_err(ff_err)?;
            }
        }
        Ok(Box::new(law))
    }

    /// The law fused with the further sensors of `fuse` (checked: noise declared, one desired
    /// value per sensor, the units of each), or refused `fusion_aging_m_per_s` without them.
    fn with_fused(
        &self,
        mut law: DesiredPoseLaw<ScenarioReference>,
        c: &Channels<'_>,
        primary: usize,
        desired: Vector3<f64>,
        err: &dyn Fn(&str, String, &str) -> ScenarioError,
    ) -> Result<DesiredPoseLaw<ScenarioReference>, ScenarioError> {
        if !self.fuse.is_empty() {
            if c.cell.task.profile.is_some() {
                return Err(err(
                    "fuse",
                    format!("{:?}", self.fuse),
                    "fused sensors keep task.desired: not combinable with task.desired_profile",
                ));
            }
            // Fusion weighs by the declared noise: every fused sensor and the primary
            // must declare one (a 0 would take all the weight).
            for &j in std::iter::once(&primary).chain(&self.fuse) {
                if c.cell.sensors.get(j).is_some_and(|c| c.noise_std() <= 0.0) {
                    return Err(err(
                        "fuse",
                        format!("{:?}", self.fuse),
                        &format!(
                            "sensor {j} declares noise_std = 0: fusion weighs sensors by their declared noise, so give each fused sensor its noise_std"
                        ),
                    ));
                }
            }
            if !self.fuse_desired.is_empty() && self.fuse_desired.len() != self.fuse.len() {
                return Err(err(
                    "fuse_desired",
                    format!("{:?}", self.fuse_desired),
                    &format!(
                        "needs one value per fused sensor ({} for fuse = {:?})",
                        self.fuse.len(),
                        self.fuse
                    ),
                ));
            }
            let is_force = |j: usize| matches!(c.cell.sensors.get(j), Some(SensorConfig::Force(_)));
            let channels = self
                .fuse
                .iter()
                .enumerate()
                .map(|(n, &j)| {
                    let own = match self.fuse_desired.get(n) {
                        Some(v) => *v,
                        None if is_force(j) != is_force(primary) => {
                            return Err(err(
                                "fuse_desired",
                                "[]".into(),
                                &format!(
                                    "sensor {j} is a {} and the primary a {}: its desired value has other units (N or m), give fuse_desired",
                                    if is_force(j) { "force sensor" } else { "camera" },
                                    if is_force(primary) { "force sensor" } else { "camera" }
                                ),
                            ));
                        }
                        None => [desired[0], desired[1], desired[2]],
                    };
                    c.channel("fuse", j, &c.cell.task.components, &own)
                })
                .collect::<Result<Vec<_>, _>>()?;
            law = law
                .with_fusion(noise_variance(c.cell, primary), channels)
                .map_err(|e| err("fuse", format!("{:?}", self.fuse), &e.to_string()))?;
            if let Some(a) = self.fusion_aging_m_per_s {
                law = law
                    .with_fusion_aging(a)
                    .map_err(|e| err("fusion_aging_m_per_s", a.to_string(), &e.to_string()))?;
            }
        } else if let Some(a) = self.fusion_aging_m_per_s {
            return Err(err(
                "fusion_aging_m_per_s",
                a.to_string(),
                "needs fused sensors (fuse = [...])",
            ));
        }
        Ok(law)
    }

    /// The law switching to the task's other sensor at `w` (not with fused sensors).
    fn with_switched(
        &self,
        law: DesiredPoseLaw<ScenarioReference>,
        c: &Channels<'_>,
        w: TaskSwitch,
        err: &dyn Fn(&str, String, &str) -> ScenarioError,
    ) -> Result<DesiredPoseLaw<ScenarioReference>, ScenarioError> {
        if !self.fuse.is_empty() {
            return Err(err(
                "fuse",
                format!("{:?}", self.fuse),
                "cannot be combined with a switched task",
            ));
        }
        let ns = |s: f64| (s * 1e9).round() as i64;
        // A switched-to force sensor approaches the surface on its out-of-contact
        // readings (the force law's approach), so no contact gating here.
        let ch = FusionChannel {
            contact_threshold_n: None,
            ..c.channel(
                "task.switch.to_sensor",
                w.sensor,
                &w.components,
                w.desired.as_slice(),
            )?
        };
        let law = law
            .with_switch(ch, w.at_ns, ns(self.switch_ramp_s))
            .map_err(|e| {
                err(
                    "switch_ramp_s",
                    self.switch_ramp_s.to_string(),
                    &e.to_string(),
                )
            })?;
        Ok(law)
    }

    /// The desired-pose law's pose source and horizon `n_d` with what `prepared` holds: an
    /// identified loop model replaces the observer's declared one, and the feedforward's
    /// horizon raises `n_d`.
    pub fn source_and_horizon(&self, prepared: &Prepared) -> (PoseSource, usize) {
        let inner = prepared.inner.as_ref();
        let source = match self.source {
            SourceSpec::Measured => PoseSource::Measured,
            SourceSpec::IgnoreStamp => PoseSource::MeasuredIgnoringStamp,
            SourceSpec::Commanded(l) => PoseSource::Commanded { k_delta: l.k_delta },
            SourceSpec::Desired(l) => PoseSource::Desired { k_delta: l.k_delta },
            SourceSpec::Observer(o) => PoseSource::Observer(match inner {
                Some(p) => p.observer.model(),
                None => outerloop::feedforward::LagModel {
                    dead_time_cycles: o.observer_dead_time_cycles,
                    time_constant_s: o.observer_time_constant_ms * 1e-3,
                    rms_error_rad: 0.0,
                },
            }),
        };
        (source, inner.map_or(self.n_d, |p| p.n_d.max(self.n_d)))
    }

    /// A motion model (conveyor, parabola, oscillation; the period estimated or not), alone or
    /// supervised against linear extrapolation with a residual monitor.
    fn motion_predictor(
        &self,
        cell: &Cell,
        model: &SensorModel,
        err: &dyn Fn(&str, String, String) -> ScenarioError,
    ) -> Result<Box<dyn Predictor>, ScenarioError> {
        let cycle = cell.plant.cycle_ns;
        let (kind, m, estimating) = match &self.predictor {
            PredictorSpec::Parabola(p) => (
                MotionKind::Parabola {
                    gravity: p.gravity_m_s2,
                },
                p.motion,
                false,
            ),
            PredictorSpec::Oscillation(o) => (
                MotionKind::Oscillation {
                    period_s: o.period_s,
                },
                o.motion,
                o.estimating_period(),
            ),
            p => (
                MotionKind::Conveyor,
                p.motion().copied().unwrap_or_default(),
                false,
            ),
        };
        // The noisiest measured component's variance: what the data are judged against.
        let r = object_noise_variance(cell, model);
        let r = (0..3)
            .filter(|&c| model.measured[c])
            .map(|c| r[c])
            .fold(0.0, f64::max);
        let motion = |forgetting: f64, estimate_period: bool| {
            let m = MotionModel::new(kind, forgetting)?;
            if estimate_period {
                m.estimating_period(r)
            } else {
                Ok(m)
            }
        };
        let motion_err = |e: outerloop::Error| {
            err(
                "predictor",
                format!("\"{}\"", self.predictor.kind()),
                e.to_string(),
            )
        };
        let latency = self.predictor.latency(cell, model.sensor);
        Ok(if m.supervised() {
            let fallback = Extrapolate::linear(latency, cycle, self.n_d)
                .map_err(|e| err("latency_cycles", latency.to_string(), e.to_string()))?;
            let mut bank: Vec<Box<dyn Predictor>> = vec![Box::new(fallback)];
            let periods: &[bool] = if estimating { &[false, true] } else { &[false] };
            for &estimate in periods {
                let m = motion(m.forgetting, estimate)
                    .and_then(|m| m.forgetting_from_data(r))
                    .map_err(motion_err)?;
                bank.push(Box::new(m));
            }
            Box::new(
                Supervised::new(bank)
                    .map_err(|e| err("supervise", "true".into(), e.to_string()))?
                    .monitored()
                    .judged_at(outerloop::predict::ADAPTIVE_JUDGED),
            )
        } else {
            Box::new(motion(m.forgetting, estimating).map_err(motion_err)?)
        })
    }

    /// The predictor; `extrapolation` is the prepared eq. 19 of this sensor, `oracle` the
    /// world's eq. 20 oracle for a sensor model. With the prepared feedforward's gains, a path
    /// map whose commands can be bounded keeps each joint's command weight within
    /// `map_command_limit` ([`Predictor::limit_command_gain`]).
    fn predictor(
        &self,
        extrapolation: Option<&Extrapolate>,
        cell: &Cell,
        oracle: &Oracle<'_>,
        model: &SensorModel,
        prepared: &Prepared,
        (file, field): (&str, &str),
    ) -> Result<Box<dyn Predictor>, ScenarioError> {
        let mut p = self.unlimited_predictor(extrapolation, cell, oracle, model, file, field)?;
        if let (Some(m), Some(inner)) = (self.predictor.map(), &prepared.inner) {
            let rows: Vec<Vec<f64>> = inner
                .joint_k_q()
                .iter()
                .map(|k| outerloop::certify::horizon_coefficients(k, self.n_d))
                .collect();
            p.limit_command_gain(&rows, m.map_command_limit)
                .map_err(|e| {
                    law_error(
                        file,
                        field,
                        "map_command_limit",
                        m.map_command_limit.to_string(),
                        &e.to_string(),
                    )
                })?;
        }
        Ok(p)
    }

    /// [`DesiredSpec::predictor`] before any limit on a path map's commands.
    fn unlimited_predictor(
        &self,
        extrapolation: Option<&Extrapolate>,
        cell: &Cell,
        oracle: &Oracle<'_>,
        model: &SensorModel,
        file: &str,
        field: &str,
    ) -> Result<Box<dyn Predictor>, ScenarioError> {
        let err = |f: &str, v: String, reason: String| law_error(file, field, f, v, &reason);
        let cycle = cell.plant.cycle_ns;
        let named = format!("\"{}\"", self.predictor.kind());
        let latency = self.predictor.latency(cell, model.sensor);
        // The sensor's declared noise, the Kalman candidates' and the path map's.
        let r = object_noise_variance(cell, model);
        let adaptive = || {
            outerloop::predict::adaptive(r, model.measured)
                .map_err(|e| err("predictor", named.clone(), e.to_string()))
        };
        Ok(match &self.predictor {
            PredictorSpec::Hold => Box::new(Hold::default()),
            PredictorSpec::Linear(_) => Box::new(
                Extrapolate::linear(latency, cycle, self.n_d)
                    .map_err(|e| err("latency_cycles", latency.to_string(), e.to_string()))?,
            ),
            PredictorSpec::Extrapolate(_) => match extrapolation {
                Some(e) => Box::new(e.clone()),
                None => {
                    return Err(err(
                        "predictor",
                        named,
                        "eq. 19 was not prepared for this sensor (build with LawSpec::prepare first)".into(),
                    ));
                }
            },
            PredictorSpec::ReferencePath => {
                oracle(model).map_err(|why| err("predictor", named.clone(), why))?
            }
            PredictorSpec::Conveyor(_)
            | PredictorSpec::Parabola(_)
            | PredictorSpec::Oscillation(_) => self.motion_predictor(cell, model, &err)?,
            // The pooled rows and the rows in a path map, supervised; beyond the rows, or with
            // none ahead, the recommended causal predictor.
            PredictorSpec::LookAhead(m) => Box::new(
                outerloop::predict::look_ahead_mapped(
                    r,
                    model.measured,
                    self.n_d,
                    (m.map_bin_m, MAP_BINS),
                )
                .map_err(|e| err("map_bin_m", m.map_bin_m.to_string(), e.to_string()))?,
            ),
            PredictorSpec::Adaptive => Box::new(adaptive()?),
            PredictorSpec::AdaptiveEq19(_) => Box::new(
                outerloop::predict::adaptive_eq19(r, model.measured, latency, cycle, self.n_d)
                    .map_err(|e| err("predictor", named.clone(), e.to_string()))?,
            ),
            PredictorSpec::Map(m) => Box::new(
                outerloop::predict::PathMap::new(
                    m.map_bin_m,
                    MAP_BINS,
                    self.n_d + 1,
                    model.measured,
                    r,
                    // Where the map has nothing: what the look-ahead law predicts, for a camera
                    // that sees ahead; else the recommended causal predictor.
                    if sees_ahead(cell, model.sensor) {
                        Box::new(LookAheadPredictor::new(Some(Box::new(adaptive()?))))
                    } else {
                        Box::new(adaptive()?)
                    },
                )
                .map_err(|e| err("map_bin_m", m.map_bin_m.to_string(), e.to_string()))?,
            ),
            PredictorSpec::AdaptiveMap(m) => Box::new(
                outerloop::predict::adaptive_mapped(
                    r,
                    model.measured,
                    self.n_d,
                    (m.map_bin_m, MAP_BINS),
                )
                .map_err(|e| err("map_bin_m", m.map_bin_m.to_string(), e.to_string()))?,
            ),
        })
    }
}

/// Whether sensor `j` is a camera with look-ahead rows.
pub(crate) fn sees_ahead(cell: &Cell, j: usize) -> bool {
    matches!(cell.sensors.get(j), Some(SensorConfig::Camera(c)) if !c.lookahead_m.is_empty())
}

/// Bins of a path map (`predictor = "map"`, `"adaptive-map"`): 32 m of path at the default
/// 8 mm; a saved map holds at most as many.
const MAP_BINS: usize = crate::map_file::MAX_BINS;

/// A law under another name.
pub(crate) struct Named<L>(String, L);

impl<L: ControlLaw> ControlLaw for Named<L> {
    fn name(&self) -> &str {
        &self.0
    }
    fn reset(&mut self, q0: &outerloop::kinematics::Joints, t0: i64) -> outerloop::Result<()> {
        self.1.reset(q0, t0)
    }
    fn step(
        &mut self,
        input: &outerloop::control::CycleInput<'_>,
        output: &mut outerloop::control::CycleOutput,
    ) -> outerloop::Result<()> {
        self.1.step(input, output)
    }
    fn finished(&self) -> bool {
        self.1.finished()
    }
    fn sent(&mut self, q_sent: &outerloop::kinematics::Joints, t_ns: i64) {
        self.1.sent(q_sent, t_ns)
    }
    fn map_state(&self) -> Option<outerloop::predict::MapState> {
        self.1.map_state()
    }
}
