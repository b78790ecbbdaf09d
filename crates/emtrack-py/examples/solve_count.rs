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
use emtrack_core::{GainMatrix, Hemisphere, HemisphereMode, Method, Tracker};
use emtrack_py::batch::{Threads, matrix_row_major, solve_rows};
use emtrack_stream::{SensorSpec, TrackingStage};

#[path = "common/mod.rs"]
mod common;
use common::inputs;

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
