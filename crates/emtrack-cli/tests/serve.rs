//! `emtrack serve` end to end on loopback (docs/reference.md §5): a load test with several clients
//! (CRC-checking readers, a silent one, one sending garbage, one sending unknown
//! messages and a query) under attack (oversize headers, never-reading sockets, partial
//! headers, churn, half-closes), with the delivered rate measured; and the command's
//! exits.
//!
//! The clients here parse the wire format themselves and check the CRC with the `crc`
//! crate directly, independently of `emtrack-igtl`.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const CRC: crc::Crc<u64> = crc::Crc::<u64>::new(&crc::CRC_64_ECMA_182);

/// Figures are only meaningful one at a time on a small machine.
static SERIAL: Mutex<()> = Mutex::new(());

struct Server {
    child: Child,
    addr: SocketAddr,
    log: Arc<Mutex<Vec<String>>>,
    pump: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    fn start(args: &[&str]) -> Self {
        let mut child = Command::new(env!("CARGO_BIN_EXE_emtrack"))
            .args(["serve", "--listen", "127.0.0.1:0"])
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stderr = child.stderr.take().unwrap();
        let log = Arc::new(Mutex::new(Vec::new()));
        let (tx, rx) = std::sync::mpsc::channel();
        let lines = Arc::clone(&log);
        let pump = std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                if let Some(rest) = line.split("listening on ").nth(1) {
                    let addr = rest.split([',', ' ']).next().unwrap_or("").to_string();
                    let _ = tx.send(addr);
                }
                lines.lock().unwrap().push(line);
            }
        });
        let addr = rx
            .recv_timeout(Duration::from_secs(20))
            .expect("server did not print its address")
            .parse()
            .unwrap();
        Self {
            child,
            addr,
            log,
            pump: Some(pump),
        }
    }

    /// Waits for the exit (killing after `timeout`) and returns the status code.
    fn wait(&mut self, timeout: Duration) -> Option<i32> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                if let Some(p) = self.pump.take() {
                    let _ = p.join();
                }
                return status.code();
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                let _ = self.child.wait();
                panic!("server did not exit; log:\n{}", self.log_text());
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn log_text(&self) -> String {
        self.log.lock().unwrap().join("\n")
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// One decoded message, checked: header version 1, CRC-64/ECMA-182 of the body.
struct Msg {
    type_name: String,
    device: String,
    timestamp: u64,
    body: Vec<u8>,
}

fn read_msg(stream: &mut impl Read) -> Option<Msg> {
    let mut h = [0u8; 58];
    stream.read_exact(&mut h).ok()?;
    let version = u16::from_be_bytes([h[0], h[1]]);
    assert_eq!(version, 1, "header version");
    let name = |b: &[u8]| {
        let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
        String::from_utf8(b[..end].to_vec()).unwrap()
    };
    let body_size = u64::from_be_bytes(h[42..50].try_into().unwrap());
    assert!(body_size < 4096, "body size {body_size}");
    let mut body = vec![0u8; body_size as usize];
    stream.read_exact(&mut body).ok()?;
    let crc = u64::from_be_bytes(h[50..58].try_into().unwrap());
    assert_eq!(CRC.checksum(&body), crc, "CRC of the body");
    Some(Msg {
        type_name: name(&h[2..14]),
        device: name(&h[14..34]),
        timestamp: u64::from_be_bytes(h[34..42].try_into().unwrap()),
        body,
    })
}

/// Checks a TRANSFORM body: a rotation (columns first) and a translation in mm.
fn check_transform(body: &[u8]) {
    assert_eq!(body.len(), 48);
    let f: Vec<f64> = body
        .chunks_exact(4)
        .map(|c| f64::from(f32::from_be_bytes(c.try_into().unwrap())))
        .collect();
    let col = |j: usize| [f[3 * j], f[3 * j + 1], f[3 * j + 2]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    for i in 0..3 {
        for j in 0..3 {
            let want = if i == j { 1.0 } else { 0.0 };
            assert!((dot(col(i), col(j)) - want).abs() < 1e-5, "not a rotation");
        }
    }
    let t = [f[9], f[10], f[11]];
    let r_mm = dot(t, t).sqrt();
    // The demo figure-eight: 0.16 m ≤ x ≤ 0.44 m, in millimetres here.
    assert!(t[0] > 100.0 && r_mm < 600.0, "translation {t:?} mm");
}

#[derive(Debug, Default)]
struct Received {
    transforms: u64,
    statuses: Vec<u16>,
    first: Option<Instant>,
    last: Option<Instant>,
    /// Per TRANSFORM: its header timestamp and the wall-clock time it was read (Unix s).
    stamps: Vec<(f64, f64)>,
}

/// An OpenIGTLink timestamp (32.32 fixed point) in Unix seconds.
fn unix_s_of(timestamp: u64) -> f64 {
    (timestamp >> 32) as f64 + (timestamp & 0xFFFF_FFFF) as f64 / 4_294_967_296.0
}

fn now_unix_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

impl Received {
    /// Checks that every timestamp was the wall-clock time within `tolerance_s`: never
    /// after the pose was read (it is stamped before it is sent), and not long before
    /// (the server stamps within one frame of sending; the rest is delivery on a busy
    /// machine).
    fn assert_wall_clock(&self, tolerance_s: f64) {
        for (k, &(stamp, read)) in self.stamps.iter().enumerate() {
            assert!(
                stamp <= read + 0.002 && read - stamp < tolerance_s,
                "pose {k}: stamped {stamp:.4}, read at {read:.4} ({:+.4} s)",
                stamp - read
            );
        }
    }
}

impl Received {
    fn rate_hz(&self) -> f64 {
        match (self.first, self.last) {
            (Some(a), Some(b)) if b > a => (self.transforms - 1) as f64 / (b - a).as_secs_f64(),
            _ => 0.0,
        }
    }
}

/// Reads until the server closes the stream, checking every message.
fn read_all(stream: &mut TcpStream) -> Received {
    let mut r = BufReader::with_capacity(64 * 1024, stream);
    let mut got = Received::default();
    let mut last_ts = 0;
    while let Some(m) = read_msg(&mut r) {
        match m.type_name.as_str() {
            "TRANSFORM" => {
                assert_eq!(m.device, "SensorToTracker");
                check_transform(&m.body);
                assert!(m.timestamp > last_ts, "timestamps strictly increase");
                last_ts = m.timestamp;
                got.stamps.push((unix_s_of(m.timestamp), now_unix_s()));
                let now = Instant::now();
                got.first.get_or_insert(now);
                got.last = Some(now);
                got.transforms += 1;
            }
            "STATUS" => got
                .statuses
                .push(u16::from_be_bytes([m.body[0], m.body[1]])),
            other => panic!("unexpected {other}"),
        }
    }
    got
}

fn message(type_name: &str, device: &str, body: &[u8]) -> Vec<u8> {
    let mut h = [0u8; 58];
    h[1] = 1;
    h[2..2 + type_name.len()].copy_from_slice(type_name.as_bytes());
    h[14..14 + device.len()].copy_from_slice(device.as_bytes());
    h[42..50].copy_from_slice(&(body.len() as u64).to_be_bytes());
    h[50..58].copy_from_slice(&CRC.checksum(body).to_be_bytes());
    let mut m = h.to_vec();
    m.extend_from_slice(body);
    m
}

fn connect(addr: SocketAddr) -> TcpStream {
    let s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    s
}

#[test]
fn load_test_good_silent_garbage_and_unknown_clients() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    const POSES: u64 = 20_000;
    const RATE_HZ: u64 = 5_000;
    let mut server = Server::start(&[
        "--rate-hz",
        &RATE_HZ.to_string(),
        "--count",
        &POSES.to_string(),
        "--wait-clients",
        "5",
        // 0.8 s of slack at 5 kHz: the reading clients share two busy cores with CI.
        "--client-queue",
        "4096",
    ]);
    let addr = server.addr;
    let started = Instant::now();
    let good: Vec<_> = (0..2)
        .map(|_| {
            let mut s = connect(addr);
            std::thread::spawn(move || read_all(&mut s))
        })
        .collect();
    // Sends an unknown message type and a GET_STATUS, then reads like the good ones.
    let polite = {
        let mut s = connect(addr);
        std::thread::spawn(move || {
            s.write_all(&message("STRING", "Note", &[0, 3, 0, 2, b'h', b'i']))
                .unwrap();
            s.write_all(&message("GET_STATUS", "", &[])).unwrap();
            read_all(&mut s)
        })
    };
    // Never reads.
    let silent = connect(addr);
    // Waits for the stream to start, then sends bytes that are not OpenIGTLink.
    let garbage = {
        let mut s = connect(addr);
        std::thread::spawn(move || {
            let first = read_msg(&mut s).expect("a first message");
            assert_eq!(first.type_name, "TRANSFORM");
            let mut x = 0x2545_F491_4F6C_DD1Du64;
            let junk: Vec<u8> = (0..4096)
                .map(|_| {
                    x ^= x << 13;
                    x ^= x >> 7;
                    x ^= x << 17;
                    x as u8
                })
                .collect();
            let sent_at = Instant::now();
            let _ = s.write_all(&junk);
            // The server closes this connection; drain until then.
            let mut buf = [0u8; 4096];
            while matches!(s.read(&mut buf), Ok(n) if n > 0) {}
            sent_at.elapsed()
        })
    };
    // Once the stream runs: an oversize header, never-reading sockets, connections that
    // send a partial header and then nothing (and never read), clients that come and go,
    // a query followed by a half-close. Held until the stream ends.
    let attackers = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(300));
        let mut held = Vec::new();
        let mut oversize = connect(addr);
        let mut header = message("IMAGE", "Huge", &[]);
        header[42..50].copy_from_slice(&(1u64 << 40).to_be_bytes());
        oversize.write_all(&header).unwrap();
        held.push(oversize);
        for _ in 0..8 {
            held.push(connect(addr));
        }
        for _ in 0..3 {
            let mut s = connect(addr);
            s.write_all(&message("GET_TRANS", "", &[])[..30]).unwrap();
            held.push(s);
        }
        for _ in 0..200 {
            drop(connect(addr));
        }
        let mut half = connect(addr);
        half.write_all(&message("GET_STATUS", "", &[])).unwrap();
        half.shutdown(std::net::Shutdown::Write).unwrap();
        let mut answered = false;
        while let Some(m) = read_msg(&mut half) {
            answered |= m.type_name == "STATUS";
        }
        (held, answered)
    });
    let good: Vec<Received> = good.into_iter().map(|t| t.join().unwrap()).collect();
    let polite = polite.join().unwrap();
    let garbage_closed_after = garbage.join().unwrap();
    let (held, half_close_answered) = attackers.join().unwrap();
    let code = server.wait(Duration::from_secs(60));
    let wall_s = started.elapsed().as_secs_f64();
    drop((silent, held));
    let log = server.log_text();
    assert_eq!(code, Some(0), "{log}");
    assert!(half_close_answered, "{log}");
    assert!(
        log.contains("body of 1099511627776 bytes exceeds the limit"),
        "{log}"
    );
    for g in &good {
        assert_eq!(g.transforms, POSES, "a good client lost poses:\n{log}");
    }
    assert_eq!(polite.transforms, POSES, "{log}");
    assert_eq!(polite.statuses.len(), 1, "{log}");
    assert!(log.contains("ignoring STRING messages"), "{log}");
    assert!(log.contains("dropped: not OpenIGTLink"), "{log}");
    assert!(garbage_closed_after < Duration::from_secs(5));
    let silent_dropped = log.contains("dropped as slow");
    let server_line = log
        .lines()
        .find(|l| l.contains("stopped:"))
        .unwrap_or("")
        .to_string();
    eprintln!(
        "load test: {POSES} poses at {RATE_HZ} Hz to 3 reading clients (+1 silent, +1 garbage, \
         closed after {garbage_closed_after:?}); received {:?} poses/s per reading client; \
         silent client dropped: {silent_dropped}; wall {wall_s:.1} s\n  server: {server_line}",
        good.iter()
            .chain([&polite])
            .map(|g| g.rate_hz().round())
            .collect::<Vec<_>>()
    );
}

#[test]
fn unpaced_throughput_to_three_clients() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    const POSES: u64 = 30_000;
    let mut server = Server::start(&[
        "--rate-hz",
        "0",
        "--count",
        &POSES.to_string(),
        "--wait-clients",
        "3",
        // Room for the whole run: no client is dropped for falling behind a burst.
        "--client-queue",
        &POSES.to_string(),
    ]);
    let clients: Vec<_> = (0..3)
        .map(|_| {
            let mut s = connect(server.addr);
            std::thread::spawn(move || read_all(&mut s))
        })
        .collect();
    let got: Vec<Received> = clients.into_iter().map(|t| t.join().unwrap()).collect();
    let code = server.wait(Duration::from_secs(60));
    let log = server.log_text();
    assert_eq!(code, Some(0), "{log}");
    for g in &got {
        assert_eq!(g.transforms, POSES, "{log}");
    }
    let server_line = log.lines().find(|l| l.contains("stopped:")).unwrap_or("");
    eprintln!(
        "unpaced: {POSES} poses to 3 clients, received {:?} poses/s per client\n  server: \
         {server_line}",
        got.iter().map(|g| g.rate_hz().round()).collect::<Vec<_>>()
    );
}

#[test]
fn sigterm_and_sigint_stop_cleanly() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for signal in ["-TERM", "-INT"] {
        let mut server = Server::start(&["--rate-hz", "200"]);
        let mut c = connect(server.addr);
        assert_eq!(read_msg(&mut c).unwrap().type_name, "TRANSFORM");
        let pid = server.child.id().to_string();
        let status = Command::new("kill").args([signal, &pid]).status().unwrap();
        assert!(status.success());
        assert_eq!(server.wait(Duration::from_secs(20)), Some(0), "{signal}");
        let log = server.log_text();
        assert!(log.contains("signal received"), "{log}");
        assert!(log.contains("stopped:"), "{log}");
        // The client's stream ends cleanly after the last whole message.
        while let Some(m) = read_msg(&mut c) {
            assert_eq!(m.type_name, "TRANSFORM");
        }
    }
}

#[test]
fn usage_and_input_errors() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_emtrack"))
            .arg("serve")
            .args(args)
            .output()
            .unwrap()
    };
    let o = run(&["--device", "ABCDEFGHIJKLMNOPQRSTUVWXYZ"]);
    assert_eq!(o.status.code(), Some(2));
    let o = run(&["--igtl-version", "3"]);
    assert_eq!(o.status.code(), Some(2));
    let o = run(&["--listen", "not an address"]);
    assert_eq!(o.status.code(), Some(2));
    let dir = std::env::temp_dir().join(format!("emtrack-serve-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.txt");
    std::fs::write(&bad, "1 2 3\n").unwrap();
    let o = run(&[
        "--listen",
        "127.0.0.1:0",
        "--input",
        bad.to_str().unwrap(),
        "--rate-hz",
        "0",
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.txt: line 1: expected 9 numbers"), "{err}");
    // Options that cannot go together are a usage error.
    let o = run(&["--listen", "127.0.0.1:0", "--input", "-", "--loop"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn stdin_source_streams_solved_matrices() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let sim = Command::new(env!("CARGO_BIN_EXE_emtrack"))
        .args(["simulate", "--count", "40"])
        .output()
        .unwrap();
    assert!(sim.status.success());
    let mut child = Command::new(env!("CARGO_BIN_EXE_emtrack"))
        .args([
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--input",
            "-",
            "--wait-clients",
            "1",
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let mut lines = BufReader::new(stderr).lines();
    let addr: SocketAddr = loop {
        let line = lines.next().expect("address line").unwrap();
        if let Some(rest) = line.split("listening on ").nth(1) {
            break rest.split([',', ' ']).next().unwrap().parse().unwrap();
        }
    };
    let drain = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>());
    let mut c = connect(addr);
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(&sim.stdout).unwrap();
    drop(stdin); // end of the live input: the server finishes
    let got = read_all(&mut c);
    assert_eq!(got.transforms, 40);
    assert!(child.wait().unwrap().success());
    let log = drain.join().unwrap().join("\n");
    assert!(log.contains("stopped: 40 poses"), "{log}");
}

/// Starts `emtrack ARGS` with piped stdin and stdout, returns the child, the OpenIGTLink
/// address it printed on stderr, and a thread collecting the rest of stderr; waits for
/// `clients` connections (as logged) after connecting them with `connect_clients`.
fn spawn_with_address(args: &[&str]) -> (Child, SocketAddr, std::sync::mpsc::Receiver<String>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_emtrack"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let addr: SocketAddr = loop {
        let line = rx
            .recv_timeout(Duration::from_secs(20))
            .expect("address line");
        if let Some(rest) = line.split("listening on ").nth(1) {
            break rest.split([',', ' ']).next().unwrap().parse().unwrap();
        }
    };
    (child, addr, rx)
}

fn wait_for_log(rx: &std::sync::mpsc::Receiver<String>, needle: &str) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while Instant::now() < deadline {
        if let Ok(line) = rx.recv_timeout(Duration::from_millis(100))
            && line.contains(needle)
        {
            return;
        }
    }
    panic!("no log line containing {needle:?}");
}

fn capture_bytes(frames: &str) -> Vec<u8> {
    let dir = std::env::temp_dir().join(format!("emtrack-serve-cap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("cap-{frames}.wav"));
    let o = Command::new(env!("CARGO_BIN_EXE_emtrack"))
        .args([
            "simulate",
            "--capture",
            path.to_str().unwrap(),
            "--count",
            frames,
            "--noise",
            "0.01%",
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::read(&path).unwrap()
}

#[test]
fn issue6_track_igtl_records_and_streams_at_once() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let wav = capture_bytes("40");
    let (mut child, addr, log) =
        spawn_with_address(&["track", "--capture", "-", "--igtl", "127.0.0.1:0"]);
    let mut c = connect(addr);
    wait_for_log(&log, "connected");
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || {
        stdin.write_all(&wav).unwrap();
    });
    let mut stdout = child.stdout.take().unwrap();
    let records = std::thread::spawn(move || {
        let mut text = String::new();
        stdout.read_to_string(&mut text).unwrap();
        text
    });
    let got = read_all(&mut c);
    writer.join().unwrap();
    assert!(child.wait().unwrap().success());
    let text = records.join().unwrap();
    assert_eq!(text.lines().count(), 40, "one record per frame");
    assert!(
        text.lines()
            .all(|l| l.contains("\"frame\"") && l.contains("\"r_m\""))
    );
    assert_eq!(got.transforms, 40, "every pose streamed");
}

#[test]
fn issue6_serve_capture_streams_a_capture_file() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let wav = capture_bytes("30");
    let dir = std::env::temp_dir().join(format!("emtrack-serve-cap-{}", std::process::id()));
    let path = dir.join("serve-input.wav");
    std::fs::write(&path, &wav).unwrap();
    let mut server = Server::start(&[
        "--capture",
        path.to_str().unwrap(),
        "--rate-hz",
        "0",
        "--wait-clients",
        "1",
    ]);
    let mut c = connect(server.addr);
    let got = read_all(&mut c);
    assert_eq!(
        server.wait(Duration::from_secs(30)),
        Some(0),
        "{}",
        server.log_text()
    );
    assert_eq!(got.transforms, 30, "{}", server.log_text());
    // Live from standard input too.
    let (mut child, addr, log) =
        spawn_with_address(&["serve", "--listen", "127.0.0.1:0", "--capture", "-"]);
    let mut c = connect(addr);
    wait_for_log(&log, "connected");
    let mut stdin = child.stdin.take().unwrap();
    stdin.write_all(&wav).unwrap();
    drop(stdin);
    let got = read_all(&mut c);
    assert!(child.wait().unwrap().success());
    assert_eq!(got.transforms, 30);
}

/// `emtrack ARGS` with its stderr on a pipe: returns the child, the OpenIGTLink address
/// from the first line, and the rest of stderr *unread* (the caller decides whether
/// anybody ever reads it).
fn spawn_reading_only_the_address(
    args: &[&str],
) -> (Child, SocketAddr, BufReader<std::process::ChildStderr>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_emtrack"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    stderr.read_line(&mut line).unwrap();
    let addr = line
        .split("listening on ")
        .nth(1)
        .and_then(|rest| rest.split([',', ' ']).next())
        .unwrap_or_else(|| panic!("no address in {line:?}"))
        .parse()
        .unwrap();
    (child, addr, stderr)
}

fn wait_exit(child: &mut Child, timeout: Duration) -> Option<i32> {
    let deadline = Instant::now() + timeout;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status.code();
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("emtrack did not exit within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Issue 10 item 1: with stderr on a pipe that nobody reads, thousands of connects and
/// disconnects (far more log than the pipe holds) must not stop the stream; the lines
/// that could not be written are counted, and reported once stderr is read again.
#[test]
fn issue10_unread_stderr_never_blocks_the_stream() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    const POSES: u64 = 6_000;
    let (mut child, addr, mut stderr) = spawn_reading_only_the_address(&[
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--rate-hz",
        "1000",
        "--count",
        &POSES.to_string(),
        "--wait-clients",
        "1",
    ]);
    // A stream that stalls for 5 s ends this client's reading.
    let mut reader = connect(addr);
    reader
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
    let reading = std::thread::spawn(move || read_all(&mut reader));
    // Clients that connect and leave (half of them after unknown messages and bytes
    // that are not OpenIGTLink), ~200 bytes of log each, for the first 4 s of the
    // stream: several times what the pipe (64 KiB) and the log queue hold.
    let (mut clients, mut failed) = (0u64, 0u64);
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(4) {
        match TcpStream::connect(addr) {
            Ok(mut c) => {
                if clients % 2 == 0 {
                    let _ = c.write_all(&message("NOTE", "Churn", b"hello"));
                    let _ = c.write_all(&message("MEMO", "Churn", b"again"));
                    let _ = c.write_all(&[0xA5; 58]);
                }
                clients += 1;
            }
            Err(_) => failed += 1,
        }
    }
    // Every pose arrives while stderr is still unread.
    let got = reading.join().unwrap();
    // Now read stderr again: the queued lines come out, then the count of the lost ones.
    let log = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = stderr.read_to_string(&mut text);
        text
    });
    let code = wait_exit(&mut child, Duration::from_secs(60));
    let log = log.join().unwrap();
    assert_eq!(code, Some(0));
    assert_eq!(got.transforms, POSES, "the reading client lost poses");
    assert!(log.contains("log lines dropped"), "{log}");
    let summary = log.lines().find(|l| l.contains("stopped:")).unwrap_or("");
    assert!(summary.contains("log lines dropped"), "{summary}");
    eprintln!("{clients} clients came and went ({failed} connects failed); {summary}");
}

/// Issue 10 item 5: SIGINT and SIGTERM stop a streaming command at once with exit 0
/// while its standard input is open and silent (`sleep 30 | emtrack serve --capture -`),
/// for every way of streaming standard input.
#[test]
fn issue10_a_signal_stops_streaming_at_once_while_stdin_is_idle() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let commands: [&[&str]; 4] = [
        &[
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--capture",
            "-",
            "--raw-f32",
        ],
        &["serve", "--listen", "127.0.0.1:0", "--capture", "-"],
        &["serve", "--listen", "127.0.0.1:0", "--input", "-"],
        &[
            "track",
            "--capture",
            "-",
            "--raw-f32",
            "--igtl",
            "127.0.0.1:0",
        ],
    ];
    for args in commands {
        for signal in ["-INT", "-TERM"] {
            let (mut child, addr, log) = spawn_with_address(args);
            // A client connected, the input open and silent.
            let _client = connect(addr);
            wait_for_log(&log, "connected");
            let _stdin = child.stdin.take().unwrap();
            let sent = Instant::now();
            let pid = child.id().to_string();
            assert!(
                Command::new("kill")
                    .args([signal, &pid])
                    .status()
                    .unwrap()
                    .success()
            );
            let code = wait_exit(&mut child, Duration::from_secs(10));
            let took = sent.elapsed();
            assert_eq!(code, Some(0), "{args:?} {signal}");
            assert!(took < Duration::from_secs(2), "{args:?} {signal}: {took:?}");
        }
    }
}

/// Issue 10 item 6: `--loop` goes on in time (it used to restart the frame time at
/// every pass, stepping timestamps back), and every timestamp is the wall-clock time.
#[test]
fn issue10_loop_timestamps_increase_and_follow_the_wall_clock() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let wav = capture_bytes("10");
    let dir = std::env::temp_dir().join(format!("emtrack-serve-cap-{}", std::process::id()));
    let path = dir.join("loop.wav");
    std::fs::write(&path, &wav).unwrap();
    let mut server = Server::start(&[
        "--capture",
        path.to_str().unwrap(),
        "--loop",
        "--count",
        "45",
        "--wait-clients",
        "1",
    ]);
    let mut c = connect(server.addr);
    let got = read_all(&mut c);
    assert_eq!(server.wait(Duration::from_secs(30)), Some(0));
    assert_eq!(got.transforms, 45, "{}", server.log_text());
    // read_all checked that they strictly increase. Frames of 6 ms: 45 in 0.27 s.
    let span = got.stamps[44].0 - got.stamps[0].0;
    assert!((span - 44.0 * 0.006).abs() < 1e-4, "{span}");
    got.assert_wall_clock(0.25);
}

/// Issue 10 item 6: `--wait-clients` does not stamp poses with the time the server
/// bound (seconds before the stream started); `serve` and `track --igtl`.
#[test]
fn issue10_wait_clients_stamps_poses_with_the_wall_clock() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut server = Server::start(&["--rate-hz", "50", "--count", "25", "--wait-clients", "2"]);
    let mut first = connect(server.addr);
    let first = std::thread::spawn(move || read_all(&mut first));
    std::thread::sleep(Duration::from_millis(1500));
    let mut second = connect(server.addr);
    let second = read_all(&mut second);
    let first = first.join().unwrap();
    assert_eq!(server.wait(Duration::from_secs(30)), Some(0));
    for got in [&first, &second] {
        assert_eq!(got.transforms, 25);
        got.assert_wall_clock(0.25);
    }
    // track --igtl --wait-clients: a capture file is paced at its frame rate, and
    // streamed to the client that was waited for (it used to stream to nobody).
    let wav = capture_bytes("40");
    let dir = std::env::temp_dir().join(format!("emtrack-serve-cap-{}", std::process::id()));
    let path = dir.join("track-wait.wav");
    std::fs::write(&path, &wav).unwrap();
    let (mut child, addr, _log) = spawn_with_address(&[
        "track",
        "--capture",
        path.to_str().unwrap(),
        "--igtl",
        "127.0.0.1:0",
        "--wait-clients",
        "1",
    ]);
    std::thread::sleep(Duration::from_millis(1000));
    let mut c = connect(addr);
    let mut stdout = child.stdout.take().unwrap();
    let records = std::thread::spawn(move || {
        let mut text = String::new();
        stdout.read_to_string(&mut text).unwrap();
        text
    });
    let got = read_all(&mut c);
    assert_eq!(wait_exit(&mut child, Duration::from_secs(30)), Some(0));
    assert_eq!(records.join().unwrap().lines().count(), 40);
    assert_eq!(got.transforms, 40, "every pose streamed");
    got.assert_wall_clock(0.25);
    // 40 frames of 6 ms, paced: about 0.24 s on the wall clock.
    let span = got.stamps[39].1 - got.stamps[0].1;
    assert!(span > 0.2, "not paced: {span} s");
}

/// Issue 10 item 10: `--max-clients`; refusals are logged; a client that leaves a
/// message unfinished is dropped (after 5 s), one that never reads is dropped as slow,
/// and a client that only reads stays and receives every pose.
#[test]
fn issue10_client_slots_are_not_held_for_ever() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    const POSES: u64 = 16_000;
    let mut server = Server::start(&[
        "--rate-hz",
        "2000",
        "--count",
        &POSES.to_string(),
        // Both readers from the first pose.
        "--wait-clients",
        "2",
        "--max-clients",
        "4",
        "--client-queue",
        "4096",
    ]);
    let addr = server.addr;
    let readers: Vec<_> = (0..2)
        .map(|_| {
            let mut s = connect(addr);
            std::thread::spawn(move || read_all(&mut s))
        })
        .collect();
    let never_reads = connect(addr);
    // Reads everything, but sends only the start of a header.
    let mut partial = connect(addr);
    partial
        .write_all(&message("GET_STATUS", "", &[])[..20])
        .unwrap();
    let partial = {
        let mut s = partial.try_clone().unwrap();
        std::thread::spawn(move || {
            let mut buf = vec![0u8; 64 * 1024];
            while matches!(s.read(&mut buf), Ok(n) if n > 0) {}
            partial
        })
    };
    let deadline = Instant::now() + Duration::from_secs(20);
    while server.log_text().matches(") connected").count() < 4 {
        assert!(Instant::now() < deadline, "{}", server.log_text());
        std::thread::sleep(Duration::from_millis(10));
    }
    // A fifth: closed at once.
    let mut refused = connect(addr);
    let mut buf = [0u8; 64];
    let n = refused.read(&mut buf).unwrap_or(0);
    assert_eq!(n, 0, "a refused client gets nothing");
    let got: Vec<Received> = readers.into_iter().map(|t| t.join().unwrap()).collect();
    assert_eq!(server.wait(Duration::from_secs(60)), Some(0));
    drop((never_reads, partial.join().unwrap()));
    let log = server.log_text();
    for g in &got {
        assert_eq!(g.transforms, POSES, "{log}");
    }
    assert!(log.contains("refused 127.0.0.1:"), "{log}");
    assert!(log.contains("dropped: a message left unfinished"), "{log}");
    assert!(log.contains("dropped as slow: not reading"), "{log}");
    let summary = log.lines().find(|l| l.contains("stopped:")).unwrap();
    assert!(summary.contains("1 dropped as slow"), "{summary}");
    assert!(summary.contains("1 for unfinished messages"), "{summary}");
    assert!(summary.contains("1 refused (--max-clients 4)"), "{summary}");
}

/// Issue 10 item 11: a client that sends GET_STATUS and then ends its side (shutdown
/// of writing) still gets the answer, then the end of the stream.
#[test]
fn issue10_status_is_answered_after_a_half_close() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    // Standard input open and silent: no pose, only the answers.
    let (mut child, addr, _log) =
        spawn_with_address(&["serve", "--listen", "127.0.0.1:0", "--input", "-"]);
    for _ in 0..20 {
        let mut c = connect(addr);
        c.write_all(&message("GET_STATUS", "", &[])).unwrap();
        c.shutdown(std::net::Shutdown::Write).unwrap();
        let m = read_msg(&mut c).expect("the STATUS answer");
        assert_eq!(m.type_name, "STATUS");
        // Not ready: no pose yet.
        assert_eq!(&m.body[10..18], b"NotReady");
        assert!(read_msg(&mut c).is_none(), "then the end of the stream");
    }
    drop(child.stdin.take());
    assert_eq!(wait_exit(&mut child, Duration::from_secs(20)), Some(0));
}

/// Issue 10 item 11: `--demo-poses 1e7` generates the trajectory pose by pose (it used
/// to hold 942 MB): the demo runs under a 600 MB address-space limit.
#[test]
fn issue10_demo_poses_take_bounded_memory() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let o = Command::new("sh")
        .args([
            "-c",
            "ulimit -v 600000 && exec \"$0\" serve --listen 127.0.0.1:0 --demo-poses 10000000 \
             --count 3 --rate-hz 0",
            env!("CARGO_BIN_EXE_emtrack"),
        ])
        .env("MALLOC_ARENA_MAX", "2")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(err.contains("stopped: 3 poses"), "{err}");
}

/// Issue 10 item 16: every input (a matrix file, a capture file and its header, gains
/// and coil files) is checked before the server binds and says "listening on".
#[test]
fn issue10_inputs_are_checked_before_listening() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = std::env::temp_dir().join(format!("emtrack-serve-inputs-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("missing.txt");
    let not_wav = dir.join("not.wav");
    std::fs::write(&not_wav, b"RIFF....this is not a wave file").unwrap();
    let (missing, not_wav, dir_s) = (
        missing.to_str().unwrap(),
        not_wav.to_str().unwrap(),
        dir.to_str().unwrap(),
    );
    let cases: Vec<Vec<&str>> = vec![
        vec!["serve", "--input", missing],
        vec!["serve", "--input", dir_s],
        vec!["serve", "--capture", missing],
        vec!["serve", "--capture", not_wav],
        vec!["serve", "--gains", missing],
        vec!["serve", "--coils", missing],
        vec![
            "serve",
            "--capture",
            not_wav,
            "--raw-f32",
            "--gains",
            missing,
        ],
        vec!["track", "--capture", missing, "--igtl", "127.0.0.1:0"],
        vec!["track", "--capture", not_wav, "--igtl", "127.0.0.1:0"],
        vec![
            "track",
            "--capture",
            not_wav,
            "--raw-f32",
            "--gains",
            missing,
            "--igtl",
            "0",
        ],
    ];
    for mut args in cases {
        if args[0] == "serve" {
            args.extend(["--listen", "127.0.0.1:0"]);
        }
        let o = Command::new(env!("CARGO_BIN_EXE_emtrack"))
            .args(&args)
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(!err.contains("listening"), "{args:?}: {err}");
        assert!(err.contains("emtrack: error:"), "{args:?}: {err}");
    }
}

/// Issue 10 item 15 (serve's part): empty input is a note on stderr and a success, as
/// for `solve` and `track`, for every source; an empty file is found before binding.
#[test]
fn issue10_empty_input_is_a_note_for_serve_too() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = std::env::temp_dir().join(format!("emtrack-serve-empty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let empty = dir.join("empty.txt");
    std::fs::write(&empty, "# nothing\n\n").unwrap();
    let empty_raw = dir.join("empty.raw");
    std::fs::write(&empty_raw, b"").unwrap();
    let (empty, empty_raw) = (empty.to_str().unwrap(), empty_raw.to_str().unwrap());
    let cases: [(&[&str], &str, bool); 6] = [
        (&["serve", "--input", empty], empty, false),
        (&["serve", "--input", empty, "--loop"], empty, false),
        (&["serve", "--input", "-"], "<stdin>", true),
        (
            &["serve", "--capture", empty_raw, "--raw-f32"],
            empty_raw,
            true,
        ),
        (
            &["serve", "--capture", empty_raw, "--raw-f32", "--loop"],
            empty_raw,
            true,
        ),
        (&["serve", "--capture", "-", "--raw-f32"], "<stdin>", true),
    ];
    for (args, name, listens) in cases {
        let o = Command::new(env!("CARGO_BIN_EXE_emtrack"))
            .args(args)
            .args(["--listen", "127.0.0.1:0"])
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(0), "{args:?}: {err}");
        assert!(
            err.contains(&format!("no records in {name}")),
            "{args:?}: {err}"
        );
        assert_eq!(err.contains("listening"), listens, "{args:?}: {err}");
    }
    let o = Command::new(env!("CARGO_BIN_EXE_emtrack"))
        .args([
            "track",
            "--capture",
            empty_raw,
            "--raw-f32",
            "--igtl",
            "127.0.0.1:0",
        ])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(err.contains(&format!("no records in {empty_raw}")), "{err}");
}

/// Issue 10 item 18: clients that disconnect are counted and logged as disconnected,
/// not as "dropped as slow".
#[test]
fn issue10_disconnects_are_not_counted_as_slow() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut server = Server::start(&["--rate-hz", "500", "--count", "1500", "--wait-clients", "1"]);
    let mut reader = connect(server.addr);
    let reading = std::thread::spawn(move || read_all(&mut reader));
    for k in 0..8 {
        let mut c = connect(server.addr);
        for _ in 0..5 {
            read_msg(&mut c).unwrap();
        }
        if k % 2 == 0 {
            // Closed with unread data: the server's writes meet a reset.
            std::thread::sleep(Duration::from_millis(50));
        }
        drop(c);
    }
    assert_eq!(reading.join().unwrap().transforms, 1500);
    assert_eq!(server.wait(Duration::from_secs(30)), Some(0));
    let log = server.log_text();
    assert!(!log.contains(") dropped"), "{log}");
    let summary = log.lines().find(|l| l.contains("stopped:")).unwrap();
    assert!(
        summary.contains(" 8 disconnected, 0 dropped as slow"),
        "{summary}"
    );
}

/// Issue 10 item 12 (serve, track --igtl): option values that cannot work are usage
/// errors (exit 2) before anything runs.
#[test]
fn issue10_streaming_usage_errors_exit_2() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let cases: [&[&str]; 12] = [
        &["serve", "--rate-hz=-5"],
        &["serve", "--rate-hz", "nan"],
        &["serve", "--rate-hz", "inf"],
        &["serve", "--count", "0"],
        &["serve", "--max-clients", "0"],
        &["serve", "--max-clients", "100000"],
        &["serve", "--wait-clients", "65"],
        &["serve", "--wait-clients", "3", "--max-clients", "2"],
        &["track", "--capture", "-", "--wait-clients", "1"],
        &["track", "--capture", "-", "--rate-hz", "10"],
        &["track", "--capture", "-", "--igtl", "0", "--rate-hz=-1"],
        &[
            "track",
            "--capture",
            "-",
            "--igtl",
            "0",
            "--max-clients",
            "0",
        ],
    ];
    for args in cases {
        let o = Command::new(env!("CARGO_BIN_EXE_emtrack"))
            .args(args)
            .args(if args[0] == "serve" {
                &["--listen", "127.0.0.1:0"][..]
            } else {
                &[]
            })
            .stdin(Stdio::null())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(!err.contains("listening"), "{args:?}: {err}");
    }
}

/// Every packet a client receives until the server closes the connection.
fn read_packets_to_end(stream: &mut TcpStream) -> Vec<emtrack_igtl::Packet> {
    let mut d = emtrack_igtl::StreamDecoder::new(1 << 20);
    let mut buf = vec![0u8; 1 << 16];
    let mut out = Vec::new();
    loop {
        while let Some(p) = d.next_packet().unwrap() {
            out.push(p);
        }
        match stream.read(&mut buf) {
            Ok(0) | Err(_) => return out,
            Ok(k) => d.push(&buf[..k]),
        }
    }
}

#[test]
fn issue14_demo_tools_streams_exactly_the_four_plus_transforms() {
    let (mut child, addr, _log) = spawn_with_address(&[
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--demo",
        "tools",
        "--count",
        "40",
        "--rate-hz",
        "200",
        "--igtl-version",
        "2",
        "--wait-clients",
        "1",
    ]);
    let mut c = connect(addr);
    let got = read_packets_to_end(&mut c);
    assert_eq!(wait_exit(&mut child, Duration::from_secs(20)), Some(0));
    let names = [
        "StylusToTracker",
        "StylusToReference",
        "StylusTipToReference",
        "ReferenceToTracker",
    ];
    let transforms: Vec<_> = got
        .iter()
        .filter(|p| p.message.type_name() == "TRANSFORM")
        .collect();
    assert_eq!(transforms.len(), 40 * 4);
    for frame in transforms.chunks(4) {
        let n: Vec<&str> = frame.iter().map(|p| p.device_name.as_str()).collect();
        assert_eq!(n, names);
        assert!(frame.iter().all(|p| p.timestamp == frame[0].timestamp));
        assert!(
            frame
                .iter()
                .all(|p| p.metadata_value("TransformStatus") == Some("OK"))
        );
    }
    // The first frame tells the state of both sensors.
    let status: Vec<&str> = got
        .iter()
        .filter(|p| p.message.type_name() == "STATUS")
        .map(|p| p.device_name.as_str())
        .collect();
    assert_eq!(status, ["Stylus", "Reference"]);
}

#[test]
fn issue14_four_sensors_at_166_hz_every_frame_with_its_stamp_and_statuses() {
    use emtrack_core::{EulerAngles, GainMatrix, Pose, SphericalPosition, signal_matrix};
    use emtrack_dsp::{Framing, Gaussian, Impairments, SensorSignal, Synthesizer};
    const FRAMES: u64 = 300;
    let dir = std::env::temp_dir().join(format!("emtrack-serve-four-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (cap, cfg) = (dir.join("four.f32"), dir.join("tracker.toml"));
    let poses = [
        (0.25, 20.0, 80.0),
        (0.30, -25.0, 100.0),
        (0.35, 5.0, 95.0),
        (0.28, 40.0, 70.0),
    ]
    .map(|(r, a, b)| {
        Pose::from_spherical_euler(
            SphericalPosition::from_degrees(r, a, b),
            EulerAngles::from_degrees(30.0, -20.0, 60.0),
        )
    });
    let framing = Framing::default();
    let imp = Impairments {
        noise_rms: 5.0,
        ..Impairments::default()
    };
    let mut synth = Synthesizer::new(framing, imp).unwrap();
    let (mut rng, mut buf) = (Gaussian::new(3), vec![0.0; framing.frame_samples() * 12]);
    let mut bytes = Vec::new();
    for f in 0..FRAMES {
        // The Probe (sensor 3) is unplugged for frames 100–199.
        let sensors: Vec<SensorSignal> = (0..4)
            .map(|k| {
                let silent = k == 3 && (100..200).contains(&f);
                let s = if silent {
                    emtrack_core::nalgebra::Matrix3::zeros()
                } else {
                    signal_matrix(&GainMatrix::paper_simulation(), &poses[k])
                };
                SensorSignal::consecutive(k, s)
            })
            .collect();
        synth
            .frame_sensors(f, &sensors, 12, &mut rng, &mut buf)
            .unwrap();
        bytes.extend(buf.iter().flat_map(|v| (*v as f32).to_le_bytes()));
    }
    std::fs::write(&cap, bytes).unwrap();
    let mut text = String::from("reference = \"Ref\"\n");
    for (k, name) in ["Stylus", "Needle", "Ref", "Probe"].iter().enumerate() {
        let c = 3 * k;
        text += &format!(
            "[[sensor]]\nname = \"{name}\"\nchannels = [{c}, {}, {}]\n",
            c + 1,
            c + 2
        );
        if *name != "Ref" {
            text += "tip_from_sensor_m = [0.0, 0.0, 0.12]\n";
        }
    }
    std::fs::write(&cfg, text).unwrap();
    let (mut child, addr, _log) = spawn_with_address(&[
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--capture",
        cap.to_str().unwrap(),
        "--raw-f32",
        "--channels",
        "12",
        "--tracker-config",
        cfg.to_str().unwrap(),
        "--igtl-version",
        "2",
        "--wait-clients",
        "1",
    ]);
    let mut c = connect(addr);
    let t0 = Instant::now();
    let got = read_packets_to_end(&mut c);
    let elapsed = t0.elapsed().as_secs_f64();
    assert_eq!(wait_exit(&mut child, Duration::from_secs(20)), Some(0));
    let transforms: Vec<_> = got
        .iter()
        .filter(|p| p.message.type_name() == "TRANSFORM")
        .collect();
    // Three tools: ToTracker, ToRef, TipToRef each; the reference: RefToTracker.
    assert_eq!(transforms.len(), FRAMES as usize * 10);
    let period_s = framing.frame_samples() as f64 / framing.sample_rate_hz;
    assert!(
        elapsed > 0.9 * (FRAMES - 1) as f64 * period_s,
        "paced: {elapsed} s"
    );
    let mut stamps = Vec::new();
    for (f, frame) in transforms.chunks(10).enumerate() {
        let stamp = frame[0].timestamp;
        assert!(
            frame.iter().all(|p| p.timestamp == stamp),
            "frame {f}: one stamp"
        );
        stamps.push(stamp.to_unix_s());
        let probe_missing = (100..200).contains(&f);
        for p in frame {
            let want = if probe_missing && p.device_name.starts_with("Probe") {
                "MISSING"
            } else {
                "OK"
            };
            assert_eq!(
                p.metadata_value("TransformStatus"),
                Some(want),
                "frame {f}: {}",
                p.device_name
            );
        }
    }
    assert!(
        stamps.windows(2).all(|w| w[1] > w[0]),
        "strictly increasing"
    );
    let span = stamps[stamps.len() - 1] - stamps[0];
    let nominal = (FRAMES - 1) as f64 * period_s;
    assert!(
        span > 0.95 * nominal && span < 1.25 * nominal,
        "{span} s for {nominal} s"
    );
    // STATUS: each sensor at the first frame, then the Probe's two changes, each with
    // the stamp of the frame it happened in.
    let status: Vec<(usize, &str, u16)> = got
        .iter()
        .filter_map(|p| match &p.message {
            emtrack_igtl::Message::Status(s) => {
                let f = stamps.iter().position(|t| *t == p.timestamp.to_unix_s())?;
                Some((f, p.device_name.as_str(), s.code))
            }
            _ => None,
        })
        .collect();
    assert_eq!(
        status,
        [
            (0, "Stylus", 1),
            (0, "Needle", 1),
            (0, "Ref", 1),
            (0, "Probe", 1),
            (100, "Probe", 16),
            (200, "Probe", 1)
        ]
    );
    let _ = std::fs::remove_dir_all(&dir);
}
