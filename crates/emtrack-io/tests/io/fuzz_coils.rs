//! Property-based fuzzing of coil characterization files and of the models they build:
//! any text gives a model or an error naming the file; any model and pose give signals or
//! `None`, never a panic.

use emtrack_core::{EulerAngles, Hemisphere, Pose, Refine, SphericalPosition, nalgebra::Matrix3};
use emtrack_io::coils_from_toml_str;
use proptest::prelude::*;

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
