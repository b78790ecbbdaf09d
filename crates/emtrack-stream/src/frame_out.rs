//! From the tracker's solution to the output frame: the polynomial correction of a coil
//! file (`[correction]`, [`crate::correction`]) and then, optionally, the stage frame
//! (`stage_from_mover`, the frames `calibrate stage` fits) or the lab frame
//! (`lab_from_tracker` of a registration, or the transmitter offset).

use emtrack_core::calibration::StageFrames;
use emtrack_core::{LabFrame, Pose, Solved};

use crate::correction::Correction;

/// Converts solved records to the output: the polynomial correction (if any), then the
/// output frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrameOut {
    /// The stage frames for `--output-frame stage`.
    pub stage: Option<StageFrames>,
    /// The `[correction]` of the coil file.
    pub correction: Option<Correction>,
    /// The lab frame for `--output-frame lab`.
    pub lab: Option<LabFrame>,
}

impl FrameOut {
    /// The record in the output frame: in the stage frame the pose is the mover's and
    /// the transmitter-frame uncertainty is dropped.
    pub fn solved(&self, s: &Solved) -> Solved {
        let mut out = *s;
        if let Some(c) = &self.correction {
            out.pose = c.apply(&out.pose);
        }
        if let Some(f) = &self.stage {
            out.pose = f.stage_pose(&out.pose);
            out.uncertainty = None;
        }
        if let Some(l) = &self.lab {
            out = l.solved(&out);
        }
        out
    }

    /// A pose in the output frame.
    pub fn pose(&self, p: &Pose) -> Pose {
        let p = self.correction.as_ref().map_or(*p, |c| c.apply(p));
        let p = self.stage.as_ref().map_or(p, |f| f.stage_pose(&p));
        self.lab.as_ref().map_or(p, |l| l.pose(&p))
    }
}
