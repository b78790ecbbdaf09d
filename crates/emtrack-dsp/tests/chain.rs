//! The signal chain against docs/reference.md §4.7: synthetic frames → demodulator → signal matrix
//! (→ pose through the core tracker).

use emtrack_core::{
    EulerAngles, GainMatrix, HemisphereMode, Pose, SphericalPosition, Tracker, nalgebra::Matrix3,
    signal_matrix,
};
use emtrack_dsp::{
    ConfigError, Demodulator, Detector, FrameError, Framing, Gaussian, Impairments, Synthesizer,
    common_phase, resolve_sign,
};
use proptest::prelude::*;

#[path = "chain/sensors.rs"]
mod sensors;

fn poses() -> Vec<Pose> {
    (0..24)
        .map(|k| {
            let k = k as f64;
            Pose::from_spherical_euler(
                SphericalPosition::from_degrees(0.2 + 0.01 * k, -170.0 + 15.0 * k, 10.0 + 7.0 * k),
                EulerAngles::from_degrees(-175.0 + 14.0 * k, -85.0 + 7.0 * k, 170.0 - 13.0 * k),
            )
        })
        .collect()
}

/// Synthesizes `poses` frame after frame and demodulates each frame.
fn chain(
    framing: Framing,
    imp: Impairments,
    detector: Detector,
    gains: &GainMatrix,
    poses: &[Pose],
    seed: u64,
) -> Vec<(Matrix3<f64>, Matrix3<f64>)> {
    let mut synth = Synthesizer::new(framing, imp).unwrap();
    let demod = Demodulator::new(framing, detector)
        .unwrap()
        .with_gains(gains);
    let mut rng = Gaussian::new(seed);
    let mut frame = vec![0.0f64; demod.frame_len(3)];
    poses
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let s = signal_matrix(gains, p);
            synth.frame(k as u64, &s, 3, &mut rng, &mut frame);
            (s, demod.demodulate(&frame, 3).unwrap().s)
        })
        .collect()
}

#[test]
fn issue4_noise_free_any_phase_recovers_s_to_1e9() {
    let gains = GainMatrix::paper_simulation();
    let framings = [
        Framing::default(),
        Framing {
            frame_offset_samples: 37,
            settle_samples: 13,
            ..Framing::default()
        },
        // A sound card: 48 kHz, 6 kHz carrier, 960-sample (20 ms) slots, so the
        // explicit 50/60 Hz terms are in the model.
        Framing {
            sample_rate_hz: 48_000.0,
            carrier_hz: 6_000.0,
            slot_samples: 960,
            settle_samples: 96,
            frame_offset_samples: 5,
        },
    ];
    for framing in framings {
        let window_cycles =
            framing.window_samples() as f64 * framing.carrier_hz / framing.sample_rate_hz;
        // The plain lock-in is exact only over whole carrier cycles.
        let whole = (window_cycles - window_cycles.round()).abs() < 1e-9;
        for detector in [Detector::default(), Detector::PlainLockIn] {
            if detector == Detector::PlainLockIn && !whole {
                continue;
            }
            for phase_deg in [0.0, 37.0, 90.0, 179.0, 180.0, 233.0, -91.0, 359.0] {
                let imp = Impairments {
                    phase_rad: f64::to_radians(phase_deg),
                    transient_tau_samples: 0.4,
                    ..Impairments::default()
                };
                for (s, got) in chain(framing, imp, detector, &gains, &poses(), 1) {
                    let err = (got - s).norm() / s.norm();
                    assert!(
                        err < 1e-9,
                        "{framing:?} {detector:?} φ0 {phase_deg}°: {err:e}"
                    );
                }
            }
        }
    }
}

#[test]
fn issue4_sign_is_resolved_to_a_proper_rotation_and_poses_are_exact() {
    let gains = GainMatrix::paper_simulation();
    for phase_deg in (0..360).step_by(45) {
        let imp = Impairments {
            phase_rad: (phase_deg as f64).to_radians(),
            ..Impairments::default()
        };
        let mut tracker = Tracker::new(gains, HemisphereMode::default());
        let truth = poses();
        for ((_, s), p) in chain(
            Framing::default(),
            imp,
            Detector::default(),
            &gains,
            &truth,
            2,
        )
        .into_iter()
        .zip(&truth)
        {
            let solved = tracker
                .solve(&s)
                .expect("proper rotation after sign resolution");
            let expect = if p.position_m.x >= 0.0 {
                p.position_m
            } else {
                -p.position_m
            };
            assert!((solved.pose.position_m - expect).norm() < 1e-9);
            assert!(solved.pose.attitude_error_rad(p) < 1e-9);
        }
    }
    // The rule itself: −S is flipped back, S is kept.
    let s = signal_matrix(&gains, &poses()[3]);
    assert_eq!(resolve_sign(&-s, gains.reciprocal()), (s, true));
    assert_eq!(resolve_sign(&s, gains.reciprocal()), (s, false));
}

#[test]
fn common_phase_of_rotated_pairs() {
    let a = Matrix3::new(1.0, -2.0, 3.0, 0.5, -0.1, 4.0, -1.0, 2.0, 0.25);
    for phi in [0.0f64, 0.5, 1.5, 2.9, -2.0] {
        let i = a * phi.cos();
        let q = a * -phi.sin();
        let (s, p) = common_phase(&i, &q);
        // Up to the global sign.
        let err = (s - a).norm().min((s + a).norm());
        assert!(err < 1e-12, "{phi}");
        let dp = (p - phi).rem_euclid(std::f64::consts::PI);
        assert!(
            dp < 1e-12 || (std::f64::consts::PI - dp) < 1e-12,
            "{phi} {p}"
        );
    }
}

/// Position RMS (metres) of a noisy, hummed capture through the chain.
fn position_rms(imp: Impairments, detector: Detector, quantize_fs: Option<f64>) -> f64 {
    let gains = GainMatrix::paper_simulation();
    let framing = Framing::default();
    let truth: Vec<Pose> = (0..150)
        .map(|k| {
            let a = k as f64 * 0.21;
            Pose::from_spherical_euler(
                SphericalPosition::from_degrees(0.3 + 0.05 * a.sin(), 20.0 * a.cos(), 80.0),
                EulerAngles::from_degrees(30.0 * a.sin(), 20.0, 10.0 * a.cos()),
            )
        })
        .collect();
    let mut synth = Synthesizer::new(framing, imp).unwrap();
    let demod = Demodulator::new(framing, detector)
        .unwrap()
        .with_gains(&gains);
    let mut tracker = Tracker::new(gains, HemisphereMode::default());
    let mut rng = Gaussian::new(11);
    let mut frame = vec![0.0f64; demod.frame_len(3)];
    let mut sum = 0.0;
    for (k, p) in truth.iter().enumerate() {
        synth.frame(k as u64, &signal_matrix(&gains, p), 3, &mut rng, &mut frame);
        if let Some(fs) = quantize_fs {
            for v in frame.iter_mut() {
                *v = (*v / fs * 32767.0).round().clamp(-32768.0, 32767.0) * fs / 32767.0;
            }
        }
        let s = demod.demodulate(&frame, 3).unwrap().s;
        let e = (tracker.solve(&s).unwrap().pose.position_m - p.position_m).norm();
        sum += e * e;
    }
    (sum / truth.len() as f64).sqrt()
}

#[test]
fn issue4_hum_does_not_leak_but_does_through_a_plain_lock_in() {
    let fs = 250_000.0;
    let base = Impairments {
        phase_rad: 1.1,
        noise_rms: 0.0002 * fs,
        ..Impairments::default()
    };
    for hum_hz in [50.0, 60.0] {
        let hum = Impairments {
            hum_amplitude: 0.01 * fs,
            hum_hz,
            drift_amplitude: 0.01 * fs,
            ..base
        };
        let ls_clean = position_rms(base, Detector::default(), Some(fs));
        let ls_hum = position_rms(hum, Detector::default(), Some(fs));
        let plain_clean = position_rms(base, Detector::PlainLockIn, Some(fs));
        let plain_hum = position_rms(hum, Detector::PlainLockIn, Some(fs));
        eprintln!(
            "{hum_hz} Hz: least squares {:.4} → {:.4} mm (×{:.2}); plain lock-in {:.4} → {:.4} mm (×{:.2})",
            ls_clean * 1e3,
            ls_hum * 1e3,
            ls_hum / ls_clean,
            plain_clean * 1e3,
            plain_hum * 1e3,
            plain_hum / plain_clean
        );
        assert!(ls_hum < 1.5 * ls_clean, "least squares lets hum through");
        assert!(
            plain_hum > 1.5 * plain_clean,
            "the plain lock-in should fail this test"
        );
    }
}

#[test]
fn ramp_and_parabola_give_exactly_zero() {
    let demod = Demodulator::new(Framing::default(), Detector::default()).unwrap();
    let (wc, ws) = demod.weights();
    let l = wc.len() as f64;
    for d in 0..=2 {
        let x: Vec<f64> = (0..wc.len())
            .map(|n| (n as f64 / l).powi(d) * 1e4)
            .collect();
        let a: f64 = wc.iter().zip(&x).map(|(w, v)| w * v).sum();
        let b: f64 = ws.iter().zip(&x).map(|(w, v)| w * v).sum();
        assert!(a.abs() < 1e-9 && b.abs() < 1e-9, "degree {d}: {a} {b}");
    }
    // The plain lock-in lets a ramp through.
    let plain = Demodulator::new(Framing::default(), Detector::PlainLockIn).unwrap();
    let (_, ws) = plain.weights();
    let b: f64 = ws.iter().enumerate().map(|(n, w)| w * n as f64).sum();
    assert!(b.abs() > 1.0);
}

#[test]
fn issue4_clipped_samples_are_counted() {
    let gains = GainMatrix::paper_simulation();
    let framing = Framing::default();
    let s = signal_matrix(&gains, &poses()[0]);
    let mut synth = Synthesizer::new(framing, Impairments::default()).unwrap();
    let mut frame = vec![0.0f64; framing.frame_samples() * 4];
    synth.frame(0, &s, 4, &mut Gaussian::new(1), &mut frame);
    let level = s.amax() * 0.9;
    let demod = Demodulator::new(framing, Detector::default())
        .unwrap()
        .with_clip_level(level);
    for v in frame.iter_mut() {
        *v = v.clamp(-level, level);
    }
    let out = demod.demodulate(&frame, 4).unwrap();
    assert!(out.clipped_samples > 0);
    let unclipped = Demodulator::new(framing, Detector::default())
        .unwrap()
        .with_clip_level(s.amax() * 1.01);
    assert_eq!(unclipped.demodulate(&frame, 4).unwrap().clipped_samples, 0);
    // A fourth channel at the rail does not count: only the receiver's x, y, z.
    for v in frame.chunks_exact_mut(4) {
        v[3] = 1e9;
    }
    assert_eq!(unclipped.demodulate(&frame, 4).unwrap().clipped_samples, 0);
}

#[test]
fn frame_and_config_errors() {
    let demod = Demodulator::new(Framing::default(), Detector::default()).unwrap();
    assert_eq!(
        demod.demodulate(&[0.0f32; 10], 3).unwrap_err(),
        FrameError::Length {
            expected: 1800,
            got: 10
        }
    );
    assert_eq!(
        demod.demodulate(&[0.0f32; 1200], 2).unwrap_err(),
        FrameError::Channels { channels: 2 }
    );
    let short = Framing {
        settle_samples: 196,
        ..Framing::default()
    };
    assert!(matches!(
        Demodulator::new(short, Detector::default()),
        Err(ConfigError::WindowTooShort { .. })
    ));
    assert!(matches!(
        Demodulator::new(
            Framing::default(),
            Detector::LeastSquares {
                poly_degree: 9,
                mains: false
            }
        ),
        Err(ConfigError::PolynomialDegree { .. })
    ));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn arbitrary_samples_never_panic(
        values in proptest::collection::vec(
            prop_oneof![any::<f32>(), Just(f32::NAN), Just(f32::INFINITY), Just(0.0f32)],
            1800,
        ),
        clip in any::<f64>(),
    ) {
        let demod = Demodulator::new(Framing::default(), Detector::default())
            .unwrap()
            .with_clip_level(clip);
        let out = demod.demodulate(&values, 3).unwrap();
        let _ = out.s.determinant();
        let _ = demod.demodulate(&values[..1799], 3);
    }

    #[test]
    fn arbitrary_framings_never_panic(
        fs in prop_oneof![any::<f64>(), 1.0..1e6f64],
        f in prop_oneof![any::<f64>(), 1.0..1e5f64],
        slot in 0usize..400,
        settle in 0usize..400,
        degree in 0u8..5,
        mains in any::<bool>(),
    ) {
        let framing = Framing { sample_rate_hz: fs, carrier_hz: f, slot_samples: slot,
            settle_samples: settle, frame_offset_samples: 0 };
        if let Ok(d) = Demodulator::new(framing, Detector::LeastSquares { poly_degree: degree, mains }) {
            let frame = vec![1.0f32; d.frame_len(3)];
            let _ = d.demodulate(&frame, 3);
        }
        let _ = Synthesizer::new(framing, Impairments::default());
    }
}

#[test]
fn issue4_sound_card_slots_reject_hum_with_explicit_mains_terms() {
    // 48 kHz, 20 ms slots: the window holds most of a mains cycle, which no low-order
    // polynomial follows; the explicit 50/60 Hz columns remove it.
    let framing = Framing {
        sample_rate_hz: 48_000.0,
        carrier_hz: 6_000.0,
        slot_samples: 960,
        settle_samples: 96,
        frame_offset_samples: 0,
    };
    let gains = GainMatrix::paper_simulation();
    for hum_hz in [50.0, 60.0] {
        let imp = Impairments {
            phase_rad: 0.4,
            hum_amplitude: 2500.0,
            hum_hz,
            ..Impairments::default()
        };
        let worst = |detector| {
            chain(framing, imp, detector, &gains, &poses()[..6], 1)
                .into_iter()
                .map(|(s, got)| (got - s).norm() / s.norm())
                .fold(0.0f64, f64::max)
        };
        let ls = worst(Detector::default());
        let poly_only = worst(Detector::LeastSquares {
            poly_degree: 2,
            mains: false,
        });
        let plain = worst(Detector::PlainLockIn);
        assert!(ls < 1e-9, "{hum_hz} Hz: {ls:e}");
        // Without the mains columns a few ppm of the hum gets through.
        assert!(poly_only > 1e-7 && plain > 1e-7, "{poly_only:e} {plain:e}");
    }
}
