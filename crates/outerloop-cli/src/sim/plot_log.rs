//! `outerloop plot`: the plots of a `log.csv`.

use std::path::Path;

use anyhow::{Context, Result, bail};
use outerloop_sim::scenario::Scenario;

use super::run::{PlotKeeper, PlotRow, radial_layout_fits, series_from};
use crate::plot::{self, Series};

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
