//! The accuracy suite: scenario families spanning the axes a task varies along (shape of the
//! sensed path, speed, delay, noise, losses with jitter, control cycle), each law evaluated on
//! an instance that nothing was fitted or tuned on.
//!
//! Every family has two instances of the same kind: a *fitting* instance (its own contour seed
//! and noise seed) and an *evaluated* one (others). The laws, all measured on the evaluated
//! instance:
//!
//! - `pd-paper`: eq. 1 at the paper's gains (K_p = 0.3, K_d = 0.2);
//! - `pd-fit`: eq. 1 with the gains of a refined grid search on the fitting instance;
//! - `pd-eval`: the same search on the evaluated instance itself, an upper bound of what any
//!   PD tuning could reach (R1's reference);
//! - `eq6`: eq. 6 with order-zero hold;
//! - `eq19+ff`: the paper's law, eq. 6 + eq. 19 (n_p = 10) + eq. 15, eq. 19 fitted on the
//!   fitting instance;
//! - `eq19+ff-x`: the same with eq. 19 fitted on the Fig. 5 contour class (harmonics) under this
//!   family's cell: how a fit carries over between shapes;
//! - `adaptive+ff`: the recommended causal law, eq. 6 + `predictor = "adaptive"` + eq. 15, with
//!   nothing fitted on any path (certified under switching);
//! - `adaptive-eq19+ff`: the first recommended bank, `adaptive+ff` with eq. 19 adapted online
//!   among its candidates (not certified): what certifying the recommended law cost;
//! - `map+ff`: eq. 6 + `predictor = "map"` + eq. 15, the contour mapped over the reference's
//!   path from what the sensor saw (`adaptive` where the map has nothing yet): for a task whose
//!   contour is known to be static;
//! - `adaptive-map+ff`: `adaptive+ff` with the map as one more candidate of its bank, judged
//!   like the others (`predictor = "adaptive-map"`);
//! - `floor`: eq. 6 + eq. 19 fitted in-sample on the evaluated instance + eq. 15, the best a
//!   fixed linear extrapolator could do (causal, but with hindsight of the path's statistics);
//! - `oracle`: eq. 20 with the true path + eq. 15 (not causal).
//!
//! Every law's error is also given per pass: over the first pass over the contour (to the
//! reference's first reversal after the start-up) and over the later ones.
//!
//! The feedforward is identified once per family on its simulated cell, as `feedforward =
//! "identify"` does. A law counts only with the verdict `stable`; any other verdict gives it an
//! infinite error in the ratios.

use rayon::prelude::*;
use serde::Serialize;

use crate::error::ScenarioError;
use crate::laws::{
    DesiredSpec, Eq19Spec, FeedforwardSpec, IdentifySpec, LawSpec, PdSpec, PredictorKind,
    PredictorSpec, Prepared, sensor_model,
};
use crate::prepare::{Prepare, SimWorld};
use crate::runner::{LogRow, RunResult, Summary, Verdict};
use crate::scenario::{Built, Scenario, ScenarioExt};
use outerloop::reference::Reference;

/// A family of scenarios: the Fig. 5 cell with one axis changed.
#[derive(Debug, Clone, Copy)]
pub struct Family {
    /// Short name.
    pub name: &'static str,
    /// The axis it varies: shape, speed, delay, noise, loss, cycle or combined.
    pub axis: &'static str,
    /// What differs from the Fig. 5 cell.
    pub what: &'static str,
    set: fn(&mut Scenario),
}

/// Which instance of a family.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The instance gains and eq. 19 are fitted on.
    Fit,
    /// The instance every law is measured on.
    Eval,
}

fn rough(s: &mut Scenario) {
    let e = &mut s.environment;
    (e.min_wavelength_m, e.max_wavelength_m) = (0.1, 1.0);
    (e.smoothness, e.components, e.amplitude_m) = (0.0, 12, 0.02);
}

/// The families, in the order of the table. A data table (one literal per family, 17), so
/// longer than a function should be.
pub fn families() -> Vec<Family> {
    vec![
        Family {
            name: "fig5",
            axis: "shape",
            what: "the Fig. 5 cable class: 6 harmonics, 0.3–3 m, ±30 mm",
            set: |_| {},
        },
        Family {
            name: "sine",
            axis: "shape",
            what: "one sinusoid, wavelength 0.4–1.2 m, ±30 mm",
            set: |s| {
                let e = &mut s.environment;
                (e.components, e.min_wavelength_m, e.max_wavelength_m) = (1, 0.4, 1.2);
            },
        },
        Family {
            name: "triangle",
            axis: "shape",
            what: "triangle wave with corners, wavelength 0.4–1.2 m, ±20 mm",
            set: |s| {
                let e = &mut s.environment;
                e.shape = "triangle".into();
                (e.amplitude_m, e.min_wavelength_m, e.max_wavelength_m) = (0.02, 0.4, 1.2);
            },
        },
        Family {
            name: "steps",
            axis: "shape",
            what: "16 mm steps 0.25–0.6 m apart",
            set: |s| {
                let e = &mut s.environment;
                e.shape = "steps".into();
                (e.step_m, e.amplitude_m) = (0.016, 0.024);
                (e.min_wavelength_m, e.max_wavelength_m) = (0.25, 0.6);
            },
        },
        Family {
            name: "rough",
            axis: "shape",
            what: "rough contour: 12 harmonics, white in 0.1–1 m, ±20 mm",
            set: rough,
        },
        Family {
            name: "line",
            axis: "shape",
            what: "a straight line (normal within ±3°), path ±10°",
            set: |s| {
                s.environment.shape = "line".into();
                (s.reference.angle_min_deg, s.reference.angle_max_deg) = (-10.0, 10.0);
            },
        },
        Family {
            name: "speed-0.1",
            axis: "speed",
            what: "0.1 m/s",
            set: |s| s.reference.speed_m_s = 0.1,
        },
        Family {
            name: "speed-0.5",
            axis: "speed",
            what: "0.5 m/s",
            set: |s| s.reference.speed_m_s = 0.5,
        },
        Family {
            name: "speed-1.0",
            axis: "speed",
            what: "1.0 m/s",
            set: |s| s.reference.speed_m_s = 1.0,
        },
        Family {
            name: "delay-0",
            axis: "delay",
            what: "no processing delay, no jitter",
            set: |s| (s.sensor[0].delay_ms, s.sensor[0].jitter_ms) = (0.0, 0.0),
        },
        Family {
            name: "delay-60",
            axis: "delay",
            what: "60 ± 2 ms processing delay",
            set: |s| s.sensor[0].delay_ms = 60.0,
        },
        Family {
            name: "delay-120",
            axis: "delay",
            what: "120 ± 2 ms",
            set: |s| s.sensor[0].delay_ms = 120.0,
        },
        Family {
            name: "delay-240",
            axis: "delay",
            what: "240 ± 2 ms",
            set: |s| s.sensor[0].delay_ms = 240.0,
        },
        Family {
            name: "noise-2mm",
            axis: "noise",
            what: "2 mm measurement noise (declared)",
            set: |s| s.sensor[0].noise_std = 0.002,
        },
        Family {
            name: "loss-jitter",
            axis: "loss",
            what: "30 % lost detections, ±10 ms jitter",
            set: |s| (s.sensor[0].loss_probability, s.sensor[0].jitter_ms) = (0.3, 10.0),
        },
        Family {
            name: "cycle-4ms",
            axis: "cycle",
            what: "4 ms control cycle (KRC1 lags)",
            set: |s| s.plant.cycle_ms = 4.0,
        },
        Family {
            name: "hard",
            axis: "combined",
            what: "rough contour at 0.5 m/s, 120 ± 10 ms, 1 mm noise, 20 % lost",
            set: |s| {
                rough(s);
                s.reference.speed_m_s = 0.5;
                let c = &mut s.sensor[0];
                (c.delay_ms, c.jitter_ms, c.noise_std, c.loss_probability) =
                    (120.0, 10.0, 0.001, 0.2);
            },
        },
    ]
}

/// Length of every suite run, s.
pub const DURATION_S: f64 = 20.0;

/// How much the suite runs: the run length and the PD search.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// Length of every run, s.
    pub duration_s: f64,
    /// Coarse grid of `K_p`.
    pub kp: Vec<f64>,
    /// Coarse grid of `K_d`.
    pub kd: Vec<f64>,
    /// Refine around the coarse grid's best point.
    pub refine: bool,
}

impl Default for Settings {
    /// The suite as documented: 20 s runs, a 9 × 10 grid refined by 5 × 5.
    fn default() -> Self {
        Settings {
            duration_s: DURATION_S,
            kp: KP.to_vec(),
            kd: KD.to_vec(),
            refine: true,
        }
    }
}

impl Family {
    /// The family's instance for `role`; `index` is the family's position in [`families`]
    /// (it keys the seeds, so that no two families share a path).
    pub fn instance(&self, index: usize, role: Role, duration_s: f64) -> Scenario {
        let mut s = Scenario::paper_cable();
        s.law.clear();
        s.duration_s = duration_s;
        (self.set)(&mut s);
        let i = index as u64;
        let (seed, contour) = match role {
            Role::Fit => (100 + i, 1100 + i),
            Role::Eval => (200 + i, 2200 + i),
        };
        s.name = format!(
            "suite-{}-{}",
            self.name,
            if role == Role::Fit { "fit" } else { "eval" }
        );
        s.seed = seed;
        s.environment.contour_seed = Some(contour);
        s
    }
}

/// One law's result on a family's evaluated instance.
#[derive(Debug, Clone, Serialize)]
pub struct LawResult {
    /// Law name (see the module docs).
    pub law: String,
    /// RMS error after the start-up, m (NaN when the run faulted).
    pub rms_m: f64,
    /// Largest error after the start-up, m.
    pub max_m: f64,
    /// The run's verdict.
    pub verdict: Verdict,
    /// PD gains `(K_p, K_d)` where tuned.
    pub gains: Option<(f64, f64)>,
    /// RMS error over the first pass over the contour (from the start-up to the reference's
    /// first reversal), m; NaN for a reference without a path or a faulted run.
    pub first_pass_rms_m: f64,
    /// RMS error over the later passes (from that reversal on), m: where a law that learns
    /// the contour's shape from what it saw (`map+ff`) can be better than on the first.
    pub later_passes_rms_m: f64,
}

impl LawResult {
    /// The RMS error where the verdict is stable, else infinity.
    pub fn score(&self) -> f64 {
        if self.verdict == Verdict::Stable && self.rms_m.is_finite() {
            self.rms_m
        } else {
            f64::INFINITY
        }
    }
}

/// A family's results.
#[derive(Debug, Clone, Serialize)]
pub struct FamilyResult {
    /// Family name.
    pub family: String,
    /// Its axis.
    pub axis: String,
    /// What differs from Fig. 5.
    pub what: String,
    /// Every law, in the order of the module docs.
    pub laws: Vec<LawResult>,
}

impl FamilyResult {
    /// The score of law `name` (infinity if absent).
    pub fn score(&self, name: &str) -> f64 {
        self.laws
            .iter()
            .find(|l| l.law == name)
            .map_or(f64::INFINITY, LawResult::score)
    }

    /// R1: the recommended law against the PD tuned on the evaluated instance.
    pub fn r1(&self) -> f64 {
        self.score(RECOMMENDED) / self.score("pd-eval")
    }

    /// R2: the recommended law against the oracle.
    pub fn r2(&self) -> f64 {
        self.score(RECOMMENDED) / self.score("oracle")
    }

    /// The recommended law against the causal floor.
    pub fn to_floor(&self) -> f64 {
        self.score(RECOMMENDED) / self.score("floor")
    }

    /// Eq. 19 fitted on the Fig. 5 class against eq. 19 fitted on this family.
    pub fn transfer(&self) -> f64 {
        self.score("eq19+ff-x") / self.score("eq19+ff")
    }

    /// The law for contours passed more than once ([`STATIC_CONTOUR`]) against the PD tuned on
    /// the evaluated instance.
    pub fn static_r1(&self) -> f64 {
        self.score(STATIC_CONTOUR) / self.score("pd-eval")
    }

    /// [`STATIC_CONTOUR`]'s first pass against the recommended law's: infinite where it is not
    /// stable (or absent), 0 where only the recommended law is unstable, NaN where the
    /// reference has no path to pass over.
    pub fn static_first_pass(&self) -> f64 {
        let first = |name: &str| {
            self.laws
                .iter()
                .find(|l| l.law == name)
                .filter(|l| l.verdict == Verdict::Stable)
                .map(|l| l.first_pass_rms_m)
        };
        match (first(STATIC_CONTOUR), first(RECOMMENDED)) {
            (None, _) => f64::INFINITY,
            (Some(m), None) if m.is_nan() => f64::NAN,
            (Some(_), None) => 0.0,
            (Some(m), Some(a)) => m / a,
        }
    }
}

/// The law for a contour passed more than once: the recommended bank with the map as one more
/// candidate (`predictor = "adaptive-map"` + eq. 15; issue 31's goals).
pub const STATIC_CONTOUR: &str = "adaptive-map+ff";

/// The recommended causal law's name.
pub const RECOMMENDED: &str = "adaptive+ff";

fn result(law: &str, r: &RunResult, gains: Option<(f64, f64)>, passes: (f64, f64)) -> LawResult {
    let s = &r.summary;
    LawResult {
        law: law.to_owned(),
        rms_m: s.rms_error_m,
        max_m: s.max_error_m,
        verdict: s.verdict,
        gains,
        first_pass_rms_m: passes.0,
        later_passes_rms_m: passes.1,
    }
}

/// The RMS errors of `rows` over the first pass (start-up to the reference's first reversal
/// after it) and over the later passes; NaN where a part is empty (no path, no reversal).
fn pass_errors(scenario: &Scenario, built: &Built, rows: &[LogRow]) -> (f64, f64) {
    let startup_ns = (scenario.metrics.startup_s * 1e9).round() as i64;
    let path = |t: i64| built.reference.path_position(t);
    // The first instant after the start-up at which the path coordinate turns back: the
    // step against the last step that moved.
    let (mut prev, mut moved) = (None, 0.0);
    let reversal = rows
        .iter()
        .map_while(|r| Some((r.t_ns, path(r.t_ns)?)))
        .find_map(|(t, p)| {
            let step = prev.map_or(0.0, |q| p - q);
            prev = Some(p);
            let turned = t > startup_ns && step * moved < 0.0;
            if step != 0.0 {
                moved = step;
            }
            turned.then_some(t)
        });
    let rms = |from: i64, to: i64| {
        let (sum, n) = rows
            .iter()
            .filter(|r| r.t_ns >= from && r.t_ns < to)
            .fold((0.0, 0usize), |(s, n), r| {
                (s + r.error_m * r.error_m, n + 1)
            });
        if n == 0 {
            f64::NAN
        } else {
            (sum / n as f64).sqrt()
        }
    };
    match reversal {
        Some(t) => (rms(startup_ns, t), rms(t, i64::MAX)),
        None => (f64::NAN, f64::NAN),
    }
}

fn pd(kp: f64, kd: f64) -> LawSpec {
    LawSpec::Pd(PdSpec {
        name: Some("pd".into()),
        kp: [kp; 3],
        kd: [kd; 3],
        ..PdSpec::default()
    })
}

/// Runs `spec` (already prepared) on the instance `built` of `scenario`.
fn run_law(
    scenario: &Scenario,
    built: &Built,
    spec: &LawSpec,
    prepared: &Prepared,
    file: &str,
) -> Result<RunResult, ScenarioError> {
    let world = SimWorld {
        scenario,
        sim: &built.sim,
    };
    let mut law = spec.build_prepared(
        prepared,
        &built.sim.cell(),
        built.reference,
        &world,
        file,
        "law",
    )?;
    Ok(built.sim.run(law.as_mut()))
}

/// PD gains `(K_p, K_d)` and the summary of their run.
pub type Tuned = ((f64, f64), Summary);

/// Coarse grid of the PD search.
const KP: [f64; 9] = [0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.7, 1.0];
const KD: [f64; 10] = [0.0, 0.1, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0, 1.3, 1.7];

/// The PD gains of least RMS error (stable runs only) on `s`: a coarse grid, then a finer one
/// around its best point. Returns the gains and that run's summary.
pub fn tune_pd(s: &Scenario, settings: &Settings, file: &str) -> Result<Tuned, ScenarioError> {
    let built = s.build(file)?;
    let none = Prepared::default();
    let eval = |pts: Vec<(f64, f64)>| -> Result<Vec<Tuned>, ScenarioError> {
        pts.into_par_iter()
            .map(|(kp, kd)| {
                Ok((
                    (kp, kd),
                    run_law(s, &built, &pd(kp, kd), &none, file)?.summary,
                ))
            })
            .collect()
    };
    if settings.kp.is_empty() || settings.kd.is_empty() {
        return Err(ScenarioError {
            file: file.to_owned(),
            field: "settings.kp/kd".into(),
            value: format!("{:?} × {:?}", settings.kp, settings.kd),
            reason: "the PD grid needs at least one value of each".into(),
        });
    }
    let best = |runs: Vec<Tuned>| {
        runs.into_iter()
            .min_by(|a, b| score(&a.1).total_cmp(&score(&b.1)))
            .expect("a non-empty grid")
    };
    let coarse = best(eval(
        settings
            .kp
            .iter()
            .flat_map(|&p| settings.kd.iter().map(move |&d| (p, d)))
            .collect(),
    )?);
    if !settings.refine {
        return Ok(coarse);
    }
    let (p0, d0) = coarse.0;
    let fine: Vec<(f64, f64)> = [0.85, 0.92, 1.0, 1.08, 1.17]
        .iter()
        .flat_map(|&fp| {
            [-0.1, -0.05, 0.0, 0.05, 0.1]
                .iter()
                .map(move |&dd| (p0 * fp, (d0 + dd).max(0.0)))
        })
        .collect();
    let mut runs = eval(fine)?;
    runs.push(coarse);
    Ok(best(runs))
}

fn score(s: &Summary) -> f64 {
    if s.verdict == Verdict::Stable && s.rms_error_m.is_finite() {
        s.rms_error_m
    } else {
        f64::INFINITY
    }
}

/// Runs every law of the module docs on family `index`.
pub fn run_family(
    index: usize,
    f: &Family,
    settings: &Settings,
) -> Result<FamilyResult, ScenarioError> {
    let file = format!("<suite family {}>", f.name);
    let fit = f.instance(index, Role::Fit, settings.duration_s);
    let eval = f.instance(index, Role::Eval, settings.duration_s);
    // The Fig. 5 contour class under this family's cell, for the transfer of eq. 19.
    let mut cross = fit.clone();
    let base = Scenario::paper_cable().environment;
    cross.environment = crate::scenario::EnvironmentSpec {
        contour_seed: Some(3300 + index as u64),
        ..base
    };
    let built = eval.build(&file)?;
    let with_ff_spec = |predictor| DesiredSpec {
        predictor: PredictorSpec::of(predictor),
        feedforward: FeedforwardSpec::Identify(IdentifySpec::default()),
        ..DesiredSpec::default()
    };
    let with_ff = |predictor| LawSpec::Desired(with_ff_spec(predictor));
    let ff = with_ff(PredictorKind::Hold).prepare_on(&eval, &built.sim, &file, "law")?;
    let n_d = ff.inner.as_ref().map_or(0, |p| p.n_d);
    let eq19_fields = Eq19Spec {
        n_p: 10,
        ..Eq19Spec::default()
    };
    let eq19_spec = DesiredSpec {
        n_d,
        predictor: PredictorSpec::Extrapolate(eq19_fields.clone()),
        ..with_ff_spec(PredictorKind::Extrapolate)
    };
    let eq19 = LawSpec::Desired(eq19_spec.clone());
    let model = sensor_model(&built.sim.cell());
    let fitted = |on: &Scenario| -> Result<Prepared, ScenarioError> {
        Ok(Prepared {
            extrapolation: Some(crate::prepare::fit_extrapolation_on(
                &eq19_spec,
                &eq19_fields,
                on,
                &model,
                &file,
                "law",
            )?),
            ..ff.clone()
        })
    };
    // Independent pieces in parallel: the two PD searches and the fixed laws.
    let (pd_fit, pd_eval) = rayon::join(
        || tune_pd(&fit, settings, &file),
        || tune_pd(&eval, settings, &file),
    );
    let (pd_fit, pd_eval) = (pd_fit?, pd_eval?);
    let none = Prepared::default();
    type Job<'a> = (
        &'static str,
        LawSpec,
        Box<dyn Fn() -> Result<Prepared, ScenarioError> + Sync + 'a>,
    );
    let jobs: Vec<Job> = vec![
        ("pd-paper", pd(0.3, 0.2), Box::new(|| Ok(none.clone()))),
        (
            "pd-fit",
            pd(pd_fit.0.0, pd_fit.0.1),
            Box::new(|| Ok(none.clone())),
        ),
        ("eq6", LawSpec::default(), Box::new(|| Ok(none.clone()))),
        ("eq19+ff", eq19.clone(), Box::new(|| fitted(&fit))),
        ("eq19+ff-x", eq19.clone(), Box::new(|| fitted(&cross))),
        (
            RECOMMENDED,
            with_ff(PredictorKind::Adaptive),
            Box::new(|| Ok(ff.clone())),
        ),
        (
            "adaptive-eq19+ff",
            with_ff(PredictorKind::AdaptiveEq19),
            Box::new(|| Ok(ff.clone())),
        ),
        (
            "map+ff",
            with_ff(PredictorKind::Map),
            Box::new(|| Ok(ff.clone())),
        ),
        (
            "adaptive-map+ff",
            with_ff(PredictorKind::AdaptiveMap),
            Box::new(|| Ok(ff.clone())),
        ),
        ("floor", eq19.clone(), Box::new(|| fitted(&eval))),
        (
            "oracle",
            with_ff(PredictorKind::ReferencePath),
            Box::new(|| Ok(ff.clone())),
        ),
    ];
    let mut laws: Vec<LawResult> = jobs
        .par_iter()
        .map(|(name, spec, prep)| {
            let prepared = prep()?;
            let gains = match spec {
                LawSpec::Pd(p) => Some((p.kp[0], p.kd[0])),
                _ => None,
            };
            let r = run_law(&eval, &built, spec, &prepared, &file)?;
            let passes = pass_errors(&eval, &built, &r.rows);
            Ok(result(name, &r, gains, passes))
        })
        .collect::<Result<_, ScenarioError>>()?;
    // The tuned PD once more, for its rows.
    let ((kp, kd), _) = pd_eval;
    let r = run_law(&eval, &built, &pd(kp, kd), &none, &file)?;
    let passes = pass_errors(&eval, &built, &r.rows);
    laws.insert(2, result("pd-eval", &r, Some((kp, kd)), passes));
    Ok(FamilyResult {
        family: f.name.into(),
        axis: f.axis.into(),
        what: f.what.into(),
        laws,
    })
}

/// Runs the families (all, or those whose names are in `only`) in parallel.
pub fn run(
    only: Option<&[String]>,
    settings: &Settings,
) -> Result<Vec<FamilyResult>, ScenarioError> {
    let all = families();
    if let Some(names) = only
        && let Some(n) = names
            .iter()
            .find(|n| !all.iter().any(|f| f.name == n.as_str()))
    {
        return Err(ScenarioError {
            file: "<suite>".into(),
            field: "family".into(),
            value: format!("\"{n}\""),
            reason: format!(
                "no such family (the suite has: {})",
                all.iter().map(|f| f.name).collect::<Vec<_>>().join(", ")
            ),
        });
    }
    all.par_iter()
        .enumerate()
        .filter(|(_, f)| only.is_none_or(|n| n.iter().any(|x| x == f.name)))
        .map(|(i, f)| run_family(i, f, settings))
        .collect()
}

/// A goal of the suite and whether it was met.
#[derive(Debug, Clone, Serialize)]
pub struct Goal {
    /// What is asked.
    pub goal: String,
    /// What was measured.
    pub measured: String,
    /// Met.
    pub met: bool,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

fn worst(rs: &[FamilyResult], f: impl Fn(&FamilyResult) -> f64) -> (f64, String) {
    rs.iter()
        .map(|r| (f(r), r.family.clone()))
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap_or((f64::NAN, String::new()))
}

/// The goals, measured on `rs`.
pub fn goals(rs: &[FamilyResult]) -> Vec<Goal> {
    let m1 = median(rs.iter().map(FamilyResult::r1).collect());
    let (w1, f1) = worst(rs, FamilyResult::r1);
    let (wf, ff) = worst(rs, FamilyResult::to_floor);
    let (wt, ft) = worst(rs, FamilyResult::transfer);
    let ms = median(rs.iter().map(FamilyResult::static_r1).collect());
    let (ws, fs) = worst(rs, FamilyResult::static_r1);
    // Families without a path to pass over (NaN) say nothing about a first pass.
    let (wp, fp) = rs
        .iter()
        .map(|r| (r.static_first_pass(), r.family.clone()))
        .filter(|(v, _)| !v.is_nan())
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .unwrap_or((f64::NAN, String::new()));
    vec![
        Goal {
            goal: "R1 ≤ 0.6 in the median".into(),
            measured: format!("median R1 = {m1:.2}"),
            met: m1 <= 0.6,
        },
        Goal {
            goal: "R1 ≤ 0.9 on every family".into(),
            measured: format!("worst R1 = {w1:.2} ({f1})"),
            met: w1 <= 0.9,
        },
        Goal {
            goal: "within 1.25× of the causal floor on every family".into(),
            measured: format!("worst {wf:.2}× ({ff})"),
            met: wf <= 1.25,
        },
        Goal {
            goal: "eq. 19 fitted on another family within 1.2× of the same-family fit".into(),
            measured: format!("worst {wt:.2}× ({ft}); the recommended law fits nothing on a path"),
            met: wt <= 1.2,
        },
        Goal {
            goal: format!("repeated passes: {STATIC_CONTOUR} ≤ 0.4× the tuned PD in the median"),
            measured: format!("median {ms:.2}"),
            met: ms <= 0.4,
        },
        Goal {
            goal: format!("repeated passes: {STATIC_CONTOUR} ≤ 0.9× the tuned PD on every family"),
            measured: format!("worst {ws:.2} ({fs})"),
            met: ws <= 0.9,
        },
        Goal {
            goal: format!(
                "a single pass: {STATIC_CONTOUR} ≤ 1.02× {RECOMMENDED} (first pass) on every family"
            ),
            measured: format!("worst {wp:.3}× ({fp})"),
            met: wp <= 1.02,
        },
    ]
}
