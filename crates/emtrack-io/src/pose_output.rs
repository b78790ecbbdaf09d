//! Pose records (docs/reference.md §4.2): JSON lines or CSV with a header, one record per input
//! record, an `"error"` field where a record could not be solved.

use std::io::Write;

use emtrack_core::{Pose, Solved, angle::to_deg};
use serde::Serialize;

use crate::pose_units::LengthUnit;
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

/// Whether the record's `status` and `lock` (public `&'static str` fields: the
/// library's names as a rule, but any text a caller puts there) are short enough for
/// the bound of [`crate::pose_encode::FIXED_LINE`]; a longer one takes the `Vec`.
#[inline(always)]
fn names_fit_fixed_line(record: &PoseRecord) -> bool {
    /// Far above every name the library writes (`frame_lock` and status names are
    /// single words), and with CSV quoting (each byte at most doubled) well inside
    /// the fixed line's slack.
    const MAX_NAME: usize = 256;
    record.status.map_or(0, str::len) <= MAX_NAME && record.lock.map_or(0, str::len) <= MAX_NAME
}

/// Writes pose records in one format, each encoded byte by byte into one reused
/// buffer (`pose_encode`) and handed to the writer whole: a fixed array for a record
/// without free text (`error`, `sensor`: the usual record, of bounded length), a `Vec`
/// for the others.
pub struct PoseWriter<W: Write> {
    format: OutputFormat,
    out: W,
    line: Vec<u8>,
    fixed: Box<[u8; crate::pose_encode::FIXED_LINE]>,
    header_done: bool,
    pub(crate) unit: LengthUnit,
    pub(crate) sensor_column: bool,
}

impl<W: Write> PoseWriter<W> {
    /// A writer of `format` onto `out`.
    pub fn new(out: W, format: OutputFormat) -> Self {
        Self {
            format,
            out,
            line: Vec::with_capacity(512),
            fixed: Box::new([0; crate::pose_encode::FIXED_LINE]),
            header_done: format == OutputFormat::Jsonl,
            unit: LengthUnit::Metres,
            sensor_column: false,
        }
    }

    fn write_header(&mut self) -> std::io::Result<()> {
        self.header_done = true;
        self.out.write_all(self.header().join(",").as_bytes())?;
        self.out.write_all(b"\n")
    }

    /// Writes one record (not flushed).
    pub fn write(&mut self, record: &PoseRecord) -> std::io::Result<()> {
        if !self.header_done {
            self.write_header()?;
        }
        if record.error.is_none() && record.sensor.is_none() && names_fit_fixed_line(record) {
            let mut line = crate::pose_encode::FixedLine::new(&mut self.fixed);
            match self.format {
                OutputFormat::Jsonl => crate::pose_encode::jsonl(record, self.unit, &mut line),
                OutputFormat::Csv => {
                    crate::pose_encode::csv_row(record, self.unit, self.sensor_column, &mut line)
                }
            }
            if !line.overflowed() {
                return self.out.write_all(line.bytes());
            }
        }
        self.line.clear();
        match self.format {
            OutputFormat::Jsonl => crate::pose_encode::jsonl(record, self.unit, &mut self.line),
            OutputFormat::Csv => {
                crate::pose_encode::csv_row(record, self.unit, self.sensor_column, &mut self.line)
            }
        }
        self.out.write_all(&self.line)
    }

    /// Writes the record of a solved matrix tagged with `line`: the bytes of
    /// [`PoseRecord::solved`] `.line = line`, the record built in place here (not
    /// built by the caller and moved in).
    #[inline]
    pub fn write_solved(&mut self, line: Option<u64>, solved: &Solved) -> std::io::Result<()> {
        let mut record = PoseRecord::solved(solved);
        record.line = line;
        self.write(&record)
    }

    /// Flushes the underlying writer (a CSV output gets its header even with no record).
    pub fn flush(&mut self) -> std::io::Result<()> {
        if !self.header_done {
            self.write_header()?;
        }
        self.out.flush()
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

    /// Regression (review2): a `status` or `lock` longer than the fixed line's room
    /// (they are public `&'static str` fields) made `PoseWriter::write` panic (index
    /// out of the fixed array); it takes the `Vec` line and writes serde_json's bytes.
    #[test]
    fn long_status_or_lock_does_not_overflow_the_fixed_line() {
        let long: &'static str = Box::leak("st\"at,us".repeat(2000).into_boxed_str());
        for (status, lock) in [
            (Some(long), None),
            (None, Some(long)),
            (Some(long), Some(long)),
        ] {
            let mut record = PoseRecord::pose(&station1(), 1e-16).at_line(3);
            record.status = status;
            record.lock = lock;
            let mut out = Vec::new();
            let mut w = PoseWriter::new(&mut out, OutputFormat::Jsonl);
            w.write(&record).unwrap();
            drop(w);
            assert_eq!(
                String::from_utf8(out).unwrap(),
                serde_json::to_string(&record).unwrap() + "\n"
            );
            let mut out = Vec::new();
            let mut w = PoseWriter::new(&mut out, OutputFormat::Csv);
            w.write(&record).unwrap();
            drop(w);
            let mut reference = Vec::new();
            crate::pose_encode::csv_row(&record, LengthUnit::Metres, false, &mut reference);
            assert!(out.ends_with(&reference));
        }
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

    /// The CSV row as the `csv` crate wrote it from one `String` per field (the
    /// encoding before the byte-level one): the reference the new rows must equal.
    fn csv_reference(record: &PoseRecord) -> String {
        let opt = |v: Option<String>| v.unwrap_or_default();
        let mut row: Vec<String> = vec![
            opt(record.line.map(|v| v.to_string())),
            opt(record.frame.map(|v| v.to_string())),
            opt(record.t_s.map(|v| v.to_string())),
        ];
        match &record.pose {
            Some(p) => {
                for v in [p.r_m, p.alpha_deg, p.beta_deg]
                    .iter()
                    .chain(&p.position_m)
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
            Some((p, a)) => row.extend(p.iter().chain(&a).map(|v| v.to_string())),
            None => row.extend(std::iter::repeat_n(String::new(), 6)),
        }
        row.push(opt(record.clipped.map(|v| v.to_string())));
        let p = record.pose.as_ref();
        row.push(opt(p.and_then(|p| p.distortion).map(|v| v.to_string())));
        row.push(opt(p.and_then(|p| p.distorted).map(|v| v.to_string())));
        row.push(record.lock.unwrap_or_default().to_string());
        row.push(opt(record.quadrature.map(|v| v.to_string())));
        let mut w = csv::WriterBuilder::new().from_writer(Vec::new());
        w.write_record(CSV_HEADER).unwrap();
        w.write_record(&row).unwrap();
        String::from_utf8(w.into_inner().unwrap()).unwrap()
    }

    fn encoded(record: &PoseRecord, format: OutputFormat) -> String {
        let mut out = Vec::new();
        let mut w = PoseWriter::new(&mut out, format);
        w.write(record).unwrap();
        w.flush().unwrap();
        drop(w);
        String::from_utf8(out).unwrap()
    }

    proptest::proptest! {
        /// Byte for byte what serde_json and the csv crate wrote before, whatever the
        /// fields: every optional field present or absent, any f64 (NaN, infinities,
        /// subnormals), error strings with quotes, commas, line breaks and non-ASCII.
        #[test]
        fn encoding_is_byte_identical_to_serde_json_and_csv(
            bits in proptest::collection::vec(proptest::prelude::any::<u64>(), 37),
            mask in proptest::prelude::any::<u32>(),
            error in "[a-z ,\"\n\r\\\\é\t{}]{0,12}",
            line in proptest::prelude::any::<u64>(),
            clipped in proptest::prelude::any::<u32>(),
        ) {
            let f = |i: usize| f64::from_bits(bits[i]);
            let on = |k: u32| mask & (1 << k) != 0;
            let fields = PoseFields {
                r_m: f(0), alpha_deg: f(1), beta_deg: f(2),
                position_m: [f(3), f(4), f(5)],
                psi_deg: f(6), theta_deg: f(7), phi_deg: f(8),
                quat_wxyz: [f(9), f(10), f(11), f(12)],
                residual: f(13),
                position_std_m: on(0).then(|| [f(14), f(15), f(16)]),
                attitude_std_rad: on(1).then(|| [f(17), f(18), f(19)]),
                distortion: on(2).then(|| f(20)),
                distorted: on(3).then(|| on(4)),
            };
            let record = PoseRecord {
                line: on(5).then_some(line),
                frame: on(6).then_some(line / 3),
                sensor: on(14).then(|| "Stylus\"2".to_string()),
                status: on(15).then_some(if on(16) { "OK" } else { "OUT_OF_VOLUME" }),
                tool: ToolFields {
                    tip_position_m: on(17).then(|| [f(24), f(25), f(26)]),
                    to_reference_position_m: on(18).then(|| [f(27), f(28), f(29)]),
                    to_reference_quat_wxyz: on(19).then(|| [f(30), f(31), f(32), f(33)]),
                    tip_to_reference_position_m: on(20).then(|| [f(34), f(35), f(36)]),
                },
                t_s: on(7).then(|| f(21)),
                pose: on(8).then_some(fields),
                error: on(9).then(|| error.clone()),
                clipped: on(10).then_some(clipped),
                lock: on(11).then_some(if on(12) { "locked" } else { "searching" }),
                quadrature: on(13).then(|| f(22)),
            };
            let json = serde_json::to_string(&record).unwrap() + "\n";
            proptest::prop_assert_eq!(encoded(&record, OutputFormat::Jsonl), json);
            let (csv, reference) = (encoded(&record, OutputFormat::Csv), csv_reference(&record));
            let fields = |t: &str| -> Vec<String> {
                csv::Reader::from_reader(t.as_bytes()).records().next().unwrap().unwrap()
                    .iter().map(str::to_string).collect()
            };
            proptest::prop_assert_eq!(&csv[..CSV_HEADER.join(",").len()], CSV_HEADER.join(","));
            // Field by field: the same text, or (an exact decimal tie between two
            // shortest representations, see float_text) the same length and value.
            for (a, b) in fields(&csv).iter().zip(fields(&reference)) {
                let same_value = a.len() == b.len()
                    && a.parse::<f64>().ok().map(f64::to_bits) == b.parse::<f64>().ok().map(f64::to_bits)
                    && a.parse::<f64>().is_ok();
                proptest::prop_assert!(*a == b || same_value, "{} vs {}", a, b);
            }
            proptest::prop_assert_eq!(fields(&csv).len(), 29);
        }
    }

    proptest::proptest! {
        /// Regression (issue 13): the usual records (no free text: the fixed line and
        /// the fast number writer) with numbers of the magnitudes of poses, closed form
        /// and refined, metres and millimetres, are byte for byte serde_json's line and
        /// the reference CSV row.
        #[test]
        fn issue13_usual_records_are_byte_identical(
            m in proptest::collection::vec(-1e3f64..1e3, 21),
            k in proptest::collection::vec(-9i32..9, 21),
            refined in proptest::prelude::any::<bool>(),
            distorted in proptest::prelude::any::<bool>(),
            mm in proptest::prelude::any::<bool>(),
            line in proptest::prelude::any::<u64>(),
        ) {
            let f = |i: usize| m[i] * 10f64.powi(k[i]);
            let fields = PoseFields {
                r_m: f(0).abs(), alpha_deg: f(1), beta_deg: f(2),
                position_m: [f(3), f(4), f(5)],
                psi_deg: f(6), theta_deg: f(7), phi_deg: f(8),
                quat_wxyz: [f(9).abs(), f(10), f(11), f(12)],
                residual: f(13).abs(),
                position_std_m: refined.then(|| [f(14), f(15), f(16)]),
                attitude_std_rad: refined.then(|| [f(17), f(18), f(19)]),
                distortion: refined.then(|| f(20)),
                distorted: refined.then_some(distorted),
            };
            let record = PoseRecord::with_fields(Some(fields), None).at_line(line);
            let unit = if mm { LengthUnit::Millimetres } else { LengthUnit::Metres };
            let mut out = Vec::new();
            let mut w = PoseWriter::new(&mut out, OutputFormat::Jsonl).with_units(unit);
            w.write(&record).unwrap();
            drop(w);
            let mut reference = Vec::new();
            crate::pose_encode::jsonl(&record, unit, &mut reference);
            proptest::prop_assert_eq!(&out, &reference);
            if !mm {
                let json = serde_json::to_string(&record).unwrap() + "\n";
                proptest::prop_assert_eq!(String::from_utf8(out).unwrap(), json);
            }
            let mut out = Vec::new();
            let mut w = PoseWriter::new(&mut out, OutputFormat::Csv).with_units(unit);
            w.write(&record).unwrap();
            drop(w);
            let mut reference = Vec::new();
            crate::pose_encode::csv_row(&record, unit, false, &mut reference);
            proptest::prop_assert_eq!(&out[out.len() - reference.len()..], &reference[..]);
        }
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
