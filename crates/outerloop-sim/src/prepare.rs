//! What a simulated cell offers a law beyond its files ([`SimWorld`]: identification on the
//! simulated plant, eq. 19 fitted on a simulated test path, the eq. 20 oracle), and the law
//! factory on a built scenario ([`Prepare`]).

use outerloop::control::ControlLaw;
use outerloop::predict::{Extrapolate, Predictor, ReferencePath};
use outerloop::sensing::{SensorModel, observations_from_log};
use outerloop_spec::learn::World;

use crate::error::ScenarioError;
use crate::inner::{IdentifySettings, InnerLoopParams, identify_plant};
use crate::laws::{
    DesiredSpec, EnvironmentPath, Eq19Spec, IdentifySpec, LawSpec, Prepared, ScenarioReference,
};
use crate::runner::Simulation;
use crate::scenario::{Scenario, ScenarioExt};

/// A simulated cell as a law's world: `sim`, built from `scenario`.
#[derive(Clone, Copy)]
pub struct SimWorld<'a> {
    /// The scenario (its test paths fit eq. 19).
    pub scenario: &'a Scenario,
    /// The simulation built from it (its plant is identified, its environment is the oracle's).
    pub sim: &'a Simulation,
}

impl World for SimWorld<'_> {
    fn identify(&self, spec: &IdentifySpec) -> Result<InnerLoopParams, String> {
        let sim = self.sim;
        // A compliant arm: excite with torques too, so the force term is learned.
        let settings = IdentifySettings {
            duration_s: spec.identify_duration_s,
            max_n_d: spec.identify_max_n_d,
            with_torque: sim.plant.joint_compliance.iter().any(|&c| c != 0.0),
            ..IdentifySettings::default()
        };
        identify_plant(&sim.robot, &sim.plant, &sim.q0, &settings, sim.seed)
            .map(|(p, _)| p)
            .map_err(|e| format!("identification failed: {e}"))
    }

    fn fit_extrapolation(
        &self,
        spec: &DesiredSpec,
        eq19: &Eq19Spec,
        model: &SensorModel,
        file: &str,
        field: &str,
    ) -> Result<(Extrapolate, String), ScenarioError> {
        Ok((
            fit_extrapolation(spec, eq19, self.scenario, model, file, field)?,
            format!(
                "fitted on a simulated run (contour seed {}, {} s)",
                eq19.fit_contour_seed, eq19.fit_duration_s
            ),
        ))
    }

    fn oracle(
        &self,
        reference: ScenarioReference,
        model: &SensorModel,
    ) -> Result<Box<dyn Predictor>, String> {
        Ok(Box::new(ReferencePath::new(EnvironmentPath::new(
            self.sim.env.clone(),
            reference,
            *model,
        ))))
    }
}

/// A simulated cell as a law's world, owning its scenario and simulation (for a caller that
/// keeps the world apart from them: a drive of the peer with `simulated_artifacts`).
#[derive(Debug, Clone)]
pub struct SimulatedCell {
    /// The scenario.
    pub scenario: Scenario,
    /// The simulation built from it.
    pub sim: Simulation,
}

impl SimulatedCell {
    /// The simulated cell of `scenario` (`file` names it in errors).
    pub fn build(scenario: &Scenario, file: &str) -> Result<Self, ScenarioError> {
        Ok(SimulatedCell {
            scenario: scenario.clone(),
            sim: scenario.build(file)?.sim,
        })
    }

    fn world(&self) -> SimWorld<'_> {
        SimWorld {
            scenario: &self.scenario,
            sim: &self.sim,
        }
    }
}

impl World for SimulatedCell {
    fn identify(&self, spec: &IdentifySpec) -> Result<InnerLoopParams, String> {
        self.world().identify(spec)
    }

    fn fit_extrapolation(
        &self,
        spec: &DesiredSpec,
        eq19: &Eq19Spec,
        model: &SensorModel,
        file: &str,
        field: &str,
    ) -> Result<(Extrapolate, String), ScenarioError> {
        self.world()
            .fit_extrapolation(spec, eq19, model, file, field)
    }

    fn oracle(
        &self,
        reference: ScenarioReference,
        model: &SensorModel,
    ) -> Result<Box<dyn Predictor>, String> {
        self.world().oracle(reference, model)
    }
}

/// The law factory on a simulated scenario.
pub trait Prepare {
    /// The prepare step ([`LawSpec::prepare`]) on the simulated cell of `sim`, which
    /// `scenario` built: identification on its plant, eq. 19 fitted on a test path of
    /// `scenario`.
    fn prepare_on(
        &self,
        scenario: &Scenario,
        sim: &Simulation,
        file: &str,
        field: &str,
    ) -> Result<Prepared, ScenarioError>;

    /// Builds the law for a built scenario: [`Prepare::prepare_on`], then
    /// [`LawSpec::build_prepared`]. `field` prefixes error field names.
    fn build(
        &self,
        scenario: &Scenario,
        sim: &Simulation,
        reference: ScenarioReference,
        file: &str,
        field: &str,
    ) -> Result<Box<dyn ControlLaw + Send>, ScenarioError>;
}

impl Prepare for LawSpec {
    fn prepare_on(
        &self,
        scenario: &Scenario,
        sim: &Simulation,
        file: &str,
        field: &str,
    ) -> Result<Prepared, ScenarioError> {
        self.prepare(&sim.cell(), &SimWorld { scenario, sim }, file, field)
    }

    fn build(
        &self,
        scenario: &Scenario,
        sim: &Simulation,
        reference: ScenarioReference,
        file: &str,
        field: &str,
    ) -> Result<Box<dyn ControlLaw + Send>, ScenarioError> {
        let prepared = self.prepare_on(scenario, sim, file, field)?;
        let world = SimWorld { scenario, sim };
        self.build_prepared(&prepared, &sim.cell(), reference, &world, file, field)
    }
}

/// Eq. 19 fitted on the run of `test` as it is (no check that it is another path than the one
/// evaluated: the accuracy suite's in-sample floor uses this on purpose): eq. 6 + hold runs on
/// it, the object observations are recomputed from its log, and `K_e` is fitted by least
/// squares at `spec`'s horizon and `eq19`'s latency, `n_p` and ridge.
pub fn fit_extrapolation_on(
    spec: &DesiredSpec,
    eq19: &Eq19Spec,
    test: &Scenario,
    model: &SensorModel,
    file: &str,
    field: &str,
) -> Result<Extrapolate, ScenarioError> {
    let err = |f: &str, v: String, reason: String| ScenarioError {
        file: file.to_owned(),
        field: format!("{field}.{f}"),
        value: v,
        reason,
    };
    let mut test = test.clone();
    test.metrics.probe = false;
    let built = test.build(file)?;
    // Eq. 6 + hold, the safe first run; a robot that reports no actual pose runs it with the
    // law's own stand-in for the pose.
    let fit_law = DesiredSpec {
        source: if test.plant.reports_actual {
            DesiredSpec::default().source
        } else {
            spec.source
        },
        ..DesiredSpec::default()
    };
    let mut fit_law =
        LawSpec::Desired(fit_law).build(&test, &built.sim, built.reference, file, field)?;
    let run = built.sim.run(fit_law.as_mut());
    // A fitting run that faulted fits on what came before the fault: say why instead.
    if let Some(fault) = &run.summary.fault {
        return Err(err(
            "predictor",
            "\"extrapolate\"".into(),
            format!(
                "the fitting run (eq. 6 + hold on the test path, {} s) faulted: {fault}; give predictor_file, or a start the arm can run from (start_joints_deg)",
                test.duration_s
            ),
        ));
    }
    let obs = observations_from_log(&built.sim.robot, model, &run.actual_joints(), &run.samples);
    let latency = spec.predictor.latency(&built.sim.cell(), model.sensor);
    Extrapolate::fit(
        &obs,
        latency,
        built.sim.plant.cycle_ns,
        eq19.n_p,
        spec.n_d,
        eq19.ridge,
    )
    .map_err(|e| {
        err(
            "n_p",
            eq19.n_p.to_string(),
            format!("fitting eq. 19 failed: {e}"),
        )
    })
}

/// Eq. 19 fitted offline: the scenario is run with the basic desired-pose law on a test path
/// (another contour seed), the object observations are recomputed from its log, and `K_e`
/// is fitted by least squares.
fn fit_extrapolation(
    spec: &DesiredSpec,
    eq19: &Eq19Spec,
    scenario: &Scenario,
    model: &SensorModel,
    file: &str,
    field: &str,
) -> Result<Extrapolate, ScenarioError> {
    // The test path must be another instance than the one evaluated: a generated contour
    // of several components with another seed. Anything else would fit on the evaluated
    // path itself.
    let env = &scenario.environment;
    let in_sample = if env.kind != "contour" {
        Some(format!(
            "the environment \"{}\" has no other instance to fit on",
            env.kind
        ))
    } else if env.csv.is_some() {
        Some("a CSV contour has no other instance to fit on".to_owned())
    } else if env.shape == "harmonics"
        && env.components < 2
        && env.min_wavelength_m == env.max_wavelength_m
    {
        Some(
            "another seed only shifts the phase of a one-component contour of one wavelength"
                .to_owned(),
        )
    } else if env.contour_seed.unwrap_or(scenario.seed) == eq19.fit_contour_seed {
        Some(format!(
            "fit_contour_seed {} is the evaluated contour's own seed",
            eq19.fit_contour_seed
        ))
    } else {
        None
    };
    if let Some(why) = in_sample {
        return Err(ScenarioError {
            file: file.to_owned(),
            field: format!("{field}.predictor"),
            value: "\"extrapolate\"".into(),
            reason: format!(
                "the built-in eq. 19 fit would fit on the evaluated path ({why}): fit on another run with `outerloop fit-predictor` and give predictor_file"
            ),
        });
    }
    let mut test = scenario.clone();
    test.environment.contour_seed = Some(eq19.fit_contour_seed);
    test.duration_s = eq19.fit_duration_s;
    fit_extrapolation_on(spec, eq19, &test, model, file, field)
}
