//! Tools, reference and statuses (issue 14): the PLUS transforms composed from random
//! poses agree with the direct computation, and a tracker's own workspace makes a pose
//! beyond it OUT_OF_VOLUME.

use emtrack_core::nalgebra::{Isometry3, Point3, Vector3};
use emtrack_core::solver::Workspace;
use emtrack_core::status::{SensorStatus, StatusRules, classify};
use emtrack_core::tool::{SensorSample, Tool, TransformKind, pose_of, tracker_from_sensor};
use emtrack_core::{CoilModel, GainMatrix, HemisphereMode, Tracker, signal_matrix};
use proptest::prelude::*;

fn iso() -> impl Strategy<Value = Isometry3<f64>> {
    (
        prop::array::uniform3(-0.4f64..0.4),
        prop::array::uniform3(-3.0f64..3.0),
    )
        .prop_map(|(t, r)| Isometry3::new(Vector3::from(t), Vector3::from(r)))
}

proptest! {
    /// `StylusTipToReference` applied to the tip frame's origin is the tip seen from the
    /// reference: `Rrefᵀ (p + R·tip − p_ref)`; its rotation is `Rrefᵀ R`.
    #[test]
    fn tip_to_reference_is_the_tip_in_the_reference_frame(
        tool in iso(), reference in iso(), tip in prop::array::uniform3(-0.2f64..0.2),
    ) {
        let tip = Vector3::from(tip);
        let stylus = Tool::new("Stylus", Some("Reference"), Some(tip)).unwrap();
        let s = SensorSample { tracker_from_sensor: Some(tool), status: SensorStatus::Ok };
        let r = SensorSample { tracker_from_sensor: Some(reference), status: SensorStatus::Ok };
        let p = tool.translation.vector;
        let expected = reference.rotation.inverse()
            * (p + tool.rotation * tip - reference.translation.vector);
        let mut seen = 0;
        for t in stylus.transforms(&s, Some(&r)) {
            let x = t.transform.unwrap();
            prop_assert_eq!(t.status, SensorStatus::Ok);
            match t.kind {
                TransformKind::TipToReference => {
                    prop_assert!((x.translation.vector - expected).norm() < 1e-12);
                    let rot = reference.rotation.inverse() * tool.rotation;
                    prop_assert!(x.rotation.angle_to(&rot) < 1e-7);
                    seen += 1;
                }
                TransformKind::ToTracker => {
                    prop_assert!((x.translation.vector - p).norm() == 0.0);
                    seen += 1;
                }
                TransformKind::TipToTracker => {
                    let point = x.transform_point(&Point3::origin());
                    prop_assert!((point.coords - (p + tool.rotation * tip)).norm() < 1e-12);
                    seen += 1;
                }
                TransformKind::ToReference => {
                    let back = reference * x;
                    prop_assert!((back.translation.vector - p).norm() < 1e-12);
                    seen += 1;
                }
            }
        }
        prop_assert_eq!(seen, 4);
        // The pose round trip.
        let pose = pose_of(&tool);
        prop_assert!((tracker_from_sensor(&pose).translation.vector - p).norm() == 0.0);
    }

    /// A relative transform is OK only when both sensors are; else the worse status.
    #[test]
    fn relative_status_is_the_worse(a in 0usize..4, b in 0usize..4) {
        let (a, b) = (SensorStatus::ALL[a], SensorStatus::ALL[b]);
        let t = Isometry3::identity();
        let tool = Tool::new("Needle", Some("Ref"), None).unwrap();
        let s = SensorSample { tracker_from_sensor: Some(t), status: a };
        let r = SensorSample { tracker_from_sensor: Some(t), status: b };
        for x in tool.transforms(&s, Some(&r)) {
            let want = if x.kind == TransformKind::ToReference { a.max(b) } else { a };
            prop_assert_eq!(x.status, want);
            prop_assert_eq!(x.status == SensorStatus::Ok, want.transform_valid());
        }
    }
}

/// A characterized tracker with a calibrated workspace refuses a pose beyond it
/// (`OutsideWorkspace`), which is OUT_OF_VOLUME; inside it the record is OK.
#[test]
fn the_trackers_workspace_gives_out_of_volume() {
    let gains = GainMatrix::paper_simulation();
    let workspace =
        Workspace::new(Vector3::new(0.1, -0.2, -0.2), Vector3::new(0.4, 0.2, 0.2)).unwrap();
    let mut tracker = Tracker::new(gains, HemisphereMode::default())
        .with_model(CoilModel::ideal(gains))
        .with_workspace(workspace);
    let rules = StatusRules::for_tracker(&tracker);
    assert_eq!(rules.workspace, Some(workspace));
    for (position, want) in [
        (Vector3::new(0.3, 0.05, -0.02), SensorStatus::Ok),
        (Vector3::new(0.5, 0.05, -0.02), SensorStatus::OutOfVolume),
    ] {
        let truth = pose_of(&Isometry3::new(position, Vector3::new(0.3, -0.2, 0.9)));
        let s = signal_matrix(&gains, &truth);
        let result = tracker.solve(&s);
        let reading = classify(&s, &gains, &result, &rules);
        assert_eq!(reading.status, want, "{position}: {result:?}");
        // The same pose with the rules' workspace alone (a dipole tracker): flagged, kept.
        let mut dipole = Tracker::new(gains, HemisphereMode::default());
        let result = dipole.solve(&s);
        let reading = classify(
            &s,
            &gains,
            &result,
            &StatusRules::default().with_workspace(workspace),
        );
        assert_eq!(reading.status, want);
        assert!((reading.pose.unwrap().position_m - position).norm() < 1e-9);
    }
}
