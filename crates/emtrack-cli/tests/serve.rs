//! `emtrack serve` end to end on loopback (SPEC §6): a load test with several clients
//! (CRC-checking readers, a silent one, one sending garbage, one sending unknown
//! messages and a query), with the delivered rate measured; and the command's exits.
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
                assert!(m.timestamp >= last_ts, "timestamps go forward");
                last_ts = m.timestamp;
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
    let good: Vec<Received> = good.into_iter().map(|t| t.join().unwrap()).collect();
    let polite = polite.join().unwrap();
    let garbage_closed_after = garbage.join().unwrap();
    let code = server.wait(Duration::from_secs(60));
    let wall_s = started.elapsed().as_secs_f64();
    drop(silent);
    let log = server.log_text();
    assert_eq!(code, Some(0), "{log}");
    for g in &good {
        assert_eq!(g.transforms, POSES, "a good client lost poses:\n{log}");
    }
    assert_eq!(polite.transforms, POSES, "{log}");
    assert_eq!(polite.statuses.len(), 1, "{log}");
    assert!(log.contains("ignoring STRING messages"), "{log}");
    assert!(log.contains("dropped: not OpenIGTLink"), "{log}");
    assert!(garbage_closed_after < Duration::from_secs(5));
    let silent_dropped = log.contains("dropped: not reading");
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
