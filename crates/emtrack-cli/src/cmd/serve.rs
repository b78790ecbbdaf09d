//! `emtrack serve`: stream poses over OpenIGTLink (SPEC §6).

use std::io::BufReader;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{RecvTimeoutError, sync_channel};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use emtrack_core::{GainMatrix, Pose, Tracker};
use emtrack_io::MatrixReader;
use rand::{SeedableRng, rngs::StdRng};

use crate::cli_args::{IgtlArgs, TrackingArgs, listen_value};
use crate::cmd::track::{CaptureArgs, CapturePoses};
use crate::igtl_server::{IgtlServer, PoseSink};
use crate::sim::{Noise, demo_trajectory, simulate};

/// Stream poses over OpenIGTLink: every connected client (3D Slicer's OpenIGTLinkIF,
/// PLUS, pyigtl, …) receives a TRANSFORM per pose, rotation = the sensor's attitude Pᵀ,
/// translation in millimetres. The pose source is the built-in demo trajectory
/// (simulated with the paper's Table 1 gains and tracked, by default), a file of
/// signal matrices (--input, - for standard input), or a raw capture demodulated as by
/// `track` (--capture, - for standard input). GET_TRANS, GET_POSITION and
/// GET_STATUS are answered. Stops at the end of the source, after --count poses, or on
/// SIGINT/SIGTERM (exit 0). Connections are logged on stderr.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Address to listen on: HOST:PORT, or a port (loopback). 0.0.0.0:18944 listens on
    /// every interface; port 0 picks a free port (printed on stderr).
    #[arg(long, value_parser = listen_value, default_value = "127.0.0.1:18944")]
    pub listen: SocketAddr,
    #[command(flatten)]
    pub igtl: IgtlArgs,
    /// Signal matrices to track and stream (nine numbers per line, as for `solve`), or -
    /// for standard input (live). Without it (and without --capture): the built-in demo
    /// trajectory.
    #[arg(long, conflicts_with = "capture")]
    pub input: Option<PathBuf>,
    /// A raw capture to demodulate, track and stream (as for `track`: WAV, or raw f32
    /// with --raw-f32), or - for standard input (live). A file is paced at its own frame
    /// rate unless --rate-hz is given.
    #[arg(long, value_name = "FILE|-")]
    pub capture: Option<PathBuf>,
    #[command(flatten)]
    pub capture_options: CaptureArgs,
    #[command(flatten)]
    pub tracking: TrackingArgs,
    /// Poses per second for the demo and file sources (0: as fast as possible).
    /// Default 50; standard input is not paced unless given.
    #[arg(long)]
    pub rate_hz: Option<f64>,
    /// Play the --input file again and again (the demo source always loops).
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Stop after this many poses.
    #[arg(long)]
    pub count: Option<u64>,
    /// Hold the source until this many clients are connected.
    #[arg(long, default_value_t = 0)]
    pub wait_clients: usize,
    /// Demo source: measurement noise, SIGMA (signal units) or P% of each matrix's
    /// largest element.
    #[arg(long, value_parser = Noise::parse, default_value = "0.1%")]
    pub noise: Noise,
    /// Demo source: poses per loop of the figure-eight.
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(2..=10_000_000))]
    pub demo_poses: u64,
    /// Demo source: seed of the noise generator.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// Default pace of the demo and file sources.
const DEFAULT_RATE_HZ: f64 = 50.0;

/// SIGINT and SIGTERM set the returned flag; a second signal exits at once.
fn install_signal_handlers() -> anyhow::Result<Arc<AtomicBool>> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [SIGINT, SIGTERM] {
        // Order matters: the conditional exit is checked before the flag is set.
        signal_hook::flag::register_conditional_shutdown(sig, 1, Arc::clone(&stop))
            .context("cannot install signal handlers")?;
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("cannot install signal handlers")?;
    }
    Ok(stop)
}

/// Paces a source: frame `k` is due at `k / rate` after the start.
struct Pacer {
    start: Instant,
    period_s: Option<f64>,
    frame: u64,
}

impl Pacer {
    fn new(rate_hz: Option<f64>) -> Self {
        Self {
            start: Instant::now(),
            period_s: rate_hz.filter(|&r| r > 0.0).map(|r| 1.0 / r),
            frame: 0,
        }
    }

    /// Waits until the next frame is due (in slices, watching `stop`) and returns its
    /// frame time; `None` if stopped.
    fn next(&mut self, stop: &AtomicBool) -> Option<f64> {
        let k = self.frame;
        self.frame += 1;
        let Some(period_s) = self.period_s else {
            return (!stop.load(Ordering::Relaxed)).then(|| self.start.elapsed().as_secs_f64());
        };
        let t_s = k as f64 * period_s;
        loop {
            if stop.load(Ordering::Relaxed) {
                return None;
            }
            let now_s = self.start.elapsed().as_secs_f64();
            if now_s >= t_s {
                return Some(t_s);
            }
            std::thread::sleep(Duration::from_secs_f64((t_s - now_s).min(0.05)));
        }
    }
}

/// Counts the poses and tells when `--count` is reached.
struct Budget {
    limit: Option<u64>,
    done: u64,
}

impl Budget {
    fn exhausted(&self) -> bool {
        self.limit.is_some_and(|l| self.done >= l)
    }
}

/// Degenerate records: logged (the first few), not streamed.
struct Skipped {
    n: u64,
}

impl Skipped {
    fn report(&mut self, source: &str, line: u64, error: &dyn std::fmt::Display) {
        self.n += 1;
        if self.n <= 5 {
            eprintln!("emtrack: {source}: line {line}: {error} (not streamed)");
        } else if self.n == 6 {
            eprintln!("emtrack: {source}: further degenerate records are not reported");
        }
    }
}

pub fn run(args: &Args) -> anyhow::Result<()> {
    if let Some(r) = args.rate_hz
        && !(r.is_finite() && r >= 0.0)
    {
        bail!("--rate-hz {r}: must be a finite number ≥ 0");
    }
    let stdin = args.input.as_ref().is_some_and(|p| p.as_os_str() == "-");
    let capture_stdin = args.capture.as_ref().is_some_and(|p| p.as_os_str() == "-");
    if (stdin || capture_stdin) && args.repeat {
        bail!("--loop needs a file: standard input cannot be replayed");
    }
    let tracker = args.tracking.tracker()?;
    let stop = install_signal_handlers()?;
    let mut config = args.igtl.config(args.listen);
    // The mover's pose in the stage frame: PLUS-style `<From>To<To>` naming.
    if args.tracking.output_frame == crate::cli_args::OutputFrame::Stage
        && config.device_name == "SensorToTracker"
    {
        config.device_name = "MoverToStage".into();
    }
    let server =
        IgtlServer::bind(config).with_context(|| format!("cannot listen on {}", args.listen))?;

    while server.client_count() < args.wait_clients {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut budget = Budget {
        limit: args.count,
        done: 0,
    };
    let result = match (&args.input, &args.capture) {
        (_, Some(path)) => stream_capture(args, path, &server, &stop, &mut budget),
        (None, None) => stream_demo(args, tracker, &server, &stop, &mut budget),
        (Some(_), None) if stdin => stream_stdin(args, tracker, &server, &stop, &mut budget),
        (Some(path), None) => stream_file(args, path, tracker, &server, &stop, &mut budget),
    };
    if stop.load(Ordering::Relaxed) {
        eprintln!("emtrack: signal received, shutting down");
    }
    server.shutdown();
    result
}

fn stream_demo(
    args: &Args,
    mut tracker: Tracker,
    sink: &dyn PoseSink,
    stop: &AtomicBool,
    budget: &mut Budget,
) -> anyhow::Result<()> {
    let hardware = GainMatrix::paper_simulation();
    let path: Vec<Pose> = demo_trajectory(args.demo_poses as usize);
    let mut rng = StdRng::seed_from_u64(args.seed);
    let mut pacer = Pacer::new(Some(args.rate_hz.unwrap_or(DEFAULT_RATE_HZ)));
    let mut skipped = Skipped { n: 0 };
    let out = args.tracking.frame_out()?;
    for (k, truth) in path.iter().cycle().enumerate() {
        if budget.exhausted() {
            break;
        }
        let s = simulate(&hardware, truth, args.noise, &mut rng);
        let Some(t_s) = pacer.next(stop) else { break };
        match tracker.solve(&s) {
            Ok(solved) => {
                sink.publish(&out.pose(&solved.pose), t_s);
                budget.done += 1;
            }
            Err(e) => skipped.report("demo", k as u64 + 1, &e),
        }
    }
    Ok(())
}

fn stream_file(
    args: &Args,
    path: &PathBuf,
    mut tracker: Tracker,
    sink: &dyn PoseSink,
    stop: &AtomicBool,
    budget: &mut Budget,
) -> anyhow::Result<()> {
    let name = path.display().to_string();
    let mut pacer = Pacer::new(Some(args.rate_hz.unwrap_or(DEFAULT_RATE_HZ)));
    let mut skipped = Skipped { n: 0 };
    let out = args.tracking.frame_out()?;
    loop {
        let file = std::fs::File::open(path).with_context(|| format!("cannot open {name}"))?;
        let mut records = 0u64;
        for item in MatrixReader::new(BufReader::with_capacity(64 * 1024, file), name.clone()) {
            if budget.exhausted() {
                return Ok(());
            }
            let (line, s) = item?;
            records += 1;
            let Some(t_s) = pacer.next(stop) else {
                return Ok(());
            };
            match tracker.solve(&s) {
                Ok(solved) => {
                    sink.publish(&out.pose(&solved.pose), t_s);
                    budget.done += 1;
                }
                Err(e) => skipped.report(&name, line, &e),
            }
        }
        if records == 0 {
            bail!("{name}: no signal matrices");
        }
        if !args.repeat || budget.exhausted() || stop.load(Ordering::Relaxed) {
            return Ok(());
        }
    }
}

/// Standard input is read on its own thread, so that a signal is noticed while the
/// producer is silent.
fn stream_stdin(
    args: &Args,
    mut tracker: Tracker,
    sink: &dyn PoseSink,
    stop: &AtomicBool,
    budget: &mut Budget,
) -> anyhow::Result<()> {
    let (tx, rx) = sync_channel(256);
    std::thread::Builder::new()
        .name("stdin".into())
        .spawn(move || {
            let stdin = std::io::stdin().lock();
            for item in MatrixReader::new(stdin, "<stdin>") {
                let last = item.is_err();
                if tx.send(item).is_err() || last {
                    break;
                }
            }
        })
        .context("cannot start the input thread")?;
    let mut pacer = Pacer::new(args.rate_hz);
    let mut skipped = Skipped { n: 0 };
    let out = args.tracking.frame_out()?;
    while !budget.exhausted() {
        let item = match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(item) => item,
            Err(RecvTimeoutError::Timeout) => {
                if stop.load(Ordering::Relaxed) {
                    break;
                }
                continue;
            }
            Err(RecvTimeoutError::Disconnected) => break,
        };
        let (line, s) = item?;
        let Some(t_s) = pacer.next(stop) else { break };
        match tracker.solve(&s) {
            Ok(solved) => {
                sink.publish(&out.pose(&solved.pose), t_s);
                budget.done += 1;
            }
            Err(e) => skipped.report("<stdin>", line, &e),
        }
    }
    Ok(())
}

/// A capture: demodulated and tracked frame by frame (as `track` does), each pose
/// published with its frame time. A file is paced at its frame rate (or --rate-hz);
/// standard input is taken as it comes, so a live acquisition is streamed as it is
/// recorded.
fn stream_capture(
    args: &Args,
    path: &Path,
    sink: &dyn PoseSink,
    stop: &AtomicBool,
    budget: &mut Budget,
) -> anyhow::Result<()> {
    let live = path.as_os_str() == "-";
    let mut skipped = Skipped { n: 0 };
    loop {
        let mut poses = CapturePoses::open(path, &args.capture_options, &args.tracking)?;
        let rate = if live {
            args.rate_hz
        } else {
            Some(args.rate_hz.unwrap_or_else(|| poses.frame_rate_hz()))
        };
        let mut pacer = Pacer::new(rate);
        let mut frames = 0u64;
        while let Some(frame) = poses.next_frame()? {
            if budget.exhausted() {
                return Ok(());
            }
            frames += 1;
            if pacer.next(stop).is_none() {
                return Ok(());
            }
            match (&frame.pose, &frame.record.error) {
                (Some(pose), _) => {
                    sink.publish(pose, frame.t_s);
                    budget.done += 1;
                }
                (None, error) => skipped.report(
                    &path.display().to_string(),
                    frame.record.frame.unwrap_or(0),
                    &error.as_deref().unwrap_or("no pose"),
                ),
            }
        }
        if frames == 0 {
            bail!("{}: no complete frame", path.display());
        }
        if !args.repeat || budget.exhausted() || stop.load(Ordering::Relaxed) {
            return Ok(());
        }
    }
}
