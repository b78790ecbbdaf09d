//! Calibration from a motion stage or robot: the coils ([`super::CoilFit`]'s 39
//! parameters) and the two unknown rigid frames, fitted jointly from the mover's known
//! poses in the stage frame.
//!
//! A stage reports `stage_from_mover`; the tracker measures
//! `transmitter_from_sensor = stage_from_transmitterᐨ¹ · stage_from_mover · mover_from_sensor`.
//! Both `stage_from_transmitter` (where the transmitter stands) and `mover_from_sensor`
//! (where the sensor is mounted on the mover) are unknown rigid transforms, 6 parameters
//! each, fitted with the gains, centres and axes of the coils (a [`CoilModel`]; shapes
//! stay those of the start).
//!
//! **Gauge.** A rigid motion `g` of the three transmitter coils together with
//! `stage_from_transmitter ← stage_from_transmitter · gᐨ¹` leaves every signal unchanged
//! (6 confounded parameters), and so does a rigid motion of the receiver coils against
//! `mover_from_sensor` (6 more). The gauge is fixed by defining each frame by its coils:
//! the **transmitter frame** has its origin at the transmitter x coil's centre, its x axis
//! along that coil's axis, and its y axis in the plane of the x and y coils' axes (the y
//! coil's axis has no z component); the **sensor frame** likewise by the receiver coils.
//! So the x coils' centres (3 + 3) and axes (2 + 2) and the out-of-plane angle of the y
//! coils' axes (1 + 1) are fixed: 51 − 12 = 39 unknowns. For concentric orthogonal coils
//! this is the usual frame; for separate coils (a rotated-dipole source) the frame sits
//! on the x coil. A start in another gauge is first moved into this one
//! ([`StageFrames::regauge`]), which changes neither signal nor fit.
//!
//! **Parameters** (51, 12 of them fixed by the gauge): the 39 of [`super::CoilFit`]
//! (gains, then per coil `c_x, c_y, c_z, u, v`), the y coils' tangents being
//! `e₁ = normalize(e_z × a)` (in the x–y plane) and `e₂ = a × e₁` (out of it, fixed);
//! then `stage_from_transmitter`'s rotation `δφ` (`R ← exp([δφ]×)·R`, stage frame) and
//! translation `δs`, `mover_from_sensor`'s rotation `δω` (mover frame) and translation `δt`.
//!
//! **Jacobian.** Gains analytic, coil parameters by central differences as in
//! [`super::CoilFit`], frames by the chain rule through the pose Jacobian
//! `∂Ŝ/∂(p, ε)` ([`FieldModel::signals_and_jacobian`]): with `q` the sensor origin in the
//! stage frame, `d = q − t_st`, `R_A = R_stᵀ R_sm`,
//! `∂p/∂δφ = R_stᵀ[d]×`, `∂ε/∂δφ = −R_stᵀ`, `∂p/∂δs = −R_stᵀ`, `∂ε/∂δω = R_A`,
//! `∂p/∂δt = R_A`. Levenberg–Marquardt with Marquardt's diagonal scaling; standard
//! errors `σ̂²(JᵀJ)⁻¹` over the 39 free parameters, `σ̂² = cost/(9N − 39)`.
//!
//! # Reference
//! Hartley & Zisserman (2004) §A6 (gauge freedom and its fixing); Nocedal & Wright,
//! *Numerical Optimization*, 2nd ed., §10.3 (Levenberg–Marquardt); the ILEMT
//! calibration (MacLachlan et al.), which fits both fixtures with the source and sensor
//! dipoles.

use nalgebra::{
    Cholesky, Isometry3, Matrix3, Rotation3, SMatrix, SVector, SymmetricEigen, Translation3,
    UnitQuaternion, Vector3,
};

use super::coil_fit::{coil, param as coil_param, weight};
use super::{COIL_FIT_UNKNOWNS, FitError, Param, Weighting, axis_tangents};
use crate::{Coil, CoilModel, CoilShape, FieldModel, GainMatrix, Pose};

/// All parameters of the stage fit, including the 12 fixed by the gauge.
pub const STAGE_FIT_PARAMS: usize = COIL_FIT_UNKNOWNS + 12;
/// Free parameters of the stage fit (51 − 12 gauge).
pub const STAGE_FIT_UNKNOWNS: usize = STAGE_FIT_PARAMS - 12;
const N: usize = STAGE_FIT_PARAMS;
type VecN = SVector<f64, N>;
type MatN = SMatrix<f64, N, N>;
const FRAMES: usize = COIL_FIT_UNKNOWNS;

/// A scaled variance inflation (diagonal of the inverse of the diagonally scaled normal
/// equations) above which a parameter counts as undetermined: its standard error is
/// 10⁴ times what the data would give it alone.
pub const UNDETERMINED_INFLATION: f64 = 1e8;

/// One record of a stage: the mover's known pose and the measured signals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageObservation {
    /// `x_stage = stage_from_mover · x_mover`.
    pub stage_from_mover: Isometry3<f64>,
    /// Signal matrix `S[r][t]`.
    pub s: Matrix3<f64>,
}

/// The two rigid frames of a stage calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageFrames {
    /// The transmitter frame in the stage frame.
    pub stage_from_transmitter: Isometry3<f64>,
    /// The sensor frame in the mover frame.
    pub mover_from_sensor: Isometry3<f64>,
}

/// The coil frame of a trio in the gauge of the module docs: `old_from_new`, or `None`
/// if the x and y axes are parallel.
fn coil_frame(coils: &[Coil; 3]) -> Option<Isometry3<f64>> {
    let x = *coils[0].axis();
    let y = coils[1].axis() - x * x.dot(coils[1].axis());
    let yn = y.norm();
    if !(yn > 1e-6) {
        return None;
    }
    let y = y / yn;
    let z = x.cross(&y);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Some(Isometry3::from_parts(
        Translation3::from(*coils[0].centre_m()),
        UnitQuaternion::from_rotation_matrix(&r),
    ))
}

/// `coil` expressed in the frame `new`, where `old_from_new` maps new to old.
fn transformed(c: &Coil, index: usize, old_from_new: &Isometry3<f64>) -> Option<Coil> {
    let inv = old_from_new.inverse();
    let shape = match *c.shape() {
        CoilShape::Rectangle {
            width_m,
            height_m,
            width_axis,
        } => CoilShape::Rectangle {
            width_m,
            height_m,
            width_axis: inv.rotation * width_axis,
        },
        other => other,
    };
    Coil::new(
        index,
        inv.rotation * c.axis(),
        inv.transform_point(&(*c.centre_m()).into()).coords,
        shape,
    )
    .ok()
}

/// The trio moved into the gauge frame, with the gauge-fixed numbers set exactly.
fn gauged(coils: &[Coil; 3], old_from_new: &Isometry3<f64>) -> Option<[Coil; 3]> {
    let mut out = [Coil::ideal(0); 3];
    for (i, c) in coils.iter().enumerate() {
        out[i] = transformed(c, i, old_from_new)?;
    }
    out[0] = Coil::new(0, Vector3::x(), Vector3::zeros(), *out[0].shape()).ok()?;
    let mut a = *out[1].axis();
    a.z = 0.0;
    out[1] = Coil::new(1, a, *out[1].centre_m(), *out[1].shape()).ok()?;
    Some(out)
}

impl StageFrames {
    /// Both frames the identity.
    pub fn identity() -> Self {
        Self {
            stage_from_transmitter: Isometry3::identity(),
            mover_from_sensor: Isometry3::identity(),
        }
    }

    /// `transmitter_from_sensor = stage_from_transmitterᐨ¹ · stage_from_mover · mover_from_sensor`.
    pub fn transmitter_from_sensor(&self, stage_from_mover: &Isometry3<f64>) -> Isometry3<f64> {
        self.stage_from_transmitter.inverse() * stage_from_mover * self.mover_from_sensor
    }

    /// The tracker's pose (sensor in the transmitter frame) of a mover pose.
    pub fn pose(&self, stage_from_mover: &Isometry3<f64>) -> Pose {
        let t = self.transmitter_from_sensor(stage_from_mover);
        Pose::new(
            t.translation.vector,
            t.rotation.to_rotation_matrix().transpose(),
        )
    }

    /// The mover pose in the stage frame of a tracker pose (the inverse of
    /// [`StageFrames::pose`]): `stage_from_transmitter · transmitter_from_sensor ·
    /// mover_from_sensorᐨ¹`.
    pub fn stage_from_mover(&self, pose: &Pose) -> Isometry3<f64> {
        let transmitter_from_sensor = Isometry3::from_parts(
            Translation3::from(pose.position_m),
            UnitQuaternion::from_rotation_matrix(&pose.transmitter_from_sensor()),
        );
        self.stage_from_transmitter * transmitter_from_sensor * self.mover_from_sensor.inverse()
    }

    /// The mover's pose in the stage frame of a tracker pose, as a [`Pose`] whose
    /// `position_m` and attitude (`transmitter_from_sensor`, i.e. `Pᵀ`) are those of
    /// `stage_from_mover` (for the pose writers: `--output-frame stage`).
    pub fn stage_pose(&self, pose: &Pose) -> Pose {
        let m = self.stage_from_mover(pose);
        Pose::new(
            m.translation.vector,
            m.rotation.to_rotation_matrix().transpose(),
        )
    }

    /// The same model and frames in the gauge of the module docs (frames defined by the
    /// coils); the signals at every mover pose are unchanged. `None` if a trio's x and y
    /// axes are parallel.
    pub fn regauge(&self, model: &CoilModel) -> Option<(CoilModel, StageFrames)> {
        let gt = coil_frame(model.transmitter())?;
        let gr = coil_frame(model.receiver())?;
        let tx = gauged(model.transmitter(), &gt)?;
        let rx = gauged(model.receiver(), &gr)?;
        Some((
            CoilModel::new(*model.gains(), tx, rx),
            StageFrames {
                stage_from_transmitter: self.stage_from_transmitter * gt,
                mover_from_sensor: self.mover_from_sensor * gr,
            },
        ))
    }
}

/// Least-squares calibration from stage records.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageFit {
    /// Residual weights (as [`super::CoilFit`]; relative by default).
    pub weighting: Weighting,
    /// Iteration limit of Levenberg–Marquardt.
    pub max_iterations: usize,
}

impl Default for StageFit {
    fn default() -> Self {
        Self {
            weighting: Weighting::Relative,
            max_iterations: 200,
        }
    }
}

/// What a stage fit found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageFitResult {
    /// The fitted coils (in the gauge of the module docs).
    pub model: CoilModel,
    /// The fitted frames.
    pub frames: StageFrames,
    /// Standard error of every parameter in the order of the module docs (0 for the 12
    /// fixed by the gauge): gains, coil centres (m) and axis angles (rad), frame
    /// rotations (rad) and translations (m).
    pub std_err: SVector<f64, N>,
    /// `√(cost / 9N)`, relative or in signal units as the weighting.
    pub residual_rms: f64,
    /// `√(cost / (9N − 39))`.
    pub sigma: f64,
    /// Number of observations.
    pub points: usize,
    /// Levenberg–Marquardt iterations.
    pub iterations: usize,
    /// Reciprocal condition number of the diagonally scaled normal equations of the
    /// free parameters.
    pub rcond: f64,
    /// The worst-determined free parameter and its scaled variance inflation (above
    /// [`UNDETERMINED_INFLATION`] the data do not determine it).
    pub worst: (Param, f64),
}

impl StageFitResult {
    /// Whether [`StageFitResult::worst`] is above [`UNDETERMINED_INFLATION`].
    pub fn undetermined(&self) -> Option<Param> {
        (!(self.worst.1 <= UNDETERMINED_INFLATION)).then_some(self.worst.0)
    }
}

/// The name of parameter `i` (order of the module docs).
pub fn stage_param(i: usize) -> Param {
    if i < FRAMES {
        return coil_param(i);
    }
    let j = i - FRAMES;
    Param::Frame {
        mover: j >= 6,
        rotation: j % 6 < 3,
        axis: j % 3,
    }
}

/// Whether parameter `i` is fixed by the gauge.
pub fn gauge_fixed(i: usize) -> bool {
    // Coil k's block starts at 9 + 5k: transmitter x (k = 0), receiver x (k = 3) entirely;
    // the out-of-plane angle (e₂) of the y coils (k = 1, 4).
    (9..14).contains(&i) || (24..29).contains(&i) || i == 18 || i == 33
}

/// The tangent basis of coil `k`'s axis (module docs).
fn tangents(k: usize, a: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    if k % 3 == 1 {
        let e1 = Vector3::z().cross(a);
        let n = e1.norm();
        if n > 1e-9 {
            let e1 = e1 / n;
            return (e1, a.cross(&e1));
        }
    }
    axis_tangents(a)
}

fn moved(c: &Coil, k: usize, d: &[f64; 5]) -> Option<Coil> {
    let (e1, e2) = tangents(k, c.axis());
    let mut axis = c.axis() + e1 * d[3] + e2 * d[4];
    if k % 3 == 1 && c.axis().z == 0.0 && d[4] == 0.0 {
        axis.z = 0.0;
    }
    let centre = c.centre_m() + Vector3::new(d[0], d[1], d[2]);
    Coil::new(k % 3, axis, centre, *c.shape()).ok()
}

fn frame_step(f: &Isometry3<f64>, rot: Vector3<f64>, tr: Vector3<f64>) -> Isometry3<f64> {
    let mut r = UnitQuaternion::from_scaled_axis(rot) * f.rotation;
    r.renormalize();
    Isometry3::from_parts(Translation3::from(f.translation.vector + tr), r)
}

/// The model and frames after the step `delta`.
fn apply(
    model: &CoilModel,
    frames: &StageFrames,
    delta: &VecN,
) -> Option<(CoilModel, StageFrames)> {
    let g = model.gains().matrix() + Matrix3::from_fn(|r, t| delta[3 * r + t]);
    let gains = GainMatrix::new(g).ok()?;
    let mut coils = [Coil::ideal(0); 6];
    for (k, c) in coils.iter_mut().enumerate() {
        let d = core::array::from_fn(|p| delta[9 + 5 * k + p]);
        *c = moved(coil(model, k), k, &d)?;
    }
    let v = |i: usize| Vector3::new(delta[i], delta[i + 1], delta[i + 2]);
    let frames = StageFrames {
        stage_from_transmitter: frame_step(
            &frames.stage_from_transmitter,
            v(FRAMES),
            v(FRAMES + 3),
        ),
        mover_from_sensor: frame_step(&frames.mover_from_sensor, v(FRAMES + 6), v(FRAMES + 9)),
    };
    let model = CoilModel::new(
        gains,
        [coils[0], coils[1], coils[2]],
        [coils[3], coils[4], coils[5]],
    );
    Some((model, frames))
}

/// `[v]×`.
fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// `∂(p, ε)/∂(δφ, δs, δω, δt)` at a mover pose (module docs).
fn pose_from_frames(
    frames: &StageFrames,
    stage_from_mover: &Isometry3<f64>,
) -> SMatrix<f64, 6, 12> {
    let r_st_t = frames
        .stage_from_transmitter
        .rotation
        .to_rotation_matrix()
        .into_inner()
        .transpose();
    let r_sm = stage_from_mover.rotation.to_rotation_matrix().into_inner();
    let q = stage_from_mover.transform_point(&frames.mover_from_sensor.translation.vector.into());
    let d = q.coords - frames.stage_from_transmitter.translation.vector;
    let r_a = r_st_t * r_sm;
    let mut m = SMatrix::<f64, 6, 12>::zeros();
    m.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(r_st_t * skew(&d)));
    m.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-r_st_t));
    m.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-r_st_t));
    m.fixed_view_mut::<3, 3>(3, 6).copy_from(&r_a);
    m.fixed_view_mut::<3, 3>(0, 9).copy_from(&r_a);
    m
}

/// The weighted RMS residual of one record over its nine signals,
/// `√(Σ_rt w²(S − Ŝ)²/9)` (relative to its largest signal with the default weighting);
/// `None` where the model is undefined.
pub fn stage_residual(
    model: &CoilModel,
    frames: &StageFrames,
    o: &StageObservation,
    weighting: Weighting,
) -> Option<f64> {
    let s_hat = model.signals(&frames.pose(&o.stage_from_mover))?;
    let w = weight(weighting, &o.s);
    Some(w * libm::sqrt((o.s - s_hat).norm_squared() / 9.0))
}

/// Cost, and with `normal` the normal equations (gauge rows fixed). `None` where the
/// model is undefined at a pose.
fn evaluate(
    model: &CoilModel,
    frames: &StageFrames,
    obs: &[StageObservation],
    weighting: Weighting,
    normal: bool,
) -> Option<(f64, MatN, VecN)> {
    let mut perturbed = [[[Coil::ideal(0); 2]; 5]; 6];
    if normal {
        for (k, pk) in perturbed.iter_mut().enumerate() {
            for (p, pp) in pk.iter_mut().enumerate() {
                let h = if p < 3 {
                    super::CENTRE_STEP_M
                } else {
                    super::ANGLE_STEP_RAD
                };
                for (s, c) in pp.iter_mut().enumerate() {
                    let mut d = [0.0; 5];
                    d[p] = if s == 0 { h } else { -h };
                    *c = moved(coil(model, k), k, &d)?;
                }
            }
        }
    }
    let g = model.gains().matrix();
    let mut cost = 0.0;
    let mut h = MatN::zeros();
    let mut grad = VecN::zeros();
    for o in obs {
        let pose = frames.pose(&o.stage_from_mover);
        let w = weight(weighting, &o.s);
        if !normal {
            let s_hat = model.signals(&pose)?;
            cost += (w * w) * (o.s - s_hat).norm_squared();
            continue;
        }
        let f = model.coupling(&pose)?;
        let (_, jp) = FieldModel::signals_and_jacobian(model, &pose)?;
        let jf = jp * pose_from_frames(frames, &o.stage_from_mover);
        for r in 0..3 {
            for t in 0..3 {
                let e = w * (o.s[(r, t)] - g[(r, t)] * f[(r, t)]);
                cost += e * e;
                let mut j = VecN::zeros();
                j[3 * r + t] = -w * f[(r, t)];
                let (tx, rx) = (&model.transmitter()[t], &model.receiver()[r]);
                // The unperturbed model's receiver rule for both differences.
                let clearance = model.receiver_clearance_m(r, &pose);
                for k in [t, 3 + r] {
                    #[allow(clippy::needless_range_loop)] // p also picks the step
                    for p in 0..5 {
                        let i = 9 + 5 * k + p;
                        if gauge_fixed(i) {
                            continue;
                        }
                        let step = if p < 3 {
                            super::CENTRE_STEP_M
                        } else {
                            super::ANGLE_STEP_RAD
                        };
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
                        j[i] = -w * g[(r, t)] * (fp - fm) / (2.0 * step);
                    }
                }
                for c in 0..12 {
                    j[FRAMES + c] = -w * jf[(3 * t + r, c)];
                }
                h.ger(1.0, &j, &j, 1.0);
                grad.axpy(e, &j, 1.0);
            }
        }
    }
    if normal {
        for i in (0..N).filter(|&i| gauge_fixed(i)) {
            h.row_mut(i).fill(0.0);
            h.column_mut(i).fill(0.0);
            h[(i, i)] = 1.0;
            grad[i] = 0.0;
        }
    }
    cost.is_finite().then_some((cost, h, grad))
}

fn check_input(obs: &[StageObservation]) -> Result<(), FitError> {
    for (point, o) in obs.iter().enumerate() {
        let finite = |m: &[f64]| m.iter().all(|v| v.is_finite());
        let iso = &o.stage_from_mover;
        for (ok, what) in [
            (finite(o.s.as_slice()), "the signal matrix"),
            (
                finite(iso.translation.vector.as_slice()),
                "the stage position",
            ),
            (finite(iso.rotation.coords.as_slice()), "the stage rotation"),
        ] {
            if !ok {
                return Err(FitError::NonFinite { point, what });
            }
        }
        if o.s.amax() == 0.0 {
            return Err(FitError::ZeroSignal { point });
        }
    }
    Ok(())
}

impl StageFit {
    /// Fewest records accepted: 39 unknowns over 9 signals each, with two to spare.
    pub fn min_points(&self) -> usize {
        STAGE_FIT_UNKNOWNS.div_ceil(9) + 2
    }

    /// The gains that fit best for the geometry of `model` and `frames` (linear, per
    /// element: `G[r][t] = Σ w²S·F / Σ w²F²`), or `None` if some pair carries no signal.
    pub fn linear_gains(
        &self,
        model: &CoilModel,
        frames: &StageFrames,
        obs: &[StageObservation],
    ) -> Option<GainMatrix> {
        let mut num = Matrix3::zeros();
        let mut den = Matrix3::zeros();
        for o in obs {
            let f = model.coupling(&frames.pose(&o.stage_from_mover))?;
            let w = weight(self.weighting, &o.s);
            num += o.s.component_mul(&f) * (w * w);
            den += f.component_mul(&f) * (w * w);
        }
        GainMatrix::new(num.component_div(&den)).ok()
    }

    /// `√(cost/9N)` of `model` (with its gains refitted linearly) and `frames`: the score
    /// of a start. `None` where the model is undefined.
    pub fn start_score(
        &self,
        model: &CoilModel,
        frames: &StageFrames,
        obs: &[StageObservation],
    ) -> Option<f64> {
        let m = model.with_gains(self.linear_gains(model, frames, obs)?);
        let (cost, _, _) = evaluate(&m, frames, obs, self.weighting, false)?;
        Some(libm::sqrt(cost / (9 * obs.len()) as f64))
    }

    /// Fits the coils (from `start`'s geometry and shapes, gains refitted linearly) and
    /// both frames (from `frames`) to the records, in the gauge of the module docs.
    /// Refuses too few records, non-finite input, a start where the model is undefined, a
    /// start whose x and y axes are parallel, and normal equations that are singular;
    /// a nearly undetermined parameter is reported in [`StageFitResult::worst`].
    pub fn fit(
        &self,
        start: &CoilModel,
        frames: &StageFrames,
        obs: &[StageObservation],
    ) -> Result<StageFitResult, FitError> {
        if obs.len() < self.min_points() {
            return Err(FitError::TooFewPoints {
                points: obs.len(),
                needed: self.min_points(),
                unknowns: STAGE_FIT_UNKNOWNS,
                model: "stage calibration (frames, gains, centres, axes)",
            });
        }
        check_input(obs)?;
        let not_converged = |cost, iterations| FitError::NotConverged { cost, iterations };
        let Some((start, mut frames)) = frames.regauge(start) else {
            return Err(FitError::Undetermined {
                param: Param::CoilAxis {
                    receiver: false,
                    coil: 1,
                    angle: 0,
                },
                rcond: 0.0,
            });
        };
        for (point, o) in obs.iter().enumerate() {
            if start.coupling(&frames.pose(&o.stage_from_mover)).is_none() {
                return Err(FitError::AtCentre { point });
            }
        }
        let Some(g0) = self.linear_gains(&start, &frames, obs) else {
            return Err(not_converged(f64::NAN, 0));
        };
        let mut model = start.with_gains(g0);
        let Some((mut cost, mut h, mut grad)) =
            evaluate(&model, &frames, obs, self.weighting, true)
        else {
            return Err(not_converged(f64::NAN, 0));
        };
        let mut mu = 1e-6;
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
            let trial = apply(&model, &frames, &step);
            let trial_cost = trial
                .and_then(|(m, f)| evaluate(&m, &f, obs, self.weighting, false))
                .map_or(f64::INFINITY, |e| e.0);
            if let (Some((m, f)), true) = (trial, trial_cost <= cost) {
                let gain_step = (0..9)
                    .map(|i| (step[i] / model.gains().matrix()[(i / 3, i % 3)]).abs())
                    .fold(0.0, f64::max);
                let geo_step = step.rows(9, N - 9).amax();
                let small = gain_step <= 1e-13 && geo_step <= 1e-13;
                let flat = cost - trial_cost <= 1e-13 * cost;
                (model, frames) = (m, f);
                let Some(e) = evaluate(&model, &frames, obs, self.weighting, true) else {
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
        for i in 0..N {
            if !(h[(i, i)] > 0.0) {
                return Err(FitError::Undetermined {
                    param: stage_param(i),
                    rcond: 0.0,
                });
            }
        }
        let d = VecN::from_fn(|i, _| 1.0 / libm::sqrt(h[(i, i)]));
        let scaled = MatN::from_fn(|i, j| h[(i, j)] * d[i] * d[j]);
        let eig = SymmetricEigen::new(scaled).eigenvalues;
        let rcond = eig.min() / eig.max();
        let Some(chol) = Cholesky::new(scaled) else {
            return Err(FitError::Undetermined {
                param: stage_param(eig.imin()),
                rcond,
            });
        };
        let sinv = chol.inverse();
        let worst = (0..N)
            .filter(|&i| !gauge_fixed(i))
            .max_by(|&i, &j| sinv[(i, i)].total_cmp(&sinv[(j, j)]))
            .unwrap_or(0);
        let m = 9 * obs.len();
        let sigma = libm::sqrt(cost / (m - STAGE_FIT_UNKNOWNS) as f64);
        let std_err = VecN::from_fn(|i, _| {
            if gauge_fixed(i) {
                0.0
            } else {
                sigma * d[i] * libm::sqrt(sinv[(i, i)].max(0.0))
            }
        });
        Ok(StageFitResult {
            model,
            frames,
            std_err,
            residual_rms: libm::sqrt(cost / m as f64),
            sigma,
            points: obs.len(),
            iterations,
            rcond,
            worst: (stage_param(worst), sinv[(worst, worst)]),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CoilShape, GainMatrix};

    fn iso(p: [f64; 3], axis: Vector3<f64>, deg: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::from(Vector3::from(p)),
            UnitQuaternion::from_scaled_axis(axis.normalize() * deg.to_radians()),
        )
    }

    /// A non-concentric layout in the gauge of the module docs.
    fn truth() -> (CoilModel, StageFrames) {
        let g = GainMatrix::new(Matrix3::new(
            1.1, 0.05, -0.02, 0.03, -0.95, 0.04, -0.01, 0.02, 1.02,
        ))
        .unwrap();
        let c = |i, a: [f64; 3], c: [f64; 3]| {
            Coil::new(i, Vector3::from(a), Vector3::from(c), CoilShape::Point).unwrap()
        };
        let tx = [
            c(0, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
            c(1, [0.02, 1.0, 0.0], [0.01, 0.015, -0.005]),
            c(2, [0.01, -0.03, 1.0], [-0.01, 0.01, 0.02]),
        ];
        let rx = [
            c(0, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
            c(1, [-0.01, 1.0, 0.0], [0.001, -0.002, 0.0005]),
            c(2, [0.02, 0.01, 1.0], [-0.001, 0.0015, 0.002]),
        ];
        let frames = StageFrames {
            stage_from_transmitter: iso([0.02, 0.24, -0.01], Vector3::new(0.1, 0.05, 1.0), 88.0),
            mover_from_sensor: iso([0.003, -0.002, 0.03], Vector3::new(1.0, 0.3, 0.2), 7.0),
        };
        (CoilModel::new(g, tx, rx), frames)
    }

    fn records(model: &CoilModel, frames: &StageFrames) -> [StageObservation; 125] {
        core::array::from_fn(|i| {
            let (a, b, c) = (i % 5, (i / 5) % 5, i / 25);
            let fixture = [
                UnitQuaternion::identity(),
                UnitQuaternion::from_scaled_axis(Vector3::x() * core::f64::consts::FRAC_PI_2),
                UnitQuaternion::from_scaled_axis(Vector3::y() * -core::f64::consts::FRAC_PI_2),
            ][i % 3];
            let yaw = UnitQuaternion::from_scaled_axis(
                Vector3::z() * (((i * 7) % 5) as f64 - 2.0) * core::f64::consts::FRAC_PI_4,
            );
            let stage_from_mover = Isometry3::from_parts(
                Translation3::new(
                    (a as f64 - 2.0) * 0.025,
                    (b as f64 - 2.0) * 0.025,
                    (c as f64 - 2.0) * 0.024,
                ),
                yaw * fixture,
            );
            let s = model.signals(&frames.pose(&stage_from_mover)).unwrap();
            StageObservation {
                stage_from_mover,
                s,
            }
        })
    }

    #[test]
    fn pose_jacobian_of_frames_matches_finite_differences() {
        let (_, frames) = truth();
        let m = iso([0.01, -0.02, 0.03], Vector3::new(0.3, 1.0, 0.2), 40.0);
        let d = pose_from_frames(&frames, &m);
        let p0 = frames.pose(&m);
        for c in 0..12 {
            // Large enough for `scaled_axis` (≈1e-8 rad resolution near the identity).
            let h = 1e-4;
            let mut delta = VecN::zeros();
            delta[FRAMES + c] = h;
            let plus = apply(&truth().0, &frames, &delta).unwrap().1.pose(&m);
            delta[FRAMES + c] = -h;
            let minus = apply(&truth().0, &frames, &delta).unwrap().1.pose(&m);
            let dp = (plus.position_m - minus.position_m) / (2.0 * h);
            // ε: Pᵀ₊ = exp([ε]×) Pᵀ₀.
            let e = |p: &Pose| {
                UnitQuaternion::from_rotation_matrix(
                    &(p.transmitter_from_sensor() * p0.transmitter_from_sensor().transpose()),
                )
                .scaled_axis()
            };
            let de = (e(&plus) - e(&minus)) / (2.0 * h);
            for i in 0..3 {
                assert!((dp[i] - d[(i, c)]).abs() < 1e-6, "dp {c} {i}");
                assert!(
                    (de[i] - d[(3 + i, c)]).abs() < 1e-6,
                    "de {c} {i}: {de} vs {} {} {}",
                    d[(3, c)],
                    d[(4, c)],
                    d[(5, c)]
                );
            }
        }
    }

    #[test]
    fn regauge_keeps_the_signals() {
        let (model, frames) = truth();
        let other = Isometry3::from_parts(
            Translation3::new(0.01, 0.02, -0.03),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.2, -0.1, 0.3)),
        );
        // The same physics in another transmitter gauge.
        let tx: [Coil; 3] = core::array::from_fn(|i| {
            transformed(&model.transmitter()[i], i, &other.inverse()).unwrap()
        });
        let moved = CoilModel::new(*model.gains(), tx, *model.receiver());
        let f2 = StageFrames {
            stage_from_transmitter: frames.stage_from_transmitter * other.inverse(),
            ..frames
        };
        let (back, f3) = f2.regauge(&moved).unwrap();
        for o in records(&model, &frames).iter().take(10) {
            let s = back.signals(&f3.pose(&o.stage_from_mover)).unwrap();
            assert!((s - o.s).amax() < 1e-12 * o.s.amax());
        }
        assert!(
            (f3.stage_from_transmitter.translation.vector
                - frames.stage_from_transmitter.translation.vector)
                .amax()
                < 1e-12
        );
    }

    #[test]
    fn noise_free_stage_records_recover_frames_and_coils() {
        let (model, frames) = truth();
        let obs = records(&model, &frames);
        // A rough start: ideal coils, frames a few centimetres and degrees off.
        let start = CoilModel::ideal(GainMatrix::new(Matrix3::repeat(1.0)).unwrap());
        let rough = StageFrames {
            stage_from_transmitter: iso([0.0, 0.25, 0.0], Vector3::z(), 90.0),
            mover_from_sensor: iso([0.0, 0.0, 0.02], Vector3::x(), 0.0),
        };
        let fit = StageFit::default().fit(&start, &rough, &obs).unwrap();
        assert!(fit.residual_rms < 1e-10, "{}", fit.residual_rms);
        let dt = fit.frames.stage_from_transmitter.translation.vector
            - frames.stage_from_transmitter.translation.vector;
        assert!(dt.amax() < 1e-9, "{dt}");
        let dr = fit
            .frames
            .stage_from_transmitter
            .rotation
            .angle_to(&frames.stage_from_transmitter.rotation);
        assert!(dr < 1e-9);
        let dm = fit.frames.mover_from_sensor.translation.vector
            - frames.mover_from_sensor.translation.vector;
        assert!(dm.amax() < 1e-9, "{dm}");
        assert!((fit.model.gains().matrix() - model.gains().matrix()).amax() < 1e-9);
        for (a, b) in fit
            .model
            .transmitter()
            .iter()
            .chain(fit.model.receiver())
            .zip(model.transmitter().iter().chain(model.receiver()))
        {
            assert!((a.centre_m() - b.centre_m()).amax() < 1e-9);
            assert!((a.axis() - b.axis()).amax() < 1e-9);
        }
        assert!(fit.undetermined().is_none(), "{:?}", fit.worst);
    }

    #[test]
    fn noisy_stage_records_recover_every_parameter_within_three_standard_errors() {
        use rand::{Rng, SeedableRng, rngs::StdRng};
        let (model, frames) = truth();
        let mut obs = records(&model, &frames);
        let mut rng = StdRng::seed_from_u64(11);
        // Gaussian noise of 0.1 % of each record's largest signal (Box–Muller).
        for o in obs.iter_mut() {
            let k = 1e-3 * o.s.amax();
            for v in o.s.iter_mut() {
                let (u1, u2): (f64, f64) = (rng.random_range(1e-12..1.0), rng.random());
                *v += k * libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(core::f64::consts::TAU * u2);
            }
        }
        let start = CoilModel::ideal(GainMatrix::new(Matrix3::repeat(1.0)).unwrap());
        let rough = StageFrames {
            stage_from_transmitter: iso([0.0, 0.25, 0.0], Vector3::z(), 90.0),
            mover_from_sensor: iso([0.0, 0.0, 0.02], Vector3::x(), 0.0),
        };
        let fit = StageFit::default().fit(&start, &rough, &obs).unwrap();
        // σ̂ estimates the per-element noise, 1e-3 relative.
        assert!((fit.sigma - 1e-3).abs() < 1e-4, "σ̂ {}", fit.sigma);
        let se = &fit.std_err;
        let mut z_max: f64 = 0.0;
        let mut check = |i: usize, d: f64| {
            assert!(se[i] > 0.0, "{}", stage_param(i));
            let z = d.abs() / se[i];
            z_max = z_max.max(z);
            assert!(
                z <= 3.0,
                "{}: error {d:e} is {z:.2} standard errors",
                stage_param(i)
            );
        };
        for i in 0..9 {
            check(
                i,
                fit.model.gains().matrix()[(i / 3, i % 3)] - model.gains().matrix()[(i / 3, i % 3)],
            );
        }
        for k in 0..6 {
            let (a, b) = (coil(&fit.model, k), coil(&model, k));
            let base = 9 + 5 * k;
            let dc = a.centre_m() - b.centre_m();
            let (e1, e2) = tangents(k, a.axis());
            let da = b.axis() - a.axis();
            for (p, d) in [dc.x, dc.y, dc.z, da.dot(&e1), da.dot(&e2)]
                .into_iter()
                .enumerate()
            {
                if gauge_fixed(base + p) {
                    assert!(
                        d.abs() < 1e-12,
                        "gauge-fixed {} moved",
                        stage_param(base + p)
                    );
                } else {
                    check(base + p, d);
                }
            }
        }
        for (f, t, base) in [
            (
                &fit.frames.stage_from_transmitter,
                &frames.stage_from_transmitter,
                FRAMES,
            ),
            (
                &fit.frames.mover_from_sensor,
                &frames.mover_from_sensor,
                FRAMES + 6,
            ),
        ] {
            let dr = (t.rotation * f.rotation.inverse()).scaled_axis();
            let dt = t.translation.vector - f.translation.vector;
            for i in 0..3 {
                check(base + i, dr[i]);
                check(base + 3 + i, dt[i]);
            }
        }
        assert!(z_max > 0.5, "errors suspiciously small: max {z_max:.2} σ");
    }
}
