//! `outerloop sweep`: a grid of scenario fields, each point a run.

use std::collections::BTreeMap;
use std::path::Path;

use super::Loaded;
use super::run::{Keep, run_laws};
use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use outerloop_sim::prelude::*;
use outerloop_sim::runner::Summary;
use outerloop_sim::scenario::Scenario;
use rayon::prelude::*;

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
type SweepPoint = (Point, Vec<Summary>);

/// The grid of `params` (`PATH=v1,v2,...` each) for `scenario`: its axes and every point of
/// their product, refused above [`MAX_SWEEP_POINTS`] before it is expanded.
fn grid(scenario: &Path, params: &[String]) -> Result<SweepGrid> {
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
    Ok((axes, points))
}

/// A sweep's axes (path and values) and its points.
type SweepGrid = (Vec<(String, Vec<String>)>, Vec<Point>);

/// One grid point: the path and value of each axis.
type Point = Vec<(String, String)>;

/// Every point's scenario (`base` with the point's values set), each checked and built before
/// any runs (a bad value leaves no partial sweep), and the whole refused above
/// [`MAX_SWEEP_CYCLES`].
fn point_scenarios(
    base: &toml::Value,
    file: &str,
    points: &[Point],
) -> Result<Vec<(Point, Scenario)>> {
    let mut prepared = Vec::with_capacity(points.len());
    for pt in points {
        let mut doc = base.clone();
        for (p, v) in pt {
            set_path(&mut doc, p, v)?;
        }
        let text = toml::to_string(&doc)?;
        let label: Vec<String> = pt.iter().map(|(p, v)| format!("{p}={v}")).collect();
        let name = format!("{file} [{}]", label.join(", "));
        let s = Scenario::parse(&text, &name)?;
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
    Ok(prepared)
}

/// `outerloop sweep`.
pub fn sweep(scenario: &Path, params: &[String], out: &Path) -> Result<()> {
    let text = outerloop_sim::input::read_text(scenario, outerloop_sim::input::Kind::Scenario)
        .map_err(anyhow::Error::msg)?;
    let base: toml::Value =
        toml::from_str(&text).with_context(|| format!("{}: not valid TOML", scenario.display()))?;
    let (axes, points) = grid(scenario, params)?;
    let file = scenario.display().to_string();
    let prepared = point_scenarios(&base, &file, &points)?;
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
    write_sweep(out, &axes, results)
}

/// The sweep's table on the console and in `out/sweep.csv`, and `out/sweep.json`.
fn write_sweep(
    out: &Path,
    axes: &[(String, Vec<String>)],
    results: Vec<Result<SweepPoint>>,
) -> Result<()> {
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
pub(crate) fn law_names(path: &Path) -> Vec<String> {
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
pub(crate) fn check_flag(flag: &str, field: &str, v: f64) -> Result<()> {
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
pub(crate) fn split_values(s: &str) -> Vec<String> {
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
