//! Instruction counts of sliding FDM demodulation (docs/design.md "FDM demodulation
//! speed, third pass"): `valgrind --tool=callgrind` of
//! `fdm_sliding_count none|direct|stream [repeats]`; (direct − none) and (stream − none)
//! over `repeats × new samples` are the instructions per new channel-sample of the
//! bench `fdm_sliding_hop150` and `fdm_sliding_hop150_stream` (64 windows of 600
//! samples, three f32 channels, hop 150).

use emtrack_dsp::{Detector, Excitation, FdmDemodulator, FdmFraming, FdmSliding, Gaussian, Plant};
use nalgebra::Matrix3;
use std::hint::black_box;

fn main() {
    let mut args = std::env::args().skip(1);
    let mode = args.next().unwrap_or_else(|| "stream".into());
    let repeats: usize = args.next().and_then(|r| r.parse().ok()).unwrap_or(10);
    let fdm = FdmFraming::default();
    let drive = Excitation::fdm(fdm, 0, 0.577, 3).expect("default FDM drive");
    let plant = Plant {
        noise_rms: 20.0,
        hum_amplitude: 2500.0,
        ..Plant::ideal(drive, 250_000.0)
    };
    let s = Matrix3::new(2e3, 3e2, -1e2, 1e2, 1.5e3, 2e2, -2e2, 1e2, 1e3);
    let mut raw = vec![0.0f64; 600 * 3 * 64];
    plant.fill(0, &s, &mut Gaussian::new(7), &mut raw);
    let data: Vec<f32> = raw.iter().map(|&v| v as f32).collect();
    let demod = FdmDemodulator::new(fdm, Detector::default())
        .expect("default detector")
        .with_clip_level(250_000.0);
    let mut sliding = FdmSliding::new(&demod, 150, 3, [0, 1, 2], None).expect("hop 150");
    let hops = (data.len() / 3 - 600) / 150 + 1;
    for _ in 0..repeats {
        match mode.as_str() {
            "direct" => {
                for j in 0..hops {
                    let w = &data[j * 450..j * 450 + 1800];
                    black_box(demod.demodulate(black_box(w), 3, 150 * j as u64).ok());
                }
            }
            "stream" => {
                for (j, block) in data.chunks_exact(450).enumerate() {
                    black_box(
                        sliding
                            .push_hop_demodulated(black_box(block), 150 * j as u64)
                            .ok(),
                    );
                }
            }
            _ => {}
        }
    }
    println!("{mode}: {repeats} × {} new channel-samples", hops * 450);
}
