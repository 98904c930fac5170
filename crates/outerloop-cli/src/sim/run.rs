//! `outerloop run` / `compare`: a scenario's laws in parallel, their logs streamed to files, the
//! summary table, the outputs and plots.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use outerloop::control::SensorSample;
use outerloop_sim::output::{CsvSink, write_summary};
use outerloop_sim::prelude::*;
use outerloop_sim::runner::{Discard, LogRow, RunSink, Summary};
use outerloop_sim::scenario::Scenario;
use rayon::prelude::*;

use super::{Loaded, load};
use crate::plot::{self, Series};

/// One law's run: its summary and the rows its plot needs.
pub struct LawRun {
    /// The law's summary.
    pub summary: Summary,
    /// Every row, or of longer runs the largest error of each `PLOT_POINTS`th of the run.
    pub plot: Vec<PlotRow>,
    /// Times of the saturated cycles (of longer runs, of the buckets with one), s.
    pub saturated: Vec<f64>,
    /// With [`Keep::Rows`]: every row of the log and every sample delivered, in order.
    pub rows: Option<Rows>,
    /// The file the law's path map was saved to (written into the output folder), if it has
    /// one.
    pub map: Option<std::path::PathBuf>,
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
pub(crate) struct PlotKeeper {
    every: u64,
    in_bucket: u64,
    best: Option<(f64, PlotRow)>,
    bucket_saturated: Option<f64>,
    rows: Vec<PlotRow>,
    saturated: Vec<f64>,
}

impl PlotKeeper {
    pub(crate) fn new(cycles: u64) -> Self {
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
    pub(crate) fn push(&mut self, row: PlotRow, saturated: bool) {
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
    pub(crate) fn flush(&mut self) {
        self.rows.extend(self.best.take().map(|b| b.1));
        self.saturated.extend(self.bucket_saturated.take());
        self.in_bucket = 0;
    }
    pub(crate) fn finish(mut self) -> (Vec<PlotRow>, Vec<f64>) {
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
pub(crate) struct Tee<'a>(&'a mut dyn RunSink, &'a mut dyn RunSink);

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
                    map: None,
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
            let (summary, map) = match rows.as_mut() {
                Some(r) => built
                    .sim
                    .run_keeping_map(law.as_mut(), &mut Tee(&mut csv, &mut Tee(&mut keeper, r))),
                None => built
                    .sim
                    .run_keeping_map(law.as_mut(), &mut Tee(&mut csv, &mut keeper)),
            };
            csv.finish()
                .with_context(|| format!("{} / {}", log.display(), samples.display()))?;
            let map = match map {
                Some(m) => Some(save_map(
                    l,
                    out,
                    &spec.display_name(),
                    &m,
                    summary.cycles as usize,
                )?),
                None => None,
            };
            let (plot, saturated) = keeper.finish();
            Ok(LawRun {
                summary,
                plot,
                saturated,
                rows,
                map,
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
    // The drive's warning, before the robot: limits that shape most cycles are a filter in
    // the loop, not a guard.
    let shaped: Vec<String> = summaries
        .iter()
        .filter_map(|s| {
            let share = s.limited_cycles? as f64 / s.cycles.max(1) as f64;
            (s.cycles >= 100 && share > 0.1).then(|| format!("{} {:.0} %", s.law, share * 100.0))
        })
        .collect();
    if !shaped.is_empty() {
        println!(
            "limits: the [limits] changed the commands in {} of the cycles: they act in normal operation and add lag the certificate does not model (`drive` with them warns the same); at short cycles allow more acceleration (a smaller accel_time_s) and a larger max_step_deg",
            shaped.join(", ")
        );
    }
}

/// `sc` with every file it names (contour CSV, feedforward and predictor files) made absolute
/// against the folder of `file`, so that a copy elsewhere names the same files.
pub(crate) fn with_absolute_paths(sc: &Scenario, file: &str) -> Scenario {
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
        for f in law.files_mut() {
            *f = abs(f);
        }
    }
    sc
}

/// Whether the Fig. 5 layout (radial position of cable and tool) fits a scenario: a camera on
/// a contour, without a switch to another sensor.
pub(crate) fn radial_layout_fits(sc: &Scenario) -> bool {
    sc.environment.kind == "contour"
        && sc.sensor.get(sc.task.sensor).map(|x| x.kind.as_str()) == Some("camera")
        && sc.task.switch.is_none()
}

/// The unit suffix of sensor `i`'s values: `n` for force sensors, `m` otherwise.
pub(crate) fn unit_of(s: &Scenario, i: usize) -> &'static str {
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

/// The file a run writes law `name`'s path map to: `map-<name>.toml` in `out` (characters
/// other than letters, digits, `+`, `-`, `.` and `_` written as `_`).
fn map_path(out: &Path, name: &str) -> std::path::PathBuf {
    let safe: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || "+-._".contains(c) {
                c
            } else {
                '_'
            }
        })
        .collect();
    out.join(format!("map-{safe}.toml"))
}

/// Writes the path map of law `name` after its nominal run, with its provenance, for a later
/// run's `map_file`; the file written.
fn save_map(
    l: &Loaded,
    out: &Path,
    name: &str,
    map: &outerloop::predict::MapState,
    cycles: usize,
) -> Result<std::path::PathBuf> {
    let s = &l.scenario;
    let provenance = outerloop_sim::artifact::Provenance {
        tool: format!("outerloop run {}", env!("CARGO_PKG_VERSION")),
        source: format!("{}, law {name}", l.file),
        source_kind: "simulation".into(),
        robot: Some(s.robot.clone()),
        cycle_ms: s.plant.cycle_ms,
        rows: cycles,
        residual: None,
        created_utc: outerloop_sim::artifact::utc_now(),
    };
    let f = outerloop_sim::map_file::MapFile::from_state(map, provenance);
    let path = map_path(out, name);
    std::fs::write(&path, f.to_toml()).with_context(|| path.display().to_string())?;
    Ok(path)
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
            "# The scenario of this run as resolved from {} (every default of a field that acts written out).\n{}",
            l.file,
            with_absolute_paths(&l.scenario, &l.file).to_toml()?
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
pub(crate) fn series_from(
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
    let maps: Vec<String> = runs
        .iter()
        .filter_map(|r| r.map.as_ref()?.file_name())
        .map(|f| f.to_string_lossy().into_owned())
        .collect();
    println!(
        "wrote {}/log.csv, samples.csv, summary.json{}{}",
        out.display(),
        if plots {
            ", errors.png, errors.svg"
        } else {
            ""
        },
        if maps.is_empty() {
            String::new()
        } else {
            format!(" and the path maps {} (a law's map_file)", maps.join(", "))
        }
    );
    Ok(())
}

/// A log row for plotting: time, actual flange position, true and desired sensor value.
pub(crate) type PlotRow = (f64, nalgebra::Vector3<f64>, f64, f64);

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
