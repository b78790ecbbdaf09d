//! The solver benches' matrices, shared by `benches/closed_form.rs` and the examples
//! `solver_count` and `solver_min_time` (included by `#[path]`), so that a time, a
//! minimum and an instruction count are all over the same records.

use emtrack_core::nalgebra::Matrix3;
use emtrack_core::{EulerAngles, GainMatrix, Pose, SphericalPosition, signal_matrix};

/// 1024 noisy matrices over the workspace, so that branches and Newton counts vary
/// as they do in use.
pub fn inputs() -> Vec<Matrix3<f64>> {
    let gains = GainMatrix::paper_simulation();
    (0..1024)
        .map(|k| {
            let k = k as f64;
            let truth = Pose::from_spherical_euler(
                SphericalPosition::from_degrees(
                    0.1 + 0.0005 * k,
                    -170.0 + 0.33 * k,
                    5.0 + 0.17 * k,
                ),
                EulerAngles::from_degrees(0.35 * k - 180.0, 0.17 * k - 89.0, 179.0 - 0.3 * k),
            );
            let s = signal_matrix(&gains, &truth);
            // Deterministic 0.1 % perturbation.
            s.map_with_location(|r, c, v| {
                v * (1.0 + 1e-3 * ((k + 3.0 * r as f64 + c as f64).sin()))
            })
        })
        .collect()
}
