//! The rest of a closed-form record after the batched kernel, `N` records side by
//! side ([`V`]): the hemisphere, the dipole forward model `Ŝ`, the residual, the
//! distortion indicator, the validity checks and the attitude quaternion, written
//! straight into [`PoseColumns`].
//!
//! Every lane runs the scalar [`Tracker::finish`](super::Tracker) operation for
//! operation (nalgebra's products, sums and norms in nalgebra's order, the same
//! divisions and square roots, no fused multiply-add), so a lane's values are the
//! scalar ones bit for bit on every width (tested against `Tracker::solve` on noisy,
//! hostile and far-out records). A lane whose kernel result is an error, or that fails
//! a validity check, is not written: its bit in the returned mask sends it through the
//! scalar finish, which words its error exactly as `Tracker::solve`.
//!
//! # Reference
//! The paper, eq. 6 (the forward model `Ŝ = −G ∘ (P·M)/R³`); nalgebra's
//! `UnitQuaternion::from_rotation_matrix` (the quaternion of `Pᵀ`).

use nalgebra::Matrix3;

use super::columns::PoseColumns;
use super::{MAX_DISTANCE_M, MIN_DISTANCE_M, NoiseLevel};
use crate::lanes::{M, V, matrix, mul};
use crate::solver::Unsigned;
use crate::{GainMatrix, Hemisphere, SolveError};

/// What the finish of a tracker needs, per batch.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FinishParams {
    /// `G[r][t]`, row-major.
    gains: [f64; 9],
    /// The hemisphere's unit vector.
    hemisphere: [f64; 3],
    noise: NoiseLevel,
    threshold: f64,
}

impl FinishParams {
    pub(crate) fn new(
        gains: &GainMatrix,
        hemisphere: &Hemisphere,
        noise: NoiseLevel,
        threshold: f64,
    ) -> Self {
        let g = gains.matrix();
        let h = hemisphere.direction();
        Self {
            gains: core::array::from_fn(|k| g[(k / 3, k % 3)]),
            hemisphere: [h.x, h.y, h.z],
            noise,
            threshold,
        }
    }
}

/// nalgebra's `a.dot(b)` of two 3-vectors: `(a₀b₀ + a₁b₁) + a₂b₂`.
#[inline(always)]
fn dot3<const N: usize>(a: &[V<N>; 3], b: &[V<N>; 3]) -> V<N> {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// nalgebra's `norm_squared` of a 3×3 matrix: column by column, each column's dot.
#[inline(always)]
fn norm_squared<const N: usize>(m: &M<N>) -> V<N> {
    let col = |c: usize| m[c] * m[c] + m[3 + c] * m[3 + c] + m[6 + c] * m[6 + c];
    col(0) + col(1) + col(2)
}

/// The closed form of `chunk` (at most `N` records, record `base + lane` of `out`)
/// and its finish in one pass: the kernel's lanes go straight into the finish (no
/// [`Unsigned`] per record scattered and gathered back, the records read once). The
/// same values as [`crate::solver::batch_kernel::solve_lanes`] then [`finish_lanes`],
/// bit for bit. A lane whose kernel result is an error, or that fails a validity check,
/// is not written. Returns the bits of the lanes left to the scalar finish, with their
/// kernel results in `starts[lane]` (the other lanes of `starts` are not written).
#[inline(always)]
pub(crate) fn solve_finish_lanes<const N: usize>(
    eigenvalue: crate::EigenvalueChoice,
    params: &FinishParams,
    chunk: &[Matrix3<f64>],
    gains: &GainMatrix,
    starts: &mut [Result<Unsigned, SolveError>],
    out: &mut PoseColumns<'_>,
    base: usize,
) -> u32 {
    let (k, s) = crate::solver::batch_kernel::kernel::<N>(eigenvalue, chunk, gains);
    let len = k.len.min(starts.len());
    let all: u32 = (1u32 << len) - 1;
    let mut left = all;
    if k.fast & all != 0 {
        left = finish_vectors(
            params,
            &s,
            &k.pointing,
            k.distance,
            &k.rotation,
            k.fast & all,
            len,
            out,
            base,
        );
    }
    let mut rest = left;
    while rest != 0 {
        let lane = rest.trailing_zeros() as usize;
        rest &= rest - 1;
        starts[lane] = k.result(lane);
    }
    left
}

/// The finish of the lanes in `started` (of `0..len`) from the kernel's values side
/// by side: `s` the records, `pointing`, `distance` and `p` their closed forms. The
/// bits of `0..len` not written (not started, or refused by the checks).
#[allow(clippy::needless_range_loop, clippy::too_many_arguments)]
#[inline(always)]
fn finish_vectors<const N: usize>(
    params: &FinishParams,
    s: &M<N>,
    pointing: &[V<N>; 3],
    distance: V<N>,
    p: &M<N>,
    started: u32,
    len: usize,
    out: &mut PoseColumns<'_>,
    base: usize,
) -> u32 {
    let all: u32 = (1u32 << len) - 1;
    let pointing = *pointing;
    let (s, p) = (*s, *p);

    // Hemisphere::choose, then `· R`.
    let position =
        crate::solver::batch_kernel::signed_position(&pointing, distance, &params.hemisphere);

    // signal_matrix: r = ‖p‖, u = p/r, M = I − 3uuᵀ, Ŝ = G ∘ (P·M · (−1/r³)).
    let r = dot3(&position, &position).sqrt();
    let unit = position.map(|x| x / r);
    let zero = V::splat(0.0);
    let one = V::splat(1.0);
    let location: M<N> = matrix(|k| {
        let (i, j) = (k / 3, k % 3);
        let diag = if i == j { one } else { zero };
        diag - unit[i] * unit[j] * V::splat(3.0)
    });
    let pm = mul(&p, &location);
    let c = V::splat(-1.0) / (r * r * r);
    let s_hat: M<N> = matrix(|k| V::splat(params.gains[k]) * (pm[k] * c));

    // scaled_residual: ‖S/k − Ŝ/k‖ / ‖S/k‖, k = max |S|.
    let mut k_max = s[0].abs();
    for e in &s[1..] {
        k_max = k_max.max(e.abs());
    }
    let scaled: M<N> = matrix(|k| s[k] / k_max);
    let diff: M<N> = matrix(|k| scaled[k] - s_hat[k] / k_max);
    let residual = norm_squared(&diff).sqrt() / norm_squared(&scaled).sqrt();

    // distortion: √(‖S − Ŝ‖²/σ²/3), NaN without a positive finite σ or result.
    let sigma = match params.noise {
        NoiseLevel::Absolute(sigma) => V::splat(sigma),
        NoiseLevel::Relative(fraction) => V::splat(fraction) * k_max,
    };
    let raw: M<N> = matrix(|k| s[k] - s_hat[k]);
    let d = (norm_squared(&raw) / (sigma * sigma) / V::splat(3.0)).sqrt();
    let has_d = sigma.gt(zero) & sigma.is_finite() & d.is_finite();
    let distortion = has_d.select(d, V::splat(f64::NAN));
    let distorted = distortion.gt(V::splat(params.threshold)).bits();

    // validate: a finite pose at a physical distance, a finite residual. A lane that
    // passes these is valid for the scalar checks too; one that fails goes to the
    // scalar finish, which decides. `r ≤ MAX_DISTANCE_M` holds only for a finite
    // position; a finite sum of `P`'s elements only for finite elements (an
    // overflowing sum of finite ones merely takes the scalar path).
    let mut p_sum = p[0];
    for x in &p[1..] {
        p_sum = p_sum + *x;
    }
    let valid = p_sum.is_finite()
        & k_max.gt(zero)
        & k_max.is_finite()
        & V::splat(MIN_DISTANCE_M).le(r)
        & r.le(V::splat(MAX_DISTANCE_M))
        & residual.is_finite();
    let good = started & valid.bits() & all;

    // The quaternion of Pᵀ (rotmat[(i, j)] = P[j][i]), nalgebra's four branches
    // chosen per lane, `w ≥ 0`.
    let t = |i: usize, j: usize| p[3 * j + i];
    let trace = t(0, 0) + t(1, 1) + t(2, 2);
    let b0 = trace.gt(zero);
    let b1 = !b0 & t(0, 0).gt(t(1, 1)) & t(0, 0).gt(t(2, 2));
    let b2 = !b0 & !b1 & t(1, 1).gt(t(2, 2));
    let b3 = !b0 & !b1 & !b2;
    let radicand = b0.select(
        trace + one,
        b1.select(
            one + t(0, 0) - t(1, 1) - t(2, 2),
            b2.select(
                one + t(1, 1) - t(0, 0) - t(2, 2),
                one + t(2, 2) - t(0, 0) - t(1, 1),
            ),
        ),
    );
    let denom = radicand.sqrt() * V::splat(2.0);
    let quarter = V::splat(0.25) * denom;
    let a = t(2, 1) - t(1, 2);
    let b = t(0, 2) - t(2, 0);
    let cc = t(1, 0) - t(0, 1);
    let dd = t(0, 1) + t(1, 0);
    let e = t(0, 2) + t(2, 0);
    let f = t(1, 2) + t(2, 1);
    let n1 = b2.select(b, b3.select(cc, a));
    let n2 = b0.select(b, b3.select(e, dd));
    let n3 = b0.select(cc, b1.select(e, f));
    let (q1, q2, q3) = (n1 / denom, n2 / denom, n3 / denom);
    let w = b0.select(quarter, q1);
    let x = b0.select(q1, b1.select(quarter, q2));
    let y = b2.select(quarter, b3.select(q3, q2));
    let z = b3.select(quarter, q3);
    let negative = w.lt(zero);
    let quat = [w, x, y, z].map(|v| negative.select(-v, v));

    for lane in 0..len {
        if good & (1 << lane) == 0 {
            continue;
        }
        let i = base + lane;
        out.position_m[3 * i..3 * i + 3].copy_from_slice(&[
            position[0].0[lane],
            position[1].0[lane],
            position[2].0[lane],
        ]);
        out.quat_wxyz[4 * i..4 * i + 4].copy_from_slice(&[
            quat[0].0[lane],
            quat[1].0[lane],
            quat[2].0[lane],
            quat[3].0[lane],
        ]);
        // Pᵀ row-major: element (r, c) of Pᵀ is P[c][r].
        let attitude = &mut out.attitude[9 * i..9 * i + 9];
        for k in 0..9 {
            attitude[k] = p[3 * (k % 3) + k / 3].0[lane];
        }
        out.residual[i] = residual.0[lane];
        // The closed form has no uncertainty: NaN where the columns store one, as
        // `PoseColumns::set_solved` writes (not what the caller's buffer held).
        if out.with_std() {
            out.position_std_m[3 * i..3 * i + 3].fill(f64::NAN);
            out.attitude_std_rad[3 * i..3 * i + 3].fill(f64::NAN);
        }
        out.distortion[i] = distortion.0[lane];
        out.distorted[i] = distorted & (1 << lane) != 0;
        out.error_mask[i] = false;
    }
    all & !good
}

// The workspace's `cargo test` builds the core with `std` (the dispatched copies).
#[cfg(all(test, feature = "std"))]
mod tests {
    use super::*;
    use crate::dispatch::{Level, solve_finish_lanes_at};
    use crate::solver::LANES;
    use crate::{
        ClosedForm, EulerAngles, HemisphereMode, Method, Pose, SphericalPosition, Tracker,
        signal_matrix,
    };
    use std::vec;
    use std::vec::Vec;

    /// Noisy poses over the whole sphere and every attitude (all four quaternion
    /// branches: half turns about each axis too), mixed with records that fail in the
    /// kernel (NaN, zero, reversed) and in the finish's checks (too near, too far), in
    /// every lane position.
    fn inputs(gains: &GainMatrix) -> Vec<Matrix3<f64>> {
        let mut out = Vec::new();
        for k in 0..389 {
            let kf = f64::from(k);
            let attitude = match k % 7 {
                0 => EulerAngles::from_degrees(180.0, 0.0, 0.0),
                1 => EulerAngles::from_degrees(0.0, 0.0, 180.0),
                2 => EulerAngles::from_degrees(90.0, 0.0, 180.0),
                _ => EulerAngles::from_degrees(
                    1.7 * kf - 180.0,
                    0.87 * (kf % 200.0) - 88.0,
                    179.0 - 0.9 * kf,
                ),
            };
            let truth = Pose::from_spherical_euler(
                SphericalPosition::from_degrees(
                    0.05 + 0.002 * kf,
                    -179.0 + 0.93 * kf,
                    1.0 + 0.46 * kf,
                ),
                attitude,
            );
            let s = signal_matrix(gains, &truth).map_with_location(|r, c, v| {
                v * (1.0 + 1e-3 * (kf * 7.1 + 3.0 * r as f64 + c as f64).sin())
            });
            out.push(s);
            if k % 13 == 5 {
                let mut bad = s;
                bad[(1, 2)] = f64::NAN;
                // 1e9 and 1e-9: distances of 1e-3 and 1e3 × the pose's, beyond
                // MIN_DISTANCE_M / MAX_DISTANCE_M for the far and near ones.
                out.extend([bad, Matrix3::zeros(), -s, s * 1e9, s * 1e-9, s * 1e300]);
            }
        }
        // On the hemisphere's boundary plane (x = 0 exactly).
        let edge = Pose::new(
            nalgebra::Vector3::new(0.0, 0.2, 0.1),
            EulerAngles::from_degrees(10.0, 20.0, 30.0).sensor_from_transmitter(),
        );
        out.push(signal_matrix(gains, &edge));
        out
    }

    /// The numeric columns' bits, `distorted`, `error_mask` and the errors.
    type Written = (Vec<u64>, Vec<bool>, Vec<bool>, Vec<(usize, SolveError)>);

    fn columns_of(
        n: usize,
        f: impl FnOnce(&mut PoseColumns<'_>) -> Vec<(usize, SolveError)>,
    ) -> Written {
        let mut v = vec![0.0; 18 * n];
        let (mut distorted, mut mask) = (vec![true; n], vec![true; n]);
        let (pos, rest) = v.split_at_mut(3 * n);
        let (quat, rest) = rest.split_at_mut(4 * n);
        let (att, rest) = rest.split_at_mut(9 * n);
        let (res, dist) = rest.split_at_mut(n);
        let mut out = PoseColumns {
            position_m: pos,
            quat_wxyz: quat,
            attitude: att,
            residual: res,
            position_std_m: &mut [],
            attitude_std_rad: &mut [],
            distortion: dist,
            distorted: &mut distorted,
            error_mask: &mut mask,
        };
        let errors = f(&mut out);
        // NaN != NaN: compare bits.
        (
            v.iter().map(|x| x.to_bits()).collect(),
            distorted,
            mask,
            errors,
        )
    }

    /// Every lane's values are `Tracker::solve`'s bit for bit, every error the same,
    /// at every dispatched level, for several noise settings and hemispheres.
    #[test]
    fn finish_lanes_equal_the_scalar_finish_bit_for_bit() {
        let gains = GainMatrix::paper_simulation();
        let s = inputs(&gains);
        let n = s.len();
        for (noise, hemisphere) in [
            (NoiseLevel::default(), Hemisphere::PLUS_X),
            (NoiseLevel::Absolute(0.0), Hemisphere::MINUS_Y),
            (NoiseLevel::Absolute(1e-3), Hemisphere::PLUS_Z),
        ] {
            let tracker = Tracker::new(gains, HemisphereMode::Fixed(hemisphere))
                .with_method(Method::ClosedForm)
                .with_noise(noise)
                .with_distortion_threshold(0.3);
            let expected = columns_of(n, |out| {
                let mut t = tracker.clone();
                let mut errors = Vec::new();
                for (i, m) in s.iter().enumerate() {
                    match t.solve(m) {
                        Ok(r) => out.set_solved(i, &r),
                        Err(e) => {
                            out.set_error(i);
                            errors.push((i, e));
                        }
                    }
                }
                errors
            });
            assert!(expected.3.len() > 100, "{}", expected.3.len());
            let some_distorted = expected.1.iter().any(|d| *d);
            assert_eq!(
                some_distorted,
                noise != NoiseLevel::Absolute(0.0),
                "{noise:?}"
            );
            let ranges = expected
                .3
                .iter()
                .filter(|(_, e)| matches!(e, SolveError::DistanceOutOfRange { .. }));
            assert!(ranges.count() > 10, "the finish's checks are exercised");
            for level in [Level::Portable, Level::Avx2, Level::Avx512] {
                let got = columns_of(n, |out| {
                    let mut t = tracker.clone();
                    let params =
                        FinishParams::new(&gains, &hemisphere, noise, t.distortion_threshold);
                    let mut errors = Vec::new();
                    for (c, chunk) in s.chunks(LANES).enumerate() {
                        let mut starts = [Err(SolveError::ZeroSignal); LANES];
                        let mut left = solve_finish_lanes_at(
                            level,
                            ClosedForm::default().eigenvalue,
                            &params,
                            chunk,
                            &gains,
                            &mut starts,
                            out,
                            8 * c,
                        );
                        while left != 0 {
                            let lane = left.trailing_zeros() as usize;
                            left &= left - 1;
                            let i = 8 * c + lane;
                            match starts[lane]
                                .and_then(|u| t.finish(&chunk[lane], u.pose(&hemisphere), None))
                            {
                                Ok(r) => out.set_solved(i, &r),
                                Err(e) => {
                                    out.set_error(i);
                                    errors.push((i, e));
                                }
                            }
                        }
                    }
                    errors.sort_by_key(|(i, _)| *i);
                    errors
                });
                assert!(got == expected, "{level:?} {noise:?}");
            }
            // The public path gives the same.
            let public = columns_of(n, |out| {
                let mut t = tracker.clone();
                let mut errors = Vec::new();
                t.solve_batch_columns(&s, out, |i, e| errors.push((i, e)))
                    .unwrap();
                errors
            });
            assert!(public == expected, "solve_batch_columns {noise:?}");
        }
    }
    /// Regression: with columns that store uncertainties, the vector finish of the
    /// closed form left the caller's `position_std_m`/`attitude_std_rad` as they were
    /// (zeros from a fresh buffer: a silent "no uncertainty at all"), where
    /// `PoseColumns::set_solved` writes NaN; now every record is NaN there, as the
    /// scalar path writes it.
    #[test]
    fn closed_form_columns_with_std_get_nan_not_the_buffers_values() {
        let gains = GainMatrix::paper_simulation();
        let s = inputs(&gains);
        let n = s.len();
        let mut tracker = Tracker::new(gains, HemisphereMode::Fixed(Hemisphere::PLUS_X))
            .with_method(Method::ClosedForm);
        let mut v = vec![0.0; 24 * n];
        let (mut distorted, mut mask) = (vec![false; n], vec![false; n]);
        let (pos, rest) = v.split_at_mut(3 * n);
        let (quat, rest) = rest.split_at_mut(4 * n);
        let (att, rest) = rest.split_at_mut(9 * n);
        let (res, rest) = rest.split_at_mut(n);
        let (ps, rest) = rest.split_at_mut(3 * n);
        let (at, dist) = rest.split_at_mut(3 * n);
        let mut out = PoseColumns {
            position_m: pos,
            quat_wxyz: quat,
            attitude: att,
            residual: res,
            position_std_m: ps,
            attitude_std_rad: at,
            distortion: dist,
            distorted: &mut distorted,
            error_mask: &mut mask,
        };
        let mut errors = 0;
        tracker
            .solve_batch_columns(&s, &mut out, |_, _| errors += 1)
            .unwrap();
        assert!(errors > 0 && errors < n, "{errors} of {n}");
        assert!(out.position_std_m.iter().all(|x| x.is_nan()));
        assert!(out.attitude_std_rad.iter().all(|x| x.is_nan()));
    }
}
