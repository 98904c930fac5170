//! The command line's integration tests, one test binary: the commands on files (`cli`), bad
//! input (`hostile`), `drive` against the test robot with faults and signals (`drive_faults`),
//! the real-robot procedure end to end (`bring_up`: a new robot brought up), a physics-engine
//! plant (`physics_plant`) and ROS 2 (`ros2`, with the `ros2` feature).
//!
//! One binary rather than one per file, so that the real-time runs (a driver and a peer on a
//! 12 ms clock, mostly waiting) overlap with each other and with the CPU-bound tests, and the
//! test code is linked once: measured on the 2-core machine (2026-12-24), the six binaries ran
//! one after another in 215 s; see ARCHITECTURE.md, "Test time". The test harness starts the
//! tests in the order of their names: `bring_up`, the longest chain of real-time runs (60 s),
//! sorts first so that it does not start last. Run one part with
//! `cargo test -p outerloop-cli --test it bring_up::`.

mod common;

mod bring_up;
mod cli;
mod drive_faults;
mod hostile;
mod physics_plant;
mod ros2;
