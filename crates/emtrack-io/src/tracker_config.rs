//! Tracker configuration files (docs/reference.md §4.12): TOML naming the sensors of
//! one tracker — each sensor's receiver channels, its own calibration and hemisphere,
//! a tool's tip — and the reference sensor the tools are reported against.
//!
//! ```toml
//! reference = "Reference"
//!
//! [[sensor]]
//! name = "Stylus"
//! channels = [0, 1, 2]
//! gains = "stylus-cal.toml"          # a named set or a calibration file (§4.3)
//! hemisphere = "+x"
//! tip_from_sensor_m = [0.0, 0.0, 0.12]
//!
//! [[sensor]]
//! name = "Reference"
//! channels = [3, 4, 5]
//! coils = "reference-coils.toml"     # a coil file (§4.4)
//! ```
//!
//! Paths are relative to the configuration file. Every problem is an error naming the
//! file, the key (`sensor[1].channels`) and the reason: unknown keys, duplicate names,
//! a channel used twice, a reference that is not a sensor, a name that is not an
//! OpenIGTLink/PLUS frame name or whose device names exceed 20 bytes
//! ([`emtrack_core::device_name`]).

use std::path::{Path, PathBuf};

use emtrack_core::device_name::{TIP_SUFFIX, TRACKER_FRAME};
use emtrack_core::nalgebra::{Isometry3, Vector3};
use emtrack_core::solver::Workspace;
use emtrack_core::{CoilModel, GainMatrix, HemisphereMode, Tool};

use crate::{CalibrationError, CalibrationFile, CoilsError, GainSource};

mod keys;
use keys::{TOP_KEYS, sensor, string, unknown_keys};

/// The largest channel number (captures have at most 1024 channels, §4.7).
pub const MAX_CHANNEL: usize = 1023;

/// The name of the lab frame of `lab_from_tracker` (reserved as a sensor name).
pub const LAB_FRAME: &str = "Lab";

/// What a sensor is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SensorRole {
    /// The reference sensor (the top-level `reference`).
    Reference,
    /// A tool (a stylus, a needle), with or without a calibrated tip.
    Tool,
    /// A plain sensor.
    Sensor,
}

/// One sensor of a configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorConfig {
    /// Its name (a PLUS frame name: `Stylus`).
    pub name: String,
    /// Capture channels of its receiver axes x, y, z.
    pub channels: [usize; 3],
    /// Its gains (a named set, or a calibration file resolved against the
    /// configuration's directory); `None`: the command line's `--gains`.
    pub gains: Option<GainSource>,
    /// Its coil file (resolved), if it has a characterized model.
    pub coils: Option<PathBuf>,
    /// Its hemisphere; `None`: the command line's `--hemisphere`.
    pub hemisphere: Option<HemisphereMode>,
    /// The tip in its frame, metres (a tool).
    pub tip_from_sensor_m: Option<[f64; 3]>,
    /// What it is for (`role`, or derived: the reference, a tool if it has a tip, else
    /// a sensor).
    pub role: SensorRole,
    /// A free description (`kind = "stylus"`), if any.
    pub kind: Option<String>,
    /// Its calibrated workspace (`[sensor.workspace]`), if given here.
    pub workspace: Option<Workspace>,
}

/// A parsed, validated tracker configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerConfig {
    /// The sensors, in file order.
    pub sensors: Vec<SensorConfig>,
    /// The reference sensor's name, if any.
    pub reference: Option<String>,
    /// `LabToTracker`'s inverse: the tracker frame in the lab frame, if given.
    pub lab_from_tracker: Option<Isometry3<f64>>,
}

/// A sensor's calibration, loaded ([`SensorConfig::load_calibration`]).
#[derive(Debug, Clone)]
pub struct SensorCalibration {
    /// The gains (a coil file's when it has one, as `--coils` does).
    pub gains: GainMatrix,
    /// `receiver_phase_deg`, `transmitter_phase_deg` of the calibration file, if any.
    pub phases_deg: Option<[[f64; 3]; 2]>,
    /// The characterized model, if the sensor has a coil file.
    pub coils: Option<CoilModel>,
    /// The workspace: the sensor's own `[sensor.workspace]`, else its coil file's.
    pub workspace: Option<Workspace>,
}

/// Why a tracker configuration could not be used.
#[derive(Debug, thiserror::Error)]
pub enum TrackerConfigError {
    /// It could not be read.
    #[error("{path}: {error}")]
    Io {
        /// File.
        path: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// Not TOML, or a key is wrong.
    #[error("{path}: {message}")]
    Invalid {
        /// File.
        path: String,
        /// The key and what is wrong with it.
        message: String,
    },
    /// A sensor's calibration file.
    #[error("sensor {sensor}: gains {error}")]
    Calibration {
        /// The sensor's name.
        sensor: String,
        /// The error, with its file.
        error: CalibrationError,
    },
    /// A sensor's coil file.
    #[error("sensor {sensor}: coils {error}")]
    Coils {
        /// The sensor's name.
        sensor: String,
        /// The error, with its file.
        error: CoilsError,
    },
}

impl TrackerConfig {
    /// Parses and validates the text of a configuration; `name` appears in errors and
    /// relative paths are resolved against `base` (the file's directory).
    pub fn from_toml_str(text: &str, name: &str, base: &Path) -> Result<Self, TrackerConfigError> {
        let invalid = |message: String| TrackerConfigError::Invalid {
            path: name.to_string(),
            message,
        };
        let t: toml::Table = toml::from_str(text)
            .map_err(|e| invalid(e.to_string().trim_end().replace('\n', "\n    ")))?;
        Self::from_table(&t, base).map_err(invalid)
    }

    fn from_table(t: &toml::Table, base: &Path) -> Result<Self, String> {
        unknown_keys(t, &TOP_KEYS, "")?;
        let reference = string(t, "reference", "")?.map(str::to_string);
        let lab_from_tracker = match t.get("lab_from_tracker") {
            None => None,
            Some(toml::Value::Table(f)) => Some(crate::stage::frame(f, "lab_from_tracker")?),
            Some(v) => {
                return Err(format!(
                    "lab_from_tracker: expected a table {{ position_m = [..], quat_wxyz = [..] }}, found {}",
                    v.type_str()
                ));
            }
        };
        let list = match t.get("sensor") {
            Some(toml::Value::Array(a)) if !a.is_empty() => a,
            Some(toml::Value::Array(_)) | None => {
                return Err("no sensor: give one [[sensor]] table per sensor".into());
            }
            Some(v) => {
                return Err(format!(
                    "sensor: expected [[sensor]] tables, found {}",
                    v.type_str()
                ));
            }
        };
        let mut sensors: Vec<SensorConfig> = Vec::with_capacity(list.len());
        let mut roles = Vec::with_capacity(list.len());
        for (i, v) in list.iter().enumerate() {
            let (s, role) = sensor(v, i, base)?;
            roles.push(role);
            let what = format!("sensor[{i}] ({}): ", s.name);
            let reserved = [TRACKER_FRAME]
                .into_iter()
                .chain(lab_from_tracker.map(|_| LAB_FRAME));
            if let Some(r) = reserved.into_iter().find(|r| *r == s.name) {
                return Err(format!(
                    "{what}name: {r:?} is the name of a frame of its own"
                ));
            }
            for (j, o) in sensors.iter().enumerate() {
                if o.name == s.name {
                    return Err(format!(
                        "{what}name: {:?} is also sensor[{j}]'s name",
                        s.name
                    ));
                }
                if let Some(c) = s.channels.iter().find(|c| o.channels.contains(c)) {
                    return Err(format!(
                        "{what}channels: channel {c} is already sensor[{j}] ({})'s",
                        o.name
                    ));
                }
                for (a, b) in [(&s, o), (o, &s)] {
                    if a.tip_from_sensor_m.is_some() && format!("{}{TIP_SUFFIX}", a.name) == b.name
                    {
                        return Err(format!(
                            "{what}name: {:?} is also the tip frame of tool {:?}",
                            b.name, a.name
                        ));
                    }
                }
            }
            sensors.push(s);
        }
        if let Some(r) = &reference
            && !sensors.iter().any(|s| &s.name == r)
        {
            let names: Vec<&str> = sensors.iter().map(|s| s.name.as_str()).collect();
            return Err(format!(
                "reference: {r:?} is not a sensor (sensors: {})",
                names.join(", ")
            ));
        }
        for (i, (s, role)) in sensors.iter_mut().zip(roles).enumerate() {
            let what = format!("sensor[{i}] ({}): ", s.name);
            let is_reference = reference.as_deref() == Some(s.name.as_str());
            s.role = match (role, is_reference) {
                (None | Some(SensorRole::Reference), true) => SensorRole::Reference,
                (Some(r), true) => {
                    return Err(format!(
                        "{what}role: {:?}, but it is the top-level reference (role = \"reference\" or no role)",
                        if r == SensorRole::Tool {
                            "tool"
                        } else {
                            "sensor"
                        }
                    ));
                }
                (Some(SensorRole::Reference), false) => {
                    return Err(format!(
                        "{what}role: \"reference\", but the top-level reference is {}",
                        reference.as_deref().map_or_else(
                            || "not given (add reference = NAME)".to_string(),
                            |r| format!("{r:?}")
                        )
                    ));
                }
                (Some(r), false) => r,
                (None, false) if s.tip_from_sensor_m.is_some() => SensorRole::Tool,
                (None, false) => SensorRole::Sensor,
            };
            // Every device name it will stream, checked now (PLUS naming, 20 bytes).
            s.tool(reference.as_deref())
                .map_err(|e| format!("{what}name {:?}: {e}", s.name))?;
        }
        Ok(Self {
            sensors,
            reference,
            lab_from_tracker,
        })
    }

    /// Reads and validates a configuration file (at most 16 MiB).
    pub fn load(path: &Path) -> Result<Self, TrackerConfigError> {
        let name = path.display().to_string();
        let text =
            crate::text_file::read_text_file(path).map_err(|error| TrackerConfigError::Io {
                path: name.clone(),
                error,
            })?;
        let base = path.parent().unwrap_or(Path::new(""));
        Self::from_toml_str(&text, &name, base)
    }

    /// The reference sensor's index, if there is one.
    pub fn reference_index(&self) -> Option<usize> {
        let r = self.reference.as_deref()?;
        self.sensors.iter().position(|s| s.name == r)
    }

    /// Every sensor as a [`Tool`] (its transforms' names, its tip), in order.
    pub fn tools(&self) -> Vec<Tool> {
        self.sensors
            .iter()
            .map(|s| {
                s.tool(self.reference.as_deref())
                    .expect("the names were checked when the file was read")
            })
            .collect()
    }

    /// The number of capture channels the sensors need (the largest channel + 1).
    pub fn channels_needed(&self) -> usize {
        self.sensors
            .iter()
            .flat_map(|s| s.channels)
            .max()
            .map_or(0, |c| c + 1)
    }
}

impl SensorCalibration {
    /// A tracker for this sensor: its gains and `hemisphere`, its coil model and (with
    /// a model) its workspace, as `--gains`/`--coils` build one; set the method, noise
    /// and distortion threshold with `Tracker::with_*`.
    pub fn tracker(&self, hemisphere: HemisphereMode) -> emtrack_core::Tracker {
        let tracker = emtrack_core::Tracker::new(self.gains, hemisphere);
        match (&self.coils, self.workspace) {
            (Some(m), Some(w)) => tracker.with_model(*m).with_workspace(w),
            (Some(m), None) => tracker.with_model(*m),
            (None, _) => tracker,
        }
    }

    /// The status rules of this sensor: the defaults with its workspace (which also
    /// applies to a dipole model, whose solve does not use it).
    pub fn status_rules(&self) -> emtrack_core::StatusRules {
        let rules = emtrack_core::StatusRules::default();
        match self.workspace {
            Some(w) => rules.with_workspace(w),
            None => rules,
        }
    }
}

impl SensorConfig {
    /// The sensor as a [`Tool`] relative to `reference`.
    pub fn tool(&self, reference: Option<&str>) -> Result<Tool, emtrack_core::NameError> {
        Tool::new(
            &self.name,
            reference,
            self.tip_from_sensor_m.map(Vector3::from),
        )
    }

    /// Loads its calibration: the gains (`default_gains` when the sensor gives none),
    /// their phases, the coil model and the workspace.
    pub fn load_calibration(
        &self,
        default_gains: &GainSource,
    ) -> Result<SensorCalibration, TrackerConfigError> {
        let source = self.gains.as_ref().unwrap_or(default_gains);
        let calibration_error = |error| TrackerConfigError::Calibration {
            sensor: self.name.clone(),
            error,
        };
        let (mut gains, phases_deg) = match source {
            GainSource::File(p) => {
                let gains = source.load().map_err(calibration_error)?;
                let file = CalibrationFile::load(p).map_err(calibration_error)?;
                let name = p.display().to_string();
                (gains, file.phases_deg(&name).map_err(calibration_error)?)
            }
            GainSource::Named(_) => (source.load().map_err(calibration_error)?, None),
        };
        let coils_error = |error| TrackerConfigError::Coils {
            sensor: self.name.clone(),
            error,
        };
        let (coils, coil_workspace) = match &self.coils {
            Some(path) => {
                let model = crate::load_coils(path).map_err(coils_error)?;
                let name = path.display().to_string();
                let text = crate::text_file::read_text_file(path).map_err(|error| {
                    coils_error(CoilsError::Io {
                        path: name.clone(),
                        error,
                    })
                })?;
                let section =
                    crate::stage::stage_from_toml_str(&text, &name).map_err(|message| {
                        coils_error(CoilsError::Format {
                            path: name.clone(),
                            message,
                        })
                    })?;
                gains = *model.gains();
                (Some(model), section.and_then(|s| s.workspace))
            }
            None => (None, None),
        };
        Ok(SensorCalibration {
            gains,
            phases_deg,
            coils,
            workspace: self.workspace.or(coil_workspace),
        })
    }
}
