//! The error of everything read from a scenario or built from one.

use std::fmt;

/// A scenario error: which file, which field, which value, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScenarioError {
    /// The scenario file (or `<built-in>`).
    pub file: String,
    /// Dotted path of the field (e.g. `plant.cycle_ms`), or `line N` for syntax errors.
    pub field: String,
    /// The offending value as written.
    pub value: String,
    /// What is wrong.
    pub reason: String,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.value.is_empty() {
            write!(f, "{}: {}: {}", self.file, self.field, self.reason)
        } else {
            write!(
                f,
                "{}: {} = {}: {}",
                self.file, self.field, self.value, self.reason
            )
        }
    }
}

impl std::error::Error for ScenarioError {}
