//! A stream of signal matrices in, poses out: gains, solver and the hemisphere rule in
//! one place, so that every front end (files, captures, network) behaves the same.

use nalgebra::Matrix3;

use crate::solver::{GlobalStart, Workspace};
use crate::{ClosedForm, CoilModel, FieldModel, GainMatrix, Hemisphere, Pose, Refine, SolveError};

mod batch;
mod columns;
mod finish_lanes;

pub use columns::{ColumnsError, PoseColumns};
pub(crate) use finish_lanes::{FinishParams, solve_finish_lanes};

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

/// How the hemisphere is chosen along a stream (docs/reference.md §1).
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

/// The measurement noise the tracker assumes, for the distortion indicator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NoiseLevel {
    /// iid Gaussian with this standard deviation, in signal units.
    Absolute(f64),
    /// iid Gaussian with this standard deviation relative to the largest `|S|` element
    /// of each matrix (`Relative(0.001)` is 0.1 %).
    Relative(f64),
}

impl Default for NoiseLevel {
    /// 0.1 % of the largest element, the project's default noise everywhere.
    fn default() -> Self {
        Self::Relative(1e-3)
    }
}

impl NoiseLevel {
    /// The standard deviation for a matrix `s`.
    pub fn sigma_for(&self, s: &Matrix3<f64>) -> f64 {
        match *self {
            Self::Absolute(sigma) => sigma,
            Self::Relative(fraction) => fraction * max_abs(s),
        }
    }
}

/// The default distortion threshold, `√(q/3)` with `q = 16.266` the 99.9 % quantile of
/// χ² with 3 degrees of freedom: a clean record (noise as assumed, model exact) is
/// flagged with probability 0.1 %.
///
/// # Reference
/// Abramowitz & Stegun, Table 26.8 (χ² percentage points).
pub const DEFAULT_DISTORTION_THRESHOLD: f64 = 2.328_53;

/// The distortion indicator `√(χ²/3)`, `χ² = ‖S − Ŝ‖²_F/σ²`: after the maximum-likelihood
/// fit, 9 signals − 6 pose parameters leave 3 degrees of freedom, so on clean data
/// `χ²` is χ²₃-distributed and the indicator is about 1 (0 for a perfect fit); a field
/// the model does not explain (metal nearby, a wrong model) makes it large.
/// `None` for `σ ≤ 0` or non-finite input.
///
/// # Reference
/// Standard χ² goodness of fit of a least-squares estimate, e.g. Bar-Shalom, Li,
/// Kirubarajan, *Estimation with Applications to Tracking and Navigation* (2001) §2.6.
pub fn distortion(s: &Matrix3<f64>, s_hat: &Matrix3<f64>, sigma: f64) -> Option<f64> {
    if !(sigma > 0.0 && sigma.is_finite()) {
        return None;
    }
    let d = crate::math::sqrt((s - s_hat).norm_squared() / (sigma * sigma) / 3.0);
    d.is_finite().then_some(d)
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
    /// The distortion indicator [`distortion`] with the tracker's noise level; `None`
    /// without a noise level.
    pub distortion: Option<f64>,
    /// Whether `distortion` exceeds the tracker's threshold.
    pub distorted: bool,
}

/// Half-size of the search cube of a characterized model without a calibrated
/// workspace ([`Workspace::half_space`]), metres.
pub const DEFAULT_SEARCH_M: f64 = 0.6;

/// Smallest distance the tracker reports, metres: below it the point-dipole model and
/// any real coil are meaningless (coils are centimetres across), so such a result says
/// the signal scale is wrong, not that the sensor is there.
pub const MIN_DISTANCE_M: f64 = 1e-4;
/// Largest distance the tracker reports, metres: a magnetic tracker's field is lost in
/// noise within metres; a larger result says the signals and the gains disagree.
pub const MAX_DISTANCE_M: f64 = 1e3;

/// Checks that a solved record is finite and physical (docs/reference.md §3: an out-of-range record is
/// an error record), so every front end (solve, track, serve) refuses the same records.
fn validate(
    pose: &Pose,
    residual: f64,
    uncertainty: Option<&Uncertainty>,
) -> Result<(), SolveError> {
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !finite(pose.position_m.as_slice())
        || !finite(pose.sensor_from_transmitter.matrix().as_slice())
    {
        return Err(SolveError::NonFiniteResult { what: "pose" });
    }
    let distance_m = pose.position_m.norm();
    if !(MIN_DISTANCE_M..=MAX_DISTANCE_M).contains(&distance_m) {
        return Err(SolveError::DistanceOutOfRange { distance_m });
    }
    if !residual.is_finite() {
        return Err(SolveError::NonFiniteResult { what: "residual" });
    }
    if let Some(u) = uncertainty {
        if !finite(&u.position_std_m) {
            return Err(SolveError::NonFiniteResult {
                what: "position_std_m",
            });
        }
        if !finite(&u.attitude_std_rad) {
            return Err(SolveError::NonFiniteResult {
                what: "attitude_std_rad",
            });
        }
    }
    Ok(())
}

/// `‖S − Ŝ‖_F / ‖S‖_F` computed on both matrices divided by `max |S|`, so that signals
/// near the ends of the f64 range neither overflow nor underflow the norms.
/// `s.amax()`, the same value: the largest magnitude compared as bits (the order of
/// non-negative doubles, `+∞` included), nalgebra's fold (which skips NaN) only where a
/// NaN is present.
#[inline]
fn max_abs(s: &Matrix3<f64>) -> f64 {
    let bits = s
        .iter()
        .fold(0, |m: u64, x| m.max(x.to_bits() & !(1 << 63)));
    let k = f64::from_bits(bits);
    if k.is_nan() { s.amax() } else { k }
}

fn scaled_residual(s: &Matrix3<f64>, s_hat: &Matrix3<f64>) -> f64 {
    let k = max_abs(s);
    if !(k > 0.0 && k.is_finite()) {
        return f64::NAN;
    }
    (s / k - s_hat / k).norm() / (s / k).norm()
}

/// Turns signal matrices into poses, one after another.
#[derive(Debug, Clone)]
pub struct Tracker {
    gains: GainMatrix,
    method: Method,
    refine: Refine,
    hemisphere: HemisphereMode,
    previous: Option<Pose>,
    model: Option<CoilModel>,
    noise: NoiseLevel,
    distortion_threshold: f64,
    workspace: Option<Workspace>,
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
            model: None,
            noise: NoiseLevel::default(),
            distortion_threshold: DEFAULT_DISTORTION_THRESHOLD,
            workspace: None,
        }
    }

    /// The same with a calibrated workspace: the refined solve of a characterized model
    /// then starts from [`GlobalStart`] (warm start from the previous pose, the closed
    /// form, a grid over the workspace) instead of the closed form alone, the hemisphere
    /// follows from the workspace (the hemisphere option is not used), and a record
    /// whose pose lies outside the workspace or does not fit is an error.
    pub fn with_workspace(mut self, workspace: Workspace) -> Self {
        self.workspace = Some(workspace);
        self
    }

    /// The calibrated workspace, if any.
    pub fn workspace(&self) -> Option<&Workspace> {
        self.workspace.as_ref()
    }

    /// The same tracking against a characterized model ([`CoilModel`]): the refinement
    /// minimizes the misfit under that model, starting from the closed form under the
    /// dipole model with the model's gains (which replace the tracker's). The closed-form
    /// method still uses the dipole model with these gains.
    pub fn with_model(mut self, model: CoilModel) -> Self {
        self.gains = *model.gains();
        self.model = Some(model);
        self
    }

    /// The same with another assumed noise level (for the distortion indicator).
    pub fn with_noise(mut self, noise: NoiseLevel) -> Self {
        self.noise = noise;
        self
    }

    /// The same with another distortion threshold (default
    /// [`DEFAULT_DISTORTION_THRESHOLD`]).
    pub fn with_distortion_threshold(mut self, threshold: f64) -> Self {
        self.distortion_threshold = threshold;
        self
    }

    /// The characterized model, if any.
    pub fn model(&self) -> Option<&CoilModel> {
        self.model.as_ref()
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
        let hemisphere = self.current_hemisphere();
        let (pose, uncertainty) = match (self.method, &self.model) {
            (Method::ClosedForm, _) => {
                (self.refine.start.solve(s, &self.gains, &hemisphere)?, None)
            }
            (Method::Refined, model) => {
                let r = match (model, &self.workspace) {
                    (None, _) => self.refine.solve(s, &self.gains, &hemisphere),
                    (Some(m), Some(w)) => GlobalStart {
                        refine: self.refine,
                        ..GlobalStart::default()
                    }
                    .solve(s, m, w, self.previous.as_ref()),
                    (Some(m), None) => {
                        let first = self.refine.solve_model(s, m, &self.gains, &hemisphere);
                        // The search cube is larger than a calibrated workspace: a finer
                        // grid, more cells refined.
                        let global = GlobalStart {
                            refine: self.refine,
                            cells_per_axis: 11,
                            refine_cells: 8,
                            ..GlobalStart::default()
                        };
                        let fits = |r: &Result<crate::Refined, SolveError>| {
                            r.as_ref().is_ok_and(|r| {
                                crate::solver::global::relative(r, s) <= global.accept_residual
                            })
                        };
                        match Workspace::half_space(&hemisphere, DEFAULT_SEARCH_M) {
                            // The closed-form start failed or led to a poor fit: search
                            // the hemisphere's side for a start (any coil layout).
                            Some(w) if !m.is_ideal() && !fits(&first) => {
                                match (global.solve(s, m, &w, None), first) {
                                    (Ok(g), Ok(f)) if f.cost <= g.cost => Ok(f),
                                    (Ok(g), _) => Ok(g),
                                    (Err(_), f) => f,
                                }
                            }
                            _ => first,
                        }
                    }
                };
                let r = r.map_err(|e| match e {
                    // A model that cannot be evaluated at an absurd start distance: say
                    // the distance is absurd (the more useful reason), on the error path only.
                    SolveError::ModelUndefined => self
                        .refine
                        .start
                        .solve(s, &self.gains, &hemisphere)
                        .ok()
                        .map(|p| p.position_m.norm())
                        .filter(|d| !(MIN_DISTANCE_M..=MAX_DISTANCE_M).contains(d))
                        .map_or(e, |distance_m| SolveError::DistanceOutOfRange {
                            distance_m,
                        }),
                    e => e,
                })?;
                let u = Uncertainty {
                    position_std_m: r.position_std_m(),
                    attitude_std_rad: r.attitude_std_rad(),
                };
                (r.pose, Some(u))
            }
        };
        self.finish(s, pose, uncertainty)
    }

    /// The hemisphere of the next record: the configured one, or for `auto` the side
    /// of the previous valid pose.
    fn current_hemisphere(&self) -> Hemisphere {
        match (self.hemisphere, &self.previous) {
            (HemisphereMode::Fixed(h), _) | (HemisphereMode::Auto(h), None) => h,
            (HemisphereMode::Auto(h), Some(prev)) => Hemisphere::new(prev.position_m).unwrap_or(h),
        }
    }

    /// Residual, distortion and the validity checks of a solved pose; a valid record
    /// moves the continuity state.
    fn finish(
        &mut self,
        s: &Matrix3<f64>,
        pose: Pose,
        uncertainty: Option<Uncertainty>,
    ) -> Result<Solved, SolveError> {
        let (residual, distortion) = match &self.model {
            None => {
                // relative_residual(s, gains, pose), with Ŝ computed once.
                let s_hat = crate::signal_matrix(&self.gains, &pose);
                (
                    scaled_residual(s, &s_hat),
                    distortion(s, &s_hat, self.noise.sigma_for(s)),
                )
            }
            Some(m) => match FieldModel::signals(m, &pose) {
                Some(s_hat) => (
                    scaled_residual(s, &s_hat),
                    distortion(s, &s_hat, self.noise.sigma_for(s)),
                ),
                None => (f64::NAN, None),
            },
        };
        validate(&pose, residual, uncertainty.as_ref())?;
        // Only a valid record moves the continuity state (`auto` hemisphere).
        self.previous = Some(pose);
        Ok(Solved {
            pose,
            residual,
            uncertainty,
            distortion,
            distorted: distortion.is_some_and(|d| d > self.distortion_threshold),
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

    /// Regression (issue 13): the bitwise largest magnitude is nalgebra's `amax`, bit
    /// for bit, with signed zeros, subnormals, infinities and NaN among the elements.
    #[test]
    fn issue13_max_abs_is_amax() {
        let specials = [
            0.0,
            -0.0,
            5e-324,
            -1e-300,
            1.0,
            -2.5,
            f64::MAX,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
        ];
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        for case in 0..20_000 {
            let m = Matrix3::from_fn(|_, _| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                if case % 2 == 0 {
                    specials[(state % specials.len() as u64) as usize]
                } else {
                    f64::from_bits(state)
                }
            });
            let (ours, theirs) = (max_abs(&m), m.amax());
            assert!(
                ours.to_bits() == theirs.to_bits() || (ours.is_nan() && theirs.is_nan()),
                "{m}"
            );
        }
    }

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

    /// Issue 10 item 9: matrices scaled far out of range gave r_m of 3e99 m or 1e-102 m
    /// with a NaN residual; now every record is a finite, physical pose or an error.
    #[test]
    fn issue10_out_of_range_poses_are_errors() {
        let gains = GainMatrix::paper_simulation();
        let truth = Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.3, 30.0, 45.0),
            EulerAngles::from_degrees(10.0, 30.0, 45.0),
        );
        let s = signal_matrix(&gains, &truth);
        let mut mixed = Matrix3::from_element(1e308);
        mixed[(0, 0)] = -1e308;
        mixed[(1, 1)] = -1e308;
        mixed[(2, 0)] = -1e308;
        let trackers = [
            Tracker::new(gains, HemisphereMode::default()).with_method(Method::ClosedForm),
            Tracker::new(gains, HemisphereMode::default()).with_method(Method::Refined),
            Tracker::new(gains, HemisphereMode::default()).with_model(CoilModel::ideal(gains)),
        ];
        for tracker in trackers {
            for exp in (-300..=300).step_by(5) {
                let scale = 10f64.powi(exp);
                for m in [s * scale, mixed * scale.min(1.0)] {
                    let mut t = tracker.clone();
                    if let Ok(r) = t.solve(&m) {
                        let d = r.pose.position_m.norm();
                        assert!(
                            (MIN_DISTANCE_M..=MAX_DISTANCE_M).contains(&d),
                            "scale 1e{exp}: {d} m"
                        );
                        assert!(r.residual.is_finite(), "scale 1e{exp}");
                    }
                }
            }
            for scale in [1e-300, 1e-30, 1e30, 1e300] {
                let mut t = tracker.clone();
                let r = t.solve(&(s * scale));
                assert!(
                    matches!(
                        r,
                        Err(SolveError::DistanceOutOfRange { .. } | SolveError::OutOfRange { .. })
                    ),
                    "scale {scale:e}: {r:?}"
                );
            }
            // The paper's station itself still solves at its true distance.
            let mut t = tracker.clone();
            assert!((t.solve(&s).unwrap().pose.position_m.norm() - 0.3).abs() < 1e-9);
            let mut t = tracker.clone();
            assert!(t.solve(&mixed).is_err(), "the ±1e308 matrix");
        }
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
