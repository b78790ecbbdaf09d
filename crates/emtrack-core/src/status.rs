//! The status of a sensor in one frame: OK, MISSING, OUT_OF_VOLUME or DISTORTED,
//! classified from the frame's signal matrix and the tracker's result, the way NDI's
//! port status and PLUS's tool status are used by navigation software.
//!
//! **Precedence** (the first that applies wins, [`classify`]):
//! 1. `Missing` — no usable signal: a receiver channel is silent (a row of `S` at the
//!    noise floor, or far below the other rows, see [`StatusRules`]), or the solve
//!    failed for a reason that means no field (all zeros, a non-finite signal, a
//!    rank-deficient matrix: a dead coil). No pose.
//! 2. `OutOfVolume` — the pose lies outside the calibrated workspace
//!    ([`Workspace`]; the pose is kept, flagged), or the solve found no pose inside it
//!    ([`SolveError::OutsideWorkspace`]), or the distance is outside the physical
//!    range ([`SolveError::DistanceOutOfRange`], [`SolveError::OutOfRange`]).
//! 3. `Distorted` — the distortion indicator exceeds the tracker's threshold
//!    ([`Solved::distorted`]; the pose is kept, flagged), or the field is not one the
//!    model explains (no fit, not a dipole field, a reversed sign: no pose).
//! 4. `Ok`.
//!
//! A signal failure comes first because nothing after it is meaningful (a pose from a
//! dead channel may well look inside the workspace); leaving the workspace comes before
//! distortion because outside it the model is not calibrated, so its misfit says
//! nothing about metal nearby.
//!
//! **Mapping** ([`SensorStatus::name`], [`SensorStatus::igtl_status_code`],
//! [`SensorStatus::transform_valid`]):
//!
//! | status | records, OpenIGTLink `TransformStatus` | PLUS `ToolStatus` | `TransformValid` | OpenIGTLink STATUS code | NDI port status |
//! | --- | --- | --- | --- | --- | --- |
//! | `Ok` | `OK` | `TOOL_OK` | true | 1 `OK` | enabled, tool in port, no flag |
//! | `Missing` | `MISSING` | `TOOL_MISSING` | false | 16 `NOT_PRESENT` | transform `MISSING` (handle status 2) |
//! | `OutOfVolume` | `OUT_OF_VOLUME` | `TOOL_OUT_OF_VOLUME` | false | 8 `OVERFLOW` ("can't be reached") | `OUT_OF_VOLUME` (0x40) |
//! | `Distorted` | `DISTORTED` | — (IGSIO reads it as `TOOL_UNKNOWN`) | false | 2 `UNKNOWN_ERROR`, error name `DISTORTED` | disturbance detected |
//!
//! `OK`, `MISSING` and `OUT_OF_VOLUME` are IGSIO's own strings
//! (`igsioCommon::ConvertToolStatusToString`), so a PLUS or 3D Slicer client reads
//! them as it reads PLUS's; PLUS has no distortion status, and `DISTORTED` parses
//! there as unknown, never as valid.
//!
//! # Reference
//! PLUS `vtkPlusIgtlMessageCommon::PackTransformMessage` (metadata `TransformStatus`
//! and `TransformValid`); IGSIO `igsioCommon.h` (`ToolStatus`: `TOOL_OK`,
//! `TOOL_MISSING`, `TOOL_OUT_OF_VIEW`, `TOOL_OUT_OF_VOLUME`, …) and
//! `igsioCommon::ConvertToolStatusToString`; PLUS `vtkPlusNDITracker.cxx` (NDI port
//! status → `TOOL_MISSING` / `TOOL_OUT_OF_VOLUME`); ndicapi `ndicapi.h`
//! (`NDI_OUT_OF_VOLUME` 0x40, `NDI_MISSING` 2); OpenIGTLink `igtl_status.h`
//! (`IGTL_STATUS_NOT_PRESENT` 16, `IGTL_STATUS_OVERFLOW` 8,
//! `IGTL_STATUS_UNKNOWN_ERROR` 2).

use nalgebra::Matrix3;

use crate::solver::Workspace;
use crate::{GainMatrix, Pose, SolveError, Solved};

/// The status of one sensor in one frame, ordered by precedence (`Ok` < `Distorted` <
/// `OutOfVolume` < `Missing`), so that [`SensorStatus::combine`] is the maximum.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub enum SensorStatus {
    /// A valid pose.
    #[default]
    Ok,
    /// A pose that the model does not explain well (metal nearby), or no pose because
    /// the field is not one the model describes.
    Distorted,
    /// Outside the calibrated workspace.
    OutOfVolume,
    /// No usable signal (a silent channel, an unplugged sensor).
    Missing,
}

impl SensorStatus {
    /// Every status, in precedence order.
    pub const ALL: [Self; 4] = [Self::Ok, Self::Distorted, Self::OutOfVolume, Self::Missing];

    /// The name in records (`"status"`) and in OpenIGTLink's `TransformStatus`
    /// metadata: `OK`, `MISSING`, `OUT_OF_VOLUME`, `DISTORTED`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Ok => "OK",
            Self::Missing => "MISSING",
            Self::OutOfVolume => "OUT_OF_VOLUME",
            Self::Distorted => "DISTORTED",
        }
    }

    /// The status of that name (exact, upper case), the inverse of [`Self::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// PLUS's `TransformValid`: only `Ok` is valid.
    pub fn transform_valid(self) -> bool {
        self == Self::Ok
    }

    /// The OpenIGTLink STATUS code (`igtl_status.h`): 1 OK, 16 NOT_PRESENT, 8
    /// OVERFLOW, 2 UNKNOWN_ERROR (module docs).
    pub fn igtl_status_code(self) -> u16 {
        match self {
            Self::Ok => 1,
            Self::Missing => 16,
            Self::OutOfVolume => 8,
            Self::Distorted => 2,
        }
    }

    /// The status of a transform that involves both sensors (a tool relative to the
    /// reference): `Ok` only when both are, else the one of higher precedence.
    pub fn combine(self, other: Self) -> Self {
        self.max(other)
    }
}

impl core::fmt::Display for SensorStatus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// The thresholds of [`classify`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusRules {
    /// The noise of one element of `S` (signal units), if known (`--noise-sigma` as an
    /// absolute level, or the quadrature part of a capture). Without it only the
    /// relative test finds a silent channel.
    pub noise_sigma: Option<f64>,
    /// A receiver row whose largest `|S[r][t]|` is below `silent_factor · noise_sigma`
    /// is silent: pure noise exceeds 5σ in one of three elements with probability
    /// 1.7·10⁻⁶.
    pub silent_factor: f64,
    /// A receiver row whose norm in `S ⊘ G` is below `dead_row_ratio` times the largest
    /// row's is silent, with no noise level needed. For a dipole field every row of
    /// `S ⊘ G = −P·M/R³` has a norm between `1/R³` and `2/R³` (`‖p_rᵀ M‖` with a unit
    /// sensor axis `p_r` and `M = I − 3uuᵀ`, whose singular values are 1, 1, 2), so the
    /// ratio of two rows is at least ½; 0.05 leaves a factor of 10 for coils that are
    /// not ideal.
    pub dead_row_ratio: f64,
    /// The calibrated workspace (transmitter frame), if any: a pose outside it is
    /// `OutOfVolume`. [`StatusRules::for_tracker`] takes the tracker's.
    pub workspace: Option<Workspace>,
}

impl Default for StatusRules {
    fn default() -> Self {
        Self {
            noise_sigma: None,
            silent_factor: 5.0,
            dead_row_ratio: 0.05,
            workspace: None,
        }
    }
}

impl StatusRules {
    /// The default rules with the tracker's calibrated workspace.
    pub fn for_tracker(tracker: &crate::Tracker) -> Self {
        Self {
            workspace: tracker.workspace().copied(),
            ..Self::default()
        }
    }

    /// The same with a noise level (σ of one element of `S`, signal units); a value
    /// that is not finite and positive is ignored.
    pub fn with_noise_sigma(mut self, sigma: f64) -> Self {
        self.noise_sigma = (sigma.is_finite() && sigma > 0.0).then_some(sigma);
        self
    }

    /// The same with a workspace.
    pub fn with_workspace(mut self, workspace: Workspace) -> Self {
        self.workspace = Some(workspace);
        self
    }

    /// Which receiver rows of `s` are silent (the two tests of the field docs).
    pub fn silent_rows(&self, s: &Matrix3<f64>, gains: &GainMatrix) -> [bool; 3] {
        let mut silent = [false; 3];
        if let Some(sigma) = self.noise_sigma {
            for (r, flag) in silent.iter_mut().enumerate() {
                let peak = s.row(r).amax();
                // NaN compares false: a non-finite row is not "silent" here (the solve
                // reports it).
                *flag = peak < self.silent_factor * sigma;
            }
        }
        let f = s.component_div(gains.matrix());
        let norms = [f.row(0).norm(), f.row(1).norm(), f.row(2).norm()];
        let largest = norms.iter().copied().fold(0.0, f64::max);
        if largest > 0.0 && largest.is_finite() {
            for (flag, n) in silent.iter_mut().zip(norms) {
                *flag |= n < self.dead_row_ratio * largest;
            }
        }
        silent
    }
}

/// One sensor's frame, classified: the status, the pose where there is one (kept for
/// `OutOfVolume` and `Distorted` so that a client can show it flagged; `None` for
/// `Missing` and where the solve failed) and which receiver rows were silent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// The status.
    pub status: SensorStatus,
    /// The pose, if any.
    pub pose: Option<Pose>,
    /// Receiver rows x, y, z found silent.
    pub silent_rows: [bool; 3],
}

/// The status a solve error stands for (the module docs' precedence).
pub fn status_of_error(e: &SolveError) -> SensorStatus {
    match e {
        SolveError::NonFinite { .. }
        | SolveError::ZeroSignal
        | SolveError::RankDeficient { .. } => SensorStatus::Missing,
        SolveError::OutsideWorkspace
        | SolveError::DistanceOutOfRange { .. }
        | SolveError::OutOfRange { .. } => SensorStatus::OutOfVolume,
        SolveError::ImproperRotation { .. }
        | SolveError::NotADipoleField
        | SolveError::NotConverged { .. }
        | SolveError::ModelUndefined
        | SolveError::NonFiniteResult { .. } => SensorStatus::Distorted,
    }
}

/// Classifies one sensor's frame from its signal matrix `s`, the gains it was solved
/// with and the tracker's result (module docs: precedence Missing, OutOfVolume,
/// Distorted, Ok).
pub fn classify(
    s: &Matrix3<f64>,
    gains: &GainMatrix,
    result: &Result<Solved, SolveError>,
    rules: &StatusRules,
) -> Reading {
    let silent_rows = rules.silent_rows(s, gains);
    let missing = Reading {
        status: SensorStatus::Missing,
        pose: None,
        silent_rows,
    };
    if silent_rows.iter().any(|&x| x) {
        return missing;
    }
    let solved = match result {
        Ok(solved) => solved,
        Err(e) => {
            return Reading {
                status: status_of_error(e),
                pose: None,
                silent_rows,
            };
        }
    };
    let outside = rules
        .workspace
        .as_ref()
        .is_some_and(|w| !w.contains(&solved.pose.position_m));
    let status = if outside {
        SensorStatus::OutOfVolume
    } else if solved.distorted {
        SensorStatus::Distorted
    } else {
        SensorStatus::Ok
    };
    Reading {
        status,
        pose: Some(solved.pose),
        silent_rows,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn precedence_is_the_order_and_combine_is_the_worse() {
        use SensorStatus::*;
        assert!(Ok < Distorted && Distorted < OutOfVolume && OutOfVolume < Missing);
        for a in SensorStatus::ALL {
            assert_eq!(a.combine(Ok), a);
            assert_eq!(Ok.combine(a), a);
            assert_eq!(a.combine(Missing), Missing);
            assert_eq!(SensorStatus::from_name(a.name()), Some(a));
            assert_eq!(a.transform_valid(), a == Ok);
        }
        assert_eq!(Distorted.combine(OutOfVolume), OutOfVolume);
        assert_eq!(SensorStatus::from_name("ok"), None);
    }

    #[test]
    fn every_solve_error_has_a_status() {
        let cases = [
            (SolveError::ZeroSignal, SensorStatus::Missing),
            (
                SolveError::NonFinite { row: 0, col: 1 },
                SensorStatus::Missing,
            ),
            (
                SolveError::RankDeficient {
                    normalized_det: 1e-9,
                },
                SensorStatus::Missing,
            ),
            (SolveError::OutsideWorkspace, SensorStatus::OutOfVolume),
            (
                SolveError::DistanceOutOfRange { distance_m: 5e3 },
                SensorStatus::OutOfVolume,
            ),
            (
                SolveError::NotConverged { residual: 0.4 },
                SensorStatus::Distorted,
            ),
            (SolveError::NotADipoleField, SensorStatus::Distorted),
        ];
        for (e, s) in cases {
            assert_eq!(status_of_error(&e), s, "{e:?}");
        }
    }
}
