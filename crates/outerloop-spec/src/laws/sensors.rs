//! The sensor model a law observes through (eqs. 11, 13, 18), with its noise.

use outerloop::sensing::SensorModel;

use crate::cell::Cell;
use crate::sensor::SensorConfig;

/// The sensor model a law uses for the scenario's primary sensor (mount and measured components
/// as configured; compliance for force sensors).
pub fn sensor_model(cell: &Cell) -> SensorModel {
    sensor_model_of(cell, cell.task.sensor, &cell.task.components)
}

/// Declared measurement variance of sensor `i` per component, m² (floored at (1 µm)²).
pub(crate) fn noise_variance(cell: &Cell, i: usize) -> [f64; 3] {
    let sd = cell.sensors[i].noise_std().max(1e-6);
    [sd * sd; 3]
}

/// Declared measurement variance of the object coordinates the law derives from sensor
/// `model.sensor`, m² per component: the camera's noise, or a force sensor's noise through its
/// compliance (floored at (1 µm)²).
pub(crate) fn object_noise_variance(cell: &Cell, model: &SensorModel) -> [f64; 3] {
    let sd = cell.sensors[model.sensor].noise_std();
    std::array::from_fn(|c| {
        let c_m_per_n = model.compliance_m_per_n[c];
        let m = if c_m_per_n > 0.0 { sd * c_m_per_n } else { sd };
        m.max(1e-6).powi(2)
    })
}

/// The sensor model of sensor `i` measuring the counted `components` (the first three).
pub fn sensor_model_of(cell: &Cell, i: usize, c: &[bool; 6]) -> SensorModel {
    let mut m = SensorModel::position(i, *cell.sensors[i].mount(), [c[0], c[1], c[2]]);
    if let SensorConfig::Force(f) = &cell.sensors[i] {
        let d = f.compliance.diagonal();
        m.compliance_m_per_n = [d[0], d[1], d[2]];
    }
    let st = cell.sensors[i].standoff_m();
    m.standoff_m = [st.x, st.y, st.z];
    m
}
