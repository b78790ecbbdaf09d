//! Frames of several named transforms: one TRANSFORM each with the frame's timestamp,
//! statuses in header version 2, only valid ones in version 1, queries by device.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::Duration;

use emtrack_core::{EulerAngles, Pose, SensorStatus, SphericalPosition};
use emtrack_igtl::{Message, Packet, StreamDecoder, Timestamp, encode};

use super::tests::{loopback, pose, read_packet, wait_for};
use super::*;

/// The next `n` packets (one decoder: several may arrive in one read).
fn read_packets(stream: &mut TcpStream, n: usize) -> Vec<Packet> {
    let mut d = StreamDecoder::new(1 << 16);
    let mut buf = [0u8; 4096];
    let mut out = Vec::new();
    while out.len() < n {
        match d.next_packet().unwrap() {
            Some(p) => out.push(p),
            None => {
                let k = stream.read(&mut buf).unwrap();
                assert!(k > 0, "server closed the connection");
                d.push(&buf[..k]);
            }
        }
    }
    assert_eq!(d.buffered_len(), 0, "more than {n} packets");
    out
}

fn other_pose() -> Pose {
    Pose::from_spherical_euler(
        SphericalPosition::from_degrees(0.4, -20.0, 10.0),
        EulerAngles::from_degrees(-30.0, 5.0, 90.0),
    )
}

fn frame() -> Vec<FrameTransform> {
    vec![
        FrameTransform::ok("StylusToTracker", pose()),
        FrameTransform::missing("ProbeToTracker", SensorStatus::Missing),
        FrameTransform {
            device: "ReferenceToTracker".into(),
            pose: Some(other_pose()),
            status: SensorStatus::OutOfVolume,
        },
    ]
}

#[test]
fn a_frame_is_one_transform_each_with_the_frame_timestamp_and_status() {
    let mut config = loopback();
    config.header_version = 2;
    config.epoch_unix_s = Some(1_700_000_000.0);
    let server = IgtlServer::bind(config).unwrap();
    let mut c = TcpStream::connect(server.local_addr()).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    wait_for(|| server.client_count() == 1);
    server.publish_frame(&frame(), 1.5).unwrap();
    server.publish_frame(&frame()[..1], 1.5).unwrap();
    let got = read_packets(&mut c, 4);
    let names: Vec<&str> = got.iter().map(|p| p.device_name.as_str()).collect();
    assert_eq!(
        names,
        [
            "StylusToTracker",
            "ProbeToTracker",
            "ReferenceToTracker",
            "StylusToTracker"
        ]
    );
    let statuses: Vec<_> = got
        .iter()
        .map(|p| p.metadata_value("TransformStatus"))
        .collect();
    assert_eq!(
        statuses,
        [
            Some("OK"),
            Some("MISSING"),
            Some("OUT_OF_VOLUME"),
            Some("OK")
        ]
    );
    let stamp = Timestamp::from_unix_s(1_700_000_001.5);
    assert!(
        got[..3].iter().all(|p| p.timestamp == stamp),
        "one stamp per frame"
    );
    assert!(got[3].timestamp > stamp, "a later frame, a later stamp");
    match (&got[0].message, &got[1].message, &got[2].message) {
        (Message::Transform(a), Message::Transform(b), Message::Transform(r)) => {
            assert_eq!(*a, transform_of(&pose()));
            assert_eq!(
                b.rotation(),
                [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
            );
            assert_eq!(b.translation_mm(), [0.0; 3]);
            assert_eq!(*r, transform_of(&other_pose()));
        }
        m => panic!("{m:?}"),
    }
    // Queries name a device of the frame; one without a pose has no data.
    for (name, want) in [
        ("ReferenceToTracker", Some(transform_of(&other_pose()))),
        ("ProbeToTracker", None),
        ("", Some(transform_of(&pose()))),
    ] {
        c.write_all(&encode(&Packet::new(name, Message::GetTransform).with_version(2)).unwrap())
            .unwrap();
        let p = read_packet(&mut c);
        match (p.message, want) {
            (Message::Transform(t), Some(w)) => assert_eq!(t, w, "{name}"),
            (Message::Empty { .. }, None) => assert_eq!(p.device_name, name),
            (m, w) => panic!("{name}: {m:?}, wanted {w:?}"),
        }
    }
    let stats = server.shutdown();
    assert_eq!(stats.published, 4);
}

#[test]
fn a_version_1_frame_sends_only_valid_transforms() {
    let server = IgtlServer::bind(loopback()).unwrap();
    let mut c = TcpStream::connect(server.local_addr()).unwrap();
    c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    wait_for(|| server.client_count() == 1);
    server.publish_frame(&frame(), 0.0).unwrap();
    server.publish(&other_pose(), 0.1);
    let got = read_packets(&mut c, 2);
    assert_eq!(
        (got[0].version, got[0].device_name.as_str()),
        (1, "StylusToTracker")
    );
    // Next is the single pose: the frame's MISSING and OUT_OF_VOLUME were not sent.
    assert_eq!(got[1].device_name, "SensorToTracker");
    let long = [FrameTransform::ok("ABCDEFGHIJKLMNOPQRSTU", pose())];
    let e = server.publish_frame(&long, 0.2).unwrap_err().to_string();
    assert!(e.contains("1 to 20 bytes"), "{e}");
    assert_eq!(server.shutdown().published, 2);
}
