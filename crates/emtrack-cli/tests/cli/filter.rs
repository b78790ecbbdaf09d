//! `--filter none|adaptive|kalman` end to end (issue 15, item 3): `solve` of a static
//! noisy pose, error records passing through and restarting the filter, usage errors,
//! and `track` of a capture.

use serde_json::Value;

use crate::common::{run, usage_error};

fn jsonl(o: &std::process::Output) -> Vec<Value> {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn position(v: &Value) -> [f64; 3] {
    let p = v["position_m"].as_array().expect("a pose record");
    [0, 1, 2].map(|i| p[i].as_f64().unwrap())
}

/// Station 1 of the paper, 600 matrices with 0.1 % noise.
fn static_matrices() -> String {
    let o = run(
        &[
            "simulate",
            "--pose",
            "0.3,30,45,10,30,45",
            "--noise",
            "0.1%",
            "--count",
            "600",
            "--seed",
            "3",
        ],
        "",
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

fn jitter_m(records: &[Value]) -> f64 {
    let tail: Vec<[f64; 3]> = records[200..].iter().map(position).collect();
    let n = tail.len() as f64;
    let mean = [0, 1, 2].map(|i| tail.iter().map(|p| p[i]).sum::<f64>() / n);
    (tail
        .iter()
        .map(|p| (0..3).map(|i| (p[i] - mean[i]).powi(2)).sum::<f64>())
        .sum::<f64>()
        / n)
        .sqrt()
}

#[test]
fn issue15_solve_with_the_kalman_filter_cuts_static_jitter_threefold() {
    let input = static_matrices();
    let raw = jsonl(&run(&["solve"], &input));
    let kalman = jsonl(&run(&["solve", "--filter", "kalman"], &input));
    let adaptive = jsonl(&run(&["solve", "--filter", "adaptive"], &input));
    assert_eq!(raw.len(), 600);
    assert_eq!(kalman.len(), 600);
    let (j_raw, j_kalman, j_adaptive) = (jitter_m(&raw), jitter_m(&kalman), jitter_m(&adaptive));
    assert!(j_raw / j_kalman >= 3.0, "{j_raw} vs {j_kalman}");
    assert!(j_adaptive < j_raw, "{j_raw} vs {j_adaptive}");
    // The first record passes through; the Kalman records carry the filter's (smaller)
    // uncertainty.
    assert_eq!(position(&raw[0]), position(&kalman[0]));
    let std = |v: &Value| v["position_std_m"][0].as_f64().unwrap();
    assert!(std(&kalman[500]) < std(&raw[500]));
}

#[test]
fn issue15_an_error_record_stays_an_error_and_restarts_the_filter() {
    let input = static_matrices();
    let mut lines: Vec<&str> = input.lines().collect();
    lines.insert(300, "0 0 0 0 0 0 0 0 0");
    let input = lines.join("\n") + "\n";
    let raw = jsonl(&run(&["solve"], &input));
    let kalman = jsonl(&run(&["solve", "--filter", "kalman"], &input));
    assert!(kalman[300]["error"].as_str().unwrap().contains("all zeros"));
    assert!(kalman[300].get("position_m").is_none());
    // The record after the error starts the filter again: the measurement itself.
    assert_eq!(position(&kalman[301]), position(&raw[301]));
    assert_ne!(position(&kalman[302]), position(&raw[302]));
}

#[test]
fn issue15_filter_options_of_another_filter_are_usage_errors() {
    for args in [
        &["solve", "--predict-ms", "5"][..],
        &["solve", "--filter", "adaptive", "--predict-ms", "5"],
        &[
            "solve",
            "--filter",
            "kalman",
            "--adaptive-position",
            "0.2,0.2,0.8,0.95",
        ],
        &[
            "solve",
            "--filter",
            "adaptive",
            "--adaptive-attitude",
            "0.2,0.9,0.8,0.95",
        ],
        &["solve", "--filter", "kalman", "--process-noise", "0,1"],
        &["solve", "--filter", "lowpass"],
    ] {
        let o = run(args, "");
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(!o.stderr.is_empty());
    }
}

/// Regression: `--predict-ms 1e300` was accepted (finite) and made the predicted
/// poses non-finite (`serve --demo tools --filter kalman --record` stopped at frame 1
/// on a non-finite transform); a lead over a second is refused, naming the option.
#[test]
fn a_predict_ms_beyond_a_second_is_refused() {
    for ms in ["1e300", "1000.5"] {
        let o = run(&["solve", "--filter", "kalman", "--predict-ms", ms], "");
        assert_eq!(o.status.code(), Some(2), "{ms}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("--predict-ms") && err.contains("at most 1000"),
            "{err}"
        );
    }
    let line = "1 0 0 0 1 0 0 0 1\n";
    let o = run(
        &["solve", "--filter", "kalman", "--predict-ms", "1000"],
        line,
    );
    assert_ne!(o.status.code(), Some(2));
}

#[test]
fn issue15_track_filters_a_capture_and_predicts() {
    let dir = std::env::temp_dir().join(format!("emtrack-filter-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let wav = dir.join("static.wav").display().to_string();
    let o = run(
        &[
            "simulate",
            "--capture",
            &wav,
            "--pose",
            "0.3,30,45,10,30,45",
            "--sample-noise",
            "0.05%",
            "--count",
            "400",
        ],
        "",
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let raw = jsonl(&run(&["track", "--capture", &wav], ""));
    for args in [
        &["--filter", "kalman"][..],
        &["--filter", "kalman", "--predict-ms", "6"],
        &["--filter", "adaptive"],
    ] {
        let mut a = vec!["track", "--capture", &wav];
        a.extend_from_slice(args);
        let out = jsonl(&run(&a, ""));
        assert_eq!(out.len(), raw.len(), "{args:?}");
        for (r, f) in raw.iter().zip(&out) {
            assert_eq!(r["frame"], f["frame"]);
            assert_eq!(r["t_s"], f["t_s"]);
            let d: f64 = (0..3)
                .map(|i| (position(r)[i] - position(f)[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(d < 0.005, "{args:?}: {d}");
        }
        assert!(jitter_m(&out) < jitter_m(&raw) / 2.0, "{args:?}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Regression (robustness leftovers, defect 2): `--process-noise` had a default and was
/// silently ignored with `--filter adaptive` or `none`, and `--record-period-ms` with
/// `--filter none` or wherever records carry their own times (`track`, `serve`): each
/// is now a usage error naming the flag and the filter (or input) it needs.
#[test]
fn filter_settings_for_another_filter_are_usage_errors_naming_flag_and_filter() {
    for (command, flag, needs) in [
        (
            "solve --filter adaptive --process-noise 0.01,0.1",
            "--process-noise",
            "--filter kalman",
        ),
        (
            "solve --process-noise 0.01,0.1",
            "--process-noise",
            "--filter kalman",
        ),
        (
            "solve --adaptive-position 0.2,0.2,0.8,0.95",
            "--adaptive-position",
            "--filter adaptive",
        ),
        (
            "solve --filter kalman --adaptive-attitude 0.2,0.2,0.8,0.95",
            "--adaptive-attitude",
            "--filter adaptive",
        ),
        (
            "solve --record-period-ms 10",
            "--record-period-ms",
            "--filter adaptive or kalman",
        ),
        (
            "serve --filter kalman --record-period-ms 10 --count 1",
            "--record-period-ms",
            "without a time",
        ),
        (
            "track - --filter kalman --record-period-ms 10",
            "--record-period-ms",
            "a capture",
        ),
        (
            "view --filter adaptive --process-noise 1,1 --count 1",
            "--process-noise",
            "--filter kalman",
        ),
    ] {
        usage_error(command, &[flag, needs]);
    }
    // Each setting with its own filter still runs.
    let line = "1 0 0 0 1 0 0 0 1\n";
    for args in [
        &["solve", "--filter", "kalman", "--process-noise", "0.01,0.1"][..],
        &["solve", "--filter", "adaptive", "--record-period-ms", "10"][..],
    ] {
        assert_ne!(run(args, line).status.code(), Some(2), "{args:?}");
    }
}
