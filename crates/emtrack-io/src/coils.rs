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
//! # shape = "circular-winding": inner_radius_m, outer_radius_m, layers (or radius_m for
//! #   one thin layer), length_m, turns_per_layer
//! # shape = "rectangular-winding": inner_width_m, inner_height_m, depth_m, layers (or
//! #   width_m, height_m for one thin layer), length_m, turns_per_layer, width_axis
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
    inner_radius_m: Option<f64>,
    outer_radius_m: Option<f64>,
    inner_width_m: Option<f64>,
    inner_height_m: Option<f64>,
    depth_m: Option<f64>,
    length_m: Option<f64>,
    layers: Option<i64>,
    turns_per_layer: Option<i64>,
}

impl RawCoil {
    /// The shape keys present, by name.
    fn shape_keys(&self) -> [(&'static str, bool); 12] {
        [
            ("radius_m", self.radius_m.is_some()),
            ("width_m", self.width_m.is_some()),
            ("height_m", self.height_m.is_some()),
            ("width_axis", self.width_axis.is_some()),
            ("inner_radius_m", self.inner_radius_m.is_some()),
            ("outer_radius_m", self.outer_radius_m.is_some()),
            ("inner_width_m", self.inner_width_m.is_some()),
            ("inner_height_m", self.inner_height_m.is_some()),
            ("depth_m", self.depth_m.is_some()),
            ("length_m", self.length_m.is_some()),
            ("layers", self.layers.is_some()),
            ("turns_per_layer", self.turns_per_layer.is_some()),
        ]
    }
}

/// The keys each shape accepts (besides `gain`, `area_m2`, `turns`, `axis`, `centre_m`).
fn shape_allows(shape: &str, key: &str) -> bool {
    let winding = ["length_m", "layers", "turns_per_layer"];
    match shape {
        "circle" => key == "radius_m",
        "rectangle" => ["width_m", "height_m", "width_axis"].contains(&key),
        "circular-winding" => {
            ["radius_m", "inner_radius_m", "outer_radius_m"].contains(&key)
                || winding.contains(&key)
        }
        "rectangular-winding" => {
            [
                "width_m",
                "height_m",
                "width_axis",
                "inner_width_m",
                "inner_height_m",
                "depth_m",
            ]
            .contains(&key)
                || winding.contains(&key)
        }
        _ => false,
    }
}

/// `layers` or `turns_per_layer`: a required integer from 1 to
/// [`emtrack_core::winding::MAX_COUNT`] (`default` where absent, if any).
fn count(v: Option<i64>, default: Option<u32>, key: &str, shape: &str) -> Result<u32, String> {
    let max = emtrack_core::winding::MAX_COUNT;
    match (v, default) {
        (None, Some(d)) => Ok(d),
        (None, None) => Err(format!("shape {shape:?} needs {key}")),
        (Some(n), _) if n >= 1 && n <= max as i64 => Ok(n as u32),
        (Some(n), _) => Err(format!("{key} must be an integer from 1 to {max}, not {n}")),
    }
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
    let shape_name = raw.shape.as_deref().unwrap_or("point");
    let known = [
        "point",
        "circle",
        "rectangle",
        "circular-winding",
        "rectangular-winding",
    ];
    let foreign = raw
        .shape_keys()
        .into_iter()
        .find(|&(key, present)| present && !shape_allows(shape_name, key));
    if let (true, Some((key, _))) = (known.contains(&shape_name), foreign) {
        return Err(format!(
            "{name}: {key} does not belong to shape {shape_name:?}"
        ));
    }
    let either = |thin: &[(&str, Option<f64>)], thick: &[(&str, Option<f64>)]| {
        let given = |keys: &[(&str, Option<f64>)]| keys.iter().any(|(_, v)| v.is_some());
        let all = |keys: &[(&str, Option<f64>)]| keys.iter().all(|(_, v)| v.is_some());
        let names = |keys: &[(&str, Option<f64>)]| {
            keys.iter()
                .map(|(k, _)| *k)
                .collect::<Vec<_>>()
                .join(" and ")
        };
        match (given(thin), given(thick)) {
            (true, true) => Err(format!(
                "{name}: give either {} or {}, not both",
                names(thin),
                names(thick)
            )),
            (true, false) if all(thin) => Ok(true),
            (false, true) if all(thick) => Ok(false),
            _ => Err(format!(
                "{name}: shape {shape_name:?} needs {} (a single thin layer) or {}",
                names(thin),
                names(thick)
            )),
        }
    };
    let positive = |v: f64, key: &str| {
        if v > 0.0 && v.is_finite() {
            Ok(v)
        } else {
            Err(format!("{name}: {key} must be finite and positive"))
        }
    };
    let shape = match shape_name {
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
        "circular-winding" => {
            let thin = either(
                &[("radius_m", raw.radius_m)],
                &[
                    ("inner_radius_m", raw.inner_radius_m),
                    ("outer_radius_m", raw.outer_radius_m),
                ],
            )?;
            let (inner_radius_m, outer_radius_m) = if thin {
                let r = positive(raw.radius_m.unwrap_or(0.0), "radius_m")?;
                (r, r)
            } else {
                (
                    raw.inner_radius_m.unwrap_or(0.0),
                    raw.outer_radius_m.unwrap_or(0.0),
                )
            };
            let err = |e: String| format!("{name}: {e}");
            if thin && raw.layers.is_some_and(|l| l != 1) {
                return Err(err(
                    "a thin winding (radius_m) has one layer: give inner_radius_m and outer_radius_m for several".into(),
                ));
            }
            CoilShape::CircularWinding {
                inner_radius_m,
                outer_radius_m,
                length_m: raw
                    .length_m
                    .ok_or_else(|| err(format!("shape {shape_name:?} needs length_m")))?,
                layers: count(raw.layers, thin.then_some(1), "layers", shape_name).map_err(err)?,
                turns_per_layer: count(raw.turns_per_layer, None, "turns_per_layer", shape_name)
                    .map_err(err)?,
            }
        }
        "rectangular-winding" => {
            let thin = either(
                &[("width_m", raw.width_m), ("height_m", raw.height_m)],
                &[
                    ("inner_width_m", raw.inner_width_m),
                    ("inner_height_m", raw.inner_height_m),
                    ("depth_m", raw.depth_m),
                ],
            )?;
            let err = |e: String| format!("{name}: {e}");
            let (inner_width_m, inner_height_m, depth_m) = if thin {
                (
                    positive(raw.width_m.unwrap_or(0.0), "width_m")?,
                    positive(raw.height_m.unwrap_or(0.0), "height_m")?,
                    0.0,
                )
            } else {
                (
                    raw.inner_width_m.unwrap_or(0.0),
                    raw.inner_height_m.unwrap_or(0.0),
                    raw.depth_m.unwrap_or(0.0),
                )
            };
            if thin && raw.layers.is_some_and(|l| l != 1) {
                return Err(err(
                    "a thin winding (width_m, height_m) has one layer: give inner_width_m, inner_height_m and depth_m for several".into(),
                ));
            }
            CoilShape::RectangularWinding {
                inner_width_m,
                inner_height_m,
                depth_m,
                length_m: raw
                    .length_m
                    .ok_or_else(|| err(format!("shape {shape_name:?} needs length_m")))?,
                layers: count(raw.layers, thin.then_some(1), "layers", shape_name).map_err(err)?,
                turns_per_layer: count(raw.turns_per_layer, None, "turns_per_layer", shape_name)
                    .map_err(err)?,
                width_axis: width_axis.unwrap_or_else(|| *Coil::ideal((index + 1) % 3).axis()),
            }
        }
        other => {
            return Err(format!(
                "{name}: unknown shape {other:?} (point, circle, rectangle, circular-winding or rectangular-winding)"
            ));
        }
    };
    let c = Coil::new(index, axis, centre, shape).map_err(|e| match e {
        emtrack_core::CoilError::Winding { reason, .. } => format!("{name}: {reason}"),
        e => format!("{name}: {e}"),
    })?;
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
        CoilShape::CircularWinding {
            inner_radius_m,
            outer_radius_m,
            length_m,
            layers,
            turns_per_layer,
        } => {
            t.insert("shape".into(), "circular-winding".into());
            t.insert("inner_radius_m".into(), inner_radius_m.into());
            t.insert("outer_radius_m".into(), outer_radius_m.into());
            t.insert("length_m".into(), length_m.into());
            t.insert("layers".into(), i64::from(layers).into());
            t.insert("turns_per_layer".into(), i64::from(turns_per_layer).into());
        }
        CoilShape::RectangularWinding {
            inner_width_m,
            inner_height_m,
            depth_m,
            length_m,
            layers,
            turns_per_layer,
            width_axis,
        } => {
            t.insert("shape".into(), "rectangular-winding".into());
            t.insert("inner_width_m".into(), inner_width_m.into());
            t.insert("inner_height_m".into(), inner_height_m.into());
            t.insert("depth_m".into(), depth_m.into());
            t.insert("length_m".into(), length_m.into());
            t.insert("layers".into(), i64::from(layers).into());
            t.insert("turns_per_layer".into(), i64::from(turns_per_layer).into());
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
    fn issue11_winding_shapes_round_trip() {
        let text = r#"
[[transmitter]]
shape = "circular-winding"
inner_radius_m = 0.004
outer_radius_m = 0.006
length_m = 0.008
layers = 3
turns_per_layer = 9
[[transmitter]]
shape = "circular-winding"
radius_m = 0.005
length_m = 0.0
turns_per_layer = 1
[[transmitter]]
shape = "rectangular-winding"
width_m = 0.02
height_m = 0.02
length_m = 0.00675
turns_per_layer = 9
[[receiver]]
shape = "rectangular-winding"
inner_width_m = 0.003
inner_height_m = 0.002
depth_m = 0.0005
length_m = 0.002
layers = 2
turns_per_layer = 5
width_axis = [0, 0, 2]
[[receiver]]
[[receiver]]
"#;
        let m = coils_from_toml_str(text, "w.toml").unwrap();
        assert_eq!(
            *m.transmitter()[0].shape(),
            CoilShape::CircularWinding {
                inner_radius_m: 0.004,
                outer_radius_m: 0.006,
                length_m: 0.008,
                layers: 3,
                turns_per_layer: 9
            }
        );
        let CoilShape::CircularWinding {
            inner_radius_m,
            outer_radius_m,
            layers,
            ..
        } = *m.transmitter()[1].shape()
        else {
            panic!("{:?}", m.transmitter()[1].shape())
        };
        assert_eq!((inner_radius_m, outer_radius_m, layers), (0.005, 0.005, 1));
        let CoilShape::RectangularWinding {
            depth_m, layers, ..
        } = *m.transmitter()[2].shape()
        else {
            panic!()
        };
        assert_eq!((depth_m, layers), (0.0, 1));
        let back =
            coils_from_toml_str(&toml::to_string(&coils_to_toml_table(&m)).unwrap(), "b").unwrap();
        for (a, b) in back
            .transmitter()
            .iter()
            .chain(back.receiver())
            .zip(m.transmitter().iter().chain(m.receiver()))
        {
            assert_eq!(a.shape(), b.shape());
            assert_eq!(a.centre_m(), b.centre_m());
        }
        assert_eq!(
            back.signals(&emtrack_core::Pose::new(
                Vector3::new(0.1, 0.02, 0.03),
                emtrack_core::nalgebra::Rotation3::identity()
            )),
            m.signals(&emtrack_core::Pose::new(
                Vector3::new(0.1, 0.02, 0.03),
                emtrack_core::nalgebra::Rotation3::identity()
            ))
        );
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
