//! Build your own tracker: `excite` (the drive), `simulate --plant` (the hardware in
//! between), `track --sync auto --reference-channel` (frame lock, current
//! normalization), `calibrate phase`, and `track --emit matrices` → `calibrate points`.

use std::path::PathBuf;
use std::process::Output;

use emtrack_core::{EulerAngles, Pose, SphericalPosition};
use serde_json::Value;

use crate::common::run;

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
    let d = std::env::temp_dir().join(format!("emtrack-excite-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn path(name: &str) -> String {
    dir().join(name).display().to_string()
}

/// Reads a WAV file back with emtrack's own reader: (channels, rate, encoding, values
/// in full-scale units).
fn read_wav(p: &str) -> (usize, u32, emtrack_io::wav::Encoding, Vec<f32>) {
    let mut r = std::io::BufReader::new(std::fs::File::open(p).unwrap());
    let h = emtrack_io::wav::read_header(&mut r).unwrap();
    let mut s = emtrack_io::wav::SampleReader::wav(r, &h, 1.0);
    let mut out = Vec::new();
    let mut buf = vec![0.0f32; 4096 * h.channels as usize];
    loop {
        let n = s.read(&mut buf).unwrap();
        out.extend_from_slice(&buf[..n]);
        if n < buf.len() {
            break;
        }
    }
    (h.channels as usize, h.sample_rate_hz, s.encoding(), out)
}

#[test]
fn excite_wav_levels_and_waveform_in_float_pcm16_and_pcm24() {
    let omega = std::f64::consts::TAU * 6000.0 / 48000.0;
    for (flag, bits, tol) in [
        ("", emtrack_io::wav::Encoding::F32, 1e-6),
        ("--pcm16", emtrack_io::wav::Encoding::I16, 0.6 / 32767.0),
        ("--pcm24", emtrack_io::wav::Encoding::I24, 0.6 / 8_388_607.0),
    ] {
        let p = path(&format!("drive{flag}.wav"));
        let mut args = vec![
            "excite",
            "--preset",
            "48k",
            "--frames",
            "3",
            "--idle-slot",
            "--amplitude",
            "0.7",
            "--marker",
            &p,
        ];
        if !flag.is_empty() {
            args.insert(1, flag);
        }
        let o = run(&args, b"");
        ok(&o);
        let (channels, rate, enc, v) = read_wav(&p);
        assert_eq!((channels, rate, enc), (4, 48000, bits));
        assert_eq!(v.len(), 3 * 4 * 192 * 4, "{flag}: 3 frames of 4 slots");
        for (k, x) in v.chunks_exact(4).enumerate() {
            let slot = (k / 192) % 4;
            let c = 0.7 * (omega * k as f64).cos();
            for (t, &xt) in x.iter().take(3).enumerate() {
                let want = if t == slot { c } else { 0.0 };
                assert!(
                    (xt as f64 - want).abs() <= tol,
                    "{flag} sample {k} coil {t}"
                );
            }
            let marker = if slot == 0 { c } else { 0.0 };
            assert!((x[3] as f64 - marker).abs() <= tol, "{flag} marker {k}");
        }
        let peak = v.iter().fold(0.0f32, |a, x| a.max(x.abs())) as f64;
        assert!((peak - 0.7).abs() <= tol, "{flag}: peak {peak}");
    }
}

#[test]
fn excite_streams_raw_f32_to_stdout_and_refuses_bad_drives() {
    let o = run(&["excite", "--frames", "2", "--raw-f32", "-"], b"");
    ok(&o);
    assert_eq!(o.stdout.len(), 2 * 600 * 3 * 4);
    // The same samples as the WAV.
    let p = path("same.wav");
    ok(&run(&["excite", "--frames", "2", &p], b""));
    let (_, _, _, wav) = read_wav(&p);
    let raw: Vec<f32> = o
        .stdout
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    assert_eq!(raw, wav);
    // A WAV stream to stdout carries placeholder lengths and is read back whole.
    let o = run(&["excite", "--frames", "2", "-"], b"");
    ok(&o);
    assert_eq!(&o.stdout[40..44], &[0xFF; 4]);
    assert_eq!(o.stdout.len(), 44 + 2 * 600 * 3 * 4);
    for bad in [
        vec!["excite", "--ramp-samples", "41", "x.wav"],
        vec!["excite", "--amplitude", "1.5", "x.wav"],
        vec!["excite", "--carrier-hz", "10100", "x.wav"],
        vec![
            "excite",
            "--preset",
            "48k",
            "--slot-samples",
            "100",
            "x.wav",
        ],
        vec!["excite", "--pcm16", "--raw-f32", "x.wav"],
    ] {
        let o = run(&bad, b"");
        assert_eq!(o.status.code(), Some(2), "{bad:?}: {}", stderr(&o));
    }
}

const FS: &str = "250000";
const POSE: &str = "0.3,30,45,10,30,45";

/// A plant capture; `real` adds what real hardware has (phases, latency, clock offset,
/// drift), the ideal one has none of it.
fn plant(out: &str, pose: &str, frames: usize, real: Option<(f64, f64)>, extra: &[&str]) {
    let count = frames.to_string();
    let mut a = vec![
        "simulate",
        "--capture",
        out,
        "--plant",
        "--pose",
        pose,
        "--count",
        &count,
        "--idle-slot",
        "--ramp-samples",
        "20",
        "--reference-channel",
        "3",
        "--reference-amplitude",
        "100000",
        "--bits",
        "24",
        "--sample-noise",
        "20",
        "--full-scale",
        FS,
        "--seed",
        "11",
    ];
    let (lat, ppm);
    if let Some((l, p)) = real {
        lat = l.to_string();
        ppm = p.to_string();
        a.extend([
            "--latency-samples",
            &lat,
            "--clock-ppm",
            &ppm,
            "--current-drift",
            "0.05",
            "--receiver-phase-deg",
            "0,10,20",
            "--slot-phase-deg",
            "0,5,-5",
        ]);
    }
    if !extra.contains(&"--channels") {
        a.extend(["--channels", "4"]);
    }
    a.extend(extra);
    ok(&run(&a, b""));
}

const READ: [&str; 5] = [
    "--idle-slot",
    "--reference-channel",
    "3",
    "--reference-amplitude",
    "100000",
];

fn track(capture: &str, extra: &[&str]) -> (Vec<Value>, String) {
    let mut a = vec!["track", capture];
    a.extend(READ);
    a.extend(extra);
    let o = run(&a, b"");
    ok(&o);
    (jsonl(&o), stderr(&o))
}

fn truth(pose: &str) -> ([f64; 3], [f64; 4]) {
    let v: Vec<f64> = pose.split(',').map(|t| t.parse().unwrap()).collect();
    let p = Pose::from_spherical_euler(
        SphericalPosition::from_degrees(v[0], v[1], v[2]),
        EulerAngles::from_degrees(v[3], v[4], v[5]),
    );
    (p.position_m.into(), p.quat_wxyz())
}

/// RMS position (m) and attitude (rad) error of the solved records.
fn rms(records: &[Value], pose: &str) -> (f64, f64, usize) {
    let (p0, q0) = truth(pose);
    let (mut sp, mut sa, mut n) = (0.0, 0.0, 0);
    for r in records.iter().filter(|r| r.get("error").is_none()) {
        let p: Vec<f64> = serde_json::from_value(r["position_m"].clone()).unwrap();
        let q: Vec<f64> = serde_json::from_value(r["quat_wxyz"].clone()).unwrap();
        sp += (0..3).map(|i| (p[i] - p0[i]).powi(2)).sum::<f64>();
        let d: f64 = (0..4).map(|i| q[i] * q0[i]).sum::<f64>().abs().min(1.0);
        sa += (2.0 * d.acos()).powi(2);
        n += 1;
    }
    ((sp / n as f64).sqrt(), (sa / n as f64).sqrt(), n)
}

#[test]
fn issue12_closed_loop_locks_within_two_frames_and_matches_the_ideal_plant_after_phase_calibration()
{
    let frames = 300;
    // The reference: no phases, no drift, no latency, no clock offset, known framing.
    let ideal = path("ideal.wav");
    plant(&ideal, POSE, frames, None, &[]);
    let (recs, _) = track(&ideal, &[]);
    assert!(recs.iter().all(|r| r.get("error").is_none()));
    let (base_p, base_a, n) = rms(&recs, POSE);
    assert_eq!(n, frames);
    // Latency anywhere in a frame (of 800 samples), both signs of a 100 ppm offset.
    for (latency, ppm) in [(333.3, 100.0), (799.5, -100.0), (57.25, -100.0)] {
        let real = path("real.wav");
        plant(&real, POSE, frames, Some((latency, ppm)), &[]);
        // The phase calibration from a capture at another fixed pose.
        let cal_capture = path("cal.wav");
        plant(
            &cal_capture,
            "0.25,-20,60,30,-20,10",
            60,
            Some((latency, ppm)),
            &[],
        );
        let cal = path("phase.toml");
        let mut a = vec!["calibrate", "phase", &cal_capture, "--sync", "auto"];
        a.extend(READ);
        a.extend(["--output", &cal]);
        ok(&run(&a, b""));
        let t: toml::Table = std::fs::read_to_string(&cal).unwrap().parse().unwrap();
        let phases: Vec<f64> = t["receiver_phase_deg"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_float().unwrap())
            .collect();
        for (got, want) in phases.iter().zip([0.0, 10.0, 20.0]) {
            assert!((got - want).abs() < 0.05, "{latency} {ppm}: {phases:?}");
        }
        // Uncalibrated, the phases cost millimetres and every frame says so.
        let (raw, _) = track(&real, &["--sync", "auto"]);
        let (p_raw, _, _) = rms(&raw, POSE);
        assert!(p_raw > 1e-3, "{p_raw}");
        // Calibrated.
        let (recs, err) = track(&real, &["--sync", "auto", "--gains", &cal]);
        let first = recs
            .iter()
            .position(|r| r["lock"] == "locked")
            .expect("locked");
        assert!(
            first <= 2,
            "{latency} {ppm}: locked at frame {first}\n{err}"
        );
        for r in &recs[..first] {
            assert!(r.get("error").is_some() && r["lock"] == "searching", "{r}");
        }
        assert!(recs[first..].iter().all(|r| r["lock"] == "locked"), "{err}");
        assert!(err.contains("frame lock"), "{err}");
        let (p, a, n) = rms(&recs, POSE);
        assert!(n + 3 >= frames, "{n}");
        assert!(
            p <= 1.1 * base_p && a <= 1.1 * base_a,
            "latency {latency}, {ppm} ppm: position RMS {p:.3e} m vs {base_p:.3e}, attitude {a:.3e} rad vs {base_a:.3e}"
        );
        eprintln!(
            "latency {latency}, {ppm} ppm: locked at frame {first}; position RMS {p:.3e} m ({:.3}× the ideal plant's {base_p:.3e}), attitude {a:.3e} rad ({:.3}×)",
            p / base_p,
            a / base_a
        );
        let q = recs[first]["quadrature"].as_f64().unwrap();
        assert!(q < 1e-3, "quadrature {q}");
    }
}

#[test]
fn issue12_dropped_block_relocks_within_two_frames() {
    let capture = path("drop.wav");
    plant(
        &capture,
        POSE,
        60,
        Some((120.0, 80.0)),
        &["--drop-samples", "20000,1234"],
    );
    let (recs, err) = track(&capture, &["--sync", "auto"]);
    let lost = recs
        .iter()
        .position(|r| r["lock"] == "lost")
        .unwrap_or_else(|| panic!("no loss of lock\n{err}"));
    assert!(err.contains("lost frame lock"), "{err}");
    let again = lost
        + recs[lost..]
            .iter()
            .position(|r| r["lock"] == "locked")
            .expect("locked again");
    assert!(
        again - lost <= 2,
        "re-locked {} frames after the loss",
        again - lost
    );
    // Nothing unlocked has a pose; everything locked afterwards is accurate.
    for r in &recs {
        assert_eq!(r.get("error").is_none(), r["lock"] == "locked", "{r}");
    }
    // (The plant's phases are not calibrated here: compare with the frames before.)
    let pos = |r: &Value| -> Vec<f64> { serde_json::from_value(r["position_m"].clone()).unwrap() };
    let before: Vec<Vec<f64>> = recs[..lost]
        .iter()
        .filter(|r| r.get("error").is_none())
        .map(pos)
        .collect();
    assert!(before.len() >= 10);
    let mean: Vec<f64> = (0..3)
        .map(|i| before.iter().map(|p| p[i]).sum::<f64>() / before.len() as f64)
        .collect();
    for r in &recs[again..] {
        let p = pos(r);
        let d = (0..3).map(|i| (p[i] - mean[i]).powi(2)).sum::<f64>().sqrt();
        assert!(
            d < 5e-4,
            "frame {} is {d} m from the frames before the drop",
            r["frame"]
        );
    }
}

#[test]
fn issue12_cyclic_slot_shift_is_detected_never_a_valid_looking_pose() {
    let capture = path("shift.wav");
    plant(&capture, POSE, 20, None, &[]);
    // One and two slots off: every frame is an error record saying why.
    for offset in ["200", "400", "600"] {
        let (recs, _) = track(&capture, &["--frame-offset", offset]);
        assert!(!recs.is_empty());
        for r in &recs {
            let e = r["error"]
                .as_str()
                .unwrap_or_else(|| panic!("{offset}: {r}"));
            assert!(e.contains("misframed"), "{e}");
        }
    }
    // --sync auto finds the right order itself.
    let (recs, _) = track(&capture, &["--frame-offset", "200", "--sync", "auto"]);
    let (p, _, n) = rms(&recs, POSE);
    assert!(n >= 17 && p < 1e-3, "{n} {p}");
    // --sync auto needs the idle slot.
    let o = run(
        &["track", &capture, "--sync", "auto", "--channels", "4"],
        b"",
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn issue12_receiver_channel_map_reads_receivers_anywhere() {
    let a = path("map_a.wav");
    let b = path("map_b.wav");
    plant(&a, POSE, 10, None, &[]);
    plant(
        &b,
        POSE,
        10,
        None,
        &["--channels", "6", "--receiver-channels", "5,2,4"],
    );
    let (ra, _) = track(&a, &[]);
    let (rb, _) = track(&b, &["--receiver-channels", "5,2,4"]);
    assert_eq!(ra.len(), rb.len());
    // The same poses (up to the noise, drawn for 6 channels instead of 4).
    for (x, y) in ra.iter().zip(&rb) {
        let p: Vec<f64> = serde_json::from_value(x["position_m"].clone()).unwrap();
        let q: Vec<f64> = serde_json::from_value(y["position_m"].clone()).unwrap();
        let d = (0..3).map(|i| (p[i] - q[i]).powi(2)).sum::<f64>().sqrt();
        assert!(d < 3e-4, "{d}");
    }
    for bad in [
        vec!["--receiver-channels", "0,1"],
        vec!["--receiver-channels", "0,1,1"],
        vec!["--receiver-channels", "0,1,9"],
        vec!["--receiver-channels", "0,1,3"],
    ] {
        let mut args = vec!["track", &b];
        args.extend(READ);
        args.extend(bad.iter().copied());
        let o = run(&args, b"");
        assert_eq!(o.status.code(), Some(2), "{bad:?}: {}", stderr(&o));
    }
}

/// The jig of the calibration test: poses in front of the transmitter.
fn jig_poses() -> Vec<String> {
    (0..12)
        .map(|k| {
            let kf = k as f64;
            format!(
                "{},{},{},{},{},{}",
                0.2 + 0.02 * kf,
                -50.0 + 9.0 * kf,
                50.0 + 7.0 * (kf * 1.3).sin() * 5.0,
                20.0 * (kf * 0.7).cos(),
                15.0 * (kf * 1.1).sin(),
                30.0 * (kf * 0.5).sin()
            )
        })
        .collect()
}

#[test]
fn issue12_emit_matrices_then_calibrate_points_reproduces_the_ideal_calibration() {
    let per_pose = 8;
    let mut capture = Vec::new();
    let mut known = String::new();
    let mut ideal = String::new();
    for (i, pose) in jig_poses().iter().enumerate() {
        let seed = (i + 1).to_string();
        let o = run(
            &[
                "simulate",
                "--capture",
                "-",
                "--raw-f32",
                "--plant",
                "--pose",
                pose,
                "--count",
                &per_pose.to_string(),
                "--sample-noise",
                "20",
                "--seed",
                &seed,
            ],
            b"",
        );
        capture.extend_from_slice(&ok(&o).stdout);
        let (p, q) = truth(pose);
        let first = i * per_pose;
        known.push_str(&format!(
            "{}\n",
            serde_json::json!({"frames": [first, first + per_pose - 1], "position_m": p, "quat_wxyz": q})
        ));
        let m = run(&["simulate", "--pose", pose, "--format", "jsonl"], b"");
        let s: Value = serde_json::from_slice(&ok(&m).stdout).unwrap();
        ideal.push_str(&format!(
            "{}\n",
            serde_json::json!({"position_m": p, "quat_wxyz": q, "s": s["s"]})
        ));
    }
    let o = run(&["track", "-", "--raw-f32", "--emit", "matrices"], &capture);
    let matrices = ok(&o).stdout.clone();
    let recs = jsonl(&o);
    assert_eq!(recs.len(), 12 * per_pose);
    for r in &recs {
        for key in ["frame", "t_s", "s", "s_quadrature", "clipped"] {
            assert!(r.get(key).is_some(), "{key}: {r}");
        }
    }
    let (m, p) = (path("m.jsonl"), path("p.jsonl"));
    std::fs::write(&m, &matrices).unwrap();
    std::fs::write(&p, &known).unwrap();
    let from_capture = path("from_capture.toml");
    ok(&run(
        &[
            "calibrate",
            "points",
            "--capture-matrices",
            &m,
            "--poses",
            &p,
            "--output",
            &from_capture,
        ],
        b"",
    ));
    let from_ideal = path("from_ideal.toml");
    ok(&run(
        &["calibrate", "points", "-", "--output", &from_ideal],
        ideal.as_bytes(),
    ));
    let read = |f: &str, key: &str| -> Vec<f64> {
        let t: toml::Table = std::fs::read_to_string(f).unwrap().parse().unwrap();
        t[key]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| {
                row.as_array()
                    .unwrap()
                    .iter()
                    .map(|v| v.as_float().unwrap())
            })
            .collect()
    };
    let g = read(&from_capture, "gains");
    let e = read(&from_capture, "gain_std_err");
    let g0 = read(&from_ideal, "gains");
    for k in 0..9 {
        assert!(e[k] > 0.0 && e[k] < 0.01 * g[k], "{e:?}");
        assert!(
            (g[k] - g0[k]).abs() <= 3.0 * e[k],
            "gain {k}: {} from the capture, {} ideal, σ {}",
            g[k],
            g0[k],
            e[k]
        );
    }
    // A pose range without matrices is an error naming the line.
    std::fs::write(
        &p,
        format!(
            "{known}{}\n",
            r#"{"frames": [500, 510], "position_m": [0.3,0,0], "quat_wxyz": [1,0,0,0]}"#
        ),
    )
    .unwrap();
    let o = run(
        &[
            "calibrate",
            "points",
            "--capture-matrices",
            &m,
            "--poses",
            &p,
            "--output",
            &from_capture,
        ],
        b"",
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("line 13"), "{}", stderr(&o));
}

#[test]
fn issue12_sync_on_the_receivers_alone_through_mains_hum() {
    // No reference channel: the idle slot is found on the receivers, with 1 % of full
    // scale of 50 Hz hum on them (the first difference of the energy removes it).
    let capture = path("hum.wav");
    plant(&capture, POSE, 40, Some((431.0, -60.0)), &["--hum", "1%"]);
    let o = run(
        &[
            "track",
            &capture,
            "--idle-slot",
            "--sync",
            "auto",
            "--channels",
            "4",
        ],
        b"",
    );
    let recs = jsonl(ok(&o));
    let first = recs
        .iter()
        .position(|r| r["lock"] == "locked")
        .unwrap_or_else(|| panic!("{}", stderr(&o)));
    assert!(first <= 2, "{first}");
    assert!(recs[first..].iter().all(|r| r["lock"] == "locked"));
    // A reference channel that does not exist, or is a receiver, is a usage error.
    for bad in [["--reference-channel", "4"], ["--reference-channel", "1"]] {
        let mut a = vec!["track", capture.as_str(), "--idle-slot"];
        a.extend(bad);
        let o = run(&a, b"");
        assert_eq!(o.status.code(), Some(2), "{bad:?}: {}", stderr(&o));
    }
}

#[test]
fn issue12_demo_shows_the_closed_loop() {
    let o = run(&["demo", "--closed-loop", "--poses", "300"], b"");
    let text = String::from_utf8(ok(&o).stdout.clone()).unwrap();
    let row = |name: &str| -> Vec<f64> {
        let line = text
            .lines()
            .find(|l| l.trim_start().starts_with(name))
            .unwrap_or_else(|| panic!("{name}:\n{text}"));
        line[line.find(name).unwrap() + name.len()..]
            .split_whitespace()
            .map(|v| v.parse().unwrap())
            .collect()
    };
    let ideal = row("ideal (no phases, known framing)");
    let raw = row("real, phases not calibrated");
    let cal = row("real, phases calibrated");
    assert!(text.contains("lock at record 1"), "{text}");
    assert!(raw[0] > 3.0 * ideal[0], "{text}");
    assert!(
        cal[0] <= 1.1 * ideal[0] && cal[2] <= 1.1 * ideal[2],
        "{text}"
    );
}
