//! `--record FILE.igs.mha|FILE.seq.nrrd`: every frame's transforms with their statuses
//! into a PLUS sequence file, written incrementally (emtrack-io's
//! [`SequenceWriter`]: a recording stopped at any moment is a valid file).

use std::path::Path;

use emtrack_io::sequence::{SeqFrame, SeqTransform, SequenceFormat, SequenceWriter};

use crate::StreamError;
use emtrack_core::SensorStatus;

use crate::igtl::FrameTransform;

/// A recording in progress.
pub struct Recorder {
    writer: SequenceWriter,
}

impl Recorder {
    /// Creates the file; its form follows the name (`….mha` MetaIO, `….nrrd` NRRD with
    /// raw data); any other name is a usage error.
    pub fn create(path: &Path) -> Result<Self, StreamError> {
        let format = SequenceFormat::from_path(path).ok_or_else(|| {
            StreamError::Usage(format!(
                "--record {}: name the file FILE.igs.mha (MetaIO) or FILE.seq.nrrd (NRRD)",
                path.display()
            ))
        })?;
        Ok(Self {
            writer: SequenceWriter::create(path, format)?,
        })
    }

    /// Records a frame: `frame_number` (PLUS's `FrameNumber`), `t_s` (`Timestamp` and
    /// `UnfilteredTimestamp`, seconds), every transform as `<Device>Transform` (the
    /// attitude and millimetres) with `<Device>TransformStatus` `OK`, or `INVALID` for
    /// every other status (PLUS's two values; a transform without a pose is written as
    /// the identity), and `ImageStatus = INVALID`.
    pub fn record(
        &mut self,
        frame_number: u64,
        t_s: f64,
        transforms: &[FrameTransform],
    ) -> Result<(), StreamError> {
        let frame = SeqFrame {
            index: 0,
            frame_number: Some(i64::try_from(frame_number).unwrap_or(i64::MAX)),
            timestamp_s: t_s,
            unfiltered_timestamp_s: Some(t_s),
            transforms: transforms
                .iter()
                .map(|t| {
                    SeqTransform::from_pose(
                        t.device.clone(),
                        t.pose.as_ref(),
                        t.status == SensorStatus::Ok,
                    )
                })
                .collect(),
            image_status: Some("INVALID".into()),
            fields: Vec::new(),
        };
        Ok(self.writer.write_frame(&frame)?)
    }

    /// Frames recorded so far.
    pub fn frames(&self) -> u64 {
        self.writer.frames()
    }

    /// The file's name.
    pub fn path(&self) -> &str {
        self.writer.path()
    }

    /// Writes what is pending and closes the file; the number of frames.
    pub fn finish(self) -> Result<u64, StreamError> {
        Ok(self.writer.finish()?)
    }
}
