//! The crate's error type: one enum, structured fields, no panics on any input.

use std::fmt;

/// Which kind of singular configuration a 6-axis arm is in or near.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum SingularityKind {
    /// Axes 4 and 6 aligned (A5 ≈ 0): measure is `|sin A5|`.
    Wrist,
    /// Arm stretched or folded (upper arm and forearm aligned): measure is the sine of the
    /// angle between them.
    Elbow,
    /// Wrist centre on the axis of A1: measure is its distance from that axis (m).
    Shoulder,
    /// A general chain whose Jacobian loses rank: measure is its smallest singular value.
    Jacobian,
}

impl fmt::Display for SingularityKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            SingularityKind::Wrist => "wrist",
            SingularityKind::Elbow => "elbow",
            SingularityKind::Shoulder => "shoulder",
            SingularityKind::Jacobian => "jacobian",
        })
    }
}

/// Errors of the core crate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The pose cannot be reached by the arm at all.
    #[error(
        "pose out of reach: wrist centre {distance_m:.4} m from the shoulder, reach is {min_m:.4}..{max_m:.4} m"
    )]
    OutOfReach {
        /// Distance of the wrist centre from the shoulder axis (m).
        distance_m: f64,
        /// Smallest reachable distance (m).
        min_m: f64,
        /// Largest reachable distance (m).
        max_m: f64,
    },
    /// Every kinematic solution violates a joint limit; the one reported is the solution that
    /// violates least.
    #[error(
        "joint limit: joint A{joint} would be at {value:.6} rad ({:.3}°), limit {limit:.6} rad ({:.3}°)",
        value.to_degrees(),
        limit.to_degrees()
    )]
    JointLimit {
        /// 1-based joint number (A1..A6).
        joint: usize,
        /// The value the joint would need (rad).
        value: f64,
        /// The limit it exceeds (rad).
        limit: f64,
    },
    /// The configuration is singular or closer to a singularity than allowed.
    #[error(
        "singular configuration ({kind}): measure {measure:.3e} below threshold {threshold:.3e}"
    )]
    Singular {
        /// Which singularity.
        kind: SingularityKind,
        /// Its distance measure (see [`SingularityKind`]).
        measure: f64,
        /// The threshold it fell below.
        threshold: f64,
    },
    /// The numeric inverse kinematics did not converge.
    #[error(
        "inverse kinematics did not converge in {iterations} iterations: remaining error {position_error_m:.3e} m, {rotation_error_rad:.3e} rad"
    )]
    NoConvergence {
        /// Iterations spent.
        iterations: usize,
        /// Remaining position error (m).
        position_error_m: f64,
        /// Remaining rotation error (rad).
        rotation_error_rad: f64,
    },
    /// A value given to the library is not usable (NaN, infinite, out of its domain).
    #[error("invalid value for {field}: {value} ({reason})")]
    InvalidValue {
        /// Name of the field or argument.
        field: &'static str,
        /// The offending value.
        value: f64,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// An instant older than the oldest entry of a history.
    #[error("instant {t_ns} ns is older than the history (oldest {oldest_ns} ns)")]
    TooOld {
        /// The instant asked for, ns.
        t_ns: i64,
        /// The oldest stored instant, ns.
        oldest_ns: i64,
    },
    /// An instant newer than the newest entry of a history.
    #[error("instant {t_ns} ns is in the future of the history (newest {newest_ns} ns)")]
    InFuture {
        /// The instant asked for, ns.
        t_ns: i64,
        /// The newest stored instant, ns.
        newest_ns: i64,
    },
    /// A robot model name that is not built in.
    #[error("unknown robot model '{name}' (known: {known})")]
    UnknownRobot {
        /// The name asked for.
        name: String,
        /// The known names, comma-separated.
        known: &'static str,
    },
    /// A predictor candidate a certificate cannot bound.
    #[error("candidate {name}: {reason} ({value})")]
    Candidate {
        /// The candidate's name.
        name: String,
        /// The measure that failed.
        value: f64,
        /// Why.
        reason: &'static str,
    },
}

/// Result with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
