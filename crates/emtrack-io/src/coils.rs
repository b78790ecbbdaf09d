//! Coil characterization files (TOML): per-coil gain, axis, centre and finite shape of
//! the three transmitter and three receiver coils.
//!
//! ```toml
//! gain_scale = 362.36                  # optional, default 1
//! # gains = [[…], […], […]]            # optional per-pair factors G0[r][t], default all 1
//!
//! [[transmitter]]                       # x, then y, then z (exactly three)
//! gain = 1.05                           # optional, default 1 (the C_t of eq. 1)
//! area_m2 = 7.85e-5                     # optional factor, default 1
//! turns = 100                           # optional factor, default 1
//! axis = [1.0, 0.002, -0.004]           # optional, default the coordinate axis
//! centre_m = [0.0001, 0.0, 0.0]         # optional, default the origin
//! shape = "circle"                      # "point" (default), "circle" or "rectangle"
//! radius_m = 0.005                      # circle
//! # width_m = 0.01, height_m = 0.008, width_axis = [0, 1, 0]   # rectangle
//!
//! [[receiver]]                          # x, y, z; same keys (K_r of eq. 2)
//! ```
//!
//! The gain matrix is `G[r][t] = gain_scale · G0[r][t] · k_r · c_t` with
//! `k_r = gain·area_m2·turns` of receiver `r` and `c_t` likewise of transmitter `t`; the
//! paper's `G = K Cᵀ` is the special case of point coils on the coordinate axes at the
//! origin. Transmitter axes and centres are in the transmitter frame, receiver ones in
//! the sensor frame.

use std::path::Path;

use emtrack_core::{
    Coil, CoilModel, CoilShape, GainMatrix,
    nalgebra::{Matrix3, Vector3},
};
use serde::Deserialize;

/// Why a characterization file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum CoilsError {
    /// Not readable.
    #[error("{path}: {error}")]
    Io {
        /// File.
        path: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// Not TOML or not the expected shape.
    #[error("{path}: {message}")]
    Format {
        /// File.
        path: String,
        /// What is wrong.
        message: String,
    },
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCoil {
    gain: Option<f64>,
    area_m2: Option<f64>,
    turns: Option<f64>,
    // Fixed-size keys as TOML values, shape-checked by `toml_shape`.
    axis: Option<toml::Value>,
    centre_m: Option<toml::Value>,
    shape: Option<String>,
    radius_m: Option<f64>,
    width_m: Option<f64>,
    height_m: Option<f64>,
    width_axis: Option<toml::Value>,
}

#[derive(Deserialize)]
struct Raw {
    gain_scale: Option<f64>,
    gains: Option<toml::Value>,
    transmitter: Vec<RawCoil>,
    receiver: Vec<RawCoil>,
}

fn coil(raw: &RawCoil, index: usize, what: &str) -> Result<(Coil, f64), String> {
    let name = format!("{what} {}", ["x", "y", "z"][index]);
    let factor = |v: Option<f64>, key: &str| -> Result<f64, String> {
        match v {
            None => Ok(1.0),
            Some(v) if v.is_finite() && v != 0.0 => Ok(v),
            Some(_) => Err(format!("{name}: {key} must be finite and non-zero")),
        }
    };
    let vector = |v: &Option<toml::Value>, key: &str| -> Result<Option<Vector3<f64>>, String> {
        v.as_ref()
            .map(|v| crate::toml_shape::numbers::<3>(v, &format!("{name}: {key}")))
            .transpose()
            .map(|o| o.map(Vector3::from))
    };
    let gain =
        factor(raw.gain, "gain")? * factor(raw.area_m2, "area_m2")? * factor(raw.turns, "turns")?;
    let axis = vector(&raw.axis, "axis")?.unwrap_or_else(|| *Coil::ideal(index).axis());
    let centre = vector(&raw.centre_m, "centre_m")?.unwrap_or_else(Vector3::zeros);
    let width_axis = vector(&raw.width_axis, "width_axis")?;
    let shape = match raw.shape.as_deref().unwrap_or("point") {
        "point" => CoilShape::Point,
        "circle" => CoilShape::Circle {
            radius_m: raw
                .radius_m
                .ok_or_else(|| format!("{name}: shape \"circle\" needs radius_m"))?,
        },
        "rectangle" => {
            let (Some(width_m), Some(height_m)) = (raw.width_m, raw.height_m) else {
                return Err(format!(
                    "{name}: shape \"rectangle\" needs width_m and height_m"
                ));
            };
            let width_axis = width_axis.unwrap_or_else(|| *Coil::ideal((index + 1) % 3).axis());
            CoilShape::Rectangle {
                width_m,
                height_m,
                width_axis,
            }
        }
        other => {
            return Err(format!(
                "{name}: unknown shape {other:?} (point, circle or rectangle)"
            ));
        }
    };
    let c = Coil::new(index, axis, centre, shape).map_err(|e| format!("{name}: {e}"))?;
    Ok((c, gain))
}

/// Parses a characterization file's text; `name` appears in errors.
pub fn coils_from_toml_str(text: &str, name: &str) -> Result<CoilModel, CoilsError> {
    let format = |message: String| CoilsError::Format {
        path: name.to_string(),
        message,
    };
    let raw: Raw = toml::from_str(text)
        .map_err(|e| format(e.to_string().trim_end().replace('\n', "\n    ")))?;
    if raw.transmitter.len() != 3 || raw.receiver.len() != 3 {
        return Err(format(format!(
            "expected three [[transmitter]] and three [[receiver]] tables, found {} and {}",
            raw.transmitter.len(),
            raw.receiver.len()
        )));
    }
    let scale = raw.gain_scale.unwrap_or(1.0);
    if !(scale.is_finite() && scale != 0.0) {
        return Err(format("gain_scale must be finite and non-zero".into()));
    }
    let mut tx = Vec::new();
    let mut rx = Vec::new();
    for i in 0..3 {
        tx.push(coil(&raw.transmitter[i], i, "transmitter").map_err(format)?);
        rx.push(coil(&raw.receiver[i], i, "receiver").map_err(format)?);
    }
    let g0 = match &raw.gains {
        Some(v) => crate::toml_shape::matrix3(v, "gains").map_err(format)?,
        None => [[1.0; 3]; 3],
    };
    let g = Matrix3::from_fn(|r, t| scale * g0[r][t] * rx[r].1 * tx[t].1);
    let gains = GainMatrix::new(g).map_err(|e| format(format!("gains: {e}")))?;
    Ok(CoilModel::new(
        gains,
        [tx[0].0, tx[1].0, tx[2].0],
        [rx[0].0, rx[1].0, rx[2].0],
    ))
}

/// Reads a characterization file.
pub fn load_coils(path: &Path) -> Result<CoilModel, CoilsError> {
    let name = path.display().to_string();
    let text = crate::text_file::read_text_file(path).map_err(|error| CoilsError::Io {
        path: name.clone(),
        error,
    })?;
    coils_from_toml_str(&text, &name)
}

fn coil_table(c: &Coil) -> toml::Table {
    let v3 = |v: &Vector3<f64>| toml::Value::Array(v.iter().map(|&x| x.into()).collect());
    let mut t = toml::Table::new();
    t.insert("axis".into(), v3(c.axis()));
    t.insert("centre_m".into(), v3(c.centre_m()));
    match *c.shape() {
        CoilShape::Point => {
            t.insert("shape".into(), "point".into());
        }
        CoilShape::Circle { radius_m } => {
            t.insert("shape".into(), "circle".into());
            t.insert("radius_m".into(), radius_m.into());
        }
        CoilShape::Rectangle {
            width_m,
            height_m,
            width_axis,
        } => {
            t.insert("shape".into(), "rectangle".into());
            t.insert("width_m".into(), width_m.into());
            t.insert("height_m".into(), height_m.into());
            t.insert("width_axis".into(), v3(&width_axis));
        }
    }
    t
}

/// A model as a characterization file's table (the inverse of
/// [`coils_from_toml_str`]): `gains` the full matrix, every coil's `axis`, `centre_m`
/// and shape; coil gains left at their default 1. Further top-level keys and tables
/// (which the loader ignores) may be added before serializing.
pub fn coils_to_toml_table(model: &CoilModel) -> toml::Table {
    let g = model.gains().matrix();
    let mut t = toml::Table::new();
    t.insert(
        "gains".into(),
        toml::Value::Array(
            (0..3)
                .map(|r| toml::Value::Array((0..3).map(|c| g[(r, c)].into()).collect()))
                .collect(),
        ),
    );
    let coils = |cs: &[Coil; 3]| {
        toml::Value::Array(
            cs.iter()
                .map(|c| toml::Value::Table(coil_table(c)))
                .collect(),
        )
    };
    t.insert("transmitter".into(), coils(model.transmitter()));
    t.insert("receiver".into(), coils(model.receiver()));
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimal_file_is_the_ideal_model() {
        let text = "gain_scale = 2.0\n[[transmitter]]\n[[transmitter]]\n[[transmitter]]\n[[receiver]]\n[[receiver]]\n[[receiver]]\n";
        let m = coils_from_toml_str(text, "t.toml").unwrap();
        assert!(m.is_ideal());
        assert_eq!(m.gains().matrix()[(1, 2)], 2.0);
    }

    #[test]
    fn writer_round_trips_with_extra_keys() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../docs/coils-example.toml"
        ))
        .unwrap();
        let m = coils_from_toml_str(&text, "example").unwrap();
        let mut t = coils_to_toml_table(&m);
        t.insert("residual_rms".into(), 1e-9.into());
        let mut fit = toml::Table::new();
        fit.insert("points".into(), 60.into());
        t.insert("fit".into(), toml::Value::Table(fit));
        let back = coils_from_toml_str(&toml::to_string(&t).unwrap(), "back").unwrap();
        // Re-normalizing a unit axis may change its last bit.
        assert_eq!(back.gains(), m.gains());
        for (a, b) in back
            .transmitter()
            .iter()
            .chain(back.receiver())
            .zip(m.transmitter().iter().chain(m.receiver()))
        {
            assert!((a.axis() - b.axis()).amax() <= 1e-15);
            assert_eq!((a.centre_m(), a.shape()), (b.centre_m(), b.shape()));
        }
    }

    #[test]
    fn shapes_and_errors() {
        let text = r#"
gains = [[1,2,3],[4,5,6],[7,8,9]]
[[transmitter]]
shape = "circle"
radius_m = 0.005
gain = 2.0
[[transmitter]]
shape = "rectangle"
width_m = 0.01
height_m = 0.02
axis = [0, 1, 0.01]
[[transmitter]]
centre_m = [0, 0, 1e-4]
[[receiver]]
area_m2 = 3.0
[[receiver]]
[[receiver]]
"#;
        let m = coils_from_toml_str(text, "t.toml").unwrap();
        assert!(!m.is_ideal());
        assert_eq!(m.gains().matrix()[(0, 0)], 6.0);
        assert_eq!(m.gains().matrix()[(2, 1)], 8.0);
        assert!((m.transmitter()[1].axis().norm() - 1.0).abs() < 1e-15);
        for bad in [
            "[[transmitter]]\n[[receiver]]\n",
            "[[transmitter]]\nshape=\"circle\"\n[[transmitter]]\n[[transmitter]]\n[[receiver]]\n[[receiver]]\n[[receiver]]\n",
            "[[transmitter]]\naxis=[0,0,0]\n[[transmitter]]\n[[transmitter]]\n[[receiver]]\n[[receiver]]\n[[receiver]]\n",
            "[[transmitter]]\nbogus=1\n[[transmitter]]\n[[transmitter]]\n[[receiver]]\n[[receiver]]\n[[receiver]]\n",
            "gain_scale = 0\n[[transmitter]]\n[[transmitter]]\n[[transmitter]]\n[[receiver]]\n[[receiver]]\n[[receiver]]\n",
        ] {
            assert!(coils_from_toml_str(bad, "bad.toml").is_err(), "{bad}");
        }
    }

    #[test]
    fn issue10_over_long_coil_arrays_are_refused_with_the_key() {
        let six = "[[transmitter]]\n[[transmitter]]\n[[transmitter]]\n[[receiver]]\n[[receiver]]\n[[receiver]]\n";
        let with = |table: &str, index: usize, line: &str| {
            let mut parts: Vec<String> = six.lines().map(str::to_string).collect();
            let at = parts
                .iter()
                .enumerate()
                .filter(|(_, p)| p.as_str() == format!("[[{table}]]"))
                .nth(index)
                .unwrap()
                .0;
            parts.insert(at + 1, line.to_string());
            parts.join("\n")
        };
        for (text, message) in [
            (
                with("transmitter", 1, "axis = [0, 1, 0, 0]"),
                "c.toml: transmitter y: axis: expected 3 numbers, found 4 elements",
            ),
            (
                with("receiver", 2, "centre_m = [0, 0, 0, \"m\"]"),
                "c.toml: receiver z: centre_m: expected 3 numbers, found 4 elements",
            ),
            (
                with("receiver", 0, "centre_m = [0, 0]"),
                "c.toml: receiver x: centre_m: expected 3 numbers, found 2 elements",
            ),
            (
                with(
                    "transmitter",
                    0,
                    "shape = \"rectangle\"\nwidth_m = 0.01\nheight_m = 0.01\nwidth_axis = [0, 1, 0, 1]",
                ),
                "c.toml: transmitter x: width_axis: expected 3 numbers, found 4 elements",
            ),
            (
                with("transmitter", 0, "axis = [1, 0, \"z\"]"),
                "c.toml: transmitter x: axis[2]: expected a number, found a string \"z\"",
            ),
            (
                format!("gains = [[1,2,3,4],[1,2,3],[1,2,3]]\n{six}"),
                "c.toml: gains[0]: expected 3 numbers, found 4 elements",
            ),
            (
                format!("gains = [[1,2,3],[1,2,3],[1,2,3],[1,2,3]]\n{six}"),
                "c.toml: gains: expected 3 rows of 3 numbers (a 3×3 array), found 4 rows",
            ),
        ] {
            let e = coils_from_toml_str(&text, "c.toml")
                .unwrap_err()
                .to_string();
            assert_eq!(e, message, "{text}");
        }
    }
}
