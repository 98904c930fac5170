//! The time base: integer nanoseconds, periodic schedules without drift.
//!
//! Every periodic event (robot cycle, camera field) is computed as `phase + i·period` by
//! multiplication, never by accumulating periods, so a 12 ms cycle and a 20 ms field stay exactly
//! on their grids over any run length. 1 ns is finer than every period and delay we model.

/// Nanoseconds per millisecond.
pub const NS_PER_MS: i64 = 1_000_000;
/// Nanoseconds per second.
pub const NS_PER_S: i64 = 1_000_000_000;

/// Seconds (for the maths) from nanoseconds.
pub fn seconds(t_ns: i64) -> f64 {
    t_ns as f64 * 1e-9
}

/// Nanoseconds from milliseconds, rounded to the nearest nanosecond.
pub fn ns_from_ms(ms: f64) -> i64 {
    (ms * NS_PER_MS as f64).round() as i64
}

/// A periodic schedule: event `i` happens at `phase_ns + i·period_ns` (`i ≥ 0`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Periodic {
    /// Period, ns (> 0).
    pub period_ns: i64,
    /// Time of event 0, ns (≥ 0).
    pub phase_ns: i64,
}

impl Periodic {
    /// Time of event `i`.
    pub fn at(&self, i: u64) -> i64 {
        self.phase_ns + i as i64 * self.period_ns
    }

    /// Index of the first event at or after `t_ns`.
    pub fn first_at_or_after(&self, t_ns: i64) -> u64 {
        if t_ns <= self.phase_ns {
            0
        } else {
            ((t_ns - self.phase_ns + self.period_ns - 1) / self.period_ns) as u64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_hour_of_12_ms_cycles_and_20_ms_fields_ends_without_drift() {
        let cycle = Periodic {
            period_ns: 12 * NS_PER_MS,
            phase_ns: 0,
        };
        let field = Periodic {
            period_ns: 20 * NS_PER_MS,
            phase_ns: 0,
        };
        let hour = 3600 * NS_PER_S;
        // Walk both schedules event by event, merging them as the simulator does.
        let (mut i, mut j) = (0u64, 0u64);
        let mut coincident = 0u64;
        while cycle.at(i) <= hour || field.at(j) <= hour {
            let (a, b) = (cycle.at(i), field.at(j));
            if a == b {
                coincident += 1;
            }
            if a <= b {
                i += 1;
            }
            if b <= a {
                j += 1;
            }
        }
        assert_eq!(i, 300_001, "cycles 0..=300000");
        assert_eq!(j, 180_001, "fields 0..=180000");
        assert_eq!(cycle.at(300_000), hour);
        assert_eq!(field.at(180_000), hour);
        // The 12/20 ms pattern coincides every 60 ms: 60,000 times in an hour plus t = 0.
        assert_eq!(coincident, 60_001);
        assert_eq!(cycle.first_at_or_after(hour - 1), 300_000);
        assert_eq!(cycle.first_at_or_after(hour), 300_000);
        assert_eq!(cycle.first_at_or_after(hour + 1), 300_001);
    }

    #[test]
    fn conversions() {
        assert_eq!(ns_from_ms(12.0), 12_000_000);
        assert_eq!(ns_from_ms(0.5), 500_000);
        assert!((seconds(1_500_000_000) - 1.5).abs() < 1e-15);
    }
}
