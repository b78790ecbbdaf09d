//! What the commands that stream poses over OpenIGTLink share (`serve`, and `track`
//! with `--igtl`): option values, signals, waiting for clients, pacing and timestamps,
//! and captures read on their own thread.
//!
//! Timestamps: stream time 0 is the moment the first pose is due, after
//! `--wait-clients` (the server's epoch is set then), so a header timestamp is the wall
//! clock time the pose was due. A paced source sends each pose when due; one that falls
//! behind (a slow machine, a stalled live input) catches up, its late poses stamped no
//! earlier than one period before they are sent, and after more than a second behind
//! it is re-timed from the present. Timestamps stay within one period of the wall clock
//! and strictly increase, across `--loop` too. Unpaced, a capture's poses carry their
//! frame times and other poses the time they were produced.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, sync_channel};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context;
use emtrack_core::Pose;

use crate::cli_args::TrackingArgs;
use crate::cmd::track::{CaptureArgs, CapturePoses, Frame};
use crate::igtl_server::{IgtlServer, PoseSink};

/// `--rate-hz R`: a finite number ≥ 0 (0: as fast as possible).
pub fn rate_value(text: &str) -> Result<f64, String> {
    let r: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a rate in Hz"))?;
    if !(r.is_finite() && r >= 0.0) {
        return Err(format!(
            "{text:?}: a rate must be a finite number ≥ 0 (0: as fast as possible)"
        ));
    }
    Ok(r)
}

/// SIGINT and SIGTERM set the returned flag, which every wait of a streaming command
/// watches (at least every 50 ms): the command stops at once and exits 0. A second
/// signal while it shuts down exits at once (status 1).
pub fn install_signal_handlers() -> anyhow::Result<Arc<AtomicBool>> {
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

/// `--wait-clients` beyond `--max-clients` would wait for ever.
pub fn check_wait_clients(
    wait_clients: usize,
    igtl: &crate::cli_args::IgtlArgs,
) -> anyhow::Result<()> {
    if wait_clients > igtl.max_clients {
        return Err(crate::cli_args::UsageError(format!(
            "--wait-clients {wait_clients}: more than --max-clients {}",
            igtl.max_clients
        ))
        .into());
    }
    Ok(())
}

/// Ends a stream: at the end of the source, clients get 2 s to receive what is queued
/// for them; after a signal, half a second.
pub fn shut_down(server: IgtlServer, stop: &AtomicBool) {
    if stop.load(Ordering::Relaxed) {
        crate::log::line_waiting(
            format_args!("emtrack: signal received, shutting down"),
            Duration::from_millis(100),
        );
        server.shutdown_with(Duration::from_millis(500));
    } else {
        server.shutdown();
    }
}

/// Longest a wait goes without looking at the stop flag.
const STOP_POLL: Duration = Duration::from_millis(50);

/// A paced source that falls behind sends its late poses at once to catch up, stamped
/// no more than one period before the present; beyond this lag it is re-timed from the
/// present instead (a stalled machine or input does not end in a burst that would
/// overflow the clients' queues).
const MAX_CATCH_UP_S: f64 = 1.0;

/// How a source is paced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pace {
    /// As fast as it comes: stamped with its own frame time (captures) or the clock.
    Unpaced,
    /// Item `k` at `k / rate` (re-timed when late).
    RateHz(f64),
    /// At the items' own frame times (captures).
    FrameTime,
}

impl Pace {
    /// The pace for `--rate-hz` (`None`: `default`; 0: unpaced).
    pub fn from_rate(rate_hz: Option<f64>, default: Pace) -> Self {
        match rate_hz {
            None => default,
            Some(r) if r > 0.0 => Self::RateHz(r),
            Some(_) => Self::Unpaced,
        }
    }
}

/// Stream time of each item, and the wait until it is due.
struct Clock {
    pace: Pace,
    /// The instant of stream time 0 and its Unix time.
    start: Option<(Instant, f64)>,
    /// Frame time of the first item (stream time 0).
    first_own_s: f64,
    /// Source time of the previous item.
    last_source_s: f64,
    /// Lateness absorbed so far (paced sources).
    shift_s: f64,
    k: u64,
}

impl Clock {
    fn new(pace: Pace) -> Self {
        Self {
            pace,
            start: None,
            first_own_s: 0.0,
            last_source_s: 0.0,
            shift_s: 0.0,
            k: 0,
        }
    }

    /// Waits until the next item is due and returns its stream time; `own_s` is its own
    /// frame time, if it has one. `None` if stopped.
    fn next(&mut self, own_s: Option<f64>, stop: &AtomicBool) -> Option<f64> {
        if stop.load(Ordering::Relaxed) {
            return None;
        }
        let (start, _) = *self.start.get_or_insert_with(|| {
            self.first_own_s = own_s.unwrap_or(0.0);
            let unix_s = SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64());
            (Instant::now(), unix_s)
        });
        let k = self.k;
        self.k += 1;
        let (source_s, period_s) = match (self.pace, own_s) {
            (Pace::RateHz(r), _) => (k as f64 / r, 1.0 / r),
            (_, Some(t)) => {
                let s = t - self.first_own_s;
                (s, s - self.last_source_s)
            }
            // No time of its own and no pace: the clock.
            (_, None) => return Some(start.elapsed().as_secs_f64()),
        };
        self.last_source_s = source_s;
        if self.pace == Pace::Unpaced {
            return Some(source_s);
        }
        let mut due_s = source_s + self.shift_s;
        let late_s = start.elapsed().as_secs_f64() - due_s;
        if late_s > MAX_CATCH_UP_S {
            self.shift_s += late_s;
            due_s += late_s;
        }
        loop {
            if stop.load(Ordering::Relaxed) {
                return None;
            }
            let now_s = start.elapsed().as_secs_f64();
            if now_s >= due_s {
                // Catching up, the pose is stamped no earlier than one period before now.
                return Some(due_s.max(now_s - period_s));
            }
            std::thread::sleep(Duration::from_secs_f64(due_s - now_s).min(STOP_POLL));
        }
    }

    fn epoch_unix_s(&self) -> Option<f64> {
        self.start.map(|(_, unix_s)| unix_s)
    }
}

/// A stream of poses to an OpenIGTLink server: pacing, timestamps, `--count`, and the
/// stop flag.
pub struct PoseStream<'a> {
    server: &'a IgtlServer,
    stop: &'a AtomicBool,
    clock: Clock,
    limit: Option<u64>,
    published: u64,
}

impl<'a> PoseStream<'a> {
    /// A stream paced by `pace` that ends after `limit` poses, if given.
    pub fn new(
        server: &'a IgtlServer,
        stop: &'a AtomicBool,
        pace: Pace,
        limit: Option<u64>,
    ) -> Self {
        Self {
            server,
            stop,
            clock: Clock::new(pace),
            limit,
            published: 0,
        }
    }

    /// Whether a signal asked to stop.
    pub fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Whether the stream is over: stopped, or `--count` poses published.
    pub fn done(&self) -> bool {
        self.stopped() || self.limit.is_some_and(|l| self.published >= l)
    }

    /// Holds until `n` clients are connected (`--wait-clients`); false if stopped.
    pub fn wait_for_clients(&self, n: usize) -> bool {
        while self.server.client_count() < n {
            if self.stopped() {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        !self.stopped()
    }

    /// Waits until the next record is due (its own frame time `own_s`, if any) and
    /// returns its stream time; `None` when stopped. The first call starts the stream's
    /// clock.
    pub fn due(&mut self, own_s: Option<f64>) -> Option<f64> {
        let first = self.clock.epoch_unix_s().is_none();
        let t_s = self.clock.next(own_s, self.stop)?;
        if first && let Some(epoch) = self.clock.epoch_unix_s() {
            self.server.set_epoch_unix_s(epoch);
        }
        Some(t_s)
    }

    /// Publishes a pose at stream time `t_s` (from [`PoseStream::due`]).
    pub fn publish(&mut self, pose: &Pose, t_s: f64) {
        self.server.publish(pose, t_s);
        self.published += 1;
    }

    /// The next item of a source read on its own thread, waiting in slices so that a
    /// signal is noticed while the source is silent; `None` when stopped or when the
    /// source has ended.
    pub fn recv<T>(&self, rx: &Receiver<T>) -> Option<T> {
        recv_or_stop(rx, self.stop)
    }
}

/// `rx.recv()` that gives up (`None`) when `stop` is set; `None` too when the sender
/// has gone.
pub fn recv_or_stop<T>(rx: &Receiver<T>, stop: &AtomicBool) -> Option<T> {
    loop {
        if stop.load(Ordering::Relaxed) {
            return None;
        }
        match rx.recv_timeout(STOP_POLL) {
            Ok(item) => return Some(item),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return None,
        }
    }
}

/// A capture demodulated and tracked on its own thread (so that a signal is noticed
/// while standard input is silent), frames handed over through a bounded queue.
pub struct CaptureSource {
    opened: Receiver<anyhow::Result<()>>,
    /// The frames, in order; an error ends them.
    pub frames: Receiver<anyhow::Result<Frame>>,
}

/// Frames read ahead of the consumer.
const FRAMES_AHEAD: usize = 64;

impl CaptureSource {
    /// Starts reading `path` (`-`: standard input). With `repeat`, the file is played
    /// again and again, frame times going on from the end of the previous pass.
    pub fn spawn(
        path: &Path,
        options: &CaptureArgs,
        tracking: &TrackingArgs,
        repeat: bool,
    ) -> anyhow::Result<Self> {
        let (opened_tx, opened) = sync_channel(1);
        let (frames_tx, frames) = sync_channel(FRAMES_AHEAD);
        let path = path.to_path_buf();
        let options = options.clone();
        let tracking = tracking.clone();
        std::thread::Builder::new()
            .name("capture".into())
            .spawn(move || read_capture(&path, &options, &tracking, repeat, &opened_tx, &frames_tx))
            .context("cannot start the capture thread")?;
        Ok(Self { opened, frames })
    }

    /// Waits (once) for the capture's header and the tracker's files to be read: true,
    /// an error, or false when stopped.
    pub fn wait_opened(&self, stop: &AtomicBool) -> anyhow::Result<bool> {
        match recv_or_stop(&self.opened, stop) {
            Some(r) => r.map(|()| true),
            None if stop.load(Ordering::Relaxed) => Ok(false),
            None => anyhow::bail!("the capture thread ended before reading the capture"),
        }
    }
}

fn read_capture(
    path: &Path,
    options: &CaptureArgs,
    tracking: &TrackingArgs,
    repeat: bool,
    opened: &SyncSender<anyhow::Result<()>>,
    frames: &SyncSender<anyhow::Result<Frame>>,
) {
    let mut poses = match CapturePoses::open(path, options, tracking) {
        Ok(p) => p,
        Err(e) => {
            let _ = opened.send(Err(e));
            return;
        }
    };
    let period_s = 1.0 / poses.frame_rate_hz();
    if opened.send(Ok(())).is_err() {
        return;
    }
    // Frame time of the start of this pass.
    let mut base_s = 0.0;
    loop {
        let mut last_s = None;
        let mut posed_this_pass = false;
        loop {
            match poses.next_frame() {
                Ok(Some(mut frame)) => {
                    last_s = Some(frame.t_s);
                    posed_this_pass |= frame.pose.is_some();
                    frame.t_s += base_s;
                    if frames.send(Ok(frame)).is_err() {
                        return;
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    let _ = frames.send(Err(e));
                    return;
                }
            }
        }
        // A pass without a frame ends the capture (replaying it would spin for ever).
        let Some(last_s) = last_s.filter(|_| repeat) else {
            return;
        };
        // So would replaying a capture none of whose frames gave a pose: it would
        // stream nothing for ever.
        if !posed_this_pass {
            let _ = frames.send(Err(anyhow::anyhow!(
                "{}: --loop: no frame of the capture gave a pose (see the first errors above)",
                path.display()
            )));
            return;
        }
        base_s += last_s + period_s;
        poses = match CapturePoses::open(path, options, tracking) {
            Ok(p) => p,
            Err(e) => {
                let _ = frames.send(Err(e));
                return;
            }
        };
    }
}
