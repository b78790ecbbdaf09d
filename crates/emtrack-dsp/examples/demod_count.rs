//! Instruction counts and minimum times of the 3-channel TDM demodulation
//! (docs/design.md "Lock-in sums on Zen 3"): the frames of the criterion bench
//! `demodulation/least_squares` (64 frames, default framing, f32, noise and hum),
//! each through `Demodulator::demodulate` (the `dispatch::slot3_f32` sums, the common
//! phase, the sign, the clip check).
//!
//! `demod_count none|demod [repeats]` under `valgrind --tool=callgrind`:
//! (demod − none) / (repeats × 64) is the instructions per frame.
//! `demod_count time [rounds]`: the minimum and median over `rounds` of the time of
//! 200 passes over the 64 frames, in M channel-samples/s (a frame is 1800).

use emtrack_core::GainMatrix;
use emtrack_dsp::{Demodulator, Detector, Framing};
use std::hint::black_box;
use std::time::Instant;

#[path = "../benches/common/mod.rs"]
mod common;
use common::capture;

fn main() {
    let mut args = std::env::args().skip(1);
    let mode = args.next().unwrap_or_else(|| "demod".into());
    let repeats: usize = args.next().and_then(|r| r.parse().ok()).unwrap_or(10);
    let framing = Framing::default();
    let gains = GainMatrix::paper_simulation();
    // `EMTRACK_FRAMES=N`: N frames instead of the bench's 64 (a smaller working set).
    let frames: usize = std::env::var("EMTRACK_FRAMES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64);
    let data = capture(framing, frames);
    let demod = Demodulator::new(framing, Detector::default())
        .expect("default detector")
        .with_gains(&gains)
        .with_clip_level(250_000.0);
    // `EMTRACK_IQ_ONLY=1`: only the lock-in sums (`Demodulator::iq`), no phase or sign.
    let iq_only = std::env::var_os("EMTRACK_IQ_ONLY").is_some();
    let pass = || {
        for f in data.chunks_exact(demod.frame_len(3)) {
            if iq_only {
                black_box(demod.iq(black_box(f), 3).ok());
            } else {
                black_box(demod.demodulate(black_box(f), 3).ok());
            }
        }
    };
    match mode.as_str() {
        "demod" => (0..repeats).for_each(|_| pass()),
        "time" => {
            let passes = 200 * 64 / frames;
            let mut rates: Vec<f64> = (0..repeats.max(1))
                .map(|_| {
                    let start = Instant::now();
                    (0..passes).for_each(|_| pass());
                    (passes * data.len()) as f64 / start.elapsed().as_secs_f64() / 1e6
                })
                .collect();
            rates.sort_by(f64::total_cmp);
            println!(
                "max {:.0} median {:.0} M channel-samples/s",
                rates[rates.len() - 1],
                rates[rates.len() / 2]
            );
            return;
        }
        _ => {}
    }
    println!("{mode}: {repeats} × {frames} frames");
}
