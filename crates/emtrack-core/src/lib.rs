//! # emtrack-core
//!
//! The `no_std` core of emtrack: the magnetic-dipole model of a six-degree-of-freedom
//! electromagnetic tracker with per-axis (anisotropic) gains, and its closed-form
//! location and orientation solver.
//!
//! Everything here follows *the paper* ("Study on Six Degree-of-Freedom Electromagnetic
//! Tracking System", Yin, Wang, Shen, Yang) with the conventions of emtrack's docs/reference.md §1:
//!
//! * `S[r][t]` is the amplitude on receiver axis `r` while transmitter axis `t` is driven;
//! * `S = −G ∘ (P·M)/R³` with `M = I − 3uuᵀ` and `G[r][t] = K_r C_t` (eq. 1–6);
//! * `P` (here `sensor_from_transmitter`) maps transmitter-frame vectors into the sensor
//!   frame; the sensor's *attitude* is `Pᵀ`.
//!
//! Angles are radians and distances metres throughout the API.
//!
//! Beyond the paper ([`coils`], [`field`], [`forward`]): characterized coils with their
//! own gains, axes, centres and finite sizes ([`CoilModel`]; the exact field of a
//! circular loop from Carlson's elliptic integrals, [`elliptic`]), refinement that is
//! exact for such a model ([`Refine::solve_model`], [`Tracker::with_model`]), and a
//! distortion indicator on every solved record ([`distortion`]).
//!
//! ```
//! use emtrack_core::{closed_form, signal_matrix, EulerAngles, GainMatrix, Hemisphere, Pose,
//!                    SphericalPosition};
//!
//! let gains = GainMatrix::paper_simulation(); // the paper's Table 1
//! let truth = Pose::from_spherical_euler(
//!     SphericalPosition::from_degrees(0.30, 30.0, 45.0),
//!     EulerAngles::from_degrees(10.0, 30.0, 45.0),
//! );
//! let s = signal_matrix(&gains, &truth);
//! let pose = closed_form(&s, &gains, &Hemisphere::PLUS_X).unwrap();
//! assert!((pose.position_m - truth.position_m).norm() < 1e-12);
//! assert!(pose.attitude_error_rad(&truth) < 1e-12);
//! ```
#![no_std]
// `unsafe` only in `dispatch` (calls of `#[target_feature]` copies after detection).
#![deny(unsafe_code)]
#![warn(missing_docs)]

#[cfg(any(test, feature = "std"))]
extern crate std;

pub mod angle;
pub mod calibration;
pub mod coil_field;
pub mod coil_jacobian;
pub mod coils;
pub mod device_name;
mod dispatch;
/// The instruction-set level of the runtime-dispatched kernels (AVX-512 or AVX2 where
/// the machine has it, unless `EMTRACK_SIMD=portable` or `avx2`), detected once; the
/// DSP crate uses it too.
#[doc(hidden)]
pub use dispatch::{Level as SimdLevel, detected as simd_level};
pub mod elliptic;
pub mod error;
pub mod field;
pub mod field_gradient;
pub mod filter;
pub mod forward;
pub mod gains;
pub mod hardware;
pub mod hemisphere;
pub mod lab_frame;
mod lanes;
pub mod math;
pub mod model;
pub mod multipole;
pub mod pivot_motion;
pub mod pose;
pub mod receiver_rule;
pub mod solver;
pub mod status;
pub mod tool;
pub mod tracker;
pub mod winding;

pub use coils::{Coil, CoilError, CoilModel, CoilShape, Sphere};
pub use device_name::{DeviceName, NameError};
pub use error::{GainError, SolveError};
pub use filter::{FilterConfig, FilterKind, PoseFilter};
pub use forward::{DipoleModel, FieldModel, central_difference_jacobian};
pub use gains::GainMatrix;
pub use hardware::{Hardware, ReceiverCoil, TransmitterCoil};
pub use hemisphere::Hemisphere;
pub use lab_frame::LabFrame;
pub use model::{coupling_matrix, location_matrix, relative_residual, signal_matrix};
pub use pivot_motion::{PivotMotion, PivotPoses, pivot_trajectory};
pub use pose::{EulerAngles, Pose, SphericalPosition};
pub use solver::{
    ClosedForm, CramerRao, EigenvalueChoice, Refine, Refined, closed_form, closed_form_batch,
    nearest_rotation,
};
pub use status::{Reading, SensorStatus, StatusRules, classify};
pub use tool::{SensorSample, Tool, ToolTransform, TransformKind, frame_transforms};
pub use tracker::{
    ColumnsError, DEFAULT_DISTORTION_THRESHOLD, HemisphereMode, MAX_DISTANCE_M, MIN_DISTANCE_M,
    Method, NoiseLevel, PoseColumns, Solved, Tracker, Uncertainty, distortion,
};

/// Re-export of the nalgebra version the core is built against.
pub use nalgebra;

/// The workspace README's Rust examples, run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../../../README.md")]
pub struct ReadmeDoctests;
