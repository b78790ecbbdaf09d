//! The demo's tool trajectory: a stylus pivoting about a fixed point with its tip on
//! it, inside a cone, and a static reference sensor — a pure function of time, so the
//! demo, the simulator and the tests of pivot calibration share it.
//!
//! The stylus's sensor frame has the tip at `tip_from_sensor_m` (default
//! `[0, 0, 0.12]` m: the shaft along the sensor's z axis). At tilt 0 the shaft points
//! straight down the cone axis onto the pivot (`R₀`: sensor z = `−axis`). At time `t`
//! the stylus is tilted by `θ(t) = θ_max · sin(2π t / T_nod)` about the horizontal
//! axis `(cos φ(t), sin φ(t), 0)` (in the cone's frame), `φ(t) = 2π t / T_turn`, so
//! the shaft sweeps the whole cone of half-angle `θ_max` (the periods are
//! incommensurate), and it spins slowly about its shaft by `ρ(t) = ρ_max · sin(2π t /
//! T_spin)`:
//!
//! `R(t) = R_tilt(φ, θ) · R₀ · Rz(ρ)`, `p(t) = pivot − R(t) · tip_from_sensor_m`,
//!
//! so the tip `p + R·tip` stays exactly on the pivot point at every `t`.
//!
//! # Reference
//! PLUS user manual, "Pivot calibration" (the stylus is pivoted about its tip in a
//! cone); Yaniv, "Which pivot calibration?", Proc. SPIE 9415 (2015) (the model
//! `p + R·t_tip = pivot`).

use core::f64::consts::{FRAC_PI_6, PI, TAU};

use nalgebra::{Isometry3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};

/// The pivoting motion's parameters ([`PivotMotion::demo`] is the demo's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PivotMotion {
    /// The pivot point (where the tip rests), tracker frame, metres.
    pub pivot_m: Vector3<f64>,
    /// The tip in the stylus sensor's frame, metres.
    pub tip_from_sensor_m: Vector3<f64>,
    /// The cone's axis (from the pivot towards the handle), tracker frame; normalized
    /// on use.
    pub axis: Vector3<f64>,
    /// Largest tilt of the shaft from the axis, radians (`θ_max`).
    pub cone_half_angle_rad: f64,
    /// Period of the tilt `θ(t)`, seconds (`T_nod`).
    pub nod_period_s: f64,
    /// Period of the tilt's direction `φ(t)`, seconds (`T_turn`).
    pub turn_period_s: f64,
    /// Largest spin about the shaft, radians (`ρ_max`).
    pub spin_rad: f64,
    /// Period of the spin, seconds (`T_spin`).
    pub spin_period_s: f64,
    /// The static reference sensor, `ReferenceToTracker`.
    pub tracker_from_reference: Isometry3<f64>,
}

impl PivotMotion {
    /// The demo: pivot at `(0.30, 0.05, −0.06)` m, tip `[0, 0, 0.12]` m, cone axis `+z`,
    /// ±30°, nod 3 s, turn 7.3 s, spin ±20° over 11 s; the reference sensor at
    /// `(0.28, −0.10, −0.08)` m, rotated 30° about `(1, 1, 1)`. Every sensor position
    /// stays on the `+x` side, 0.2–0.4 m from the transmitter.
    pub fn demo() -> Self {
        Self {
            pivot_m: Vector3::new(0.30, 0.05, -0.06),
            tip_from_sensor_m: Vector3::new(0.0, 0.0, 0.12),
            axis: Vector3::z(),
            cone_half_angle_rad: FRAC_PI_6,
            nod_period_s: 3.0,
            turn_period_s: 7.3,
            spin_rad: 20f64.to_radians(),
            spin_period_s: 11.0,
            tracker_from_reference: Isometry3::from_parts(
                Translation3::new(0.28, -0.10, -0.08),
                UnitQuaternion::from_axis_angle(
                    &Unit::new_normalize(Vector3::new(1.0, 1.0, 1.0)),
                    PI / 6.0,
                ),
            ),
        }
    }

    /// The rotation taking the tracker's `z` to the cone axis (the cone's frame).
    fn cone_frame(&self) -> Rotation3<f64> {
        Rotation3::rotation_between(&Vector3::z(), &self.axis)
            .unwrap_or_else(|| Rotation3::from_axis_angle(&Vector3::x_axis(), PI))
    }

    /// `(θ, φ, ρ)` at `t`: tilt, its direction, spin (radians).
    pub fn angles_rad(&self, t_s: f64) -> (f64, f64, f64) {
        let theta = self.cone_half_angle_rad * libm::sin(TAU * t_s / self.nod_period_s);
        let phi = TAU * t_s / self.turn_period_s;
        let rho = self.spin_rad * libm::sin(TAU * t_s / self.spin_period_s);
        (theta, phi, rho)
    }
}

impl Default for PivotMotion {
    fn default() -> Self {
        Self::demo()
    }
}

/// Both sensors at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PivotPoses {
    /// `StylusToTracker`.
    pub tracker_from_stylus: Isometry3<f64>,
    /// `ReferenceToTracker` (static).
    pub tracker_from_reference: Isometry3<f64>,
}

/// The stylus and the reference at time `t_s` (module docs). The tip
/// `tracker_from_stylus · tip_from_sensor_m` equals `pivot_m` to rounding.
pub fn pivot_trajectory(motion: &PivotMotion, t_s: f64) -> PivotPoses {
    let (theta, phi, rho) = motion.angles_rad(t_s);
    let cone = motion.cone_frame();
    let (s, c) = libm::sincos(phi);
    let tilt_axis = Unit::new_normalize(cone * Vector3::new(c, s, 0.0));
    let tilt = Rotation3::from_axis_angle(&tilt_axis, theta);
    // R₀: the sensor's z along −axis (rotation by π about the cone's x).
    let r0 = cone * Rotation3::from_axis_angle(&Vector3::x_axis(), PI);
    let spin = Rotation3::from_axis_angle(&Vector3::z_axis(), rho);
    let r = tilt * r0 * spin;
    let p = motion.pivot_m - r * motion.tip_from_sensor_m;
    PivotPoses {
        tracker_from_stylus: Isometry3::from_parts(
            Translation3::from(p),
            UnitQuaternion::from_rotation_matrix(&r),
        ),
        tracker_from_reference: motion.tracker_from_reference,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tip_stays_on_the_pivot_and_the_shaft_stays_in_the_cone() {
        let m = PivotMotion::demo();
        let mut largest_tilt: f64 = 0.0;
        for k in 0..2000 {
            let t = k as f64 * 0.01;
            let poses = pivot_trajectory(&m, t);
            let tip = poses
                .tracker_from_stylus
                .transform_point(&m.tip_from_sensor_m.into());
            assert!((tip.coords - m.pivot_m).norm() < 1e-15, "t = {t}");
            // The shaft (sensor → tip) against −axis.
            let shaft = poses.tracker_from_stylus.rotation * Vector3::z();
            let tilt = libm::acos((-shaft.dot(&m.axis)).clamp(-1.0, 1.0));
            assert!(tilt <= m.cone_half_angle_rad + 1e-12, "t = {t}: {tilt}");
            largest_tilt = largest_tilt.max(tilt);
            let p = poses.tracker_from_stylus.translation.vector;
            assert!(p.x > 0.0 && (0.2..0.4).contains(&p.norm()), "t = {t}: {p}");
            assert_eq!(poses.tracker_from_reference, m.tracker_from_reference);
        }
        assert!(largest_tilt > 0.99 * m.cone_half_angle_rad);
        let r = m.tracker_from_reference.translation.vector;
        assert!(r.x > 0.0 && (0.2..0.4).contains(&r.norm()));
    }

    #[test]
    fn any_cone_axis_keeps_the_tip_fixed() {
        for axis in [Vector3::z(), -Vector3::z(), Vector3::new(1.0, -2.0, 0.5)] {
            let m = PivotMotion {
                axis,
                ..PivotMotion::demo()
            };
            let p0 = pivot_trajectory(&m, 0.0);
            let shaft = p0.tracker_from_stylus.rotation * Vector3::z();
            assert!((shaft + axis.normalize()).norm() < 1e-12, "{axis}");
            for t in [0.3, 1.7, 4.2] {
                let tip = pivot_trajectory(&m, t)
                    .tracker_from_stylus
                    .transform_point(&m.tip_from_sensor_m.into());
                assert!((tip.coords - m.pivot_m).norm() < 1e-15);
            }
        }
    }
}
