//! `Law`: any law of a scenario, stepped from the user's own loop; `Sample`: one sensor
//! sample; `SensorSender`: OLS1 datagrams to a running `outerloop drive`.

use std::net::UdpSocket;
use std::sync::Mutex;

use nalgebra::Vector3;
use numpy::ndarray::Array2;
use numpy::{AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArrayLike1};
use outerloop::Vec6;
use outerloop::control::{
    ControlLaw, CycleInput, CycleOutput, LookAhead, Reading, SensorSample, Status,
};
use outerloop::kinematics::Joints;
use outerloop_driver::sensors::ols1::{SensorMessage, Stamp};
use pyo3::prelude::*;

use crate::finite;
use crate::robot::joints;
use crate::runs::Source;
use crate::{err, to_py};

pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Law>()?;
    m.add_class::<Sample>()?;
    m.add_class::<SensorSender>()?;
    Ok(())
}

/// One sensor sample: what the sensor measured and when (integer ns on the loop's clock).
///
/// `Sample.position(s, capture_ns)`: the tool relative to the object in the sensor frame,
/// `s_a = R_sᵀ(x_a − x_o)` (eq. 11), m. `Sample.wrench(w, capture_ns)`: `[fx, fy, fz, tx, ty,
/// tz]` in N and N·m. `Sample.lost(capture_ns)`: the sensor saw nothing. `arrival_ns` is when
/// the sample reached the controller (default: the cycle it is given to).
#[pyclass(module = "outerloop._native", frozen)]
#[derive(Clone, Copy)]
pub(crate) struct Sample {
    sensor: usize,
    capture_ns: i64,
    arrival_ns: Option<i64>,
    reading: Reading,
}

#[pymethods]
impl Sample {
    /// A position reading `s` (3 values, m).
    #[staticmethod]
    #[pyo3(signature = (s, capture_ns, *, sensor = 0, arrival_ns = None))]
    fn position(
        s: PyArrayLike1<'_, f64, AllowTypeChange>,
        capture_ns: i64,
        sensor: usize,
        arrival_ns: Option<i64>,
    ) -> PyResult<Self> {
        Ok(Sample {
            sensor,
            capture_ns,
            arrival_ns,
            reading: position("Sample.position: s", &s)?,
        })
    }

    /// A force/torque reading `[fx, fy, fz, tx, ty, tz]` (N, N·m).
    #[staticmethod]
    #[pyo3(signature = (w, capture_ns, *, sensor = 0, arrival_ns = None))]
    fn wrench(
        w: PyArrayLike1<'_, f64, AllowTypeChange>,
        capture_ns: i64,
        sensor: usize,
        arrival_ns: Option<i64>,
    ) -> PyResult<Self> {
        let v: [f64; 6] = finite("Sample.wrench: w", "values", &w.as_array().to_vec())?;
        Ok(Sample {
            sensor,
            capture_ns,
            arrival_ns,
            reading: Reading::Wrench(Vec6::from(v)),
        })
    }

    /// The sensor saw nothing usable at `capture_ns`.
    #[staticmethod]
    #[pyo3(signature = (capture_ns, *, sensor = 0, arrival_ns = None))]
    fn lost(capture_ns: i64, sensor: usize, arrival_ns: Option<i64>) -> Self {
        Sample {
            sensor,
            capture_ns,
            arrival_ns,
            reading: Reading::Lost,
        }
    }

    /// The sensor's index in the scenario.
    #[getter]
    fn sensor(&self) -> usize {
        self.sensor
    }

    /// Capture instant, ns.
    #[getter]
    fn capture_ns(&self) -> i64 {
        self.capture_ns
    }

    /// Arrival instant, ns (None: the cycle it is given to).
    #[getter]
    fn arrival_ns(&self) -> Option<i64> {
        self.arrival_ns
    }

    /// `"position"`, `"wrench"` or `"lost"`.
    #[getter]
    fn kind(&self) -> &'static str {
        match self.reading {
            Reading::Position { .. } => "position",
            Reading::Wrench(_) => "wrench",
            Reading::Lost => "lost",
        }
    }

    /// The values (3 for a position, 6 for a wrench, none when lost).
    #[getter]
    fn values(&self) -> Vec<f64> {
        match self.reading {
            Reading::Position { s, .. } => s.iter().copied().collect(),
            Reading::Wrench(w) => w.iter().copied().collect(),
            Reading::Lost => Vec::new(),
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "Sample.{}({:?}, capture_ns={}, sensor={})",
            self.kind(),
            self.values(),
            self.capture_ns,
            self.sensor
        )
    }
}

/// Most samples one `step` takes (a cycle's worth of every sensor, many times over).
const MAX_SAMPLES_PER_STEP: usize = 256;

struct Stepper {
    law: Box<dyn ControlLaw + Send>,
    out: CycleOutput,
    samples: Vec<SensorSample>,
    k: u64,
    started: bool,
    last_t_ns: i64,
}

/// A control law of a scenario, built exactly as `outerloop run` builds it (learning what it
/// learns from the scenario's simulated cell), or a drive config's law as `outerloop drive`
/// builds it (`drive=`: from its identified and fitted files), stepped from the caller's own
/// loop.
///
/// `Law(scenario=None, law=0)`: `law` is the index or the name of one of the scenario's
/// `[[law]]` entries, or a dict with a law spec (the fields of a `[[law]]` table) that replaces
/// them. `step(actual_joints, t_ns, samples)` runs one cycle of the same allocation-free core
/// the simulator and `drive` use and returns the commanded joints (rad).
#[pyclass(module = "outerloop._native")]
pub(crate) struct Law {
    inner: Mutex<Stepper>,
    name: String,
    cycle_ns: i64,
    q0: Joints,
    spec: Py<PyAny>,
}

#[pymethods]
impl Law {
    #[new]
    #[pyo3(signature = (path = None, json = None, index = None, name = None, spec = None, drive = None))]
    fn new(
        py: Python<'_>,
        path: Option<std::path::PathBuf>,
        json: Option<String>,
        index: Option<usize>,
        name: Option<String>,
        spec: Option<String>,
        drive: Option<std::path::PathBuf>,
    ) -> PyResult<Self> {
        let src = Source::new(path, json)?;
        let built = py
            .detach(|| -> anyhow::Result<_> {
                // A drive config's law, built as `drive` builds it (its files, the robot's world).
                if let Some(config) = &drive {
                    let setup = outerloop_cli::drive::DriveSetup::load(
                        config,
                        outerloop_cli::sim::simulated_world,
                    )?;
                    let cell = &setup.resolved.cell;
                    return Ok((
                        setup.build_law()?,
                        setup.cfg.law.clone(),
                        cell.plant.cycle_ns,
                        cell.q0,
                        setup.spec().clone(),
                    ));
                }
                use outerloop_sim::prelude::*;
                let edits = match &spec {
                    Some(j) => {
                        let v: serde_json::Value = serde_json::from_str(j)?;
                        let t = toml::Value::try_from(&v)
                            .map_err(|e| anyhow::anyhow!("law spec: has no TOML form ({e})"))?;
                        vec![("law".to_owned(), toml::Value::Array(vec![t]))]
                    }
                    None => Vec::new(),
                };
                let l = src.load(&edits)?;
                let b = l.scenario.build(&l.file)?;
                let laws = &l.scenario.law;
                if laws.is_empty() {
                    anyhow::bail!("{}: the scenario lists no [[law]]", l.file);
                }
                let i = match (&name, index) {
                    (Some(n), _) => laws
                        .iter()
                        .position(|x| &x.display_name() == n)
                        .ok_or_else(|| {
                            let have: Vec<String> = laws.iter().map(|x| x.display_name()).collect();
                            anyhow::anyhow!(
                                "{}: no law named \"{n}\" (the scenario has: {})",
                                l.file,
                                have.join(", ")
                            )
                        })?,
                    (None, Some(i)) if i >= laws.len() => anyhow::bail!(
                        "{}: law index {i}: the scenario has {} laws",
                        l.file,
                        laws.len()
                    ),
                    (None, i) => i.unwrap_or(0),
                };
                let law = laws[i].build(
                    &l.scenario,
                    &b.sim,
                    b.reference,
                    &l.file,
                    &format!("law[{i}]"),
                )?;
                Ok((
                    law,
                    laws[i].display_name(),
                    b.sim.plant.cycle_ns,
                    b.sim.q0,
                    laws[i].clone(),
                ))
            })
            .map_err(err)?;
        let (law, name, cycle_ns, q0, spec) = built;
        Ok(Law {
            inner: Mutex::new(Stepper {
                law,
                out: CycleOutput::default(),
                samples: Vec::with_capacity(MAX_SAMPLES_PER_STEP),
                k: 0,
                started: false,
                last_t_ns: i64::MIN,
            }),
            name,
            cycle_ns,
            q0,
            // As the flat `[[law]]` table: its fields only, the unset (None) ones left out, so
            // the dict is a spec again.
            spec: to_py(
                py,
                &toml::Value::Table(outerloop_spec::laws::flat::to_flat(&spec)),
            )?,
        })
    }

    /// The law's name (as in summaries and logs).
    #[getter]
    fn name(&self) -> &str {
        &self.name
    }

    /// The scenario's control cycle, ns.
    #[getter]
    fn cycle_ns(&self) -> i64 {
        self.cycle_ns
    }

    /// The scenario's start joints, rad.
    #[getter]
    fn start_joints<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.q0.to_vec().into_pyarray(py)
    }

    /// The law's spec as resolved (every default filled in), a dict.
    #[getter]
    fn spec(&self, py: Python<'_>) -> Py<PyAny> {
        self.spec.clone_ref(py)
    }

    /// Prepares a run from joints `q0` (rad) at `t0_ns` (eq. 2: `x_c(0) = x_a(0)`); the next
    /// `step` is cycle 0.
    #[pyo3(signature = (q0 = None, t0_ns = 0))]
    fn reset(
        &self,
        q0: Option<PyArrayLike1<'_, f64, AllowTypeChange>>,
        t0_ns: i64,
    ) -> PyResult<()> {
        let q0 = match q0 {
            Some(q) => joints("q0", &q)?,
            None => self.q0,
        };
        let mut s = self.inner.lock().expect("law lock");
        s.law.reset(&q0, t0_ns).map_err(err)?;
        s.k = 0;
        s.started = true;
        s.last_t_ns = i64::MIN;
        Ok(())
    }

    /// One control cycle at `t_ns` with the robot's measured joints `actual_joints` (rad, or
    /// None where the interface reports none) and the samples arrived since the last cycle;
    /// returns the commanded joints (rad). Without a `reset` first, the run starts here (from
    /// `actual_joints`, or the scenario's start joints).
    #[pyo3(signature = (actual_joints, t_ns, samples = Vec::new()))]
    fn step<'py>(
        &self,
        py: Python<'py>,
        actual_joints: Option<PyArrayLike1<'py, f64, AllowTypeChange>>,
        t_ns: i64,
        samples: Vec<PyRef<'py, Sample>>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = actual_joints
            .map(|q| joints("actual_joints", &q))
            .transpose()?;
        if samples.len() > MAX_SAMPLES_PER_STEP {
            return Err(err(anyhow::anyhow!(
                "step: {} samples in one cycle (at most {MAX_SAMPLES_PER_STEP})",
                samples.len()
            )));
        }
        let mut guard = self.inner.lock().expect("law lock");
        let s = &mut *guard;
        if !s.started {
            s.law.reset(&q.unwrap_or(self.q0), t_ns).map_err(err)?;
            s.started = true;
        }
        if t_ns <= s.last_t_ns {
            return Err(err(anyhow::anyhow!(
                "step: t_ns = {t_ns} is not after the previous cycle's {}",
                s.last_t_ns
            )));
        }
        s.samples.clear();
        for x in &samples {
            let arrival = x.arrival_ns.unwrap_or(t_ns);
            if arrival > t_ns || x.capture_ns > arrival {
                return Err(err(anyhow::anyhow!(
                    "step: a sample captured at {} ns arriving at {arrival} ns cannot be used at t_ns = {t_ns} (capture ≤ arrival ≤ t_ns)",
                    x.capture_ns
                )));
            }
            s.samples.push(SensorSample {
                sensor: x.sensor,
                capture_ns: x.capture_ns,
                arrival_ns: arrival,
                reading: x.reading,
            });
        }
        let input = CycleInput {
            k: s.k,
            t_ns,
            q_actual: q,
            samples: &s.samples,
        };
        let Stepper { law, out, .. } = s;
        law.step(&input, out).map_err(err)?;
        s.k += 1;
        s.last_t_ns = t_ns;
        Ok(s.out.q_command.to_vec().into_pyarray(py))
    }

    /// The desired flange pose of the last cycle, a 4×4 matrix (m).
    #[getter]
    fn x_desired<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let m = self
            .inner
            .lock()
            .expect("law lock")
            .out
            .x_desired
            .to_homogeneous();
        Array2::from_shape_fn((4, 4), |(i, j)| m[(i, j)]).into_pyarray(py)
    }

    /// Whether the last cycle ran without usable sensor data (on prediction or reference).
    #[getter]
    fn holding(&self) -> bool {
        self.inner.lock().expect("law lock").out.status == Status::Holding
    }

    /// Cycles stepped since the start.
    #[getter]
    fn cycles(&self) -> u64 {
        self.inner.lock().expect("law lock").k
    }

    fn __repr__(&self) -> String {
        format!("Law(\"{}\")", self.name)
    }
}

/// Sends sensor samples to a running `outerloop drive` as OLS1 datagrams (the config's
/// `rsi.sensor_listen` address), from a vision or force process of one's own.
#[pyclass(module = "outerloop._native", frozen)]
pub(crate) struct SensorSender {
    socket: UdpSocket,
    sensor: usize,
    target: std::net::SocketAddr,
}

impl SensorSender {
    fn send(&self, reading: Reading, stamp: Stamp) -> PyResult<usize> {
        let mut buf = [0u8; 512];
        let n = encode(self.sensor, reading, stamp, &mut buf)?;
        self.socket
            .send_to(&buf[..n], self.target)
            .map_err(|e| err(anyhow::anyhow!("sending to {}: {e}", self.target)))
    }
}

/// One OLS1 datagram into `buf`; its length.
fn encode(sensor: usize, reading: Reading, stamp: Stamp, buf: &mut [u8]) -> PyResult<usize> {
    SensorMessage {
        sensor,
        stamp,
        reading,
    }
    .encode(buf)
    .map_err(err)
}

/// A position reading of three finite values (m), or an error naming `what`.
fn position(what: &str, s: &PyArrayLike1<'_, f64, AllowTypeChange>) -> PyResult<Reading> {
    let v: [f64; 3] = finite(what, "values", &s.as_array().to_vec())?;
    Ok(Reading::Position {
        s: Vector3::from(v),
        lookahead: LookAhead::NONE,
    })
}

fn stamp(age_ns: Option<i64>, capture_ipoc_ms: Option<f64>) -> PyResult<Stamp> {
    match (age_ns, capture_ipoc_ms) {
        (Some(a), None) if a >= 0 => Ok(Stamp::Age(a)),
        (Some(a), None) => Err(err(anyhow::anyhow!(
            "age_ns = {a}: the time from capture to sending cannot be negative"
        ))),
        (None, Some(i)) if i.is_finite() && i >= 0.0 => Ok(Stamp::Ipoc(i)),
        (None, Some(i)) => Err(err(anyhow::anyhow!(
            "capture_ipoc_ms = {i}: must be a finite IPOC ≥ 0"
        ))),
        _ => Err(err(anyhow::anyhow!(
            "give age_ns (capture to sending, on the sender's clock) or capture_ipoc_ms, one of them"
        ))),
    }
}

#[pymethods]
impl SensorSender {
    #[new]
    #[pyo3(signature = (address = "127.0.0.1:49153", sensor = 0))]
    fn new(address: &str, sensor: usize) -> PyResult<Self> {
        use std::net::ToSocketAddrs;
        let target = address
            .to_socket_addrs()
            .map_err(|e| err(anyhow::anyhow!("address \"{address}\": {e}")))?
            .next()
            .ok_or_else(|| err(anyhow::anyhow!("address \"{address}\": no such host")))?;
        let local = if target.is_ipv4() {
            "0.0.0.0:0"
        } else {
            "[::]:0"
        };
        let socket =
            UdpSocket::bind(local).map_err(|e| err(anyhow::anyhow!("binding {local}: {e}")))?;
        Ok(SensorSender {
            socket,
            sensor,
            target,
        })
    }

    /// Sends a position reading `s` (3 values, m, sensor frame); returns the bytes sent.
    #[pyo3(signature = (s, *, age_ns = None, capture_ipoc_ms = None))]
    fn send_position(
        &self,
        s: PyArrayLike1<'_, f64, AllowTypeChange>,
        age_ns: Option<i64>,
        capture_ipoc_ms: Option<f64>,
    ) -> PyResult<usize> {
        self.send(
            position("send_position: s", &s)?,
            stamp(age_ns, capture_ipoc_ms)?,
        )
    }

    /// Sends a force/torque reading `[fx, fy, fz, tx, ty, tz]` (N, N·m).
    #[pyo3(signature = (w, *, age_ns = None, capture_ipoc_ms = None))]
    fn send_wrench(
        &self,
        w: PyArrayLike1<'_, f64, AllowTypeChange>,
        age_ns: Option<i64>,
        capture_ipoc_ms: Option<f64>,
    ) -> PyResult<usize> {
        let v: [f64; 6] = finite("send_wrench: w", "values", &w.as_array().to_vec())?;
        self.send(
            Reading::Wrench(Vec6::from(v)),
            stamp(age_ns, capture_ipoc_ms)?,
        )
    }

    /// Sends "saw nothing" (a lost detection).
    #[pyo3(signature = (*, age_ns = None, capture_ipoc_ms = None))]
    fn send_lost(&self, age_ns: Option<i64>, capture_ipoc_ms: Option<f64>) -> PyResult<usize> {
        self.send(Reading::Lost, stamp(age_ns, capture_ipoc_ms)?)
    }

    /// The datagram `send_position` would send (for logs and tests).
    #[staticmethod]
    #[pyo3(signature = (s, *, sensor = 0, age_ns = None, capture_ipoc_ms = None))]
    fn format_position(
        s: PyArrayLike1<'_, f64, AllowTypeChange>,
        sensor: usize,
        age_ns: Option<i64>,
        capture_ipoc_ms: Option<f64>,
    ) -> PyResult<String> {
        let mut buf = [0u8; 512];
        let n = encode(
            sensor,
            position("format_position: s", &s)?,
            stamp(age_ns, capture_ipoc_ms)?,
            &mut buf,
        )?;
        Ok(String::from_utf8_lossy(&buf[..n]).into_owned())
    }

    /// The address the samples go to.
    #[getter]
    fn address(&self) -> String {
        self.target.to_string()
    }
}
