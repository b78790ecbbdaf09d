//! The forward-model abstraction: anything that predicts the signal matrix of a pose,
//! with a Jacobian for the refinement ([`crate::Refine::solve_model`]).

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::solver::{Jacobian, model_and_jacobian};
use crate::{CoilModel, GainMatrix, Pose, signal_matrix};

/// A forward model `Ŝ(pose)`.
pub trait FieldModel {
    /// The predicted signal matrix, `S[r][t]`; `None` where the model is undefined
    /// (e.g. a receiver point on a transmitter wire) or not finite.
    fn signals(&self, pose: &Pose) -> Option<Matrix3<f64>>;

    /// The signals and their Jacobian with respect to `(p, ε)` (position in metres, a
    /// small rotation of the attitude `Pᵀ ← exp([ε]×)·Pᵀ`), columns of `vec(Ŝ)`
    /// column-major, as [`model_and_jacobian`]. The default is central differences
    /// ([`central_difference_jacobian`]).
    fn signals_and_jacobian(&self, pose: &Pose) -> Option<(Matrix3<f64>, Jacobian)> {
        central_difference_jacobian(self, pose)
    }

    /// The gains of the dipole approximation of this model (for the closed-form start).
    fn dipole_gains(&self) -> &GainMatrix;

    /// A cheap approximation of the Jacobian for the refinement's iterations, if the
    /// model has one (the exact [`FieldModel::signals_and_jacobian`] is then evaluated
    /// once at the end, for the last step and the covariance). Default: none.
    fn approximate_jacobian(&self, _pose: &Pose) -> Option<Jacobian> {
        None
    }
}

/// The Jacobian of any model by central differences: steps `1e-6·R` in position and
/// `1e-6` rad in attitude (truncation ~1e-12 relative, rounding ~1e-10 relative).
/// 13 model evaluations.
///
/// # Reference
/// Nocedal & Wright, *Numerical Optimization*, 2nd ed., §8.1 (central differences).
pub fn central_difference_jacobian<M: FieldModel + ?Sized>(
    model: &M,
    pose: &Pose,
) -> Option<(Matrix3<f64>, Jacobian)> {
    let s0 = model.signals(pose)?;
    let r = pose.position_m.norm();
    let mut j = Jacobian::zeros();
    for k in 0..6 {
        let h = if k < 3 { 1e-6 * r.max(1e-9) } else { 1e-6 };
        let shifted = |sign: f64| {
            let mut e = Vector3::zeros();
            e[k % 3] = sign * h;
            if k < 3 {
                Pose::new(pose.position_m + e, pose.sensor_from_transmitter)
            } else {
                Pose::new(
                    pose.position_m,
                    pose.sensor_from_transmitter * Rotation3::new(-e),
                )
            }
        };
        let d = (model.signals(&shifted(1.0))? - model.signals(&shifted(-1.0))?) / (2.0 * h);
        j.column_mut(k).copy_from_slice(d.as_slice());
    }
    Some((s0, j))
}

/// The paper's dipole model with gains `G` (eq. 6), with the analytic Jacobian.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DipoleModel(pub GainMatrix);

impl FieldModel for DipoleModel {
    fn signals(&self, pose: &Pose) -> Option<Matrix3<f64>> {
        let s = signal_matrix(&self.0, pose);
        s.iter().all(|v| v.is_finite()).then_some(s)
    }
    fn signals_and_jacobian(&self, pose: &Pose) -> Option<(Matrix3<f64>, Jacobian)> {
        let (s, j) = model_and_jacobian(&self.0, pose);
        (s.iter().chain(j.iter()).all(|v| v.is_finite())).then_some((s, j))
    }
    fn dipole_gains(&self) -> &GainMatrix {
        &self.0
    }
}

impl FieldModel for CoilModel {
    fn signals(&self, pose: &Pose) -> Option<Matrix3<f64>> {
        CoilModel::signals(self, pose)
    }
    /// Analytic: the dipole model's for the ideal model,
    /// [`CoilModel::signals_and_analytic_jacobian`] otherwise.
    fn signals_and_jacobian(&self, pose: &Pose) -> Option<(Matrix3<f64>, Jacobian)> {
        if self.is_ideal() {
            DipoleModel(*self.gains()).signals_and_jacobian(pose)
        } else {
            self.signals_and_analytic_jacobian(pose)
        }
    }
    fn dipole_gains(&self) -> &GainMatrix {
        self.gains()
    }
    /// The analytic dipole Jacobian with the model's gains (non-ideal models only): for
    /// nearly ideal coils it is within a few per cent of the exact one.
    fn approximate_jacobian(&self, pose: &Pose) -> Option<Jacobian> {
        if self.is_ideal() {
            return None;
        }
        let (_, j) = model_and_jacobian(self.gains(), pose);
        j.iter().all(|v| v.is_finite()).then_some(j)
    }
}
