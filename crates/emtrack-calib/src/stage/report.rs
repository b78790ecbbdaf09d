//! What a stage calibration reports beside its file: the residual per input file (and
//! the quadrature ratio there), whether the quadrature explains the misfit, the worst
//! records, and the problems that refuse the file.

use emtrack_sim::stats::median;

use super::StageCalibration;

/// `√(Σ v² / n)` (0 for no values).
fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

/// The residual of the records of one file.
#[derive(Debug, Clone, PartialEq)]
pub struct FileResidual {
    /// The file.
    pub file: String,
    /// Residual RMS of its records used.
    pub residual_rms: f64,
    /// Its records used.
    pub records: usize,
    /// Median and maximum quadrature ratio `‖s_quadrature‖/‖s‖`, where recorded.
    pub quadrature: Option<(f64, f64)>,
}

/// The report of a stage calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct StageReport {
    /// Per file, in the order the files first appear.
    pub per_file: Vec<FileResidual>,
    /// Correlation of the per-record quadrature ratio with the residual, and the number
    /// of records it is over (more than 2 with a quadrature ratio).
    pub quadrature_correlation: Option<(f64, usize)>,
    /// The five records with the largest residual, `(index, residual)`.
    pub worst: Vec<(usize, f64)>,
}

impl StageCalibration {
    /// The report.
    pub fn report(&self) -> StageReport {
        let recs = &self.records;
        let residuals = self.residuals();
        let mut files: Vec<String> = Vec::new();
        for r in recs {
            if !files.contains(&r.file) {
                files.push(r.file.clone());
            }
        }
        let per_file = files
            .into_iter()
            .map(|f| {
                let v: Vec<f64> = residuals
                    .iter()
                    .filter(|(i, _)| recs[*i].file == f)
                    .map(|(_, r)| *r)
                    .collect();
                let q: Vec<f64> = residuals
                    .iter()
                    .filter(|(i, _)| recs[*i].file == f)
                    .filter_map(|(i, _)| recs[*i].quadrature_ratio)
                    .collect();
                FileResidual {
                    residual_rms: rms(&v),
                    records: v.len(),
                    quadrature: (!q.is_empty())
                        .then(|| (median(&q), q.iter().fold(0.0, |a: f64, b| a.max(*b)))),
                    file: f,
                }
            })
            .collect();
        // Does the quadrature (eddy currents, phase errors) explain the misfit?
        let pairs: Vec<(f64, f64)> = residuals
            .iter()
            .filter_map(|(i, r)| recs[*i].quadrature_ratio.map(|q| (q, *r)))
            .collect();
        let quadrature_correlation = (pairs.len() > 2).then(|| {
            let n = pairs.len() as f64;
            let (mq, mr) = (
                pairs.iter().map(|p| p.0).sum::<f64>() / n,
                pairs.iter().map(|p| p.1).sum::<f64>() / n,
            );
            let cov: f64 = pairs.iter().map(|p| (p.0 - mq) * (p.1 - mr)).sum();
            let vq: f64 = pairs.iter().map(|p| (p.0 - mq).powi(2)).sum();
            let vr: f64 = pairs.iter().map(|p| (p.1 - mr).powi(2)).sum();
            (cov / (vq * vr).sqrt(), pairs.len())
        });
        let mut worst = residuals;
        worst.sort_by(|a, b| b.1.total_cmp(&a.1));
        worst.truncate(5);
        StageReport {
            per_file,
            quadrature_correlation,
            worst,
        }
    }

    /// What makes the fit unfit to write: an undetermined parameter, a residual RMS
    /// above `max_residual`.
    pub fn problems(&self, max_residual: f64) -> Vec<String> {
        let fit = &self.fit;
        let mut problems = Vec::new();
        if let Some(p) = fit.undetermined() {
            problems.push(format!(
                "the records do not determine {p} (variance inflation {:.1e}): add poses that vary it, or fix it in the start",
                fit.worst.1
            ));
        }
        if fit.residual_rms.is_nan() || fit.residual_rms > max_residual {
            problems.push(format!(
                "the residual RMS {:.3} % is above --max-residual {:.3} %: wrong start frames (a local minimum), wrong records, or a field the model does not describe",
                100.0 * fit.residual_rms,
                100.0 * max_residual
            ));
        }
        problems
    }
}
