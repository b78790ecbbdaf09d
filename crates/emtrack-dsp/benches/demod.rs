//! Criterion benchmark of demodulation (docs/reference.md §6: ≥ 300 M channel-samples per second,
//! one thread): 64 frames of the default framing (100 kHz, 10 kHz carrier, 200-sample
//! slots), three channels, float32 samples with noise and hum; per frame the six
//! dot products of each slot, the common phase, the sign and the clip check.
//!
//! `locked_reference_phase`: what `track --idle-slot --sync auto --reference-channel 3`
//! does per frame on a four-channel plant capture (frames of x, y, z and idle): the
//! energy profile and the edge of the idle slot (frame lock), the idle-slot check, the
//! I/Q of three receivers and the reference, the reference normalization, the phase
//! correction, the common phase and the sign. Throughput counts every value of the
//! capture (4 slots × 200 samples × 4 channels per frame).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use emtrack_core::{EulerAngles, GainMatrix, Pose, SphericalPosition, signal_matrix};
use emtrack_dsp::{
    Demodulator, Detector, Excitation, FdmDemodulator, FdmFraming, FdmSliding, Framing, Gaussian,
    PhaseCorrection, Plant, SlotCorrection, SlotPoses, corrected, energy_profile, idle_ratio,
    locate_edge,
};
use std::hint::black_box;

mod common;
use common::capture;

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
    // Frame lock, reference and phase correction.
    let drive = Excitation::new(framing, true, 20, 1.0, 3, None).unwrap();
    let plant = Plant {
        receiver_phase_rad: [0.0, 0.17, 0.35],
        slot_phase_rad: [0.0, 0.09, -0.09],
        current_drift: 0.05,
        noise_rms: 20.0,
        reference: Some((3, 100_000.0)),
        channels: 4,
        bits: Some(24),
        ..Plant::ideal(drive, 250_000.0)
    };
    let frame_len = drive.frame_samples() as usize;
    let mut raw = vec![0.0f64; frame_len * 4];
    let mut data4 = Vec::with_capacity(frames * raw.len());
    let mut rng = Gaussian::new(5);
    let s = signal_matrix(
        &gains,
        &Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.3, 30.0, 45.0),
            EulerAngles::from_degrees(10.0, 30.0, 45.0),
        ),
    );
    for k in 0..frames {
        plant.fill((k * frame_len) as u64, &s, &mut rng, &mut raw);
        data4.extend(raw.iter().map(|&v| v as f32));
    }
    let demod = Demodulator::new(framing, Detector::default())
        .unwrap()
        .with_gains(&gains)
        .with_clip_level(250_000.0);
    let correction = PhaseCorrection {
        receiver_rad: [0.0, 0.17, 0.35],
        transmitter_rad: [0.0; 3],
    };
    let recip = *demod.gains_reciprocal();
    let mut profile_raw = vec![0.0; frame_len];
    let mut profile = vec![0.0; frame_len];
    group.throughput(Throughput::Elements(data4.len() as u64));
    group.bench_function("locked_reference_phase", |b| {
        b.iter(|| {
            for f in data4.chunks_exact(frame_len * 4) {
                energy_profile(f, 4, &[3], 5, &mut profile_raw, &mut profile);
                black_box(locate_edge(&profile, 200, false).ok());
                black_box(idle_ratio(&profile, 200, 40));
                let iq = demod
                    .iq_mapped(black_box(f), 4, [0, 1, 2], Some(3))
                    .unwrap();
                black_box(corrected(&iq, &correction, 100_000.0, &recip).ok());
            }
        })
    });
    // Frequency division: 600-sample windows of three carriers, back to back and
    // sliding by 150 samples (4× overlap); throughput counts the capture's values
    // consumed (for the sliding case each value is read four times).
    let fdm = FdmFraming::default();
    let fdrive = Excitation::fdm(fdm, 0, 0.577, 3).unwrap();
    let fplant = Plant {
        noise_rms: 20.0,
        hum_amplitude: 2500.0,
        ..Plant::ideal(fdrive, 250_000.0)
    };
    let mut fraw = vec![0.0f64; 600 * 3 * frames];
    fplant.fill(0, &s, &mut Gaussian::new(7), &mut fraw);
    let fdata: Vec<f32> = fraw.iter().map(|&v| v as f32).collect();
    let fdemod = FdmDemodulator::new(fdm, Detector::default())
        .unwrap()
        .with_gains(&gains)
        .with_clip_level(250_000.0);
    group.throughput(Throughput::Elements(fdata.len() as u64));
    group.bench_function("fdm_windows", |b| {
        b.iter(|| {
            for (k, w) in fdata.chunks_exact(1800).enumerate() {
                black_box(fdemod.demodulate(black_box(w), 3, 600 * k as u64).ok());
            }
        })
    });
    let hops = (fdata.len() / 3 - 600) / 150 + 1;
    group.throughput(Throughput::Elements((hops * 150 * 3) as u64));
    group.bench_function("fdm_sliding_hop150", |b| {
        b.iter(|| {
            for j in 0..hops {
                let w = &fdata[j * 450..j * 450 + 1800];
                black_box(fdemod.demodulate(black_box(w), 3, 150 * j as u64).ok());
            }
        })
    });
    // The same windows from the streaming form: each new 150-sample block's moments
    // once, the window from the ring of the last four (throughput: new samples).
    let mut sliding = FdmSliding::new(&fdemod, 150, 3, [0, 1, 2], None).unwrap();
    group.bench_function("fdm_sliding_hop150_stream", |b| {
        b.iter(|| {
            // Sample 0 does not follow the last block: each iteration is a new run.
            for (j, block) in fdata.chunks_exact(450).enumerate() {
                black_box(
                    sliding
                        .push_hop_demodulated(black_box(block), 150 * j as u64)
                        .ok(),
                );
            }
        })
    });
    // Time division, a pose per slot (with the motion correction).
    group.throughput(Throughput::Elements(data.len() as u64));
    let sdemod = Demodulator::new(framing, Detector::default())
        .unwrap()
        .with_gains(&gains)
        .with_clip_level(250_000.0);
    group.bench_function("tdm_per_slot", |b| {
        b.iter(|| {
            let mut sp = SlotPoses::new(sdemod.clone(), false, SlotCorrection::Linear);
            for (k, slot) in data.chunks_exact(600).enumerate() {
                black_box(sp.push(k as u64, black_box(slot), 3).ok());
            }
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
