//! `emtrack calibrate` end to end (issue 3): simulate → calibrate → solve with the file.

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::common::{run, three_point_input};

fn ok(args: &[&str], stdin: &str) -> String {
    let o = run(args, stdin);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

fn dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("emtrack-cal-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn toml_file(p: &Path) -> toml::Table {
    std::fs::read_to_string(p).unwrap().parse().unwrap()
}

fn matrix(v: &toml::Value) -> [[f64; 3]; 3] {
    let rows = v.as_array().unwrap();
    std::array::from_fn(|r| {
        let row = rows[r].as_array().unwrap();
        std::array::from_fn(|t| row[t].as_float().unwrap())
    })
}

fn vector(v: &toml::Value) -> [f64; 3] {
    let a = v.as_array().unwrap();
    std::array::from_fn(|i| a[i].as_float().unwrap())
}

const TABLE1: [[f64; 3]; 3] = [
    [299.76, 356.78, 400.54],
    [308.91, 367.66, 412.76],
    [316.12, 376.25, 422.40],
];
const TABLE3: [[f64; 3]; 3] = [
    [293.0, 299.0, 308.0],
    [313.0, 319.0, 329.0],
    [333.0, 340.0, 351.0],
];

fn max_rel(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> f64 {
    let mut m: f64 = 0.0;
    for r in 0..3 {
        for t in 0..3 {
            m = m.max(((a[r][t] - b[r][t]) / b[r][t]).abs());
        }
    }
    m
}

fn rms_rel(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> f64 {
    let mut sum = 0.0;
    for r in 0..3 {
        for t in 0..3 {
            sum += ((a[r][t] - b[r][t]) / b[r][t]).powi(2);
        }
    }
    (sum / 9.0).sqrt()
}

/// Solving matrices of a pose with the calibration file gives the pose back.
fn assert_solve_exact(gains_truth: &str, cal: &Path) {
    let m = ok(
        &[
            "simulate",
            "--pose",
            "0.3,30,45,10,30,45",
            "--gains",
            gains_truth,
        ],
        "",
    );
    let out = ok(&["solve", "--gains", s(cal)], &m);
    let v: Value = serde_json::from_str(out.lines().next().unwrap()).unwrap();
    let p = v["position_m"].as_array().unwrap();
    let truth = [
        0.18371173070873836,
        0.10606601717798213,
        0.21213203435596426,
    ];
    for i in 0..3 {
        assert!((p[i].as_f64().unwrap() - truth[i]).abs() < 1e-6, "{v}");
    }
    assert!((v["psi_deg"].as_f64().unwrap() - 10.0).abs() < 1e-4, "{v}");
    assert!(
        (v["theta_deg"].as_f64().unwrap() - 30.0).abs() < 1e-4,
        "{v}"
    );
    assert!((v["phi_deg"].as_f64().unwrap() - 45.0).abs() < 1e-4, "{v}");
}

#[test]
fn issue3_three_point_round_trip_table1_and_table3() {
    let d = dir("tp");
    for (name, table) in [("paper", TABLE1), ("paper-experiment", TABLE3)] {
        let data = ok(
            &[
                "calibrate",
                "simulate-three-point",
                "--a",
                "0.2",
                "--b",
                "0.3",
                "--offset",
                "0.05,-0.03,0.04",
                "--gains",
                name,
            ],
            "",
        );
        let file = d.join(format!("{name}.txt"));
        std::fs::write(&file, &data).unwrap();
        let cal = d.join(format!("{name}.toml"));
        let out = ok(
            &[
                "calibrate",
                "three-point",
                "--a",
                "0.2",
                "--b",
                "0.3",
                s(&file),
                "--output",
                s(&cal),
            ],
            "",
        );
        assert!(out.contains("transmitter offset"), "{out}");
        let t = toml_file(&cal);
        assert!(max_rel(&matrix(&t["gains"]), &table) < 1e-6);
        let o = vector(&t["transmitter_offset_m"]);
        for (got, want) in o.iter().zip([0.05, -0.03, 0.04]) {
            assert!((got - want).abs() < 1e-6, "{o:?}");
        }
        assert_eq!(t["method"].as_str(), Some("three-point"));
        assert_eq!(t["points"].as_integer(), Some(3));
        assert!(t["residual_rms"].as_float().unwrap() < 1e-12);
        assert!(t["created"].as_str().unwrap().ends_with('Z'));
        assert!(t.contains_key("gain_std_err") && t.contains_key("fitted"));
        assert_solve_exact(name, &cal);
        // The file is accepted by every command that takes gains.
        ok(
            &["simulate", "--pose", "0.3,0,90,0,0,0", "--gains", s(&cal)],
            "",
        );
    }
    // Standard input works too.
    let data = ok(
        &[
            "calibrate",
            "simulate-three-point",
            "--a",
            "0.25",
            "--b",
            "0.35",
            "--offset",
            "-0.02,0.04,-0.05",
        ],
        "",
    );
    let cal = d.join("stdin.toml");
    ok(
        &[
            "calibrate",
            "three-point",
            "--a",
            "0.25",
            "--b",
            "0.35",
            "-",
            "-o",
            s(&cal),
        ],
        &data,
    );
    assert!(max_rel(&matrix(&toml_file(&cal)["gains"]), &TABLE1) < 1e-6);
}

#[test]
fn issue3_three_point_signed_gains_keep_their_signs() {
    let d = dir("tp-signed");
    // A reversed transmitter z coil: column z negative.
    let truth = d.join("truth.toml");
    std::fs::write(
        &truth,
        "gains = [[293, 299, -308], [313, 319, -329], [333, 340, -351]]\n",
    )
    .unwrap();
    let data = ok(
        &[
            "calibrate",
            "simulate-three-point",
            "--a",
            "0.2",
            "--b",
            "0.3",
            "--offset",
            "0.05,0.03,-0.04",
            "--gains",
            s(&truth),
        ],
        "",
    );
    let cal = d.join("cal.toml");
    let args = [
        "calibrate",
        "three-point",
        "--a",
        "0.2",
        "--b",
        "0.3",
        "-",
        "-o",
        s(&cal),
    ];
    // It cannot be told from a reversed receiver z coil with +Δz: refused, asks for the sign.
    let o = run(&args, &data);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("--offset-z-sign"), "{err}");
    assert!(!cal.exists());
    let mut with_sign = args.to_vec();
    with_sign.extend(["--offset-z-sign", "-"]);
    ok(&with_sign, &data);
    let t = toml_file(&cal);
    let want = [
        [293.0, 299.0, -308.0],
        [313.0, 319.0, -329.0],
        [333.0, 340.0, -351.0],
    ];
    assert!(max_rel(&matrix(&t["gains"]), &want) < 1e-6);
    assert!((vector(&t["transmitter_offset_m"])[2] + 0.04).abs() < 1e-6);
    // A failed run leaves an existing file alone.
    let before = std::fs::read_to_string(&cal).unwrap();
    assert_eq!(run(&args, "1 2 3 4 5 6 7 8 9\n").status.code(), Some(1));
    assert_eq!(std::fs::read_to_string(&cal).unwrap(), before);
}

#[test]
fn issue3_three_point_degenerate_setups_write_no_file() {
    let d = dir("tp-bad");
    let sim = |a: &str, offset: &str| {
        ok(
            &[
                "calibrate",
                "simulate-three-point",
                "--a",
                a,
                "--b",
                "0.3",
                "--offset",
                offset,
            ],
            "",
        )
    };
    let good = sim("0.2", "0.05,0.03,0.04");
    let lines: Vec<&str> = good.lines().filter(|l| !l.starts_with('#')).collect();
    let cases: Vec<(String, &str, &str)> = vec![
        (sim("0.2", "0.05,0.03,0"), "0.2", "Δz is zero"),
        (sim("0.2", "0,0.03,0.04"), "0.2", "Δx is zero"),
        (sim("0.2", "0.05,0.3,0.04"), "0.2", "b − Δy is zero"),
        (
            format!("{}\n{}\n{}\n", lines[0], lines[1], lines[1]),
            "0.2",
            "repeated point",
        ),
        (
            format!("{}\n{}\nnan 1 1 1 1 1 1 1 1\n", lines[0], lines[1]),
            "0.2",
            "not finite",
        ),
        (format!("{}\n{}\n", lines[0], lines[1]), "0.2", "found 2"),
        (
            format!("{good}{}\n", lines[0]),
            "0.2",
            "line 5: more than three",
        ),
        (format!("{}\n1 2 3\n", lines[0]), "0.2", "line 2"),
    ];
    for (i, (data, a, needle)) in cases.iter().enumerate() {
        let file = d.join(format!("case{i}.txt"));
        std::fs::write(&file, data).unwrap();
        let cal = d.join(format!("case{i}.toml"));
        let o = run(
            &[
                "calibrate",
                "three-point",
                "--a",
                a,
                "--b",
                "0.3",
                s(&file),
                "--output",
                s(&cal),
            ],
            "",
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "case {i}: {err}");
        assert!(err.contains(needle), "case {i}: {err}");
        assert!(err.contains(s(&file)), "case {i}: names the input: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "case {i}: {err}");
        assert!(!cal.exists(), "case {i}: no file on error");
    }
    // Δx = 0 is still determined by P1 and P2: with --allow-zero-dx it calibrates.
    let file = d.join("dx0.txt");
    std::fs::write(&file, sim("0.2", "0,0.03,0.04")).unwrap();
    let cal = d.join("dx0.toml");
    let o = run(
        &[
            "calibrate",
            "three-point",
            "--a",
            "0.2",
            "--b",
            "0.3",
            "--allow-zero-dx",
            s(&file),
            "--output",
            s(&cal),
        ],
        "",
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_file(&cal).unwrap();
    std::fs::remove_file(&file).unwrap();
    // a = 0 (or NaN) is refused while parsing the arguments: a usage error, exit 2.
    for a in ["0", "nan"] {
        let o = run(
            &[
                "calibrate",
                "three-point",
                "--a",
                a,
                "--b",
                "0.3",
                "-",
                "--output",
                s(&d.join("x.toml")),
            ],
            "",
        );
        assert_eq!(o.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&o.stderr).contains("non-zero distance"));
    }
    // A usage error exits 2.
    let o = run(&["calibrate", "three-point", "--a", "0.2", "-"], "");
    assert_eq!(o.status.code(), Some(2));
    // Nothing else was left behind (no temporary files).
    let left: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| !n.ends_with(".txt"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn issue3_points_full_rank_one_offset_and_outliers() {
    let d = dir("points");
    let data = ok(
        &[
            "calibrate",
            "simulate-points",
            "--count",
            "40",
            "--noise",
            "0.1%",
            "--seed",
            "4",
        ],
        "",
    );
    let file = d.join("pts.jsonl");
    std::fs::write(&file, &data).unwrap();
    for (flag, key) in [(None, "full"), (Some("--rank-one"), "rank-one")] {
        let cal = d.join(format!("{key}.toml"));
        let mut args = vec!["calibrate", "points", s(&file), "-o", s(&cal)];
        args.extend(flag);
        ok(&args, "");
        let t = toml_file(&cal);
        let e = rms_rel(&matrix(&t["gains"]), &TABLE1);
        assert!(e <= 1e-3, "{key}: {e}");
        assert_eq!(t["model"].as_str(), Some(key));
        assert_eq!(t["points"].as_integer(), Some(40));
        assert_eq!(t["method"].as_str(), Some("points"));
        let r = t["residual_rms"].as_float().unwrap();
        assert!((r - 1e-3).abs() < 3e-4, "{r}");
        assert!(t["outlier_lines"].as_array().unwrap().is_empty());
        assert!(!t.contains_key("transmitter_offset_m"));
    }

    // With an offset: lab positions, --fit-offset.
    let data = ok(
        &[
            "calibrate",
            "simulate-points",
            "--count",
            "40",
            "--noise",
            "0.1%",
            "--offset",
            "0.04,-0.03,0.05",
            "--gains",
            "paper-experiment",
        ],
        "",
    );
    // Corrupt one record (line 8): a 5 % gain error on that matrix.
    let mut lines: Vec<String> = data.lines().map(String::from).collect();
    let mut v: Value = serde_json::from_str(&lines[7]).unwrap();
    for row in v["s"].as_array_mut().unwrap() {
        for x in row.as_array_mut().unwrap() {
            *x = Value::from(x.as_f64().unwrap() * 1.05);
        }
    }
    lines[7] = v.to_string();
    let file = d.join("offset.jsonl");
    std::fs::write(&file, lines.join("\n") + "\n").unwrap();
    let cal = d.join("offset.toml");
    let o = run(
        &[
            "calibrate",
            "points",
            "--fit-offset",
            s(&file),
            "-o",
            s(&cal),
        ],
        "",
    );
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("lines 8"), "{out}");
    let t = toml_file(&cal);
    assert!(rms_rel(&matrix(&t["gains"]), &TABLE3) <= 1e-3);
    let off = vector(&t["transmitter_offset_m"]);
    for (got, want) in off.iter().zip([0.04, -0.03, 0.05]) {
        assert!((got - want).abs() < 1e-4, "{off:?}");
    }
    assert_eq!(
        t["outlier_lines"].as_array().unwrap()[0].as_integer(),
        Some(8)
    );
    assert_eq!(t["points"].as_integer(), Some(39));

    // Noise-free points: solve with the file gives the poses back.
    let data = ok(&["calibrate", "simulate-points", "--count", "10"], "");
    let cal = d.join("exact.toml");
    ok(&["calibrate", "points", "-", "-o", s(&cal)], &data);
    assert_solve_exact("paper", &cal);
}

#[test]
fn issue3_points_refuses_too_few_and_bad_lines() {
    let d = dir("points-bad");
    let data = ok(&["calibrate", "simulate-points", "--count", "3"], "");
    let one = data.lines().next().unwrap().to_string() + "\n";
    let bad_quat = one.replace("\"quat_wxyz\":[", "\"quat_wxyz\":[3,");
    let cases = [
        (one.clone(), vec![], "needs at least 2 points"),
        (one.clone(), vec!["--fit-offset"], "needs at least 2 points"),
        (
            format!("{one}{one}{one}"),
            vec!["--fit-offset"],
            "do not determine",
        ),
        (format!("{one}{{\"s\": 1}}\n"), vec![], "line 2"),
        (bad_quat, vec![], "line 1"),
        (String::new(), vec!["--rank-one"], "0 point(s)"),
    ];
    for (i, (text, flags, needle)) in cases.iter().enumerate() {
        let file = d.join(format!("case{i}.jsonl"));
        std::fs::write(&file, text).unwrap();
        let cal = d.join(format!("case{i}.toml"));
        let mut args = vec!["calibrate", "points", s(&file), "-o", s(&cal)];
        args.extend(flags.iter().copied());
        let o = run(&args, "");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "case {i}: {err}");
        assert!(err.contains(needle), "case {i}: {err}");
        assert!(!cal.exists(), "case {i}");
    }
}

/// The example of the docs is the one tested.
const HARDWARE: &str = include_str!("../../../../docs/hardware.example.toml");

#[test]
fn issue3_hardware_gains() {
    let d = dir("hw");
    let hw = d.join("hw.toml");
    std::fs::write(&hw, HARDWARE).unwrap();
    let cal = d.join("cal.toml");
    let out = ok(&["calibrate", "hardware", s(&hw), "-o", s(&cal)], "");
    assert!(out.contains("isotropic"), "{out}");
    let t = toml_file(&cal);
    let g = matrix(&t["gains"]);
    // C_z = μ0/4π · 100 · 0.5 · 1.2e-3 = 6e-9 T·m³; K_y = 2π·1e4 · 500 · 1100 · 1e-4.
    let k_y = 2.0 * std::f64::consts::PI * 1e4 * 500.0 * 1100.0 * 1e-4;
    assert!((g[1][2] / (k_y * 6e-9) - 1.0).abs() < 1e-12);
    assert!((vector(&t["transmitter_c_t_m3"])[2] / 6e-9 - 1.0).abs() < 1e-12);
    assert!((vector(&t["receiver_k_v_per_t"])[1] / k_y - 1.0).abs() < 1e-12);
    let mean: f64 = g.iter().flatten().sum::<f64>() / 9.0;
    assert!((t["isotropic_mean_v_m3"].as_float().unwrap() / mean - 1.0).abs() < 1e-12);
    assert_eq!(t["method"].as_str(), Some("hardware"));
    // The gains work for simulate and solve.
    let m = ok(
        &[
            "simulate",
            "--pose",
            "0.3,30,45,10,30,45",
            "--gains",
            s(&cal),
        ],
        "",
    );
    let out = ok(&["solve", "--gains", s(&cal)], &m);
    assert!(
        out.contains("\"r_m\":0.3") || out.contains("\"r_m\":0.29999"),
        "{out}"
    );

    // Bad files: an error naming the file, no output.
    for (i, text) in [
        HARDWARE.replace("turns = 450", "turns = 0"),
        HARDWARE.replace("carrier_hz", "carrier"),
        HARDWARE.rsplit_once("[[receiver]]").unwrap().0.to_string(),
    ]
    .iter()
    .enumerate()
    {
        let f = d.join(format!("bad{i}.toml"));
        std::fs::write(&f, text).unwrap();
        let out = d.join(format!("bad{i}-cal.toml"));
        let o = run(&["calibrate", "hardware", s(&f), "-o", s(&out)], "");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains(s(&f)), "{err}");
        assert!(!out.exists());
    }
}

#[test]
fn issue3_study_prints_the_table() {
    let a = ok(&["calibrate", "study", "--trials", "2", "--seed", "7"], "");
    let b = ok(&["calibrate", "study", "--trials", "2", "--seed", "7"], "");
    assert_eq!(a, b, "deterministic with the seed");
    assert!(a.contains("| 0.1% | 40 poses |"), "{a}");
    assert!(a.contains("| 1% | three points |"), "{a}");
    assert!(a.contains("refused"), "{a}");
}

// Issue 7, item 4: characterization from known poses.

fn coils_example() -> String {
    concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/coils-example.toml").to_string()
}

/// The nominal start of the characterization: the example's shapes (5 mm circles) on
/// the coordinate axes at the origin.
const NOMINAL_COILS: &str = "[[transmitter]]\nshape = \"circle\"\nradius_m = 0.005\n\
[[transmitter]]\nshape = \"circle\"\nradius_m = 0.005\n\
[[transmitter]]\nshape = \"circle\"\nradius_m = 0.005\n\
[[receiver]]\nshape = \"circle\"\nradius_m = 0.005\n\
[[receiver]]\nshape = \"circle\"\nradius_m = 0.005\n\
[[receiver]]\nshape = \"circle\"\nradius_m = 0.005\n";

#[test]
fn issue7_characterization_cli_round_trip_recovers_poses() {
    let d = dir("charfit");
    let start = d.join("start.toml");
    std::fs::write(&start, NOMINAL_COILS).unwrap();
    let truth = coils_example();
    let points = ok(
        &[
            "calibrate",
            "simulate-points",
            "--coils",
            &truth,
            "--count",
            "30",
            "--seed",
            "5",
        ],
        "",
    );
    let out = d.join("fitted.toml");
    let report = ok(
        &[
            "calibrate",
            "points",
            "--fit-coils",
            "--coils",
            s(&start),
            "--output",
            s(&out),
        ],
        &points,
    );
    assert!(report.contains("39 unknowns"), "{report}");
    let t = toml_file(&out);
    assert_eq!(t["method"].as_str(), Some("points-coils"));
    assert_eq!(t["points"].as_integer(), Some(30));
    assert!(t["residual_rms"].as_float().unwrap() < 1e-10);
    let fit = t["fit"].as_table().unwrap();
    for key in [
        "gain_std_err",
        "transmitter_centre_std_err_m",
        "receiver_centre_std_err_m",
        "transmitter_axis_std_err_rad",
        "receiver_axis_std_err_rad",
    ] {
        assert!(fit.contains_key(key), "{key}");
    }
    // Centres recovered (noise-free): transmitter x at (0.1, 0, 0) mm.
    let c = vector(&t["transmitter"].as_array().unwrap()[0]["centre_m"]);
    assert!(
        (c[0] - 1e-4).abs() < 1e-9 && c[1].abs() < 1e-9 && c[2].abs() < 1e-9,
        "{c:?}"
    );

    let mut worst: f64 = 0.0;
    for (r, a, b, pose) in [
        (0.05, 20.0, 80.0, "0.05,20,80,10,30,45"),
        (0.15, -60.0, 130.0, "0.15,-60,130,170,-60,-120"),
        (0.4, 0.0, 90.0, "0.4,0,90,0,0,0"),
    ] {
        let sig = ok(&["simulate", "--coils", &truth, "--pose", pose], "");
        let solved = ok(
            &["solve", "--model", "characterized", "--coils", s(&out)],
            &sig,
        );
        let v: Value = serde_json::from_str(solved.lines().next().unwrap()).unwrap();
        let p = v["position_m"].as_array().unwrap();
        let p = [0, 1, 2].map(|i| p[i].as_f64().unwrap());
        let (ar, br) = (f64::to_radians(a), f64::to_radians(b));
        let q = [
            r * br.sin() * ar.cos(),
            r * br.sin() * ar.sin(),
            r * br.cos(),
        ];
        let e = ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt();
        worst = worst.max(e);
    }
    println!("round trip: worst position error {worst:.2e} m");
    assert!(worst <= 1e-6, "position error {worst:.2e} m");
}

#[test]
fn issue7_characterization_cli_too_few_points_writes_no_file() {
    let d = dir("charfit-few");
    let truth = coils_example();
    let points = ok(
        &[
            "calibrate",
            "simulate-points",
            "--coils",
            &truth,
            "--count",
            "6",
        ],
        "",
    );
    let out = d.join("fitted.toml");
    let o = run(
        &["calibrate", "points", "--fit-coils", "--output", s(&out)],
        &points,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(
        err.contains("39 unknowns") && err.contains("at least 7 points"),
        "{err}"
    );
    assert!(!out.exists());
    assert_eq!(
        std::fs::read_dir(&d).unwrap().count(),
        0,
        "no temporary file left"
    );
    // --coils without --fit-coils, and --fit-coils with --rank-one, are refused.
    for args in [
        vec![
            "calibrate",
            "points",
            "--coils",
            &truth,
            "--output",
            s(&out),
        ],
        vec![
            "calibrate",
            "points",
            "--fit-coils",
            "--rank-one",
            "--output",
            s(&out),
        ],
    ] {
        assert!(!run(&args, &points).status.success(), "{args:?}");
    }
}

// Issue 10: where `--output` writes, and `-`.

/// Every calibrate command that writes a file: its arguments before `--output`, and
/// its standard input.
fn writers(d: &Path) -> Vec<(Vec<String>, String)> {
    let hw = d.join("hw.toml");
    std::fs::write(&hw, HARDWARE).unwrap();
    let points = ok(&["calibrate", "simulate-points", "--count", "30"], "");
    let v = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    vec![
        (
            v(&["calibrate", "three-point", "--a", "0.2", "--b", "0.3"]),
            three_point_input(),
        ),
        (v(&["calibrate", "hardware", s(&hw)]), String::new()),
        (v(&["calibrate", "points"]), points.clone()),
        (v(&["calibrate", "points", "--fit-coils"]), points),
    ]
}

#[cfg(unix)]
#[test]
fn issue10_calibrate_output_keeps_fifos_symlinks_and_devices() {
    use std::os::unix::fs::FileTypeExt;
    let d = dir("special-outputs");
    for (k, (args, stdin)) in writers(&d).into_iter().enumerate() {
        let mut args: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
        args.push("--output");

        // A symbolic link: its target is written, the link stays a link.
        let target = d.join(format!("target{k}.toml"));
        std::fs::write(&target, "old").unwrap();
        let link = d.join(format!("link{k}.toml"));
        std::os::unix::fs::symlink(&target, &link).unwrap();
        let mut a = args.clone();
        a.push(s(&link));
        ok(&a, &stdin);
        assert!(
            std::fs::symlink_metadata(&link)
                .unwrap()
                .file_type()
                .is_symlink()
        );
        let written = std::fs::read_to_string(&target).unwrap();
        assert!(written.contains("gains"), "{args:?}: {written}");

        // A named pipe: written in place, read by the other end, still a pipe.
        let fifo = d.join(format!("fifo{k}"));
        let status = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(status.success());
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::read_to_string(fifo).unwrap())
        };
        let mut a = args.clone();
        a.push(s(&fifo));
        ok(&a, &stdin);
        assert!(reader.join().unwrap().contains("gains"), "{args:?}");
        assert!(std::fs::metadata(&fifo).unwrap().file_type().is_fifo());

        // A character device (a private null device, when this test may make one).
        let null = d.join(format!("null{k}"));
        let made = std::process::Command::new("mknod")
            .arg(&null)
            .args(["c", "1", "3"])
            .stderr(std::process::Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if made {
            let mut a = args.clone();
            a.push(s(&null));
            ok(&a, &stdin);
            let t = std::fs::metadata(&null).unwrap().file_type();
            assert!(t.is_char_device(), "{args:?}: the device was replaced");
        }

        // A directory: refused with a clear message.
        let mut a = args.clone();
        a.push(s(&d));
        let o = run(&a, &stdin);
        assert_eq!(o.status.code(), Some(1));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("is a directory, expected a file"), "{err}");
    }
}

#[test]
fn issue10_calibrate_output_dash_is_stdout_and_input_dash_is_stdin() {
    let d = dir("dash");
    for (args, stdin) in writers(&d) {
        let mut a: Vec<&str> = args.iter().map(|s| s.as_str()).collect();
        a.extend(["--output", "-"]);
        let o = run(&a, &stdin);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{a:?}: {err}");
        let text = String::from_utf8(o.stdout).unwrap();
        let t: toml::Table = text
            .parse()
            .unwrap_or_else(|e| panic!("{a:?}: {e}\n{text}"));
        assert!(t.contains_key("gains"), "{a:?}");
        // The summary went to stderr, saying stdout, not "-".
        assert!(
            err.contains("stdout") && !err.contains(": -\n"),
            "{a:?}: {err}"
        );
        assert!(!Path::new("-").exists(), "a file named - was written");
    }
    // `calibrate hardware -` reads the description from standard input.
    let cal = d.join("cal.toml");
    let out = ok(&["calibrate", "hardware", "-", "-o", s(&cal)], HARDWARE);
    assert!(out.contains("isotropic"), "{out}");
    assert!(toml_file(&cal).contains_key("gains"));
}
