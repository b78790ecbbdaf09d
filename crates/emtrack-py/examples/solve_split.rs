//! Where the time of `emtrack.solve` goes, below Python: the core's batched solve
//! alone (`Tracker::solve_batch`, results dropped) against the batch layer the Python
//! module calls (`batch::solve_rows`: row-major input, the output columns), one thread.
//!
//!     cargo run --release -p emtrack-py --example solve_split [-- N]
//!
//! Prints ns per pose, median of 5 runs, for both methods.

use std::hint::black_box;
use std::time::Instant;

use emtrack_core::nalgebra::Matrix3;
use emtrack_core::{GainMatrix, Hemisphere, HemisphereMode, Method, Tracker};
use emtrack_py::batch::{Threads, matrix_row_major, solve_rows};
use emtrack_stream::{SensorSpec, TrackingStage};

#[path = "common/mod.rs"]
mod common;
use common::inputs;

fn median_ns(n: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..5)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64() * 1e9 / n as f64
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[2]
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(1_000_000);
    let rows = inputs(n);
    let matrices: Vec<Matrix3<f64>> = rows.chunks_exact(9).map(matrix_row_major).collect();
    let fixed = HemisphereMode::Fixed(Hemisphere::PLUS_X);
    for method in [Method::ClosedForm, Method::Refined] {
        let tracker = Tracker::new(GainMatrix::paper_simulation(), fixed).with_method(method);
        let core = median_ns(n, || {
            let mut t = tracker.clone();
            let mut acc = 0.0;
            t.solve_batch(&matrices, |_, r| {
                if let Ok(s) = r {
                    acc += s.pose.position_m.x;
                }
            });
            black_box(acc);
        });
        let stage = TrackingStage::single(SensorSpec::new(tracker.clone()));
        let layer = median_ns(n, || {
            let mut st = stage.clone();
            black_box(solve_rows(&mut st, &fixed, &rows, Threads::Count(1)).unwrap());
        });
        println!(
            "{method:?}: core Tracker::solve_batch {core:.1} ns/pose, batch layer solve_rows {layer:.1} ns/pose (+{:.1})",
            layer - core
        );
    }
}
