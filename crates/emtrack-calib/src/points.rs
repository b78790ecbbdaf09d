//! Gains (and the transmitter offset) by least squares from any number of known poses,
//! with the points that do not fit screened out and the fit repeated.

use emtrack_core::calibration::{
    FitError, FitResult, GainModel, Observation, PointsFit, Weighting, point_residual,
};
use emtrack_core::{GainError, GainMatrix};
use emtrack_io::CalibrationFile;

use crate::record::{Provenance, float, int, mat3, text, vec3};

/// Outliers: points whose weighted residual is above 5× the median one (and above
/// rounding level), by 0-based index. None below 5 points.
pub fn outliers(fit: &FitResult, obs: &[Observation], weighting: Weighting) -> Vec<usize> {
    if obs.len() < 5 {
        return Vec::new();
    }
    let e: Vec<f64> = obs
        .iter()
        .map(|o| point_residual(&fit.gains, &fit.offset_m, o, weighting))
        .collect();
    let mut sorted = e.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    (0..obs.len())
        .filter(|&i| {
            let w = match weighting {
                Weighting::Relative => 1.0 / obs[i].s.amax(),
                Weighting::Uniform => 1.0,
            };
            e[i] > 5.0 * median && e[i] > 1e-9 * w * obs[i].s.norm()
        })
        .collect()
}

/// Why known poses give no calibration.
#[derive(Debug, thiserror::Error)]
pub enum PointsError {
    /// The fit refused; `point` is the index (in the whole input) of the point at
    /// fault, where the error names one.
    #[error("{error}")]
    Fit {
        /// The error.
        error: FitError,
        /// The 0-based index in the input of the point the error names.
        point: Option<usize>,
    },
    /// After screening, too few points fit the model.
    #[error("only {used} of {total} points fit the model; the {model} fit needs at least {needed}")]
    TooFewFit {
        /// The points that fit.
        used: usize,
        /// All points.
        total: usize,
        /// The outliers, 0-based indices.
        outliers: Vec<usize>,
        /// The model's name.
        model: &'static str,
        /// The fit's minimum.
        needed: usize,
    },
    /// The fitted gains are not a usable gain matrix.
    #[error("fitted {0}")]
    Gains(GainError),
}

/// A fit of known poses after screening.
#[derive(Debug, Clone)]
pub struct PointsCalibration {
    /// The fitter (model, offset, weighting).
    pub fitter: PointsFit,
    /// The fit on the points kept.
    pub fit: FitResult,
    /// The gains.
    pub gains: GainMatrix,
    /// All the points given.
    pub points_in_file: usize,
    /// The points that do not fit (0-based indices).
    pub outliers: Vec<usize>,
    /// Whether they were excluded from the fit.
    pub outliers_excluded: bool,
}

/// Fits `all`, drops the points that do not fit ([`outliers`]) and refits until the
/// set is stable (at most 5 rounds); with `keep_outliers` only reports them.
pub fn calibrate_points(
    all: &[Observation],
    fitter: PointsFit,
    keep_outliers: bool,
) -> Result<PointsCalibration, PointsError> {
    let fit_err = |error: FitError, idx: &[usize]| {
        let point = match error {
            FitError::NonFinite { point, .. }
            | FitError::ZeroSignal { point }
            | FitError::AtCentre { point } => Some(idx[point]),
            _ => None,
        };
        PointsError::Fit { error, point }
    };
    let weighting = fitter.weighting;
    let mut used: Vec<usize> = (0..all.len()).collect();
    let subset = |used: &[usize]| used.iter().map(|&i| all[i]).collect::<Vec<_>>();
    let mut fit = fitter.fit(&subset(&used)).map_err(|e| fit_err(e, &used))?;
    let mut flagged = outliers(&fit, all, weighting);
    if !keep_outliers {
        for _ in 0..5 {
            let next: Vec<usize> = (0..all.len()).filter(|i| !flagged.contains(i)).collect();
            if next == used {
                break;
            }
            if next.len() < fitter.min_points() {
                return Err(PointsError::TooFewFit {
                    used: next.len(),
                    total: all.len(),
                    outliers: flagged,
                    model: fitter.model.name(),
                    needed: fitter.min_points(),
                });
            }
            used = next;
            fit = fitter.fit(&subset(&used)).map_err(|e| fit_err(e, &used))?;
            flagged = outliers(&fit, all, weighting);
        }
    }
    let gains = GainMatrix::new(fit.gains).map_err(PointsError::Gains)?;
    Ok(PointsCalibration {
        fitter,
        fit,
        gains,
        points_in_file: all.len(),
        outliers: flagged,
        outliers_excluded: !keep_outliers,
    })
}

/// The unit of a residual under `weighting`.
pub fn residual_unit(weighting: Weighting) -> &'static str {
    if weighting == Weighting::Relative {
        "relative to each matrix's largest element"
    } else {
        "signal units"
    }
}

/// The name of `weighting` in files.
pub fn weights_name(weighting: Weighting) -> &'static str {
    if weighting == Weighting::Relative {
        "relative"
    } else {
        "uniform"
    }
}

impl PointsCalibration {
    /// The calibration file; `lines[i]` is the input line of point `i` (for
    /// `outlier_lines`).
    pub fn to_calibration_file(&self, provenance: &Provenance, lines: &[u64]) -> CalibrationFile {
        let (fit, fit_offset) = (&self.fit, self.fitter.fit_offset);
        let weighting = self.fitter.weighting;
        let mut cal = CalibrationFile::new(self.gains);
        if fit_offset {
            cal.transmitter_offset_m = Some([fit.offset_m.x, fit.offset_m.y, fit.offset_m.z]);
        }
        provenance.insert_into(&mut cal, "points");
        let x = &mut cal.extra;
        let mut fitted = vec![text("gains")];
        if fit_offset {
            fitted.push(text("transmitter_offset_m"));
        }
        x.insert("fitted".into(), toml::Value::Array(fitted));
        x.insert(
            "model".into(),
            text(if self.fitter.model == GainModel::RankOne {
                "rank-one"
            } else {
                "full"
            }),
        );
        x.insert("weights".into(), text(weights_name(weighting)));
        x.insert("points".into(), int(fit.points));
        x.insert("points_in_file".into(), int(self.points_in_file));
        x.insert(
            "outlier_lines".into(),
            toml::Value::Array(
                self.outliers
                    .iter()
                    .map(|&i| toml::Value::Integer(lines[i] as i64))
                    .collect(),
            ),
        );
        x.insert(
            "outliers_excluded".into(),
            toml::Value::Boolean(self.outliers_excluded),
        );
        x.insert("unknowns".into(), int(fit.unknowns));
        x.insert("residual_rms".into(), float(fit.residual_rms));
        x.insert("residual_unit".into(), text(residual_unit(weighting)));
        x.insert("gain_std_err".into(), mat3(&fit.gain_std_err));
        if fit_offset {
            x.insert("offset_std_err_m".into(), vec3(&fit.offset_std_err_m));
        }
        if let Some((k, c)) = fit.factors {
            x.insert("receiver_k".into(), vec3(&k));
            x.insert("transmitter_c".into(), vec3(&c));
            x.insert(
                "factor_scale".into(),
                text("C_x = 1 (only K·Cᵀ is observable)"),
            );
        }
        cal
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use emtrack_core::signal_matrix;
    use emtrack_sim::random_poses;
    use rand::{SeedableRng, rngs::StdRng};

    #[test]
    fn a_corrupted_point_is_flagged_excluded_and_the_gains_recovered() {
        let truth = GainMatrix::paper_simulation();
        let mut rng = StdRng::seed_from_u64(2);
        let mut obs: Vec<Observation> = random_poses(30, &mut rng)
            .into_iter()
            .map(|p| Observation {
                position_m: p.position_m,
                sensor_from_transmitter: p.sensor_from_transmitter,
                s: signal_matrix(&truth, &p),
            })
            .collect();
        obs[7].s *= 1.5;
        let cal = calibrate_points(&obs, PointsFit::default(), false).unwrap();
        assert_eq!(cal.outliers, vec![7]);
        assert_eq!(cal.fit.points, 29);
        assert!((cal.gains.matrix() - truth.matrix()).amax() < 1e-6 * truth.matrix().amax());
        let kept = calibrate_points(&obs, PointsFit::default(), true).unwrap();
        assert_eq!(kept.fit.points, 30);
        assert_eq!(kept.outliers, vec![7]);
    }
}
