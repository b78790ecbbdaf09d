//! The evaluation grid: positions over a workspace box and the orientation set.

use emtrack_core::EulerAngles;
use emtrack_core::nalgebra::Vector3;

/// Most grid points of an evaluation (the neighbour search is quadratic in them).
pub const MAX_POINTS: f64 = 200_000.0;
/// Most pose evaluations of an evaluation (points × orientations × trials × 3 methods):
/// about ten minutes on one core; more is a typo (millimetres for metres), not a study.
pub const MAX_EVALUATIONS: f64 = 1e8;

/// A grid of positions with spacing `step_m` over the box
/// `[xmin, xmax, ymin, ymax, zmin, zmax]` (metres, transmitter frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Grid {
    /// `[xmin, xmax, ymin, ymax, zmin, zmax]`, metres.
    pub workspace_m: [f64; 6],
    /// Spacing, metres (also the known distance between neighbours).
    pub step_m: f64,
}

/// The nodes `lo, lo + step, …` up to `hi` (with a rounding allowance).
fn grid_axis(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let n = ((hi - lo) / step + 1e-9).floor() as usize;
    (0..=n).map(|i| lo + step * i as f64).collect()
}

impl Grid {
    /// The number of nodes, computed without building them (NaN or huge for absurd
    /// boxes: check it before [`Grid::points`]).
    pub fn node_count(&self) -> f64 {
        let w = self.workspace_m;
        let axis = |lo: f64, hi: f64| ((hi - lo) / self.step_m + 1e-9).floor() + 1.0;
        axis(w[0], w[1]) * axis(w[2], w[3]) * axis(w[4], w[5])
    }

    /// The nodes, x slowest and z fastest, without the one within 1 mm of the
    /// transmitter centre (the field is singular there).
    pub fn points(&self) -> Vec<Vector3<f64>> {
        let w = self.workspace_m;
        let (xs, ys, zs) = (
            grid_axis(w[0], w[1], self.step_m),
            grid_axis(w[2], w[3], self.step_m),
            grid_axis(w[4], w[5], self.step_m),
        );
        let mut points = Vec::new();
        for &x in &xs {
            for &y in &ys {
                for &z in &zs {
                    let p = Vector3::new(x, y, z);
                    if p.norm() > 1e-3 {
                        points.push(p);
                    }
                }
            }
        }
        points
    }
}

/// Orientation `k` of the set: awkward ones first (θ = ±90°, ψ = 180°, …), then a
/// deterministic spread.
pub fn orientation(k: usize) -> EulerAngles {
    const FIXED: [(f64, f64, f64); 6] = [
        (0.0, 0.0, 0.0),
        (30.0, 90.0, -45.0),
        (180.0, -60.0, 120.0),
        (-100.0, -90.0, 10.0),
        (75.0, 20.0, 180.0),
        (-150.0, 45.0, -80.0),
    ];
    if k < FIXED.len() {
        let (a, b, c) = FIXED[k];
        EulerAngles::from_degrees(a, b, c)
    } else {
        let t = k as f64;
        EulerAngles::from_degrees(
            (t * 137.5) % 360.0 - 180.0,
            (t * 57.3) % 180.0 - 90.0,
            (t * 222.5) % 360.0 - 180.0,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn node_count_matches_the_nodes_built() {
        let g = Grid {
            workspace_m: [0.05, 0.5, -0.3, 0.3, -0.3, 0.3],
            step_m: 0.05,
        };
        assert_eq!(g.node_count(), 10.0 * 13.0 * 13.0);
        assert_eq!(g.points().len(), 10 * 13 * 13);
        // The origin is left out.
        let g = Grid {
            workspace_m: [0.0, 0.1, 0.0, 0.0, 0.0, 0.0],
            step_m: 0.05,
        };
        assert_eq!(g.node_count(), 3.0);
        assert_eq!(g.points().len(), 2);
    }
}
