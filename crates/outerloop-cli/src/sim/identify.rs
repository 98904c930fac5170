//! `outerloop excite` and `outerloop identify`: the identification motion and the loop
//! identified from a joint log.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::{Loaded, load};
use anyhow::{Context, Result, bail};
use outerloop::feedforward::LoopLog;
use outerloop::kinematics::{DOF, Joints};
use outerloop_sim::inner::{IdentifySettings, InnerLoopParams, excitation_run};
use outerloop_sim::prelude::*;

/// Excitation cycles above which `excite` shows a progress bar (≈ 2 s with the log written).
const EXCITE_PROGRESS_CYCLES: u64 = 90_000;

/// Log rows above which `identify` shows a progress bar (≈ 2 s for 20 horizons).
const IDENTIFY_PROGRESS_ROWS: usize = 40_000;

/// `outerloop excite`: the identification run on the scenario's simulated plant, written as a
/// log in the format `identify` reads.
pub fn excite(scenario: Option<&Path>, out: &Path, duration_s: f64, torque_nm: f64) -> Result<()> {
    check_excitation(duration_s, torque_nm)?;
    let l = load(scenario)?;
    let (path, cycles, dt) = excitation_log(&l, out, duration_s, torque_nm, true)?;
    println!(
        "wrote {} ({cycles} cycles of excitation, {} ms cycle)",
        path.display(),
        dt * 1e3
    );
    Ok(())
}

/// The ranges of `excite`'s duration and torque.
fn check_excitation(duration_s: f64, torque_nm: f64) -> Result<()> {
    if !(torque_nm.is_finite() && torque_nm >= 0.0) {
        bail!("--torque-nm {torque_nm}: must be finite and ≥ 0 (N·m)");
    }
    if !(duration_s.is_finite() && (2.0..=3600.0).contains(&duration_s)) {
        bail!("--duration-s {duration_s}: must be 2..=3600 s");
    }
    Ok(())
}

/// The identification motion of `excite` on the scenario's simulated plant, written to
/// `out/log.csv`; the log's path, its cycles and the cycle (s). `bar`: a progress bar for long
/// motions.
pub fn excitation_log(
    l: &Loaded,
    out: &Path,
    duration_s: f64,
    torque_nm: f64,
    bar: bool,
) -> Result<(PathBuf, usize, f64)> {
    check_excitation(duration_s, torque_nm)?;
    let b = l.scenario.build(&l.file)?;
    let settings = IdentifySettings {
        duration_s,
        with_torque: torque_nm > 0.0,
        ..IdentifySettings::default()
    };
    let cycles = (duration_s / (b.sim.plant.cycle_ns as f64 * 1e-9)).ceil() as u64;
    let shown = bar && cycles > EXCITE_PROGRESS_CYCLES;
    let rec = crate::progress::with_bar(cycles, shown, "cycles", |c| {
        excitation_run(
            &b.sim.robot,
            &b.sim.plant,
            &b.sim.q0,
            &settings,
            torque_nm,
            b.sim.seed,
            Some(c),
        )
    })?;
    crate::out_dir(out)?;
    let path = out.join("log.csv");
    let mut w = csv::Writer::from_path(&path).with_context(|| path.display().to_string())?;
    let mut head = vec!["law".to_owned(), "k".to_owned(), "t_s".to_owned()];
    for p in ["q_command", "q_actual"] {
        head.extend((1..=DOF).map(|j| format!("{p}_a{j}_rad")));
    }
    head.extend((1..=DOF).map(|j| format!("tau_a{j}_nm")));
    w.write_record(&head)?;
    let dt = b.sim.plant.cycle_ns as f64 * 1e-9;
    for k in 0..rec.q_command.len() {
        let mut r = vec![
            "excitation".to_owned(),
            k.to_string(),
            format!("{:.6}", k as f64 * dt),
        ];
        r.extend(
            rec.q_command[k]
                .iter()
                .chain(&rec.q_actual[k])
                .chain(&rec.tau[k])
                .map(|v| format!("{v:.12}")),
        );
        w.write_record(&r)?;
    }
    w.flush()?;
    Ok((path, rec.q_command.len(), dt))
}

/// What a log says about where it came from.
pub(crate) struct LogOrigin {
    /// `robot` (a drive log), `simulation` (an `outerloop run` or `excite` log) or `log`.
    pub(crate) kind: &'static str,
    /// The robot model, if the log names it.
    pub(crate) robot: Option<String>,
}

/// Reads the head of a log: a drive log starts with `# outerloop drive: robot NAME, …` and has
/// an `ipoc` column; the simulator's logs have a `law` column.
pub(crate) fn log_origin(path: &Path) -> LogOrigin {
    // The head of the log only (a drive log can be gigabytes).
    let text: String = outerloop_sim::input::check(path, outerloop_sim::input::Kind::Table)
        .ok()
        .and_then(|_| std::fs::File::open(path).ok())
        .map(|f| {
            use std::io::BufRead;
            std::io::BufReader::new(f)
                .lines()
                .take(20)
                .map_while(std::result::Result::ok)
                .collect::<Vec<_>>()
                .join("\n")
        })
        .unwrap_or_default();
    let mut robot = None;
    let mut header = "";
    for line in text.lines().take(20) {
        if let Some(rest) = line.strip_prefix("# outerloop drive: robot ") {
            robot = rest.split(',').next().map(str::to_owned);
        } else if !line.starts_with('#') {
            header = line;
            break;
        }
    }
    let cols: Vec<&str> = header.split(',').collect();
    let kind = if cols.contains(&"ipoc") {
        "robot"
    } else if cols.contains(&"law") {
        "simulation"
    } else {
        "log"
    };
    LogOrigin { kind, robot }
}

/// Columns of a joint log: commanded and actual joints, optional torques, times.
pub(crate) struct JointLog {
    pub(crate) t_s: Vec<f64>,
    pub(crate) q_command: Vec<Joints>,
    pub(crate) q_actual: Vec<Joints>,
    pub(crate) tau: Option<Vec<Joints>>,
}

/// The joint columns of the cycle log at `path` (of law `law`, or the first), at most
/// `max_rows` rows of it (refused beyond, naming the bound).
pub(crate) fn read_joint_log(path: &Path, law: Option<&str>, max_rows: usize) -> Result<JointLog> {
    let name = path.display().to_string();
    outerloop_sim::input::check(path, outerloop_sim::input::Kind::Table)
        .map_err(anyhow::Error::msg)?;
    // `#` lines are a drive log's events.
    let mut r = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .from_path(path)
        .with_context(|| name.clone())?;
    let head = r.headers().with_context(|| name.clone())?.clone();
    let col = |c: &str| head.iter().position(|h| h == c);
    let need = |c: String| col(&c).with_context(|| format!("{name}: missing column \"{c}\""));
    let qc: Vec<usize> = (1..=DOF)
        .map(|j| need(format!("q_command_a{j}_rad")))
        .collect::<Result<_>>()?;
    let qa: Vec<usize> = (1..=DOF)
        .map(|j| need(format!("q_actual_a{j}_rad")))
        .collect::<Result<_>>()?;
    let tau: Option<Vec<usize>> = (1..=DOF).map(|j| col(&format!("tau_a{j}_nm"))).collect();
    let t = need("t_s".to_owned())?;
    let law_col = col("law");
    let mut log = JointLog {
        t_s: Vec::new(),
        q_command: Vec::new(),
        q_actual: Vec::new(),
        tau: tau.as_ref().map(|_| Vec::new()),
    };
    let mut first_law: Option<String> = None;
    for (i, rec) in r.records().enumerate() {
        let rec = rec.with_context(|| format!("{name}: row {}", i + 2))?;
        if let Some(c) = law_col {
            let this = rec.get(c).unwrap_or("");
            match (law, &first_law) {
                (Some(want), _) if this != want => continue,
                (None, Some(f)) if this != f => continue,
                (None, None) => first_law = Some(this.to_owned()),
                _ => {}
            }
        }
        if log.t_s.len() == max_rows {
            bail!(outerloop_spec::input::too_many_rows(
                &name,
                max_rows,
                &law.map(|l| format!(" of law \"{l}\"")).unwrap_or_default()
            ));
        }
        let num = |c: usize, what: &str| -> Result<f64> {
            let s = rec.get(c).unwrap_or("");
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| {
                    format!(
                        "{name}: row {}, column {what}: \"{s}\" is not a finite number",
                        i + 2
                    )
                })
        };
        let t_s = num(t, "t_s")?;
        // Time that runs backwards is a corrupt or concatenated log, not a run.
        if let Some(&before) = log.t_s.last()
            && t_s < before
        {
            bail!(
                "{name}: row {}, column t_s: {t_s} is before the previous row's {before} (time runs backwards; give one run's rows in order)",
                i + 2
            );
        }
        log.t_s.push(t_s);
        let mut a = [0.0; DOF];
        let mut b = [0.0; DOF];
        for j in 0..DOF {
            a[j] = num(qc[j], &head[qc[j]])?;
            b[j] = num(qa[j], &head[qa[j]])?;
        }
        log.q_command.push(a);
        log.q_actual.push(b);
        if let (Some(cols), Some(v)) = (&tau, log.tau.as_mut()) {
            let mut x = [0.0; DOF];
            for j in 0..DOF {
                x[j] = num(cols[j], &head[cols[j]])?;
            }
            v.push(x);
        }
    }
    // Torque columns that are all zero (a run without contact) carry no force term.
    if log
        .tau
        .as_ref()
        .is_some_and(|t| t.iter().flatten().all(|v| *v == 0.0))
    {
        log.tau = None;
    }
    if log.t_s.len() < 2 {
        bail!(
            "{name}: {} rows{}; need a run of many cycles",
            log.t_s.len(),
            law.map(|l| format!(" for law \"{l}\"")).unwrap_or_default()
        );
    }
    Ok(log)
}

/// The loop identified from a log: the feedforward and observer parameters, and what they
/// were fitted on.
pub struct Identified {
    /// The parameters (with their provenance), as `params.toml` holds them.
    pub params: InnerLoopParams,
    /// Consecutive cycles fitted on.
    pub rows: usize,
    /// The cycle, s.
    pub cycle_s: f64,
    /// A note on the rows used, if not all of them.
    pub note: Option<String>,
}

/// The fit behind `outerloop identify`: the log's longest run of consecutive cycles, eq. 15's
/// gains for horizons 1..=`max_n_d` and the observer model.
pub fn identify_params(
    log_path: &Path,
    law: Option<&str>,
    max_n_d: usize,
    ridge: f64,
) -> Result<Identified> {
    if !(1..=outerloop::feedforward::MAX_HORIZON).contains(&max_n_d) {
        bail!(
            "--max-n-d {max_n_d}: must be 1..={}",
            outerloop::feedforward::MAX_HORIZON
        );
    }
    if !(ridge.is_finite() && ridge >= 0.0) {
        bail!("--ridge {ridge}: must be finite and ≥ 0");
    }
    let mut log = read_joint_log(log_path, law, outerloop_spec::input::MAX_IDENTIFY_ROWS)?;
    // The cycle: the most common step. A robot log may miss frames (lost, late): the fit
    // needs consecutive cycles, so it takes the longest run of them.
    let mut steps: Vec<i64> = log
        .t_s
        .windows(2)
        .map(|w| ((w[1] - w[0]) * 1e6).round() as i64)
        .collect();
    steps.sort_unstable();
    let dt = steps[steps.len() / 2] as f64 * 1e-6;
    if dt <= 0.0 {
        bail!("{}: t_s does not increase", log_path.display());
    }
    let (mut best, mut start) = ((0usize, 0usize), 0usize);
    for i in 1..=log.t_s.len() {
        let broken = i == log.t_s.len() || ((log.t_s[i] - log.t_s[i - 1]) - dt).abs() > 1e-4;
        if broken {
            if i - start > best.1 - best.0 {
                best = (start, i);
            }
            start = i;
        }
    }
    let (a, b) = best;
    if b - a < log.t_s.len() / 2 {
        bail!(
            "{}: the longest run of consecutive {:.3} ms cycles has {} of {} rows: identification needs a log without gaps",
            log_path.display(),
            dt * 1e3,
            b - a,
            log.t_s.len()
        );
    }
    let mut note = None;
    if b - a < log.t_s.len() {
        note = Some(format!(
            "{}: using the longest run of consecutive cycles, rows {}..{} of {}",
            log_path.display(),
            a + 2,
            b + 1,
            log.t_s.len()
        ));
        log.t_s = log.t_s[a..b].to_vec();
        log.q_command = log.q_command[a..b].to_vec();
        log.q_actual = log.q_actual[a..b].to_vec();
        if let Some(t) = log.tau.as_mut() {
            *t = t[a..b].to_vec();
        }
    }
    // A bar for logs whose fits take more than ≈ 2 s (each horizon one least-squares fit).
    let shown = log.q_command.len() > IDENTIFY_PROGRESS_ROWS;
    let p = crate::progress::with_bar(max_n_d as u64, shown, "horizons", |c| {
        InnerLoopParams::fit(
            &LoopLog {
                q_command: &log.q_command,
                q_actual: &log.q_actual,
                tau: log.tau.as_deref(),
            },
            dt,
            max_n_d,
            ridge,
            Some(c),
        )
    })
    .with_context(|| format!("{}: identification", log_path.display()))?;
    let origin = log_origin(log_path);
    let p = p.with_provenance(
        "outerloop identify",
        &log_path.display().to_string(),
        origin.kind,
        origin.robot.as_deref(),
    );
    Ok(Identified {
        params: p,
        rows: log.t_s.len(),
        cycle_s: dt,
        note,
    })
}

/// `outerloop identify`.
pub fn identify(
    log_path: &Path,
    out: &Path,
    law: Option<&str>,
    max_n_d: usize,
    ridge: f64,
) -> Result<()> {
    let Identified {
        params: p,
        rows,
        cycle_s: dt,
        note,
    } = identify_params(log_path, law, max_n_d, ridge)?;
    if let Some(n) = note {
        eprintln!("note: {n}");
    }
    let mut f = std::fs::File::create(out).with_context(|| out.display().to_string())?;
    f.write_all(p.to_toml().as_bytes())
        .with_context(|| out.display().to_string())?;
    println!(
        "{} cycles at {:.3} ms: recommended n_d = {}{}",
        rows,
        dt * 1e3,
        p.n_d,
        if p.k_tau.is_empty() {
            ""
        } else {
            " (with force term)"
        }
    );
    println!(
        "{:>6} {:>16} {:>16}",
        "joint", "q_c−q_a rms rad", "residual rad"
    );
    for j in 0..DOF {
        println!(
            "{:>6} {:>16.3e} {:>16.3e}",
            format!("A{}", j + 1),
            p.fit.target_rms_rad[j],
            p.fit.residual_rad[j]
        );
    }
    println!("residual per horizon (n_d: rad):");
    for (n, r) in &p.fit.scan {
        print!(" {n}: {r:.2e}");
    }
    println!();
    let noise = p.feedforward()?.gains().noise_gain();
    println!(
        "n_d = {}: of the horizons within {}× of the best residual, the one whose gains amplify noise on the desired values least ({:.1}×, worst joint); its gains fitted with the loop model's response as instruments",
        p.n_d,
        outerloop::feedforward::HORIZON_TOLERANCE,
        noise.into_iter().fold(0.0, f64::max)
    );
    println!(
        "observer model: {} dead cycles + {:.1} ms lag (rms {:.2e} rad)",
        p.observer.dead_time_cycles, p.observer.time_constant_ms, p.observer.rms_error_rad
    );
    if let Some(s) = p.observer.spread {
        println!(
            "uncertainty: loop models of {}…{} dead cycles and {:.1}…{:.1} ms fit within 10 % of its error (`certify`/`drive` compare this with the law's plant margins)",
            s.dead_time_cycles[0],
            s.dead_time_cycles[1],
            s.time_constant_ms[0],
            s.time_constant_ms[1]
        );
    }
    println!("wrote {}", out.display());
    Ok(())
}
