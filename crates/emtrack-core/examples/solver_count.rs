//! One solver over the criterion bench's 1024 matrices (`benches/closed_form.rs`: poses
//! over the workspace, 0.1 % perturbation), `reps` times, for instruction counts:
//! `valgrind --tool=callgrind target/release/examples/solver_count batch 10` (also
//! `scalar`, `refined`, and `refine_std`: the refinement alone from precomputed
//! closed-form starts, `Refine::refine_std_from` as in `emtrack solve`). Deterministic whatever the machine's load, so two builds
//! compare fairly on a shared machine; divide the counts by `1024 × reps`.

use emtrack_core::*;
use std::hint::black_box;

#[path = "../benches/common/mod.rs"]
mod common;
use common::inputs;

fn main() {
    let mut args = std::env::args().skip(1);
    let mode = args.next().unwrap_or_else(|| "batch".into());
    let reps: usize = args.next().and_then(|r| r.parse().ok()).unwrap_or(10);
    let gains = GainMatrix::paper_simulation();
    let inputs = inputs();
    // The closed-form starts of `refine_std` (the path of `emtrack solve`), computed
    // once so that the difference of two counts is the refinement's alone.
    let starts: Vec<_> = if mode == "refine_std" {
        let cf = Refine::default().start;
        inputs
            .iter()
            .map(|s| cf.solve(s, &gains, &Hemisphere::PLUS_X))
            .collect()
    } else {
        Vec::new()
    };
    let mut ok = 0usize;
    for _ in 0..reps {
        match mode.as_str() {
            "batch" => {
                for r in closed_form_batch(black_box(&inputs), &gains, &Hemisphere::PLUS_X) {
                    ok += usize::from(black_box(r).is_ok());
                }
            }
            "scalar" => {
                for s in &inputs {
                    ok += usize::from(
                        black_box(closed_form(black_box(s), &gains, &Hemisphere::PLUS_X)).is_ok(),
                    );
                }
            }
            "refined" => {
                for s in &inputs {
                    ok += usize::from(
                        black_box(Refine::default().solve(
                            black_box(s),
                            &gains,
                            &Hemisphere::PLUS_X,
                        ))
                        .is_ok(),
                    );
                }
            }
            "refine_std" => {
                for (s, start) in inputs.iter().zip(&starts) {
                    if let Ok(start) = start {
                        let (pose, _, _) = black_box(Refine::default().refine_std_from(
                            black_box(s),
                            &gains,
                            &Hemisphere::PLUS_X,
                            *start,
                        ));
                        ok += usize::from(pose.position_m.x.is_finite());
                    }
                }
            }
            other => {
                eprintln!("unknown mode {other:?}: batch, scalar, refined or refine_std");
                std::process::exit(2);
            }
        }
    }
    println!("{mode}: {ok} poses of {}", reps * inputs.len());
}
