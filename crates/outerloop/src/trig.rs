//! The trigonometry of the per-cycle hot paths (the OPW inverse along a control step's
//! horizon, the chain's forward kinematics, the simulated contour): `libm`'s (the Rust port of
//! musl's) `atan2`, `sin` and `sin_cos` instead of the platform's. A simulated cycle of the
//! recommended law calls them about 60 times, and here glibc's `atan2` (which saves and
//! restores the rounding mode on every call) and `sincos` cost about 1.4× libm's: 5 % of the
//! cycle (`cargo bench -p outerloop-sim --bench sim_throughput`). Both are within an ulp of
//! the exact values, and these calls give the same bits on every platform. `acos` stays the
//! platform's: libm's is the slower one.

/// `atan2(y, x)`.
pub fn atan2(y: f64, x: f64) -> f64 {
    libm::atan2(y, x)
}

/// `(sin a, cos a)`.
pub fn sin_cos(a: f64) -> (f64, f64) {
    libm::sincos(a)
}

/// `sin a`.
pub fn sin(a: f64) -> f64 {
    libm::sin(a)
}
