//! Raw receiver captures (docs/reference.md §4.7) turned into per-sensor poses frame by
//! frame: [`Capture`] reads samples (WAV, raw f32, standard input, memory),
//! [`CapturePoses`] cuts them into frames (fixed framing or frame lock), demodulates
//! every sensor's receiver channels, corrects phases and the reference current, and
//! hands each sensor's signal matrix to the [`TrackingStage`](crate::TrackingStage).

mod check;
mod config;
mod frame;
mod lock;
mod multiplex;
mod noise;
mod poses;
mod reader;
mod window;

pub use config::{
    CaptureConfig, FdmConfig, FramingConfig, MAX_FRAME_BUFFER_BYTES, PoseRate, carriers_of,
};
pub use frame::{ChannelLevel, Frame, MatrixRecord, SensorFrame, channel_levels};
pub use lock::IDLE_RATIO_MAX;
pub use poses::CapturePoses;
pub use reader::{Capture, CaptureError, DEFAULT_SAMPLE_RATE_HZ, MAX_CHANNELS, OpenOptions};
