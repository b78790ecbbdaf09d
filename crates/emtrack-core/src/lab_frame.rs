//! The lab output frame: poses written in a frame other than the transmitter's, given
//! by the rigid transform `lab_from_transmitter` — from a paired-point registration
//! ([`crate::calibration::register_points`]: `lab_from_tracker`, the tracker frame
//! being the transmitter frame), or, the simplest such frame, from the calibration
//! file's `transmitter_offset_m`: the transmitter centre `Δ` in the lab frame, with the
//! transmitter's axes parallel to the lab's (the paper's three-point setup, eq. 18–20),
//! so that a lab position is `q = p + Δ` and the attitude is unchanged.
//!
//! A pose `(p, A)` (position, attitude `A = Pᵀ = transmitter_from_sensor`) becomes
//! `(R p + t, R A)` with `lab_from_transmitter = (R, t)`.
//!
//! # Reference
//! The paper, eq. 18–20 (the offset `Δ`); docs/reference.md §3 (`--output-frame lab`).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::{Pose, Solved};

/// The transform from the transmitter frame to the lab frame of the output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabFrame {
    /// `x_lab = R x_transmitter + t`.
    pub lab_from_transmitter: Isometry3<f64>,
}

impl LabFrame {
    /// A lab frame from a registration's `lab_from_tracker`.
    pub fn new(lab_from_transmitter: Isometry3<f64>) -> Self {
        Self {
            lab_from_transmitter,
        }
    }

    /// The lab frame of `transmitter_offset_m`: the transmitter centre at `offset_m` in
    /// the lab, axes parallel (module docs).
    pub fn from_transmitter_offset(offset_m: Vector3<f64>) -> Self {
        Self::new(Isometry3::from_parts(
            Translation3::from(offset_m),
            UnitQuaternion::identity(),
        ))
    }

    /// Whether the lab's axes are the transmitter's (a pure translation).
    pub fn is_translation(&self) -> bool {
        self.lab_from_transmitter.rotation.angle() == 0.0
    }

    /// A pose in the lab frame.
    pub fn pose(&self, pose: &Pose) -> Pose {
        let f = &self.lab_from_transmitter;
        let position_m = (f * Point3::from(pose.position_m)).coords;
        let attitude = f.rotation.to_rotation_matrix() * pose.transmitter_from_sensor();
        Pose::new(position_m, attitude.inverse())
    }

    /// A solved record in the lab frame. Its per-axis uncertainty is kept when the lab's
    /// axes are the transmitter's and dropped otherwise (the axes it refers to are gone).
    pub fn solved(&self, solved: &Solved) -> Solved {
        let mut out = *solved;
        out.pose = self.pose(&solved.pose);
        if !self.is_translation() {
            out.uncertainty = None;
        }
        out
    }
}
