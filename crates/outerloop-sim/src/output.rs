//! Machine-readable results: `log.csv` (one row per control cycle and law, a header naming each
//! column with its unit) and `summary.json` (one object per law).

use std::io::Write;
use std::path::Path;

use outerloop::control::SensorSample;

use crate::runner::{LogRow, RunSink, Summary};

/// Column names of `log.csv`; `sensor_unit` is `m` for cameras and `n` for force sensors
/// (`m_then_n` and the like for a task that switches between them).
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
    h.push(format!("desired_value_{sensor_unit}"));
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
            row_record(law, r, &mut rec);
            out.write_record(&rec)?;
        }
    }
    out.flush()?;
    Ok(())
}

/// One row as a `log.csv` record of law `law`, into `rec`.
pub fn row_record(law: &str, r: &LogRow, rec: &mut Vec<String>) {
    rec.clear();
    rec.push(law.to_owned());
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
    for v in [r.sensor_value, r.true_value, r.desired_value, r.error_m] {
        rec.push(if v.is_nan() {
            String::new()
        } else {
            format!("{v:.9}")
        });
    }
    rec.push((r.holding as u8).to_string());
    rec.push((r.saturated as u8).to_string());
}

/// A [`RunSink`] that writes one law's rows and samples as CSV records (without headers) while
/// the run goes, so a long run's log never sits in memory. The first write error is kept and
/// stops further writing ([`CsvSink::finish`] returns it).
pub struct CsvSink<W: Write> {
    law: String,
    log: csv::Writer<W>,
    samples: csv::Writer<W>,
    rec: Vec<String>,
    error: Option<csv::Error>,
}

impl<W: Write> CsvSink<W> {
    /// Records of law `law` into `log` (log.csv's columns) and `samples` (samples.csv's).
    pub fn new(law: &str, log: W, samples: W) -> Self {
        let writer = |w| csv::WriterBuilder::new().has_headers(false).from_writer(w);
        CsvSink {
            law: law.to_owned(),
            log: writer(log),
            samples: writer(samples),
            rec: Vec::with_capacity(40),
            error: None,
        }
    }

    /// Flushes both streams; the first error of the run, if any.
    pub fn finish(mut self) -> Result<(), csv::Error> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        self.log.flush()?;
        self.samples.flush()?;
        Ok(())
    }
}

impl<W: Write> RunSink for CsvSink<W> {
    fn row(&mut self, row: &LogRow) {
        if self.error.is_some() {
            return;
        }
        row_record(&self.law, row, &mut self.rec);
        if let Err(e) = self.log.write_record(&self.rec) {
            self.error = Some(e);
        }
    }
    fn samples(&mut self, samples: &[SensorSample]) {
        for s in samples {
            if self.error.is_some() {
                return;
            }
            if let Err(e) = self.samples.write_record(sample_record(&self.law, s)) {
                self.error = Some(e);
            }
        }
    }
}

/// Writes `summary.json` (a JSON array with one object per law).
pub fn write_summary(path: &Path, summaries: &[Summary]) -> std::io::Result<()> {
    let text = serde_json::to_string_pretty(summaries).map_err(std::io::Error::other)?;
    std::fs::write(path, text + "\n")
}

pub use outerloop_spec::samples::{SAMPLE_HEADER, read_samples, sample_record, write_samples};
