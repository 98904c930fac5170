//! `outerloop certify`: each law's certificate and plant margins.

use std::path::Path;

use super::{Loaded, load, simulated_world};
use anyhow::{Result, bail};
use outerloop::stability::PlantModel;
use outerloop_sim::prelude::*;
use outerloop_spec::cell::Cell;
use outerloop_spec::laws::{LawSpec, Prepared};

/// One law's certificate as `certify --json` prints it (SI units; `null` where not known).
#[derive(serde::Serialize)]
pub struct CertificateJson {
    /// The law's name.
    pub law: String,
    /// Spectral radius of the linear loop (below 1: stable), for a fixed linear law.
    pub spectral_radius: Option<f64>,
    /// Whether the law is certified stable on the plant.
    pub stable: bool,
    /// Smallest calibration gain κ̂ (eq. 13) the certificate keeps stable.
    pub kappa_min: Option<f64>,
    /// Largest κ̂ the certificate keeps stable (finite values only).
    pub kappa_max: Option<f64>,
    /// Extra sensor delay the loop stays stable under, ms.
    pub delay_margin_ms: Option<f64>,
    /// Why there is no certificate, or what it assumes.
    pub note: Option<String>,
    /// The plant dead times (cycles) the law stays stable on, `[min, max]`.
    pub dead_time_cycles: Option<(usize, usize)>,
    /// The factors on the plant's lags the law stays stable under, `[min, max]`.
    pub lag_factor: Option<(f64, f64)>,
    /// A switching predictor's small-gain loop gain (`stable` when below 1).
    pub switched_loop_gain: Option<f64>,
    /// The candidate with that gain.
    pub switched_worst_candidate: Option<String>,
}

/// A law's certificate and its plant margins.
pub type Certified = (
    outerloop_spec::certify::LawCertificate,
    Option<outerloop_spec::certify::PlantMargins>,
);

impl CertificateJson {
    /// The row of one certified law.
    pub fn of((c, m): &Certified) -> Self {
        CertificateJson {
            dead_time_cycles: m.map(|m| m.dead_time_cycles),
            lag_factor: m.map(|m| m.lag_factor),
            law: c.law.clone(),
            spectral_radius: c.certificate.map(|k| k.spectral_radius),
            stable: c.certified(),
            kappa_min: c
                .certificate
                .and_then(|k| k.kappa_min)
                .or(c.switched.as_ref().and_then(|k| k.kappa_min)),
            kappa_max: c
                .certificate
                .and_then(|k| k.kappa_max)
                .or(c.switched.as_ref().and_then(|k| k.kappa_max))
                .filter(|v| v.is_finite()),
            switched_loop_gain: c.switched.as_ref().map(|k| k.loop_gain),
            switched_worst_candidate: c.switched.as_ref().map(|k| k.worst_candidate.clone()),
            delay_margin_ms: c
                .certificate
                .and_then(|k| k.delay_margin_ms)
                .or(c.switched.as_ref().and_then(|k| k.delay_margin_ms)),
            note: c.note.clone(),
        }
    }
}

/// Whether the file at `file` is a drive config rather than a scenario: it names its cell
/// (`scenario = "…"`) and one law by name (`law = "…"`), or has `[rsi]`. A drive config without
/// `[rsi]` is still one, and its error says what is missing (parsed as a scenario it would say
/// "expected a sequence").
fn is_drive_config(text: &str) -> bool {
    toml::from_str::<toml::Table>(text)
        .map(|t| {
            t.contains_key("rsi")
                || t.get("law").is_some_and(toml::Value::is_str)
                || t.get("scenario").is_some_and(toml::Value::is_str)
        })
        .unwrap_or(false)
}

/// Whether `text` (a scenario or a drive config) has a `[limits]` table.
fn has_limits(text: &str) -> bool {
    toml::from_str::<toml::Table>(text).is_ok_and(|t| t.contains_key("limits"))
}

/// What a scenario's certification shows of each law besides its certificate (the
/// `--candidates` listing).
type EachLaw<'a> = &'a mut dyn FnMut(&LawSpec, &Prepared, &Cell, PlantModel);

/// Every law of a scenario certified on its simulated plant, with its plant margins and as
/// prepared, handing each to `each` before its certificate.
fn certify_prepared(l: &Loaded, each: EachLaw<'_>) -> Result<Vec<(Certified, Prepared)>> {
    let built = l.scenario.build(&l.file)?;
    if l.scenario.law.is_empty() {
        bail!("{}: the scenario lists no [[law]]", l.file);
    }
    let plant = outerloop_sim::certify::plant_model(&built.sim.plant);
    let cell = built.sim.cell();
    let mut certs = Vec::new();
    for (i, spec) in l.scenario.law.iter().enumerate() {
        let prepared = spec.prepare_on(&l.scenario, &built.sim, &l.file, &format!("law[{i}]"))?;
        each(spec, &prepared, &cell, plant);
        let cert = outerloop_sim::certify::certify_law(spec, &prepared, &cell, plant);
        let margins = outerloop_sim::certify::plant_margins(spec, &prepared, &cell, plant);
        certs.push(((cert, margins), prepared));
    }
    Ok(certs)
}

/// Longest simulated run of the check from the cell's start, s.
const FROM_START_S: f64 = 10.0;

/// What the simulation of the cell from its own start says of a certified κ̂ range: the
/// certificate is the loop linearised at rest, and leaves out the start-up transient and the
/// plant's speed and acceleration limits (issue 29: a certified κ̂ of 2.4 diverged from the
/// cell's start).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FromStart {
    /// The law at its own κ̂ stays stable from the cell's start.
    pub own_kappa_stable: bool,
    /// The κ̂ range within the certified one whose runs stayed stable (each side bisected to
    /// 0.1 %), when the law's own κ̂ does.
    pub kappa_range: Option<(f64, f64)>,
    /// The simulated time, s.
    pub duration_s: f64,
}

impl FromStart {
    /// One line for `certify`, against the certified range `certified`.
    fn describe(&self, kappa: f64, certified: (f64, f64)) -> String {
        let head = format!(
            "from the cell's start (simulated {:.0} s, start-up and the plant's speed and acceleration limits included):",
            self.duration_s
        );
        match self.kappa_range {
            None => format!(
                "{head} NOT stable at the law's own κ̂ = {kappa:.3} — the certificate holds for small signals only"
            ),
            Some((lo, hi)) if lo <= certified.0 && hi >= certified.1 => {
                format!("{head} stable over the whole certified κ̂ range")
            }
            Some((lo, hi)) => format!(
                "{head} stable for κ̂ in [{lo:.3}, {hi:.3}]; the rest of the certified range holds for small signals only"
            ),
        }
    }
}

/// The check from the cell's start of law `i` (`spec` as `prepared`), within the certified κ̂
/// range `certified`: its own κ̂, then each side of the range bisected.
fn from_start(
    l: &Loaded,
    i: usize,
    spec: &LawSpec,
    prepared: &Prepared,
    certified: (f64, f64),
) -> Result<FromStart> {
    let mut short = l.scenario.clone();
    short.duration_s = short.duration_s.min(FROM_START_S);
    let built = short.build(&l.file)?;
    let world = outerloop_sim::prepare::SimWorld {
        scenario: &short,
        sim: &built.sim,
    };
    let cell = built.sim.cell();
    let field = format!("law[{i}]");
    let stable = |kappa: f64| -> Result<bool> {
        let mut k = spec.clone();
        if let Some(s) = k.sensing_mut() {
            s.kappa = kappa;
        }
        let mut law =
            k.build_prepared(prepared, &cell, built.reference, &world, &l.file, &field)?;
        Ok(built.sim.run(law.as_mut()).summary.stable)
    };
    let own = spec.sensing().map_or(1.0, |s| s.kappa);
    let duration_s = short.duration_s;
    if !stable(own)? {
        return Ok(FromStart {
            own_kappa_stable: false,
            kappa_range: None,
            duration_s,
        });
    }
    let (lo, hi) = certified;
    let bisect = |good: f64, bad: f64| outerloop::certify::bisect(good, bad, &stable);
    let hi = if hi <= own || stable(hi)? {
        hi
    } else {
        bisect(own, hi)?
    };
    let lo = if lo >= own || lo <= 0.0 || stable(lo)? {
        lo
    } else {
        bisect(own, lo)?
    };
    Ok(FromStart {
        own_kappa_stable: true,
        kappa_range: Some((lo, hi)),
        duration_s,
    })
}

/// The certified κ̂ range of a certificate, if finite and the law certified.
fn certified_range(c: &outerloop_spec::certify::LawCertificate) -> Option<(f64, f64)> {
    if !c.certified() {
        return None;
    }
    let (lo, hi) = c
        .certificate
        .and_then(|k| k.kappa_min.zip(k.kappa_max))
        .or(c
            .switched
            .as_ref()
            .and_then(|k| k.kappa_min.zip(k.kappa_max)))?;
    hi.is_finite().then_some((lo, hi))
}

/// The certificates of a file — a scenario's laws (each handed to `each` as prepared, and each
/// certified one checked from the cell's start) or a drive config's one law on the loop model
/// it drives with — the plant they are for, and whether the file has a `[limits]` table (which
/// no certificate models).
fn certify_all(
    file: &Path,
    each: EachLaw<'_>,
) -> Result<(Vec<Certified>, String, bool, FromStarts)> {
    let text = outerloop_sim::input::read_text(file, outerloop_sim::input::Kind::Scenario)
        .map_err(anyhow::Error::msg)?;
    let limits = has_limits(&text);
    if is_drive_config(&text) {
        // A drive config's certificate is on the robot's loop model: no start to run.
        let setup = crate::drive::DriveSetup::load(file, simulated_world)?;
        let (c, plant) = setup.certificate(file)?;
        let m = setup.margins(file)?;
        Ok((vec![(c, m)], plant, limits, vec![None]))
    } else {
        let (certs, starts) = certify_from_start(&load(Some(file))?, each)?;
        Ok((
            certs,
            "the scenario's simulated plant".to_owned(),
            limits,
            starts,
        ))
    }
}

/// A scenario's certificates, each certified law checked from the cell's start too (with the
/// law's own κ̂).
pub type FromStarts = Vec<Option<(FromStart, f64)>>;

/// [`certify_prepared`] with each certified law's check from the cell's start.
fn certify_from_start(l: &Loaded, each: EachLaw<'_>) -> Result<(Vec<Certified>, FromStarts)> {
    let prepared = certify_prepared(l, each)?;
    let mut starts = Vec::new();
    for (i, ((c, _), p)) in prepared.iter().enumerate() {
        let spec = &l.scenario.law[i];
        starts.push(match certified_range(c) {
            Some(r) => Some((
                from_start(l, i, spec, p, r)?,
                spec.sensing().map_or(1.0, |s| s.kappa),
            )),
            None => None,
        });
    }
    Ok((prepared.into_iter().map(|(c, _)| c).collect(), starts))
}

/// The rows `certify --json` prints: each certificate and its check from the cell's start
/// (`from_start`, null where there is none).
fn json_rows(certs: &[Certified], starts: &FromStarts) -> Result<Vec<serde_json::Value>> {
    certs
        .iter()
        .zip(starts)
        .map(|(c, s)| {
            let mut v = serde_json::to_value(CertificateJson::of(c))?;
            v["from_start"] = serde_json::to_value(s.map(|(f, _)| f))?;
            Ok(v)
        })
        .collect()
}

/// What `outerloop certify --json` prints for a scenario (its laws checked from the cell's
/// start too) — for the Python package.
pub fn certify_scenario_json(l: &Loaded) -> Result<Vec<serde_json::Value>> {
    let (certs, starts) = certify_from_start(l, &mut |_, _, _, _| {})?;
    json_rows(&certs, &starts)
}

/// What `outerloop certify --json FILE` prints (a scenario or a drive config).
pub fn certify_file_json(file: &Path) -> Result<Vec<serde_json::Value>> {
    let (certs, _, _, starts) = certify_all(file, &mut |_, _, _, _| {})?;
    json_rows(&certs, &starts)
}

/// `outerloop certify FILE`.
pub fn certify(file: &Path, json: bool, candidates: bool) -> Result<()> {
    let mut each = |spec: &LawSpec, prepared: &Prepared, cell: &Cell, plant: PlantModel| {
        if candidates && !json {
            print_candidates(spec, prepared, cell, plant);
        }
    };
    let (certs, plant, limits, starts) = certify_all(file, &mut each)?;
    if json {
        let rows = json_rows(&certs, &starts)?;
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        println!("{}: linear loop on {plant}", file.display());
        let w = certs
            .iter()
            .map(|(c, _)| c.law.chars().count())
            .max()
            .unwrap_or(4)
            .max(4);
        for (i, (c, m)) in certs.iter().enumerate() {
            println!("  {:<w$}  {}", c.law, c.describe());
            if let Some(m) = m {
                println!("  {:<w$}  plant margins: {}", "", m.describe());
            }
            if let (Some((s, kappa)), Some(r)) = (&starts[i], certified_range(c)) {
                println!("  {:<w$}  {}", "", s.describe(*kappa, r));
            }
        }
        if limits {
            println!(
                "note: the certificate leaves out the [limits] (step cap, speed and acceleration shaping): where they act in normal operation they add lag; `outerloop run` the cell's scenario with the same [limits] to see how often they act and whether the law stays stable"
            );
        }
    }
    Ok(())
}

/// `certify --candidates`: a switching law's candidates, each certified alone.
fn print_candidates(spec: &LawSpec, prepared: &Prepared, cell: &Cell, plant: PlantModel) {
    if let Ok(v) = outerloop_spec::certify::candidate_verdicts(spec, prepared, cell, plant) {
        println!("{}: each candidate alone", spec.display_name());
        for (name, r) in v {
            match r {
                Ok(k) => println!(
                    "  {name:<12} loop gain {:.3}: {}",
                    k.loop_gain,
                    if k.stable { "stable" } else { "NOT CERTIFIED" }
                ),
                Err(why) => println!("  {name:<12} {why}"),
            }
        }
    }
}
