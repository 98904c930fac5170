//! Machine-readable results: `log.csv` (one row per control cycle and law, a header naming each
//! column with its unit) and `summary.json` (one object per law).

use std::io::Write;
use std::path::Path;

use crate::runner::{LogRow, Summary};

/// Column names of `log.csv`; `sensor_unit` is `m` for cameras and `n` for force sensors.
pub fn header(sensor_unit: &str) -> Vec<String> {
    let mut h = vec!["law".to_owned(), "k".to_owned(), "t_s".to_owned()];
    for prefix in ["q_command", "q_actual"] {
        for j in 1..=6 {
            h.push(format!("{prefix}_a{j}_rad"));
        }
    }
    for prefix in ["x_desired", "x_actual"] {
        for c in ["x", "y", "z"] {
            h.push(format!("{prefix}_{c}_m"));
        }
    }
    h.push(format!("sensor_value_{sensor_unit}"));
    h.push(format!("true_value_{sensor_unit}"));
    h.extend(["error_m", "holding", "saturated"].map(str::to_owned));
    h
}

/// Writes the rows of several laws to one CSV stream.
pub fn write_log<W: Write>(
    w: W,
    sensor_unit: &str,
    runs: &[(&str, &[LogRow])],
) -> Result<(), csv::Error> {
    let mut out = csv::Writer::from_writer(w);
    out.write_record(header(sensor_unit))?;
    let mut rec: Vec<String> = Vec::with_capacity(40);
    for (law, rows) in runs {
        for r in rows.iter() {
            rec.clear();
            rec.push((*law).to_owned());
            rec.push(r.k.to_string());
            rec.push(format!("{:.6}", r.t_ns as f64 * 1e-9));
            rec.extend(
                r.q_command
                    .iter()
                    .chain(&r.q_actual)
                    .map(|v| format!("{v:.9}")),
            );
            rec.extend(
                r.x_desired
                    .iter()
                    .chain(r.x_actual.iter())
                    .map(|v| format!("{v:.9}")),
            );
            for v in [r.sensor_value, r.true_value, r.error_m] {
                rec.push(if v.is_nan() {
                    String::new()
                } else {
                    format!("{v:.9}")
                });
            }
            rec.push((r.holding as u8).to_string());
            rec.push((r.saturated as u8).to_string());
            out.write_record(&rec)?;
        }
    }
    out.flush()?;
    Ok(())
}

/// Writes `summary.json` (a JSON array with one object per law).
pub fn write_summary(path: &Path, summaries: &[Summary]) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(summaries).map_err(std::io::Error::other)?;
    std::fs::write(path, text + "\n")
}
