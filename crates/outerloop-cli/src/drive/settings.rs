//! The driver core's settings from the config and the cell: limits, following band, loop model.

use std::path::{Path, PathBuf};

use anyhow::Result;
use outerloop_driver::pipeline::{
    AkReference, DriverSettings, FollowingBand, FollowingSettings, IpocSetting, IpocUnit,
};

use outerloop_spec::cell::Cell;
use outerloop_spec::sensor::SensorConfig;

use super::*;

/// The driver settings of `cfg` (`scenario_cycle_ns` stands in for a missing `cycle_ms`).
pub(crate) fn driver_settings(
    file: &Path,
    base: &Path,
    cfg: &DriveConfig,
    scenario_cycle_ns: i64,
    band: BandInputs,
) -> Result<(DriverSettings, Option<String>)> {
    let r = &cfg.rsi;
    let cycle_ns = match r.cycle_ms {
        Some(ms) if ms == 4 || ms == 12 || (1..=100).contains(&ms) => ms as i64 * 1_000_000,
        Some(ms) => {
            return Err(field_err(
                file,
                "rsi.cycle_ms",
                ms,
                "must be 1..=100 (RSI: 4 or 12)",
            ));
        }
        None => {
            eprintln!(
                "note: {}: rsi.cycle_ms not set; using the scenario's {} ms (write cycle_ms = {} to make it explicit)",
                file.display(),
                scenario_cycle_ns / 1_000_000,
                scenario_cycle_ns / 1_000_000
            );
            scenario_cycle_ns
        }
    };
    check_wire_name(file, "rsi.sen_type", &r.sen_type)?;
    if let Some(sensor) = r.sensor_listen
        && sensor.port() != 0
        && sensor.port() == r.listen.port()
        && (sensor.ip() == r.listen.ip()
            || sensor.ip().is_unspecified()
            || r.listen.ip().is_unspecified())
    {
        return Err(field_err(
            file,
            "rsi.sensor_listen",
            sensor,
            &format!(
                "is the robot's socket too (rsi.listen = {}): give the sensors a port of their own",
                r.listen
            ),
        ));
    }
    let mut s = DriverSettings::new(&r.sen_type, cycle_ns);
    session_settings(file, cfg, cycle_ns, &mut s)?;
    let band = following_settings(file, base, &cfg.following, cycle_ns, band)?;
    let what = band.as_ref().map(|b| b.1.clone());
    s.following = band.map(|b| b.0);
    Ok((s, what))
}

/// The session and protocol settings of `[rsi]` into `s`: the clock's unit, the AK reference,
/// session gaps and confirmation, the stop element, the late-cycle limit (a field of another
/// protocol refused, not ignored).
fn session_settings(
    file: &Path,
    cfg: &DriveConfig,
    cycle_ns: i64,
    s: &mut DriverSettings,
) -> Result<()> {
    let r = &cfg.rsi;
    s.ipoc = match r.ipoc_unit {
        IpocUnitName::Auto => IpocSetting::Auto,
        IpocUnitName::Ms => IpocSetting::Fixed(IpocUnit::Ms),
        IpocUnitName::Cycle => IpocSetting::Fixed(IpocUnit::Cycle),
    };
    if cfg.protocol != ProtocolName::Rsi {
        // EGM's clock is the header's `tm`, UR's the RTDE timestamp: milliseconds.
        if s.ipoc == IpocSetting::Fixed(IpocUnit::Cycle) {
            return Err(field_err(
                file,
                "rsi.ipoc_unit",
                "\"cycle\"",
                "EGM's and UR's clocks (EGM's tm, RTDE's timestamp) count milliseconds: use \"auto\" or \"ms\"",
            ));
        }
        s.ipoc = IpocSetting::Fixed(IpocUnit::Ms);
    }
    // A field of another protocol is refused, not ignored.
    if let (Some(p), false) = (r.rtde_port, cfg.protocol == ProtocolName::Ur) {
        return Err(field_err(
            file,
            "rsi.rtde_port",
            p,
            &format!(
                "is UR's RTDE port: protocol \"{}\" has none, remove it",
                cfg.protocol
            ),
        ));
    }
    if cfg.protocol != ProtocolName::Rsi && r.ak_reference != AkReferenceName::Auto {
        return Err(field_err(
            file,
            "rsi.ak_reference",
            format!("\"{}\"", r.ak_reference),
            &format!(
                "is RSI's: protocol \"{}\" sends absolute set-points, remove it",
                cfg.protocol
            ),
        ));
    }
    s.ak_reference = match r.ak_reference {
        AkReferenceName::Auto => AkReference::Auto,
        AkReferenceName::AsPos => AkReference::Setpoint,
        AkReferenceName::AiPos => AkReference::Actual,
    };
    if !(r.session_gap_ms.is_finite()
        && r.session_gap_ms >= 2.0 * cycle_ns as f64 * 1e-6
        && r.session_gap_ms <= 60_000.0)
    {
        return Err(field_err(
            file,
            "rsi.session_gap_ms",
            r.session_gap_ms,
            "must be between two cycles and 60000 ms",
        ));
    }
    s.session_gap_cycles = (r.session_gap_ms * 1e6 / cycle_ns as f64).floor() as u64;
    if !(1..=100).contains(&r.confirm_frames) {
        return Err(field_err(
            file,
            "rsi.confirm_frames",
            r.confirm_frames,
            "must be 1..=100",
        ));
    }
    s.confirm_frames = r.confirm_frames;
    if let Some(name) = &r.stop_element {
        check_wire_name(file, "rsi.stop_element", name)?;
    }
    s.stop_element = r.stop_element.clone();
    if !(1..=10_000).contains(&r.max_late_cycles) {
        return Err(field_err(
            file,
            "rsi.max_late_cycles",
            r.max_late_cycles,
            "must be 1..=10000",
        ));
    }
    s.max_late_cycles = r.max_late_cycles;
    Ok(())
}

/// The following monitor's settings from `[following]` (none when it is off) and what its band
/// is, in words.
fn following_settings(
    file: &Path,
    base: &Path,
    f: &FollowingSection,
    cycle_ns: i64,
    band: BandInputs,
) -> Result<Option<(FollowingSettings, String)>> {
    if !f.enabled {
        return Ok(None);
    }
    let (model, origin) = loop_model(file, base, f, cycle_ns)?;
    if let Some(t) = f
        .tolerance_deg
        .iter()
        .find(|t| !(t.is_finite() && **t > 0.0 && **t <= 90.0))
    {
        return Err(field_err(
            file,
            "following.tolerance_deg",
            t,
            "every joint's tolerance must be in (0, 90]",
        ));
    }
    if model.dead_time_cycles > outerloop::safety::MAX_FOLLOWING_DEAD_TIME {
        return Err(field_err(
            file,
            "following.dead_time_cycles",
            model.dead_time_cycles,
            "must be ≤ 32",
        ));
    }
    let tolerance = f.tolerance_deg.map(f64::to_radians);
    let cycle_s = cycle_ns as f64 * 1e-9;
    // An identified loop (the law's feedforward file, else `params`) is widened by its
    // uncertainty; a declared one is the slow end as written; with neither, or for a
    // commissioning run, the commissioning band.
    let identified = band
        .identified
        .map(|m| (m, "the law's feedforward file".to_owned()));
    let identified = identified.or(match &origin {
        LoopOrigin::Params(p) => Some((model, p.display().to_string())),
        _ => None,
    });
    let (band, tolerance, what) = match (band.commissioning || f.commissioning, identified, origin)
    {
        (false, Some((m, from)), _) => {
            let slow = widened(&m, cycle_ns);
            let extra = 3.0 * m.rms_error_rad;
            (
                FollowingBand::UpTo(slow),
                tolerance.map(|t| t + extra),
                format!(
                    "from the ideal response to {} cycles + {:.0} ms (the loop identified in {from}, {} cycles + {:.0} ms, widened by 1 cycle and 50 % of its lag + 1 cycle; tolerance + {:.3}° for its fit error)",
                    slow.dead_time_cycles,
                    slow.time_constant_s * 1e3,
                    m.dead_time_cycles,
                    m.time_constant_s * 1e3,
                    extra.to_degrees()
                ),
            )
        }
        (false, None, LoopOrigin::Declared) => (
            FollowingBand::UpTo(model),
            tolerance,
            format!(
                "from the ideal response to the declared {} cycles + {:.0} ms",
                model.dead_time_cycles,
                model.time_constant_s * 1e3
            ),
        ),
        (forced, _, _) => (
            FollowingBand::Commissioning,
            tolerance,
            format!(
                "commissioning ({}): from the ideal response to {} cycles + {:.0} ms, slower than any position loop we know; a blocked axis, a robot that does not move and #RELATIVE still stop it",
                if forced {
                    "a commissioning run"
                } else {
                    "no loop model identified or declared"
                },
                ((outerloop::safety::COMMISSIONING_DEAD_TIME_S / cycle_s).ceil() as usize)
                    .min(outerloop::safety::MAX_FOLLOWING_DEAD_TIME),
                outerloop::safety::COMMISSIONING_LAG_S * 1e3
            ),
        ),
    };
    Ok(Some((FollowingSettings { band, tolerance }, what)))
}

/// What the following band of a run knows beyond its config.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct BandInputs {
    /// The loop identified with the law's feedforward file.
    pub(crate) identified: Option<outerloop::feedforward::LagModel>,
    /// A commissioning run (the excitation).
    pub(crate) commissioning: bool,
}

/// An identified loop widened by its uncertainty: one more dead cycle (capped at 32) and
/// 50 % more lag plus one cycle.
pub(crate) fn widened(
    m: &outerloop::feedforward::LagModel,
    cycle_ns: i64,
) -> outerloop::feedforward::LagModel {
    outerloop::feedforward::LagModel {
        dead_time_cycles: (m.dead_time_cycles + 1).min(outerloop::safety::MAX_FOLLOWING_DEAD_TIME),
        time_constant_s: 1.5 * m.time_constant_s + cycle_ns as f64 * 1e-9,
        rms_error_rad: m.rms_error_rad,
    }
}

/// Where a `[following]` section's loop model comes from.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum LoopOrigin {
    /// An `outerloop identify` file.
    Params(PathBuf),
    /// Declared dead time or lag.
    Declared,
    /// Neither: the certificate's default.
    Default,
}

/// The robot's loop model a `[following]` section gives: the observer model of its `params`
/// file (identified at `cycle_ns`), or the declared dead time and lag (each defaulting to
/// 2 cycles, 60 ms), and where it came from.
pub(crate) fn loop_model(
    file: &Path,
    base: &Path,
    f: &FollowingSection,
    cycle_ns: i64,
) -> Result<(outerloop::feedforward::LagModel, LoopOrigin)> {
    if let Some(p) = &f.params {
        let p = base.join(p);
        let params = outerloop_spec::inner::InnerLoopParams::load(&p)
            .map_err(|e| anyhow::anyhow!("{}: following.params: {e}", file.display()))?;
        if outerloop_spec::exact::nan_or_above(
            (params.cycle_ms - cycle_ns as f64 * 1e-6).abs(),
            1e-6,
        ) {
            return Err(field_err(
                file,
                "following.params",
                p.display(),
                &format!(
                    "identified at {} ms, the drive runs at {} ms",
                    params.cycle_ms,
                    cycle_ns / 1_000_000
                ),
            ));
        }
        return Ok((params.observer.model(), LoopOrigin::Params(p)));
    }
    let lag_ms = f.time_constant_ms.unwrap_or(DEFAULT_LAG_MS);
    if !(lag_ms.is_finite() && (0.0..=2000.0).contains(&lag_ms)) {
        return Err(field_err(
            file,
            "following.time_constant_ms",
            lag_ms,
            "must be 0..=2000",
        ));
    }
    let origin = if f.dead_time_cycles.is_some() || f.time_constant_ms.is_some() {
        LoopOrigin::Declared
    } else {
        LoopOrigin::Default
    };
    Ok((
        outerloop::feedforward::LagModel {
            dead_time_cycles: f.dead_time_cycles.unwrap_or(DEFAULT_DEAD_TIME),
            time_constant_s: lag_ms * 1e-3,
            rms_error_rad: 0.0,
        },
        origin,
    ))
}

/// Whether each of the cell's sensors measures force (else position).
pub(crate) fn force_sensors(cell: &Cell) -> Vec<bool> {
    cell.sensors
        .iter()
        .map(|s| matches!(s, SensorConfig::Force(_)))
        .collect()
}
