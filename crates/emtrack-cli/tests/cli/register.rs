//! `calibrate register` and `--output-frame lab` (issue 14, deliverable 6): paired-point
//! registration written as lab_from_tracker, applied by `solve`; and the calibration
//! file's transmitter_offset_m as the simplest lab frame.

use std::path::{Path, PathBuf};

use emtrack_core::nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng, rngs::StdRng};

use crate::common::{run, three_point_input};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("emtrack-register-test-{}", std::process::id()));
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

fn gauss(rng: &mut StdRng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn truth() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.5, -1.2, 0.8),
        UnitQuaternion::from_scaled_axis(Vector3::new(-0.7, 1.1, 2.3)),
    )
}

/// `n` tracker points in a 20 cm box and their lab points with `sigma` noise per axis,
/// written as files (tracker as "x y z", lab as JSON arrays).
fn point_files(n: usize, sigma: f64, seed: u64) -> (PathBuf, PathBuf) {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut tracker = String::from("# tracker points, metres\n");
    let mut lab = String::new();
    for _ in 0..n {
        let a = Vector3::new(0.3, 0.0, 0.0)
            + Vector3::new(rng.random(), rng.random(), rng.random()).map(|v: f64| 0.2 * v - 0.1);
        let b = (truth() * Point3::from(a)).coords
            + Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * sigma;
        tracker += &format!("{} {} {}\n", a.x, a.y, a.z);
        lab += &format!("[{}, {}, {}]\n", b.x, b.y, b.z);
    }
    let (t, l) = (
        tmp(&format!("tracker-{seed}.txt")),
        tmp(&format!("lab-{seed}.jsonl")),
    );
    std::fs::write(&t, tracker).unwrap();
    std::fs::write(&l, lab).unwrap();
    (t, l)
}

fn register(t: &Path, l: &Path, out: &Path) -> serde_json::Value {
    let text = ok(
        &[
            "calibrate",
            "register",
            "--tracker",
            t.to_str().unwrap(),
            "--lab",
            l.to_str().unwrap(),
            "--output",
            out.to_str().unwrap(),
            "--json",
        ],
        "",
    );
    serde_json::from_str(&text).unwrap()
}

fn vec3(v: &serde_json::Value) -> Vector3<f64> {
    Vector3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

#[test]
fn issue14_registration_noise_free_to_1e_9_m_and_applied_by_solve() {
    let (t, l) = point_files(10, 0.0, 1);
    let out = tmp("reg.toml");
    let report = register(&t, &l, &out);
    assert!(report["fre_rms_m"].as_f64().unwrap() < 1e-9, "{report}");
    assert_eq!(report["fre_m"].as_array().unwrap().len(), 10);
    let file: toml::Table = std::fs::read_to_string(&out).unwrap().parse().unwrap();
    let f = file["lab_from_tracker"].as_table().unwrap();
    let p = f["position_m"].as_array().unwrap();
    let p = Vector3::new(
        p[0].as_float().unwrap(),
        p[1].as_float().unwrap(),
        p[2].as_float().unwrap(),
    );
    assert!((p - truth().translation.vector).norm() < 1e-9);
    assert!(file["fre_rms_m"].as_float().unwrap() < 1e-9);

    // solve --output-frame lab: the sensor's pose mapped by lab_from_tracker.
    let s = ok(&["simulate", "--pose", "0.3,20,70,10,30,45"], "");
    let plain: serde_json::Value = serde_json::from_str(&ok(&["solve", "-"], &s)).unwrap();
    let lab: serde_json::Value = serde_json::from_str(&ok(
        &[
            "solve",
            "--output-frame",
            "lab",
            "--registration",
            out.to_str().unwrap(),
            "-",
        ],
        &s,
    ))
    .unwrap();
    let expected = (truth() * Point3::from(vec3(&plain["position_m"]))).coords;
    assert!((vec3(&lab["position_m"]) - expected).norm() < 1e-9, "{lab}");
    let q = |v: &serde_json::Value| {
        UnitQuaternion::from_quaternion(emtrack_core::nalgebra::Quaternion::new(
            v[0].as_f64().unwrap(),
            v[1].as_f64().unwrap(),
            v[2].as_f64().unwrap(),
            v[3].as_f64().unwrap(),
        ))
    };
    let expected_q = truth().rotation * q(&plain["quat_wxyz"]);
    assert!(q(&lab["quat_wxyz"]).angle_to(&expected_q) < 1e-9);
    // The axis uncertainties of the transmitter frame do not apply to the lab's axes.
    assert!(plain.get("position_std_m").is_some() && lab.get("position_std_m").is_none());
}

#[test]
fn issue14_fre_equals_the_simulated_noise_within_10_percent() {
    // σ = 0.5 mm per axis on the lab points, 200 points: the expected RMS FRE is
    // σ √(3(N − 2)/N) (docs/design.md); one run's spread is about 1/√(2(3N − 6)) = 3 %.
    let sigma = 0.5e-3;
    let n = 200;
    let expected = sigma * (3.0 * (n as f64 - 2.0) / n as f64).sqrt();
    for seed in [2, 3] {
        let (t, l) = point_files(n, sigma, seed);
        let report = register(&t, &l, &tmp(&format!("reg-noise-{seed}.toml")));
        let fre = report["fre_rms_m"].as_f64().unwrap();
        assert!(
            (fre / expected - 1.0).abs() < 0.10,
            "seed {seed}: FRE {fre} vs {expected}"
        );
        assert!(report["fre_max_m"].as_f64().unwrap() > fre);
    }
}

#[test]
fn issue14_transmitter_offset_is_the_lab_frame_of_the_three_point_setup() {
    // The paper's setup: the sensor at P0 = (0, b, 0), P1 = (a, b, 0), P2 = (−a, b, 0) of
    // the lab frame, the transmitter at Δ = (0.05, 0.03, 0.04). The calibration written
    // from these matrices has transmitter_offset_m = Δ; solving the same matrices in the
    // lab frame gives the three points back.
    let input = three_point_input();
    let cal = tmp("three-point.toml");
    ok(
        &[
            "calibrate",
            "three-point",
            "--a",
            "0.2",
            "--b",
            "0.3",
            "-",
            "--output",
            cal.to_str().unwrap(),
        ],
        &input,
    );
    let cal = cal.to_str().unwrap();
    let solved = ok(
        &[
            "solve",
            "--gains",
            cal,
            "--hemisphere",
            "+y",
            "--output-frame",
            "lab",
            "-",
        ],
        &input,
    );
    let expected = [[0.0, 0.3, 0.0], [0.2, 0.3, 0.0], [-0.2, 0.3, 0.0]];
    let lines: Vec<&str> = solved.lines().collect();
    assert_eq!(lines.len(), 3);
    for (line, want) in lines.iter().zip(expected) {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let got = vec3(&v["position_m"]);
        assert!((got - Vector3::from(want)).norm() < 1e-6, "{line}");
        // The lab's axes are the transmitter's: the uncertainty stays.
        assert!(v.get("position_std_m").is_some());
    }
    // Without --output-frame lab the poses stay in the transmitter frame.
    let plain = ok(
        &["solve", "--gains", cal, "--hemisphere", "+y", "-"],
        &input,
    );
    let v: serde_json::Value = serde_json::from_str(plain.lines().next().unwrap()).unwrap();
    assert!((vec3(&v["position_m"]) - Vector3::new(-0.05, 0.27, -0.04)).norm() < 1e-6);
}

#[test]
fn issue14_registration_and_lab_frame_errors() {
    let (t, l) = point_files(5, 0.0, 4);
    let short = tmp("short.txt");
    std::fs::write(&short, "0.3 0 0\n0.35 0.05 0\n0.3 0.1 0.02\n").unwrap();
    let o = run(
        &[
            "calibrate",
            "register",
            "--tracker",
            t.to_str().unwrap(),
            "--lab",
            short.to_str().unwrap(),
            "-o",
            tmp("x.toml").to_str().unwrap(),
        ],
        "",
    );
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("line 5: point 4 has no partner in") && e.contains("short.txt"),
        "{e}"
    );
    let line = tmp("line.txt");
    std::fs::write(&line, "0 0 0\n0.1 0.1 0\n0.2 0.2 0\n").unwrap();
    let o = run(
        &[
            "calibrate",
            "register",
            "--tracker",
            line.to_str().unwrap(),
            "--lab",
            short.to_str().unwrap(),
            "-o",
            tmp("x.toml").to_str().unwrap(),
        ],
        "",
    );
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("line.txt: register: the tracker points are collinear"),
        "{e}"
    );
    let bad = tmp("bad.txt");
    std::fs::write(&bad, "0 0 0\n0.1 0.1\n").unwrap();
    let o = run(
        &[
            "calibrate",
            "register",
            "--tracker",
            bad.to_str().unwrap(),
            "--lab",
            l.to_str().unwrap(),
            "-o",
            tmp("x.toml").to_str().unwrap(),
        ],
        "",
    );
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("bad.txt: line 2: expected three numbers"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // Usage errors of the lab frame.
    let s = ok(&["simulate"], "");
    let o = run(&["solve", "--output-frame", "lab", "-"], &s);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--output-frame lab needs --registration FILE")
    );
    let o = run(
        &[
            "solve",
            "--registration",
            tmp("reg.toml").to_str().unwrap(),
            "-",
        ],
        &s,
    );
    assert_eq!(o.status.code(), Some(2));
    let not_reg = tmp("not-a-registration.toml");
    std::fs::write(&not_reg, "fre_rms_m = 0.001\n").unwrap();
    let o = run(
        &[
            "solve",
            "--output-frame",
            "lab",
            "--registration",
            not_reg.to_str().unwrap(),
            "-",
        ],
        &s,
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no [lab_from_tracker] table"));
}
