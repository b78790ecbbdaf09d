//! Pivot calibration (issue 14, deliverable 5): the tip offset and the pivot point from
//! the poses of a tool turning about its tip, and the refusal of a motion that does not
//! determine them.

use emtrack_core::Pose;
use emtrack_core::calibration::{
    DEFAULT_MIN_SWING_RAD, PivotError, PivotSweep, SensorDirection, pivot_calibration, pivot_sweep,
};
use emtrack_core::nalgebra::{Rotation3, Unit, Vector3};
use proptest::prelude::*;
use rand::{Rng, SeedableRng, rngs::StdRng};

fn pivot() -> Vector3<f64> {
    Vector3::new(0.3, 0.02, -0.01)
}

fn tip() -> Vector3<f64> {
    Vector3::new(0.004, -0.002, -0.15)
}

/// Poses turned about one sensor-frame axis only (angles spread over ±`range_rad`).
fn about_one_axis(axis: Vector3<f64>, range_rad: f64, n: usize) -> Vec<Pose> {
    let axis = Unit::new_normalize(axis);
    (0..n)
        .map(|k| {
            let angle = range_rad * (2.0 * k as f64 / (n - 1) as f64 - 1.0);
            let r = Rotation3::from_axis_angle(&axis, angle);
            Pose::new(pivot() - r * tip(), r.inverse())
        })
        .collect()
}

#[test]
fn noise_free_cone_gives_tip_and_pivot_to_1e_9() {
    let poses: Vec<Pose> = pivot_sweep(pivot(), tip(), 30f64.to_radians(), 200).collect();
    let r = pivot_calibration(&poses, DEFAULT_MIN_SWING_RAD).unwrap();
    assert!((r.tip_from_sensor_m - tip()).norm() < 1e-9, "{r:?}");
    assert!((r.pivot_m - pivot()).norm() < 1e-9, "{r:?}");
    assert!(r.rms_m < 1e-12 && r.max_m < 1e-12, "{r:?}");
    assert_eq!(r.poses, 200);
    // The cone's edge is 30° from the axis, the mean attitude near the axis.
    assert!((r.max_tilt_rad.to_degrees() - 30.0).abs() < 3.0, "{r:?}");
    assert!(r.swing_rad[0] > DEFAULT_MIN_SWING_RAD && r.swing_rad[0] <= r.swing_rad[2]);
}

#[test]
fn noisy_poses_give_the_tip_within_their_noise() {
    // 0.1 mm per axis on the position and 1 mrad per axis on the attitude, 200 poses.
    let mut rng = StdRng::seed_from_u64(7);
    let mut gauss = move || {
        let u1: f64 = rng.random::<f64>().max(1e-300);
        let u2: f64 = rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    };
    let poses: Vec<Pose> = pivot_sweep(pivot(), tip(), 30f64.to_radians(), 200)
        .map(|p| {
            let dp = Vector3::new(gauss(), gauss(), gauss()) * 1e-4;
            let dr = Rotation3::new(Vector3::new(gauss(), gauss(), gauss()) * 1e-3);
            Pose::new(p.position_m + dp, p.sensor_from_transmitter * dr)
        })
        .collect();
    let r = pivot_calibration(&poses, DEFAULT_MIN_SWING_RAD).unwrap();
    let tip_err = (r.tip_from_sensor_m - tip()).norm();
    let pivot_err = (r.pivot_m - pivot()).norm();
    assert!(tip_err < 1e-4, "tip error {tip_err}");
    assert!(pivot_err < 1e-4, "pivot error {pivot_err}");
    // Residual per pose ≈ √3 · √(0.1² + (0.15 · 1)²) mm.
    assert!(r.rms_m > 1.5e-4 && r.rms_m < 4.5e-4, "{}", r.rms_m);
    assert!(r.max_m >= r.rms_m);
    assert!((r.residual_m(&poses[r.max_index]) - r.max_m).abs() < 1e-15);
}

#[test]
fn a_small_cone_is_refused_with_the_missing_range() {
    let poses: Vec<Pose> = pivot_sweep(pivot(), tip(), 2f64.to_radians(), 200).collect();
    let e = pivot_calibration(&poses, DEFAULT_MIN_SWING_RAD).unwrap_err();
    assert!(matches!(e, PivotError::TooLittleRotation { .. }), "{e:?}");
    let text = e.to_string();
    assert!(text.contains("the tool turned too little"), "{text}");
    assert!(text.contains("at least ±15° in two directions"), "{text}");
}

#[test]
fn tilting_in_one_plane_only_names_the_undetermined_axis() {
    let poses = about_one_axis(Vector3::x(), 30f64.to_radians(), 100);
    let e = pivot_calibration(&poses, DEFAULT_MIN_SWING_RAD).unwrap_err();
    let PivotError::OneAxis {
        weak_direction,
        weak_swing_deg,
        strong_swing_deg,
        ..
    } = e
    else {
        panic!("{e:?}")
    };
    assert!(weak_direction.0[0].abs() > 0.999, "{weak_direction:?}");
    assert!(weak_swing_deg < 1e-6 && strong_swing_deg > 10.0, "{e:?}");
    let text = e.to_string();
    assert!(
        text.contains("along the sensor's x axis: the tool turned mainly about that axis"),
        "{text}"
    );
}

#[test]
fn a_pure_spin_about_the_shaft_leaves_the_distance_along_it_undetermined() {
    // The shaft is the sensor's z axis (the tip at −0.15 m along z, nearly).
    let poses = about_one_axis(Vector3::z(), 60f64.to_radians(), 100);
    let e = pivot_calibration(&poses, DEFAULT_MIN_SWING_RAD).unwrap_err();
    let text = e.to_string();
    assert!(text.contains("along the sensor's z axis"), "{text}");
    assert!(text.contains("spin about the shaft alone"), "{text}");
}

#[test]
fn tilt_in_one_plane_plus_spin_is_enough() {
    // Tilting about x (±30°) and spinning about the shaft (z, ±40°), no tilt about y.
    let n = 120;
    let poses: Vec<Pose> = (0..n)
        .map(|k| {
            let s = 2.0 * k as f64 / (n - 1) as f64 - 1.0;
            let r = Rotation3::from_axis_angle(&Vector3::x_axis(), 30f64.to_radians() * s)
                * Rotation3::from_axis_angle(
                    &Vector3::z_axis(),
                    40f64.to_radians() * (5.0 * s).sin(),
                );
            Pose::new(pivot() - r * tip(), r.inverse())
        })
        .collect();
    let r = pivot_calibration(&poses, DEFAULT_MIN_SWING_RAD).unwrap();
    assert!((r.tip_from_sensor_m - tip()).norm() < 1e-9, "{r:?}");
}

#[test]
fn too_few_or_non_finite_poses_are_refused() {
    let poses: Vec<Pose> = pivot_sweep(pivot(), tip(), 0.5, 2).collect();
    assert_eq!(
        pivot_calibration(&poses, DEFAULT_MIN_SWING_RAD).unwrap_err(),
        PivotError::TooFewPoses { poses: 2 }
    );
    let mut poses: Vec<Pose> = pivot_sweep(pivot(), tip(), 0.5, 10).collect();
    poses[4].position_m.y = f64::NAN;
    assert_eq!(
        pivot_calibration(&poses, DEFAULT_MIN_SWING_RAD).unwrap_err(),
        PivotError::NonFinite { index: 4 }
    );
}

#[test]
fn sensor_directions_are_named_as_axes_when_close() {
    assert_eq!(
        SensorDirection([0.0, -0.99, 0.1]).to_string(),
        "the sensor's y axis"
    );
    assert_eq!(
        SensorDirection([0.6, 0.8, 0.0]).to_string(),
        "the sensor direction (0.60, 0.80, 0.00)"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn any_cone_of_15_degrees_or_more_is_solved_exactly(
        px in -0.5f64..0.5, py in -0.5f64..0.5, pz in -0.5f64..0.5,
        tx in -0.05f64..0.05, ty in -0.05f64..0.05, tz in -0.3f64..-0.02,
        ax in -3.0f64..3.0, ay in -3.0f64..3.0, az in -3.0f64..3.0,
        cone_deg in 15.0f64..80.0, spin_deg in 0.0f64..90.0, n in 20usize..300,
    ) {
        let motion = PivotSweep {
            neutral_tracker_from_sensor: Rotation3::new(Vector3::new(ax, ay, az)),
            spin_rad: spin_deg.to_radians(),
            ..PivotSweep::new(Vector3::new(px, py, pz), Vector3::new(tx, ty, tz), cone_deg.to_radians(), n)
        };
        let poses: Vec<Pose> = motion.poses().collect();
        let r = pivot_calibration(&poses, DEFAULT_MIN_SWING_RAD).unwrap();
        prop_assert!((r.tip_from_sensor_m - motion.tip_from_sensor_m).norm() < 1e-9);
        prop_assert!((r.pivot_m - motion.pivot_m).norm() < 1e-9);
    }
}
