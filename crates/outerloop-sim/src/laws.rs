//! Laws in the simulator: the law factory of [`outerloop_spec::laws`] (re-exported here), and
//! what only a simulation can offer a law: the environment's true shape for the eq. 20 oracle.

use nalgebra::Vector3;
use outerloop::predict::{Coords, KnownPath};
use outerloop::reference::Reference;
use outerloop::sensing::SensorModel;

use crate::env::Environment;

pub use outerloop_spec::laws::*;

/// Eq. (20)'s known path taken from the simulated environment itself: the true object
/// coordinates seen from the reference pose, in the reference sensor frame of each instant
/// (the law's coordinates but for the reference's own travel along its measured axes: exact
/// where the reference does not move along them, as on the Fig. 5 arc, whose travel across a
/// turn is perpendicular to the radial axis). An oracle no causal law can beat.
#[derive(Debug, Clone)]
pub struct EnvironmentPath {
    env: Environment,
    reference: ScenarioReference,
    model: SensorModel,
}

impl EnvironmentPath {
    /// The true path of the object seen by `model`'s sensor along `reference`.
    pub fn new(env: Environment, reference: ScenarioReference, model: SensorModel) -> Self {
        EnvironmentPath {
            env,
            reference,
            model,
        }
    }
}

impl KnownPath for EnvironmentPath {
    fn coordinates(&self, t_ns: i64) -> Coords {
        let xs = self.reference.pose(t_ns) * self.model.mount;
        let y = xs.rotation * Vector3::y();
        let Some(o) = self.env.object_point(t_ns as f64 * 1e-9, &xs, &y, 0.0) else {
            return [0.0; 3];
        };
        std::array::from_fn(|i| {
            if self.model.measured[i] {
                (xs.rotation * Vector3::ith(i, 1.0)).dot(&(o - xs.translation.vector))
            } else {
                0.0
            }
        })
    }
}
