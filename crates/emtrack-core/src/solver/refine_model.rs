//! Refinement under any forward model ([`Refine::solve_model`], e.g. the characterized
//! coils): Levenberg–Marquardt from the closed form with the model's cheap approximate
//! Jacobian, then Gauss–Newton with its exact Jacobian to the least-squares optimum, no
//! model evaluation repeated (docs/design.md "Speed of the characterized model").

use nalgebra::{Matrix3, Matrix6, SVector, Vector3, Vector6};

use super::refine::{Jacobian, Refine, Refined, apply, normal_equations};
use super::small::Cholesky6;
use crate::{FieldModel, GainMatrix, Hemisphere, Pose, SolveError};

impl Refine {
    /// The pose minimizing `‖S − Ŝ(pose)‖²_F` under any forward model (e.g. the
    /// characterized coils, [`crate::CoilModel`]), by Levenberg–Marquardt from the
    /// closed form under the dipole model with `start_gains` (for a characterized model,
    /// its [`FieldModel::dipole_gains`]). [`Refine::solve`] is the special case of the
    /// dipole model, kept separate for speed.
    ///
    /// A model that is not even in `p` (non-concentric coils) has no exact mirror
    /// solution: if the refined pose is outside the hemisphere or within 0.1·R of its
    /// plane, it is refined again from its mirror image and the better fit is kept —
    /// unless that one is outside the hemisphere and the one inside fits within a factor
    /// four of it (far from the plane the hemisphere rule decides, as for the dipole). At most `max(max_iterations, 16)`
    /// accepted steps. `SolveError::ModelUndefined` if the model cannot be evaluated at
    /// the start.
    ///
    /// # Reference
    /// Nocedal & Wright, *Numerical Optimization*, 2nd ed., §10.3 (Levenberg–Marquardt);
    /// the paper, eq. 7–17 (the start).
    pub fn solve_model<M: FieldModel + ?Sized>(
        &self,
        s: &Matrix3<f64>,
        model: &M,
        start_gains: &GainMatrix,
        hemisphere: &Hemisphere,
    ) -> Result<Refined, SolveError> {
        let start = self.start.solve(s, start_gains, hemisphere)?;
        let first = self
            .refine_model_from(s, model, start)
            .ok_or(SolveError::ModelUndefined)?;
        let h = hemisphere.direction();
        let side = |r: &Refined| r.pose.position_m.dot(h);
        if side(&first) >= 0.1 * first.pose.position_m.norm() {
            return Ok(first);
        }
        // Outside the hemisphere or near its plane: also refine from the mirror image.
        let mirrored = Pose::new(-first.pose.position_m, first.pose.sensor_from_transmitter);
        let Some(second) = self.refine_model_from(s, model, mirrored) else {
            return Ok(first);
        };
        let (best, other) = if second.cost < first.cost {
            (second, first)
        } else {
            (first, second)
        };
        // The better fit, unless it is outside the hemisphere and the other, inside, fits
        // within a factor 4 of it.
        Ok(
            if side(&best) < 0.0
                && side(&other) >= 0.0
                && (best.cost.is_nan() || best.cost >= 0.25 * other.cost)
            {
                other
            } else {
                best
            },
        )
    }

    /// Levenberg–Marquardt under `model` from `start` (no hemisphere rule). `None` if the
    /// model is undefined at the start.
    ///
    /// Every model evaluation is used once: phase 1 (the model's cheap approximate
    /// Jacobian, if it has one) evaluates the signals of each candidate once and ends at
    /// its first rejected candidate (near the approximate fixed point a rejection means
    /// the approximate Jacobian has done what it can); phase 2 evaluates the exact
    /// Jacobian once where phase 1 stopped and, if its Gauss–Newton step is not small
    /// enough to take as is, continues the exact LM from that evaluation (each candidate
    /// then evaluated once with its Jacobian).
    pub fn refine_model_from<M: FieldModel + ?Sized>(
        &self,
        s: &Matrix3<f64>,
        model: &M,
        start: Pose,
    ) -> Option<Refined> {
        let floor = (1e-15 * s.norm()) * (1e-15 * s.norm());
        let max_iterations = self.max_iterations.max(16);
        // Phase 1: with the model's cheap approximate Jacobian, if it has one (quasi-
        // Newton: each step costs one model evaluation; converges linearly at the rate of
        // the Jacobian's relative error, a few per cent for nearly ideal coils).
        let mut state = match model.approximate_jacobian(&start) {
            Some(j) => {
                let at_start = (model.signals(&start)?, j);
                lm(
                    s,
                    model,
                    start,
                    at_start,
                    Phase::Approximate,
                    0.0,
                    max_iterations,
                    floor,
                )
            }
            None => {
                let at_start = model.signals_and_jacobian(&start)?;
                lm(
                    s,
                    model,
                    start,
                    at_start,
                    Phase::Exact,
                    0.0,
                    max_iterations,
                    floor,
                )
            }
        };
        state = polish(s, model, state, max_iterations, floor, true)?;
        let sigma2 = state.cost.max(0.0) / 3.0;
        let covariance = Cholesky6::new(&state.jtj)
            .map(|c| c.inverse() * sigma2)
            .unwrap_or_else(|| Matrix6::from_diagonal_element(f64::INFINITY));
        Some(Refined {
            pose: state.pose,
            covariance,
            iterations: state.iterations,
            cost_start: state.cost_start,
            cost: state.cost,
        })
    }
}

/// Phase 2 of [`Refine::refine_model_from`]: Gauss–Newton with the exact Jacobian `J`,
/// held fixed over several steps (the chord method: one signal evaluation per step).
///
/// With a nonzero residual `r` Gauss–Newton converges linearly (~1e-2 per step at 0.1 %
/// noise), and the chord iteration converges to where `J₀ᵀr = 0` for the `J₀` in hand,
/// which is off the optimum by about `4(d/R)·s_p` if `J₀` was evaluated at a distance
/// `d` from it (`J ∝ R⁻⁴`; `s_p = √(cost·tr (JᵀJ)⁻¹_pp)`, the residual's scale in
/// position). So: `J` at the end of phase 1, chord steps until a step is below
/// [`converged`] (then taken without another evaluation); if that estimate for the
/// distance they moved exceeds 1e-9·R, `J` again where they ended and chord steps again
/// (at most 4 rounds; typically 2 at 0.1 % noise, 1 without noise). A step predicted to
/// gain more than 1 % of the cost (phase 1 stopped far from the optimum) or that raises
/// the cost by more than rounding hands over to the exact Levenberg–Marquardt from the
/// last evaluation, whose end is polished once more.
fn polish<M: FieldModel + ?Sized>(
    s: &Matrix3<f64>,
    model: &M,
    mut state: LmState,
    max_iterations: usize,
    floor: f64,
    fallback: bool,
) -> Option<LmState> {
    let mut eval = match state.exact.take() {
        Some(e) => e,
        None => model.signals_and_jacobian(&state.pose)?,
    };
    let mut cost = state.cost;
    for _round in 0..4 {
        let (s_hat, j) = eval;
        let at_j = state.pose;
        let jtj = j.tr_mul(&j);
        let chol = Cholesky6::new(&jtj);
        let mut residual = s - s_hat;
        // Whether `j` is the Jacobian at `state.pose`.
        let mut fresh = true;
        cost = residual.norm_squared();
        state.jtj = jtj;
        for _ in 0..max_iterations {
            // At the rounding floor (noise-free data) there is nothing left to do.
            if cost <= 100.0 * floor {
                break;
            }
            let jtr = j.tr_mul(&SVector::<f64, 9>::from_column_slice(residual.as_slice()));
            let Some(step) = chol.as_ref().map(|c| c.solve(&jtr)) else {
                break;
            };
            let predicted = 2.0 * jtr.dot(&step) - (jtj * step).dot(&step);
            if converged(&state.pose, &step) {
                if predicted.is_finite() && predicted >= 0.0 {
                    state.pose = apply(&state.pose, &step);
                    cost -= predicted;
                }
                break;
            }
            let candidate = apply(&state.pose, &step);
            let accepted = (predicted.is_finite() && predicted <= 1e-2 * cost)
                .then(|| model.signals(&candidate))
                .flatten()
                .map(|m| s - m)
                // Near the optimum a step's true gain is below the cost's rounding (the
                // signals carry ~1e-14 relative rounding, the cost ~1e-11 of itself at
                // 0.1 % residuals): a rise within 1e-9 of the cost is not a failure.
                .filter(|r| r.norm_squared() <= cost * (1.0 + 1e-9));
            match accepted {
                Some(r) => {
                    state.pose = candidate;
                    residual = r;
                    cost = r.norm_squared();
                    state.iterations += 1;
                    fresh = false;
                }
                // A step whose predicted gain is at the level of the cost's rounding (or
                // with no further hand-over allowed): stop here.
                None if !fallback || predicted <= 1e-6 * cost => break,
                None => {
                    // Hand over to the exact LM from the last accepted pose, with its
                    // exact Jacobian (the one in hand if no chord step was taken), then
                    // polish its end once more (without a further hand-over). With the
                    // Jacobian in hand its undamped step is the one just rejected: the
                    // LM then starts damped.
                    let (at, mu) = if fresh {
                        ((s - residual, j), 1e-6)
                    } else {
                        (model.signals_and_jacobian(&state.pose)?, 0.0)
                    };
                    let (cost_start, iterations) = (state.cost_start, state.iterations);
                    let mut exact = lm(
                        s,
                        model,
                        state.pose,
                        at,
                        Phase::Exact,
                        mu,
                        max_iterations,
                        floor,
                    );
                    exact.cost_start = cost_start;
                    exact.iterations += iterations;
                    return polish(s, model, exact, max_iterations, floor, false);
                }
            }
        }
        // ‖ΔP‖_F = √2·(the angle) for small angles, and never NaN.
        let moved = (state.pose.position_m - at_j.position_m).norm()
            + state.pose.position_m.norm()
                * (state.pose.sensor_from_transmitter.matrix()
                    - at_j.sensor_from_transmitter.matrix())
                .norm();
        // The chord's fixed point is off the optimum by about 4(moved/R)·s_p, s_p =
        // √(cost·tr (JᵀJ)⁻¹_pp) the residual's position scale (J ∝ R⁻⁴ changes by
        // ~4·moved/R): small enough below 1e-9·R.
        let r_m = state.pose.position_m.norm();
        let s_p = chol
            .as_ref()
            .map(|c| {
                let inv = c.inverse();
                libm::sqrt(cost.max(0.0) * (inv[(0, 0)] + inv[(1, 1)] + inv[(2, 2)]))
            })
            .unwrap_or(f64::INFINITY);
        if cost <= 100.0 * floor || 4.0 * moved / r_m * s_p <= 1e-9 * r_m {
            break;
        }
        eval = match model.signals_and_jacobian(&state.pose) {
            Some(e) => e,
            None => break,
        };
    }
    state.cost = cost;
    Some(state)
}

/// Whether a Gauss–Newton step is small enough to be taken without evaluating the model
/// again: below 1e-10·|p| in position and 1e-10 rad in attitude (the step after it,
/// ~1e-2 of it at 0.1 % noise, is then ~1e-12·|p|).
fn converged(pose: &Pose, step: &Vector6<f64>) -> bool {
    let dp = Vector3::new(step[0], step[1], step[2]).norm();
    let de = Vector3::new(step[3], step[4], step[5]).norm();
    dp <= 1e-10 * pose.position_m.norm() && de <= 1e-10
}

/// The state at the end of a Levenberg–Marquardt run.
struct LmState {
    pose: Pose,
    cost: f64,
    cost_start: f64,
    jtj: Matrix6<f64>,
    iterations: usize,
    /// The exact signals and Jacobian at `pose`, if this run evaluated them.
    exact: Option<(Matrix3<f64>, Jacobian)>,
}

/// Which Jacobian a Levenberg–Marquardt run uses.
#[derive(Clone, Copy, PartialEq)]
enum Phase {
    /// [`FieldModel::approximate_jacobian`]: a candidate's signals are evaluated once
    /// ([`FieldModel::signals`]), its approximate Jacobian only if it is accepted; the
    /// run ends at the first rejection.
    Approximate,
    /// [`FieldModel::signals_and_jacobian`], once per candidate; up to 8 rejections in a
    /// row.
    Exact,
}

/// Levenberg–Marquardt on `‖s − Ŝ‖²` from `start`, whose signals and Jacobian are
/// `at_start`, with initial damping `mu`, until the predicted decrease is below 1e-2
/// (approximate phase) or 1e-9 (exact) of the cost, the cost reaches `floor`, or
/// `max_iterations` steps were accepted.
#[allow(clippy::too_many_arguments)] // the run's start, phase, damping and limits
fn lm<M: FieldModel + ?Sized>(
    s: &Matrix3<f64>,
    model: &M,
    start: Pose,
    at_start: (Matrix3<f64>, Jacobian),
    phase: Phase,
    mu: f64,
    max_iterations: usize,
    floor: f64,
) -> LmState {
    const REL_STOP: f64 = 1e-9;
    let mut pose = start;
    let (s_hat, j) = at_start;
    let mut residual = s - s_hat;
    let mut exact = (phase == Phase::Exact).then_some((s_hat, j));
    let cost_start = residual.norm_squared();
    let mut cost = cost_start;
    let (mut jtj, mut jtr) = normal_equations(&j, &residual);
    let mut mu = mu;
    let mut iterations = 0;
    let mut rejections = 0;
    while iterations < max_iterations && rejections < 8 && cost > floor {
        let mut a = jtj;
        for i in 0..6 {
            a[(i, i)] *= 1.0 + mu;
        }
        let Some(chol) = Cholesky6::new(&a) else {
            mu = if mu == 0.0 { 1e-6 } else { mu * 10.0 };
            rejections += 1;
            continue;
        };
        let step = chol.solve(&jtr);
        let predicted = 2.0 * jtr.dot(&step) - (jtj * step).dot(&step);
        // The approximate phase only has to come within ~0.1σ (its own fixed point is
        // off the optimum by a few per cent of σ anyway); phase 2 does the rest.
        let stop = match phase {
            Phase::Approximate => 1e-2,
            Phase::Exact => REL_STOP,
        };
        if predicted.is_nan() || predicted <= stop * cost {
            break;
        }
        let candidate = apply(&pose, &step);
        let accepted = match phase {
            Phase::Approximate => model.signals(&candidate).and_then(|m| {
                let r = s - m;
                (r.norm_squared() <= cost)
                    .then(|| model.approximate_jacobian(&candidate).map(|j| (r, j)))
                    .flatten()
            }),
            Phase::Exact => model.signals_and_jacobian(&candidate).and_then(|(m, j)| {
                let r = s - m;
                (r.norm_squared() <= cost).then_some((r, j))
            }),
        };
        match accepted {
            Some((cand_residual, cand_j)) => {
                if phase == Phase::Exact {
                    exact = Some((s - cand_residual, cand_j));
                }
                pose = candidate;
                residual = cand_residual;
                cost = residual.norm_squared();
                (jtj, jtr) = normal_equations(&cand_j, &residual);
                mu *= 0.1;
                iterations += 1;
            }
            None if phase == Phase::Approximate => break,
            None => {
                mu = if mu == 0.0 { 1e-6 } else { mu * 10.0 };
                rejections += 1;
            }
        }
    }
    LmState {
        pose,
        cost,
        cost_start,
        jtj,
        iterations,
        exact,
    }
}
