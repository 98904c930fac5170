//! From sensor readings to the sensed object (eqs. 3, 4, 8, 11, 18).
//!
//! A sensor measures up to three position components of its own frame `S` (mounted on the
//! flange at `mount`). Following eq. (11), a reading is `s_a = R_sᵀ·(x_s − x_o)`: the sensor's
//! position relative to the sensed object. A force/torque sensor's wrench becomes such a position
//! through its compliance (eq. 4): `s_a = −C·f`. The force `f` on the tool points out of the
//! surface it presses into, while `s_a` (tool minus object) points into it: pressing 10 N
//! against a surface through 1 mm/N of compliance is the tool 10 mm *inside* the undeflected
//! surface position.
//!
//! For every measured component `i` with base-frame direction `u_i = R_s·e_i`, the object's
//! coordinate along `u_i` at the sensing instant follows from eq. (18):
//!
//! ```text
//! o_i(t_s) = u_iᵀ·x_s(t_s) − κ̂·s_a,i(t_s)
//! ```
//!
//! and the desired sensor position for a time `t` is (eq. 17) `u_iᵀ·x_s,d(t) = ô_i(t) + s_d,i`,
//! the other components coming from the reference (eq. 9). `κ̂` is the law's estimate of the
//! sensor gain relative to the truth (1: calibrated; 2: the paper's "wrong gain", Fig. 6); the
//! assumed sensing instant is the capture stamp plus `time_offset_ns` (eq. 13's Δk).

use nalgebra::Vector3;

use crate::control::{MAX_LOOKAHEAD, Reading};
use crate::geometry::Pose;

/// How a law interprets one sensor's readings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorModel {
    /// Index of the sensor whose samples this model takes.
    pub sensor: usize,
    /// Pose of the sensor frame in the flange frame.
    pub mount: Pose,
    /// Measured position components (x, y, z of the sensor frame).
    pub measured: [bool; 3],
    /// Estimated gain κ̂ (readings are multiplied by it).
    pub kappa: f64,
    /// Assumed sensing instant relative to the capture stamp, ns.
    pub time_offset_ns: i64,
    /// Force sensors: compliance along x, y, z of the sensor frame, m/N (eq. 4).
    pub compliance_m_per_n: [f64; 3],
    /// Where the sensed object lies along the sensor's *unmeasured* axes, sensor frame, m: a
    /// camera's working distance along its view axis; 0 for a sensor at the contact (a force
    /// sensor's tool tip, a probe). Entries of measured axes are not used. Only the sensor's
    /// tilt against the reference couples it into the coordinates (eq. 18 in frame.rs).
    pub standoff_m: [f64; 3],
}

impl SensorModel {
    /// A calibrated camera-like sensor measuring `measured`, mounted at `mount`.
    pub fn position(sensor: usize, mount: Pose, measured: [bool; 3]) -> Self {
        SensorModel {
            sensor,
            mount,
            measured,
            kappa: 1.0,
            time_offset_ns: 0,
            compliance_m_per_n: [0.0; 3],
            standoff_m: [0.0; 3],
        }
    }

    /// The reading as a sensor-frame position `s_a` (m), times κ̂; `None` for a lost detection
    /// or a wrench without compliance.
    pub fn reading_m(&self, r: &Reading) -> Option<Vector3<f64>> {
        match r {
            Reading::Position { s, .. } => Some(s * self.kappa),
            Reading::Wrench(w) => {
                if self.compliance_m_per_n.iter().all(|&c| c == 0.0) {
                    return None;
                }
                Some(Vector3::from_fn(|i, _| {
                    -self.kappa * self.compliance_m_per_n[i] * w[i]
                }))
            }
            Reading::Lost => None,
        }
    }

    /// Desired sensor value in metres: `s_d` as given for cameras, `−C·f_d` for force sensors
    /// (`desired` in N when the model has a compliance).
    pub fn desired_m(&self, desired: &Vector3<f64>) -> Vector3<f64> {
        if self.compliance_m_per_n.iter().all(|&c| c == 0.0) {
            *desired
        } else {
            Vector3::from_fn(|i, _| -self.compliance_m_per_n[i] * desired[i])
        }
    }

    /// Sensor pose for a flange pose.
    pub fn sensor_pose(&self, flange: &Pose) -> Pose {
        flange * self.mount
    }

    /// The sensed object point (eq. 18): the sensor position `x_s` at the sensing instant moved
    /// by the reading `s` (already times κ̂) along each measured axis and by the standoff along
    /// the others, `x_s + Σ_measured u_i·(−s_i) + Σ_unmeasured u_i·standoff_i`.
    pub fn object_point(&self, x_s: &Pose, s: &Vector3<f64>) -> Vector3<f64> {
        let local = Vector3::from_fn(|i, _| {
            if self.measured[i] {
                -s[i]
            } else {
                self.standoff_m[i]
            }
        });
        x_s.translation.vector + x_s.rotation * local
    }

    /// Object coordinates (eq. 18) in `frame` along the measured directions, from the sensor
    /// pose `x_s` at the sensing instant and the reading `s` (already times κ̂); unmeasured
    /// entries are 0.
    pub fn object_coordinates(&self, x_s: &Pose, s: &Vector3<f64>, frame: &AxisFrame) -> [f64; 3] {
        let c = frame.coordinates(&self.object_point(x_s, s));
        std::array::from_fn(|i| if self.measured[i] { c[i] } else { 0.0 })
    }

    /// Coordinates in `frame` of the sensor frame's origin for the flange at `flange`: the
    /// values [`Self::desired_flange`] targets, here for a given pose.
    pub fn frame_coordinates(&self, flange: &Pose, frame: &AxisFrame) -> [f64; 3] {
        frame.coordinates(&(flange * self.mount).translation.vector)
    }

    /// Eqs. (9), (17): the flange pose whose sensor frame has the reference orientation and
    /// position, except along the measured directions, where its coordinate in `frame` is
    /// `target[i]` (`frame`'s axes being the reference sensor frame's).
    pub fn desired_flange(
        &self,
        reference_flange: &Pose,
        target: &[f64; 3],
        frame: &AxisFrame,
    ) -> Pose {
        self.place_flange(reference_flange, target, &self.measured, frame)
    }

    /// [`Self::desired_flange`] along the components of `mask` instead of the measured ones
    /// (several sensors together may set more components than one measures).
    pub fn place_flange(
        &self,
        reference_flange: &Pose,
        target: &[f64; 3],
        mask: &[bool; 3],
        frame: &AxisFrame,
    ) -> Pose {
        let xs = reference_flange * self.mount;
        let mut p = xs.translation.vector;
        for i in 0..3 {
            if mask[i] {
                let u = xs.rotation * Vector3::ith(i, 1.0);
                p += u * (target[i] - frame.coordinate(i, &p));
            }
        }
        // Only the sensor frame's origin moves, so the flange moves by as much: the reference
        // flange shifted (its orientation exactly kept, no round trip through the mount).
        let mut x = *reference_flange;
        x.translation.vector += p - xs.translation.vector;
        x
    }
}

/// The frame in which a law takes object coordinates: the coordinate of a point `p` along axis
/// `i` is `u_i·(p − origin) + rho_i`.
///
/// [`AxisFrame::of_sensor`] is the plain reading of eq. 18, coordinates along a sensor's axes
/// from the base frame's origin; a point's coordinate then depends on where the base is as
/// soon as the axis turns. The desired-pose law takes them in the *reference* sensor frame of
/// the instant (origin at the reference sensor position, `rho` the reference's own travel
/// along its axes), so that they depend on the object and the task only (module docs of
/// [`crate::laws::DesiredPoseLaw`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisFrame {
    /// The frame's axes (columns of the rotation), base frame.
    pub axes: nalgebra::UnitQuaternion<f64>,
    /// The point whose coordinates are `rho`, base frame, m.
    pub origin: Vector3<f64>,
    /// Coordinates of `origin`, m.
    pub rho: [f64; 3],
}

impl AxisFrame {
    /// Coordinates along the axes of the sensor frame `x_s`, from the base frame's origin.
    pub fn of_sensor(x_s: &Pose) -> Self {
        AxisFrame {
            axes: x_s.rotation,
            origin: Vector3::zeros(),
            rho: [0.0; 3],
        }
    }

    /// The coordinate of `p` along axis `i`.
    pub fn coordinate(&self, i: usize, p: &Vector3<f64>) -> f64 {
        (self.axes * Vector3::ith(i, 1.0)).dot(&(p - self.origin)) + self.rho[i]
    }

    /// The coordinates of `p` along the three axes.
    pub fn coordinates(&self, p: &Vector3<f64>) -> [f64; 3] {
        std::array::from_fn(|i| self.coordinate(i, p))
    }
}

/// An object observation: the object's coordinates at an instant, plus coordinates seen ahead
/// (look-ahead rows mapped to the instants the tool will be there).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Assumed sensing instant, ns.
    pub t_ns: i64,
    /// Object coordinates along the measured directions, m.
    pub o: [f64; 3],
    /// Number of look-ahead points.
    pub ahead_len: usize,
    /// Instants of the look-ahead points, ns.
    pub ahead_t_ns: [i64; MAX_LOOKAHEAD],
    /// Object coordinate of the first measured component at those instants, m.
    pub ahead_o: [f64; MAX_LOOKAHEAD],
    /// The reference's path coordinate where the observation was taken, m (NaN: none; see
    /// [`crate::reference::Reference::path_position`]).
    pub path_m: f64,
    /// The reference's path coordinate where each look-ahead point lies (at its instant), m
    /// (NaN: none; filled for a predictor that reads the path, [`crate::predict::Predictor::uses_path`]).
    pub ahead_path_m: [f64; MAX_LOOKAHEAD],
}

impl Observation {
    /// An observation without look-ahead.
    pub fn at(t_ns: i64, o: [f64; 3]) -> Self {
        Observation {
            t_ns,
            o,
            ahead_len: 0,
            ahead_t_ns: [0; MAX_LOOKAHEAD],
            ahead_o: [0.0; MAX_LOOKAHEAD],
            path_m: f64::NAN,
            ahead_path_m: [f64::NAN; MAX_LOOKAHEAD],
        }
    }
}

/// Object observations (eq. 18) recomputed from a logged run: the actual joints of every cycle
/// and the samples of `model.sensor`, along the sensor's axes from the base origin
/// ([`AxisFrame::of_sensor`]; a log holds no reference). For fitting predictors offline (e.g.
/// eq. 19 on a test path, which sees differences only): where the measured axes do not turn, or
/// turn about the base origin as on the Fig. 5 arc, these are the law's coordinates up to a
/// constant. Samples outside the logged time span or without a detection are skipped.
pub fn observations_from_log(
    robot: &crate::kinematics::Robot,
    model: &SensorModel,
    cycles: &[(i64, crate::kinematics::Joints)],
    samples: &[crate::control::SensorSample],
) -> Vec<(i64, [f64; 3])> {
    let mut history = crate::history::PoseHistory::new(cycles.len().max(2));
    for (t, q) in cycles {
        // Stamps of a log increase; a repeated stamp replaces, an older one is skipped.
        let _ = history.push(*t, robot.forward(q));
    }
    samples
        .iter()
        .filter(|s| s.sensor == model.sensor)
        .filter_map(|s| {
            let reading = model.reading_m(&s.reading)?;
            let t = s.capture_ns + model.time_offset_ns;
            let x = model.sensor_pose(&history.at(t).ok()?);
            Some((
                t,
                model.object_coordinates(&x, &reading, &AxisFrame::of_sensor(&x)),
            ))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Vec6;
    use crate::geometry::pose_from_xyz_abc;
    use approx::assert_relative_eq;

    #[test]
    fn object_and_desired_pose_follow_eqs_17_and_18() {
        let mount = pose_from_xyz_abc(0.0, 0.0, 0.1, 0.0, 0.0, 0.0);
        let m = SensorModel::position(0, mount, [true, false, false]);
        let flange = pose_from_xyz_abc(0.9, 0.2, 0.5, 0.3, 3.1, 0.0);
        let xs = m.sensor_pose(&flange);
        let u = xs.rotation * Vector3::x();
        // An object 0.02 m behind the sensor along u: s_a = uᵀ(x_s − x_o) = 0.02.
        let s = Vector3::new(0.02, 0.0, 0.0);
        let frame = AxisFrame::of_sensor(&xs);
        let o = m.object_coordinates(&xs, &s, &frame);
        assert_relative_eq!(o[0], u.dot(&xs.translation.vector) - 0.02, epsilon = 1e-15);
        // With s_d = 0 the desired sensor position lies on the object along u, elsewhere on the
        // reference.
        let xd = m.desired_flange(&flange, &o, &frame);
        let xds = m.sensor_pose(&xd);
        assert_relative_eq!(u.dot(&xds.translation.vector), o[0], epsilon = 1e-12);
        let d = xds.translation.vector - xs.translation.vector;
        assert_relative_eq!(d, u * -0.02, epsilon = 1e-12);
        assert_relative_eq!(xd.rotation.angle_to(&flange.rotation), 0.0, epsilon = 1e-12);
    }

    #[test]
    fn force_readings_become_deflections() {
        let mut m = SensorModel::position(0, Pose::identity(), [false, false, true]);
        assert_eq!(m.reading_m(&Reading::Wrench(Vec6::repeat(1.0))), None);
        m.compliance_m_per_n = [1e-4, 1e-4, 2e-4];
        let s = m
            .reading_m(&Reading::Wrench(Vec6::new(0.0, 0.0, 10.0, 0.0, 0.0, 0.0)))
            .unwrap();
        assert_relative_eq!(s.z, -2e-3);
        assert_relative_eq!(m.desired_m(&Vector3::new(0.0, 0.0, 5.0)).z, -1e-3);
        assert_eq!(m.reading_m(&Reading::Lost), None);
    }
}
