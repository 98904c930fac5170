//! `outerloop suite`: runs the accuracy suite ([`outerloop_sim::suite`]) and writes its table,
//! CSV, JSON and ratio plot.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::{Context, Result};
use outerloop_sim::runner::Verdict;
use outerloop_sim::suite::{self, FamilyResult, LawResult};

use crate::plot::{self, Ratios};

/// An RMS error in mm, or the verdict where the run was not stable.
fn cell(l: &LawResult) -> String {
    match l.verdict {
        Verdict::Stable if l.rms_m.is_finite() => format!("{:.3}", l.rms_m * 1e3),
        v => v.as_str().to_owned(),
    }
}

fn ratio(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2}")
    } else {
        "–".into()
    }
}

/// The markdown table: RMS error per law (mm) and the ratios per family.
pub fn table(rs: &[FamilyResult]) -> String {
    let names: Vec<String> = rs
        .first()
        .map(|r| r.laws.iter().map(|l| l.law.clone()).collect())
        .unwrap_or_default();
    let mut t = String::new();
    let _ = writeln!(
        t,
        "| family | {} | PD K_p/K_d (eval) | R1 | R2 | ÷ floor | eq. 19 transfer |",
        names.join(" | ")
    );
    let _ = writeln!(t, "|---|{}---|---|---|---|---|", "---|".repeat(names.len()));
    for r in rs {
        let cells: Vec<String> = r.laws.iter().map(cell).collect();
        let gains = r
            .laws
            .iter()
            .find(|l| l.law == "pd-eval")
            .and_then(|l| l.gains)
            .map_or("–".into(), |(p, d)| format!("{p:.3}/{d:.3}"));
        let _ = writeln!(
            t,
            "| {} | {} | {gains} | {} | {} | {} | {} |",
            r.family,
            cells.join(" | "),
            ratio(r.r1()),
            ratio(r.r2()),
            ratio(r.to_floor()),
            ratio(r.transfer())
        );
    }
    t
}

/// A pass's RMS error in mm, or `–` (no path, or not stable).
fn pass_cell(l: &LawResult, v: f64) -> String {
    if l.verdict == Verdict::Stable && v.is_finite() {
        format!("{:.3}", v * 1e3)
    } else {
        "–".into()
    }
}

/// The markdown table of the first and the later passes of the laws that differ there.
pub fn pass_table(rs: &[FamilyResult]) -> String {
    const LAWS: [&str; 6] = [
        "pd-eval",
        suite::RECOMMENDED,
        "adaptive-eq19+ff",
        "map+ff",
        "adaptive-map+ff",
        "oracle",
    ];
    let mut t = String::from("| family |");
    for l in LAWS {
        let _ = write!(t, " {l} first | {l} later |");
    }
    let _ = writeln!(t, " map+ff later / pd-eval later |");
    let _ = writeln!(t, "|---|{}---|", "---|---|".repeat(LAWS.len()));
    for r in rs {
        let _ = write!(t, "| {} |", r.family);
        let find = |name: &str| r.laws.iter().find(|l| l.law == name);
        for name in LAWS {
            match find(name) {
                Some(l) => {
                    let _ = write!(
                        t,
                        " {} | {} |",
                        pass_cell(l, l.first_pass_rms_m),
                        pass_cell(l, l.later_passes_rms_m)
                    );
                }
                None => t.push_str(" – | – |"),
            }
        }
        let later = |name: &str| {
            find(name)
                .filter(|l| l.verdict == Verdict::Stable)
                .map_or(f64::NAN, |l| l.later_passes_rms_m)
        };
        let _ = writeln!(t, " {} |", ratio(later("map+ff") / later("pd-eval")));
    }
    t
}

/// Runs the suite and writes `out/suite.{md,csv,json,png,svg}`.
pub fn run(out: &Path, only: Option<&[String]>) -> Result<()> {
    let started = std::time::Instant::now();
    let rs = suite::run(only, &suite::Settings::default())?;
    crate::out_dir(out)?;
    let goals = suite::goals(&rs);
    let mut md = format!(
        "# Accuracy suite (`outerloop suite`, {} families, {} s each)\n\nRMS error after the 2 s start-up, mm, on the evaluated instance (a verdict where the run was not stable). R1 = {} / pd-eval, R2 = {} / oracle, ÷ floor = {} / floor, transfer = eq19+ff-x / eq19+ff.\n\n",
        rs.len(),
        suite::DURATION_S,
        suite::RECOMMENDED,
        suite::RECOMMENDED,
        suite::RECOMMENDED
    );
    md.push_str(&table(&rs));
    md.push_str("\nPer pass: RMS error over the first pass over the contour (from the start-up to the reference's first reversal) and over the later passes, mm.\n\n");
    md.push_str(&pass_table(&rs));
    md.push_str("\n| goal | measured | met |\n|---|---|---|\n");
    for g in &goals {
        let _ = writeln!(
            md,
            "| {} | {} | {} |",
            g.goal,
            g.measured,
            if g.met { "yes" } else { "**no**" }
        );
    }
    println!("{md}");
    let md_path = out.join("suite.md");
    std::fs::write(&md_path, &md).with_context(|| md_path.display().to_string())?;
    let csv_path = out.join("suite.csv");
    let mut w =
        csv::Writer::from_path(&csv_path).with_context(|| csv_path.display().to_string())?;
    w.write_record([
        "family",
        "axis",
        "law",
        "rms_mm",
        "max_mm",
        "verdict",
        "kp",
        "kd",
        "first_pass_mm",
        "later_passes_mm",
    ])?;
    for r in &rs {
        for l in &r.laws {
            let (kp, kd) = l.gains.map_or((String::new(), String::new()), |(p, d)| {
                (p.to_string(), d.to_string())
            });
            w.write_record([
                r.family.clone(),
                r.axis.clone(),
                l.law.clone(),
                format!("{:.6}", l.rms_m * 1e3),
                format!("{:.6}", l.max_m * 1e3),
                l.verdict.as_str().to_owned(),
                kp,
                kd,
                format!("{:.6}", l.first_pass_rms_m * 1e3),
                format!("{:.6}", l.later_passes_rms_m * 1e3),
            ])?;
        }
    }
    w.flush()?;
    let json_path = out.join("suite.json");
    std::fs::write(
        &json_path,
        serde_json::to_string_pretty(&serde_json::json!({ "families": rs, "goals": goals }))?,
    )
    .with_context(|| json_path.display().to_string())?;
    let families: Vec<String> = rs.iter().map(|r| r.family.clone()).collect();
    let series = |label: &str, f: fn(&FamilyResult) -> f64| Ratios {
        label: label.into(),
        values: rs.iter().map(f).collect(),
    };
    plot::write_ratios(
        out,
        "suite",
        &format!(
            "{} against the tuned PD (R1), the oracle (R2) and the causal floor",
            suite::RECOMMENDED
        ),
        &families,
        &[
            series(
                "R1 = recommended / PD tuned on the evaluated instance",
                FamilyResult::r1,
            ),
            series("R2 = recommended / oracle (eq. 20)", FamilyResult::r2),
            series(
                "recommended / causal floor (eq. 19 in-sample)",
                FamilyResult::to_floor,
            ),
            series(
                "eq. 19 fitted on Fig. 5 class / on the family",
                FamilyResult::transfer,
            ),
        ],
        &[0.6, 0.9, 1.25],
    )?;
    println!(
        "wrote {}, suite.csv, suite.json, suite.png, suite.svg ({:.0} s)",
        md_path.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
