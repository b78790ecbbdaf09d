//! Calibration: measuring the gains `G[r][t] = K_r C_t` (and the transmitter's offset in
//! the lab frame) from signal matrices at known places.
//!
//! * [`three_point`]: the paper's method (eq. 18–20): three matrices at `P0 = (0, b, 0)`,
//!   `P1 = (a, b, 0)`, `P2 = (−a, b, 0)` of the lab frame with the sensor aligned to the
//!   lab axes; gives all nine gains and the offset `Δ`.
//! * [`PointsFit`]: least squares from any number of known poses: the full 3×3 gain
//!   matrix (linear), the rank-one `K Cᵀ` form, optionally with an unknown offset.
//! * [`CoilFit`]: characterization from known poses: the gains and every coil's centre
//!   and axis of a [`crate::CoilModel`] (39 unknowns).
//! * [`pivot_calibration`]: a tool's tip offset from poses pivoting about a fixed
//!   point ([`PivotSweep`] samples such poses evenly over a cone; [`crate::PivotMotion`] is the demo's motion in time).
//! * [`register_points`]: paired-point rigid registration (`lab_from_tracker`) with its
//!   fiducial registration errors.
//! * [`StageFit`]: the same jointly with the two unknown frames of a motion stage
//!   (`stage_from_transmitter`, `mover_from_sensor`), from the mover's poses.
//!
//! Everything is fixed-size and allocation-free: the normal equations (at most 39×39)
//! are accumulated over a slice of observations.
//!
//! With the sensor at `p` (transmitter frame) and orientation `P`, the gain-free
//! coupling is `F(p) = P·D(p)`, `D(p) = 3ppᵀ/|p|⁵ − I/|p|³` (= `−P·M/R³`), and
//! `S = G ∘ F`. A lab position `q` with the transmitter centre at `Δ` is `p = q − Δ`
//! (the transmitter's axes are the lab's).
//!
//! # Reference
//! The paper, eq. 1–6 (model) and eq. 18–20 (three known points).

// `!(x > 0.0)` is meant: it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

mod coil_fit;
mod least_squares;
mod pivot;
mod registration;
mod stage_fit;
mod three_point;

pub use coil_fit::{
    ANGLE_STEP_RAD, CENTRE_STEP_M, COIL_FIT_UNKNOWNS, CoilFit, CoilFitResult, axis_tangents,
};
pub use least_squares::{
    FitResult, GainModel, Observation, Param, PointsFit, Weighting, coupling_gradient,
    offset_estimate, point_residual,
};
pub use pivot::{
    DEFAULT_MIN_SWING_RAD, MIN_PIVOT_POSES, PivotError, PivotResult, PivotSweep, SensorDirection,
    pivot_calibration, pivot_sweep,
};
pub use registration::{
    MIN_OFF_LINE_RATIO, PointSet, Registration, RegistrationError, register_points,
};
pub use stage_fit::{
    STAGE_FIT_PARAMS, STAGE_FIT_UNKNOWNS, StageFit, StageFitResult, StageFrames, StageObservation,
    UNDETERMINED_INFLATION, gauge_fixed, stage_param, stage_residual,
};
pub use three_point::{
    OffsetZSign, ThreePointError, ThreePointResult, ThreePointSetup, three_point,
    three_point_closed_form, three_point_observations, three_point_signals,
};

/// Why a least-squares calibration was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Fewer points than the model needs.
    #[error(
        "{points} point(s) give {} numbers, but the {model} fit has {unknowns} unknowns and needs at least {needed} points",
        9 * points
    )]
    TooFewPoints {
        /// Points given.
        points: usize,
        /// Points needed.
        needed: usize,
        /// Unknowns of the model.
        unknowns: usize,
        /// The model's name.
        model: &'static str,
    },
    /// A number of an observation is NaN or infinite.
    #[error("point {point}: {what} is not finite")]
    NonFinite {
        /// 0-based index of the observation.
        point: usize,
        /// Which number.
        what: &'static str,
    },
    /// All nine signals of an observation are zero.
    #[error("point {point}: the signal matrix is all zeros")]
    ZeroSignal {
        /// 0-based index of the observation.
        point: usize,
    },
    /// A position is at (or too near) the transmitter centre, where the model is singular.
    #[error("point {point}: the sensor is at the transmitter centre (|p| = 0)")]
    AtCentre {
        /// 0-based index of the observation.
        point: usize,
    },
    /// The observations carry no information on a parameter: every coupling that
    /// would measure it vanishes, or the points are repeated.
    #[error(
        "the points do not determine {param} (normal equations singular, reciprocal condition {rcond:.1e}): repeated or too symmetric poses?"
    )]
    Undetermined {
        /// The worst-determined parameter.
        param: Param,
        /// Reciprocal condition number of the diagonally scaled normal equations.
        rcond: f64,
    },
    /// Gauss–Newton did not converge to finite parameters.
    #[error("the fit did not converge (cost {cost:.3e} after {iterations} iterations)")]
    NotConverged {
        /// Final cost.
        cost: f64,
        /// Iterations run.
        iterations: usize,
    },
}
