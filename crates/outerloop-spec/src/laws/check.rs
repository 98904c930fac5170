//! Which law fields matter for which kind: a field set where it cannot act is refused.

use crate::cell::Cell;

use super::*;

impl LawSpec {
    /// Refuses a field that is set (differs from its default) where it cannot act: a field of
    /// another law kind, predictor or pose source, smoothing limits without smoothing,
    /// identification settings without `feedforward = "identify"`, an impedance on a component
    /// the task does not sense. Returns the field, its value and why.
    pub fn silent_field(&self, cell: &Cell) -> Option<(&'static str, String, String)> {
        let d = LawSpec::default();
        let desired_only = self.kind != LawKind::Desired;
        let mut checks: Vec<(&'static str, bool, String, String)> = vec![
            (
                "kp",
                self.kp != d.kp && self.kind != LawKind::Pd,
                format!("{:?}", self.kp),
                "only the PD law (kind = \"pd\") has gains".into(),
            ),
            (
                "kd",
                self.kd != d.kd && self.kind != LawKind::Pd,
                format!("{:?}", self.kd),
                "only the PD law (kind = \"pd\") has gains".into(),
            ),
            (
                "pd_per_cycle",
                self.pd_per_cycle && self.kind != LawKind::Pd,
                "true".into(),
                "only the PD law (kind = \"pd\") has it".into(),
            ),
        ];
        let not_desired = format!("does nothing for kind = \"{}\"", self.kind);
        for (f, set, v) in [
            (
                "source",
                self.source != d.source,
                format!("\"{}\"", self.source),
            ),
            (
                "predictor",
                self.predictor != d.predictor,
                format!("\"{}\"", self.predictor),
            ),
            (
                "feedforward",
                self.feedforward != d.feedforward,
                format!("\"{}\"", self.feedforward),
            ),
            ("n_d", self.n_d != d.n_d, self.n_d.to_string()),
            ("smoothing", self.smoothing, "true".into()),
            ("fuse", !self.fuse.is_empty(), format!("{:?}", self.fuse)),
            (
                "impedance_n_per_m",
                self.impedance_n_per_m.is_some(),
                format!("{:?}", self.impedance_n_per_m),
            ),
        ] {
            checks.push((f, set && desired_only, v, not_desired.clone()));
        }
        if self.kind == LawKind::Desired {
            let extrapolating = matches!(
                self.predictor,
                PredictorKind::Extrapolate
                    | PredictorKind::Linear
                    | PredictorKind::Adaptive
                    | PredictorKind::LookAhead
                    | PredictorKind::Map
            );
            let fitted = self.predictor == PredictorKind::Extrapolate;
            let built_in_fit = fitted && self.predictor_file.is_none();
            let needs = |what: &str| format!("acts only with {what}");
            checks.extend([
                ("k_delta", self.k_delta != d.k_delta && !matches!(self.source, SourceKind::Commanded | SourceKind::Desired), self.k_delta.to_string(), needs("source = \"commanded\" or \"desired\"")),
                ("observer_dead_time_cycles", self.observer_dead_time_cycles != d.observer_dead_time_cycles && self.source != SourceKind::Observer, self.observer_dead_time_cycles.to_string(), needs("source = \"observer\"")),
                ("observer_time_constant_ms", self.observer_time_constant_ms != d.observer_time_constant_ms && self.source != SourceKind::Observer, self.observer_time_constant_ms.to_string(), needs("source = \"observer\"")),
                ("n_p", self.n_p != d.n_p && !fitted, self.n_p.to_string(), needs("predictor = \"extrapolate\"")),
                ("latency_cycles", self.latency_cycles.is_some() && !extrapolating && !(self.is_motion_model() && self.supervised()), format!("{:?}", self.latency_cycles), needs("predictor = \"extrapolate\", \"linear\", \"adaptive\" or \"look-ahead\" (its fallback), or a supervised motion model")),
                ("predictor_file", self.predictor_file.is_some() && !fitted, format!("{:?}", self.predictor_file), needs("predictor = \"extrapolate\"")),
                ("fit_contour_seed", self.fit_contour_seed != d.fit_contour_seed && !built_in_fit, self.fit_contour_seed.to_string(), needs("the built-in eq. 19 fit (predictor = \"extrapolate\" without predictor_file)")),
                ("fit_duration_s", self.fit_duration_s != d.fit_duration_s && !built_in_fit, self.fit_duration_s.to_string(), needs("the built-in eq. 19 fit (predictor = \"extrapolate\" without predictor_file)")),
                ("ridge", self.ridge != d.ridge && !built_in_fit, self.ridge.to_string(), needs("the built-in eq. 19 fit")),
                ("map_bin_m", self.map_bin_m != d.map_bin_m && self.predictor != PredictorKind::Map, self.map_bin_m.to_string(), needs("predictor = \"map\"")),
                ("forgetting", self.forgetting != d.forgetting && !matches!(self.predictor, PredictorKind::Conveyor | PredictorKind::Parabola | PredictorKind::Oscillation), self.forgetting.to_string(), needs("a motion model (conveyor, parabola, oscillation)")),
                ("supervise", self.supervise.is_some() && !self.is_motion_model(), format!("{}", self.supervised()), needs("a motion model (conveyor, parabola, oscillation)")),
                ("forgetting", self.forgetting != d.forgetting && self.is_motion_model() && self.supervised(), self.forgetting.to_string(), "is chosen from the data when the model is supervised (the default for a motion model): give supervise = false for a fixed forgetting".into()),
                ("period_s", self.period_s != d.period_s && self.predictor != PredictorKind::Oscillation, self.period_s.to_string(), needs("predictor = \"oscillation\"")),
                ("estimate_period", self.estimate_period.is_some() && self.predictor != PredictorKind::Oscillation, format!("{}", self.estimating_period()), needs("predictor = \"oscillation\"")),
                ("gravity_m_s2", self.gravity_m_s2 != d.gravity_m_s2 && self.predictor != PredictorKind::Parabola, format!("{:?}", self.gravity_m_s2), needs("predictor = \"parabola\"")),
                ("smoothing_max_speed_m_s", self.smoothing_max_speed_m_s != d.smoothing_max_speed_m_s && !self.smoothing, self.smoothing_max_speed_m_s.to_string(), needs("smoothing = true")),
                ("smoothing_max_accel_m_s2", self.smoothing_max_accel_m_s2 != d.smoothing_max_accel_m_s2 && !self.smoothing, self.smoothing_max_accel_m_s2.to_string(), needs("smoothing = true")),
                ("identify_duration_s", self.identify_duration_s != d.identify_duration_s && self.feedforward != FeedforwardSpec::Identify, self.identify_duration_s.to_string(), needs("feedforward = \"identify\"")),
                ("identify_max_n_d", self.identify_max_n_d != d.identify_max_n_d && self.feedforward != FeedforwardSpec::Identify, self.identify_max_n_d.to_string(), needs("feedforward = \"identify\"")),
                ("switch_ramp_s", self.switch_ramp_s != d.switch_ramp_s && cell.task.switch.is_none(), self.switch_ramp_s.to_string(), needs("a [task.switch]")),
                ("fuse_desired", !self.fuse_desired.is_empty() && self.fuse.is_empty(), format!("{:?}", self.fuse_desired), needs("fused sensors (fuse = [...])")),
                ("profile_look_ahead", !self.profile_look_ahead && cell.task.profile.is_none(), "false".into(), needs("task.desired_profile")),
            ]);
            if let Some(e) = self.impedance_n_per_m
                && let Some(c) = (0..3).find(|&c| e[c] != 0.0 && !cell.task.components[c])
            {
                checks.push((
                    "impedance_n_per_m",
                    true,
                    format!("{e:?}"),
                    format!(
                        "component {} is not in task.components: an impedance acts only on a sensed component",
                        ["x", "y", "z"][c]
                    ),
                ));
            }
        }
        checks
            .into_iter()
            .find(|(_, set, _, _)| *set)
            .map(|(f, _, v, why)| (f, v, why))
    }
}
