//! The pose sources of `serve`: the demo trajectories, a replayed recording, a file or
//! standard input of signal matrices, a capture; and the recorder attached to them.

use crate::cli_args::FrameOut;
use crate::cli_args::UsageError;
use crate::streaming::{CaptureSource, PoseStream};
use emtrack_core::pivot_motion::PivotMotion;
use emtrack_core::{GainMatrix, PoseFilter, SolveError, Solved, Tracker};
use emtrack_sim::{demo_pose, simulate};
use emtrack_stream::log_line;
use emtrack_stream::sink::Recorder;
use emtrack_stream::source::demo::DemoSource;
use emtrack_stream::source::matrices::{MatrixFile, spawn_stdin_matrices};
use emtrack_stream::source::replay::Replay;
use emtrack_stream::source::tools_demo::ToolsDemo;
use rand::{SeedableRng, rngs::StdRng};
use std::path::Path;

use super::{Args, DEFAULT_RATE_HZ, note_no_records, open_records};

/// Degenerate records: logged (the first few), not streamed.
struct Skipped {
    n: u64,
}

impl Skipped {
    fn report(&mut self, source: &str, line: u64, error: &dyn std::fmt::Display) {
        self.n += 1;
        if self.n <= 5 {
            log_line!("emtrack: {source}: line {line}: {error} (not streamed)");
        } else if self.n == 6 {
            log_line!("emtrack: {source}: further degenerate records are not reported");
        }
    }
}

/// `--record FILE`: created before the server binds (a bad name is a usage error), and
/// never one of the inputs.
pub(super) fn recorder(args: &Args) -> anyhow::Result<Option<Recorder>> {
    let Some(path) = &args.source.record else {
        return Ok(None);
    };
    let inputs = [
        &args.source.replay,
        &args.source.input,
        &args.source.capture,
    ];
    if inputs
        .iter()
        .any(|i| i.as_ref().is_some_and(|i| same_file(i, path)))
    {
        return Err(UsageError(format!(
            "--record {}: the recording would overwrite the input",
            path.display()
        ))
        .into());
    }
    Ok(Some(Recorder::create(path)?))
}

/// Whether two paths name the same file (both existing), or are equal.
pub(crate) fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    }
}

/// A recording's frames, each at its recorded time (relative to the first frame).
pub(super) fn stream_replay(replay: Replay, stream: &mut PoseStream) -> anyhow::Result<()> {
    for frame in replay {
        if stream.done() {
            break;
        }
        let Some(t_s) = stream.due(Some(frame.t_s)) else {
            break;
        };
        stream.publish_frame(&frame.transforms, t_s)?;
    }
    Ok(())
}

/// A solution through the sensor's pose filter (`--filter`): a valid pose is filtered
/// at `t_s`, an error resets the filter and stays an error.
fn filtered(
    filter: &mut PoseFilter,
    t_s: f64,
    solved: Result<Solved, SolveError>,
) -> Result<Solved, SolveError> {
    match solved {
        Ok(s) => Ok(filter.update(t_s, &s)),
        Err(e) => {
            filter.reset();
            Err(e)
        }
    }
}

/// The built-in trajectory, generated pose by pose (bounded memory for any
/// --demo-poses), again and again.
pub(super) fn stream_demo(
    args: &Args,
    mut tracker: Tracker,
    out: &FrameOut,
    stream: &mut PoseStream,
) -> anyhow::Result<()> {
    let hardware = GainMatrix::paper_simulation();
    let n = args.source.demo_poses;
    let mut rng = StdRng::seed_from_u64(args.source.seed);
    let mut demo = DemoSource::new(n, |k| {
        simulate(
            &hardware,
            &demo_pose(k as usize, n as usize),
            args.noise,
            &mut rng,
        )
    });
    let mut skipped = Skipped { n: 0 };
    let mut filter = PoseFilter::new(args.source.tracking.filter.config()?);
    while !stream.done() {
        let (record, s) = demo.next_matrix();
        let Some(t_s) = stream.due(None) else { break };
        let posed = match filtered(&mut filter, t_s, tracker.solve(&s)) {
            Ok(solved) => {
                stream.publish_with_signals(&out.pose(&solved.pose), &s, t_s);
                true
            }
            Err(e) => {
                skipped.report("demo", record, &e);
                false
            }
        };
        demo.solved(posed)?;
    }
    Ok(())
}

/// The tools demo (`emtrack_stream::source::tools_demo`), one frame per period, each
/// sensor through its own `--filter`.
pub(super) fn stream_tools(
    args: &Args,
    tracker: Tracker,
    stream: &mut PoseStream,
) -> anyhow::Result<()> {
    let rate_hz = args
        .source
        .rate_hz
        .filter(|r| *r > 0.0)
        .unwrap_or(DEFAULT_RATE_HZ);
    let mut demo = ToolsDemo::new(
        PivotMotion::demo(),
        GainMatrix::paper_simulation(),
        tracker,
        1.0 / rate_hz,
    )
    .with_filter(args.source.tracking.filter.config()?);
    let mut rng = StdRng::seed_from_u64(args.source.seed);
    let noise = args.noise;
    Ok(demo.stream(stream, |s| (noise.apply(s, &mut rng), noise.sigma_for(s)))?)
}

pub(super) fn stream_file(
    args: &Args,
    mut records: MatrixFile,
    mut tracker: Tracker,
    out: &FrameOut,
    stream: &mut PoseStream,
) -> anyhow::Result<()> {
    let path = args
        .source
        .input
        .as_ref()
        .expect("a file source has a path");
    let mut skipped = Skipped { n: 0 };
    let mut filter = PoseFilter::new(args.source.tracking.filter.config()?);
    loop {
        let mut streamed_this_pass = false;
        for item in records {
            if stream.done() {
                return Ok(());
            }
            let (line, s) = item?;
            let Some(t_s) = stream.due(None) else {
                return Ok(());
            };
            match filtered(&mut filter, t_s, tracker.solve(&s)) {
                Ok(solved) => {
                    stream.publish_with_signals(&out.pose(&solved.pose), &s, t_s);
                    streamed_this_pass = true;
                }
                Err(e) => skipped.report(&path.display().to_string(), line, &e),
            }
        }
        if !args.source.repeat || stream.done() {
            return Ok(());
        }
        // Replaying a file without a single pose would stream nothing for ever.
        if !streamed_this_pass {
            anyhow::bail!(
                "{}: --loop: no record of the file could be solved (see the first errors above)",
                path.display()
            );
        }
        records = match open_records(path)? {
            Some(records) => records,
            // Emptied between two passes.
            None => return Ok(()),
        };
    }
}

/// Standard input is read on its own thread, so that a signal is noticed while the
/// producer is silent.
pub(super) fn stream_stdin(
    mut tracker: Tracker,
    mut filter: PoseFilter,
    out: &FrameOut,
    stream: &mut PoseStream,
) -> anyhow::Result<()> {
    let rx = spawn_stdin_matrices()?;
    let mut skipped = Skipped { n: 0 };
    let mut records = 0u64;
    while !stream.done() {
        let Some(item) = stream.recv(&rx) else { break };
        let (line, s) = item?;
        records += 1;
        let Some(t_s) = stream.due(None) else { break };
        match filtered(&mut filter, t_s, tracker.solve(&s)) {
            Ok(solved) => stream.publish_with_signals(&out.pose(&solved.pose), &s, t_s),
            Err(e) => skipped.report("<stdin>", line, &e),
        }
    }
    if records == 0 && !stream.stopped() {
        note_no_records("<stdin>");
    }
    Ok(())
}

/// A capture: demodulated and tracked frame by frame on its own thread (as `track`
/// does), each pose published at its frame time. A file is paced at its frame rate (or
/// --rate-hz); standard input is taken as it comes, so a live acquisition is streamed
/// as it is recorded.
pub(super) fn stream_capture(
    name: &str,
    capture: &CaptureSource,
    stream: &mut PoseStream,
) -> anyhow::Result<()> {
    let mut skipped = Skipped { n: 0 };
    let mut frames = 0u64;
    while !stream.done() {
        let Some(frame) = stream.recv(&capture.frames) else {
            break;
        };
        let frame = frame?;
        frames += 1;
        let Some(t_s) = stream.due(Some(frame.t_s)) else {
            break;
        };
        if !stream.publish_capture_frame(&frame, t_s)? {
            let first = &frame.sensors[0].record;
            skipped.report(
                name,
                frame.frame,
                &first.error.as_deref().unwrap_or("no pose"),
            );
        }
    }
    if frames == 0 && !stream.stopped() {
        note_no_records(name);
    }
    Ok(())
}
