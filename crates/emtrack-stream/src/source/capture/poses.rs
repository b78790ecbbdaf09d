//! A capture turned into per-sensor pose records frame by frame, in bounded memory:
//! framing, frame lock, demodulation of every sensor's receiver channels, phase and
//! reference correction, and the tracking stage.

use emtrack_dsp::{
    Demodulator, FdmDemodulator, FdmSliding, Framing, IqFrame, SlotPoses, corrected, idle_ratio,
};

use super::check::{
    FRAMING_CHECK_NOISE_FACTOR, FRAMING_CHECK_RESIDUAL, FRAMING_CHECK_STRUCTURED, FramingCheck,
    window_fit,
};
use super::frame::Frame;
use super::lock::{IDLE_RATIO_MAX, Lock};
use super::multiplex::Mode;
use super::reader::Capture;
use super::window::SampleWindow;
use super::{CaptureConfig, PoseRate};
use crate::StreamError;
use crate::log_line;
use crate::stage::{TrackingStage, sensor_label};

/// A capture turned into pose records frame by frame, in bounded memory.
pub struct CapturePoses {
    pub(super) capture: Capture,
    pub(super) demod: Demodulator,
    pub(super) stage: TrackingStage,
    pub(super) framing: Framing,
    pub(super) window: SampleWindow,
    pub(super) frame: u64,
    /// Stream sample index of the next frame's start.
    pub(super) next_start: u64,
    pub(super) done: bool,
    live: bool,
    pub(super) check: FramingCheck,
    raw_f32: bool,
    pub(super) slots: usize,
    pub(super) reference: Option<usize>,
    pub(super) sync: Option<Lock>,
    pub(super) reference_scale: f64,
    pub(super) solve: bool,
    pub(super) profile_raw: Vec<f64>,
    pub(super) profile: Vec<f64>,
    /// The first frame's offset check and WAV sniff are done.
    pub(super) started: bool,
    /// Consecutive frames without lock (for the one-time hint).
    pub(super) searching: u32,
    /// The converter's full scale (signal units), for the channel levels.
    full_scale: f64,
    /// A pose per frame, per slot, or per frequency-division window.
    pub(super) mode: Mode,
    /// Stream sample index of the block just read.
    pub(super) block_start: u64,
    /// Stream sample index of the capture's first sample (0 unless the capture is
    /// cut from a longer stream, [`CapturePoses::starting_at_sample`]).
    pub(super) origin_samples: u64,
    /// Whether the capture is cut from a longer stream: its end is not the stream's
    /// (the samples after its last whole block begin the next cut), so it is not
    /// reported ([`CapturePoses::end_note`]).
    pub(super) cut: bool,
}

impl CapturePoses {
    /// Tracks an open capture with a stage (`solve`: false for signal matrices only;
    /// `live`: the caller should flush every record). Refuses channels the capture does
    /// not have, a reference channel that is also a receiver, and framing that does not
    /// fit the capture.
    pub fn new(
        capture: Capture,
        config: &CaptureConfig,
        stage: TrackingStage,
        solve: bool,
        live: bool,
    ) -> Result<Self, StreamError> {
        config.check()?;
        let channels = capture.channels();
        let single = stage.len() == 1 && stage.name(0).is_none();
        for (k, spec) in stage.specs().enumerate() {
            let map = spec.receiver_channels;
            let what = if single {
                "--receiver-channels".to_string()
            } else {
                format!(
                    "{}: receiver channels",
                    sensor_label(spec.name.as_deref(), k)
                )
            };
            for (what, c) in map
                .iter()
                .map(|c| (what.as_str(), *c))
                .chain(config.reference_channel.map(|c| ("--reference-channel", c)))
            {
                if c >= channels {
                    return Err(StreamError::Usage(format!(
                        "{what}: channel {c} does not exist in {} ({channels} channels, numbered from 0)",
                        capture.name()
                    )));
                }
            }
            if let Some(r) = config.reference_channel
                && map.contains(&r)
            {
                let of = if single {
                    String::new()
                } else {
                    format!(" of {}", sensor_label(spec.name.as_deref(), k))
                };
                return Err(StreamError::Usage(format!(
                    "--reference-channel {r} is also a receiver channel{of} ({},{},{})",
                    map[0], map[1], map[2]
                )));
            }
        }
        let name = capture.name().to_string();
        let fdm = match &config.fdm {
            Some(f) => Some((
                f.framing(
                    capture.sample_rate_hz(),
                    config.framing.frame_offset_samples,
                )
                .map_err(|e| e.in_input(&name))?,
                f.hop_samples,
            )),
            None => None,
        };
        let framing = match fdm {
            // Frequency division has no slots: the window stands in for one (the
            // sample rate, the offset and the window length are what is used).
            Some((f, _)) => Framing {
                sample_rate_hz: f.sample_rate_hz,
                carrier_hz: f.carriers_hz[0],
                slot_samples: f.window_samples,
                settle_samples: 0,
                frame_offset_samples: f.frame_offset_samples,
            },
            None => config
                .framing
                .framing(capture.sample_rate_hz())
                .map_err(|e| e.in_input(&name))?,
        };
        config
            .framing
            .check_buffers(channels)
            .map_err(|e| e.in_input(&name))?;
        let demod = Demodulator::new(framing, config.detector)
            .map_err(|source| StreamError::Framing {
                context: format!("{name}: framing"),
                source,
            })?
            .with_clip_level(config.framing.clip_level());
        let slots = if config.idle_slot { 4 } else { 3 };
        let frame_samples = slots * framing.slot_samples;
        let mode = match (fdm, config.pose_rate) {
            (Some((f, hop)), _) => {
                let demod = FdmDemodulator::new(f, config.detector)
                    .map_err(|e| StreamError::Input(format!("{name}: --multiplex fdm: {e}")))?
                    .with_clip_level(config.framing.clip_level());
                // Overlapping windows from per-hop sub-block moments where the hop
                // divides the window and that is less work; the direct sums otherwise.
                let sliding = stage
                    .specs()
                    .map(|spec| {
                        FdmSliding::pays_off(f.window_samples, hop)
                            .then(|| {
                                FdmSliding::new(
                                    &demod,
                                    hop,
                                    channels,
                                    spec.receiver_channels,
                                    config.reference_channel,
                                )
                                .ok()
                            })
                            .flatten()
                    })
                    .collect();
                Mode::Fdm {
                    demod,
                    hop,
                    sliding,
                }
            }
            (None, PoseRate::Frame) => Mode::Frame,
            (None, PoseRate::Slot(correction)) => Mode::Slot {
                combiners: (0..stage.len())
                    .map(|_| SlotPoses::new(demod.clone(), config.idle_slot, correction))
                    .collect(),
                scratch: vec![0.0; 3 * framing.slot_samples],
            },
        };
        Ok(Self {
            window: SampleWindow::new(channels, frame_samples),
            capture,
            demod,
            stage,
            framing,
            frame: 0,
            next_start: framing.frame_offset_samples,
            done: false,
            live,
            check: FramingCheck::default(),
            raw_f32: config.raw_f32,
            slots,
            reference: config.reference_channel,
            sync: config.sync_auto.then_some(Lock::Searching),
            reference_scale: config.reference_amplitude,
            solve,
            profile_raw: vec![0.0; frame_samples],
            profile: vec![0.0; frame_samples],
            started: false,
            searching: 0,
            full_scale: config.framing.full_scale,
            mode,
            block_start: 0,
            origin_samples: 0,
            cut: false,
        })
    }

    /// The same for a capture cut from a longer stream whose first sample is stream
    /// sample `origin` (the Python streaming trackers' pushes): frequency division's
    /// carrier phases then count from the stream's start, so a window gives the same
    /// amplitudes as in the whole stream (the frame numbers and times stay the cut
    /// capture's).
    pub fn starting_at_sample(mut self, origin: u64) -> Self {
        self.origin_samples = origin;
        self.cut = true;
        self
    }

    /// The tracking stage (to replace a sensor's phase correction, say).
    pub fn stage_mut(&mut self) -> &mut TrackingStage {
        &mut self.stage
    }

    /// Frames delivered so far.
    pub fn frames(&self) -> u64 {
        self.frame
    }

    /// The capture's name in messages.
    pub fn name(&self) -> &str {
        self.capture.name()
    }

    /// Whether the capture is standard input (flush every record).
    pub fn is_live(&self) -> bool {
        self.live
    }

    /// The pose rate of the capture (frames, slots or windows per second).
    pub fn frame_rate_hz(&self) -> f64 {
        self.framing.sample_rate_hz / self.step_samples() as f64
    }

    /// From the start of a frame's block to the centre of its measurement window,
    /// seconds (a frame's `t_s` is its block's start plus this).
    pub fn centre_offset_s(&self) -> f64 {
        self.centre_offset_samples() / self.framing.sample_rate_hz
    }

    pub(super) fn frame_samples(&self) -> usize {
        self.slots * self.framing.slot_samples
    }

    /// Whether the frame in `block` looks misframed on the first sensor's channels,
    /// given its solved residual (`None`: not solvable): windows that do not hold one
    /// steady carrier, or a model misfit far beyond what the measured noise explains,
    /// or no solution.
    fn misframed(&self, block: &[f32], iq: &IqFrame, residual: Option<f64>) -> bool {
        let n3 = 3 * self.framing.slot_samples * self.capture.channels();
        let w = window_fit(
            &block[..n3],
            self.capture.channels(),
            self.stage.spec(0).receiver_channels,
            &self.framing,
            &iq.i,
            &iq.q,
        );
        if w.structured > FRAMING_CHECK_STRUCTURED {
            return true;
        }
        match residual {
            Some(r) => {
                r.is_nan()
                    || (r > FRAMING_CHECK_RESIDUAL
                        && r > FRAMING_CHECK_NOISE_FACTOR * w.expected_residual)
            }
            // No solution: bad whatever the noise (heavy noise makes only some frames
            // unsolvable, and 9 of 10 are needed).
            None => true,
        }
    }

    pub(super) fn warn_framing(&self) {
        let as_read = if self.raw_f32 {
            ", that the capture is not a WAV file read with --raw-f32"
        } else {
            ""
        };
        log_line!(
            "emtrack: {}: the framing looks wrong: {} of the first {} frames do not fit one carrier per slot or the model; check --slot-samples ({}) and --carrier-hz ({} Hz), --frame-offset ({}: the first frame must start with transmitter x), --channels ({}){as_read}, and that --gains matches the hardware; with an idle slot in the drive, --idle-slot --sync auto finds the frames itself",
            self.capture.name(),
            self.check.bad,
            self.check.seen,
            self.framing.slot_samples,
            self.framing.carrier_hz,
            self.framing.frame_offset_samples,
            self.capture.channels(),
        );
    }

    /// The next frame: per sensor, its record (`frame`, `t_s`, the pose or an error,
    /// `clipped`) and, when solved, its pose; `None` at the end of the capture (a
    /// trailing partial frame is reported on stderr). Truncated or unreadable data is
    /// an error naming the capture and sample offset.
    pub fn next_frame(&mut self) -> Result<Option<Frame>, StreamError> {
        let Some(mut frame) = self.next_frame_of_sensors()? else {
            return Ok(None);
        };
        // The block's samples are still in the window (a frame without lock too; a slot
        // or a frequency-division window in those modes).
        let channels = self.capture.channels();
        let len = self.block_samples() * channels;
        if let Some(block) = self.window.buf.get(..len) {
            frame.levels = super::frame::channel_levels(
                block,
                channels,
                self.full_scale,
                self.demod.clip_level(),
            );
        }
        self.stage.finish_frame(&mut frame);
        Ok(Some(frame))
    }

    /// [`CapturePoses::next_frame`] before the tools' keys and transforms.
    fn next_frame_of_sensors(&mut self) -> Result<Option<Frame>, StreamError> {
        if !matches!(self.mode, Mode::Frame) {
            return self.next_multiplexed();
        }
        let Some((frame, t_s, lock)) = self.read_frame()? else {
            return Ok(None);
        };
        let lock = match lock {
            Ok(lock) => lock,
            Err((state, message)) => {
                return Ok(Some(self.error_frame(
                    frame,
                    t_s,
                    &[],
                    Some(state),
                    &message,
                )));
            }
        };
        let channels = self.capture.channels();
        let len = self.frame_samples() * channels;
        let mut iqs = Vec::with_capacity(self.stage.len());
        for spec in self.stage.specs() {
            let block = &self.window.buf[..len];
            match self
                .demod
                .iq_mapped(block, channels, spec.receiver_channels, self.reference)
            {
                Ok(iq) => iqs.push(iq),
                Err(e) => {
                    return Ok(Some(self.error_frame(
                        frame,
                        t_s,
                        &[],
                        lock,
                        &e.to_string(),
                    )));
                }
            }
        }
        let clipped: Vec<u32> = iqs.iter().map(|iq| iq.clipped_samples).collect();
        if self.sync.is_none() && self.slots == 4 {
            self.fill_profile(len);
            let ratio = idle_ratio(
                &self.profile,
                self.framing.slot_samples,
                self.framing.settle_samples,
            );
            if ratio.is_nan() || ratio > IDLE_RATIO_MAX {
                let message = format!(
                    "misframed: the idle slot carries {:.0}% of a coil slot's energy (the slots are shifted: check --frame-offset, or use --sync auto)",
                    ratio * 100.0
                );
                return Ok(Some(self.error_frame(frame, t_s, &clipped, lock, &message)));
            }
        }
        let mut parts = Vec::with_capacity(self.stage.len());
        for (k, iq) in iqs.iter().enumerate() {
            let spec = self.stage.spec(k);
            let c = match corrected(
                iq,
                &spec.phase,
                self.reference_scale,
                spec.tracker.gains().reciprocal(),
            ) {
                Ok(c) => c,
                Err(e) => {
                    let message = format!("reference channel {}: {e}", self.reference.unwrap_or(0));
                    return Ok(Some(self.error_frame(frame, t_s, &clipped, lock, &message)));
                }
            };
            parts.push(self.sensor_part(k, iq, &c, frame, t_s, lock));
        }
        if self.solve {
            // The framing check looks at the first sensor.
            let (iq, silent, residual) = (&iqs[0], parts[0].1, parts[0].2);
            let mut judged = None;
            if self.sync.is_none()
                && self.slots == 3
                && self.check.wants(frame)
                && !silent
                && iq.clipped_samples == 0
            {
                let block = &self.window.buf[..len];
                judged = Some(self.misframed(block, iq, residual));
            }
            if self.check.record(judged) {
                self.warn_framing();
            }
        }
        Ok(Some(Frame {
            frame,
            t_s,
            sensors: parts.into_iter().map(|p| p.0).collect(),
            transforms: Vec::new(),
            levels: Vec::new(),
            stamp_lag_s: self.stamp_lag_s(),
        }))
    }
}
