//! Stage records and the stage section of a coil file.
//!
//! **Records** (JSON lines, docs/reference.md §4.11; extra keys ignored):
//! `{"stage_from_mover": {"position_m": [x,y,z], "quat_wxyz": [w,x,y,z]}, "s": [[…]×3],
//! "s_quadrature"?: [[…]×3], "s_lr"?: [[…]×3], "file"?: NAME, "line"?: N}` — the mover's
//! pose in the stage frame (`x_stage = R·x_mover + t`) and the signals measured there.
//!
//! **Coil file section** (written by `calibrate stage`, read by `solve`):
//!
//! ```toml
//! [stage.stage_from_transmitter]      # the transmitter frame in the stage frame
//! position_m = [0.0, 0.25, 0.0]
//! quat_wxyz = [0.7071, 0.0, 0.0, 0.7071]   # or: rotation_axis = [0, 0, 1], rotation_deg = 90
//! [stage.mover_from_sensor]           # the sensor frame in the mover frame
//! position_m = [0.0, 0.0, 0.0]
//! quat_wxyz = [1.0, 0.0, 0.0, 0.0]
//! [workspace]                         # the calibrated workspace, transmitter frame
//! min_m = [...]
//! max_m = [...]
//! ```

use std::io::BufRead;

use emtrack_core::calibration::{StageFrames, StageObservation};
use emtrack_core::nalgebra::{
    Isometry3, Matrix3, Quaternion, Translation3, UnitQuaternion, Vector3,
};
use emtrack_core::solver::Workspace;

use crate::InputError;
use crate::lines::BoundedLines;
use crate::matrix_input::LineError;
use crate::points_input::MAX_POINTS;

/// Which signal matrix of a record is used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SignalKey {
    /// `"s"`, the high-rate carrier.
    #[default]
    S,
    /// `"s_lr"`, the low-rate carrier.
    SLr,
}

impl SignalKey {
    /// The JSON key.
    pub fn key(&self) -> &'static str {
        match self {
            Self::S => "s",
            Self::SLr => "s_lr",
        }
    }
}

/// One stage record.
#[derive(Debug, Clone, PartialEq)]
pub struct StageRecord {
    /// 1-based line of the input.
    pub line: u64,
    /// `"file"` of the record, if any (the original file a record was converted from).
    pub file: Option<String>,
    /// The mover pose and the chosen signals.
    pub observation: StageObservation,
    /// `"s_quadrature"`, if present.
    pub s_quadrature: Option<Matrix3<f64>>,
}

fn matrix(v: &serde_json::Value, key: &str) -> Result<Matrix3<f64>, String> {
    let rows: [[f64; 3]; 3] = serde_json::from_value(v.clone())
        .map_err(|_| format!("\"{key}\" must be a 3×3 array of numbers"))?;
    Ok(Matrix3::from_fn(|r, t| rows[r][t]))
}

fn numbers<const K: usize>(v: Option<&serde_json::Value>, key: &str) -> Result<[f64; K], String> {
    let v = v.ok_or_else(|| format!("missing \"{key}\""))?;
    let err = || format!("\"{key}\" must be {K} numbers");
    let a = v.as_array().filter(|a| a.len() == K).ok_or_else(err)?;
    let mut out = [0.0; K];
    for (o, x) in out.iter_mut().zip(a) {
        *o = x.as_f64().ok_or_else(err)?;
    }
    Ok(out)
}

/// A unit quaternion from `[w, x, y, z]` (norm within 1e-3 of 1, then normalized).
pub fn unit_quaternion(q: [f64; 4], key: &str) -> Result<UnitQuaternion<f64>, String> {
    let [w, x, y, z] = q;
    let q = Quaternion::new(w, x, y, z);
    let n = q.norm();
    if !n.is_finite() || (n - 1.0).abs() > 1e-3 {
        return Err(format!("\"{key}\" is not a unit quaternion (norm {n})"));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

/// Parses one line: `Ok(None)` for blank and comment lines.
pub fn parse_stage_line(line: &str, signal: SignalKey) -> Result<Option<StageRecord>, String> {
    let t = line.trim();
    if t.is_empty() || t.starts_with('#') {
        return Ok(None);
    }
    let v: serde_json::Value = serde_json::from_str(t).map_err(|e| {
        format!(
            "expected {{\"stage_from_mover\": {{\"position_m\": [x,y,z], \"quat_wxyz\": [w,x,y,z]}}, \"s\": [[…],[…],[…]]}}: {e}"
        )
    })?;
    let pose = v
        .get("stage_from_mover")
        .ok_or_else(|| "missing \"stage_from_mover\"".to_string())?;
    let p: [f64; 3] = numbers(pose.get("position_m"), "stage_from_mover.position_m")?;
    let q = unit_quaternion(
        numbers(pose.get("quat_wxyz"), "stage_from_mover.quat_wxyz")?,
        "stage_from_mover.quat_wxyz",
    )?;
    let key = signal.key();
    let s = matrix(v.get(key).ok_or_else(|| format!("missing \"{key}\""))?, key)?;
    let s_quadrature = v
        .get("s_quadrature")
        .map(|m| matrix(m, "s_quadrature"))
        .transpose()?;
    Ok(Some(StageRecord {
        line: 0,
        file: v.get("file").and_then(|f| f.as_str()).map(str::to_string),
        observation: StageObservation {
            stage_from_mover: Isometry3::from_parts(Translation3::from(Vector3::from(p)), q),
            s,
        },
        s_quadrature,
    }))
}

/// Reads every record of a stage file (bounded lines, a leading BOM dropped, at most
/// [`MAX_POINTS`] records: bounded memory for an endless input); stops at the first
/// malformed line with the input name and line number.
pub fn read_stage_records<R: BufRead>(
    reader: R,
    source_name: &str,
    signal: SignalKey,
) -> Result<Vec<StageRecord>, InputError> {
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
        match parse_stage_line(line, signal) {
            Ok(Some(_)) if out.len() == MAX_POINTS => {
                return Err(malformed(
                    line_no,
                    LineError::TooManyRecords { max: MAX_POINTS },
                ));
            }
            Ok(Some(mut r)) => {
                r.line = line_no;
                out.push(r);
            }
            Ok(None) => {}
            Err(message) => return Err(malformed(line_no, LineError::Json(message))),
        }
    }
    Ok(out)
}

/// The stage section of a coil file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StageSection {
    /// The frames.
    pub frames: StageFrames,
    /// The calibrated workspace, if written.
    pub workspace: Option<Workspace>,
}

fn toml_numbers<const K: usize>(
    t: &toml::Table,
    key: &str,
    what: &str,
) -> Result<Option<[f64; K]>, String> {
    t.get(key)
        .map(|v| crate::toml_shape::numbers::<K>(v, &format!("{what}.{key}")))
        .transpose()
}

/// A rigid frame table: `position_m` and `quat_wxyz` (or `rotation_axis` + `rotation_deg`),
/// no other key; `what` names it in errors.
pub(crate) fn frame(t: &toml::Table, what: &str) -> Result<Isometry3<f64>, String> {
    for k in t.keys() {
        if !["position_m", "quat_wxyz", "rotation_axis", "rotation_deg"].contains(&k.as_str()) {
            return Err(format!(
                "{what}: unknown key {k:?} (position_m, quat_wxyz or rotation_axis + rotation_deg)"
            ));
        }
    }
    let p = toml_numbers::<3>(t, "position_m", what)?
        .ok_or_else(|| format!("{what}: missing position_m"))?;
    let q = toml_numbers::<4>(t, "quat_wxyz", what)?;
    let axis = toml_numbers::<3>(t, "rotation_axis", what)?;
    let deg = t.get("rotation_deg").map(|v| {
        v.as_float()
            .or_else(|| v.as_integer().map(|i| i as f64))
            .ok_or_else(|| format!("{what}.rotation_deg: expected a number"))
    });
    let rotation = match (q, axis, deg) {
        (Some(q), None, None) => unit_quaternion(q, &format!("{what}.quat_wxyz"))?,
        (None, Some(a), Some(d)) => {
            let a = Vector3::from(a);
            let d = d?;
            if !(a.norm() > 0.0 && a.norm().is_finite() && d.is_finite()) {
                return Err(format!(
                    "{what}: rotation_axis must be a finite non-zero vector and rotation_deg finite"
                ));
            }
            UnitQuaternion::from_scaled_axis(a.normalize() * d.to_radians())
        }
        (None, None, None) => UnitQuaternion::identity(),
        _ => {
            return Err(format!(
                "{what}: give either quat_wxyz or both rotation_axis and rotation_deg"
            ));
        }
    };
    if !p.iter().all(|v| v.is_finite()) {
        return Err(format!("{what}.position_m must be finite"));
    }
    Ok(Isometry3::from_parts(
        Translation3::from(Vector3::from(p)),
        rotation,
    ))
}

/// The stage section of a coil file's text, `None` if it has no `[stage]` table.
pub fn stage_from_toml_str(text: &str, name: &str) -> Result<Option<StageSection>, String> {
    let t: toml::Table = toml::from_str(text).map_err(|e| format!("{name}: {e}"))?;
    let Some(stage) = t.get("stage") else {
        return Ok(None);
    };
    let err = |m: String| format!("{name}: {m}");
    let stage = stage
        .as_table()
        .ok_or_else(|| err("[stage] must be a table".into()))?;
    let sub = |key: &str| -> Result<Isometry3<f64>, String> {
        match stage.get(key) {
            None => Err(err(format!("[stage] needs a [stage.{key}] table"))),
            Some(v) => v
                .as_table()
                .ok_or_else(|| err(format!("stage.{key} must be a table")))
                .and_then(|t| frame(t, &format!("stage.{key}")).map_err(err)),
        }
    };
    let frames = StageFrames {
        stage_from_transmitter: sub("stage_from_transmitter")?,
        mover_from_sensor: sub("mover_from_sensor")?,
    };
    let workspace = match t.get("workspace") {
        None => None,
        Some(w) => {
            let w = w
                .as_table()
                .ok_or_else(|| err("[workspace] must be a table".into()))?;
            let min = toml_numbers::<3>(w, "min_m", "workspace")
                .map_err(err)?
                .ok_or_else(|| err("workspace: missing min_m".into()))?;
            let max = toml_numbers::<3>(w, "max_m", "workspace")
                .map_err(err)?
                .ok_or_else(|| err("workspace: missing max_m".into()))?;
            Some(
                Workspace::new(Vector3::from(min), Vector3::from(max))
                    .ok_or_else(|| err("workspace: min_m must be below max_m, finite".into()))?,
            )
        }
    };
    Ok(Some(StageSection { frames, workspace }))
}

fn vec_value(v: &[f64]) -> toml::Value {
    toml::Value::Array(v.iter().map(|&x| x.into()).collect())
}

pub(crate) fn frame_table(f: &Isometry3<f64>) -> toml::Value {
    let mut t = toml::Table::new();
    t.insert(
        "position_m".into(),
        vec_value(f.translation.vector.as_slice()),
    );
    let q = f.rotation;
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    t.insert(
        "quat_wxyz".into(),
        vec_value(&[s * q.w, s * q.i, s * q.j, s * q.k]),
    );
    toml::Value::Table(t)
}

/// Adds the `[stage]` (and `[workspace]`) tables to a coil file's table.
pub fn insert_stage_section(t: &mut toml::Table, section: &StageSection) {
    let mut s = toml::Table::new();
    s.insert(
        "stage_from_transmitter".into(),
        frame_table(&section.frames.stage_from_transmitter),
    );
    s.insert(
        "mover_from_sensor".into(),
        frame_table(&section.frames.mover_from_sensor),
    );
    t.insert("stage".into(), toml::Value::Table(s));
    if let Some(w) = &section.workspace {
        let mut wt = toml::Table::new();
        wt.insert("min_m".into(), vec_value(w.min_m().as_slice()));
        wt.insert("max_m".into(), vec_value(w.max_m().as_slice()));
        t.insert("workspace".into(), toml::Value::Table(wt));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The stage reader kept every record of an endless input (the points reader was
    /// bounded, this one was not): at most `MAX_POINTS` records, then an error naming
    /// the line.
    #[test]
    fn an_endless_stage_input_is_bounded() {
        let rec = r#"{"stage_from_mover": {"position_m": [0.01, 0, 0], "quat_wxyz": [1, 0, 0, 0]}, "s": [[1,2,3],[4,5,6],[7,8,10]]}"#;
        struct Endless(&'static [u8], usize);
        impl std::io::Read for Endless {
            fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
                let n = buf.len().min(self.0.len() - self.1);
                buf[..n].copy_from_slice(&self.0[self.1..self.1 + n]);
                self.1 = (self.1 + n) % self.0.len();
                Ok(n)
            }
        }
        let line: &'static str = Box::leak(format!("{rec}\n").into_boxed_str());
        let input = std::io::BufReader::new(Endless(line.as_bytes(), 0));
        let e = read_stage_records(input, "endless", SignalKey::S).unwrap_err();
        let text = e.to_string();
        assert!(text.starts_with("endless: line 100001:"), "{text}");
    }

    #[test]
    fn records_parse_and_refuse_clearly() {
        let ok = r#"{"file": "a.dat", "line": 3, "stage_from_mover": {"position_m": [0.01, 0, 0], "quat_wxyz": [0.7071067811865476, 0, 0, 0.7071067811865476]}, "s": [[1,2,3],[4,5,6],[7,8,10]], "s_lr": [[1,0,0],[0,1,0],[0,0,1]], "extra": 1}"#;
        let r = parse_stage_line(ok, SignalKey::S).unwrap().unwrap();
        assert_eq!(r.file.as_deref(), Some("a.dat"));
        assert_eq!(r.observation.s[(2, 2)], 10.0);
        let r = parse_stage_line(ok, SignalKey::SLr).unwrap().unwrap();
        assert_eq!(r.observation.s[(2, 2)], 1.0);
        for (bad, says) in [
            (
                r#"{"s": [[1,2,3],[4,5,6],[7,8,9]]}"#,
                "missing \"stage_from_mover\"",
            ),
            (
                r#"{"stage_from_mover": {"position_m": [0,0,0], "quat_wxyz": [1,0,0,0]}}"#,
                "missing \"s\"",
            ),
            (
                r#"{"stage_from_mover": {"position_m": [0,0,0], "quat_wxyz": [2,0,0,0]}, "s": [[1,2,3],[4,5,6],[7,8,9]]}"#,
                "not a unit quaternion",
            ),
            (
                r#"{"stage_from_mover": {"position_m": [0,0,NaN], "quat_wxyz": [1,0,0,0]}, "s": [[1,2,3],[4,5,6],[7,8,9]]}"#,
                "expected",
            ),
            (
                r#"{"stage_from_mover": {"position_m": [0,0,null], "quat_wxyz": [1,0,0,0]}, "s": [[1,2,3],[4,5,6],[7,8,9]]}"#,
                "position_m\" must be 3 numbers",
            ),
        ] {
            let e = parse_stage_line(bad, SignalKey::S).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn stage_section_round_trips() {
        let text = "[stage.stage_from_transmitter]\nposition_m = [0, 0.25, 0]\nrotation_axis = [0, 0, 1]\nrotation_deg = 90\n[stage.mover_from_sensor]\nposition_m = [0, 0, 0.01]\n";
        let s = stage_from_toml_str(text, "t").unwrap().unwrap();
        let r = s.frames.stage_from_transmitter.rotation;
        assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-12);
        let mut t = toml::Table::new();
        let s = StageSection {
            workspace: Workspace::new(Vector3::repeat(-0.1), Vector3::repeat(0.2)),
            ..s
        };
        insert_stage_section(&mut t, &s);
        let back = stage_from_toml_str(&toml::to_string(&t).unwrap(), "b")
            .unwrap()
            .unwrap();
        assert!(back.frames.stage_from_transmitter.rotation.angle_to(&r) < 1e-12);
        assert_eq!(back.workspace, s.workspace);
        assert!(
            stage_from_toml_str("[stage]\n", "t")
                .unwrap_err()
                .contains("needs")
        );
        assert!(stage_from_toml_str("x = 1\n", "t").unwrap().is_none());
    }
}
