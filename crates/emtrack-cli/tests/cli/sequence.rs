//! Recordings: `track`/`serve --record`, `serve --replay`, `convert`, and
//! `calibrate pivot FILE.igs.mha`.

use std::path::PathBuf;

use crate::common::run;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("emtrack-cli-seq-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn ok(args: &[&str]) -> String {
    let o = run(args, b"");
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

fn plus_file(name: &str) -> String {
    concat!(env!("CARGO_MANIFEST_DIR"), "/../emtrack-io/tests/data/").to_string() + name
}

fn json_lines(text: &str) -> Vec<serde_json::Value> {
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn convert_reads_a_plus_recording_of_three_tools() {
    let file = plus_file("WaterTankBottomTranslationTrackerBuffer-4frames.igs.mha");
    let records = json_lines(&ok(&["convert", &file]));
    assert_eq!(records.len(), 12);
    let stylus = &records[2];
    assert_eq!(stylus["frame"], 0);
    assert_eq!(stylus["t_s"], 7415.679586);
    assert_eq!(stylus["sensor"], "StylusToTracker");
    assert_eq!(stylus["status"], "OK");
    let p = stylus["position_m"].as_array().unwrap();
    assert!((p[0].as_f64().unwrap() - 0.50542).abs() < 1e-15);
    assert!((p[1].as_f64().unwrap() + 0.128476).abs() < 1e-15);
    // The NRRD file's stylus is INVALID: an error record, no pose.
    let nrrd = plus_file("NwirePhantomFreehand-3frames.igs.nrrd");
    let out = ok(&["convert", &nrrd, "--transform", "StylusToTracker"]);
    let records = json_lines(&out);
    assert_eq!(records.len(), 3);
    assert_eq!(records[0]["error"], "status INVALID");
    assert!(records[0].get("position_m").is_none());
    let csv = ok(&[
        "convert",
        &nrrd,
        "--format",
        "csv",
        "--transform",
        "ProbeToTracker",
    ]);
    assert_eq!(csv.lines().count(), 4);
    assert!(
        csv.lines()
            .nth(1)
            .unwrap()
            .starts_with("0,345.627957,ProbeToTracker,OK,-0.190886,")
    );
    let o = run(&["convert", &file, "--transform", "Nothing"], b"");
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("no transform Nothing in the file (found: ProbeToTracker, ReferenceToTracker, StylusToTracker)"), "{e}");
}

#[test]
fn serve_records_what_it_streams_and_replays_it() {
    let rec = tmp("demo.igs.mha");
    let rec_s = rec.to_str().unwrap();
    ok(&[
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--count",
        "25",
        "--rate-hz",
        "500",
        "--record",
        rec_s,
    ]);
    let first = json_lines(&ok(&["convert", rec_s]));
    assert_eq!(first.len(), 25);
    assert!(
        first
            .iter()
            .all(|r| r["sensor"] == "SensorToTracker" && r["status"] == "OK")
    );
    // Frame times: 500 Hz.
    let t24 = first[24]["t_s"].as_f64().unwrap() - first[0]["t_s"].as_f64().unwrap();
    assert!((t24 - 24.0 / 500.0).abs() < 0.02, "{t24}");
    // Replayed unpaced into a second recording (NRRD): the same transforms, the same
    // relative times.
    let again = tmp("again.seq.nrrd");
    let again_s = again.to_str().unwrap();
    ok(&[
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--replay",
        rec_s,
        "--rate-hz",
        "0",
        "--record",
        again_s,
    ]);
    let second = json_lines(&ok(&["convert", again_s]));
    assert_eq!(second.len(), 25);
    let t0 = first[0]["t_s"].as_f64().unwrap();
    for (a, b) in first.iter().zip(&second) {
        assert_eq!(a["matrix_mm"], b["matrix_mm"]);
        let dt = a["t_s"].as_f64().unwrap() - t0 - b["t_s"].as_f64().unwrap();
        assert!(dt.abs() < 1e-9, "{dt}");
    }
    // --loop goes on past the end, times still increasing.
    let looped = tmp("loop.igs.mha");
    let looped_s = looped.to_str().unwrap();
    ok(&[
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--replay",
        rec_s,
        "--loop",
        "--rate-hz",
        "0",
        "--count",
        "60",
        "--record",
        looped_s,
    ]);
    let third = json_lines(&ok(&["convert", looped_s]));
    assert_eq!(third.len(), 60);
    assert_eq!(third[50]["matrix_mm"], first[0]["matrix_mm"]);
    let times: Vec<f64> = third.iter().map(|r| r["t_s"].as_f64().unwrap()).collect();
    assert!(times.windows(2).all(|w| w[1] > w[0]), "{times:?}");
}

#[test]
fn record_refuses_bad_names_and_its_own_input() {
    let o = run(
        &["serve", "--listen", "127.0.0.1:0", "--record", "out.txt"],
        b"",
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("FILE.igs.mha (MetaIO) or FILE.seq.nrrd"));
    let file = plus_file("SyntheticTrackerBuffer20.igs.mha");
    let o = run(
        &[
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--replay",
            &file,
            "--record",
            &file,
        ],
        b"",
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("would overwrite the input"));
    // A bad file to replay: named, with the frame and field, before listening.
    let bad = tmp("bad.igs.mha");
    let text = std::fs::read_to_string(&file).unwrap().replace(
        "Seq_Frame0003_ToolToTrackerTransform = 0.36",
        "Seq_Frame0003_ToolToTrackerTransform = x",
    );
    std::fs::write(&bad, text).unwrap();
    let o = run(
        &[
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--replay",
            bad.to_str().unwrap(),
        ],
        b"",
    );
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("bad.igs.mha: frame 3: ToolToTrackerTransform: \"x\" is not a finite number"),
        "{e}"
    );
    assert!(!e.contains("listening"), "{e}");
}

#[test]
fn track_records_every_frame_at_its_frame_time() {
    let wav = tmp("cap.wav");
    let wav_s = wav.to_str().unwrap();
    ok(&["simulate", "--capture", wav_s, "--count", "6"]);
    let rec = tmp("track.igs.mha");
    let rec_s = rec.to_str().unwrap();
    let poses = json_lines(&ok(&["track", wav_s, "--record", rec_s]));
    let recorded = json_lines(&ok(&["convert", rec_s]));
    assert_eq!(recorded.len(), poses.len());
    for (p, r) in poses.iter().zip(&recorded) {
        assert_eq!(p["t_s"], r["t_s"]);
        assert_eq!(p["frame"], r["frame"]);
        let (a, b) = (
            p["position_m"].as_array().unwrap(),
            r["position_m"].as_array().unwrap(),
        );
        for k in 0..3 {
            assert!((a[k].as_f64().unwrap() - b[k].as_f64().unwrap()).abs() < 1e-15);
        }
    }
}

/// A sequence file written here, independently of emtrack's writer, from pose records:
/// PLUS's older form (`DimSize = 1 1 N`, `MET_UCHAR`, N pixel bytes).
fn plus_style_file(records: &[serde_json::Value]) -> String {
    let mut text = String::from(
        "ObjectType = Image\nNDims = 3\nBinaryData = True\nBinaryDataByteOrderMSB = False\n\
         CompressedData = False\nTransformMatrix = 1 0 0 0 1 0 0 0 1\nOffset = 0 0 0\n\
         CenterOfRotation = 0 0 0\nAnatomicalOrientation = RAI\nElementSpacing = 1 1 1\n\
         CustomFrameFieldNames = StylusToTrackerTransform Timestamp FrameNumber StylusToTrackerTransformStatus\n",
    );
    for (k, r) in records.iter().enumerate() {
        let p: Vec<f64> = r["position_m"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let q: Vec<f64> = r["quat_wxyz"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
        // tracker_from_sensor of the unit quaternion, row-major.
        let m = [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ];
        let mut numbers = Vec::new();
        for i in 0..3 {
            numbers.extend([m[i][0], m[i][1], m[i][2], p[i] * 1000.0].map(|v| format!("{v:e}")));
        }
        numbers.extend(["0", "0", "0", "1"].map(String::from));
        text += &format!(
            "Seq_Frame{k:04}_FrameNumber = {}\nSeq_Frame{k:04}_StylusToTrackerTransformStatus = {}\n\
             Seq_Frame{k:04}_Timestamp = {}\nSeq_Frame{k:04}_StylusToTrackerTransform = {} \n",
            k + 1,
            if k == 5 { "INVALID" } else { "OK" },
            k as f64 * 0.05,
            numbers.join(" ")
        );
    }
    let n = records.len();
    text += &format!(
        "DimSize = 1 1 {n}              \nElementType = MET_UCHAR\nElementDataFile = LOCAL\n"
    );
    text += &"\0".repeat(n);
    text
}

#[test]
fn calibrate_pivot_reads_a_sequence_file() {
    let records_text = ok(&[
        "calibrate",
        "simulate-pivot",
        "--count",
        "60",
        "--spin-deg",
        "20",
    ]);
    let records = json_lines(&records_text);
    let jsonl = tmp("pivot.jsonl");
    std::fs::write(&jsonl, &records_text).unwrap();
    let seq = tmp("pivot.igs.mha");
    std::fs::write(&seq, plus_style_file(&records)).unwrap();
    let reference: serde_json::Value = serde_json::from_str(&ok(&[
        "calibrate",
        "pivot",
        jsonl.to_str().unwrap(),
        "--json",
    ]))
    .unwrap();
    for flags in [
        &["--transform", "StylusToTracker"][..],
        &["--sensor", "Stylus"],
        &[],
    ] {
        let mut args = vec!["calibrate", "pivot", seq.to_str().unwrap(), "--json"];
        args.extend_from_slice(flags);
        let got: serde_json::Value = serde_json::from_str(&ok(&args)).unwrap();
        // Frame 5 is INVALID: skipped.
        assert_eq!(got["skipped"], 1, "{flags:?}");
        assert_eq!(got["poses"], 59);
        for k in 0..3 {
            let (a, b) = (
                &got["tip_from_sensor_m"][k],
                &reference["tip_from_sensor_m"][k],
            );
            assert!(
                (a.as_f64().unwrap() - b.as_f64().unwrap()).abs() < 1e-6,
                "{a} {b}"
            );
        }
    }
    let o = run(
        &[
            "calibrate",
            "pivot",
            seq.to_str().unwrap(),
            "--transform",
            "ReferenceToTracker",
        ],
        b"",
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains("no transform ReferenceToTracker in the file (found: StylusToTracker)")
    );
}

#[test]
fn a_recording_of_the_tools_demo_gives_back_its_tip_by_pivot_calibration() {
    let rec = tmp("tools.igs.mha");
    let rec_s = rec.to_str().unwrap();
    ok(&[
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--demo",
        "tools",
        "--count",
        "300",
        "--rate-hz",
        "0",
        "--record",
        rec_s,
    ]);
    let records = json_lines(&ok(&["convert", rec_s]));
    assert_eq!(records.len(), 4 * 300);
    let mut names: Vec<&str> = records[..4]
        .iter()
        .map(|r| r["sensor"].as_str().unwrap())
        .collect();
    names.sort_unstable();
    assert_eq!(
        names,
        [
            "ReferenceToTracker",
            "StylusTipToReference",
            "StylusToReference",
            "StylusToTracker"
        ]
    );
    // The demo's stylus (emtrack_core::pivot_motion): tip (0, 0, 0.12) m of the sensor,
    // pivot (0.30, 0.05, −0.06) m; the recording is noisy (signal noise), so within 1 mm.
    let got: serde_json::Value = serde_json::from_str(&ok(&[
        "calibrate",
        "pivot",
        rec_s,
        "--sensor",
        "Stylus",
        "--json",
    ]))
    .unwrap();
    let close = |key: &str, want: [f64; 3]| {
        for (k, w) in want.iter().enumerate() {
            let v = got[key][k].as_f64().unwrap();
            assert!((v - w).abs() < 1e-3, "{key}[{k}] = {v}, want {w}");
        }
    };
    close("tip_from_sensor_m", [0.0, 0.0, 0.12]);
    close("pivot_m", [0.30, 0.05, -0.06]);
    assert_eq!(got["poses"], 300);
}

#[test]
fn a_recording_stopped_by_ctrl_c_is_a_valid_file() {
    use std::process::Stdio;
    for name in ["sigint.igs.mha", "sigint.seq.nrrd"] {
        let rec = tmp(name);
        let rec_s = rec.to_str().unwrap();
        let child = crate::common::emtrack()
            .args([
                "serve",
                "--listen",
                "127.0.0.1:0",
                "--rate-hz",
                "200",
                "--record",
                rec_s,
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(700));
        let killed = std::process::Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status()
            .unwrap();
        assert!(killed.success());
        let out = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(0), "{stderr}");
        let records = json_lines(&ok(&["convert", rec_s]));
        assert!(records.len() > 10, "{} frames; {stderr}", records.len());
        assert!(
            stderr.contains(&format!("recorded {} frames to", records.len())),
            "{stderr}"
        );
    }
}
