//! A time-stamped ring buffer of poses: the actual pose at any past instant by interpolation
//! between the two cycles around it (the paper: "a known time shift between sensor data and the
//! measurements of the robot pose is no problem since we can interpolate between the robot poses
//! of two consecutive time-steps").
//!
//! Capacity is fixed at construction; `push` and `at` never allocate.

use crate::error::{Error, Result};
use crate::geometry::{Pose, interpolate};

/// Time-stamped poses, oldest overwritten first.
#[derive(Debug, Clone)]
pub struct PoseHistory {
    t: Vec<i64>,
    x: Vec<Pose>,
    /// Index of the next write.
    next: usize,
    len: usize,
}

impl PoseHistory {
    /// A history holding the last `capacity` poses (at least 2).
    pub fn new(capacity: usize) -> Self {
        let capacity = capacity.max(2);
        PoseHistory {
            t: vec![0; capacity],
            x: vec![Pose::identity(); capacity],
            next: 0,
            len: 0,
        }
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        self.next = 0;
        self.len = 0;
    }

    /// Appends the pose at `t_ns`. Stamps must increase; an older or equal stamp replaces the
    /// newest entry when equal and is rejected ([`Error::InvalidValue`]) when older.
    pub fn push(&mut self, t_ns: i64, pose: Pose) -> Result<()> {
        if let Some(newest) = self.newest_time() {
            if t_ns == newest {
                let i = self.index(self.len - 1);
                self.x[i] = pose;
                return Ok(());
            }
            if t_ns < newest {
                return Err(Error::InvalidValue {
                    field: "pose history time stamp",
                    value: t_ns as f64,
                    reason: "stamps must increase",
                });
            }
        }
        let cap = self.t.len();
        self.t[self.next] = t_ns;
        self.x[self.next] = pose;
        self.next = (self.next + 1) % cap;
        self.len = (self.len + 1).min(cap);
        Ok(())
    }

    /// Number of stored poses.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// `i`-th oldest entry's slot.
    fn index(&self, i: usize) -> usize {
        let cap = self.t.len();
        (self.next + cap - self.len + i) % cap
    }

    /// Stamp of the newest pose.
    pub fn newest_time(&self) -> Option<i64> {
        (self.len > 0).then(|| self.t[self.index(self.len - 1)])
    }

    /// Stamp of the oldest pose.
    pub fn oldest_time(&self) -> Option<i64> {
        (self.len > 0).then(|| self.t[self.index(0)])
    }

    /// The newest pose.
    pub fn newest(&self) -> Option<Pose> {
        (self.len > 0).then(|| self.x[self.index(self.len - 1)])
    }

    /// The pose at `t_ns`, interpolated between the two stored poses around it.
    ///
    /// Errors: [`Error::TooOld`] before the oldest stored pose, [`Error::InFuture`] after the
    /// newest, [`Error::InvalidValue`] when empty.
    pub fn at(&self, t_ns: i64) -> Result<Pose> {
        let (Some(oldest), Some(newest)) = (self.oldest_time(), self.newest_time()) else {
            return Err(Error::InvalidValue {
                field: "pose history",
                value: t_ns as f64,
                reason: "no pose recorded yet",
            });
        };
        if t_ns < oldest {
            return Err(Error::TooOld {
                t_ns,
                oldest_ns: oldest,
            });
        }
        if t_ns > newest {
            return Err(Error::InFuture {
                t_ns,
                newest_ns: newest,
            });
        }
        // Binary search over the logical order.
        let (mut lo, mut hi) = (0, self.len - 1);
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if self.t[self.index(mid)] <= t_ns {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let (a, b) = (self.index(lo), self.index(hi));
        if self.len == 1 || self.t[a] == t_ns {
            return Ok(self.x[a]);
        }
        let s = (t_ns - self.t[a]) as f64 / (self.t[b] - self.t[a]) as f64;
        Ok(interpolate(&self.x[a], &self.x[b], s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn interpolates_between_cycles_and_names_out_of_range_instants() {
        let mut h = PoseHistory::new(4);
        assert!(matches!(h.at(0), Err(Error::InvalidValue { .. })));
        for k in 0..6 {
            h.push(k * 12, Pose::translation(k as f64, 0.0, 0.0))
                .unwrap();
        }
        // Capacity 4: entries 24, 36, 48, 60 remain.
        assert_eq!(h.oldest_time(), Some(24));
        assert_relative_eq!(h.at(30).unwrap().translation.x, 2.5);
        assert_relative_eq!(h.at(60).unwrap().translation.x, 5.0);
        assert_relative_eq!(h.at(24).unwrap().translation.x, 2.0);
        assert_eq!(
            h.at(23).unwrap_err(),
            Error::TooOld {
                t_ns: 23,
                oldest_ns: 24
            }
        );
        assert_eq!(
            h.at(61).unwrap_err(),
            Error::InFuture {
                t_ns: 61,
                newest_ns: 60
            }
        );
        assert!(h.push(59, Pose::identity()).is_err());
        h.push(60, Pose::translation(9.0, 0.0, 0.0)).unwrap();
        assert_relative_eq!(h.at(60).unwrap().translation.x, 9.0);
    }
}
