//! `excite --multiplex fdm --carriers-hz F1,F2,F3`.

use crate::common::{run, usage_error};

fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

#[test]
fn excite_fdm_drives_every_coil_on_its_carrier() {
    let out = run(
        &[
            "excite",
            "--multiplex",
            "fdm",
            "--carriers-hz",
            "8000,10000,12000",
            "--window-samples",
            "200",
            "--frames",
            "3",
            "--amplitude",
            "0.5",
            "--raw-f32",
            "-",
        ],
        "",
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = f32s(&out.stdout);
    assert_eq!(v.len(), 3 * 600);
    for n in 0..600 {
        for (t, f) in [8000.0, 10000.0, 12000.0].iter().enumerate() {
            let want = 0.5 * (std::f64::consts::TAU * f * n as f64 / 1e5).cos();
            assert!((v[3 * n + t] as f64 - want).abs() < 1e-6, "{n} {t}");
        }
    }
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("carriers 8000 / 10000 / 12000 Hz"), "{err}");
}

#[test]
fn bad_carrier_sets_are_usage_errors_naming_the_nearest_window() {
    let out = run(
        &[
            "excite",
            "--multiplex",
            "fdm",
            "--carriers-hz",
            "9000,10000,10700",
            "--frames",
            "1",
            "--raw-f32",
            "-",
        ],
        "",
    );
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("9000,10000,10700"), "{err}");
    assert!(err.contains("nearest good window: 1000 samples"), "{err}");
    for args in [
        &[
            "excite",
            "--carriers-hz",
            "9000,10000,11000",
            "--frames",
            "1",
            "--raw-f32",
            "-",
        ][..],
        &[
            "excite",
            "--multiplex",
            "fdm",
            "--idle-slot",
            "--frames",
            "1",
            "--raw-f32",
            "-",
        ][..],
        &[
            "excite",
            "--multiplex",
            "fdm",
            "--carriers-hz",
            "9000,9000,11000",
            "--frames",
            "1",
            "--raw-f32",
            "-",
        ][..],
    ] {
        let out = run(args, "");
        assert_eq!(out.status.code(), Some(2), "{args:?}");
    }
}

/// Regression (robustness leftovers, defect 2): `--carrier-hz` and `--settle-samples`
/// (time division's) were silently ignored with `--multiplex fdm`; now usage errors
/// naming the flag, in `track`, `simulate --capture` and `excite`.
#[test]
fn tdm_only_framing_flags_with_fdm_are_usage_errors() {
    for (command, flag) in [
        (
            "track - --raw-f32 --multiplex fdm --carrier-hz 9000",
            "--carrier-hz",
        ),
        (
            "track - --raw-f32 --multiplex fdm --settle-samples 10",
            "--settle-samples",
        ),
        (
            "simulate --count 1 --capture - --raw-f32 --multiplex fdm --carrier-hz 10000",
            "--carrier-hz",
        ),
        (
            "excite --multiplex fdm --settle-samples 20 --frames 1 --raw-f32 -",
            "--settle-samples",
        ),
        // Regression (noticed in review): a preset's carrier, slots and settle were
        // dropped without a word with frequency division (only its rate was used).
        (
            "track - --raw-f32 --multiplex fdm --preset 100k",
            "--preset 100k",
        ),
        (
            "simulate --count 1 --capture - --raw-f32 --multiplex fdm --preset 48k",
            "--preset 48k",
        ),
        (
            "excite --multiplex fdm --preset 96k --frames 1 --raw-f32 -",
            "--preset 96k",
        ),
    ] {
        usage_error(command, &[flag, "--multiplex tdm"]);
    }
    // With time division they still apply.
    let o = run(
        &[
            "excite",
            "--settle-samples",
            "20",
            "--frames",
            "1",
            "--raw-f32",
            "-",
        ],
        "",
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Regression (attack on the newest inputs): `--window-samples 18446744073709551615`
/// panicked in `track` (an overflow computing the nearest window) and, in `view`, killed
/// the capture thread ("the capture thread ended before reading the capture"); a long
/// window of whole cycles was called "not whole cycles". Both: exit 2, "at most".
#[test]
fn an_fdm_window_beyond_the_limit_is_a_usage_error_not_a_panic() {
    for w in ["18446744073709551615", "100000000000"] {
        for command in [
            format!("track - --raw-f32 --multiplex fdm --window-samples {w}"),
            format!("view --http 0 --count 1 --multiplex fdm --window-samples {w}"),
        ] {
            usage_error(&command, &["--window-samples", "at most 1048576"]);
        }
    }
}

/// Regression (attack on the newest inputs): NaN or infinite samples gave matrix
/// records (`--emit matrices`, Python `demodulate`) of nulls with no `"error"`, and with
/// time division a misleading "the framing looks wrong" warning. Now each such frame
/// is an error record naming the cause, with either multiplexing, and the other frames
/// are untouched.
#[test]
fn non_finite_samples_give_error_records_not_silent_null_matrices() {
    let dir = std::env::temp_dir().join(format!("emtrack-nonfinite-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for multiplex in ["tdm", "fdm"] {
        let raw = dir.join(format!("{multiplex}.f32"));
        let raw_s = raw.to_str().unwrap();
        let simulate =
            format!("simulate --count 6 --capture {raw_s} --raw-f32 --multiplex {multiplex}");
        let o = run(&simulate.split_whitespace().collect::<Vec<_>>(), "");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let mut bytes = std::fs::read(&raw).unwrap();
        // Frame 0 (600 samples × 3 channels), past slot x's 40 settle samples: one NaN
        // (sample 100, channel 0) and one infinite sample (sample 150, channel 1).
        bytes[1200..1204].copy_from_slice(&f32::NAN.to_le_bytes());
        bytes[1804..1808].copy_from_slice(&f32::INFINITY.to_le_bytes());
        std::fs::write(&raw, &bytes).unwrap();
        for emit in ["matrices", "poses"] {
            let args = [
                "track",
                raw_s,
                "--raw-f32",
                "--multiplex",
                multiplex,
                "--emit",
                emit,
            ];
            let o = run(&args, "");
            assert!(o.status.success(), "{args:?}");
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!err.contains("framing looks wrong"), "{args:?}: {err}");
            let records: Vec<serde_json::Value> = String::from_utf8_lossy(&o.stdout)
                .lines()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect();
            assert_eq!(records.len(), 6, "{args:?}");
            let e = records[0]["error"]
                .as_str()
                .unwrap_or_else(|| panic!("{args:?}"));
            assert!(
                e.contains("not finite") && e.contains("NaN or infinite"),
                "{e}"
            );
            for r in &records[1..] {
                assert!(r.get("error").is_none(), "{args:?}: {r}");
                let key = if emit == "matrices" {
                    "s"
                } else {
                    "position_m"
                };
                assert!(r[key].is_array(), "{args:?}: {r}");
            }
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}
