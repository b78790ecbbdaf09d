//! Tools and a reference sensor in the stream: per frame, the transforms PLUS names
//! (`StylusToTracker`, `StylusToReference`, `StylusTipToReference`, …,
//! [`emtrack_core::tool`]) for OpenIGTLink, the tip and the pose relative to the
//! reference in each sensor's record ([`emtrack_io::ToolFields`]), and a `STATUS`
//! message whenever a sensor's status changes ([`StatusWatch`]).
//!
//! Which transforms are streamed: [`TransformKind::in_default_set`] — every sensor's
//! `<Name>ToTracker`, every other sensor's `<Name>To<Reference>`, a tool's tip relative
//! to the reference (`<Name>TipTo<Reference>`), or in the tracker frame
//! (`<Name>TipToTracker`) when there is no reference. Records carry all of them.

use emtrack_core::nalgebra::Isometry3;
use emtrack_core::tool::{
    SensorSample, Tool, ToolTransform, TransformKind, pose_of, tracker_from_sensor,
};
use emtrack_core::{Pose, SensorStatus, frame_transforms};
use emtrack_io::{PoseRecord, ToolFields};

use crate::StreamError;
use crate::igtl::{FrameTransform, StatusChange};
use crate::source::capture::{Frame, SensorFrame};

/// The tools of a tracker, one per sensor in the stage's order, and the reference
/// sensor's index.
#[derive(Debug, Clone, PartialEq)]
pub struct ToolSet {
    tools: Vec<Tool>,
    reference: Option<usize>,
}

impl ToolSet {
    /// `tools[k]` for sensor `k`; `reference` the reference sensor's index, if any.
    pub fn new(tools: Vec<Tool>, reference: Option<usize>) -> Result<Self, StreamError> {
        if let Some(r) = reference
            && r >= tools.len()
        {
            return Err(StreamError::Usage(format!(
                "reference sensor {r}: there are {} sensors",
                tools.len()
            )));
        }
        Ok(Self { tools, reference })
    }

    /// The tools of a tracker configuration.
    pub fn from_config(config: &emtrack_io::TrackerConfig) -> Self {
        Self {
            tools: config.tools(),
            reference: config.reference_index(),
        }
    }

    /// Sensors (tools) in the set.
    pub fn len(&self) -> usize {
        self.tools.len()
    }

    /// Whether the set has no tool.
    pub fn is_empty(&self) -> bool {
        self.tools.is_empty()
    }

    /// Every transform of a frame, `samples[k]` being sensor `k`'s.
    fn each(&self, samples: &[SensorSample], mut emit: impl FnMut(usize, ToolTransform)) {
        frame_transforms(&self.tools, samples, self.reference, &mut emit);
    }

    /// The transforms streamed for this frame (module docs), in sensor order.
    pub fn transforms(&self, samples: &[SensorSample]) -> Vec<FrameTransform> {
        let has_reference = self.reference.is_some();
        let mut out = Vec::new();
        self.each(samples, |_, t| {
            if t.kind.in_default_set(has_reference) {
                out.push(FrameTransform {
                    device: t.name.as_str().to_string(),
                    pose: t.transform.as_ref().map(pose_of),
                    status: t.status,
                });
            }
        });
        out
    }

    /// Each sensor's tool keys of this frame: `fields[k]` for sensor `k`.
    pub fn fields(&self, samples: &[SensorSample]) -> Vec<ToolFields> {
        let mut fields = vec![ToolFields::default(); samples.len().min(self.tools.len())];
        self.each(samples, |k, t| {
            let (Some(x), Some(f)) = (t.transform, fields.get_mut(k)) else {
                return;
            };
            let p = x.translation.vector;
            let p = [p.x, p.y, p.z];
            match t.kind {
                TransformKind::ToTracker => {}
                TransformKind::TipToTracker => f.tip_position_m = Some(p),
                TransformKind::ToReference => {
                    f.to_reference_position_m = Some(p);
                    f.to_reference_quat_wxyz = Some(quat_wxyz(&x));
                }
                TransformKind::TipToReference => f.tip_to_reference_position_m = Some(p),
            }
        });
        fields
    }

    /// Fills a capture frame: each record's tool keys, and the frame's transforms.
    pub fn finish_frame(&self, frame: &mut Frame) {
        let samples: Vec<SensorSample> = frame.sensors.iter().map(sample_of_part).collect();
        for (part, f) in frame.sensors.iter_mut().zip(self.fields(&samples)) {
            set_fields(&mut part.record, f);
        }
        frame.transforms = self.transforms(&samples);
    }
}

/// Sets a record's tool keys (none on an error record).
fn set_fields(record: &mut PoseRecord, fields: ToolFields) {
    if record.pose.is_some() {
        record.tool = fields;
    }
}

/// `[w, x, y, z]` of a transform's rotation, `w ≥ 0`.
fn quat_wxyz(x: &Isometry3<f64>) -> [f64; 4] {
    let q = x.rotation.quaternion();
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    [s * q.w, s * q.i, s * q.j, s * q.k]
}

/// A sensor in a frame as the tools see it: its pose (`tracker_from_sensor`) and its
/// status; an unclassified sensor is `OK` with a pose and `MISSING` without.
pub fn sample_of(pose: Option<&Pose>, status: Option<SensorStatus>) -> SensorSample {
    SensorSample {
        tracker_from_sensor: pose.map(tracker_from_sensor),
        status: status.unwrap_or(if pose.is_some() {
            SensorStatus::Ok
        } else {
            SensorStatus::Missing
        }),
    }
}

fn sample_of_part(part: &SensorFrame) -> SensorSample {
    sample_of(part.pose.as_ref(), part.status)
}

/// The statuses last sent, to send a `STATUS` only when a sensor's changes (its first
/// frame counts as a change: a client learns every sensor's state at once).
#[derive(Debug, Clone, Default)]
pub struct StatusWatch {
    last: Vec<Option<SensorStatus>>,
}

impl StatusWatch {
    /// The changes of this frame: `sensors` yields each sensor's name, status (if
    /// classified) and the reason in a few words, in the stage's order.
    pub fn changes<'a>(
        &mut self,
        sensors: impl IntoIterator<Item = (&'a str, Option<SensorStatus>, &'a str)>,
    ) -> Vec<StatusChange> {
        let mut out = Vec::new();
        for (k, (name, status, detail)) in sensors.into_iter().enumerate() {
            if self.last.len() <= k {
                self.last.resize(k + 1, None);
            }
            let Some(status) = status else { continue };
            if self.last[k] != Some(status) {
                self.last[k] = Some(status);
                out.push(StatusChange {
                    sensor: name.to_string(),
                    status,
                    detail: detail.to_string(),
                });
            }
        }
        out
    }

    /// The changes of a capture frame (named sensors only); the detail is the record's
    /// error, if any.
    pub fn frame_changes(&mut self, frame: &Frame) -> Vec<StatusChange> {
        self.changes(frame.sensors.iter().filter_map(|s| {
            Some((
                s.sensor.as_deref()?,
                s.status,
                s.record.error.as_deref().unwrap_or(""),
            ))
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use emtrack_core::nalgebra::Vector3;
    use emtrack_core::{EulerAngles, SphericalPosition};

    fn pose(r: f64, a: f64, b: f64) -> Pose {
        Pose::from_spherical_euler(
            SphericalPosition::from_degrees(r, a, b),
            EulerAngles::from_degrees(20.0, -10.0, 30.0),
        )
    }

    fn set() -> ToolSet {
        let tip = Some(Vector3::new(0.0, 0.0, 0.12));
        ToolSet::new(
            vec![
                Tool::new("Stylus", Some("Reference"), tip).unwrap(),
                Tool::new("Reference", Some("Reference"), None).unwrap(),
            ],
            Some(1),
        )
        .unwrap()
    }

    #[test]
    fn a_stylus_and_a_reference_stream_the_four_plus_transforms() {
        let (s, r) = (pose(0.3, 30.0, 80.0), pose(0.35, -20.0, 100.0));
        let samples = [sample_of(Some(&s), None), sample_of(Some(&r), None)];
        let t = set().transforms(&samples);
        let names: Vec<&str> = t.iter().map(|t| t.device.as_str()).collect();
        assert_eq!(
            names,
            [
                "StylusToTracker",
                "StylusToReference",
                "StylusTipToReference",
                "ReferenceToTracker"
            ]
        );
        assert!(t.iter().all(|t| t.status == SensorStatus::Ok));
        // The tip in the reference frame, against the composition done by hand.
        let tip_tracker = s.position_m + s.transmitter_from_sensor() * Vector3::new(0.0, 0.0, 0.12);
        let want = r.transmitter_from_sensor().inverse() * (tip_tracker - r.position_m);
        let f = &set().fields(&samples)[0];
        let got = Vector3::from(f.tip_to_reference_position_m.unwrap());
        assert!((got - want).norm() < 1e-12, "{got} {want}");
        assert!((Vector3::from(f.tip_position_m.unwrap()) - tip_tracker).norm() < 1e-12);
        assert!(
            set().fields(&samples)[1].is_empty(),
            "the reference has none"
        );
    }

    #[test]
    fn a_missing_reference_makes_the_relative_transforms_missing() {
        let s = pose(0.3, 30.0, 80.0);
        let samples = [
            sample_of(Some(&s), Some(SensorStatus::Ok)),
            sample_of(None, Some(SensorStatus::Missing)),
        ];
        let t = set().transforms(&samples);
        let status: Vec<(&str, SensorStatus, bool)> = t
            .iter()
            .map(|t| (t.device.as_str(), t.status, t.pose.is_some()))
            .collect();
        assert_eq!(
            status,
            [
                ("StylusToTracker", SensorStatus::Ok, true),
                ("StylusToReference", SensorStatus::Missing, false),
                ("StylusTipToReference", SensorStatus::Missing, false),
                ("ReferenceToTracker", SensorStatus::Missing, false),
            ]
        );
    }

    #[test]
    fn a_status_is_sent_on_the_first_frame_and_on_every_change_only() {
        let mut w = StatusWatch::default();
        let ok = Some(SensorStatus::Ok);
        let missing = Some(SensorStatus::Missing);
        let c = w.changes([("A", ok, ""), ("B", ok, "")]);
        assert_eq!(c.len(), 2);
        assert!(w.changes([("A", ok, ""), ("B", ok, "")]).is_empty());
        let c = w.changes([
            ("A", ok, ""),
            ("B", missing, "no signal on receiver channel 4"),
        ]);
        assert_eq!(c.len(), 1);
        assert_eq!(
            (c[0].sensor.as_str(), c[0].status),
            ("B", SensorStatus::Missing)
        );
        let m = c[0].message();
        assert_eq!((m.code, m.error_name.as_str()), (16, "MISSING"));
        assert_eq!(
            m.message,
            "emtrack: sensor B: MISSING (no signal on receiver channel 4)"
        );
        assert_eq!(w.changes([("A", ok, ""), ("B", ok, "")]).len(), 1);
        // Unclassified sensors never give a STATUS.
        assert!(w.changes([("A", None, ""), ("B", None, "")]).is_empty());
    }
}
