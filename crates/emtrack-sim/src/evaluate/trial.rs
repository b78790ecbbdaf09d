//! The trials at one grid point and orientation: noisy matrices solved by the three
//! methods, with the Cramér–Rao bound of the pose.

use emtrack_core::{ClosedForm, CramerRao, Pose, Refine, nalgebra::Vector3};
use rand::{SeedableRng, rngs::StdRng};

use super::{Evaluation, grid::orientation};

/// The results at one (grid point, orientation).
#[derive(Debug, Clone, PartialEq)]
pub struct PointResult {
    /// Index of the grid point.
    pub point: usize,
    /// Its distance from the transmitter centre, metres.
    pub distance_m: f64,
    /// Cramér–Rao bound of the position RMS error, metres (NaN where undefined).
    pub crb_position_m: f64,
    /// Cramér–Rao bound of the attitude RMS error, radians (NaN where undefined).
    pub crb_attitude_rad: f64,
    /// Per method ([`super::METHODS`]), per solved trial: the estimated position, metres.
    pub estimates: [Vec<Vector3<f64>>; 3],
    /// Per method, per solved trial: the position error, metres.
    pub position_err: [Vec<f64>; 3],
    /// Per method, per solved trial: the attitude error, radians.
    pub attitude_err: [Vec<f64>; 3],
    /// Per method: solutions nearer the mirrored position `−p` than `p`.
    pub flips: [usize; 3],
    /// Per method: trials without a solution.
    pub failures: [usize; 3],
}

impl Evaluation {
    /// The trials at grid point `point` (`position_m`) in orientation
    /// `orientation_index`; deterministic for the evaluation's seed.
    pub fn run_point(
        &self,
        point: usize,
        orientation_index: usize,
        position_m: Vector3<f64>,
    ) -> PointResult {
        let truth = Pose::new(
            position_m,
            orientation(orientation_index).sensor_from_transmitter(),
        );
        let mut item = PointResult {
            point,
            distance_m: position_m.norm(),
            crb_position_m: f64::NAN,
            crb_attitude_rad: f64::NAN,
            estimates: Default::default(),
            position_err: Default::default(),
            attitude_err: Default::default(),
            flips: [0; 3],
            failures: [0; 3],
        };
        let Some(s) = self.hardware.signals(&truth) else {
            // A grid point on a coil: every trial fails.
            item.failures = [self.trials; 3];
            return item;
        };
        let gains = self.hardware.gains();
        let sigma = self.noise.sigma_for(&s).max(f64::MIN_POSITIVE);
        let crb = if self.characterized {
            CramerRao::from_model(&self.hardware, &truth, sigma)
        } else {
            CramerRao::new(gains, &truth, sigma)
        };
        item.crb_position_m = crb.map_or(f64::NAN, |c| c.position_rms_m());
        item.crb_attitude_rad = crb.map_or(f64::NAN, |c| c.attitude_rms_rad());
        let mut rng = StdRng::seed_from_u64(
            self.seed
                ^ (point as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ ((orientation_index as u64) << 48),
        );
        let refine = Refine::default();
        for _ in 0..self.trials {
            let noisy = self.noise.apply(&s, &mut rng);
            let results = [
                ClosedForm::default().solve(&noisy, &self.isotropic, &self.hemisphere),
                ClosedForm::default().solve(&noisy, gains, &self.hemisphere),
                if self.characterized {
                    refine.solve_model(&noisy, &self.hardware, gains, &self.hemisphere)
                } else {
                    refine.solve(&noisy, gains, &self.hemisphere)
                }
                .map(|r| r.pose),
            ];
            for (m, r) in results.into_iter().enumerate() {
                match r {
                    Ok(pose) => {
                        let e = (pose.position_m - truth.position_m).norm();
                        if (pose.position_m + truth.position_m).norm() < e {
                            item.flips[m] += 1;
                        }
                        item.estimates[m].push(pose.position_m);
                        item.position_err[m].push(e);
                        item.attitude_err[m].push(pose.attitude_error_rad(&truth));
                    }
                    Err(_) => item.failures[m] += 1,
                }
            }
        }
        item
    }
}
