//! Property-based fuzzing of coil characterization files and of the models they build:
//! any text gives a model or an error naming the file; any model and pose give signals or
//! `None`, never a panic.

use emtrack_core::{EulerAngles, Hemisphere, Pose, Refine, SphericalPosition, nalgebra::Matrix3};
use emtrack_io::coils_from_toml_str;
use proptest::prelude::*;
use proptest::strategy::ValueTree;

fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("0".to_string()),
        Just("-0.0".to_string()),
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("1e308".to_string()),
        Just("1e-300".to_string()),
        (-1.0f64..1.0).prop_map(|v| format!("{v:?}")),
        (1e-4f64..0.3).prop_map(|v| format!("{v:?}")),
    ]
}

fn coil_table(kind: &'static str) -> impl Strategy<Value = String> {
    (
        prop_oneof![
            Just("point"),
            Just("circle"),
            Just("rectangle"),
            Just("blob")
        ],
        prop::collection::vec(number(), 10),
        prop::collection::vec(any::<bool>(), 6),
    )
        .prop_map(move |(shape, n, present)| {
            let mut t = format!("[[{kind}]]\n");
            if present[0] {
                t += &format!("gain = {}\n", n[0]);
            }
            if present[1] {
                t += &format!("axis = [{}, {}, {}]\n", n[1], n[2], n[3]);
            }
            if present[2] {
                t += &format!("centre_m = [{}, {}, {}]\n", n[4], n[5], n[6]);
            }
            if present[3] {
                t += &format!("shape = \"{shape}\"\n");
            }
            if present[4] {
                t += &format!("radius_m = {}\n", n[7]);
            }
            if present[5] {
                t += &format!("width_m = {}\nheight_m = {}\n", n[8], n[9]);
            }
            t
        })
}

fn coil_file() -> impl Strategy<Value = String> {
    (
        prop::collection::vec(coil_table("transmitter"), 2..=4),
        prop::collection::vec(coil_table("receiver"), 2..=4),
        number(),
    )
        .prop_map(|(tx, rx, scale)| format!("gain_scale = {scale}\n{}{}", tx.concat(), rx.concat()))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn coil_files_never_panic(text in coil_file(), r in 0.001f64..2.0, a in -180.0f64..180.0, b in 0.0f64..180.0) {
        match coils_from_toml_str(&text, "fuzz.toml") {
            Err(e) => prop_assert!(e.to_string().starts_with("fuzz.toml: ")),
            Ok(model) => {
                let pose = Pose::from_spherical_euler(
                    SphericalPosition::from_degrees(r, a, b),
                    EulerAngles::from_degrees(10.0, 20.0, 30.0),
                );
                if let Some(s) = model.signals(&pose) {
                    prop_assert!(s.iter().all(|v| v.is_finite()));
                    let _ = Refine::default().solve_model(&s, &model, model.gains(), &Hemisphere::PLUS_X);
                }
                let _ = Refine::default().solve_model(&Matrix3::repeat(1.0), &model, model.gains(), &Hemisphere::PLUS_X);
            }
        }
    }

    #[test]
    fn coil_text_any_string(text in any::<String>()) {
        let _ = coils_from_toml_str(&text, "fuzz.toml");
    }
}

fn count() -> impl Strategy<Value = String> {
    prop_oneof![
        Just("0".to_string()),
        Just("1".to_string()),
        Just("-3".to_string()),
        Just("2.5".to_string()),
        Just("\"4\"".to_string()),
        Just("4000000".to_string()),
        Just("9223372036854775807".to_string()),
        (1u32..20).prop_map(|v| v.to_string()),
    ]
}

/// A coil table with winding keys: mostly those its shape takes (thin or thick form),
/// sometimes a foreign one; numbers and counts from the edge-case strategies.
fn winding_table(kind: &'static str) -> impl Strategy<Value = String> {
    (
        any::<bool>(),
        any::<bool>(),
        prop::collection::vec(
            prop_oneof![
                60 => 1e-4f64..0.02,
                1 => Just(f64::NAN),
                1 => Just(-1e-3),
                1 => Just(0.0),
                1 => Just(1e308),
            ],
            6,
        ),
        prop::collection::vec(
            prop_oneof![15 => (1u32..20).prop_map(|v| v.to_string()), 1 => count()],
            2,
        ),
        prop::collection::vec(prop::bool::weighted(0.03), 3),
    )
        .prop_map(move |(circular, thin, v, c, odd)| {
            let toml = |x: f64| {
                if x.is_nan() {
                    "nan".to_string()
                } else {
                    format!("{x:?}")
                }
            };
            // The outer radius beyond the inner one, mostly.
            let n: Vec<String> = (0..6)
                .map(|i| {
                    toml(if i == 1 && circular && !thin {
                        v[0] + v[1]
                    } else {
                        v[i]
                    })
                })
                .collect();
            let mut t = format!("[[{kind}]]\n");
            if circular {
                t += "shape = \"circular-winding\"\n";
                if thin {
                    t += &format!("radius_m = {}\n", n[0]);
                } else {
                    t += &format!("inner_radius_m = {}\nouter_radius_m = {}\n", n[0], n[1]);
                }
            } else {
                t += "shape = \"rectangular-winding\"\n";
                if thin {
                    t += &format!("width_m = {}\nheight_m = {}\n", n[0], n[1]);
                } else {
                    t += &format!(
                        "inner_width_m = {}\ninner_height_m = {}\ndepth_m = {}\n",
                        n[0], n[1], n[2]
                    );
                }
            }
            if !odd[0] {
                t += &format!("length_m = {}\n", n[3]);
            }
            if !thin || odd[1] {
                t += &format!("layers = {}\n", c[0]);
            }
            t += &format!("turns_per_layer = {}\n", c[1]);
            if odd[2] {
                t += &format!(
                    "{} = {}\n",
                    ["radius_m", "depth_m"][circular as usize],
                    n[4]
                );
            }
            t
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Issue 11: winding keys in any combination give a model or an error naming the
    /// file, and any model signals or `None`.
    #[test]
    fn winding_coil_files_never_panic(
        tx in prop::collection::vec(winding_table("transmitter"), 3),
        rx in prop::collection::vec(winding_table("receiver"), 3),
        receivers in any::<bool>(),
    ) {
        let rx = if receivers { rx.concat() } else { "[[receiver]]\n".repeat(3) };
        let text = format!("{}{rx}", tx.concat());
        match coils_from_toml_str(&text, "fuzz.toml") {
            Err(e) => prop_assert!(e.to_string().starts_with("fuzz.toml: ")),
            Ok(model) => {
                let back = emtrack_io::coils_to_toml_table(&model);
                let again = coils_from_toml_str(&toml::to_string(&back).unwrap(), "back").unwrap();
                for (a, b) in model.transmitter().iter().zip(again.transmitter()) {
                    prop_assert_eq!(a.shape(), b.shape());
                }
                let pose = Pose::from_spherical_euler(
                    SphericalPosition::from_degrees(0.2, 10.0, 80.0),
                    EulerAngles::from_degrees(10.0, 20.0, 30.0),
                );
                if let Some(s) = model.signals(&pose) {
                    prop_assert!(s.iter().all(|v| v.is_finite()));
                }
            }
        }
    }
}

/// The winding fuzz reaches valid models, not only refusals.
#[test]
fn winding_fuzz_builds_models() {
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    let files = prop::collection::vec(winding_table("transmitter"), 3);
    let mut ok = 0;
    for _ in 0..200 {
        let tx = files.new_tree(&mut runner).unwrap().current();
        let text = format!("{}{}", tx.concat(), "[[receiver]]\n".repeat(3));
        ok += coils_from_toml_str(&text, "fuzz.toml").is_ok() as usize;
    }
    println!("{ok} of 200 winding files gave a model");
    assert!(ok >= 20, "{ok}");
}
