//! `outerloop drive CONFIG.toml`: the full stack against a robot speaking KUKA RSI (a real one or
//! `outerloop-rsi-peer`). The law comes from a scenario's `[[law]]` (robot, reference and
//! sensor model as the scenario describes the cell); the limits, the watchdog and the sockets
//! come from the config. The cycle log is written by a separate thread from a bounded channel;
//! the real-time loop never blocks on it, and overflow is counted and reported.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use outerloop::kinematics::Joints;
use outerloop::safety::{Cause, SensorWatchdog};
use outerloop_driver::udp::RunEnd;

use outerloop_spec::laws::{LawKind, LawSpec, PredictorKind, Prepared};
use outerloop_spec::learn::{RobotWorld, World};
use outerloop_spec::scenario::{Resolved, Scenario, ScenarioError};

use crate::cell::{Loaded, load};

mod config;
#[cfg(feature = "ros2")]
mod ros2;
mod run;
mod settings;

pub use config::*;
pub(crate) use run::*;
pub(crate) use settings::*;

/// How a drive gets the simulated cell of its scenario as a law's world (with
/// `simulated_artifacts`, to drive `outerloop-rsi-peer`, which simulates that cell): the
/// command line passes the simulator's; `drive` itself knows no simulator.
pub type SimulatedWorld = fn(&Scenario, &str) -> Result<Box<dyn World>, ScenarioError>;

/// A drive configuration with its cell and its law, prepared (not yet built).
pub struct DriveSetup {
    /// The configuration.
    pub cfg: DriveConfig,
    /// Its folder.
    pub base: PathBuf,
    /// The cell's scenario.
    pub loaded: Loaded,
    /// The scenario resolved: the cell (no world is built).
    pub resolved: Resolved,
    /// Index of the law in the scenario.
    pub index: usize,
    /// What the law learned.
    pub prepared: Prepared,
}

/// The drive config at `config`, parsed (errors name the file, the line's field and value).
fn read_config(config: &Path) -> Result<DriveConfig> {
    let text = outerloop_spec::input::read_text(config, outerloop_spec::input::Kind::DriveConfig)
        .map_err(anyhow::Error::msg)?;
    toml::from_str(&text).map_err(|e| {
        anyhow::anyhow!(outerloop_spec::scenario::toml_error(
            &text,
            &config.display().to_string(),
            &e
        ))
    })
}

impl DriveSetup {
    /// Reads `config`, checks that its law may drive a robot and prepares it: from its files,
    /// or with `simulated_artifacts` also on the world `simulated` makes of the scenario.
    pub fn load(config: &Path, simulated: SimulatedWorld) -> Result<Self> {
        let cfg = read_config(config)?;
        let base = config.parent().unwrap_or(Path::new(".")).to_path_buf();
        let loaded = load(Some(&base.join(&cfg.scenario))).with_context(|| {
            format!(
                "{}: scenario = \"{}\"",
                config.display(),
                cfg.scenario.display()
            )
        })?;
        let (resolved, ()) = loaded.scenario.resolve(&loaded.file, |_| Ok(()))?;
        let (index, spec) = loaded
            .scenario
            .law
            .iter()
            .enumerate()
            .find(|(_, s)| s.display_name() == cfg.law)
            .ok_or_else(|| {
                field_err(
                    config,
                    "law",
                    format!("\"{}\"", cfg.law),
                    "no [[law]] of that name in the scenario",
                )
            })?;
        // The oracle never drives, not even the peer: it reads the simulated world's truth.
        if spec.predictor_kind() == Some(PredictorKind::ReferencePath) {
            bail!(
                "{}: law \"{}\": predictor = \"reference-path\" {}",
                config.display(),
                cfg.law,
                RobotWorld::ORACLE
            );
        }
        let world: Box<dyn World> = if cfg.simulated_artifacts {
            simulated(&loaded.scenario, &loaded.file)?
        } else {
            Box::new(RobotWorld)
        };
        let prepared = spec.prepare(
            &resolved.cell,
            world.as_ref(),
            &loaded.file,
            &format!("law[{index}]"),
        )?;
        if !cfg.simulated_artifacts && !prepared.simulated_files.is_empty() {
            bail!(
                "{}: law \"{}\": {} fitted on a simulation (its provenance says so), not on the robot being driven: identify the robot and fit on its logs, or set simulated_artifacts = true in the drive config to drive outerloop-rsi-peer",
                config.display(),
                cfg.law,
                prepared.simulated_files.join(" and ")
            );
        }
        Ok(DriveSetup {
            cfg,
            base,
            loaded,
            resolved,
            index,
            prepared,
        })
    }

    /// The law as `drive` runs it: built from what it prepared, in the robot's world (nothing
    /// simulated is reachable from it).
    pub fn build_law(&self) -> Result<Box<dyn outerloop::control::ControlLaw + Send>> {
        let i = self.index;
        Ok(self.spec().build_prepared(
            &self.prepared,
            &self.resolved.cell,
            self.resolved.reference,
            &RobotWorld,
            &self.loaded.file,
            &format!("law[{i}]"),
        )?)
    }

    /// The law's spec.
    pub fn spec(&self) -> &LawSpec {
        &self.loaded.scenario.law[self.index]
    }

    /// The robot's position loop the certificate assumes: with `simulated_artifacts` the
    /// scenario's simulated plant (the peer runs it); else the loop model identified on the
    /// robot (the law's feedforward file, else `[following] params`), else the declared
    /// `[following]` model.
    pub fn plant(&self, config: &Path) -> Result<(outerloop::stability::PlantModel, String)> {
        let cycle_s = self.resolved.cell.plant.cycle_ns as f64 * 1e-9;
        if self.cfg.simulated_artifacts {
            return Ok((
                outerloop_spec::certify::plant_model(&self.resolved.cell.plant),
                "the scenario's simulated plant (simulated_artifacts)".into(),
            ));
        }
        let f = &self.cfg.following;
        let (lag, what) = match (&self.prepared.inner, &f.params) {
            (Some(p), _) => (
                p.observer.model(),
                "the loop model of the law's feedforward file".to_owned(),
            ),
            (None, params) => (
                loop_model(config, &self.base, f, self.resolved.cell.plant.cycle_ns)?.0,
                params.as_ref().map_or(
                    "the declared [following] model (identify the robot for a better one)".into(),
                    |p| format!("the loop model of {}", p.display()),
                ),
            ),
        };
        Ok((
            outerloop::stability::PlantModel {
                cycle_s,
                dead_time_cycles: lag.dead_time_cycles,
                filter_time_constant_s: 0.0,
                loop_time_constant_s: lag.time_constant_s,
                substeps: 1,
            },
            what,
        ))
    }

    /// The law's plant margins around [`DriveSetup::plant`] (`None`: not certified there).
    pub fn margins(&self, config: &Path) -> Result<Option<outerloop_spec::certify::PlantMargins>> {
        let (plant, _) = self.plant(config)?;
        Ok(outerloop_spec::certify::plant_margins(
            self.spec(),
            &self.prepared,
            &self.resolved.cell,
            plant,
        ))
    }

    /// Why the identified loop is less certain than the law's plant `margins` allow, if it is:
    /// the spread of the loop models that fit the identification log nearly as well (the law's
    /// feedforward file) reaching beyond the dead time or lag the law stays stable with.
    pub fn beyond_margins(
        &self,
        margins: Option<&outerloop_spec::certify::PlantMargins>,
    ) -> Option<String> {
        let p = self
            .prepared
            .inner
            .as_ref()
            .filter(|_| !self.cfg.simulated_artifacts)?;
        let (s, m) = (p.observer.spread?, margins?);
        let (d_lo, d_hi) = m.dead_time_cycles;
        let top = m.nominal_dead_time + outerloop_spec::certify::MAX_EXTRA_DEAD_TIME;
        let (f_lo, f_hi) = m.lag_factor;
        let tau = p.observer.time_constant_ms;
        let dead_ok =
            s.dead_time_cycles[0] >= d_lo && (s.dead_time_cycles[1] <= d_hi || d_hi >= top);
        let lag_ok = s.time_constant_ms[0] >= f_lo * tau - 1e-9
            && (s.time_constant_ms[1] <= f_hi * tau + 1e-9 || f_hi >= 5.0);
        (!(dead_ok && lag_ok)).then(|| {
            format!(
                "the identified loop is not pinned down within the law's plant margins: loop models of {}…{} cycles and {:.1}…{:.1} ms fit the identification log nearly as well, the law is stable for {}",
                s.dead_time_cycles[0],
                s.dead_time_cycles[1],
                s.time_constant_ms[0],
                s.time_constant_ms[1],
                m.describe()
            )
        })
    }

    /// The law's certificate on [`DriveSetup::plant`].
    pub fn certificate(
        &self,
        config: &Path,
    ) -> Result<(outerloop_spec::certify::LawCertificate, String)> {
        let (plant, what) = self.plant(config)?;
        Ok((
            outerloop_spec::certify::certify_law(
                self.spec(),
                &self.prepared,
                &self.resolved.cell,
                plant,
            ),
            what,
        ))
    }
}

/// `outerloop drive`: certifies the law (refusing an uncertified one unless
/// `allow_uncertified`), then drives.
pub fn drive(config: &Path, allow_uncertified: bool, simulated: SimulatedWorld) -> Result<Outcome> {
    let setup = DriveSetup::load(config, simulated)?;
    for o in &setup.prepared.origins {
        eprintln!("outerloop drive: {o}");
    }
    let (cert, plant) = setup.certificate(config)?;
    eprintln!(
        "outerloop drive: certificate on {plant}: {}",
        cert.describe()
    );
    let margins = setup.margins(config)?;
    if let Some(m) = &margins {
        eprintln!(
            "outerloop drive: plant margins: {} (the robot's true loop must lie within them)",
            m.describe()
        );
    }
    if let Some(why) = setup.beyond_margins(margins.as_ref()) {
        if allow_uncertified {
            eprintln!("warning: {why} (--allow-uncertified)");
        } else {
            bail!(
                "{}: law \"{}\": {why}; identify on a richer excitation, choose a law with wider margins, or pass --allow-uncertified",
                config.display(),
                setup.cfg.law
            );
        }
    }
    if !cert.certified() {
        if allow_uncertified {
            eprintln!("warning: driving an uncertified law (--allow-uncertified)");
        } else {
            bail!(
                "{}: law \"{}\" is not certified ({}); fix the law or the artifacts, or pass --allow-uncertified to drive it anyway",
                config.display(),
                setup.cfg.law,
                cert.describe()
            );
        }
    }
    let law = setup.build_law()?;
    let DriveSetup {
        cfg,
        base,
        loaded: l,
        resolved: Resolved { cell, .. },
        index: i,
        prepared,
    } = setup;
    let base = base.as_path();
    let spec = &l.scenario.law[i];
    let robot = cell.robot.clone();
    run_law(RunSpec {
        config,
        cfg: &cfg,
        base,
        law,
        law_name: &cfg.law,
        robot,
        scenario_cycle_ns: cell.plant.cycle_ns,
        sensor: cell.task.sensor,
        force_sensors: force_sensors(&cell),
        // A law that reads no sensor is never held for want of samples (issue 27).
        watchdog: (spec.kind() == LawKind::Reference).then(SensorWatchdog::off),
        log_path: base.join(&cfg.log.file),
        cell: &l.file,
        inputs: run_inputs(&l, Some(spec), &cfg, base),
        band: BandInputs {
            identified: prepared.inner.as_ref().map(|p| p.observer.model()),
            commissioning: false,
        },
    })
}

/// `outerloop excite --drive CONFIG`: the identification motion on the robot over RSI, around
/// the pose it stands at when RSI starts, within the config's limits; the cycle log is written
/// to `out/log.csv` (the format `identify` reads).
pub fn excite(config: &Path, out: &Path, duration_s: f64, fraction: f64) -> Result<Outcome> {
    let cfg = read_config(config)?;
    let base = config.parent().unwrap_or(Path::new("."));
    if !(fraction > 0.0 && fraction <= 1.0) {
        bail!("--fraction {fraction}: must be in (0, 1]");
    }
    if !(duration_s.is_finite() && (2.0..=3600.0).contains(&duration_s)) {
        bail!("--duration-s {duration_s}: must be 2..=3600 s");
    }
    let l = load(Some(&base.join(&cfg.scenario)))?;
    let (Resolved { cell, .. }, ()) = l.scenario.resolve(&l.file, |_| Ok(()))?;
    let robot = cell.robot.clone();
    let lim = &cfg.limits;
    let dt = cell.plant.cycle_ns as f64 * 1e-9;
    // The allowed speed: the monitor's (a fraction of the model's) and one max step per cycle.
    let speed: Joints = std::array::from_fn(|j| {
        (robot.max_speed[j] * lim.speed_fraction).min(lim.max_step_deg[j].to_radians() / dt)
    });
    let law = outerloop::laws::ExcitationLaw::new(
        lim.max_total_deg.map(f64::to_radians),
        outerloop::feedforward::ExcitationLimits {
            min: robot.limits.map(|l| l.min),
            max: robot.limits.map(|l| l.max),
            max_speed: speed,
            max_accel: speed.map(|v| v / lim.accel_time_s.max(1e-6)),
        },
        duration_s,
        2.0,
        fraction,
    );
    crate::out_dir(out)?;
    // No sensor: no watchdog.
    let watchdog = SensorWatchdog::off();
    eprintln!(
        "outerloop excite: {duration_s} s of excitation at {fraction} of the [limits] of {}",
        config.display()
    );
    run_law(RunSpec {
        config,
        cfg: &cfg,
        base,
        law: Box::new(law),
        law_name: "excitation",
        robot,
        scenario_cycle_ns: cell.plant.cycle_ns,
        sensor: usize::MAX,
        force_sensors: Vec::new(),
        watchdog: Some(watchdog),
        log_path: out.join("log.csv"),
        cell: &l.file,
        inputs: run_inputs(&l, None, &cfg, base),
        // The loop is not identified yet: the commissioning band.
        band: BandInputs {
            identified: None,
            commissioning: true,
        },
    })
}

/// How a drive run ended, for the exit status a script reads.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// The law's motion completed, or the robot ended the session with nothing stopped: 0.
    Finished,
    /// A monitor, a limit or the watchdog stopped the run and the robot was braked: 3.
    Stopped(String),
    /// The operator stopped the run (Ctrl-C, SIGTERM) and the robot was braked: 4.
    Operator,
}

impl Outcome {
    /// Exit status of a run that a monitor, limit or watchdog stopped.
    pub const EXIT_STOPPED: u8 = 3;
    /// Exit status of a run the operator stopped.
    pub const EXIT_OPERATOR: u8 = 4;

    /// The outcome of a loop that ended as `end` with the core's stop cause `cause`.
    fn of(end: RunEnd, cause: Option<Cause>) -> Self {
        match (end, cause) {
            (RunEnd::Stopped | RunEnd::StoppedUnanswered, _) | (_, Some(Cause::Operator)) => {
                Outcome::Operator
            }
            (RunEnd::Finished, _) => Outcome::Finished,
            (_, None | Some(Cause::RobotSilent | Cause::Finished)) => Outcome::Finished,
            (_, Some(c)) => Outcome::Stopped(c.to_string()),
        }
    }

    /// The process exit status (2, failure, is every error's).
    pub fn exit_code(&self) -> u8 {
        match self {
            Outcome::Finished => 0,
            Outcome::Stopped(_) => Self::EXIT_STOPPED,
            Outcome::Operator => Self::EXIT_OPERATOR,
        }
    }

    /// In words.
    pub fn describe(&self) -> String {
        match self {
            Outcome::Finished => "finished".to_owned(),
            Outcome::Stopped(c) => format!("stopped: {c}"),
            Outcome::Operator => "stopped by the operator".to_owned(),
        }
    }
}
