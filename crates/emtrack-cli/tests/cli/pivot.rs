//! `calibrate pivot` (issue 14, deliverable 5): a simulated pivoting stylus through the
//! whole chain — pose records → `simulate --poses` (dipole model, noise on the signal
//! matrices) → `solve` (the tracker) → `calibrate pivot`.

use std::path::PathBuf;

use emtrack_core::calibration::PivotSweep;
use emtrack_core::nalgebra::{Rotation3, Vector3};

use crate::common::run;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("emtrack-pivot-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn ok(args: &[&str], stdin: impl AsRef<[u8]>) -> String {
    let o = run(args, stdin);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

/// Pose records of a motion, as `solve` writes them.
fn records(motion: &PivotSweep) -> String {
    motion
        .poses()
        .map(|p| {
            let x = p.position_m;
            format!(
                "{}\n",
                serde_json::json!({"position_m": [x.x, x.y, x.z], "quat_wxyz": p.quat_wxyz()})
            )
        })
        .collect()
}

/// The tracker's poses of `poses` (pose records) with `noise` on the matrices.
fn tracked(poses: &str, noise: &str, seed: &str) -> String {
    let s = ok(
        &[
            "simulate",
            "--poses",
            "-",
            "--matrix-noise",
            noise,
            "--seed",
            seed,
            "--format",
            "jsonl",
        ],
        poses,
    );
    ok(&["solve", "-"], s)
}

fn vec3(v: &serde_json::Value) -> Vector3<f64> {
    Vector3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

fn stylus() -> PivotSweep {
    PivotSweep {
        neutral_tracker_from_sensor: Rotation3::new(Vector3::new(0.3, -0.2, 0.5)),
        ..PivotSweep::new(
            Vector3::new(0.28, 0.04, -0.03),
            Vector3::new(0.003, -0.002, -0.14),
            30f64.to_radians(),
            200,
        )
    }
}

#[test]
fn issue14_pivot_of_a_simulated_stylus_at_0_1_percent_noise() {
    let motion = stylus();
    for seed in ["1", "2", "3"] {
        let poses = tracked(&records(&motion), "0.1%", seed);
        let report: serde_json::Value =
            serde_json::from_str(&ok(&["calibrate", "pivot", "--json", "-"], poses)).unwrap();
        let tip_err = (vec3(&report["tip_from_sensor_m"]) - motion.tip_from_sensor_m).norm();
        let pivot_err = (vec3(&report["pivot_m"]) - motion.pivot_m).norm();
        assert!(
            tip_err < 0.2e-3,
            "seed {seed}: tip error {tip_err} m: {report}"
        );
        assert!(
            pivot_err < 0.3e-3,
            "seed {seed}: pivot error {pivot_err} m: {report}"
        );
        let rms = report["rms_m"].as_f64().unwrap();
        assert!(rms > 1e-5 && rms < 2e-3, "{report}");
        assert_eq!(report["poses"], 200);
        assert!((report["max_tilt_deg"].as_f64().unwrap() - 30.0).abs() < 3.0);
    }
}

#[test]
fn issue14_pivot_noise_free_to_1e_9_m_and_the_file() {
    let motion = stylus();
    let poses = tracked(&records(&motion), "0", "1");
    let out = tmp("tip.toml");
    let text = ok(
        &["calibrate", "pivot", "-", "--output", out.to_str().unwrap()],
        poses,
    );
    assert!(text.contains("tip_from_sensor_m = ["), "{text}");
    assert!(text.contains("rms"), "{text}");
    assert!(text.contains("rotation range used: up to"), "{text}");
    let file: toml::Table = std::fs::read_to_string(&out).unwrap().parse().unwrap();
    let v = |k: &str| {
        let a = file[k].as_array().unwrap();
        Vector3::new(
            a[0].as_float().unwrap(),
            a[1].as_float().unwrap(),
            a[2].as_float().unwrap(),
        )
    };
    assert!((v("tip_from_sensor_m") - motion.tip_from_sensor_m).norm() < 1e-9);
    assert!((v("pivot_m") - motion.pivot_m).norm() < 1e-9);
    assert!(file["rms_m"].as_float().unwrap() < 1e-9);
    assert_eq!(file["method"].as_str(), Some("pivot"));
}

#[test]
fn issue14_a_small_cone_is_refused_with_the_reason() {
    let poses = ok(&["calibrate", "simulate-pivot", "--cone-deg", "3"], "");
    let o = run(&["calibrate", "pivot", "-"], tracked(&poses, "0.1%", "1"));
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("<stdin>: pivot: 200 pose(s): the tool turned too little"),
        "{e}"
    );
    assert!(e.contains("at least ±15° in two directions"), "{e}");
}

#[test]
fn issue14_a_tilt_in_one_plane_names_the_missing_direction() {
    // Tilt about the sensor's x axis only: every pose has the spin of the first.
    let lines: String = (0..60)
        .map(|k| {
            let a = (k as f64 / 59.0 - 0.5) * 50f64.to_radians();
            let r = Rotation3::from_axis_angle(&Vector3::x_axis(), a);
            let p = Vector3::new(0.3, 0.0, 0.0) - r * Vector3::new(0.0, 0.0, -0.15);
            let q = emtrack_core::Pose::new(p, r.inverse()).quat_wxyz();
            format!(
                "{}\n",
                serde_json::json!({"position_m": [p.x, p.y, p.z], "quat_wxyz": q})
            )
        })
        .collect();
    let o = run(&["calibrate", "pivot", "-"], lines);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("do not determine the tip offset along the sensor's x axis"),
        "{e}"
    );
}

#[test]
fn issue14_error_records_are_skipped_and_sensors_selected() {
    let motion = PivotSweep::new(
        Vector3::new(0.3, 0.0, 0.0),
        Vector3::new(0.0, 0.0, -0.15),
        0.5,
        20,
    );
    let mut text = String::new();
    for (k, line) in records(&motion).lines().enumerate() {
        let mut v: serde_json::Value = serde_json::from_str(line).unwrap();
        v["sensor"] = "stylus".into();
        text += &format!("{v}\n");
        // A reference sensor somewhere else, and an unsolved record.
        text += "{\"sensor\": \"reference\", \"position_m\": [0.2, 0.1, 0.0], \"quat_wxyz\": [1, 0, 0, 0]}\n";
        if k % 5 == 0 {
            text += "{\"sensor\": \"stylus\", \"error\": \"degenerate matrix\"}\n";
        }
    }
    let o = run(&["calibrate", "pivot", "-"], &text);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("several sensors (reference, stylus): choose one with --sensor NAME"),
        "{e}"
    );
    let o = run(&["calibrate", "pivot", "--sensor", "probe", "-"], &text);
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains("no record of that sensor (found: reference, stylus)")
    );
    let out = ok(
        &["calibrate", "pivot", "--sensor", "stylus", "--json", "-"],
        &text,
    );
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(report["poses"], 20);
    assert_eq!(report["skipped"], 4);
    assert!((vec3(&report["tip_from_sensor_m"]) - motion.tip_from_sensor_m).norm() < 1e-12);
    // A malformed line stops with its number.
    let o = run(&["calibrate", "pivot", "-"], "{\"position_m\": [0, 0]}\n");
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("<stdin>: line 1: position_m"));
}

#[test]
fn issue14_simulate_poses_refuses_a_record_without_a_pose() {
    let o = run(
        &["simulate", "--poses", "-"],
        "{\"position_m\": [0.3, 0, 0], \"quat_wxyz\": [1, 0, 0, 0]}\n{\"error\": \"x\"}\n",
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("<stdin>: line 2: a record without a pose"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
