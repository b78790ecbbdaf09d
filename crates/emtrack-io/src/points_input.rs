//! Known-pose calibration records: JSON lines
//! `{"position_m": [x, y, z], "quat_wxyz": [w, x, y, z], "s": [[…], […], […]]}`,
//! the sensor's pose in the transmitter frame (or lab frame, when the transmitter
//! offset is fitted) and the matrix measured there. `quat_wxyz` is the attitude `Pᵀ`
//! (sensor → transmitter, docs/reference.md §1). Blank lines and `#` comments are skipped; further
//! keys are allowed.

use std::io::BufRead;

use emtrack_core::calibration::Observation;
use emtrack_core::nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use crate::InputError;
use crate::lines::BoundedLines;
use crate::matrix_input::LineError;

#[derive(serde::Deserialize)]
struct Record {
    position_m: [f64; 3],
    quat_wxyz: [f64; 4],
    s: [[f64; 3]; 3],
}

/// Parses one line: `Ok(None)` for blank and comment lines.
pub fn parse_point_line(line: &str) -> Result<Option<Observation>, String> {
    let t = line.trim();
    if t.is_empty() || t.starts_with('#') {
        return Ok(None);
    }
    let rec: Record = serde_json::from_str(t).map_err(|e| {
        format!(
            "expected {{\"position_m\": [x,y,z], \"quat_wxyz\": [w,x,y,z], \"s\": [[…],[…],[…]]}}: {e}"
        )
    })?;
    let [w, x, y, z] = rec.quat_wxyz;
    let q = Quaternion::new(w, x, y, z);
    let n = q.norm();
    if !n.is_finite() || (n - 1.0).abs() > 1e-3 {
        return Err(format!(
            "quat_wxyz {:?} is not a unit quaternion (norm {n})",
            rec.quat_wxyz
        ));
    }
    let attitude = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
    Ok(Some(Observation {
        position_m: Vector3::from(rec.position_m),
        sensor_from_transmitter: attitude.inverse(),
        s: Matrix3::from_fn(|r, t| rec.s[r][t]),
    }))
}

/// The JSON line of an observation (the inverse of [`parse_point_line`]).
pub fn point_line(obs: &Observation) -> String {
    let q = UnitQuaternion::from_rotation_matrix(&obs.sensor_from_transmitter.inverse());
    let q = if q.w < 0.0 {
        -q.into_inner()
    } else {
        q.into_inner()
    };
    let s: [[f64; 3]; 3] = std::array::from_fn(|r| std::array::from_fn(|t| obs.s[(r, t)]));
    serde_json::json!({
        "position_m": [obs.position_m.x, obs.position_m.y, obs.position_m.z],
        "quat_wxyz": [q.w, q.i, q.j, q.k],
        "s": s,
    })
    .to_string()
}

/// The most records [`read_points`] holds: the fit keeps every point (for the outlier
/// test), so an endless input must not take unbounded memory; the standard errors
/// shrink as 1/√N, and 100 000 known poses are far more than any calibration needs.
pub const MAX_POINTS: usize = 100_000;

/// Reads every record of a points file, with its 1-based line number; stops at the
/// first malformed line with the input name and line. Lines are read in bounded memory
/// (at most [`MAX_LINE_BYTES`](crate::lines::MAX_LINE_BYTES) each), and at most
/// [`MAX_POINTS`] records; a leading UTF-8 byte order mark is dropped.
pub fn read_points<R: BufRead>(
    reader: R,
    source_name: &str,
) -> Result<Vec<(u64, Observation)>, InputError> {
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
        match parse_point_line(line) {
            Ok(Some(_)) if out.len() == MAX_POINTS => {
                return Err(malformed(
                    line_no,
                    LineError::TooManyRecords { max: MAX_POINTS },
                ));
            }
            Ok(Some(o)) => out.push((line_no, o)),
            Ok(None) => {}
            Err(message) => return Err(malformed(line_no, LineError::Json(message))),
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use emtrack_core::nalgebra::Rotation3;

    #[test]
    fn round_trip_and_errors() {
        let obs = Observation {
            position_m: Vector3::new(0.1, -0.2, 0.3),
            sensor_from_transmitter: Rotation3::from_euler_angles(0.1, 0.2, -0.3),
            s: Matrix3::from_fn(|r, t| (3 * r + t) as f64),
        };
        let line = point_line(&obs);
        let back = parse_point_line(&line).unwrap().unwrap();
        assert!(
            (back.sensor_from_transmitter.matrix() - obs.sensor_from_transmitter.matrix()).norm()
                < 1e-12
        );
        assert_eq!(back.s, obs.s);
        assert_eq!(back.position_m, obs.position_m);
        assert!(parse_point_line("  # c").unwrap().is_none());
        assert!(
            parse_point_line(
                r#"{"position_m": [0,0,1], "quat_wxyz": [2,0,0,0], "s": [[1,2,3],[4,5,6],[7,8,9]]}"#
            )
            .unwrap_err()
            .contains("unit quaternion")
        );
        assert!(parse_point_line(r#"{"position_m": [0,0,1]}"#).is_err());
        let text = format!("# header\n{line}\n\n{{bad\n");
        let e = read_points(std::io::Cursor::new(text), "pts.jsonl").unwrap_err();
        assert!(e.to_string().starts_with("pts.jsonl: line 4: "), "{e}");
    }

    #[test]
    fn issue10_points_files_take_a_bom_and_refuse_endless_lines() {
        let obs = Observation {
            position_m: Vector3::new(0.1, -0.2, 0.3),
            sensor_from_transmitter: Rotation3::identity(),
            s: Matrix3::from_fn(|r, t| (3 * r + t + 1) as f64),
        };
        let text = format!("\u{feff}{}\n{}\n", point_line(&obs), point_line(&obs));
        let got = read_points(std::io::Cursor::new(text), "pts.jsonl").unwrap();
        assert_eq!(got.iter().map(|(l, _)| *l).collect::<Vec<_>>(), vec![1, 2]);
        let mut long = format!("{}\n", point_line(&obs)).into_bytes();
        long.extend(std::iter::repeat_n(b' ', crate::lines::MAX_LINE_BYTES + 10));
        let e = read_points(std::io::Cursor::new(long), "pts.jsonl").unwrap_err();
        assert_eq!(
            e.to_string(),
            "pts.jsonl: line 2: line is longer than the limit of 1048576 bytes (1 MiB)"
        );
    }

    #[test]
    fn issue10_sweep_points_input_is_bounded() {
        let obs = Observation {
            position_m: Vector3::new(0.1, -0.2, 0.3),
            sensor_from_transmitter: Rotation3::identity(),
            s: Matrix3::from_fn(|r, t| (3 * r + t + 1) as f64),
        };
        let line = format!("{}\n", point_line(&obs));
        let at_limit = read_points(std::io::Cursor::new(line.repeat(MAX_POINTS)), "p").unwrap();
        assert_eq!(at_limit.len(), MAX_POINTS);
        let e = read_points(std::io::Cursor::new(line.repeat(MAX_POINTS + 1)), "p").unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "p: line {}: more than {MAX_POINTS} records: far more than a calibration needs (thin the input)",
                MAX_POINTS + 1
            )
        );
    }
}
