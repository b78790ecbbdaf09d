//! `emtrack solve`: poses from signal matrices (docs/reference.md §3, §5.1).

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;

use anyhow::Context;
use emtrack_core::Tracker;
use emtrack_io::matrix_input::{BatchEnd, BufferedInput, MatrixBatch, no_records_note};
use emtrack_io::{MatrixReader, PoseRecord, PoseWriter};

use crate::cli_args::{Format, TrackingArgs};

/// Poses from signal matrices: nine numbers row-major per line (commas and/or blanks;
/// `#` comments), or JSON lines {"s": [[…],[…],[…]]}. A first line of names only (a
/// CSV header such as s00,s01,…) is skipped, and so is a leading UTF-8 byte order mark.
/// One output record per input record, written as it is solved; a degenerate record
/// gets an "error" field and the run goes on; a malformed line (an empty field, a line
/// over 1 MiB, …) stops the run with its line number (exit 1) after everything before
/// it was written. An input without records succeeds with a note on stderr.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub tracking: TrackingArgs,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Jsonl)]
    pub format: Format,
    /// Input file, or - for standard input.
    #[arg(default_value = "-")]
    pub input: PathBuf,
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    crate::cli_args::check_input_file(&args.input)?;
    let tracker = args.tracking.tracker()?;
    let frame = args.tracking.frame_out()?;
    let stdout = std::io::stdout().lock();
    let out = std::io::BufWriter::with_capacity(64 * 1024, stdout);
    if args.input.as_os_str() == "-" {
        let stdin = std::io::stdin().lock();
        solve_stream(
            MatrixReader::new(stdin, "<stdin>"),
            tracker,
            frame,
            out,
            args.format,
        )
    } else {
        let file = std::fs::File::open(&args.input)
            .with_context(|| format!("cannot open {}", args.input.display()))?;
        let reader = BufReader::with_capacity(64 * 1024, file);
        solve_stream(
            MatrixReader::new(reader, args.input.display().to_string()),
            tracker,
            frame,
            out,
            args.format,
        )
    }
}

/// Solves every record of `reader` onto `out`, flushing whenever the input has nothing
/// more buffered (so a live pipe sees each pose at once and a file is written in
/// blocks). Everything solved before a malformed line is written before the error.
pub fn solve_stream<R: BufRead + BufferedInput, W: Write>(
    mut reader: MatrixReader<R>,
    mut tracker: Tracker,
    frame: crate::cli_args::FrameOut,
    out: W,
    format: Format,
) -> anyhow::Result<()> {
    let mut writer = PoseWriter::new(out, format.into());
    // Records in batches for the batched closed form; same records, order and flushes.
    let mut batch = MatrixBatch::default();
    loop {
        let end = reader.read_batch(&mut batch, 256);
        let mut written = Ok(());
        tracker.solve_batch(&batch.matrices, |i, result| {
            let record = match result {
                Ok(solved) => PoseRecord::solved(&frame.solved(&solved)),
                Err(e) => PoseRecord::error(e.to_string()),
            };
            if written.is_ok() {
                written = writer.write(&record.at_line(batch.lines[i]));
            }
        });
        written?;
        match end {
            BatchEnd::Full => {}
            BatchEnd::Drained => writer.flush()?,
            BatchEnd::End => break,
            BatchEnd::Error(e) => {
                writer.flush()?;
                return Err(e.into());
            }
        }
    }
    writer.flush()?;
    if reader.records() == 0 {
        eprintln!("emtrack: {}", no_records_note(reader.source_name()));
    }
    Ok(())
}
