//! Pivot calibration: the tip offset of a tool (a stylus, a needle) from poses of its
//! sensor while the tip rests in a fixed divot and the tool turns about it.
//!
//! Every pose `tracker_from_sensor = (R_i, p_i)` puts the tip at the same point:
//!
//! ```text
//! R_i · t + p_i = c        t = tip_from_sensor_m (sensor frame), c = pivot_m (tracker frame)
//! ```
//!
//! Stacked over `N` poses this is the linear least-squares problem `[R_i  −I] [t; c] =
//! −p_i` (3N × 6). Its normal equations are solved by eliminating `c` (the Schur
//! complement): with the means `R̄ = ΣR_i/N`, `p̄ = Σp_i/N`,
//!
//! ```text
//! A t = b,   A = Σ (R_i − R̄)ᵀ (R_i − R̄),   b = −Σ (R_i − R̄)ᵀ (p_i − p̄),   c = R̄ t + p̄,
//! ```
//!
//! which is the same solution with the data centred (no cancellation between the
//! 6 × 6 blocks). `A` (3 × 3, sensor frame) says what the rotations determine:
//! `dᵀ(A/N)d` is the mean square distance a point one metre from the sensor along the
//! unit direction `d` moves about its mean position — its *swing* (radians, for small
//! angles). A rotation about `d` does not move the point on `d`, so a tool turned about
//! one axis only leaves the tip's component along that axis undetermined: the smallest
//! eigenvalue of `A/N` and its eigenvector name the missing range. Tilting in two
//! directions determines everything; spin about the shaft is not needed, but it counts as
//! a second direction (tilt in one plane plus spin is enough). A pure spin with no tilt
//! leaves the along-shaft component undetermined.
//!
//! # Reference
//! The algebraic (linear least-squares) pivot calibration: Z. Yaniv, "Which pivot
//! calibration?", Proc. SPIE 9415 (2015), section 2.1.

use core::fmt;

use nalgebra::{Matrix3, Rotation3, SymmetricEigen, Unit, Vector3};

use crate::Pose;
use crate::solver::nearest_rotation;

/// Default smallest rms swing (see the module docs) that counts as determining the tip:
/// 5° (rms): a pivot motion that covers a cone of ±10° evenly gives that much in its
/// weakest direction (about half the cone's half-angle).
pub const DEFAULT_MIN_SWING_RAD: f64 = 5.0 * core::f64::consts::PI / 180.0;

/// Fewest poses of a pivot calibration.
pub const MIN_PIVOT_POSES: usize = 3;

/// A direction in the sensor frame, written as the sensor axis it is (within 15°) or as
/// a unit vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorDirection(pub [f64; 3]);

impl fmt::Display for SensorDirection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let d = self.0;
        for (k, name) in ["x", "y", "z"].iter().enumerate() {
            // cos 15° = 0.966
            if d[k].abs() > 0.966 {
                return write!(f, "the sensor's {name} axis");
            }
        }
        write!(
            f,
            "the sensor direction ({:.2}, {:.2}, {:.2})",
            d[0], d[1], d[2]
        )
    }
}

/// Why a pivot calibration was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PivotError {
    /// Fewer than [`MIN_PIVOT_POSES`] poses.
    #[error("{poses} pose(s): a pivot calibration needs at least {MIN_PIVOT_POSES}")]
    TooFewPoses {
        /// Poses given.
        poses: usize,
    },
    /// A pose holds a NaN or an infinity.
    #[error("pose {index}: not finite")]
    NonFinite {
        /// 0-based index of the pose.
        index: usize,
    },
    /// The tool turned too little in some direction (and not mainly about one axis).
    #[error(
        "the tool turned too little: a point 1 m from the sensor along {weak_direction} swings only {weakest_swing_deg:.2}° rms (at least {min_swing_deg:.1}° is needed in every direction; the most in any direction is {strongest_swing_deg:.2}°); pivot the tool about its tip through at least ±15° in two directions"
    )]
    TooLittleRotation {
        /// The worst-determined direction, sensor frame.
        weak_direction: SensorDirection,
        /// Its rms swing (degrees).
        weakest_swing_deg: f64,
        /// The largest rms swing (degrees).
        strongest_swing_deg: f64,
        /// The threshold (degrees).
        min_swing_deg: f64,
    },
    /// The tool turned mainly about one axis (a point on it swings less than half as much
    /// as the best-determined direction): the tip's component along it is undetermined.
    #[error(
        "the rotations do not determine the tip offset along {weak_direction}: the tool turned mainly about that axis (a point on it swings {weak_swing_deg:.2}° rms, at least {min_swing_deg:.1}° needed; other directions {strong_swing_deg:.1}°); tilt the tool in a second direction — pivot through at least ±15° in two directions (a spin about the shaft alone does not determine the tip's distance along the shaft)"
    )]
    OneAxis {
        /// The undetermined direction, sensor frame.
        weak_direction: SensorDirection,
        /// Its rms swing (degrees).
        weak_swing_deg: f64,
        /// The largest rms swing (degrees).
        strong_swing_deg: f64,
        /// The threshold (degrees).
        min_swing_deg: f64,
    },
}

/// The result of a pivot calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PivotResult {
    /// The tip in the sensor frame, metres.
    pub tip_from_sensor_m: Vector3<f64>,
    /// The pivot point in the tracker frame (the frame of the poses), metres.
    pub pivot_m: Vector3<f64>,
    /// RMS over the poses of `|R_i t + p_i − c|`, metres.
    pub rms_m: f64,
    /// The largest of them, metres.
    pub max_m: f64,
    /// 0-based index of the pose with the largest residual.
    pub max_index: usize,
    /// Poses used.
    pub poses: usize,
    /// The rms swings (module docs) along the principal directions, radians, smallest
    /// first.
    pub swing_rad: [f64; 3],
    /// The principal directions (sensor frame), in the order of `swing_rad`.
    pub swing_directions: [Vector3<f64>; 3],
    /// The largest angle between a pose's attitude and the mean attitude, radians.
    pub max_tilt_rad: f64,
}

impl PivotResult {
    /// The residual `|R t + p − c|` of one pose, metres.
    pub fn residual_m(&self, pose: &Pose) -> f64 {
        (pose.transmitter_from_sensor() * self.tip_from_sensor_m + pose.position_m - self.pivot_m)
            .norm()
    }

    /// Where a pose puts the tip (tracker frame).
    pub fn tip_m(&self, pose: &Pose) -> Vector3<f64> {
        pose.transmitter_from_sensor() * self.tip_from_sensor_m + pose.position_m
    }
}

/// The pivot calibration of `poses` (each the sensor's pose in the tracker frame): the
/// tip offset, the pivot point and the residuals, or a refusal when the rotations do not
/// determine the tip to `min_swing_rad` (module docs; [`DEFAULT_MIN_SWING_RAD`]).
///
/// # Reference
/// Module docs; Yaniv (2015), section 2.1.
pub fn pivot_calibration(poses: &[Pose], min_swing_rad: f64) -> Result<PivotResult, PivotError> {
    let n = poses.len();
    if n < MIN_PIVOT_POSES {
        return Err(PivotError::TooFewPoses { poses: n });
    }
    let mut r_mean = Matrix3::zeros();
    let mut p_mean = Vector3::zeros();
    for (index, pose) in poses.iter().enumerate() {
        let r = pose.transmitter_from_sensor();
        if !(r.matrix().iter().all(|v| v.is_finite())
            && pose.position_m.iter().all(|v| v.is_finite()))
        {
            return Err(PivotError::NonFinite { index });
        }
        r_mean += r.matrix();
        p_mean += pose.position_m;
    }
    let nf = n as f64;
    r_mean /= nf;
    p_mean /= nf;
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for pose in poses {
        let d = pose.transmitter_from_sensor().matrix() - r_mean;
        a += d.transpose() * d;
        b -= d.transpose() * (pose.position_m - p_mean);
    }
    let eig = SymmetricEigen::new(a / nf);
    let mut order = [0usize, 1, 2];
    order.sort_unstable_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
    let swing_rad = order.map(|i| libm::sqrt(eig.eigenvalues[i].max(0.0)));
    let swing_directions = order.map(|i| eig.eigenvectors.column(i).into_owned());
    let to_deg = crate::angle::to_deg;
    if !(swing_rad[0] >= min_swing_rad) {
        let d = swing_directions[0];
        let weak_direction = SensorDirection([d.x, d.y, d.z]);
        return Err(
            if swing_rad[2] >= min_swing_rad && swing_rad[0] < 0.5 * swing_rad[2] {
                PivotError::OneAxis {
                    weak_direction,
                    weak_swing_deg: to_deg(swing_rad[0]),
                    strong_swing_deg: to_deg(swing_rad[2]),
                    min_swing_deg: to_deg(min_swing_rad),
                }
            } else {
                PivotError::TooLittleRotation {
                    weak_direction,
                    weakest_swing_deg: to_deg(swing_rad[0]),
                    strongest_swing_deg: to_deg(swing_rad[2]),
                    min_swing_deg: to_deg(min_swing_rad),
                }
            },
        );
    }
    // A t = b in the eigenbasis (every eigenvalue is at least min_swing² here).
    let mut tip = Vector3::zeros();
    for i in 0..3 {
        let v = eig.eigenvectors.column(i);
        tip += v * (v.dot(&b) / (eig.eigenvalues[i] * nf));
    }
    let pivot = r_mean * tip + p_mean;
    let mean_attitude = nearest_rotation(&r_mean).unwrap_or_else(Rotation3::identity);
    let mut sum_sq = 0.0;
    let mut max_m = 0.0;
    let mut max_index = 0;
    let mut max_tilt_rad: f64 = 0.0;
    for (i, pose) in poses.iter().enumerate() {
        let r = pose.transmitter_from_sensor();
        let e = (r * tip + pose.position_m - pivot).norm();
        sum_sq += e * e;
        if e > max_m {
            max_m = e;
            max_index = i;
        }
        max_tilt_rad = max_tilt_rad.max(mean_attitude.angle_to(&r));
    }
    Ok(PivotResult {
        tip_from_sensor_m: tip,
        pivot_m: pivot,
        rms_m: libm::sqrt(sum_sq / nf),
        max_m,
        max_index,
        poses: n,
        swing_rad,
        swing_directions,
        max_tilt_rad,
    })
}

/// A simulated pivot motion: the tool's tip rests at `pivot_m` while its shaft sweeps a
/// cone of half-angle `cone_rad` about the neutral attitude, optionally spinning about the
/// shaft.
///
/// The shaft is the sensor-frame direction `s = −t/|t|` (from the tip to the sensor;
/// sensor z if `t = 0`). Pose `k` of `count` has the attitude
/// `R_k = R_0 · Rot(a_k, θ_k) · Rot(s, spin_rad · sin(0.7 k))` with the tilt axis
/// `a_k = cos φ_k u + sin φ_k v` (`u, v ⟂ s`), a Fibonacci spiral over the cap:
/// `cos θ_k = 1 − (k + ½)/count · (1 − cos cone_rad)`, `φ_k = k · 137.5°` (uniform in
/// solid angle), and the position `p_k = pivot_m − R_k t`, so that `R_k t + p_k = pivot_m`
/// exactly.
///
/// # Reference
/// Module docs; the spiral: Á. González, "Measurement of areas on a sphere using Fibonacci
/// and latitude–longitude lattices", Math. Geosci. 42 (2010).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PivotSweep {
    /// The pivot point (tracker frame), metres.
    pub pivot_m: Vector3<f64>,
    /// The tip in the sensor frame, metres.
    pub tip_from_sensor_m: Vector3<f64>,
    /// `R_0`: the attitude (`tracker_from_sensor`) at the cone's axis.
    pub neutral_tracker_from_sensor: Rotation3<f64>,
    /// Half-angle of the cone, radians.
    pub cone_rad: f64,
    /// Amplitude of the spin about the shaft, radians (0: none).
    pub spin_rad: f64,
    /// Number of poses.
    pub count: usize,
}

impl PivotSweep {
    /// The motion with the neutral attitude the identity and no spin.
    pub fn new(
        pivot_m: Vector3<f64>,
        tip_from_sensor_m: Vector3<f64>,
        cone_rad: f64,
        count: usize,
    ) -> Self {
        Self {
            pivot_m,
            tip_from_sensor_m,
            neutral_tracker_from_sensor: Rotation3::identity(),
            cone_rad,
            spin_rad: 0.0,
            count,
        }
    }

    /// The shaft direction `s` and two unit vectors `u, v` perpendicular to it (sensor
    /// frame).
    fn shaft_basis(&self) -> (Unit<Vector3<f64>>, Vector3<f64>, Vector3<f64>) {
        let s = Unit::try_new(-self.tip_from_sensor_m, 1e-12).unwrap_or(Vector3::z_axis());
        let helper = if s.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let u = s.cross(&helper).normalize();
        let v = s.cross(&u);
        (s, u, v)
    }

    /// Pose `k` (the sensor in the tracker frame).
    pub fn pose(&self, k: usize) -> Pose {
        let (s, u, v) = self.shaft_basis();
        let n = self.count.max(1) as f64;
        let kf = k as f64;
        let cos_tilt = 1.0 - (kf + 0.5) / n * (1.0 - libm::cos(self.cone_rad));
        let tilt = libm::acos(cos_tilt.clamp(-1.0, 1.0));
        let golden = core::f64::consts::PI * (3.0 - libm::sqrt(5.0));
        let (sp, cp) = libm::sincos(kf * golden);
        let axis = Unit::new_normalize(u * cp + v * sp);
        let spin = self.spin_rad * libm::sin(0.7 * kf);
        let r = self.neutral_tracker_from_sensor
            * Rotation3::from_axis_angle(&axis, tilt)
            * Rotation3::from_axis_angle(&s, spin);
        let position_m = self.pivot_m - r * self.tip_from_sensor_m;
        Pose::new(position_m, r.inverse())
    }

    /// Every pose, in order.
    pub fn poses(&self) -> impl Iterator<Item = Pose> + '_ {
        (0..self.count).map(|k| self.pose(k))
    }
}

/// `count` poses of a tool pivoting about `pivot_m` within a cone of half-angle
/// `cone_rad` about the identity attitude, without spin ([`PivotSweep`]).
pub fn pivot_sweep(
    pivot_m: Vector3<f64>,
    tip_from_sensor_m: Vector3<f64>,
    cone_rad: f64,
    count: usize,
) -> impl Iterator<Item = Pose> {
    let motion = PivotSweep::new(pivot_m, tip_from_sensor_m, cone_rad, count);
    (0..count).map(move |k| motion.pose(k))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_generator_keeps_the_tip_on_the_pivot() {
        let motion = PivotSweep {
            spin_rad: 0.5,
            ..PivotSweep::new(
                Vector3::new(0.3, 0.02, -0.01),
                Vector3::new(0.01, -0.005, -0.12),
                0.5,
                50,
            )
        };
        let mut max_tilt: f64 = 0.0;
        for pose in motion.poses() {
            let tip = pose.transmitter_from_sensor() * motion.tip_from_sensor_m + pose.position_m;
            assert!((tip - motion.pivot_m).norm() < 1e-15);
            max_tilt = max_tilt.max(pose.transmitter_from_sensor().angle());
        }
        assert!(max_tilt > 0.45, "{max_tilt}");
    }
}
