//! Synthetic captures: what the receiver of the paper's hardware records (docs/reference.md §4.7),
//! with noise, mains hum, drift, a settle transient and an arbitrary carrier phase.

use alloc::vec::Vec;
use core::f64::consts::TAU;

use nalgebra::Matrix3;

use crate::sensors::{ChannelMapError, SensorSignal, check_channel_map};
use crate::{ConfigError, Framing};

/// A small deterministic Gaussian generator (xorshift64* and Box–Muller), so that
/// captures are reproducible from a seed without a dependency.
#[derive(Debug, Clone)]
pub struct Gaussian {
    state: u64,
    spare: Option<f64>,
}

impl Gaussian {
    /// A generator from a seed (any value, 0 included).
    pub fn new(seed: u64) -> Self {
        Self {
            state: seed ^ 0x9E37_79B9_7F4A_7C15 | 1,
            spare: None,
        }
    }

    fn next_u64(&mut self) -> u64 {
        let mut x = self.state;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.state = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in `(0, 1]`.
    pub fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64
    }

    /// Standard normal.
    pub fn normal(&mut self) -> f64 {
        if let Some(v) = self.spare.take() {
            return v;
        }
        let r = emtrack_core::math::sqrt(-2.0 * libm::log(self.uniform()));
        let (s, c) = libm::sincos(TAU * self.uniform());
        self.spare = Some(r * s);
        r * c
    }
}

/// What besides the carrier the synthetic receiver records, in sample units (the
/// signal-matrix units, docs/reference.md §1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Impairments {
    /// Carrier phase `φ0`, radians (unknown to the tracker).
    pub phase_rad: f64,
    /// White Gaussian noise, standard deviation per sample.
    pub noise_rms: f64,
    /// Mains hum amplitude (peak) on each receiver channel.
    pub hum_amplitude: f64,
    /// Mains frequency, Hz (50 or 60).
    pub hum_hz: f64,
    /// Phase of the hum on channel x at sample 0; y and z lag by 120° and 240°.
    pub hum_phase_rad: f64,
    /// Slow drift: a 0.5 Hz sinusoid of this amplitude on each channel.
    pub drift_amplitude: f64,
    /// Settle transient: at the start of each slot the previous slot's coil rings down,
    /// adding `S_prev[r] · exp(−m/τ) · cos(ωm + φ0)`; 0 for none.
    pub transient_tau_samples: f64,
}

impl Default for Impairments {
    fn default() -> Self {
        Self {
            phase_rad: 0.0,
            noise_rms: 0.0,
            hum_amplitude: 0.0,
            hum_hz: 50.0,
            hum_phase_rad: 0.3,
            drift_amplitude: 0.0,
            transient_tau_samples: 0.0,
        }
    }
}

/// Drift frequency of [`Impairments::drift_amplitude`], Hz.
pub const DRIFT_HZ: f64 = 0.5;

/// Writes frames of a synthetic capture: in slot `t`, receiver channel `r` carries
/// `S[r][t] · cos(2πF n/fs + φ0)` (n the absolute sample index) plus the impairments;
/// channels beyond the third carry noise and hum only.
#[derive(Debug, Clone)]
pub struct Synthesizer {
    framing: Framing,
    impairments: Impairments,
    /// `cos(ω(K + m) + φ0)` for `m` in one slot (the same in every slot, since a slot
    /// holds whole carrier cycles).
    carrier: Vec<f64>,
    /// `exp(−m/τ)` over a slot.
    ring: Vec<f64>,
    /// The previous frame's matrix of every sensor (for the settle transient).
    previous: Vec<Matrix3<f64>>,
    /// Per capture channel: the sensor and receiver axis it carries.
    owners: Vec<Option<(usize, usize)>>,
}

impl Synthesizer {
    /// A synthesizer for a framing.
    pub fn new(framing: Framing, impairments: Impairments) -> Result<Self, ConfigError> {
        framing.validate()?;
        let omega = framing.omega_rad_per_sample();
        let k = framing.frame_offset_samples as f64;
        let n = framing.slot_samples;
        let carrier = (0..n)
            .map(|m| libm::cos(omega * (k + m as f64) + impairments.phase_rad))
            .collect();
        let tau = impairments.transient_tau_samples;
        let ring = (0..n)
            .map(|m| {
                if tau > 0.0 {
                    libm::exp(-(m as f64) / tau)
                } else {
                    0.0
                }
            })
            .collect();
        Ok(Self {
            framing,
            impairments,
            carrier,
            ring,
            previous: Vec::new(),
            owners: Vec::new(),
        })
    }

    /// The framing.
    pub fn framing(&self) -> &Framing {
        &self.framing
    }

    fn background(&self, n_abs: u64, channel: usize, rng: &mut Gaussian) -> f64 {
        let imp = &self.impairments;
        let t = n_abs as f64 / self.framing.sample_rate_hz;
        let mut v = 0.0;
        if imp.noise_rms > 0.0 {
            v += imp.noise_rms * rng.normal();
        }
        if imp.hum_amplitude != 0.0 {
            let ph = imp.hum_phase_rad - (channel % 3) as f64 * TAU / 3.0;
            v += imp.hum_amplitude * libm::cos(TAU * imp.hum_hz * t + ph);
        }
        if imp.drift_amplitude != 0.0 {
            let ph = channel as f64;
            v += imp.drift_amplitude * libm::sin(TAU * DRIFT_HZ * t + ph);
        }
        v
    }

    /// Samples before the first frame (no carrier) from sample `start` on, as many as
    /// `out` holds (`out.len() / channels`); write `K` of them in pieces of any size.
    pub fn offset(&self, start: u64, channels: usize, rng: &mut Gaussian, out: &mut [f64]) {
        for (n, chunk) in out.chunks_exact_mut(channels.max(1)).enumerate() {
            for (c, v) in chunk.iter_mut().enumerate() {
                *v = self.background(start + n as u64, c, rng);
            }
        }
    }

    /// Frame `frame` of signal matrix `s` into `out` (`3N · channels` values,
    /// interleaved), receiver x, y, z on channels 0, 1, 2 (further channels carry noise
    /// and hum only). Frames must be written in order for the settle transient to carry
    /// the previous slot's coil.
    pub fn frame(
        &mut self,
        frame: u64,
        s: &Matrix3<f64>,
        channels: usize,
        rng: &mut Gaussian,
        out: &mut [f64],
    ) {
        let channels = channels.max(1);
        // Fewer than three channels: the axes that fit (the old behaviour).
        let map = [0, 1, 2].map(|c| if c < channels { c } else { usize::MAX });
        self.write(
            frame,
            &[SensorSignal {
                s: *s,
                channels: map,
            }],
            channels,
            rng,
            out,
        );
    }

    /// Frame `frame` of several sensors into `out` (`3N · channels` values,
    /// interleaved): in slot `t`, sensor `k`'s receiver axis `r` on channel
    /// `sensors[k].channels[r]` carries `S_k[r][t] · cos(2πF n/fs + φ0)` plus the
    /// impairments; channels of no sensor carry noise and hum only. Every sensor sees
    /// the same carrier (one transmitter). The settle transient carries each sensor's
    /// previous slot; a change in the number of sensors starts them afresh.
    ///
    /// With one sensor on channels 0, 1, 2 this is exactly [`Synthesizer::frame`].
    pub fn frame_sensors(
        &mut self,
        frame: u64,
        sensors: &[SensorSignal],
        channels: usize,
        rng: &mut Gaussian,
        out: &mut [f64],
    ) -> Result<(), ChannelMapError> {
        check_channel_map(sensors.iter().map(|s| s.channels), channels)?;
        self.write(frame, sensors, channels.max(1), rng, out);
        Ok(())
    }

    /// The body of [`Self::frame`] and [`Self::frame_sensors`]; channels beyond the
    /// capture's (`usize::MAX`) are skipped.
    fn write(
        &mut self,
        frame: u64,
        sensors: &[SensorSignal],
        channels: usize,
        rng: &mut Gaussian,
        out: &mut [f64],
    ) {
        let n = self.framing.slot_samples;
        let start = self
            .framing
            .frame_offset_samples
            .wrapping_add(frame.wrapping_mul(self.framing.frame_samples() as u64));
        if self.previous.len() != sensors.len() {
            self.previous = sensors.iter().map(|x| x.s).collect();
        }
        self.owners.clear();
        self.owners.resize(channels, None);
        for (k, sensor) in sensors.iter().enumerate() {
            for (r, &c) in sensor.channels.iter().enumerate() {
                if let Some(o) = self.owners.get_mut(c) {
                    *o = Some((k, r));
                }
            }
        }
        for (idx, chunk) in out.chunks_exact_mut(channels).enumerate() {
            let t = (idx / n).min(2);
            let m = idx % n;
            let n_abs = start + idx as u64;
            let prev_col = if t == 0 { 2 } else { t - 1 };
            for (c, v) in chunk.iter_mut().enumerate() {
                let mut x = self.background(n_abs, c, rng);
                if let Some((k, r)) = self.owners[c] {
                    let s = &sensors[k].s;
                    let prev = if t == 0 { &self.previous[k] } else { s };
                    x += s[(r, t)] * self.carrier[m];
                    x += prev[(r, prev_col)] * self.ring[m] * self.carrier[m];
                }
                *v = x;
            }
        }
        for (p, sensor) in self.previous.iter_mut().zip(sensors) {
            *p = sensor.s;
        }
    }
}
