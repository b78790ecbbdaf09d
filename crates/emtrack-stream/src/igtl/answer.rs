//! What goes on the wire: a pose as TRANSFORM and POSITION, our packets, and the
//! answers to GET_TRANS, GET_POSITION and GET_STATUS.

use std::sync::atomic::Ordering;

use emtrack_core::Pose;
use emtrack_igtl::{
    Message, MetadataEntry, Packet, Position, Status, Timestamp, Transform, status_code, type_names,
};

use emtrack_core::SensorStatus;

use super::{Shared, lock, timestamp_of};

/// The `TRANSFORM` of a pose: rotation `Pᵀ` (the attitude, sensor to transmitter) and
/// translation `1000·p` (millimetres).
///
/// # Reference
/// docs/reference.md §1 and §6; OpenIGTLink `transform.md` (column order, millimetres).
pub fn transform_of(pose: &Pose) -> Transform {
    let attitude = pose.transmitter_from_sensor();
    let m = attitude.matrix();
    let r = [
        [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
        [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
        [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
    ];
    let p = pose.position_m * 1000.0;
    Transform::from_rotation_translation(r, [p.x, p.y, p.z])
}

/// The `POSITION` of a pose: `1000·p` and the attitude quaternion `Pᵀ` in the
/// protocol's order `ox, oy, oz, w`.
///
/// # Reference
/// docs/reference.md §1; OpenIGTLink `position.md`.
pub fn position_of(pose: &Pose) -> Position {
    let [w, x, y, z] = pose.quat_wxyz();
    let p = pose.position_m * 1000.0;
    Position {
        position_mm: [p.x as f32, p.y as f32, p.z as f32],
        quaternion_xyzw: [x as f32, y as f32, z as f32, w as f32],
    }
}

impl Shared {
    pub(super) fn log(&self, text: std::fmt::Arguments<'_>) {
        crate::log_line!("emtrack: igtl: {text}");
    }

    /// A data packet of ours for `device` in header version `version`; in version 2 a
    /// TRANSFORM carries the metadata `TransformStatus` (PLUS's name and values).
    pub(super) fn packet(
        &self,
        device: &str,
        message: Message,
        stamp: Timestamp,
        version: u16,
        status: SensorStatus,
    ) -> Packet {
        let mut p = Packet::new(device, message)
            .with_version(version)
            .with_timestamp(stamp);
        if version >= 2 && matches!(p.message, Message::Transform(_)) {
            p.metadata = vec![MetadataEntry::text("TransformStatus", status.name())];
        }
        p
    }

    /// The answer to a query, per OpenIGTLink `query.md`: a message of the asked type
    /// with the query's device name; an empty device name asks for any device (the
    /// first one streamed); a null body when there is no such data (a device never
    /// streamed, or without a pose in the latest frame).
    pub(super) fn answer(&self, query: &Packet) -> Option<Packet> {
        let latest = lock(&self.latest);
        let name = query.device_name.as_str();
        let found = if name.is_empty() {
            latest.devices.first()
        } else {
            latest.devices.iter().find(|l| l.device == name)
        };
        let ours = name.is_empty() || name == self.config.device_name || found.is_some();
        // The device named in the reply.
        let device = match (found, ours) {
            (Some(l), _) => l.device.clone(),
            (None, true) => self.config.device_name.clone(),
            (None, false) => name.to_string(),
        };
        let with_pose = found.and_then(|l| Some((l.pose?, l.stamp, l.status)));
        let (data_type, reply) = match query.message {
            Message::GetTransform => (
                type_names::TRANSFORM,
                with_pose.map(|(p, stamp, st)| (Message::Transform(transform_of(&p)), stamp, st)),
            ),
            Message::GetPosition => (
                type_names::POSITION,
                with_pose.map(|(p, stamp, st)| (Message::Position(position_of(&p)), stamp, st)),
            ),
            Message::GetStatus => {
                let published = self.counters.published.load(Ordering::Relaxed);
                let status = if latest.last_ticks.is_some() {
                    Status::new(
                        status_code::OK,
                        "OK",
                        &format!("emtrack: {published} poses streamed"),
                    )
                } else {
                    Status::new(status_code::NOT_READY, "NotReady", "emtrack: no pose yet")
                };
                let ticks = latest
                    .last_ticks
                    .unwrap_or_else(|| self.epoch_ticks.load(Ordering::Relaxed));
                (
                    type_names::STATUS,
                    Some((
                        Message::Status(status),
                        timestamp_of(ticks),
                        SensorStatus::Ok,
                    )),
                )
            }
            _ => return None,
        };
        let version = query.version;
        Some(match reply {
            Some((message, stamp, status)) if ours => {
                self.packet(&device, message, stamp, version, status)
            }
            _ => Packet::new(
                &device,
                Message::Empty {
                    type_name: data_type.to_string(),
                },
            )
            .with_version(version),
        })
    }
}
