//! A live simulated capture: the demo's receiver ([`DemoReceiver`]: 16-bit converter,
//! white noise, 50 Hz hum, a settle transient, an unknown carrier phase) rendered frame
//! by frame as raw interleaved little-endian f32 — what a sound card would deliver — for
//! as long as it is read (`emtrack view`'s demo: samples → demodulator → tracker).
//! Time division renders the synthesizer's frames ([`LiveCapture::new`]); frequency
//! division ([`LiveCapture::fdm`]) every coil at once on its carrier through the FDM
//! plant, as `simulate --capture --multiplex fdm` does (unit current on every coil, the
//! demo's phase on every coil's current, its hum and noise), one signal matrix per
//! window.
//!
//! Sample `x` is quantized as a 16-bit converter does:
//! `x_q = clamp(round(x / q), −32768, 32767) · q` with `q = full_scale / 32767`, so a
//! signal beyond the full scale clips exactly as real hardware would.
//!
//! # Reference
//! [`crate::demo::DemoReceiver::capture`] (the same receiver, held in memory);
//! docs/reference.md §4.7 (raw f32 captures).

use std::io::Read;

use emtrack_dsp::{
    ChannelMapError, ConfigError, Excitation, ExciteError, FdmFraming, Framing, Gaussian,
    Impairments, Plant, SensorSignal, Synthesizer, check_channel_map,
};

use crate::demo::{DemoReceiver, PHASE_DEG, TRANSIENT_TAU};

/// The signals of frame `k` (frequency division: window `k`): one [`SensorSignal`] per
/// sensor (its matrix and channels).
pub type FrameSignals = Box<dyn FnMut(u64) -> Vec<SensorSignal> + Send>;

/// Why a live capture cannot be made.
#[derive(Debug, thiserror::Error)]
pub enum LiveCaptureError {
    /// The framing is invalid.
    #[error("framing: {0}")]
    Framing(#[from] ConfigError),
    /// The sensors' channels do not fit.
    #[error(transparent)]
    Channels(#[from] ChannelMapError),
    /// The frequency-division drive is invalid (carriers, window).
    #[error("--multiplex fdm: {0}")]
    Drive(#[from] ExciteError),
}

/// What renders the samples.
enum Renderer {
    /// Time division: the synthesizer's frames.
    Tdm(Synthesizer),
    /// Frequency division: the plant, a window per block.
    Fdm(Box<Plant>),
}

/// A capture rendered as it is read, frame after frame, without end.
pub struct LiveCapture {
    renderer: Renderer,
    /// Samples of one frame (a window with frequency division).
    block_samples: usize,
    rng: Gaussian,
    channels: usize,
    step: f64,
    signals: FrameSignals,
    frame: u64,
    values: Vec<f64>,
    bytes: Vec<u8>,
    at: usize,
}

impl LiveCapture {
    /// The capture of `receiver` with `framing` on `channels` channels, frame `k`
    /// carrying `signals(k)` (checked on frame 0: every sensor's channels must exist
    /// and not overlap).
    pub fn new(
        receiver: &DemoReceiver,
        framing: Framing,
        channels: usize,
        signals: FrameSignals,
    ) -> Result<Self, LiveCaptureError> {
        let fs = receiver.full_scale;
        let imp = Impairments {
            phase_rad: PHASE_DEG.to_radians(),
            noise_rms: receiver.noise.amplitude(fs),
            hum_amplitude: receiver.hum.amplitude(fs),
            hum_hz: 50.0,
            transient_tau_samples: TRANSIENT_TAU,
            ..Impairments::default()
        };
        let synth = Synthesizer::new(framing, imp)?;
        Self::with_renderer(
            receiver,
            Renderer::Tdm(synth),
            framing.frame_samples(),
            channels,
            signals,
        )
    }

    /// The frequency-division capture of `receiver` with windows `fdm` on `channels`
    /// channels, window `k` (samples `k·W … k·W + W − 1`) carrying `signals(k)`: every
    /// coil at unit current on its carrier, the demo's carrier phase on every coil's
    /// current, its hum and noise ([`Plant::fill_sensors`]), quantized to 16 bits.
    pub fn fdm(
        receiver: &DemoReceiver,
        fdm: FdmFraming,
        channels: usize,
        signals: FrameSignals,
    ) -> Result<Self, LiveCaptureError> {
        let fs = receiver.full_scale;
        let drive = Excitation::fdm(fdm, 0, 1.0, 3)?;
        let plant = Plant {
            slot_phase_rad: [PHASE_DEG.to_radians(); 3],
            hum_amplitude: receiver.hum.amplitude(fs),
            hum_hz: 50.0,
            noise_rms: receiver.noise.amplitude(fs),
            channels,
            ..Plant::ideal(drive, fs)
        };
        Self::with_renderer(
            receiver,
            Renderer::Fdm(Box::new(plant)),
            fdm.window_samples,
            channels,
            signals,
        )
    }

    fn with_renderer(
        receiver: &DemoReceiver,
        renderer: Renderer,
        block_samples: usize,
        channels: usize,
        mut signals: FrameSignals,
    ) -> Result<Self, LiveCaptureError> {
        let first = signals(0);
        check_channel_map(first.iter().map(|s| s.channels), channels)?;
        let mut live = Self {
            renderer,
            block_samples,
            rng: Gaussian::new(receiver.seed),
            channels,
            step: receiver.full_scale / 32767.0,
            signals,
            frame: 0,
            values: vec![0.0; block_samples * channels],
            bytes: Vec::with_capacity(block_samples * channels * 4),
            at: 0,
        };
        live.render(&first);
        Ok(live)
    }

    /// Frames rendered so far.
    pub fn frames(&self) -> u64 {
        self.frame
    }

    fn render(&mut self, signals: &[SensorSignal]) {
        // The map was checked on frame 0; a closure that changes it later gets the
        // channels that fit (never a panic).
        match &mut self.renderer {
            Renderer::Tdm(synth) => {
                if synth
                    .frame_sensors(
                        self.frame,
                        signals,
                        self.channels,
                        &mut self.rng,
                        &mut self.values,
                    )
                    .is_err()
                {
                    self.values.fill(0.0);
                }
            }
            Renderer::Fdm(plant) => {
                if plant.check_sensors(signals).is_ok() {
                    let start = self.frame * self.block_samples as u64;
                    plant.fill_sensors(start, signals, &mut self.rng, &mut self.values);
                } else {
                    self.values.fill(0.0);
                }
            }
        }
        self.frame += 1;
        self.bytes.clear();
        for &v in &self.values {
            let q = ((v / self.step).round().clamp(-32768.0, 32767.0) * self.step) as f32;
            self.bytes.extend_from_slice(&q.to_le_bytes());
        }
        self.at = 0;
    }
}

impl Read for LiveCapture {
    fn read(&mut self, out: &mut [u8]) -> std::io::Result<usize> {
        if self.at == self.bytes.len() {
            let signals = (self.signals)(self.frame);
            self.render(&signals);
        }
        let n = out.len().min(self.bytes.len() - self.at);
        out[..n].copy_from_slice(&self.bytes[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Noise;
    use emtrack_core::nalgebra::Matrix3;

    fn receiver() -> DemoReceiver {
        DemoReceiver {
            noise: Noise::Relative(0.0),
            hum: Noise::Relative(0.0),
            seed: 1,
            full_scale: 1000.0,
        }
    }

    #[test]
    fn the_live_capture_is_the_synthesizers_frames_quantized_and_clips_at_full_scale() {
        let framing = Framing::default();
        let s = Matrix3::from_diagonal_element(2000.0);
        let mut live = LiveCapture::new(
            &receiver(),
            framing,
            3,
            Box::new(move |_| {
                vec![SensorSignal {
                    s,
                    channels: [0, 1, 2],
                }]
            }),
        )
        .unwrap();
        let mut bytes = vec![0u8; framing.frame_samples() * 3 * 4 * 2];
        live.read_exact(&mut bytes).unwrap();
        assert_eq!(live.frames(), 2);
        let v: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        let peak = v.iter().fold(0.0f32, |m, x| m.max(x.abs()));
        // Twice the full scale: clipped at the rail (32767 or −32768 codes).
        assert!(
            (f64::from(peak) - 1000.0 * 32768.0 / 32767.0).abs() < 1e-3,
            "{peak}"
        );
    }

    /// Frequency division: window `k` carries `signals(k)` on all three carriers at
    /// once, the demo's 47° on every coil's current; the FDM demodulator gives back
    /// each window's matrix (16-bit quantization only) and the carrier phases.
    #[test]
    fn the_live_fdm_capture_carries_each_windows_matrix_on_the_carriers() {
        let fdm = emtrack_dsp::FdmFraming::default();
        let w = fdm.window_samples;
        let s = |k: u64| {
            Matrix3::new(2e3, 3e2, -1e2, 1e2, 1.5e3, 2e2, -2e2, 1e2, 1e3) * (1.0 + 0.1 * k as f64)
        };
        let receiver = DemoReceiver {
            full_scale: 2.5e5,
            ..receiver()
        };
        let mut live = LiveCapture::fdm(
            &receiver,
            fdm,
            3,
            Box::new(move |k| {
                vec![SensorSignal {
                    s: s(k),
                    channels: [0, 1, 2],
                }]
            }),
        )
        .unwrap();
        let mut bytes = vec![0u8; 3 * w * 3 * 4];
        live.read_exact(&mut bytes).unwrap();
        assert_eq!(live.frames(), 3);
        let v: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        let d = emtrack_dsp::FdmDemodulator::new(fdm, emtrack_dsp::Detector::default()).unwrap();
        for k in 0..3u64 {
            let window = &v[3 * w * k as usize..3 * w * (k as usize + 1)];
            let out = d.demodulate(window, 3, k * w as u64).unwrap();
            let want = s(k);
            // Quantization: 2.5e5/32767 ≈ 7.6 per step, averaged over 600 samples.
            assert!(
                (out.s - want).norm() < 2e-3 * want.norm(),
                "window {k}: {}",
                out.s - want
            );
            for p in out.phase_rad {
                assert!((p - PHASE_DEG.to_radians()).abs() < 1e-2, "{p}");
            }
        }
        // Carriers that do not fit the window are refused with the FDM message.
        let bad = emtrack_dsp::FdmFraming {
            carriers_hz: [9000.0, 10_000.0, 11_050.0],
            ..fdm
        };
        let e = LiveCapture::fdm(&receiver, bad, 3, Box::new(|_| Vec::new()));
        assert!(matches!(e, Err(LiveCaptureError::Drive(_))));
    }

    #[test]
    fn overlapping_channels_are_refused() {
        let s = Matrix3::identity();
        let e = LiveCapture::new(
            &receiver(),
            Framing::default(),
            3,
            Box::new(move |_| {
                vec![
                    SensorSignal {
                        s,
                        channels: [0, 1, 2],
                    },
                    SensorSignal {
                        s,
                        channels: [2, 3, 4],
                    },
                ]
            }),
        );
        assert!(e.is_err());
    }
}
