//! Simulation commands: run, compare, sweep, stability, excite, identify, plot.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use outerloop::control::SensorSample;
use outerloop::feedforward::LoopLog;
use outerloop::kinematics::{DOF, Joints};
use outerloop::predict::Extrapolate;
use outerloop::sensing::observations_from_log;
use outerloop::stability::{LoopLaw, PlantModel, analyse};
use outerloop_sim::inner::{IdentifySettings, InnerLoopParams, excitation_run};
use outerloop_sim::laws::{ExtrapolationFile, sensor_model};
use outerloop_sim::output::{CsvSink, read_samples, write_summary};
use outerloop_sim::prelude::*;
use outerloop_sim::runner::{Discard, LogRow, RunSink, Summary};
use outerloop_sim::scenario::Scenario;
use rayon::prelude::*;

use crate::plot::{self, Series};

pub use crate::cell::{Loaded, load};

/// The simulated cell of `scenario` as a law's world (`drive` with `simulated_artifacts`).
pub fn simulated_world(
    scenario: &Scenario,
    file: &str,
) -> Result<Box<dyn outerloop_spec::learn::World>, outerloop_spec::scenario::ScenarioError> {
    Ok(Box::new(outerloop_sim::prepare::SimulatedCell::build(
        scenario, file,
    )?))
}

/// One law's run: its summary and the rows its plot needs.
pub struct LawRun {
    /// The law's summary.
    pub summary: Summary,
    /// Every row, or of longer runs the largest error of each [`PLOT_POINTS`]th of the run.
    pub plot: Vec<PlotRow>,
    /// Times of the saturated cycles (of longer runs, of the buckets with one), s.
    pub saturated: Vec<f64>,
    /// With [`Keep::Rows`]: every row of the log and every sample delivered, in order.
    pub rows: Option<Rows>,
}

/// A run's log in memory: the rows of `log.csv` and the samples of `samples.csv`.
#[derive(Default)]
pub struct Rows {
    /// One row per cycle.
    pub log: Vec<LogRow>,
    /// The samples delivered to the law, in delivery order.
    pub samples: Vec<SensorSample>,
}

impl RunSink for Rows {
    fn row(&mut self, r: &LogRow) {
        self.log.push(*r);
    }
    fn samples(&mut self, s: &[SensorSample]) {
        self.samples.extend_from_slice(s);
    }
}

/// What a run keeps of each law beside its summary.
#[derive(Clone, Copy, PartialEq, Eq)]
pub enum Keep {
    /// The summary only (with no output folder), or the files and the plot rows.
    Files,
    /// Also every row and sample in memory ([`LawRun::rows`]).
    Rows,
}

/// Rows a law's plot keeps at most.
const PLOT_POINTS: u64 = 20_000;

/// Of each `every` consecutive rows, keeps the one with the largest |true − desired| (so
/// spikes survive the decimation), and whether any of them saturated.
struct PlotKeeper {
    every: u64,
    in_bucket: u64,
    best: Option<(f64, PlotRow)>,
    bucket_saturated: Option<f64>,
    rows: Vec<PlotRow>,
    saturated: Vec<f64>,
}

impl PlotKeeper {
    fn new(cycles: u64) -> Self {
        let every = cycles.div_ceil(PLOT_POINTS).max(1);
        PlotKeeper {
            every,
            in_bucket: 0,
            best: None,
            bucket_saturated: None,
            rows: Vec::with_capacity((cycles / every + 2) as usize),
            saturated: Vec::new(),
        }
    }
    fn push(&mut self, row: PlotRow, saturated: bool) {
        let e = (row.2 - row.3).abs();
        // NaN errors (no reading) rank lowest but are kept if nothing else is.
        if self.best.is_none_or(|(b, _)| e > b || b.is_nan()) {
            self.best = Some((e, row));
        }
        if saturated && self.bucket_saturated.is_none() {
            self.bucket_saturated = Some(row.0);
        }
        self.in_bucket += 1;
        if self.in_bucket == self.every {
            self.flush();
        }
    }
    fn flush(&mut self) {
        self.rows.extend(self.best.take().map(|b| b.1));
        self.saturated.extend(self.bucket_saturated.take());
        self.in_bucket = 0;
    }
    fn finish(mut self) -> (Vec<PlotRow>, Vec<f64>) {
        self.flush();
        (self.rows, self.saturated)
    }
}

impl RunSink for PlotKeeper {
    fn row(&mut self, r: &LogRow) {
        let row = (
            r.t_ns as f64 * 1e-9,
            r.x_actual,
            r.true_value,
            r.desired_value,
        );
        self.push(row, r.saturated);
    }
    fn samples(&mut self, _: &[SensorSample]) {}
}

/// Two sinks fed the same run.
struct Tee<'a>(&'a mut dyn RunSink, &'a mut dyn RunSink);

impl RunSink for Tee<'_> {
    fn row(&mut self, r: &LogRow) {
        self.0.row(r);
        self.1.row(r);
    }
    fn samples(&mut self, s: &[SensorSample]) {
        self.0.samples(s);
        self.1.samples(s);
    }
}

/// The part files of law `i`'s log and samples while the laws run.
fn parts(out: &Path, i: usize) -> [PathBuf; 2] {
    [
        out.join(format!(".log.{i}.part")),
        out.join(format!(".samples.{i}.part")),
    ]
}

/// Runs the scenario's laws (all, or those named in `only`). With `out`, each law streams its
/// rows and samples to files while it runs, merged in law order into `out/log.csv` and
/// `out/samples.csv` at the end (memory does not grow with the log); without, only the
/// summaries are kept. With [`Keep::Rows`], every row and sample is also kept in memory.
pub fn run_laws(
    l: &Loaded,
    only: Option<&[String]>,
    out: Option<&Path>,
    keep: Keep,
) -> Result<Vec<LawRun>> {
    let s = &l.scenario;
    let built = s.build(&l.file)?;
    if s.law.is_empty() {
        bail!("{}: the scenario lists no [[law]]", l.file);
    }
    // (A cell for `drive` or the peer may be shorter than its start-up; a run must not be.)
    if s.metrics.startup_s >= s.duration_s {
        bail!(
            "{}: metrics.startup_s = {}: must be shorter than duration_s = {}: no cycle would be measured",
            l.file,
            s.metrics.startup_s,
            s.duration_s
        );
    }
    if let Some(names) = only {
        for n in names {
            if !s.law.iter().any(|x| &x.display_name() == n) {
                let have: Vec<String> = s.law.iter().map(|x| x.display_name()).collect();
                bail!(
                    "{}: no law named \"{n}\" (the scenario has: {})",
                    l.file,
                    have.join(", ")
                );
            }
        }
    }
    let specs: Vec<(usize, _)> = s
        .law
        .iter()
        .enumerate()
        .filter(|(_, x)| only.is_none_or(|n| n.contains(&x.display_name())))
        .collect();
    outerloop_sim::limits::check_work(s, specs.len(), &l.file)?;
    // A progress bar for runs of more than ≈ 2 s: every law runs twice (nominal and probe).
    let mut built = built;
    let expected = built.sim.cycles() * specs.len() as u64 * 2;
    crate::progress::with_bar(expected, expected > PROGRESS_CYCLES, "cycles", |counter| {
        built.sim.progress = Some(counter.clone());
        run_specs(l, &built, &specs, out, keep)
    })
}

/// [`run_laws`] once checked: runs `specs` on `built`.
fn run_specs(
    l: &Loaded,
    built: &outerloop_sim::scenario::Built,
    specs: &[(usize, &outerloop_sim::laws::LawSpec)],
    out: Option<&Path>,
    keep: Keep,
) -> Result<Vec<LawRun>> {
    let s = &l.scenario;
    let cycles = built.sim.cycles();
    let runs: Result<Vec<LawRun>> = specs
        .par_iter()
        .map(|(i, spec)| {
            let mut law = spec.build(
                s,
                &built.sim,
                built.reference,
                &l.file,
                &format!("law[{i}]"),
            )?;
            let mut rows = (keep == Keep::Rows).then(Rows::default);
            let Some(out) = out else {
                let summary = match rows.as_mut() {
                    Some(r) => built.sim.run_into(law.as_mut(), r),
                    None => built.sim.run_into(law.as_mut(), &mut Discard),
                };
                return Ok(LawRun {
                    summary,
                    plot: Vec::new(),
                    saturated: Vec::new(),
                    rows,
                });
            };
            let [log, samples] = parts(out, *i);
            let create = |p: &Path| -> Result<std::io::BufWriter<std::fs::File>> {
                Ok(std::io::BufWriter::new(
                    std::fs::File::create(p).with_context(|| p.display().to_string())?,
                ))
            };
            let mut csv = CsvSink::new(&spec.display_name(), create(&log)?, create(&samples)?);
            let mut keeper = PlotKeeper::new(cycles);
            let summary = match rows.as_mut() {
                Some(r) => built
                    .sim
                    .run_into(law.as_mut(), &mut Tee(&mut csv, &mut Tee(&mut keeper, r))),
                None => built
                    .sim
                    .run_into(law.as_mut(), &mut Tee(&mut csv, &mut keeper)),
            };
            csv.finish()
                .with_context(|| format!("{} / {}", log.display(), samples.display()))?;
            let (plot, saturated) = keeper.finish();
            Ok(LawRun {
                summary,
                plot,
                saturated,
                rows,
            })
        })
        .collect();
    if let Some(out) = out {
        let merged = runs.is_ok().then(|| merge_parts(l, out, specs));
        for (i, _) in specs {
            for p in parts(out, *i) {
                let _ = std::fs::remove_file(p);
            }
        }
        if let Some(m) = merged {
            m?;
        }
    }
    runs
}

/// Writes `out/log.csv` and `out/samples.csv` from the laws' part files, in law order.
fn merge_parts(
    l: &Loaded,
    out: &Path,
    specs: &[(usize, &outerloop_sim::laws::LawSpec)],
) -> Result<()> {
    let headers = [
        outerloop_sim::output::header(&sensor_unit(&l.scenario)).join(","),
        outerloop_sim::output::SAMPLE_HEADER.join(","),
    ];
    for (k, (name, header)) in ["log.csv", "samples.csv"].iter().zip(headers).enumerate() {
        let path = out.join(name);
        let ctx = || path.display().to_string();
        let mut w = std::io::BufWriter::new(std::fs::File::create(&path).with_context(ctx)?);
        writeln!(w, "{header}").with_context(ctx)?;
        for (i, _) in specs {
            let part = &parts(out, *i)[k];
            let mut r = std::fs::File::open(part).with_context(|| part.display().to_string())?;
            std::io::copy(&mut r, &mut w).with_context(ctx)?;
        }
        w.flush().with_context(ctx)?;
    }
    Ok(())
}

/// Excitation cycles above which `excite` shows a progress bar (≈ 2 s with the log written).
const EXCITE_PROGRESS_CYCLES: u64 = 90_000;

/// Log rows above which `identify` shows a progress bar (≈ 2 s for 20 horizons).
const IDENTIFY_PROGRESS_ROWS: usize = 40_000;

/// Cycles (laws × runs) above which `run` shows a progress bar (≈ 2 s).
const PROGRESS_CYCLES: u64 = 400_000;

/// Fraction of saturated cycles in the last quarter above which a stable run is flagged.
const SATURATED_NOTE: f64 = 0.1;

/// Prints the summary table: errors in the task sensor's unit (mm for cameras, N for force
/// sensors), "—" where a run ended before the start-up was over, columns as wide as the longest
/// law name.
pub fn print_table(summaries: &[Summary]) {
    let unit = summaries.first().map_or("m", |s| s.task_unit.as_str());
    let (scale, shown) = match unit {
        "N" => (1.0, "N"),
        "m" => (1e3, "mm"),
        _ => (1e3, "mm*"),
    };
    let w = summaries
        .iter()
        .map(|s| s.law.chars().count())
        .fold(16, usize::max);
    let plain = |v: f64| {
        if v.is_finite() {
            format!("{v:.3}")
        } else {
            "—".to_owned()
        }
    };
    let value = |v: f64| plain(v * scale);
    println!(
        "{:<w$} {:>10} {:>10} {:>12} {:>11} {:>10} {:>12} {:>12}  fault",
        "law",
        format!("rms {shown}"),
        format!("max {shown}"),
        format!("final rms {shown}"),
        "verdict",
        "saturated",
        "acc_d m/s²",
        "acc_a m/s²"
    );
    for s in summaries {
        let (rms, max, fin) = if unit == "m" || unit == "N" {
            (s.rms_error_task, s.max_error_task, s.final_rms_error_task)
        } else {
            (s.rms_error_m, s.max_error_m, s.final_rms_error_m)
        };
        // No cycle after the start-up: no maximum either.
        let max = if rms.is_finite() { max } else { f64::NAN };
        println!(
            "{:<w$} {:>10} {:>10} {:>12} {:>11} {:>10} {:>12} {:>12}  {}",
            s.law,
            value(rms),
            value(max),
            value(fin),
            if s.verdict == outerloop_sim::runner::Verdict::Stable
                && s.final_saturated_fraction > SATURATED_NOTE
            {
                "stable/sat"
            } else {
                s.verdict.as_str()
            },
            s.saturated_cycles,
            plain(s.peak_accel_desired_m_s2),
            plain(s.peak_accel_actual_m_s2),
            s.fault.as_deref().unwrap_or("")
        );
    }
    if unit == "m|N" {
        println!(
            "mm*: the task switches between a camera and a force sensor; errors are compliance × force error (m) for the force sensor"
        );
    }
    if summaries.iter().any(|s| {
        s.verdict == outerloop_sim::runner::Verdict::Stable
            && s.final_saturated_fraction > SATURATED_NOTE
    }) {
        println!(
            "stable/sat: the loop is stable (it forgets a disturbance and does not need the joint limits to stay bounded), but the plant saturated in over {:.0} % of the last quarter's cycles: the law asks for more than the robot can do",
            SATURATED_NOTE * 100.0
        );
    }
}

/// `sc` with every file it names (contour CSV, feedforward and predictor files) made absolute
/// against the folder of `file`, so that a copy elsewhere names the same files.
fn with_absolute_paths(sc: &Scenario, file: &str) -> Scenario {
    let base = Path::new(file).parent().unwrap_or(Path::new("."));
    let abs = |p: &str| -> String {
        let p = Path::new(p);
        let joined = if p.is_absolute() {
            p.to_path_buf()
        } else {
            base.join(p)
        };
        std::fs::canonicalize(&joined)
            .unwrap_or(joined)
            .display()
            .to_string()
    };
    let mut sc = sc.clone();
    if let Some(c) = sc.environment.csv.as_mut() {
        *c = abs(c);
    }
    if let Some(u) = sc.robot_urdf.as_mut() {
        u.file = abs(&u.file);
    }
    for law in &mut sc.law {
        if let outerloop_sim::laws::FeedforwardSpec::File(f) = &mut law.feedforward {
            *f = abs(f);
        }
        if let Some(f) = law.predictor_file.as_mut() {
            *f = abs(f);
        }
    }
    sc
}

/// Whether the Fig. 5 layout (radial position of cable and tool) fits a scenario: a camera on
/// a contour, without a switch to another sensor.
fn radial_layout_fits(sc: &Scenario) -> bool {
    sc.environment.kind == "contour"
        && sc.sensor.get(sc.task.sensor).map(|x| x.kind.as_str()) == Some("camera")
        && sc.task.switch.is_none()
}

/// The unit suffix of sensor `i`'s values: `n` for force sensors, `m` otherwise.
fn unit_of(s: &Scenario, i: usize) -> &'static str {
    match s.sensor.get(i).map(|x| x.kind.as_str()) {
        Some("force") => "n",
        _ => "m",
    }
}

/// The unit suffix of the task sensor's columns: `m`, `n`, or e.g. `m_then_n` when the task
/// switches between sensor kinds.
pub fn sensor_unit(s: &Scenario) -> String {
    let first = unit_of(s, s.task.sensor);
    match s.task.switch.as_ref().map(|w| unit_of(s, w.to_sensor)) {
        Some(then) if then != first => format!("{first}_then_{then}"),
        _ => first.to_owned(),
    }
}

/// Writes log.csv, summary.json and the plots into `out`.
/// Writes summary.json, the resolved scenario and the plots of `runs` (whose logs
/// [`run_laws`] wrote).
pub fn write_outputs(l: &Loaded, out: &Path, runs: &[LawRun], plots: bool) -> Result<()> {
    crate::out_dir(out)?;
    let summaries: Vec<Summary> = runs.iter().map(|r| r.summary.clone()).collect();
    write_summary(&out.join("summary.json"), &summaries)
        .with_context(|| out.join("summary.json").display().to_string())?;
    // The scenario as run (defaults filled in), for `plot` and `fit-predictor` and for the
    // record.
    let resolved = out.join("scenario.toml");
    std::fs::write(
        &resolved,
        format!(
            "# The scenario of this run as resolved from {} (every default written out).\n{}",
            l.file,
            toml::to_string(&with_absolute_paths(&l.scenario, &l.file))?
        ),
    )
    .with_context(|| resolved.display().to_string())?;
    if plots {
        let sc = &l.scenario;
        let radial = radial_layout_fits(sc);
        // Display scale per instant: mm for cameras, N for force sensors.
        let factor = |i: usize| if unit_of(sc, i) == "n" { 1.0 } else { 1e3 };
        let switch = sc
            .task
            .switch
            .as_ref()
            .map(|w| (w.at_s, factor(w.to_sensor)));
        let first = factor(sc.task.sensor);
        let scale = move |t: f64| match switch {
            Some((at, f)) if t >= at => f,
            _ => first,
        };
        let layout = if radial {
            plot::Layout::radial()
        } else {
            plot::Layout::sensed(match sensor_unit(sc).as_str() {
                "m" => "mm",
                "n" => "N",
                "m_then_n" => "mm, then N",
                _ => "N, then mm",
            })
        };
        let cycle_s = sc.plant.cycle_ms * 1e-3;
        let series: Vec<Series> = runs
            .iter()
            .map(|r| {
                let s = &r.summary;
                // A run that is not stable says so in the legend (and where it ended).
                let label = match (s.verdict, &s.fault) {
                    (outerloop_sim::runner::Verdict::Stable, _) => s.law.clone(),
                    (v, Some(_)) => format!(
                        "{} ({}, ended at t = {:.2} s)",
                        s.law,
                        v.as_str(),
                        s.cycles.saturating_sub(1) as f64 * cycle_s
                    ),
                    (v, None) => format!("{} ({})", s.law, v.as_str()),
                };
                series_from(&label, r.plot.iter().copied(), &r.saturated, radial, &scale)
            })
            .collect();
        plot::write(
            out,
            "errors",
            &sc.name,
            &layout,
            &series,
            sc.metrics.startup_s,
        )?;
    }
    Ok(())
}

/// Plot series from logged rows. Radial (the cable scenarios, the tool's x axis pointing
/// radially inwards): the tool's radius, the cable's at `r_tool + s_true`, and the error, in mm.
/// Otherwise the true and the desired sensor value and their difference, times `scale(t)`.
fn series_from(
    law: &str,
    rows: impl Iterator<Item = PlotRow>,
    saturated: &[f64],
    radial: bool,
    scale: &dyn Fn(f64) -> f64,
) -> Series {
    Series {
        law: law.to_owned(),
        saturated: saturated.to_vec(),
        points: rows
            .map(|(t, x, s, d)| {
                if radial {
                    let r = x.x.hypot(x.y);
                    (t, r * 1e3, (r + s) * 1e3, (s - d) * 1e3)
                } else {
                    let k = scale(t);
                    (t, s * k, d * k, (s - d) * k)
                }
            })
            .collect(),
    }
}

/// `outerloop run` / `compare`.
pub fn run(
    scenario: Option<&Path>,
    out: &Path,
    only: Option<&[String]>,
    plots: bool,
) -> Result<()> {
    let l = load(scenario)?;
    crate::out_dir(out)?;
    let t = std::time::Instant::now();
    let runs = run_laws(&l, only, Some(out), Keep::Files)?;
    let summaries: Vec<Summary> = runs.iter().map(|r| r.summary.clone()).collect();
    println!(
        "{} ({} s simulated, {:.1} s wall)",
        l.scenario.name,
        l.scenario.duration_s,
        t.elapsed().as_secs_f64()
    );
    print_table(&summaries);
    write_outputs(&l, out, &runs, plots)?;
    println!(
        "wrote {}/log.csv, samples.csv, summary.json{}",
        out.display(),
        if plots {
            ", errors.png, errors.svg"
        } else {
            ""
        }
    );
    Ok(())
}

/// Sets `path` (dotted; array indices as numbers, e.g. `law.0.kp` or `sensor.0.delay_ms`) in a
/// TOML document to `value` (parsed as TOML: a number, boolean, array or quoted string;
/// anything else is taken as a string).
fn set_path(doc: &mut toml::Value, path: &str, value: &str) -> Result<()> {
    let v: toml::Value = toml::from_str::<toml::Table>(&format!("v = {value}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(value.to_owned()));
    set_field(doc, path, v, "--param ")
}

/// Sets `path` (dotted; array indices as numbers, e.g. `law.0.kp`) in a TOML document to `v`;
/// errors name the path after `prefix` (the flag that gave it, or nothing).
pub fn set_field(doc: &mut toml::Value, path: &str, v: toml::Value, prefix: &str) -> Result<()> {
    let mut cur = doc;
    let parts: Vec<&str> = path.split('.').collect();
    for (i, p) in parts.iter().enumerate() {
        let last = i + 1 == parts.len();
        cur = match cur {
            toml::Value::Table(t) => {
                if last {
                    t.insert((*p).to_owned(), v);
                    return Ok(());
                }
                t.entry((*p).to_owned())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            }
            toml::Value::Array(a) => {
                let idx: usize = p
                    .parse()
                    .with_context(|| format!("{prefix}{path}: \"{p}\" must be an array index"))?;
                let n = a.len();
                let slot = a.get_mut(idx).with_context(|| {
                    format!("{prefix}{path}: index {idx} out of range (length {n})")
                })?;
                if last {
                    *slot = v;
                    return Ok(());
                }
                slot
            }
            _ => bail!("{prefix}{path}: \"{p}\" is not inside a table or array"),
        };
    }
    bail!("{}: empty path", prefix.trim_end())
}

/// One grid point's parameter values and the summaries of its laws.
type SweepPoint = (Vec<(String, String)>, Vec<Summary>);

/// A log row for plotting: time, actual flange position, true and desired sensor value.
type PlotRow = (f64, nalgebra::Vector3<f64>, f64, f64);

/// `outerloop sweep`.
pub fn sweep(scenario: &Path, params: &[String], out: &Path) -> Result<()> {
    let text = outerloop_sim::input::read_text(scenario, outerloop_sim::input::Kind::Scenario)
        .map_err(anyhow::Error::msg)?;
    let base: toml::Value =
        toml::from_str(&text).with_context(|| format!("{}: not valid TOML", scenario.display()))?;
    let mut axes: Vec<(String, Vec<String>)> = Vec::new();
    for p in params {
        let (path, values) = p
            .split_once('=')
            .with_context(|| format!("--param {p}: expected PATH=v1,v2,..."))?;
        let vals = split_values(values);
        if vals.is_empty() {
            bail!("--param {p}: no values");
        }
        axes.push((path.to_owned(), vals));
    }
    // The grid is counted before it is expanded or any point is built: building is work too.
    let n_points = axes
        .iter()
        .fold(1usize, |n, (_, v)| n.saturating_mul(v.len()));
    if n_points > MAX_SWEEP_POINTS {
        let sizes: Vec<String> = axes
            .iter()
            .map(|(p, v)| format!("{p}: {}", v.len()))
            .collect();
        bail!(
            "{}: the sweep's grid has {n_points} points ({}), above the bound of {MAX_SWEEP_POINTS} points: fewer values per --param",
            scenario.display(),
            sizes.join(" × ")
        );
    }
    // Cartesian product of the axes.
    let mut points: Vec<Vec<(String, String)>> = vec![Vec::new()];
    for (path, vals) in &axes {
        points = points
            .into_iter()
            .flat_map(|pt| {
                vals.iter().map(move |v| {
                    let mut q = pt.clone();
                    q.push((path.clone(), v.clone()));
                    q
                })
            })
            .collect();
    }
    let file = scenario.display().to_string();
    let mut prepared = Vec::with_capacity(points.len());
    for pt in &points {
        let mut doc = base.clone();
        for (p, v) in pt {
            set_path(&mut doc, p, v)?;
        }
        let text = toml::to_string(&doc)?;
        let label: Vec<String> = pt.iter().map(|(p, v)| format!("{p}={v}")).collect();
        let name = format!("{file} [{}]", label.join(", "));
        let s = Scenario::parse(&text, &name)?;
        // Every point is checked before any runs: a bad value leaves no partial sweep.
        s.build(&name)?;
        outerloop_sim::limits::check_work(&s, s.law.len(), &name)?;
        prepared.push((pt.clone(), s));
    }
    let total: f64 = prepared
        .iter()
        .map(|(_, s)| outerloop_sim::limits::cycles(s) * s.law.len() as f64)
        .sum();
    if total > MAX_SWEEP_CYCLES {
        bail!(
            "{file}: the sweep would simulate {total:.2e} cycles ({} points), above the bound of {MAX_SWEEP_CYCLES:.0e} (about 5 minutes on 2 cores): fewer values per --param, fewer laws, or a shorter duration_s",
            prepared.len()
        );
    }
    let bar = ProgressBar::new(prepared.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} points, {elapsed} elapsed, eta {eta}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let results: Vec<Result<SweepPoint>> = prepared
        .into_par_iter()
        .map(|(pt, s)| {
            let l = Loaded {
                file: file.clone(),
                scenario: s,
            };
            let r = run_laws(&l, None, None, Keep::Files)
                .map(|runs| (pt, runs.into_iter().map(|r| r.summary).collect()));
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    crate::out_dir(out)?;
    let csv_path = out.join("sweep.csv");
    let mut w =
        csv::Writer::from_path(&csv_path).with_context(|| csv_path.display().to_string())?;
    let mut head: Vec<String> = axes.iter().map(|a| a.0.clone()).collect();
    head.extend(
        [
            "law",
            "rms_error_m",
            "max_error_m",
            "final_rms_error_m",
            "stable",
            "verdict",
            "saturated_cycles",
            "fault",
        ]
        .map(str::to_owned),
    );
    w.write_record(&head)?;
    let mut json = Vec::new();
    println!("{}", head.join("\t"));
    for r in results {
        let (pt, sums) = r?;
        for s in sums {
            let mut rec: Vec<String> = pt.iter().map(|(_, v)| v.clone()).collect();
            rec.extend([
                s.law.clone(),
                format!("{:.9}", s.rms_error_m),
                format!("{:.9}", s.max_error_m),
                format!("{:.9}", s.final_rms_error_m),
                s.stable.to_string(),
                s.verdict.as_str().to_owned(),
                s.saturated_cycles.to_string(),
                s.fault.clone().unwrap_or_default(),
            ]);
            println!("{}", rec.join("\t"));
            w.write_record(&rec)?;
            let params: BTreeMap<String, String> = pt.iter().cloned().collect();
            json.push(serde_json::json!({ "params": params, "summary": s }));
        }
    }
    w.flush()?;
    std::fs::write(
        out.join("sweep.json"),
        serde_json::to_string_pretty(&json)? + "\n",
    )?;
    println!("wrote {}/sweep.csv, sweep.json", out.display());
    Ok(())
}

/// The distinct values of a CSV log's `law` column, in order (empty without one).
fn law_names(path: &Path) -> Vec<String> {
    if outerloop_sim::input::check(path, outerloop_sim::input::Kind::Table).is_err() {
        return Vec::new();
    }
    let Ok(mut r) = csv::ReaderBuilder::new()
        .comment(Some(b'#'))
        .from_path(path)
    else {
        return Vec::new();
    };
    let Some(c) = r
        .headers()
        .ok()
        .and_then(|h| h.iter().position(|x| x == "law"))
    else {
        return Vec::new();
    };
    let mut names: Vec<String> = Vec::new();
    for rec in r.records().map_while(Result::ok) {
        if let Some(v) = rec.get(c)
            && names.last().is_none_or(|n| n != v)
            && !names.iter().any(|n| n == v)
        {
            names.push(v.to_owned());
        }
    }
    names
}

/// Refuses the value of `flag` outside the range of the scenario field it stands for.
fn check_flag(flag: &str, field: &str, v: f64) -> Result<()> {
    outerloop_sim::limits::check_value(field, v).map_err(|why| anyhow::anyhow!("{flag} {v}: {why}"))
}

/// Most cycles a sweep may simulate, summed over points and laws.
pub const MAX_SWEEP_CYCLES: f64 = 5e7;

/// Most points of a sweep's grid. Each point is a whole run with its own preparation (a
/// probe run for the verdict, fitting and identification runs where its laws ask for them),
/// which the cycle count of its laws does not see: 90,000 points of one-second runs were
/// within [`MAX_SWEEP_CYCLES`] and ran on for minutes.
pub const MAX_SWEEP_POINTS: usize = 2_000;

/// Splits `v1,v2,...` at top-level commas (arrays like `[0.3,0.3,0.3]` stay whole).
fn split_values(s: &str) -> Vec<String> {
    let (mut out, mut depth, mut cur) = (Vec::new(), 0i32, String::new());
    for c in s.chars() {
        match c {
            '[' => depth += 1,
            ']' => depth -= 1,
            ',' if depth == 0 => {
                out.push(std::mem::take(&mut cur).trim().to_owned());
                continue;
            }
            _ => {}
        }
        cur.push(c);
    }
    if !cur.trim().is_empty() {
        out.push(cur.trim().to_owned());
    }
    out
}

/// Settings of `outerloop stability`.
#[derive(clap::Args)]
pub struct StabilityArgs {
    /// `desired` (eq. 6/13 with the measured pose), `commanded` (eq. 16) or `pd` (eq. 1).
    #[arg(long, default_value = "desired")]
    pub law: String,
    /// PD gain K_p.
    #[arg(allow_hyphen_values = true, long, default_value_t = 0.3)]
    pub kp: f64,
    /// PD gain K_d.
    #[arg(allow_hyphen_values = true, long, default_value_t = 0.2)]
    pub kd: f64,
    /// Eq. 16: k_Δ, cycles.
    #[arg(allow_hyphen_values = true, long, default_value_t = 7)]
    pub k_delta: usize,
    /// Sensor gain error κ (true gain × estimate).
    #[arg(allow_hyphen_values = true, long, default_value_t = 1.0)]
    pub kappa: f64,
    /// Timing error of the assumed sensing instant, ms (assumed − true).
    #[arg(allow_hyphen_values = true, long, default_value_t = 0.0)]
    pub offset_ms: f64,
    /// Sensing delays, ms (multiples of the cycle), comma-separated.
    #[arg(
        allow_hyphen_values = true,
        long = "delay-ms",
        value_delimiter = ',',
        default_value = "0,12,24,36,48,60,120,240"
    )]
    pub delays_ms: Vec<f64>,
    /// Control cycle, ms.
    #[arg(allow_hyphen_values = true, long, default_value_t = 12.0)]
    pub cycle_ms: f64,
    /// Dead time of the position loop, cycles.
    #[arg(allow_hyphen_values = true, long, default_value_t = 1)]
    pub dead_time_cycles: usize,
    /// First lag (filter), ms.
    #[arg(allow_hyphen_values = true, long, default_value_t = 24.0)]
    pub filter_ms: f64,
    /// Second lag (position loop), ms.
    #[arg(allow_hyphen_values = true, long, default_value_t = 44.0)]
    pub loop_ms: f64,
    /// JSON output.
    #[arg(long)]
    pub json: bool,
}

/// `outerloop stability`.
pub fn stability(a: &StabilityArgs) -> Result<()> {
    let plant = PlantModel {
        cycle_s: a.cycle_ms * 1e-3,
        dead_time_cycles: a.dead_time_cycles,
        filter_time_constant_s: a.filter_ms * 1e-3,
        loop_time_constant_s: a.loop_ms * 1e-3,
        substeps: 1,
    };
    if !(a.cycle_ms.is_finite() && a.cycle_ms > 0.0) {
        bail!("--cycle-ms {}: must be positive", a.cycle_ms);
    }
    // The ranges of the scenario fields these flags stand for (docs/scenarios.md).
    let delays = a
        .delays_ms
        .iter()
        .map(|&d| ("--delay-ms", "sensor.delay_ms", d));
    for (flag, field, v) in [
        ("--kp", "law.kp", a.kp),
        ("--kd", "law.kd", a.kd),
        ("--kappa", "law.kappa", a.kappa),
        ("--offset-ms", "law.time_offset_ms", a.offset_ms),
        ("--cycle-ms", "plant.cycle_ms", a.cycle_ms),
        ("--k-delta", "law.k_delta", a.k_delta as f64),
        (
            "--dead-time-cycles",
            "plant.dead_time_cycles",
            a.dead_time_cycles as f64,
        ),
        ("--filter-ms", "plant.filter_time_constant_ms", a.filter_ms),
        ("--loop-ms", "plant.loop_time_constant_ms", a.loop_ms),
    ]
    .into_iter()
    .chain(delays)
    {
        check_flag(flag, field, v)?;
    }
    let law = match a.law.as_str() {
        "desired" => LoopLaw::DesiredMeasured,
        "commanded" => LoopLaw::DesiredCommanded { k_delta: a.k_delta },
        "pd" => LoopLaw::Pd { kp: a.kp, kd: a.kd },
        other => bail!("--law {other}: use desired, commanded or pd"),
    };
    let mut rows = Vec::new();
    for &d in &a.delays_ms {
        let cycles = d / a.cycle_ms;
        if !(cycles >= 0.0 && (cycles - cycles.round()).abs() < 1e-9) {
            bail!(
                "--delay-ms {d}: must be a non-negative multiple of the {} ms cycle",
                a.cycle_ms
            );
        }
        let r = analyse(
            &plant,
            law,
            cycles.round() as usize,
            a.kappa,
            a.offset_ms / a.cycle_ms,
        )
        .map_err(|_| {
            anyhow::anyhow!(
                "--offset-ms {} with --delay-ms {d}: the assumed sensing instant would lie {} ms after the current cycle; an offset must not exceed the delay",
                a.offset_ms,
                a.offset_ms - d
            )
        })?;
        rows.push((d, r));
    }
    if a.json {
        let v: Vec<_> = rows
            .iter()
            .map(|(d, r)| {
                serde_json::json!({"delay_ms": d, "spectral_radius": r.spectral_radius, "stable": r.stable, "order": r.order})
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!(
        "law {} κ = {} Δt = {} ms on plant: {} ms cycle, {} dead cycles, lags {} + {} ms",
        a.law, a.kappa, a.offset_ms, a.cycle_ms, a.dead_time_cycles, a.filter_ms, a.loop_ms
    );
    println!(
        "{:>10} {:>16} {:>8}",
        "delay ms", "spectral radius", "stable"
    );
    for (d, r) in rows {
        println!(
            "{:>10} {:>16.6} {:>8}",
            d,
            r.spectral_radius,
            if r.stable { "yes" } else { "NO" }
        );
    }
    Ok(())
}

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
struct LogOrigin {
    /// `robot` (a drive log), `simulation` (an `outerloop run` or `excite` log) or `log`.
    kind: &'static str,
    /// The robot model, if the log names it.
    robot: Option<String>,
}

/// Reads the head of a log: a drive log starts with `# outerloop drive: robot NAME, …` and has
/// an `ipoc` column; the simulator's logs have a `law` column.
fn log_origin(path: &Path) -> LogOrigin {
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
struct JointLog {
    t_s: Vec<f64>,
    q_command: Vec<Joints>,
    q_actual: Vec<Joints>,
    tau: Option<Vec<Joints>>,
}

/// The joint columns of the cycle log at `path` (of law `law`, or the first), at most
/// `max_rows` rows of it (refused beyond, naming the bound).
fn read_joint_log(path: &Path, law: Option<&str>, max_rows: usize) -> Result<JointLog> {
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

/// `outerloop plot`: the plots of a `log.csv` written by `run`.
/// `radial`: the Fig. 5 layout (a camera on a contour); otherwise the task sensor's value.
pub fn plot_log(log_path: &Path, out: &Path, radial: bool) -> Result<()> {
    let name = log_path.display().to_string();
    outerloop_sim::input::check(log_path, outerloop_sim::input::Kind::Table)
        .map_err(anyhow::Error::msg)?;
    let mut r = csv::Reader::from_path(log_path).with_context(|| name.clone())?;
    let head = r.headers().with_context(|| name.clone())?.clone();
    let col = |c: &str| {
        head.iter()
            .position(|h| h == c)
            .with_context(|| format!("{name}: missing column \"{c}\""))
    };
    let (cl, ct, cx, cy) = (
        col("law")?,
        col("t_s")?,
        col("x_actual_x_m")?,
        col("x_actual_y_m")?,
    );
    let cs = head
        .iter()
        .position(|h| h.starts_with("true_value_"))
        .with_context(|| format!("{name}: missing column \"true_value_m\""))?;
    let unit = head[cs].trim_start_matches("true_value_").to_owned();
    // Logs written before the column existed have a constant zero desired value.
    let cd = head.iter().position(|h| h.starts_with("desired_value_"));
    let csat = head.iter().position(|h| h == "saturated");
    let mut by_law: Vec<(String, Vec<(PlotRow, bool)>)> = Vec::new();
    for (i, rec) in r.records().enumerate() {
        if i == outerloop_spec::input::MAX_LOG_ROWS {
            bail!(outerloop_spec::input::too_many_rows(
                &name,
                outerloop_spec::input::MAX_LOG_ROWS,
                ""
            ));
        }
        let rec = rec.with_context(|| format!("{name}: row {}", i + 2))?;
        let f = |c: usize| {
            rec.get(c)
                .and_then(|s| s.parse::<f64>().ok())
                .unwrap_or(f64::NAN)
        };
        let law = rec.get(cl).unwrap_or("").to_owned();
        if by_law.last().is_none_or(|l| l.0 != law) {
            by_law.push((law, Vec::new()));
        }
        if let Some(last) = by_law.last_mut() {
            let row = (
                f(ct),
                nalgebra::Vector3::new(f(cx), f(cy), 0.0),
                f(cs),
                cd.map_or(0.0, f),
            );
            last.1
                .push((row, csat.is_some_and(|c| rec.get(c) == Some("1"))));
        }
    }
    if by_law.is_empty() {
        bail!("{name}: no rows");
    }
    // The run's scenario beside the log (written by `run`), if there.
    let resolved = log_path.with_file_name("scenario.toml");
    let scenario = resolved
        .exists()
        .then(|| Scenario::load(&resolved))
        .transpose()?;
    if radial {
        let fits = match &scenario {
            Some(sc) => radial_layout_fits(sc),
            None => unit == "m",
        };
        if !fits {
            bail!(
                "{name}: --radial draws a camera on a contour (the Fig. 5 layout); this log's task sensor is {} — plot it without --radial",
                scenario.as_ref().map_or_else(
                    || format!("in \"{unit}\""),
                    |sc| format!(
                        "a {} on a \"{}\" environment{}",
                        sc.sensor
                            .get(sc.task.sensor)
                            .map_or("?", |x| x.kind.as_str()),
                        sc.environment.kind,
                        if sc.task.switch.is_some() {
                            " with a switch"
                        } else {
                            ""
                        }
                    )
                )
            );
        }
    }
    let (title, from_s) = scenario.as_ref().map_or((name.clone(), 0.0), |sc| {
        (
            format!("{} ({name})", sc.name),
            sc.metrics.startup_s.min(sc.duration_s),
        )
    });
    let (layout, k) = match (radial, unit.as_str()) {
        (true, _) => (plot::Layout::radial(), 1.0),
        (false, "m") => (plot::Layout::sensed("mm"), 1e3),
        (false, "n") => (plot::Layout::sensed("N"), 1.0),
        // The switch instant is not in the log: SI values throughout.
        (false, u) => (plot::Layout::sensed(&u.replace("_then_", ", then ")), 1.0),
    };
    let series: Vec<Series> = by_law
        .into_iter()
        .map(|(law, rows)| {
            let mut keeper = PlotKeeper::new(rows.len() as u64);
            for (row, saturated) in rows {
                keeper.push(row, saturated);
            }
            let (rows, saturated) = keeper.finish();
            series_from(&law, rows.into_iter(), &saturated, radial, &|_| k)
        })
        .collect();
    crate::out_dir(out)?;
    plot::write(out, "errors", &title, &layout, &series, from_s)?;
    println!("wrote {}/errors.png, errors.svg", out.display());
    Ok(())
}

/// Default output folder for a scenario.
pub fn default_out(scenario: Option<&Path>) -> PathBuf {
    let stem = scenario
        .and_then(|p| p.file_stem())
        .map_or("fig5_cable".to_owned(), |s| {
            s.to_string_lossy().into_owned()
        });
    PathBuf::from("out").join(stem)
}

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
                .filter(|x| {
                    x.kind == outerloop_sim::laws::LawKind::Desired
                        && x.predictor == outerloop_sim::laws::PredictorKind::Hold
                })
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
    let latency_cycles = outerloop_sim::laws::LawSpec {
        latency_cycles,
        ..Default::default()
    }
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

/// One law's certificate as `certify --json` prints it (SI units; `null` where not known).
#[derive(serde::Serialize)]
pub struct CertificateJson {
    /// The law's name.
    pub law: String,
    /// Spectral radius of the linear loop (below 1: stable), for a fixed linear law.
    pub spectral_radius: Option<f64>,
    /// Whether the law is certified stable on the plant.
    pub stable: bool,
    /// Smallest calibration gain κ̂ (eq. 13) the certificate keeps stable.
    pub kappa_min: Option<f64>,
    /// Largest κ̂ the certificate keeps stable (finite values only).
    pub kappa_max: Option<f64>,
    /// Extra sensor delay the loop stays stable under, ms.
    pub delay_margin_ms: Option<f64>,
    /// Why there is no certificate, or what it assumes.
    pub note: Option<String>,
    /// The plant dead times (cycles) the law stays stable on, `[min, max]`.
    pub dead_time_cycles: Option<(usize, usize)>,
    /// The factors on the plant's lags the law stays stable under, `[min, max]`.
    pub lag_factor: Option<(f64, f64)>,
    /// A switching predictor's small-gain loop gain (`stable` when below 1).
    pub switched_loop_gain: Option<f64>,
    /// The candidate with that gain.
    pub switched_worst_candidate: Option<String>,
}

/// A law's certificate and its plant margins.
pub type Certified = (
    outerloop_spec::certify::LawCertificate,
    Option<outerloop_spec::certify::PlantMargins>,
);

impl CertificateJson {
    /// The row of one certified law.
    pub fn of((c, m): &Certified) -> Self {
        CertificateJson {
            dead_time_cycles: m.map(|m| m.dead_time_cycles),
            lag_factor: m.map(|m| m.lag_factor),
            law: c.law.clone(),
            spectral_radius: c.certificate.map(|k| k.spectral_radius),
            stable: c.certified(),
            kappa_min: c
                .certificate
                .and_then(|k| k.kappa_min)
                .or(c.switched.as_ref().and_then(|k| k.kappa_min)),
            kappa_max: c
                .certificate
                .and_then(|k| k.kappa_max)
                .or(c.switched.as_ref().and_then(|k| k.kappa_max))
                .filter(|v| v.is_finite()),
            switched_loop_gain: c.switched.as_ref().map(|k| k.loop_gain),
            switched_worst_candidate: c.switched.as_ref().map(|k| k.worst_candidate.clone()),
            delay_margin_ms: c
                .certificate
                .and_then(|k| k.delay_margin_ms)
                .or(c.switched.as_ref().and_then(|k| k.delay_margin_ms)),
            note: c.note.clone(),
        }
    }
}

/// Whether the file at `file` is a drive config rather than a scenario: it names its cell
/// (`scenario = "…"`) and one law by name (`law = "…"`), or has `[rsi]`. A drive config without
/// `[rsi]` is still one, and its error says what is missing (parsed as a scenario it would say
/// "expected a sequence").
fn is_drive_config(text: &str) -> bool {
    toml::from_str::<toml::Table>(text)
        .map(|t| {
            t.contains_key("rsi")
                || t.get("law").is_some_and(toml::Value::is_str)
                || t.get("scenario").is_some_and(toml::Value::is_str)
        })
        .unwrap_or(false)
}

/// Every law of a scenario certified on its simulated plant, with its plant margins.
pub fn certify_scenario(l: &Loaded) -> Result<Vec<Certified>> {
    let built = l.scenario.build(&l.file)?;
    if l.scenario.law.is_empty() {
        bail!("{}: the scenario lists no [[law]]", l.file);
    }
    let plant = outerloop_sim::certify::plant_model(&built.sim.plant);
    let cell = built.sim.cell();
    let mut certs = Vec::new();
    for (i, spec) in l.scenario.law.iter().enumerate() {
        let prepared = spec.prepare_on(&l.scenario, &built.sim, &l.file, &format!("law[{i}]"))?;
        let cert = outerloop_sim::certify::certify_law(spec, &prepared, &cell, plant);
        certs.push((
            cert,
            outerloop_sim::certify::plant_margins(spec, &prepared, &cell, plant),
        ));
    }
    Ok(certs)
}

/// The certificates of a file (a scenario's laws, or a drive config's one law on the loop model
/// it drives with) and the plant they are for.
pub fn certify_file(file: &Path) -> Result<(Vec<Certified>, String)> {
    let text = outerloop_sim::input::read_text(file, outerloop_sim::input::Kind::Scenario)
        .map_err(anyhow::Error::msg)?;
    if is_drive_config(&text) {
        let setup = crate::drive::DriveSetup::load(file, simulated_world)?;
        let (c, plant) = setup.certificate(file)?;
        let m = setup.margins(file)?;
        Ok((vec![(c, m)], plant))
    } else {
        let certs = certify_scenario(&load(Some(file))?)?;
        Ok((certs, "the scenario's simulated plant".to_owned()))
    }
}

/// `outerloop certify FILE`.
pub fn certify(file: &Path, json: bool, candidates: bool) -> Result<()> {
    let (certs, plant) = certify_file(file)?;
    if candidates && !json {
        let text = outerloop_sim::input::read_text(file, outerloop_sim::input::Kind::Scenario)
            .map_err(anyhow::Error::msg)?;
        if !is_drive_config(&text) {
            print_candidates(&load(Some(file))?)?;
        }
    }
    if json {
        let rows: Vec<CertificateJson> = certs.iter().map(CertificateJson::of).collect();
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        println!("{}: linear loop on {plant}", file.display());
        let w = certs
            .iter()
            .map(|(c, _)| c.law.chars().count())
            .max()
            .unwrap_or(4)
            .max(4);
        for (c, m) in &certs {
            println!("  {:<w$}  {}", c.law, c.describe());
            if let Some(m) = m {
                println!("  {:<w$}  plant margins: {}", "", m.describe());
            }
        }
    }
    Ok(())
}

/// `certify --candidates`: each switching law's candidates certified alone.
fn print_candidates(l: &Loaded) -> Result<()> {
    let built = l.scenario.build(&l.file)?;
    let plant = outerloop_sim::certify::plant_model(&built.sim.plant);
    let cell = built.sim.cell();
    for (i, spec) in l.scenario.law.iter().enumerate() {
        let prepared = spec.prepare_on(&l.scenario, &built.sim, &l.file, &format!("law[{i}]"))?;
        if let Ok(v) = outerloop_spec::certify::candidate_verdicts(spec, &prepared, &cell, plant) {
            println!("{}: each candidate alone", spec.display_name());
            for (name, r) in v {
                match r {
                    Ok(k) => println!(
                        "  {name:<12} loop gain {:.3}: {}",
                        k.loop_gain,
                        if k.stable { "stable" } else { "NOT CERTIFIED" }
                    ),
                    Err(why) => println!("  {name:<12} {why}"),
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plot_decimation_keeps_every_spike_and_saturation() {
        let n = 1_000_000u64;
        let mut keeper = PlotKeeper::new(n);
        for k in 0..n {
            let t = k as f64 * 0.012;
            // A 5 mm spike at one cycle, saturation at another, noise-free otherwise.
            let v = if k == 777_777 {
                0.005
            } else {
                1e-4 * (t * 0.3).sin()
            };
            keeper.push((t, nalgebra::Vector3::zeros(), v, 0.0), k == 123_456);
        }
        let (rows, saturated) = keeper.finish();
        assert!(rows.len() as u64 <= PLOT_POINTS + 1, "{}", rows.len());
        assert!(
            rows.iter()
                .any(|r| r.2 == 0.005 && r.0 == 777_777.0 * 0.012)
        );
        assert_eq!(saturated.len(), 1);
        assert!((saturated[0] - 123_450.0 * 0.012).abs() < 60.0 * 0.012);
        // Short runs keep every row.
        let mut keeper = PlotKeeper::new(100);
        for k in 0..100 {
            keeper.push((k as f64, nalgebra::Vector3::zeros(), 0.0, 0.0), false);
        }
        assert_eq!(keeper.finish().0.len(), 100);
    }
}
