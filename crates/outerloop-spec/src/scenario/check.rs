//! Checking a scenario's fields: errors that name the file, the field and the value.

use std::fmt;

use super::*;

/// Validation helpers whose errors name the scenario file, the field and the value.
pub struct Check<'a> {
    file: &'a str,
}

impl<'a> Check<'a> {
    /// Checks for `file`.
    pub fn new(file: &'a str) -> Self {
        Check { file }
    }

    /// An error at `field` with `value`.
    pub fn err(&self, field: &str, value: impl fmt::Display, reason: &str) -> ScenarioError {
        ScenarioError {
            file: self.file.to_owned(),
            field: field.to_owned(),
            value: value.to_string(),
            reason: reason.to_owned(),
        }
    }

    /// A positive finite number.
    pub fn positive(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, v, "must be a positive finite number"))
        }
    }

    /// A finite number ≥ 0.
    pub fn non_negative(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(self.err(field, v, "must be a finite number ≥ 0"))
        }
    }

    /// Every value finite.
    pub fn finite(&self, field: &str, v: &[f64]) -> Result<(), ScenarioError> {
        match v.iter().find(|x| !x.is_finite()) {
            Some(x) => Err(self.err(field, x, "must be finite")),
            None => Ok(()),
        }
    }

    /// A probability in [0, 1].
    pub fn probability(&self, field: &str, v: f64) -> Result<f64, ScenarioError> {
        if (0.0..=1.0).contains(&v) {
            Ok(v)
        } else {
            Err(self.err(field, v, "must be a probability in [0, 1]"))
        }
    }

    pub(crate) fn components(
        &self,
        field: &str,
        names: &[String],
        allowed: &[&str],
    ) -> Result<[bool; 6], ScenarioError> {
        let mut out = [false; 6];
        if names.is_empty() {
            return Err(self.err(field, "[]", "name at least one component"));
        }
        for n in names {
            match allowed.iter().position(|a| a == n) {
                Some(i) => out[i] = true,
                None => {
                    return Err(self.err(
                        field,
                        format!("\"{n}\""),
                        &format!("unknown component (use {})", allowed.join(", ")),
                    ));
                }
            }
        }
        Ok(out)
    }
}

/// A TOML parse error of `text` (from `file`) as an error naming the line, the key and its value.
pub fn toml_error(text: &str, file: &str, e: &toml::de::Error) -> ScenarioError {
    // A field error raised inside serde (a law's field): field, value and reason.
    let mark = crate::laws::flat::MARK;
    if let Some(rest) = e.message().strip_prefix(mark)
        && let [field, value, reason] = rest.splitn(3, mark).collect::<Vec<_>>()[..]
    {
        return ScenarioError {
            file: file.to_owned(),
            field: line_of(text, field)
                .map_or_else(|| field.to_owned(), |l| format!("line {l}: {field}")),
            value: value.to_owned(),
            reason: reason.to_owned(),
        };
    }
    let line = e
        .span()
        .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
    let (field, value) = line
        .and_then(|l| key_at_line(text, l).map(|(k, v)| (format!("line {l}: {k}"), v)))
        .unwrap_or_else(|| {
            (
                line.map_or_else(|| "scenario".to_owned(), |l| format!("line {l}")),
                String::new(),
            )
        });
    ScenarioError {
        file: file.to_owned(),
        field,
        value,
        reason: e.message().replace('\n', " "),
    }
}

/// The line (1-based) on which `path` (`law[1].period_s`, `environment.step_m`) is written,
/// when it is written as a `key = value` line.
pub(crate) fn line_of(text: &str, path: &str) -> Option<usize> {
    (1..=text.lines().count()).find(|&l| key_at_line(text, l).is_some_and(|(k, _)| k == path))
}

/// The field (`law[4].n_d`) and value written on line `line` (1-based) of a TOML text, when
/// that line is a `key = value` line: the key after the enclosing `[table]` or the n-th
/// `[[array]]` header.
fn key_at_line(text: &str, line: usize) -> Option<(String, String)> {
    let lines: Vec<&str> = text.lines().collect();
    let here = lines.get(line.checked_sub(1)?)?;
    let code = here.split('#').next().unwrap_or("");
    let (key, value) = code.split_once('=')?;
    let key = key.trim();
    if key.is_empty() || key.starts_with('[') {
        return None;
    }
    let mut section = String::new();
    for l in lines[..line - 1].iter().rev() {
        let t = l.trim();
        if let Some(name) = t.strip_prefix("[[").and_then(|t| t.split("]]").next()) {
            let name = name.trim();
            let index = lines[..line - 1]
                .iter()
                .filter(|x| {
                    x.trim()
                        .strip_prefix("[[")
                        .and_then(|t| t.split("]]").next())
                        .map(str::trim)
                        == Some(name)
                })
                .count()
                - 1;
            section = format!("{name}[{index}].");
            break;
        }
        if let Some(name) = t.strip_prefix('[').and_then(|t| t.split(']').next()) {
            section = format!("{}.", name.trim());
            break;
        }
    }
    Some((format!("{section}{key}"), value.trim().to_owned()))
}
