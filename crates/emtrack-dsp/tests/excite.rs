//! The drive of `emtrack excite` against its documented waveform (docs/reference.md §4.9).

use std::f64::consts::{PI, TAU};

use emtrack_dsp::{Excitation, Framing, Preset};

fn drive(idle: bool, ramp: usize, amplitude: f64) -> (Excitation, Vec<f64>, usize) {
    let framing = Framing {
        frame_offset_samples: 13,
        ..Framing::default()
    };
    let e = Excitation::new(framing, idle, ramp, amplitude, 4, Some(3)).unwrap();
    let n = 13 + 5 * e.frame_samples() as usize;
    let mut out = vec![0.0; n * 4];
    e.fill(0, &mut out);
    (e, out, n)
}

#[test]
fn excite_state_order_phase_and_level() {
    let (e, out, n) = drive(false, 0, 0.5);
    let f = *e.framing();
    let omega = TAU * f.carrier_hz / f.sample_rate_hz;
    for k in 0..n {
        let x = &out[k * 4..k * 4 + 4];
        if k < 13 {
            assert!(x.iter().all(|v| *v == 0.0), "sample {k} before the offset");
            continue;
        }
        let slot = ((k - 13) / 200) % 3;
        let c = 0.5 * (omega * k as f64).cos();
        for (t, xt) in x.iter().take(3).enumerate() {
            let want = if t == slot { c } else { 0.0 };
            assert!((xt - want).abs() < 1e-12, "sample {k} coil {t}");
        }
        // The marker: the carrier during slot x.
        let want = if slot == 0 { c } else { 0.0 };
        assert!((x[3] - want).abs() < 1e-12);
    }
    // The peak is the amplitude, reached where cos(ωn) = ±1.
    let peak = out.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    assert!((peak - 0.5).abs() < 1e-12);
}

#[test]
fn excite_frequency_by_zero_crossings() {
    let framing = Preset::Fs48k.framing();
    let e = Excitation::new(framing, false, 0, 1.0, 3, None).unwrap();
    let n = 192 * 3 * 50;
    let mut out = vec![0.0; n * 3];
    e.fill(0, &mut out);
    // Coil x alone over its slots: the carrier's phase at every sample is 2πFn/fs, so
    // the sum of x·cos and x·sin over one slot gives amplitude 1 and phase 0 (n from
    // the start of the output) in every frame.
    let omega = TAU * 6000.0 / 48000.0;
    for frame in 0..50 {
        let (mut i, mut q) = (0.0, 0.0);
        for m in 0..192 {
            let k = frame * 576 + m;
            i += out[k * 3] * (omega * k as f64).cos();
            q += out[k * 3] * (omega * k as f64).sin();
        }
        let (a, ph) = (2.0 * (i * i + q * q).sqrt() / 192.0, q.atan2(i));
        assert!((a - 1.0).abs() < 1e-9 && ph.abs() < 1e-9, "{a} {ph}");
    }
    // Zero crossings of coil x over its first slot: 2 per cycle, 24 cycles.
    let crossings = (1..192)
        .filter(|&k| (out[(k - 1) * 3] > 0.0) != (out[k * 3] > 0.0))
        .count();
    assert!((47..=48).contains(&crossings), "{crossings}");
}

#[test]
fn excite_idle_slot_is_silent() {
    let (e, out, n) = drive(true, 0, 1.0);
    assert_eq!(e.frame_samples(), 800);
    for k in 13..n {
        let slot = ((k - 13) / 200) % 4;
        if slot == 3 {
            assert!(out[k * 4..k * 4 + 4].iter().all(|v| *v == 0.0), "{k}");
        } else {
            // Only the slot's coil (and the marker in slot x).
            for t in 0..3 {
                assert!(t == slot || out[k * 4 + t] == 0.0, "{k}");
            }
        }
    }
}

#[test]
fn excite_ramps_are_raised_cosines_inside_the_settle_samples() {
    let r = 20;
    let (e, out, n) = drive(true, r, 1.0);
    let f = *e.framing();
    let omega = TAU * f.carrier_hz / f.sample_rate_hz;
    for k in 13..n {
        let j = k - 13;
        let slot = (j / 200) % 4;
        let m = j % 200;
        let c = (omega * k as f64).cos();
        for t in 0..3 {
            let env = if slot == t {
                if m < r {
                    0.5 * (1.0 - (PI * m as f64 / r as f64).cos())
                } else {
                    1.0
                }
            } else if m < r && j >= 200 && (slot + 3) % 4 == t {
                0.5 * (1.0 + (PI * m as f64 / r as f64).cos())
            } else {
                0.0
            };
            assert!(
                (out[k * 4 + t] - env * c).abs() < 1e-12,
                "sample {k} coil {t}"
            );
            // After the ramp (the detection window), one coil alone at full level.
            if m >= r && m >= f.settle_samples {
                assert_eq!(env, if slot == t { 1.0 } else { 0.0 });
            }
        }
    }
    // The rising and falling ramps sum to 1: the cross-fade keeps the total drive.
    for m in 0..r {
        let up = e.envelope(13 + 200 + m as u64, 1);
        let down = e.envelope(13 + 200 + m as u64, 0);
        assert!((up + down - 1.0).abs() < 1e-12);
    }
    // The very first slot has no falling coil; the idle slot holds z's fall only.
    assert_eq!(e.envelope(13, 2), 0.0);
    assert!(e.envelope(13 + 600 + 5, 2) > 0.0);
    assert_eq!(e.envelope(13 + 600 + r as u64, 2), 0.0);
}
