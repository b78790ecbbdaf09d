//! Several sensors on one capture: each sensor's three receiver axes x, y, z on three
//! capture channels of its own (any channel map, no channel used twice), so that the
//! simulator and the plant write a `3N`-channel capture of `N` sensors and a tracker
//! reads each sensor's channels back ([`gather_channels`]).

use nalgebra::Matrix3;

/// One sensor in one frame: its noise-free signal matrix and the capture channels of
/// its receiver axes x, y, z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSignal {
    /// `S[r][t]` of this sensor (docs/reference.md §1).
    pub s: Matrix3<f64>,
    /// Capture channels of receiver x, y, z.
    pub channels: [usize; 3],
}

impl SensorSignal {
    /// A sensor on channels `3k, 3k + 1, 3k + 2` (the default layout of sensor `k`).
    pub fn consecutive(k: usize, s: Matrix3<f64>) -> Self {
        Self {
            s,
            channels: [3 * k, 3 * k + 1, 3 * k + 2],
        }
    }
}

/// Why a channel map cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ChannelMapError {
    /// A channel beyond the capture's.
    #[error(
        "sensor {sensor}: channel {channel} does not exist ({channels} channels, numbered from 0)"
    )]
    OutOfRange {
        /// Sensor index.
        sensor: usize,
        /// The channel.
        channel: usize,
        /// Channels of the capture.
        channels: usize,
    },
    /// The same channel for two receiver axes.
    #[error("channel {channel} is used twice (sensor {first} and sensor {second})")]
    Reused {
        /// The channel.
        channel: usize,
        /// The sensor that uses it first.
        first: usize,
        /// The sensor that uses it again (may equal `first`).
        second: usize,
    },
    /// A receiver channel that is also the reference (transmitter current) channel.
    #[error("sensor {sensor}: channel {channel} is the reference channel")]
    ReferenceChannel {
        /// Sensor index.
        sensor: usize,
        /// The channel.
        channel: usize,
    },
}

/// Checks that every channel of every sensor exists and none is used twice.
pub fn check_channel_map(
    maps: impl Iterator<Item = [usize; 3]> + Clone,
    channels: usize,
) -> Result<(), ChannelMapError> {
    for (k, map) in maps.clone().enumerate() {
        for (r, &c) in map.iter().enumerate() {
            if c >= channels {
                return Err(ChannelMapError::OutOfRange {
                    sensor: k,
                    channel: c,
                    channels,
                });
            }
            if map[..r].contains(&c) {
                return Err(ChannelMapError::Reused {
                    channel: c,
                    first: k,
                    second: k,
                });
            }
            if let Some(first) = maps.clone().take(k).position(|m| m.contains(&c)) {
                return Err(ChannelMapError::Reused {
                    channel: c,
                    first,
                    second: k,
                });
            }
        }
    }
    Ok(())
}

/// Copies the channels `map` (receiver x, y, z) of an interleaved frame of `channels`
/// channels into `out`, three interleaved channels, as many samples as both hold:
/// the input of [`crate::Demodulator::demodulate`] with 3 channels for one sensor.
pub fn gather_channels<T: Copy>(frame: &[T], channels: usize, map: [usize; 3], out: &mut [T]) {
    for (src, dst) in frame
        .chunks_exact(channels.max(1))
        .zip(out.chunks_exact_mut(3))
    {
        for (d, &c) in dst.iter_mut().zip(&map) {
            if let Some(&v) = src.get(c) {
                *d = v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn channel_maps_are_checked() {
        let ok = [[0, 1, 2], [5, 4, 3]];
        assert_eq!(check_channel_map(ok.iter().copied(), 6), Ok(()));
        assert_eq!(
            check_channel_map(ok.iter().copied(), 5),
            Err(ChannelMapError::OutOfRange {
                sensor: 1,
                channel: 5,
                channels: 5
            })
        );
        let reused = [[0, 1, 2], [3, 2, 4]];
        assert_eq!(
            check_channel_map(reused.iter().copied(), 6),
            Err(ChannelMapError::Reused {
                channel: 2,
                first: 0,
                second: 1
            })
        );
        let within = [[0, 1, 0]];
        assert_eq!(
            check_channel_map(within.iter().copied(), 3),
            Err(ChannelMapError::Reused {
                channel: 0,
                first: 0,
                second: 0
            })
        );
    }

    #[test]
    fn gather_picks_the_mapped_channels() {
        // Two samples of five channels: value = 10·sample + channel.
        let frame: [f64; 10] = core::array::from_fn(|i| (10 * (i / 5) + i % 5) as f64);
        let mut out = [0.0; 6];
        gather_channels(&frame, 5, [4, 0, 2], &mut out);
        assert_eq!(out, [4.0, 0.0, 2.0, 14.0, 10.0, 12.0]);
    }
}
