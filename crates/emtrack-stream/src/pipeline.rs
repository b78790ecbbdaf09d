//! Whole pipelines from a source through the stage to a record sink, as `solve` and
//! `track` run them (an embedding program can run the same loops, or its own).
//!
//! The loops are generic over the caller's error type `E`, so that a write error stays
//! the `std::io::Error` it is (a closed pipe is recognized as such by the caller).

use std::io::{BufRead, Write};

use emtrack_io::matrix_input::{BatchEnd, BufferedInput, MatrixBatch, no_records_note};
use emtrack_io::{MatrixReader, PoseWriter};

use std::sync::atomic::{AtomicBool, Ordering};

use crate::log_line;
use crate::pose_stream::frame_transforms;
use crate::sink::{MatrixWriter, Recorder};
use crate::source::capture::CapturePoses;
use crate::{StreamError, TrackingStage};

/// Records solved per batch: enough for the 4-lane closed form to amortize, few
/// enough that a live pipe's pose is not held back (a batch ends when the input has
/// nothing more buffered).
const BATCH_RECORDS: usize = 256;

/// Tracks every record of `reader` with the stage's first sensor onto `writer`,
/// flushing whenever the input has nothing more buffered (so a live pipe sees each
/// pose at once and a file is written in blocks). A degenerate record gets an
/// `"error"` record; a malformed line stops the run after everything before it was
/// written. An input without records succeeds with a note on stderr.
pub fn track_matrices<R, W, E>(
    mut reader: MatrixReader<R>,
    stage: &mut TrackingStage,
    writer: &mut PoseWriter<W>,
) -> Result<(), E>
where
    R: BufRead + BufferedInput,
    W: Write,
    E: From<StreamError> + From<std::io::Error>,
{
    // Records in batches for the batched closed form; same records, order and flushes
    // (a flush whenever the input has nothing more buffered).
    let mut batch = MatrixBatch::default();
    loop {
        let end = reader.read_batch(&mut batch, BATCH_RECORDS);
        let mut written = Ok(());
        stage.solve_batch(0, &batch.matrices, |i, pose| {
            if written.is_ok() {
                // Built in place in the writer (no move of the ~0.5 kB record).
                written = pose.write_record(batch.lines[i], writer);
            }
        });
        written?;
        match end {
            BatchEnd::Full => {}
            BatchEnd::Drained => writer.flush()?,
            BatchEnd::End => break,
            BatchEnd::Error(e) => {
                writer.flush()?;
                return Err(StreamError::from(e).into());
            }
        }
    }
    writer.flush()?;
    if reader.records() == 0 {
        log_line!("emtrack: {}", no_records_note(reader.source_name()));
    }
    Ok(())
}

/// Writes every frame's records (one per sensor, in the stage's order) onto `writer`,
/// flushed after every frame of a live capture. Everything before a read error is
/// written; a capture without a frame succeeds with a note on stderr.
pub fn track_capture<W, E>(poses: &mut CapturePoses, writer: &mut PoseWriter<W>) -> Result<(), E>
where
    W: Write,
    E: From<StreamError> + From<std::io::Error>,
{
    let result = (|| -> Result<(), E> {
        while let Some(frame) = poses.next_frame()? {
            for sensor in &frame.sensors {
                writer.write(&sensor.record)?;
            }
            if poses.is_live() {
                writer.flush()?;
            }
        }
        Ok(())
    })();
    writer.flush()?;
    if result.is_ok() && poses.frames() == 0 {
        log_line!("emtrack: {}", no_records_note(poses.name()));
    }
    result
}

/// [`track_capture`] that also records every frame's transforms
/// ([`crate::pose_stream::frame_transforms`], a single unnamed sensor as `device`) at
/// the frame's time, and stops between two frames when `stop` is set (SIGINT): the
/// recording is then closed as a valid file. Returns the frames recorded.
pub fn track_capture_recorded<W, E>(
    poses: &mut CapturePoses,
    writer: &mut PoseWriter<W>,
    recorder: Recorder,
    device: &str,
    stop: &AtomicBool,
) -> Result<u64, E>
where
    W: Write,
    E: From<StreamError> + From<std::io::Error>,
{
    let mut recorder = recorder;
    let result = (|| -> Result<(), E> {
        while !stop.load(Ordering::Relaxed)
            && let Some(frame) = poses.next_frame()?
        {
            for sensor in &frame.sensors {
                writer.write(&sensor.record)?;
            }
            recorder.record(frame.frame, frame.t_s, &frame_transforms(&frame, device))?;
            if poses.is_live() {
                writer.flush()?;
            }
        }
        Ok(())
    })();
    writer.flush()?;
    let frames = recorder.finish()?;
    result?;
    if poses.frames() == 0 {
        log_line!("emtrack: {}", no_records_note(poses.name()));
    }
    Ok(frames)
}

/// [`track_capture`] for signal-matrix records (`--emit matrices`).
pub fn emit_matrices<W, E>(poses: &mut CapturePoses, writer: &mut MatrixWriter<W>) -> Result<(), E>
where
    W: Write,
    E: From<StreamError> + From<std::io::Error>,
{
    let result = (|| -> Result<(), E> {
        while let Some(frame) = poses.next_frame()? {
            for sensor in &frame.sensors {
                writer.write(&sensor.matrices)?;
            }
            if poses.is_live() {
                writer.flush()?;
            }
        }
        Ok(())
    })();
    writer.flush()?;
    if result.is_ok() && poses.frames() == 0 {
        log_line!("emtrack: {}", no_records_note(poses.name()));
    }
    result
}
