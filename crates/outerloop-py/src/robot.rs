//! `Robot`: an arm by name or from a URDF chain; forward and inverse kinematics in SI units.

use nalgebra::{Isometry3, Matrix4, Quaternion, Translation3, UnitQuaternion};
use numpy::ndarray::Array2;
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLike1, PyArrayLikeDyn};
use outerloop::kinematics::{Joints, Robot};
use pyo3::prelude::*;

use crate::err;

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyRobot>()?;
    m.add("ROBOT_NAMES", outerloop_spec::robots::NAMES)?;
    Ok(())
}

/// Six joint values (rad) from any array-like, every one finite.
pub(crate) fn joints(what: &str, q: &PyArrayLike1<'_, f64, AllowTypeChange>) -> PyResult<Joints> {
    crate::finite(what, "joint values (rad)", &q.as_array().to_vec())
}

/// A pose from a 4×4 homogeneous matrix (m) or 7 values `[x, y, z, qw, qx, qy, qz]` (m, unit
/// quaternion w first, as `outerloop fk --json` prints `quaternion_wxyz`).
fn pose(p: &PyArrayLikeDyn<'_, f64, AllowTypeChange>) -> PyResult<Isometry3<f64>> {
    let a = p.as_array();
    let bad = |why: String| err(anyhow::anyhow!("pose: {why}"));
    if let Some(x) = a.iter().find(|x| !x.is_finite()) {
        return Err(bad(format!("value {x} is not a finite number")));
    }
    match a.shape() {
        [4, 4] => {
            let m = Matrix4::from_fn(|i, j| a[[i, j]]);
            let r = m.fixed_view::<3, 3>(0, 0).into_owned();
            // A rotation to 1e-6: the product with its transpose is the identity.
            let off = (r.transpose() * r - nalgebra::Matrix3::identity())
                .abs()
                .max();
            if off > 1e-6 || (r.determinant() - 1.0).abs() > 1e-6 {
                return Err(bad(format!(
                    "the upper-left 3×3 block is not a rotation (|RᵀR − I| = {off:.2e}, det = {:.6})",
                    r.determinant()
                )));
            }
            if (m.row(3) - nalgebra::RowVector4::new(0.0, 0.0, 0.0, 1.0))
                .abs()
                .max()
                > 1e-9
            {
                return Err(bad("the last row must be [0, 0, 0, 1]".into()));
            }
            let rot = UnitQuaternion::from_matrix(&r);
            Ok(Isometry3::from_parts(
                Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
                rot,
            ))
        }
        [7] => {
            let q = Quaternion::new(a[[3]], a[[4]], a[[5]], a[[6]]);
            let n = q.norm();
            if (n - 1.0).abs() > 1e-6 {
                return Err(bad(format!(
                    "the quaternion [qw, qx, qy, qz] has norm {n:.6}, not 1"
                )));
            }
            Ok(Isometry3::from_parts(
                Translation3::new(a[[0]], a[[1]], a[[2]]),
                UnitQuaternion::new_normalize(q),
            ))
        }
        s => Err(bad(format!(
            "expected a 4×4 matrix or [x, y, z, qw, qx, qy, qz], got shape {s:?}"
        ))),
    }
}

/// A robot arm: kinematics and joint limits (SI units: m, rad).
///
/// `Robot("kr6-2")` takes a built-in or shipped model by name (`ROBOT_NAMES`);
/// `Robot(urdf="arm.urdf", base="base_link", tip="tool0")` the chain of six revolute joints
/// between two links of a URDF file.
#[pyclass(module = "outerloop._native", name = "Robot", frozen)]
pub(crate) struct PyRobot {
    pub(crate) inner: Robot,
}

#[pymethods]
impl PyRobot {
    #[new]
    #[pyo3(signature = (name = None, *, urdf = None, base = None, tip = None))]
    fn new(
        name: Option<&str>,
        urdf: Option<std::path::PathBuf>,
        base: Option<&str>,
        tip: Option<&str>,
    ) -> PyResult<Self> {
        let inner = match (name, urdf, base, tip) {
            (Some(_), Some(_), _, _) => {
                return Err(err(anyhow::anyhow!(
                    "Robot: give a name or urdf=, not both"
                )));
            }
            (_, Some(file), Some(base), Some(tip)) => {
                let text =
                    outerloop_spec::input::read_text(&file, outerloop_spec::input::Kind::Urdf)
                        .map_err(|e| err(anyhow::Error::msg(e)))?;
                outerloop_spec::robots::from_urdf(&text, &file.display().to_string(), base, tip)
                    .map_err(|e| err(anyhow::Error::msg(e)))?
            }
            (_, Some(file), _, _) => {
                return Err(err(anyhow::anyhow!(
                    "urdf={}: needs base= and tip= (the chain's base and flange links)",
                    file.display()
                )));
            }
            (_, None, Some(_), _) | (_, None, _, Some(_)) => {
                return Err(err(anyhow::anyhow!(
                    "base= and tip= name links of a URDF file: give urdf="
                )));
            }
            (name, None, None, None) => {
                let name = name.unwrap_or("kr6-2");
                outerloop_spec::robots::by_name(name)
                    .map_err(|e| err(anyhow::anyhow!("Robot(\"{name}\"): {e}")))?
            }
        };
        Ok(PyRobot { inner })
    }

    /// Short name (as `--robot` takes it).
    #[getter]
    fn name(&self) -> &str {
        &self.inner.name
    }

    /// Description with the public source of the data.
    #[getter]
    fn description(&self) -> &str {
        &self.inner.description
    }

    /// How inverse kinematics is solved: a closed form or damped least squares.
    #[getter]
    fn ik_method(&self) -> &'static str {
        self.inner.ik_method()
    }

    /// Joint limits, a 6×2 array of `[min, max]` in rad.
    #[getter]
    fn limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let v: Vec<f64> = self
            .inner
            .limits
            .iter()
            .flat_map(|l| [l.min, l.max])
            .collect();
        Array2::from_shape_vec((6, 2), v)
            .expect("6×2")
            .into_pyarray(py)
    }

    /// Maximum joint speeds, rad/s (NaN where the description gives none).
    #[getter]
    fn max_speed<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.max_speed.to_vec().into_pyarray(py)
    }

    /// The arm's home posture (rad), or None for an arm from a URDF.
    #[getter]
    fn home<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray1<f64>>> {
        self.inner.home.map(|h| h.to_vec().into_pyarray(py))
    }

    /// Forward kinematics: the flange (tool0) pose in the robot base for joints `q` (rad), a
    /// 4×4 homogeneous matrix in m.
    fn fk<'py>(
        &self,
        py: Python<'py>,
        q: PyArrayLike1<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = joints("q", &q)?;
        let m = self.inner.forward(&q).to_homogeneous();
        Ok(Array2::from_shape_fn((4, 4), |(i, j)| m[(i, j)]).into_pyarray(py))
    }

    /// Forward kinematics as `[x, y, z, qw, qx, qy, qz]` (m, unit quaternion w first).
    fn fk_xyz_quat<'py>(
        &self,
        py: Python<'py>,
        q: PyArrayLike1<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = joints("q", &q)?;
        let p = self.inner.forward(&q);
        let (t, r) = (p.translation.vector, p.rotation);
        Ok(vec![t.x, t.y, t.z, r.w, r.i, r.j, r.k].into_pyarray(py))
    }

    /// Whether every joint of `q` (rad) lies within its limits.
    fn within_limits(&self, q: PyArrayLike1<'_, f64, AllowTypeChange>) -> PyResult<bool> {
        Ok(self.inner.check_limits(&joints("q", &q)?).is_ok())
    }

    /// Every inverse-kinematics solution of `pose` (a 4×4 matrix or `[x, y, z, qw, qx, qy,
    /// qz]`, m) as `outerloop ik` lists them: each on the turn of each joint within its limits
    /// where there is one. With `near` (rad): sorted nearest first (largest joint difference);
    /// where no list of every solution can be made (an arm solved numerically that does not
    /// converge from every seed), the nearest solution alone. `within_limits=True` drops the
    /// solutions outside the limits.
    #[pyo3(signature = (pose, near = None, *, within_limits = false))]
    fn ik<'py>(
        &self,
        py: Python<'py>,
        pose: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
        near: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
        within_limits: bool,
    ) -> PyResult<Vec<Bound<'py, PyArray1<f64>>>> {
        let pose = self::pose(&pose)?;
        let near = near.map(|n| joints("near", &n)).transpose()?;
        let robot = &self.inner;
        let mut sols: Vec<(Joints, bool)> = match (robot.ik_listed(&pose), near) {
            (Ok(s), _) => s,
            (Err(_), Some(n)) => vec![(
                robot.ik_nearest_exhaustive(&pose, &n).map_err(|e| {
                    err(anyhow::Error::new(e).context("nearest solution within limits"))
                })?,
                true,
            )],
            (Err(e), None) => {
                return Err(err(anyhow::Error::new(e).context("inverse kinematics")));
            }
        };
        if within_limits {
            sols.retain(|s| s.1);
        }
        if let Some(n) = near {
            let d = |q: &Joints| (0..6).map(|i| (q[i] - n[i]).abs()).fold(0.0, f64::max);
            sols.sort_by(|a, b| d(&a.0).total_cmp(&d(&b.0)));
        }
        Ok(sols
            .into_iter()
            .map(|(q, _)| q.to_vec().into_pyarray(py))
            .collect())
    }

    /// The solution within limits nearest to `near` (rad), as `outerloop ik --near` gives it.
    fn ik_nearest<'py>(
        &self,
        py: Python<'py>,
        pose: PyArrayLikeDyn<'py, f64, AllowTypeChange>,
        near: PyArrayLike1<'py, f64, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let pose = self::pose(&pose)?;
        let near = joints("near", &near)?;
        let q = self
            .inner
            .ik_nearest_exhaustive(&pose, &near)
            .map_err(|e| err(anyhow::Error::new(e).context("nearest solution within limits")))?;
        Ok(q.to_vec().into_pyarray(py))
    }

    fn __repr__(&self) -> String {
        format!("Robot(\"{}\")", self.inner.name)
    }
}
