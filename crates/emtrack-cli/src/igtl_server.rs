//! The OpenIGTLink server (docs/reference.md §5): every pose to every connected client as a
//! `TRANSFORM`, without ever blocking the pose source.
//!
//! Threads and `std::net` only:
//!
//! * an accept thread (the listener is polled every 20 ms so that shutdown needs no
//!   wake-up trick); beyond [`ServerConfig::max_clients`] a connection is refused
//!   (closed at once, logged and counted);
//! * per client, a writer thread fed through a bounded queue (`sync_channel` with
//!   `try_send`): [`IgtlServer::publish`] encodes each pose once and offers the same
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

use std::collections::BTreeSet;
use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use emtrack_core::Pose;
use emtrack_igtl::{
    Message, MetadataEntry, Packet, Position, Status, StreamDecoder, Timestamp, Transform, encode,
    status_code, type_names,
};

use crate::log::log_line;

/// Something that takes the tracker's poses as they are produced: the OpenIGTLink
/// server, and whatever else streams poses later.
pub trait PoseSink {
    /// Hands over one pose; `t_s` is the stream time in seconds from the stream's epoch
    /// (see [`IgtlServer::set_epoch_unix_s`]). Must not block on slow consumers.
    fn publish(&self, pose: &Pose, t_s: f64);
}

/// Default of [`ServerConfig::max_clients`] (and of `--max-clients`).
pub const DEFAULT_MAX_CLIENTS: usize = 64;

/// How the server runs.
#[derive(Debug, Clone)]
pub struct ServerConfig {
    /// Address to bind (port 0: any free port; see [`IgtlServer::local_addr`]).
    pub listen: SocketAddr,
    /// Device name of the pose messages (at most 20 bytes).
    pub device_name: String,
    /// Header version of the stream: 1 (default) or 2 (extended header, metadata
    /// `TransformStatus = OK`).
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
    /// time the server started, until [`IgtlServer::set_epoch_unix_s`].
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
    /// Poses published.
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

#[derive(Default)]
struct Counters {
    published: AtomicU64,
    connected: AtomicU64,
    disconnected: AtomicU64,
    dropped_slow: AtomicU64,
    dropped_protocol: AtomicU64,
    dropped_stalled: AtomicU64,
    refused: AtomicU64,
    queries_answered: AtomicU64,
}

struct Client {
    id: u64,
    peer: SocketAddr,
    queue: SyncSender<Arc<[u8]>>,
    socket: TcpStream,
}

/// Threads of a client, joined at shutdown (or reaped once finished).
struct ClientThreads {
    socket: TcpStream,
    writer: JoinHandle<()>,
    reader: JoinHandle<()>,
}

/// The latest pose and the timestamp it was streamed with (for the queries).
#[derive(Clone, Copy)]
struct Latest {
    pose: Pose,
    stamp: Timestamp,
}

struct Shared {
    config: ServerConfig,
    /// Stream time 0, in 2⁻³² s since the Unix epoch (the timestamp's own units, so
    /// that `epoch + t` keeps sub-microsecond resolution).
    epoch_ticks: AtomicU64,
    clients: Mutex<Vec<Client>>,
    threads: Mutex<Vec<ClientThreads>>,
    latest: Mutex<Option<Latest>>,
    stop: AtomicBool,
    next_id: AtomicU64,
    counters: Counters,
    started: Instant,
}

/// Why a client leaves.
enum Leave {
    /// The client ended its side: what is queued is still sent, then the connection
    /// is closed.
    Closed,
    /// The connection broke (reset, broken pipe).
    Broken(std::io::Error),
    /// Not reading: a write timed out.
    WriteTimedOut,
    /// Not reading: its queue is full.
    QueueFull,
    Protocol(emtrack_igtl::DecodeError),
    /// A message left unfinished for this long.
    Stalled(Duration),
    Internal,
}

/// A running OpenIGTLink server. Dropping it shuts it down as [`IgtlServer::shutdown`].
pub struct IgtlServer {
    shared: Arc<Shared>,
    #[allow(dead_code, reason = "read by local_addr()")]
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

/// Whether a failed write means the peer went away (rather than stopped reading).
fn is_disconnect(e: &std::io::Error) -> bool {
    !matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    )
}

/// The `TRANSFORM` of a pose: rotation `Pᵀ` (the attitude, sensor to transmitter) and
/// translation `1000·p` (millimetres).
///
/// # Reference
/// docs/reference.md §1 and §6; OpenIGTLink `transform.md` (column order, millimetres).
pub fn transform_of(pose: &Pose) -> Transform {
    let attitude = pose.transmitter_from_sensor();
    let m = attitude.matrix();
    let r = [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ];
    let p = pose.position_m * 1000.0;
    Transform::from_rotation_translation(r, [p.x, p.y, p.z])
}

/// The `POSITION` of a pose: `1000·p` and the attitude quaternion `Pᵀ` in the
/// protocol's order `ox, oy, oz, w`.
///
/// # Reference
/// docs/reference.md §1; OpenIGTLink `position.md`.
pub fn position_of(pose: &Pose) -> Position {
    let [w, x, y, z] = pose.quat_wxyz();
    let p = pose.position_m * 1000.0;
    Position {
        position_mm: [p.x as f32, p.y as f32, p.z as f32],
        quaternion_xyzw: [x as f32, y as f32, z as f32, w as f32],
    }
}

impl Shared {
    fn log(&self, text: std::fmt::Arguments<'_>) {
        log_line!("emtrack: igtl: {text}");
    }

    /// A data packet of ours in header version `version`; in version 2 a TRANSFORM
    /// carries the metadata `TransformStatus = OK`.
    fn packet(&self, message: Message, stamp: Timestamp, version: u16) -> Packet {
        let mut p = Packet::new(&self.config.device_name, message)
            .with_version(version)
            .with_timestamp(stamp);
        if version >= 2 && matches!(p.message, Message::Transform(_)) {
            p.metadata = vec![MetadataEntry::text("TransformStatus", "OK")];
        }
        p
    }

    /// Removes a client (once: later calls for the same id do nothing), counts and logs
    /// why, and closes its socket (after what is queued, when the client ended its
    /// side). Returns whether it was still there.
    fn remove(&self, id: u64, why: Leave) -> bool {
        let client = {
            let mut clients = lock(&self.clients);
            match clients.iter().position(|c| c.id == id) {
                Some(i) => clients.swap_remove(i),
                None => return false,
            }
        };
        if !matches!(why, Leave::Closed) {
            let _ = client.socket.shutdown(Shutdown::Both);
        }
        // Dropping the client's queue ends its writer once the queue is sent.
        let peer = client.peer;
        let c = &self.counters;
        match why {
            Leave::Closed => {
                c.disconnected.fetch_add(1, Ordering::Relaxed);
                self.log(format_args!("client {id} ({peer}) disconnected"))
            }
            Leave::Broken(e) => {
                c.disconnected.fetch_add(1, Ordering::Relaxed);
                self.log(format_args!("client {id} ({peer}) disconnected: {e}"))
            }
            Leave::WriteTimedOut => {
                c.dropped_slow.fetch_add(1, Ordering::Relaxed);
                self.log(format_args!(
                    "client {id} ({peer}) dropped as slow: not reading (a write blocked for {:?})",
                    self.config.write_timeout
                ))
            }
            Leave::QueueFull => {
                c.dropped_slow.fetch_add(1, Ordering::Relaxed);
                self.log(format_args!(
                    "client {id} ({peer}) dropped as slow: not reading ({} messages queued)",
                    self.config.queue_messages
                ))
            }
            Leave::Internal => self.log(format_args!("client {id} ({peer}) closed")),
            Leave::Protocol(e) => {
                c.dropped_protocol.fetch_add(1, Ordering::Relaxed);
                self.log(format_args!(
                    "client {id} ({peer}) dropped: not OpenIGTLink: {e}"
                ))
            }
            Leave::Stalled(after) => {
                c.dropped_stalled.fetch_add(1, Ordering::Relaxed);
                self.log(format_args!(
                    "client {id} ({peer}) dropped: a message left unfinished for {after:?}"
                ))
            }
        }
        true
    }

    /// Queues bytes for one client; a full queue drops it.
    fn send_to(&self, id: u64, bytes: Arc<[u8]>) {
        let full = {
            let clients = lock(&self.clients);
            match clients.iter().find(|c| c.id == id) {
                Some(c) => matches!(c.queue.try_send(bytes), Err(TrySendError::Full(_))),
                None => false,
            }
        };
        if full {
            self.remove(id, Leave::QueueFull);
        }
    }

    /// The answer to a query, per OpenIGTLink `query.md`: a message of the asked type
    /// with the query's device name; an empty device name asks for any device; a null
    /// body when there is no such data.
    fn answer(&self, query: &Packet) -> Option<Packet> {
        let ours = query.device_name.is_empty() || query.device_name == self.config.device_name;
        let latest = *lock(&self.latest);
        let (data_type, reply) = match query.message {
            Message::GetTransform => (
                type_names::TRANSFORM,
                latest.map(|l| (Message::Transform(transform_of(&l.pose)), l.stamp)),
            ),
            Message::GetPosition => (
                type_names::POSITION,
                latest.map(|l| (Message::Position(position_of(&l.pose)), l.stamp)),
            ),
            Message::GetStatus => {
                let published = self.counters.published.load(Ordering::Relaxed);
                let status = if latest.is_some() {
                    Status::new(
                        status_code::OK,
                        "OK",
                        &format!("emtrack: {published} poses streamed"),
                    )
                } else {
                    Status::new(status_code::NOT_READY, "NotReady", "emtrack: no pose yet")
                };
                let stamp = latest.map_or_else(
                    || timestamp_of(self.epoch_ticks.load(Ordering::Relaxed)),
                    |l| l.stamp,
                );
                (type_names::STATUS, Some((Message::Status(status), stamp)))
            }
            _ => return None,
        };
        let version = query.version;
        Some(match reply {
            Some((message, stamp)) if ours => self.packet(message, stamp, version),
            _ => {
                let name = if ours {
                    self.config.device_name.as_str()
                } else {
                    query.device_name.as_str()
                };
                Packet::new(
                    name,
                    Message::Empty {
                        type_name: data_type.to_string(),
                    },
                )
                .with_version(version)
            }
        })
    }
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
            latest: Mutex::new(None),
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
        shared.log(format_args!(
            "listening on {local_addr}{scope}, device {}, header version {}",
            shared.config.device_name, shared.config.header_version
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
    #[allow(
        dead_code,
        reason = "for embedding front ends and the tests; serve logs it"
    )]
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

impl PoseSink for IgtlServer {
    fn publish(&self, pose: &Pose, t_s: f64) {
        let s = &self.shared;
        let stamp = {
            let mut latest = lock(&s.latest);
            let epoch = s.epoch_ticks.load(Ordering::Relaxed);
            let mut ticks = epoch.saturating_add(ticks_of(t_s));
            // Strictly increasing even for two poses within one clock tick (an unpaced
            // source stamped with the clock).
            if let Some(prev) = latest.as_ref() {
                let prev_ticks =
                    (u64::from(prev.stamp.seconds) << 32) | u64::from(prev.stamp.fraction);
                ticks = ticks.max(prev_ticks.saturating_add(1));
            }
            let stamp = timestamp_of(ticks);
            *latest = Some(Latest { pose: *pose, stamp });
            stamp
        };
        s.counters.published.fetch_add(1, Ordering::Relaxed);
        let packet = s.packet(
            Message::Transform(transform_of(pose)),
            stamp,
            s.config.header_version,
        );
        let bytes: Arc<[u8]> = match encode(&packet) {
            Ok(b) => b.into(),
            // The device name was checked at bind; nothing else can fail.
            Err(e) => {
                s.log(format_args!("cannot encode pose: {e}"));
                return;
            }
        };
        let mut full = Vec::new();
        {
            let clients = lock(&s.clients);
            for c in clients.iter() {
                if let Err(TrySendError::Full(_)) = c.queue.try_send(Arc::clone(&bytes)) {
                    full.push(c.id);
                }
            }
        }
        for id in full {
            s.remove(id, Leave::QueueFull);
        }
    }
}

fn accept_loop(s: &Arc<Shared>, listener: &TcpListener) {
    while !s.stop.load(Ordering::SeqCst) {
        match listener.accept() {
            Ok((stream, peer)) => {
                if let Err(e) = start_client(s, stream, peer) {
                    s.log(format_args!("cannot serve {peer}: {e}"));
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                reap_finished(s);
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => {
                // Out of file descriptors and the like: wait, then try again.
                s.log(format_args!("accept failed: {e}"));
                std::thread::sleep(Duration::from_millis(100));
            }
        }
    }
}

/// Joins the threads of clients that are gone.
fn reap_finished(s: &Shared) {
    let mut threads = lock(&s.threads);
    let mut i = 0;
    while i < threads.len() {
        if threads[i].writer.is_finished() && threads[i].reader.is_finished() {
            let t = threads.swap_remove(i);
            let _ = t.writer.join();
            let _ = t.reader.join();
        } else {
            i += 1;
        }
    }
}

fn start_client(s: &Arc<Shared>, stream: TcpStream, peer: SocketAddr) -> std::io::Result<()> {
    stream.set_nonblocking(false)?;
    if lock(&s.clients).len() >= s.config.max_clients {
        s.counters.refused.fetch_add(1, Ordering::Relaxed);
        s.log(format_args!(
            "refused {peer}: already {} clients (--max-clients)",
            s.config.max_clients
        ));
        let _ = stream.shutdown(Shutdown::Both);
        return Ok(());
    }
    let _ = stream.set_nodelay(true);
    limit_send_buffer(&stream, SEND_BUFFER_BYTES);
    stream.set_write_timeout(Some(s.config.write_timeout))?;
    let id = s.next_id.fetch_add(1, Ordering::Relaxed);
    let (queue, rx) = sync_channel::<Arc<[u8]>>(s.config.queue_messages.max(1));
    let writer_stream = stream.try_clone()?;
    let reader_stream = stream.try_clone()?;
    let socket = stream.try_clone()?;
    // Registered before the threads start, so that a pose published from now on is
    // queued for this client.
    lock(&s.clients).push(Client {
        id,
        peer,
        queue,
        socket: stream,
    });
    s.counters.connected.fetch_add(1, Ordering::Relaxed);
    s.log(format_args!("client {id} ({peer}) connected"));
    let sw = Arc::clone(s);
    let writer = std::thread::Builder::new()
        .name(format!("igtl-write-{id}"))
        .spawn(move || writer_loop(&sw, id, writer_stream, &rx));
    let sr = Arc::clone(s);
    let reader = std::thread::Builder::new()
        .name(format!("igtl-read-{id}"))
        .spawn(move || reader_loop(&sr, id, reader_stream));
    match (writer, reader) {
        (Ok(writer), Ok(reader)) => {
            lock(&s.threads).push(ClientThreads {
                socket,
                writer,
                reader,
            });
            Ok(())
        }
        (writer, reader) => {
            // Closing the queue and the socket ends whichever thread did start.
            s.remove(id, Leave::Internal);
            for handle in [writer.ok(), reader.ok()].into_iter().flatten() {
                let _ = handle.join();
            }
            Err(std::io::Error::other("cannot start the client's threads"))
        }
    }
}

/// Kernel send buffer of a client socket. Left to autotuning, Linux lets it grow to
/// 4 MiB per client: 40 000 poses (13 minutes at 50 Hz) that a client that never reads
/// absorbs before its writes block and it is dropped as slow. 64 KiB (600 poses, more
/// than a second at the fastest paced rates, of slack for a client that reads) bounds
/// what such a client costs here. What it costs beyond that is its own receive buffer,
/// which its kernel may grow (Linux: up to `net.ipv4.tcp_rmem`'s maximum, 6 MiB by
/// default): at 50 Hz it keeps its slot for minutes, at kilohertz rates for seconds;
/// nothing on the sending side can tell a client that reads from one whose kernel
/// buffers.
const SEND_BUFFER_BYTES: i32 = 64 * 1024;

#[cfg(unix)]
fn limit_send_buffer(stream: &TcpStream, bytes: i32) {
    use std::os::fd::AsRawFd;
    let value: libc::c_int = bytes;
    // SAFETY: the descriptor is an open socket, borrowed from `stream` for the call;
    // the option value is a c_int and its size is passed with it.
    let _ = unsafe {
        libc::setsockopt(
            stream.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_SNDBUF,
            (&raw const value).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
}

#[cfg(not(unix))]
fn limit_send_buffer(_stream: &TcpStream, _bytes: i32) {}

/// Sends queued messages, several per system call when they have piled up. Ends when
/// the queue is closed (client removed or server stopping) or a write fails.
fn writer_loop(s: &Shared, id: u64, mut stream: TcpStream, rx: &Receiver<Arc<[u8]>>) {
    let mut batch: Vec<u8> = Vec::with_capacity(64 * 1024);
    while let Ok(first) = rx.recv() {
        batch.clear();
        batch.extend_from_slice(&first);
        while batch.len() < 60 * 1024 {
            match rx.try_recv() {
                Ok(more) => batch.extend_from_slice(&more),
                Err(_) => break,
            }
        }
        if let Err(e) = stream.write_all(&batch) {
            let why = if is_disconnect(&e) {
                Leave::Broken(e)
            } else {
                Leave::WriteTimedOut
            };
            s.remove(id, why);
            let _ = stream.shutdown(Shutdown::Both);
            return;
        }
    }
    // Everything queued was sent: end the stream cleanly.
    let _ = stream.flush();
    let _ = stream.shutdown(Shutdown::Write);
}

/// Reads and answers what the client sends. A message must arrive whole within
/// `message_timeout` of its first byte; a client that sends nothing is not timed out.
fn reader_loop(s: &Shared, id: u64, mut stream: TcpStream) {
    let mut decoder = StreamDecoder::new(s.config.max_incoming_body_bytes);
    let mut buf = [0u8; 4096];
    let mut ignored: BTreeSet<String> = BTreeSet::new();
    // When the unfinished message in the decoder started to arrive.
    let mut partial_since: Option<Instant> = None;
    loop {
        // Wait for the rest of an unfinished message no longer than its deadline.
        let timeout = partial_since.map(|t0| {
            s.config
                .message_timeout
                .saturating_sub(t0.elapsed())
                .max(Duration::from_millis(1))
        });
        if stream.set_read_timeout(timeout).is_err() {
            s.remove(id, Leave::Internal);
            return;
        }
        let n = match stream.read(&mut buf) {
            Ok(0) => {
                // The client ended its side; it may still be reading (it sent a query
                // and waits for the answer): what is queued is sent before closing.
                s.remove(id, Leave::Closed);
                return;
            }
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                0
            }
            Err(e) => {
                s.remove(id, Leave::Broken(e));
                return;
            }
        };
        decoder.push(&buf[..n]);
        let mut completed = false;
        loop {
            match decoder.next_packet() {
                Ok(Some(packet)) => {
                    completed = true;
                    match s.answer(&packet) {
                        Some(reply) => {
                            if let Ok(bytes) = encode(&reply) {
                                s.counters.queries_answered.fetch_add(1, Ordering::Relaxed);
                                s.send_to(id, bytes.into());
                            }
                        }
                        None => {
                            let t = packet.message.type_name();
                            if ignored.len() < 32 && !ignored.contains(t) {
                                ignored.insert(t.to_string());
                                s.log(format_args!("client {id}: ignoring {t} messages"));
                            }
                        }
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    s.remove(id, Leave::Protocol(e));
                    return;
                }
            }
        }
        // A message that completed restarts the clock for the one after it.
        partial_since = match (decoder.buffered_len(), partial_since) {
            (0, _) => None,
            (_, Some(t0)) if !completed => Some(t0),
            _ => Some(Instant::now()),
        };
        if let Some(t0) = partial_since
            && t0.elapsed() >= s.config.message_timeout
        {
            s.remove(id, Leave::Stalled(t0.elapsed()));
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use emtrack_core::{EulerAngles, SphericalPosition};
    use emtrack_igtl::decode;

    fn pose() -> Pose {
        Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.3, 30.0, 45.0),
            EulerAngles::from_degrees(10.0, 30.0, 45.0),
        )
    }

    fn loopback() -> ServerConfig {
        ServerConfig::new("127.0.0.1:0".parse().unwrap())
    }

    fn read_packet(stream: &mut TcpStream) -> Packet {
        let mut d = StreamDecoder::new(1 << 16);
        let mut buf = [0u8; 512];
        loop {
            if let Some(p) = d.next_packet().unwrap() {
                return p;
            }
            let n = stream.read(&mut buf).unwrap();
            assert!(n > 0, "server closed the connection");
            d.push(&buf[..n]);
        }
    }

    fn wait_for(mut f: impl FnMut() -> bool) {
        let deadline = Instant::now() + Duration::from_secs(10);
        while !f() {
            assert!(Instant::now() < deadline, "timed out");
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    #[test]
    fn transform_is_the_attitude_in_millimetres() {
        let p = pose();
        let t = transform_of(&p);
        let pt = p.sensor_from_transmitter.matrix().transpose();
        let r = t.rotation();
        for i in 0..3 {
            for j in 0..3 {
                assert!((f64::from(r[i][j]) - pt[(i, j)]).abs() < 1e-7);
            }
        }
        let mm = t.translation_mm();
        for (i, v) in mm.iter().enumerate() {
            assert!((f64::from(*v) - 1000.0 * p.position_m[i]).abs() < 1e-4);
        }
        // Columns first on the wire: R11 R21 R31 = first column of Pᵀ = first row of P.
        assert!((f64::from(t.matrix[1]) - p.sensor_from_transmitter[(0, 1)]).abs() < 1e-7);
        let q = position_of(&p);
        let [w, x, ..] = p.quat_wxyz();
        assert_eq!(q.quaternion_xyzw[3], w as f32);
        assert_eq!(q.quaternion_xyzw[0], x as f32);
    }

    #[test]
    fn queries_are_answered() {
        let server = IgtlServer::bind(loopback()).unwrap();
        let mut c = TcpStream::connect(server.local_addr()).unwrap();
        c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        wait_for(|| server.client_count() == 1);
        // Before any pose: status "not ready", an empty TRANSFORM.
        c.write_all(&encode(&Packet::new("", Message::GetStatus)).unwrap())
            .unwrap();
        match read_packet(&mut c).message {
            Message::Status(st) => assert_eq!(st.code, status_code::NOT_READY),
            m => panic!("{m:?}"),
        }
        c.write_all(&encode(&Packet::new("", Message::GetTransform)).unwrap())
            .unwrap();
        let p = read_packet(&mut c);
        assert_eq!(p.device_name, "SensorToTracker");
        assert!(matches!(p.message, Message::Empty { .. }));
        server.publish(&pose(), 0.25);
        let streamed = read_packet(&mut c);
        assert!(matches!(streamed.message, Message::Transform(_)));
        // GET_TRANS of our device or of any device: the latest pose. Of another: empty.
        for (name, want_data) in [("", true), ("SensorToTracker", true), ("Other", false)] {
            c.write_all(&encode(&Packet::new(name, Message::GetTransform)).unwrap())
                .unwrap();
            let p = read_packet(&mut c);
            match p.message {
                Message::Transform(t) => {
                    assert!(want_data);
                    assert_eq!(t, transform_of(&pose()));
                    assert_eq!(p.timestamp, streamed.timestamp);
                }
                Message::Empty { type_name } => {
                    assert!(!want_data);
                    assert_eq!(type_name, "TRANSFORM");
                    assert_eq!(p.device_name, "Other");
                }
                m => panic!("{m:?}"),
            }
        }
        // GET_STATUS in header version 2 is answered in version 2.
        c.write_all(&encode(&Packet::new("", Message::GetStatus).with_version(2)).unwrap())
            .unwrap();
        let p = read_packet(&mut c);
        assert_eq!(p.version, 2);
        match p.message {
            Message::Status(st) => assert_eq!((st.code, st.error_name.as_str()), (1, "OK")),
            m => panic!("{m:?}"),
        }
        c.write_all(&encode(&Packet::new("", Message::GetPosition)).unwrap())
            .unwrap();
        match read_packet(&mut c).message {
            Message::Position(q) => assert_eq!(q, position_of(&pose())),
            m => panic!("{m:?}"),
        }
        // Unknown types are ignored: the connection stays and the stream goes on.
        let unknown = Packet::new(
            "x",
            Message::Unknown {
                type_name: "STRING".into(),
                body: vec![0, 3, 0, 1, b'a'],
            },
        );
        c.write_all(&encode(&unknown).unwrap()).unwrap();
        server.publish(&pose(), 0.5);
        assert!(matches!(read_packet(&mut c).message, Message::Transform(_)));
        let stats = server.shutdown();
        assert_eq!(stats.queries_answered, 7);
        assert_eq!(stats.dropped_protocol, 0);
        // The server closed the stream after the last message.
        let mut rest = Vec::new();
        c.read_to_end(&mut rest).unwrap();
        assert!(rest.is_empty());
    }

    #[test]
    fn garbage_drops_only_that_client() {
        let server = IgtlServer::bind(loopback()).unwrap();
        let mut good = TcpStream::connect(server.local_addr()).unwrap();
        good.set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let mut bad = TcpStream::connect(server.local_addr()).unwrap();
        bad.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        wait_for(|| server.client_count() == 2);
        bad.write_all(
            b"GET / HTTP/1.1\r\nHost: localhost:18944\r\n\r\nxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx",
        )
        .unwrap();
        wait_for(|| server.stats().dropped_protocol == 1);
        let mut rest = Vec::new();
        // Closed by the server (EOF or reset).
        let _ = bad.read_to_end(&mut rest);
        server.publish(&pose(), 0.0);
        assert!(matches!(
            read_packet(&mut good).message,
            Message::Transform(_)
        ));
        assert_eq!(server.client_count(), 1);
        // A valid header with a wrong CRC drops the client too.
        let mut bad_crc = TcpStream::connect(server.local_addr()).unwrap();
        wait_for(|| server.client_count() == 2);
        let mut bytes =
            encode(&Packet::new("", Message::Status(Status::new(1, "OK", "")))).unwrap();
        let last = bytes.len() - 2;
        bytes[last] ^= 0x55;
        bad_crc.write_all(&bytes).unwrap();
        wait_for(|| server.stats().dropped_protocol == 2);
        server.publish(&pose(), 0.1);
        assert!(matches!(
            read_packet(&mut good).message,
            Message::Transform(_)
        ));
    }

    #[test]
    fn a_silent_client_is_dropped_and_never_blocks_the_source_or_the_others() {
        let mut config = loopback();
        // 1024 messages = 64 ms of slack for the reading client at 16 kHz, so that a
        // busy machine (CI runs test binaries in parallel) does not starve it into a drop.
        config.queue_messages = 1024;
        let server = IgtlServer::bind(config).unwrap();
        let _silent = TcpStream::connect(server.local_addr()).unwrap();
        let mut reading = TcpStream::connect(server.local_addr()).unwrap();
        reading
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        wait_for(|| server.client_count() == 2);
        let reader = std::thread::spawn(move || {
            let mut d = StreamDecoder::new(1 << 16);
            let mut buf = vec![0u8; 64 * 1024];
            let mut n = 0u64;
            loop {
                match reading.read(&mut buf) {
                    Ok(0) | Err(_) => return n,
                    Ok(k) => d.push(&buf[..k]),
                }
                while let Some(p) = d.next_packet().unwrap() {
                    assert!(matches!(p.message, Message::Transform(_)));
                    n += 1;
                }
            }
        });
        // Bursts of 16 poses every millisecond (16 kHz), 106 bytes each, until the
        // silent client's socket buffers and queue are full.
        let start = Instant::now();
        let mut n = 0u64;
        let mut longest_publish = Duration::ZERO;
        while server.stats().dropped_slow == 0 && n < 400_000 {
            for _ in 0..16 {
                let t0 = Instant::now();
                server.publish(&pose(), n as f64 * 1e-3);
                longest_publish = longest_publish.max(t0.elapsed());
                n += 1;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        for _ in 0..1000 {
            server.publish(&pose(), n as f64 * 1e-3);
            n += 1;
        }
        let elapsed = start.elapsed();
        assert_eq!(server.stats().dropped_slow, 1, "after {n} poses");
        assert_eq!(server.client_count(), 1, "the reading client stays");
        // Publishing never waited for a client.
        assert!(
            longest_publish < Duration::from_millis(100),
            "{longest_publish:?}"
        );
        let stats = server.shutdown();
        assert_eq!(stats.published, n);
        let received = reader.join().unwrap();
        assert_eq!(received, n, "the reading client lost poses");
        eprintln!(
            "silent client dropped after {n} poses ({:.1} MB) in {elapsed:?}; longest publish \
             {longest_publish:?}",
            n as f64 * 106e-6
        );
    }

    #[test]
    fn issue10_a_message_left_unfinished_is_timed_out_but_a_pure_reader_stays() {
        let mut config = loopback();
        config.message_timeout = Duration::from_millis(300);
        let server = IgtlServer::bind(config).unwrap();
        let mut reader = TcpStream::connect(server.local_addr()).unwrap();
        reader
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let query = encode(&Packet::new("", Message::GetStatus)).unwrap();
        let mut partial = TcpStream::connect(server.local_addr()).unwrap();
        let mut trickle = TcpStream::connect(server.local_addr()).unwrap();
        wait_for(|| server.client_count() == 3);
        partial.write_all(&query[..20]).unwrap();
        // One byte every 100 ms: progress, but the message is not whole in 300 ms.
        for b in &query[..12] {
            if trickle.write_all(std::slice::from_ref(b)).is_err() {
                break;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        wait_for(|| server.stats().dropped_stalled == 2);
        // The client that only reads has sent nothing for over a second: it stays.
        assert_eq!(server.client_count(), 1);
        server.publish(&pose(), 0.0);
        assert!(matches!(
            read_packet(&mut reader).message,
            Message::Transform(_)
        ));
        let stats = server.shutdown();
        assert_eq!((stats.dropped_protocol, stats.dropped_slow), (0, 0));
    }

    #[test]
    fn issue10_a_query_then_a_half_close_gets_its_answer() {
        let server = IgtlServer::bind(loopback()).unwrap();
        for _ in 0..20 {
            let mut c = TcpStream::connect(server.local_addr()).unwrap();
            c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
            c.write_all(&encode(&Packet::new("", Message::GetStatus)).unwrap())
                .unwrap();
            c.shutdown(Shutdown::Write).unwrap();
            assert!(matches!(read_packet(&mut c).message, Message::Status(_)));
            // Then the server closes: the end of the stream, not a reset.
            let mut rest = Vec::new();
            c.read_to_end(&mut rest).unwrap();
            assert!(rest.is_empty());
        }
        wait_for(|| server.stats().disconnected == 20);
        let stats = server.shutdown();
        assert_eq!(stats.queries_answered, 20);
        assert_eq!(stats.dropped_slow, 0, "a client that leaves is not slow");
    }

    #[test]
    fn issue10_refused_clients_are_counted_and_timestamps_strictly_increase() {
        let mut config = loopback();
        config.max_clients = 1;
        config.epoch_unix_s = Some(1_700_000_000.0);
        let server = IgtlServer::bind(config).unwrap();
        let mut first = TcpStream::connect(server.local_addr()).unwrap();
        first
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        wait_for(|| server.client_count() == 1);
        let mut second = TcpStream::connect(server.local_addr()).unwrap();
        second
            .set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let mut rest = Vec::new();
        let _ = second.read_to_end(&mut rest);
        assert!(rest.is_empty());
        wait_for(|| server.stats().refused == 1);
        // Three poses within one tick of the clock (an unpaced source): three stamps.
        server.set_epoch_unix_s(1_800_000_000.0);
        for _ in 0..3 {
            server.publish(&pose(), 1.0);
        }
        let mut d = StreamDecoder::new(1 << 16);
        let mut stamps = Vec::new();
        let mut buf = [0u8; 512];
        while stamps.len() < 3 {
            match d.next_packet().unwrap() {
                Some(p) => stamps.push(p.timestamp),
                None => {
                    let n = first.read(&mut buf).unwrap();
                    assert!(n > 0);
                    d.push(&buf[..n]);
                }
            }
        }
        assert_eq!(stamps[0], Timestamp::from_unix_s(1_800_000_001.0));
        assert!(stamps[0] < stamps[1] && stamps[1] < stamps[2], "{stamps:?}");
    }

    #[test]
    fn version_2_stream_carries_transform_status() {
        let mut config = loopback();
        config.header_version = 2;
        config.device_name = "Probe".into();
        config.epoch_unix_s = Some(1_700_000_000.0);
        let server = IgtlServer::bind(config).unwrap();
        let mut c = TcpStream::connect(server.local_addr()).unwrap();
        c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        wait_for(|| server.client_count() == 1);
        server.publish(&pose(), 2.5);
        let p = read_packet(&mut c);
        assert_eq!(p.version, 2);
        assert_eq!(p.device_name, "Probe");
        assert_eq!(p.metadata_value("TransformStatus"), Some("OK"));
        assert_eq!(p.timestamp, Timestamp::from_unix_s(1_700_000_002.5));
        let bytes = encode(&p).unwrap();
        assert_eq!(decode(&bytes).unwrap().0, p);
    }
}
