//! The closed form's attitude is the rotation nearest to the paper's `P` (eq. 16): the
//! kernel computes it in closed form from the eigen-structure of `Y` (`F (α uuᵀ + bI +
//! cY)`, docs/design.md "The nearest rotation in closed form"); here it is held to the
//! iterative/SVD projection `nearest_rotation` of `P` itself, an independent route, on
//! noisy and mis-calibrated dipole fields and on arbitrary matrices.

use emtrack_core::{
    EulerAngles, GainMatrix, Hemisphere, Pose, SphericalPosition, closed_form,
    nalgebra::{Matrix3, SVD},
    nearest_rotation, signal_matrix,
};
use proptest::prelude::*;

/// `−F (3I − (6/w) Y)/2` for `F = S ⊘ G`: eq. 16's `P` up to the positive factor `R³`
/// (which leaves its polar factor unchanged).
fn p_raw(s: &Matrix3<f64>, gains: &GainMatrix) -> Matrix3<f64> {
    let f = s.component_div(gains.matrix());
    let y = f.transpose() * f;
    let w = y.trace();
    -(f * (Matrix3::identity() * 3.0 - y * (6.0 / w))) * 0.5
}

fn max_abs_diff(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    (a - b).abs().max()
}

/// The condition number of `m` (∞ if singular).
fn condition(m: &Matrix3<f64>) -> f64 {
    let sv = SVD::new(*m, false, false).singular_values;
    sv.max() / sv.min()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4000))]

    /// Noisy dipole fields (up to 20 % per element) with the right gains or with
    /// gains off by up to 30 % per element (the isotropic experiment's kind of
    /// error): the attitude is the nearest rotation of `P` to 1e-12.
    #[test]
    fn attitude_is_the_nearest_rotation_of_p(
        r in 0.05f64..1.5,
        alpha in -180.0f64..180.0,
        beta in 0.0f64..180.0,
        yaw in -180.0f64..180.0,
        pitch in -89.9f64..89.9,
        roll in -180.0f64..180.0,
        noise in prop::sample::select(vec![0.0, 1e-9, 1e-6, 1e-3, 1e-2, 0.05, 0.2]),
        gain_error in prop::sample::select(vec![0.0, 0.01, 0.1, 0.3]),
        seed in prop::array::uniform9(-1.0f64..1.0),
        gseed in prop::array::uniform9(-1.0f64..1.0),
    ) {
        let gains = GainMatrix::paper_simulation();
        let truth = Pose::from_spherical_euler(
            SphericalPosition::from_degrees(r, alpha, beta),
            EulerAngles::from_degrees(yaw, pitch, roll),
        );
        let s = signal_matrix(&gains, &truth)
            .map_with_location(|i, j, v| v * (1.0 + noise * seed[3 * i + j]));
        let assumed = GainMatrix::new(
            gains.matrix().map_with_location(|i, j, g| g * (1.0 + gain_error * gseed[3 * i + j])),
        )
        .unwrap();
        if let Ok(pose) = closed_form(&s, &assumed, &Hemisphere::PLUS_X) {
            let p = p_raw(&s, &assumed);
            let expected = nearest_rotation(&p).expect("a pose means det P > 0");
            let got = pose.sensor_from_transmitter.matrix();
            let tolerance = 1e-12 * condition(&p).max(1.0);
            prop_assert!(
                max_abs_diff(got, expected.matrix()) < tolerance,
                "{s:?}: {got:?} vs {:?}", expected.matrix()
            );
        }
    }

    /// Arbitrary matrices: where the solver gives a pose, its attitude is the
    /// nearest rotation of `P` to the accuracy `P`'s conditioning allows.
    #[test]
    fn arbitrary_matrices_get_the_nearest_rotation_or_an_error(
        v in prop::array::uniform9(-1e3f64..1e3),
    ) {
        let gains = GainMatrix::paper_simulation();
        let s = Matrix3::from_row_slice(&v);
        if let Ok(pose) = closed_form(&s, &gains, &Hemisphere::PLUS_X) {
            let p = p_raw(&s, &gains);
            let expected = nearest_rotation(&p).expect("a pose means det P > 0");
            let tolerance = 1e-13 * condition(&p).max(1.0);
            prop_assert!(
                max_abs_diff(pose.sensor_from_transmitter.matrix(), expected.matrix()) < tolerance,
                "{s:?}"
            );
        }
    }
}
