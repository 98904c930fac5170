//! The trigonometry of the closed-form kinematics' hot paths (the OPW inverse along a
//! control step's horizon, the chain's forward kinematics of every cycle): `libm`'s (the Rust
//! port of musl's) `atan2`, `sin` and `sin_cos` instead of the platform's. A control step
//! calls them about 50 times per cycle, and here glibc's `atan2` (which saves and restores the
//! rounding mode on every call) and `sincos` cost about 1.4× libm's: 5 % of a simulated cycle
//! of the recommended law (`cargo bench -p outerloop-sim --bench sim_throughput`). Both are
//! within an ulp of the exact values, and these calls give the same bits on every platform.
//! `acos` stays the platform's: libm's is the slower one.

/// `atan2(y, x)`.
pub(crate) fn atan2(y: f64, x: f64) -> f64 {
    libm::atan2(y, x)
}

/// `(sin a, cos a)`.
pub(crate) fn sin_cos(a: f64) -> (f64, f64) {
    libm::sincos(a)
}

/// `sin a`.
pub(crate) fn sin(a: f64) -> f64 {
    libm::sin(a)
}
