//! `emtrack bench`: in-process throughput figures (docs/reference.md §6), median over repeated
//! batches on one thread.

use std::hint::black_box;
use std::io::Write;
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
    /// Print {"closed_form_ns": …, "refined_ns": …, "characterized_ns": …,
    /// "demod_msamples_per_s": …} only.
    #[arg(long)]
    pub json: bool,
    /// Batches to take the median over, 1 to 10000.
    #[arg(long, default_value_t = 41, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=10_000))]
    pub batches: usize,
}

#[derive(Debug, Serialize)]
struct Figures {
    closed_form_ns: f64,
    refined_ns: f64,
    characterized_ns: f64,
    demod_msamples_per_s: f64,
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

/// Median demodulation throughput, million channel-samples per second: 64 frames of a
/// noisy, hummed float32 capture (default framing, 3 channels), each frame through the
/// least-squares lock-in, the common phase, the sign and the clip check.
fn demod_msamples_per_s(batches: usize) -> f64 {
    use emtrack_dsp::{Demodulator, Detector, Framing, Gaussian, Impairments, Synthesizer};
    let gains = GainMatrix::paper_simulation();
    let framing = Framing::default();
    let imp = Impairments {
        phase_rad: 0.7,
        noise_rms: 50.0,
        hum_amplitude: 2500.0,
        ..Impairments::default()
    };
    let Ok(mut synth) = Synthesizer::new(framing, imp) else {
        return f64::NAN;
    };
    let Ok(demod) = Demodulator::new(framing, Detector::default()) else {
        return f64::NAN;
    };
    let demod = demod.with_gains(&gains).with_clip_level(250_000.0);
    let mut rng = Gaussian::new(5);
    let mut frame = vec![0.0f64; demod.frame_len(3)];
    let mut data: Vec<f32> = Vec::new();
    for (k, pose) in demo_trajectory(64).iter().enumerate() {
        synth.frame(
            k as u64,
            &emtrack_core::signal_matrix(&gains, pose),
            3,
            &mut rng,
            &mut frame,
        );
        data.extend(frame.iter().map(|&v| v as f32));
    }
    let frames: Vec<&[f32]> = data.chunks_exact(demod.frame_len(3)).collect();
    // median_ns is per frame here; a frame is frame_len(3) channel-samples.
    let per_frame_ns = median_frames_ns(&frames, batches, |f| {
        black_box(demod.demodulate(black_box(f), 3).ok());
    });
    demod.frame_len(3) as f64 / per_frame_ns * 1e3
}

/// Median nanoseconds per call of `f` over batches of all `inputs`.
fn median_frames_ns(inputs: &[&[f32]], batches: usize, mut f: impl FnMut(&[f32])) -> f64 {
    let start = Instant::now();
    for s in inputs {
        f(s);
    }
    let once = start.elapsed().as_secs_f64().max(1e-6);
    let reps = ((0.01 / once).ceil() as usize).max(1);
    let mut samples: Vec<f64> = (0..batches.max(1))
        .map(|_| {
            let start = Instant::now();
            for _ in 0..reps {
                for s in inputs {
                    f(s);
                }
            }
            start.elapsed().as_secs_f64() * 1e9 / (reps * inputs.len()) as f64
        })
        .collect();
    samples.sort_by(f64::total_cmp);
    samples[samples.len() / 2]
}

/// The coil file of `docs/reference.md` §4.4's complete example (1 cm circular coils,
/// 0.5° axis errors, 0.1 mm offsets, ±5 % gains).
const EXAMPLE_COILS: &str = include_str!("../../../../docs/coils-example.toml");

/// Median nanoseconds per characterized-coil solve (`Refine::solve_model` under
/// `docs/coils-example.toml`, as `solve --model characterized`): 256 poses from 5 cm to
/// 0.5 m (log-uniform distance), assorted directions and attitudes, 0.1 % noise.
fn characterized_ns(batches: usize) -> anyhow::Result<f64> {
    use emtrack_core::{EulerAngles, Pose, SphericalPosition};
    let model = emtrack_io::coils_from_toml_str(EXAMPLE_COILS, "docs/coils-example.toml")?;
    let mut rng = StdRng::seed_from_u64(13);
    let noise = Noise::Relative(1e-3);
    let inputs: Vec<Matrix3<f64>> = (0..256)
        .filter_map(|k| {
            let k = k as f64;
            let truth = Pose::from_spherical_euler(
                SphericalPosition::from_degrees(
                    0.05 * 10f64.powf(k / 255.0),
                    -80.0 + 0.61 * k,
                    10.0 + 0.63 * k,
                ),
                EulerAngles::from_degrees(1.37 * k - 180.0, 0.7 * k - 89.0, 179.0 - 1.3 * k),
            );
            Some(noise.apply(&model.signals(&truth)?, &mut rng))
        })
        .collect();
    let refine = Refine::default();
    Ok(median_ns(&inputs, batches, |s| {
        black_box(
            refine
                .solve_model(s, &model, model.gains(), &Hemisphere::PLUS_X)
                .ok(),
        );
    }))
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
    let characterized_ns = characterized_ns(args.batches)?;
    let demod_msamples_per_s = demod_msamples_per_s(args.batches);
    let figures = Figures {
        closed_form_ns,
        refined_ns,
        characterized_ns,
        demod_msamples_per_s,
    };
    let mut out = std::io::stdout().lock();
    if args.json {
        writeln!(out, "{}", serde_json::to_string(&figures)?)?;
    } else {
        writeln!(
            out,
            "emtrack bench (one thread, median of {} batches, 1024 noisy matrices each)",
            args.batches
        )?;
        writeln!(
            out,
            "  closed-form pose, orthonormalized attitude: {closed_form_ns:.1} ns  (target ≤ 150 ns)"
        )?;
        writeln!(
            out,
            "  refined (maximum-likelihood) pose:          {refined_ns:.1} ns  (target ≤ 1500 ns)"
        )?;
        writeln!(
            out,
            "  characterized coils (docs/coils-example.toml, 5 cm–0.5 m): {:.1} µs  (target ≤ 60 µs)",
            characterized_ns / 1e3
        )?;
        writeln!(
            out,
            "  demodulation (least squares, 3 channels, default framing): {demod_msamples_per_s:.0} M channel-samples/s  (target ≥ 300)"
        )?;
        writeln!(
            out,
            "    = {:.0} three-axis sensors sampled at 100 kHz on one core",
            demod_msamples_per_s * 1e6 / 3e5
        )?;
    }
    Ok(())
}
