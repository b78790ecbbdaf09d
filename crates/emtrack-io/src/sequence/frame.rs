//! Frames: the `Seq_Frame%04d_<Field>` lines of a header gathered per frame and read
//! into timestamps, frame numbers and transforms, and written back in the order PLUS
//! writes them.

use std::collections::BTreeMap;

use emtrack_core::Pose;
use emtrack_core::nalgebra::{Matrix3, Rotation3, Vector3};

use super::SequenceError;
use crate::float_text::push_display;

/// The prefix of every frame field.
pub(super) const FRAME_PREFIX: &str = "Seq_Frame";

/// One named transform of a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct SeqTransform {
    /// The name without the `Transform` suffix: `StylusToTracker` for the field
    /// `Seq_Frame0000_StylusToTrackerTransform`.
    pub name: String,
    /// The 4×4 matrix row-major, translation in millimetres (PLUS's form).
    pub matrix: [f64; 16],
    /// The `<Name>TransformStatus` value (`OK`, `INVALID`, PLUS's other tool states);
    /// `None` when the file has no status field for it.
    pub status: Option<String>,
}

/// Largest deviation of a matrix's 3×3 block from a rotation (`‖RᵀR − I‖` entries,
/// `|det R − 1|`) and of its last row from `0 0 0 1` accepted as a rigid transform:
/// PLUS prints 6 significant digits, and trackers' own matrices are off by up to a few
/// 1e-4 (3.3e-4 in PLUS's WaterTank recording); a scale of 0.1 % is not a rotation.
const RIGID_TOLERANCE: f64 = 1e-3;

impl SeqTransform {
    /// A transform with status `OK` (`Some(pose)`) or `INVALID` (`None`: the identity,
    /// as PLUS writes a transform it does not have).
    pub fn from_pose(name: impl Into<String>, pose: Option<&Pose>, ok: bool) -> Self {
        let mut matrix = [0.0; 16];
        matrix[0] = 1.0;
        matrix[5] = 1.0;
        matrix[10] = 1.0;
        matrix[15] = 1.0;
        if let Some(p) = pose {
            let r = p.transmitter_from_sensor();
            let t = p.position_m * 1000.0;
            for i in 0..3 {
                for j in 0..3 {
                    matrix[4 * i + j] = r[(i, j)];
                }
                matrix[4 * i + 3] = t[i];
            }
        }
        Self {
            name: name.into(),
            matrix,
            status: Some(
                if ok && pose.is_some() {
                    "OK"
                } else {
                    "INVALID"
                }
                .into(),
            ),
        }
    }

    /// Whether the status is OK (a transform without a status field counts as OK, as
    /// PLUS reads it).
    pub fn is_ok(&self) -> bool {
        self.status.as_deref().is_none_or(|s| s == "OK")
    }

    /// The transform as a pose: translation in metres, attitude the nearest rotation of
    /// the 3×3 block (`tracker_from_sensor`, emtrack's `Pᵀ`). An error when it is not a
    /// rigid transform within 1e-3 (a scaled image-to-probe matrix, a projective last
    /// row).
    pub fn pose(&self) -> Result<Pose, String> {
        let m = &self.matrix;
        let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
        let orthonormality = (r.transpose() * r - Matrix3::identity()).amax();
        let det = r.determinant();
        let last_row = [m[12], m[13], m[14], m[15] - 1.0];
        let off_row = last_row.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if orthonormality > RIGID_TOLERANCE || (det - 1.0).abs() > RIGID_TOLERANCE {
            return Err(format!(
                "{}: not a rigid transform (|RᵀR − I| = {orthonormality:.2e}, det R = {det})",
                self.name
            ));
        }
        if off_row > RIGID_TOLERANCE {
            return Err(format!(
                "{}: last row is not 0 0 0 1 ({} {} {} {})",
                self.name, m[12], m[13], m[14], m[15]
            ));
        }
        let guess = Rotation3::from_matrix_unchecked(r);
        let tracker_from_sensor = Rotation3::from_matrix_eps(&r, 1e-15, 50, guess);
        let position_m = Vector3::new(m[3], m[7], m[11]) / 1000.0;
        Ok(Pose::new(position_m, tracker_from_sensor.inverse()))
    }
}

/// One frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SeqFrame {
    /// `Seq_Frame%04d`'s number: 0, 1, 2, … in order.
    pub index: u64,
    /// `FrameNumber` (the source's own counter), if given.
    pub frame_number: Option<i64>,
    /// `Timestamp`, seconds.
    pub timestamp_s: f64,
    /// `UnfilteredTimestamp`, seconds, if given.
    pub unfiltered_timestamp_s: Option<f64>,
    /// The transforms, in the order of their fields.
    pub transforms: Vec<SeqTransform>,
    /// `ImageStatus` (NRRD: `Status`), if given.
    pub image_status: Option<String>,
    /// Every other field, in file order.
    pub fields: Vec<(String, String)>,
}

impl SeqFrame {
    /// The transform named `name` (without `Transform`), if the frame has it.
    pub fn transform(&self, name: &str) -> Option<&SeqTransform> {
        self.transforms.iter().find(|t| t.name == name)
    }

    /// The frame's header lines as frame `index` (`Seq_Frame0007_Timestamp = 0.35` …),
    /// `sep` between key
    /// and value (` = ` MetaIO, `:=` NRRD), in the order PLUS writes them: FrameNumber,
    /// Timestamp, UnfilteredTimestamp, each transform and its status, the extra fields,
    /// ImageStatus.
    pub(super) fn push_lines(
        &self,
        index: u64,
        out: &mut Vec<u8>,
        sep: &str,
        image_status_key: &str,
    ) {
        let prefix = format!("{FRAME_PREFIX}{index:04}_");
        let line = |out: &mut Vec<u8>, key: &str, value: &dyn Fn(&mut Vec<u8>)| {
            out.extend_from_slice(prefix.as_bytes());
            out.extend_from_slice(key.as_bytes());
            out.extend_from_slice(sep.as_bytes());
            value(out);
            out.push(b'\n');
        };
        if let Some(n) = self.frame_number {
            line(out, "FrameNumber", &|o| {
                o.extend_from_slice(n.to_string().as_bytes())
            });
        }
        line(out, "Timestamp", &|o| push_display(o, self.timestamp_s));
        if let Some(t) = self.unfiltered_timestamp_s {
            line(out, "UnfilteredTimestamp", &|o| push_display(o, t));
        }
        for t in &self.transforms {
            line(out, &format!("{}Transform", t.name), &|o| {
                for (k, v) in t.matrix.iter().enumerate() {
                    if k > 0 {
                        o.push(b' ');
                    }
                    push_display(o, *v);
                }
            });
            if let Some(s) = &t.status {
                line(out, &format!("{}TransformStatus", t.name), &|o| {
                    o.extend_from_slice(s.as_bytes())
                });
            }
        }
        for (k, v) in &self.fields {
            line(out, k, &|o| o.extend_from_slice(v.as_bytes()));
        }
        if let Some(s) = &self.image_status {
            line(out, image_status_key, &|o| {
                o.extend_from_slice(s.as_bytes())
            });
        }
    }
}

/// A frame's fields as read, before they are interpreted: (field, value), in order.
type RawFields = Vec<(String, String)>;

/// Frame fields gathered from the header lines, keyed by frame index (never allocated
/// by a count the file claims).
#[derive(Default)]
pub(super) struct FrameFields {
    frames: BTreeMap<u64, RawFields>,
}

/// Splits `Seq_Frame0012_Field` into (12, `Field`); `None` if it is not a frame field.
pub(super) fn split_frame_key(key: &str) -> Option<Result<(u64, &str), String>> {
    let rest = key.strip_prefix(FRAME_PREFIX)?;
    let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
    let (number, field) = rest.split_at(digits);
    let field = field.strip_prefix('_').filter(|f| !f.is_empty());
    Some(match (number.parse::<u64>(), field) {
        (Ok(n), Some(field)) => Ok((n, field)),
        _ => Err(format!(
            "{key:?}: a frame field is {FRAME_PREFIX}<number>_<Field>"
        )),
    })
}

impl FrameFields {
    /// Adds a field of frame `index`; a field given twice is refused.
    pub(super) fn add(&mut self, index: u64, field: &str, value: &str) -> Result<(), String> {
        let fields = self.frames.entry(index).or_default();
        if fields.iter().any(|(f, _)| f == field) {
            return Err(format!("frame {index}: field {field} given twice"));
        }
        fields.push((field.to_string(), value.trim().to_string()));
        Ok(())
    }

    /// The frames, checked against the `count` of the header's dimensions: frames
    /// `0..count`, each with a timestamp and well-formed transforms.
    pub(super) fn finish(self, count: u64, path: &str) -> Result<Vec<SeqFrame>, SequenceError> {
        let missing = |frame: u64| SequenceError::Frame {
            path: path.to_string(),
            frame,
            field: "Timestamp".into(),
            reason: format!("frame missing (the header's dimensions say {count} frames)"),
        };
        if let Some((&last, _)) = self.frames.last_key_value()
            && last >= count
        {
            return Err(SequenceError::file(
                path,
                format!(
                    "frame {last} has fields but the header's dimensions say {count} frames \
                     (wrong DimSize/sizes?)"
                ),
            ));
        }
        let mut out = Vec::with_capacity(self.frames.len());
        let mut expected = 0u64;
        for (index, fields) in self.frames {
            if index != expected {
                return Err(missing(expected));
            }
            expected += 1;
            out.push(interpret(index, fields, path)?);
        }
        if expected < count {
            return Err(missing(expected));
        }
        Ok(out)
    }
}

fn number(value: &str) -> Result<f64, String> {
    match value.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("{value:?} is not a finite number")),
    }
}

fn interpret(index: u64, fields: RawFields, path: &str) -> Result<SeqFrame, SequenceError> {
    let error = |field: &str, reason: String| SequenceError::Frame {
        path: path.to_string(),
        frame: index,
        field: field.to_string(),
        reason,
    };
    let mut frame = SeqFrame {
        index,
        ..SeqFrame::default()
    };
    let mut timestamp = None;
    let mut statuses: Vec<(String, String)> = Vec::new();
    for (field, value) in fields {
        match field.as_str() {
            "Timestamp" => timestamp = Some(number(&value).map_err(|r| error(&field, r))?),
            "UnfilteredTimestamp" => {
                frame.unfiltered_timestamp_s = Some(number(&value).map_err(|r| error(&field, r))?)
            }
            "FrameNumber" => {
                let n = value
                    .parse::<i64>()
                    .map_err(|_| error(&field, format!("{value:?} is not an integer")))?;
                frame.frame_number = Some(n);
            }
            "ImageStatus" | "Status" => frame.image_status = Some(value),
            f if f.len() > "TransformStatus".len() && f.ends_with("TransformStatus") => {
                let name = &f[..f.len() - "TransformStatus".len()];
                if value.is_empty() || !value.bytes().all(|b| b.is_ascii_graphic()) {
                    return Err(error(f, format!("{value:?} is not a status (OK, INVALID)")));
                }
                statuses.push((name.to_string(), value));
            }
            f if f.len() > "Transform".len() && f.ends_with("Transform") => {
                let numbers: Vec<&str> = value.split_ascii_whitespace().collect();
                if numbers.len() != 16 {
                    return Err(error(
                        f,
                        format!(
                            "expected 16 numbers (4×4 row-major), found {}",
                            numbers.len()
                        ),
                    ));
                }
                let mut matrix = [0.0; 16];
                for (m, t) in matrix.iter_mut().zip(&numbers) {
                    *m = number(t).map_err(|r| error(f, r))?;
                }
                frame.transforms.push(SeqTransform {
                    name: f[..f.len() - "Transform".len()].to_string(),
                    matrix,
                    status: None,
                });
            }
            _ => frame.fields.push((field, value)),
        }
    }
    for (name, status) in statuses {
        match frame.transforms.iter_mut().find(|t| t.name == name) {
            Some(t) => t.status = Some(status),
            None => {
                return Err(error(
                    &format!("{name}TransformStatus"),
                    format!("a status without a {name}Transform field"),
                ));
            }
        }
    }
    frame.timestamp_s = timestamp.ok_or_else(|| error("Timestamp", "missing".into()))?;
    Ok(frame)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_keys() {
        assert_eq!(
            split_frame_key("Seq_Frame0012_Timestamp"),
            Some(Ok((12, "Timestamp")))
        );
        assert_eq!(
            split_frame_key("Seq_Frame123456_ToolToTrackerTransform"),
            Some(Ok((123456, "ToolToTrackerTransform")))
        );
        assert!(split_frame_key("DimSize").is_none());
        assert!(split_frame_key("Seq_Frame_Timestamp").unwrap().is_err());
        assert!(split_frame_key("Seq_Frame0001").unwrap().is_err());
        assert!(
            split_frame_key("Seq_Frame99999999999999999999999_X")
                .unwrap()
                .is_err()
        );
    }

    #[test]
    fn a_scaled_matrix_is_not_a_pose() {
        let mut t = SeqTransform::from_pose("ImageToProbe", None, true);
        assert!(t.pose().is_ok());
        t.matrix[0] = 0.2;
        assert!(t.pose().unwrap_err().contains("not a rigid transform"));
        let mut t = SeqTransform::from_pose("ImageToProbe", None, true);
        t.matrix[12] = 1.0;
        assert!(t.pose().unwrap_err().contains("last row"));
    }
}
