//! Pose records (docs/reference.md §4.2): JSON lines or CSV with a header, one record per input
//! record, an `"error"` field where a record could not be solved.

use std::io::Write;

use emtrack_core::{Pose, Solved, angle::to_deg};
use serde::Serialize;

use crate::pose_units::{LengthUnit, RecordMm};
pub use crate::tool_fields::ToolFields;

/// Output format of pose records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum OutputFormat {
    /// One JSON object per line.
    #[default]
    Jsonl,
    /// Comma-separated values with a header line.
    Csv,
}

/// One output record: where it came from, then the pose or the error.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseRecord {
    /// 1-based input line of a matrix file.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub line: Option<u64>,
    /// Frame number of a capture.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame: Option<u64>,
    /// Start of the frame, seconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub t_s: Option<f64>,
    /// The sensor's name, when the tracker names its sensors.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sensor: Option<String>,
    /// The sensor's status (`OK`, `MISSING`, `OUT_OF_VOLUME`, `DISTORTED`), when the
    /// tracker classifies its sensors (a tracker configuration).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub status: Option<&'static str>,
    /// The pose fields, absent for an error record.
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub pose: Option<PoseFields>,
    /// A tool's tip and the pose relative to the reference sensor, where they apply.
    #[serde(flatten, skip_serializing_if = "ToolFields::is_empty")]
    pub tool: ToolFields,
    /// Why the record has no pose.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Saturated receiver samples in the frame of a capture (absent when none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub clipped: Option<u32>,
    /// Frame lock of `track --sync auto`: `"searching"`, `"locked"` or `"lost"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lock: Option<&'static str>,
    /// Quadrature left after the phase correction, relative: `‖S_q‖/‖S‖` (eddy
    /// currents, an uncalibrated phase).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub quadrature: Option<f64>,
}

/// The pose fields of docs/reference.md §4.2, angles in degrees, lengths in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseFields {
    /// `R`.
    pub r_m: f64,
    /// `α`.
    pub alpha_deg: f64,
    /// `β`.
    pub beta_deg: f64,
    /// `p = R·u` in the transmitter frame.
    pub position_m: [f64; 3],
    /// `ψ`.
    pub psi_deg: f64,
    /// `θ`.
    pub theta_deg: f64,
    /// `φ`.
    pub phi_deg: f64,
    /// Attitude `Pᵀ` as `[w, x, y, z]`, `w ≥ 0`.
    pub quat_wxyz: [f64; 4],
    /// `‖S − Ŝ‖/‖S‖`.
    pub residual: f64,
    /// One-sigma position uncertainty along x, y, z (refined method).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position_std_m: Option<[f64; 3]>,
    /// One-sigma attitude uncertainty about the transmitter x, y, z axes (refined method).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub attitude_std_rad: Option<[f64; 3]>,
    /// Distortion indicator `√(χ²/3)` after the fit (0 for a perfect fit, about 1 on
    /// clean data with the assumed noise).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distortion: Option<f64>,
    /// Whether `distortion` exceeds the threshold (the field is not what the model says).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub distorted: Option<bool>,
}

impl PoseFields {
    /// The fields of a pose and its residual.
    pub fn new(pose: &Pose, residual: f64) -> Self {
        let sph = pose.spherical();
        let e = pose.euler();
        let p = pose.position_m;
        Self {
            r_m: sph.distance_m,
            alpha_deg: to_deg(sph.azimuth_rad),
            beta_deg: to_deg(sph.elevation_rad),
            position_m: [p.x, p.y, p.z],
            psi_deg: to_deg(e.yaw_rad),
            theta_deg: to_deg(e.pitch_rad),
            phi_deg: to_deg(e.roll_rad),
            quat_wxyz: pose.quat_wxyz(),
            residual,
            position_std_m: None,
            attitude_std_rad: None,
            distortion: None,
            distorted: None,
        }
    }
}

impl PoseRecord {
    fn with_fields(pose: Option<PoseFields>, error: Option<String>) -> Self {
        Self {
            line: None,
            frame: None,
            t_s: None,
            sensor: None,
            status: None,
            pose,
            tool: ToolFields::default(),
            error,
            clipped: None,
            lock: None,
            quadrature: None,
        }
    }

    /// A record with a pose.
    pub fn pose(pose: &Pose, residual: f64) -> Self {
        Self::with_fields(Some(PoseFields::new(pose, residual)), None)
    }

    /// A record of a solved matrix: pose, residual and, if known, uncertainty.
    pub fn solved(solved: &Solved) -> Self {
        let mut fields = PoseFields::new(&solved.pose, solved.residual);
        if let Some(u) = solved.uncertainty {
            fields.position_std_m = Some(u.position_std_m);
            fields.attitude_std_rad = Some(u.attitude_std_rad);
        }
        if let Some(d) = solved.distortion {
            fields.distortion = Some(d);
            fields.distorted = Some(solved.distorted);
        }
        Self::with_fields(Some(fields), None)
    }

    /// A record with an error.
    pub fn error(message: impl Into<String>) -> Self {
        Self::with_fields(None, Some(message.into()))
    }

    /// The same record tagged with a sensor name (`None`: the unnamed sensor, no key).
    pub fn for_sensor(mut self, sensor: Option<&str>) -> Self {
        self.sensor = sensor.map(str::to_string);
        self
    }

    /// The same record tagged with an input line.
    pub fn at_line(mut self, line: u64) -> Self {
        self.line = Some(line);
        self
    }

    /// The same record flagged with `n` clipped samples (no flag for 0).
    pub fn with_clipped(mut self, n: u32) -> Self {
        self.clipped = (n > 0).then_some(n);
        self
    }

    /// The same record tagged with a capture frame and its start time.
    pub fn at_frame(mut self, frame: u64, t_s: f64) -> Self {
        self.frame = Some(frame);
        self.t_s = Some(t_s);
        self
    }
}

/// CSV columns; new columns are appended at the end so existing ones keep their index.
pub(crate) const CSV_HEADER: [&str; 29] = [
    "line",
    "frame",
    "t_s",
    "r_m",
    "alpha_deg",
    "beta_deg",
    "position_x_m",
    "position_y_m",
    "position_z_m",
    "psi_deg",
    "theta_deg",
    "phi_deg",
    "quat_w",
    "quat_x",
    "quat_y",
    "quat_z",
    "residual",
    "error",
    "position_std_x_m",
    "position_std_y_m",
    "position_std_z_m",
    "attitude_std_x_rad",
    "attitude_std_y_rad",
    "attitude_std_z_rad",
    "clipped",
    "distortion",
    "distorted",
    "lock",
    "quadrature",
];

/// Writes pose records in one format.
pub struct PoseWriter<W: Write> {
    format: OutputFormat,
    jsonl: Option<W>,
    csv: Option<csv::Writer<W>>,
    header_done: bool,
    pub(crate) unit: LengthUnit,
    pub(crate) sensor_column: bool,
}

impl<W: Write> PoseWriter<W> {
    /// A writer of `format` onto `out`.
    pub fn new(out: W, format: OutputFormat) -> Self {
        match format {
            OutputFormat::Jsonl => Self {
                format,
                jsonl: Some(out),
                csv: None,
                header_done: true,
                unit: LengthUnit::Metres,
                sensor_column: false,
            },
            OutputFormat::Csv => Self {
                format,
                jsonl: None,
                csv: Some(csv::WriterBuilder::new().flexible(false).from_writer(out)),
                header_done: false,
                unit: LengthUnit::Metres,
                sensor_column: false,
            },
        }
    }

    /// Writes one record (not flushed).
    pub fn write(&mut self, record: &PoseRecord) -> std::io::Result<()> {
        match self.format {
            OutputFormat::Jsonl => {
                let out = self.jsonl.as_mut().expect("jsonl writer");
                match self.unit {
                    LengthUnit::Metres => serde_json::to_writer(&mut *out, record)?,
                    LengthUnit::Millimetres => {
                        serde_json::to_writer(&mut *out, &RecordMm::from(record))?
                    }
                }
                out.write_all(b"\n")
            }
            OutputFormat::Csv => {
                let header = (!self.header_done).then(|| self.header());
                let per_m = self.unit.per_metre();
                let w = self.csv.as_mut().expect("csv writer");
                if let Some(h) = header {
                    w.write_record(h).map_err(csv_io)?;
                    self.header_done = true;
                }
                let opt = |v: Option<String>| v.unwrap_or_default();
                let mut row: Vec<String> = vec![
                    opt(record.line.map(|v| v.to_string())),
                    opt(record.frame.map(|v| v.to_string())),
                    opt(record.t_s.map(|v| v.to_string())),
                ];
                match &record.pose {
                    Some(p) => {
                        let position = p.position_m.map(|x| x * per_m);
                        for v in [p.r_m * per_m, p.alpha_deg, p.beta_deg]
                            .iter()
                            .chain(&position)
                            .chain(&[p.psi_deg, p.theta_deg, p.phi_deg])
                            .chain(&p.quat_wxyz)
                            .chain(&[p.residual])
                        {
                            row.push(v.to_string());
                        }
                    }
                    None => row.extend(std::iter::repeat_n(String::new(), 14)),
                }
                row.push(record.error.clone().unwrap_or_default());
                let stds = record
                    .pose
                    .as_ref()
                    .and_then(|p| Some((p.position_std_m?, p.attitude_std_rad?)));
                match stds {
                    Some((p, a)) => {
                        row.extend(p.map(|x| x * per_m).iter().chain(&a).map(|v| v.to_string()))
                    }
                    None => row.extend(std::iter::repeat_n(String::new(), 6)),
                }
                row.push(opt(record.clipped.map(|v| v.to_string())));
                let p = record.pose.as_ref();
                row.push(opt(p.and_then(|p| p.distortion).map(|v| v.to_string())));
                row.push(opt(p.and_then(|p| p.distorted).map(|v| v.to_string())));
                row.push(record.lock.unwrap_or_default().to_string());
                row.push(opt(record.quadrature.map(|v| v.to_string())));
                if self.sensor_column {
                    row.extend(crate::tool_fields::csv_cells(record, per_m));
                }
                w.write_record(&row).map_err(csv_io)
            }
        }
    }

    /// Flushes the underlying writer (a CSV output gets its header even with no record).
    pub fn flush(&mut self) -> std::io::Result<()> {
        if self.csv.is_some() && !self.header_done {
            let h = self.header();
            if let Some(w) = &mut self.csv {
                w.write_record(h).map_err(csv_io)?;
            }
            self.header_done = true;
        }
        match (&mut self.jsonl, &mut self.csv) {
            (Some(w), _) => w.flush(),
            (_, Some(w)) => w.flush(),
            _ => Ok(()),
        }
    }
}

fn csv_io(e: csv::Error) -> std::io::Error {
    match e.into_kind() {
        csv::ErrorKind::Io(e) => e,
        other => std::io::Error::other(format!("{other:?}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use emtrack_core::{EulerAngles, SphericalPosition};

    fn station1() -> Pose {
        Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.3, 30.0, 45.0),
            EulerAngles::from_degrees(10.0, 30.0, 45.0),
        )
    }

    #[test]
    fn jsonl_has_the_spec_keys() {
        let mut out = Vec::new();
        let mut w = PoseWriter::new(&mut out, OutputFormat::Jsonl);
        w.write(&PoseRecord::pose(&station1(), 1e-16).at_line(3))
            .unwrap();
        w.write(&PoseRecord::error("signal matrix is all zeros").at_line(4))
            .unwrap();
        w.flush().unwrap();
        drop(w);
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        for key in [
            "r_m",
            "alpha_deg",
            "beta_deg",
            "position_m",
            "psi_deg",
            "theta_deg",
            "phi_deg",
            "quat_wxyz",
            "residual",
            "line",
        ] {
            assert!(lines[0].get(key).is_some(), "{key}");
        }
        assert!((lines[0]["alpha_deg"].as_f64().unwrap() - 30.0).abs() < 1e-9);
        assert!(lines[0].get("error").is_none());
        assert_eq!(lines[1]["error"], "signal matrix is all zeros");
        assert!(lines[1].get("r_m").is_none());
    }

    #[test]
    fn csv_has_a_header_and_fixed_columns() {
        let mut out = Vec::new();
        let mut w = PoseWriter::new(&mut out, OutputFormat::Csv);
        w.write(&PoseRecord::pose(&station1(), 0.0).at_line(1))
            .unwrap();
        w.write(&PoseRecord::error("bad, with a comma").at_line(2))
            .unwrap();
        w.flush().unwrap();
        drop(w);
        let text = String::from_utf8(out).unwrap();
        let mut r = csv::Reader::from_reader(text.as_bytes());
        assert_eq!(r.headers().unwrap().len(), 29);
        assert_eq!(&r.headers().unwrap()[24], "clipped");
        assert_eq!(&r.headers().unwrap()[26], "distorted");
        assert_eq!(&r.headers().unwrap()[27], "lock");
        assert_eq!(&r.headers().unwrap()[28], "quadrature");
        let rows: Vec<csv::StringRecord> = r.records().map(|r| r.unwrap()).collect();
        assert_eq!(rows.len(), 2);
        assert!((rows[0][4].parse::<f64>().unwrap() - 30.0).abs() < 1e-9);
        assert_eq!(&rows[1][17], "bad, with a comma");
    }
}
