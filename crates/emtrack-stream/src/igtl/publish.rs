//! Publishing: a pose, or a frame of several named transforms, encoded once and offered
//! to every client's queue without waiting for any of them.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::sync::mpsc::TrySendError;

use emtrack_core::{Pose, SensorStatus};
use emtrack_igtl::{Message, Status, Transform, encode};

/// The rotation sent for a transform without a pose.
const IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

use super::clients::Leave;
use super::{IgtlServer, Latest, PoseSink, Shared, lock, ticks_of, timestamp_of, transform_of};
use crate::StreamError;

/// One named transform of a frame (`StylusToTracker`, `StylusTipToReference`, …).
#[derive(Debug, Clone, PartialEq)]
pub struct FrameTransform {
    /// OpenIGTLink device name (1 to 20 bytes), PLUS's `<From>To<To>` convention.
    pub device: String,
    /// The pose (`None`: not known in this frame; the identity is sent).
    pub pose: Option<Pose>,
    /// Its status: a sensor's own, or for a transform that involves two sensors the
    /// worse of theirs ([`SensorStatus::combine`]). Header version 2 sends its
    /// [`SensorStatus::name`] as the `TransformStatus` metadata.
    pub status: SensorStatus,
}

impl FrameTransform {
    /// A valid transform.
    pub fn ok(device: impl Into<String>, pose: Pose) -> Self {
        Self {
            device: device.into(),
            pose: Some(pose),
            status: SensorStatus::Ok,
        }
    }

    /// A transform without a pose in this frame.
    pub fn missing(device: impl Into<String>, status: SensorStatus) -> Self {
        Self {
            device: device.into(),
            pose: None,
            status,
        }
    }
}

/// A sensor whose status changed in a frame: sent with the frame as a `STATUS`
/// message named after the sensor, code [`SensorStatus::igtl_status_code`], error name
/// [`SensorStatus::name`], and a message saying what happened.
#[derive(Debug, Clone, PartialEq)]
pub struct StatusChange {
    /// The sensor's name (the STATUS message's device name, 1 to 20 bytes).
    pub sensor: String,
    /// Its new status.
    pub status: SensorStatus,
    /// Why, in a few words (the record's `"error"`, say); may be empty.
    pub detail: String,
}

impl StatusChange {
    /// The STATUS content: `emtrack: sensor NAME: STATUS` and the detail, if any.
    pub fn message(&self) -> Status {
        let mut text = format!("emtrack: sensor {}: {}", self.sensor, self.status.name());
        if !self.detail.is_empty() {
            text.push_str(" (");
            text.push_str(&self.detail);
            text.push(')');
        }
        Status::new(self.status.igtl_status_code(), self.status.name(), &text)
    }
}

impl Shared {
    /// The frame's timestamp: `epoch + t_s`, strictly after the previous frame's (two
    /// frames within one clock tick, from an unpaced source stamped with the clock, get
    /// two stamps); records every transform as its device's latest.
    fn stamp_frame(&self, t_s: f64, transforms: &[FrameTransform]) -> emtrack_igtl::Timestamp {
        let mut latest = lock(&self.latest);
        let epoch = self.epoch_ticks.load(Ordering::Relaxed);
        let mut ticks = epoch.saturating_add(ticks_of(t_s));
        if let Some(prev) = latest.last_ticks {
            ticks = ticks.max(prev.saturating_add(1));
        }
        latest.last_ticks = Some(ticks);
        let stamp = timestamp_of(ticks);
        for t in transforms {
            let entry = Latest {
                device: t.device.clone(),
                pose: t.pose,
                status: t.status,
                stamp,
            };
            match latest.devices.iter_mut().find(|l| l.device == t.device) {
                Some(l) => *l = entry,
                None => latest.devices.push(entry),
            }
        }
        stamp
    }

    /// Offers the same bytes to every client; a full queue drops that client.
    fn broadcast(&self, messages: &[Arc<[u8]>]) {
        let mut full = Vec::new();
        {
            let clients = lock(&self.clients);
            for c in clients.iter() {
                for bytes in messages {
                    if let Err(TrySendError::Full(_)) = c.queue.try_send(Arc::clone(bytes)) {
                        full.push(c.id);
                        break;
                    }
                }
            }
        }
        for id in full {
            self.remove(id, Leave::QueueFull);
        }
    }
}

impl IgtlServer {
    /// Publishes a frame: one `TRANSFORM` per transform, in order, all with the frame's
    /// timestamp (`t_s`, stream time as for [`PoseSink::publish`]). In header version 2
    /// each carries its own `TransformStatus`; a transform without a pose goes out as
    /// the identity with its status. Header version 1 has no status, so there only the
    /// transforms whose status is OK (and that have a pose) are sent. Device names
    /// longer than 20 bytes are refused before anything is sent.
    pub fn publish_frame(
        &self,
        transforms: &[FrameTransform],
        t_s: f64,
    ) -> Result<(), StreamError> {
        self.publish_frame_with_status(transforms, &[], t_s)
    }

    /// [`IgtlServer::publish_frame`], followed by one `STATUS` per sensor whose status
    /// changed (`changes`), with the frame's timestamp, in every header version.
    pub fn publish_frame_with_status(
        &self,
        transforms: &[FrameTransform],
        changes: &[StatusChange],
        t_s: f64,
    ) -> Result<(), StreamError> {
        let names = transforms
            .iter()
            .map(|t| &t.device)
            .chain(changes.iter().map(|c| &c.sensor));
        for name in names {
            if name.is_empty() || name.len() > emtrack_igtl::DEVICE_NAME_SIZE {
                return Err(StreamError::Usage(format!(
                    "OpenIGTLink device name {name:?}: 1 to 20 bytes"
                )));
            }
        }
        let s = &self.shared;
        let stamp = s.stamp_frame(t_s, transforms);
        let version = s.config.header_version;
        let mut messages = Vec::with_capacity(transforms.len() + changes.len());
        let mut published = 0u64;
        for t in transforms {
            let transform = match (t.pose, t.status) {
                (Some(p), SensorStatus::Ok) => transform_of(&p),
                _ if version < 2 => continue,
                (Some(p), _) => transform_of(&p),
                (None, _) => Transform::from_rotation_translation(IDENTITY, [0.0; 3]),
            };
            let packet = s.packet(
                &t.device,
                Message::Transform(transform),
                stamp,
                version,
                t.status,
            );
            match encode(&packet) {
                Ok(b) => {
                    messages.push(Arc::<[u8]>::from(b));
                    published += 1;
                }
                Err(e) => s.log(format_args!("cannot encode {}: {e}", t.device)),
            }
        }
        for c in changes {
            let packet = s.packet(
                &c.sensor,
                Message::Status(c.message()),
                stamp,
                version,
                c.status,
            );
            match encode(&packet) {
                Ok(b) => messages.push(Arc::<[u8]>::from(b)),
                Err(e) => s.log(format_args!(
                    "cannot encode the status of {}: {e}",
                    c.sensor
                )),
            }
        }
        s.counters.published.fetch_add(published, Ordering::Relaxed);
        s.broadcast(&messages);
        Ok(())
    }
}

impl PoseSink for IgtlServer {
    /// One pose as the frame of one transform named after
    /// [`ServerConfig::device_name`](super::ServerConfig), status OK.
    fn publish(&self, pose: &Pose, t_s: f64) {
        let s = &self.shared;
        let device = &s.config.device_name;
        let frame = [FrameTransform::ok(device.clone(), *pose)];
        let stamp = s.stamp_frame(t_s, &frame);
        s.counters.published.fetch_add(1, Ordering::Relaxed);
        let packet = s.packet(
            device,
            Message::Transform(transform_of(pose)),
            stamp,
            s.config.header_version,
            SensorStatus::Ok,
        );
        match encode(&packet) {
            Ok(b) => s.broadcast(&[b.into()]),
            // The device name was checked at bind; nothing else can fail.
            Err(e) => s.log(format_args!("cannot encode pose: {e}")),
        }
    }
}
