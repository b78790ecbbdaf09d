//! How a capture is cut into frames and demodulated: the framing (docs/reference.md
//! §4.7), the detector, the idle slot and frame lock, the reference channel.

use emtrack_dsp::{Detector, FdmFraming, Framing, Preset, SlotCorrection};

use crate::StreamError;

/// Most memory one framing's frame buffers and detector tables may take, bytes.
pub const MAX_FRAME_BUFFER_BYTES: u64 = 256 << 20;

/// The framing asked for, before the capture's sample rate is known.
#[derive(Debug, Clone, PartialEq)]
pub struct FramingConfig {
    /// A preset for a sound card or DAQ rate, with its name in messages (`48k`): it
    /// gives the sample rate, carrier, slot and settle lengths.
    pub preset: Option<(Preset, &'static str)>,
    /// Sample rate, Hz (a WAV header gives its own).
    pub sample_rate_hz: Option<f64>,
    /// Carrier frequency, Hz.
    pub carrier_hz: f64,
    /// Samples per slot.
    pub slot_samples: usize,
    /// Transient samples at the start of each slot, not used.
    pub settle_samples: usize,
    /// Samples of the capture before the first frame.
    pub frame_offset_samples: u64,
    /// Full scale in signal units (PCM's largest code; the clip level).
    pub full_scale: f64,
}

impl Default for FramingConfig {
    /// emtrack's defaults: 10 kHz carrier, 200-sample slots, 40 settle samples, no
    /// offset, full scale 2.5e5.
    fn default() -> Self {
        Self {
            preset: None,
            sample_rate_hz: None,
            carrier_hz: 10_000.0,
            slot_samples: 200,
            settle_samples: 40,
            frame_offset_samples: 0,
            full_scale: 250_000.0,
        }
    }
}

impl FramingConfig {
    /// The framing, with the sample rate given by the capture (WAV) or the settings.
    pub fn framing(&self, sample_rate_hz: f64) -> Result<Framing, StreamError> {
        if !(self.full_scale.is_finite() && self.full_scale > 0.0) {
            return Err(StreamError::Usage(format!(
                "--full-scale {}: must be finite and positive",
                self.full_scale
            )));
        }
        let f = match self.preset {
            Some((p, name)) => {
                let f = Framing {
                    frame_offset_samples: self.frame_offset_samples,
                    ..p.framing()
                };
                if f.sample_rate_hz != sample_rate_hz {
                    return Err(StreamError::Input(format!(
                        "--preset {name}: the capture is sampled at {sample_rate_hz} Hz, the preset at {} Hz",
                        f.sample_rate_hz
                    )));
                }
                f
            }
            None => Framing {
                sample_rate_hz,
                carrier_hz: self.carrier_hz,
                slot_samples: self.slot_samples,
                settle_samples: self.settle_samples,
                frame_offset_samples: self.frame_offset_samples,
            },
        };
        f.validate().map_err(|source| StreamError::Framing {
            context: "framing".into(),
            source,
        })?;
        Ok(f)
    }

    /// The sample rate asked for: the preset's or the setting's.
    pub fn requested_sample_rate(&self) -> Option<f64> {
        self.preset
            .map(|(p, _)| p.framing().sample_rate_hz)
            .or(self.sample_rate_hz)
    }

    /// The slot length in force (the preset's or the setting).
    pub fn slot_len(&self) -> usize {
        self.preset
            .map_or(self.slot_samples, |(p, _)| p.framing().slot_samples)
    }

    /// Refuses framing whose frame buffers and detector tables would take more than
    /// [`MAX_FRAME_BUFFER_BYTES`] with `channels` channels (a usage error saying what
    /// was asked), so that no setting can make the tracker allocate without bound.
    pub fn check_buffers(&self, channels: usize) -> Result<(), StreamError> {
        let n = self.slot_len() as u64;
        let c = channels as u64;
        // A frame of f64 values (the widest any command keeps), and about 16 detector
        // tables of f64 per window sample.
        let bytes = n
            .checked_mul(3)
            .and_then(|v| v.checked_mul(c))
            .and_then(|v| v.checked_mul(8))
            .and_then(|v| v.checked_add(n.checked_mul(16 * 8)?));
        match bytes {
            Some(b) if b <= MAX_FRAME_BUFFER_BYTES => Ok(()),
            _ => Err(StreamError::Usage(format!(
                "--slot-samples {n} with {c} channels: a frame of 3 slots × {n} samples × {c} channels needs {} of buffers, more than the limit of 256 MiB: use shorter slots or fewer channels",
                bytes.map_or_else(|| "more than 16 EiB".to_string(), human_bytes)
            ))),
        }
    }

    /// Clip level in signal units: just below the full scale (PCM 32767 and −32768,
    /// and float samples at the rail, count; 32766 does not).
    pub fn clip_level(&self) -> f64 {
        self.full_scale * (1.0 - 1e-6)
    }
}

/// `12.3 GB`, `45.6 MB`.
fn human_bytes(b: u64) -> String {
    let b = b as f64;
    if b >= 1e9 {
        format!("{:.1} GB", b / 1e9)
    } else {
        format!("{:.1} MB", b / 1e6)
    }
}

/// How frames are found and demodulated.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptureConfig {
    /// The framing.
    pub framing: FramingConfig,
    /// Amplitude detector.
    pub detector: Detector,
    /// A frame has a fourth, idle slot with every coil off (frame = x, y, z, idle).
    pub idle_slot: bool,
    /// Frame lock: frames found from the idle slot and followed (needs `idle_slot`).
    pub sync_auto: bool,
    /// Input channel carrying the transmitter current (sense resistor).
    pub reference_channel: Option<usize>,
    /// The reference channel's amplitude at nominal current (signal units).
    pub reference_amplitude: f64,
    /// The capture is read as raw f32 (for the hint when it starts like a WAV file).
    pub raw_f32: bool,
    /// Frequency division (`--multiplex fdm`): every coil on its own carrier, windows
    /// of whole cycles; `None`: time division.
    pub fdm: Option<FdmConfig>,
    /// Time division: a pose per frame, or per slot (`--pose-rate slot`).
    pub pose_rate: PoseRate,
}

/// Frequency-division windows (docs/reference.md §4.9).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FdmConfig {
    /// Carriers of coils x, y, z, Hz.
    pub carriers_hz: [f64; 3],
    /// Samples per window (whole cycles of every carrier).
    pub window_samples: usize,
    /// Samples from one window's start to the next (a pose every hop; below the window
    /// the windows overlap).
    pub hop_samples: usize,
}

impl FdmConfig {
    /// The windows at the capture's sample rate, checked (a usage error naming the
    /// carriers and the nearest good window).
    pub fn framing(
        &self,
        sample_rate_hz: f64,
        frame_offset_samples: u64,
    ) -> Result<FdmFraming, StreamError> {
        let f = FdmFraming {
            sample_rate_hz,
            carriers_hz: self.carriers_hz,
            window_samples: self.window_samples,
            frame_offset_samples,
        };
        f.validate()
            .map_err(|e| StreamError::Usage(e.to_string()))?;
        if self.hop_samples == 0 || self.hop_samples > 1 << 24 {
            return Err(StreamError::Usage(format!(
                "--hop-samples {}: must be between 1 and {}",
                self.hop_samples,
                1 << 24
            )));
        }
        Ok(f)
    }
}

/// The three carriers of `--carriers-hz` (`None`: [`emtrack_dsp::DEFAULT_CARRIERS_HZ`]);
/// another count is a usage error.
pub fn carriers_of(carriers_hz: Option<&[f64]>) -> Result<[f64; 3], StreamError> {
    match carriers_hz {
        None => Ok(emtrack_dsp::DEFAULT_CARRIERS_HZ),
        Some([a, b, c]) => Ok([*a, *b, *c]),
        Some(v) => Err(StreamError::Usage(format!(
            "--carriers-hz: {} values given, three needed (coil x, y, z)",
            v.len()
        ))),
    }
}

impl FdmConfig {
    /// The settings of `--multiplex` (`fdm`: frequency division), `--carriers-hz`,
    /// `--window-samples` [3 × `slot_samples`, a TDM frame] and `--hop-samples` [the
    /// window] as given (`None`: not given), with the messages of `track`: the FDM
    /// options without `fdm` and a hop of 0 are usage errors naming them (`None` for
    /// time division). The carriers and window are checked against the sample rate by
    /// [`FdmConfig::framing`].
    pub fn from_options(
        fdm: bool,
        carriers_hz: Option<&[f64]>,
        window_samples: Option<usize>,
        hop_samples: Option<usize>,
        slot_samples: usize,
    ) -> Result<Option<Self>, StreamError> {
        if !fdm {
            if carriers_hz.is_some() || window_samples.is_some() {
                return Err(StreamError::Usage(
                    "--carriers-hz and --window-samples apply with --multiplex fdm".into(),
                ));
            }
            if hop_samples.is_some() {
                return Err(StreamError::Usage(
                    "--hop-samples applies with --multiplex fdm (time division: --pose-rate slot for three poses per frame)".into(),
                ));
            }
            return Ok(None);
        }
        let carriers_hz = carriers_of(carriers_hz)?;
        let window_samples = window_samples.unwrap_or(slot_samples.saturating_mul(3));
        if window_samples == 0 {
            // Before the hop, which defaults to the window (the message names the cause).
            return Err(StreamError::Usage(
                "--window-samples 0: a window is at least one sample (default 3 × --slot-samples)"
                    .into(),
            ));
        }
        let hop_samples = hop_samples.unwrap_or(window_samples);
        if hop_samples == 0 {
            return Err(StreamError::Usage(
                "--hop-samples 0: a hop is at least one sample".into(),
            ));
        }
        Ok(Some(Self {
            carriers_hz,
            window_samples,
            hop_samples,
        }))
    }
}

/// How often a time-division capture gives a pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PoseRate {
    /// One per frame (three slots).
    #[default]
    Frame,
    /// One per slot, from the latest three slots, with this motion correction.
    Slot(SlotCorrection),
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self {
            framing: FramingConfig::default(),
            detector: Detector::default(),
            idle_slot: false,
            sync_auto: false,
            reference_channel: None,
            reference_amplitude: 1.0,
            raw_f32: false,
            fdm: None,
            pose_rate: PoseRate::Frame,
        }
    }
}

impl CaptureConfig {
    /// Refuses settings that cannot work together (`--sync auto` without an idle slot;
    /// slots with frequency division; frame lock or a reference channel with a pose
    /// per slot).
    pub fn check(&self) -> Result<(), StreamError> {
        if self.fdm.is_some() {
            let refuse = |what: &str, why: &str| {
                Err(StreamError::Usage(format!(
                    "{what} does not apply with --multiplex fdm: {why}"
                )))
            };
            if self.idle_slot {
                return refuse(
                    "--idle-slot",
                    "frequency division drives every coil all the time (no slots, no idle slot)",
                );
            }
            if self.sync_auto {
                return refuse(
                    "--sync auto",
                    "frame lock finds frames by their idle slot, and frequency division has none; windows start at --frame-offset and any start works",
                );
            }
            if self.pose_rate != PoseRate::Frame {
                return refuse(
                    "--pose-rate slot",
                    "a pose per slot is time division's; use --hop-samples for overlapping windows",
                );
            }
        }
        if let PoseRate::Slot(_) = self.pose_rate {
            if self.sync_auto {
                return Err(StreamError::Usage(
                    "--pose-rate slot with --sync auto: not supported (the frame lock moves whole frames; use --frame-offset)".into(),
                ));
            }
            if let Some(r) = self.reference_channel {
                return Err(StreamError::Usage(format!(
                    "--pose-rate slot with --reference-channel {r}: not supported (the per-slot combiner extrapolates the receiver amplitudes only; use --pose-rate frame)"
                )));
            }
        }
        if self.sync_auto && !self.idle_slot {
            return Err(StreamError::Usage(
                "--sync auto finds frames by their idle slot: add --idle-slot (and drive with `emtrack excite --idle-slot`)".into(),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Regression: `--window-samples 0` (or `--slot-samples 0`, the window's default)
    /// was refused as "--hop-samples 0" (the hop defaults to the window); the message
    /// now names the window, and a hop of 0 given as such still names the hop.
    #[test]
    fn a_zero_window_is_refused_naming_the_window() {
        let message = |w, hop, slot| match FdmConfig::from_options(true, None, w, hop, slot) {
            Err(StreamError::Usage(m)) => m,
            other => panic!("{other:?}"),
        };
        assert!(message(Some(0), None, 200).starts_with("--window-samples 0:"));
        assert!(message(None, None, 0).starts_with("--window-samples 0:"));
        assert!(message(Some(600), Some(0), 200).starts_with("--hop-samples 0:"));
        let ok = FdmConfig::from_options(true, None, None, None, 200)
            .unwrap()
            .unwrap();
        assert_eq!((ok.window_samples, ok.hop_samples), (600, 600));
    }
}
