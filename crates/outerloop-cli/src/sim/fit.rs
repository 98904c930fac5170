//! `outerloop fit-predictor` and `outerloop calibrate`: what a logged run (a run folder or a
//! drive log) gives a law: eq. 19's coefficients, κ̂ and Δt̂.

use std::path::{Path, PathBuf};

use super::identify::{log_origin, read_joint_log};
use super::sweep::{check_flag, law_names};
use super::{Loaded, load};
use anyhow::{Context, Result, bail};
use outerloop::kinematics::Joints;
use outerloop::predict::Extrapolate;
use outerloop::sensing::observations_from_log;
use outerloop_sim::laws::{ExtrapolationFile, sensor_model};
use outerloop_sim::output::read_samples;
use outerloop_sim::prelude::*;

/// A logged run read back: its scenario (the run's own `scenario.toml`, `--scenario`, else the
/// built-in), the log and samples files, the chosen law's cycles `(t, q_actual)` and samples.
struct LoggedRun {
    l: Loaded,
    b: outerloop_sim::scenario::Built,
    log_path: PathBuf,
    samples_path: PathBuf,
    cycles: Vec<(i64, Joints)>,
    samples: Vec<outerloop::control::SensorSample>,
    /// Which scenario and law were taken (printed by the commands).
    notes: Vec<String>,
}

/// Reads a run folder (log.csv, samples.csv) or a drive log (X.csv beside X.samples.csv), for
/// law `law` (default: the scenario's first eq. 6 + hold law in the log, else the first).
fn logged_run(dir: &Path, scenario: Option<&Path>, law: Option<&str>) -> Result<LoggedRun> {
    // Without --scenario: the run's own (scenario.toml in a run folder), else the built-in.
    let resolved = dir.join("scenario.toml");
    let scenario = match scenario {
        Some(p) => Some(p.to_path_buf()),
        None if dir.is_dir() && resolved.exists() => Some(resolved),
        None => None,
    };
    let l = load(scenario.as_deref())?;
    let mut notes = vec![format!("scenario: {}", l.file)];
    let b = l.scenario.build(&l.file)?;
    // A run folder (log.csv, samples.csv) or a drive log (X.csv beside X.samples.csv).
    let (log_path, samples_path) = if dir.is_file() {
        (dir.to_path_buf(), dir.with_extension("samples.csv"))
    } else {
        (dir.join("log.csv"), dir.join("samples.csv"))
    };
    // Without --law: the scenario's first eq. 6 + hold law in the log (the fitting run the
    // procedure prescribes), else the log's first law.
    let chosen = match law {
        Some(l) => Some(l.to_owned()),
        None => {
            let in_log = law_names(&log_path);
            l.scenario
                .law
                .iter()
                .filter(|x| x.predictor_kind() == Some(outerloop_sim::laws::PredictorKind::Hold))
                .map(|x| x.display_name())
                .find(|n| in_log.contains(n))
        }
    };
    if law.is_none()
        && let Some(c) = &chosen
    {
        notes.push(format!(
            "law: {c} (the first eq. 6 + hold law in the log; --law to choose another)"
        ));
    }
    let law = chosen.as_deref();
    let log = read_joint_log(&log_path, law, outerloop_spec::input::MAX_LOG_ROWS)?;
    let samples = read_samples(&samples_path, law).map_err(anyhow::Error::msg)?;
    let cycles: Vec<(i64, Joints)> = log
        .t_s
        .iter()
        .zip(&log.q_actual)
        .map(|(t, q)| ((t * 1e9).round() as i64, *q))
        .collect();
    Ok(LoggedRun {
        l,
        b,
        log_path,
        samples_path,
        cycles,
        samples,
        notes,
    })
}

/// `outerloop calibrate`: κ̂ and the time offset Δt̂ of eq. 13 from a logged run over a static
/// object moved along the measured direction (`outerloop::calibrate`), written as the law
/// fields `kappa` and `time_offset_ms`.
pub fn calibrate(
    dir: &Path,
    scenario: Option<&Path>,
    law: Option<&str>,
    max_offset_ms: f64,
    out: &Path,
) -> Result<()> {
    if !(max_offset_ms.is_finite() && max_offset_ms > 0.0 && max_offset_ms <= 10_000.0) {
        bail!("--max-offset-ms {max_offset_ms}: must be in (0, 10000] ms");
    }
    let run = logged_run(dir, scenario, law)?;
    for n in &run.notes {
        println!("{n}");
    }
    let model = sensor_model(&run.b.sim.cell());
    let own: Vec<_> = run
        .samples
        .iter()
        .filter(|s| s.sensor == model.sensor)
        .copied()
        .collect();
    let c = outerloop::calibrate::calibrate_gain_and_offset(
        &run.b.sim.robot,
        &model,
        &run.cycles,
        &own,
        (max_offset_ms * 1e6) as i64,
    )
    .with_context(|| {
        format!(
            "{}: calibrating κ and Δt from {} samples",
            dir.display(),
            own.len()
        )
    })?;
    // Say no where the premise fails: an optimum at the search bound, or an object that does
    // not look static (the residual far above the sensor's noise).
    let max_ns = (max_offset_ms * 1e6) as i64;
    if c.time_offset_ns.abs() as f64 >= 0.95 * max_ns as f64 {
        bail!(
            "{}: the best time offset, {:.1} ms, is at the search bound ±{max_offset_ms} ms: widen --max-offset-ms or check the run",
            dir.display(),
            c.time_offset_ns as f64 * 1e-6
        );
    }
    let noise = run.b.sim.sensors[model.sensor].noise_std();
    let allowed = 5.0 * noise + 50e-6;
    if c.residual_m > allowed {
        bail!(
            "{}: residual {:.3} mm against the sensor's noise {:.3} mm (allowed {:.3} mm): the object does not look static in this run; calibrate on a run over a static object moved along the measured direction",
            dir.display(),
            c.residual_m * 1e3,
            noise * 1e3,
            allowed * 1e3
        );
    }
    let text = format!(
        "# outerloop calibrate {}: {} samples of sensor {}, residual {:.6} mm\n# Put these in the law ([[law]]):\nkappa = {:.6}\ntime_offset_ms = {:.3}\n",
        run.log_path.display(),
        c.samples,
        model.sensor,
        c.residual_m * 1e3,
        c.kappa,
        c.time_offset_ns as f64 * 1e-6
    );
    std::fs::write(out, &text).with_context(|| out.display().to_string())?;
    println!(
        "κ̂ = {:.4}, Δt̂ = {:.3} ms (true instant − stamp) from {} samples, residual {:.4} mm; wrote {} (the law fields kappa and time_offset_ms)",
        c.kappa,
        c.time_offset_ns as f64 * 1e-6,
        c.samples,
        c.residual_m * 1e3,
        out.display()
    );
    Ok(())
}

/// Eq. 19 fitted from a logged run: the predictor file (with its provenance) and what it was
/// fitted on.
pub struct FittedPredictor {
    /// The file `fit-predictor` writes (`predictor_file = "…"`).
    pub file: ExtrapolationFile,
    /// Object observations fitted on.
    pub observations: usize,
    /// Cycles in the log.
    pub cycles: usize,
    /// The latency the fit assumed, cycles.
    pub latency_cycles: usize,
    /// Which scenario and law were taken.
    pub notes: Vec<String>,
}

/// The fit behind `outerloop fit-predictor`: eq. 19's `K_e` by least squares from a run's
/// `log.csv` (actual joints) and `samples.csv` (stamped sensor samples), with the robot and
/// sensor of `scenario`.
pub fn fit_predictor_file(
    dir: &Path,
    scenario: Option<&Path>,
    law: Option<&str>,
    n_p: usize,
    n_d: usize,
    latency_cycles: Option<usize>,
    ridge: f64,
) -> Result<FittedPredictor> {
    // The flags first (the ranges of the law fields they stand for), then the files.
    for (flag, field, v) in [
        ("--n-p", "law.n_p", n_p as f64),
        ("--n-d", "law.n_d", n_d as f64),
        (
            "--latency-cycles",
            "law.latency_cycles",
            latency_cycles.unwrap_or(0) as f64,
        ),
        ("--ridge", "law.ridge", ridge),
    ] {
        check_flag(flag, field, v)?;
    }
    let LoggedRun {
        l,
        b,
        log_path,
        samples_path,
        cycles,
        samples,
        notes,
    } = logged_run(dir, scenario, law)?;
    let model = sensor_model(&b.sim.cell());
    let obs = observations_from_log(&b.sim.robot, &model, &cycles, &samples);
    let cycle_ns = b.sim.plant.cycle_ns;
    let latency_cycles =
        outerloop_sim::laws::PredictorSpec::Extrapolate(outerloop_sim::laws::Eq19Spec {
            latency_cycles,
            ..Default::default()
        })
        .latency(&b.sim.cell(), b.sim.task.sensor);
    let e = Extrapolate::fit(&obs, latency_cycles, cycle_ns, n_p, n_d, ridge)
        .with_context(|| format!("{}: fitting eq. 19", dir.display()))?;
    let origin = log_origin(&log_path);
    let mut file = ExtrapolationFile::from_fit(&e, cycle_ns, obs.len());
    file.provenance = Some(outerloop_sim::artifact::Provenance {
        tool: format!("outerloop fit-predictor {}", env!("CARGO_PKG_VERSION")),
        source: format!("{} with {}", log_path.display(), samples_path.display()),
        source_kind: origin.kind.to_owned(),
        robot: origin.robot.or_else(|| Some(l.scenario.robot.clone())),
        cycle_ms: cycle_ns as f64 * 1e-6,
        rows: obs.len(),
        residual: None,
        created_utc: outerloop_sim::artifact::utc_now(),
    });
    Ok(FittedPredictor {
        file,
        observations: obs.len(),
        cycles: cycles.len(),
        latency_cycles,
        notes,
    })
}

/// `outerloop fit-predictor`: [`fit_predictor_file`], written to `out`.
#[allow(clippy::too_many_arguments)]
pub fn fit_predictor(
    dir: &Path,
    scenario: Option<&Path>,
    law: Option<&str>,
    n_p: usize,
    n_d: usize,
    latency_cycles: Option<usize>,
    ridge: f64,
    out: &Path,
) -> Result<()> {
    let f = fit_predictor_file(dir, scenario, law, n_p, n_d, latency_cycles, ridge)?;
    for n in &f.notes {
        println!("{n}");
    }
    std::fs::write(out, f.file.to_toml()).with_context(|| out.display().to_string())?;
    println!(
        "{} observations from {} cycles: eq. 19 with n_p = {n_p}, n_d = {n_d}, latency {} cycles",
        f.observations, f.cycles, f.latency_cycles
    );
    println!(
        "K_e for horizon 0, x: {:?}",
        &f.file.k[0]
            .iter()
            .map(|v| (v[0] * 1e3).round() / 1e3)
            .collect::<Vec<_>>()
    );
    println!(
        "wrote {} (use it with predictor_file = \"…\")",
        out.display()
    );
    Ok(())
}
