//! Simulated inputs of the calibrations: the three-point matrices, known-pose records
//! and stage records of a known truth.

use emtrack_core::calibration::{Observation, StageFrames, ThreePointSetup, three_point_signals};
use emtrack_core::nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use emtrack_core::{CoilModel, GainMatrix, signal_matrix};
use emtrack_sim::{Noise, random_poses};
use rand::{SeedableRng, rngs::StdRng};

/// Why an input cannot be simulated.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SimulateError {
    /// A three-point location is the transmitter centre.
    #[error("P{0} is at the transmitter centre: the field is singular there")]
    PointAtCentre(usize),
    /// The coil model has no field at a simulated pose.
    #[error("the coil model is undefined at a simulated pose")]
    Undefined,
    /// The coil model has no field at a stage pose.
    #[error("the model is undefined at stage pose {0} (a receiver on a transmitter coil)")]
    StageUndefined(usize),
}

/// The three matrices at P0, P1, P2 for `gains` and the transmitter at `offset_m` (lab
/// frame), with `noise` (seeded).
pub fn three_point_matrices(
    gains: &GainMatrix,
    setup: &ThreePointSetup,
    offset_m: &Vector3<f64>,
    noise: Noise,
    seed: u64,
) -> Result<[Matrix3<f64>; 3], SimulateError> {
    for (k, q) in setup.lab_points().iter().enumerate() {
        if (q - offset_m).norm() == 0.0 {
            return Err(SimulateError::PointAtCentre(k));
        }
    }
    let s = three_point_signals(gains.matrix(), setup, offset_m);
    let mut rng = StdRng::seed_from_u64(seed);
    Ok(s.map(|m| noise.apply(&m, &mut rng)))
}

/// `count` known poses ([`random_poses`]) with their signals: of `coils` if given, else
/// of the dipole model with `gains`; positions in the lab frame (`p + offset_m`).
pub fn known_poses(
    coils: Option<&CoilModel>,
    gains: &GainMatrix,
    count: usize,
    offset_m: &Vector3<f64>,
    noise: Noise,
    seed: u64,
) -> Result<Vec<Observation>, SimulateError> {
    let mut rng = StdRng::seed_from_u64(seed);
    let poses = random_poses(count, &mut rng);
    let mut out = Vec::with_capacity(count);
    for pose in poses {
        let clean = match coils {
            Some(m) => m.signals(&pose).ok_or(SimulateError::Undefined)?,
            None => signal_matrix(gains, &pose),
        };
        let s = noise.apply(&clean, &mut rng);
        out.push(Observation {
            position_m: pose.position_m + offset_m,
            sensor_from_transmitter: pose.sensor_from_transmitter,
            s,
        });
    }
    Ok(out)
}

/// The stage poses of the synthetic set: a grid of `n` nodes per axis over x, y ±50 mm,
/// z ±48 mm (like the ILEMT medium grid), three sensor fixtures (identity, 90° about x,
/// −90° about y) and stage yaw 0, ±45°, ±90°.
pub fn stage_grid(n: usize) -> Vec<Isometry3<f64>> {
    let h = std::f64::consts::FRAC_PI_2;
    let fixtures = [
        UnitQuaternion::identity(),
        UnitQuaternion::from_scaled_axis(Vector3::x() * h),
        UnitQuaternion::from_scaled_axis(Vector3::y() * -h),
    ];
    let mut out = Vec::new();
    for (f, fixture) in fixtures.iter().enumerate() {
        for i in 0..n * n * n {
            let c = |k: usize| ((i / n.pow(k as u32)) % n) as f64 / (n - 1) as f64 * 2.0 - 1.0;
            let yaw = ((i * 7 + f) % 5) as f64 - 2.0;
            out.push(Isometry3::from_parts(
                Translation3::new(0.05 * c(0), 0.05 * c(1), 0.048 * c(2)),
                UnitQuaternion::from_scaled_axis(Vector3::z() * yaw * h / 2.0) * fixture,
            ));
        }
    }
    out
}

/// Stage records (JSON lines, docs/reference.md §4.11) of the truth `model` and
/// `frames` on [`stage_grid`]`(grid)`, with `noise` (seeded).
pub fn stage_records(
    model: &CoilModel,
    frames: &StageFrames,
    grid: usize,
    noise: Noise,
    seed: u64,
) -> Result<String, SimulateError> {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut text = String::new();
    for (k, m) in stage_grid(grid).iter().enumerate() {
        let pose = frames.pose(m);
        let s = model
            .signals(&pose)
            .ok_or(SimulateError::StageUndefined(k))?;
        let s = noise.apply(&s, &mut rng);
        let q = m.rotation;
        let rows: [[f64; 3]; 3] = std::array::from_fn(|r| std::array::from_fn(|t| s[(r, t)]));
        text.push_str(
            &serde_json::json!({
                "file": "simulate-stage",
                "line": k + 1,
                "stage_from_mover": {
                    "position_m": [m.translation.x, m.translation.y, m.translation.z],
                    "quat_wxyz": [q.w, q.i, q.j, q.k],
                },
                "s": rows,
            })
            .to_string(),
        );
        text.push('\n');
    }
    Ok(text)
}
