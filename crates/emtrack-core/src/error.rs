//! Error types of the core: small enums, no allocation.

/// Why a gain matrix was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum GainError {
    /// An element is NaN or infinite.
    #[error("gain G[{row}][{col}] is not finite")]
    NonFinite {
        /// Receiver axis.
        row: usize,
        /// Transmitter axis.
        col: usize,
    },
    /// An element is zero: the pair would carry no signal, and `S ⊘ G` is undefined.
    #[error("gain G[{row}][{col}] is zero")]
    Zero {
        /// Receiver axis.
        row: usize,
        /// Transmitter axis.
        col: usize,
    },
    /// A hardware parameter (turns, area, current, frequency, amplifier gain) is not a
    /// finite positive number.
    #[error("hardware parameter {name} of axis {axis} must be finite and positive")]
    Hardware {
        /// Which parameter.
        name: &'static str,
        /// Axis 0, 1, 2 for x, y, z.
        axis: usize,
    },
}

/// Why a signal matrix could not be turned into a pose.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// An element of `S` is NaN or infinite.
    #[error("signal S[{row}][{col}] is not finite")]
    NonFinite {
        /// Receiver axis.
        row: usize,
        /// Transmitter axis.
        col: usize,
    },
    /// All nine signals are zero: no field was received.
    #[error("signal matrix is all zeros (no field received)")]
    ZeroSignal,
    /// `det(S ⊘ G)` is (nearly) zero: a dead or saturated coil, not a dipole field.
    #[error(
        "signal matrix is rank-deficient (normalized determinant {normalized_det:.3e}, 1 for a dipole field): a dead or disconnected coil?"
    )]
    RankDeficient {
        /// `det(F)·R⁹/2`, which is exactly 1 for noise-free dipole data.
        normalized_det: f64,
    },
    /// `det P < 0`: the matrix has the wrong overall sign (a reversed coil or a lost sign).
    #[error(
        "signal matrix has the wrong sign (det P < 0, normalized determinant {normalized_det:.3e}): reversed coil polarity or a global sign flip"
    )]
    ImproperRotation {
        /// `det(F)·R⁹/2`, which is exactly 1 for noise-free dipole data.
        normalized_det: f64,
    },
    /// `SᵀS` has no distinct largest eigenvalue, so no pointing vector (eq. 10–12).
    #[error("signal matrix is not a dipole field: (S⊘G)ᵀ(S⊘G) has no distinct largest eigenvalue")]
    NotADipoleField,
    /// The distance is not representable (overflow or underflow of the signal scale).
    #[error("distance is out of the range of f64 (signal scale {scale:.3e})")]
    OutOfRange {
        /// Largest `|S ⊘ G|` element.
        scale: f64,
    },
    /// The solved distance lies outside the physical range of a tracker,
    /// [`MIN_DISTANCE_M`](crate::tracker::MIN_DISTANCE_M) to
    /// [`MAX_DISTANCE_M`](crate::tracker::MAX_DISTANCE_M): the signals and the gains
    /// disagree by many orders of magnitude (wrong units, wrong gains, or a corrupt record).
    #[error(
        "distance {distance_m:.3e} m is outside the physical range {min} m to {max} m: signals and gains disagree by orders of magnitude (wrong gains or units?)",
        min = crate::tracker::MIN_DISTANCE_M,
        max = crate::tracker::MAX_DISTANCE_M
    )]
    DistanceOutOfRange {
        /// The distance the closed form found, metres.
        distance_m: f64,
    },
    /// A solved quantity is NaN or infinite (an overflow inside the solver or the model).
    #[error("the solution is not finite ({what} overflowed)")]
    NonFiniteResult {
        /// Which quantity: "pose", "residual", "position_std_m" or "attitude_std_rad".
        what: &'static str,
    },
    /// The forward model could not be evaluated at the start pose (a receiver point on
    /// a transmitter coil, or a non-finite prediction).
    #[error("the forward model is undefined at this pose (receiver on a transmitter coil?)")]
    ModelUndefined,
    /// No start led to a pose that fits: the best refinement inside the calibrated
    /// workspace leaves this relative misfit `‖S − Ŝ‖/‖S‖`.
    #[error(
        "no pose fits: the best fit in the calibrated workspace leaves a relative residual of {residual:.3} (a field the model does not describe, or a sensor outside the workspace)"
    )]
    NotConverged {
        /// The best relative misfit found.
        residual: f64,
    },
    /// Every fit found lies outside the calibrated workspace of the model.
    #[error("no pose inside the calibrated workspace fits these signals")]
    OutsideWorkspace,
}
