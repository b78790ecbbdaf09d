//! A start for any coil layout: the pose search of a characterized model inside its
//! calibrated workspace, without the concentric-dipole closed form.
//!
//! The closed form (eq. 7–17) assumes concentric orthogonal dipoles; for separate or
//! rotated coils it refuses valid matrices or starts the refinement so far off that it
//! diverges. [`GlobalStart`] instead:
//!
//! 1. refines from the cheap starts — the previous pose of a stream (warm start) and the
//!    closed form, where it gives one — and accepts the best result at once if it lies
//!    in the workspace and fits within [`GlobalStart::accept_residual`];
//! 2. otherwise scores a coarse grid of positions `p` over the workspace, the attitude
//!    solved per cell in closed form: with receiver axes `A = [a_x a_y a_z]` (sensor
//!    frame) and transmitter fields per unit moment `B(p) = [f_x(p) f_y(p) f_z(p)]`,
//!    the point-receiver model is `S ⊘ G = Aᵀ P B(p)`, so
//!    `P ≈ polar(A⁻ᵀ (S ⊘ G) B(p)⁻¹)` (the nearest rotation); the cell's score is the
//!    full model's misfit `‖S − Ŝ(p, P)‖`;
//! 3. refines from the [`GlobalStart::refine_cells`] best cells and keeps the best fit.
//!
//! A result outside the workspace (with its margin), or fitting worse than
//! [`GlobalStart::max_residual`], is an error, never a pose: the hemisphere ambiguity
//! of the dipole field is resolved by the workspace (the mirror image lies outside it).
//!
//! # Reference
//! Higham (1986), the polar decomposition (the attitude per cell); Nocedal & Wright,
//! *Numerical Optimization*, 2nd ed., §10.3 (the refinement); Kindratenko (2000) on the
//! calibrated volume of electromagnetic trackers.

use nalgebra::{Matrix3, Vector3};

use super::nearest_rotation;
use crate::{CoilModel, FieldModel, Hemisphere, Pose, Refine, Refined, SolveError};

/// An axis-aligned box of positions in the transmitter frame, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Workspace {
    min_m: Vector3<f64>,
    max_m: Vector3<f64>,
}

impl Workspace {
    /// The box `[min, max]`; `None` unless finite and `min < max` on every axis.
    pub fn new(min_m: Vector3<f64>, max_m: Vector3<f64>) -> Option<Self> {
        let ok =
            (0..3).all(|i| min_m[i].is_finite() && max_m[i].is_finite() && min_m[i] < max_m[i]);
        ok.then_some(Self { min_m, max_m })
    }

    /// The bounding box of `points` grown by `margin_m` on every side.
    pub fn around(points: impl IntoIterator<Item = Vector3<f64>>, margin_m: f64) -> Option<Self> {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for p in points {
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        }
        Self::new(
            lo - Vector3::repeat(margin_m),
            hi + Vector3::repeat(margin_m),
        )
    }

    /// Without a calibrated workspace: the half of the cube `[−r, r]³` on the side of
    /// the hemisphere's dominant axis (`+x` → `x ≥ 0`; a general direction is rounded to
    /// its largest component).
    pub fn half_space(hemisphere: &Hemisphere, r_m: f64) -> Option<Self> {
        let h = hemisphere.direction();
        let k = h.iamax();
        let mut min = Vector3::repeat(-r_m);
        let mut max = Vector3::repeat(r_m);
        if h[k] >= 0.0 {
            min[k] = 0.0;
        } else {
            max[k] = 0.0;
        }
        Self::new(min, max)
    }

    /// Lower corner.
    pub fn min_m(&self) -> &Vector3<f64> {
        &self.min_m
    }
    /// Upper corner.
    pub fn max_m(&self) -> &Vector3<f64> {
        &self.max_m
    }
    /// Whether `p` lies in the box.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.min_m[i] && p[i] <= self.max_m[i])
    }
    /// The centre of the box.
    pub fn centre(&self) -> Vector3<f64> {
        (self.min_m + self.max_m) / 2.0
    }
    /// The hemisphere of the box's centre (the side the sensor is on).
    pub fn hemisphere(&self) -> Option<Hemisphere> {
        Hemisphere::new(self.centre())
    }
}

/// Options of the workspace search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GlobalStart {
    /// The refinement.
    pub refine: Refine,
    /// Grid cells per axis (at least 2).
    pub cells_per_axis: usize,
    /// The best cells refined.
    pub refine_cells: usize,
    /// A cheap start (warm or closed form) is accepted at once below this relative
    /// misfit `‖S − Ŝ‖/‖S‖`.
    pub accept_residual: f64,
    /// Above this relative misfit the record is refused (a local minimum, or a field
    /// the model does not describe).
    pub max_residual: f64,
}

impl Default for GlobalStart {
    fn default() -> Self {
        Self {
            refine: Refine::default(),
            cells_per_axis: 7,
            refine_cells: 3,
            accept_residual: 0.005,
            max_residual: 0.2,
        }
    }
}

/// `‖S − Ŝ‖/‖S‖` of a refinement.
pub fn relative(r: &Refined, s: &Matrix3<f64>) -> f64 {
    crate::math::sqrt(r.cost.max(0.0)) / s.norm()
}

impl GlobalStart {
    /// The attitude of a grid cell (module docs, step 2).
    fn cell_attitude(
        model: &CoilModel,
        m: &Matrix3<f64>,
        a_inv_t: &Matrix3<f64>,
        p: &Vector3<f64>,
    ) -> Option<Pose> {
        let mut b = Matrix3::zeros();
        for (t, tx) in model.transmitter().iter().enumerate() {
            b.set_column(t, &tx.field(p)?);
        }
        let p_att = a_inv_t * m * b.try_inverse()?;
        Some(Pose::new(*p, nearest_rotation(&p_att)?))
    }

    /// The best pose inside `workspace` (module docs). `previous` is the warm start.
    pub fn solve(
        &self,
        s: &Matrix3<f64>,
        model: &CoilModel,
        workspace: &Workspace,
        previous: Option<&Pose>,
    ) -> Result<Refined, SolveError> {
        for r in 0..3 {
            for t in 0..3 {
                if !s[(r, t)].is_finite() {
                    return Err(SolveError::NonFinite { row: r, col: t });
                }
            }
        }
        if s.amax() == 0.0 {
            return Err(SolveError::ZeroSignal);
        }
        let inside = |r: &Refined| workspace.contains(&r.pose.position_m);
        let mut best: Option<Refined> = None;
        let consider = |r: Refined, best: &mut Option<Refined>| {
            if r.cost.is_finite() && inside(&r) && best.as_ref().is_none_or(|b| r.cost < b.cost) {
                *best = Some(r);
            }
        };
        // 1. Cheap starts.
        if let Some(p) = previous
            && let Some(r) = self.refine.refine_model_from(s, model, *p)
        {
            consider(r, &mut best);
        }
        if best
            .as_ref()
            .is_none_or(|b| relative(b, s) > self.accept_residual)
            && let Some(h) = workspace.hemisphere()
            && let Ok(start) = self.refine.start.solve(s, model.dipole_gains(), &h)
            && let Some(r) = self.refine.refine_model_from(s, model, start)
        {
            consider(r, &mut best);
        }
        if best
            .as_ref()
            .is_none_or(|b| relative(b, s) > self.accept_residual)
        {
            // 2. The grid.
            let m = s.component_div(model.gains().matrix());
            let a = Matrix3::from_columns(&[
                *model.receiver()[0].axis(),
                *model.receiver()[1].axis(),
                *model.receiver()[2].axis(),
            ]);
            let a_inv_t = a
                .try_inverse()
                .ok_or(SolveError::ModelUndefined)?
                .transpose();
            let n = self.cells_per_axis.max(2);
            const K: usize = 8;
            let mut top: [(f64, Option<Pose>); K] = [(f64::INFINITY, None); K];
            let lo = workspace.min_m();
            let span = workspace.max_m() - lo;
            for i in 0..n * n * n {
                let idx = [i % n, (i / n) % n, i / (n * n)];
                let p = Vector3::from_fn(|k, _| lo[k] + span[k] * (idx[k] as f64 + 0.5) / n as f64);
                let Some(pose) = Self::cell_attitude(model, &m, &a_inv_t, &p) else {
                    continue;
                };
                let Some(s_hat) = FieldModel::signals(model, &pose) else {
                    continue;
                };
                let score = (s - s_hat).norm_squared();
                if score < top[K - 1].0 {
                    top[K - 1] = (score, Some(pose));
                    top.sort_unstable_by(|x, y| x.0.total_cmp(&y.0));
                }
            }
            // 3. Refine the best cells.
            for (_, pose) in top.iter().take(self.refine_cells.min(K)) {
                if let Some(pose) = pose
                    && let Some(r) = self.refine.refine_model_from(s, model, *pose)
                {
                    consider(r, &mut best);
                }
            }
        }
        match best {
            Some(b) if relative(&b, s) <= self.max_residual => Ok(b),
            Some(b) => Err(SolveError::NotConverged {
                residual: relative(&b, s),
            }),
            None => Err(SolveError::OutsideWorkspace),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ClosedForm, Coil, CoilShape, GainMatrix};
    use nalgebra::Rotation3;

    /// A rotated-dipole source like the ILEMT 9_16 one: three coils 4–6 cm apart along
    /// tipped axes.
    fn rotated_dipoles() -> CoilModel {
        let c = |i, a: [f64; 3], c: [f64; 3]| {
            Coil::new(i, Vector3::from(a), Vector3::from(c), CoilShape::Point).unwrap()
        };
        CoilModel::new(
            GainMatrix::new(Matrix3::new(
                0.6, -0.6, -0.63, -0.6, 0.6, 0.63, -0.61, 0.61, 0.64,
            ))
            .unwrap(),
            [
                c(0, [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
                c(1, [-0.01, 1.0, 0.0], [-0.046, -0.044, 0.0]),
                c(2, [0.03, 0.0, 1.0], [-0.046, 0.001, -0.043]),
            ],
            [0, 1, 2].map(Coil::ideal),
        )
    }

    fn pose(i: usize) -> Pose {
        let f = |k: usize| ((i * (5 + 2 * k)) % 11) as f64 / 10.0 - 0.5;
        Pose::new(
            Vector3::new(0.05 + 0.2 * f(0), -0.1 + 0.2 * f(1), -0.16 + 0.18 * f(2)),
            Rotation3::new(Vector3::new(1.5 * f(1), 1.5 * f(2), 3.0 * f(0))),
        )
    }

    #[test]
    fn any_layout_is_solved_in_the_workspace_where_the_closed_form_fails() {
        let model = rotated_dipoles();
        let w = Workspace::new(
            Vector3::new(-0.07, -0.22, -0.27),
            Vector3::new(0.17, 0.02, -0.05),
        )
        .unwrap();
        let mut refused = 0;
        for i in 0..40 {
            let truth = pose(i);
            assert!(w.contains(&truth.position_m));
            let s = model.signals(&truth).unwrap();
            if ClosedForm::default()
                .solve(&s, model.gains(), &w.hemisphere().unwrap())
                .is_err()
            {
                refused += 1;
            }
            let r = GlobalStart::default().solve(&s, &model, &w, None).unwrap();
            assert!(
                (r.pose.position_m - truth.position_m).norm() < 1e-9,
                "pose {i}"
            );
            assert!(r.pose.attitude_error_rad(&truth) < 1e-9, "pose {i}");
        }
        assert!(refused > 0, "the closed form should refuse some of these");
    }

    #[test]
    fn a_record_outside_the_workspace_is_an_error_not_a_pose() {
        let model = rotated_dipoles();
        let w = Workspace::new(
            Vector3::new(-0.07, -0.22, -0.27),
            Vector3::new(0.17, 0.02, -0.05),
        )
        .unwrap();
        let far = Pose::new(Vector3::new(0.3, 0.3, 0.3), Rotation3::identity());
        let s = model.signals(&far).unwrap();
        assert!(GlobalStart::default().solve(&s, &model, &w, None).is_err());
        let nan = Matrix3::from_element(f64::NAN);
        assert!(matches!(
            GlobalStart::default().solve(&nan, &model, &w, None),
            Err(SolveError::NonFinite { .. })
        ));
        assert_eq!(
            GlobalStart::default().solve(&Matrix3::zeros(), &model, &w, None),
            Err(SolveError::ZeroSignal)
        );
    }

    #[test]
    fn issue11_without_a_workspace_the_tracker_searches_the_hemisphere_side() {
        let model = rotated_dipoles();
        let h = crate::Hemisphere::new(Vector3::new(0.0, 0.0, -1.0)).unwrap();
        let mut tracker =
            crate::Tracker::new(*model.gains(), crate::HemisphereMode::Fixed(h)).with_model(model);
        for i in 0..40 {
            let truth = pose(i);
            let s = model.signals(&truth).unwrap();
            let r = tracker.solve(&s).unwrap();
            assert!(
                (r.pose.position_m - truth.position_m).norm() < 1e-8,
                "pose {i}"
            );
        }
    }
}
