//! The textual forms of gains and hemispheres on the command line (docs/reference.md §3).

use std::path::{Path, PathBuf};

use emtrack_core::{GainMatrix, Hemisphere, HemisphereMode, gains::NAMED_SETS, nalgebra::Vector3};

use crate::{CalibrationError, CalibrationFile};

/// Where gains come from: a named set of docs/reference.md §2 or a calibration file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GainSource {
    /// `paper`, `paper-isotropic`, `paper-experiment`, `paper-experiment-isotropic`.
    Named(String),
    /// A calibration file (docs/reference.md §4.3).
    File(PathBuf),
}

impl GainSource {
    /// A named set if the text is one of the names, else a path.
    pub fn parse(text: &str) -> Self {
        if NAMED_SETS.contains(&text) {
            Self::Named(text.to_string())
        } else {
            Self::File(PathBuf::from(text))
        }
    }

    /// The gains.
    pub fn load(&self) -> Result<GainMatrix, CalibrationError> {
        match self {
            Self::Named(n) => Ok(GainMatrix::named(n).expect("parse only accepts known names")),
            Self::File(p) => load_file(p),
        }
    }
}

fn load_file(path: &Path) -> Result<GainMatrix, CalibrationError> {
    if !path.exists() {
        return Err(CalibrationError::Format {
            path: path.display().to_string(),
            message: format!(
                "no such calibration file, and not a named gain set ({})",
                NAMED_SETS.join(", ")
            ),
        });
    }
    if path.is_dir() {
        return Err(CalibrationError::Format {
            path: path.display().to_string(),
            message: "is a directory, expected a calibration file".into(),
        });
    }
    CalibrationFile::load(path).map(|c| c.gains).map_err(|e| {
        if is_hardware_description(path) {
            CalibrationError::Format {
                path: path.display().to_string(),
                message: format!(
                    "a hardware description (turns, areas, currents), not a calibration file: \
                     turn it into gains with `emtrack calibrate hardware {} --output cal.toml`, \
                     then use --gains cal.toml",
                    path.display()
                ),
            }
        } else {
            e
        }
    })
}

/// Whether `path` holds a hardware description (`calibrate hardware`'s input: carrier
/// and coil tables, no gains) rather than a calibration file.
fn is_hardware_description(path: &Path) -> bool {
    let Ok(text) = crate::text_file::read_text_file(path) else {
        return false;
    };
    let Ok(table) = text.parse::<toml::Table>() else {
        return false;
    };
    !table.contains_key("gains")
        && (table.contains_key("transmitter") || table.contains_key("receiver"))
}

impl std::fmt::Display for GainSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Named(n) => f.write_str(n),
            Self::File(p) => write!(f, "{}", p.display()),
        }
    }
}

/// Parses a hemisphere: `+x -x +y -y +z -z` (also without the `+`, any case), `auto`
/// (continuity from `+x`), `auto:H` (continuity from `H`), or a vector `x,y,z`.
pub fn parse_hemisphere(text: &str) -> Result<HemisphereMode, String> {
    let lower = text.trim().to_ascii_lowercase();
    let t = lower.as_str();
    if t == "auto" {
        return Ok(HemisphereMode::Auto(Hemisphere::PLUS_X));
    }
    if let Some(rest) = t.strip_prefix("auto:") {
        return match parse_hemisphere(rest)? {
            HemisphereMode::Fixed(h) => Ok(HemisphereMode::Auto(h)),
            HemisphereMode::Auto(_) => Err(format!("{text:?}: auto:auto is not a hemisphere")),
        };
    }
    let axis = match t {
        "+x" | "x" => Some(Hemisphere::PLUS_X),
        "-x" => Some(Hemisphere::MINUS_X),
        "+y" | "y" => Some(Hemisphere::PLUS_Y),
        "-y" => Some(Hemisphere::MINUS_Y),
        "+z" | "z" => Some(Hemisphere::PLUS_Z),
        "-z" => Some(Hemisphere::MINUS_Z),
        _ => None,
    };
    if let Some(h) = axis {
        return Ok(HemisphereMode::Fixed(h));
    }
    let parts: Vec<&str> = t.split(',').map(str::trim).collect();
    let bad = || {
        format!(
            "{text:?} is not a hemisphere: use +x -x +y -y +z -z, auto, auto:H (continuity from H), or a vector like 0.3,-0.1,0.2"
        )
    };
    if parts.len() != 3 {
        return Err(bad());
    }
    let mut v = [0.0; 3];
    for (slot, p) in v.iter_mut().zip(&parts) {
        *slot = p.parse::<f64>().map_err(|_| bad())?;
    }
    Hemisphere::new(Vector3::new(v[0], v[1], v[2]))
        .map(HemisphereMode::Fixed)
        .ok_or_else(|| format!("{text:?}: a hemisphere vector must be finite and non-zero"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hemispheres() {
        assert_eq!(
            parse_hemisphere("-z"),
            Ok(HemisphereMode::Fixed(Hemisphere::MINUS_Z))
        );
        assert_eq!(
            parse_hemisphere("+x"),
            Ok(HemisphereMode::Fixed(Hemisphere::PLUS_X))
        );
        assert_eq!(
            parse_hemisphere("auto"),
            Ok(HemisphereMode::Auto(Hemisphere::PLUS_X))
        );
        assert_eq!(
            parse_hemisphere("auto:-y"),
            Ok(HemisphereMode::Auto(Hemisphere::MINUS_Y))
        );
        match parse_hemisphere("0.3,-0.1,0.2").unwrap() {
            HemisphereMode::Fixed(h) => {
                let d = h.direction();
                assert!((d.norm() - 1.0).abs() < 1e-15 && d.y < 0.0);
            }
            other => panic!("{other:?}"),
        }
        assert!(parse_hemisphere("0,0,0").is_err());
        assert!(parse_hemisphere("1,2").is_err());
        assert!(parse_hemisphere("up").is_err());
        // Issue 10: any case, and the error lists auto:H.
        for (text, h) in [
            ("X", Hemisphere::PLUS_X),
            ("+X", Hemisphere::PLUS_X),
            ("-Z", Hemisphere::MINUS_Z),
            (" +y ", Hemisphere::PLUS_Y),
        ] {
            assert_eq!(
                parse_hemisphere(text),
                Ok(HemisphereMode::Fixed(h)),
                "{text}"
            );
        }
        assert_eq!(
            parse_hemisphere("AUTO:-Y"),
            Ok(HemisphereMode::Auto(Hemisphere::MINUS_Y))
        );
        assert!(parse_hemisphere("up").unwrap_err().contains("auto:H"));
        assert!(parse_hemisphere("nan,1,0").is_err());
    }

    #[test]
    fn gain_sources() {
        assert_eq!(
            GainSource::parse("paper"),
            GainSource::Named("paper".into())
        );
        assert_eq!(
            GainSource::parse("cal.toml"),
            GainSource::File("cal.toml".into())
        );
        let e = GainSource::parse("/no/such.toml")
            .load()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("/no/such.toml") && e.contains("paper-isotropic"),
            "{e}"
        );
        assert_eq!(
            GainSource::parse("paper-experiment").load().unwrap(),
            GainMatrix::paper_experiment()
        );
    }
}
