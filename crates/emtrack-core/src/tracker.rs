//! A stream of signal matrices in, poses out: gains, solver and the hemisphere rule in
//! one place, so that every front end (files, captures, network) behaves the same.

use nalgebra::Matrix3;

use crate::{ClosedForm, GainMatrix, Hemisphere, Pose, Refine, SolveError, relative_residual};

/// Which solver a tracker runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// The paper's closed form (eq. 7–17) with the nearest-rotation projection.
    ClosedForm,
    /// The closed form refined to the maximum-likelihood pose ([`Refine`]).
    #[default]
    Refined,
}

/// One-sigma uncertainty of a refined pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Uncertainty {
    /// Standard deviation of the position along x, y, z (m).
    pub position_std_m: [f64; 3],
    /// Standard deviation of the attitude about the transmitter x, y, z axes (rad).
    pub attitude_std_rad: [f64; 3],
}

/// How the hemisphere is chosen along a stream (SPEC §2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HemisphereMode {
    /// Always the same half-space.
    Fixed(Hemisphere),
    /// Start from this half-space, then keep the solution nearest the previous pose:
    /// the sign of `p` with `p·p_prev ≥ 0`.
    Auto(Hemisphere),
}

impl Default for HemisphereMode {
    fn default() -> Self {
        Self::Fixed(Hemisphere::PLUS_X)
    }
}

/// A solved record: the pose and its relative model misfit `‖S − Ŝ‖/‖S‖`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solved {
    /// The pose.
    pub pose: Pose,
    /// `‖S − Ŝ(pose)‖_F / ‖S‖_F` with the tracker's gains.
    pub residual: f64,
    /// From the refinement's `σ̂²(JᵀJ)⁻¹`; `None` for the closed form.
    pub uncertainty: Option<Uncertainty>,
}

/// Turns signal matrices into poses, one after another.
#[derive(Debug, Clone)]
pub struct Tracker {
    gains: GainMatrix,
    method: Method,
    refine: Refine,
    hemisphere: HemisphereMode,
    previous: Option<Pose>,
}

impl Tracker {
    /// A tracker with these gains and hemisphere mode, and the default method
    /// ([`Method::Refined`]).
    pub fn new(gains: GainMatrix, hemisphere: HemisphereMode) -> Self {
        Self {
            gains,
            method: Method::default(),
            refine: Refine::default(),
            hemisphere,
            previous: None,
        }
    }

    /// The same with another method.
    pub fn with_method(mut self, method: Method) -> Self {
        self.method = method;
        self
    }

    /// The same with other closed-form options (also the refinement's start).
    pub fn with_solver(mut self, solver: ClosedForm) -> Self {
        self.refine.start = solver;
        self
    }

    /// The method in use.
    pub fn method(&self) -> Method {
        self.method
    }

    /// The gains in use.
    pub fn gains(&self) -> &GainMatrix {
        &self.gains
    }

    /// Solve the next matrix of the stream. A failed record leaves the continuity state
    /// as it was.
    pub fn solve(&mut self, s: &Matrix3<f64>) -> Result<Solved, SolveError> {
        let hemisphere = match (self.hemisphere, &self.previous) {
            (HemisphereMode::Fixed(h), _) | (HemisphereMode::Auto(h), None) => h,
            (HemisphereMode::Auto(h), Some(prev)) => Hemisphere::new(prev.position_m).unwrap_or(h),
        };
        let (pose, uncertainty) = match self.method {
            Method::ClosedForm => (self.refine.start.solve(s, &self.gains, &hemisphere)?, None),
            Method::Refined => {
                let r = self.refine.solve(s, &self.gains, &hemisphere)?;
                let u = Uncertainty {
                    position_std_m: r.position_std_m(),
                    attitude_std_rad: r.attitude_std_rad(),
                };
                (r.pose, Some(u))
            }
        };
        self.previous = Some(pose);
        Ok(Solved {
            pose,
            residual: relative_residual(s, &self.gains, &pose),
            uncertainty,
        })
    }

    /// Forget the previous pose (a new stream starts from the configured hemisphere).
    pub fn reset(&mut self) {
        self.previous = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EulerAngles, SphericalPosition, signal_matrix};

    #[test]
    fn auto_follows_a_path_across_the_x_zero_plane() {
        for method in [Method::ClosedForm, Method::Refined] {
            auto_follows(method);
        }
    }

    fn auto_follows(method: Method) {
        let gains = GainMatrix::paper_simulation();
        let mut fixed =
            Tracker::new(gains, HemisphereMode::Fixed(Hemisphere::PLUS_X)).with_method(method);
        let mut auto =
            Tracker::new(gains, HemisphereMode::Auto(Hemisphere::PLUS_X)).with_method(method);
        let mut fixed_errors = 0;
        for k in 0..=90 {
            // α from 45° to 135°: x goes from positive to negative.
            let truth = Pose::from_spherical_euler(
                SphericalPosition::from_degrees(0.3, 45.0 + k as f64, 80.0),
                EulerAngles::from_degrees(0.0, 10.0, 0.0),
            );
            let s = signal_matrix(&gains, &truth);
            let a = auto.solve(&s).unwrap();
            assert!(
                (a.pose.position_m - truth.position_m).norm() < 1e-9,
                "step {k}"
            );
            assert!(a.residual < 1e-12);
            let f = fixed.solve(&s).unwrap();
            if (f.pose.position_m - truth.position_m).norm() > 1e-6 {
                fixed_errors += 1;
            }
        }
        assert!(
            fixed_errors > 40,
            "the fixed +x hemisphere mirrors the x < 0 half"
        );
    }

    #[test]
    fn a_failed_record_keeps_continuity() {
        let gains = GainMatrix::paper_simulation();
        let mut t = Tracker::new(gains, HemisphereMode::Auto(Hemisphere::MINUS_Y));
        let truth = Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.3, -60.0, 80.0),
            EulerAngles::from_degrees(0.0, 0.0, 0.0),
        );
        let s = signal_matrix(&gains, &truth);
        assert!(t.solve(&s).is_ok());
        assert!(t.solve(&Matrix3::zeros()).is_err());
        let p = t.solve(&s).unwrap().pose;
        assert!((p.position_m - truth.position_m).norm() < 1e-9);
    }
}
