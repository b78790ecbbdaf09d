//! End-to-end tests of `emtrack simulate --capture` and `emtrack track` (issue 4,
//! SPEC §5.3).

use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Output, Stdio};

use serde_json::Value;

mod common;
use common::{emtrack, run};

fn ok(o: &Output) -> &Output {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    o
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn jsonl(o: &Output) -> Vec<Value> {
    String::from_utf8(o.stdout.clone())
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("emtrack-track-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn path(name: &str) -> String {
    dir().join(name).display().to_string()
}

/// Exact poses of the first `n` trajectory points, through `simulate | solve`.
fn truth(n: usize) -> Vec<Value> {
    let sim = run(&["simulate", "--count", &n.to_string()], b"");
    let solved = run(&["solve"], &ok(&sim).stdout);
    jsonl(ok(&solved))
}

fn vec3(v: &Value, key: &str) -> [f64; 3] {
    let a = v[key].as_array().unwrap_or_else(|| panic!("{key} in {v}"));
    [0, 1, 2].map(|i| a[i].as_f64().unwrap())
}

fn position_error(a: &Value, b: &Value) -> f64 {
    let (p, q) = (vec3(a, "position_m"), vec3(b, "position_m"));
    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
}

/// The rotation angle between two attitudes from their quaternions.
fn attitude_error(a: &Value, b: &Value) -> f64 {
    let qa = a["quat_wxyz"].as_array().unwrap();
    let qb = b["quat_wxyz"].as_array().unwrap();
    let d: f64 = (0..4)
        .map(|i| qa[i].as_f64().unwrap() * qb[i].as_f64().unwrap())
        .sum();
    2.0 * d.abs().min(1.0).acos()
}

#[test]
fn issue4_float32_wav_any_phase_round_trip_and_raw_stdin_is_identical() {
    let n = 40;
    let t = truth(n);
    let wav = path("f32.wav");
    let (mut worst_m, mut worst_rad) = (0.0f64, 0.0f64);
    for phase in ["0", "123.4", "-97", "180"] {
        let count = n.to_string();
        ok(&run(
            &[
                "simulate",
                "--capture",
                &wav,
                "--count",
                &count,
                "--phase-deg",
                phase,
                "--frame-offset",
                "17",
                "--transient-tau",
                "1",
            ],
            b"",
        ));
        let tracked = run(&["track", "--capture", &wav, "--frame-offset", "17"], b"");
        let poses = jsonl(ok(&tracked));
        assert_eq!(poses.len(), n);
        for (k, (p, q)) in poses.iter().zip(&t).enumerate() {
            assert_eq!(p["frame"], k as u64);
            worst_m = worst_m.max(position_error(p, q));
            worst_rad = worst_rad.max(attitude_error(p, q));
            let t_s = p["t_s"].as_f64().unwrap();
            assert!((t_s - (17.0 + 600.0 * k as f64) / 1e5).abs() < 1e-12);
            assert!(
                position_error(p, q) < 1e-6,
                "φ0 {phase} frame {k}: {p} vs {q}"
            );
            assert!(attitude_error(p, q) < 1e-6, "φ0 {phase} frame {k}");
            assert!(p.get("clipped").is_none());
        }
        // The same samples as raw f32 on stdin give the same records.
        let raw = run(
            &[
                "simulate",
                "--capture",
                "-",
                "--raw-f32",
                "--count",
                &count,
                "--phase-deg",
                phase,
                "--frame-offset",
                "17",
                "--transient-tau",
                "1",
            ],
            b"",
        );
        let piped = run(
            &[
                "track",
                "--capture",
                "-",
                "--raw-f32",
                "--channels",
                "3",
                "--sample-rate",
                "100000",
                "--frame-offset",
                "17",
            ],
            &ok(&raw).stdout,
        );
        assert_eq!(ok(&piped).stdout, tracked.stdout, "φ0 {phase}");
    }
    eprintln!(
        "float32 WAV round trip: worst position {worst_m:.2e} m, attitude {worst_rad:.2e} rad"
    );
}

fn position_rms(args: &[&str], detector: &str, t: &[Value]) -> f64 {
    let wav = path(&format!(
        "pcm-{}.wav",
        args.join("_").replace(['%', '.'], "")
    ));
    let count = t.len().to_string();
    let mut sim = vec!["simulate", "--capture", &wav, "--count", &count, "--pcm16"];
    sim.extend_from_slice(&["--phase-deg", "71", "--noise", "0.02%", "--seed", "3"]);
    sim.extend_from_slice(args);
    ok(&run(&sim, b""));
    let poses = jsonl(ok(&run(
        &["track", "--capture", &wav, "--detector", detector],
        b"",
    )));
    assert_eq!(poses.len(), t.len());
    let sum: f64 = poses
        .iter()
        .zip(t)
        .map(|(p, q)| position_error(p, q).powi(2))
        .sum();
    (sum / t.len() as f64).sqrt()
}

#[test]
fn issue4_pcm16_with_hum_stays_within_1_5x_and_a_plain_lock_in_does_not() {
    let t = truth(120);
    let clean = position_rms(&[], "least-squares", &t);
    let hum = position_rms(&["--hum", "1%", "--hum-hz", "50"], "least-squares", &t);
    let plain_clean = position_rms(&[], "plain-lock-in", &t);
    let plain_hum = position_rms(&["--hum", "1%", "--hum-hz", "50"], "plain-lock-in", &t);
    eprintln!(
        "position RMS: least squares {:.4} → {:.4} mm (×{:.2}), plain lock-in {:.4} → {:.4} mm (×{:.2})",
        clean * 1e3,
        hum * 1e3,
        hum / clean,
        plain_clean * 1e3,
        plain_hum * 1e3,
        plain_hum / plain_clean
    );
    assert!(clean < 2e-3, "{clean}");
    assert!(hum < 1.5 * clean, "hum leaks: {hum} vs {clean}");
    assert!(
        plain_hum > 1.5 * plain_clean,
        "the plain lock-in was expected to fail"
    );
}

#[test]
fn issue4_truncated_wav_names_the_file_and_offset_and_keeps_earlier_poses() {
    let wav = path("trunc.wav");
    ok(&run(&["simulate", "--capture", &wav, "--count", "5"], b""));
    let bytes = std::fs::read(&wav).unwrap();
    let cut = path("cut.wav");
    // Keep the header and 2.5 frames.
    let header = bytes.len() - 5 * 600 * 12;
    std::fs::write(&cut, &bytes[..header + 1500 * 12 + 7]).unwrap();
    let o = run(&["track", "--capture", &cut], b"");
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(err.contains(&cut) && err.contains("truncated"), "{err}");
    assert!(err.contains("sample offset 1500"), "{err}");
    assert_eq!(jsonl(&o).len(), 2, "the poses before the cut stay");
}

#[test]
fn issue4_truncated_raw_and_trailing_partial_frame() {
    let raw = run(
        &["simulate", "--capture", "-", "--raw-f32", "--count", "3"],
        b"",
    );
    let mut bytes = ok(&raw).stdout.clone();
    assert_eq!(bytes.len(), 3 * 600 * 12);
    // 100 complete samples past the last frame: a partial frame, not an error.
    let mut partial = bytes.clone();
    partial.extend(std::iter::repeat_n(0u8, 100 * 12));
    let o = run(&["track", "--capture", "-", "--raw-f32"], &partial);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(jsonl(&o).len(), 3);
    let err = stderr(&o);
    assert!(
        err.contains("partial frame") && err.contains("not a pose"),
        "{err}"
    );
    // A sample cut in the middle: an error with the offset.
    bytes.truncate(bytes.len() - 5);
    let file = path("cut.f32");
    std::fs::write(&file, &bytes).unwrap();
    let o = run(&["track", "--capture", &file, "--raw-f32"], b"");
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(
        err.contains(&file) && err.contains("sample offset 1799"),
        "{err}"
    );
    assert_eq!(jsonl(&o).len(), 2);
}

/// A 16-bit PCM WAV header with `channels` channels and `frames` samples of zeros.
fn wav_pcm16(channels: u16, frames: u32) -> Vec<u8> {
    let data_len = frames * channels as u32 * 2;
    let mut v = Vec::new();
    v.extend_from_slice(b"RIFF");
    v.extend_from_slice(&(36 + data_len).to_le_bytes());
    v.extend_from_slice(b"WAVEfmt ");
    v.extend_from_slice(&16u32.to_le_bytes());
    v.extend_from_slice(&1u16.to_le_bytes());
    v.extend_from_slice(&channels.to_le_bytes());
    v.extend_from_slice(&100_000u32.to_le_bytes());
    v.extend_from_slice(&(100_000 * channels as u32 * 2).to_le_bytes());
    v.extend_from_slice(&(channels * 2).to_le_bytes());
    v.extend_from_slice(&16u16.to_le_bytes());
    v.extend_from_slice(b"data");
    v.extend_from_slice(&data_len.to_le_bytes());
    v.resize(v.len() + data_len as usize, 0);
    v
}

#[test]
fn issue4_wrong_channel_count_and_bad_header() {
    let two = path("two.wav");
    std::fs::write(&two, wav_pcm16(2, 1200)).unwrap();
    let o = run(&["track", "--capture", &two], b"");
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(
        err.contains(&two) && err.contains("2 channel") && err.contains("sample offset 0"),
        "{err}"
    );
    let three = path("three.wav");
    std::fs::write(&three, wav_pcm16(3, 600)).unwrap();
    let o = run(&["track", "--capture", &three, "--channels", "4"], b"");
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--channels 4"), "{}", stderr(&o));
    // All-zero samples: a record with an error, not a failure.
    let o = run(&["track", "--capture", &three], b"");
    let recs = jsonl(ok(&o));
    assert_eq!(recs.len(), 1);
    assert!(recs[0]["error"].as_str().unwrap().contains("zeros"));
    let bad = path("bad.wav");
    std::fs::write(&bad, b"this is not a WAV file at all").unwrap();
    let o = run(&["track", "--capture", &bad], b"");
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(
        err.contains(&bad) && err.contains("not a readable WAV"),
        "{err}"
    );
    assert!(err.contains("sample offset 0"), "{err}");
    let o = run(&["track", "--capture", &path("missing.wav")], b"");
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("missing.wav"));
    // Usage errors exit 2.
    let o = run(&["track"], b"");
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn issue4_clipped_frames_are_flagged() {
    let wav = path("clip.wav");
    // Station 1 peaks near 1.8e4; a 1e4 full scale saturates it.
    let sim = run(
        &[
            "simulate",
            "--capture",
            &wav,
            "--pose",
            "0.3,30,45,10,30,45",
            "--count",
            "2",
            "--pcm16",
            "--full-scale",
            "10000",
        ],
        b"",
    );
    assert!(stderr(ok(&sim)).contains("saturate"));
    let o = run(&["track", "--capture", &wav, "--full-scale", "10000"], b"");
    let recs = jsonl(ok(&o));
    assert_eq!(recs.len(), 2);
    for r in &recs {
        assert!(r["clipped"].as_u64().unwrap() > 0, "{r}");
    }
    let o = run(
        &[
            "track",
            "--capture",
            &wav,
            "--full-scale",
            "10000",
            "--format",
            "csv",
        ],
        b"",
    );
    let text = String::from_utf8(ok(&o).stdout.clone()).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header
        .iter()
        .position(|h| *h == "clipped")
        .expect("a clipped column");
    assert_eq!(col, 24, "appended after the 24 earlier columns: {header:?}");
    let row: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert!(row[col].parse::<u64>().unwrap() > 0, "{row:?}");
}

#[test]
fn issue4_live_stdin_gets_each_pose_before_the_stream_ends() {
    let raw = run(
        &["simulate", "--capture", "-", "--raw-f32", "--count", "2"],
        b"",
    );
    let bytes = ok(&raw).stdout.clone();
    let mut child = emtrack()
        .args(["track", "--capture", "-", "--raw-f32"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut input = child.stdin.take().unwrap();
    let mut output = BufReader::new(child.stdout.take().unwrap());
    input.write_all(&bytes[..7200]).unwrap();
    input.flush().unwrap();
    let mut line = String::new();
    output.read_line(&mut line).unwrap();
    let v: Value = serde_json::from_str(&line).unwrap();
    assert_eq!(v["frame"], 0);
    input.write_all(&bytes[7200..]).unwrap();
    drop(input);
    line.clear();
    output.read_line(&mut line).unwrap();
    assert!(line.contains("\"frame\":1"));
    assert!(child.wait().unwrap().success());
}

#[test]
fn track_has_help_and_bench_reports_demodulation() {
    let o = run(&["track", "--help"], b"");
    assert!(String::from_utf8_lossy(&ok(&o).stdout).contains("--settle-samples"));
    let o = run(&["bench", "--json", "--batches", "1"], b"");
    let v: Value = serde_json::from_str(String::from_utf8_lossy(&ok(&o).stdout).trim()).unwrap();
    let m = v["demod_msamples_per_s"].as_f64().unwrap();
    assert!(m > 0.0 && m.is_finite(), "{m}");
}

#[test]
fn issue4_streamed_wav_with_a_placeholder_length_ends_at_eof() {
    // Recorders that pipe WAV to stdout cannot know the length and write a placeholder
    // (hound accepts one that is a whole number of samples; for 0xFFFFFFFF itself it
    // refuses the header, and raw f32 is the way to pipe).
    let wav = path("stream.wav");
    ok(&run(&["simulate", "--capture", &wav, "--count", "3"], b""));
    let mut bytes = std::fs::read(&wav).unwrap();
    let data = bytes.windows(4).position(|w| w == b"data").unwrap();
    bytes[data + 4..data + 8].copy_from_slice(&(u32::MAX / 12 * 12).to_le_bytes());
    let o = run(&["track", "--capture", "-"], &bytes);
    assert_eq!(jsonl(ok(&o)).len(), 3, "{}", stderr(&o));
    // Cut inside a sample: still truncated.
    bytes.truncate(bytes.len() - 5);
    let o = run(&["track", "--capture", "-"], &bytes);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("<stdin>") && stderr(&o).contains("sample offset 1799"));
}

#[test]
fn review_unusable_framing_values_are_usage_errors() {
    let dir = std::env::temp_dir().join(format!("emtrack-track-review-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let wav = dir.join("c.wav");
    let sim = run(
        &[
            "simulate",
            "--capture",
            wav.to_str().unwrap(),
            "--count",
            "2",
        ],
        b"",
    );
    assert!(sim.status.success());
    for flags in [
        &["--carrier-hz", "0"][..],
        &["--carrier-hz", "12345"][..],
        &["--slot-samples", "0"][..],
        &["--settle-samples", "200"][..],
        &["--full-scale", "0"][..],
    ] {
        let mut args = vec!["track", "--capture", wav.to_str().unwrap()];
        args.extend_from_slice(flags);
        let o = run(&args, b"");
        assert_eq!(
            o.status.code(),
            Some(2),
            "{flags:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let o = run(
        &["track", "--capture", "-", "--raw-f32", "--channels", "2"],
        b"",
    );
    assert_eq!(o.status.code(), Some(2));
}
