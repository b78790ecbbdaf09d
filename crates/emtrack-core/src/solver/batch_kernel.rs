//! The vector stage of the batched closed form: `N` records side by side, one lane
//! each, in plain arrays ([`V`]) that LLVM vectorizes at the width of the function it
//! is inlined into ([`crate::dispatch`] compiles it for SSE2, AVX2 and AVX-512).
//!
//! Every lane runs the scalar algorithm of [`ClosedForm::solve`] operation for
//! operation (same products in the same order, no fused multiply-add), so every width
//! gives the scalar poses bit for bit. Branches become masks: the Halley polish
//! iterates until every lane has converged, a converged lane is frozen; the
//! projection onto the nearest rotation is closed-form ([`polar`], no iterations).
//! The checks on the raw record (finiteness, zero, range) and the
//! power-of-two scaling are vector operations too; only a lane that fails one goes
//! through the scalar [`prelude`] (which words its error exactly as the scalar solve),
//! and its data is replaced by a benign matrix, so NaN, zero or saturated records
//! never disturb their neighbours. The rare lane where the closed-form projection does
//! not apply or is not orthonormal to [`ORTHONORMAL_TOLERANCE`] (far from any dipole
//! field) is finished by the scalar [`nearest_rotation`] of `P`.
//!
//! # Reference
//! The paper, eq. 7–16 (as [`ClosedForm::solve`]).

use nalgebra::{Matrix3, Rotation3, Vector3};

use super::batch::Unsigned;
use super::closed_form::{POINTING_TOLERANCE, RANK_TOLERANCE, power_of_two_scale};
use crate::lanes::{M, Mask, V, array, matrix, mul};
use crate::solver::nearest_rotation;
use crate::{EigenvalueChoice, GainMatrix, SolveError};
use crate::{Hemisphere, Pose};

/// A dipole field's `F` (sensor on the x axis at 1, aligned): stands in for a lane
/// whose record already failed, so the vector stage never sees its data.
const BENIGN: [f64; 9] = [2.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0];

#[inline(always)]
fn gram<const N: usize>(a: &M<N>) -> M<N> {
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

/// nalgebra's 3×3 determinant, term for term.
#[inline(always)]
fn determinant<const N: usize>(m: &M<N>) -> V<N> {
    let minor_12_23 = m[4] * m[8] - m[7] * m[5];
    let minor_11_23 = m[3] * m[8] - m[6] * m[5];
    let minor_11_22 = m[3] * m[7] - m[6] * m[4];
    m[0] * minor_12_23 - m[1] * minor_11_23 + m[2] * minor_11_22
}

/// The checks of [`ClosedForm::solve`](crate::ClosedForm::solve) before any product
/// of `F`, and `F` divided by a power of two near its largest element (row-major),
/// with that power.
#[inline(never)]
#[cold]
pub(super) fn prelude(s: &Matrix3<f64>, gains: &GainMatrix) -> Result<([f64; 9], f64), SolveError> {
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

/// The closed form of `chunk` (at most `N` records), lane `i` into `out[i]`.
#[inline(always)]
pub(crate) fn solve_lanes<const N: usize>(
    eigenvalue: EigenvalueChoice,
    chunk: &[Matrix3<f64>],
    gains: &GainMatrix,
    out: &mut [Result<Unsigned, SolveError>],
) {
    let (k, _) = kernel::<N>(eigenvalue, chunk, gains);
    if N == 1 {
        out[0] = k.result(0);
    } else {
        results(&k, out);
    }
}

/// The closed form of `chunk` (at most `N` records) in `hemisphere`, lane `i` into
/// `out[i]`: [`Unsigned::pose`] of [`solve_lanes`]'s results bit for bit, without the
/// [`Unsigned`]s in between (see [`poses`]).
#[inline(always)]
pub(crate) fn solve_poses<const N: usize>(
    eigenvalue: EigenvalueChoice,
    chunk: &[Matrix3<f64>],
    gains: &GainMatrix,
    hemisphere: &Hemisphere,
    out: &mut [Result<Pose, SolveError>],
) {
    let (k, _) = kernel::<N>(eigenvalue, chunk, gains);
    poses(&k, hemisphere, out);
}

/// The lanes' poses in `hemisphere` into `out`. The sign of each position is chosen
/// in the lanes ([`Hemisphere::choose`]'s dot product, term for term; `(−u)·R` is
/// `u·(−R)` exactly) and each lane of the common case ([`Lanes::fast`]) is written
/// straight from the vectors; the others go through [`Lanes::result`].
///
/// Out of line, in the build's baseline, for the reason of [`results`], and one more:
/// inlined, the per-lane reads of the rotation led LLVM's SLP vectorizer to pair one
/// record's elements all through the kernel (shuffles and blends, +60 instructions
/// per record, callgrind).
#[inline(never)]
fn poses<const N: usize>(
    k: &Lanes<N>,
    hemisphere: &Hemisphere,
    out: &mut [Result<Pose, SolveError>],
) {
    let h = hemisphere.direction();
    let position = signed_position(&k.pointing, k.distance, &[h[0], h[1], h[2]]);
    let pose = |lane: usize| {
        let at = |v: &V<N>| v.0[lane];
        Pose::new(
            Vector3::new(at(&position[0]), at(&position[1]), at(&position[2])),
            k.rotation_of(lane),
        )
    };
    let all = (1u32 << N) - 1;
    if k.len == N && k.fast == all && out.len() >= N {
        // The common chunk: every lane a pose, a loop of constant length (unrolled).
        for (lane, slot) in out[..N].iter_mut().enumerate() {
            *slot = Ok(pose(lane));
        }
        return;
    }
    for (lane, slot) in out[..k.len].iter_mut().enumerate() {
        *slot = if k.fast & (1 << lane) != 0 {
            Ok(pose(lane))
        } else {
            k.result(lane).map(|u| u.pose(hemisphere))
        };
    }
}

/// [`Unsigned::pose`]'s position in the lanes: `±u·R` with the sign of
/// [`Hemisphere::choose`] (its dot product term by term, left to right; `(−u)·R` is
/// `u·(−R)` exactly). One helper for the batch's poses and the fused finish, which must
/// decide every sign alike.
#[inline(always)]
pub(crate) fn signed_position<const N: usize>(
    u: &[V<N>; 3],
    distance: V<N>,
    h: &[f64; 3],
) -> [V<N>; 3] {
    let dot = u[0] * V::splat(h[0]) + u[1] * V::splat(h[1]) + u[2] * V::splat(h[2]);
    let signed = dot.lt(V::splat(0.0)).select(-distance, distance);
    [u[0] * signed, u[1] * signed, u[2] * signed]
}

/// The lanes' results into `out`, compiled for the build's baseline (not inlined
/// into a wider copy): where AVX-512 is enabled LLVM reads a lane's nine rotation
/// elements with a gather from the kernel's stores, which stalls (no store-to-load
/// forwarding into a gather).
#[inline(never)]
fn results<const N: usize>(k: &Lanes<N>, out: &mut [Result<Unsigned, SolveError>]) {
    let all = (1u32 << N) - 1;
    if k.len == N && k.fast == all && out.len() >= N {
        // The common chunk: every lane's result is its vectors' values (what
        // `Lanes::result` gives a fast lane), by a loop of constant length (unrolled).
        for (lane, slot) in out[..N].iter_mut().enumerate() {
            let at = |v: &V<N>| v.0[lane];
            let u = &k.pointing;
            *slot = Ok(Unsigned {
                pointing: Vector3::new(at(&u[0]), at(&u[1]), at(&u[2])),
                distance_m: at(&k.distance),
                sensor_from_transmitter: k.rotation_of(lane),
            });
        }
        return;
    }
    for (lane, slot) in out[..k.len].iter_mut().enumerate() {
        *slot = k.result(lane);
    }
}

/// The vector stage's state after the closed form of up to `N` records: the results
/// side by side, for [`Lanes::result`] of one lane or a vector consumer of the lanes
/// in [`Lanes::fast`] ([`poses`], and the lane finish fused with the kernel,
/// `tracker/finish_lanes.rs`: the records are not scattered into [`Unsigned`]s and
/// gathered back).
pub(crate) struct Lanes<const N: usize> {
    /// Records in the chunk (the lanes beyond are padding).
    pub(crate) len: usize,
    /// The pointing vector, either sign.
    pub(crate) pointing: [V<N>; 3],
    /// `R` of the lanes whose ratio was finite (see [`Lanes::fast`]).
    pub(crate) distance: V<N>,
    /// The nearest rotation of `P` (row-major) of the settled lanes.
    pub(crate) rotation: M<N>,
    /// The lanes whose [`Lanes::result`] is `Ok` with exactly `pointing`, `distance`
    /// and `rotation`: no error, closed-form projection taken, distance from the vector cube
    /// root, finite and positive.
    pub(crate) fast: u32,
    error: [Option<SolveError>; N],
    settled: u32,
    p_raw: M<N>,
    nd: V<N>,
    scale: V<N>,
    ratio_finite: u32,
    r3: V<N>,
    /// `‖XᵀX − I‖²_F` of each lane's closed-form rotation. Only stored, never read:
    /// with this store of the whole vector LLVM computes it across the lanes; without
    /// it the SLP vectorizer paired one lane's products in scalar and half-width
    /// instructions (53 more instructions per record, callgrind, AVX2 copy).
    #[allow(dead_code)]
    defect: V<N>,
}

impl<const N: usize> Lanes<N> {
    /// Lane `lane`'s closed-form rotation (meaningful where `settled`).
    #[inline(always)]
    fn rotation_of(&self, lane: usize) -> Rotation3<f64> {
        let at = |k: usize| self.rotation[k].0[lane];
        // `Matrix3::new` takes the elements row by row, as the lanes hold them.
        Rotation3::from_matrix_unchecked(Matrix3::new(
            at(0),
            at(1),
            at(2),
            at(3),
            at(4),
            at(5),
            at(6),
            at(7),
            at(8),
        ))
    }

    /// Lane `lane`'s result: what the scalar [`ClosedForm::solve`] gives its record.
    #[inline(always)]
    pub(crate) fn result(&self, lane: usize) -> Result<Unsigned, SolveError> {
        let scale = self.scale.0[lane];
        finish(
            lane,
            &self.error,
            self.settled,
            &self.rotation,
            &self.p_raw,
            &self.nd,
            &self.pointing,
            scale,
            || {
                if self.ratio_finite & (1 << lane) != 0 {
                    if N == 1 {
                        // One lane: the cube root here, after the pointing vector
                        // and only for a pose (its call spills every live register).
                        libm::cbrt((self.r3 / self.scale).0[0])
                    } else {
                        self.distance.0[lane]
                    }
                } else {
                    libm::cbrt(self.r3.0[lane]) / libm::cbrt(scale)
                }
            },
        )
    }
}

/// The vector stage of [`solve_lanes`] (see [`Lanes`]), and the records side by side
/// (`S` row-major, `s[3 r + c]`, as given: for a consumer of the lanes; apart from the
/// lanes' results, so that those can go out of line without a copy of the records).
#[allow(clippy::needless_range_loop)] // lane indices into several lane arrays
#[inline(always)]
pub(crate) fn kernel<const N: usize>(
    eigenvalue: EigenvalueChoice,
    chunk: &[Matrix3<f64>],
    gains: &GainMatrix,
) -> (Lanes<N>, M<N>) {
    let len = chunk.len().min(N);
    let valid: u32 = (1u32 << len) - 1;
    let g = gains.reciprocal();
    // Row-major element k = 3r + c is column-major index 3c + r.
    let cm = |k: usize| 3 * (k % 3) + k / 3;
    // The records side by side, straight from the chunk when it fills every lane;
    // else through a copy whose padding lanes are zero (they take the benign matrix).
    let s: M<N> = if len == N {
        matrix(|k| V(array(|lane| chunk[lane].as_slice()[cm(k)])))
    } else {
        let mut raw = [[0.0f64; 9]; N];
        for (dst, s) in raw.iter_mut().zip(chunk) {
            dst.copy_from_slice(s.as_slice()); // column-major
        }
        matrix(|k| V(array(|lane| raw[lane][cm(k)])))
    };

    // The prelude as lane operations: all finite, F = S ⊘ G finite, max |F| > 0. A
    // non-finite s gives a non-finite f = s·g whatever g (∞·0 and NaN·g are NaN), so
    // "F finite" is the test of both.
    let mut finite = Mask::all();
    let mut amax = V::splat(0.0);
    let mut f: M<N> = matrix(|k| s[k] * V::splat(g[(k / 3, k % 3)]));
    for k in 0..9 {
        finite = finite & f[k].is_finite();
        amax = f[k].abs().max(amax);
    }
    let mut ok = finite & amax.gt(V::splat(0.0));
    // power_of_two_scale, with the biased exponent e clamped to ≥ 1.
    let bits = amax.to_bits();
    let e: [u64; N] = array(|i| ((bits[i] >> 52) & 0x7ff).max(1));
    let mut scale = V::from_bits(array(|i| e[i] << 52));
    let inv = V::from_bits(array(|i| {
        if e[i] >= 2046 {
            1u64 << 51
        } else {
            (2046 - e[i]) << 52
        }
    }));
    for v in f.iter_mut() {
        *v = *v * inv;
    }
    let mut error: [Option<SolveError>; N] = [None; N];
    // The lanes with an error, as bits (the errors' array is read lane by lane only
    // where one is set).
    let mut erred: u32 = 0;
    let failed = !ok.bits() & valid;
    if failed != 0 {
        for lane in (0..len).filter(|lane| failed & (1 << lane) != 0) {
            match prelude(&chunk[lane], gains) {
                Ok((fl, k)) => {
                    for (v, x) in f.iter_mut().zip(fl) {
                        v.0[lane] = x;
                    }
                    scale.0[lane] = k;
                    ok.0[lane] = u64::MAX;
                }
                Err(e) => {
                    error[lane] = Some(e);
                    erred |= 1 << lane;
                }
            }
        }
    }
    if !ok.is_all() {
        f = matrix(|k| ok.select(f[k], V::splat(BENIGN[k])));
    }

    // Eq. 7–9.
    let y = gram(&f);
    let w = y[0] + y[4] + y[8];
    let r6 = V::splat(6.0) / w;
    let r3 = r6.sqrt();
    // (Halving is exact: a product, not a division.)
    let nd = determinant(&f) * r3 * r3 * r3 * V::splat(0.5);
    let rank_or_sign = nd.is_nan() | nd.abs().lt(V::splat(RANK_TOLERANCE)) | nd.lt(V::splat(0.0));

    // Eq. 10–12, with the Halley polish of `polish_largest_eigenvalue`.
    // 2w/3 as w·(2/3): no division on the way to the polish (within an ulp).
    let lambda0 = w * V::splat(2.0 / 3.0);
    let (polished, not_dipole, c1) = polish(&y, lambda0);
    let lambda = match eigenvalue {
        EigenvalueChoice::Paper => lambda0,
        EigenvalueChoice::Polished => polished,
    };
    let (u, best_norm) = principal(&y, lambda);
    let no_pointing =
        best_norm.is_nan() | best_norm.le(V::splat(POINTING_TOLERANCE) * lambda * lambda);
    // The errors in the scalar order: prelude, rank/sign, no dipole field.
    let late = (rank_or_sign | not_dipole | no_pointing).bits() & valid;
    if late != 0 {
        let (rank_or_sign, not_dipole) = (rank_or_sign.bits(), (not_dipole | no_pointing).bits());
        for lane in 0..len {
            if erred & (1 << lane) != 0 {
                continue;
            }
            let normalized_det = nd.0[lane];
            if rank_or_sign & (1 << lane) != 0 {
                error[lane] = Some(
                    if normalized_det.is_nan() || normalized_det.abs() < RANK_TOLERANCE {
                        SolveError::RankDeficient { normalized_det }
                    } else {
                        SolveError::ImproperRotation { normalized_det }
                    },
                );
            } else if not_dipole & (1 << lane) != 0 {
                error[lane] = Some(SolveError::NotADipoleField);
            }
            if error[lane].is_some() {
                erred |= 1 << lane;
            }
        }
    }

    // Undo the scaling: R = ∛(R_scaled³ / scale), libm's correctly rounded cube root
    // (at one lane in `Lanes::result`, after everything else and only for a pose: its
    // call spills every live register).
    let ratio = r3 / scale;
    let ratio_finite = ratio.is_finite().bits();
    // The cube root is finite and positive exactly where its argument is (tested
    // before it, in vector compares: tested after it, on the lanes merged with the
    // scalar fallback, LLVM compared lane by lane). One lane has no cube root here.
    let positive = if N == 1 {
        0
    } else {
        ratio.gt(V::splat(0.0)).bits()
    };
    let distance = if N == 1 {
        V::splat(0.0)
    } else {
        crate::math::cbrt_lanes(ratio)
    };

    // Eq. 14–16 and the projection onto the nearest rotation, in closed form from the
    // eigenvalue and eigenvector just found (`polar`). The eigenvector of the pointing
    // vector belongs to the polished eigenvalue unless the paper's is asked for.
    let u_polished = match eigenvalue {
        EigenvalueChoice::Polished => u,
        EigenvalueChoice::Paper => principal(&y, polished).0,
    };
    let (rotation, exact, defect) = polar(&f, &y, w, c1, polished, &u_polished, r6);
    let settled = exact.bits();
    // The lanes outside the closed form's conditions (far from any dipole field, and
    // not already an error) take the scalar projection of `P` itself.
    let p_raw = if settled & valid != valid {
        raw_attitude(&f, &y, r6, r3)
    } else {
        [V::splat(0.0); 9]
    };

    let no_error = !erred;
    let fast = no_error & settled & ratio_finite & positive & valid;
    let lanes = Lanes {
        len,
        pointing: u,
        distance,
        rotation,
        fast,
        error,
        settled,
        p_raw,
        nd,
        scale,
        ratio_finite,
        r3,
        defect,
    };
    (lanes, s)
}

/// Lane `lane`'s result from the vector stage's.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn finish<const N: usize>(
    lane: usize,
    error: &[Option<SolveError>; N],
    settled: u32,
    rotation: &M<N>,
    p_raw: &M<N>,
    nd: &V<N>,
    u: &[V<N>; 3],
    scale: f64,
    distance: impl FnOnce() -> f64,
) -> Result<Unsigned, SolveError> {
    if let Some(e) = error[lane] {
        return Err(e);
    }
    let sensor_from_transmitter = if settled & (1 << lane) != 0 {
        Rotation3::from_matrix_unchecked(Matrix3::from_fn(|r, c| rotation[3 * r + c].0[lane]))
    } else {
        let p = Matrix3::from_fn(|r, c| p_raw[3 * r + c].0[lane]);
        nearest_rotation(&p).ok_or(SolveError::ImproperRotation {
            normalized_det: nd.0[lane],
        })?
    };
    let distance_m = distance();
    if !(distance_m.is_finite() && distance_m > 0.0) {
        return Err(SolveError::OutOfRange { scale });
    }
    Ok(Unsigned {
        pointing: Vector3::new(u[0].0[lane], u[1].0[lane], u[2].0[lane]),
        distance_m,
        sensor_from_transmitter,
    })
}

/// Eq. 14–16: `P = −R³ F (3I − (6/w) Y)/2`, before the projection onto the nearest
/// rotation (`r6 = R⁶ = 6/w`, `r3 = R³`, scaled units).
#[inline(always)]
fn raw_attitude<const N: usize>(f: &M<N>, y: &M<N>, r6: V<N>, r3: V<N>) -> M<N> {
    let m_inv: M<N> = matrix(|k| {
        let diagonal = if k.is_multiple_of(4) { 3.0 } else { 0.0 };
        (V::splat(diagonal) - y[k] * r6) * V::splat(0.5)
    });
    let neg_r3 = -r3;
    let product = mul(f, &m_inv);
    matrix(|k| product[k] * neg_r3)
}

/// `polish_largest_eigenvalue` lane by lane: the polished `λ`, the lanes without an
/// eigenvalue near `λ0` (mask), and `c₁` (the sum of the principal 2×2 minors of `Y`).
#[inline(always)]
fn polish<const N: usize>(y: &M<N>, lambda0: V<N>) -> (V<N>, Mask<N>, V<N>) {
    let mut state = Polish::new(y, lambda0);
    for _ in 0..POLISH_STEPS {
        if !state.step() {
            break;
        }
    }
    (state.lambda, state.failed, state.c1)
}

/// The eigenvector of `Y` for `λ` by the paper's "maximal ponderance": the row of
/// largest norm of the adjugate of `Y − λI` (the cofactors `l_pq`), normalized, and
/// that row's norm (eq. 12).
#[inline(always)]
fn principal<const N: usize>(y: &M<N>, lambda: V<N>) -> ([V<N>; 3], V<N>) {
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
    let pick0 = n0.ge(n1) & n0.ge(n2);
    let pick1 = !pick0 & n1.ge(n2);
    let pick = |r0: V<N>, r1: V<N>, r2: V<N>| pick0.select(r0, pick1.select(r1, r2));
    let best = [
        pick(c00, c01, c02),
        pick(c01, c11, c12),
        pick(c02, c12, c22),
    ];
    let best_norm = pick(n0, n1, n2).sqrt();
    let inv = V::splat(1.0) / best_norm;
    ([best[0] * inv, best[1] * inv, best[2] * inv], best_norm)
}

/// The rotation nearest to `P = −R³ F m(Y)` (eq. 16, `m(Y) = (3I − (6/w) Y)/2`), in
/// closed form, and the lanes where that form holds.
///
/// `m(Y)` is a polynomial in `Y`, so `PᵀP = (6/w) Y m(Y)²` and the polar factor
/// `P (PᵀP)^−½` is `−F sgn(m(Y)) Y^−½` (the `R³` cancels). Near a dipole field the
/// eigenvalues of `(6/w) Y` are near `(4, 1, 1)`: `m` is negative on the largest one's
/// eigenvector `u` and positive on the plane `Π = I − uuᵀ` orthogonal to it, so
/// `−sgn(m(Y)) Y^−½ = λ₁^−½ uuᵀ − B₂^−½` with `B₂ = Y − λ₁uuᵀ` restricted to the plane.
/// A 2×2 positive definite `B` with trace `s` and determinant `p` has
/// `B^−½ = ((s + √p) I − B)/(τ√p)`, `τ = √(s + 2√p)` (Cayley–Hamilton on `√B`), and here
/// `s = λ₂ + λ₃ = w − λ₁` and `p = λ₂λ₃ = c₁ − λ₁s`. So the rotation is
/// `F (α uuᵀ + b I + c Y)` with `c = 1/(τ√p)`, `b = −(s + √p) c`, `α = λ₁^−½ − b − cλ₁`:
/// one 3×3 product instead of the Newton–Schulz iterations on `P`, the same rotation
/// (to rounding: orthonormal within ~1e-15). The lanes where the signs of `m` are not
/// `(−, +, +)` (far from any dipole field) are not `exact`: their caller projects `P`.
///
/// # Reference
/// The paper, eq. 14–16; Higham, *Functions of Matrices* (2008), ch. 8 (the polar
/// decomposition), ch. 6 (`√B` of a 2×2 matrix).
#[inline(always)]
fn polar<const N: usize>(
    f: &M<N>,
    y: &M<N>,
    w: V<N>,
    c1: V<N>,
    lambda: V<N>,
    u: &[V<N>; 3],
    r6: V<N>,
) -> (M<N>, Mask<N>, V<N>) {
    let s = w - lambda;
    let p = c1 - lambda * s;
    let sqrt_p = p.sqrt();
    let tau = (s + V::splat(2.0) * sqrt_p).sqrt();
    // One division for both 1/(τ√p) and λ^−½.
    let (tau_sqrt_p, sqrt_lambda) = (tau * sqrt_p, lambda.sqrt());
    let d = V::splat(1.0) / (tau_sqrt_p * sqrt_lambda);
    let c = d * sqrt_lambda;
    let b = -((s + sqrt_p) * c);
    let alpha = d * tau_sqrt_p - b - c * lambda;
    let fu = [
        f[0] * u[0] + f[1] * u[1] + f[2] * u[2],
        f[3] * u[0] + f[4] * u[1] + f[5] * u[2],
        f[6] * u[0] + f[7] * u[1] + f[8] * u[2],
    ];
    let afu = [alpha * fu[0], alpha * fu[1], alpha * fu[2]];
    let fy = mul(f, y);
    let rotation = matrix(|k| afu[k / 3] * u[k % 3] + b * f[k] + c * fy[k]);
    // Exact in exact arithmetic, but not well conditioned everywhere (nearly equal
    // eigenvalues, a nearly singular plane): a lane whose result is not orthonormal
    // to ORTHONORMAL_TOLERANCE is not `exact`.
    let defect = orthonormality_defect(&rotation);
    // sgn m = (−, +, +): (6/w)λ₁ > 3, and on the plane the sum and product of
    // 3 − (6/w)λ₂,₃ positive; p > 0 (NaN fails every comparison).
    let (three, six) = (V::splat(3.0), V::splat(6.0));
    let rs = r6 * s;
    let exact = (r6 * lambda).gt(three)
        & (six - rs).gt(V::splat(0.0))
        & (V::splat(9.0) - three * rs + r6 * r6 * p).gt(V::splat(0.0))
        & p.gt(V::splat(0.0))
        & defect.lt(V::splat(ORTHONORMAL_TOLERANCE * ORTHONORMAL_TOLERANCE));
    (rotation, exact, defect)
}

/// The most `‖XᵀX − I‖_F` of a rotation from [`polar`] (near a dipole field it is
/// ~1e-15; the iterations on `P` reach ~1e-16).
pub(super) const ORTHONORMAL_TOLERANCE: f64 = 1e-13;

/// `‖XᵀX − I‖²_F` (NaN for a non-finite `X`).
#[inline(always)]
fn orthonormality_defect<const N: usize>(x: &M<N>) -> V<N> {
    let g = gram(x);
    let one = V::splat(1.0);
    let (d0, d1, d2) = (g[0] - one, g[4] - one, g[8] - one);
    let two = V::splat(2.0);
    d0 * d0 + d1 * d1 + d2 * d2 + two * (g[1] * g[1] + g[2] * g[2] + g[5] * g[5])
}

/// The most Halley steps of [`polish`] (as `polish_largest_eigenvalue`).
const POLISH_STEPS: usize = 8;

/// The state of [`polish`] between Halley steps: the coefficients of
/// `p(λ) = −λ³ + c₂λ² − c₁λ + c₀`, the iterate and the lanes still stepping or failed.
struct Polish<const N: usize> {
    c0: V<N>,
    c1: V<N>,
    c2: V<N>,
    lambda0: V<N>,
    lambda: V<N>,
    active: Mask<N>,
    failed: Mask<N>,
}

impl<const N: usize> Polish<N> {
    #[inline(always)]
    fn new(y: &M<N>, lambda0: V<N>) -> Self {
        let (y00, y01, y02) = (y[0], y[1], y[2]);
        let (y11, y12, y22) = (y[4], y[5], y[8]);
        let c2 = y00 + y11 + y22;
        let c1 = y00 * y11 - y01 * y01 + y00 * y22 - y02 * y02 + y11 * y22 - y12 * y12;
        let c0 = y00 * (y11 * y22 - y12 * y12) - y01 * (y01 * y22 - y12 * y02)
            + y02 * (y01 * y12 - y11 * y02);
        Self {
            c0,
            c1,
            c2,
            lambda0,
            lambda: lambda0,
            active: Mask::all(),
            failed: Mask::none(),
        }
    }

    /// One Halley step of the active lanes; `false` once no lane is active.
    #[inline(always)]
    fn step(&mut self) -> bool {
        let (c0, c1, c2, lambda0) = (self.c0, self.c1, self.c2, self.lambda0);
        let (two, three, six) = (V::splat(2.0), V::splat(3.0), V::splat(6.0));
        let lambda = self.lambda;
        let p = ((-lambda + c2) * lambda - c1) * lambda + c0;
        let dp = (-three * lambda + two * c2) * lambda - c1;
        let ddp = -six * lambda + two * c2;
        let step = two * p * dp / (two * dp * dp - p * ddp);
        let bad = self.active & !step.is_finite();
        self.failed = self.failed | bad;
        self.active = self.active & !bad;
        self.lambda = self.active.select(lambda - step, lambda);
        let away = self.active & (self.lambda - lambda0).abs().gt(V::splat(0.25) * lambda0);
        self.failed = self.failed | away;
        self.active = self.active & !away;
        self.active = self.active & !step.abs().le(V::splat(1e-6) * lambda0);
        !self.active.is_empty()
    }
}
