//! Criterion benchmark of demodulation (SPEC §7: ≥ 300 M channel-samples per second,
//! one thread): 64 frames of the default framing (100 kHz, 10 kHz carrier, 200-sample
//! slots), three channels, float32 samples with noise and hum; per frame the six
//! dot products of each slot, the common phase, the sign and the clip check.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use emtrack_core::{EulerAngles, GainMatrix, Pose, SphericalPosition, signal_matrix};
use emtrack_dsp::{Demodulator, Detector, Framing, Gaussian, Impairments, Synthesizer};
use std::hint::black_box;

fn capture(framing: Framing, frames: usize) -> Vec<f32> {
    let gains = GainMatrix::paper_simulation();
    let imp = Impairments {
        phase_rad: 0.7,
        noise_rms: 20.0,
        hum_amplitude: 2500.0,
        ..Impairments::default()
    };
    let mut synth = Synthesizer::new(framing, imp).unwrap();
    let mut rng = Gaussian::new(3);
    let mut frame = vec![0.0f64; framing.frame_samples() * 3];
    let mut out = Vec::with_capacity(frames * frame.len());
    for k in 0..frames {
        let a = k as f64 / frames as f64 * 360.0;
        let pose = Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.3, 20.0 * a.to_radians().sin(), 80.0),
            EulerAngles::from_degrees(a - 180.0, 20.0, 10.0),
        );
        synth.frame(
            k as u64,
            &signal_matrix(&gains, &pose),
            3,
            &mut rng,
            &mut frame,
        );
        out.extend(frame.iter().map(|&v| v as f32));
    }
    out
}

fn bench(c: &mut Criterion) {
    let framing = Framing::default();
    let frames = 64;
    let data = capture(framing, frames);
    let gains = GainMatrix::paper_simulation();
    let mut group = c.benchmark_group("demodulation");
    group.throughput(Throughput::Elements(data.len() as u64));
    for (name, detector) in [
        ("least_squares", Detector::default()),
        ("plain_lock_in", Detector::PlainLockIn),
    ] {
        let demod = Demodulator::new(framing, detector)
            .unwrap()
            .with_gains(&gains)
            .with_clip_level(250_000.0);
        group.bench_function(name, |b| {
            b.iter(|| {
                for f in data.chunks_exact(demod.frame_len(3)) {
                    black_box(demod.demodulate(black_box(f), 3).ok());
                }
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
