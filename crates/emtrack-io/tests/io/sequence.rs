//! Sequence files: files written by PLUS itself (tests/data, see its README) read
//! exactly as they are written, our own recordings round-trip bit for bit, and
//! malformed files give errors naming the file, the line or frame and the field.

use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::time::Duration;

use emtrack_io::sequence::{
    SeqFrame, SeqTransform, Sequence, SequenceFormat, SequenceWriter, read_sequence,
    read_sequence_from,
};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

/// The frame fields of a file, parsed here independently of the reader: every
/// `Seq_FrameNNNN_Field<sep>value` line as (frame, field, value).
fn frame_lines(path: &Path, sep: &str) -> Vec<(u64, String, String)> {
    let bytes = std::fs::read(path).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    let mut out = Vec::new();
    for line in text.lines() {
        let Some(rest) = line.strip_prefix("Seq_Frame") else {
            continue;
        };
        let (key, value) = rest.split_once(sep).unwrap();
        let (n, field) = key.split_once('_').unwrap();
        out.push((
            n.parse().unwrap(),
            field.trim().to_string(),
            value.trim().to_string(),
        ));
    }
    out
}

/// Every frame field of the file is in the sequence read, with the same value: numbers
/// compared as parsed f64, text as text.
fn assert_read_exactly(path: &Path, sep: &str, seq: &Sequence) {
    let lines = frame_lines(path, sep);
    assert!(!lines.is_empty());
    for (n, field, value) in lines {
        let f = &seq.frames[n as usize];
        assert_eq!(f.index, n);
        let numbers = || -> Vec<f64> {
            value
                .split_whitespace()
                .map(|t| t.parse().unwrap())
                .collect()
        };
        if field == "Timestamp" {
            assert_eq!(f.timestamp_s, numbers()[0], "frame {n}");
        } else if field == "UnfilteredTimestamp" {
            assert_eq!(f.unfiltered_timestamp_s, Some(numbers()[0]));
        } else if field == "FrameNumber" {
            assert_eq!(f.frame_number, Some(value.parse().unwrap()));
        } else if field == "ImageStatus" || field == "Status" {
            assert_eq!(f.image_status.as_deref(), Some(value.as_str()));
        } else if let Some(name) = field.strip_suffix("TransformStatus") {
            assert_eq!(
                f.transform(name).unwrap().status.as_deref(),
                Some(value.as_str())
            );
        } else if let Some(name) = field.strip_suffix("Transform") {
            assert_eq!(
                f.transform(name).unwrap().matrix.to_vec(),
                numbers(),
                "frame {n}"
            );
        } else {
            assert!(
                f.fields.contains(&(field.clone(), value.clone())),
                "{field}"
            );
        }
    }
}

#[test]
fn plus_older_metaio_with_dimsize_1_1_n_and_custom_frame_field_names() {
    let path = data("SyntheticTrackerBuffer20.igs.mha");
    let seq = read_sequence(&path).unwrap();
    assert_eq!(seq.frames.len(), 20);
    assert_eq!(seq.header_value("DimSize"), Some("1 1 20"));
    assert_eq!(seq.header_value("ElementType"), Some("MET_UCHAR"));
    assert_eq!(
        seq.header_value("CustomFrameFieldNames"),
        Some(
            "ToolToTrackerTransform Timestamp UnfilteredTimestamp FrameNumber ToolToTrackerTransformStatus"
        )
    );
    assert_eq!(seq.transform_names(), ["ToolToTracker"]);
    let f3 = &seq.frames[3];
    assert_eq!(f3.frame_number, Some(4));
    assert_eq!(f3.timestamp_s, 2.5);
    assert_eq!(f3.unfiltered_timestamp_s, Some(2.5));
    let t = f3.transform("ToolToTracker").unwrap();
    assert_eq!(
        t.matrix,
        [
            0.36, 0.48, -0.8, 10.0, -0.8, 0.6, 0.0, 20.0, 0.48, 0.64, 0.6, 33.0, 0.0, 0.0, 0.0, 1.0
        ]
    );
    assert!(t.is_ok());
    // Its pose: millimetres to metres, the rotation as it is (row-major Pᵀ).
    let pose = t.pose().unwrap();
    assert!((pose.position_m.z - 0.033).abs() < 1e-15);
    assert!((pose.transmitter_from_sensor()[(0, 2)] + 0.8).abs() < 1e-12);
    assert_read_exactly(&path, " = ", &seq);
}

#[test]
fn plus_newer_metaio_with_dimsize_0_0_n_three_tools_and_image_status() {
    let path = data("WaterTankBottomTranslationTrackerBuffer-4frames.igs.mha");
    let seq = read_sequence(&path).unwrap();
    assert_eq!(seq.frames.len(), 4);
    assert_eq!(seq.header_value("ElementType"), Some("MET_OTHER"));
    assert_eq!(
        seq.transform_names(),
        ["ProbeToTracker", "ReferenceToTracker", "StylusToTracker"]
    );
    let f0 = &seq.frames[0];
    assert_eq!(f0.frame_number, Some(332203));
    assert_eq!(f0.timestamp_s, 7415.679586);
    assert_eq!(f0.unfiltered_timestamp_s, Some(7415.68));
    assert_eq!(f0.image_status.as_deref(), Some("INVALID"));
    // PLUS's Windows exponent form: 2.84176e-005.
    assert_eq!(
        f0.transform("StylusToTracker").unwrap().matrix[8],
        2.84176e-5
    );
    for f in &seq.frames {
        for t in &f.transforms {
            t.pose().unwrap();
        }
    }
    assert_read_exactly(&path, " = ", &seq);
}

#[test]
fn plus_nrrd_with_gz_image_data_and_invalid_statuses() {
    let path = data("NwirePhantomFreehand-3frames.igs.nrrd");
    let seq = read_sequence(&path).unwrap();
    assert_eq!(seq.frames.len(), 3);
    assert_eq!(seq.header_value("encoding"), Some("gz"));
    assert_eq!(
        seq.header_value("ultrasound image orientation"),
        Some("MFA")
    );
    let f1 = &seq.frames[1];
    assert_eq!(f1.timestamp_s, 345.7061);
    assert_eq!(f1.image_status.as_deref(), Some("OK"));
    let stylus = f1.transform("StylusToTracker").unwrap();
    assert_eq!(stylus.status.as_deref(), Some("INVALID"));
    assert!(!stylus.is_ok());
    assert!(f1.transform("ProbeToTracker").unwrap().is_ok());
    assert_read_exactly(&path, ":=", &seq);
}

/// A deterministic sequence of `n` frames of three tools, statuses and translations
/// varying, numbers of every magnitude.
fn recording(n: u64) -> Vec<SeqFrame> {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    (0..n)
        .map(|k| {
            let transforms = [
                "StylusToTracker",
                "ReferenceToTracker",
                "StylusTipToReference",
            ]
            .iter()
            .map(|name| {
                let mut matrix = [0.0; 16];
                for m in matrix.iter_mut().take(12) {
                    *m = next() * 10f64.powi((next() * 20.0) as i32);
                }
                matrix[15] = 1.0;
                SeqTransform {
                    name: name.to_string(),
                    matrix,
                    status: Some(if next() > 0.3 { "INVALID" } else { "OK" }.into()),
                }
            })
            .collect();
            SeqFrame {
                index: k,
                frame_number: Some(k as i64),
                timestamp_s: k as f64 * 0.02 + next() * 1e-3,
                unfiltered_timestamp_s: Some(k as f64 * 0.02),
                transforms,
                image_status: Some("INVALID".into()),
                fields: vec![],
            }
        })
        .collect()
}

fn write(path: &Path, format: SequenceFormat, frames: &[SeqFrame], every: Duration) {
    let mut w = SequenceWriter::create(path, format)
        .unwrap()
        .with_commit_interval(every);
    for f in frames {
        w.write_frame(f).unwrap();
    }
    assert_eq!(w.finish().unwrap(), frames.len() as u64);
}

#[test]
fn a_recording_of_1000_frames_of_3_tools_round_trips_exactly() {
    let dir = tempdir();
    let frames = recording(1000);
    for (file, format) in [
        ("r.igs.mha", SequenceFormat::MetaIo),
        ("r.seq.nrrd", SequenceFormat::Nrrd { gzip: false }),
        ("r.gz.seq.nrrd", SequenceFormat::Nrrd { gzip: true }),
    ] {
        let path = dir.join(file);
        write(&path, format, &frames, Duration::from_millis(50));
        let seq = read_sequence(&path).unwrap();
        assert_eq!(seq.frames, frames, "{file}");
        // Bit for bit, signed zeros included.
        for (a, b) in seq.frames.iter().zip(&frames) {
            for (ta, tb) in a.transforms.iter().zip(&b.transforms) {
                let bits = |m: &[f64; 16]| m.map(f64::to_bits);
                assert_eq!(bits(&ta.matrix), bits(&tb.matrix));
            }
        }
    }
}

#[test]
fn the_metaio_header_we_write_has_plus_keys_in_order() {
    let dir = tempdir();
    let path = dir.join("h.igs.mha");
    write(&path, SequenceFormat::MetaIo, &recording(3), Duration::ZERO);
    let text = std::fs::read_to_string(&path).unwrap();
    let keys: Vec<&str> = text
        .lines()
        .map(|l| l.split(" = ").next().unwrap())
        .filter(|k| !k.starts_with("Seq_Frame"))
        .collect();
    assert_eq!(
        keys,
        [
            "ObjectType",
            "NDims",
            "BinaryData",
            "BinaryDataByteOrderMSB",
            "CompressedData",
            "TransformMatrix",
            "Offset",
            "CenterOfRotation",
            "AnatomicalOrientation",
            "ElementSpacing",
            "DimSize",
            "ElementType",
            "ElementDataFile"
        ]
    );
    assert!(text.ends_with("ElementDataFile = LOCAL\n"));
    let dims: Vec<&str> = text
        .lines()
        .find(|l| l.starts_with("DimSize"))
        .unwrap()
        .split_whitespace()
        .collect();
    assert_eq!(dims, ["DimSize", "=", "0", "0", "3"]);
    assert!(text.contains("Seq_Frame0002_StylusToTrackerTransformStatus = "));
    assert!(text.contains("\nSeq_Frame0000_FrameNumber = 0\nSeq_Frame0000_Timestamp = "));
}

#[test]
fn a_recording_that_was_never_finished_is_a_valid_file_of_its_committed_frames() {
    let dir = tempdir();
    let frames = recording(30);
    for format in [SequenceFormat::MetaIo, SequenceFormat::Nrrd { gzip: true }] {
        let path = dir.join("crash.igs.mha");
        let mut w = SequenceWriter::create(&path, format)
            .unwrap()
            .with_commit_interval(Duration::ZERO);
        // Empty: already a valid file.
        assert!(read_sequence(&path).unwrap().frames.is_empty());
        for f in &frames[..20] {
            w.write_frame(f).unwrap();
        }
        let mut w = w.with_commit_interval(Duration::from_secs(3600));
        for f in &frames[20..] {
            w.write_frame(f).unwrap();
        }
        // A crash: no finish, no drop.
        std::mem::forget(w);
        let seq = read_sequence(&path).unwrap();
        assert_eq!(seq.frames, frames[..20]);
    }
}

fn tempdir() -> PathBuf {
    let dir = std::env::temp_dir().join(format!(
        "emtrack-seq-{}-{:?}",
        std::process::id(),
        std::thread::current().id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Reads `text` as a file named `bad.igs.mha`; the error's message.
fn error_of(bytes: &[u8]) -> String {
    read_sequence_from(Cursor::new(bytes.to_vec()), "bad.igs.mha")
        .unwrap_err()
        .to_string()
}

fn plus_file() -> String {
    std::fs::read_to_string(data(
        "WaterTankBottomTranslationTrackerBuffer-4frames.igs.mha",
    ))
    .unwrap()
}

#[test]
fn bad_files_are_refused_naming_the_file_frame_and_field() {
    let good = plus_file();
    // Truncated header.
    let cut = &good[..good.find("Seq_Frame0002_Timestamp").unwrap()];
    let e = error_of(cut.as_bytes());
    assert!(e.starts_with("bad.igs.mha: truncated header"), "{e}");
    // DimSize larger than the frames given.
    let e = error_of(
        good.replace("DimSize = 0 0 4", "DimSize = 0 0 5")
            .as_bytes(),
    );
    assert!(
        e.contains("bad.igs.mha: frame 4: Timestamp: frame missing"),
        "{e}"
    );
    // DimSize smaller.
    let e = error_of(
        good.replace("DimSize = 0 0 4", "DimSize = 0 0 3")
            .as_bytes(),
    );
    assert!(
        e.contains("frame 3 has fields") && e.contains("wrong DimSize"),
        "{e}"
    );
    // A frame missing in the middle.
    let holed: String = good
        .lines()
        .filter(|l| !l.starts_with("Seq_Frame0001_"))
        .map(|l| format!("{l}\n"))
        .collect();
    let e = error_of(holed.as_bytes());
    assert!(e.contains("frame 1: Timestamp: frame missing"), "{e}");
    // A non-numeric transform.
    let e = error_of(
        good.replace(
            "Seq_Frame0002_StylusToTrackerTransform = -0.0644998",
            "Seq_Frame0002_StylusToTrackerTransform = abc",
        )
        .as_bytes(),
    );
    assert!(
        e.contains("frame 2: StylusToTrackerTransform: \"abc\" is not a finite number"),
        "{e}"
    );
    // Fifteen numbers.
    let e = error_of(
        good.replace(
            " -0 0 -0 1\nSeq_Frame0003_ProbeToTrackerTransformStatus",
            " -0 0 -0\nSeq_Frame0003_ProbeToTrackerTransformStatus",
        )
        .as_bytes(),
    );
    assert!(
        e.contains("frame 3: ProbeToTrackerTransform: expected 16 numbers"),
        "{e}"
    );
    // A missing timestamp.
    let e = error_of(
        good.replace("Seq_Frame0001_Timestamp", "Seq_Frame0001_Whatever")
            .as_bytes(),
    );
    assert!(e.contains("frame 1: Timestamp: missing"), "{e}");
    // A field given twice, a malformed line, not MetaIO at all.
    let twice = good.replace(
        "Seq_Frame0000_ImageStatus = INVALID\n",
        "Seq_Frame0000_ImageStatus = INVALID\nSeq_Frame0000_ImageStatus = OK\n",
    );
    let e = error_of(twice.as_bytes());
    assert!(
        e.contains(": line 26: frame 0: field ImageStatus given twice"),
        "{e}"
    );
    let e = error_of(good.replace("NDims = 3", "NDims 3").as_bytes());
    assert!(
        e.contains("bad.igs.mha: line 2: expected \"Key = Value\""),
        "{e}"
    );
    assert!(error_of(b"hello\n").contains("line 1: not a MetaIO sequence file"));
    assert!(error_of(b"").contains("empty file"));
    assert!(error_of(b"NRRD0004\nsizes: 1 1 2\n").contains("truncated header"));
}

#[test]
fn a_huge_dimsize_is_refused_without_allocating_it() {
    let good = plus_file();
    for dims in [
        "0 0 18446744073709551615",
        "1 1 18446744073709551615",
        "4294967295 4294967295 4294967295",
    ] {
        let e = error_of(
            good.replace("DimSize = 0 0 4", &format!("DimSize = {dims}"))
                .as_bytes(),
        );
        assert!(e.starts_with("bad.igs.mha: "), "{e}");
    }
    // The older form: 1 1 N MET_UCHAR needs exactly N bytes.
    let old = std::fs::read(data("SyntheticTrackerBuffer20.igs.mha")).unwrap();
    let e = error_of(&old[..old.len() - 1]);
    assert!(
        e.contains("means 20 bytes after ElementDataFile, the file has 19"),
        "{e}"
    );
    let nrrd = std::fs::read(data("NwirePhantomFreehand-3frames.igs.nrrd")).unwrap();
    let e = read_sequence_from(Cursor::new(&nrrd[..nrrd.len() - 100]), "n.igs.nrrd")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("n.igs.nrrd: pixel data"), "{e}");
}

mod fuzz {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// Cut anywhere, a byte changed anywhere, a random line inserted: frames or an
        /// error naming the file, never a panic.
        #[test]
        fn malformed_files_never_panic(
            which in 0usize..3,
            cut in 0.0f64..1.0,
            at in 0.0f64..1.0,
            byte in any::<u8>(),
            line in "[ -~]{0,40}",
        ) {
            let files = [
                "SyntheticTrackerBuffer20.igs.mha",
                "WaterTankBottomTranslationTrackerBuffer-4frames.igs.mha",
                "NwirePhantomFreehand-3frames.igs.nrrd",
            ];
            let bytes = std::fs::read(data(files[which])).unwrap();
            let n = bytes.len();
            let mut variants = vec![bytes[..(cut * n as f64) as usize].to_vec()];
            let mut flipped = bytes.clone();
            flipped[((at * n as f64) as usize).min(n - 1)] = byte;
            variants.push(flipped);
            let text_end = bytes.windows(2).position(|w| w == b"\n\n").unwrap_or(n).min(n / 2);
            let mut inserted = bytes.clone();
            let pos = bytes[..(at * text_end as f64) as usize]
                .iter()
                .rposition(|&b| b == b'\n')
                .map_or(0, |p| p + 1);
            inserted.splice(pos..pos, format!("{line}\n").into_bytes());
            variants.push(inserted);
            for v in variants {
                if let Err(e) = read_sequence_from(Cursor::new(v), "f") {
                    prop_assert!(e.to_string().starts_with("f: "));
                }
            }
        }
    }
}
