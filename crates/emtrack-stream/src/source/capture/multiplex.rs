//! Poses other than one per time-division frame (docs/reference.md §4.9): a pose per
//! slot from the latest three slots ([`emtrack_dsp::SlotPoses`], with its motion
//! correction), and frequency-division windows at any hop
//! ([`emtrack_dsp::FdmDemodulator`], a phase per carrier). Each sensor's receiver
//! channels are demodulated as in a frame, then phase-corrected (and, for frequency
//! division, normalized by the reference channel's current per carrier) and solved by
//! the same stage.

use emtrack_dsp::{FdmDemodulator, FdmSliding, IqFrame, SlotPoses, corrected, fdm_corrected};

use super::frame::Frame;
use super::poses::CapturePoses;
use crate::StreamError;

/// What a block of the capture is and how it becomes a pose.
pub(super) enum Mode {
    /// Time division, a pose per frame (three slots, and the idle slot).
    Frame,
    /// Time division, a pose per slot: one combiner per sensor, and a 3-channel
    /// buffer for one sensor's channels.
    Slot {
        combiners: Vec<SlotPoses>,
        scratch: Vec<f32>,
    },
    /// Frequency division: windows of `W` samples every `hop` samples; per sensor the
    /// sliding form where it pays ([`FdmSliding::pays_off`]: each new hop's sub-block
    /// moments once, [`FdmSliding`]).
    Fdm {
        demod: FdmDemodulator,
        hop: usize,
        sliding: Vec<Option<FdmSliding>>,
    },
}

/// Sensor `map`'s channels of an interleaved block, as three interleaved channels.
fn gather(block: &[f32], channels: usize, map: [usize; 3], out: &mut [f32]) {
    for (x, o) in block.chunks_exact(channels).zip(out.chunks_exact_mut(3)) {
        o[0] = x[map[0]];
        o[1] = x[map[1]];
        o[2] = x[map[2]];
    }
}

/// The window of `block` (starting at capture sample `start`) from `sliding`: only the
/// last hop's sub-block if the previous window was `hop` samples earlier, else every
/// sub-block of the window (a new run).
fn sliding_window(
    sliding: &mut FdmSliding,
    block: &[f32],
    channels: usize,
    hop: usize,
    start: u64,
) -> Result<IqFrame, emtrack_dsp::FrameError> {
    let w = block.len() / channels;
    let last = start + (w - hop) as u64;
    let first = if sliding.next_start() == Some(last) {
        w - hop
    } else {
        sliding.reset();
        0
    };
    let mut out = None;
    for b in (first..w).step_by(hop) {
        out = sliding.push_hop(&block[b * channels..(b + hop) * channels], start + b as u64)?;
    }
    out.ok_or(emtrack_dsp::FrameError::Length {
        expected: w * channels,
        got: block.len(),
    })
}

impl CapturePoses {
    /// Samples of one block: a frame, a slot, or a window.
    pub(super) fn block_samples(&self) -> usize {
        match self.mode {
            Mode::Frame => self.frame_samples(),
            Mode::Slot { .. } | Mode::Fdm { .. } => self.framing.slot_samples,
        }
    }

    /// Samples from one block's start to the next's (frame lock may move it).
    pub(super) fn step_samples(&self) -> usize {
        match self.mode {
            Mode::Frame => self.frame_samples(),
            Mode::Slot { .. } => self.framing.slot_samples,
            Mode::Fdm { hop, .. } => hop,
        }
    }

    /// From a block's first sample to the centre of its measurement window, samples:
    /// a frame from the first detection sample of slot x to the last of slot z,
    /// `(M + 3N − 1)/2`; a slot's detection window, `M + (N − M − 1)/2`; a window,
    /// `(W − 1)/2`.
    pub(super) fn centre_offset_samples(&self) -> f64 {
        let (n, m) = (
            self.framing.slot_samples as f64,
            self.framing.settle_samples as f64,
        );
        match self.mode {
            Mode::Frame => (m + 3.0 * n - 1.0) / 2.0,
            Mode::Slot { .. } => m + (n - m - 1.0) / 2.0,
            Mode::Fdm { .. } => (n - 1.0) / 2.0,
        }
    }

    /// What a block is called in messages.
    pub(super) fn block_name(&self) -> &'static str {
        match self.mode {
            Mode::Frame => "frame",
            Mode::Slot { .. } => "slot",
            Mode::Fdm { .. } => "window",
        }
    }

    /// From the centre of a block's measurement window to the block's last sample,
    /// seconds ([`Frame::stamp_lag_s`]).
    pub(super) fn stamp_lag_s(&self) -> f64 {
        (self.block_samples() as f64 - 1.0 - self.centre_offset_samples())
            / self.framing.sample_rate_hz
    }

    /// The next pose of a per-slot or frequency-division capture (slots before every
    /// coil has its history, and idle slots, give none and are skipped).
    pub(super) fn next_multiplexed(&mut self) -> Result<Option<Frame>, StreamError> {
        loop {
            let Some((frame, t_s, _)) = self.read_frame()? else {
                return Ok(None);
            };
            let channels = self.capture.channels();
            let len = self.block_samples() * channels;
            let block = &self.window.buf[..len];
            let mut iqs: Vec<IqFrame> = Vec::with_capacity(self.stage.len());
            let mut fdm = false;
            match &mut self.mode {
                Mode::Frame => unreachable!("frames are read by next_frame_of_sensors"),
                Mode::Slot { combiners, scratch } => {
                    for (spec, combiner) in self.stage.specs().zip(combiners.iter_mut()) {
                        gather(block, channels, spec.receiver_channels, scratch);
                        // Every sensor's combiner takes every slot (a gap would reset
                        // its history), whether or not another gave a matrix.
                        match combiner.push_iq(frame, scratch, 3) {
                            Ok(Some(m)) => iqs.push(m.iq),
                            Ok(None) => {}
                            Err(e) => {
                                let message = e.to_string();
                                return Ok(Some(self.error_frame(frame, t_s, &[], None, &message)));
                            }
                        }
                    }
                    if iqs.len() < self.stage.len() {
                        continue;
                    }
                }
                Mode::Fdm {
                    demod,
                    hop,
                    sliding,
                } => {
                    for (spec, sliding) in self.stage.specs().zip(sliding.iter_mut()) {
                        let iq = match sliding {
                            Some(s) => sliding_window(
                                s,
                                block,
                                channels,
                                *hop,
                                self.origin_samples + self.block_start,
                            ),
                            None => demod.iq_mapped(
                                block,
                                channels,
                                spec.receiver_channels,
                                self.reference,
                                self.origin_samples + self.block_start,
                            ),
                        };
                        match iq {
                            Ok(iq) => iqs.push(iq),
                            Err(e) => {
                                let message = e.to_string();
                                return Ok(Some(self.error_frame(frame, t_s, &[], None, &message)));
                            }
                        }
                    }
                    fdm = true;
                }
            }
            let clipped: Vec<u32> = iqs.iter().map(|iq| iq.clipped_samples).collect();
            let mut parts = Vec::with_capacity(iqs.len());
            for (k, iq) in iqs.iter().enumerate() {
                let spec = self.stage.spec(k);
                let recip = spec.tracker.gains().reciprocal();
                let c = if fdm {
                    fdm_corrected(iq, &spec.phase, self.reference_scale, recip)
                        .map(|c| (c.corrected, Some(c.carrier_phase_rad)))
                } else {
                    corrected(iq, &spec.phase, self.reference_scale, recip).map(|c| (c, None))
                };
                let (c, phases) = match c {
                    Ok(c) => c,
                    Err(e) => {
                        let message =
                            format!("reference channel {}: {e}", self.reference.unwrap_or(0));
                        return Ok(Some(self.error_frame(frame, t_s, &clipped, None, &message)));
                    }
                };
                let mut part = self.sensor_part(k, iq, &c, frame, t_s, None).0;
                if part.matrices.error.is_none() {
                    part.matrices.carrier_phase_deg = phases.map(|p| p.map(f64::to_degrees));
                }
                parts.push(part);
            }
            return Ok(Some(Frame {
                frame,
                t_s,
                sensors: parts,
                transforms: Vec::new(),
                levels: Vec::new(),
                stamp_lag_s: self.stamp_lag_s(),
            }));
        }
    }
}
