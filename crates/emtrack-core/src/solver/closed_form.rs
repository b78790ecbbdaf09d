//! The paper's closed-form location and orientation algorithm (eq. 7–17).

use nalgebra::Matrix3;
#[cfg(test)]
use nalgebra::{Rotation3, Vector3};

#[cfg(test)]
use super::small::{gram, mul};
#[cfg(test)]
use crate::solver::nearest_rotation;
use crate::{GainMatrix, Hemisphere, Pose, SolveError};

/// Which eigenvalue of `Y` the pointing vector belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum EigenvalueChoice {
    /// `λ = 2w/3`, exactly as printed (the paper, eq. 11). Exact for noise-free data
    /// with the right gains; otherwise the cofactor rows of `Y − λI` mix in the other
    /// eigenvectors at first order in the error.
    Paper,
    /// `λ = 2w/3` polished by Halley's method on `det(Y − λI) = 0` to the largest
    /// eigenvalue of `Y`, so that the cofactor row is an exact eigenvector of `Y`
    /// (the least-squares pointing vector). Identical to `Paper` on noise-free data.
    /// The polishing steps run in both modes, because they also check that `Y` has an
    /// eigenvalue near `2w/3` at all.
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
pub(super) const RANK_TOLERANCE: f64 = 1e-6;
/// Below this largest-cofactor-row norm, relative to `λ²` (`9/(16√3) ≈ 0.32` for a dipole
/// field), `Y` has no distinct largest eigenvalue.
pub(super) const POINTING_TOLERANCE: f64 = 1e-9;

/// Solve `s` with the default options ([`ClosedForm::default`]).
pub fn closed_form(
    s: &Matrix3<f64>,
    gains: &GainMatrix,
    hemisphere: &Hemisphere,
) -> Result<Pose, SolveError> {
    ClosedForm::default().solve(s, gains, hemisphere)
}

/// Adjugate of a symmetric matrix (upper triangle read), returned as its three rows.
#[cfg(test)]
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

/// The eigenvector of `Y` for `λ` from the cofactor row of largest norm ("maximal
/// ponderance", eq. 12), normalized, and that row's norm.
#[cfg(test)]
fn principal(y: &Matrix3<f64>, lambda: f64) -> (Vector3<f64>, f64) {
    let rows = symmetric_adjugate(&(y - Matrix3::identity() * lambda));
    let norms = [
        rows[0].norm_squared(),
        rows[1].norm_squared(),
        rows[2].norm_squared(),
    ];
    let best = if norms[0] >= norms[1] && norms[0] >= norms[2] {
        0
    } else if norms[1] >= norms[2] {
        1
    } else {
        2
    };
    let best_norm = crate::math::sqrt(norms[best]);
    (rows[best] * (1.0 / best_norm), best_norm)
}

impl ClosedForm {
    /// The options that reproduce the paper's algorithm as printed (`λ = 2w/3`).
    pub fn paper() -> Self {
        Self {
            eigenvalue: EigenvalueChoice::Paper,
        }
    }

    /// The pose of the sensor from a signal matrix `s` (`S[r][t]`, docs/reference.md §1).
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
    ///    projected onto the nearest rotation, the maximum-likelihood rotation for
    ///    isotropic noise on `P`, which is what makes the attitude a rotation at all:
    ///    Euler angles, quaternions and OpenIGTLink matrices of a non-orthogonal `P`
    ///    would each disagree with the others. Because `P` is `F` times a polynomial in
    ///    `Y`, its nearest rotation is `F (α uuᵀ + bI + cY)` with `α, b, c` from the
    ///    eigenvalues of `Y` (one 3×3 product; checked orthonormal to 1e-13); far from
    ///    a dipole field, where that form does not hold, [`nearest_rotation`] of `P`.
    ///
    /// Degenerate input gives an error, never a NaN pose: non-finite elements, an
    /// all-zero matrix, a (nearly) singular `F` (a dead coil), `det P < 0` (a sign
    /// flip), a `Y` without a distinct largest eigenvalue, or a distance beyond f64.
    ///
    /// The work is that of the batched kernel with one lane
    /// (`batch_kernel::solve_lanes`, at the machine's
    /// instruction level: [`crate::dispatch`]): every record, alone or in a batch, on any
    /// machine, goes through the same operations and gets the same bits. The steps
    /// above, written as scalar code with early returns, are `ClosedForm::solve_reference` (in test builds),
    /// which the tests hold the kernel to, bit for bit.
    ///
    /// # Reference
    /// The paper, eq. 7–16.
    #[inline]
    pub fn solve(
        &self,
        s: &Matrix3<f64>,
        gains: &GainMatrix,
        hemisphere: &Hemisphere,
    ) -> Result<Pose, SolveError> {
        crate::dispatch::closed_form_one(self.eigenvalue, s, gains, hemisphere)
    }

    /// [`ClosedForm::solve`] as straight scalar code (the steps of its documentation,
    /// with early returns): the reference the lane kernel is tested against.
    ///
    /// # Reference
    /// The paper, eq. 7–16.
    #[cfg(test)]
    pub(crate) fn solve_reference(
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
        let f = s.component_mul(gains.reciprocal());
        let amax = f.amax();
        if amax == 0.0 {
            return Err(SolveError::ZeroSignal);
        }
        if !amax.is_finite() {
            return Err(SolveError::OutOfRange { scale: amax });
        }
        // Scale by a power of two near the largest element: exact, and no division.
        let (scale, inv_scale) = power_of_two_scale(amax);
        let f = f * inv_scale;

        // Eq. 7–9, in units where max |F| ∈ [1, 2) (so w ≥ 1: no over- or underflow).
        let y = gram(&f);
        let w = y.trace();
        let r6 = 6.0 / w; // R⁶ in scaled units
        let r3 = crate::math::sqrt(r6);

        // det F = −det P · det M / R⁹ = 2/R⁹ for a dipole field (det M = −2).
        let normalized_det = f.determinant() * r3 * r3 * r3 * 0.5;
        if normalized_det.is_nan() || normalized_det.abs() < RANK_TOLERANCE {
            return Err(SolveError::RankDeficient { normalized_det });
        }
        if normalized_det < 0.0 {
            return Err(SolveError::ImproperRotation { normalized_det });
        }

        // Eq. 10–12: the pointing vector from the largest cofactor row of Y − λI.
        // A dipole field has an eigenvalue of Y at 2w/3 (eq. 11); without one near it the
        // matrix is no dipole field, whatever the cofactors say.
        let lambda0 = w * (2.0 / 3.0);
        let (polished, c1) =
            polish_largest_eigenvalue(&y, lambda0).ok_or(SolveError::NotADipoleField)?;
        let lambda = match self.eigenvalue {
            EigenvalueChoice::Paper => lambda0,
            EigenvalueChoice::Polished => polished,
        };
        let (unsigned, best_norm) = principal(&y, lambda);
        if best_norm.is_nan() || best_norm <= POINTING_TOLERANCE * lambda * lambda {
            return Err(SolveError::NotADipoleField);
        }
        let u = hemisphere.choose(unsigned);

        // Eq. 14–16, P = −R³ F (3I − (6/w) Y)/2, projected onto the nearest rotation:
        // in closed form `F (α uuᵀ + b I + c Y)` from the eigen-structure of `Y` where
        // that form holds (see `batch_kernel::polar`), else by iterations on `P`.
        let u_polished = match self.eigenvalue {
            EigenvalueChoice::Polished => unsigned,
            EigenvalueChoice::Paper => principal(&y, polished).0,
        };
        let s_ = w - polished;
        let p = c1 - polished * s_;
        let sqrt_p = crate::math::sqrt(p);
        let tau = crate::math::sqrt(s_ + 2.0 * sqrt_p);
        let (tau_sqrt_p, sqrt_lambda) = (tau * sqrt_p, crate::math::sqrt(polished));
        let d = 1.0 / (tau_sqrt_p * sqrt_lambda);
        let c = d * sqrt_lambda;
        let b = -((s_ + sqrt_p) * c);
        let alpha = d * tau_sqrt_p - b - c * polished;
        let rs = r6 * s_;
        let exact = r6 * polished > 3.0
            && 6.0 - rs > 0.0
            && 9.0 - 3.0 * rs + r6 * r6 * p > 0.0
            && p > 0.0
            && c.is_finite()
            && alpha.is_finite();
        let fu = Vector3::from_fn(|r, _| {
            f[(r, 0)] * u_polished.x + f[(r, 1)] * u_polished.y + f[(r, 2)] * u_polished.z
        });
        let fy = mul(&f, &y);
        let rotation = Matrix3::from_fn(|r, col| {
            alpha * fu[r] * u_polished[col] + b * f[(r, col)] + c * fy[(r, col)]
        });
        let g = gram(&rotation);
        let (d0, d1, d2) = (g[(0, 0)] - 1.0, g[(1, 1)] - 1.0, g[(2, 2)] - 1.0);
        let defect = d0 * d0
            + d1 * d1
            + d2 * d2
            + 2.0 * (g[(0, 1)] * g[(0, 1)] + g[(0, 2)] * g[(0, 2)] + g[(1, 2)] * g[(1, 2)]);
        let tolerance = super::batch_kernel::ORTHONORMAL_TOLERANCE;
        let sensor_from_transmitter = if exact && defect < tolerance * tolerance {
            Rotation3::from_matrix_unchecked(rotation)
        } else {
            let m_inv = (Matrix3::identity() * 3.0 - y * r6) * 0.5;
            let p_raw = mul(&f, &m_inv) * (-r3);
            nearest_rotation(&p_raw).ok_or(SolveError::ImproperRotation { normalized_det })?
        };

        // Undo the scaling: F ∝ 1/R³, so R = (R_scaled³ / scale)^(1/3).
        let ratio = r3 / scale;
        let distance_m = if ratio.is_finite() {
            libm::cbrt(ratio)
        } else {
            libm::cbrt(r3) / libm::cbrt(scale)
        };
        if !(distance_m.is_finite() && distance_m > 0.0) {
            return Err(SolveError::OutOfRange { scale });
        }
        Ok(Pose::new(u * distance_m, sensor_from_transmitter))
    }
}

/// `(2^k, 2^−k)` with `2^k ≤ x < 2^(k+1)`, for finite `x > 0`; subnormal `x` gets
/// `k = −1022` and a larger factor below 1 is not needed (w ≥ 1 is not required then).
#[inline]
pub(super) fn power_of_two_scale(x: f64) -> (f64, f64) {
    let exponent = ((x.to_bits() >> 52) & 0x7ff) as i64; // biased; 0 for subnormals
    let k = exponent.max(1) - 1023; // in [−1022, 1023]
    let pow2 = |e: i64| f64::from_bits(((e + 1023) as u64) << 52);
    // 2^−k for k = −1022 is 2^1022, representable; for k = 1023, 2^−1023 is subnormal:
    // use 2^−1022 / 2 via two factors folded into one product.
    let inv = if k == 1023 {
        pow2(-1022) * 0.5
    } else {
        pow2(-k)
    };
    (pow2(k), inv)
}

/// Halley's method on the characteristic polynomial of `Y`,
/// `p(λ) = det(Y − λI) = −λ³ + c₂λ² − c₁λ + c₀` (`c₂ = tr Y`, `c₁` the sum of the
/// principal 2×2 minors, `c₀ = det Y`), from `λ0`.
///
/// For data near a dipole field the eigenvalues of `Y` are near `(4, 1, 1)/R⁶`, so the
/// root near `λ0 = 2w/3` is simple and isolated and Halley's cubically convergent step
/// needs one or two iterations. `None` if there is no root within 25 % of `λ0`: then `Y` is not the `M²/R⁶`
/// of any dipole field.
#[cfg(test)]
#[inline]
fn polish_largest_eigenvalue(y: &Matrix3<f64>, lambda0: f64) -> Option<(f64, f64)> {
    let (y00, y01, y02) = (y[(0, 0)], y[(0, 1)], y[(0, 2)]);
    let (y11, y12, y22) = (y[(1, 1)], y[(1, 2)], y[(2, 2)]);
    let c2 = y00 + y11 + y22;
    let c1 = y00 * y11 - y01 * y01 + y00 * y22 - y02 * y02 + y11 * y22 - y12 * y12;
    let c0 = y00 * (y11 * y22 - y12 * y12) - y01 * (y01 * y22 - y12 * y02)
        + y02 * (y01 * y12 - y11 * y02);
    let mut lambda = lambda0;
    for _ in 0..8 {
        let p = ((-lambda + c2) * lambda - c1) * lambda + c0;
        let dp = (-3.0 * lambda + 2.0 * c2) * lambda - c1;
        let ddp = -6.0 * lambda + 2.0 * c2;
        let step = 2.0 * p * dp / (2.0 * dp * dp - p * ddp);
        if !step.is_finite() {
            return None;
        }
        lambda -= step;
        if (lambda - lambda0).abs() > 0.25 * lambda0 {
            return None;
        }
        // Cubic convergence: after a relative step of 1e-6 the remaining error is ~1e-18.
        if step.abs() <= 1e-6 * lambda0 {
            break;
        }
    }
    Some((lambda, c1))
}
