//! Tracker configuration files (docs/reference.md §4.12): the documented example, every
//! validation error naming its key, and no panic on any input.

use std::path::Path;

use emtrack_core::{Hemisphere, HemisphereMode, TransformKind};
use emtrack_io::{GainSource, SensorRole, TrackerConfig, TrackerConfigError};
use proptest::prelude::*;

const EXAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../docs/tracker-tools.toml");

fn parse(text: &str) -> Result<TrackerConfig, TrackerConfigError> {
    TrackerConfig::from_toml_str(text, "cfg.toml", Path::new("/base"))
}

fn error(text: &str) -> String {
    parse(text).unwrap_err().to_string()
}

#[test]
fn the_documented_example_reads_and_loads() {
    let cfg = TrackerConfig::load(Path::new(EXAMPLE)).unwrap();
    assert_eq!(cfg.reference.as_deref(), Some("Reference"));
    assert_eq!(cfg.reference_index(), Some(1));
    assert_eq!(cfg.channels_needed(), 6);
    let lab = cfg.lab_from_tracker.unwrap();
    assert!(lab.translation.vector.norm() == 0.0 && lab.rotation.angle() == 0.0);
    let [stylus, reference] = &cfg.sensors[..] else {
        panic!("two sensors")
    };
    assert_eq!(stylus.name, "Stylus");
    assert_eq!(stylus.channels, [0, 1, 2]);
    assert_eq!(stylus.tip_from_sensor_m, Some([0.0, 0.0, 0.12]));
    assert_eq!(stylus.role, SensorRole::Tool);
    assert_eq!(stylus.kind.as_deref(), Some("stylus"));
    assert_eq!(
        stylus.hemisphere,
        Some(HemisphereMode::Fixed(Hemisphere::PLUS_X))
    );
    assert_eq!(reference.role, SensorRole::Reference);
    assert_eq!(reference.channels, [3, 4, 5]);
    // The coil path is resolved against the file's directory (docs/).
    let coils = reference.coils.as_ref().unwrap();
    assert!(coils.ends_with("docs/coils-nominal.toml"), "{coils:?}");
    // Loading: the stylus's named gains; the reference's coil model, whose gains replace
    // its named set, and its own workspace.
    let default = GainSource::parse("paper");
    let s = stylus.load_calibration(&default).unwrap();
    assert_eq!(s.gains, emtrack_core::GainMatrix::paper_simulation());
    assert!(s.coils.is_none() && s.phases_deg.is_none() && s.workspace.is_none());
    let r = reference.load_calibration(&default).unwrap();
    let model = r.coils.unwrap();
    assert_eq!(r.gains, *model.gains());
    let w = r.workspace.unwrap();
    assert_eq!(w.min_m().x, 0.05);
    assert_eq!(w.max_m().z, 0.35);
    // Its tracker is characterized with that workspace; the stylus's a dipole tracker.
    let hemisphere = reference.hemisphere.unwrap();
    let t = r.tracker(hemisphere);
    assert!(t.model().is_some() && t.workspace() == Some(&w));
    assert_eq!(r.status_rules().workspace, Some(w));
    let t = s.tracker(stylus.hemisphere.unwrap());
    assert!(t.model().is_none() && t.workspace().is_none());
    assert_eq!(s.status_rules().workspace, None);
    // The PLUS names of the four default transforms.
    let tools = cfg.tools();
    let names: Vec<String> = tools
        .iter()
        .flat_map(|t| {
            t.names()
                .filter(|(k, _)| k.in_default_set(true))
                .map(|(_, n)| n.to_string())
                .collect::<Vec<_>>()
        })
        .collect();
    assert_eq!(
        names,
        [
            "StylusToTracker",
            "StylusToReference",
            "StylusTipToReference",
            "ReferenceToTracker"
        ]
    );
    assert!(
        tools[0]
            .names()
            .any(|(k, n)| k == TransformKind::TipToTracker && n.as_str() == "StylusTipToTracker")
    );
}

#[test]
fn relative_calibration_paths_and_defaults() {
    let cfg = parse(
        "[[sensor]]\nname = \"Probe\"\nchannels = [2, 0, 1]\ngains = \"cal/probe.toml\"\n\
         [[sensor]]\nname = \"Needle\"\nchannels = [5, 4, 3]\ngains = \"/abs/needle.toml\"\nhemisphere = \"auto:-z\"\n",
    )
    .unwrap();
    assert_eq!(
        cfg.sensors[0].gains,
        Some(GainSource::File("/base/cal/probe.toml".into()))
    );
    assert_eq!(
        cfg.sensors[1].gains,
        Some(GainSource::File("/abs/needle.toml".into()))
    );
    assert_eq!(cfg.sensors[0].hemisphere, None);
    assert_eq!(
        cfg.sensors[1].hemisphere,
        Some(HemisphereMode::Auto(Hemisphere::MINUS_Z))
    );
    assert_eq!(cfg.sensors[0].role, SensorRole::Sensor);
    assert_eq!(cfg.reference, None);
    // Without a reference: tracker-frame transforms only.
    let tools = cfg.tools();
    assert_eq!(tools[0].names().count(), 1);
    // A missing calibration file is an error naming the sensor and the file.
    let e = cfg.sensors[0]
        .load_calibration(&GainSource::parse("paper"))
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("sensor Probe: gains /base/cal/probe.toml"),
        "{e}"
    );
    // No gains: the default (the command line's --gains).
    let cfg = parse("[[sensor]]\nname = \"A\"\nchannels = [0, 1, 2]\n").unwrap();
    let c = cfg.sensors[0]
        .load_calibration(&GainSource::parse("paper-experiment"))
        .unwrap();
    assert_eq!(c.gains, emtrack_core::GainMatrix::paper_experiment());
}

#[test]
fn every_mistake_is_an_error_naming_the_key_and_the_reason() {
    let two = |a: &str, b: &str| {
        format!(
            "[[sensor]]\nname = \"A\"\nchannels = [0, 1, 2]\n{a}\n[[sensor]]\nname = \"B\"\nchannels = [3, 4, 5]\n{b}\n"
        )
    };
    let cases: Vec<(String, &str)> = vec![
        (
            "".into(),
            "cfg.toml: no sensor: give one [[sensor]] table per sensor",
        ),
        (
            "sensor = 3".into(),
            "cfg.toml: sensor: expected [[sensor]] tables, found integer",
        ),
        (
            "sensors = []".into(),
            "cfg.toml: unknown key \"sensors\" (known: reference, lab_from_tracker, sensor)",
        ),
        (
            "[[sensor]]\nchannels = [0, 1, 2]".into(),
            "cfg.toml: sensor[0].name: missing (every sensor needs a name)",
        ),
        (
            "[[sensor]]\nname = \"A\"".into(),
            "cfg.toml: sensor[0] (A): channels: missing (three receiver channels [x, y, z])",
        ),
        (
            "[[sensor]]\nname = \"A\"\nchannels = [0, 1]".into(),
            "cfg.toml: sensor[0] (A): channels: expected three channel numbers [x, y, z]",
        ),
        (
            "[[sensor]]\nname = \"A\"\nchannels = [0, 1, -1]".into(),
            "cfg.toml: sensor[0] (A): channels[2]: expected a channel number from 0 to 1023, found -1",
        ),
        (
            "[[sensor]]\nname = \"A\"\nchannels = [0, 1, 1024]".into(),
            "cfg.toml: sensor[0] (A): channels[2]: expected a channel number from 0 to 1023, found 1024",
        ),
        (
            "[[sensor]]\nname = \"A\"\nchannels = [0, 1, 0]".into(),
            "cfg.toml: sensor[0] (A): channels: channel 0 is given twice",
        ),
        (
            "[[sensor]]\nname = \"A\"\nchannels = [0, 1, 2]\nchanels = 1".into(),
            "cfg.toml: sensor[0] (A): unknown key \"chanels\" (known: name, channels, gains, coils, hemisphere, tip_from_sensor_m, role, kind, workspace)",
        ),
        (
            two("", "name = \"A\"").replace("name = \"B\"\n", ""),
            "cfg.toml: sensor[1] (A): name: \"A\" is also sensor[0]'s name",
        ),
        (
            two("", "").replace("[3, 4, 5]", "[3, 2, 5]"),
            "cfg.toml: sensor[1] (B): channels: channel 2 is already sensor[0] (A)'s",
        ),
        (
            format!("reference = \"C\"\n{}", two("", "")),
            "cfg.toml: reference: \"C\" is not a sensor (sensors: A, B)",
        ),
        (
            two("role = \"reference\"", ""),
            "cfg.toml: sensor[0] (A): role: \"reference\", but the top-level reference is not given (add reference = NAME)",
        ),
        (
            format!("reference = \"B\"\n{}", two("", "role = \"tool\"")),
            "cfg.toml: sensor[1] (B): role: \"tool\", but it is the top-level reference (role = \"reference\" or no role)",
        ),
        (
            two("role = \"probe\"", ""),
            "cfg.toml: sensor[0] (A): role: \"probe\" is not a role (reference, tool or sensor)",
        ),
        (
            "[[sensor]]\nname = \"my tool\"\nchannels = [0, 1, 2]".into(),
            "cfg.toml: sensor[0].name \"my tool\": ' ' is not allowed: only ASCII letters and digits (an OpenIGTLink/PLUS frame name)",
        ),
        (
            "[[sensor]]\nname = \"stylus\"\nchannels = [0, 1, 2]".into(),
            "cfg.toml: sensor[0].name \"stylus\": must start with an upper-case letter (PLUS capitalizes frame names)",
        ),
        (
            "[[sensor]]\nname = \"ToolToX\"\nchannels = [0, 1, 2]".into(),
            "cfg.toml: sensor[0].name \"ToolToX\": must not contain \"To\" followed by an upper-case letter or digit, nor end in \"To\" (PLUS splits <From>To<To> names there)",
        ),
        (
            "[[sensor]]\nname = \"Tracker\"\nchannels = [0, 1, 2]".into(),
            "cfg.toml: sensor[0] (Tracker): name: \"Tracker\" is the name of a frame of its own",
        ),
        (
            format!(
                "reference = \"Reference\"\n{}",
                two("tip_from_sensor_m = [0, 0, 0.1]", "")
            )
            .replace("\"B\"", "\"Reference\"")
            .replace("\"A\"", "\"Stylus1\""),
            "cfg.toml: sensor[0] (Stylus1): name \"Stylus1\": device name Stylus1TipToReference is 21 bytes, longer than OpenIGTLink's 20-byte device name",
        ),
        (
            two("tip_from_sensor_m = [0, 0, 0.1]", "").replace("\"B\"", "\"ATip\""),
            "cfg.toml: sensor[1] (ATip): name: \"ATip\" is also the tip frame of tool \"A\"",
        ),
        (
            two("tip_from_sensor_m = [0, 0, 120]", ""),
            "cfg.toml: sensor[0] (A): tip_from_sensor_m: [0.0, 0.0, 120.0] is over 1 m from the sensor (metres, not millimetres)",
        ),
        (
            two("tip_from_sensor_m = [0, 0]", ""),
            "cfg.toml: sensor[0] (A): tip_from_sensor_m: expected 3 numbers, found 2 elements",
        ),
        (
            two("tip_from_sensor_m = [0, 0, nan]", ""),
            "cfg.toml: sensor[0] (A): tip_from_sensor_m: must be finite",
        ),
        (
            two("hemisphere = \"up\"", ""),
            "cfg.toml: sensor[0] (A): hemisphere: ",
        ),
        (
            two("gains = 3", ""),
            "cfg.toml: sensor[0] (A): gains: expected a string, found integer",
        ),
        (
            two("workspace = { min_m = [0, 0, 0] }", ""),
            "cfg.toml: sensor[0] (A): workspace: missing max_m",
        ),
        (
            two("workspace = { min_m = [0, 0, 0], max_m = [1, -1, 1] }", ""),
            "cfg.toml: sensor[0] (A): workspace: min_m must be below max_m on every axis, all finite",
        ),
        (
            format!("lab_from_tracker = 1\n{}", two("", "")),
            "cfg.toml: lab_from_tracker: expected a table { position_m = [..], quat_wxyz = [..] }, found integer",
        ),
        (
            format!(
                "lab_from_tracker = {{ position_m = [0, 0, 0], quat_wxyz = [2, 0, 0, 0] }}\n{}",
                two("", "")
            ),
            "cfg.toml: \"lab_from_tracker.quat_wxyz\" is not a unit quaternion (norm 2)",
        ),
        (
            format!(
                "lab_from_tracker = {{ quat_wxyz = [1, 0, 0, 0] }}\n{}",
                two("", "")
            ),
            "cfg.toml: lab_from_tracker: missing position_m",
        ),
        (
            format!(
                "lab_from_tracker = {{ position_m = [0, 0, 0] }}\n{}",
                two("", "")
            )
            .replace("\"B\"", "\"Lab\""),
            "cfg.toml: sensor[1] (Lab): name: \"Lab\" is the name of a frame of its own",
        ),
        ("[[sensor]\n".into(), "cfg.toml: TOML parse error at line 1"),
    ];
    for (text, want) in cases {
        let got = error(&text);
        assert!(
            got.starts_with(want),
            "input:\n{text}\ngot:  {got}\nwant: {want}"
        );
    }
}

#[test]
fn a_missing_file_names_it() {
    let e = TrackerConfig::load(Path::new("/nonexistent/tools.toml")).unwrap_err();
    assert!(
        e.to_string().starts_with("/nonexistent/tools.toml: "),
        "{e}"
    );
}

#[test]
fn many_sensors_any_channel_map() {
    // 341 sensors use 1023 channels, the reversed map included.
    let mut text = String::new();
    for k in 0..341 {
        let c = 1022 - 3 * k;
        text.push_str(&format!(
            "[[sensor]]\nname = \"S{k}\"\nchannels = [{}, {}, {}]\n",
            c,
            c - 1,
            c - 2
        ));
    }
    let cfg = parse(&text).unwrap();
    assert_eq!(cfg.sensors.len(), 341);
    assert_eq!(cfg.channels_needed(), 1023);
}

fn config_like() -> impl Strategy<Value = String> {
    prop::collection::vec(
        prop_oneof![
            Just("[[sensor]]\n"),
            Just("name = \"Stylus\"\n"),
            Just("name = \"Reference\"\n"),
            Just("name = \"StylusTip\"\n"),
            Just("channels = [0, 1, 2]\n"),
            Just("channels = [3, 4, 5]\n"),
            Just("channels = [2, 2, 9999999999999]\n"),
            Just("reference = \"Reference\"\n"),
            Just("tip_from_sensor_m = [0, 0, 0.12]\n"),
            Just("role = \"reference\"\n"),
            Just("role = \"tool\"\n"),
            Just("hemisphere = \"auto\"\n"),
            Just("gains = \"paper\"\n"),
            Just("[sensor.workspace]\nmin_m = [0, 0, 0]\nmax_m = [1, 1, 1]\n"),
            Just("[lab_from_tracker]\nposition_m = [0, 0, 0]\nquat_wxyz = [1, 0, 0, 0]\n"),
            Just("kind = \"x\"\n"),
            Just("= [\n"),
            Just("\"\n"),
        ],
        0..24,
    )
    .prop_map(|parts| parts.concat())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    /// Any text gives a configuration or an error with the file's name, never a panic;
    /// an accepted configuration's names all build.
    #[test]
    fn the_parser_never_panics(text in prop_oneof![config_like(), ".{0,300}"]) {
        match parse(&text) {
            Ok(cfg) => {
                prop_assert!(!cfg.sensors.is_empty());
                let tools = cfg.tools();
                prop_assert_eq!(tools.len(), cfg.sensors.len());
                for t in &tools {
                    for (_, n) in t.names() {
                        prop_assert!(n.as_str().len() <= 20);
                    }
                }
            }
            Err(e) => prop_assert!(e.to_string().starts_with("cfg.toml: ")),
        }
    }
}
