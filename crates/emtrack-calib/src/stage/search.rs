//! The start of the stage fit: the nominal frames, or a global search over the
//! transmitter's place and orientation (and the sensor's orientation on the mover),
//! candidates scored with linear gains and the best refined.

use emtrack_core::CoilModel;
use emtrack_core::calibration::{
    FitError, STAGE_FIT_UNKNOWNS, StageFit, StageFitResult, StageFrames, StageObservation,
};
use emtrack_core::nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::{SourcedRecord, StageError};

fn iso(p: Vector3<f64>, r: UnitQuaternion<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(p), r)
}

/// The 24 rotations that map coordinate axes onto coordinate axes.
pub fn axis_rotations() -> Vec<UnitQuaternion<f64>> {
    let mut out: Vec<UnitQuaternion<f64>> = Vec::new();
    let h = std::f64::consts::FRAC_PI_2;
    for a in 0..4 {
        for b in 0..4 {
            for c in 0..4 {
                let q = UnitQuaternion::from_euler_angles(a as f64 * h, b as f64 * h, c as f64 * h);
                if !out.iter().any(|o| o.angle_to(&q) < 1e-6) {
                    out.push(q);
                }
            }
        }
    }
    out
}

/// The 12 best-scored start frames of the global search.
pub fn global_search(
    fitter: &StageFit,
    model: &CoilModel,
    nominal: Option<&StageFrames>,
    obs: &[StageObservation],
) -> Vec<StageFrames> {
    let rotations = axis_rotations();
    let centre = nominal.map_or(Vector3::zeros(), |f| {
        f.stage_from_transmitter.translation.vector
    });
    let base_sensor = nominal.map_or(Isometry3::identity(), |f| f.mover_from_sensor);
    // Positions: the nominal place ± 10 cm, or without one a shell of 0.15–0.3 m.
    let cube = |i: usize| {
        Vector3::new(
            (i % 3) as f64 - 1.0,
            ((i / 3) % 3) as f64 - 1.0,
            (i / 9) as f64 - 1.0,
        )
    };
    let mut places = Vec::new();
    if nominal.is_some() {
        for i in 0..27 {
            places.push(centre + cube(i) * 0.1);
        }
    } else {
        for r in [0.15, 0.25] {
            for i in 0..27 {
                let d = cube(i);
                if d.norm() > 0.0 {
                    places.push(d.normalize() * r);
                }
            }
        }
    }
    // Subsample the records for scoring.
    let step = (obs.len() / 60).max(1);
    let sample: Vec<StageObservation> = obs.iter().step_by(step).copied().collect();
    let mut scored = Vec::new();
    for rt in &rotations {
        for rs in &rotations {
            for p in &places {
                let frames = StageFrames {
                    stage_from_transmitter: iso(*p, *rt),
                    mover_from_sensor: iso(base_sensor.translation.vector, *rs),
                };
                if let Some(score) = fitter.start_score(model, &frames, &sample) {
                    scored.push((score, frames));
                }
            }
        }
    }
    scored.sort_by(|a, b| a.0.total_cmp(&b.0));
    scored.into_iter().take(12).map(|(_, f)| f).collect()
}

/// A fit error, naming the record at fault where it names one.
pub fn fit_error(error: FitError, recs: &[SourcedRecord]) -> StageError {
    match error {
        FitError::NonFinite { point, .. }
        | FitError::ZeroSignal { point }
        | FitError::AtCentre { point } => {
            let r = &recs[point];
            StageError::AtRecord {
                source_name: r.source.clone(),
                line: r.line,
                error,
            }
        }
        error => StageError::Fit(error),
    }
}

/// The fit from the nominal start, or from the global search where that leaves more
/// than `good` residual; with which start. `log` gets the progress lines.
pub fn fit_with_search(
    fitter: &StageFit,
    start: &CoilModel,
    nominal: Option<&StageFrames>,
    obs: &[StageObservation],
    recs: &[SourcedRecord],
    good: f64,
    log: &mut dyn FnMut(&str) -> std::io::Result<()>,
) -> Result<(StageFitResult, &'static str), StageError> {
    let mut best: Option<StageFitResult> = None;
    if let Some(f) = nominal {
        match fitter.fit(start, f, obs) {
            Ok(r) => best = Some(r),
            Err(
                e @ (FitError::NonFinite { .. }
                | FitError::ZeroSignal { .. }
                | FitError::TooFewPoints { .. }),
            ) => {
                return Err(fit_error(e, recs));
            }
            Err(e) => log(&format!("fit from the nominal start failed: {e}"))?,
        }
        if let Some(b) = best {
            if b.residual_rms <= good {
                return Ok((b, "nominal start"));
            }
            log(&format!(
                "fit from the nominal start leaves {:.2} % residual: searching the transmitter's place and orientation",
                100.0 * b.residual_rms
            ))?;
            best = Some(b);
        }
    }
    if obs.len() < fitter.min_points() {
        return Err(fit_error(
            FitError::TooFewPoints {
                points: obs.len(),
                needed: fitter.min_points(),
                unknowns: STAGE_FIT_UNKNOWNS,
                model: "stage calibration (frames, gains, centres, axes)",
            },
            recs,
        ));
    }
    for frames in global_search(fitter, start, nominal, obs) {
        if let Ok(r) = fitter.fit(start, &frames, obs) {
            let better = best
                .as_ref()
                .is_none_or(|b| r.residual_rms < b.residual_rms);
            if better {
                best = Some(r);
            }
            if best.as_ref().is_some_and(|b| b.residual_rms <= good) {
                break;
            }
        }
    }
    best.map(|b| (b, "global search"))
        .ok_or(StageError::NoStartConverged)
}

#[cfg(test)]
mod tests {
    #[test]
    fn there_are_24_axis_rotations() {
        assert_eq!(super::axis_rotations().len(), 24);
    }
}
