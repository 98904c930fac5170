//! `outerloop stability`: the textbook characteristic polynomial (eq. 14) per delay, κ, Δt.

use super::sweep::check_flag;
use anyhow::{Result, bail};
use outerloop::stability::{LoopLaw, PlantModel, analyse};

/// Settings of `outerloop stability`.
#[derive(clap::Args)]
pub struct StabilityArgs {
    /// `desired` (eq. 6/13 with the measured pose), `commanded` (eq. 16) or `pd` (eq. 1).
    #[arg(long, default_value = "desired")]
    pub law: String,
    /// PD gain K_p.
    #[arg(allow_hyphen_values = true, long, default_value_t = 0.3)]
    pub kp: f64,
    /// PD gain K_d.
    #[arg(allow_hyphen_values = true, long, default_value_t = 0.2)]
    pub kd: f64,
    /// Eq. 16: k_Δ, cycles.
    #[arg(allow_hyphen_values = true, long, default_value_t = 7)]
    pub k_delta: usize,
    /// Sensor gain error κ (true gain × estimate).
    #[arg(allow_hyphen_values = true, long, default_value_t = 1.0)]
    pub kappa: f64,
    /// Timing error of the assumed sensing instant, ms (assumed − true).
    #[arg(allow_hyphen_values = true, long, default_value_t = 0.0)]
    pub offset_ms: f64,
    /// Sensing delays, ms (multiples of the cycle), comma-separated.
    #[arg(
        allow_hyphen_values = true,
        long = "delay-ms",
        value_delimiter = ',',
        default_value = "0,12,24,36,48,60,120,240"
    )]
    pub delays_ms: Vec<f64>,
    /// Control cycle, ms.
    #[arg(allow_hyphen_values = true, long, default_value_t = 12.0)]
    pub cycle_ms: f64,
    /// Dead time of the position loop, cycles.
    #[arg(allow_hyphen_values = true, long, default_value_t = 1)]
    pub dead_time_cycles: usize,
    /// First lag (filter), ms.
    #[arg(allow_hyphen_values = true, long, default_value_t = 24.0)]
    pub filter_ms: f64,
    /// Second lag (position loop), ms.
    #[arg(allow_hyphen_values = true, long, default_value_t = 44.0)]
    pub loop_ms: f64,
    /// JSON output.
    #[arg(long)]
    pub json: bool,
}

/// `outerloop stability`.
pub fn stability(a: &StabilityArgs) -> Result<()> {
    let plant = PlantModel {
        cycle_s: a.cycle_ms * 1e-3,
        dead_time_cycles: a.dead_time_cycles,
        filter_time_constant_s: a.filter_ms * 1e-3,
        loop_time_constant_s: a.loop_ms * 1e-3,
        substeps: 1,
    };
    if !(a.cycle_ms.is_finite() && a.cycle_ms > 0.0) {
        bail!("--cycle-ms {}: must be positive", a.cycle_ms);
    }
    // The ranges of the scenario fields these flags stand for (docs/scenarios.md).
    let delays = a
        .delays_ms
        .iter()
        .map(|&d| ("--delay-ms", "sensor.delay_ms", d));
    for (flag, field, v) in [
        ("--kp", "law.kp", a.kp),
        ("--kd", "law.kd", a.kd),
        ("--kappa", "law.kappa", a.kappa),
        ("--offset-ms", "law.time_offset_ms", a.offset_ms),
        ("--cycle-ms", "plant.cycle_ms", a.cycle_ms),
        ("--k-delta", "law.k_delta", a.k_delta as f64),
        (
            "--dead-time-cycles",
            "plant.dead_time_cycles",
            a.dead_time_cycles as f64,
        ),
        ("--filter-ms", "plant.filter_time_constant_ms", a.filter_ms),
        ("--loop-ms", "plant.loop_time_constant_ms", a.loop_ms),
    ]
    .into_iter()
    .chain(delays)
    {
        check_flag(flag, field, v)?;
    }
    let law = match a.law.as_str() {
        "desired" => LoopLaw::DesiredMeasured,
        "commanded" => LoopLaw::DesiredCommanded { k_delta: a.k_delta },
        "pd" => LoopLaw::Pd { kp: a.kp, kd: a.kd },
        other => bail!("--law {other}: use desired, commanded or pd"),
    };
    let mut rows = Vec::new();
    for &d in &a.delays_ms {
        let cycles = d / a.cycle_ms;
        if !(cycles >= 0.0 && (cycles - cycles.round()).abs() < 1e-9) {
            bail!(
                "--delay-ms {d}: must be a non-negative multiple of the {} ms cycle",
                a.cycle_ms
            );
        }
        let r = analyse(
            &plant,
            law,
            cycles.round() as usize,
            a.kappa,
            a.offset_ms / a.cycle_ms,
        )
        .map_err(|_| {
            anyhow::anyhow!(
                "--offset-ms {} with --delay-ms {d}: the assumed sensing instant would lie {} ms after the current cycle; an offset must not exceed the delay",
                a.offset_ms,
                a.offset_ms - d
            )
        })?;
        rows.push((d, r));
    }
    if a.json {
        let v: Vec<_> = rows
            .iter()
            .map(|(d, r)| {
                serde_json::json!({"delay_ms": d, "spectral_radius": r.spectral_radius, "stable": r.stable, "order": r.order})
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!(
        "law {} κ = {} Δt = {} ms on plant: {} ms cycle, {} dead cycles, lags {} + {} ms",
        a.law, a.kappa, a.offset_ms, a.cycle_ms, a.dead_time_cycles, a.filter_ms, a.loop_ms
    );
    println!(
        "{:>10} {:>16} {:>8}",
        "delay ms", "spectral radius", "stable"
    );
    for (d, r) in rows {
        println!(
            "{:>10} {:>16.6} {:>8}",
            d,
            r.spectral_radius,
            if r.stable { "yes" } else { "NO" }
        );
    }
    Ok(())
}
