//! The statistics of an evaluation per method: RMS, 95th percentile and maximum errors,
//! the error of known grid distances, jitter, and the ratio to the Cramér–Rao bound.

use emtrack_core::nalgebra::Vector3;
use serde::Serialize;

use super::PointResult;
use crate::stats::{percentile, rms};

/// Summary statistics of one method (the keys of `evaluate --json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MethodStats {
    /// The method's name ([`super::METHODS`]).
    pub method: &'static str,
    /// Position error RMS, mm.
    pub position_rms_mm: f64,
    /// Position error 95th percentile, mm.
    pub position_p95_mm: f64,
    /// Largest position error, mm.
    pub position_max_mm: f64,
    /// Attitude error RMS, degrees.
    pub attitude_rms_deg: f64,
    /// Attitude error 95th percentile, degrees.
    pub attitude_p95_deg: f64,
    /// Largest attitude error, degrees.
    pub attitude_max_deg: f64,
    /// RMS error of the measured distance between grid neighbours (the known spacing).
    pub distance_rms_mm: f64,
    /// Mean distance error (bias) between grid neighbours.
    pub distance_mean_mm: f64,
    /// RMS over points of the standard deviation of a static pose's position.
    pub jitter_mm: f64,
    /// √(mean over points of MSE/CRB²), position.
    pub position_rms_over_crb: f64,
    /// √(mean over points of MSE/CRB²), attitude.
    pub attitude_rms_over_crb: f64,
    /// Solutions in the mirrored hemisphere.
    pub hemisphere_flips: usize,
    /// Trials without a solution.
    pub failures: usize,
}

/// The errors of known distances for method `m`: each grid neighbour in +x, +y, +z,
/// same orientation and trial, `‖p̂ₐ − p̂_b‖ − step`, metres. `items` are in the order
/// point-major, orientation-minor.
fn distance_errors(
    items: &[PointResult],
    points: &[Vector3<f64>],
    orientations: usize,
    step_m: f64,
    m: usize,
) -> Vec<f64> {
    let index_of = |p: &Vector3<f64>| points.iter().position(|q| (q - p).norm() < 1e-9);
    let lookup = |i: usize, o: usize| &items[i * orientations + o];
    let mut dist_err = Vec::new();
    for (i, p) in points.iter().enumerate() {
        for d in [Vector3::x(), Vector3::y(), Vector3::z()] {
            let Some(j) = index_of(&(p + d * step_m)) else {
                continue;
            };
            for o in 0..orientations {
                let (a, b) = (lookup(i, o), lookup(j, o));
                if a.failures[m] == 0 && b.failures[m] == 0 {
                    for (pa, pb) in a.estimates[m].iter().zip(&b.estimates[m]) {
                        dist_err.push((pa - pb).norm() - step_m);
                    }
                }
            }
        }
    }
    dist_err
}

/// The standard deviation of each static pose's position estimates (sample, n − 1),
/// metres, where a method solved at least two trials.
fn jitter(items: &[PointResult], m: usize) -> Vec<f64> {
    items
        .iter()
        .filter(|it| it.estimates[m].len() >= 2)
        .map(|it| {
            let n = it.estimates[m].len() as f64;
            let mean = it.estimates[m].iter().sum::<Vector3<f64>>() / n;
            (it.estimates[m]
                .iter()
                .map(|e| (e - mean).norm_squared())
                .sum::<f64>()
                / (n - 1.0))
                .sqrt()
        })
        .collect()
}

/// The statistics of method `m` (named `method`) over all results.
pub fn method_stats(
    items: &[PointResult],
    points: &[Vector3<f64>],
    orientations: usize,
    step_m: f64,
    m: usize,
    method: &'static str,
) -> MethodStats {
    let mut pos: Vec<f64> = items
        .iter()
        .flat_map(|it| it.position_err[m].iter().copied())
        .collect();
    let mut att: Vec<f64> = items
        .iter()
        .flat_map(|it| it.attitude_err[m].iter().copied())
        .collect();
    let dist_err = distance_errors(items, points, orientations, step_m, m);
    let jitter = jitter(items, m);
    let ratio = |err: &dyn Fn(&PointResult) -> &Vec<f64>, crb: &dyn Fn(&PointResult) -> f64| {
        let r: Vec<f64> = items
            .iter()
            .filter(|it| !err(it).is_empty() && crb(it) > 0.0)
            .map(|it| rms(err(it)) / crb(it))
            .collect();
        rms(&r)
    };
    MethodStats {
        method,
        position_rms_mm: rms(&pos) * 1e3,
        position_p95_mm: percentile(&mut pos, 0.95) * 1e3,
        position_max_mm: pos.last().copied().unwrap_or(f64::NAN) * 1e3,
        attitude_rms_deg: rms(&att).to_degrees(),
        attitude_p95_deg: percentile(&mut att, 0.95).to_degrees(),
        attitude_max_deg: att.last().copied().unwrap_or(f64::NAN).to_degrees(),
        distance_rms_mm: rms(&dist_err) * 1e3,
        distance_mean_mm: if dist_err.is_empty() {
            f64::NAN
        } else {
            dist_err.iter().sum::<f64>() / dist_err.len() as f64 * 1e3
        },
        jitter_mm: rms(&jitter) * 1e3,
        position_rms_over_crb: ratio(&|it| &it.position_err[m], &|it| it.crb_position_m),
        attitude_rms_over_crb: ratio(&|it| &it.attitude_err[m], &|it| it.crb_attitude_rad),
        hemisphere_flips: items.iter().map(|it| it.flips[m]).sum(),
        failures: items.iter().map(|it| it.failures[m]).sum(),
    }
}
