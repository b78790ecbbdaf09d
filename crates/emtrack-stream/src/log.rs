//! Diagnostics on stderr that never block the caller.
//!
//! A streaming program (`emtrack serve`, `track --igtl`, an embedding node) must keep
//! publishing poses when its stderr is a pipe that nobody reads: a blocked `eprintln!`
//! would hold the stderr lock and stop every thread that logs, the pose path included.
//! [`start`] therefore routes every [`log_line!`](crate::log_line) through a bounded queue drained by a dedicated thread; when the
//! queue is full the line is dropped and counted, and the count is written as soon as
//! stderr accepts lines again (and reported by the server's summary). Without
//! [`start`], [`log_line!`](crate::log_line) is `eprintln!`.

use std::io::Write;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::time::{Duration, Instant};

/// Lines held while stderr is not accepting them (a burst of connections; about
/// 25 KiB).
const QUEUE_LINES: usize = 256;

struct Logger {
    queue: SyncSender<String>,
    /// Lines queued and not yet written.
    pending: AtomicU64,
    /// Lines dropped since the last report on stderr.
    unreported: AtomicU64,
    /// Lines dropped in all.
    dropped: AtomicU64,
}

static LOGGER: OnceLock<Logger> = OnceLock::new();

/// Starts the logger thread (once; later calls do nothing).
pub fn start() {
    LOGGER.get_or_init(|| {
        let (queue, rx) = sync_channel(QUEUE_LINES);
        // Without the thread the queue fills and lines are counted as dropped, which is
        // still better than blocking the pose path.
        let _ = std::thread::Builder::new()
            .name("log".into())
            .spawn(move || drain(&rx));
        Logger {
            queue,
            pending: AtomicU64::new(0),
            unreported: AtomicU64::new(0),
            dropped: AtomicU64::new(0),
        }
    });
}

/// Writes lines to a duplicate of the stderr descriptor, so that a write blocked on a
/// full pipe holds no lock that another thread's `eprintln!` would wait for.
fn drain(rx: &Receiver<String>) {
    let mut out: Box<dyn Write> = {
        use std::os::fd::AsFd;
        match std::io::stderr().as_fd().try_clone_to_owned() {
            Ok(fd) => Box::new(std::fs::File::from(fd)),
            Err(_) => Box::new(std::io::stderr()),
        }
    };
    while let Ok(line) = rx.recv() {
        let Some(logger) = LOGGER.get() else { continue };
        let lost = logger.unreported.swap(0, Ordering::Relaxed);
        if lost > 0 {
            let _ = writeln!(
                out,
                "emtrack: {lost} log lines dropped (stderr was not being read)"
            );
        }
        // A closed stderr is not an error of the stream: the lines are lost.
        let _ = out.write_all(line.as_bytes());
        logger.pending.fetch_sub(1, Ordering::Relaxed);
    }
}

/// Logs one line (`text` without its newline): queued when the logger runs, else
/// written at once.
pub fn line(text: std::fmt::Arguments<'_>) {
    match LOGGER.get() {
        Some(logger) => {
            logger.pending.fetch_add(1, Ordering::Relaxed);
            match logger.queue.try_send(format!("{text}\n")) {
                Ok(()) => {}
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => {
                    logger.pending.fetch_sub(1, Ordering::Relaxed);
                    logger.unreported.fetch_add(1, Ordering::Relaxed);
                    logger.dropped.fetch_add(1, Ordering::Relaxed);
                }
            }
        }
        None => eprintln!("{text}"),
    }
}

/// Logs a line that matters more than the others (a summary at shutdown, off the pose
/// path): when the queue is full, waits up to `timeout` for room before dropping it.
pub fn line_waiting(text: std::fmt::Arguments<'_>, timeout: Duration) {
    let Some(logger) = LOGGER.get() else {
        eprintln!("{text}");
        return;
    };
    let deadline = Instant::now() + timeout;
    let mut line = format!("{text}\n");
    logger.pending.fetch_add(1, Ordering::Relaxed);
    loop {
        match logger.queue.try_send(line) {
            Ok(()) => return,
            Err(TrySendError::Full(back)) if Instant::now() < deadline => {
                line = back;
                std::thread::sleep(Duration::from_millis(2));
            }
            Err(_) => {
                logger.pending.fetch_sub(1, Ordering::Relaxed);
                logger.unreported.fetch_add(1, Ordering::Relaxed);
                logger.dropped.fetch_add(1, Ordering::Relaxed);
                return;
            }
        }
    }
}

/// Lines dropped so far because stderr did not keep up.
pub fn dropped() -> u64 {
    LOGGER
        .get()
        .map_or(0, |l| l.dropped.load(Ordering::Relaxed))
}

/// Waits up to `timeout` for the queued lines to be written (before the process prints
/// its last words with `eprintln!`, or exits).
pub fn flush(timeout: Duration) {
    let Some(logger) = LOGGER.get() else { return };
    let deadline = Instant::now() + timeout;
    while logger.pending.load(Ordering::Relaxed) > 0 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// `eprintln!` that never blocks once [`log::start`](crate::log::start) has run (see
/// [`crate::log`]).
#[macro_export]
macro_rules! log_line {
    ($($arg:tt)*) => {
        $crate::log::line(format_args!($($arg)*))
    };
}
