//! Samples of a capture kept in memory around the frame being read.

use super::reader::{Capture, CaptureError};

/// Samples of a capture kept in memory around the frame being read: a window that
/// can start anywhere at or after the previous one (frame lock moves it by fractions
/// of a frame), in bounded memory.
pub(super) struct SampleWindow {
    pub(super) buf: Vec<f32>,
    /// Stream sample index of `buf[0]`.
    pub(super) start: u64,
    /// Samples held.
    held: usize,
    channels: usize,
    eof: bool,
}

impl SampleWindow {
    pub(super) fn new(channels: usize, frame_samples: usize) -> Self {
        Self {
            buf: vec![0.0; 2 * frame_samples * channels],
            start: 0,
            held: 0,
            channels,
            eof: false,
        }
    }

    /// Samples `at .. at + len` (fewer at the end of the capture); `at` must not lie
    /// before an earlier window's start.
    pub(super) fn window(
        &mut self,
        capture: &mut Capture,
        at: u64,
        len: usize,
    ) -> Result<&[f32], CaptureError> {
        let c = self.channels;
        debug_assert!(at >= self.start);
        let drop = (at.saturating_sub(self.start)).min(self.held as u64) as usize;
        self.buf.copy_within(drop * c..self.held * c, 0);
        self.held -= drop;
        self.start += drop as u64;
        // Skip samples not yet read that lie before `at`.
        while self.start < at && !self.eof {
            let n = ((at - self.start) as usize).min(self.buf.len() / c);
            let got = capture.fill(&mut self.buf[..n * c])? / c;
            self.start += got as u64;
            if got < n {
                self.eof = true;
            }
        }
        if self.buf.len() < len * c {
            self.buf.resize(len * c, 0.0);
        }
        while self.held < len && !self.eof {
            let got = capture.fill(&mut self.buf[self.held * c..len * c])? / c;
            if got < len - self.held {
                self.eof = true;
            }
            self.held += got;
        }
        let n = if self.start == at {
            self.held.min(len)
        } else {
            0
        };
        Ok(&self.buf[..n * c])
    }
}
