//! Least squares from known poses: the full gain matrix, the rank-one `K Cᵀ` form, and
//! optionally the transmitter offset, by Levenberg–Marquardt on normal equations
//! accumulated over the observations (fixed 12×12, no allocation).

use nalgebra::{Cholesky, Matrix3, Rotation3, SMatrix, SVector, SymmetricEigen, Vector3};

use super::FitError;
use crate::{GainMatrix, Hemisphere, closed_form};

type Vec12 = SVector<f64, 12>;
type Mat12 = SMatrix<f64, 12, 12>;

/// One measurement at a known pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Sensor position, metres: in the transmitter frame, or in the lab frame when the
    /// transmitter offset is fitted (then `p = position_m − Δ`).
    pub position_m: Vector3<f64>,
    /// The paper's `P` (transmitter frame → sensor frame); the attitude is `Pᵀ`.
    pub sensor_from_transmitter: Rotation3<f64>,
    /// The measured signal matrix `S[r][t]`.
    pub s: Matrix3<f64>,
}

/// Which gain matrix is fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum GainModel {
    /// Nine independent gains `G[r][t]` (linear in the gains for known poses).
    #[default]
    Full,
    /// `G = K Cᵀ` (the paper's eq. 1–2): 5 degrees of freedom, `C_x = 1` fixes the
    /// scale between `K` and `C` (only `G` is observable).
    RankOne,
}

impl GainModel {
    /// The model's name in messages and files.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Full => "full 3×3",
            Self::RankOne => "rank-one K·Cᵀ",
        }
    }
}

/// How the residuals of different points are weighted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Weighting {
    /// Each matrix's residuals divided by its largest `|S|` element: optimal for noise
    /// proportional to the signal level (`--matrix-noise P%`). Residuals are relative.
    #[default]
    Relative,
    /// All residuals alike: optimal for a constant noise floor. Residuals in signal units.
    Uniform,
}

/// A fitted parameter, for messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Param {
    /// `G[row][col]` (full model).
    Gain {
        /// Receiver axis.
        row: usize,
        /// Transmitter axis.
        col: usize,
    },
    /// `K_axis` (rank-one model).
    ReceiverFactor {
        /// Axis.
        axis: usize,
    },
    /// `C_axis` (rank-one model).
    TransmitterFactor {
        /// Axis.
        axis: usize,
    },
    /// `Δ_axis`, the transmitter offset.
    Offset {
        /// Axis.
        axis: usize,
    },
    /// A coordinate of a coil's centre (characterization fit).
    CoilCentre {
        /// A receiver coil (else a transmitter coil).
        receiver: bool,
        /// Coil x, y, z.
        coil: usize,
        /// Coordinate.
        axis: usize,
    },
    /// A tangent-plane angle of a coil's axis (characterization fit).
    CoilAxis {
        /// A receiver coil (else a transmitter coil).
        receiver: bool,
        /// Coil x, y, z.
        coil: usize,
        /// Angle 1 or 2 (0-based: along e₁, e₂).
        angle: usize,
    },
    /// A coordinate of a rigid frame of the stage fit ([`super::StageFit`]).
    Frame {
        /// `mover_from_sensor` (else `stage_from_transmitter`).
        mover: bool,
        /// A rotation angle (radians, about the axis) (else a translation, metres).
        rotation: bool,
        /// Axis x, y, z.
        axis: usize,
    },
}

const AXES: [char; 3] = ['x', 'y', 'z'];

impl core::fmt::Display for Param {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            Self::Gain { row, col } => write!(f, "gain G[{row}][{col}]"),
            Self::ReceiverFactor { axis } => write!(f, "receiver factor K_{}", AXES[axis]),
            Self::TransmitterFactor { axis } => write!(f, "transmitter factor C_{}", AXES[axis]),
            Self::Offset { axis } => write!(f, "offset Δ{}", AXES[axis]),
            Self::CoilCentre {
                receiver,
                coil,
                axis,
            } => write!(
                f,
                "{} coil {} centre {}",
                if receiver { "receiver" } else { "transmitter" },
                AXES[coil],
                AXES[axis]
            ),
            Self::CoilAxis {
                receiver,
                coil,
                angle,
            } => write!(
                f,
                "{} coil {} axis angle {}",
                if receiver { "receiver" } else { "transmitter" },
                AXES[coil],
                angle + 1
            ),
            Self::Frame {
                mover,
                rotation,
                axis,
            } => write!(
                f,
                "{} {} {}",
                if mover {
                    "mover_from_sensor"
                } else {
                    "stage_from_transmitter"
                },
                if rotation {
                    "rotation about"
                } else {
                    "translation"
                },
                AXES[axis]
            ),
        }
    }
}

/// Least-squares calibration from known poses.
///
/// Minimizes `Σᵢ Σ_rt wᵢ² (Sᵢ[r][t] − G[r][t] Fᵢ[r][t](pᵢ − Δ))²` with
/// `Fᵢ = Pᵢ·(3ppᵀ/|p|⁵ − I/|p|³)`, over the gains (full or rank-one) and, with
/// `fit_offset`, the offset `Δ`. For known poses and the full model this is linear and
/// separates per element, `G[r][t] = Σ w²SF / Σ w²F²`; otherwise Levenberg–Marquardt
/// from the linear solution (at `Δ = initial_offset_m`) converges in a few steps.
/// Standard errors come from `σ̂²(JᵀJ)⁻¹` with `σ̂² = cost/(9N − unknowns)`.
///
/// # Reference
/// The paper, eq. 1–6 (model `S = −G ∘ (P·M)/R³`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointsFit {
    /// Full or rank-one gains.
    pub model: GainModel,
    /// Fit the transmitter offset `Δ` too (positions are then lab positions).
    pub fit_offset: bool,
    /// Residual weights.
    pub weighting: Weighting,
    /// Starting (or, without `fit_offset`, fixed) offset.
    pub initial_offset_m: Vector3<f64>,
    /// Starting gains (else the linear solution at the initial offset).
    pub initial_gains: Option<Matrix3<f64>>,
    /// Iteration limit of Levenberg–Marquardt.
    pub max_iterations: usize,
}

impl Default for PointsFit {
    fn default() -> Self {
        Self {
            model: GainModel::Full,
            fit_offset: false,
            weighting: Weighting::Relative,
            initial_offset_m: Vector3::zeros(),
            initial_gains: None,
            max_iterations: 200,
        }
    }
}

/// What a fit found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitResult {
    /// `G[r][t]`.
    pub gains: Matrix3<f64>,
    /// Standard error of each gain (`σ̂ √(JᵀJ)⁻¹`, propagated to `G` for rank-one).
    pub gain_std_err: Matrix3<f64>,
    /// Offset `Δ` (the fixed initial one when not fitted), metres.
    pub offset_m: Vector3<f64>,
    /// Standard error of `Δ` (zero when not fitted), metres.
    pub offset_std_err_m: Vector3<f64>,
    /// Rank-one factors `(K, C)` with `C_x = 1`.
    pub factors: Option<(Vector3<f64>, Vector3<f64>)>,
    /// `√(cost / 9N)`: RMS residual, relative to each matrix's largest element for
    /// [`Weighting::Relative`], in signal units for [`Weighting::Uniform`].
    pub residual_rms: f64,
    /// `√(cost / (9N − unknowns))`, the noise estimate behind the standard errors.
    pub sigma: f64,
    /// Largest relative gain standard error per unit (weighted) noise,
    /// `max √(tᵀ(JᵀJ)⁻¹t)/|G|`: how noise propagates into the gains by geometry alone.
    pub noise_sensitivity: f64,
    /// The gain attaining `noise_sensitivity`: `(row, col)`.
    pub weakest_gain: (usize, usize),
    /// Number of observations.
    pub points: usize,
    /// Number of unknowns.
    pub unknowns: usize,
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
}

/// `∂F/∂p_c` for c = x, y, z, with `F = P·D(p)`, `D = 3ppᵀ/r⁵ − I/r³`:
/// `∂D_ab/∂p_c = 3(δ_ac p_b + p_a δ_bc + δ_ab p_c)/r⁵ − 15 p_a p_b p_c/r⁷`.
///
/// # Reference
/// The paper, eq. 4–6 (the dipole field, differentiated).
pub fn coupling_gradient(p_matrix: &Matrix3<f64>, p: &Vector3<f64>) -> [Matrix3<f64>; 3] {
    let r2 = p.norm_squared();
    let r = libm::sqrt(r2);
    let r5 = r2 * r2 * r;
    let r7 = r5 * r2;
    core::array::from_fn(|c| {
        let d = Matrix3::from_fn(|a, b| {
            let da = if a == c { p[b] } else { 0.0 };
            let db = if b == c { p[a] } else { 0.0 };
            let dd = if a == b { p[c] } else { 0.0 };
            3.0 * (da + db + dd) / r5 - 15.0 * p[a] * p[b] * p[c] / r7
        });
        p_matrix * d
    })
}

fn coupling(p_matrix: &Matrix3<f64>, p: &Vector3<f64>) -> Matrix3<f64> {
    let r2 = p.norm_squared();
    let r = libm::sqrt(r2);
    let r3 = r2 * r;
    let d = p * p.transpose() * (3.0 / (r3 * r2)) - Matrix3::identity() / r3;
    p_matrix * d
}

fn weight(weighting: Weighting, s: &Matrix3<f64>) -> f64 {
    match weighting {
        Weighting::Relative => 1.0 / s.amax(),
        Weighting::Uniform => 1.0,
    }
}

/// The weighted residual norm of one observation, `w·‖S − G∘F(p − Δ)‖_F` (relative to
/// the matrix's largest element for [`Weighting::Relative`]): the per-point figure
/// outliers are judged by.
pub fn point_residual(
    gains: &Matrix3<f64>,
    offset_m: &Vector3<f64>,
    obs: &Observation,
    weighting: Weighting,
) -> f64 {
    let p = obs.position_m - offset_m;
    let f = coupling(obs.sensor_from_transmitter.matrix(), &p);
    (obs.s - gains.component_mul(&f)).norm() * weight(weighting, &obs.s)
}

struct Problem<'a> {
    fit: &'a PointsFit,
    obs: &'a [Observation],
    active: [bool; 12],
}

impl Problem<'_> {
    fn gains(&self, theta: &Vec12) -> Matrix3<f64> {
        match self.fit.model {
            GainModel::Full => Matrix3::from_fn(|r, t| theta[3 * r + t]),
            GainModel::RankOne => Matrix3::from_fn(|r, t| theta[r] * theta[3 + t]),
        }
    }

    /// `∂G[r][t]/∂θ`.
    fn gain_tangent(&self, theta: &Vec12, r: usize, t: usize) -> Vec12 {
        let mut v = Vec12::zeros();
        match self.fit.model {
            GainModel::Full => v[3 * r + t] = 1.0,
            GainModel::RankOne => {
                v[r] = theta[3 + t];
                v[3 + t] = theta[r];
            }
        }
        for (i, a) in self.active.iter().enumerate() {
            if !a {
                v[i] = 0.0;
            }
        }
        v
    }

    fn offset(&self, theta: &Vec12) -> Vector3<f64> {
        Vector3::new(theta[9], theta[10], theta[11])
    }

    /// Cost, and with `normal` the normal equations `JᵀJ`, `Jᵀe` (inactive parameters
    /// masked to identity rows).
    fn evaluate(&self, theta: &Vec12, normal: bool) -> (f64, Mat12, Vec12) {
        let g = self.gains(theta);
        let delta = self.offset(theta);
        let mut cost = 0.0;
        let mut h = Mat12::zeros();
        let mut grad = Vec12::zeros();
        for o in self.obs {
            let w = weight(self.fit.weighting, &o.s);
            let p = o.position_m - delta;
            let pm = o.sensor_from_transmitter.matrix();
            let f = coupling(pm, &p);
            let df = if normal && self.fit.fit_offset {
                Some(coupling_gradient(pm, &p))
            } else {
                None
            };
            for r in 0..3 {
                for t in 0..3 {
                    let e = w * (o.s[(r, t)] - g[(r, t)] * f[(r, t)]);
                    cost += e * e;
                    if !normal {
                        continue;
                    }
                    let mut j = self.gain_tangent(theta, r, t) * (-w * f[(r, t)]);
                    if let Some(df) = &df {
                        for c in 0..3 {
                            // e depends on Δ through p = q − Δ.
                            j[9 + c] = w * g[(r, t)] * df[c][(r, t)];
                        }
                    }
                    h.ger(1.0, &j, &j, 1.0);
                    grad.axpy(e, &j, 1.0);
                }
            }
        }
        if normal {
            for i in 0..12 {
                if !self.active[i] {
                    h.row_mut(i).fill(0.0);
                    h.column_mut(i).fill(0.0);
                    h[(i, i)] = 1.0;
                    grad[i] = 0.0;
                }
            }
        }
        (cost, h, grad)
    }

    fn param(&self, i: usize) -> Param {
        match (i, self.fit.model) {
            (9..=11, _) => Param::Offset { axis: i - 9 },
            (_, GainModel::Full) => Param::Gain {
                row: i / 3,
                col: i % 3,
            },
            (0..=2, GainModel::RankOne) => Param::ReceiverFactor { axis: i },
            (_, GainModel::RankOne) => Param::TransmitterFactor { axis: i - 3 },
        }
    }
}

impl PointsFit {
    /// Number of unknowns of this model.
    pub fn unknowns(&self) -> usize {
        let g = match self.model {
            GainModel::Full => 9,
            GainModel::RankOne => 5,
        };
        g + if self.fit_offset { 3 } else { 0 }
    }

    /// Fewest observations for which the fit is determined with a residual to spare
    /// (`9N > unknowns`).
    pub fn min_points(&self) -> usize {
        self.unknowns() / 9 + 1
    }

    /// Fits the observations. Refuses non-finite input, too few points, and
    /// observations that leave a parameter undetermined (singular normal equations).
    ///
    /// With `fit_offset` (and no initial gains), Levenberg–Marquardt runs from the
    /// initial offset and from [`offset_estimate`]'s, and the better fit is kept: from
    /// `Δ = 0` alone it can stall in a local minimum when the offset is comparable to
    /// the distances.
    pub fn fit(&self, obs: &[Observation]) -> Result<FitResult, FitError> {
        let first = self.fit_once(obs);
        let invalid = matches!(
            first,
            Err(FitError::TooFewPoints { .. }
                | FitError::NonFinite { .. }
                | FitError::ZeroSignal { .. }
                | FitError::AtCentre { .. })
        );
        if !self.fit_offset || self.initial_gains.is_some() || invalid {
            return first;
        }
        let Some(d) = offset_estimate(obs) else {
            return first;
        };
        if (d - self.initial_offset_m).norm() <= 1e-12 * d.norm() {
            return first;
        }
        let second = Self {
            initial_offset_m: d,
            ..*self
        }
        .fit_once(obs);
        match (first, second) {
            (Ok(a), Ok(b)) => Ok(if b.residual_rms < a.residual_rms {
                b
            } else {
                a
            }),
            (Ok(a), Err(_)) => Ok(a),
            (Err(_), Ok(b)) => Ok(b),
            (Err(e), Err(_)) => Err(e),
        }
    }

    fn fit_once(&self, obs: &[Observation]) -> Result<FitResult, FitError> {
        let unknowns = self.unknowns();
        if obs.len() < self.min_points() {
            return Err(FitError::TooFewPoints {
                points: obs.len(),
                needed: self.min_points(),
                unknowns,
                model: self.model.name(),
            });
        }
        for (point, o) in obs.iter().enumerate() {
            if !o.s.iter().all(|v| v.is_finite()) {
                return Err(FitError::NonFinite {
                    point,
                    what: "the signal matrix",
                });
            }
            if !o.position_m.iter().all(|v| v.is_finite()) {
                return Err(FitError::NonFinite {
                    point,
                    what: "the position",
                });
            }
            if !o
                .sensor_from_transmitter
                .matrix()
                .iter()
                .all(|v| v.is_finite())
            {
                return Err(FitError::NonFinite {
                    point,
                    what: "the orientation",
                });
            }
            if o.s.amax() == 0.0 {
                return Err(FitError::ZeroSignal { point });
            }
            if (o.position_m - self.initial_offset_m).norm() == 0.0 {
                return Err(FitError::AtCentre { point });
            }
        }
        if !self.initial_offset_m.iter().all(|v| v.is_finite()) {
            return Err(FitError::NonFinite {
                point: 0,
                what: "the initial offset",
            });
        }

        let mut active = [false; 12];
        match self.model {
            GainModel::Full => active[..9].fill(true),
            GainModel::RankOne => {
                active[..3].fill(true);
                active[4] = true;
                active[5] = true;
            }
        }
        if self.fit_offset {
            active[9..].fill(true);
        }
        let problem = Problem {
            fit: self,
            obs,
            active,
        };
        let mut theta = self.initial_theta(obs);
        if !theta.iter().all(|v| v.is_finite()) {
            return Err(FitError::NotConverged {
                cost: f64::NAN,
                iterations: 0,
            });
        }

        // Levenberg–Marquardt with Marquardt's diagonal scaling.
        let (mut cost, mut h, mut grad) = problem.evaluate(&theta, true);
        let mut mu = 1e-9;
        let mut iterations = 0;
        while iterations < self.max_iterations && cost > 0.0 {
            iterations += 1;
            let mut a = h;
            for i in 0..12 {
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
            let trial = theta + step;
            let (trial_cost, _, _) = problem.evaluate(&trial, false);
            if trial_cost.is_finite() && trial_cost <= cost {
                let small = step.norm() <= 1e-14 * (theta.norm() + 1e-300);
                let flat = cost - trial_cost <= 1e-15 * cost;
                theta = trial;
                (cost, h, grad) = problem.evaluate(&theta, true);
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
        if !cost.is_finite() || !theta.iter().all(|v| v.is_finite()) {
            return Err(FitError::NotConverged { cost, iterations });
        }

        // Conditioning of the diagonally scaled normal equations.
        let mut scaled = h;
        for i in 0..12 {
            if active[i] && h[(i, i)] <= 0.0 {
                return Err(FitError::Undetermined {
                    param: problem.param(i),
                    rcond: 0.0,
                });
            }
        }
        let d = Vec12::from_fn(|i, _| 1.0 / libm::sqrt(h[(i, i)]));
        for i in 0..12 {
            for j in 0..12 {
                scaled[(i, j)] *= d[i] * d[j];
            }
        }
        let eig = SymmetricEigen::new(scaled);
        let (mut imin, mut imax) = (0, 0);
        for i in 0..12 {
            if eig.eigenvalues[i] < eig.eigenvalues[imin] {
                imin = i;
            }
            if eig.eigenvalues[i] > eig.eigenvalues[imax] {
                imax = i;
            }
        }
        let rcond = eig.eigenvalues[imin] / eig.eigenvalues[imax];
        if !(rcond > 1e-14) {
            let v = eig.eigenvectors.column(imin);
            let worst = (0..12)
                .filter(|&i| active[i])
                .max_by(|&i, &j| v[i].abs().total_cmp(&v[j].abs()))
                .unwrap_or(0);
            return Err(FitError::Undetermined {
                param: problem.param(worst),
                rcond: rcond.max(0.0),
            });
        }
        let Some(chol) = Cholesky::new(h) else {
            return Err(FitError::Undetermined {
                param: problem.param(0),
                rcond: 0.0,
            });
        };
        let hinv = chol.inverse();

        let m = 9 * obs.len();
        let sigma = libm::sqrt(cost / (m - unknowns) as f64);
        let g = problem.gains(&theta);
        let mut gain_std_err = Matrix3::zeros();
        let mut noise_sensitivity = 0.0;
        let mut weakest_gain = (0, 0);
        for r in 0..3 {
            for t in 0..3 {
                let tv = problem.gain_tangent(&theta, r, t);
                let var_unit = (tv.transpose() * hinv * tv)[(0, 0)].max(0.0);
                gain_std_err[(r, t)] = sigma * libm::sqrt(var_unit);
                let rel = libm::sqrt(var_unit) / g[(r, t)].abs();
                if !(rel <= noise_sensitivity) {
                    noise_sensitivity = rel;
                    weakest_gain = (r, t);
                }
            }
        }
        let offset_std_err_m = if self.fit_offset {
            Vector3::from_fn(|c, _| sigma * libm::sqrt(hinv[(9 + c, 9 + c)].max(0.0)))
        } else {
            Vector3::zeros()
        };
        let factors = match self.model {
            GainModel::Full => None,
            GainModel::RankOne => Some((
                Vector3::new(theta[0], theta[1], theta[2]),
                Vector3::new(theta[3], theta[4], theta[5]),
            )),
        };
        Ok(FitResult {
            gains: g,
            gain_std_err,
            offset_m: problem.offset(&theta),
            offset_std_err_m,
            factors,
            residual_rms: libm::sqrt(cost / m as f64),
            sigma,
            noise_sensitivity,
            weakest_gain,
            points: obs.len(),
            unknowns,
            iterations,
        })
    }

    /// The linear solution at the initial offset (or the given gains), in θ form.
    fn initial_theta(&self, obs: &[Observation]) -> Vec12 {
        let delta = self.initial_offset_m;
        let g = match self.initial_gains {
            Some(g) => g,
            None => {
                let mut num = Matrix3::zeros();
                let mut den = Matrix3::zeros();
                for o in obs {
                    let w = weight(self.weighting, &o.s);
                    let f = coupling(o.sensor_from_transmitter.matrix(), &(o.position_m - delta));
                    num += o.s.component_mul(&f) * (w * w);
                    den += f.component_mul(&f) * (w * w);
                }
                Matrix3::from_fn(|r, t| {
                    if den[(r, t)] > 0.0 {
                        num[(r, t)] / den[(r, t)]
                    } else {
                        0.0
                    }
                })
            }
        };
        let mut theta = Vec12::zeros();
        theta[9] = delta.x;
        theta[10] = delta.y;
        theta[11] = delta.z;
        match self.model {
            GainModel::Full => {
                for r in 0..3 {
                    for t in 0..3 {
                        theta[3 * r + t] = g[(r, t)];
                    }
                }
            }
            GainModel::RankOne => {
                // Best rank-one approximation by alternating least squares, C_x = 1.
                let mut k = Vector3::new(g[(0, 0)], g[(1, 0)], g[(2, 0)]);
                let mut c = Vector3::new(1.0, 1.0, 1.0);
                for _ in 0..30 {
                    for t in 0..3 {
                        let den = k.norm_squared();
                        if den > 0.0 {
                            c[t] = (0..3).map(|r| k[r] * g[(r, t)]).sum::<f64>() / den;
                        }
                    }
                    for r in 0..3 {
                        let den = c.norm_squared();
                        if den > 0.0 {
                            k[r] = (0..3).map(|t| c[t] * g[(r, t)]).sum::<f64>() / den;
                        }
                    }
                }
                if c[0] != 0.0 {
                    k *= c[0];
                    c /= c[0];
                }
                for i in 0..3 {
                    theta[i] = k[i];
                    theta[3 + i] = c[i];
                }
            }
        }
        theta
    }
}

/// A rough transmitter offset from lab positions `q_i`, without gains: each matrix is
/// solved with unit isotropic gains (closed form), which gives the direction of
/// `p_i = q_i − Δ` up to the hemisphere sign and its length up to a common scale `λ`
/// (`R ∝ G^{1/3}`); then `q_i ≈ λ σ_i p̂_i + Δ` is solved by least squares for `λ` and
/// `Δ`, alternating with the signs `σ_i = sign(p̂_i·(q_i − Δ))`. Points the closed form
/// cannot solve (e.g. strongly anisotropic gains) are skipped; `None` with fewer than
/// two usable points or a non-positive scale.
pub fn offset_estimate(obs: &[Observation]) -> Option<Vector3<f64>> {
    let unit = GainMatrix::isotropic(1.0).ok()?;
    let solve = |o: &Observation| closed_form(&o.s, &unit, &Hemisphere::PLUS_X).ok();
    let mut delta = Vector3::zeros();
    for _ in 0..8 {
        // Means and cross sums over the usable points with the current signs.
        let (mut n, mut qm, mut vm) = (0.0, Vector3::zeros(), Vector3::zeros());
        for o in obs {
            if let Some(p) = solve(o) {
                let v = p.position_m * sign(p.position_m.dot(&(o.position_m - delta)));
                n += 1.0;
                qm += o.position_m;
                vm += v;
            }
        }
        if n < 2.0 {
            return None;
        }
        qm /= n;
        vm /= n;
        let (mut num, mut den) = (0.0, 0.0);
        for o in obs {
            if let Some(p) = solve(o) {
                let v = p.position_m * sign(p.position_m.dot(&(o.position_m - delta)));
                num += (v - vm).dot(&(o.position_m - qm));
                den += (v - vm).norm_squared();
            }
        }
        let lambda = num / den;
        if !(lambda > 0.0 && lambda.is_finite()) {
            return None;
        }
        let next = qm - vm * lambda;
        let done = (next - delta).norm() <= 1e-12 * (1.0 + next.norm());
        delta = next;
        if done {
            break;
        }
    }
    delta.iter().all(|v| v.is_finite()).then_some(delta)
}

fn sign(x: f64) -> f64 {
    if x < 0.0 { -1.0 } else { 1.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The analytic residual Jacobian (through `Jᵀe`, the cost gradient `2Jᵀe`) against
    /// central finite differences of the cost, for every model with the offset.
    #[test]
    fn jacobian_matches_finite_differences() {
        let obs: [Observation; 4] = core::array::from_fn(|i| {
            let x = i as f64;
            Observation {
                position_m: Vector3::new(0.2 + 0.05 * x, -0.1 + 0.07 * x, 0.15 - 0.04 * x),
                sensor_from_transmitter: Rotation3::from_euler_angles(0.3 * x, -0.2, 0.5 - x),
                s: Matrix3::from_fn(|r, t| 1e3 * (1.0 + (r * 3 + t) as f64 + x).sin()),
            }
        });
        for model in [GainModel::Full, GainModel::RankOne] {
            let fit = PointsFit {
                model,
                fit_offset: true,
                ..PointsFit::default()
            };
            let mut active = [true; 12];
            if model == GainModel::RankOne {
                active[3] = false;
                active[6..9].fill(false);
            }
            let problem = Problem {
                fit: &fit,
                obs: &obs,
                active,
            };
            let mut theta = Vec12::from_fn(|i, _| 300.0 + 10.0 * i as f64);
            if model == GainModel::RankOne {
                theta[3] = 1.0;
                theta[4] = 1.2;
                theta[5] = 0.9;
            }
            theta[9] = 0.01;
            theta[10] = -0.02;
            theta[11] = 0.03;
            let (_, h, grad) = problem.evaluate(&theta, true);
            for i in (0..12).filter(|&i| active[i]) {
                let step = 1e-6 * theta[i].abs().max(1e-3);
                let mut tp = theta;
                let mut tm = theta;
                tp[i] += step;
                tm[i] -= step;
                let fd = (problem.evaluate(&tp, false).0 - problem.evaluate(&tm, false).0)
                    / (2.0 * step);
                let an = 2.0 * grad[i];
                assert!(
                    (fd - an).abs() <= 1e-5 * an.abs().max(1e-3 * libm::sqrt(h[(i, i)])),
                    "{model:?} θ[{i}]: finite differences {fd}, analytic {an}"
                );
            }
        }
    }
}
