//! The keys a tracker configuration adds to a sensor's pose record (docs/reference.md
//! §4.2): its status, a tool's tip, and the pose relative to the reference sensor.

use serde::Serialize;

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
