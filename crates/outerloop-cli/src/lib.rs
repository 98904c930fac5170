//! The `outerloop` command's application logic as a library: simulation runs, sweeps,
//! identification, fitting, certification and the robot drive, each as the command runs it.
//! The binary (`main.rs`) parses the command line and calls these; the Python package
//! (`crates/outerloop-py`) calls the same functions, so both give the same results.

use std::path::Path;

use anyhow::{Context, Result, bail};

pub mod cell;
pub mod drive;
pub mod kinematics;
pub mod plot;
pub mod progress;
pub mod sim;
pub mod suite;

/// Creates the output folder `out`, or says that it is a file.
pub fn out_dir(out: &Path) -> Result<()> {
    if out.exists() && !out.is_dir() {
        bail!(
            "--out {}: exists and is not a folder (give a folder for the outputs)",
            out.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("--out {}", out.display()))
}
