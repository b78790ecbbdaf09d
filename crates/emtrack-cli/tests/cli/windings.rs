//! Issue 11, item 6 on the command line: coil files with `circular-winding` and
//! `rectangular-winding` shapes in `simulate --coils`, `solve --model characterized`,
//! `calibrate points --fit-coils` (shapes kept and written back), and their refusals.

use std::path::{Path, PathBuf};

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

fn dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("emtrack-wind-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The issue's transmitter (stacks of nine 20 mm rectangles 0.75 mm apart) with small
/// centre and axis errors, and receivers wound as small three-turn solenoids.
const TRUTH: &str = r#"
[[transmitter]]
axis = [1.0, 0.004, -0.003]
centre_m = [0.0002, 0.0, 0.0]
shape = "rectangular-winding"
width_m = 0.02
height_m = 0.02
length_m = 0.00675
turns_per_layer = 9
[[transmitter]]
axis = [0.002, 1.0, 0.003]
centre_m = [0.0, -0.0001, 0.0001]
shape = "rectangular-winding"
width_m = 0.02
height_m = 0.02
length_m = 0.00675
turns_per_layer = 9
[[transmitter]]
shape = "rectangular-winding"
inner_width_m = 0.019
inner_height_m = 0.019
depth_m = 0.001
length_m = 0.00675
layers = 2
turns_per_layer = 9
[[receiver]]
shape = "circular-winding"
inner_radius_m = 0.001
outer_radius_m = 0.0015
length_m = 0.003
layers = 1
turns_per_layer = 3
[[receiver]]
shape = "circular-winding"
radius_m = 0.00125
length_m = 0.003
turns_per_layer = 3
[[receiver]]
shape = "circular-winding"
inner_radius_m = 0.001
outer_radius_m = 0.0015
length_m = 0.003
layers = 1
turns_per_layer = 3
gain = 1.04
"#;

fn position(v: &Value) -> [f64; 3] {
    let p = v["position_m"].as_array().unwrap();
    [0, 1, 2].map(|i| p[i].as_f64().unwrap())
}

fn truth_position(r: f64, a: f64, b: f64) -> [f64; 3] {
    let (a, b) = (a.to_radians(), b.to_radians());
    [r * b.sin() * a.cos(), r * b.sin() * a.sin(), r * b.cos()]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

const POSES: [(f64, f64, f64, &str); 3] = [
    (0.08, 20.0, 80.0, "10,30,45"),
    (0.15, -50.0, 120.0, "170,-60,-120"),
    (0.3, 10.0, 95.0, "0,0,0"),
];

/// Worst position error of `solve --model characterized --coils model` on signals
/// simulated with `truth`.
fn worst_error(truth: &str, model: &str) -> f64 {
    let mut worst = 0.0f64;
    for (r, a, b, orientation) in POSES {
        let pose = format!("{r},{a},{b},{orientation}");
        let sig = ok(&["simulate", "--coils", truth, "--pose", &pose], "");
        let solved = ok(
            &["solve", "--model", "characterized", "--coils", model],
            &sig,
        );
        let v: Value = serde_json::from_str(solved.lines().next().unwrap()).unwrap();
        assert!(v.get("error").is_none(), "{v}");
        worst = worst.max(dist(position(&v), truth_position(r, a, b)));
    }
    worst
}

#[test]
fn issue11_windings_simulate_and_solve_exactly() {
    let d = dir("exact");
    let truth = d.join("truth.toml");
    std::fs::write(&truth, TRUTH).unwrap();
    let worst = worst_error(s(&truth), s(&truth));
    println!("windings, characterized model: worst position error {worst:.2e} m");
    assert!(worst < 1e-9, "{worst:e}");
    let example = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../docs/coils-windings.toml"
    );
    let worst = worst_error(example, example);
    println!("docs/coils-windings.toml: worst position error {worst:.2e} m");
    assert!(worst < 1e-9, "{worst:e}");
    // The same coils as single nominal rectangles and loops miss by a fraction of a mm.
    let nominal = TRUTH
        .replace("rectangular-winding", "rectangle")
        .replace("circular-winding", "circle")
        .replace("length_m = 0.00675\n", "")
        .replace("length_m = 0.003\n", "")
        .replace("turns_per_layer = 9\n", "")
        .replace("turns_per_layer = 3\n", "")
        .replace("layers = 1\n", "")
        .replace(
            "inner_radius_m = 0.001\nouter_radius_m = 0.0015\n",
            "radius_m = 0.00125\n",
        )
        .replace(
            "inner_width_m = 0.019\ninner_height_m = 0.019\ndepth_m = 0.001\n",
            "width_m = 0.0195\nheight_m = 0.0195\n",
        )
        .replace("layers = 2\n", "");
    let nominal_file = d.join("nominal.toml");
    std::fs::write(&nominal_file, &nominal).unwrap();
    let off = worst_error(s(&truth), s(&nominal_file));
    println!("the same coils as single rectangles and loops: worst {off:.2e} m");
    assert!(off > 1e-5, "{off:e}");
}

#[test]
fn issue11_fit_coils_keeps_winding_shapes_and_writes_them_back() {
    let d = dir("fit");
    let truth = d.join("truth.toml");
    std::fs::write(&truth, TRUTH).unwrap();
    // The nominal start: the same windings on the axes at the origin, unit gains.
    let start_text = TRUTH
        .replace("axis = [1.0, 0.004, -0.003]\n", "")
        .replace("axis = [0.002, 1.0, 0.003]\n", "")
        .replace("centre_m = [0.0002, 0.0, 0.0]\n", "")
        .replace("centre_m = [0.0, -0.0001, 0.0001]\n", "")
        .replace("gain = 1.04\n", "");
    let start = d.join("start.toml");
    std::fs::write(&start, &start_text).unwrap();
    let points = ok(
        &[
            "calibrate",
            "simulate-points",
            "--coils",
            s(&truth),
            "--count",
            "30",
            "--seed",
            "3",
        ],
        "",
    );
    let out = d.join("fitted.toml");
    ok(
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
    let t: toml::Table = std::fs::read_to_string(&out).unwrap().parse().unwrap();
    assert!(t["residual_rms"].as_float().unwrap() < 1e-10, "{t}");
    let tx = t["transmitter"].as_array().unwrap();
    assert_eq!(tx[0]["shape"].as_str(), Some("rectangular-winding"));
    assert_eq!(tx[0]["turns_per_layer"].as_integer(), Some(9));
    assert_eq!(tx[0]["length_m"].as_float(), Some(0.00675));
    assert_eq!(tx[2]["layers"].as_integer(), Some(2));
    assert_eq!(tx[2]["depth_m"].as_float(), Some(0.001));
    let rx = t["receiver"].as_array().unwrap();
    assert_eq!(rx[1]["shape"].as_str(), Some("circular-winding"));
    assert_eq!(rx[1]["inner_radius_m"].as_float(), Some(0.00125));
    assert_eq!(rx[1]["outer_radius_m"].as_float(), Some(0.00125));
    let c = tx[0]["centre_m"].as_array().unwrap();
    assert!((c[0].as_float().unwrap() - 2e-4).abs() < 1e-9, "{c:?}");
    let worst = worst_error(s(&truth), s(&out));
    println!("fitted windings: worst position error {worst:.2e} m");
    assert!(worst < 1e-7, "{worst:e}");
}

#[test]
fn issue11_wrong_or_inconsistent_winding_keys_are_refused_naming_the_key() {
    let d = dir("refuse");
    let rest = "[[transmitter]]\n[[transmitter]]\n[[receiver]]\n[[receiver]]\n[[receiver]]\n";
    for (coil, message) in [
        (
            "shape = \"circle\"\nradius_m = 0.01\nlength_m = 0.01",
            "transmitter x: length_m does not belong to shape \"circle\"",
        ),
        (
            "shape = \"rectangle\"\nwidth_m = 0.01\nheight_m = 0.01\nradius_m = 0.01",
            "transmitter x: radius_m does not belong to shape \"rectangle\"",
        ),
        (
            "shape = \"circular-winding\"\ninner_radius_m = 0.01\nouter_radius_m = 0.005\nlength_m = 0.01\nlayers = 2\nturns_per_layer = 4",
            "transmitter x: outer_radius_m must be finite and at least inner_radius_m",
        ),
        (
            "shape = \"circular-winding\"\nradius_m = 0.01\ninner_radius_m = 0.01\nouter_radius_m = 0.02\nlength_m = 0.01\nlayers = 2\nturns_per_layer = 4",
            "transmitter x: give either radius_m or inner_radius_m and outer_radius_m, not both",
        ),
        (
            "shape = \"circular-winding\"\nradius_m = 0.01\nlength_m = 0.01",
            "transmitter x: shape \"circular-winding\" needs turns_per_layer",
        ),
        (
            "shape = \"circular-winding\"\ninner_radius_m = 0.01\nouter_radius_m = 0.02\nlength_m = 0.01\nturns_per_layer = 4",
            "transmitter x: shape \"circular-winding\" needs layers",
        ),
        (
            "shape = \"circular-winding\"\nradius_m = 0.01\nlength_m = 0.0\nturns_per_layer = 4",
            "transmitter x: a layer of several turns (turns_per_layer > 1) needs length_m > 0",
        ),
        (
            "shape = \"circular-winding\"\nradius_m = 0.01\nlength_m = 0.01\nturns_per_layer = 0",
            "transmitter x: turns_per_layer must be an integer from 1 to 1000000, not 0",
        ),
        (
            "shape = \"circular-winding\"\nradius_m = 0.01\nlength_m = 0.01\nturns_per_layer = 4\nlayers = 3",
            "transmitter x: a thin winding (radius_m) has one layer: give inner_radius_m and outer_radius_m for several",
        ),
        (
            "shape = \"rectangular-winding\"\ninner_width_m = 0.01\ninner_height_m = 0.01\ndepth_m = 0\nlength_m = 0.01\nlayers = 3\nturns_per_layer = 4",
            "transmitter x: a winding of several layers needs depth_m > 0",
        ),
        (
            "shape = \"rectangular-winding\"\nwidth_m = 0.01\nlength_m = 0.01\nturns_per_layer = 4",
            "transmitter x: shape \"rectangular-winding\" needs width_m and height_m (a single thin layer) or inner_width_m and inner_height_m and depth_m",
        ),
        (
            "shape = \"rectangular-winding\"\nwidth_m = -0.01\nheight_m = 0.01\nlength_m = 0.01\nturns_per_layer = 4",
            "transmitter x: width_m must be finite and positive",
        ),
        (
            "shape = \"rectangular-winding\"\nwidth_m = 0.01\nheight_m = 0.01\nlength_m = -1\nturns_per_layer = 4",
            "transmitter x: length_m must be finite and not negative",
        ),
    ] {
        let f = d.join("bad.toml");
        std::fs::write(&f, format!("[[transmitter]]\n{coil}\n{rest}")).unwrap();
        let o = run(
            &["simulate", "--coils", s(&f), "--pose", "0.2,0,90,0,0,0"],
            "",
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{coil}");
        assert!(err.contains(message), "{coil}\n{err}");
        assert!(!err.contains("panicked"), "{err}");
    }
}
