//! What every calibration file records beside its result: the method, when, by what,
//! from which input; and the TOML values of vectors and matrices.

use emtrack_core::nalgebra::{Matrix3, Vector3};
use emtrack_io::{CalibrationFile, rfc3339_utc};

/// The provenance of a calibration: written as `method`, `created`, `created_by`,
/// `source`.
#[derive(Debug, Clone, PartialEq)]
pub struct Provenance {
    /// The input's name (a path, `<stdin>`, several joined by ", ").
    pub source: String,
    /// When the calibration was made.
    pub created: std::time::SystemTime,
}

impl Provenance {
    /// From `source`, now.
    pub fn now(source: impl Into<String>) -> Self {
        Self {
            source: source.into(),
            created: std::time::SystemTime::now(),
        }
    }

    /// The keys every calibration file gets: method, when, by what.
    pub fn insert(&self, t: &mut toml::Table, method: &str) {
        t.insert("method".into(), text(method));
        t.insert("created".into(), text(&rfc3339_utc(self.created)));
        t.insert("created_by".into(), text(CREATED_BY));
        t.insert("source".into(), text(&self.source));
    }

    /// [`Provenance::insert`] into a calibration file's extra keys.
    pub fn insert_into(&self, cal: &mut CalibrationFile, method: &str) {
        self.insert(&mut cal.extra, method);
    }
}

/// `created_by` of the files: this version of emtrack.
pub const CREATED_BY: &str = concat!("emtrack ", env!("CARGO_PKG_VERSION"));

/// A TOML float.
pub fn float(v: f64) -> toml::Value {
    toml::Value::Float(v)
}

/// A TOML array of three floats.
pub fn vec3(v: &Vector3<f64>) -> toml::Value {
    toml::Value::Array(v.iter().map(|&x| float(x)).collect())
}

/// A TOML array of three rows of three floats (row-major).
pub fn mat3(m: &Matrix3<f64>) -> toml::Value {
    toml::Value::Array(
        (0..3)
            .map(|r| toml::Value::Array((0..3).map(|t| float(m[(r, t)])).collect()))
            .collect(),
    )
}

/// A TOML string.
pub fn text(s: &str) -> toml::Value {
    toml::Value::String(s.to_string())
}

/// A TOML integer (saturating above `i64::MAX`).
pub fn int(v: usize) -> toml::Value {
    toml::Value::Integer(i64::try_from(v).unwrap_or(i64::MAX))
}
