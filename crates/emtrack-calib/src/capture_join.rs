//! Known poses from a capture (`calibrate points --capture-matrices M --poses P`): the
//! signal matrices of `track --emit matrices`, joined by frame number with known poses
//! per frame range; each pose record becomes one observation, the mean of the usable
//! matrices of its frames (no error, no clipped samples, locked).

use std::collections::BTreeMap;
use std::io::BufRead;

use emtrack_core::calibration::Observation;
use emtrack_core::nalgebra::Matrix3;
use emtrack_io::lines::BoundedLines;

/// Why a capture and its poses cannot be joined. `name` is the file's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum JoinError {
    /// The file could not be read.
    #[error("{name}: {error}")]
    Read {
        /// The file.
        name: String,
        /// Why.
        error: String,
    },
    /// A record is not what it should be.
    #[error("{name}: line {line}: expected {expected}: {error}")]
    Record {
        /// The file.
        name: String,
        /// The line.
        line: u64,
        /// The record expected.
        expected: &'static str,
        /// Why.
        error: String,
    },
    /// A pose record gives neither or both of `frames` and `frame`.
    #[error("{name}: line {line}: give either \"frames\": [FIRST, LAST] or \"frame\": K")]
    FrameRange {
        /// The file.
        name: String,
        /// The line.
        line: u64,
    },
    /// `frames` with FIRST after LAST.
    #[error("{name}: line {line}: frames [{first}, {last}]: FIRST after LAST")]
    Reversed {
        /// The file.
        name: String,
        /// The line.
        line: u64,
        /// FIRST.
        first: u64,
        /// LAST.
        last: u64,
    },
    /// No usable matrix in a pose's frames.
    #[error(
        "{name}: line {line}: no usable matrix in frames {first}..={last} of {matrices} (errors, clipped, not locked, or beyond the capture)"
    )]
    NoMatrix {
        /// The poses file.
        name: String,
        /// The line.
        line: u64,
        /// FIRST.
        first: u64,
        /// LAST.
        last: u64,
        /// The matrices file.
        matrices: String,
    },
    /// The mean matrix and the pose do not make a known-pose point.
    #[error("{name}: line {line}: {error}")]
    Point {
        /// The poses file.
        name: String,
        /// The line.
        line: u64,
        /// Why.
        error: String,
    },
    /// The poses file has no records.
    #[error("{name}: no known poses")]
    NoPoses {
        /// The poses file.
        name: String,
    },
}

#[derive(serde::Deserialize)]
struct KnownPose {
    #[serde(default)]
    frames: Option<[u64; 2]>,
    #[serde(default)]
    frame: Option<u64>,
    position_m: [f64; 3],
    quat_wxyz: [f64; 4],
}

#[derive(serde::Deserialize)]
struct CaptureMatrix {
    frame: u64,
    #[serde(default)]
    s: Option<[[f64; 3]; 3]>,
    #[serde(default)]
    clipped: u32,
    #[serde(default)]
    lock: Option<String>,
    #[serde(default)]
    error: Option<String>,
}

/// The non-empty, non-comment lines of a file with their numbers.
fn records(reader: impl BufRead, name: &str) -> Result<Vec<(u64, String)>, JoinError> {
    let mut lines = BoundedLines::new(reader);
    let mut out = Vec::new();
    while let Some(item) = lines.next_line() {
        let (n, line) = item.map_err(|e| JoinError::Read {
            name: name.to_string(),
            error: e.to_string(),
        })?;
        let t = line.trim();
        if !(t.is_empty() || t.starts_with('#')) {
            out.push((n, t.to_string()));
        }
    }
    Ok(out)
}

/// The usable matrices of a `track --emit matrices` output by frame number. `name`
/// names the file in record errors, `read_name` in read errors (`<stdin>` for `-`).
pub fn read_capture_matrices(
    reader: impl BufRead,
    read_name: &str,
    name: &str,
) -> Result<BTreeMap<u64, Matrix3<f64>>, JoinError> {
    let mut by_frame = BTreeMap::new();
    for (line, text) in records(reader, read_name)? {
        let m: CaptureMatrix = serde_json::from_str(&text).map_err(|e| JoinError::Record {
            name: name.to_string(),
            line,
            expected: "a `track --emit matrices` record {\"frame\", \"s\", …}",
            error: e.to_string(),
        })?;
        let usable =
            m.error.is_none() && m.clipped == 0 && m.lock.as_deref().is_none_or(|l| l == "locked");
        if let (true, Some(s)) = (usable, m.s) {
            by_frame.insert(m.frame, Matrix3::from_fn(|r, t| s[r][t]));
        }
    }
    Ok(by_frame)
}

fn rows_of(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|r| std::array::from_fn(|t| m[(r, t)]))
}

/// One observation per known-pose record of `reader` (file `name`): the mean of the
/// matrices of `by_frame` (from file `matrices`) in its frames; numbered by the line of
/// the pose record. `read_name` names the file in read errors.
pub fn join_known_poses(
    reader: impl BufRead,
    read_name: &str,
    name: &str,
    by_frame: &BTreeMap<u64, Matrix3<f64>>,
    matrices: &str,
) -> Result<Vec<(u64, Observation)>, JoinError> {
    let mut out = Vec::new();
    for (line, text) in records(reader, read_name)? {
        let p: KnownPose = serde_json::from_str(&text).map_err(|e| JoinError::Record {
            name: name.to_string(),
            line,
            expected: "{\"frames\": [FIRST, LAST], \"position_m\": [x,y,z], \"quat_wxyz\": [w,x,y,z]}",
            error: e.to_string(),
        })?;
        let [first, last] = match (p.frames, p.frame) {
            (Some(r), None) => r,
            (None, Some(k)) => [k, k],
            _ => {
                return Err(JoinError::FrameRange {
                    name: name.to_string(),
                    line,
                });
            }
        };
        if first > last {
            return Err(JoinError::Reversed {
                name: name.to_string(),
                line,
                first,
                last,
            });
        }
        let found: Vec<&Matrix3<f64>> = by_frame.range(first..=last).map(|(_, s)| s).collect();
        if found.is_empty() {
            return Err(JoinError::NoMatrix {
                name: name.to_string(),
                line,
                first,
                last,
                matrices: matrices.to_string(),
            });
        }
        let mean = found.iter().fold(Matrix3::zeros(), |a, s| a + **s) / found.len() as f64;
        // The same checks as a points file: a unit quaternion.
        let record = serde_json::json!({
            "position_m": p.position_m,
            "quat_wxyz": p.quat_wxyz,
            "s": rows_of(&mean),
        });
        let point_err = |error: String| JoinError::Point {
            name: name.to_string(),
            line,
            error,
        };
        let obs = emtrack_io::points_input::parse_point_line(&record.to_string())
            .map_err(point_err)?
            .ok_or_else(|| point_err("not a record".into()))?;
        out.push((line, obs));
    }
    if out.is_empty() {
        return Err(JoinError::NoPoses {
            name: name.to_string(),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_are_averaged_and_unusable_ones_left_out() {
        let m = concat!(
            "{\"frame\": 0, \"s\": [[1,0,0],[0,1,0],[0,0,1]]}\n",
            "{\"frame\": 1, \"s\": [[3,0,0],[0,3,0],[0,0,3]]}\n",
            "{\"frame\": 2, \"s\": [[9,0,0],[0,9,0],[0,0,9]], \"clipped\": 4}\n",
        );
        let by_frame = read_capture_matrices(m.as_bytes(), "m", "m").unwrap();
        assert_eq!(by_frame.len(), 2);
        let p = "{\"frames\": [0, 2], \"position_m\": [0.3,0,0], \"quat_wxyz\": [1,0,0,0]}\n";
        let obs = join_known_poses(p.as_bytes(), "p", "p", &by_frame, "m").unwrap();
        assert_eq!(obs[0].0, 1);
        assert_eq!(obs[0].1.s[(0, 0)], 2.0);
        let bad = "{\"frames\": [5, 6], \"position_m\": [0.3,0,0], \"quat_wxyz\": [1,0,0,0]}\n";
        let e = join_known_poses(bad.as_bytes(), "p", "p", &by_frame, "m").unwrap_err();
        assert!(
            e.to_string().starts_with("p: line 1: no usable matrix"),
            "{e}"
        );
    }
}
