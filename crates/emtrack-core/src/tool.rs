//! Tools, a reference sensor and the transforms of a navigation setup, named the way
//! PLUS names them.
//!
//! **Convention.** `AToB` is the rigid transform that maps coordinates in frame `A`
//! into frame `B`: `x_B = AToB · x_A` (PLUS; 3D Slicer's "transform to parent", so
//! `StylusTipToStylus` under `StylusToTracker` under …). In emtrack's names that is
//! `b_from_a`. The frames:
//!
//! * `Tracker` — the transmitter frame (docs/reference.md §1);
//! * `<Name>` — a sensor's frame; `<Name>ToTracker = tracker_from_sensor`, rotation the
//!   attitude `Pᵀ`, translation the position `p` ([`tracker_from_sensor`]);
//! * `<Name>Tip` — a tool's tip: the sensor frame moved to the tip, same attitude.
//!   `tip_from_sensor_m` is the tip's position in the sensor frame (PLUS's
//!   `StylusTipToStylus` translation, what pivot calibration finds), so
//!   `<Name>TipToTracker` has the translation `p + R·tip_from_sensor_m` and the
//!   rotation `R` ([`tracker_from_tip`]);
//! * `<Reference>` — the reference sensor's frame;
//!   `<Name>ToReference = inverse(ReferenceToTracker) · <Name>ToTracker`
//!   ([`reference_from`]), and `<Name>TipToReference` the same with the tip.
//!
//! A transform relative to the reference is `Ok` only when both sensors are
//! ([`SensorStatus::combine`]); where either has no pose the transform has none
//! (`transform: None`) and the status says why.
//!
//! # Reference
//! PLUS user manual, "Coordinate systems" and "Pivot calibration"
//! (`StylusToReference`, `StylusTipToStylus`, `StylusTipToReference`); PLUS
//! `vtkPlusPivotCalibrationAlgo` (`InsertNextCalibrationPoint(StylusToReference)`,
//! result `StylusTipToStylus`); Horn, *Robot Vision* (1986) §18 for the composition of
//! rigid transforms.

use nalgebra::{Isometry3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::Pose;
use crate::device_name::{DeviceName, MAX_DEVICE_NAME_BYTES, NameError, TRACKER_FRAME, tip_frame};
use crate::status::SensorStatus;

/// `<Name>ToTracker` of a pose: rotation the attitude `Pᵀ`, translation `p`, so that
/// `x_tracker = Pᵀ·x_sensor + p`.
pub fn tracker_from_sensor(pose: &Pose) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(pose.position_m),
        UnitQuaternion::from_rotation_matrix(&pose.transmitter_from_sensor()),
    )
}

/// The pose of a `tracker_from_sensor` transform (the inverse of
/// [`tracker_from_sensor`]).
pub fn pose_of(tracker_from_sensor: &Isometry3<f64>) -> Pose {
    let r: Rotation3<f64> = tracker_from_sensor.rotation.to_rotation_matrix();
    Pose::new(tracker_from_sensor.translation.vector, r.inverse())
}

/// `<Name>TipToTracker`: `tracker_from_sensor · (I, tip_from_sensor_m)`, i.e. the
/// translation `p + R·tip_from_sensor_m` with the sensor's rotation `R`.
pub fn tracker_from_tip(
    tracker_from_sensor: &Isometry3<f64>,
    tip_from_sensor_m: &Vector3<f64>,
) -> Isometry3<f64> {
    tracker_from_sensor * Translation3::from(*tip_from_sensor_m)
}

/// `<Frame>ToReference = inverse(tracker_from_reference) · tracker_from_frame`.
pub fn reference_from(
    tracker_from_reference: &Isometry3<f64>,
    tracker_from_frame: &Isometry3<f64>,
) -> Isometry3<f64> {
    tracker_from_reference.inverse() * tracker_from_frame
}

/// One sensor in one frame: its `tracker_from_sensor` (if it has a pose) and status.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSample {
    /// `<Name>ToTracker`, `None` without a pose.
    pub tracker_from_sensor: Option<Isometry3<f64>>,
    /// The sensor's status.
    pub status: SensorStatus,
}

impl SensorSample {
    /// From a classified reading ([`crate::status::classify`]).
    pub fn from_reading(r: &crate::status::Reading) -> Self {
        Self {
            tracker_from_sensor: r.pose.as_ref().map(tracker_from_sensor),
            status: r.status,
        }
    }
}

/// Which transform of a tool.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TransformKind {
    /// `<Name>ToTracker`.
    ToTracker,
    /// `<Name>ToReference`.
    ToReference,
    /// `<Name>TipToTracker`.
    TipToTracker,
    /// `<Name>TipToReference`.
    TipToReference,
}

impl TransformKind {
    /// Whether this transform is in the default set that `serve` streams: every
    /// sensor's `ToTracker`, each other sensor's `ToReference`, and a tool's tip in the
    /// reference frame, or in the tracker frame when there is no reference. (With a
    /// stylus and a reference that is exactly `StylusToTracker`, `ReferenceToTracker`,
    /// `StylusToReference`, `StylusTipToReference`: docs/reference.md §5.)
    pub fn in_default_set(self, has_reference: bool) -> bool {
        match self {
            Self::ToTracker | Self::ToReference | Self::TipToReference => true,
            Self::TipToTracker => !has_reference,
        }
    }
}

/// One transform of one frame: its device name, what it is, the transform (if both
/// sensors it involves have a pose) and its status.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolTransform {
    /// The device name (`StylusTipToReference`).
    pub name: DeviceName,
    /// Which transform.
    pub kind: TransformKind,
    /// `b_from_a` for the name `AToB`, metres.
    pub transform: Option<Isometry3<f64>>,
    /// `Ok` only when every sensor involved is.
    pub status: SensorStatus,
}

/// A sensor as a tool: its transforms' device names (made and checked once) and its
/// tip offset.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tool {
    to_tracker: DeviceName,
    to_reference: Option<DeviceName>,
    tip_to_tracker: Option<DeviceName>,
    tip_to_reference: Option<DeviceName>,
    tip_from_sensor_m: Option<Vector3<f64>>,
    is_reference: bool,
}

impl Tool {
    /// The tool `name` (a frame name, `device_name` rules), relative to the reference
    /// sensor `reference` if there is one, with the tip at `tip_from_sensor_m` in its
    /// frame if it has one. The reference sensor itself (`name == reference`) gets only
    /// its tracker-frame transforms. Every device name is checked, including its
    /// 20-byte limit.
    pub fn new(
        name: &str,
        reference: Option<&str>,
        tip_from_sensor_m: Option<Vector3<f64>>,
    ) -> Result<Self, NameError> {
        let is_reference = reference == Some(name);
        let other_reference = reference.filter(|_| !is_reference);
        // First the shortest name: a sensor name that passes (≤ 11 bytes) fits
        // `<name>Tip` in the buffer.
        let to_tracker = DeviceName::transform(name, TRACKER_FRAME)?;
        let mut buf = [0u8; MAX_DEVICE_NAME_BYTES];
        let tip =
            tip_from_sensor_m.map(|_| tip_frame(name, &mut buf).expect("checked by to_tracker"));
        Ok(Self {
            to_tracker,
            to_reference: other_reference
                .map(|r| DeviceName::transform(name, r))
                .transpose()?,
            tip_to_tracker: tip
                .map(|t| DeviceName::transform(t, TRACKER_FRAME))
                .transpose()?,
            tip_to_reference: match (tip, other_reference) {
                (Some(t), Some(r)) => Some(DeviceName::transform(t, r)?),
                _ => None,
            },
            tip_from_sensor_m,
            is_reference,
        })
    }

    /// Whether this is the reference sensor.
    pub fn is_reference(&self) -> bool {
        self.is_reference
    }

    /// The tip offset, if it is a tool with a tip.
    pub fn tip_from_sensor_m(&self) -> Option<&Vector3<f64>> {
        self.tip_from_sensor_m.as_ref()
    }

    /// The device names of its transforms, in the order [`Tool::transforms`] gives them.
    pub fn names(&self) -> impl Iterator<Item = (TransformKind, DeviceName)> + '_ {
        [
            Some((TransformKind::ToTracker, self.to_tracker)),
            self.to_reference.map(|n| (TransformKind::ToReference, n)),
            self.tip_to_tracker
                .map(|n| (TransformKind::TipToTracker, n)),
            self.tip_to_reference
                .map(|n| (TransformKind::TipToReference, n)),
        ]
        .into_iter()
        .flatten()
    }

    /// This frame's transforms of the tool: `sample` is the tool's, `reference` the
    /// reference sensor's (`None` without a reference sensor; ignored for the
    /// reference itself). Each relative transform's status is the combination of both.
    pub fn transforms(
        &self,
        sample: &SensorSample,
        reference: Option<&SensorSample>,
    ) -> impl Iterator<Item = ToolTransform> + '_ {
        let own = sample.tracker_from_sensor;
        let tip = match (own, self.tip_from_sensor_m) {
            (Some(t), Some(tip)) => Some(tracker_from_tip(&t, &tip)),
            _ => None,
        };
        let reference = reference.copied();
        let status = sample.status;
        let relative = move |of: Option<Isometry3<f64>>| {
            let r = reference?;
            Some((
                match (r.tracker_from_sensor, of) {
                    (Some(r), Some(of)) => Some(reference_from(&r, &of)),
                    _ => None,
                },
                status.combine(r.status),
            ))
        };
        self.names().filter_map(move |(kind, name)| {
            let (transform, status) = match kind {
                TransformKind::ToTracker => (own, status),
                TransformKind::TipToTracker => (tip, status),
                TransformKind::ToReference => relative(own)?,
                TransformKind::TipToReference => relative(tip)?,
            };
            Some(ToolTransform {
                name,
                kind,
                transform,
                status,
            })
        })
    }
}

/// Every transform of one frame: `tools[k]` with `samples[k]`, relative to
/// `samples[reference]` if there is a reference sensor, handed to `emit` with the
/// sensor's index, sensor by sensor in order (the order of [`Tool::names`]).
/// Sensors beyond the shorter of the two slices are skipped.
pub fn frame_transforms(
    tools: &[Tool],
    samples: &[SensorSample],
    reference: Option<usize>,
    mut emit: impl FnMut(usize, ToolTransform),
) {
    let reference = reference.and_then(|r| samples.get(r));
    for (k, (tool, sample)) in tools.iter().zip(samples).enumerate() {
        for t in tool.transforms(sample, reference) {
            emit(k, t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EulerAngles, SphericalPosition};

    fn pose(r: f64, a: f64, b: f64, y: f64, p: f64, ro: f64) -> Pose {
        Pose::from_spherical_euler(
            SphericalPosition::from_degrees(r, a, b),
            EulerAngles::from_degrees(y, p, ro),
        )
    }

    #[test]
    fn tracker_from_sensor_maps_sensor_axes_by_the_attitude() {
        let p = pose(0.3, 30.0, 45.0, 10.0, 30.0, 45.0);
        let t = tracker_from_sensor(&p);
        let v = Vector3::new(0.01, -0.02, 0.05);
        let expected = p.transmitter_from_sensor() * v + p.position_m;
        assert!((t.transform_point(&v.into()).coords - expected).norm() < 1e-15);
        let back = pose_of(&t);
        assert!((back.position_m - p.position_m).norm() < 1e-15);
        assert!(back.attitude_error_rad(&p) < 1e-12);
    }

    #[test]
    fn the_tip_is_p_plus_r_tip_with_the_same_attitude() {
        let p = pose(0.3, 30.0, 45.0, 10.0, 30.0, 45.0);
        let t = tracker_from_sensor(&p);
        let tip = Vector3::new(0.0, 0.0, 0.12);
        let tt = tracker_from_tip(&t, &tip);
        let expected = p.position_m + p.transmitter_from_sensor() * tip;
        assert!((tt.translation.vector - expected).norm() < 1e-15);
        assert!(tt.rotation.angle_to(&t.rotation) < 1e-15);
    }

    #[test]
    fn relative_to_the_reference_is_inverse_reference_times_tool() {
        let tool = tracker_from_sensor(&pose(0.3, 30.0, 45.0, 10.0, 30.0, 45.0));
        let refr = tracker_from_sensor(&pose(0.4, -20.0, 100.0, -60.0, 10.0, 170.0));
        let rel = reference_from(&refr, &tool);
        // A point of the tool frame, taken to the tracker directly or through the
        // reference frame, lands on the same place.
        let x = nalgebra::Point3::new(0.03, 0.01, -0.02);
        let direct = tool.transform_point(&x);
        let via = refr.transform_point(&rel.transform_point(&x));
        assert!((direct - via).norm() < 1e-15);
        // The reference relative to itself is the identity.
        let id = reference_from(&refr, &refr);
        assert!(id.translation.vector.norm() < 1e-15 && id.rotation.angle() < 1e-7);
    }

    #[test]
    fn a_stylus_and_a_reference_give_the_plus_names_and_statuses() {
        let stylus = Tool::new(
            "Stylus",
            Some("Reference"),
            Some(Vector3::new(0.0, 0.0, 0.12)),
        )
        .unwrap();
        let reference = Tool::new("Reference", Some("Reference"), None).unwrap();
        assert!(reference.is_reference() && !stylus.is_reference());
        let names: [&str; 4] = [
            "StylusToTracker",
            "StylusToReference",
            "StylusTipToTracker",
            "StylusTipToReference",
        ];
        for ((_, n), want) in stylus.names().zip(names) {
            assert_eq!(n.as_str(), want);
        }
        assert_eq!(stylus.names().count(), 4);
        assert_eq!(reference.names().count(), 1);
        let s = SensorSample {
            tracker_from_sensor: Some(tracker_from_sensor(&pose(
                0.3, 30.0, 45.0, 10.0, 30.0, 45.0,
            ))),
            status: SensorStatus::Ok,
        };
        let mut r = SensorSample {
            tracker_from_sensor: Some(tracker_from_sensor(&pose(
                0.4, -20.0, 100.0, -60.0, 10.0, 170.0,
            ))),
            status: SensorStatus::Ok,
        };
        assert!(
            stylus
                .transforms(&s, Some(&r))
                .all(|t| t.status == SensorStatus::Ok && t.transform.is_some())
        );
        // The reference goes missing: only the tracker-frame transforms stay OK.
        r.status = SensorStatus::Missing;
        r.tracker_from_sensor = None;
        for t in stylus.transforms(&s, Some(&r)) {
            match t.kind {
                TransformKind::ToTracker | TransformKind::TipToTracker => {
                    assert_eq!(t.status, SensorStatus::Ok);
                    assert!(t.transform.is_some());
                }
                TransformKind::ToReference | TransformKind::TipToReference => {
                    assert_eq!(t.status, SensorStatus::Missing);
                    assert!(t.transform.is_none());
                }
            }
        }
        // The whole frame at once.
        let mut count = 0;
        frame_transforms(&[stylus, reference], &[s, r], Some(1), |k, t| {
            assert!(k < 2);
            count += 1;
            if k == 1 {
                assert_eq!(t.name.as_str(), "ReferenceToTracker");
                assert_eq!(t.status, SensorStatus::Missing);
            }
        });
        assert_eq!(count, 5);
        // The default set of serve: four names.
        let mut default = default_names(&stylus, &s, &r);
        default.extend(
            reference
                .transforms(&r, Some(&r))
                .filter(|t| t.kind.in_default_set(true))
                .map(|t| t.name),
        );
        let mut got: [&str; 4] = [""; 4];
        for (g, n) in got.iter_mut().zip(default.iter()) {
            *g = n.as_str();
        }
        assert_eq!(default.len(), 4);
        assert_eq!(
            got,
            [
                "StylusToTracker",
                "StylusToReference",
                "StylusTipToReference",
                "ReferenceToTracker"
            ]
        );
    }

    extern crate std;
    fn default_names(tool: &Tool, s: &SensorSample, r: &SensorSample) -> std::vec::Vec<DeviceName> {
        tool.transforms(s, Some(r))
            .filter(|t| t.kind.in_default_set(true))
            .map(|t| t.name)
            .collect()
    }

    #[test]
    fn too_long_tool_names_are_refused_with_the_name() {
        // With "Reference" as the reference, a tool with a tip may have 6 characters
        // (StylusTipToReference is exactly 20 bytes).
        assert!(Tool::new("Stylus", Some("Reference"), Some(Vector3::zeros())).is_ok());
        let e = Tool::new("Stylus1", Some("Reference"), Some(Vector3::zeros())).unwrap_err();
        assert!(matches!(e, NameError::TooLong { len: 21, .. }), "{e:?}");
        // Without a tip the limit is on <Name>To<Reference>: 9 characters.
        assert!(Tool::new("Stylus123", Some("Reference"), None).is_ok());
        assert!(Tool::new("Stylus1234", Some("Reference"), None).is_err());
        // Without a reference, on <Name>TipToTracker: 8 characters.
        assert!(Tool::new("Stylus12", None, Some(Vector3::zeros())).is_ok());
        assert!(Tool::new("Stylus123", None, Some(Vector3::zeros())).is_err());
    }
}
