//! The matrices of the `solve_count` and `solve_split` examples (included by `#[path]`),
//! so that an instruction count and a time are over the same records.

use emtrack_core::{EulerAngles, GainMatrix, Pose, SphericalPosition};

/// `n` row-major 3×3 matrices (9 × `n` values) over the workspace with a deterministic
/// 0.1 %-scale perturbation, as the Python module receives them.
pub fn inputs(n: usize) -> Vec<f64> {
    let gains = GainMatrix::paper_simulation();
    let mut out = Vec::with_capacity(9 * n);
    for k in 0..n {
        let pose = Pose::from_spherical_euler(
            SphericalPosition::from_degrees(
                0.12 + 0.0003 * (k % 1000) as f64,
                (k % 179) as f64 - 89.0,
                (k % 170) as f64 + 5.0,
            ),
            EulerAngles::from_degrees((k % 50) as f64, -((k % 80) as f64), (k % 33) as f64),
        );
        let s = emtrack_core::signal_matrix(&gains, &pose);
        for r in 0..3 {
            for t in 0..3 {
                out.push(s[(r, t)] * (1.0 + 1e-3 * (((k * 9 + 3 * r + t) % 7) as f64 - 3.0)));
            }
        }
    }
    out
}
