//! `outerloop._native`: the compiled part of the Python package `outerloop`.
//!
//! Thin by design: every function here converts Python values to the library's types, calls
//! the same Rust function the `outerloop` command calls (`outerloop_cli::sim`, the core's
//! `Robot` and `ControlLaw`), and converts the result back. Scenarios travel as JSON text (the
//! Python layer serialises dicts), become the same TOML document a file would be, and are
//! parsed by `Scenario::parse`, so a bad field raises the error a file would give. Long runs
//! release the GIL. The Python layer (`python/outerloop/__init__.py`) shapes the results.

use pyo3::prelude::*;

mod law;
mod robot;
mod runs;

pyo3::create_exception!(
    _native,
    OuterloopError,
    pyo3::exceptions::PyValueError,
    "An error of outerloop: a bad scenario field, file or value (the message names it, as the `outerloop` command's would)."
);

/// An outerloop error as the Python exception (its message as the command prints it).
pub(crate) fn err(e: impl Into<anyhow::Error>) -> PyErr {
    OuterloopError::new_err(format!("{:#}", e.into()))
}

/// `N` values, every one finite, or an error naming `what` (and `noun`, what they are).
pub(crate) fn finite<const N: usize>(what: &str, noun: &str, v: &[f64]) -> PyResult<[f64; N]> {
    if v.len() != N {
        return Err(err(anyhow::anyhow!(
            "{what}: expected {N} {noun}, got {}",
            v.len()
        )));
    }
    if let Some(x) = v.iter().find(|x| !x.is_finite()) {
        return Err(err(anyhow::anyhow!(
            "{what}: value {x} is not a finite number"
        )));
    }
    Ok(std::array::from_fn(|i| v[i]))
}

/// A JSON text as the Python object `json.loads` makes of it.
pub(crate) fn json_to_py(py: Python<'_>, text: &str) -> PyResult<Py<PyAny>> {
    Ok(py.import("json")?.call_method1("loads", (text,))?.unbind())
}

/// A value as the Python object of its JSON form.
pub(crate) fn to_py<T: serde::Serialize>(py: Python<'_>, v: &T) -> PyResult<Py<PyAny>> {
    json_to_py(py, &serde_json::to_string(v).map_err(err)?)
}

/// A TOML document (a scenario, a parameter file) as a Python dict.
pub(crate) fn toml_to_py(py: Python<'_>, text: &str, file: &str) -> PyResult<Py<PyAny>> {
    let v: toml::Value = toml::from_str(text).map_err(|e| err(anyhow::anyhow!("{file}: {e}")))?;
    to_py(py, &v)
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("OuterloopError", m.py().get_type::<OuterloopError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    robot::register(m)?;
    runs::register(m)?;
    law::register(m)?;
    Ok(())
}
