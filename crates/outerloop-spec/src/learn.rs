//! The prepare step of a law, apart from building it: everything the law learns before it
//! runs — the inner loop's feedforward gains and loop model (eq. 15), eq. 19's coefficients for
//! its primary sensor and for every fused or switched-to sensor — from the files it names or
//! from the [`World`] it is prepared in. Building ([`LawSpec::build_prepared`]) then needs only
//! the cell and what was prepared.
//!
//! A world is what a law may learn from beyond its files. The simulator's offers its simulated
//! cell (identification on the simulated plant, eq. 19 fitted on a simulated test path, the
//! eq. 20 oracle); a robot's, [`RobotWorld`], offers none of it and says what to do instead.

use outerloop::predict::{Extrapolate, Predictor};
use outerloop::sensing::SensorModel;

use crate::cell::Cell;
use crate::error::ScenarioError;
use crate::inner::InnerLoopParams;
use crate::laws::{
    DesiredSpec, Eq19Spec, ExtrapolationFile, FeedforwardSpec, IdentifySpec, LawSpec,
    PredictorSpec, Prepared, ScenarioReference, sensor_model_of,
};

/// What a law may learn from beyond the files it names.
pub trait World {
    /// `feedforward = "identify"`: the inner loop identified on this world's plant with these
    /// identification settings; `Err`: why not.
    fn identify(&self, settings: &IdentifySpec) -> Result<InnerLoopParams, String>;

    /// `predictor = "extrapolate"` without `predictor_file`: eq. 19 fitted on a run of this
    /// world at `spec`'s latency, `n_p`, `n_d` and ridge (`eq19`) for the sensor of `model`, and
    /// where it came from (one line).
    fn fit_extrapolation(
        &self,
        spec: &DesiredSpec,
        eq19: &Eq19Spec,
        model: &SensorModel,
        file: &str,
        field: &str,
    ) -> Result<(Extrapolate, String), ScenarioError>;

    /// `predictor = "reference-path"`: eq. 20 with the object's true path as `model`'s sensor
    /// sees it along `reference`; `Err`: why not.
    fn oracle(
        &self,
        reference: ScenarioReference,
        model: &SensorModel,
    ) -> Result<Box<dyn Predictor>, String>;
}

/// A robot's world: a law learns only from the files it names (identified on the robot's
/// logs, fitted on its runs).
#[derive(Debug, Clone, Copy, Default)]
pub struct RobotWorld;

impl RobotWorld {
    /// Why `feedforward = "identify"` cannot prepare a law for a robot, and what to do.
    pub const IDENTIFY: &str = "identifies the scenario's simulated plant, not the robot being driven: excite the robot, run `outerloop identify` on its log and write feedforward = \"inner.toml\" (or set simulated_artifacts = true in the drive config to drive outerloop-rsi-peer)";
    /// Why eq. 19 without `predictor_file` cannot prepare a law for a robot, and what to do.
    pub const FIT: &str = "without predictor_file it fits eq. 19 on a simulated run: run the robot with eq. 6 + hold, fit with `outerloop fit-predictor` and write predictor_file = \"predictor.toml\" (or set simulated_artifacts = true to drive outerloop-rsi-peer)";
    /// Why the eq. 20 oracle cannot drive a robot, and what to use.
    pub const ORACLE: &str = "is the oracle (eq. 20 with the simulated environment's true path): it cannot run on a robot. Use \"extrapolate\" with predictor_file (outerloop fit-predictor on a logged run), \"linear\" or \"hold\"";
}

impl World for RobotWorld {
    fn identify(&self, _: &IdentifySpec) -> Result<InnerLoopParams, String> {
        Err(Self::IDENTIFY.to_owned())
    }

    fn fit_extrapolation(
        &self,
        _: &DesiredSpec,
        _: &Eq19Spec,
        _: &SensorModel,
        file: &str,
        field: &str,
    ) -> Result<(Extrapolate, String), ScenarioError> {
        Err(ScenarioError {
            file: file.to_owned(),
            field: format!("{field}.predictor"),
            value: "\"extrapolate\"".into(),
            reason: Self::FIT.to_owned(),
        })
    }

    fn oracle(&self, _: ScenarioReference, _: &SensorModel) -> Result<Box<dyn Predictor>, String> {
        Err(Self::ORACLE.to_owned())
    }
}

impl LawSpec {
    /// The prepare step: everything the law learns before it runs, from the files it names
    /// or — the shorthands `feedforward = "identify"` and `predictor = "extrapolate"` without
    /// `predictor_file` — from `world` (the simulator's: an excitation run, a run of eq. 6 +
    /// hold on a test path; a robot's [`RobotWorld`] refuses them).
    pub fn prepare(
        &self,
        cell: &Cell,
        world: &dyn World,
        file: &str,
        field: &str,
    ) -> Result<Prepared, ScenarioError> {
        match self {
            LawSpec::Desired(d) => d.prepare(cell, world, file, field),
            _ => Ok(Prepared::default()),
        }
    }
}

impl DesiredSpec {
    /// [`LawSpec::prepare`] of a desired-pose law.
    fn prepare(
        &self,
        cell: &Cell,
        world: &dyn World,
        file: &str,
        field: &str,
    ) -> Result<Prepared, ScenarioError> {
        self.check_on(cell)
            .map_err(|e| crate::laws::law_error(file, field, &e.field, e.value, &e.reason))?;
        let (_, model) = self.sensing.primary_model(cell, file, field)?;
        let inner = self.inner_loop(cell, world, file, field)?;
        let n_d = inner.as_ref().map_or(self.n_d, |p| p.n_d.max(self.n_d));
        let mut origins = Vec::new();
        let mut simulated_files = Vec::new();
        let fitted_on_simulation = |p: &Option<crate::artifact::Provenance>| {
            p.as_ref().is_some_and(|p| p.source_kind == "simulation")
        };
        if let (Some(p), FeedforwardSpec::File(path)) = (&inner, &self.feedforward)
            && fitted_on_simulation(&p.provenance)
        {
            simulated_files.push(format!("feedforward = \"{path}\""));
        }
        if let Some(p) = &inner {
            origins.push(format!(
                "feedforward and loop model ({}): {}",
                self.feedforward,
                p.provenance.as_ref().map_or(
                    "no provenance (an older or hand-written file)".into(),
                    |v| v.describe()
                )
            ));
        }
        let map = self.saved_map(file, field)?;
        if let Some((_, origin)) = &map {
            origins.push(format!("path map: {origin}"));
        }
        let map = map.map(|(m, _)| m);
        let PredictorSpec::Extrapolate(eq19) = &self.predictor else {
            return Ok(Prepared {
                inner,
                origins,
                simulated_files,
                map,
                ..Prepared::default()
            });
        };
        let spec = DesiredSpec {
            n_d,
            ..self.clone()
        };
        let (e, origin, simulated) = spec.extrapolation(eq19, cell, world, &model, file, field)?;
        origins.push(format!("eq. 19: {origin}"));
        if simulated {
            simulated_files.push(format!("predictor_file = {origin}"));
        }
        let extrapolation = Some(e);
        // Fused sensors and the switch's second sensor get eq. 19 fitted on their own samples.
        let mut channels = Vec::new();
        for (j, components) in self.further_sensors(cell) {
            if j >= cell.sensors.len() || channels.iter().any(|(k, _)| *k == j) {
                continue; // refused with its field when the law is built
            }
            let mut model = sensor_model_of(cell, j, &components);
            model.kappa = self.sensing.kappa;
            let (e, origin, simulated) =
                spec.extrapolation(eq19, cell, world, &model, file, field)?;
            origins.push(format!("eq. 19 of sensor {j}: {origin}"));
            if simulated {
                simulated_files.push(format!("predictor_file = {origin}"));
            }
            channels.push((j, e));
        }
        Ok(Prepared {
            inner,
            extrapolation,
            channels,
            origins,
            simulated_files,
            map,
        })
    }

    /// The inner-loop parameters named by `feedforward`, if any.
    fn inner_loop(
        &self,
        cell: &Cell,
        world: &dyn World,
        file: &str,
        field: &str,
    ) -> Result<Option<InnerLoopParams>, ScenarioError> {
        let err = |reason: String| ScenarioError {
            file: file.to_owned(),
            field: format!("{field}.feedforward"),
            value: format!("\"{}\"", self.feedforward),
            reason,
        };
        let cycle_ms = cell.plant.cycle_ns as f64 * 1e-6;
        match &self.feedforward {
            FeedforwardSpec::None => Ok(None),
            FeedforwardSpec::Identify(settings) => world.identify(settings).map(Some).map_err(err),
            FeedforwardSpec::File(path) => {
                let base = std::path::Path::new(file)
                    .parent()
                    .unwrap_or(std::path::Path::new("."));
                let p = InnerLoopParams::load(&base.join(path)).map_err(err)?;
                if crate::exact::nan_or_above((p.cycle_ms - cycle_ms).abs(), 1e-9) {
                    return Err(err(format!(
                        "parameters are for a {} ms cycle, the scenario runs at {cycle_ms} ms",
                        p.cycle_ms
                    )));
                }
                Ok(Some(p))
            }
        }
    }

    /// Eq. 19's coefficients: from `predictor_file`, or fitted by `world`.
    /// The sensors whose targets the law blends with its primary's, each with its counted
    /// components: the fused ones (`fuse`) and the one the task switches to (when the law's
    /// primary is the task's sensor).
    pub fn further_sensors(&self, cell: &Cell) -> Vec<(usize, [bool; 6])> {
        let primary = self.sensing.sensor.unwrap_or(cell.task.sensor);
        let mut sensors: Vec<(usize, [bool; 6])> = self
            .fuse
            .iter()
            .map(|&j| (j, cell.task.components))
            .collect();
        if let Some(w) = cell.task.switch.filter(|_| primary == cell.task.sensor) {
            sensors.push((w.sensor, w.components));
        }
        sensors
    }

    /// The map named by `map_file` (relative to the scenario's folder) and where it came from.
    fn saved_map(
        &self,
        file: &str,
        field: &str,
    ) -> Result<Option<(outerloop::predict::MapState, String)>, ScenarioError> {
        let Some(m) = self.predictor.map() else {
            return Ok(None);
        };
        let Some(path) = &m.map_file else {
            return Ok(None);
        };
        let base = std::path::Path::new(file)
            .parent()
            .unwrap_or(std::path::Path::new("."));
        let f =
            crate::map_file::MapFile::load(&base.join(path)).map_err(|reason| ScenarioError {
                file: file.to_owned(),
                field: format!("{field}.map_file"),
                value: format!("\"{path}\""),
                reason,
            })?;
        if f.bin_m != m.map_bin_m {
            return Err(ScenarioError {
                file: file.to_owned(),
                field: format!("{field}.map_file"),
                value: format!("\"{path}\""),
                reason: format!(
                    "its bins are {} m wide, the law's map_bin_m is {} m",
                    f.bin_m, m.map_bin_m
                ),
            });
        }
        Ok(Some((f.state(), f.provenance.describe())))
    }

    fn extrapolation(
        &self,
        eq19: &Eq19Spec,
        cell: &Cell,
        world: &dyn World,
        model: &SensorModel,
        file: &str,
        field: &str,
    ) -> Result<(Extrapolate, String, bool), ScenarioError> {
        let Some(path) = &eq19.predictor_file else {
            let (e, origin) = world.fit_extrapolation(self, eq19, model, file, field)?;
            return Ok((e, origin, false));
        };
        let err = |reason: String| ScenarioError {
            file: file.to_owned(),
            field: format!("{field}.predictor_file"),
            value: format!("\"{path}\""),
            reason,
        };
        let base = std::path::Path::new(file)
            .parent()
            .unwrap_or(std::path::Path::new("."));
        let f = ExtrapolationFile::load(&base.join(path)).map_err(err)?;
        if let Some(l) = eq19.latency_cycles
            && l != f.latency_cycles
        {
            return Err(ScenarioError {
                file: file.to_owned(),
                field: format!("{field}.latency_cycles"),
                value: l.to_string(),
                reason: format!(
                    "{path} was fitted at a latency of {} cycles, which the coefficients belong to: remove latency_cycles or refit with `outerloop fit-predictor --latency-cycles {l}`",
                    f.latency_cycles
                ),
            });
        }
        let e = f.extrapolate(cell.plant.cycle_ns, self.n_d).map_err(err)?;
        let origin = f.provenance.as_ref().map_or(
            format!("{path}: no provenance (an older or hand-written file)"),
            |p| format!("{path}: {}", p.describe()),
        );
        let simulated = f
            .provenance
            .as_ref()
            .is_some_and(|p| p.source_kind == "simulation");
        Ok((e, origin, simulated))
    }
}
