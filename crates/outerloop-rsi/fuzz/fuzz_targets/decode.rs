//! Fuzz target: both decoders on arbitrary bytes must return, never panic.
//! Run (needs a nightly toolchain and cargo-fuzz):
//! `cd crates/outerloop-rsi && cargo +nightly fuzz run decode -- -max_total_time=600`
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = outerloop_rsi::RobotFrame::decode(data);
    let _ = outerloop_rsi::SensorFrame::decode(data);
});
