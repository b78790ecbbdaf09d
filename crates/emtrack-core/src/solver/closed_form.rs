//! The paper's closed-form location and orientation algorithm (eq. 7–17).

use nalgebra::{Matrix3, Vector3};

use crate::{GainMatrix, Hemisphere, Pose, SolveError, solver::nearest_rotation};

/// Which eigenvalue of `Y` the pointing vector belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EigenvalueChoice {
    /// `λ = 2w/3`, exactly as printed (the paper, eq. 11). Exact for noise-free data
    /// with the right gains; otherwise the cofactor rows of `Y − λI` mix in the other
    /// eigenvectors at first order in the error.
    Paper,
    /// `λ = 2w/3` polished by Newton's method on `det(Y − λI) = 0` to the largest
    /// eigenvalue of `Y`, so that the cofactor row is an exact eigenvector of `Y`
    /// (the least-squares pointing vector). Identical to `Paper` on noise-free data;
    /// costs a few nanoseconds.
    #[default]
    Polished,
}

/// The closed-form solver and its options.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClosedForm {
    /// How `λ` is chosen.
    pub eigenvalue: EigenvalueChoice,
}

/// Below this `|det(F)|·R⁹/2` (1 for a dipole field) the matrix counts as rank-deficient.
const RANK_TOLERANCE: f64 = 1e-6;
/// Below this largest-cofactor-row norm, relative to `λ²` (`9/(16√3) ≈ 0.32` for a dipole
/// field), `Y` has no distinct largest eigenvalue.
const POINTING_TOLERANCE: f64 = 1e-9;

/// Solve `s` with the default options ([`ClosedForm::default`]).
pub fn closed_form(
    s: &Matrix3<f64>,
    gains: &GainMatrix,
    hemisphere: &Hemisphere,
) -> Result<Pose, SolveError> {
    ClosedForm::default().solve(s, gains, hemisphere)
}

/// Adjugate of a symmetric matrix (upper triangle read), returned as its three rows.
#[inline]
fn symmetric_adjugate(a: &Matrix3<f64>) -> [Vector3<f64>; 3] {
    let (a00, a01, a02) = (a[(0, 0)], a[(0, 1)], a[(0, 2)]);
    let (a11, a12, a22) = (a[(1, 1)], a[(1, 2)], a[(2, 2)]);
    let c00 = a11 * a22 - a12 * a12;
    let c01 = a12 * a02 - a01 * a22;
    let c02 = a01 * a12 - a11 * a02;
    let c11 = a00 * a22 - a02 * a02;
    let c12 = a01 * a02 - a00 * a12;
    let c22 = a00 * a11 - a01 * a01;
    [
        Vector3::new(c00, c01, c02),
        Vector3::new(c01, c11, c12),
        Vector3::new(c02, c12, c22),
    ]
}

impl ClosedForm {
    /// The options that reproduce the paper's algorithm as printed (`λ = 2w/3`).
    pub fn paper() -> Self {
        Self {
            eigenvalue: EigenvalueChoice::Paper,
        }
    }

    /// The pose of the sensor from a signal matrix `s` (`S[r][t]`, SPEC §2).
    ///
    /// 1. `F = S ⊘ G = −P·M/R³` and `Y = FᵀF = M²/R⁶` (eq. 7–8). `F` is first divided
    ///    by its largest element so that no product over- or underflows.
    /// 2. `w = tr Y = 6/R⁶`, so `R = (6/w)^(1/6)` (eq. 9).
    /// 3. The pointing vector `u` is the eigenvector of `Y` for `λ = 4/R⁶ = 2w/3`
    ///    (eq. 10–11). Every row of the adjugate of `Y − λI` (the cofactors `l_pq` of
    ///    eq. 12) is a multiple of `uᵀ`; the row of largest norm is the best
    ///    conditioned (the paper's "maximal ponderance", eq. 12), which is what keeps
    ///    the method accurate at every angle, including `u` along a coordinate axis
    ///    where the other rows vanish. The sign of `u` is the hemisphere's.
    /// 4. `P = −R³·F·M⁻¹` with `M⁻¹ = (3I − M²)/2 = (3I − (6/w)Y)/2` (eq. 14–16).
    /// 5. With noise or inexact (e.g. isotropic) gains that `P` is not orthogonal; it is
    ///    projected onto the nearest rotation ([`nearest_rotation`]), the
    ///    maximum-likelihood rotation for isotropic noise on `P`. The projection costs
    ///    a few 3×3 Newton steps (well under the solver's total), and it is what makes
    ///    the attitude a rotation at all: Euler angles, quaternions and OpenIGTLink
    ///    matrices of a non-orthogonal `P` would each disagree with the others.
    ///
    /// Degenerate input gives an error, never a NaN pose: non-finite elements, an
    /// all-zero matrix, a (nearly) singular `F` (a dead coil), `det P < 0` (a sign
    /// flip), a `Y` without a distinct largest eigenvalue, or a distance beyond f64.
    ///
    /// # Reference
    /// The paper, eq. 7–16.
    pub fn solve(
        &self,
        s: &Matrix3<f64>,
        gains: &GainMatrix,
        hemisphere: &Hemisphere,
    ) -> Result<Pose, SolveError> {
        for row in 0..3 {
            for col in 0..3 {
                if !s[(row, col)].is_finite() {
                    return Err(SolveError::NonFinite { row, col });
                }
            }
        }
        let f = s.component_div(gains.matrix());
        let scale = f.amax();
        if scale == 0.0 {
            return Err(SolveError::ZeroSignal);
        }
        if !scale.is_finite() {
            return Err(SolveError::OutOfRange { scale });
        }
        let f = f / scale;

        // Eq. 7–9, in units where max |F| = 1 (so w ≥ 1: no overflow, no underflow).
        let y = f.transpose() * f;
        let w = y.trace();
        let r6 = 6.0 / w; // R⁶ in scaled units
        let r3 = libm::sqrt(r6);

        // det F = −det P · det M / R⁹ = 2/R⁹ for a dipole field (det M = −2).
        let normalized_det = f.determinant() * r3 * r3 * r3 / 2.0;
        if !(normalized_det.abs() >= RANK_TOLERANCE) {
            return Err(SolveError::RankDeficient { normalized_det });
        }
        if normalized_det < 0.0 {
            return Err(SolveError::ImproperRotation { normalized_det });
        }

        // Eq. 10–12: the pointing vector from the largest cofactor row of Y − λI.
        let lambda0 = 2.0 * w / 3.0;
        let lambda = match self.eigenvalue {
            EigenvalueChoice::Paper => lambda0,
            EigenvalueChoice::Polished => polish_largest_eigenvalue(&y, lambda0),
        };
        let rows = symmetric_adjugate(&(y - Matrix3::identity() * lambda));
        let norms = [rows[0].norm_squared(), rows[1].norm_squared(), rows[2].norm_squared()];
        let best = if norms[0] >= norms[1] && norms[0] >= norms[2] {
            0
        } else if norms[1] >= norms[2] {
            1
        } else {
            2
        };
        let best_norm = libm::sqrt(norms[best]);
        if !(best_norm > POINTING_TOLERANCE * lambda * lambda) {
            return Err(SolveError::NotADipoleField);
        }
        let u = hemisphere.choose(rows[best] / best_norm);

        // Eq. 14–16: P = −R³ F (3I − (6/w) Y)/2.
        let m_inv = (Matrix3::identity() * 3.0 - y * r6) * 0.5;
        let p_raw = f * m_inv * (-r3);
        let sensor_from_transmitter =
            nearest_rotation(&p_raw).ok_or(SolveError::ImproperRotation { normalized_det })?;

        // Undo the scaling: F ∝ 1/R³, so R = R_scaled · scale^(−1/3).
        let distance_m = libm::pow(r6, 1.0 / 6.0) / libm::cbrt(scale);
        if !(distance_m.is_finite() && distance_m > 0.0) {
            return Err(SolveError::OutOfRange { scale });
        }
        Ok(Pose::new(u * distance_m, sensor_from_transmitter))
    }
}

/// Newton's method on `p(λ) = det(Y − λI)` from `λ0`, with `p'(λ) = −tr adj(Y − λI)`.
///
/// For data near a dipole field the eigenvalues of `Y` are near `(4, 1, 1)/R⁶`, so the
/// root near `λ0 = 2w/3` is simple and isolated and Newton converges in two or three
/// steps. Any step that leaves the neighbourhood falls back to `λ0`.
#[inline]
fn polish_largest_eigenvalue(y: &Matrix3<f64>, lambda0: f64) -> f64 {
    let mut lambda = lambda0;
    for _ in 0..4 {
        let a = y - Matrix3::identity() * lambda;
        let adj = symmetric_adjugate(&a);
        let det = a[(0, 0)] * adj[0][0] + a[(0, 1)] * adj[0][1] + a[(0, 2)] * adj[0][2];
        let trace_adj = adj[0][0] + adj[1][1] + adj[2][2];
        let step = det / trace_adj;
        if !step.is_finite() {
            break;
        }
        lambda += step;
        if step.abs() <= 1e-15 * lambda0 {
            break;
        }
    }
    if lambda.is_finite() && (lambda - lambda0).abs() < 0.25 * lambda0 {
        lambda
    } else {
        lambda0
    }
}
