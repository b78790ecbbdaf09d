//! `emtrack serve`: stream poses over OpenIGTLink (docs/reference.md §5).

mod raw_demo;
pub(crate) mod sources;
use sources::*;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::Context;
use emtrack_core::pivot_motion::PivotMotion;
use emtrack_core::{GainMatrix, Tracker};
use emtrack_io::matrix_input::no_records_note;
use emtrack_sim::demo::DemoReceiver;
use emtrack_stream::http::{ViewConfig, ViewServer};
use emtrack_stream::source::matrices::{MatrixFile, open_matrix_file};
use emtrack_stream::source::replay::Replay;
use emtrack_stream::source::tools_demo::ToolsDemo;
use emtrack_stream::{IgtlServer, log_line};

use crate::capture_args::{CaptureArgs, SensorsArgs};
use crate::cli_args::{IgtlArgs, TrackingArgs, UsageError, listen_value};
use crate::streaming::{
    self, CaptureSource, Pace, PoseStream, install_signal_handlers, rate_value,
};
use emtrack_sim::Noise;

/// Stream poses over OpenIGTLink: every connected client (3D Slicer's OpenIGTLinkIF,
/// PLUS, pyigtl, …) receives a TRANSFORM per pose, rotation = the sensor's attitude Pᵀ,
/// translation in millimetres. The pose source is the built-in demo trajectory
/// (simulated with the paper's Table 1 gains and tracked, by default), a file of
/// signal matrices (--input, - for standard input), or a raw capture demodulated as by
/// `track` (--capture, - for standard input). GET_TRANS, GET_POSITION and
/// GET_STATUS are answered. Stops at the end of the source, after --count poses, or on
/// SIGINT/SIGTERM (exit 0, at once, even while standard input is silent). Header
/// timestamps are wall-clock times from the moment streaming starts (after
/// --wait-clients). Connections are logged on stderr; a stderr that nobody reads never
/// stalls the stream (lines are dropped and counted instead).
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Address to listen on: HOST:PORT, or a port (loopback). 0.0.0.0:18944 listens on
    /// every interface; port 0 picks a free port (printed on stderr).
    #[arg(long, value_parser = listen_value, default_value = "127.0.0.1:18944")]
    pub listen: SocketAddr,
    /// Also serve the live view (the page of `emtrack view`) on HOST:PORT, or a port
    /// (loopback): open http://HOST:PORT/ in a browser.
    #[arg(long, value_name = "ADDR", value_parser = listen_value)]
    pub http: Option<SocketAddr>,
    #[command(flatten)]
    pub igtl: IgtlArgs,
    /// The pose source and what is done with it (shared with `emtrack view`).
    #[command(flatten)]
    pub source: SourceArgs,
    /// Hold the source until this many clients are connected (at most --max-clients).
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub wait_clients: usize,
    /// Demo source: measurement noise, SIGMA (signal units) or P% of each matrix's
    /// largest element.
    #[arg(long, value_parser = Noise::parse, default_value = "0.1%")]
    pub noise: Noise,
}

/// The pose source of `serve` and `view` and what is done with it: the built-in demo,
/// signal matrices, a raw capture or a recording; the tracking options; recording,
/// pace, looping and the frame count. One struct, so that the two commands cannot
/// drift apart.
#[derive(clap::Args, Debug, Clone)]
pub struct SourceArgs {
    /// The built-in source: figure-eight (one sensor, the default) or tools (a stylus
    /// pivoting about its tip and a reference, on channels 0–2 and 3–5:
    /// StylusToTracker, StylusToReference, StylusTipToReference, ReferenceToTracker,
    /// and STATUS on a status change).
    #[arg(long, value_enum, conflicts_with_all = ["input", "capture", "replay", "tracker_config"])]
    pub demo: Option<DemoKind>,
    /// Signal matrices to track and stream (nine numbers per line, as for `solve`), or -
    /// for standard input (live): no raw samples, so no levels or clipping on the view.
    /// Without it (and without --capture or --replay): the built-in demo.
    #[arg(long, conflicts_with = "capture")]
    pub input: Option<PathBuf>,
    /// A raw capture to demodulate, track and stream (as for `track`: WAV, or raw f32
    /// with --raw-f32), or - for standard input (live). A file is paced at its own frame
    /// rate unless --rate-hz is given.
    #[arg(long, value_name = "FILE|-")]
    pub capture: Option<PathBuf>,
    /// A recording to stream again: a PLUS sequence file (.igs.mha/.seq.mha MetaIO or
    /// .igs.nrrd/.seq.nrrd NRRD, ours or PLUS's), every frame's transforms under their
    /// names with their statuses, at the recorded timing (unless --rate-hz): poses only.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["input", "capture"])]
    pub replay: Option<PathBuf>,
    /// Record every frame streamed into a PLUS sequence file (FILE.igs.mha: MetaIO;
    /// FILE.seq.nrrd: NRRD), written as it goes: stopping at any moment (Ctrl-C
    /// included) leaves a valid file.
    #[arg(long, value_name = "FILE.igs.mha|FILE.seq.nrrd")]
    pub record: Option<PathBuf>,
    #[command(flatten)]
    pub capture_options: CaptureArgs,
    #[command(flatten)]
    pub tracking: TrackingArgs,
    #[command(flatten)]
    pub sensors: SensorsArgs,
    /// Frames per second (0: as fast as possible). Default: a capture file's own frame
    /// rate (`view`'s demo: 166.7), a recording's own timing, 50 for --input files and
    /// `serve`'s demo; standard input is not paced unless given.
    #[arg(long, value_name = "HZ", value_parser = rate_value)]
    pub rate_hz: Option<f64>,
    /// Play the --input, --capture or --replay file again and again (the demo always
    /// loops).
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Stop after this many frames (at least 1).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub count: Option<u64>,
    /// Demo: length of one loop of the figure-eight, in poses of `serve`'s demo (50 per
    /// second: 500 is 10 s; `view`'s demo takes the same 10 s).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(2..=10_000_000))]
    pub demo_poses: u64,
    /// Demo: seed of the noise generator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// `--demo`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum DemoKind {
    /// One sensor along the figure-eight.
    FigureEight,
    /// A stylus pivoting and a reference.
    Tools,
}

/// Default pace of the demo and file sources.
const DEFAULT_RATE_HZ: f64 = 50.0;

/// The records of a matrix file, its first one read; `None` when it has none.
fn open_records(path: &Path) -> anyhow::Result<Option<MatrixFile>> {
    crate::cli_args::check_input_file(path)?;
    Ok(open_matrix_file(path)?)
}

/// Nothing to stream: said on stderr, as `solve` and `track` do; not an error.
fn note_no_records(name: &str) {
    log_line!("emtrack: {}", no_records_note(name));
}

/// The pose source, checked before the server binds.
enum Source {
    Demo(Tracker),
    Tools(Tracker),
    File(Tracker, Box<MatrixFile>),
    Stdin(Tracker),
    Capture(CaptureSource),
    Replay(Replay),
}

/// Where a run streams beyond `serve`'s flags (`emtrack view`: no OpenIGTLink, and the
/// demo from raw samples).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Outputs {
    /// Listen for OpenIGTLink clients on `--listen`.
    pub igtl: bool,
    /// The demo sources simulated down to raw samples by this receiver and run through
    /// the capture chain (`None`: signal matrices, as `serve` does).
    pub raw_demo: Option<DemoReceiver>,
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    run_to(
        args,
        Outputs {
            igtl: true,
            raw_demo: None,
        },
    )
}

/// [`run`] with its outputs chosen.
pub(crate) fn run_to(args: &Args, outputs: Outputs) -> anyhow::Result<()> {
    let result = serve(args, outputs);
    // Last words (the error) come after the queued log lines, not before them.
    emtrack_stream::log::flush(Duration::from_secs(1));
    result
}

fn serve(args: &Args, outputs: Outputs) -> anyhow::Result<()> {
    streaming::check_wait_clients(args.wait_clients, &args.igtl)?;
    let stdin = args
        .source
        .input
        .as_ref()
        .is_some_and(|p| p.as_os_str() == "-");
    let capture_stdin = args
        .source
        .capture
        .as_ref()
        .is_some_and(|p| p.as_os_str() == "-");
    if (stdin || capture_stdin) && args.source.repeat {
        return Err(UsageError(
            "--loop needs a file: standard input cannot be replayed".to_string(),
        )
        .into());
    }
    if args.source.sensors.tracker_config.is_some() && args.source.capture.is_none() {
        return Err(UsageError(
            "--tracker-config needs --capture: the sensors are read from a capture's channels"
                .to_string(),
        )
        .into());
    }
    let stop = install_signal_handlers()?;
    // Every input (gains, coils, the tracker configuration, the matrix file, a capture
    // file's header) is checked before the server binds and says "listening".
    let tracker = args.source.tracking.tracker()?;
    // The filter settings, checked before binding (every source filters per sensor, at
    // the stream's or the capture's times).
    args.source
        .tracking
        .filter
        .timed_config("`serve` and `view` (records take the stream's clock)")?;
    if args.source.sensors.tracker_config.is_some() {
        crate::capture_args::check_stream_frame(&args.source.tracking, &args.source.sensors)?;
        crate::capture_args::check_sensors(
            &args.source.tracking,
            &args.source.capture_options,
            &args.source.sensors,
        )?;
    }
    let source = match (&args.source.input, &args.source.capture) {
        (_, Some(path)) => {
            let capture = streaming::spawn_capture(
                path,
                &args.source.capture_options,
                &args.source.tracking,
                &args.source.sensors,
                args.source.repeat,
            )?;
            // Standard input's header may take a while: clients can connect meanwhile.
            if !capture_stdin && !capture.wait_opened(&stop)? {
                return Ok(());
            }
            Source::Capture(capture)
        }
        (None, None) if args.source.replay.is_some() => {
            let path = args.source.replay.as_ref().expect("checked");
            crate::cli_args::check_input_file(path)?;
            let replay = Replay::open(path, args.source.repeat)?;
            if replay.is_empty() {
                note_no_records(&path.display().to_string());
                return Ok(());
            }
            Source::Replay(replay)
        }
        (None, None) if let Some(receiver) = outputs.raw_demo => {
            let kind = args.source.demo.unwrap_or(DemoKind::FigureEight);
            let capture = raw_demo::spawn(args, kind, receiver)?;
            if !capture.wait_opened(&stop)? {
                return Ok(());
            }
            Source::Capture(capture)
        }
        (None, None) if args.source.demo == Some(DemoKind::Tools) => Source::Tools(tracker),
        (None, None) => Source::Demo(tracker),
        (Some(_), None) if stdin => Source::Stdin(tracker),
        (Some(path), None) => match open_records(path)? {
            Some(records) => Source::File(tracker, Box::new(records)),
            None => {
                note_no_records(&path.display().to_string());
                return Ok(());
            }
        },
    };
    // The output frame (and the coil file's correction) is checked before binding too.
    let out = args.source.tracking.frame_out()?;
    let mut config = args.igtl.config(args.listen);
    // The mover's pose in the stage frame: PLUS-style `<From>To<To>` naming.
    if args.source.tracking.output_frame == crate::cli_args::OutputFrame::Stage
        && config.device_name == "SensorToTracker"
    {
        config.device_name = "MoverToStage".into();
    }
    config.frame_devices = match (&source, &args.source.sensors.tracker_config) {
        (Source::Tools(t), _) => ToolsDemo::new(
            PivotMotion::demo(),
            GainMatrix::paper_simulation(),
            t.clone(),
            1.0,
        )
        .device_names(),
        (_, Some(path)) => {
            emtrack_stream::ToolSet::from_config(&emtrack_io::TrackerConfig::load(path)?)
                .device_names()
        }
        _ => Vec::new(),
    };
    let recorder = recorder(args)?;
    let source_name = match (
        &source,
        &args.source.input,
        &args.source.capture,
        &args.source.replay,
    ) {
        (Source::Capture(_), None, None, _) => {
            raw_demo::name(args.source.demo.unwrap_or(DemoKind::FigureEight)).to_string()
        }
        (Source::Demo(_), ..) => "demo (signal matrices)".to_string(),
        (Source::Tools(_), ..) => "demo tools (signal matrices)".to_string(),
        (_, Some(p), ..) | (_, _, Some(p), _) | (.., Some(p)) if p.as_os_str() == "-" => {
            "<stdin>".to_string()
        }
        (_, Some(p), ..) | (_, _, Some(p), _) | (.., Some(p)) => p.display().to_string(),
        _ => "emtrack".to_string(),
    };
    let server = if outputs.igtl {
        Some(
            IgtlServer::bind(config)
                .with_context(|| format!("cannot listen on {}", args.listen))?,
        )
    } else {
        None
    };
    let view = match args.http {
        Some(addr) => {
            let mut view = ViewConfig::new(addr);
            view.title = source_name.clone();
            Some(ViewServer::bind(view).with_context(|| format!("--http {addr}"))?)
        }
        None => None,
    };
    let result = (|| {
        if let Source::Capture(c) = &source
            && capture_stdin
            && !c.wait_opened(&stop)?
        {
            return Ok(());
        }
        let default_pace = match &source {
            Source::Demo(_) | Source::Tools(_) | Source::File(..) => Pace::RateHz(DEFAULT_RATE_HZ),
            Source::Capture(_) if !capture_stdin => Pace::FrameTime,
            // Header stamps are the recorded times even when a frame goes out late.
            Source::Replay(_) => Pace::Recorded,
            Source::Capture(_) | Source::Stdin(_) => Pace::Unpaced,
        };
        let pace = Pace::from_rate(args.source.rate_hz, default_pace);
        let stream = match &server {
            Some(server) => PoseStream::new(server, &stop, pace, args.source.count),
            None => PoseStream::without_igtl(&stop, pace, args.source.count),
        };
        let mut stream = stream
            .with_recorder(recorder)
            .with_view(view.as_ref(), &source_name);
        if !stream.wait_for_clients(args.wait_clients) {
            return Ok(());
        }
        let streamed = match source {
            Source::Demo(tracker) => stream_demo(args, tracker, &out, &mut stream),
            Source::Tools(tracker) => stream_tools(args, tracker, &mut stream),
            Source::File(tracker, records) => {
                stream_file(args, *records, tracker, &out, &mut stream)
            }
            Source::Stdin(tracker) => stream_stdin(
                tracker,
                emtrack_core::PoseFilter::new(args.source.tracking.filter.config()?),
                &out,
                &mut stream,
            ),
            Source::Capture(capture) => stream_capture(&source_name, &capture, &mut stream),
            Source::Replay(replay) => stream_replay(replay, &mut stream),
        };
        let recorded = stream.finish_recording();
        streamed?;
        if let Some((path, frames)) = recorded? {
            log_line!("emtrack: recorded {frames} frames to {path}");
        }
        Ok(())
    })();
    if let Some(server) = server {
        streaming::shut_down(server, &stop);
    }
    if let Some(view) = view {
        view.shutdown();
    }
    result
}
