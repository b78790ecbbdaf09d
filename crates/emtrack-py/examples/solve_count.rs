//! One closed-form `solve_rows` of N matrices on one thread, for instruction counts
//! (`valgrind --tool=callgrind`): the figure per record is deterministic whatever the
//! load, unlike a time.
//!
//!     cargo build --release -p emtrack-py --example solve_count
//!     valgrind --tool=callgrind target/release/examples/solve_count 100000 closed-form
//!
//! The input is built before the solve; callgrind's per-function counts
//! (`callgrind_annotate`) separate the two. `core` instead of `closed-form` runs the
//! core's `Tracker::solve_batch` alone (results dropped), `refined` the refined method.

use std::hint::black_box;

use emtrack_core::nalgebra::Matrix3;
use emtrack_core::{
    EulerAngles, GainMatrix, Hemisphere, HemisphereMode, Method, Pose, SphericalPosition, Tracker,
};
use emtrack_py::batch::{Threads, matrix_row_major, solve_rows};
use emtrack_stream::{SensorSpec, TrackingStage};

fn inputs(n: usize) -> Vec<f64> {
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

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|a| a.parse().ok()).unwrap_or(100_000);
    let mode = args.next().unwrap_or_else(|| "closed-form".into());
    let rows = inputs(n);
    let fixed = HemisphereMode::Fixed(Hemisphere::PLUS_X);
    let method = if mode == "refined" {
        Method::Refined
    } else {
        Method::ClosedForm
    };
    let tracker = Tracker::new(GainMatrix::paper_simulation(), fixed).with_method(method);
    if mode == "core" {
        let matrices: Vec<Matrix3<f64>> = rows.chunks_exact(9).map(matrix_row_major).collect();
        let mut t = tracker;
        let mut acc = 0.0;
        t.solve_batch(&matrices, |_, r| {
            if let Ok(s) = r {
                acc += s.pose.position_m.x;
            }
        });
        black_box(acc);
    } else {
        let mut stage = TrackingStage::single(SensorSpec::new(tracker));
        let columns = solve_rows(&mut stage, &fixed, &rows, Threads::Count(1)).unwrap();
        black_box(&columns);
        eprintln!("{} records, {} errors", columns.len(), columns.errors.len());
    }
}
