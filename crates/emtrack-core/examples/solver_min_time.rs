//! The solvers' cost per pose as the *minimum* over many short runs, one thread: the
//! batched closed form (`closed_form_batch` over 1024 matrices), the scalar closed
//! form and the refined solve, on the matrices of the criterion bench
//! (`benches/closed_form.rs`: 1024 poses over the workspace, 0.1 % perturbation).
//!
//! On a shared machine a median is inflated by every other process; the fastest of
//! 300 runs of ~0.1 ms is the one least disturbed, so two builds run one after the
//! other compare fairly. `cargo run --release -p emtrack-core --example solver_min_time`.

use emtrack_core::*;
use std::hint::black_box;
use std::time::Instant;
#[path = "../benches/common/mod.rs"]
mod common;
use common::inputs;

fn main() {
    let gains = GainMatrix::paper_simulation();
    let inputs = inputs();
    let mut best_b = f64::INFINITY;
    let mut best_s = f64::INFINITY;
    let mut best_r = f64::INFINITY;
    for _ in 0..300 {
        let t = Instant::now();
        for r in closed_form_batch(black_box(&inputs), &gains, &Hemisphere::PLUS_X) {
            black_box(r.ok());
        }
        best_b = best_b.min(t.elapsed().as_secs_f64() * 1e9 / 1024.0);
        let t = Instant::now();
        for s in &inputs {
            black_box(closed_form(black_box(s), &gains, &Hemisphere::PLUS_X).ok());
        }
        best_s = best_s.min(t.elapsed().as_secs_f64() * 1e9 / 1024.0);
    }
    for _ in 0..30 {
        let t = Instant::now();
        for s in &inputs {
            black_box(
                Refine::default()
                    .solve(black_box(s), &gains, &Hemisphere::PLUS_X)
                    .ok(),
            );
        }
        best_r = best_r.min(t.elapsed().as_secs_f64() * 1e9 / 1024.0);
    }
    println!("min ns/pose: batch {best_b:.1} scalar {best_s:.1} refined {best_r:.1}");
}
