//! Registration files (docs/reference.md §4.12) and the lab output frame they define.
//!
//! ```toml
//! fre_rms_m = 0.00045
//! [lab_from_tracker]          # x_lab = R x_tracker + t
//! position_m = [x, y, z]      # t
//! quat_wxyz = [w, x, y, z]    # R
//! ```
//!
//! `calibrate register` writes them (with `fre_max_m`, `fre_m` per point, `points` and
//! the provenance keys); `--output-frame lab --registration FILE` reads them. Without a
//! registration the lab frame is the calibration file's `transmitter_offset_m`.

use std::path::Path;

use emtrack_core::LabFrame;
use emtrack_core::calibration::Registration;
use emtrack_core::nalgebra::{Isometry3, Vector3};

use crate::{CalibrationFile, GainSource};

/// The table of a registration file: `[lab_from_tracker]` and the errors.
pub fn registration_table(reg: &Registration, fre_m: &[f64]) -> toml::Table {
    let mut t = toml::Table::new();
    t.insert(
        "lab_from_tracker".into(),
        crate::stage::frame_table(&reg.lab_from_tracker),
    );
    t.insert("fre_rms_m".into(), reg.fre_rms_m.into());
    t.insert("fre_max_m".into(), reg.fre_max_m.into());
    t.insert(
        "fre_m".into(),
        toml::Value::Array(fre_m.iter().map(|&e| e.into()).collect()),
    );
    t.insert("points".into(), (reg.points as i64).into());
    t
}

/// `lab_from_tracker` of a registration file's text; `name` appears in errors.
pub fn lab_from_tracker_from_toml_str(text: &str, name: &str) -> Result<Isometry3<f64>, String> {
    let t: toml::Table = toml::from_str(text).map_err(|e| format!("{name}: {e}"))?;
    match t.get("lab_from_tracker") {
        None => Err(format!(
            "{name}: no [lab_from_tracker] table (write one with `emtrack calibrate register`)"
        )),
        Some(toml::Value::Table(f)) => {
            crate::stage::frame(f, "lab_from_tracker").map_err(|e| format!("{name}: {e}"))
        }
        Some(_) => Err(format!("{name}: lab_from_tracker must be a table")),
    }
}

/// Reads `lab_from_tracker` from a registration file.
pub fn load_lab_from_tracker(path: &Path) -> Result<Isometry3<f64>, String> {
    let name = path.display().to_string();
    let text = crate::text_file::read_text_file(path).map_err(|e| format!("{name}: {e}"))?;
    lab_from_tracker_from_toml_str(&text, &name)
}

/// The lab output frame: the registration file's `lab_from_tracker` if one is given,
/// else the transmitter offset of the calibration file `gains` (module docs), else an
/// error saying what is missing.
pub fn lab_frame(
    registration: Option<&Path>,
    gains: Option<&GainSource>,
) -> Result<LabFrame, String> {
    if let Some(path) = registration {
        return load_lab_from_tracker(path).map(LabFrame::new);
    }
    if let Some(GainSource::File(path)) = gains {
        let cal = CalibrationFile::load(path).map_err(|e| e.to_string())?;
        if let Some(offset) = cal.transmitter_offset_m {
            return Ok(LabFrame::from_transmitter_offset(Vector3::from(offset)));
        }
        return Err(format!(
            "the lab frame needs --registration FILE (from `emtrack calibrate register`) or a transmitter_offset_m in the calibration file; {} has none",
            path.display()
        ));
    }
    Err("the lab frame needs --registration FILE (from `emtrack calibrate register`) or a --gains calibration file with transmitter_offset_m".into())
}

#[cfg(test)]
mod tests {
    use super::*;
    use emtrack_core::calibration::register_points;
    use emtrack_core::nalgebra::{Point3, Translation3, UnitQuaternion};

    fn dir() -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("emtrack-io-reg-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_registration_file_round_trips() {
        let f = Isometry3::from_parts(
            Translation3::new(0.1, -0.2, 0.3),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.3, 2.0, -1.0)),
        );
        let a = [
            Vector3::new(0.3, 0.0, 0.0),
            Vector3::new(0.35, 0.05, 0.0),
            Vector3::new(0.3, 0.1, 0.02),
            Vector3::new(0.25, 0.0, 0.1),
        ];
        let b: Vec<Vector3<f64>> = a.iter().map(|p| (f * Point3::from(*p)).coords).collect();
        let reg = register_points(&a, &b).unwrap();
        let text = toml::to_string(&registration_table(&reg, &[0.0; 4])).unwrap();
        assert!(text.contains("[lab_from_tracker]"), "{text}");
        let back = lab_from_tracker_from_toml_str(&text, "reg.toml").unwrap();
        assert!((back.translation.vector - f.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&f.rotation) < 1e-12);
    }

    #[test]
    fn bad_registration_files_name_the_key() {
        for (text, expected) in [
            ("x = 1", "no [lab_from_tracker] table"),
            ("lab_from_tracker = 3", "must be a table"),
            (
                "[lab_from_tracker]\nposition_m = [0, 0]\nquat_wxyz = [1, 0, 0, 0]",
                "lab_from_tracker.position_m: expected 3 numbers",
            ),
            (
                "[lab_from_tracker]\nposition_m = [0, 0, 0]\nquat_wxyz = [2, 0, 0, 0]",
                "lab_from_tracker.quat_wxyz",
            ),
            (
                "[lab_from_tracker]\nposition_m = [0, 0, 0]\nscale = 2",
                "unknown key \"scale\"",
            ),
        ] {
            let e = lab_from_tracker_from_toml_str(text, "reg.toml").unwrap_err();
            assert!(e.starts_with("reg.toml: "), "{e}");
            assert!(e.contains(expected), "{text}: {e}");
        }
    }

    #[test]
    fn the_lab_frame_comes_from_the_registration_or_the_transmitter_offset() {
        let d = dir();
        let cal = d.join("cal.toml");
        std::fs::write(
            &cal,
            "gains = [[1,2,3],[4,5,6],[7,8,10]]\ntransmitter_offset_m = [0.05, 0.03, 0.04]\n",
        )
        .unwrap();
        let lab = lab_frame(None, Some(&GainSource::File(cal.clone()))).unwrap();
        assert!(lab.is_translation());
        assert_eq!(
            lab.lab_from_transmitter.translation.vector,
            Vector3::new(0.05, 0.03, 0.04)
        );
        let reg = d.join("reg.toml");
        std::fs::write(
            &reg,
            "[lab_from_tracker]\nposition_m = [1, 2, 3]\nquat_wxyz = [0, 0, 0, 1]\n",
        )
        .unwrap();
        let lab = lab_frame(Some(&reg), Some(&GainSource::File(cal))).unwrap();
        assert_eq!(
            lab.lab_from_transmitter.translation.vector,
            Vector3::new(1.0, 2.0, 3.0)
        );
        assert!(!lab.is_translation());
        let plain = d.join("plain.toml");
        std::fs::write(&plain, "gains = [[1,2,3],[4,5,6],[7,8,10]]\n").unwrap();
        let e = lab_frame(None, Some(&GainSource::File(plain))).unwrap_err();
        assert!(e.contains("plain.toml has none"), "{e}");
        let e = lab_frame(None, Some(&GainSource::parse("paper"))).unwrap_err();
        assert!(e.contains("needs --registration FILE"), "{e}");
    }
}
