//! The tracking stage: one [`Tracker`] per sensor.
//!
//! A sensor is three receiver coils on three input channels (any channel map) with its
//! own calibration (gains or a characterized coil model), hemisphere, workspace, output
//! frame and channel phases. A capture frame gives one signal matrix per sensor (the
//! demodulator picks each sensor's three receiver channels), and the stage one
//! [`SensorPose`] per sensor: the pose in the sensor's output frame, or why there is
//! none. A sensor without a name is the single unnamed sensor of the command line
//! (its records carry no `"sensor"` key).
//!
//! Each sensor has its own pose filter ([`emtrack_core::filter`], `--filter`), run in
//! the transmitter frame after the solver and the classification and before the
//! output frame. Only a valid pose with status OK (or unclassified) is filtered; an
//! error, a `MISSING`, `OUT_OF_VOLUME` or `DISTORTED` frame passes through as it is and
//! resets the sensor's filter, so a filter never turns a bad frame into a valid-looking
//! record nor carries it into the next ones. Records without a time (matrix files) are
//! taken as consecutive frames [`DEFAULT_RECORD_PERIOD_S`] apart.

use std::sync::Arc;

use emtrack_core::nalgebra::Matrix3;
use emtrack_core::{
    ColumnsError, FilterConfig, PoseColumns, PoseFilter, SensorStatus, SolveError, Solved,
    StatusRules, Tracker, classify,
};
use emtrack_dsp::PhaseCorrection;

pub use crate::sensor_pose::SensorPose;
use crate::source::capture::Frame;
use crate::tools::ToolSet;
use crate::{FrameOut, StreamError};

/// One sensor of the tracker: what the stage needs to track it.
#[derive(Debug, Clone)]
pub struct SensorSpec {
    /// The sensor's name in records (`"sensor"`) and OpenIGTLink device names; `None`:
    /// the single unnamed sensor (records without `"sensor"`).
    pub name: Option<String>,
    /// Input channels of receiver x, y, z.
    pub receiver_channels: [usize; 3],
    /// The sensor's tracker (gains or coil model, hemisphere, method, workspace).
    pub tracker: Tracker,
    /// Its output frame (and the polynomial correction of its coil file).
    pub frame_out: FrameOut,
    /// Phase offsets of its receiver channels and of the transmitter slots
    /// (`calibrate phase`).
    pub phase: PhaseCorrection,
    /// How to classify its frames (OK, MISSING, OUT_OF_VOLUME, DISTORTED,
    /// [`emtrack_core::status`]); `None`: not classified (records without `"status"`,
    /// the command line's single sensor).
    pub rules: Option<StatusRules>,
}

impl SensorSpec {
    /// An unnamed sensor on channels 0, 1, 2, in the transmitter frame, without phase
    /// correction.
    pub fn new(tracker: Tracker) -> Self {
        Self {
            name: None,
            receiver_channels: [0, 1, 2],
            tracker,
            frame_out: FrameOut::default(),
            phase: PhaseCorrection::default(),
            rules: None,
        }
    }

    /// The same sensor, its frames classified by `rules`.
    pub fn with_status_rules(mut self, rules: StatusRules) -> Self {
        self.rules = Some(rules);
        self
    }

    /// The same sensor with a name.
    pub fn named(mut self, name: impl Into<String>) -> Self {
        self.name = Some(name.into());
        self
    }

    /// The same sensor on other receiver channels (x, y, z).
    pub fn on_channels(mut self, receiver_channels: [usize; 3]) -> Self {
        self.receiver_channels = receiver_channels;
        self
    }

    /// The same sensor with an output frame.
    pub fn with_frame_out(mut self, frame_out: FrameOut) -> Self {
        self.frame_out = frame_out;
        self
    }

    /// The same sensor with a phase correction.
    pub fn with_phase(mut self, phase: PhaseCorrection) -> Self {
        self.phase = phase;
        self
    }
}

/// Time between records that carry no time of their own (signal-matrix files): the
/// default TDM frame, 3 slots of 200 samples at 100 kHz = 6 ms.
pub const DEFAULT_RECORD_PERIOD_S: f64 = 0.006;

/// A sensor of a running stage: its spec and what is derived from it once.
#[derive(Debug, Clone)]
struct Sensor {
    spec: SensorSpec,
    name: Option<Arc<str>>,
    filter: PoseFilter,
    /// Records filtered without a time (their clock: `records × record_period_s`).
    untimed: u64,
}

impl Sensor {
    fn new(spec: SensorSpec) -> Self {
        Self {
            name: spec.name.as_deref().map(Arc::from),
            spec,
            filter: PoseFilter::new(FilterConfig::default()),
            untimed: 0,
        }
    }
}

/// Runs a sensor's filter on a result at `t_s` (`None`: the next untimed record, its
/// count in `untimed`): a valid pose with status OK or none is filtered; anything else
/// resets the filter and passes through.
fn run_filter(
    filter: &mut PoseFilter,
    untimed: &mut u64,
    solved: Result<Solved, SolveError>,
    status: Option<SensorStatus>,
    t_s: Option<f64>,
    record_period_s: f64,
) -> Result<Solved, SolveError> {
    if !filter.is_active() {
        return solved;
    }
    let t_s = t_s.unwrap_or_else(|| {
        *untimed += 1;
        *untimed as f64 * record_period_s
    });
    filter_or_reset(filter, t_s, solved, status)
}

/// The filtering rule of every path (the capture pipeline, the tools demo): a valid
/// pose with status OK or none is filtered at `t_s`; anything else resets the filter
/// and passes through.
pub(crate) fn filter_or_reset(
    filter: &mut PoseFilter,
    t_s: f64,
    solved: Result<Solved, SolveError>,
    status: Option<SensorStatus>,
) -> Result<Solved, SolveError> {
    match (&solved, status) {
        (Ok(s), None | Some(SensorStatus::Ok)) => Ok(filter.update(t_s, s)),
        _ => {
            filter.reset();
            solved
        }
    }
}

/// The tracking stage: one tracker per sensor, in the order of the specs, and
/// optionally the sensors as tools ([`ToolSet`]).
#[derive(Debug, Clone)]
pub struct TrackingStage {
    sensors: Vec<Sensor>,
    tools: Option<ToolSet>,
    record_period_s: f64,
}

impl TrackingStage {
    /// A stage for these sensors: at least one; names, when given, are unique and
    /// non-empty; at most one sensor is unnamed, and only when it is the only one; no
    /// input channel is shared between sensors or within one.
    pub fn new(sensors: Vec<SensorSpec>) -> Result<Self, StreamError> {
        if sensors.is_empty() {
            return Err(StreamError::Usage("the tracker has no sensor".into()));
        }
        let mut channels: Vec<(usize, String)> = Vec::new();
        for (k, s) in sensors.iter().enumerate() {
            let label = sensor_label(s.name.as_deref(), k);
            match &s.name {
                Some(n) if n.is_empty() => {
                    return Err(StreamError::Usage(format!(
                        "sensor {}: an empty name",
                        k + 1
                    )));
                }
                None if sensors.len() > 1 => {
                    return Err(StreamError::Usage(format!(
                        "{label}: several sensors need a name each"
                    )));
                }
                _ => {}
            }
            if let Some(n) = &s.name
                && sensors[..k].iter().any(|o| o.name.as_deref() == Some(n))
            {
                return Err(StreamError::Usage(format!("sensor {n:?} is named twice")));
            }
            for c in s.receiver_channels {
                if let Some((_, other)) = channels.iter().find(|(o, _)| *o == c) {
                    return Err(StreamError::Usage(format!(
                        "{label}: receiver channel {c} is also a receiver channel of {other}"
                    )));
                }
                channels.push((c, label.clone()));
            }
        }
        Ok(Self {
            sensors: sensors.into_iter().map(Sensor::new).collect(),
            tools: None,
            record_period_s: DEFAULT_RECORD_PERIOD_S,
        })
    }

    /// The same stage with a pose filter for every sensor (each its own state), records
    /// without a time taken `record_period_s` apart.
    pub fn with_filter(mut self, config: FilterConfig, record_period_s: f64) -> Self {
        for s in &mut self.sensors {
            s.filter = PoseFilter::new(config);
            s.untimed = 0;
        }
        self.record_period_s = record_period_s;
        self
    }

    /// Sensor `k`'s filter.
    pub fn filter(&self, k: usize) -> &PoseFilter {
        &self.sensors[k].filter
    }

    /// Resets sensor `k`'s filter (a frame without a pose, lost lock): the next pose
    /// restarts it.
    pub fn reset_filter(&mut self, k: usize) {
        self.sensors[k].filter.reset();
    }

    /// The same stage with its sensors as tools, `tools` having one tool per sensor
    /// in the same order: records get the tools' keys and frames their transforms.
    pub fn with_tools(mut self, tools: ToolSet) -> Result<Self, StreamError> {
        if tools.len() != self.len() {
            return Err(StreamError::Usage(format!(
                "{} tools for {} sensors",
                tools.len(),
                self.len()
            )));
        }
        self.tools = Some(tools);
        Ok(self)
    }

    /// The tools, if the stage has them.
    pub fn tools(&self) -> Option<&ToolSet> {
        self.tools.as_ref()
    }

    /// Completes a capture frame of this stage: with tools, each record's tool keys and
    /// the frame's transforms; with named sensors only, their `<Name>ToTracker`.
    pub fn finish_frame(&self, frame: &mut Frame) {
        match &self.tools {
            Some(tools) => tools.finish_frame(frame),
            None => frame.transforms = crate::pose_stream::tracker_transforms(frame),
        }
    }

    /// The stage of one unnamed sensor on channels 0, 1, 2 (`solve`, and `track`
    /// without a tracker configuration).
    pub fn single(spec: SensorSpec) -> Self {
        Self {
            sensors: vec![Sensor::new(spec)],
            tools: None,
            record_period_s: DEFAULT_RECORD_PERIOD_S,
        }
    }

    /// Sensors tracked.
    pub fn len(&self) -> usize {
        self.sensors.len()
    }

    /// Whether the stage has no sensor (never, once built).
    pub fn is_empty(&self) -> bool {
        self.sensors.is_empty()
    }

    /// The specs, in order.
    pub fn specs(&self) -> impl Iterator<Item = &SensorSpec> {
        self.sensors.iter().map(|s| &s.spec)
    }

    /// Sensor `k`'s spec.
    pub fn spec(&self, k: usize) -> &SensorSpec {
        &self.sensors[k].spec
    }

    /// Replaces sensor `k`'s phase correction.
    pub fn set_phase(&mut self, k: usize, phase: PhaseCorrection) {
        self.sensors[k].spec.phase = phase;
    }

    /// Sensor `k`'s name as records carry it.
    pub fn name(&self, k: usize) -> Option<&Arc<str>> {
        self.sensors[k].name.as_ref()
    }

    /// Every receiver channel of every sensor, in sensor order.
    pub fn receiver_channels(&self) -> Vec<usize> {
        self.sensors
            .iter()
            .flat_map(|s| s.spec.receiver_channels)
            .collect()
    }

    /// Tracks sensor `k` on its signal matrix `s`.
    pub fn solve(&mut self, k: usize, s: &Matrix3<f64>) -> SensorPose {
        self.solve_with_noise(k, s, None)
    }

    /// Tracks sensor `k` on its signal matrix `s` and, for a classified sensor,
    /// classifies the frame ([`emtrack_core::classify`], in the transmitter frame,
    /// before the output frame), `noise_sigma` being the measured noise of one
    /// element of `s` if known (a capture's, from its detection windows): a receiver
    /// row below 5σ is silent.
    pub fn solve_with_noise(
        &mut self,
        k: usize,
        s: &Matrix3<f64>,
        noise_sigma: Option<f64>,
    ) -> SensorPose {
        self.solve_at(k, s, noise_sigma, None)
    }

    /// [`Self::solve_with_noise`] for a matrix measured at `t_s` (the time the sensor's
    /// filter runs on; `None`: the next of records [`DEFAULT_RECORD_PERIOD_S`] apart).
    pub fn solve_at(
        &mut self,
        k: usize,
        s: &Matrix3<f64>,
        noise_sigma: Option<f64>,
        t_s: Option<f64>,
    ) -> SensorPose {
        let period = self.record_period_s;
        let sensor = &mut self.sensors[k];
        let raw = sensor.spec.tracker.solve(s);
        let (status, silent_channels) = match &sensor.spec.rules {
            None => (None, Vec::new()),
            Some(rules) => {
                let rules = noise_sigma.map_or(*rules, |n| rules.with_noise_sigma(n));
                let reading = classify(s, sensor.spec.tracker.gains(), &raw, &rules);
                let silent = sensor
                    .spec
                    .receiver_channels
                    .iter()
                    .zip(reading.silent_rows)
                    .filter_map(|(c, silent)| silent.then_some(*c))
                    .collect();
                (Some(reading.status), silent)
            }
        };
        let raw = run_filter(
            &mut sensor.filter,
            &mut sensor.untimed,
            raw,
            status,
            t_s,
            period,
        );
        let solved = raw.map(|solved| sensor.spec.frame_out.solved(&solved));
        SensorPose {
            sensor: sensor.name.clone(),
            solved,
            status,
            silent_channels,
        }
    }

    /// Tracks sensor `k` through a batch of its signal matrices (the batched closed
    /// form, [`emtrack_core::Tracker::solve_batch`]): the same poses, in the same
    /// order, as [`Self::solve`] on each in turn (a classified sensor is solved and
    /// classified one matrix at a time; a filtered one is filtered in order).
    pub fn solve_batch(
        &mut self,
        k: usize,
        s: &[Matrix3<f64>],
        mut emit: impl FnMut(usize, SensorPose),
    ) {
        if self.sensors[k].spec.rules.is_some() {
            for (i, m) in s.iter().enumerate() {
                let pose = self.solve(k, m);
                emit(i, pose);
            }
            return;
        }
        let period = self.record_period_s;
        let sensor = &mut self.sensors[k];
        let Sensor {
            spec,
            name,
            filter,
            untimed,
        } = sensor;
        let frame_out = &spec.frame_out;
        spec.tracker.solve_batch(s, |i, solved| {
            let solved = run_filter(filter, untimed, solved, None, None, period);
            emit(
                i,
                SensorPose {
                    sensor: name.clone(),
                    solved: solved.map(|solved| frame_out.solved(&solved)),
                    status: None,
                    silent_channels: Vec::new(),
                },
            )
        });
    }

    /// [`Self::solve_batch`] of sensor `k` written into columns: record `i` of `s` into
    /// record `i` of `out` (its `solved` part: the status of a classified sensor is
    /// not stored), an error record as NaN with `on_error(i, error)`. A sensor that is
    /// neither classified nor filtered and reports in the transmitter frame (no
    /// correction, no output frame) is solved by
    /// [`Tracker::solve_batch_columns`] (the closed form vectorized end to end);
    /// otherwise record by record through [`Self::solve_batch`]. The same records,
    /// bit for bit, either way.
    pub fn solve_batch_columns(
        &mut self,
        k: usize,
        s: &[Matrix3<f64>],
        out: &mut PoseColumns<'_>,
        mut on_error: impl FnMut(usize, SolveError),
    ) -> Result<(), ColumnsError> {
        let sensor = &mut self.sensors[k];
        if sensor.spec.rules.is_none()
            && !sensor.filter.is_active()
            && sensor.spec.frame_out == FrameOut::default()
        {
            return sensor.spec.tracker.solve_batch_columns(s, out, on_error);
        }
        let records = out.records()?;
        if records != s.len() {
            return Err(ColumnsError::Records {
                records,
                inputs: s.len(),
            });
        }
        self.solve_batch(k, s, |i, pose| match pose.solved {
            Ok(solved) => out.set_solved(i, &solved),
            Err(e) => {
                out.set_error(i);
                on_error(i, e);
            }
        });
        Ok(())
    }

    /// Tracks every sensor, `s[k]` being sensor `k`'s signal matrix (`s` has one
    /// matrix per sensor).
    pub fn solve_all(&mut self, s: &[Matrix3<f64>]) -> Vec<SensorPose> {
        assert_eq!(s.len(), self.len(), "one signal matrix per sensor");
        s.iter()
            .enumerate()
            .map(|(k, s)| self.solve(k, s))
            .collect()
    }
}

/// `sensor "stylus"`, or `sensor 2` for an unnamed one.
pub(crate) fn sensor_label(name: Option<&str>, k: usize) -> String {
    match name {
        Some(n) => format!("sensor {n:?}"),
        None => format!("sensor {}", k + 1),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use emtrack_core::{EulerAngles, GainMatrix, HemisphereMode, Pose, SphericalPosition};

    fn tracker() -> Tracker {
        Tracker::new(GainMatrix::paper_simulation(), HemisphereMode::default())
    }

    #[test]
    fn sensors_must_be_named_and_distinct() {
        let one = SensorSpec::new(tracker());
        assert!(TrackingStage::new(vec![one.clone()]).is_ok());
        let e = TrackingStage::new(vec![one.clone(), one.clone().on_channels([3, 4, 5])])
            .unwrap_err()
            .to_string();
        assert!(e.contains("need a name each"), "{e}");
        let a = one.clone().named("a");
        let e = TrackingStage::new(vec![a.clone(), a.clone().on_channels([3, 4, 5])])
            .unwrap_err()
            .to_string();
        assert!(e.contains("named twice"), "{e}");
        let e = TrackingStage::new(vec![a.clone(), one.named("b").on_channels([2, 3, 4])])
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "sensor \"b\": receiver channel 2 is also a receiver channel of sensor \"a\""
        );
        assert!(TrackingStage::new(Vec::new()).is_err());
    }

    #[test]
    fn each_sensor_is_solved_with_its_own_tracker() {
        let pose = Pose::from_spherical_euler(
            SphericalPosition::from_degrees(0.3, 30.0, 20.0),
            EulerAngles::from_degrees(10.0, 30.0, 45.0),
        );
        let gains = GainMatrix::paper_simulation();
        let s = emtrack_core::signal_matrix(&gains, &pose);
        let mut stage = TrackingStage::new(vec![
            SensorSpec::new(tracker()).named("a"),
            SensorSpec::new(tracker()).named("b").on_channels([3, 4, 5]),
        ])
        .unwrap();
        let out = stage.solve_all(&[s, Matrix3::zeros()]);
        assert!((out[0].pose().unwrap().position_m - pose.position_m).norm() < 1e-9);
        assert_eq!(out[0].record().sensor.as_deref(), Some("a"));
        assert!(out[1].solved.is_err());
        assert_eq!(out[1].record().sensor.as_deref(), Some("b"));
        assert!(out[1].record().error.is_some());
    }
}
