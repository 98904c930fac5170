//! Order-zero hold (the paper's basic configuration, eq. 5).

use super::{Coords, Predictor};
use crate::sensing::Observation;

/// Order-zero hold.
#[derive(Debug, Clone, Default)]
pub struct Hold {
    last: Option<Coords>,
}

impl Predictor for Hold {
    fn try_clone(&self) -> Option<Box<dyn Predictor>> {
        Some(Box::new(self.clone()))
    }
    fn name(&self) -> &str {
        "hold"
    }
    fn reset(&mut self) {
        self.last = None;
    }
    fn observe(&mut self, obs: &Observation) {
        self.last = Some(obs.o);
    }
    fn predict(&mut self, _t0: i64, _dt: i64, out: &mut [Coords]) -> bool {
        let Some(o) = self.last else { return false };
        out.fill(o);
        true
    }
    /// The newest observation: it weighs one observation by 1.
    fn observation_gain(&self) -> Option<f64> {
        Some(1.0)
    }
    /// One value for every instant: `Σ_i c_i` times it.
    fn command_gain(&self, c: &[f64]) -> Option<f64> {
        Some(c.iter().sum::<f64>().abs())
    }
    fn linear_model(&self, _c: usize) -> Option<crate::certify::PredictorModel> {
        Some(crate::certify::PredictorModel::Hold)
    }
}
