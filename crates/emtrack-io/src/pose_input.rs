//! Pose records read back (docs/reference.md §4.2 and §4.12): the JSON lines that `solve`
//! and `track` write, `{"position_m": [x, y, z], "quat_wxyz": [w, x, y, z], …}`, with an
//! optional `"sensor"` name and `"error"` instead of the pose where a record was not
//! solved; and point lists (`calibrate register`): per line three numbers `x y z` (commas
//! and/or blanks), a JSON array `[x, y, z]`, or a pose record (its `position_m`).
//! Blank lines and `#` comments are skipped, a leading byte order mark is dropped,
//! further keys are ignored. Metres; `quat_wxyz` is the attitude (`tracker_from_sensor`).

use std::io::BufRead;

use emtrack_core::Pose;
use emtrack_core::nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::InputError;
use crate::lines::BoundedLines;
use crate::matrix_input::LineError;

/// The most records a pose or point input may hold (they are kept in memory).
pub const MAX_POSE_RECORDS: usize = 100_000;

/// One pose record.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseLine {
    /// 1-based input line.
    pub line: u64,
    /// The record's `"sensor"`, if any.
    pub sensor: Option<String>,
    /// The pose, or the record's `"error"`.
    pub pose: Result<Pose, String>,
}

fn vector<const N: usize>(
    obj: &serde_json::Map<String, serde_json::Value>,
    key: &str,
) -> Result<[f64; N], String> {
    let v = obj.get(key).ok_or_else(|| format!("no {key:?} key"))?;
    let items = v
        .as_array()
        .filter(|a| a.len() == N)
        .ok_or_else(|| format!("{key}: expected an array of {N} numbers, found {v}"))?;
    let mut out = [0.0; N];
    for (i, (o, item)) in out.iter_mut().zip(items).enumerate() {
        *o = item
            .as_f64()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("{key}[{i}]: expected a finite number, found {item}"))?;
    }
    Ok(out)
}

/// The pose of a record's `position_m` and `quat_wxyz` (a unit quaternion within 1e-3).
fn pose_of(obj: &serde_json::Map<String, serde_json::Value>) -> Result<Pose, String> {
    let p = vector::<3>(obj, "position_m")?;
    let q = vector::<4>(obj, "quat_wxyz")?;
    let quat = Quaternion::new(q[0], q[1], q[2], q[3]);
    let norm = quat.norm();
    if (norm - 1.0).abs() > 1e-3 {
        return Err(format!(
            "quat_wxyz {q:?} is not a unit quaternion (norm {norm})"
        ));
    }
    let attitude = UnitQuaternion::from_quaternion(quat).to_rotation_matrix();
    Ok(Pose::new(Vector3::from(p), attitude.inverse()))
}

/// Parses one line of pose records: `Ok(None)` for blank and comment lines (the
/// record's `line` is 0: the reader sets it).
pub fn parse_pose_line(text: &str) -> Result<Option<PoseLine>, String> {
    let t = text.trim();
    if t.is_empty() || t.starts_with('#') {
        return Ok(None);
    }
    let value: serde_json::Value = serde_json::from_str(t).map_err(|e| {
        format!("expected a pose record {{\"position_m\": [x,y,z], \"quat_wxyz\": [w,x,y,z]}}: {e}")
    })?;
    let obj = value.as_object().ok_or_else(|| {
        "expected a pose record {\"position_m\": [x,y,z], \"quat_wxyz\": [w,x,y,z]}".to_string()
    })?;
    let sensor = match obj.get("sensor") {
        None => None,
        Some(serde_json::Value::String(s)) => Some(s.clone()),
        Some(other) => return Err(format!("sensor: expected a name, found {other}")),
    };
    if let Some(e) = obj.get("error") {
        let message = e.as_str().map_or_else(|| e.to_string(), str::to_string);
        return Ok(Some(PoseLine {
            line: 0,
            sensor,
            pose: Err(message),
        }));
    }
    Ok(Some(PoseLine {
        line: 0,
        sensor,
        pose: Ok(pose_of(obj)?),
    }))
}

/// Every record of `read` through `parse`, bounded in size and count; stops at the first
/// malformed line with the input name and line.
fn read_lines<R: BufRead, T>(
    reader: R,
    source_name: &str,
    mut parse: impl FnMut(&str) -> Result<Option<T>, String>,
) -> Result<Vec<(u64, T)>, InputError> {
    let mut out = Vec::new();
    let mut lines = BoundedLines::new(reader);
    let malformed = |line, error| InputError::Malformed {
        source_name: source_name.to_string(),
        line,
        error,
    };
    while let Some(item) = lines.next_line() {
        let (line_no, line) = match item {
            Ok(l) => l,
            Err(e) => {
                let line = lines.line_no();
                return Err(InputError::from_line_read(source_name, line, e));
            }
        };
        match parse(line) {
            Ok(Some(_)) if out.len() == MAX_POSE_RECORDS => {
                return Err(malformed(
                    line_no,
                    LineError::TooManyRecords {
                        max: MAX_POSE_RECORDS,
                    },
                ));
            }
            Ok(Some(r)) => out.push((line_no, r)),
            Ok(None) => {}
            Err(message) => return Err(malformed(line_no, LineError::Record(message))),
        }
    }
    Ok(out)
}

/// Reads every pose record (at most [`MAX_POSE_RECORDS`]).
pub fn read_pose_records<R: BufRead>(
    reader: R,
    source_name: &str,
) -> Result<Vec<PoseLine>, InputError> {
    Ok(read_lines(reader, source_name, parse_pose_line)?
        .into_iter()
        .map(|(line, record)| PoseLine { line, ..record })
        .collect())
}

/// Parses one line of a point list: `Ok(None)` for blank and comment lines.
pub fn parse_point_list_line(text: &str) -> Result<Option<Vector3<f64>>, String> {
    let t = text.trim();
    if t.is_empty() || t.starts_with('#') {
        return Ok(None);
    }
    let xyz: [f64; 3] = if t.starts_with('{') {
        match parse_pose_line(t)?.map(|r| r.pose) {
            Some(Ok(pose)) => return Ok(Some(pose.position_m)),
            Some(Err(e)) => return Err(format!("the pose record has an error: {e}")),
            None => unreachable!("a line starting with '{{' has content"),
        }
    } else if t.starts_with('[') {
        serde_json::from_str::<[f64; 3]>(t)
            .map_err(|e| format!("expected a JSON array [x, y, z] (metres): {e}"))?
    } else {
        let fields: Vec<&str> = t
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|f| !f.is_empty())
            .collect();
        if fields.len() != 3 {
            return Err(format!(
                "expected three numbers x y z (metres), found {} field(s)",
                fields.len()
            ));
        }
        let mut out = [0.0; 3];
        for (o, f) in out.iter_mut().zip(&fields) {
            *o = f
                .parse()
                .map_err(|_| format!("{f:?} is not a number (expected x y z in metres)"))?;
        }
        out
    };
    if !xyz.iter().all(|v| v.is_finite()) {
        return Err(format!("{xyz:?}: every coordinate must be finite"));
    }
    Ok(Some(Vector3::from(xyz)))
}

/// Reads a point list (at most [`MAX_POSE_RECORDS`] points), with the line of each.
pub fn read_point_list<R: BufRead>(
    reader: R,
    source_name: &str,
) -> Result<Vec<(u64, Vector3<f64>)>, InputError> {
    read_lines(reader, source_name, parse_point_list_line)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_records_as_solve_writes_them() {
        let text = "\u{feff}# poses\n\
            {\"line\": 1, \"position_m\": [0.3, 0.0, 0.1], \"quat_wxyz\": [1, 0, 0, 0], \"residual\": 0}\n\
            \n\
            {\"line\": 2, \"error\": \"degenerate matrix\", \"sensor\": \"stylus\"}\n\
            {\"position_m\": [0.3, 0.0, 0.1], \"quat_wxyz\": [0.7071067811865476, 0, 0, 0.7071067811865476], \"sensor\": \"stylus\"}\n";
        let recs = read_pose_records(std::io::Cursor::new(text), "p.jsonl").unwrap();
        assert_eq!(recs.len(), 3);
        assert_eq!(recs[0].line, 2);
        assert_eq!(recs[0].sensor, None);
        assert_eq!(recs[1].pose, Err("degenerate matrix".into()));
        assert_eq!(recs[1].sensor.as_deref(), Some("stylus"));
        let p = recs[2].pose.as_ref().unwrap();
        // The attitude (90° about z) maps the sensor's x onto the tracker's y.
        let x = p.transmitter_from_sensor() * Vector3::x();
        assert!((x - Vector3::y()).norm() < 1e-12);
    }

    #[test]
    fn malformed_pose_records_name_the_line_and_key() {
        let cases = [
            (
                "{\"position_m\": [0, 0]}",
                "position_m: expected an array of 3 numbers",
            ),
            ("{\"position_m\": [0, 0, 1]}", "no \"quat_wxyz\" key"),
            (
                "{\"position_m\": [0, 0, 1], \"quat_wxyz\": [2, 0, 0, 0]}",
                "not a unit quaternion",
            ),
            ("[1, 2, 3]", "expected a pose record"),
            ("{bad", "expected a pose record"),
        ];
        for (line, expected) in cases {
            let text = format!("# c\n{line}\n");
            let e = read_pose_records(std::io::Cursor::new(text), "p.jsonl").unwrap_err();
            let e = e.to_string();
            assert!(e.starts_with("p.jsonl: line 2: "), "{e}");
            assert!(e.contains(expected), "{line}: {e}");
        }
    }

    #[test]
    fn point_lists_take_numbers_arrays_and_pose_records() {
        let text = "0.1 0.2 0.3\n0.1,0.2,0.3\n[0.1, 0.2, 0.3]\n{\"position_m\": [0.1, 0.2, 0.3], \"quat_wxyz\": [1, 0, 0, 0]}\n";
        let pts = read_point_list(std::io::Cursor::new(text), "pts").unwrap();
        assert_eq!(pts.len(), 4);
        for (_, p) in &pts {
            assert_eq!(*p, Vector3::new(0.1, 0.2, 0.3));
        }
        for (line, expected) in [
            ("0.1 0.2", "three numbers"),
            ("0.1 0.2 zz", "\"zz\" is not a number"),
            ("[0.1, 0.2]", "JSON array"),
            ("{\"error\": \"x\"}", "has an error: x"),
            ("0.1 0.2 inf", "finite"),
        ] {
            let e = read_point_list(std::io::Cursor::new(format!("1 2 3\n{line}\n")), "pts")
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("pts: line 2: "), "{e}");
            assert!(e.contains(expected), "{line}: {e}");
        }
    }
}
