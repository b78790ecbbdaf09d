//! The clients: accepting them, a writer thread (fed through a bounded queue) and a
//! reader thread (queries) per client, and removing them with the reason counted and
//! logged.

use std::collections::BTreeSet;
use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use emtrack_igtl::{StreamDecoder, encode};

use super::{Shared, lock};

/// A connected client: where its messages are queued.
pub(super) struct Client {
    pub(super) id: u64,
    peer: SocketAddr,
    pub(super) queue: SyncSender<Arc<[u8]>>,
    socket: TcpStream,
}

/// Threads of a client, joined at shutdown (or reaped once finished).
pub(super) struct ClientThreads {
    pub(super) socket: TcpStream,
    pub(super) writer: JoinHandle<()>,
    pub(super) reader: JoinHandle<()>,
}

/// Why a client leaves.
pub(super) enum Leave {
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

/// Whether a failed write means the peer went away (rather than stopped reading).
fn is_disconnect(e: &std::io::Error) -> bool {
    !matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    )
}

impl Shared {
    /// Removes a client (once: later calls for the same id do nothing), counts and logs
    /// why, and closes its socket (after what is queued, when the client ended its
    /// side). Returns whether it was still there.
    pub(super) fn remove(&self, id: u64, why: Leave) -> bool {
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
    pub(super) fn send_to(&self, id: u64, bytes: Arc<[u8]>) {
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
}

pub(super) fn accept_loop(s: &Arc<Shared>, listener: &TcpListener) {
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
#[allow(unsafe_code, reason = "setsockopt has no safe std counterpart")]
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
