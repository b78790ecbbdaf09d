//! Paired-point registration and the lab output frame (issue 14, deliverable 6).

use emtrack_core::calibration::{PointSet, RegistrationError, register_points};
use emtrack_core::nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use emtrack_core::{LabFrame, Pose, Solved, Uncertainty};
use proptest::prelude::*;
use rand::{Rng, SeedableRng, rngs::StdRng};

fn gauss(rng: &mut StdRng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn truth() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.12, -0.4, 0.9),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.4, -1.9, 0.7)),
    )
}

/// `n` fiducials spread over a 20 cm box in the tracker frame.
fn fiducials(n: usize, rng: &mut StdRng) -> Vec<Vector3<f64>> {
    (0..n)
        .map(|_| {
            Vector3::new(0.3, 0.0, 0.0)
                + Vector3::new(rng.random(), rng.random(), rng.random()).map(|v: f64| 0.2 * v - 0.1)
        })
        .collect()
}

fn mapped(points: &[Vector3<f64>], f: &Isometry3<f64>) -> Vec<Vector3<f64>> {
    points
        .iter()
        .map(|p| (f * Point3::from(*p)).coords)
        .collect()
}

#[test]
fn noise_free_registration_to_1e_9_m() {
    let mut rng = StdRng::seed_from_u64(3);
    let a = fiducials(10, &mut rng);
    let b = mapped(&a, &truth());
    let r = register_points(&a, &b).unwrap();
    assert!((r.lab_from_tracker.translation.vector - truth().translation.vector).norm() < 1e-9);
    assert!(r.lab_from_tracker.rotation.angle_to(&truth().rotation) < 1e-9);
    assert!(r.fre_rms_m < 1e-12 && r.fre_max_m < 1e-12, "{r:?}");
    assert_eq!(r.points, 10);
}

#[test]
fn three_coplanar_points_give_a_rotation_not_a_reflection() {
    // Three points always lie in a plane: H has rank 2 and the SVD's third vector has
    // either sign; the determinant fix must pick the rotation.
    let mut rng = StdRng::seed_from_u64(5);
    for _ in 0..50 {
        // A 10 cm triangle in a random orientation, noise-free and with 0.1 mm noise.
        let turn = Rotation3::new(Vector3::new(
            gauss(&mut rng),
            gauss(&mut rng),
            gauss(&mut rng),
        ));
        let a: Vec<Vector3<f64>> = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.04, 0.09, 0.0]]
            .iter()
            .map(|p| Vector3::new(0.3, 0.0, 0.0) + turn * Vector3::from(*p))
            .collect();
        for noise in [0.0, 1e-4] {
            let b: Vec<Vector3<f64>> = mapped(&a, &truth())
                .iter()
                .map(|p| {
                    p + Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * noise
                })
                .collect();
            let r = register_points(&a, &b).unwrap();
            let m = r.lab_from_tracker.rotation.to_rotation_matrix();
            assert!((m.matrix().determinant() - 1.0).abs() < 1e-12);
            let err = r.lab_from_tracker.rotation.angle_to(&truth().rotation);
            assert!(
                err < 1e-9 + 100.0 * noise,
                "noise {noise}: rotation error {err}"
            );
        }
    }
}

/// FRE with noise: E[Σ FRE²] = σ²(3N − 6), so the RMS FRE is σ √(3(N − 2)/N) — not σ√3
/// (which is 12 % higher for N = 10).
#[test]
fn fre_matches_the_noise_by_the_3n_minus_6_formula() {
    let sigma = 0.5e-3;
    let n = 10;
    let trials = 2000;
    let mut rng = StdRng::seed_from_u64(11);
    let mut sum_sq = 0.0;
    let mut sum = 0.0;
    for _ in 0..trials {
        let a = fiducials(n, &mut rng);
        let b: Vec<Vector3<f64>> = mapped(&a, &truth())
            .iter()
            .map(|p| p + Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * sigma)
            .collect();
        let r = register_points(&a, &b).unwrap();
        sum_sq += r.fre_rms_m * r.fre_rms_m;
        sum += r.fre_rms_m;
    }
    let expected = sigma * (3.0 * (n as f64 - 2.0) / n as f64).sqrt();
    let rms = (sum_sq / trials as f64).sqrt();
    let mean = sum / trials as f64;
    assert!(
        (rms / expected - 1.0).abs() < 0.02,
        "rms FRE {rms} vs {expected}"
    );
    assert!(
        (mean / expected - 1.0).abs() < 0.10,
        "mean FRE {mean} vs {expected}"
    );
    // The naive σ√3 is off by more than the tolerance: the test can tell them apart.
    assert!((rms / (sigma * 3f64.sqrt()) - 1.0).abs() > 0.05);
}

#[test]
fn degenerate_point_sets_are_refused_and_named() {
    let mut rng = StdRng::seed_from_u64(1);
    let a = fiducials(5, &mut rng);
    let b = mapped(&a, &truth());
    assert_eq!(
        register_points(&a[..2], &b[..2]).unwrap_err(),
        RegistrationError::TooFewPoints { points: 2 }
    );
    assert_eq!(
        register_points(&a, &b[..4]).unwrap_err(),
        RegistrationError::CountMismatch { tracker: 5, lab: 4 }
    );
    let line: Vec<Vector3<f64>> = (0..6)
        .map(|k| Vector3::new(0.3, 0.0, 0.0) + Vector3::new(1.0, 2.0, -0.5) * (0.02 * k as f64))
        .collect();
    let e = register_points(&line, &mapped(&line, &truth())).unwrap_err();
    assert!(
        matches!(
            e,
            RegistrationError::Collinear {
                set: PointSet::Tracker,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(
        e.to_string()
            .starts_with("the tracker points are collinear"),
        "{e}"
    );
    // Nearly collinear lab points (0.1 % off the line) with good tracker points.
    let mut lab_line = line.clone();
    lab_line[2].y += 1e-4;
    let e = register_points(
        &a[..3].iter().chain(&a[..3]).copied().collect::<Vec<_>>(),
        &lab_line,
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            RegistrationError::Collinear {
                set: PointSet::Lab,
                ..
            }
        ),
        "{e:?}"
    );
    let same = vec![Vector3::new(0.1, 0.2, 0.3); 4];
    assert_eq!(
        register_points(&same, &b[..4]).unwrap_err(),
        RegistrationError::Coincident {
            set: PointSet::Tracker
        }
    );
    let mut bad = b.clone();
    bad[3].z = f64::INFINITY;
    assert_eq!(
        register_points(&a, &bad).unwrap_err(),
        RegistrationError::NonFinite {
            set: PointSet::Lab,
            index: 3
        }
    );
}

fn solved(pose: Pose) -> Solved {
    Solved {
        pose,
        residual: 1e-3,
        uncertainty: Some(Uncertainty {
            position_std_m: [1e-4, 2e-4, 3e-4],
            attitude_std_rad: [1e-3; 3],
        }),
        distortion: Some(1.0),
        distorted: false,
    }
}

#[test]
fn the_transmitter_offset_is_a_translation_of_the_output() {
    let pose = Pose::new(
        Vector3::new(0.3, -0.1, 0.05),
        Rotation3::from_euler_angles(0.3, -0.2, 1.0),
    );
    let offset = Vector3::new(0.05, 0.03, 0.04);
    let lab = LabFrame::from_transmitter_offset(offset);
    assert!(lab.is_translation());
    let out = lab.solved(&solved(pose));
    assert!((out.pose.position_m - (pose.position_m + offset)).norm() < 1e-15);
    assert!(out.pose.attitude_error_rad(&pose) < 1e-15);
    assert_eq!(out.uncertainty, solved(pose).uncertainty);
    assert_eq!(out.residual, 1e-3);
}

#[test]
fn a_registration_maps_the_pose_and_drops_the_axis_uncertainty() {
    let pose = Pose::new(
        Vector3::new(0.3, -0.1, 0.05),
        Rotation3::from_euler_angles(0.3, -0.2, 1.0),
    );
    let lab = LabFrame::new(truth());
    let out = lab.solved(&solved(pose));
    // lab_from_sensor = lab_from_transmitter · transmitter_from_sensor.
    let t_from_s = Isometry3::from_parts(
        Translation3::from(pose.position_m),
        UnitQuaternion::from_rotation_matrix(&pose.transmitter_from_sensor()),
    );
    let expected = truth() * t_from_s;
    assert!((out.pose.position_m - expected.translation.vector).norm() < 1e-15);
    let q = UnitQuaternion::from_rotation_matrix(&out.pose.transmitter_from_sensor());
    assert!(q.angle_to(&expected.rotation) < 1e-14);
    assert_eq!(out.uncertainty, None);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn any_rigid_transform_is_recovered(
        rx in -3.0f64..3.0, ry in -3.0f64..3.0, rz in -3.0f64..3.0,
        tx in -1.0f64..1.0, ty in -1.0f64..1.0, tz in -1.0f64..1.0,
        n in 3usize..40, seed in 0u64..1000,
    ) {
        let f = Isometry3::from_parts(
            Translation3::new(tx, ty, tz),
            UnitQuaternion::from_scaled_axis(Vector3::new(rx, ry, rz)),
        );
        let mut rng = StdRng::seed_from_u64(seed);
        let a = fiducials(n, &mut rng);
        let r = register_points(&a, &mapped(&a, &f));
        // Three random points may be nearly collinear: then the refusal is right.
        if let Err(RegistrationError::Collinear { .. }) = r { return Ok(()); }
        let r = r.unwrap();
        for p in &a {
            prop_assert!((r.lab_from_tracker * Point3::from(*p) - f * Point3::from(*p)).norm() < 1e-9);
        }
        prop_assert!(r.fre_max_m < 1e-9);
    }
}
