//! Where the sliding FDM form pays (docs/design.md "FDM sliding windows: where they
//! pay"): per hop dividing a 600-sample window, the time per window of the direct sums
//! and of `FdmSliding` (three f32 channels, 40 windows of samples), seven alternating
//! runs of each, medians; `FdmSliding::pays_off`'s choice beside them.
//! `cargo run --release -p emtrack-dsp --features std --example fdm_sliding_crossover`
use emtrack_dsp::{Detector, Excitation, FdmDemodulator, FdmFraming, FdmSliding, Gaussian, Plant};
use nalgebra::Matrix3;
use std::hint::black_box;
use std::time::Instant;

fn main() {
    let fdm = FdmFraming::default();
    let drive = Excitation::fdm(fdm, 0, 0.577, 3).unwrap();
    let plant = Plant {
        noise_rms: 20.0,
        hum_amplitude: 2500.0,
        ..Plant::ideal(drive, 250_000.0)
    };
    let s = Matrix3::new(2e3, 3e2, -1e2, 1e2, 1.5e3, 2e2, -2e2, 1e2, 1e3);
    let n = 600 * 40;
    let mut raw = vec![0.0f64; n * 3];
    plant.fill(0, &s, &mut Gaussian::new(7), &mut raw);
    let data: Vec<f32> = raw.iter().map(|&v| v as f32).collect();
    let demod = FdmDemodulator::new(fdm, Detector::default())
        .unwrap()
        .with_clip_level(250_000.0);
    for hop in [2usize, 5, 10, 12, 15, 20, 30, 60, 150, 200, 300] {
        let windows = (n - 600) / hop + 1;
        let mut d = Vec::new();
        let mut sl = Vec::new();
        for _ in 0..7 {
            let t = Instant::now();
            for j in 0..windows {
                let w = &data[3 * j * hop..3 * (j * hop + 600)];
                black_box(demod.demodulate(black_box(w), 3, (hop * j) as u64).ok());
            }
            d.push(t.elapsed().as_secs_f64() / windows as f64);
            let mut sliding = FdmSliding::new(&demod, hop, 3, [0, 1, 2], None).unwrap();
            let t = Instant::now();
            let mut got = 0;
            for (j, block) in data.chunks_exact(3 * hop).enumerate() {
                if sliding
                    .push_hop_demodulated(black_box(block), (hop * j) as u64)
                    .unwrap()
                    .is_some()
                {
                    got += 1;
                }
            }
            sl.push(t.elapsed().as_secs_f64() / got as f64);
        }
        d.sort_by(f64::total_cmp);
        sl.sort_by(f64::total_cmp);
        println!(
            "hop {hop:4}: direct {:7.2} us/window, sliding {:7.2} us/window, sliding/direct {:.2}, pays_off {}",
            d[3] * 1e6,
            sl[3] * 1e6,
            sl[3] / d[3],
            FdmSliding::pays_off(600, hop)
        );
    }
}
