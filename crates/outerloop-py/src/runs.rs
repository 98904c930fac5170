//! Scenarios, runs, sweeps, certificates, identification and fitting: the `outerloop` command's
//! functions (`outerloop_cli::sim`) with Python values in and out.

use std::path::{Path, PathBuf};

use numpy::IntoPyArray;
use numpy::ndarray::Array2;
use outerloop::control::Reading;
use outerloop_cli::cell::Loaded;
use outerloop_cli::sim::{self, Keep, LawRun};
use outerloop_spec::scenario::{PAPER_CABLE, Scenario};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;

use crate::{err, json_to_py, to_py, toml_to_py};

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(default_scenario_toml, m)?)?;
    m.add_function(wrap_pyfunction!(scenario_dict, m)?)?;
    m.add_function(wrap_pyfunction!(check_scenario, m)?)?;
    m.add_function(wrap_pyfunction!(run, m)?)?;
    m.add_function(wrap_pyfunction!(sweep, m)?)?;
    m.add_function(wrap_pyfunction!(certify, m)?)?;
    m.add_function(wrap_pyfunction!(identify, m)?)?;
    m.add_function(wrap_pyfunction!(fit_predictor, m)?)?;
    m.add_function(wrap_pyfunction!(plot_log, m)?)?;
    m.add_function(wrap_pyfunction!(excite, m)?)?;
    Ok(())
}

/// Where a scenario comes from: a file, a dict (as JSON text), or the built-in Fig. 5 cell.
pub(crate) enum Source {
    Builtin,
    File(PathBuf),
    Dict(String),
}

impl Source {
    pub(crate) fn new(path: Option<PathBuf>, json: Option<String>) -> PyResult<Self> {
        match (path, json) {
            (Some(_), Some(_)) => Err(err(anyhow::anyhow!(
                "scenario: give a path or a dict, not both"
            ))),
            (Some(p), None) => Ok(Source::File(p)),
            (None, Some(j)) => Ok(Source::Dict(j)),
            (None, None) => Ok(Source::Builtin),
        }
    }

    /// The name errors give the scenario.
    fn file(&self) -> String {
        match self {
            Source::Builtin => "<built-in fig5_cable.toml>".to_owned(),
            Source::File(p) => p.display().to_string(),
            Source::Dict(_) => "<scenario dict>".to_owned(),
        }
    }

    /// The scenario as a TOML document.
    fn document(&self) -> anyhow::Result<toml::Value> {
        let file = self.file();
        match self {
            Source::Builtin => Ok(toml::from_str(PAPER_CABLE)?),
            Source::File(p) => {
                let text =
                    outerloop_spec::input::read_text(p, outerloop_spec::input::Kind::Scenario)
                        .map_err(anyhow::Error::msg)?;
                toml::from_str(&text).map_err(|e| anyhow::anyhow!("{file}: {e}"))
            }
            Source::Dict(j) => {
                let v: serde_json::Value = serde_json::from_str(j)?;
                if let Some(at) = null_at(&v, "") {
                    anyhow::bail!("{file}: {at} = None: TOML has no null (leave the key out)");
                }
                toml::Value::try_from(&v)
                    .map_err(|e| anyhow::anyhow!("{file}: not a TOML document ({e})"))
            }
        }
    }

    /// The scenario with `edits` (dotted paths, `law.0.kp`) set, loaded as the command loads a
    /// file: a file without edits by `Scenario::load` itself, everything else by parsing the
    /// document's TOML text under the source's name (so relative paths resolve from a file's
    /// folder, or from the working directory for a dict).
    pub(crate) fn load(&self, edits: &[(String, toml::Value)]) -> anyhow::Result<Loaded> {
        let file = self.file();
        if edits.is_empty() {
            match self {
                Source::File(p) => return outerloop_cli::cell::load(Some(p)),
                Source::Builtin => return outerloop_cli::cell::load(None),
                Source::Dict(_) => {}
            }
        }
        let mut doc = self.document()?;
        for (path, v) in edits {
            sim::set_field(&mut doc, path, v.clone(), &format!("{file}: "))?;
        }
        let text = toml::to_string(&doc)?;
        let scenario = Scenario::parse(&text, &file).map_err(|mut e| {
            // A line of the TOML made from a dict means nothing to its author.
            if matches!(self, Source::Dict(_)) {
                e.field = strip_line(&e.field);
                e.reason = strip_line(&e.reason);
            }
            e
        })?;
        Ok(Loaded { scenario, file })
    }
}

/// The dotted path of the first null in a JSON value (`sensor.0.delay_ms`), if any.
fn null_at(v: &serde_json::Value, at: &str) -> Option<String> {
    let join = |k: &str| {
        if at.is_empty() {
            k.to_owned()
        } else {
            format!("{at}.{k}")
        }
    };
    match v {
        serde_json::Value::Null => Some(if at.is_empty() {
            "scenario".into()
        } else {
            at.to_owned()
        }),
        serde_json::Value::Object(m) => m.iter().find_map(|(k, x)| null_at(x, &join(k))),
        serde_json::Value::Array(a) => a
            .iter()
            .enumerate()
            .find_map(|(i, x)| null_at(x, &join(&i.to_string()))),
        _ => None,
    }
}

/// `text` without a leading `line N: `.
fn strip_line(text: &str) -> String {
    text.strip_prefix("line ")
        .and_then(|r| r.split_once(": "))
        .filter(|(n, _)| n.chars().all(|c| c.is_ascii_digit()))
        .map_or_else(|| text.to_owned(), |(_, rest)| rest.to_owned())
}

/// JSON text as a TOML value (a swept value).
fn toml_value(json: &str) -> anyhow::Result<toml::Value> {
    let v: serde_json::Value = serde_json::from_str(json)?;
    toml::Value::try_from(&v).map_err(|e| anyhow::anyhow!("{json}: has no TOML form ({e})"))
}

/// The built-in Fig. 5 scenario's TOML text (what `outerloop run` runs without a file).
#[pyfunction]
fn default_scenario_toml() -> &'static str {
    PAPER_CABLE
}

/// A scenario's TOML document (a file's, or the built-in) as a dict.
#[pyfunction]
#[pyo3(signature = (path = None))]
fn scenario_dict(py: Python<'_>, path: Option<PathBuf>) -> PyResult<Py<PyAny>> {
    let src = Source::new(path, None)?;
    let doc = src.document().map_err(err)?;
    to_py(py, &doc)
}

/// Loads and builds a scenario (every field validated, as `run` would), raising the error a
/// file would give; returns its laws' names.
#[pyfunction]
#[pyo3(signature = (path = None, json = None))]
fn check_scenario(
    py: Python<'_>,
    path: Option<PathBuf>,
    json: Option<String>,
) -> PyResult<Vec<String>> {
    let src = Source::new(path, json)?;
    py.detach(|| {
        use outerloop_sim::prelude::*;
        let l = src.load(&[])?;
        l.scenario.build(&l.file)?;
        Ok::<_, anyhow::Error>(l.scenario.law.iter().map(|x| x.display_name()).collect())
    })
    .map_err(err)
}

/// One law's run for Python: its summary (JSON text) and its log as columns.
struct Columns {
    summary: String,
    unit: String,
    run: LawRun,
}

/// A run's result as the Python dict: the summary, and every log column as a numpy array under
/// its `log.csv` name. A table of columns (one line each), so longer than a function should be.
fn columns_to_py(py: Python<'_>, c: Columns) -> PyResult<Py<PyAny>> {
    let d = PyDict::new(py);
    d.set_item("summary", json_to_py(py, &c.summary)?)?;
    let rows = c.run.rows.as_ref().map(|r| &r.log[..]).unwrap_or(&[]);
    let n = rows.len();
    let col = |f: &dyn Fn(&outerloop_sim::runner::LogRow) -> f64| -> Vec<f64> {
        rows.iter().map(f).collect()
    };
    let series = PyDict::new(py);
    series.set_item(
        "k",
        rows.iter()
            .map(|r| r.k as i64)
            .collect::<Vec<_>>()
            .into_pyarray(py),
    )?;
    series.set_item(
        "t_ns",
        rows.iter()
            .map(|r| r.t_ns)
            .collect::<Vec<_>>()
            .into_pyarray(py),
    )?;
    series.set_item("t_s", col(&|r| r.t_ns as f64 * 1e-9).into_pyarray(py))?;
    let wide = |w: usize, f: &dyn Fn(&outerloop_sim::runner::LogRow, usize) -> f64| {
        Array2::from_shape_fn((n, w), |(i, j)| f(&rows[i], j))
    };
    let q_command = wide(6, &|r, j| r.q_command[j]);
    let q_actual = wide(6, &|r, j| r.q_actual[j]);
    let x_desired = wide(3, &|r, j| r.x_desired[j]);
    let x_actual = wide(3, &|r, j| r.x_actual[j]);
    // The log's columns, as log.csv names them.
    for (prefix, a) in [("q_command", &q_command), ("q_actual", &q_actual)] {
        for j in 0..6 {
            series.set_item(
                format!("{prefix}_a{}_rad", j + 1),
                a.column(j).to_vec().into_pyarray(py),
            )?;
        }
    }
    for (prefix, a) in [("x_desired", &x_desired), ("x_actual", &x_actual)] {
        for (j, c) in ["x", "y", "z"].iter().enumerate() {
            series.set_item(
                format!("{prefix}_{c}_m"),
                a.column(j).to_vec().into_pyarray(py),
            )?;
        }
    }
    let u = &c.unit;
    series.set_item(
        format!("sensor_value_{u}"),
        col(&|r| r.sensor_value).into_pyarray(py),
    )?;
    series.set_item(
        format!("true_value_{u}"),
        col(&|r| r.true_value).into_pyarray(py),
    )?;
    series.set_item(
        format!("desired_value_{u}"),
        col(&|r| r.desired_value).into_pyarray(py),
    )?;
    series.set_item("error_m", col(&|r| r.error_m).into_pyarray(py))?;
    series.set_item("error_task", col(&|r| r.error_task).into_pyarray(py))?;
    series.set_item(
        "holding",
        rows.iter()
            .map(|r| r.holding)
            .collect::<Vec<_>>()
            .into_pyarray(py),
    )?;
    series.set_item(
        "saturated",
        rows.iter()
            .map(|r| r.saturated)
            .collect::<Vec<_>>()
            .into_pyarray(py),
    )?;
    // The same joint and pose columns side by side (n×6, n×3).
    series.set_item("q_command", q_command.into_pyarray(py))?;
    series.set_item("q_actual", q_actual.into_pyarray(py))?;
    series.set_item("x_desired", x_desired.into_pyarray(py))?;
    series.set_item("x_actual", x_actual.into_pyarray(py))?;
    d.set_item("series", series)?;
    // The samples the law was given (samples.csv): values n×6, a position's three then NaN.
    let samples = c.run.rows.as_ref().map(|r| &r.samples[..]).unwrap_or(&[]);
    let s = PyDict::new(py);
    s.set_item(
        "sensor",
        samples
            .iter()
            .map(|x| x.sensor as i64)
            .collect::<Vec<_>>()
            .into_pyarray(py),
    )?;
    s.set_item(
        "capture_ns",
        samples
            .iter()
            .map(|x| x.capture_ns)
            .collect::<Vec<_>>()
            .into_pyarray(py),
    )?;
    s.set_item(
        "arrival_ns",
        samples
            .iter()
            .map(|x| x.arrival_ns)
            .collect::<Vec<_>>()
            .into_pyarray(py),
    )?;
    let kind: Vec<&str> = samples
        .iter()
        .map(|x| match x.reading {
            Reading::Position { .. } => "position",
            Reading::Wrench(_) => "wrench",
            Reading::Lost => "lost",
        })
        .collect();
    s.set_item("kind", kind)?;
    let values = Array2::from_shape_fn((samples.len(), 6), |(i, j)| match samples[i].reading {
        Reading::Position { s, .. } if j < 3 => s[j],
        Reading::Wrench(w) => w[j],
        _ => f64::NAN,
    });
    s.set_item("values", values.into_pyarray(py))?;
    d.set_item("samples", s)?;
    Ok(d.into_any().unbind())
}

/// Runs the laws of one loaded scenario (all, or those in `only`), keeping every row; with
/// `out`, also the command's files (log.csv, samples.csv, summary.json, scenario.toml, plots).
fn run_loaded(
    l: &Loaded,
    only: Option<&[String]>,
    out: Option<&Path>,
    plots: bool,
) -> anyhow::Result<Vec<Columns>> {
    if let Some(o) = out {
        outerloop_cli::out_dir(o)?;
    }
    let runs = sim::run_laws(l, only, out, Keep::Rows)?;
    if let Some(o) = out {
        sim::write_outputs(l, o, &runs, plots)?;
    }
    let unit = sim::sensor_unit(&l.scenario);
    runs.into_iter()
        .map(|run| {
            Ok(Columns {
                summary: serde_json::to_string(&run.summary)?,
                unit: unit.clone(),
                run,
            })
        })
        .collect()
}

/// Runs a scenario's laws; a list of per-law dicts `{summary, series, samples}`.
#[pyfunction]
#[pyo3(signature = (path = None, json = None, laws = None, out = None, plots = true))]
fn run(
    py: Python<'_>,
    path: Option<PathBuf>,
    json: Option<String>,
    laws: Option<Vec<String>>,
    out: Option<PathBuf>,
    plots: bool,
) -> PyResult<Vec<Py<PyAny>>> {
    let src = Source::new(path, json)?;
    let cols = py
        .detach(|| {
            let l = src.load(&[])?;
            run_loaded(&l, laws.as_deref(), out.as_deref(), plots)
        })
        .map_err(err)?;
    cols.into_iter().map(|c| columns_to_py(py, c)).collect()
}

/// Runs one scenario per value of `field` (values as JSON texts) in parallel; per point the
/// list of per-law dicts as [`run`] gives them.
#[pyfunction]
#[pyo3(signature = (field, values, path = None, json = None, laws = None))]
fn sweep(
    py: Python<'_>,
    field: String,
    values: Vec<String>,
    path: Option<PathBuf>,
    json: Option<String>,
    laws: Option<Vec<String>>,
) -> PyResult<Vec<Vec<Py<PyAny>>>> {
    let src = Source::new(path, json)?;
    let points = py
        .detach(|| {
            // Every point is loaded (and so checked) before any runs.
            let loaded: Vec<Loaded> = values
                .iter()
                .map(|v| src.load(&[(field.clone(), toml_value(v)?)]))
                .collect::<anyhow::Result<_>>()?;
            loaded
                .par_iter()
                .map(|l| run_loaded(l, laws.as_deref(), None, false))
                .collect::<anyhow::Result<Vec<_>>>()
        })
        .map_err(err)?;
    points
        .into_iter()
        .map(|p| p.into_iter().map(|c| columns_to_py(py, c)).collect())
        .collect()
}

/// The certificates of a scenario's laws (or of a drive config's law, `path` only), as
/// `outerloop certify --json` prints them.
#[pyfunction]
#[pyo3(signature = (path = None, json = None))]
fn certify(py: Python<'_>, path: Option<PathBuf>, json: Option<String>) -> PyResult<Py<PyAny>> {
    let src = Source::new(path, json)?;
    let rows = py
        .detach(|| match &src {
            Source::File(p) => sim::certify_file_json(p),
            _ => sim::certify_scenario_json(&src.load(&[])?),
        })
        .map_err(err)?;
    to_py(py, &rows)
}

/// `outerloop identify`: the parameter file's contents as a dict (plus `rows`, `cycle_s` and
/// `note`); written to `out` as well when given.
#[pyfunction]
#[pyo3(signature = (log, law = None, max_n_d = 20, ridge = 1e-9, out = None))]
fn identify(
    py: Python<'_>,
    log: PathBuf,
    law: Option<String>,
    max_n_d: usize,
    ridge: f64,
    out: Option<PathBuf>,
) -> PyResult<Py<PyAny>> {
    let (text, rows, cycle_s, note) = py
        .detach(|| {
            let id = sim::identify_params(&log, law.as_deref(), max_n_d, ridge)?;
            let text = id.params.to_toml();
            if let Some(o) = &out {
                std::fs::write(o, &text).map_err(|e| anyhow::anyhow!("{}: {e}", o.display()))?;
            }
            Ok::<_, anyhow::Error>((text, id.rows, id.cycle_s, id.note))
        })
        .map_err(err)?;
    let d = toml_to_py(py, &text, "params")?;
    let b = d.bind(py);
    b.set_item("rows", rows)?;
    b.set_item("cycle_s", cycle_s)?;
    b.set_item("note", note)?;
    b.set_item("toml", text)?;
    Ok(d)
}

/// `outerloop fit-predictor`: the predictor file's contents as a dict (plus `observations`,
/// `cycles`, `latency_cycles` and `toml`); written to `out` as well when given.
#[pyfunction]
#[pyo3(signature = (run_dir, scenario = None, law = None, n_p = 10, n_d = 20, latency_cycles = None, ridge = 1e-6, out = None))]
#[allow(clippy::too_many_arguments)]
fn fit_predictor(
    py: Python<'_>,
    run_dir: PathBuf,
    scenario: Option<PathBuf>,
    law: Option<String>,
    n_p: usize,
    n_d: usize,
    latency_cycles: Option<usize>,
    ridge: f64,
    out: Option<PathBuf>,
) -> PyResult<Py<PyAny>> {
    let (f, text) = py
        .detach(|| {
            let f = sim::fit_predictor_file(
                &run_dir,
                scenario.as_deref(),
                law.as_deref(),
                n_p,
                n_d,
                latency_cycles,
                ridge,
            )?;
            let text = f.file.to_toml();
            if let Some(o) = &out {
                std::fs::write(o, &text).map_err(|e| anyhow::anyhow!("{}: {e}", o.display()))?;
            }
            Ok::<_, anyhow::Error>((f, text))
        })
        .map_err(err)?;
    let d = toml_to_py(py, &text, "predictor")?;
    let b = d.bind(py);
    b.set_item("observations", f.observations)?;
    b.set_item("cycles", f.cycles)?;
    b.set_item("latency_cycles", f.latency_cycles)?;
    b.set_item("notes", f.notes)?;
    b.set_item("toml", text)?;
    Ok(d)
}

/// `outerloop plot`: errors.png and errors.svg of a `log.csv` into `out`.
#[pyfunction]
#[pyo3(signature = (log, out, radial = false))]
fn plot_log(py: Python<'_>, log: PathBuf, out: PathBuf, radial: bool) -> PyResult<()> {
    py.detach(|| sim::plot_log(&log, &out, radial)).map_err(err)
}

/// `outerloop excite`: the identification motion on the scenario's simulated plant, written to
/// `out/log.csv`; returns that path.
#[pyfunction]
#[pyo3(signature = (out, path = None, json = None, duration_s = 60.0, torque_nm = 0.0))]
fn excite(
    py: Python<'_>,
    out: PathBuf,
    path: Option<PathBuf>,
    json: Option<String>,
    duration_s: f64,
    torque_nm: f64,
) -> PyResult<PathBuf> {
    let src = Source::new(path, json)?;
    py.detach(|| {
        let l = src.load(&[])?;
        Ok::<_, anyhow::Error>(sim::excitation_log(&l, &out, duration_s, torque_nm, false)?.0)
    })
    .map_err(err)
}
