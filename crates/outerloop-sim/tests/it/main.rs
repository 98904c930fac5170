//! The simulator's integration tests, one test binary (as the command line's, ARCHITECTURE.md
//! "Test time"): the test code is linked once and the harness spreads the tests of every file
//! over its threads, so that no file's slowest test runs alone at the end. Run one part with
//! `cargo test -p outerloop-sim --test it paper_claims::`.

mod artifacts;
mod certify_agreement;
mod inner_loop;
mod limits;
mod limits_in_the_loop;
mod outer_loop;
mod paper_claims;
mod path_map;
mod plant_margins;
mod push;
mod robots;
mod sim;
mod soundness;
mod suite;
mod verdicts;
