//! Hostile and unusual text inputs (issue 10): endless lines, byte order marks, CSV
//! headers, empty fields, empty inputs, and TOML arrays of the wrong shape.

use std::path::PathBuf;
use std::process::Output;

use crate::common::run;

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn records(o: &Output) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("emtrack-inputs-test-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(name: &str, text: impl AsRef<[u8]>) -> String {
    let p = dir().join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

/// Two signal matrices from `simulate`, as text lines.
fn matrices() -> String {
    let o = run(&["simulate", "--count", "2"], b"");
    assert!(o.status.success());
    String::from_utf8(o.stdout).unwrap()
}

#[test]
fn issue10_a_line_over_1_mib_stops_solve_after_the_records_before_it() {
    let m = matrices();
    let first = m.lines().next().unwrap();
    let mut input = format!("{first}\n").into_bytes();
    input.extend(std::iter::repeat_n(b'1', 3 << 20));
    input.extend_from_slice(format!("\n{first}\n").as_bytes());
    for args in [&["solve"][..], &["solve", "--format", "csv"][..]] {
        let o = run(args, &input);
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        let err = stderr(&o);
        assert!(
            err.contains("<stdin>: line 2: line is longer than the limit of 1048576 bytes"),
            "{err}"
        );
        let out = String::from_utf8_lossy(&o.stdout);
        let rows = out.lines().count();
        assert_eq!(rows, if args.len() == 1 { 1 } else { 2 }, "{out}");
    }
    // The same from a file, named.
    let f = write("long.txt", &input);
    let o = run(&["solve", &f], b"");
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains(&format!("{f}: line 2: ")),
        "{}",
        stderr(&o)
    );
    assert_eq!(records(&o).len(), 1);
}

#[test]
fn issue10_solve_reads_a_bom_and_a_header_of_names_but_not_a_later_one() {
    let m = matrices();
    // The header `solve --format csv` writes, and a spreadsheet's.
    let csv = run(&["solve", "--format", "csv"], m.as_bytes());
    let own = String::from_utf8(csv.stdout).unwrap();
    let own_header = own.lines().next().unwrap().to_string();
    for header in [own_header.as_str(), "s00,s01,s02,s10,s11,s12,s20,s21,s22"] {
        for bom in ["", "\u{feff}"] {
            let input = format!("{bom}{header}\n{m}");
            let o = run(&["solve"], input.as_bytes());
            assert!(o.status.success(), "{header:?} {bom:?}: {}", stderr(&o));
            let recs = records(&o);
            assert_eq!(recs.len(), 2);
            assert_eq!(recs[0]["line"], 2);
        }
        let input = format!("{m}{header}\n");
        let o = run(&["solve"], input.as_bytes());
        assert_eq!(o.status.code(), Some(1));
        assert!(stderr(&o).contains("<stdin>: line 3: "), "{}", stderr(&o));
        assert_eq!(records(&o).len(), 2);
    }
    // A BOM before plain records and before JSON lines.
    let o = run(&["solve"], format!("\u{feff}{m}").as_bytes());
    assert_eq!(records(&o).len(), 2, "{}", stderr(&o));
    let json = run(&["simulate", "--count", "1", "--format", "jsonl"], b"");
    let mut input = "\u{feff}".as_bytes().to_vec();
    input.extend_from_slice(&json.stdout);
    let o = run(&["solve"], &input);
    assert_eq!(records(&o).len(), 1, "{}", stderr(&o));
}

#[test]
fn issue10_an_empty_field_is_an_error_naming_the_line_and_field() {
    let o = run(&["solve"], b"1,2,3,4,5,6,7,8,9\n1,,2,3,4,5,6,7,8,9\n");
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("<stdin>: line 2: field 2 is empty"),
        "{}",
        stderr(&o)
    );
    assert_eq!(records(&o).len(), 1);
}

#[test]
fn issue10_empty_input_succeeds_with_a_note() {
    for input in [&b""[..], b"\n\n", b"# only a comment\n", b"\xEF\xBB\xBF"] {
        let o = run(&["solve"], input);
        assert!(o.status.success(), "{input:?}: {}", stderr(&o));
        assert!(o.stdout.is_empty());
        assert!(
            stderr(&o).contains("no records in <stdin>"),
            "{}",
            stderr(&o)
        );
    }
    let f = write("empty.txt", b"");
    let o = run(&["solve", &f], b"");
    assert!(o.status.success());
    assert!(
        stderr(&o).contains(&format!("no records in {f}")),
        "{}",
        stderr(&o)
    );
    // CSV still gets its header.
    let o = run(&["solve", "--format", "csv"], b"");
    assert!(o.status.success());
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 1);
    // Records: no note.
    let o = run(&["solve"], matrices().as_bytes());
    assert!(!stderr(&o).contains("no records"), "{}", stderr(&o));
}

const GOOD_GAINS: &str =
    "[[299.76, 356.78, 400.54], [308.91, 367.66, 412.76], [316.12, 376.25, 422.40]]";

#[test]
fn issue10_over_long_toml_arrays_are_refused_naming_the_file_and_key() {
    let m = matrices();
    for (name, text, key) in [
        (
            "cols4.toml",
            "gains = [[1,2,3,4],[1,2,3,4],[1,2,3,4]]".to_string(),
            "gains[0]: expected 3 numbers, found 4 elements",
        ),
        (
            "rows4.toml",
            "gains = [[1,2,3],[1,2,3],[1,2,3],[1,2,3]]".to_string(),
            "gains: expected 3 rows of 3 numbers (a 3×3 array), found 4 rows",
        ),
        (
            "trailing.toml",
            "gains = [[1,2,3],[1,2,3,\"x\"],[1,2,3]]".to_string(),
            "gains[1]: expected 3 numbers, found 4 elements",
        ),
        (
            "offset4.toml",
            format!("gains = {GOOD_GAINS}\ntransmitter_offset_m = [0, 0, 0, 0]"),
            "transmitter_offset_m: expected 3 numbers, found 4 elements",
        ),
    ] {
        let f = write(name, text);
        for cmd in [
            vec!["solve", "--gains", &f],
            vec!["track", "--capture", "-", "--raw-f32", "--gains", &f],
        ] {
            let o = run(&cmd, m.as_bytes());
            assert_eq!(o.status.code(), Some(1), "{cmd:?}: {}", stderr(&o));
            let err = stderr(&o);
            assert!(err.contains(&f) && err.contains(key), "{cmd:?}: {err}");
            assert!(o.stdout.is_empty());
        }
    }
    // A coil axis of four numbers, through --coils.
    let six = "[[transmitter]]\n[[transmitter]]\naxis = [0, 1, 0, 0]\n[[transmitter]]\n[[receiver]]\n[[receiver]]\n[[receiver]]\n";
    let f = write("coils4.toml", format!("gain_scale = 362.36\n{six}"));
    let o = run(
        &["solve", "--model", "characterized", "--coils", &f],
        m.as_bytes(),
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains(&f) && err.contains("transmitter y: axis: expected 3 numbers, found 4"),
        "{err}"
    );
}
