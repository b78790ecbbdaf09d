//! One sensor's result for one signal matrix: the solution (or why there is none), and
//! for a classified sensor its status and silent channels; and the record it gives.

use std::sync::Arc;

use emtrack_core::{Pose, SensorStatus, SolveError, Solved};
use emtrack_io::{PoseRecord, PoseWriter};

/// One sensor's result for one signal matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorPose {
    /// The sensor's name (`None`: the unnamed sensor).
    pub sensor: Option<Arc<str>>,
    /// The solution in the sensor's output frame, or why there is none.
    pub solved: Result<Solved, SolveError>,
    /// The status, for a classified sensor ([`SensorSpec::rules`]).
    pub status: Option<SensorStatus>,
    /// Capture channels found silent (a `MISSING` sensor's dead receivers).
    pub silent_channels: Vec<usize>,
}

impl SensorPose {
    /// The pose, if solved and not `MISSING` (a pose from silent channels means
    /// nothing).
    pub fn pose(&self) -> Option<Pose> {
        if self.status == Some(SensorStatus::Missing) {
            return None;
        }
        self.solved.as_ref().ok().map(|s| s.pose)
    }

    /// Why a `MISSING` sensor has no pose: the silent channels, or the solve's error.
    pub fn missing_reason(&self) -> Option<String> {
        if self.status != Some(SensorStatus::Missing) {
            return None;
        }
        Some(match (&self.solved, &self.silent_channels[..]) {
            (_, [c]) => format!("no signal on receiver channel {c}"),
            (_, [cs @ .., last]) if !cs.is_empty() => {
                let list: Vec<String> = cs.iter().map(usize::to_string).collect();
                format!(
                    "no signal on receiver channels {} and {last}",
                    list.join(", ")
                )
            }
            (Err(e), _) => e.to_string(),
            (Ok(_), _) => "no usable signal".to_string(),
        })
    }

    /// The output record: the pose fields or `"error"`, `"sensor"` when named and
    /// `"status"` when classified. A `MISSING` sensor's record is an error record
    /// ([`SensorPose::missing_reason`]); an `OUT_OF_VOLUME` or `DISTORTED` one keeps its
    /// pose, the status saying why it is not to be trusted.
    pub fn record(&self) -> PoseRecord {
        let mut record = match (&self.solved, self.missing_reason()) {
            (_, Some(reason)) => PoseRecord::error(reason),
            (Ok(solved), None) => PoseRecord::solved(solved),
            (Err(e), None) => PoseRecord::error(e.to_string()),
        };
        record.status = self.status.map(SensorStatus::name);
        record.for_sensor(self.sensor.as_deref())
    }

    /// Writes [`Self::record`] tagged with input `line` onto `writer`; the usual
    /// record (an unnamed, unclassified sensor's solution) is built in place by
    /// [`PoseWriter::write_solved`], the same bytes.
    pub fn write_record<W: std::io::Write>(
        &self,
        line: u64,
        writer: &mut PoseWriter<W>,
    ) -> std::io::Result<()> {
        if let (None, None, Ok(solved)) = (&self.sensor, self.status, &self.solved) {
            return writer.write_solved(Some(line), solved);
        }
        let mut record = self.record();
        record.line = Some(line);
        writer.write(&record)
    }
}
