//! The closed form over many matrices at once: [`LANES`] records side by side in a
//! structure of arrays, one SIMD lane each (`wide::f64x4`: one AVX register, or two
//! SSE2 registers in the default x86-64 build).
//!
//! Every lane runs the scalar algorithm of [`ClosedForm::solve`] operation for
//! operation (same products in the same order, no fused multiply-add), so a batch
//! gives the scalar poses bit for bit in practice (the tests hold it to 1e-12). Branches become masks: the Halley polish and the
//! Newton–Schulz projection iterate until every lane has converged, a converged lane
//! is frozen; a lane that fails a check keeps its first error (in the scalar order)
//! and never disturbs the others — its data is replaced by a benign matrix before the
//! vector stage, so NaN, zero or saturated records cost nothing to their neighbours.
//! The rare lane that the inverse-free projection does not settle (a badly skewed
//! `P`) is finished by the scalar [`nearest_rotation`]. The distance's cube root is
//! [`cbrt4`](crate::math::cbrt4), libm's correctly rounded one four lanes at a time.

use nalgebra::{Matrix3, Rotation3, Vector3};
use wide::f64x4;

use super::closed_form::{POINTING_TOLERANCE, RANK_TOLERANCE, power_of_two_scale};
use crate::solver::nearest_rotation;
use crate::{ClosedForm, EigenvalueChoice, GainMatrix, Hemisphere, Pose, SolveError};

/// Records solved side by side.
pub const LANES: usize = 4;

type V = f64x4;
/// A 3×3 matrix of lanes, row-major (`m[3 r + c]`).
type M = [V; 9];

/// A closed-form solution before the hemisphere picks the sign of the position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unsigned {
    /// The pointing vector, either sign (the largest cofactor row, normalized).
    pub pointing: Vector3<f64>,
    /// `R`, metres.
    pub distance_m: f64,
    /// `P`.
    pub sensor_from_transmitter: Rotation3<f64>,
}

impl Unsigned {
    /// The pose in `hemisphere`: exactly what [`ClosedForm::solve`] returns for it.
    pub fn pose(&self, hemisphere: &Hemisphere) -> Pose {
        Pose::new(
            hemisphere.choose(self.pointing) * self.distance_m,
            self.sensor_from_transmitter,
        )
    }
}

#[inline(always)]
fn gram(a: &M) -> M {
    let dot = |i: usize, j: usize| a[i] * a[j] + a[3 + i] * a[3 + j] + a[6 + i] * a[6 + j];
    let (d00, d01, d02, d11, d12, d22) = (
        dot(0, 0),
        dot(0, 1),
        dot(0, 2),
        dot(1, 1),
        dot(1, 2),
        dot(2, 2),
    );
    [d00, d01, d02, d01, d11, d12, d02, d12, d22]
}

#[inline(always)]
fn mul(a: &M, b: &M) -> M {
    core::array::from_fn(|k| {
        let (i, j) = (k / 3, k % 3);
        a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j]
    })
}

/// nalgebra's 3×3 determinant, term for term.
#[inline(always)]
fn determinant(m: &M) -> V {
    let minor_12_23 = m[4] * m[8] - m[7] * m[5];
    let minor_11_23 = m[3] * m[8] - m[6] * m[5];
    let minor_11_22 = m[3] * m[7] - m[6] * m[4];
    m[0] * minor_12_23 - m[1] * minor_11_23 + m[2] * minor_11_22
}

/// `‖E − I‖²_F` summed column by column, as nalgebra's `norm_squared`.
#[inline(always)]
fn off_identity_norm_squared(g: &M) -> V {
    let one = V::splat(1.0);
    let e = |k: usize| {
        if k.is_multiple_of(4) {
            g[k] - one
        } else {
            g[k]
        }
    };
    let col = |c: usize| {
        let (a, b, d) = (e(c), e(3 + c), e(6 + c));
        a * a + b * b + d * d
    };
    col(0) + col(1) + col(2)
}

/// The lanes where `mask` is set, as bits.
#[inline(always)]
fn bits(mask: V) -> u32 {
    mask.to_bitmask()
}

/// [`ClosedForm::solve_batch`] with the default options: [`closed_form`](crate::closed_form)
/// of every matrix of `inputs`, in order.
///
/// # Reference
/// The paper, eq. 7–16.
pub fn closed_form_batch<'a>(
    inputs: &'a [Matrix3<f64>],
    gains: &'a GainMatrix,
    hemisphere: &'a Hemisphere,
) -> impl Iterator<Item = Result<Pose, SolveError>> + 'a {
    ClosedForm::default().solve_batch(inputs, gains, hemisphere)
}

/// A dipole field's `F` (sensor on the x axis at 1, aligned): stands in for a lane
/// whose record already failed, so the vector stage never sees its data.
const BENIGN: [f64; 9] = [2.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0];

impl ClosedForm {
    /// [`ClosedForm::solve`] of every matrix of `inputs` in `hemisphere`, in order:
    /// the same poses to rounding and the same errors, a fraction of the cost per
    /// record. Lazy, chunk by chunk; no allocation.
    ///
    /// # Reference
    /// The paper, eq. 7–16 (as [`ClosedForm::solve`]).
    pub fn solve_batch<'a>(
        self,
        inputs: &'a [Matrix3<f64>],
        gains: &'a GainMatrix,
        hemisphere: &'a Hemisphere,
    ) -> impl Iterator<Item = Result<Pose, SolveError>> + 'a {
        self.solve_batch_unsigned(inputs, gains)
            .map(move |r| r.map(|u| u.pose(hemisphere)))
    }

    /// The batch solve before the hemisphere, record by record in order, so that a
    /// caller choosing each record's hemisphere from the previous pose (`auto`) gets
    /// exactly the scalar results ([`Unsigned::pose`]).
    pub fn solve_batch_unsigned<'a>(
        self,
        inputs: &'a [Matrix3<f64>],
        gains: &'a GainMatrix,
    ) -> impl Iterator<Item = Result<Unsigned, SolveError>> + 'a {
        inputs
            .chunks(LANES)
            .flat_map(move |chunk| self.solve_lanes(chunk, gains).into_iter().take(chunk.len()))
    }

    /// The batch solve of up to [`LANES`] records side by side (lane `i` is
    /// `chunk[i]`), for callers that walk the records themselves: no iterator state is
    /// moved per record. The results of the lanes beyond `chunk.len()` are meaningless.
    #[inline]
    pub fn solve_lanes(
        &self,
        chunk: &[Matrix3<f64>],
        gains: &GainMatrix,
    ) -> [Result<Unsigned, SolveError>; LANES] {
        let mut error: [Option<SolveError>; LANES] = [None; LANES];
        let mut f_lanes = [BENIGN; LANES];
        let mut scale = [1.0f64; LANES];
        // Scalar prelude: the checks on the raw record and the power-of-two scaling.
        for (lane, s) in chunk.iter().enumerate() {
            match prelude(s, gains) {
                Ok((f, k)) => {
                    f_lanes[lane] = f;
                    scale[lane] = k;
                }
                Err(e) => error[lane] = Some(e),
            }
        }
        for slot in error.iter_mut().skip(chunk.len()) {
            *slot = Some(SolveError::ZeroSignal); // padding, never returned
        }
        let f: M = core::array::from_fn(|k| {
            V::new([f_lanes[0][k], f_lanes[1][k], f_lanes[2][k], f_lanes[3][k]])
        });

        // Eq. 7–9.
        let y = gram(&f);
        let w = y[0] + y[4] + y[8];
        let r6 = V::splat(6.0) / w;
        let r3 = r6.sqrt();
        let normalized_det = determinant(&f) * r3 * r3 * r3 / V::splat(2.0);
        let nd = normalized_det.to_array();
        for lane in 0..LANES {
            if error[lane].is_none() {
                let normalized_det = nd[lane];
                if normalized_det.is_nan() || normalized_det.abs() < RANK_TOLERANCE {
                    error[lane] = Some(SolveError::RankDeficient { normalized_det });
                } else if normalized_det < 0.0 {
                    error[lane] = Some(SolveError::ImproperRotation { normalized_det });
                }
            }
        }

        // Eq. 10–12, with the Halley polish of `polish_largest_eigenvalue`.
        let lambda0 = V::splat(2.0) * w / V::splat(3.0);
        let (polished, not_dipole) = polish(&y, lambda0);
        let lambda = match self.eigenvalue {
            EigenvalueChoice::Paper => lambda0,
            EigenvalueChoice::Polished => polished,
        };
        let (a00, a11, a22) = (y[0] - lambda, y[4] - lambda, y[8] - lambda);
        let (a01, a02, a12) = (y[1], y[2], y[5]);
        let c00 = a11 * a22 - a12 * a12;
        let c01 = a12 * a02 - a01 * a22;
        let c02 = a01 * a12 - a11 * a02;
        let c11 = a00 * a22 - a02 * a02;
        let c12 = a01 * a02 - a00 * a12;
        let c22 = a00 * a11 - a01 * a01;
        let n0 = c00 * c00 + c01 * c01 + c02 * c02;
        let n1 = c01 * c01 + c11 * c11 + c12 * c12;
        let n2 = c02 * c02 + c12 * c12 + c22 * c22;
        let pick0 = n0.simd_ge(n1) & n0.simd_ge(n2);
        let pick1 = !pick0 & n1.simd_ge(n2);
        let pick = |r0: V, r1: V, r2: V| pick0.select(r0, pick1.select(r1, r2));
        let best = [
            pick(c00, c01, c02),
            pick(c01, c11, c12),
            pick(c02, c12, c22),
        ];
        let best_norm = pick(n0, n1, n2).sqrt();
        let no_pointing =
            best_norm.is_nan() | best_norm.simd_le(V::splat(POINTING_TOLERANCE) * lambda * lambda);
        let u = [
            best[0] / best_norm,
            best[1] / best_norm,
            best[2] / best_norm,
        ];
        let (not_dipole, no_pointing) = (bits(not_dipole), bits(no_pointing));
        for (lane, slot) in error.iter_mut().enumerate() {
            if slot.is_none() && (not_dipole | no_pointing) & (1 << lane) != 0 {
                *slot = Some(SolveError::NotADipoleField);
            }
        }

        // Eq. 14–16: P = −R³ F (3I − (6/w) Y)/2, then the nearest rotation.
        let m_inv: M = core::array::from_fn(|k| {
            let diagonal = if k.is_multiple_of(4) {
                V::splat(3.0)
            } else {
                V::splat(0.0)
            };
            (diagonal - y[k] * r6) * V::splat(0.5)
        });
        let neg_r3 = -r3;
        let p_raw: M = mul(&f, &m_inv).map(|v| v * neg_r3);
        let (rotation, settled) = newton_schulz(&p_raw);

        // Undo the scaling: R = ∛(R_scaled³ / scale), correctly rounded as libm's.
        let r3 = r3.to_array();
        let ratio: [f64; LANES] = core::array::from_fn(|lane| r3[lane] / scale[lane]);
        let cbrt_ratio = crate::math::cbrt4(ratio);
        let u = u.map(|c| c.to_array());
        let p_raw = p_raw.map(|v| v.to_array());
        let rotation = rotation.map(|v| v.to_array());
        core::array::from_fn(|lane| {
            if let Some(e) = error[lane] {
                return Err(e);
            }
            let sensor_from_transmitter = if settled & (1 << lane) != 0 {
                Rotation3::from_matrix_unchecked(Matrix3::from_fn(|r, c| rotation[3 * r + c][lane]))
            } else {
                let p = Matrix3::from_fn(|r, c| p_raw[3 * r + c][lane]);
                nearest_rotation(&p).ok_or(SolveError::ImproperRotation {
                    normalized_det: nd[lane],
                })?
            };
            let scale = scale[lane];
            // `cbrt4` is libm's correctly rounded cube root bit for bit (a cube root
            // within an ulp would change the last digit of a position now and then).
            let distance_m = if ratio[lane].is_finite() {
                cbrt_ratio[lane]
            } else {
                libm::cbrt(r3[lane]) / libm::cbrt(scale)
            };
            if !(distance_m.is_finite() && distance_m > 0.0) {
                return Err(SolveError::OutOfRange { scale });
            }
            Ok(Unsigned {
                pointing: Vector3::new(u[0][lane], u[1][lane], u[2][lane]),
                distance_m,
                sensor_from_transmitter,
            })
        })
    }
}

/// The checks of [`ClosedForm::solve`] before any product of `F`, and `F` divided by
/// a power of two near its largest element (row-major), with that power.
#[inline]
fn prelude(s: &Matrix3<f64>, gains: &GainMatrix) -> Result<([f64; 9], f64), SolveError> {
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
    let (scale, inv_scale) = power_of_two_scale(amax);
    let f = f * inv_scale;
    Ok((core::array::from_fn(|k| f[(k / 3, k % 3)]), scale))
}

/// `polish_largest_eigenvalue` lane by lane: the polished `λ` and the lanes without
/// an eigenvalue near `λ0` (mask).
#[inline(always)]
fn polish(y: &M, lambda0: V) -> (V, V) {
    let (y00, y01, y02) = (y[0], y[1], y[2]);
    let (y11, y12, y22) = (y[4], y[5], y[8]);
    let c2 = y00 + y11 + y22;
    let c1 = y00 * y11 - y01 * y01 + y00 * y22 - y02 * y02 + y11 * y22 - y12 * y12;
    let c0 = y00 * (y11 * y22 - y12 * y12) - y01 * (y01 * y22 - y12 * y02)
        + y02 * (y01 * y12 - y11 * y02);
    let (two, three, six) = (V::splat(2.0), V::splat(3.0), V::splat(6.0));
    let all = V::splat(0.0).simd_eq(V::splat(0.0));
    let mut active = all;
    let mut failed = !all;
    let mut lambda = lambda0;
    for _ in 0..8 {
        let p = ((-lambda + c2) * lambda - c1) * lambda + c0;
        let dp = (-three * lambda + two * c2) * lambda - c1;
        let ddp = -six * lambda + two * c2;
        let step = two * p * dp / (two * dp * dp - p * ddp);
        let bad = active & !step.is_finite();
        failed |= bad;
        active &= !bad;
        lambda = active.select(lambda - step, lambda);
        let away = active & (lambda - lambda0).abs().simd_gt(V::splat(0.25) * lambda0);
        failed |= away;
        active &= !away;
        active &= !step.abs().simd_le(V::splat(1e-6) * lambda0);
        if active.none() {
            break;
        }
    }
    (lambda, failed)
}

/// The inverse-free Newton–Schulz branch of [`nearest_rotation`], lane by lane: the
/// rotations and the lanes (bits) where it applies and settled; the others need the
/// scalar projection.
#[inline(always)]
fn newton_schulz(m: &M) -> (M, u32) {
    let mut x = *m;
    let mut g = gram(&x);
    let start = off_identity_norm_squared(&g).simd_lt(V::splat(0.01))
        & determinant(&x).simd_gt(V::splat(0.0));
    let mut active = start;
    let mut settled = V::splat(0.0).simd_ne(V::splat(0.0)); // none yet
    let half = V::splat(0.5);
    for _ in 0..16 {
        let err2 = off_identity_norm_squared(&g);
        let e: M = core::array::from_fn(|k| {
            if k.is_multiple_of(4) {
                g[k] - V::splat(1.0)
            } else {
                g[k]
            }
        });
        let xe = mul(&x, &e);
        let next: M = core::array::from_fn(|k| x[k] - xe[k] * half);
        x = core::array::from_fn(|k| active.select(next[k], x[k]));
        let done = active & err2.simd_lt(V::splat(1e-16));
        settled |= done;
        active &= !done;
        if active.none() {
            break;
        }
        g = gram(&x);
    }
    (x, bits(settled))
}
