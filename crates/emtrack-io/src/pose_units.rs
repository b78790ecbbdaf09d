//! Lengths of pose records in millimetres (`--units mm`): the same records as in metres
//! with every length key renamed (`r_mm`, `position_mm`, `position_std_mm`; CSV
//! `r_mm`, `position_x_mm`, …, `position_std_x_mm`, …) and its values multiplied by
//! 1000. Angles, quaternions, the residual and the distortion have no unit to change.

use crate::PoseWriter;
use crate::pose_output::CSV_HEADER;

/// The unit of lengths in pose records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LengthUnit {
    /// Metres: `r_m`, `position_m`, `position_std_m` (the default).
    #[default]
    Metres,
    /// Millimetres: `r_mm`, `position_mm`, `position_std_mm`.
    Millimetres,
}

impl LengthUnit {
    /// Metres to this unit.
    pub fn per_metre(self) -> f64 {
        match self {
            Self::Metres => 1.0,
            Self::Millimetres => 1000.0,
        }
    }

    /// The suffix of length keys: `m` or `mm`.
    pub fn suffix(self) -> &'static str {
        match self {
            Self::Metres => "m",
            Self::Millimetres => "mm",
        }
    }
}

impl<W: std::io::Write> PoseWriter<W> {
    /// The same writer with lengths in `unit` (default metres; see
    /// this module for the keys).
    pub fn with_units(mut self, unit: LengthUnit) -> Self {
        self.unit = unit;
        self
    }

    /// The same writer with the CSV columns of named sensors at the end: `sensor`,
    /// `status`, `tip_position_{x,y,z}_m`, `to_reference_position_{x,y,z}_m`,
    /// `to_reference_quat_{w,x,y,z}`, `tip_to_reference_position_{x,y,z}_m` (JSON lines
    /// carry these keys whenever a record has them).
    pub fn with_sensor_column(mut self, on: bool) -> Self {
        self.sensor_column = on;
        self
    }

    pub(crate) fn header(&self) -> Vec<String> {
        let mut h = csv_header(&CSV_HEADER, self.unit);
        if self.sensor_column {
            h.extend(crate::tool_fields::csv_header(self.unit.suffix()));
        }
        h
    }
}

/// The CSV header with lengths in `unit` (column `k` of the metre header renamed).
fn csv_header(metres: &[&'static str], unit: LengthUnit) -> Vec<String> {
    metres
        .iter()
        .map(|h| match unit {
            LengthUnit::Metres => (*h).to_string(),
            LengthUnit::Millimetres => match h.strip_suffix("_m") {
                Some(stem) if h.starts_with("r_") || h.starts_with("position") => {
                    format!("{stem}_mm")
                }
                _ => (*h).to_string(),
            },
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{OutputFormat, PoseRecord};
    use emtrack_core::{EulerAngles, Pose, SphericalPosition};

    fn record() -> PoseRecord {
        let pose = Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.3, 30.0, 45.0),
            EulerAngles::from_degrees(10.0, 30.0, 45.0),
        );
        let mut r = PoseRecord::pose(&pose, 1e-6).at_line(1);
        if let Some(p) = &mut r.pose {
            p.position_std_m = Some([1e-4, 2e-4, 3e-4]);
            p.attitude_std_rad = Some([1e-3; 3]);
        }
        r
    }

    fn written(format: OutputFormat, unit: LengthUnit) -> String {
        let mut out = Vec::new();
        let mut w = PoseWriter::new(&mut out, format).with_units(unit);
        w.write(&record()).unwrap();
        w.write(&PoseRecord::error("no field").at_line(2)).unwrap();
        w.flush().unwrap();
        drop(w);
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn millimetre_records_rename_and_scale_every_length() {
        let m: serde_json::Value = serde_json::from_str(
            written(OutputFormat::Jsonl, LengthUnit::Metres)
                .lines()
                .next()
                .unwrap(),
        )
        .unwrap();
        let mm: serde_json::Value = serde_json::from_str(
            written(OutputFormat::Jsonl, LengthUnit::Millimetres)
                .lines()
                .next()
                .unwrap(),
        )
        .unwrap();
        let (m, mm) = (m.as_object().unwrap(), mm.as_object().unwrap());
        assert_eq!(m.len(), mm.len());
        for key in ["r_m", "position_m", "position_std_m"] {
            assert!(!mm.contains_key(key), "{key}");
        }
        let close = |a: &serde_json::Value, b: &serde_json::Value, f: f64| {
            let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
            assert!((a * f - b).abs() <= 1e-9 * b.abs().max(1.0), "{a} {b}");
        };
        close(&m["r_m"], &mm["r_mm"], 1000.0);
        for i in 0..3 {
            close(&m["position_m"][i], &mm["position_mm"][i], 1000.0);
            close(&m["position_std_m"][i], &mm["position_std_mm"][i], 1000.0);
            close(&m["attitude_std_rad"][i], &mm["attitude_std_rad"][i], 1.0);
        }
        assert_eq!(m["quat_wxyz"], mm["quat_wxyz"]);
        assert_eq!(m["residual"], mm["residual"]);
        // Same keys in the same order, lengths renamed.
        let renamed: Vec<String> = m
            .keys()
            .map(|k| match k.as_str() {
                "r_m" => "r_mm".into(),
                "position_m" => "position_mm".into(),
                "position_std_m" => "position_std_mm".into(),
                k => k.to_string(),
            })
            .collect();
        assert_eq!(renamed, mm.keys().cloned().collect::<Vec<_>>());
    }

    #[test]
    fn millimetre_csv_renames_the_length_columns() {
        let text = written(OutputFormat::Csv, LengthUnit::Millimetres);
        let mut r = csv::Reader::from_reader(text.as_bytes());
        let h = r.headers().unwrap().clone();
        assert_eq!(h.len(), 29);
        assert_eq!(&h[3], "r_mm");
        assert_eq!(&h[6], "position_x_mm");
        assert_eq!(&h[18], "position_std_x_mm");
        assert_eq!(&h[21], "attitude_std_x_rad");
        let row = r.records().next().unwrap().unwrap();
        assert!((row[3].parse::<f64>().unwrap() - 300.0).abs() < 1e-9);
        assert!((row[18].parse::<f64>().unwrap() - 0.1).abs() < 1e-12);
        let metres = written(OutputFormat::Csv, LengthUnit::Metres);
        assert!(metres.starts_with("line,frame,t_s,r_m,"));
    }
}
