//! What the types of a law cannot say: a pair of fields within one variant, and the fields
//! that act only with something in the task.

use crate::cell::Cell;

use super::flat::FieldError;
use super::*;

fn refused(field: &str, value: String, reason: impl Into<String>) -> FieldError {
    FieldError {
        field: field.to_owned(),
        value,
        reason: reason.into(),
    }
}

impl DesiredSpec {
    /// The pairs within a variant: eq. 19's fitting settings with a `predictor_file`, a motion
    /// model's `latency_cycles` without supervision or its `forgetting` with it, and
    /// `fuse_desired` without fused sensors.
    pub fn check(&self) -> Result<(), FieldError> {
        let fit = "acts only with the built-in eq. 19 fit (predictor = \"extrapolate\" without predictor_file)";
        // A predictor's file named empty (it would resolve to the scenario's folder).
        let file = match &self.predictor {
            PredictorSpec::Extrapolate(e) => e
                .predictor_file
                .as_ref()
                .map(|f| (f, "predictor_file", "written by `outerloop fit-predictor`")),
            p => p
                .map()
                .and_then(|m| m.map_file.as_ref())
                .map(|f| (f, "map_file", "a map saved by `outerloop run` or `drive`")),
        };
        if let Some((f, field, made_by)) = file
            && f.is_empty()
        {
            return Err(refused(
                field,
                "\"\"".into(),
                format!("must name a file ({made_by})"),
            ));
        }
        if let PredictorSpec::Extrapolate(e) = &self.predictor
            && e.predictor_file.is_some()
        {
            let d = Eq19Spec::default();
            if e.fit_contour_seed != d.fit_contour_seed {
                return Err(refused(
                    "fit_contour_seed",
                    e.fit_contour_seed.to_string(),
                    fit,
                ));
            }
            if e.fit_duration_s != d.fit_duration_s {
                return Err(refused("fit_duration_s", e.fit_duration_s.to_string(), fit));
            }
            if e.ridge != d.ridge {
                return Err(refused("ridge", e.ridge.to_string(), fit));
            }
        }
        // The limit acts where the map's commands can be bounded: a map that holds where it has
        // nothing (not `map` or `look-ahead`, whose fallbacks bound nothing), with a
        // feedforward (without one a command is the current prediction).
        if let Some(m) = self.predictor.map()
            && m.map_command_limit != MapSpec::default().map_command_limit
            && !(matches!(self.predictor, PredictorSpec::AdaptiveMap(_))
                && self.feedforward != FeedforwardSpec::None)
        {
            return Err(refused(
                "map_command_limit",
                m.map_command_limit.to_string(),
                "acts only with predictor = \"adaptive-map\" and a feedforward (the map whose commands the certificate bounds)",
            ));
        }
        if let Some(m) = self.predictor.motion() {
            if !m.supervised()
                && let Some(l) = m.latency_cycles
            {
                return Err(refused(
                    "latency_cycles",
                    l.to_string(),
                    "acts only with a supervised motion model (its linear extrapolation): remove supervise = false",
                ));
            }
            if m.supervised() && m.forgetting != MotionSpec::default().forgetting {
                return Err(refused(
                    "forgetting",
                    m.forgetting.to_string(),
                    "is chosen from the data when the model is supervised (the default for a motion model): give supervise = false for a fixed forgetting",
                ));
            }
        }
        if !self.fuse_desired.is_empty() && self.fuse.is_empty() {
            return Err(refused(
                "fuse_desired",
                format!("{:?}", self.fuse_desired),
                "acts only with fused sensors (fuse = [...])",
            ));
        }
        Ok(())
    }

    /// The fields that act only with something in the task: `switch_ramp_s` with a
    /// `[task.switch]`, `profile_look_ahead` with `task.desired_profile`, an impedance on a
    /// sensed component.
    pub fn check_on(&self, cell: &Cell) -> Result<(), FieldError> {
        if self.switch_ramp_s != 0.0 && cell.task.switch.is_none() {
            return Err(refused(
                "switch_ramp_s",
                self.switch_ramp_s.to_string(),
                "acts only with a [task.switch]",
            ));
        }
        if !self.profile_look_ahead && cell.task.profile.is_none() {
            return Err(refused(
                "profile_look_ahead",
                "false".into(),
                "acts only with task.desired_profile",
            ));
        }
        if let Some(e) = self.impedance_n_per_m
            && let Some(c) = (0..3).find(|&c| e[c] != 0.0 && !cell.task.components[c])
        {
            return Err(refused(
                "impedance_n_per_m",
                format!("{e:?}"),
                format!(
                    "component {} is not in task.components: an impedance acts only on a sensed component",
                    ["x", "y", "z"][c]
                ),
            ));
        }
        Ok(())
    }
}
