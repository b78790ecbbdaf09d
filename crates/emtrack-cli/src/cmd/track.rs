//! `emtrack track`: poses from raw receiver samples (docs/reference.md §3, §5.3).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use emtrack_io::PoseWriter;
use emtrack_io::matrix_input::no_records_note;
use emtrack_stream::pipeline;
use emtrack_stream::sink::{MatrixWriter, Recorder};
use emtrack_stream::{IgtlServer, log_line};

use crate::capture_args::SensorsArgs;
pub use crate::capture_args::{CaptureArgs, CapturePoses, Emit, Frame, parse_receiver_channels};
use crate::cli_args::{Format, IgtlArgs, TrackingArgs, Units, listen_value};
use crate::streaming::{Pace, PoseStream, install_signal_handlers, rate_value};

/// Poses from a raw capture: a WAV file (8-, 16-, 24- or 32-bit PCM scaled by
/// --full-scale, or 32/64-bit float; a WAV streamed with a placeholder length, as
/// `arecord` writes to a pipe, is read to its end) or raw interleaved little-endian f32
/// (--raw-f32 --channels N --sample-rate HZ); `-` reads standard input, for an
/// acquisition program piping samples live. Channels 0, 1, 2 are receiver x, y, z. A frame is three slots
/// (transmitter x, y, z) of --slot-samples each, from --frame-offset on; the first
/// --settle-samples of a slot are skipped; the carrier phase need not be known. One
/// record per frame with "frame" and "t_s", written and flushed as soon as the frame is
/// complete; frames with saturated samples carry "clipped": N.
///
/// Real hardware (`emtrack excite` driving the coils): --idle-slot (frames of x, y, z and
/// an idle slot) with --sync auto finds the frames in the data and follows the clock;
/// --reference-channel N divides each slot by the transmitter current; --receiver-channels
/// A,B,C reads the receivers anywhere; --gains CAL.toml from `calibrate phase` corrects
/// the channel and slot phases; --emit matrices writes signal matrices instead of poses.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The capture: a file, or - for standard input (also given as --capture or
    /// --input).
    #[arg(
        value_name = "FILE|-",
        required_unless_present = "capture_flag",
        conflicts_with = "capture_flag"
    )]
    pub capture_arg: Option<PathBuf>,
    /// The capture, as an option (same as the positional FILE).
    #[arg(long = "capture", visible_alias = "input", value_name = "FILE|-")]
    pub capture_flag: Option<PathBuf>,
    #[command(flatten)]
    pub source: CaptureArgs,
    #[command(flatten)]
    pub tracking: TrackingArgs,
    #[command(flatten)]
    pub sensors: SensorsArgs,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Jsonl)]
    pub format: Format,
    /// Lengths of the pose records: m (r_m, position_m, position_std_m) or mm (r_mm,
    /// position_mm, position_std_mm). OpenIGTLink is always in millimetres.
    #[arg(long, value_enum, default_value_t = Units::M)]
    pub units: Units,
    /// What to write per frame: poses, or the demodulated signal matrices as JSON lines
    /// {"frame", "t_s", "s", "s_quadrature", "clipped", …} (the records `solve` reads,
    /// and with known poses `calibrate points --capture-matrices`).
    #[arg(long, value_enum, default_value_t = Emit::Poses)]
    pub emit: Emit,
    /// Also stream every pose over OpenIGTLink, listening on this address (HOST:PORT or
    /// a port on loopback), while the records are written. A capture file is then
    /// played at its own frame rate (see --rate-hz); SIGINT/SIGTERM stop at once (exit
    /// 0).
    #[arg(long, value_name = "ADDR", value_parser = listen_value)]
    pub igtl: Option<SocketAddr>,
    #[command(flatten)]
    pub igtl_options: IgtlArgs,
    /// With --igtl: hold the capture until this many clients are connected.
    #[arg(long, value_name = "N", default_value_t = 0, requires = "igtl")]
    pub wait_clients: usize,
    /// With --igtl: frames per second (0: as fast as possible). Default: a capture
    /// file's own frame rate; standard input is not paced unless given.
    #[arg(long, value_name = "HZ", value_parser = rate_value, requires = "igtl")]
    pub rate_hz: Option<f64>,
    /// Also record every frame's transforms (a single sensor as --device, named sensors
    /// as NAMEToTracker) at the frame times into a PLUS sequence file: FILE.igs.mha
    /// (MetaIO) or FILE.seq.nrrd (NRRD), written as it goes; Ctrl-C stops between two
    /// frames and leaves a valid file.
    #[arg(long, value_name = "FILE.igs.mha|FILE.seq.nrrd")]
    pub record: Option<PathBuf>,
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    let capture = args
        .capture_arg
        .as_ref()
        .or(args.capture_flag.as_ref())
        .expect("clap requires the capture");
    crate::cli_args::check_input_file(capture)?;
    if args.emit == Emit::Matrices && args.format == Format::Csv {
        return Err(crate::cli_args::UsageError(
            "--emit matrices writes JSON lines: drop --format csv".into(),
        )
        .into());
    }
    if let Some(record) = &args.record
        && crate::cmd::serve::sources::same_file(record, capture)
    {
        return Err(crate::cli_args::UsageError(format!(
            "--record {}: the recording would overwrite the capture",
            record.display()
        ))
        .into());
    }
    if args.record.is_some() && args.emit == Emit::Matrices {
        return Err(crate::cli_args::UsageError(
            "--record records poses: drop --emit matrices".into(),
        )
        .into());
    }
    let Some(addr) = args.igtl else {
        return track(args, capture);
    };
    if args.emit == Emit::Matrices {
        return Err(crate::cli_args::UsageError(
            "--emit matrices writes signal matrices, not poses: drop --igtl".into(),
        )
        .into());
    }
    let result = track_and_stream(args, capture, addr);
    // Last words (the error) come after the queued log lines, not before them.
    emtrack_stream::log::flush(Duration::from_secs(1));
    result
}

/// The pose-record writer of `--format` and `--units` on standard output.
fn pose_writer(args: &Args) -> PoseWriter<impl std::io::Write> {
    let stdout = std::io::stdout().lock();
    let out = std::io::BufWriter::with_capacity(64 * 1024, stdout);
    PoseWriter::new(out, args.format.into())
        .with_units(args.units.into())
        .with_sensor_column(args.sensors.tracker_config.is_some())
}

/// Records only: as fast as the capture is read.
fn track(args: &Args, capture: &Path) -> anyhow::Result<()> {
    let poses = CapturePoses::open_stage(
        capture,
        &args.source,
        &args.tracking,
        args.sensors.tracker_config.as_deref(),
        args.emit,
    )?;
    let mut poses = poses.into_inner();
    if args.emit == Emit::Matrices {
        let stdout = std::io::stdout().lock();
        let out = std::io::BufWriter::with_capacity(64 * 1024, stdout);
        return pipeline::emit_matrices::<_, anyhow::Error>(
            &mut poses,
            &mut MatrixWriter::new(out),
        );
    }
    let Some(path) = &args.record else {
        return pipeline::track_capture::<_, anyhow::Error>(&mut poses, &mut pose_writer(args));
    };
    let recorder = Recorder::create(path)?;
    let stop = install_signal_handlers()?;
    let frames = pipeline::track_capture_recorded::<_, anyhow::Error>(
        &mut poses,
        &mut pose_writer(args),
        recorder,
        &args.igtl_options.device,
        &stop,
    )?;
    log_line!("emtrack: recorded {frames} frames to {}", path.display());
    emtrack_stream::log::flush(Duration::from_secs(1));
    Ok(())
}

/// Records and an OpenIGTLink stream, paced and stopped as `serve` streams a capture.
fn track_and_stream(args: &Args, path: &Path, addr: SocketAddr) -> anyhow::Result<()> {
    crate::streaming::check_wait_clients(args.wait_clients, &args.igtl_options)?;
    let live = path.as_os_str() == "-";
    let stop = install_signal_handlers()?;
    // The gains, coil files and tracker configuration are checked before binding, even
    // when the capture's header is read later.
    crate::capture_args::check_stream_frame(&args.tracking, &args.sensors)?;
    crate::capture_args::check_sensors(&args.tracking, &args.source, &args.sensors)?;
    let capture =
        crate::streaming::spawn_capture(path, &args.source, &args.tracking, &args.sensors, false)?;
    // A file's header (and the gains) are checked before binding; standard input's
    // header may take a while, and a client should be able to connect meanwhile.
    if !live && !capture.wait_opened(&stop)? {
        return Ok(());
    }
    let recorder = args.record.as_deref().map(Recorder::create).transpose()?;
    let server = IgtlServer::bind(args.igtl_options.config(addr))
        .with_context(|| format!("--igtl: cannot listen on {addr}"))?;
    let mut writer = pose_writer(args);
    let result = (|| -> anyhow::Result<()> {
        if live && !capture.wait_opened(&stop)? {
            return Ok(());
        }
        let default_pace = if live { Pace::Unpaced } else { Pace::FrameTime };
        let pace = Pace::from_rate(args.rate_hz, default_pace);
        let mut stream = PoseStream::new(&server, &stop, pace, None).with_recorder(recorder);
        if !stream.wait_for_clients(args.wait_clients) {
            return Ok(());
        }
        let mut frames = 0u64;
        while let Some(frame) = stream.recv(&capture.frames) {
            let frame = frame?;
            frames += 1;
            let Some(t_s) = stream.due(Some(frame.t_s)) else {
                break;
            };
            for sensor in &frame.sensors {
                writer.write(&sensor.record)?;
            }
            writer.flush()?;
            stream.publish_capture_frame(&frame, t_s)?;
        }
        if frames == 0 && !stream.stopped() {
            let name = if live {
                "<stdin>".to_string()
            } else {
                path.display().to_string()
            };
            log_line!("emtrack: {}", no_records_note(&name));
        }
        if let Some((path, frames)) = stream.finish_recording()? {
            log_line!("emtrack: recorded {frames} frames to {path}");
        }
        Ok(())
    })();
    let flushed = writer.flush();
    crate::streaming::shut_down(server, &stop);
    result.and(flushed.map_err(Into::into))
}
