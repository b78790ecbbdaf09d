//! Noise-free round trips of the model and the closed-form solver over dense grids,
//! including the awkward angles (docs/reference.md §6: position and attitude back to 1e-9).

use emtrack_core::{
    ClosedForm, EulerAngles, GainMatrix, Hemisphere, Pose, SphericalPosition, closed_form,
    nalgebra::{Matrix3, Vector3},
    relative_residual, signal_matrix,
};
use rand::{Rng, SeedableRng, rngs::StdRng};

const TOL: f64 = 1e-9;

/// Gains that are not rank one: a real instrument's cross-couplings need not factor.
fn full_rank_gains() -> GainMatrix {
    GainMatrix::from_rows([
        [310.0, -290.5, 402.0],
        [305.0, 371.0, 399.0],
        [-330.2, 380.0, 1200.0],
    ])
    .unwrap()
}

fn quat_distance(a: [f64; 4], b: [f64; 4]) -> f64 {
    let plus: f64 = a.iter().zip(&b).map(|(x, y)| (x - y).powi(2)).sum();
    let minus: f64 = a.iter().zip(&b).map(|(x, y)| (x + y).powi(2)).sum();
    plus.min(minus).sqrt()
}

/// Solves the noise-free matrix of `truth`, with the truth's own half-space as
/// hemisphere, and returns (position error m, attitude error rad, quaternion distance).
fn round_trip(gains: &GainMatrix, truth: &Pose, solver: ClosedForm) -> (f64, f64, f64) {
    let s = signal_matrix(gains, truth);
    let h = Hemisphere::new(truth.position_m).unwrap();
    let pose = solver
        .solve(&s, gains, &h)
        .unwrap_or_else(|e| panic!("{truth:?}: {e}"));
    assert!(relative_residual(&s, gains, &pose) < 1e-12);
    (
        (pose.position_m - truth.position_m).norm(),
        pose.attitude_error_rad(truth),
        quat_distance(pose.quat_wxyz(), truth.quat_wxyz()),
    )
}

const BETAS_DEG: [f64; 15] = [
    0.0, 1e-7, 1e-3, 1.0, 30.0, 45.0, 60.0, 89.9999, 90.0, 90.0001, 120.0, 135.0, 179.0, 179.9999,
    180.0,
];

fn orientations() -> Vec<EulerAngles> {
    let mut v = Vec::new();
    for &(psi, theta, phi) in &[
        (0.0, 0.0, 0.0),
        (10.0, 30.0, 45.0),
        (170.0, 60.0, -120.0),
        (180.0, 0.0, 180.0),
        (-179.9, -45.0, 179.9),
        (45.0, 90.0, -30.0),
        (-60.0, -90.0, 100.0),
        (0.0, 89.99999, 0.0),
        (33.0, -89.999999, 12.0),
        (90.0, 0.0, -90.0),
    ] {
        v.push(EulerAngles::from_degrees(psi, theta, phi));
    }
    v
}

#[test]
fn dense_grid_anisotropic_paper_gains() {
    let gains = GainMatrix::paper_simulation();
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    let mut count = 0;
    for &r in &[0.05, 0.3, 1.5] {
        for &beta in &BETAS_DEG {
            for k in 0..=24 {
                let alpha = -180.0 + 15.0 * k as f64;
                for alpha in [alpha, alpha + 1e-7] {
                    for e in orientations() {
                        let truth = Pose::from_spherical_euler(
                            SphericalPosition::from_degrees(r, alpha, beta),
                            e,
                        );
                        let (dp, da, dq) = round_trip(&gains, &truth, ClosedForm::default());
                        worst = (worst.0.max(dp), worst.1.max(da), worst.2.max(dq));
                        count += 1;
                    }
                }
            }
        }
    }
    assert!(count > 10_000);
    eprintln!(
        "{count} poses; worst position {:.2e} m, attitude {:.2e} rad, quaternion {:.2e}",
        worst.0, worst.1, worst.2
    );
    assert!(
        worst.0 < TOL && worst.1 < TOL && worst.2 < TOL,
        "worst {worst:?}"
    );
}

#[test]
fn dense_grid_both_eigenvalue_choices_and_full_rank_gains() {
    for gains in [full_rank_gains(), GainMatrix::paper_experiment()] {
        for solver in [ClosedForm::default(), ClosedForm::paper()] {
            for &beta in &BETAS_DEG {
                for k in 0..12 {
                    let alpha = -165.0 + 30.0 * k as f64;
                    for e in orientations() {
                        let truth = Pose::from_spherical_euler(
                            SphericalPosition::from_degrees(0.4, alpha, beta),
                            e,
                        );
                        let (dp, da, dq) = round_trip(&gains, &truth, solver);
                        assert!(
                            dp < TOL && da < TOL && dq < TOL,
                            "{truth:?}: {dp} {da} {dq}"
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn random_poses_from_5_cm_to_1_5_m() {
    let gains = GainMatrix::paper_simulation();
    let mut rng = StdRng::seed_from_u64(2);
    for _ in 0..20_000 {
        let r = 0.05 * (30.0f64).powf(rng.random::<f64>()); // log-uniform 5 cm … 1.5 m
        let z: f64 = rng.random_range(-1.0..=1.0);
        let truth = Pose::from_spherical_euler(
            SphericalPosition {
                distance_m: r,
                azimuth_rad: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
                elevation_rad: z.acos(),
            },
            EulerAngles {
                yaw_rad: rng.random_range(-3.2..3.2),
                pitch_rad: rng
                    .random_range(-std::f64::consts::FRAC_PI_2..=std::f64::consts::FRAC_PI_2),
                roll_rad: rng.random_range(-3.2..3.2),
            },
        );
        let (dp, da, dq) = round_trip(&gains, &truth, ClosedForm::default());
        assert!(
            dp < TOL && da < TOL && dq < TOL,
            "{truth:?}: {dp} {da} {dq}"
        );
    }
}

#[test]
fn angles_come_back_in_the_spec_ranges() {
    let gains = GainMatrix::paper_simulation();
    let truth = Pose::from_spherical_euler(
        SphericalPosition::from_degrees(0.3, 30.0, 45.0),
        EulerAngles::from_degrees(10.0, 30.0, 45.0),
    );
    let pose = closed_form(&signal_matrix(&gains, &truth), &gains, &Hemisphere::PLUS_X).unwrap();
    let (r, a, b) = pose.spherical().to_degrees();
    let (psi, theta, phi) = pose.euler().to_degrees();
    for (got, want) in [
        (r, 0.3),
        (a, 30.0),
        (b, 45.0),
        (psi, 10.0),
        (theta, 30.0),
        (phi, 45.0),
    ] {
        assert!((got - want).abs() < 1e-9, "{got} vs {want}");
    }
    // The paper's station 2 orientation (θ = 120°) is the same rotation as
    // (ψ, θ, φ) = (170°, 60°, −120°), which is what the atan2 convention reports.
    let p = EulerAngles::from_degrees(-10.0, 120.0, 60.0).sensor_from_transmitter();
    let (psi, theta, phi) = EulerAngles::from_sensor_from_transmitter(&p).to_degrees();
    assert!(
        (psi - 170.0).abs() < 1e-9 && (theta - 60.0).abs() < 1e-9 && (phi + 120.0).abs() < 1e-9
    );
}

#[test]
fn theta_plus_minus_90_sum_or_difference_is_recovered() {
    let gains = GainMatrix::paper_simulation();
    for (psi, theta, phi) in [
        (40.0, 90.0, 70.0),
        (40.0, -90.0, 70.0),
        (-170.0, 90.0, 170.0),
    ] {
        let truth = Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.25, 20.0, 80.0),
            EulerAngles::from_degrees(psi, theta, phi),
        );
        let pose =
            closed_form(&signal_matrix(&gains, &truth), &gains, &Hemisphere::PLUS_X).unwrap();
        let e = pose.euler();
        let (gpsi, gtheta, gphi) = e.to_degrees();
        assert!((gtheta - theta).abs() < 1e-6);
        let (want, got) = if theta > 0.0 {
            (phi - psi, gphi - gpsi)
        } else {
            (phi + psi, gphi + gpsi)
        };
        let d = (got - want).rem_euclid(360.0);
        assert!(
            d.min(360.0 - d) < 1e-6,
            "{psi} {theta} {phi} -> {gpsi} {gtheta} {gphi}"
        );
    }
}

#[test]
fn default_hemisphere_reports_the_plus_x_mirror() {
    let gains = GainMatrix::paper_simulation();
    let truth = Pose::from_spherical_euler(
        SphericalPosition::from_degrees(0.3, 150.0, 60.0), // x < 0
        EulerAngles::from_degrees(5.0, 10.0, 15.0),
    );
    let s = signal_matrix(&gains, &truth);
    let pose = closed_form(&s, &gains, &Hemisphere::PLUS_X).unwrap();
    assert!((pose.position_m + truth.position_m).norm() < 1e-12);
    assert!(
        pose.attitude_error_rad(&truth) < 1e-12,
        "orientation is not ambiguous"
    );
    let pose = closed_form(&s, &gains, &Hemisphere::MINUS_X).unwrap();
    assert!((pose.position_m - truth.position_m).norm() < 1e-12);
    let below = Hemisphere::new(Vector3::new(0.0, 0.0, -1.0)).unwrap();
    let pose = closed_form(&s, &gains, &below).unwrap();
    assert!(pose.position_m.z <= 0.0);
}

#[test]
fn isotropic_gains_on_isotropic_data_are_exact_too() {
    let gains = GainMatrix::isotropic(362.36).unwrap();
    let truth = Pose::from_spherical_euler(
        SphericalPosition::from_degrees(0.7, -100.0, 170.0),
        EulerAngles::from_degrees(-30.0, 10.0, 150.0),
    );
    let (dp, da, _) = round_trip(&gains, &truth, ClosedForm::default());
    assert!(dp < TOL && da < TOL);
}

#[test]
fn scale_invariance_no_overflow() {
    // The solver divides by the largest element first; a femto- or tera-scaled matrix
    // gives the same direction and orientation, and R scales as scale^(-1/3).
    let gains = GainMatrix::paper_simulation();
    let truth = Pose::from_spherical_euler(
        SphericalPosition::from_degrees(0.3, 30.0, 45.0),
        EulerAngles::from_degrees(10.0, 30.0, 45.0),
    );
    let s: Matrix3<f64> = signal_matrix(&gains, &truth);
    for k in [1e-150, 1e-30, 1e30, 1e150] {
        let pose = closed_form(&(s * k), &gains, &Hemisphere::PLUS_X).unwrap();
        let expected = truth.position_m / f64::cbrt(k);
        assert!((pose.position_m - expected).norm() < 1e-12 * expected.norm());
        assert!(pose.attitude_error_rad(&truth) < 1e-12);
    }
}
