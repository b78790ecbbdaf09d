//! The tools demo (`serve --demo tools`): a stylus pivoting about its tip and a static
//! reference sensor ([`PivotMotion`]), simulated as the figure-eight demo is — each
//! sensor's signal matrix of its true pose, plus measurement noise — then tracked,
//! classified, filtered per sensor (`--filter`, the capture pipeline's rules: only an
//! OK pose is filtered, anything else passes through and restarts that sensor's
//! filter; [`crate::TrackingStage`]) and turned into PLUS's transforms: exactly
//! `StylusToTracker`, `StylusToReference`, `StylusTipToReference` and
//! `ReferenceToTracker` per frame.

use emtrack_core::nalgebra::{Matrix3, Vector3};
use emtrack_core::pivot_motion::{PivotMotion, pivot_trajectory};
use emtrack_core::tool::{SensorSample, Tool, pose_of};
use emtrack_core::{
    FilterConfig, GainMatrix, PoseFilter, SensorStatus, StatusRules, Tracker, classify,
    signal_matrix,
};

use crate::igtl::FrameTransform;
use crate::stage::filter_or_reset;
use crate::tools::{ToolSet, sample_of};

/// The demo's sensor names, in order.
pub const TOOLS_DEMO_SENSORS: [&str; 2] = ["Stylus", "Reference"];

/// One frame of the demo.
#[derive(Debug, Clone)]
pub struct ToolsFrame {
    /// The frame's time on the trajectory, seconds.
    pub t_s: f64,
    /// Per sensor ([`TOOLS_DEMO_SENSORS`]): its pose and status.
    pub samples: Vec<SensorSample>,
    /// Per sensor: why it has no pose, or what is wrong with it (empty when OK).
    pub details: Vec<String>,
    /// The transforms to stream.
    pub transforms: Vec<FrameTransform>,
}

impl ToolsFrame {
    /// Each sensor's name, status and detail, for [`crate::StatusWatch::changes`].
    pub fn statuses(&self) -> impl Iterator<Item = (&str, Option<SensorStatus>, &str)> {
        TOOLS_DEMO_SENSORS
            .iter()
            .zip(&self.samples)
            .zip(&self.details)
            .map(|((n, s), d)| (*n, Some(s.status), d.as_str()))
    }
}

/// The demo's tools: the stylus (sensor 0, with its tip) relative to the reference
/// (sensor 1), and the reference.
pub fn tools_demo_tool_set(motion: &PivotMotion) -> ToolSet {
    let [stylus, reference] = TOOLS_DEMO_SENSORS;
    let tip = Some(motion.tip_from_sensor_m);
    ToolSet::new(
        vec![
            Tool::new(stylus, Some(reference), tip).expect("a valid name"),
            Tool::new(reference, Some(reference), None).expect("a valid name"),
        ],
        Some(1),
    )
    .expect("two tools")
}

/// The demo's source: frame `k` at `t = k·dt`.
pub struct ToolsDemo {
    motion: PivotMotion,
    hardware: GainMatrix,
    trackers: [Tracker; 2],
    /// Each sensor's pose filter (transmitter frame, before the tools).
    filters: [PoseFilter; 2],
    tools: ToolSet,
    dt_s: f64,
    k: u64,
}

impl ToolsDemo {
    /// The demo of `motion` on `hardware` (the simulated gains), tracked with
    /// `tracker`, one frame every `dt_s` seconds of the trajectory.
    pub fn new(motion: PivotMotion, hardware: GainMatrix, tracker: Tracker, dt_s: f64) -> Self {
        let tools = tools_demo_tool_set(&motion);
        Self {
            motion,
            hardware,
            trackers: [tracker.clone(), tracker],
            filters: [FilterConfig::default(); 2].map(PoseFilter::new),
            tools,
            dt_s,
            k: 0,
        }
    }

    /// The same demo with a pose filter per sensor (each its own state), run at each
    /// frame's time on the solved pose in the transmitter frame, after the
    /// classification and before the tools: an OK pose is filtered; an error or
    /// another status passes through unfiltered and restarts the sensor's filter, as in
    /// the capture pipeline ([`crate::TrackingStage::with_filter`]).
    pub fn with_filter(mut self, config: FilterConfig) -> Self {
        self.filters = [config; 2].map(PoseFilter::new);
        self
    }

    /// The device names of every frame (`StylusToTracker`, …).
    pub fn device_names(&self) -> Vec<String> {
        self.tools.device_names()
    }

    /// The tip offset of the stylus (what pivot calibration would find).
    pub fn tip_from_sensor_m(&self) -> Vector3<f64> {
        self.motion.tip_from_sensor_m
    }

    /// The next frame: each sensor's signal matrix through `measure` (which returns the
    /// measured matrix and the σ of its noise per element), tracked and classified.
    pub fn next_frame(
        &mut self,
        mut measure: impl FnMut(&Matrix3<f64>) -> (Matrix3<f64>, f64),
    ) -> ToolsFrame {
        let t_s = self.k as f64 * self.dt_s;
        self.k += 1;
        let truth = pivot_trajectory(&self.motion, t_s);
        let poses = [truth.tracker_from_stylus, truth.tracker_from_reference].map(|x| pose_of(&x));
        let mut samples = Vec::with_capacity(2);
        let mut details = Vec::with_capacity(2);
        for ((tracker, filter), pose) in self.trackers.iter_mut().zip(&mut self.filters).zip(&poses)
        {
            let (s, sigma) = measure(&signal_matrix(&self.hardware, pose));
            let result = tracker.solve(&s);
            let rules = StatusRules::for_tracker(tracker).with_noise_sigma(sigma);
            let mut reading = classify(&s, tracker.gains(), &result, &rules);
            if filter.is_active()
                && let Ok(filtered) = filter_or_reset(filter, t_s, result, Some(reading.status))
                && reading.status == SensorStatus::Ok
            {
                reading.pose = Some(filtered.pose);
            }
            details.push(match (&result, reading.status) {
                (Err(e), _) => e.to_string(),
                (Ok(_), SensorStatus::Ok) => String::new(),
                (Ok(_), status) => status.name().to_string(),
            });
            samples.push(sample_of(reading.pose.as_ref(), Some(reading.status)));
        }
        let transforms = self.tools.transforms(&samples);
        ToolsFrame {
            t_s,
            samples,
            details,
            transforms,
        }
    }
}

impl ToolsDemo {
    /// Streams the demo until `stream` is done: each frame's transforms, and a
    /// `STATUS` for every sensor whose status changed, at the frame's due time.
    pub fn stream(
        &mut self,
        stream: &mut crate::PoseStream,
        mut measure: impl FnMut(&Matrix3<f64>) -> (Matrix3<f64>, f64),
    ) -> Result<(), crate::StreamError> {
        while !stream.done() {
            let frame = self.next_frame(&mut measure);
            let Some(t_s) = stream.due(None) else { break };
            let changes = stream.statuses().changes(frame.statuses());
            stream.publish_frame_with_status(&frame.transforms, &changes, t_s)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use emtrack_core::{FilterKind, HemisphereMode};
    use emtrack_dsp::Gaussian;

    /// The reference sensor's (static) positions over `frames` frames of the demo at
    /// 166.7 frames/s with 0.1 % noise per matrix element, through `filter`; frame
    /// `blank` (if any) is measured as an all-zero matrix (MISSING).
    fn reference_positions(
        filter: FilterConfig,
        frames: usize,
        blank: Option<usize>,
    ) -> Vec<Option<Vector3<f64>>> {
        let motion = PivotMotion::demo();
        let gains = GainMatrix::paper_simulation();
        let tracker = Tracker::new(gains, HemisphereMode::default());
        let mut demo = ToolsDemo::new(motion, gains, tracker, 0.006).with_filter(filter);
        let mut rng = Gaussian::new(3);
        (0..frames)
            .map(|k| {
                let f = demo.next_frame(|s| {
                    if blank == Some(k) {
                        return (Matrix3::zeros(), 0.0);
                    }
                    let sigma = 1e-3 * s.amax();
                    (s.map(|v| v + sigma * rng.normal()), sigma)
                });
                f.samples[1]
                    .tracker_from_sensor
                    .map(|x| x.translation.vector)
            })
            .collect()
    }

    fn jitter_m(p: &[Option<Vector3<f64>>]) -> f64 {
        let p: Vec<Vector3<f64>> = p.iter().flatten().copied().collect();
        let mean = p.iter().sum::<Vector3<f64>>() / p.len() as f64;
        (p.iter().map(|x| (x - mean).norm_squared()).sum::<f64>() / p.len() as f64).sqrt()
    }

    /// `serve --demo tools --filter kalman|adaptive`: each sensor filtered as in the
    /// capture pipeline, so the static reference's jitter drops, the noise being the
    /// same draws in every run (measured: 0.376 mm unfiltered, 0.135 mm Kalman, 0.215
    /// mm adaptive; the demo's closed-form solver gives the Kalman filter no per-pose
    /// covariance, so it takes its 0.1 mm default and trusts the 0.4 mm measurements
    /// more than the refined solver's covariance would make it).
    #[test]
    fn filtered_tools_demo_has_lower_static_jitter_than_unfiltered() {
        let none = jitter_m(&reference_positions(FilterConfig::default(), 400, None)[100..]);
        let kalman = FilterConfig {
            kind: FilterKind::kalman(),
            predict_s: 0.0,
        };
        let adaptive = FilterConfig {
            kind: FilterKind::ADAPTIVE,
            predict_s: 0.0,
        };
        let k = jitter_m(&reference_positions(kalman, 400, None)[100..]);
        let a = jitter_m(&reference_positions(adaptive, 400, None)[100..]);
        eprintln!("reference jitter: none {none:.3e} m, kalman {k:.3e} m, adaptive {a:.3e} m");
        assert!(none > 0.0);
        assert!(k * 2.5 <= none, "kalman {k} vs none {none}");
        assert!(a < none, "adaptive {a} vs none {none}");
    }

    /// A frame that is not OK (here MISSING: no signal) passes through without a pose
    /// and restarts the filter: the next pose is the measurement itself, as the
    /// capture pipeline's restart passes it through.
    #[test]
    fn a_missing_frame_restarts_the_tools_demos_filter() {
        let kalman = FilterConfig {
            kind: FilterKind::kalman(),
            predict_s: 0.0,
        };
        let filtered = reference_positions(kalman, 60, Some(50));
        let raw = reference_positions(FilterConfig::default(), 60, Some(50));
        assert!(filtered[50].is_none() && raw[50].is_none());
        // Filtered before the gap (not the measurement), the measurement right after.
        assert!((filtered[49].unwrap() - raw[49].unwrap()).norm() > 1e-9);
        assert!((filtered[51].unwrap() - raw[51].unwrap()).norm() < 1e-12);
    }

    #[test]
    fn the_tip_relative_to_the_reference_stays_on_the_pivot() {
        let motion = PivotMotion::demo();
        let gains = GainMatrix::paper_simulation();
        let tracker = Tracker::new(gains, HemisphereMode::default());
        let mut demo = ToolsDemo::new(motion, gains, tracker, 0.02);
        // The pivot in the reference frame, by hand.
        let pivot = motion
            .tracker_from_reference
            .inverse_transform_point(&motion.pivot_m.into());
        for _ in 0..200 {
            let f = demo.next_frame(|s| (*s, 0.0));
            let names: Vec<&str> = f.transforms.iter().map(|t| t.device.as_str()).collect();
            assert_eq!(
                names,
                [
                    "StylusToTracker",
                    "StylusToReference",
                    "StylusTipToReference",
                    "ReferenceToTracker"
                ]
            );
            assert!(f.transforms.iter().all(|t| t.status == SensorStatus::Ok));
            let tip = f.transforms[2].pose.unwrap().position_m;
            assert!((tip - pivot.coords).norm() < 1e-9, "t = {}: {tip}", f.t_s);
        }
    }
}
