//! `emtrack bench`: in-process throughput figures (SPEC §7), median over repeated
//! batches on one thread.

use std::hint::black_box;
use std::time::Instant;

use emtrack_core::{GainMatrix, Hemisphere, Refine, closed_form, nalgebra::Matrix3};
use rand::{SeedableRng, rngs::StdRng};
use serde::Serialize;

use crate::sim::{Noise, demo_trajectory, simulate};

/// Measure the hot paths in process: the closed-form pose (with the orthonormalized
/// attitude) per matrix, median over batches of many different noisy matrices, one
/// thread. `cargo bench` runs the criterion benchmarks of the same paths.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Print {"closed_form_ns": …, "refined_ns": …} only.
    #[arg(long)]
    pub json: bool,
    /// Batches to take the median over.
    #[arg(long, default_value_t = 41)]
    pub batches: usize,
}

#[derive(Debug, Serialize)]
struct Figures {
    closed_form_ns: f64,
    refined_ns: f64,
}

/// Median nanoseconds per call of `f` over `batches` batches of `inputs.len() × reps` calls.
fn median_ns(inputs: &[Matrix3<f64>], batches: usize, mut f: impl FnMut(&Matrix3<f64>)) -> f64 {
    // Warm-up, and pick a repetition count that makes a batch last ~10 ms.
    let start = Instant::now();
    for s in inputs {
        f(black_box(s));
    }
    let once = start.elapsed().as_secs_f64().max(1e-6);
    let reps = ((0.01 / once).ceil() as usize).max(1);
    let mut samples: Vec<f64> = (0..batches.max(1))
        .map(|_| {
            let start = Instant::now();
            for _ in 0..reps {
                for s in inputs {
                    f(black_box(s));
                }
            }
            start.elapsed().as_secs_f64() * 1e9 / (reps * inputs.len()) as f64
        })
        .collect();
    samples.sort_by(f64::total_cmp);
    samples[samples.len() / 2]
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let gains = GainMatrix::paper_simulation();
    let mut rng = StdRng::seed_from_u64(7);
    let inputs: Vec<Matrix3<f64>> = demo_trajectory(1024)
        .iter()
        .map(|p| simulate(&gains, p, Noise::Relative(1e-3), &mut rng))
        .collect();
    let closed_form_ns = median_ns(&inputs, args.batches, |s| {
        black_box(closed_form(s, &gains, &Hemisphere::PLUS_X).ok());
    });
    let refine = Refine::default();
    let refined_ns = median_ns(&inputs, args.batches, |s| {
        black_box(refine.solve(s, &gains, &Hemisphere::PLUS_X).ok());
    });
    let figures = Figures {
        closed_form_ns,
        refined_ns,
    };
    if args.json {
        println!("{}", serde_json::to_string(&figures)?);
    } else {
        println!(
            "emtrack bench (one thread, median of {} batches, 1024 noisy matrices each)",
            args.batches
        );
        println!(
            "  closed-form pose, orthonormalized attitude: {closed_form_ns:.1} ns  (target ≤ 150 ns)"
        );
        println!(
            "  refined (maximum-likelihood) pose:          {refined_ns:.1} ns  (target ≤ 1500 ns)"
        );
    }
    Ok(())
}
