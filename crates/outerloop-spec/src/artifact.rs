//! Where a learned artifact came from: every file the prepare steps write (the inner loop's
//! parameters, eq. 19's coefficients) carries its provenance, and the tools that load one say
//! what it was fitted on.

use serde::{Deserialize, Serialize};

/// The provenance of a learned file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// The tool and version that made it, e.g. `outerloop identify 0.1.0`.
    pub tool: String,
    /// What it was fitted on: a log's path as given, or the simulated cell.
    pub source: String,
    /// `robot` (a drive log: the robot over RSI), `simulation` or `log` (a file of unknown
    /// origin).
    pub source_kind: String,
    /// The robot model, if the tool knew it.
    pub robot: Option<String>,
    /// Interface cycle, ms.
    pub cycle_ms: f64,
    /// Rows (cycles or observations) the fit used.
    pub rows: usize,
    /// RMS fit residual, in the artifact's unit (rad for the inner loop, m for eq. 19), if
    /// computed.
    pub residual: Option<f64>,
    /// When, UTC (ISO 8601, seconds).
    pub created_utc: String,
}

impl Provenance {
    /// One line for the console: tool, source, when.
    pub fn describe(&self) -> String {
        format!(
            "{} on {} ({}, {} rows, {} ms cycle{}) at {}",
            self.tool,
            self.source,
            self.source_kind,
            self.rows,
            self.cycle_ms,
            self.residual
                .map_or(String::new(), |r| format!(", residual {r:.3e}")),
            self.created_utc
        )
    }
}

/// Reads the artifact file `path` as TOML into `T` and checks it with `validate`; every error
/// names the file (and, for a parse error, the line).
pub fn load<T: serde::de::DeserializeOwned>(
    path: &std::path::Path,
    validate: impl Fn(&T) -> Result<(), String>,
) -> Result<T, String> {
    let text = crate::input::read_text(path, crate::input::Kind::Artifact)?;
    let f: T = toml::from_str(&text).map_err(|e| {
        crate::scenario::toml_error(&text, &path.display().to_string(), &e).to_string()
    })?;
    validate(&f).map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(f)
}

/// The current time, UTC, as `YYYY-MM-DDTHH:MM:SSZ`.
pub fn utc_now() -> String {
    let s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64);
    utc_iso(s)
}

/// `secs` since 1970 as `YYYY-MM-DDTHH:MM:SSZ` (proleptic Gregorian calendar).
pub fn utc_iso(secs: i64) -> String {
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso_dates_of_known_instants() {
        assert_eq!(utc_iso(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc_iso(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(utc_iso(1_797_338_720), "2026-12-15T12:45:20Z");
        assert_eq!(utc_iso(-1), "1969-12-31T23:59:59Z");
    }
}
