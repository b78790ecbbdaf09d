//! Calibration on a motion stage or robot: records `{stage_from_mover, s}` → the coils
//! (gains, centres, axes) and both frames, `stage_from_transmitter` and
//! `mover_from_sensor`, fitted jointly; duplicated records counted once, the records
//! that do not fit (residual above 5× the median) excluded and the fit repeated.

mod file;
mod report;
mod search;

use emtrack_core::CoilModel;
use emtrack_core::calibration::{
    FitError, StageFit, StageFitResult, StageFrames, StageObservation, stage_residual,
};
use emtrack_io::stage::StageRecord;
use emtrack_sim::stats::median;

pub use file::CorrectionOutcome;
pub use report::{FileResidual, StageReport};
pub use search::{axis_rotations, fit_error, fit_with_search, global_search};

/// A stage record with where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct SourcedRecord {
    /// The input it was read from.
    pub source: String,
    /// Its line there.
    pub line: u64,
    /// The file it names (`"file"`), else the input.
    pub file: String,
    /// The observation.
    pub obs: StageObservation,
    /// `‖s_quadrature‖_F / ‖s‖_F`, where the record has `s_quadrature`.
    pub quadrature_ratio: Option<f64>,
}

impl SourcedRecord {
    /// A record read from input `name`.
    pub fn new(r: StageRecord, name: &str) -> Self {
        let quadrature_ratio = r
            .s_quadrature
            .map(|q| q.norm() / r.observation.s.norm())
            .filter(|v| v.is_finite());
        Self {
            file: r.file.clone().unwrap_or_else(|| name.to_string()),
            source: name.to_string(),
            line: r.line,
            obs: r.observation,
            quadrature_ratio,
        }
    }
}

/// Why a stage calibration failed.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// The fit refused a record.
    #[error("{source_name}: line {line}: {error}")]
    AtRecord {
        /// The input.
        source_name: String,
        /// The record's line.
        line: u64,
        /// Why.
        error: FitError,
    },
    /// The fit refused.
    #[error("calibrate stage: {0}")]
    Fit(FitError),
    /// Neither the nominal start nor the search converged.
    #[error("calibrate stage: no start converged")]
    NoStartConverged,
    /// Writing the progress lines failed.
    #[error(transparent)]
    Log(#[from] std::io::Error),
}

/// A stage calibration.
#[derive(Debug, Clone)]
pub struct StageCalibration {
    /// The fitter.
    pub fitter: StageFit,
    /// The fit on the records used.
    pub fit: StageFitResult,
    /// Which start: "nominal start" or "global search".
    pub start: &'static str,
    /// The records, duplicates counted once.
    pub records: Vec<SourcedRecord>,
    /// The duplicated records dropped.
    pub duplicates: usize,
    /// The records used (indices into `records`).
    pub used: Vec<usize>,
    /// The records excluded by screening, with their residual.
    pub excluded: Vec<(usize, f64)>,
}

/// Drops duplicated records (same pose and signals); returns how many.
fn dedupe(recs: &mut Vec<SourcedRecord>) -> usize {
    let before = recs.len();
    let mut seen = std::collections::HashSet::new();
    recs.retain(|r| {
        let key: Vec<u64> = r
            .obs
            .s
            .iter()
            .chain(r.obs.stage_from_mover.translation.vector.iter())
            .chain(r.obs.stage_from_mover.rotation.coords.iter())
            .map(|v| v.to_bits())
            .collect();
        seen.insert(key)
    });
    before - recs.len()
}

/// Calibrates: duplicates counted once (`on_duplicates` is told how many, if any, before
/// the fit), the fit from `nominal` or the global search (progress lines to `log`),
/// then up to 3 rounds of screening unless `keep_outliers`. `good`: the residual a
/// start must reach to end the search.
#[allow(clippy::too_many_arguments)]
pub fn calibrate_stage(
    mut records: Vec<SourcedRecord>,
    start: &CoilModel,
    nominal: Option<&StageFrames>,
    fitter: StageFit,
    good: f64,
    keep_outliers: bool,
    log: &mut dyn FnMut(&str) -> std::io::Result<()>,
) -> Result<StageCalibration, StageError> {
    let duplicates = dedupe(&mut records);
    if duplicates > 0 {
        log(&format!(
            "screening: {duplicates} duplicated record(s) (same pose and signals) counted once"
        ))?;
    }
    let obs: Vec<StageObservation> = records.iter().map(|r| r.obs).collect();
    let (mut fit, how) = fit_with_search(&fitter, start, nominal, &obs, &records, good, log)?;
    // Screening: records whose residual is above 5× the median are excluded, refitted.
    let mut excluded: Vec<(usize, f64)> = Vec::new();
    let mut used: Vec<usize> = (0..records.len()).collect();
    if !keep_outliers {
        for _ in 0..3 {
            let res: Vec<f64> = used
                .iter()
                .map(|&i| {
                    stage_residual(&fit.model, &fit.frames, &obs[i], fitter.weighting)
                        .unwrap_or(f64::INFINITY)
                })
                .collect();
            let limit = 5.0 * median(&res);
            let bad: Vec<(usize, f64)> = used
                .iter()
                .zip(&res)
                .filter(|(_, r)| r.is_nan() || **r > limit)
                .map(|(&i, &r)| (i, r))
                .collect();
            if bad.is_empty() {
                break;
            }
            excluded.extend(&bad);
            used.retain(|i| !bad.iter().any(|(b, _)| b == i));
            let sub: Vec<StageObservation> = used.iter().map(|&i| obs[i]).collect();
            fit = fitter
                .fit(&fit.model, &fit.frames, &sub)
                .map_err(|e| fit_error(e, &records))?;
        }
    }
    Ok(StageCalibration {
        fitter,
        fit,
        start: how,
        records,
        duplicates,
        used,
        excluded,
    })
}

impl StageCalibration {
    /// The residual of each record used, `(index, residual)` (NaN where undefined).
    pub fn residuals(&self) -> Vec<(usize, f64)> {
        self.used
            .iter()
            .map(|&i| {
                (
                    i,
                    stage_residual(
                        &self.fit.model,
                        &self.fit.frames,
                        &self.records[i].obs,
                        self.fitter.weighting,
                    )
                    .unwrap_or(f64::NAN),
                )
            })
            .collect()
    }
}
