//! `track --tracker-config`: several sensors on one capture, tools and a reference,
//! statuses (issue 14). The captures are synthesized here with emtrack-dsp's
//! synthesizer (four sensors on twelve channels, raw f32), the expected poses computed
//! from the truth.

use std::path::{Path, PathBuf};

use emtrack_core::nalgebra::{Matrix3, Vector3};
use emtrack_core::{EulerAngles, GainMatrix, Pose, SphericalPosition, signal_matrix};
use emtrack_dsp::{Framing, Gaussian, Impairments, SensorSignal, Synthesizer};
use serde_json::Value;

use crate::common::run;

/// Noise per sample (signal units; the full scale is 250 000).
const NOISE_RMS: f64 = 5.0;
const TIP_M: [f64; 3] = [0.0, 0.0, 0.12];

fn pose(r: f64, a: f64, b: f64, psi: f64, theta: f64, phi: f64) -> Pose {
    Pose::from_spherical_euler(
        SphericalPosition::from_degrees(r, a, b),
        EulerAngles::from_degrees(psi, theta, phi),
    )
}

/// The four sensors' poses (all on the +x side): Stylus, Needle, Ref, Probe.
fn truth() -> [Pose; 4] {
    [
        pose(0.25, 20.0, 80.0, 30.0, -20.0, 60.0),
        pose(0.30, -25.0, 100.0, -40.0, 10.0, -80.0),
        pose(0.35, 5.0, 95.0, 10.0, 5.0, 170.0),
        pose(0.28, 40.0, 70.0, 70.0, 30.0, 20.0),
    ]
}

/// A 12-channel raw f32 capture of `frames` frames, sensor `k` on channels 3k..3k+2;
/// `s(frame, k)` gives sensor `k`'s signal matrix in that frame.
fn write_capture(path: &Path, frames: u64, s: impl Fn(u64, usize) -> Matrix3<f64>) {
    let framing = Framing::default();
    let imp = Impairments {
        noise_rms: NOISE_RMS,
        ..Impairments::default()
    };
    let mut synth = Synthesizer::new(framing, imp).unwrap();
    let mut rng = Gaussian::new(11);
    let mut buf = vec![0.0; framing.frame_samples() * 12];
    let mut bytes = Vec::new();
    for f in 0..frames {
        let sensors: Vec<SensorSignal> = (0..4)
            .map(|k| SensorSignal::consecutive(k, s(f, k)))
            .collect();
        synth
            .frame_sensors(f, &sensors, 12, &mut rng, &mut buf)
            .unwrap();
        bytes.extend(buf.iter().flat_map(|v| (*v as f32).to_le_bytes()));
    }
    std::fs::write(path, bytes).unwrap();
}

/// The configuration: Stylus and Needle are tools with a tip, Ref the reference, Probe
/// a plain sensor; the Needle has a calibrated workspace around its pose.
fn write_config(dir: &Path) -> PathBuf {
    let n = truth()[1].position_m;
    let text = format!(
        r#"reference = "Ref"
[[sensor]]
name = "Stylus"
channels = [0, 1, 2]
tip_from_sensor_m = {TIP_M:?}
[[sensor]]
name = "Needle"
channels = [3, 4, 5]
tip_from_sensor_m = {TIP_M:?}
[sensor.workspace]
min_m = [{}, {}, {}]
max_m = [{}, {}, {}]
[[sensor]]
name = "Ref"
channels = [6, 7, 8]
[[sensor]]
name = "Probe"
channels = [9, 10, 11]
"#,
        n.x - 0.05,
        n.y - 0.05,
        n.z - 0.05,
        n.x + 0.05,
        n.y + 0.05,
        n.z + 0.05
    );
    let path = dir.join("tracker.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("emtrack-sensors-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn track(capture: &Path, config: &Path, extra: &[&str]) -> Vec<Value> {
    let mut args = vec![
        "track",
        capture.to_str().unwrap(),
        "--raw-f32",
        "--channels",
        "12",
        "--tracker-config",
        config.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = run(&args, "");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn vec3(v: &Value) -> Vector3<f64> {
    Vector3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

fn gains() -> GainMatrix {
    GainMatrix::paper_simulation()
}

#[test]
fn four_sensors_give_one_record_each_per_frame_with_tips_and_the_reference() {
    let d = dir("four");
    let (cap, cfg) = (d.join("cap.f32"), write_config(&d));
    let t = truth();
    write_capture(&cap, 6, |_, k| signal_matrix(&gains(), &t[k]));
    let records = track(&cap, &cfg, &[]);
    assert_eq!(records.len(), 6 * 4);
    let names = ["Stylus", "Needle", "Ref", "Probe"];
    let tip = Vector3::from(TIP_M);
    let reference = &t[2];
    for (i, r) in records.iter().enumerate() {
        let k = i % 4;
        assert_eq!(r["frame"], (i / 4) as u64, "{r}");
        assert_eq!(r["sensor"], names[k], "{r}");
        assert_eq!(r["status"], "OK", "{r}");
        let p = vec3(&r["position_m"]);
        assert!((p - t[k].position_m).norm() < 1e-4, "{r}");
        // The tools' tips in the tracker frame, p + R·tip.
        let tip_tracker = t[k].position_m + t[k].transmitter_from_sensor() * tip;
        let in_ref = |x: Vector3<f64>| {
            reference.transmitter_from_sensor().transpose() * (x - reference.position_m)
        };
        match k {
            0 | 1 => {
                assert!(
                    (vec3(&r["tip_position_m"]) - tip_tracker).norm() < 2e-4,
                    "{r}"
                );
                let got = vec3(&r["tip_to_reference_position_m"]);
                assert!((got - in_ref(tip_tracker)).norm() < 3e-4, "{r}");
            }
            _ => assert!(r.get("tip_position_m").is_none(), "{r}"),
        }
        if k == 2 {
            assert!(r.get("to_reference_position_m").is_none(), "{r}");
        } else {
            let got = vec3(&r["to_reference_position_m"]);
            assert!((got - in_ref(t[k].position_m)).norm() < 2e-4, "{r}");
            assert!(r["to_reference_quat_wxyz"][0].as_f64().unwrap() >= 0.0);
        }
    }
    // Millimetres rename the new lengths too.
    let mm = track(&cap, &cfg, &["--units", "mm"]);
    let (m0, mm0) = (&records[0], &mm[0]);
    for (m_key, mm_key) in [
        ("tip_position_m", "tip_position_mm"),
        ("to_reference_position_m", "to_reference_position_mm"),
        (
            "tip_to_reference_position_m",
            "tip_to_reference_position_mm",
        ),
    ] {
        assert!(mm0.get(m_key).is_none());
        let (a, b) = (vec3(&m0[m_key]), vec3(&mm0[mm_key]));
        assert!((a * 1000.0 - b).norm() < 1e-9, "{m_key}");
    }
    assert_eq!(m0["to_reference_quat_wxyz"], mm0["to_reference_quat_wxyz"]);
    // CSV: the sensor columns at the end.
    let o = run(
        &[
            "track",
            cap.to_str().unwrap(),
            "--raw-f32",
            "--channels",
            "12",
            "--tracker-config",
            cfg.to_str().unwrap(),
            "--format",
            "csv",
        ],
        "",
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    assert_eq!(&header[29..31], ["sensor", "status"]);
    assert_eq!(header.last(), Some(&"tip_to_reference_position_z_m"));
    assert_eq!(text.lines().count(), 1 + 24);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_sensor_whose_channels_go_silent_is_missing_from_that_frame_on() {
    let d = dir("silent");
    let (cap, cfg) = (d.join("cap.f32"), write_config(&d));
    let t = truth();
    // Probe (channels 9–11) is unplugged from frame 4 on; from frame 7 the Stylus's
    // receiver y (channel 1) is dead.
    write_capture(&cap, 10, |f, k| {
        let mut s = signal_matrix(&gains(), &t[k]);
        if k == 3 && f >= 4 {
            s = Matrix3::zeros();
        }
        if k == 0 && f >= 7 {
            s.row_mut(1).fill(0.0);
        }
        s
    });
    let records = track(&cap, &cfg, &[]);
    assert_eq!(records.len(), 40);
    for r in &records {
        let f = r["frame"].as_u64().unwrap();
        let missing = match r["sensor"].as_str().unwrap() {
            "Probe" => f >= 4,
            "Stylus" => f >= 7,
            _ => false,
        };
        if missing {
            assert_eq!(r["status"], "MISSING", "{r}");
            assert!(r.get("position_m").is_none(), "{r}");
            let e = r["error"].as_str().unwrap();
            assert!(e.contains("no signal on receiver channel"), "{r}");
            if r["sensor"] == "Stylus" {
                assert_eq!(e, "no signal on receiver channel 1", "{r}");
            }
        } else {
            assert_eq!(r["status"], "OK", "{r}");
            assert!(r.get("error").is_none(), "{r}");
        }
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_sensor_leaving_its_workspace_is_out_of_volume_and_keeps_its_pose() {
    let d = dir("volume");
    let (cap, cfg) = (d.join("cap.f32"), write_config(&d));
    let t = truth();
    // The Needle moves 8 cm along +z from frame 3 on: outside its ±5 cm workspace.
    let moved = Pose::new(
        t[1].position_m + Vector3::new(0.0, 0.0, 0.08),
        t[1].transmitter_from_sensor().inverse(),
    );
    write_capture(&cap, 6, |f, k| {
        let p = if k == 1 && f >= 3 { &moved } else { &t[k] };
        signal_matrix(&gains(), p)
    });
    let records = track(&cap, &cfg, &[]);
    for r in records.iter().filter(|r| r["sensor"] == "Needle") {
        let f = r["frame"].as_u64().unwrap();
        let want = if f >= 3 { "OUT_OF_VOLUME" } else { "OK" };
        assert_eq!(r["status"], want, "{r}");
        let truth = if f >= 3 { &moved } else { &t[1] };
        assert!((vec3(&r["position_m"]) - truth.position_m).norm() < 1e-4);
    }
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn tracker_config_usage_and_input_errors() {
    let d = dir("errors");
    let (cap, cfg) = (d.join("cap.f32"), write_config(&d));
    let t = truth();
    write_capture(&cap, 2, |_, k| signal_matrix(&gains(), &t[k]));
    let base = [
        "track",
        cap.to_str().unwrap(),
        "--raw-f32",
        "--tracker-config",
        cfg.to_str().unwrap(),
    ];
    let with = |extra: &[&str]| {
        let mut a = base.to_vec();
        a.extend_from_slice(extra);
        run(&a, "")
    };
    // Channels the capture does not have: the sensor is named.
    let o = with(&["--channels", "9"]);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("sensor \"Probe\": receiver channels: channel 9 does not exist"),
        "{e}"
    );
    for (extra, needle) in [
        (&["--receiver-channels", "0,1,2"][..], "cannot be used with"),
        (&["--output-frame", "lab"][..], "--output-frame"),
        (
            &["--model", "characterized"][..],
            "drop --model characterized",
        ),
    ] {
        let mut a = extra.to_vec();
        a.extend(["--channels", "12"]);
        let o = with(&a);
        assert_eq!(o.status.code(), Some(2), "{extra:?}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(needle), "{extra:?}: {e}");
    }
    let o = run(
        &[
            "track",
            cap.to_str().unwrap(),
            "--raw-f32",
            "--channels",
            "12",
            "--tracker-config",
            "/nonexistent/t.toml",
        ],
        "",
    );
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--tracker-config /nonexistent/t.toml"), "{e}");
    let _ = std::fs::remove_dir_all(&d);
}
