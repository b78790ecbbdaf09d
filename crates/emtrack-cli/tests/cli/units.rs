//! `--units m|mm` of the pose records of `solve` and `track` (issue 14, deliverable 7).

use serde_json::Value;

use crate::common::run;

fn records(args: &[&str], stdin: &[u8]) -> Vec<Value> {
    let o = run(args, stdin);
    assert!(
        o.status.success(),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn close(a: &Value, b: &Value, factor: f64) {
    let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
    assert!(
        (a * factor - b).abs() <= 1e-9 * b.abs().max(1.0),
        "{a} · {factor} ≠ {b}"
    );
}

/// The same records in metres and millimetres: every length renamed and scaled by
/// 1000, everything else equal.
fn same_in_mm(m: &[Value], mm: &[Value]) {
    assert_eq!(m.len(), mm.len());
    for (m, mm) in m.iter().zip(mm) {
        let (mo, mmo) = (m.as_object().unwrap(), mm.as_object().unwrap());
        assert_eq!(mo.len(), mmo.len(), "{m} / {mm}");
        for (k, v) in mo {
            match k.as_str() {
                "r_m" => close(v, &mm["r_mm"], 1000.0),
                "position_m" | "position_std_m" => {
                    let key = k.replace("_m", "_mm");
                    for i in 0..3 {
                        close(&v[i], &mm[&key][i], 1000.0);
                    }
                }
                _ => assert_eq!(v, &mm[k], "{k}"),
            }
        }
    }
}

#[test]
fn issue14_solve_units_mm_renames_and_scales_every_length() {
    let sim = run(&["simulate", "--count", "5", "--noise", "0.1%"], b"");
    assert!(sim.status.success());
    let m = records(&["solve"], &sim.stdout);
    assert!(m[0].get("position_m").is_some() && m[0].get("position_std_m").is_some());
    assert_eq!(
        m,
        records(&["solve", "--units", "m"], &sim.stdout),
        "m is the default"
    );
    let mm = records(&["solve", "--units", "mm"], &sim.stdout);
    assert!(mm[0].get("position_m").is_none() && mm[0].get("r_m").is_none());
    same_in_mm(&m, &mm);
    // CSV: the length columns are renamed.
    let csv = run(&["solve", "--units", "mm", "--format", "csv"], &sim.stdout);
    let text = String::from_utf8(csv.stdout).unwrap();
    let header = text.lines().next().unwrap();
    assert!(
        header.starts_with("line,frame,t_s,r_mm,alpha_deg,beta_deg,position_x_mm,"),
        "{header}"
    );
    assert!(
        header.contains(",position_std_x_mm,") && !header.contains("_m,"),
        "{header}"
    );
    // An error record stays an error record.
    let bad = records(&["solve", "--units", "mm"], b"0 0 0 0 0 0 0 0 0\n");
    assert!(bad[0]["error"].as_str().unwrap().contains("all zeros"));
}

#[test]
fn issue14_track_units_mm_and_bad_units_are_usage_errors() {
    let sim = run(
        &["simulate", "--capture", "-", "--raw-f32", "--count", "3"],
        b"",
    );
    assert!(sim.status.success());
    let m = records(&["track", "-", "--raw-f32"], &sim.stdout);
    let mm = records(&["track", "-", "--raw-f32", "--units", "mm"], &sim.stdout);
    assert_eq!(m.len(), 3);
    same_in_mm(&m, &mm);
    let o = run(&["solve", "--units", "cm"], b"");
    assert_eq!(o.status.code(), Some(2));
}
