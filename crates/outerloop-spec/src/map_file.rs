//! A static contour's map on disk (`predictor = "map"` or `"adaptive-map"`): written after a
//! run (`outerloop run` into its output folder, `drive` beside its log) with its provenance, and
//! read back validated as a law's `map_file`, so that the next run on the same part starts
//! with what the last one saw (issue 31).

use outerloop::predict::MapState;
use serde::{Deserialize, Serialize};

/// Bins of a law's path map, and so the most a map file may hold.
pub const MAX_BINS: usize = 4096;

/// A map on disk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapFile {
    /// Width of a bin, m (the law's `map_bin_m` must be the same).
    pub bin_m: f64,
    /// Path coordinate of bin 0, m (the reference's own: the same reference path is assumed).
    pub origin_m: f64,
    /// The lowest and highest path coordinate observed, m.
    pub seen_m: [f64; 2],
    /// The bins holding anything.
    pub bin: Vec<MapBin>,
    /// Where the map came from.
    pub provenance: crate::artifact::Provenance,
}

/// One bin of a [`MapFile`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapBin {
    /// Its index in the map.
    pub index: usize,
    /// Observation weight per sensed component (an observation splits 1 between two bins).
    pub weight: [f64; 3],
    /// Weighted mean of the object coordinate per component, m.
    pub mean: [f64; 3],
}

impl MapFile {
    /// From a map's state.
    pub fn from_state(s: &MapState, provenance: crate::artifact::Provenance) -> Self {
        MapFile {
            bin_m: s.bin_m,
            origin_m: s.origin_m,
            seen_m: [s.seen_m.0, s.seen_m.1],
            bin: s
                .bins
                .iter()
                .map(|&(index, weight, mean)| MapBin {
                    index,
                    weight,
                    mean,
                })
                .collect(),
            provenance,
        }
    }

    /// The map's state (checked against the law's map when it is built).
    pub fn state(&self) -> MapState {
        MapState {
            bin_m: self.bin_m,
            origin_m: self.origin_m,
            seen_m: (self.seen_m[0], self.seen_m[1]),
            bins: self
                .bin
                .iter()
                .map(|b| (b.index, b.weight, b.mean))
                .collect(),
        }
    }

    /// Reads a file; errors name the file and the field.
    pub fn load(path: &std::path::Path) -> Result<Self, String> {
        crate::artifact::load(path, Self::validate)
    }

    /// Every field within its range.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.bin_m.is_finite() && self.bin_m > 0.0 && self.bin_m <= 1.0) {
            return Err(format!("bin_m = {}: must be in (0, 1] m", self.bin_m));
        }
        // The contents: the map's own check (a law's map has MAX_BINS bins).
        self.state().check(MAX_BINS).map_err(|e| e.to_string())
    }

    /// The file's text.
    pub fn to_toml(&self) -> String {
        let body = toml::to_string(self).expect("a map serialises");
        format!(
            "# outerloop path map of a static contour, saved after a run (a law's map_file for the next run on the same part).\n{body}"
        )
    }
}
