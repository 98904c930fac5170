//! The sensor-sample log `samples.csv` (written by runs in the simulator and on robots, read
//! by `outerloop fit-predictor`).

use std::io::Write;
use std::path::Path;

use nalgebra::Vector3;
use outerloop::control::{LookAhead, Reading, SensorSample};
use outerloop::geometry::Vec6;

/// Column names of `samples.csv`: every sensor sample delivered to a law, with integer
/// nanosecond stamps. `kind` is `position` (v1..v3 = s in m), `wrench` (v1..v6 = f N, τ N·m) or
/// `lost`.
pub const SAMPLE_HEADER: [&str; 11] = [
    "law",
    "sensor",
    "capture_ns",
    "arrival_ns",
    "kind",
    "v1",
    "v2",
    "v3",
    "v4",
    "v5",
    "v6",
];

/// Writes the samples of several laws to one CSV stream (look-ahead rows are not kept).
pub fn write_samples<W: Write>(w: W, runs: &[(&str, &[SensorSample])]) -> Result<(), csv::Error> {
    let mut out = csv::Writer::from_writer(w);
    out.write_record(SAMPLE_HEADER)?;
    for (law, samples) in runs {
        for s in samples.iter() {
            out.write_record(sample_record(law, s))?;
        }
    }
    out.flush()?;
    Ok(())
}

/// One sample as a `samples.csv` record of law `law`.
pub fn sample_record(law: &str, s: &SensorSample) -> Vec<String> {
    let (kind, v): (&str, [f64; 6]) = match &s.reading {
        Reading::Position { s, .. } => ("position", [s.x, s.y, s.z, 0.0, 0.0, 0.0]),
        Reading::Wrench(w) => ("wrench", std::array::from_fn(|i| w[i])),
        Reading::Lost => ("lost", [0.0; 6]),
    };
    let mut rec = vec![
        law.to_owned(),
        s.sensor.to_string(),
        s.capture_ns.to_string(),
        s.arrival_ns.to_string(),
        kind.to_owned(),
    ];
    rec.extend(v.iter().map(|x| format!("{x:.9}")));
    rec
}

/// Reads `samples.csv` rows of law `law` (or the first law in the file). Errors name the row.
pub fn read_samples(path: &Path, law: Option<&str>) -> Result<Vec<SensorSample>, String> {
    let name = path.display().to_string();
    crate::input::check(path, crate::input::Kind::Table)?;
    let mut r = csv::Reader::from_path(path).map_err(|e| format!("{name}: {e}"))?;
    let head = r.headers().map_err(|e| format!("{name}: {e}"))?.clone();
    if head.iter().ne(SAMPLE_HEADER.iter().copied()) {
        return Err(format!(
            "{name}: header must be {}",
            SAMPLE_HEADER.join(",")
        ));
    }
    let mut out = Vec::new();
    let mut first: Option<String> = None;
    for (i, rec) in r.records().enumerate() {
        let row = i + 2;
        if out.len() == crate::input::MAX_SAMPLE_ROWS {
            return Err(crate::input::too_many_rows(
                &name,
                crate::input::MAX_SAMPLE_ROWS,
                &law.map(|l| format!(" of law \"{l}\"")).unwrap_or_default(),
            ));
        }
        let rec = rec.map_err(|e| format!("{name}: row {row}: {e}"))?;
        let this = &rec[0];
        match (law, &first) {
            (Some(want), _) if this != want => continue,
            (None, Some(f)) if this != f => continue,
            (None, None) => first = Some(this.to_owned()),
            _ => {}
        }
        let int = |c: usize| -> Result<i64, String> {
            rec[c].parse().map_err(|_| {
                format!(
                    "{name}: row {row}, column {}: \"{}\" is not an integer",
                    SAMPLE_HEADER[c], &rec[c]
                )
            })
        };
        let num = |c: usize| -> Result<f64, String> {
            rec[c]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    format!(
                        "{name}: row {row}, column {}: \"{}\" is not a finite number",
                        SAMPLE_HEADER[c], &rec[c]
                    )
                })
        };
        let reading = match &rec[4] {
            "position" => Reading::Position {
                s: Vector3::new(num(5)?, num(6)?, num(7)?),
                lookahead: LookAhead::NONE,
            },
            "wrench" => Reading::Wrench(Vec6::new(
                num(5)?,
                num(6)?,
                num(7)?,
                num(8)?,
                num(9)?,
                num(10)?,
            )),
            "lost" => Reading::Lost,
            other => {
                return Err(format!(
                    "{name}: row {row}, column kind: \"{other}\" (use position, wrench or lost)"
                ));
            }
        };
        out.push(SensorSample {
            sensor: int(1)? as usize,
            capture_ns: int(2)?,
            arrival_ns: int(3)?,
            reading,
        });
    }
    Ok(out)
}
