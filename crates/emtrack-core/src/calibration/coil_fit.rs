//! Characterization from known poses: the nine gains, and each of the six coils' centre
//! (3) and axis direction (2), 39 unknowns, by Levenberg–Marquardt on normal equations
//! accumulated over the observations (fixed 39×39, no allocation).
//!
//! **Gauge.** None is fixed: known poses define both frames (positions and the
//! transmitter coils in the frame of the positions, the receiver coils in the frame of
//! the attitudes), so a global rotation or translation of the transmitter coils changes
//! the signals at the known poses and is observable. If the poses come from an external
//! lab frame, the fitted transmitter coils absorb the lab-to-transmitter transform and
//! the tracker then reports poses in that lab frame.
//!
//! **Parameters.** `θ = (G[0][0], G[0][1], …, G[2][2], then for transmitter x, y, z and
//! receiver x, y, z: c_x, c_y, c_z, u, v)`: the axis is `normalize(a + u e₁ + v e₂)`
//! with `(e₁, e₂) =` [`axis_tangents`]`(a)` of the current axis; after each accepted
//! step the axis is re-normalized and `u = v = 0` again (so the standard errors of `u`,
//! `v` are angles, radians, along `e₁`, `e₂` of the fitted axis). Shapes stay fixed.
//!
//! **Jacobian.** Analytic in the gains (`S = G ∘ F`), central differences of the
//! coupling `F[r][t]` for the geometric parameters: steps [`CENTRE_STEP_M`] (1 µm) and
//! [`ANGLE_STEP_RAD`] (1 µrad); only the pair's two coils are perturbed, so a pose costs
//! 9 × 10 × 2 pair couplings per iteration (= 20 model evaluations). Truncation error
//! `~(h/R)²` ≈ 4e-10 relative at 5 cm, rounding ≈ 1e-10: it slows nothing down and the
//! residual itself is exact, so the fixed point is the exact least-squares optimum.
//! Standard errors: `σ̂²(JᵀJ)⁻¹`, `σ̂² = cost/(9N − 39)`.

use nalgebra::{Cholesky, Matrix3, SMatrix, SVector, Vector2, Vector3};

use super::{FitError, Observation, Param, Weighting};
use crate::{Coil, CoilModel, GainMatrix, Pose};

/// Number of unknowns of the characterization fit: 9 gains + 6 × (3 + 2).
pub const COIL_FIT_UNKNOWNS: usize = 39;
const N: usize = COIL_FIT_UNKNOWNS;
type VecN = SVector<f64, N>;
type MatN = SMatrix<f64, N, N>;

/// Central-difference step of the centre coordinates, metres.
pub const CENTRE_STEP_M: f64 = 1e-6;
/// Central-difference step of the axis angles, radians.
pub const ANGLE_STEP_RAD: f64 = 1e-6;

/// The tangent basis `(e₁, e₂)` of a unit axis `n`, in which axis errors and their
/// standard errors are expressed: `e₁` is the coordinate axis of `n`'s smallest
/// component made perpendicular to `n` (first such on ties), `e₂ = n × e₁`.
pub fn axis_tangents(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let i = n.iamin();
    let mut e = Vector3::zeros();
    e[i] = 1.0;
    let v = e - n * n.dot(&e);
    let e1 = v / v.norm();
    (e1, n.cross(&e1))
}

/// Least-squares characterization of a [`CoilModel`] from known poses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoilFit {
    /// Residual weights (as [`super::PointsFit`]).
    pub weighting: Weighting,
    /// Iteration limit of Levenberg–Marquardt.
    pub max_iterations: usize,
}

impl Default for CoilFit {
    fn default() -> Self {
        Self {
            weighting: Weighting::Relative,
            max_iterations: 100,
        }
    }
}

/// What a characterization fit found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoilFitResult {
    /// The fitted model (the start's shapes).
    pub model: CoilModel,
    /// Standard error of each gain `G[r][t]`.
    pub gain_std_err: Matrix3<f64>,
    /// Standard errors of the transmitter coils' centres (x, y, z coil), metres.
    pub transmitter_centre_std_err_m: [Vector3<f64>; 3],
    /// Standard errors of the receiver coils' centres, metres.
    pub receiver_centre_std_err_m: [Vector3<f64>; 3],
    /// Standard errors of the transmitter axes, radians, along [`axis_tangents`] of the
    /// fitted axis.
    pub transmitter_axis_std_err_rad: [Vector2<f64>; 3],
    /// Standard errors of the receiver axes, radians, likewise.
    pub receiver_axis_std_err_rad: [Vector2<f64>; 3],
    /// `√(cost / 9N)`, relative or in signal units as the weighting.
    pub residual_rms: f64,
    /// `√(cost / (9N − 39))`.
    pub sigma: f64,
    /// Number of observations.
    pub points: usize,
    /// Number of unknowns (39).
    pub unknowns: usize,
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
}

pub(super) fn coil(model: &CoilModel, k: usize) -> &Coil {
    if k < 3 {
        &model.transmitter()[k]
    } else {
        &model.receiver()[k - 3]
    }
}

/// Coil `c` (index `index` for errors) moved by `d = (Δc, u, v)`.
fn moved(c: &Coil, index: usize, d: &[f64; 5]) -> Option<Coil> {
    let (e1, e2) = axis_tangents(c.axis());
    let axis = c.axis() + e1 * d[3] + e2 * d[4];
    let centre = c.centre_m() + Vector3::new(d[0], d[1], d[2]);
    Coil::new(index, axis, centre, *c.shape()).ok()
}

/// The model after the step `delta`.
fn apply(model: &CoilModel, delta: &VecN) -> Option<CoilModel> {
    let g = model.gains().matrix() + Matrix3::from_fn(|r, t| delta[3 * r + t]);
    let gains = GainMatrix::new(g).ok()?;
    let mut coils = [Coil::ideal(0); 6];
    for (k, c) in coils.iter_mut().enumerate() {
        let d = core::array::from_fn(|p| delta[9 + 5 * k + p]);
        *c = moved(coil(model, k), k % 3, &d)?;
    }
    Some(CoilModel::new(
        gains,
        [coils[0], coils[1], coils[2]],
        [coils[3], coils[4], coils[5]],
    ))
}

pub(super) fn weight(weighting: Weighting, s: &Matrix3<f64>) -> f64 {
    match weighting {
        Weighting::Relative => 1.0 / s.amax(),
        Weighting::Uniform => 1.0,
    }
}

fn pose_of(o: &Observation) -> Pose {
    Pose::new(o.position_m, o.sensor_from_transmitter)
}

pub(super) fn param(i: usize) -> Param {
    if i < 9 {
        return Param::Gain {
            row: i / 3,
            col: i % 3,
        };
    }
    let (k, p) = ((i - 9) / 5, (i - 9) % 5);
    let (receiver, coil) = (k >= 3, k % 3);
    if p < 3 {
        Param::CoilCentre {
            receiver,
            coil,
            axis: p,
        }
    } else {
        Param::CoilAxis {
            receiver,
            coil,
            angle: p - 3,
        }
    }
}

/// Cost, and with `normal` the normal equations `JᵀJ`, `Jᵀe`. `None` where the model
/// is undefined at a pose.
fn evaluate(
    model: &CoilModel,
    obs: &[Observation],
    weighting: Weighting,
    normal: bool,
) -> Option<(f64, MatN, VecN)> {
    // The perturbed coils, [coil][parameter][+, −].
    let mut perturbed = [[[Coil::ideal(0); 2]; 5]; 6];
    if normal {
        for (k, pk) in perturbed.iter_mut().enumerate() {
            for (p, pp) in pk.iter_mut().enumerate() {
                let h = if p < 3 { CENTRE_STEP_M } else { ANGLE_STEP_RAD };
                for (s, c) in pp.iter_mut().enumerate() {
                    let mut d = [0.0; 5];
                    d[p] = if s == 0 { h } else { -h };
                    *c = moved(coil(model, k), k % 3, &d)?;
                }
            }
        }
    }
    let g = model.gains().matrix();
    let mut cost = 0.0;
    let mut h = MatN::zeros();
    let mut grad = VecN::zeros();
    for o in obs {
        let pose = pose_of(o);
        let f = model.coupling(&pose)?;
        let w = weight(weighting, &o.s);
        for r in 0..3 {
            for t in 0..3 {
                let e = w * (o.s[(r, t)] - g[(r, t)] * f[(r, t)]);
                cost += e * e;
                if !normal {
                    continue;
                }
                let mut j = VecN::zeros();
                j[3 * r + t] = -w * f[(r, t)];
                let (tx, rx) = (&model.transmitter()[t], &model.receiver()[r]);
                // The unperturbed model's receiver rule for both differences.
                let clearance = model.receiver_clearance_m(r, &pose);
                for k in [t, 3 + r] {
                    for p in 0..5 {
                        let step = if p < 3 { CENTRE_STEP_M } else { ANGLE_STEP_RAD };
                        let [plus, minus] = &perturbed[k][p];
                        let (fp, fm) = if k < 3 {
                            (
                                plus.coupling_to(rx, &pose, clearance)?,
                                minus.coupling_to(rx, &pose, clearance)?,
                            )
                        } else {
                            (
                                tx.coupling_to(plus, &pose, clearance)?,
                                tx.coupling_to(minus, &pose, clearance)?,
                            )
                        };
                        j[9 + 5 * k + p] = -w * g[(r, t)] * (fp - fm) / (2.0 * step);
                    }
                }
                h.ger(1.0, &j, &j, 1.0);
                grad.axpy(e, &j, 1.0);
            }
        }
    }
    cost.is_finite().then_some((cost, h, grad))
}

impl CoilFit {
    /// Fewest observations accepted: `⌈39/9⌉ = 5` determine the unknowns with 6
    /// residuals to spare; two more points of margin make 7.
    pub fn min_points(&self) -> usize {
        COIL_FIT_UNKNOWNS.div_ceil(9) + 2
    }

    /// Fits the model's gains, centres and axes to the observations (poses in the
    /// transmitter frame), starting from `start`'s geometry (its shapes are kept) with
    /// the gains that fit best for that geometry (linear). Refuses too few points,
    /// non-finite input, poses where the model is undefined, and observations that
    /// leave a parameter undetermined.
    pub fn fit(&self, start: &CoilModel, obs: &[Observation]) -> Result<CoilFitResult, FitError> {
        if obs.len() < self.min_points() {
            return Err(FitError::TooFewPoints {
                points: obs.len(),
                needed: self.min_points(),
                unknowns: N,
                model: "coil characterization (gains, centres, axes)",
            });
        }
        let mut num = Matrix3::zeros();
        let mut den = Matrix3::zeros();
        for (point, o) in obs.iter().enumerate() {
            let finite = |m: &[f64]| m.iter().all(|v| v.is_finite());
            for (ok, what) in [
                (finite(o.s.as_slice()), "the signal matrix"),
                (finite(o.position_m.as_slice()), "the position"),
                (
                    finite(o.sensor_from_transmitter.matrix().as_slice()),
                    "the orientation",
                ),
            ] {
                if !ok {
                    return Err(FitError::NonFinite { point, what });
                }
            }
            if o.s.amax() == 0.0 {
                return Err(FitError::ZeroSignal { point });
            }
            let Some(f) = start.coupling(&pose_of(o)) else {
                return Err(FitError::AtCentre { point });
            };
            let w = weight(self.weighting, &o.s);
            num += o.s.component_mul(&f) * (w * w);
            den += f.component_mul(&f) * (w * w);
        }
        for i in 0..9 {
            if !(den[(i / 3, i % 3)] > 0.0) {
                return Err(FitError::Undetermined {
                    param: param(i),
                    rcond: 0.0,
                });
            }
        }
        let g0 = num.component_div(&den);
        let Ok(g0) = GainMatrix::new(g0) else {
            return Err(FitError::NotConverged {
                cost: f64::NAN,
                iterations: 0,
            });
        };
        let mut model = start.with_gains(g0);
        let not_converged = |cost, iterations| FitError::NotConverged { cost, iterations };
        let Some((mut cost, mut h, mut grad)) = evaluate(&model, obs, self.weighting, true) else {
            return Err(not_converged(f64::NAN, 0));
        };

        // Levenberg–Marquardt with Marquardt's diagonal scaling.
        let mut mu = 1e-9;
        let mut iterations = 0;
        while iterations < self.max_iterations && cost > 0.0 {
            iterations += 1;
            let mut a = h;
            for i in 0..N {
                a[(i, i)] += mu * h[(i, i)].max(1e-300);
            }
            let Some(chol) = Cholesky::new(a) else {
                mu = mu * 10.0 + 1e-12;
                if mu > 1e12 {
                    break;
                }
                continue;
            };
            let step = chol.solve(&(-grad));
            let trial = apply(&model, &step);
            let trial_cost = trial
                .and_then(|m| evaluate(&m, obs, self.weighting, false))
                .map_or(f64::INFINITY, |e| e.0);
            if let (Some(m), true) = (trial, trial_cost <= cost) {
                let gain_step = (0..9)
                    .map(|i| (step[i] / model.gains().matrix()[(i / 3, i % 3)]).abs())
                    .fold(0.0, f64::max);
                let geo_step = step.rows(9, N - 9).amax();
                let small = gain_step <= 1e-14 && geo_step <= 1e-14;
                let flat = cost - trial_cost <= 1e-15 * cost;
                model = m;
                let Some(e) = evaluate(&model, obs, self.weighting, true) else {
                    return Err(not_converged(trial_cost, iterations));
                };
                (cost, h, grad) = e;
                mu = (mu / 10.0).max(1e-15);
                if small || flat {
                    break;
                }
            } else {
                mu *= 10.0;
                if mu > 1e12 {
                    break;
                }
            }
        }

        // Covariance from the diagonally scaled normal equations.
        for i in 0..N {
            if !(h[(i, i)] > 0.0) {
                return Err(FitError::Undetermined {
                    param: param(i),
                    rcond: 0.0,
                });
            }
        }
        let d = VecN::from_fn(|i, _| 1.0 / libm::sqrt(h[(i, i)]));
        let scaled = MatN::from_fn(|i, j| h[(i, j)] * d[i] * d[j]);
        let Some(chol) = Cholesky::new(scaled) else {
            return Err(FitError::Undetermined {
                param: param(0),
                rcond: 0.0,
            });
        };
        let sinv = chol.inverse();
        // diag of the scaled inverse ≥ 1/λ_min: above 1e14 the fit is undetermined.
        let worst = (0..N)
            .max_by(|&i, &j| sinv[(i, i)].total_cmp(&sinv[(j, j)]))
            .unwrap_or(0);
        if !(sinv[(worst, worst)] < 1e14) {
            return Err(FitError::Undetermined {
                param: param(worst),
                rcond: 1.0 / sinv[(worst, worst)].abs(),
            });
        }
        let m = 9 * obs.len();
        let sigma = libm::sqrt(cost / (m - N) as f64);
        let se = |i: usize| sigma * d[i] * libm::sqrt(sinv[(i, i)].max(0.0));
        let centre = |k: usize| Vector3::new(se(9 + 5 * k), se(10 + 5 * k), se(11 + 5 * k));
        let axis = |k: usize| Vector2::new(se(12 + 5 * k), se(13 + 5 * k));
        Ok(CoilFitResult {
            model,
            gain_std_err: Matrix3::from_fn(|r, t| se(3 * r + t)),
            transmitter_centre_std_err_m: [centre(0), centre(1), centre(2)],
            receiver_centre_std_err_m: [centre(3), centre(4), centre(5)],
            transmitter_axis_std_err_rad: [axis(0), axis(1), axis(2)],
            receiver_axis_std_err_rad: [axis(3), axis(4), axis(5)],
            residual_rms: libm::sqrt(cost / m as f64),
            sigma,
            points: obs.len(),
            unknowns: N,
            iterations,
        })
    }
}
