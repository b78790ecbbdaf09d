//! Reading a capture frame by frame: the window of samples, the end of the capture,
//! and the frame lock (`--sync auto`: frames found from the idle slot and followed
//! through sample-clock offsets, re-found after dropped samples).

use emtrack_dsp::{energy_profile, idle_ratio, locate_edge};

use super::poses::CapturePoses;
use crate::StreamError;
use crate::log_line;

/// Idle-slot energy (relative to the coil slots') above which a frame is misframed
/// (fixed framing) or the lock is lost: clean data gives the noise-to-signal energy
/// ratio (below 0.01 at any usable signal-to-noise ratio), a coil in the idle slot
/// about 1.
pub const IDLE_RATIO_MAX: f64 = 0.25;

/// Frame lock (`--sync auto`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Lock {
    Searching,
    Locked {
        /// Where the rising edge of coil x lies in a frame, samples from its start,
        /// measured when the lock was found.
        edge_ref: f64,
        /// Smoothed timing error (samples).
        error_avg: f64,
    },
}

/// Frames searched without lock before the hint on stderr.
const SEARCH_HINT_FRAMES: u32 = 10;

/// Frames of timing error (smoothed) before the frame start is moved by a sample.
const LOCK_SMOOTHING: f64 = 0.2;

/// A frame's lock state: `Ok(None)` without frame lock, `Ok(Some("locked"))`, or
/// `Err((state, why))` for a frame that is not locked.
pub(super) type LockState = Result<Option<&'static str>, (&'static str, String)>;

impl CapturePoses {
    /// The channels whose energy marks the idle slot: the reference, or the receivers.
    pub(super) fn sync_channels(&self) -> Vec<usize> {
        match self.reference {
            Some(r) => vec![r],
            None => self.stage.receiver_channels(),
        }
    }

    /// Half a carrier period, odd: the smoothing of the energy profile.
    pub(super) fn smoothing(&self) -> usize {
        let half_period = self.framing.sample_rate_hz / self.framing.carrier_hz / 2.0;
        (half_period.round() as usize) | 1
    }

    /// Samples by which a lock places the frame start before the measured edge of
    /// coil x: the detection windows then end that much before their slot does, and
    /// start that much later than the settle samples allow for.
    pub(super) fn guard_samples(&self) -> f64 {
        ((self.framing.settle_samples / 8).max(2) + self.smoothing() / 2) as f64
    }

    pub(super) fn fill_profile(&mut self, block_len: usize) {
        let sync = self.sync_channels();
        let smooth = self.smoothing();
        let channels = self.capture.channels();
        let block = &self.window.buf[..block_len];
        energy_profile(
            block,
            channels,
            &sync,
            smooth,
            &mut self.profile_raw,
            &mut self.profile,
        );
    }

    /// The stderr note for a capture that ends `got` samples into the block that starts
    /// at `at` (`got < len`): the frame offset not reached, or a trailing partial block.
    /// `None` when nothing is lost: the capture ends in the gap between two windows
    /// (hops longer than the window: those samples belong to no window), or it is cut
    /// from a longer stream (the Python trackers' pushes: its tail starts the next cut).
    pub(super) fn end_note(&self, got: usize, at: u64) -> Option<String> {
        if self.cut {
            return None;
        }
        let name = self.capture.name();
        if self.window.start < at {
            // Short of the block's start: the frame offset before the first block;
            // after one, the gap of a hop longer than the window (no sample lost).
            return (self.frame == 0).then(|| {
                format!(
                    "emtrack: {name}: the capture ends at sample {} within the frame offset of {}: no frame",
                    self.window.start, self.framing.frame_offset_samples
                )
            });
        }
        (got > 0).then(|| {
            format!(
                "emtrack: {name}: trailing partial {} {} ({got} of {} samples from sample offset {at}) is not a pose",
                self.block_name(),
                self.frame,
                self.block_samples(),
            )
        })
    }

    /// Reads the next frame into the window: its number, start time and lock state;
    /// `None` at the end of the capture.
    pub(super) fn read_frame(&mut self) -> Result<Option<(u64, f64, LockState)>, StreamError> {
        if self.done {
            return Ok(None);
        }
        if !self.started {
            self.started = true;
            if self.capture.raw_starts_like_wav() {
                // The surest misframing of all: one hint, and the check is done.
                self.check.done = true;
                log_line!(
                    "emtrack: {}: the framing looks wrong: the capture starts with a WAV (RIFF/WAVE) header but is read with --raw-f32: drop --raw-f32 to read it as WAV",
                    self.capture.name()
                );
            }
        }
        let frame = self.frame;
        let channels = self.capture.channels();
        let len = self.block_samples();
        let at = self.next_start;
        let got = self
            .window
            .window(&mut self.capture, at, len)
            .map_err(|mut e| {
                e.frame = format!(" (frame {frame})");
                e
            })?
            .len();
        if got < len * channels {
            self.done = true;
            if self.check.finish() {
                self.warn_framing();
            }
            if let Some(note) = self.end_note(got / channels, at) {
                log_line!("{note}");
            }
            return Ok(None);
        }
        let t_s = (at as f64 + self.centre_offset_samples()) / self.framing.sample_rate_hz;
        self.frame += 1;
        self.block_start = at;
        self.next_start = at + self.step_samples() as u64;
        let lock_state = self.sync.map(|_| self.follow_lock(at, len * channels));
        if let Some(Err((state, _))) = &lock_state {
            self.searching += u32::from(*state == "searching");
            if self.searching == SEARCH_HINT_FRAMES {
                log_line!(
                    "emtrack: {}: no frame lock after {SEARCH_HINT_FRAMES} frames: is the drive written with `emtrack excite --idle-slot`, with the same --slot-samples ({}) and --carrier-hz ({} Hz)? Is the {} connected?",
                    self.capture.name(),
                    self.framing.slot_samples,
                    self.framing.carrier_hz,
                    match self.reference {
                        Some(r) => format!("reference channel {r}"),
                        None => "receiver".to_string(),
                    }
                );
            }
        } else {
            self.searching = 0;
        }
        let lock = match lock_state {
            None => Ok(None),
            Some(Ok(())) => Ok(Some("locked")),
            Some(Err(why)) => Err(why),
        };
        Ok(Some((frame, t_s, lock)))
    }

    /// Frame lock on the block just read (at stream sample `at`): keeps the lock
    /// (moving the next frame's start to follow the clock), or finds it (the next
    /// frame then starts at the measured frame start); `Err((state, why))` for a frame
    /// that is not locked.
    fn follow_lock(&mut self, at: u64, values: usize) -> Result<(), (&'static str, String)> {
        let len = self.frame_samples();
        self.fill_profile(values);
        let n = self.framing.slot_samples;
        let guard = self.guard_samples();
        let at_start = at == self.framing.frame_offset_samples;
        let edge = locate_edge(&self.profile, n, at_start);
        let name = self.capture.name().to_string();
        match (self.sync.expect("sync"), edge) {
            (
                Lock::Locked {
                    edge_ref,
                    error_avg,
                },
                Ok(e),
            ) => {
                let ratio = idle_ratio(&self.profile, n, self.framing.settle_samples);
                let mut pos = e.edge;
                if pos > len as f64 / 2.0 {
                    pos -= len as f64;
                }
                let error = pos - edge_ref;
                if ratio <= IDLE_RATIO_MAX && error.abs() <= guard / 2.0 {
                    let avg = (1.0 - LOCK_SMOOTHING) * error_avg + LOCK_SMOOTHING * error;
                    let shift = avg.round();
                    if shift != 0.0 {
                        self.next_start =
                            (self.next_start as i64 + shift as i64).max(at as i64 + 1) as u64;
                    }
                    self.sync = Some(Lock::Locked {
                        edge_ref,
                        error_avg: avg - shift,
                    });
                    return Ok(());
                }
                log_line!(
                    "emtrack: {name}: lost frame lock at frame {} (sample {at}): the coil-x edge moved by {error:.1} samples, idle slot at {:.0}% of a coil slot's energy; searching",
                    self.frame - 1,
                    ratio * 100.0
                );
                self.sync = Some(Lock::Searching);
                // Search in this very block: the next frame is locked again.
                self.acquire(at, e, guard);
                Err((
                    "lost",
                    "frame lock lost (dropped samples?): not a pose".into(),
                ))
            }
            (Lock::Locked { .. }, Err(why)) => {
                log_line!(
                    "emtrack: {name}: lost frame lock at frame {} (sample {at}): {why}; searching",
                    self.frame - 1
                );
                self.sync = Some(Lock::Searching);
                Err(("lost", format!("frame lock lost: {why}")))
            }
            (Lock::Searching, Ok(e)) => {
                self.acquire(at, e, guard);
                Err((
                    "searching",
                    "no frame lock yet (found: the next frame is locked)".into(),
                ))
            }
            (Lock::Searching, Err(why)) => Err(("searching", format!("no frame lock yet: {why}"))),
        }
    }

    /// Sets the next frame's start from an edge found in the block at `at`, and the
    /// lock's reference edge position.
    fn acquire(&mut self, at: u64, e: emtrack_dsp::EdgeEstimate, guard: f64) {
        let len = self.frame_samples() as u64;
        // Frame start = edge − guard, as a stream sample; the window can only move
        // forwards, so a start before this block moves one frame on.
        let target = at as f64 + e.edge - guard;
        let mut start = target.round().max(0.0) as u64;
        if start <= at {
            start += len;
        }
        let edge_ref = e.edge - (start as f64 - at as f64);
        let edge_ref = edge_ref.rem_euclid(len as f64);
        let edge_ref = if edge_ref > len as f64 / 2.0 {
            edge_ref - len as f64
        } else {
            edge_ref
        };
        self.next_start = start;
        self.sync = Some(Lock::Locked {
            edge_ref,
            error_avg: 0.0,
        });
        log_line!(
            "emtrack: {}: frame lock: frames start at sample {start} (idle slot of {} quiet samples)",
            self.capture.name(),
            e.quiet_samples
        );
    }
}

#[cfg(test)]
mod tests {
    use emtrack_core::{GainMatrix, HemisphereMode, Tracker};

    use crate::source::capture::{Capture, CaptureConfig, CapturePoses, FdmConfig};
    use crate::stage::{SensorSpec, TrackingStage};

    /// A frequency-division pipeline over `samples` zero samples (3 channels, 100 kHz,
    /// 600-sample windows every `hop`), read to its end; the end's stderr note.
    fn end_note_of(samples: usize, hop: usize, frame_offset: u64, cut: bool) -> Option<String> {
        let capture = Capture::from_raw_bytes("samples", vec![0u8; samples * 12], 3, 1e5);
        let mut config = CaptureConfig {
            fdm: Some(FdmConfig {
                carriers_hz: emtrack_dsp::DEFAULT_CARRIERS_HZ,
                window_samples: 600,
                hop_samples: hop,
            }),
            ..CaptureConfig::default()
        };
        config.framing.frame_offset_samples = frame_offset;
        let tracker = Tracker::new(GainMatrix::paper_simulation(), HemisphereMode::default());
        let stage = TrackingStage::new(vec![SensorSpec::new(tracker)]).unwrap();
        let mut poses = CapturePoses::new(capture, &config, stage, false, false).unwrap();
        if cut {
            poses = poses.starting_at_sample(12_345);
        }
        while poses.read_frame().unwrap().is_some() {}
        let at = poses.next_start;
        let got = (samples as u64).saturating_sub(at).min(600) as usize;
        poses.end_note(got, at)
    }

    /// Regression: a capture cut from a stream (the Python trackers' pushes of
    /// overlapping or gapped FDM windows) printed "trailing partial window …" or "ends
    /// … within the frame offset of 0" on every push; a capture whose last hop (longer
    /// than the window) jumps past its end said it ended "within the frame offset". A
    /// real trailing partial window and a short first offset are still reported.
    #[test]
    fn cut_captures_and_hop_gaps_get_no_end_note() {
        // Overlapping windows cut by a push: 3 windows of 600 every 150 = 900 samples.
        assert_eq!(end_note_of(900, 150, 0, true), None);
        // Hops longer than the window, the capture ending in the gap after window 1.
        assert_eq!(end_note_of(1900, 1300, 0, false), None);
        assert_eq!(end_note_of(1900, 1300, 0, true), None);
        // The same capture not cut: its trailing partial window is a lost pose.
        let note = end_note_of(900, 150, 0, false).expect("a trailing partial window");
        assert!(
            note.contains("trailing partial window 3 (450 of 600"),
            "{note}"
        );
        // A capture shorter than its frame offset.
        let note = end_note_of(100, 600, 400, false).expect("within the frame offset");
        assert!(note.contains("within the frame offset of 400"), "{note}");
    }
    /// Regression: every hop dividing the window took the sliding form, short ones
    /// too (`--hop-samples 1`: ~10× the direct sums' time per window, and 1.9 GB at
    /// `--window-samples 1048500`); the pipeline now takes it only where
    /// `FdmSliding::pays_off`.
    #[test]
    fn short_fdm_hops_take_the_direct_sums() {
        for (hop, sliding) in [
            (1, false),
            (5, false),
            (7, false),
            (150, true),
            (600, false),
        ] {
            let capture = Capture::from_raw_bytes("samples", vec![0u8; 1200 * 12], 3, 1e5);
            let config = CaptureConfig {
                fdm: Some(FdmConfig {
                    carriers_hz: emtrack_dsp::DEFAULT_CARRIERS_HZ,
                    window_samples: 600,
                    hop_samples: hop,
                }),
                ..CaptureConfig::default()
            };
            let tracker = Tracker::new(GainMatrix::paper_simulation(), HemisphereMode::default());
            let stage = TrackingStage::new(vec![SensorSpec::new(tracker)]).unwrap();
            let poses = CapturePoses::new(capture, &config, stage, false, false).unwrap();
            match &poses.mode {
                crate::source::capture::multiplex::Mode::Fdm { sliding: s, .. } => {
                    assert_eq!(s[0].is_some(), sliding, "hop {hop}");
                }
                _ => panic!("not frequency division"),
            }
        }
    }
}
