//! One probe window of a candidate: its responses to a unit command, measured once it has
//! settled, and how much of them the window leaves out.

use super::*;

/// `(A, A − B)` responses per law, per phase, per cycle after the unit command.
pub(super) type Responses = Vec<Vec<Vec<(f64, f64)>>>;

/// One probe window of a candidate: the commands measured from `m0` (the candidate settled by
/// then: checked by the same responses one period later), followed for `len` cycles, and the
/// candidate's state after zero input up to each of them.
pub(super) struct Window<'p> {
    probe: Probe<'p>,
    m0: usize,
    pub(super) len: usize,
    period: usize,
    /// The candidate's copies at `m0..m0 + 2·period` (`None`: it cannot be copied).
    snapshots: Vec<Option<Box<dyn Predictor>>>,
}

impl<'p> Window<'p> {
    /// Zero input from the reset up to each measured command: zeros only (else the candidate
    /// is not linear), and the candidate's state there (its covariances, for a Kalman filter).
    pub(super) fn new(
        mut probe: Probe<'p>,
        cand: &mut dyn Predictor,
        cycles: usize,
        period: usize,
        fail: &dyn Fn(f64, &'static str) -> crate::Error,
    ) -> Result<Self> {
        let m0 = cycles / 2;
        let len = cycles - m0 - 2 * period;
        cand.reset();
        let mut snapshots: Vec<Option<Box<dyn Predictor>>> = Vec::new();
        for k in 0..m0 + 2 * period {
            if k >= m0 {
                snapshots.push(cand.try_clone());
            }
            if probe.step_zero(cand, k) {
                return Err(fail(
                    k as f64,
                    "answers zero observations with a nonzero prediction (not linear)",
                ));
            }
        }
        Ok(Window {
            probe,
            m0,
            len,
            period,
            snapshots,
        })
    }

    /// Runs `input` from cycle `m` with zero input before: on a copy of the snapshot, or (a
    /// candidate that cannot be copied) on the candidate itself, run again from its reset.
    fn run_from_rest(
        &mut self,
        cand: &mut dyn Predictor,
        m: usize,
        input: &dyn Fn(usize, i64) -> f64,
        out: &mut Vec<f64>,
    ) {
        match self.snapshots[m - self.m0]
            .as_ref()
            .and_then(|s| s.try_clone())
        {
            Some(mut s) => self.probe.run(s.as_mut(), m, input, out),
            None => {
                cand.reset();
                for k in 0..m {
                    self.probe.step_zero(cand, k);
                }
                self.probe.run(cand, m, input, out);
            }
        }
    }

    /// Unit commands at `m0 + p` and one period later, through A and through A − B: the
    /// responses of the first period and of the second.
    pub(super) fn responses(
        &mut self,
        cand: &mut dyn Predictor,
        loop_kernel: &LoopKernel,
        nl: usize,
    ) -> (Responses, Responses) {
        let (period, len) = (self.period, self.len);
        let mut resp = vec![vec![Vec::with_capacity(len); period]; nl];
        let mut later = vec![vec![Vec::with_capacity(len); period]; nl];
        let (mut col, mut col_ab) = (Vec::new(), Vec::new());
        for p in 0..2 * period {
            let m = self.m0 + p;
            let through_a = |_: usize, n: i64| loop_kernel.at(n, m as i64).0;
            let through_ab = |_: usize, n: i64| loop_kernel.at(n, m as i64).1;
            self.run_from_rest(cand, m, &through_a, &mut col);
            self.run_from_rest(cand, m, &through_ab, &mut col_ab);
            for l in 0..nl {
                let r: Vec<(f64, f64)> = (0..len)
                    .map(|j| (col[j * nl + l], col_ab[j * nl + l]))
                    .collect();
                if p < period {
                    resp[l][p] = r;
                } else {
                    later[l][p - period] = r;
                }
            }
        }
        (resp, later)
    }

    /// Linear: random commands over one period answer as the superposition of the responses.
    pub(super) fn check_linear(
        &mut self,
        cand: &mut dyn Predictor,
        loop_kernel: &LoopKernel,
        resp: &Responses,
        fail: &dyn Fn(f64, &'static str) -> crate::Error,
    ) -> Result<()> {
        let (period, len, m0, nl) = (self.period, self.len, self.m0, resp.len());
        let x = uniform(0x9e37_79b9_7f4a_7c15, period);
        let obs: Vec<f64> = self
            .probe
            .timeline
            .iter()
            .map(|&(_, n, _)| {
                (0..period)
                    .map(|p| x[p] * loop_kernel.at(n, (m0 + p) as i64).0)
                    .sum()
            })
            .collect();
        let mut col = Vec::new();
        self.run_from_rest(cand, m0, &|i, _| obs[i], &mut col);
        for l in 0..nl {
            for k in period..len {
                let sup: f64 = (0..period).map(|p| x[p] * resp[l][p][k - p].0).sum();
                let scale: f64 = (0..period)
                    .map(|p| resp[l][p][k - p].0.abs())
                    .sum::<f64>()
                    .max(1e-12);
                let v = col[k * nl + l];
                if (v - sup).abs() > 1e-7 * scale || (v - sup).is_nan() {
                    return Err(fail(
                        (v - sup).abs() / scale,
                        "its response is not the superposition of its responses to single observations (not linear)",
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Settled: the responses one period later are the same; memory: the responses' last half
/// carries nothing. Returns `(drift, long, total)`; the drift is measured against the weight of
/// an average row: the total over every phase, both parts and every law, divided by the N
/// rows of a period (`total` floored above 0).
pub(super) fn settling(
    resp: &Responses,
    later: &Responses,
    len: usize,
    period: usize,
) -> (f64, f64, f64) {
    let (mut drift, mut long, mut total) = (0.0f64, 0.0f64, 0.0f64);
    for (rl, ql) in resp.iter().zip(later) {
        for (rp, qp) in rl.iter().zip(ql) {
            for (j, (r, q)) in rp.iter().zip(qp).enumerate() {
                if j + period >= len {
                    break;
                }
                let size = r.0.abs() + r.1.abs();
                total += size;
                drift += (r.0 - q.0).abs() + (r.1 - q.1).abs();
                if j >= len / 2 {
                    long += size;
                }
            }
        }
    }
    (drift, long, total.max(1e-300))
}
