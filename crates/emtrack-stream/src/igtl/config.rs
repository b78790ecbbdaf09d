//! The server's settings and counters.

use std::net::SocketAddr;
use std::sync::atomic::AtomicU64;
use std::time::Duration;

/// Default of [`ServerConfig::max_clients`] (and of `--max-clients`).
pub const DEFAULT_MAX_CLIENTS: usize = 64;

/// How the server runs.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Address to bind (port 0: any free port; see [`IgtlServer::local_addr`](super::IgtlServer::local_addr)).
    pub listen: SocketAddr,
    /// Device name of the pose messages (at most 20 bytes).
    pub device_name: String,
    /// The device names of a frame of several transforms (tools and a reference), for
    /// the log line that says what the server streams; empty: `device_name` alone.
    pub frame_devices: Vec<String>,
    /// Header version of the stream: 1 (default) or 2 (extended header, metadata
    /// `TransformStatus`: `OK` for every pose of [`PoseSink::publish`](super::PoseSink),
    /// each transform's own status in a frame).
    pub header_version: u16,
    /// Messages queued per client before a client that does not keep up is dropped.
    pub queue_messages: usize,
    /// Largest body accepted from a client.
    pub max_incoming_body_bytes: u64,
    /// Clients served at once; further connections are refused (closed at once).
    pub max_clients: usize,
    /// A write to a client that blocks longer than this drops the client as slow.
    pub write_timeout: Duration,
    /// A message from a client must arrive whole within this time of its first byte;
    /// a client that stalls mid-message (a partial header, a trickled body) is dropped.
    /// A client that sends nothing is never timed out.
    pub message_timeout: Duration,
    /// Unix time (s) of stream time 0: header timestamps are `epoch + t_s`. `None`: the
    /// time the server started, until [`IgtlServer::set_epoch_unix_s`](super::IgtlServer::set_epoch_unix_s).
    pub epoch_unix_s: Option<f64>,
}

impl ServerConfig {
    /// Defaults for a listen address: device `SensorToTracker`, header version 1, 1024
    /// queued messages per client (20 s at 50 Hz), 1 MiB incoming bodies, 64 clients,
    /// 5 s write timeout, 5 s to finish a message.
    pub fn new(listen: SocketAddr) -> Self {
        Self {
            listen,
            device_name: "SensorToTracker".to_string(),
            frame_devices: Vec::new(),
            header_version: 1,
            queue_messages: 1024,
            max_incoming_body_bytes: 1 << 20,
            max_clients: DEFAULT_MAX_CLIENTS,
            write_timeout: Duration::from_secs(5),
            message_timeout: Duration::from_secs(5),
            epoch_unix_s: None,
        }
    }
}

/// Counters of a server's life.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServerStats {
    /// Transforms published (one per pose, one per transform of a frame).
    pub published: u64,
    /// Clients accepted.
    pub connected: u64,
    /// Clients that closed their connection (or whose connection broke).
    pub disconnected: u64,
    /// Clients dropped because they did not read: their queue was full or a write timed
    /// out.
    pub dropped_slow: u64,
    /// Clients dropped because they sent something that is not OpenIGTLink.
    pub dropped_protocol: u64,
    /// Clients dropped because a message of theirs stayed unfinished.
    pub dropped_stalled: u64,
    /// Connections refused because every client slot was taken.
    pub refused: u64,
    /// Queries answered.
    pub queries_answered: u64,
}

/// The counters, shared by the server's threads.
#[derive(Default)]
pub(super) struct Counters {
    pub(super) published: AtomicU64,
    pub(super) connected: AtomicU64,
    pub(super) disconnected: AtomicU64,
    pub(super) dropped_slow: AtomicU64,
    pub(super) dropped_protocol: AtomicU64,
    pub(super) dropped_stalled: AtomicU64,
    pub(super) refused: AtomicU64,
    pub(super) queries_answered: AtomicU64,
}
