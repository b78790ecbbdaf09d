//! Calibration files (docs/reference.md §4.3): TOML with `gains` (`G[r][t]`, rows receiver) and an
//! optional `transmitter_offset_m`; any further keys are kept.

use std::path::Path;

use emtrack_core::{GainError, GainMatrix};

/// A calibration file's content.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationFile {
    /// `G[r][t]`.
    pub gains: GainMatrix,
    /// Transmitter centre in the lab frame, metres.
    pub transmitter_offset_m: Option<[f64; 3]>,
    /// Every other key (method, date, residual, …), kept as read.
    pub extra: toml::Table,
}

/// Why a calibration file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// It could not be read or written.
    #[error("{path}: {error}")]
    Io {
        /// File.
        path: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// Not TOML, or not the expected shape.
    #[error("{path}: {message}")]
    Format {
        /// File.
        path: String,
        /// What is wrong, with line and column where TOML knows them.
        message: String,
    },
    /// The gains are not usable.
    #[error("{path}: {error}")]
    Gains {
        /// File.
        path: String,
        /// Which element and why.
        error: GainError,
    },
}

// The fixed-size keys are read as TOML values and their shape checked by
// `toml_shape` (serde would silently drop extra elements).
#[derive(serde::Deserialize)]
struct Raw {
    gains: toml::Value,
    transmitter_offset_m: Option<toml::Value>,
    #[serde(flatten)]
    extra: toml::Table,
}

impl CalibrationFile {
    /// Gains alone.
    pub fn new(gains: GainMatrix) -> Self {
        Self {
            gains,
            transmitter_offset_m: None,
            extra: toml::Table::new(),
        }
    }

    /// Parses the text of a calibration file; `name` appears in errors.
    pub fn from_toml_str(text: &str, name: &str) -> Result<Self, CalibrationError> {
        let raw: Raw = toml::from_str(text).map_err(|e| CalibrationError::Format {
            path: name.to_string(),
            message: e.to_string().trim_end().replace('\n', "\n    "),
        })?;
        let format = |message: String| CalibrationError::Format {
            path: name.to_string(),
            message,
        };
        let rows = crate::toml_shape::matrix3(&raw.gains, "gains").map_err(format)?;
        let gains = GainMatrix::from_rows(rows).map_err(|error| CalibrationError::Gains {
            path: name.to_string(),
            error,
        })?;
        let transmitter_offset_m = raw
            .transmitter_offset_m
            .as_ref()
            .map(|v| crate::toml_shape::numbers::<3>(v, "transmitter_offset_m"))
            .transpose()
            .map_err(format)?;
        if let Some(offset) = transmitter_offset_m
            && !offset.iter().all(|v| v.is_finite())
        {
            return Err(CalibrationError::Format {
                path: name.to_string(),
                message: "transmitter_offset_m must be three finite numbers".into(),
            });
        }
        Ok(Self {
            gains,
            transmitter_offset_m,
            extra: raw.extra,
        })
    }

    /// The phase calibration (`receiver_phase_deg = [3]`, `transmitter_phase_deg =
    /// [3]`, degrees; docs/reference.md §4.3), if the file has one: each key is optional (absent =
    /// zeros) and must hold exactly three finite numbers.
    pub fn phases_deg(&self, name: &str) -> Result<Option<[[f64; 3]; 2]>, CalibrationError> {
        let key = |k: &str| -> Result<Option<[f64; 3]>, CalibrationError> {
            self.extra
                .get(k)
                .map(|v| {
                    let a = crate::toml_shape::numbers::<3>(v, k).map_err(|message| {
                        CalibrationError::Format {
                            path: name.to_string(),
                            message,
                        }
                    })?;
                    if a.iter().all(|x| x.is_finite()) {
                        Ok(a)
                    } else {
                        Err(CalibrationError::Format {
                            path: name.to_string(),
                            message: format!("{k} must be three finite numbers"),
                        })
                    }
                })
                .transpose()
        };
        let r = key("receiver_phase_deg")?;
        let t = key("transmitter_phase_deg")?;
        Ok(match (r, t) {
            (None, None) => None,
            (r, t) => Some([r.unwrap_or([0.0; 3]), t.unwrap_or([0.0; 3])]),
        })
    }

    /// Reads a calibration file.
    pub fn load(path: &Path) -> Result<Self, CalibrationError> {
        let name = path.display().to_string();
        let text =
            crate::text_file::read_text_file(path).map_err(|error| CalibrationError::Io {
                path: name.clone(),
                error,
            })?;
        Self::from_toml_str(&text, &name)
    }

    /// The file's text: `gains`, `transmitter_offset_m` if any, then the other keys.
    pub fn to_toml_string(&self) -> String {
        let mut table = toml::Table::new();
        let rows = self.gains.rows();
        table.insert(
            "gains".into(),
            toml::Value::Array(
                rows.iter()
                    .map(|r| toml::Value::Array(r.iter().map(|&v| toml::Value::Float(v)).collect()))
                    .collect(),
            ),
        );
        if let Some(o) = self.transmitter_offset_m {
            table.insert(
                "transmitter_offset_m".into(),
                toml::Value::Array(o.iter().map(|&v| toml::Value::Float(v)).collect()),
            );
        }
        // `gains` and the offset first (toml's tables are sorted), then the other keys.
        let mut text = toml::to_string(&table).expect("a TOML table of numbers serializes");
        let mut rest = toml::Table::new();
        for (k, v) in &self.extra {
            if k != "gains" && k != "transmitter_offset_m" {
                rest.insert(k.clone(), v.clone());
            }
        }
        text.push_str(&toml::to_string(&rest).expect("a TOML table of plain values serializes"));
        text
    }

    /// Writes the file atomically: to a temporary file beside it, then renamed over the
    /// target, so a failed run never leaves half a file.
    pub fn save(&self, path: &Path) -> Result<(), CalibrationError> {
        let io = |error| CalibrationError::Io {
            path: path.display().to_string(),
            error,
        };
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tmp = path.with_file_name(format!(".{name}.tmp{}", std::process::id()));
        let result =
            std::fs::write(&tmp, self.to_toml_string()).and_then(|()| std::fs::rename(&tmp, path));
        if result.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        result.map_err(io)
    }
}

/// A time as RFC 3339 UTC, to the second (`2026-12-14T17:05:16Z`), from std alone.
pub fn rfc3339_utc(time: std::time::SystemTime) -> String {
    let secs = time
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    const REFERENCE_EXAMPLE: &str = r#"
gains = [[299.76, 356.78, 400.54], [308.91, 367.66, 412.76], [316.12, 376.25, 422.40]]
transmitter_offset_m = [0.0, 0.0, 0.0]   # optional: transmitter centre in the lab frame
method = "three-point"
"#;

    #[test]
    fn reads_the_spec_example_and_keeps_extra_keys() {
        let c = CalibrationFile::from_toml_str(REFERENCE_EXAMPLE, "cal.toml").unwrap();
        assert_eq!(c.gains, GainMatrix::paper_simulation());
        assert_eq!(c.transmitter_offset_m, Some([0.0; 3]));
        assert_eq!(c.extra["method"].as_str(), Some("three-point"));
        let again = CalibrationFile::from_toml_str(&c.to_toml_string(), "x").unwrap();
        assert_eq!(again, c);
    }

    #[test]
    fn rfc3339() {
        use std::time::{Duration, UNIX_EPOCH};
        assert_eq!(rfc3339_utc(UNIX_EPOCH), "1970-01-01T00:00:00Z");
        let t = UNIX_EPOCH + Duration::from_secs(1_797_267_916);
        assert_eq!(rfc3339_utc(t), "2026-12-14T17:05:16Z");
        let leap = UNIX_EPOCH + Duration::from_secs(951_782_400); // 2000-02-29
        assert_eq!(rfc3339_utc(leap), "2000-02-29T00:00:00Z");
    }

    #[test]
    fn save_is_atomic_and_round_trips() {
        let dir = std::env::temp_dir().join(format!("emtrack-io-cal-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("cal.toml");
        let mut c = CalibrationFile::new(GainMatrix::paper_experiment());
        c.extra
            .insert("method".into(), toml::Value::String("points".into()));
        c.save(&p).unwrap();
        assert_eq!(CalibrationFile::load(&p).unwrap(), c);
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        assert!(c.save(&dir.join("no/such/dir/cal.toml")).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn integers_are_numbers_too() {
        let c = CalibrationFile::from_toml_str(
            "gains = [[293, 299, 308], [313, 319, 329], [333, 340, 351]]",
            "t",
        )
        .unwrap();
        assert_eq!(c.gains, GainMatrix::paper_experiment());
        assert_eq!(c.transmitter_offset_m, None);
    }

    #[test]
    fn bad_files_name_the_file_and_the_reason() {
        for (text, needle) in [
            ("gains = [[1, 2], [3, 4]]", "t.toml"),
            ("nothing = 1", "gains"),
            ("gains = [[1,2,3],[4,5,6],[7,8,0]]", "G[2][2] is zero"),
            ("gains = [[1,2,3],[4,5,6],[7,8,nan]]", "not finite"),
            (
                "gains = [[1,2,3],[4,5,6],[7,8,9]]\ntransmitter_offset_m = [0, inf, 0]",
                "finite",
            ),
            ("gains = [[1,2,3],[4,5,6],[7,8,9]", "t.toml"),
            ("\u{0}\u{1}", "t.toml"),
            // issue 10: over-long and mixed arrays are refused, not cut to 3×3 / 3.
            (
                "gains = [[1,2,3,4],[4,5,6,7],[7,8,9,1]]",
                "gains[0]: expected 3 numbers, found 4 elements",
            ),
            (
                "gains = [[1,2,3],[4,5,6],[7,8,9],[1,2,3]]",
                "gains: expected 3 rows of 3 numbers (a 3×3 array), found 4 rows",
            ),
            (
                "gains = [[1,2,3],[4,5,6],[7,8,9,\"x\"]]",
                "gains[2]: expected 3 numbers, found 4 elements",
            ),
            (
                "gains = [[1,2,3],[4,5,6],[7,8,\"9\"]]",
                "gains[2][2]: expected a number, found a string \"9\"",
            ),
            (
                "gains = [[1,2,3],[4,5,6],[7,8,9]]\ntransmitter_offset_m = [0, 0, 0, 1]",
                "transmitter_offset_m: expected 3 numbers, found 4 elements",
            ),
            (
                "gains = [[1,2,3],[4,5,6],[7,8,9]]\ntransmitter_offset_m = [0, 0]",
                "transmitter_offset_m: expected 3 numbers, found 2 elements",
            ),
            ("gains = 5", "gains: expected 3 rows"),
        ] {
            let e = CalibrationFile::from_toml_str(text, "t.toml")
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("t.toml: "), "{e}");
            assert!(e.contains(needle), "{text:?}: {e}");
        }
    }
}
