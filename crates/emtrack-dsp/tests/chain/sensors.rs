//! Several sensors on one capture (issue 14): the simulator and the plant write each
//! sensor's receiver axes on its own channels; gathered back and demodulated, every
//! sensor's matrix, pose and status come out as simulated.

use emtrack_core::nalgebra::{Isometry3, Matrix3, Vector3};
use emtrack_core::solver::Workspace;
use emtrack_core::status::{SensorStatus, StatusRules, classify};
use emtrack_core::tool::{pose_of, tracker_from_sensor};
use emtrack_core::{
    GainMatrix, HemisphereMode, PivotMotion, Pose, Tracker, pivot_trajectory, signal_matrix,
};
use emtrack_dsp::{
    ChannelMapError, Demodulator, Detector, Excitation, Framing, Gaussian, Impairments, Plant,
    SensorSignal, Synthesizer, gather_channels,
};

/// Four sensors: the demo's stylus and reference and two more, 0.2–0.4 m away.
fn four_poses(t_s: f64) -> [Pose; 4] {
    let m = PivotMotion::demo();
    let p = pivot_trajectory(&m, t_s);
    let other = |x: f64, y: f64, z: f64, a: f64| {
        pose_of(&Isometry3::new(
            Vector3::new(x, y, z),
            Vector3::new(a, -0.5 * a, 0.3),
        ))
    };
    [
        pose_of(&p.tracker_from_stylus),
        pose_of(&p.tracker_from_reference),
        other(0.25, 0.12, 0.05, 0.8),
        other(0.35, -0.02, 0.10, -1.1),
    ]
}

/// A shuffled map of 4 sensors onto 12 channels.
const MAP: [[usize; 3]; 4] = [[4, 0, 9], [1, 11, 6], [3, 7, 2], [10, 5, 8]];

fn demodulate_sensor(
    demod: &Demodulator,
    frame: &[f64],
    channels: usize,
    map: [usize; 3],
) -> Matrix3<f64> {
    let mut three = vec![0.0; demod.frame_len(3)];
    gather_channels(frame, channels, map, &mut three);
    demod.demodulate(&three, 3).unwrap().s
}

#[test]
fn four_sensors_on_twelve_shuffled_channels_come_back_to_1e9() {
    let gains = GainMatrix::paper_simulation();
    let framing = Framing::default();
    let imp = Impairments {
        phase_rad: 1.3,
        // Rings down within the settle samples (e^−40): carried per sensor.
        transient_tau_samples: 1.0,
        ..Impairments::default()
    };
    let mut synth = Synthesizer::new(framing, imp).unwrap();
    let demod = Demodulator::new(framing, Detector::default())
        .unwrap()
        .with_gains(&gains);
    let mut rng = Gaussian::new(7);
    let mut frame = vec![0.0; demod.frame_len(12)];
    let mut trackers = [0; 4].map(|_| Tracker::new(gains, HemisphereMode::default()));
    for k in 0..20u64 {
        let poses = four_poses(k as f64 / 166.7);
        let sensors: Vec<SensorSignal> = poses
            .iter()
            .zip(MAP)
            .map(|(p, channels)| SensorSignal {
                s: signal_matrix(&gains, p),
                channels,
            })
            .collect();
        synth
            .frame_sensors(k, &sensors, 12, &mut rng, &mut frame)
            .unwrap();
        for ((sensor, truth), tracker) in sensors.iter().zip(&poses).zip(&mut trackers) {
            let s = demodulate_sensor(&demod, &frame, 12, sensor.channels);
            assert!(
                (s - sensor.s).norm() < 1e-9 * sensor.s.norm(),
                "frame {k}, channels {:?}",
                sensor.channels
            );
            let pose = tracker.solve(&s).unwrap().pose;
            assert!((pose.position_m - truth.position_m).norm() < 1e-9);
            assert!(pose.attitude_error_rad(truth) < 1e-9);
        }
    }
}

#[test]
fn one_sensor_on_channels_0_1_2_is_the_single_sensor_frame_bit_for_bit() {
    let gains = GainMatrix::paper_simulation();
    let framing = Framing::default();
    let imp = Impairments {
        phase_rad: 0.4,
        noise_rms: 1e-3,
        hum_amplitude: 2e-3,
        drift_amplitude: 1e-3,
        transient_tau_samples: 5.0,
        ..Impairments::default()
    };
    for channels in [3, 5] {
        let mut a = Synthesizer::new(framing, imp).unwrap();
        let mut b = Synthesizer::new(framing, imp).unwrap();
        let (mut ra, mut rb) = (Gaussian::new(3), Gaussian::new(3));
        let mut fa = vec![0.0; framing.frame_samples() * channels];
        let mut fb = fa.clone();
        for k in 0..5u64 {
            let s = signal_matrix(&gains, &four_poses(k as f64 * 0.1)[0]);
            a.frame(k, &s, channels, &mut ra, &mut fa);
            b.frame_sensors(
                k,
                &[SensorSignal {
                    s,
                    channels: [0, 1, 2],
                }],
                channels,
                &mut rb,
                &mut fb,
            )
            .unwrap();
            assert_eq!(fa, fb, "frame {k}, {channels} channels");
        }
    }
}

#[test]
fn a_bad_channel_map_is_refused() {
    let framing = Framing::default();
    let mut synth = Synthesizer::new(framing, Impairments::default()).unwrap();
    let s = Matrix3::identity();
    let mut out = vec![0.0; framing.frame_samples() * 6];
    let mut rng = Gaussian::new(1);
    let twice = [
        SensorSignal {
            s,
            channels: [0, 1, 2],
        },
        SensorSignal {
            s,
            channels: [3, 1, 4],
        },
    ];
    assert_eq!(
        synth.frame_sensors(0, &twice, 6, &mut rng, &mut out),
        Err(ChannelMapError::Reused {
            channel: 1,
            first: 0,
            second: 1
        })
    );
    let beyond = [SensorSignal {
        s,
        channels: [0, 1, 6],
    }];
    assert!(matches!(
        synth.frame_sensors(0, &beyond, 6, &mut rng, &mut out),
        Err(ChannelMapError::OutOfRange { channel: 6, .. })
    ));
}

/// The plant's drive → coils → receivers loop with two sensors: each sensor's
/// matrix is recovered from its channels; one sensor on the plant's own receiver
/// channels is the single-sensor capture sample for sample.
#[test]
fn the_plant_renders_several_sensors() {
    let gains = GainMatrix::paper_simulation();
    let framing = Framing::default();
    let drive = Excitation::new(framing, false, 0, 1.0, 3, None).unwrap();
    let plant = Plant {
        channels: 7,
        receiver_channels: [6, 2, 0],
        reference: Some((3, 0.4)),
        ..Plant::ideal(drive, 1e6)
    };
    let poses = four_poses(0.5);
    let sensors = vec![
        SensorSignal {
            s: signal_matrix(&gains, &poses[0]),
            channels: [6, 2, 0],
        },
        SensorSignal {
            s: signal_matrix(&gains, &poses[1]),
            channels: [1, 5, 4],
        },
    ];
    let frames = 4;
    let mut capture = Vec::new();
    plant
        .render_sensors::<()>(
            frames,
            &mut |_| Ok(sensors.clone()),
            None,
            &mut Gaussian::new(1),
            &mut |piece| {
                capture.extend_from_slice(piece);
                Ok(())
            },
        )
        .unwrap();
    let demod = Demodulator::new(framing, Detector::default())
        .unwrap()
        .with_gains(&gains);
    let len = demod.frame_len(7);
    for k in 0..frames {
        let frame = &capture[k * len..(k + 1) * len];
        for sensor in &sensors {
            let s = demodulate_sensor(&demod, frame, 7, sensor.channels);
            assert!((s - sensor.s).norm() < 1e-9 * sensor.s.norm(), "frame {k}");
        }
    }
    // One sensor: render() and render_sensors() agree sample for sample.
    let single = |sensors: bool| {
        let mut out = Vec::new();
        let mut sink = |piece: &[f64]| -> Result<(), ()> {
            out.extend_from_slice(piece);
            Ok(())
        };
        let mut rng = Gaussian::new(9);
        if sensors {
            plant
                .render_sensors(
                    frames,
                    &mut |_| Ok(vec![sensors_of(&gains, &poses[2])]),
                    None,
                    &mut rng,
                    &mut sink,
                )
                .unwrap();
        } else {
            plant
                .render(
                    frames,
                    &mut |_| Ok(signal_matrix(&gains, &poses[2])),
                    None,
                    &mut rng,
                    &mut sink,
                )
                .unwrap();
        }
        out
    };
    assert_eq!(single(true), single(false));
    // The reference channel cannot also be a receiver channel.
    let clash = [SensorSignal {
        s: sensors[0].s,
        channels: [3, 1, 5],
    }];
    assert_eq!(
        plant.check_sensors(&clash),
        Err(ChannelMapError::ReferenceChannel {
            sensor: 0,
            channel: 3
        })
    );
}

fn sensors_of(gains: &GainMatrix, pose: &Pose) -> SensorSignal {
    SensorSignal {
        s: signal_matrix(gains, pose),
        channels: [6, 2, 0],
    }
}

/// Issue 14, deliverable 4: in one frame of one capture, a sensor whose channel is
/// silent is MISSING, one beyond the calibrated workspace OUT_OF_VOLUME, one in a
/// field the model does not explain DISTORTED, and the fourth OK.
#[test]
fn issue14_statuses_of_four_sensors_in_one_frame() {
    let gains = GainMatrix::paper_simulation();
    let framing = Framing::default();
    // Sample noise 1e-6 of the signals' scale: the clean sensors fit to the noise.
    let poses = four_poses(0.2);
    let scale = signal_matrix(&gains, &poses[0]).amax();
    let imp = Impairments {
        phase_rad: -0.7,
        noise_rms: 1e-6 * scale,
        ..Impairments::default()
    };
    let mut synth = Synthesizer::new(framing, imp).unwrap();
    let demod = Demodulator::new(framing, Detector::default())
        .unwrap()
        .with_gains(&gains);
    // The calibrated workspace holds sensors 0, 1, 2 but not 3 (x = 0.35 m).
    let workspace =
        Workspace::new(Vector3::new(0.1, -0.3, -0.3), Vector3::new(0.33, 0.3, 0.3)).unwrap();
    let mut signals: Vec<SensorSignal> = poses
        .iter()
        .zip(MAP)
        .map(|(p, channels)| SensorSignal {
            s: signal_matrix(&gains, p),
            channels,
        })
        .collect();
    // Sensor 0: receiver y's channel is dead (carries noise only).
    signals[0].s.set_row(1, &Matrix3::zeros().row(0));
    // Sensor 2: a field the dipole model does not explain (2 % of the largest
    // signal added to one element: an eddy current in metal nearby).
    signals[2].s[(0, 1)] += 0.02 * signals[2].s.amax();
    let mut frame = vec![0.0; demod.frame_len(12)];
    synth
        .frame_sensors(0, &signals, 12, &mut Gaussian::new(11), &mut frame)
        .unwrap();
    let rules = StatusRules::default().with_workspace(workspace);
    let mut statuses = Vec::new();
    for (k, sensor) in signals.iter().enumerate() {
        let s = demodulate_sensor(&demod, &frame, 12, sensor.channels);
        let mut tracker = Tracker::new(gains, HemisphereMode::default());
        let result = tracker.solve(&s);
        let reading = classify(&s, &gains, &result, &rules);
        match reading.status {
            SensorStatus::Missing => {
                assert!(reading.pose.is_none());
                assert_eq!(reading.silent_rows, [false, true, false], "sensor {k}");
            }
            SensorStatus::Ok | SensorStatus::OutOfVolume => {
                let pose = reading.pose.unwrap();
                assert!(
                    (pose.position_m - poses[k].position_m).norm() < 1e-6,
                    "sensor {k}"
                );
                let t = tracker_from_sensor(&pose);
                assert!((t.translation.vector - poses[k].position_m).norm() < 1e-6);
            }
            SensorStatus::Distorted => assert!(result.unwrap().distorted),
        }
        statuses.push(reading.status);
    }
    assert_eq!(
        statuses,
        [
            SensorStatus::Missing,
            SensorStatus::Ok,
            SensorStatus::Distorted,
            SensorStatus::OutOfVolume
        ]
    );
    // With the noise level known, the absolute test finds the dead channel too.
    let sigma_s = 1e-6 * scale;
    let s0 = demodulate_sensor(&demod, &frame, 12, signals[0].channels);
    let absolute = StatusRules {
        dead_row_ratio: 0.0,
        ..StatusRules::default()
    }
    .with_noise_sigma(sigma_s);
    assert_eq!(absolute.silent_rows(&s0, &gains), [false, true, false]);
    // And a sensor that is unplugged altogether (every channel noise) is MISSING.
    let quiet = Matrix3::from_fn(|r, t| sigma_s * 0.1 * ((r * 3 + t) as f64 - 4.0));
    let mut tracker = Tracker::new(gains, HemisphereMode::default());
    let result = tracker.solve(&quiet);
    assert_eq!(
        classify(&quiet, &gains, &result, &absolute).status,
        SensorStatus::Missing
    );
}
