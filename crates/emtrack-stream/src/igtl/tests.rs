//! The server's unit tests: queries, misbehaving clients, timestamps, header v2.

use std::io::{Read, Write};
use std::net::{Shutdown, TcpStream};
use std::time::{Duration, Instant};

use emtrack_core::{EulerAngles, Pose, SphericalPosition};
use emtrack_igtl::{
    Message, Packet, Status, StreamDecoder, Timestamp, decode, encode, status_code,
};

use super::*;

pub(super) fn pose() -> Pose {
    Pose::from_spherical_euler(
        SphericalPosition::from_degrees(0.3, 30.0, 45.0),
        EulerAngles::from_degrees(10.0, 30.0, 45.0),
    )
}

pub(super) fn loopback() -> ServerConfig {
    ServerConfig::new("127.0.0.1:0".parse().unwrap())
}

pub(super) fn read_packet(stream: &mut TcpStream) -> Packet {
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

pub(super) fn wait_for(mut f: impl FnMut() -> bool) {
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
    bad.write_all(b"GET / HTTP/1.1\r\nHost: localhost:18944\r\n\r\nxxxxxxxxxxxxxxxxxxxxxxxxxxxxxx")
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
    let mut bytes = encode(&Packet::new("", Message::Status(Status::new(1, "OK", "")))).unwrap();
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
    // The flush waits only until the writer has sent its queue; a long bound keeps a
    // starved reader (test binaries and builds in parallel) from being cut off.
    let stats = server.shutdown_with(Duration::from_secs(30));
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
