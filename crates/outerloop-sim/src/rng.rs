//! Seeded randomness: one independent ChaCha8 stream per noise source, so a run is a function of
//! its seed alone and every law compared on a scenario sees the same sensor noise.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// A reproducible random stream.
#[derive(Debug, Clone)]
pub struct SimRng(ChaCha8Rng);

/// Stream numbers of the simulator's noise sources.
pub mod stream {
    /// Robot plant measurement noise.
    pub const PLANT: u64 = 1;
    /// Contour generation.
    pub const CONTOUR: u64 = 2;
    /// Sensor `i` uses `SENSOR_BASE + i`.
    pub const SENSOR_BASE: u64 = 100;
}

impl SimRng {
    /// Stream `stream` of seed `seed`.
    pub fn new(seed: u64, stream: u64) -> Self {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        r.set_stream(stream);
        SimRng(r)
    }

    /// Standard normal sample.
    pub fn normal(&mut self) -> f64 {
        self.0.sample(StandardNormal)
    }

    /// Uniform sample in `[lo, hi)` (returns `lo` when `hi <= lo`).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        if hi <= lo {
            lo
        } else {
            self.0.random_range(lo..hi)
        }
    }

    /// True with probability `p` (clamped to `[0, 1]` by validation upstream).
    pub fn chance(&mut self, p: f64) -> bool {
        p > 0.0 && self.0.random_bool(p.min(1.0))
    }
}
