//! The demo from raw samples (`emtrack view`, `serve --http` with `--raw-demo`): the demo's
//! receiver simulated live ([`emtrack_sim::live::LiveCapture`]: 16-bit samples with
//! noise, hum, an unknown carrier phase) and run through the same chain as a capture —
//! framing, demodulator, tracking stage — so the view's levels, clipping and signal
//! matrices are real. The figure-eight (one sensor, channels 0–2) or the tools demo (the
//! stylus on channels 0–2, the reference on 3–5, as tools). Time division renders the
//! demo receiver's frames; `--multiplex fdm` every coil at once on its carrier through
//! the FDM plant ([`LiveCapture::fdm`]), a pose per window (every `--hop-samples`).

use emtrack_core::pivot_motion::PivotMotion;
use emtrack_core::{GainMatrix, StatusRules, signal_matrix};
use emtrack_dsp::SensorSignal;
use emtrack_sim::demo::DemoReceiver;
use emtrack_sim::live::LiveCapture;
use emtrack_sim::{SensorMotion, demo_pose};
use emtrack_stream::source::capture::DEFAULT_SAMPLE_RATE_HZ;
use emtrack_stream::source::tools_demo::{TOOLS_DEMO_SENSORS, tools_demo_tool_set};
use emtrack_stream::{Capture, CapturePoses, TrackingStage};

use super::{Args, DEFAULT_RATE_HZ, DemoKind};
use crate::capture_args::sensor_spec;
use crate::streaming::CaptureSource;

/// The capture's name in messages and on the page.
pub(super) fn name(kind: DemoKind) -> &'static str {
    match kind {
        DemoKind::FigureEight => "demo (simulated raw samples)",
        DemoKind::Tools => "demo tools (simulated raw samples)",
    }
}

/// What the live receiver renders.
enum Drive {
    /// Time-division frames.
    Tdm(emtrack_dsp::Framing),
    /// Frequency-division windows.
    Fdm(emtrack_dsp::FdmFraming),
}

/// Starts the raw demo on its own thread, as a capture.
pub(super) fn spawn(
    args: &Args,
    kind: DemoKind,
    receiver: DemoReceiver,
) -> anyhow::Result<CaptureSource> {
    let options = args.source.capture_options.clone();
    let tracking = args.source.tracking.clone();
    // A loop of the figure-eight takes as long as the matrix demo's (at 50 poses/s).
    let loop_s = args.source.demo_poses as f64 / DEFAULT_RATE_HZ;
    let open = move || -> anyhow::Result<CapturePoses> {
        let config = options.config()?;
        config.check()?;
        let fs_hz = config
            .framing
            .requested_sample_rate()
            .unwrap_or(DEFAULT_SAMPLE_RATE_HZ);
        // The drive: time-division frames, or frequency-division windows (the poses of
        // the demo's trajectory then change once per window).
        let (drive, frame_s) = match &config.fdm {
            Some(f) => {
                let fdm = f.framing(fs_hz, config.framing.frame_offset_samples)?;
                (Drive::Fdm(fdm), fdm.window_samples as f64 / fs_hz)
            }
            None => {
                let framing = config.framing.framing(fs_hz)?;
                (Drive::Tdm(framing), framing.frame_samples() as f64 / fs_hz)
            }
        };
        let hardware = GainMatrix::paper_simulation();
        let receiver = DemoReceiver {
            full_scale: config.framing.full_scale,
            ..receiver
        };
        let spec = sensor_spec(&tracking, &options)?;
        let rules = StatusRules::for_tracker(&spec.tracker);
        let (channels, stage, signals): (usize, TrackingStage, emtrack_sim::live::FrameSignals) =
            match kind {
                DemoKind::FigureEight => {
                    let n = ((loop_s / frame_s).round() as usize).max(2);
                    let signals = Box::new(move |k: u64| {
                        let pose = demo_pose(k as usize % n, n);
                        vec![SensorSignal {
                            s: signal_matrix(&hardware, &pose),
                            channels: [0, 1, 2],
                        }]
                    });
                    let stage =
                        TrackingStage::single(spec.on_channels([0, 1, 2]).with_status_rules(rules));
                    (3, stage, signals)
                }
                DemoKind::Tools => {
                    let motion = PivotMotion::demo();
                    let [stylus, reference] = TOOLS_DEMO_SENSORS;
                    let sensors = [
                        (SensorMotion::Stylus(motion), [0, 1, 2]),
                        (SensorMotion::Reference(motion), [3, 4, 5]),
                    ];
                    let signals = Box::new(move |k: u64| {
                        let t_s = k as f64 * frame_s;
                        sensors
                            .iter()
                            .map(|(m, channels)| SensorSignal {
                                s: signal_matrix(&hardware, &m.pose_at(t_s)),
                                channels: *channels,
                            })
                            .collect()
                    });
                    let stage = TrackingStage::new(vec![
                        spec.clone()
                            .named(stylus)
                            .on_channels([0, 1, 2])
                            .with_status_rules(rules),
                        spec.named(reference)
                            .on_channels([3, 4, 5])
                            .with_status_rules(rules),
                    ])?
                    .with_tools(tools_demo_tool_set(&motion))?;
                    (6, stage, signals)
                }
            };
        let live = match drive {
            Drive::Tdm(framing) => LiveCapture::new(&receiver, framing, channels, signals)?,
            Drive::Fdm(fdm) => LiveCapture::fdm(&receiver, fdm, channels, signals)?,
        };
        let capture = Capture::from_raw_reader(name(kind), Box::new(live), channels, fs_hz);
        Ok(CapturePoses::new(capture, &config, stage, true, false)?)
    };
    Ok(CaptureSource::spawn(name(kind).to_string(), open, false)?)
}
