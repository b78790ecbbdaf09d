//! Degenerate and hostile input: a typed error, never a panic or a NaN pose.

use emtrack_core::{
    EulerAngles, GainMatrix, Hemisphere, Pose, SolveError, SphericalPosition, closed_form,
    nalgebra::Matrix3, signal_matrix,
};
use proptest::prelude::*;

fn station1() -> Matrix3<f64> {
    signal_matrix(
        &GainMatrix::paper_simulation(),
        &Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.3, 30.0, 45.0),
            EulerAngles::from_degrees(10.0, 30.0, 45.0),
        ),
    )
}

fn solve(s: &Matrix3<f64>) -> Result<Pose, SolveError> {
    closed_form(s, &GainMatrix::paper_simulation(), &Hemisphere::PLUS_X)
}

#[test]
fn all_zero_is_zero_signal() {
    assert_eq!(solve(&Matrix3::zeros()), Err(SolveError::ZeroSignal));
}

#[test]
fn nan_and_inf_name_the_element() {
    let mut s = station1();
    s[(2, 1)] = f64::NAN;
    assert_eq!(solve(&s), Err(SolveError::NonFinite { row: 2, col: 1 }));
    s[(2, 1)] = 1.0;
    s[(0, 2)] = f64::NEG_INFINITY;
    assert_eq!(solve(&s), Err(SolveError::NonFinite { row: 0, col: 2 }));
}

#[test]
fn dead_receiver_coil_is_rank_deficient() {
    let mut s = station1();
    s.row_mut(1).fill(0.0);
    assert!(matches!(solve(&s), Err(SolveError::RankDeficient { .. })));
    let mut s = station1();
    s.column_mut(2).fill(0.0);
    assert!(matches!(solve(&s), Err(SolveError::RankDeficient { .. })));
    // Rank one: every column the same.
    let s = Matrix3::repeat(3.0);
    assert!(matches!(solve(&s), Err(SolveError::RankDeficient { .. })));
}

#[test]
fn global_sign_flip_is_an_improper_rotation() {
    let s = -station1();
    assert!(matches!(
        solve(&s),
        Err(SolveError::ImproperRotation { .. })
    ));
    // One reversed receiver coil flips det P as well.
    let mut s = station1();
    s.row_mut(0).neg_mut();
    assert!(matches!(
        solve(&s),
        Err(SolveError::ImproperRotation { .. })
    ));
}

#[test]
fn a_matrix_without_dipole_eigenstructure_is_refused() {
    // S ⊘ G = identity: Y = I has eigenvalues (1, 1, 1), not (4, 1, 1)/R⁶.
    let g = GainMatrix::paper_simulation();
    let s = Matrix3::identity().component_mul(g.matrix());
    assert_eq!(solve(&s), Err(SolveError::NotADipoleField));
}

#[test]
fn subnormal_signals_are_out_of_range_or_solved_finitely() {
    let s = station1() * 1e-310;
    match solve(&s) {
        Ok(p) => assert!(p.position_m.iter().all(|v| v.is_finite())),
        Err(e) => assert!(matches!(
            e,
            SolveError::OutOfRange { .. } | SolveError::RankDeficient { .. }
        )),
    }
}

fn finite_pose(p: &Pose) -> bool {
    p.position_m.iter().all(|v| v.is_finite())
        && p.sensor_from_transmitter
            .matrix()
            .iter()
            .all(|v| v.is_finite())
        && p.quat_wxyz().iter().all(|v| v.is_finite())
        && {
            let s = p.spherical();
            let e = p.euler();
            [
                s.distance_m,
                s.azimuth_rad,
                s.elevation_rad,
                e.yaw_rad,
                e.pitch_rad,
                e.roll_rad,
            ]
            .iter()
            .all(|v| v.is_finite())
        }
}

/// Finite doubles across the whole exponent range, zeros and subnormals included.
fn any_finite() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1e3f64..1e3,
        2 => prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL | prop::num::f64::ZERO,
        1 => Just(0.0),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(20_000))]

    #[test]
    fn any_finite_matrix_gives_a_finite_pose_or_an_error(v in prop::array::uniform9(any_finite())) {
        let s = Matrix3::from_row_slice(&v);
        if let Ok(p) = solve(&s) {
            prop_assert!(finite_pose(&p), "{s:?} -> {p:?}");
            let det = p.sensor_from_transmitter.matrix().determinant();
            prop_assert!((det - 1.0).abs() < 1e-9, "det P = {det}");
        }
    }

    #[test]
    fn any_finite_gains_and_matrix_never_panic(
        v in prop::array::uniform9(any_finite()),
        g in prop::array::uniform9(any_finite()),
    ) {
        if let Ok(gains) = GainMatrix::new(Matrix3::from_row_slice(&g))
            && let Ok(p) = closed_form(&Matrix3::from_row_slice(&v), &gains, &Hemisphere::PLUS_Z)
        {
            prop_assert!(finite_pose(&p));
        }
    }

    #[test]
    fn noisy_dipole_matrices_solve(
        r in 0.05f64..1.5, alpha in -180.0f64..180.0, beta in 0.0f64..180.0,
        psi in -180.0f64..180.0, theta in -90.0f64..90.0, phi in -180.0f64..180.0,
        noise in prop::array::uniform9(-1e-3f64..1e-3),
    ) {
        let gains = GainMatrix::paper_simulation();
        let truth = Pose::from_spherical_euler(
            SphericalPosition::from_degrees(r, alpha, beta),
            EulerAngles::from_degrees(psi, theta, phi),
        );
        let s = signal_matrix(&gains, &truth);
        let s = s + Matrix3::from_row_slice(&noise) * s.amax();
        let h = Hemisphere::new(truth.position_m).unwrap();
        let p = closed_form(&s, &gains, &h).unwrap();
        // 0.1 % noise moves the pose by about that much, never wildly.
        prop_assert!((p.position_m - truth.position_m).norm() < 0.02 * r);
        prop_assert!(p.attitude_error_rad(&truth) < 0.05);
    }
}
