//! `serve --replay FILE [--loop]`: the frames of a sequence file (ours or PLUS's) as
//! frames of named transforms, each with its time relative to the first frame, so that
//! a stream paced by frame time reproduces the recorded timing.
//!
//! The file is read and checked whole before anything streams: every transform must be
//! rigid (a scaled image-to-probe matrix cannot go out as a pose: an error naming the
//! frame and the transform), timestamps must not go back, and device names must fit
//! OpenIGTLink's 20 bytes. Statuses: emtrack's names (`OK`, `MISSING`,
//! `OUT_OF_VOLUME`, `DISTORTED`) stream as themselves, every other (PLUS's `INVALID`,
//! `OUT_OF_VIEW`, `REQ_TIMEOUT`, …: no valid pose) as `MISSING`.

use std::path::Path;

use emtrack_io::sequence::{SeqTransform, read_sequence};

use emtrack_core::SensorStatus;

use crate::StreamError;
use crate::igtl::FrameTransform;

/// One frame to replay.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayFrame {
    /// Seconds after the first frame of the first pass.
    pub t_s: f64,
    /// The transforms, named as in the file (`StylusToTracker` for the field
    /// `StylusToTrackerTransform`).
    pub transforms: Vec<FrameTransform>,
}

/// The frames of a sequence file, once or again and again.
#[derive(Debug, Clone)]
pub struct Replay {
    frames: Vec<ReplayFrame>,
    next: usize,
    repeat: bool,
    /// Time added to the current pass.
    pass_offset_s: f64,
    /// Length of a pass: the recording's span plus one mean frame period.
    pass_s: f64,
}

fn status_of(t: &SeqTransform) -> SensorStatus {
    match t.status.as_deref() {
        None => SensorStatus::Ok,
        Some(name) => SensorStatus::from_name(name).unwrap_or(SensorStatus::Missing),
    }
}

impl Replay {
    /// Reads and checks `path`; `repeat`: play it again and again, times going on.
    pub fn open(path: &Path, repeat: bool) -> Result<Self, StreamError> {
        let name = path.display().to_string();
        let seq = read_sequence(path)?;
        let bad =
            |frame: u64, what: String| StreamError::Input(format!("{name}: frame {frame}: {what}"));
        let t0 = seq.frames.first().map_or(0.0, |f| f.timestamp_s);
        let mut frames = Vec::with_capacity(seq.frames.len());
        let mut last_s = f64::NEG_INFINITY;
        for f in &seq.frames {
            if f.timestamp_s < last_s {
                return Err(bad(
                    f.index,
                    format!(
                        "Timestamp {} is before the previous frame's {last_s}",
                        f.timestamp_s
                    ),
                ));
            }
            last_s = f.timestamp_s;
            let mut transforms = Vec::with_capacity(f.transforms.len());
            for t in &f.transforms {
                if t.name.len() > emtrack_igtl::DEVICE_NAME_SIZE {
                    return Err(bad(
                        f.index,
                        format!("{}: longer than OpenIGTLink's 20-byte device names", t.name),
                    ));
                }
                let status = status_of(t);
                let pose = match t.pose() {
                    Ok(p) => Some(p),
                    // A pose that is not valid anyway: sent without one.
                    Err(_) if status != SensorStatus::Ok => None,
                    Err(e) => return Err(bad(f.index, format!("{e}: cannot stream it as a pose"))),
                };
                transforms.push(FrameTransform {
                    device: t.name.clone(),
                    pose,
                    status,
                });
            }
            frames.push(ReplayFrame {
                t_s: f.timestamp_s - t0,
                transforms,
            });
        }
        let span_s = frames.last().map_or(0.0, |f| f.t_s);
        let period_s = if frames.len() > 1 {
            span_s / (frames.len() - 1) as f64
        } else {
            0.0
        };
        Ok(Self {
            frames,
            next: 0,
            repeat,
            pass_offset_s: 0.0,
            pass_s: span_s + period_s,
        })
    }

    /// Frames in one pass.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether the file has no frame.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
}

impl Iterator for Replay {
    type Item = ReplayFrame;

    fn next(&mut self) -> Option<ReplayFrame> {
        if self.next == self.frames.len() {
            // A pass of no duration would replay for ever without time advancing.
            if !self.repeat || self.frames.is_empty() || self.pass_s <= 0.0 {
                return None;
            }
            self.next = 0;
            self.pass_offset_s += self.pass_s;
        }
        let mut f = self.frames[self.next].clone();
        self.next += 1;
        f.t_s += self.pass_offset_s;
        Some(f)
    }
}
