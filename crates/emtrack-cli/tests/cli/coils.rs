//! Issue 7 on the command line: coil files, `--model characterized`, the distortion
//! indicator with a simulated sphere, `evaluate --model`, `paper --finite-coils`.

use serde_json::Value;

use crate::common::run;

fn ok(args: &[&str], stdin: &str) -> String {
    let o = run(args, stdin);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

fn jsonl(text: &str) -> Vec<Value> {
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn coil_file() -> String {
    concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/coils-example.toml").to_string()
}

fn position(v: &Value) -> [f64; 3] {
    let p = v["position_m"].as_array().unwrap();
    [0, 1, 2].map(|i| p[i].as_f64().unwrap())
}

fn truth_position(r: f64, a: f64, b: f64) -> [f64; 3] {
    let (a, b) = (a.to_radians(), b.to_radians());
    [r * b.sin() * a.cos(), r * b.sin() * a.sin(), r * b.cos()]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn issue7_cli_characterized_model_is_exact_and_the_dipole_model_is_not() {
    let coils = coil_file();
    for (r, a, b, orientation) in [
        (0.05, 20.0, 80.0, "10,30,45"),
        (0.12, -50.0, 120.0, "170,-60,-120"),
        (0.5, 10.0, 95.0, "0,0,0"),
    ] {
        let pose = format!("{r},{a},{b},{orientation}");
        let s = ok(&["simulate", "--coils", &coils, "--pose", &pose], "");
        let exact = jsonl(&ok(
            &["solve", "--model", "characterized", "--coils", &coils],
            &s,
        ));
        let dipole = jsonl(&ok(&["solve", "--coils", &coils], &s));
        let truth = truth_position(r, a, b);
        let e_exact = dist(position(&exact[0]), truth);
        let e_dipole = dist(position(&dipole[0]), truth);
        println!(
            "R = {r} m: characterized {e_exact:.2e} m, dipole {:.3} mm",
            e_dipole * 1e3
        );
        assert!(e_exact < 1e-6, "{e_exact}");
        assert!(e_dipole > 1e-4, "{e_dipole}");
        assert_eq!(exact[0]["distorted"], false);
        assert!(exact[0]["distortion"].as_f64().unwrap() < 1e-6);
        // The dipole model cannot explain these signals: flagged.
        assert_eq!(dipole[0]["distorted"], true);
    }
}

#[test]
fn issue7_cli_sphere_near_the_sensor_is_flagged() {
    let pose = "0.3,20,80,10,30,45";
    let p = truth_position(0.3, 20.0, 80.0);
    let sphere = format!("{},{},{},0.01", p[0] + 0.05, p[1], p[2]);
    let base = [
        "simulate", "--pose", pose, "--noise", "0.01%", "--count", "50",
    ];
    let clean = ok(&base, "");
    let mut with = base.to_vec();
    with.extend(["--sphere", &sphere]);
    let distorted = ok(&with, "");
    let solve = ["solve", "--noise-sigma", "0.01%"];
    let clean_poses = jsonl(&ok(&solve, &clean));
    let bad_poses = jsonl(&ok(&solve, &distorted));
    let flagged = |v: &[Value]| v.iter().filter(|r| r["distorted"] == true).count();
    let shift = dist(position(&bad_poses[0]), p);
    println!(
        "sphere: pose moved {:.2} mm, {} of 50 flagged; clean: {} of 50 flagged",
        shift * 1e3,
        flagged(&bad_poses),
        flagged(&clean_poses)
    );
    assert!(shift > 1e-3);
    assert_eq!(flagged(&bad_poses), 50);
    assert!(flagged(&clean_poses) <= 1);
}

#[test]
fn csv_appends_the_distortion_columns_at_the_end() {
    let s = ok(&["simulate", "--pose", "0.3,30,45,10,30,45"], "");
    let csv = ok(&["solve", "--format", "csv"], &s);
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    assert_eq!(header[..3], ["line", "frame", "t_s"]);
    assert_eq!(header[16], "residual");
    assert_eq!(header[17], "error");
    // Their index stays (later columns, such as `lock` and `quadrature` of `track`,
    // come after them).
    assert_eq!(header[25..27], ["distortion", "distorted"]);
    assert_eq!(header[27..], ["lock", "quadrature"]);
    let row: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    assert_eq!(row.len(), header.len());
    assert_eq!(row[26], "false");
}

#[test]
fn coil_option_errors_are_clear() {
    // A usage error (issue 10: was exit 1).
    let o = run(&["solve", "--model", "characterized"], "");
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--coils"));
    let dir = std::env::temp_dir().join(format!("emtrack-coils-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "[[transmitter]]\naxis = [0, 0, 0]\n").unwrap();
    let o = run(&["solve", "--coils", bad.to_str().unwrap()], "");
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.toml"), "{err}");
    let o = run(&["simulate", "--sphere", "0,0,0"], "");
    assert_eq!(o.status.code(), Some(2));
    let o = run(&["paper", "--finite-coils", "0.5"], "");
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn evaluate_with_the_characterized_model() {
    let coils = coil_file();
    let args = |model: &'static str| {
        vec![
            "evaluate".to_string(),
            "--coils".into(),
            coils.clone(),
            "--model".into(),
            model.into(),
            "--workspace".into(),
            "0.06,0.10,0,0.04,0,0".into(),
            "--grid-mm".into(),
            "40".into(),
            "--orientations".into(),
            "2".into(),
            "--trials".into(),
            "3".into(),
            "--noise".into(),
            "0.001%".into(),
            "--json".into(),
        ]
    };
    let report = |model| -> Value {
        let a = args(model);
        let refs: Vec<&str> = a.iter().map(|s| s.as_str()).collect();
        serde_json::from_str(&ok(&refs, "")).unwrap()
    };
    let c = report("characterized");
    let d = report("dipole");
    let refined = |v: &Value| v["methods"][2]["position_rms_mm"].as_f64().unwrap();
    println!(
        "evaluate near the transmitter: refined {:.4} mm (characterized) vs {:.4} mm (dipole)",
        refined(&c),
        refined(&d)
    );
    assert_eq!(c["model"], "characterized");
    assert!(refined(&c) < 0.05 * refined(&d));
}

#[test]
fn paper_with_finite_coils() {
    let text = ok(&["paper", "--finite-coils", "0.03"], "");
    assert!(text.contains("anisotropic, finite coils"), "{text}");
    assert!(text.contains("Best-fitting loop radius"), "{text}");
    let rows: Vec<Value> =
        serde_json::from_str(&ok(&["paper", "--finite-coils", "0.03", "--json"], "")).unwrap();
    let finite: Vec<&Value> = rows
        .iter()
        .filter(|r| r["model"] == "anisotropic-finite")
        .collect();
    assert_eq!(finite.len(), 2);
    // Station 2 with 3 cm loops: the paper's anisotropic α = 59.34°, β = 130.56°.
    let st2 = finite.iter().find(|r| r["station"] == 2).unwrap();
    assert!((st2["alpha_deg"].as_f64().unwrap() - 59.34).abs() < 0.2);
    assert!((st2["beta_deg"].as_f64().unwrap() - 130.56).abs() < 0.5);
    // Without the flag the JSON is unchanged: 12 rows.
    let plain: Vec<Value> = serde_json::from_str(&ok(&["paper", "--json"], "")).unwrap();
    assert_eq!(plain.len(), 12);
}
