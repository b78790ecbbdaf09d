//! The magnetic-dipole forward model (the paper, eq. 3–6).

use nalgebra::{Matrix3, Vector3};

use crate::{GainMatrix, Pose};

/// The paper's location matrix `M = I − 3uuᵀ` for a unit pointing vector `u`.
///
/// `M` is symmetric with eigenvalues `−2` (along `u`) and `1`, `1`; so `M² = I + 3uuᵀ`
/// and `M⁻¹ = (3I − M²)/2 = I − (3/2)uuᵀ`.
///
/// # Reference
/// The paper, eq. 4 and 6.
pub fn location_matrix(u: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::identity() - u * u.transpose() * 3.0
}

/// The gain-free coupling `F = −P·M / R³`, so that `S = G ∘ F`.
///
/// # Reference
/// The paper, eq. 5–6.
pub fn coupling_matrix(pose: &Pose) -> Matrix3<f64> {
    let r = pose.position_m.norm();
    let u = pose.position_m / r;
    pose.sensor_from_transmitter.matrix() * location_matrix(&u) * (-1.0 / (r * r * r))
}

/// The signal matrix of a pose: `S = −G ∘ (P·M)/R³`, `S[r][t]` receiver `r`,
/// transmitter `t` (docs/reference.md §1).
///
/// # Reference
/// The paper, eq. 6.
pub fn signal_matrix(gains: &GainMatrix, pose: &Pose) -> Matrix3<f64> {
    gains.matrix().component_mul(&coupling_matrix(pose))
}

/// The relative model misfit `‖S − Ŝ(pose)‖_F / ‖S‖_F` (docs/reference.md §4.2 `"residual"`).
pub fn relative_residual(s: &Matrix3<f64>, gains: &GainMatrix, pose: &Pose) -> f64 {
    (s - signal_matrix(gains, pose)).norm() / s.norm()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EulerAngles, SphericalPosition};

    #[test]
    fn location_matrix_identities() {
        let u = SphericalPosition::from_degrees(1.0, 30.0, 45.0).unit_vector();
        let m = location_matrix(&u);
        let m2 = m * m;
        // The paper, eq. 8: M² = I + 3uuᵀ; and M⁻¹ = (3I − M²)/2 (eq. 14–15).
        assert!((m2 - (Matrix3::identity() + u * u.transpose() * 3.0)).norm() < 1e-15);
        let inv = (Matrix3::identity() * 3.0 - m2) / 2.0;
        assert!((inv * m - Matrix3::identity()).norm() < 1e-15);
        assert!((m2.trace() - 6.0).abs() < 1e-14);
    }

    #[test]
    fn dipole_field_on_and_off_axis() {
        // Sensor on the transmitter's x axis, aligned: the x coil's field there is axial
        // (2/R³), the y and z coils' fields are equatorial (−1/R³), eq. 3.
        let pose = Pose::new(
            Vector3::new(0.5, 0.0, 0.0),
            EulerAngles::from_degrees(0.0, 0.0, 0.0).sensor_from_transmitter(),
        );
        let f = coupling_matrix(&pose);
        let r3 = 0.125;
        assert!((f[(0, 0)] - 2.0 / r3).abs() < 1e-12);
        assert!((f[(1, 1)] + 1.0 / r3).abs() < 1e-12);
        assert!((f[(2, 2)] + 1.0 / r3).abs() < 1e-12);
        assert!(f[(0, 1)].abs() < 1e-12 && f[(1, 0)].abs() < 1e-12);
    }

    #[test]
    fn signal_layout_receiver_rows_transmitter_columns() {
        // Make G distinct per element and check S[r][t] = G[r][t] F[r][t].
        let g = GainMatrix::from_rows([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]).unwrap();
        let pose = Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.3, 30.0, 45.0),
            EulerAngles::from_degrees(10.0, 30.0, 45.0),
        );
        let f = coupling_matrix(&pose);
        let s = signal_matrix(&g, &pose);
        assert_eq!(s[(0, 2)], 3.0 * f[(0, 2)]);
        assert_eq!(s[(2, 0)], 7.0 * f[(2, 0)]);
        // Column t is the field of transmitter t, seen in the sensor frame:
        // F e_t = −P M e_t / R³, and P maps transmitter vectors into the sensor frame.
        let p = pose.position_m;
        let r = p.norm();
        let m = Vector3::x(); // transmitter x dipole moment
        let b = (p * (3.0 * m.dot(&p)) / (r * r) - m) / (r * r * r);
        let b_sensor = pose.sensor_from_transmitter * b;
        assert!((f.column(0) - b_sensor).norm() < 1e-12);
        assert!(relative_residual(&s, &g, &pose) < 1e-15);
    }
}
