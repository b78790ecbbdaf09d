//! The accuracy evaluation: a grid of positions over a workspace, several orientations
//! at each, noisy signal matrices (iid Gaussian), N trials per point, solved with the
//! isotropic model, the anisotropic closed form and the refined (maximum-likelihood)
//! solution; statistics per method beside the Cramér–Rao bound. In the spirit of the
//! standard assessment protocols for electromagnetic trackers.
//!
//! # Reference
//! Hummel et al., "Design and application of an assessment protocol for
//! electromagnetic tracking systems", Med. Phys. 32 (2005); Frantz et al., "Accuracy
//! assessment protocols for electromagnetic tracking systems", Phys. Med. Biol. 48
//! (2003).

mod grid;
mod summary;
mod trial;

use emtrack_core::{CoilModel, GainError, GainMatrix, Hemisphere, nalgebra::Vector3};
use rayon::prelude::*;

pub use grid::{Grid, MAX_EVALUATIONS, MAX_POINTS, orientation};
pub use summary::{MethodStats, method_stats};
pub use trial::PointResult;

use crate::Noise;
use crate::stats::rms;

/// The three methods compared, in the order of every per-method array.
pub const METHODS: [&str; 3] = [
    "isotropic closed form",
    "anisotropic closed form",
    "refined (ML)",
];

/// Why an evaluation cannot run.
#[derive(Debug, thiserror::Error)]
pub enum EvaluateError {
    /// The gains have no usable isotropic mean.
    #[error("isotropic mean of the gains")]
    IsotropicMean(#[source] GainError),
    /// The grid is too large to evaluate.
    #[error("{0} grid points: use a coarser --grid-mm")]
    TooManyPoints(usize),
}

/// An evaluation's set-up.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// The simulated hardware (point dipoles or characterized coils); its gain matrix
    /// is the gains of the closed forms.
    pub hardware: CoilModel,
    /// Whether the refined method and the bound use the hardware's coil model (else
    /// the dipole model with its gains).
    pub characterized: bool,
    /// The isotropic model: the mean of the gains.
    pub isotropic: GainMatrix,
    /// The hemisphere of the closed forms.
    pub hemisphere: Hemisphere,
    /// Noise on each signal matrix.
    pub noise: Noise,
    /// Trials per point and orientation.
    pub trials: usize,
    /// Orientations per point ([`orientation`]).
    pub orientations: usize,
    /// The grid of positions.
    pub grid: Grid,
    /// Seed of the noise.
    pub seed: u64,
}

/// An evaluation's results.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The grid points.
    pub points: Vec<Vector3<f64>>,
    /// One result per (point, orientation), point-major.
    pub items: Vec<PointResult>,
    /// The statistics per method, in the order of [`METHODS`].
    pub methods: Vec<MethodStats>,
    /// RMS over the grid of the position bound, mm.
    pub crb_position_rms_mm: f64,
    /// RMS over the grid of the attitude bound, degrees.
    pub crb_attitude_rms_deg: f64,
}

impl Evaluation {
    /// The set-up for `hardware` on the +x hemisphere.
    pub fn new(
        hardware: CoilModel,
        characterized: bool,
        noise: Noise,
        trials: usize,
        orientations: usize,
        grid: Grid,
        seed: u64,
    ) -> Result<Self, EvaluateError> {
        let isotropic = hardware
            .gains()
            .isotropic_mean()
            .map_err(EvaluateError::IsotropicMean)?;
        Ok(Self {
            hardware,
            characterized,
            isotropic,
            hemisphere: Hemisphere::PLUS_X,
            noise,
            trials,
            orientations,
            grid,
            seed,
        })
    }

    /// The number of (point, orientation) pairs [`Evaluation::run`] evaluates.
    pub fn work_items(&self) -> usize {
        self.grid.points().len() * self.orientations
    }

    /// Runs every (point, orientation) in parallel, calling `progress` after each, and
    /// summarizes. Deterministic for the seed (independent of the thread count).
    pub fn run(&self, progress: &(dyn Fn() + Sync)) -> Result<Outcome, EvaluateError> {
        let points = self.grid.points();
        if points.len() > MAX_POINTS as usize {
            return Err(EvaluateError::TooManyPoints(points.len()));
        }
        let work: Vec<(usize, usize)> = (0..points.len())
            .flat_map(|i| (0..self.orientations).map(move |o| (i, o)))
            .collect();
        let items: Vec<PointResult> = work
            .par_iter()
            .map(|&(i, o)| {
                let item = self.run_point(i, o, points[i]);
                progress();
                item
            })
            .collect();
        let methods = METHODS
            .iter()
            .enumerate()
            .map(|(m, &name)| {
                method_stats(
                    &items,
                    &points,
                    self.orientations,
                    self.grid.step_m,
                    m,
                    name,
                )
            })
            .collect();
        let finite = |f: fn(&PointResult) -> f64| -> Vec<f64> {
            items.iter().map(f).filter(|v| v.is_finite()).collect()
        };
        Ok(Outcome {
            crb_position_rms_mm: rms(&finite(|it| it.crb_position_m)) * 1e3,
            crb_attitude_rms_deg: rms(&finite(|it| it.crb_attitude_rad)).to_degrees(),
            points,
            items,
            methods,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_anisotropic_models_beat_the_isotropic_one_and_approach_the_bound() {
        let ev = Evaluation::new(
            CoilModel::ideal(GainMatrix::paper_simulation()),
            false,
            Noise::Relative(1e-3),
            20,
            2,
            Grid {
                workspace_m: [0.2, 0.3, -0.05, 0.05, 0.0, 0.0],
                step_m: 0.05,
            },
            1,
        )
        .unwrap();
        let out = ev.run(&|| ()).unwrap();
        assert_eq!(out.items.len(), 3 * 3 * 2);
        let [iso, aniso, refined] = [0, 1, 2].map(|m| &out.methods[m]);
        assert!(iso.position_rms_mm > 5.0 * aniso.position_rms_mm);
        assert!(refined.position_rms_over_crb < 1.5, "{refined:?}");
        assert_eq!(refined.failures, 0);
        // Deterministic.
        assert_eq!(ev.run(&|| ()).unwrap().methods, out.methods);
    }
}
