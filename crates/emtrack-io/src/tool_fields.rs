//! The keys a tracker configuration adds to a sensor's pose record (docs/reference.md
//! §4.2): its status, a tool's tip, and the pose relative to the reference sensor.

use serde::Serialize;

use crate::pose_output::PoseRecord;

/// What a tracker configuration adds to a sensor's record (docs/reference.md §4.2):
/// each present only where it applies and is known.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ToolFields {
    /// A tool's tip in the tracker frame, `p + R·tip_from_sensor_m` (`<Name>TipToTracker`'s
    /// translation), metres.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tip_position_m: Option<[f64; 3]>,
    /// `<Name>ToReference`'s translation: the sensor's position in the reference
    /// sensor's frame, metres.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub to_reference_position_m: Option<[f64; 3]>,
    /// `<Name>ToReference`'s rotation, `[w, x, y, z]`, `w ≥ 0`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub to_reference_quat_wxyz: Option<[f64; 4]>,
    /// `<Name>TipToReference`'s translation: the tip in the reference frame, metres.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tip_to_reference_position_m: Option<[f64; 3]>,
}

impl ToolFields {
    /// Whether no field is set.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }
}

/// The CSV cells of the named-sensor columns (see
/// [`crate::PoseWriter::with_sensor_column`]), lengths times `per_m`.
pub(crate) fn csv_cells(record: &PoseRecord, per_m: f64) -> Vec<String> {
    let cells = |v: Option<&[f64]>, n: usize, scale: f64| -> Vec<String> {
        match v {
            Some(v) => v.iter().map(|x| (x * scale).to_string()).collect(),
            None => vec![String::new(); n],
        }
    };
    let t = &record.tool;
    let mut row = vec![
        record.sensor.clone().unwrap_or_default(),
        record.status.unwrap_or_default().to_string(),
    ];
    row.extend(cells(t.tip_position_m.as_ref().map(|v| &v[..]), 3, per_m));
    row.extend(cells(
        t.to_reference_position_m.as_ref().map(|v| &v[..]),
        3,
        per_m,
    ));
    row.extend(cells(
        t.to_reference_quat_wxyz.as_ref().map(|v| &v[..]),
        4,
        1.0,
    ));
    row.extend(cells(
        t.tip_to_reference_position_m.as_ref().map(|v| &v[..]),
        3,
        per_m,
    ));
    row
}

/// The header of those columns, lengths in `unit` (`m` or `mm`).
pub(crate) fn csv_header(unit: &str) -> Vec<String> {
    let mut h = vec!["sensor".to_string(), "status".to_string()];
    for stem in ["tip_position", "to_reference_position"] {
        h.extend(["x", "y", "z"].map(|a| format!("{stem}_{a}_{unit}")));
    }
    h.extend(["w", "x", "y", "z"].map(|a| format!("to_reference_quat_{a}")));
    h.extend(["x", "y", "z"].map(|a| format!("tip_to_reference_position_{a}_{unit}")));
    h
}
