//! The OpenIGTLink server (docs/reference.md §5): every pose to every connected client as a
//! `TRANSFORM`, without ever blocking the pose source. A frame of several named
//! transforms ([`IgtlServer::publish_frame`]) goes out as one `TRANSFORM` per transform,
//! all with the frame's timestamp (and in header version 2 each with its own
//! `TransformStatus`).
//!
//! Threads and `std::net` only:
//!
//! * an accept thread (the listener is polled every 20 ms so that shutdown needs no
//!   wake-up trick); beyond [`ServerConfig::max_clients`] a connection is refused
//!   (closed at once, logged and counted);
//! * per client, a writer thread fed through a bounded queue (`sync_channel` with
//!   `try_send`): [`PoseSink::publish`] encodes each pose once and offers the same
//!   bytes to every queue. A queue that is full, or a write blocked for
//!   [`ServerConfig::write_timeout`], means the client has stopped reading (its kernel
//!   socket buffers are full too): that client is dropped as slow, the source and the
//!   other clients carry on;
//! * per client, a reader thread that decodes what the client sends
//!   ([`emtrack_igtl::StreamDecoder`], bodies limited to 1 MiB): `GET_TRANS`,
//!   `GET_POSITION` and `GET_STATUS` are answered, other types are ignored as the
//!   protocol says, and a stream that is not OpenIGTLink (bad header, CRC mismatch,
//!   oversized body, a message left unfinished for [`ServerConfig::message_timeout`])
//!   drops that client only. A client that only reads is legitimate and stays; a
//!   client that half-closes (ends its side) gets what is queued for it, its answers
//!   included, and is then closed.
//!
//! Diagnostics go through [`crate::log`], which never blocks. Any pose source plugs in
//! through [`PoseSink`].

mod answer;
mod clients;
mod config;
#[cfg(test)]
mod frame_tests;
mod publish;
#[cfg(test)]
mod tests;

use std::net::{Shutdown, SocketAddr, TcpListener};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use emtrack_core::{Pose, SensorStatus};
use emtrack_igtl::Timestamp;

pub use answer::{position_of, transform_of};
use clients::{Client, ClientThreads, accept_loop};
use config::Counters;
pub use config::{DEFAULT_MAX_CLIENTS, ServerConfig, ServerStats};
pub use publish::{FrameTransform, StatusChange};

/// Something that takes the tracker's poses as they are produced: the OpenIGTLink
/// server, and whatever else streams poses later.
pub trait PoseSink {
    /// Hands over one pose; `t_s` is the stream time in seconds from the stream's epoch
    /// (see [`IgtlServer::set_epoch_unix_s`]). Must not block on slow consumers.
    fn publish(&self, pose: &Pose, t_s: f64);
}

/// The latest transform of a device and the timestamp it was streamed with (for the
/// queries).
#[derive(Debug, Clone, PartialEq)]
struct Latest {
    device: String,
    pose: Option<Pose>,
    status: SensorStatus,
    stamp: Timestamp,
}

/// What the queries answer from: the latest transform of every device streamed, in
/// the order they first appeared, and the last timestamp.
#[derive(Debug, Default)]
struct LatestFrames {
    devices: Vec<Latest>,
    last_ticks: Option<u64>,
}

struct Shared {
    config: ServerConfig,
    /// Stream time 0, in 2⁻³² s since the Unix epoch (the timestamp's own units, so
    /// that `epoch + t` keeps sub-microsecond resolution).
    epoch_ticks: AtomicU64,
    clients: Mutex<Vec<Client>>,
    threads: Mutex<Vec<ClientThreads>>,
    latest: Mutex<LatestFrames>,
    stop: AtomicBool,
    next_id: AtomicU64,
    counters: Counters,
    started: Instant,
}

/// A running OpenIGTLink server. Dropping it shuts it down as [`IgtlServer::shutdown`].
pub struct IgtlServer {
    shared: Arc<Shared>,
    local_addr: SocketAddr,
    accept: Option<JoinHandle<()>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A panicking client thread must not take the server down with it.
    m.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// 2³², timestamp units per second.
const TICKS_PER_S: f64 = 4_294_967_296.0;

/// Seconds as timestamp units (negative and NaN: 0; saturating).
fn ticks_of(s: f64) -> u64 {
    // `as` saturates and maps NaN to 0.
    (s * TICKS_PER_S).round() as u64
}

fn timestamp_of(ticks: u64) -> Timestamp {
    Timestamp {
        seconds: (ticks >> 32) as u32,
        fraction: ticks as u32,
    }
}

fn now_unix_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

impl IgtlServer {
    /// Binds, logs `listening on ADDR` on stderr, and starts accepting clients.
    pub fn bind(config: ServerConfig) -> std::io::Result<Self> {
        if config.device_name.len() > emtrack_igtl::DEVICE_NAME_SIZE {
            return Err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "device name longer than 20 bytes",
            ));
        }
        crate::log::start();
        let listener = TcpListener::bind(config.listen)?;
        listener.set_nonblocking(true)?;
        let local_addr = listener.local_addr()?;
        let epoch_unix_s = config.epoch_unix_s.unwrap_or_else(now_unix_s);
        let shared = Arc::new(Shared {
            config,
            epoch_ticks: AtomicU64::new(ticks_of(epoch_unix_s)),
            clients: Mutex::new(Vec::new()),
            threads: Mutex::new(Vec::new()),
            latest: Mutex::new(LatestFrames::default()),
            stop: AtomicBool::new(false),
            next_id: AtomicU64::new(1),
            counters: Counters::default(),
            started: Instant::now(),
        });
        let scope = if local_addr.ip().is_loopback() {
            ""
        } else {
            " (not loopback: reachable from the network)"
        };
        let devices = if shared.config.frame_devices.is_empty() {
            format!("device {}", shared.config.device_name)
        } else {
            format!("devices {}", shared.config.frame_devices.join(", "))
        };
        shared.log(format_args!(
            "listening on {local_addr}{scope}, {devices}, header version {}",
            shared.config.header_version
        ));
        let s = Arc::clone(&shared);
        let accept = std::thread::Builder::new()
            .name("igtl-accept".into())
            .spawn(move || accept_loop(&s, &listener))?;
        Ok(Self {
            shared,
            local_addr,
            accept: Some(accept),
        })
    }

    /// The bound address (with the actual port when bound to port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// Sets the Unix time of stream time 0: the streaming loop calls it when the stream
    /// starts (after `--wait-clients`), so that timestamps are wall-clock times.
    pub fn set_epoch_unix_s(&self, epoch_unix_s: f64) {
        self.shared
            .epoch_ticks
            .store(ticks_of(epoch_unix_s), Ordering::Relaxed);
    }

    /// The device name of single poses ([`ServerConfig::device_name`]).
    pub fn device_name(&self) -> &str {
        &self.shared.config.device_name
    }

    /// Clients connected now.
    pub fn client_count(&self) -> usize {
        lock(&self.shared.clients).len()
    }

    /// Counters so far.
    pub fn stats(&self) -> ServerStats {
        let c = &self.shared.counters;
        ServerStats {
            published: c.published.load(Ordering::Relaxed),
            connected: c.connected.load(Ordering::Relaxed),
            disconnected: c.disconnected.load(Ordering::Relaxed),
            dropped_slow: c.dropped_slow.load(Ordering::Relaxed),
            dropped_protocol: c.dropped_protocol.load(Ordering::Relaxed),
            dropped_stalled: c.dropped_stalled.load(Ordering::Relaxed),
            refused: c.refused.load(Ordering::Relaxed),
            queries_answered: c.queries_answered.load(Ordering::Relaxed),
        }
    }

    /// Stops accepting, gives every client up to `flush` to receive what is queued for
    /// it, closes every connection, joins every thread, and logs a summary.
    pub fn shutdown_with(mut self, flush: Duration) -> ServerStats {
        self.stop(flush)
    }

    /// [`IgtlServer::shutdown_with`] two seconds.
    pub fn shutdown(self) -> ServerStats {
        self.shutdown_with(Duration::from_secs(2))
    }

    fn stop(&mut self, flush: Duration) -> ServerStats {
        let Some(accept) = self.accept.take() else {
            return self.stats();
        };
        let s = &self.shared;
        s.stop.store(true, Ordering::SeqCst);
        let _ = accept.join();
        // Dropping the queues lets each writer send what is left, then close.
        let remaining: Vec<Client> = std::mem::take(&mut *lock(&s.clients));
        let count = remaining.len();
        drop(remaining);
        let threads: Vec<ClientThreads> = std::mem::take(&mut *lock(&s.threads));
        let deadline = Instant::now() + flush;
        while Instant::now() < deadline && threads.iter().any(|t| !t.writer.is_finished()) {
            std::thread::sleep(Duration::from_millis(5));
        }
        for t in &threads {
            let _ = t.socket.shutdown(Shutdown::Both);
        }
        for t in threads {
            let _ = t.writer.join();
            let _ = t.reader.join();
        }
        let st = self.stats();
        let elapsed_s = s.started.elapsed().as_secs_f64();
        let log_dropped = match crate::log::dropped() {
            0 => String::new(),
            n => format!("; {n} log lines dropped (stderr was not being read)"),
        };
        crate::log::line_waiting(
            format_args!(
                "emtrack: igtl: stopped: {} poses in {:.2} s ({:.0} poses/s), {} clients served, {} open at \
             shutdown, {} disconnected, {} dropped as slow, {} for protocol errors, {} for \
             unfinished messages, {} refused (--max-clients {}){log_dropped}",
                st.published,
                elapsed_s,
                st.published as f64 / elapsed_s.max(1e-9),
                st.connected,
                count,
                st.disconnected,
                st.dropped_slow,
                st.dropped_protocol,
                st.dropped_stalled,
                st.refused,
                s.config.max_clients,
            ),
            Duration::from_secs(1),
        );
        st
    }
}

impl Drop for IgtlServer {
    fn drop(&mut self) {
        self.stop(Duration::from_millis(200));
    }
}
