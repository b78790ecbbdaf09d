//! Poses to simulate: the built-in figure-eight trajectory and random poses around the
//! transmitter.

use std::f64::consts::TAU;

use emtrack_core::nalgebra::{Rotation3, Vector3};
use emtrack_core::{EulerAngles, Pose};
use rand::Rng;

/// The built-in trajectory: `n` poses of a sensor moving along a closed figure-eight
/// in front of the transmitter (x from 0.16 m to 0.44 m, |y| ≤ 0.15 m, |z| ≤ 0.10 m),
/// turning through ±60° of yaw, ±40° of pitch and ±90° of roll. It stays in the `+x`
/// half-space, the default hemisphere. Sample `k` is at `t = k / rate`.
pub fn demo_trajectory(n: usize) -> Vec<Pose> {
    (0..n).map(|k| demo_pose(k, n)).collect()
}

/// Sample `k` of the `n`-sample built-in trajectory (see [`demo_trajectory`]), for
/// callers that stream it without holding it in memory.
pub fn demo_pose(k: usize, n: usize) -> Pose {
    let s = k as f64 / n.max(1) as f64; // one loop over the whole trajectory
    let a = TAU * s;
    let position_m = Vector3::new(
        0.30 + 0.14 * a.sin(),
        0.15 * (2.0 * a).sin(),
        0.10 * a.cos(),
    );
    let e = EulerAngles::from_degrees(
        60.0 * a.sin(),
        40.0 * (2.0 * a + 0.3).sin(),
        90.0 * (a + 1.0).sin(),
    );
    Pose::new(position_m, e.sensor_from_transmitter())
}

/// Random poses, 0.15–0.5 m from the transmitter in any direction, any orientation.
pub fn random_poses(n: usize, rng: &mut impl Rng) -> Vec<Pose> {
    (0..n)
        .map(|_| {
            let d = loop {
                let v = Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                let n: f64 = v.norm();
                if n > 0.1 && n <= 1.0 {
                    break v / n;
                }
            };
            let r = rng.random_range(0.15..0.5);
            let rot = Rotation3::from_euler_angles(
                rng.random_range(-3.1..3.1),
                rng.random_range(-1.5..1.5),
                rng.random_range(-3.1..3.1),
            );
            Pose::new(d * r, rot)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{SeedableRng, rngs::StdRng};

    #[test]
    fn trajectory_stays_in_front() {
        for p in demo_trajectory(500) {
            assert!(p.position_m.x > 0.15 && p.position_m.norm() < 0.5);
        }
    }

    #[test]
    fn random_poses_lie_in_the_shell() {
        let mut rng = StdRng::seed_from_u64(3);
        for p in random_poses(200, &mut rng) {
            let r = p.position_m.norm();
            assert!((0.15..0.5).contains(&r), "{r}");
        }
    }
}
