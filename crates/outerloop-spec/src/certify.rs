//! A scenario's laws *as built*, turned into the linear loop models of
//! [`outerloop::certify`] and certified.
//!
//! Per sensed component (and, with a feedforward, per joint: the gains are diagonal and the
//! model takes one joint's gains), and with sensor jitter per delay (the nominal one and both
//! ends of its range), one [`LoopModel`]; a law's certificate is that of its worst model. What
//! the linear model cannot represent is named, and such a law is *not certified*: look-ahead, a
//! compliant arm. Fused and switched sensors are certified as a blend (`certify_blend`: the
//! largest of the sensors' small-gain loop gains, under any convex weights). A predictor that switches among candidates
//! (`adaptive`, a supervised motion model) is certified by small gain under arbitrary switching
//! ([`outerloop::certify::certify_switched`]) when every candidate is linear (the recommended
//! `adaptive`; a path map in the bank is bounded instead of probed); `adaptive-eq19` and the
//! supervised motion models hold a nonlinear one (online eq. 19, the motion model), which the
//! certificate names. A force sensor is analysed in contact: its loop gain is its compliance in series with
//! the environment's stiffness, `C / (C + 1/k)` (the scenario's block or wall).

use outerloop::certify::{
    Certificate, DesiredModel, LawModel, LoopModel, PredictorModel, SensorTiming,
    SwitchedCertificate, certify, certify_switched, spectral_radius,
};
use outerloop::predict::Predictor;
use outerloop::stability::PlantModel;

use crate::cell::Cell;
use crate::laws::{DesiredSpec, LawSpec, PredictorSpec, Prepared};
use crate::plant::PlantConfig;
use crate::sensor::SensorConfig;

/// The certificate of one law.
#[derive(Debug, Clone, PartialEq)]
pub struct LawCertificate {
    /// Law name.
    pub law: String,
    /// The analysis, if the law could be modelled (`None`: see `note`).
    pub certificate: Option<Certificate>,
    /// What limits the analysis (not modelled, nominal timing only), if anything.
    pub note: Option<String>,
    /// For a predictor that switches among candidates (`adaptive`, a supervised motion
    /// model): the small-gain certificate under arbitrary switching
    /// ([`outerloop::certify::certify_switched`]) instead of `certificate`.
    pub switched: Option<SwitchedCertificate>,
}

impl LawCertificate {
    /// Whether the law may drive a robot: modelled and stable.
    pub fn certified(&self) -> bool {
        self.certificate.is_some_and(|c| c.stable)
            || self.switched.as_ref().is_some_and(|c| c.stable)
    }

    /// One line: ρ per cycle, stable or not, the κ̂ range, the delay margin and the note.
    pub fn describe(&self) -> String {
        let note = self
            .note
            .as_deref()
            .map_or(String::new(), |n| format!(" ({n})"));
        if let Some(k) = &self.switched {
            let range = match (k.kappa_min, k.kappa_max) {
                (Some(lo), Some(hi)) => format!(", κ̂ stable in [{lo:.4}, {hi:.4}]"),
                _ => String::new(),
            };
            let margin = match k.delay_margin_ms {
                Some(m) if m >= outerloop::certify::DELAY_SEARCH_MS => {
                    format!(", unknown delay tolerated ≥ {m:.0} ms")
                }
                Some(m) => format!(", unknown delay tolerated {m:.1} ms"),
                None => String::new(),
            };
            return format!(
                "{}: loop gain {:.3} through the worst candidate ({}) {} 1 under any switching (command → observation gain {:.2e}){range}{margin}{note}",
                if k.stable { "stable" } else { "NOT CERTIFIED" },
                k.loop_gain,
                k.worst_candidate,
                if k.stable { "<" } else { "≥" },
                k.command_gain,
            );
        }
        let Some(k) = &self.certificate else {
            return format!("NOT CERTIFIED{note}");
        };
        let range = match (k.kappa_min, k.kappa_max) {
            (Some(lo), Some(hi)) if hi.is_finite() => format!("κ̂ stable in [{lo:.3}, {hi:.3}]"),
            (Some(lo), Some(_)) => format!("κ̂ stable from {lo:.3} up"),
            _ => "κ̂ range: none".to_owned(),
        };
        let margin = match k.delay_margin_ms {
            Some(m) if m >= outerloop::certify::DELAY_SEARCH_MS => {
                format!("unknown delay tolerated ≥ {m:.0} ms")
            }
            Some(m) => format!("unknown delay tolerated {m:.1} ms"),
            None => "no delay margin".to_owned(),
        };
        format!(
            "ρ = {:.6} per cycle, {}, {range}, {margin}{note}",
            k.spectral_radius,
            if k.stable { "stable" } else { "UNSTABLE" }
        )
    }
}

/// The position-loop model of a simulated plant (its own sub-step recursion).
pub fn plant_model(p: &PlantConfig) -> PlantModel {
    PlantModel {
        cycle_s: p.cycle_ns as f64 * 1e-9,
        dead_time_cycles: p.dead_time_cycles,
        filter_time_constant_s: p.filter_time_constant_s,
        loop_time_constant_s: p.loop_time_constant_s,
        substeps: p.substeps,
    }
}

/// The loop models of `spec` as built with `prepared` on `cell`, with `plant` as the
/// robot's position loop. `Ok(empty)`: no sensed loop (the reference law). `Err`: what the
/// model cannot represent.
pub fn loop_models(
    spec: &LawSpec,
    prepared: &Prepared,
    cell: &Cell,
    plant: PlantModel,
) -> Result<Vec<LoopModel>, String> {
    Ok(models(spec, prepared, cell, plant, false)?
        .into_iter()
        .map(|(_, m)| m)
        .collect())
}

/// Whether `spec`'s predictor switches among candidates (certified by small gain).
fn switches(spec: &LawSpec) -> bool {
    spec.desired().is_some_and(|d| match &d.predictor {
        PredictorSpec::Adaptive
        | PredictorSpec::AdaptiveEq19(_)
        | PredictorSpec::AdaptiveMap(_) => true,
        p => p.supervised_motion(),
    })
}

/// [`loop_models`] with the sensed component of each; `switched`: the predictor is left to
/// [`certify_switched`] (modelled as hold here). Fused and switched sensors are refused here
/// (their law is certified by [`certify_blend`]).
fn models(
    spec: &LawSpec,
    prepared: &Prepared,
    cell: &Cell,
    plant: PlantModel,
    switched: bool,
) -> Result<Vec<(usize, LoopModel)>, String> {
    let primary = spec.primary_sensor(cell);
    if let Some(d) = spec.desired() {
        if !d.fuse.is_empty() {
            return Err("fused sensors are not modelled".into());
        }
        if cell.task.switch.is_some() && primary == cell.task.sensor {
            return Err("a switched task is not modelled".into());
        }
    }
    let through = BlendedSensor {
        index: primary,
        components: cell.task.components,
        primary: true,
    };
    sensor_models(spec, prepared, cell, plant, switched, &through)
}

/// One sensor of a law's loop: its index, its counted components, and whether it is the law's
/// primary sensor (only the primary's instant is shifted by `time_offset_ms`).
struct BlendedSensor {
    index: usize,
    components: [bool; 6],
    primary: bool,
}

/// The loop models of `spec` through `sensor` alone (see [`models`]).
fn sensor_models(
    spec: &LawSpec,
    prepared: &Prepared,
    cell: &Cell,
    plant: PlantModel,
    switched: bool,
    through: &BlendedSensor,
) -> Result<Vec<(usize, LoopModel)>, String> {
    let cfg = cell
        .sensors
        .get(through.index)
        .ok_or_else(|| format!("no sensor {}", through.index))?;
    let gains = loop_gains(cfg, cell)?;
    let sensors = timings(cfg);
    let components: Vec<usize> = (0..3).filter(|&c| through.components[c]).collect();
    // Component `c`'s loop with `law`, the sensor at its timing `sensor` and its gain.
    let model = |c: usize, sensor: SensorTiming, law: LawModel| {
        (
            c,
            LoopModel {
                plant,
                sensor: SensorTiming {
                    gain: gains[c],
                    ..sensor
                },
                law,
            },
        )
    };
    let mut out = Vec::new();
    let spec = match spec {
        LawSpec::Reference(_) => return Ok(out),
        LawSpec::Pd(pd) => {
            for (&c, &sensor) in components
                .iter()
                .flat_map(|c| sensors.iter().map(move |s| (c, s)))
            {
                out.push(model(
                    c,
                    sensor,
                    LawModel::Pd {
                        kappa: pd.sensing.kappa,
                        kp: pd.kp[c],
                        kd: pd.kd[c],
                        per_cycle: pd.pd_per_cycle,
                    },
                ));
            }
            return Ok(out);
        }
        LawSpec::Desired(d) => d,
    };
    let (source, n_d) = spec.source_and_horizon(prepared);
    let joints: Vec<Vec<f64>> = match &prepared.inner {
        None => vec![Vec::new()],
        Some(p) => p.joint_k_q(),
    };
    let impedance = impedance_weights(spec, cfg);
    let built = law_predictor(spec, prepared, cell, switched)?;
    for &c in &components {
        let predictor = predictor_model(spec, built.as_deref(), c)?;
        for (k_q, &sensor) in joints
            .iter()
            .flat_map(|k| sensors.iter().map(move |s| (k, s)))
        {
            out.push(model(
                c,
                sensor,
                LawModel::Desired(DesiredModel {
                    kappa: spec.sensing.kappa,
                    time_offset_ns: if through.primary {
                        (spec.sensing.time_offset_ms * 1e6).round() as i64
                    } else {
                        0
                    },
                    source,
                    predictor: predictor.clone(),
                    n_d,
                    k_q: k_q.clone(),
                    impedance_weight: impedance[c],
                }),
            ));
        }
    }
    Ok(out)
}

/// The loop gain per sensed component: a camera's true scale; a force sensor's compliance in
/// series with the contact (f = depth / (C + 1/k), read back as C·f), in contact.
fn loop_gains(cfg: &SensorConfig, cell: &Cell) -> Result<[f64; 3], String> {
    Ok(match cfg {
        SensorConfig::Camera(c) => [c.scale; 3],
        SensorConfig::Force(f) => {
            if cell.plant.joint_compliance.iter().any(|&c| c != 0.0) {
                return Err("a compliant arm (joint compliance) is not modelled".into());
            }
            let k = cell
                .contact_stiffness_n_m
                .ok_or("a force sensor without a contact surface")?;
            std::array::from_fn(|c| {
                let comp = f.compliance[(c, c)];
                comp / (comp + 1.0 / k)
            })
        }
    })
}

/// The sensor's timing, and with jitter the nominal delay and both ends of its range (the
/// worst counts).
fn timings(cfg: &SensorConfig) -> Vec<SensorTiming> {
    let t = cfg.timing();
    let sensor = SensorTiming {
        period_ns: t.schedule.period_ns,
        phase_ns: t.schedule.phase_ns,
        delay_ns: t.delay_ns,
        stamp_error_ns: t.stamp_error_ns,
        gain: 1.0,
    };
    if t.jitter_ns > 0 {
        [0, -t.jitter_ns, t.jitter_ns]
            .iter()
            .map(|j| SensorTiming {
                delay_ns: (t.delay_ns + j).max(0),
                ..sensor
            })
            .collect()
    } else {
        vec![sensor]
    }
}

/// Eq. 21: the reference's weight per component ([`outerloop::laws::impedance_weight`], the
/// law's formula).
fn impedance_weights(spec: &DesiredSpec, cfg: &SensorConfig) -> [f64; 3] {
    match (spec.impedance_n_per_m, cfg) {
        (Some(e), SensorConfig::Force(f)) => {
            std::array::from_fn(|c| outerloop::laws::impedance_weight(e[c], f.compliance[(c, c)]))
        }
        _ => [0.0; 3],
    }
}

/// The law's predictor as built, for its linear model per component
/// ([`Predictor::linear_model`]); `None` where it stands as hold: eq. 20's path term is an
/// input of the loop (it predicts like hold), and a switching law's candidates are certified
/// apart ([`certify_switched`]).
fn law_predictor(
    spec: &DesiredSpec,
    prepared: &Prepared,
    cell: &Cell,
    switched: bool,
) -> Result<Option<Box<dyn Predictor>>, String> {
    if switched || spec.predictor == PredictorSpec::ReferencePath {
        return Ok(None);
    }
    spec.primary_predictor(prepared, cell).map(Some)
}

/// The linear model of `predictor` (from [`law_predictor`]) on component `c`.
fn predictor_model(
    spec: &DesiredSpec,
    predictor: Option<&dyn Predictor>,
    c: usize,
) -> Result<PredictorModel, String> {
    match predictor {
        None => Ok(PredictorModel::Hold),
        Some(p) => p.linear_model(c).ok_or_else(|| {
            if matches!(spec.predictor, PredictorSpec::LookAhead(_)) {
                "predictor \"look-ahead\" reads the camera's rows where the robot's motion takes them (pooled, and into the path map), which the linear model does not hold".into()
            } else if p.uses_path() {
                format!(
                    "predictor \"{}\" reads the reference's path (its response at rest is not its response), which only a switching bank's bound covers (\"adaptive-map\")",
                    spec.predictor.kind()
                )
            } else {
                format!(
                    "predictor \"{}\" adapts to the data and is not a fixed linear map",
                    spec.predictor.kind()
                )
            }
        }),
    }
}

/// Certifies `spec` as built with `prepared` on `cell` and `plant`.
pub fn certify_law(
    spec: &LawSpec,
    prepared: &Prepared,
    cell: &Cell,
    plant: PlantModel,
) -> LawCertificate {
    let law = spec.display_name();
    let refused = |law: String, note: String| LawCertificate {
        law,
        certificate: None,
        note: Some(note),
        switched: None,
    };
    if let Some(sensors) = blended_sensors(spec, cell) {
        return match certify_blend(spec, prepared, cell, plant, &sensors, true) {
            Ok(c) => LawCertificate {
                law,
                certificate: None,
                note: Some(format!(
                    "{} sensors blended: the largest of their loop gains, under any weights",
                    sensors.len()
                )),
                switched: Some(c),
            },
            Err(why) => refused(law, format!("not certified as a blend of sensors: {why}")),
        };
    }
    let switched = switches(spec);
    let models = match models(spec, prepared, cell, plant, switched) {
        Ok(m) => m,
        Err(why) => return refused(law, format!("not modelled: {why}")),
    };
    if models.is_empty() {
        return LawCertificate {
            law,
            certificate: Some(Certificate {
                spectral_radius: 0.0,
                stable: true,
                kappa_min: None,
                kappa_max: None,
                delay_margin_ms: None,
            }),
            note: Some("no sensor in the loop".into()),
            switched: None,
        };
    }
    let t = cell.sensors[spec.primary_sensor(cell)].timing();
    let note = match (t.jitter_ns > 0, t.loss_probability > 0.0) {
        (true, true) => {
            Some("the worse of the nominal delay and delay ± jitter; lost samples not analysed")
        }
        (true, false) => Some("the worse of the nominal delay and delay ± jitter"),
        (false, true) => Some("lost samples not analysed"),
        (false, false) => None,
    }
    .map(str::to_owned);
    if switched {
        return match certify_bank(spec, prepared, cell, &models, None, true) {
            Ok(c) => LawCertificate {
                law,
                certificate: None,
                // An open loop holds only for the capture phase analysed.
                note: if c.command_gain == 0.0 {
                    Some(
                        note.map_or(String::new(), |n| format!("{n}; "))
                            + "every capture falls on a cycle instant, so the observations do not depend on the motion: this holds for a camera synchronised to the robot's cycle only; certify an unsynchronised one with its capture phase (sensor phase_ms)",
                    )
                } else {
                    note
                },
                switched: Some(c),
            },
            Err(why) => refused(law, format!("not certified under switching: {why}")),
        };
    }
    let mut worst: Option<(f64, &LoopModel)> = None;
    for (_, m) in &models {
        match spectral_radius(m) {
            Ok(r) if worst.is_none_or(|(w, _)| r > w) => worst = Some((r, m)),
            Ok(_) => {}
            Err(e) => return refused(law, format!("not analysable: {e}")),
        }
    }
    let (_, m) = worst.expect("at least one model");
    match certify(m) {
        Ok(c) => LawCertificate {
            law,
            certificate: Some(c),
            note,
            switched: None,
        },
        Err(e) => refused(law, format!("not analysable: {e}")),
    }
}

/// The small-gain certificate of a switching predictor's law: its candidates as the law builds
/// them, certified per component and sensor timing (the joints' feedforwards together); the
/// worst.
fn certify_bank(
    spec: &LawSpec,
    prepared: &Prepared,
    cell: &Cell,
    models: &[(usize, LoopModel)],
    only: Option<usize>,
    delay_margin: bool,
) -> Result<SwitchedCertificate, String> {
    let Some(d) = spec.desired() else {
        return Err(format!("kind \"{}\" has no predictor", spec.kind()));
    };
    let predictor = d.primary_predictor(prepared, cell)?;
    let ahead = crate::laws::sees_ahead(cell, spec.primary_sensor(cell));
    certify_candidates(predictor, models, only, delay_margin, false, ahead).map_err(|e| {
        e.unwrap_or_else(|| {
            format!(
                "predictor \"{}\" does not expose its candidates",
                d.predictor.kind()
            )
        })
    })
}

/// [`certify_bank`] with the predictor as built; `alone`: a predictor that does not switch is
/// its own only candidate (a sensor of a blend); `ahead`: the sensor is a camera with
/// look-ahead rows. `Err(None)`: it does not switch and not `alone`.
fn certify_candidates(
    mut predictor: Box<dyn Predictor>,
    models: &[(usize, LoopModel)],
    only: Option<usize>,
    delay_margin: bool,
    alone: bool,
    ahead: bool,
) -> Result<SwitchedCertificate, Option<String>> {
    let mut own = Vec::new();
    let all: &mut [Box<dyn Predictor>] = if predictor.candidates_mut().is_some() {
        predictor.candidates_mut().expect("checked")
    } else if alone {
        own.push(predictor);
        &mut own
    } else {
        return Err(None);
    };
    // A path map writes the rows where they lie; the certificate's G covers the observations
    // of the sensor's own field only.
    if ahead && all.iter().any(|c| c.uses_path()) {
        return Err(Some(
            "the camera's look-ahead rows go into the path map, and how they depend on the robot's motion is not modelled".into(),
        ));
    }
    let candidates = match only {
        Some(j) => &mut all[j..=j],
        None => all,
    };
    let mut worst: Option<SwitchedCertificate> = None;
    let mut rest: Vec<&(usize, LoopModel)> = models.iter().collect();
    while let Some(&(c, ref first)) = rest.first().copied() {
        let (group, others): (Vec<_>, Vec<_>) = rest
            .into_iter()
            .partition(|(cc, m)| *cc == c && m.sensor.delay_ns == first.sensor.delay_ns);
        rest = others;
        let group: Vec<LoopModel> = group.into_iter().map(|(_, m)| m.clone()).collect();
        let cert = certify_switched(&group, candidates, c, delay_margin)
            .map_err(|e| Some(e.to_string()))?;
        if worst.as_ref().is_none_or(|w| cert.loop_gain > w.loop_gain) {
            worst = Some(cert);
        }
    }
    worst.ok_or_else(|| Some("no sensed component".to_owned()))
}

/// The sensors whose targets a desired-pose law blends with its primary's — fused ones (`fuse`)
/// or the one its task switches to — each with its counted components; `None` for a law of
/// one sensor.
fn blended_sensors(spec: &LawSpec, cell: &Cell) -> Option<Vec<BlendedSensor>> {
    let others = spec.desired()?.further_sensors(cell);
    if others.is_empty() {
        return None;
    }
    let primary = spec.primary_sensor(cell);
    Some(
        std::iter::once((primary, cell.task.components, true))
            .chain(others.into_iter().map(|(j, c)| (j, c, false)))
            .map(|(index, components, primary)| BlendedSensor {
                index,
                components,
                primary,
            })
            .collect(),
    )
}

/// The certificate of a law that blends several sensors' targets (fusion, or a task's switch
/// with its ramp), by small gain: per component and horizon instant the law's target is a
/// weighted mean of the sensors' predictions (weights ≥ 0 summing to 1, from their declared
/// noise, whether each has data and is in contact, or the switch's ramp; a sensor that does
/// not measure a component stands for the reference there, an input), so each cycle's command
/// is a convex combination of the commands through each sensor's loop, and the loop gain is at
/// most the largest of the sensors' (each certified with its own predictor's candidates,
/// [`certify_switched`]) — for *any* weights over time, if they are the same for every instant
/// of the horizon. Fusion weights that age (`fusion_aging_m_per_s`) differ between instants and
/// are refused. Jointly: the largest loop gain, the κ̂ range every sensor's loop keeps, the
/// smallest unknown-delay margin. A force sensor is analysed in contact, as alone.
fn certify_blend(
    spec: &LawSpec,
    prepared: &Prepared,
    cell: &Cell,
    plant: PlantModel,
    sensors: &[BlendedSensor],
    delay_margin: bool,
) -> Result<SwitchedCertificate, String> {
    let Some(d) = spec.desired() else {
        return Err(format!("kind \"{}\" blends no sensors", spec.kind()));
    };
    if d.fusion_aging_m_per_s.is_some_and(|a| a != 0.0) {
        return Err("fusion weights that age (fusion_aging_m_per_s) differ from one horizon instant to the next, which the blend's bound does not cover".into());
    }
    let mut joint: Option<SwitchedCertificate> = None;
    for through in sensors {
        let models = sensor_models(spec, prepared, cell, plant, true, through)?;
        let predictor = d.sensor_predictor(prepared, cell, through.index, &through.components)?;
        let ahead = crate::laws::sees_ahead(cell, through.index);
        let c = certify_candidates(predictor, &models, None, delay_margin, true, ahead)
            .map_err(|e| format!("sensor {}: {}", through.index, e.unwrap_or_default()))?;
        let c = SwitchedCertificate {
            worst_candidate: format!("sensor {}: {}", through.index, c.worst_candidate),
            ..c
        };
        joint = Some(match joint {
            None => c,
            Some(j) => {
                let both = |a: Option<f64>, b: Option<f64>, f: fn(f64, f64) -> f64| {
                    a.zip(b).map(|(a, b)| f(a, b))
                };
                let stable = j.stable && c.stable;
                let (worst, other) = if c.loop_gain > j.loop_gain {
                    (c, j)
                } else {
                    (j, c)
                };
                SwitchedCertificate {
                    command_gain: worst.command_gain.max(other.command_gain),
                    kappa_min: both(worst.kappa_min, other.kappa_min, f64::max).filter(|_| stable),
                    kappa_max: both(worst.kappa_max, other.kappa_max, f64::min).filter(|_| stable),
                    delay_margin_ms: both(worst.delay_margin_ms, other.delay_margin_ms, f64::min)
                        .filter(|_| stable),
                    stable,
                    ..worst
                }
            }
        });
    }
    joint.ok_or_else(|| "no sensor".to_owned())
}

/// A candidate's name and its certificate alone (or why there is none).
pub type CandidateVerdict = (String, Result<SwitchedCertificate, String>);

/// Each candidate of a switching predictor's law certified alone (a bank of one), in the
/// bank's order: which candidates stand between the law and its certificate.
pub fn candidate_verdicts(
    spec: &LawSpec,
    prepared: &Prepared,
    cell: &Cell,
    plant: PlantModel,
) -> Result<Vec<CandidateVerdict>, String> {
    let Some(d) = spec.desired().filter(|_| switches(spec)) else {
        return Err(match spec.predictor_kind() {
            Some(p) => format!("predictor \"{p}\" does not switch"),
            None => format!("kind \"{}\" has no predictor", spec.kind()),
        });
    };
    let models = models(spec, prepared, cell, plant, true)?;
    let mut predictor = d.primary_predictor(prepared, cell)?;
    let names: Vec<String> = predictor
        .candidates_mut()
        .map(|c| c.iter().map(|p| p.name().to_owned()).collect())
        .unwrap_or_default();
    Ok(names
        .into_iter()
        .enumerate()
        .map(|(j, name)| {
            (
                name,
                certify_bank(spec, prepared, cell, &models, Some(j), false),
            )
        })
        .collect())
}

/// How far the robot's position loop may be from the one a law was certified on and the law
/// stay stable: its dead time and its lags, each varied alone with the rest as certified
/// (small-signal, as the certificate). What the identification's uncertainty must stay within.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantMargins {
    /// The dead time certified, cycles.
    pub nominal_dead_time: usize,
    /// The fewest and most dead-time cycles that stay stable (contiguous around the nominal;
    /// scanned up to 8 more).
    pub dead_time_cycles: (usize, usize),
    /// The smallest and largest factor on both lags (filter and loop) that stays stable, of
    /// 0, ¼, ½, ¾, 1, 1¼, 1½, 2, 3, 5 (contiguous around 1).
    pub lag_factor: (f64, f64),
}

/// Dead-time cycles beyond the certified one scanned by [`plant_margins`].
pub const MAX_EXTRA_DEAD_TIME: usize = 8;

impl PlantMargins {
    /// One line: the dead-time and lag ranges.
    pub fn describe(&self) -> String {
        let (lo, hi) = self.dead_time_cycles;
        let top = self.nominal_dead_time + MAX_EXTRA_DEAD_TIME;
        let (f_lo, f_hi) = self.lag_factor;
        format!(
            "stays stable with a dead time of {lo}…{hi}{} cycles (certified at {}), lags ×{f_lo}…×{f_hi}{}",
            if hi >= top { "+" } else { "" },
            self.nominal_dead_time,
            if f_hi >= 5.0 { "+" } else { "" }
        )
    }
}

/// The plant margins of `spec` as built with `prepared` on `cell` around `plant`, if the law is
/// certified there; `None` otherwise (not modelled, or unstable on `plant` itself). A switching
/// predictor's law is certified by small gain at each plant scanned (each a whole certificate:
/// about a second per plant on the Fig. 5 cell).
pub fn plant_margins(
    spec: &LawSpec,
    prepared: &Prepared,
    cell: &Cell,
    plant: PlantModel,
) -> Option<PlantMargins> {
    let switched = switches(spec);
    let blended = blended_sensors(spec, cell);
    let stable = |p: PlantModel| -> bool {
        if let Some(sensors) = &blended {
            return certify_blend(spec, prepared, cell, p, sensors, false).is_ok_and(|c| c.stable);
        }
        match models(spec, prepared, cell, p, switched) {
            // An open loop (the observations independent of the motion) is stable whatever
            // the candidates; otherwise the whole certificate.
            Ok(models) if switched => {
                models
                    .iter()
                    .all(|(_, m)| outerloop::certify::command_gain(m).is_ok_and(|g| g == 0.0))
                    || certify_bank(spec, prepared, cell, &models, None, false)
                        .is_ok_and(|c| c.stable)
            }
            Ok(models) => models
                .iter()
                .all(|(_, m)| spectral_radius(m).is_ok_and(|r| r < 1.0)),
            Err(_) => false,
        }
    };
    if !stable(plant) {
        return None;
    }
    let d = plant.dead_time_cycles;
    let with_dead = |k: usize| PlantModel {
        dead_time_cycles: k,
        ..plant
    };
    let lo = (0..d)
        .rev()
        .take_while(|&k| stable(with_dead(k)))
        .last()
        .unwrap_or(d);
    let hi = (d + 1..=d + MAX_EXTRA_DEAD_TIME)
        .take_while(|&k| stable(with_dead(k)))
        .last()
        .unwrap_or(d);
    let with_lag = |f: f64| PlantModel {
        filter_time_constant_s: plant.filter_time_constant_s * f,
        loop_time_constant_s: plant.loop_time_constant_s * f,
        ..plant
    };
    let f_lo = [0.75, 0.5, 0.25, 0.0]
        .into_iter()
        .take_while(|&f| stable(with_lag(f)))
        .last()
        .unwrap_or(1.0);
    let f_hi = [1.25, 1.5, 2.0, 3.0, 5.0]
        .into_iter()
        .take_while(|&f| stable(with_lag(f)))
        .last()
        .unwrap_or(1.0);
    Some(PlantMargins {
        nominal_dead_time: d,
        dead_time_cycles: (lo, hi),
        lag_factor: (f_lo, f_hi),
    })
}
