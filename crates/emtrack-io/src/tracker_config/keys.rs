//! The keys of a tracker configuration's tables, each read and checked by hand so that
//! an error names the key and the reason (docs/reference.md §4.12).

use std::path::{Path, PathBuf};

use emtrack_core::nalgebra::Vector3;
use emtrack_core::solver::Workspace;

use super::{MAX_CHANNEL, SensorConfig, SensorRole};
use crate::{GainSource, parse_hemisphere};

pub(super) const TOP_KEYS: [&str; 3] = ["reference", "lab_from_tracker", "sensor"];
const SENSOR_KEYS: [&str; 9] = [
    "name",
    "channels",
    "gains",
    "coils",
    "hemisphere",
    "tip_from_sensor_m",
    "role",
    "kind",
    "workspace",
];

pub(super) fn unknown_keys(t: &toml::Table, known: &[&str], what: &str) -> Result<(), String> {
    match t.keys().find(|k| !known.contains(&k.as_str())) {
        Some(k) => Err(format!(
            "{what}unknown key {k:?} (known: {})",
            known.join(", ")
        )),
        None => Ok(()),
    }
}

pub(super) fn string<'a>(
    t: &'a toml::Table,
    key: &str,
    what: &str,
) -> Result<Option<&'a str>, String> {
    match t.get(key) {
        None => Ok(None),
        Some(toml::Value::String(s)) => Ok(Some(s)),
        Some(v) => Err(format!(
            "{what}{key}: expected a string, found {}",
            v.type_str()
        )),
    }
}

fn channels(v: &toml::Value, what: &str) -> Result<[usize; 3], String> {
    let key = format!("{what}channels");
    let a = v
        .as_array()
        .filter(|a| a.len() == 3)
        .ok_or_else(|| format!("{key}: expected three channel numbers [x, y, z]"))?;
    let mut out = [0usize; 3];
    for (i, (o, x)) in out.iter_mut().zip(a).enumerate() {
        *o = x
            .as_integer()
            .and_then(|n| usize::try_from(n).ok())
            .filter(|&n| n <= MAX_CHANNEL)
            .ok_or_else(|| {
                format!("{key}[{i}]: expected a channel number from 0 to {MAX_CHANNEL}, found {x}")
            })?;
    }
    Ok(out)
}

fn workspace(v: &toml::Value, what: &str) -> Result<Workspace, String> {
    let key = format!("{what}workspace");
    let t = v
        .as_table()
        .ok_or_else(|| format!("{key}: expected a table with min_m and max_m"))?;
    unknown_keys(t, &["min_m", "max_m"], &format!("{key}: "))?;
    let corner = |k: &str| -> Result<[f64; 3], String> {
        let v = t.get(k).ok_or_else(|| format!("{key}: missing {k}"))?;
        crate::toml_shape::numbers::<3>(v, &format!("{key}.{k}"))
    };
    let (lo, hi) = (corner("min_m")?, corner("max_m")?);
    Workspace::new(Vector3::from(lo), Vector3::from(hi))
        .ok_or_else(|| format!("{key}: min_m must be below max_m on every axis, all finite"))
}

/// Resolves a path of the file against the configuration's directory.
fn resolve(base: &Path, text: &str) -> PathBuf {
    let p = Path::new(text);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

/// One `[[sensor]]` table, and the `role` it gives (resolved by the caller).
pub(super) fn sensor(
    t: &toml::Value,
    index: usize,
    base: &Path,
) -> Result<(SensorConfig, Option<SensorRole>), String> {
    let mut what = format!("sensor[{index}].");
    let t = t
        .as_table()
        .ok_or_else(|| format!("sensor[{index}]: expected a table ([[sensor]])"))?;
    let name = string(t, "name", &what)?
        .ok_or_else(|| format!("{what}name: missing (every sensor needs a name)"))?
        .to_string();
    emtrack_core::device_name::check_frame_name(&name)
        .map_err(|e| format!("{what}name {name:?}: {e}"))?;
    what = format!("sensor[{index}] ({name}): ");
    unknown_keys(t, &SENSOR_KEYS, &what)?;
    let channels = channels(
        t.get("channels").ok_or_else(|| {
            format!("{what}channels: missing (three receiver channels [x, y, z])")
        })?,
        &what,
    )?;
    if let Some(c) =
        (1..3).find_map(|i| channels[..i].contains(&channels[i]).then_some(channels[i]))
    {
        return Err(format!("{what}channels: channel {c} is given twice"));
    }
    let gains = string(t, "gains", &what)?.map(|g| match GainSource::parse(g) {
        GainSource::File(p) => GainSource::File(resolve(base, &p.to_string_lossy())),
        named => named,
    });
    let coils = string(t, "coils", &what)?.map(|c| resolve(base, c));
    let hemisphere = string(t, "hemisphere", &what)?
        .map(|h| parse_hemisphere(h).map_err(|e| format!("{what}hemisphere: {e}")))
        .transpose()?;
    let tip_from_sensor_m = t
        .get("tip_from_sensor_m")
        .map(|v| crate::toml_shape::numbers::<3>(v, &format!("{what}tip_from_sensor_m")))
        .transpose()?;
    if let Some(tip) = tip_from_sensor_m {
        if !tip.iter().all(|x| x.is_finite()) {
            return Err(format!("{what}tip_from_sensor_m: must be finite"));
        }
        if Vector3::from(tip).norm() > 1.0 {
            return Err(format!(
                "{what}tip_from_sensor_m: {tip:?} is over 1 m from the sensor (metres, not millimetres)"
            ));
        }
    }
    let role = match string(t, "role", &what)? {
        None => None,
        Some("reference") => Some(SensorRole::Reference),
        Some("tool") => Some(SensorRole::Tool),
        Some("sensor") => Some(SensorRole::Sensor),
        Some(other) => {
            return Err(format!(
                "{what}role: {other:?} is not a role (reference, tool or sensor)"
            ));
        }
    };
    let kind = string(t, "kind", &what)?.map(str::to_string);
    if kind.as_ref().is_some_and(|k| k.len() > 64) {
        return Err(format!("{what}kind: longer than 64 bytes"));
    }
    let workspace = t
        .get("workspace")
        .map(|v| workspace(v, &what))
        .transpose()?;
    let config = SensorConfig {
        name,
        channels,
        gains,
        coils,
        hemisphere,
        tip_from_sensor_m,
        // Settled once the reference is known.
        role: SensorRole::Sensor,
        kind,
        workspace,
    };
    Ok((config, role))
}
