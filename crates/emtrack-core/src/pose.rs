//! Pose types and their conversions: spherical ↔ Cartesian position, Euler angles ↔
//! orientation matrix `P` ↔ attitude quaternion (docs/reference.md §1).

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use crate::angle::{atan2_wrapped, deg, to_deg};

/// Position in the paper's spherical coordinates: distance `R`, azimuth `α`, elevation
/// `β` (the polar angle from +z), so that `p = R·(sinβ cosα, sinβ sinα, cosβ)`.
///
/// # Reference
/// The paper, eq. 6 (vector `N`); docs/reference.md §1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SphericalPosition {
    /// `R` in metres.
    pub distance_m: f64,
    /// `α` in radians, `(−π, π]`.
    pub azimuth_rad: f64,
    /// `β` in radians, `[0, π]`.
    pub elevation_rad: f64,
}

impl SphericalPosition {
    /// From degrees (the command line's unit).
    pub fn from_degrees(distance_m: f64, azimuth_deg: f64, elevation_deg: f64) -> Self {
        Self {
            distance_m,
            azimuth_rad: deg(azimuth_deg),
            elevation_rad: deg(elevation_deg),
        }
    }

    /// The unit pointing vector `u = (sinβ cosα, sinβ sinα, cosβ)`.
    pub fn unit_vector(&self) -> Vector3<f64> {
        let (sb, cb) = libm::sincos(self.elevation_rad);
        let (sa, ca) = libm::sincos(self.azimuth_rad);
        Vector3::new(sb * ca, sb * sa, cb)
    }

    /// `p = R·u` in metres.
    pub fn to_cartesian(&self) -> Vector3<f64> {
        self.unit_vector() * self.distance_m
    }

    /// From a Cartesian position, with `atan2` for both angles (no quadrant is lost,
    /// unlike the paper's `acos` in eq. 13). `α = 0` on the z axis, where it is undefined.
    pub fn from_cartesian(p: &Vector3<f64>) -> Self {
        let rho = libm::hypot(p.x, p.y);
        let azimuth_rad = if rho == 0.0 {
            0.0
        } else {
            atan2_wrapped(p.y, p.x)
        };
        Self {
            distance_m: p.norm(),
            azimuth_rad,
            elevation_rad: libm::atan2(rho, p.z),
        }
    }

    /// `(R m, α°, β°)`.
    pub fn to_degrees(&self) -> (f64, f64, f64) {
        (
            self.distance_m,
            to_deg(self.azimuth_rad),
            to_deg(self.elevation_rad),
        )
    }
}

/// Orientation as the paper's yaw `ψ`, pitch `θ`, roll `φ`: `P = Rx(φ)·Ry(θ)·Rz(ψ)`
/// written as the paper's matrix (first row `cosψ cosθ, sinψ cosθ, −sinθ`).
///
/// # Reference
/// The paper, eq. 6 (matrix `P`) and eq. 17; docs/reference.md §1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EulerAngles {
    /// `ψ` in radians, `(−π, π]`.
    pub yaw_rad: f64,
    /// `θ` in radians, `[−π/2, π/2]`.
    pub pitch_rad: f64,
    /// `φ` in radians, `(−π, π]`.
    pub roll_rad: f64,
}

/// Below this `cos θ` the yaw is not separately defined and is reported as 0.
const GIMBAL_COS: f64 = 1e-15;

impl EulerAngles {
    /// From degrees.
    pub fn from_degrees(yaw_deg: f64, pitch_deg: f64, roll_deg: f64) -> Self {
        Self {
            yaw_rad: deg(yaw_deg),
            pitch_rad: deg(pitch_deg),
            roll_rad: deg(roll_deg),
        }
    }

    /// `(ψ°, θ°, φ°)`.
    pub fn to_degrees(&self) -> (f64, f64, f64) {
        (
            to_deg(self.yaw_rad),
            to_deg(self.pitch_rad),
            to_deg(self.roll_rad),
        )
    }

    /// The paper's orientation matrix `P` (transmitter frame → sensor frame).
    ///
    /// # Reference
    /// The paper, eq. 6.
    pub fn sensor_from_transmitter(&self) -> Rotation3<f64> {
        let (sp, cp) = libm::sincos(self.yaw_rad);
        let (st, ct) = libm::sincos(self.pitch_rad);
        let (sr, cr) = libm::sincos(self.roll_rad);
        Rotation3::from_matrix_unchecked(Matrix3::new(
            cp * ct,
            sp * ct,
            -st,
            cp * st * sr - sp * cr,
            sp * st * sr + cp * cr,
            sr * ct,
            cp * st * cr + sp * sr,
            sp * st * cr - cp * sr,
            ct * cr,
        ))
    }

    /// The angles of a rotation `P`, with `atan2` (docs/reference.md §1; the paper's eq. 17 uses
    /// `tan⁻¹` and `sin⁻¹`, which lose quadrants).
    ///
    /// `θ = atan2(−P₁₃, √(P₁₁² + P₁₂²))`, `ψ = atan2(P₁₂, P₁₁)`. The roll is taken from the
    /// lower rows de-rotated by the yaw,
    /// `φ = atan2(sψ P₃₁ − cψ P₃₂, cψ P₂₂ − sψ P₂₁)`, which equals eq. 17's
    /// `atan2(P₂₃, P₃₃)` away from `θ = ±90°` and stays exact at it: there yaw and roll
    /// are not separately defined, yaw is reported as 0 and roll carries `φ ∓ ψ`.
    ///
    /// # Reference
    /// The paper, eq. 17.
    pub fn from_sensor_from_transmitter(p: &Rotation3<f64>) -> Self {
        let m = p.matrix();
        let cos_pitch = libm::hypot(m[(0, 0)], m[(0, 1)]);
        let pitch_rad = libm::atan2(-m[(0, 2)], cos_pitch);
        let yaw_rad = if cos_pitch < GIMBAL_COS {
            0.0
        } else {
            atan2_wrapped(m[(0, 1)], m[(0, 0)])
        };
        let (sy, cy) = libm::sincos(yaw_rad);
        let roll_rad = atan2_wrapped(
            sy * m[(2, 0)] - cy * m[(2, 1)],
            cy * m[(1, 1)] - sy * m[(1, 0)],
        );
        Self {
            yaw_rad,
            pitch_rad,
            roll_rad,
        }
    }
}

/// A six-degree-of-freedom pose of the sensor in the transmitter frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Sensor position `p` in the transmitter frame, metres.
    pub position_m: Vector3<f64>,
    /// The paper's `P`: maps transmitter-frame vectors into the sensor frame.
    pub sensor_from_transmitter: Rotation3<f64>,
}

impl Pose {
    /// A pose from its parts.
    pub fn new(position_m: Vector3<f64>, sensor_from_transmitter: Rotation3<f64>) -> Self {
        Self {
            position_m,
            sensor_from_transmitter,
        }
    }

    /// A pose from the paper's six parameters.
    pub fn from_spherical_euler(position: SphericalPosition, orientation: EulerAngles) -> Self {
        Self::new(
            position.to_cartesian(),
            orientation.sensor_from_transmitter(),
        )
    }

    /// `(R, α, β)`.
    pub fn spherical(&self) -> SphericalPosition {
        SphericalPosition::from_cartesian(&self.position_m)
    }

    /// `(ψ, θ, φ)`.
    pub fn euler(&self) -> EulerAngles {
        EulerAngles::from_sensor_from_transmitter(&self.sensor_from_transmitter)
    }

    /// The attitude `Pᵀ`: maps sensor-frame vectors into the transmitter frame.
    pub fn transmitter_from_sensor(&self) -> Rotation3<f64> {
        self.sensor_from_transmitter.inverse()
    }

    /// The attitude `Pᵀ` as a unit quaternion with `w ≥ 0`.
    pub fn attitude_quaternion(&self) -> UnitQuaternion<f64> {
        let q = UnitQuaternion::from_rotation_matrix(&self.transmitter_from_sensor());
        if q.w < 0.0 {
            UnitQuaternion::new_unchecked(-q.into_inner())
        } else {
            q
        }
    }

    /// The attitude quaternion as `[w, x, y, z]` (docs/reference.md §1).
    pub fn quat_wxyz(&self) -> [f64; 4] {
        let q = self.attitude_quaternion();
        [q.w, q.i, q.j, q.k]
    }

    /// The angle of the rotation between two attitudes, radians in `[0, π]`.
    pub fn attitude_error_rad(&self, other: &Self) -> f64 {
        let d = self.sensor_from_transmitter.matrix()
            * other.sensor_from_transmitter.matrix().transpose();
        // Rotation angle from the antisymmetric and symmetric parts: accurate near 0 and π.
        let axis = Vector3::new(
            d[(2, 1)] - d[(1, 2)],
            d[(0, 2)] - d[(2, 0)],
            d[(1, 0)] - d[(0, 1)],
        );
        let s = axis.norm() / 2.0;
        let c = (d.trace() - 1.0) / 2.0;
        libm::atan2(s, c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f64::consts::FRAC_PI_2;

    #[test]
    fn paper_matrix_first_row() {
        let e = EulerAngles::from_degrees(10.0, 30.0, 45.0);
        let p = e.sensor_from_transmitter();
        let (sp, cp) = libm::sincos(deg(10.0));
        let (st, ct) = libm::sincos(deg(30.0));
        assert!((p[(0, 0)] - cp * ct).abs() < 1e-15);
        assert!((p[(0, 1)] - sp * ct).abs() < 1e-15);
        assert!((p[(0, 2)] + st).abs() < 1e-15);
        // P = Rx(φ)·Ry(θ)·Rz(ψ) with the passive (frame) rotations of the paper.
        let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), -deg(10.0));
        let ry = Rotation3::from_axis_angle(&Vector3::y_axis(), -deg(30.0));
        let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), -deg(45.0));
        let chain = rx * ry * rz;
        assert!((chain.matrix() - p.matrix()).norm() < 1e-15);
        // A proper rotation.
        assert!((p.matrix().determinant() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn euler_round_trip_and_ranges() {
        let e = EulerAngles::from_degrees(-170.0, 60.0, 120.0);
        let back = EulerAngles::from_sensor_from_transmitter(&e.sensor_from_transmitter());
        assert!((back.yaw_rad - e.yaw_rad).abs() < 1e-14);
        assert!((back.pitch_rad - e.pitch_rad).abs() < 1e-14);
        assert!((back.roll_rad - e.roll_rad).abs() < 1e-14);
        // ψ = 180° reported as +180, not −180.
        let e = EulerAngles::from_degrees(180.0, 0.0, 0.0);
        let back = EulerAngles::from_sensor_from_transmitter(&e.sensor_from_transmitter());
        assert!(back.yaw_rad > 0.0);
    }

    #[test]
    fn gimbal_lock_keeps_the_matrix() {
        for pitch in [FRAC_PI_2, -FRAC_PI_2] {
            let e = EulerAngles {
                yaw_rad: 0.4,
                pitch_rad: pitch,
                roll_rad: -1.1,
            };
            let p = e.sensor_from_transmitter();
            let back = EulerAngles::from_sensor_from_transmitter(&p);
            let q = back.sensor_from_transmitter();
            assert!((q.matrix() - p.matrix()).norm() < 1e-15);
            // Only φ − ψ (θ = +90°) or φ + ψ (θ = −90°) is defined.
            let combined = if pitch > 0.0 { -1.5 } else { -0.7 };
            let got = if pitch > 0.0 {
                back.roll_rad - back.yaw_rad
            } else {
                back.roll_rad + back.yaw_rad
            };
            assert!((crate::angle::wrap_pi(got - combined)).abs() < 1e-14);
        }
    }

    #[test]
    fn spherical_round_trip() {
        let s = SphericalPosition::from_degrees(0.4, 60.0, 130.0);
        let back = SphericalPosition::from_cartesian(&s.to_cartesian());
        assert!((back.distance_m - 0.4).abs() < 1e-15);
        assert!((back.azimuth_rad - deg(60.0)).abs() < 1e-14);
        assert!((back.elevation_rad - deg(130.0)).abs() < 1e-14);
        let on_axis = SphericalPosition::from_cartesian(&Vector3::new(0.0, 0.0, -2.0));
        assert_eq!(on_axis.azimuth_rad, 0.0);
        assert!((on_axis.elevation_rad - core::f64::consts::PI).abs() < 1e-15);
    }

    #[test]
    fn quaternion_is_the_attitude() {
        let pose = Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.3, 30.0, 45.0),
            EulerAngles::from_degrees(10.0, 30.0, 45.0),
        );
        let q = pose.attitude_quaternion();
        assert!(q.w >= 0.0);
        // The attitude maps sensor axes into the transmitter frame: Pᵀ.
        let v = Vector3::new(0.2, -0.7, 0.4);
        let expected = pose.sensor_from_transmitter.matrix().transpose() * v;
        assert!((q * v - expected).norm() < 1e-15);
    }

    #[test]
    fn attitude_error_is_the_rotation_angle() {
        let a = Pose::new(Vector3::zeros(), Rotation3::identity());
        let b = Pose::new(
            Vector3::zeros(),
            Rotation3::from_axis_angle(&Vector3::y_axis(), 0.3),
        );
        assert!((a.attitude_error_rad(&b) - 0.3).abs() < 1e-15);
        let c = Pose::new(
            Vector3::zeros(),
            Rotation3::from_axis_angle(&Vector3::x_axis(), core::f64::consts::PI),
        );
        assert!((a.attitude_error_rad(&c) - core::f64::consts::PI).abs() < 1e-15);
    }
}
