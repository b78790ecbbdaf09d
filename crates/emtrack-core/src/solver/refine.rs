//! Maximum-likelihood refinement of a pose: Levenberg–Marquardt on the six pose
//! parameters, the rotation updated on the manifold, with an analytic Jacobian.

use nalgebra::{Matrix3, Matrix6, Rotation3, SMatrix, Vector3, Vector6};

use super::small::{Cholesky6, mul};
use crate::{FieldModel, GainMatrix, Hemisphere, Pose, SolveError, solver::ClosedForm};

/// 9 residuals × 6 parameters: `∂vec(Ŝ)/∂(p, ε)`, `vec` column-major.
pub type Jacobian = SMatrix<f64, 9, 6>;

/// The dipole field matrix `B(p) = (3ppᵀ − R²I)/R⁵ = −M/R³`: column `t` is the field of
/// transmitter axis `t` at `p`, in the transmitter frame, so that `Ŝ = G ∘ (P·B)`.
///
/// # Reference
/// The paper, eq. 3–6.
#[inline]
pub fn field_matrix(p: &Vector3<f64>) -> Matrix3<f64> {
    let r2 = p.norm_squared();
    let r = crate::math::sqrt(r2);
    let inv_r5 = 1.0 / (r2 * r2 * r);
    (p * p.transpose() * 3.0 - Matrix3::identity() * r2) * inv_r5
}

/// The model `Ŝ(pose)` and its Jacobian with respect to the position `p` (metres) and a
/// small rotation `ε` of the attitude in the transmitter frame, `Pᵀ ← exp([ε]×)·Pᵀ`
/// (so `P ← P·exp(−[ε]×)`).
///
/// With `C = P·B(p)`:
/// `∂Ŝ/∂p_k = G ∘ (P·∂B/∂p_k)`,
/// `∂B/∂p_k = [3(e_k pᵀ + p e_kᵀ) − 2p_k I]/R⁵ − 5 p_k B/R²`, and
/// `∂Ŝ/∂ε_k = G ∘ (−P[e_k]×B) = G ∘ (−[q_k]× C)` with `q_k = P e_k`
/// (because `P[a]×Pᵀ = [Pa]×`).
///
/// # Reference
/// The paper, eq. 6 (the model being differentiated).
pub fn model_and_jacobian(gains: &GainMatrix, pose: &Pose) -> (Matrix3<f64>, Jacobian) {
    let g = gains.matrix();
    let p = pose.position_m;
    let pm = pose.sensor_from_transmitter.matrix();
    let r2 = p.norm_squared();
    let r = crate::math::sqrt(r2);
    let inv_r5 = 1.0 / (r2 * r2 * r);
    let b = (p * p.transpose() * 3.0 - Matrix3::identity() * r2) * inv_r5;
    let c = mul(pm, &b);
    let s_hat = g.component_mul(&c);
    // P·∂B/∂p_k = 3/R⁵ (q_k pᵀ + (Pp) e_kᵀ) − 2p_k/R⁵ P − 5p_k/R² C: no matrix product.
    let w = pm * p;
    let mut j = Jacobian::zeros();
    let three_inv_r5 = 3.0 * inv_r5;
    for k in 0..3 {
        let a = 2.0 * p[k] * inv_r5;
        let bk = 5.0 * p[k] / r2;
        for t in 0..3 {
            for i in 0..3 {
                let mut v = three_inv_r5 * pm[(i, k)] * p[t] - a * pm[(i, t)] - bk * c[(i, t)];
                if t == k {
                    v += three_inv_r5 * w[i];
                }
                j[(3 * t + i, k)] = g[(i, t)] * v;
            }
        }
        // ∂Ŝ/∂ε_k, column t: G ∘ (C_t × q_k).
        let q = pm.column(k);
        for t in 0..3 {
            let x = c.column(t).cross(&q);
            for i in 0..3 {
                j[(3 * t + i, 3 + k)] = g[(i, t)] * x[i];
            }
        }
    }
    (s_hat, j)
}

/// `JᵀJ` and `Jᵀr` (21 + 6 dot products of length 9).
#[inline]
pub(super) fn normal_equations(j: &Jacobian, r: &Matrix3<f64>) -> (Matrix6<f64>, Vector6<f64>) {
    let js = j.as_slice();
    let rs = r.as_slice();
    let col = |k: usize| &js[9 * k..9 * k + 9];
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut a = Matrix6::zeros();
    let mut g = Vector6::zeros();
    for i in 0..6 {
        g[i] = dot(col(i), rs);
        for k in i..6 {
            let v = dot(col(i), col(k));
            a[(i, k)] = v;
            a[(k, i)] = v;
        }
    }
    (a, g)
}

/// The dipole model at a pose, as the fit needs it: the cost `‖S − Ŝ‖²` and the
/// normal equations `JᵀJ`, `Jᵀr` of the residual `r = S − Ŝ`.
struct Evaluation {
    cost: f64,
    jtj: Matrix6<f64>,
    jtr: Vector6<f64>,
}

/// [`model_and_jacobian`] and [`normal_equations`] fused, bit for bit the same values:
/// the Jacobian is built row by row (`J[3t + i]`, the same expressions) in a local
/// array instead of being returned by value (a 432-byte copy per evaluation), and the
/// normal equations are accumulated row by row as outer products `Jₘᵀ Jₘ`, `Jₘᵀ rₘ`:
/// every entry is still the sum over `m = 0..9` in order of the same products (the
/// 36 sums run side by side and vectorize; `JᵀJ[k][i]`'s products are `JᵀJ[i][k]`'s,
/// multiplication being commutative), so the only change is speed.
///
/// # Reference
/// The paper, eq. 6 (the model being differentiated).
#[inline(always)]
#[allow(clippy::needless_range_loop)] // the index loops are the equations' indices
fn evaluate(s: &Matrix3<f64>, gains: &GainMatrix, pose: &Pose) -> Evaluation {
    let g = gains.matrix().as_slice(); // column-major: g[3t + i] = G[(i, t)]
    let p = pose.position_m;
    let pm_matrix = pose.sensor_from_transmitter.matrix();
    let pm = pm_matrix.as_slice();
    let r2 = p.norm_squared();
    let r = crate::math::sqrt(r2);
    let inv_r5 = 1.0 / (r2 * r2 * r);
    let b = (p * p.transpose() * 3.0 - Matrix3::identity() * r2) * inv_r5;
    let c_matrix = mul(pm_matrix, &b);
    let s_hat = gains.matrix().component_mul(&c_matrix);
    let c = c_matrix.as_slice();
    let w = pm_matrix * p;
    let three_inv_r5 = 3.0 * inv_r5;
    let a: [f64; 3] = core::array::from_fn(|k| 2.0 * p[k] * inv_r5);
    let bk: [f64; 3] = core::array::from_fn(|k| 5.0 * p[k] / r2);
    // rows[3t + i][k]: ∂Ŝ_it/∂p_k (k < 3), ∂Ŝ_it/∂ε_(k−3); [6] and [7] are zero
    // padding, so that the sums below run four at a time.
    let mut rows = [[0.0f64; 8]; 9];
    for t in 0..3 {
        for k in 0..3 {
            // ∂Ŝ/∂ε_k, column t: G ∘ (C_t × q_k), q_k = P e_k (nalgebra's `cross`).
            let (cx, cy, cz) = (c[3 * t], c[3 * t + 1], c[3 * t + 2]);
            let (qx, qy, qz) = (pm[3 * k], pm[3 * k + 1], pm[3 * k + 2]);
            let x = [cy * qz - cz * qy, cz * qx - cx * qz, cx * qy - cy * qx];
            for i in 0..3 {
                let mut v = three_inv_r5 * pm[3 * k + i] * p[t]
                    - a[k] * pm[3 * t + i]
                    - bk[k] * c[3 * t + i];
                if t == k {
                    v += three_inv_r5 * w[i];
                }
                rows[3 * t + i][k] = g[3 * t + i] * v;
                rows[3 * t + i][3 + k] = g[3 * t + i] * x[i];
            }
        }
    }
    let residual = s - s_hat;
    let rs = residual.as_slice();
    // The upper triangle of JᵀJ and Jᵀr as ten sums of four: row i of JᵀJ is
    // Σₘ Jₘᵢ·Jₘ[0..8] for i < 2 (eight entries, two sums) and Σₘ Jₘᵢ·Jₘ[2..6]
    // for i ≥ 2 (its entries from the diagonal on), Jᵀr is Σₘ rₘ·Jₘ[0..8]. The
    // first product of each sum is the sum itself (`−0 + x = x`, as `Sum` starts).
    let quad =
        |row: &[f64; 8], from: usize| -> [f64; 4] { core::array::from_fn(|l| row[from + l]) };
    let product = |x: f64, y: [f64; 4]| -> [f64; 4] { core::array::from_fn(|l| x * y[l]) };
    let add = |acc: &mut [f64; 4], x: f64, y: [f64; 4]| {
        for l in 0..4 {
            acc[l] += x * y[l];
        }
    };
    let r0 = &rows[0];
    let (lo, hi, mid) = (quad(r0, 0), quad(r0, 4), quad(r0, 2));
    let mut sums = [
        product(r0[0], lo),
        product(r0[0], hi),
        product(r0[1], lo),
        product(r0[1], hi),
        product(r0[2], mid),
        product(r0[3], mid),
        product(r0[4], mid),
        product(r0[5], mid),
        product(rs[0], lo),
        product(rs[0], hi),
    ];
    for m in 1..9 {
        let row = &rows[m];
        let (lo, hi, mid) = (quad(row, 0), quad(row, 4), quad(row, 2));
        add(&mut sums[0], row[0], lo);
        add(&mut sums[1], row[0], hi);
        add(&mut sums[2], row[1], lo);
        add(&mut sums[3], row[1], hi);
        add(&mut sums[4], row[2], mid);
        add(&mut sums[5], row[3], mid);
        add(&mut sums[6], row[4], mid);
        add(&mut sums[7], row[5], mid);
        add(&mut sums[8], rs[m], lo);
        add(&mut sums[9], rs[m], hi);
    }
    // Entry (i, k), k ≥ i, of the upper triangle.
    let upper = |i: usize, k: usize| match i {
        0 | 1 => sums[2 * i + k / 4][k % 4],
        _ => sums[2 + i][k - 2],
    };
    let jtj = Matrix6::from_fn(|i, k| if i <= k { upper(i, k) } else { upper(k, i) });
    let jtr = Vector6::from_fn(|i, _| sums[8 + i / 4][i % 4]);
    Evaluation {
        cost: residual.norm_squared(),
        jtj,
        jtr,
    }
}

/// Applies a step `(Δp, Δε)` to a pose: `p + Δp`, `P·exp(−[Δε]×)`.
#[inline(always)]
pub(super) fn apply(pose: &Pose, step: &Vector6<f64>) -> Pose {
    let dp = Vector3::new(step[0], step[1], step[2]);
    let de = Vector3::new(step[3], step[4], step[5]);
    let rotated = mul(pose.sensor_from_transmitter.matrix(), &exp_so3(&-de));
    Pose::new(
        pose.position_m + dp,
        Rotation3::from_matrix_unchecked(rotated),
    )
}

/// `θ²` below which [`exp_so3`] takes its series: there the first omitted terms,
/// `θ¹⁰/10!` of `cos θ` and `θ¹⁰/11!` of `sin θ/θ` (≤ 2.8e-17), are below half an ulp
/// of the coefficients (≥ 0.99), so the series are as exact as `sin_cos`.
const EXP_SERIES_MAX_THETA2: f64 = 1e-2;

/// The rotation matrix `exp([ω]×) = cos θ·I + (sin θ/θ)[ω]× + ((1 − cos θ)/θ²)ωωᵀ`,
/// `θ = |ω|`. A fit's steps are a few standard deviations of the attitude (radians
/// ≪ 0.1): there the three coefficients are their Taylor series to `θ⁸` (Horner in
/// `θ²`), with no square root, division or `sin_cos` call (which cost ~150
/// instructions per step, and glibc's has an FMA variant); larger angles take the
/// same formula with the pure-Rust `libm`'s `sincos`, the same bits on every machine.
///
/// # Reference
/// Rodrigues' rotation formula; e.g. Murray, Li & Sastry, *A Mathematical
/// Introduction to Robotic Manipulation* (1994), eq. 2.14.
#[inline(always)]
pub(super) fn exp_so3(w: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = w.norm_squared();
    let (cos, sinc, vers) = if t2.is_nan() || t2 >= EXP_SERIES_MAX_THETA2 {
        // The pure-Rust libm's sin and cos (not std's: glibc picks an FMA variant
        // by processor, and every machine is to give the same bits); NaN stays NaN.
        let theta = crate::math::sqrt(t2);
        let (sin, cos) = libm::sincos(theta);
        (cos, sin / theta, (1.0 - cos) / t2)
    } else {
        // cos θ, sin θ/θ and (1 − cos θ)/θ², Horner in θ².
        (
            1.0 - t2 * (0.5 - t2 * (1.0 / 24.0 - t2 * (1.0 / 720.0 - t2 * (1.0 / 40320.0)))),
            1.0 - t2
                * (1.0 / 6.0 - t2 * (1.0 / 120.0 - t2 * (1.0 / 5040.0 - t2 * (1.0 / 362880.0)))),
            0.5 - t2
                * (1.0 / 24.0 - t2 * (1.0 / 720.0 - t2 * (1.0 / 40320.0 - t2 * (1.0 / 3628800.0)))),
        )
    };
    let (x, y, z) = (w[0], w[1], w[2]);
    let (sx, sy, sz) = (sinc * x, sinc * y, sinc * z);
    let (vx, vy, vz) = (vers * x, vers * y, vers * z);
    let (vxy, vxz, vyz) = (vx * y, vx * z, vy * z);
    Matrix3::new(
        cos + vx * x,
        vxy - sz,
        vxz + sy,
        vxy + sz,
        cos + vy * y,
        vyz - sx,
        vxz - sy,
        vyz + sx,
        cos + vz * z,
    )
}

/// Options of the refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refine {
    /// Closed-form options for the start.
    pub start: ClosedForm,
    /// At most this many accepted Levenberg–Marquardt steps.
    pub max_iterations: usize,
}

impl Default for Refine {
    fn default() -> Self {
        Self {
            start: ClosedForm::default(),
            max_iterations: 8,
        }
    }
}

/// A refined pose with its uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Refined {
    /// The maximum-likelihood pose.
    pub pose: Pose,
    /// Covariance of `(p, ε)` (metres, radians; `ε` in the transmitter frame), from
    /// `σ̂²(JᵀJ)⁻¹` with `σ̂² = ‖S − Ŝ‖²/(9 − 6)`.
    pub covariance: Matrix6<f64>,
    /// Accepted steps taken.
    pub iterations: usize,
    /// `‖S − Ŝ‖²` at the start (closed form) and at the end.
    pub cost_start: f64,
    /// See `cost_start`.
    pub cost: f64,
}

impl Refined {
    /// Standard deviations of the position along x, y, z (m).
    pub fn position_std_m(&self) -> [f64; 3] {
        core::array::from_fn(|i| crate::math::sqrt(self.covariance[(i, i)].max(0.0)))
    }
    /// Standard deviations of the attitude about the transmitter x, y, z axes (rad).
    pub fn attitude_std_rad(&self) -> [f64; 3] {
        core::array::from_fn(|i| crate::math::sqrt(self.covariance[(3 + i, 3 + i)].max(0.0)))
    }
}

impl Refine {
    /// The pose minimizing `‖S − Ŝ(pose)‖²_F` — the maximum-likelihood estimate under
    /// iid Gaussian noise on the nine signals — by Levenberg–Marquardt from the closed
    /// form, then put in the hemisphere (`Ŝ` is even in `p`, so `(−p, P)` fits equally).
    ///
    /// Fixed-size types throughout; at most `max_iterations` accepted steps (one or two
    /// from the closed form in practice); converged when the Gauss–Newton step's
    /// predicted decrease of the cost is below 1e-6 of the cost (a step of ~1e-3 of a
    /// standard deviation, which is then taken without another evaluation).
    ///
    /// # Reference
    /// The paper, eq. 6 (model) and eq. 7–17 (the start).
    pub fn solve(
        &self,
        s: &Matrix3<f64>,
        gains: &GainMatrix,
        hemisphere: &Hemisphere,
    ) -> Result<Refined, SolveError> {
        let start = self.start.solve(s, gains, hemisphere)?;
        Ok(self.refine_from(s, gains, hemisphere, start))
    }

    /// Refinement from a given start pose.
    pub fn refine_from(
        &self,
        s: &Matrix3<f64>,
        gains: &GainMatrix,
        hemisphere: &Hemisphere,
        start: Pose,
    ) -> Refined {
        crate::dispatch::refine_from(self, s, gains, hemisphere, start)
    }

    /// [`Self::refine_from`], inlined into each copy of `crate::dispatch` (the same
    /// bits at every instruction-set level: no fused multiply-add).
    #[inline(always)]
    pub(crate) fn refine_from_inline(
        &self,
        s: &Matrix3<f64>,
        gains: &GainMatrix,
        hemisphere: &Hemisphere,
        start: Pose,
    ) -> Refined {
        let fit = self.fit(s, gains, hemisphere, start);
        let sigma2 = fit.sigma2();
        let covariance = match &fit.factor {
            Some(c) => c.inverse() * sigma2,
            None => Matrix6::from_diagonal_element(f64::INFINITY),
        };
        Refined {
            pose: fit.pose,
            covariance,
            iterations: fit.iterations,
            cost_start: fit.cost_start,
            cost: fit.cost,
        }
    }

    /// [`Self::refine_from`]'s pose and standard deviations (position m, attitude rad)
    /// only: the same values bit for bit ([`Refined::position_std_m`],
    /// [`Refined::attitude_std_rad`]) from the diagonal of `σ̂²(JᵀJ)⁻¹` alone, without
    /// the rest of the covariance (what a tracker's records carry).
    pub fn refine_std_from(
        &self,
        s: &Matrix3<f64>,
        gains: &GainMatrix,
        hemisphere: &Hemisphere,
        start: Pose,
    ) -> (Pose, [f64; 3], [f64; 3]) {
        crate::dispatch::refine_std_from(self, s, gains, hemisphere, start)
    }

    /// [`Self::refine_std_from`], inlined into each copy of `crate::dispatch`.
    #[inline(always)]
    pub(crate) fn refine_std_from_inline(
        &self,
        s: &Matrix3<f64>,
        gains: &GainMatrix,
        hemisphere: &Hemisphere,
        start: Pose,
    ) -> (Pose, [f64; 3], [f64; 3]) {
        let fit = self.fit(s, gains, hemisphere, start);
        let sigma2 = fit.sigma2();
        // A `match`, not `Option::map`: the closure was compiled out of line, without
        // the AVX2 copy's target features, and the factor copied into it.
        let variance = match &fit.factor {
            Some(c) => {
                let d = c.inverse_diagonal();
                core::array::from_fn(|i| d[i] * sigma2)
            }
            None => [f64::INFINITY; 6],
        };
        let std = |i: usize| crate::math::sqrt(variance[i].max(0.0));
        (
            fit.pose,
            core::array::from_fn(std),
            core::array::from_fn(|i| std(3 + i)),
        )
    }

    /// The Levenberg–Marquardt fit of [`Self::solve`] from `start`, with the Cholesky
    /// factor of `JᵀJ` at the last evaluated pose for the covariance: the factor of the
    /// last step when it is undamped (the usual end: the step below the noise floor is
    /// solved with `μ = 0` on the final `JᵀJ`), else a new one. Each evaluation of the
    /// model is [`evaluate`]'s (no Jacobian copied), each damped matrix factored in
    /// place ([`Cholesky6::new_scaled_diagonal`]).
    #[inline(always)]
    fn fit(
        &self,
        s: &Matrix3<f64>,
        gains: &GainMatrix,
        hemisphere: &Hemisphere,
        start: Pose,
    ) -> Fit {
        let mut pose = start;
        let first = evaluate(s, gains, &pose);
        let cost_start = first.cost;
        let mut cost = cost_start;
        let (mut jtj, mut jtr) = (first.jtj, first.jtr);
        let mut mu = 0.0;
        let mut iterations = 0;
        let mut rejections = 0;
        while iterations < self.max_iterations && rejections < 8 {
            // `jtj` with its diagonal times `1 + μ`, factored in place.
            let factor = Cholesky6::new_scaled_diagonal(&jtj, 1.0 + mu);
            let Some(chol) = factor.as_ref() else {
                mu = if mu == 0.0 { 1e-6 } else { mu * 10.0 };
                rejections += 1;
                continue;
            };
            let step = chol.solve(&jtr);
            // Predicted decrease of ‖r‖² for this step, 2gᵀΔ − ΔᵀJᵀJΔ, while the cost is
            // ≈ 3σ². Below 1e-6 of the cost the step is ~1e-3 of a standard deviation:
            // it is taken without evaluating the model again, and we stop. The step
            // solves (JᵀJ + μD)Δ = g, D = diag(JᵀJ), so ΔᵀJᵀJΔ = gᵀΔ − μΔᵀDΔ and the
            // decrease is gᵀΔ + μΔᵀDΔ: six products (gᵀΔ alone undamped), not the
            // 6×6 product JᵀJΔ.
            let damping = if mu == 0.0 {
                0.0
            } else {
                mu * (0..6).map(|i| jtj[(i, i)] * step[i] * step[i]).sum::<f64>()
            };
            let predicted = jtr.dot(&step) + damping;
            // Not finite (an overflowed step): stop, as the old form's ∞ − ∞ = NaN did.
            if !predicted.is_finite() || predicted <= 1e-6 * cost {
                if predicted.is_finite() && predicted >= 0.0 {
                    pose = apply(&pose, &step);
                    cost -= predicted;
                }
                // With `μ = 0` the factor is `jtj`'s exactly (`x·(1 + 0) = x`).
                let factor = if mu == 0.0 {
                    factor
                } else {
                    Cholesky6::new(&jtj)
                };
                return self.fit_end(pose, hemisphere, iterations, cost_start, cost, factor);
            }
            let candidate = apply(&pose, &step);
            let e = evaluate(s, gains, &candidate);
            if e.cost <= cost {
                pose = candidate;
                cost = e.cost;
                (jtj, jtr) = (e.jtj, e.jtr);
                mu *= 0.1;
                iterations += 1;
            } else {
                mu = if mu == 0.0 { 1e-6 } else { mu * 10.0 };
                rejections += 1;
            }
        }
        self.fit_end(
            pose,
            hemisphere,
            iterations,
            cost_start,
            cost,
            Cholesky6::new(&jtj),
        )
    }

    /// The end of [`Self::fit`]: the pose put in the hemisphere, with `JᵀJ`'s factor.
    #[inline(always)]
    fn fit_end(
        &self,
        mut pose: Pose,
        hemisphere: &Hemisphere,
        iterations: usize,
        cost_start: f64,
        cost: f64,
        factor: Option<Cholesky6>,
    ) -> Fit {
        if pose.position_m.dot(hemisphere.direction()) < 0.0 {
            pose.position_m = -pose.position_m;
        }
        Fit {
            pose,
            iterations,
            cost_start,
            cost,
            factor,
        }
    }
}

/// What [`Refine::fit`] leaves: the pose, the costs and the factor of `JᵀJ`.
struct Fit {
    pose: Pose,
    iterations: usize,
    cost_start: f64,
    cost: f64,
    /// `None` where `JᵀJ` is not positive definite (infinite uncertainty).
    factor: Option<Cholesky6>,
}

impl Fit {
    /// `σ̂² = ‖S − Ŝ‖²/(9 − 6)`.
    fn sigma2(&self) -> f64 {
        self.cost.max(0.0) / 3.0
    }
}

/// The Cramér–Rao bound of a pose: the covariance no unbiased estimator can beat under
/// iid Gaussian noise of standard deviation `sigma` on each of the nine signals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CramerRao {
    /// `σ²(JᵀJ)⁻¹` over `(p, ε)`.
    pub covariance: Matrix6<f64>,
}

impl CramerRao {
    /// The bound at `pose`: Fisher information `JᵀJ/σ²` of the model's Jacobian, inverted.
    /// `None` where the information is singular.
    pub fn new(gains: &GainMatrix, pose: &Pose, sigma: f64) -> Option<Self> {
        let (_, j) = model_and_jacobian(gains, pose);
        let inv = j.tr_mul(&j).try_inverse()?;
        Some(Self {
            covariance: inv * (sigma * sigma),
        })
    }

    /// The bound under any forward model (its Jacobian at `pose`).
    pub fn from_model<M: FieldModel + ?Sized>(model: &M, pose: &Pose, sigma: f64) -> Option<Self> {
        let (_, j) = model.signals_and_jacobian(pose)?;
        let inv = j.tr_mul(&j).try_inverse()?;
        Some(Self {
            covariance: inv * (sigma * sigma),
        })
    }

    /// Bound on the RMS 3-D position error, `√tr Σ_pp` (m).
    pub fn position_rms_m(&self) -> f64 {
        crate::math::sqrt(self.covariance.fixed_view::<3, 3>(0, 0).trace())
    }

    /// Bound on the RMS attitude error angle, `√tr Σ_εε` (rad).
    pub fn attitude_rms_rad(&self) -> f64 {
        crate::math::sqrt(self.covariance.fixed_view::<3, 3>(3, 3).trace())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EulerAngles, SphericalPosition, signal_matrix};

    proptest::proptest! {
        /// The series of [`exp_so3`] is nalgebra's `sin_cos` form to rounding (a few
        /// ulps of the entries), from 1e-12 rad to the largest angle it takes, and
        /// orthonormal to rounding.
        #[test]
        fn exp_so3_is_the_rotation_to_rounding(
            log_angle in -12.0f64..-1.0, x in -1.0f64..1.0, y in -1.0f64..1.0, z in -1.0f64..1.0,
        ) {
            let axis = Vector3::new(x, y, z);
            proptest::prop_assume!(axis.norm() > 1e-3);
            let theta = 10f64.powf(log_angle).min(EXP_SERIES_MAX_THETA2.sqrt() * 0.999_999);
            let w = axis.normalize() * theta;
            let ours = exp_so3(&w);
            let reference = *Rotation3::new(w).matrix();
            proptest::prop_assert!((ours - reference).amax() < 4.0 * f64::EPSILON, "{ours} {reference}");
            let gram = ours.transpose() * ours - Matrix3::identity();
            proptest::prop_assert!(gram.amax() < 4.0 * f64::EPSILON, "{gram}");
        }

        /// Beyond the series (0.1 rad to past 2π), [`exp_so3`]'s `libm` form is
        /// nalgebra's rotation to rounding, and orthonormal.
        #[test]
        fn exp_so3_large_angles_are_the_rotation_to_rounding(
            theta in 0.1f64..7.0, x in -1.0f64..1.0, y in -1.0f64..1.0, z in -1.0f64..1.0,
        ) {
            let axis = Vector3::new(x, y, z);
            proptest::prop_assume!(axis.norm() > 1e-3);
            let w = axis.normalize() * theta;
            let ours = exp_so3(&w);
            let reference = *Rotation3::new(w).matrix();
            proptest::prop_assert!((ours - reference).amax() < 8.0 * f64::EPSILON, "{ours} {reference}");
            let gram = ours.transpose() * ours - Matrix3::identity();
            proptest::prop_assert!(gram.amax() < 8.0 * f64::EPSILON, "{gram}");
        }

        /// The fit's fused evaluation is [`model_and_jacobian`] then
        /// [`normal_equations`] bit for bit (cost, `JᵀJ`, `Jᵀr`), at random poses
        /// from 1 cm to 10 m with random noise on the signals.
        #[test]
        fn evaluate_is_model_and_jacobian_bit_for_bit(
            r in -2.0f64..1.0, alpha in -180.0f64..180.0, beta in -90.0f64..90.0,
            yaw in -180.0f64..180.0, pitch in -90.0f64..90.0, roll in -180.0f64..180.0,
            noise in proptest::array::uniform9(-1e-1f64..1e-1),
        ) {
            let gains = GainMatrix::paper_simulation();
            let pose = Pose::from_spherical_euler(
                SphericalPosition::from_degrees(10f64.powf(r), alpha, beta),
                EulerAngles::from_degrees(yaw, pitch, roll),
            );
            let s = signal_matrix(&gains, &pose)
                .map_with_location(|i, t, v| v * (1.0 + noise[3 * t + i]));
            let e = evaluate(&s, &gains, &pose);
            let (s_hat, j) = model_and_jacobian(&gains, &pose);
            let residual = s - s_hat;
            let (jtj, jtr) = normal_equations(&j, &residual);
            proptest::prop_assert_eq!(e.cost.to_bits(), residual.norm_squared().to_bits());
            for (a, b) in e.jtj.iter().zip(jtj.iter()).chain(e.jtr.iter().zip(jtr.iter())) {
                proptest::prop_assert_eq!(a.to_bits(), b.to_bits());
            }
        }
    }
}
