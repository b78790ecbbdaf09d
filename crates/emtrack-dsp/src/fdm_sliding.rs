//! Overlapping frequency-division windows without redoing the work per window.
//!
//! A window of `W` samples sliding by a hop `H` that divides it is `B = W/H` sub-blocks.
//! Every weight row `w_k` of [`FdmDemodulator`] lies in the span of the detector's
//! basis columns (carriers `cos/sin(ω_t m)`, their slopes `m·cos/sin(ω_t m)`, the
//! polynomial `m^p`, the mains `cos/sin(ω_h m)`), and that span is shift-invariant:
//! with `m = bH + j`, `cos(ω(bH + j)) = cos(ωbH)cos(ωj) − sin(ωbH)sin(ωj)` (angle sum),
//! `(bH + j)^p = Σ_i C(p, i)(bH)^{p−i} j^i` (binomial). So on sub-block `b` each row is
//! a fixed combination of the same *local* columns `g_f(j)` (the detector's columns in
//! the sub-block's own time `j = 0 … H−1`):
//! `w_k[bH + j] = Σ_f T_{b,k,f} g_f(j)`, and a window's coefficient is
//! `β_k = Σ_b Σ_f T_{b,k,f} M_{b,f}` with the sub-block moments `M_{b,f} = Σ_j x[bH+j] g_f(j)`.
//! Each new sample is touched once (its sub-block's moments, kept in a ring of the last
//! `B`), instead of once per window that holds it (`W/H` times).
//!
//! The local columns are orthonormalized (modified Gram–Schmidt, twice) into `Q` and
//! `T_{b,k} = Qᵀ w_k[bH …]` is the projection of each sub-block's weights, computed
//! numerically rather than by the angle-sum and binomial formulas: no large powers of
//! absolute time appear anywhere (local time only), and the representation is checked
//! — a detector whose sub-block weights leave more than [`REPRESENTATION_TOLERANCE`]
//! (relative) outside the local span is refused ([`SlidingError::Basis`]) and the caller
//! keeps the direct sums. At most 20 local columns (3 carriers × cos, sin × 1, slope;
//! a cubic; 50 and 60 Hz), padded to 20: 20 multiply-adds per new channel-sample
//! against `6·W/H` (24 at 4× overlap) of the direct sums, plus `6·B·20/H` per sample to
//! combine (3.2 at `H = 150`), one conversion and one read per sample instead of `W/H`.
//!
//! The coefficients differ from the direct sums' by rounding only (proptest
//! `sliding_windows_equal_the_direct_sums`: 1e-9 of the window's coefficients at any
//! start, every hop that divides the window).
//!
//! # Reference
//! Sliding-window (block-recursive) evaluation of fixed linear filters whose kernels are
//! exponential polynomials, e.g. the sliding DFT (Jacobsen & Lyons, IEEE Signal
//! Processing Magazine 20(2), 2003); Björck, *Numerical Methods for Least Squares
//! Problems* (1996) §2.4.5 (Gram–Schmidt with reorthogonalization).

use alloc::vec;
use alloc::vec::Vec;

use nalgebra::Complex;

use crate::demod::{MAINS_HZ, MAINS_MIN_WINDOW_S, dot, orthogonalize};
use crate::fdm_kernel::{MOMENTS, ROWS};
use crate::{Detector, FdmDemodulated, FdmDemodulator, FrameError, IqFrame, Sample};

/// Largest relative residual `‖w_k[bH …] − Q T_{b,k}‖ / ‖w_k‖` accepted.
pub const REPRESENTATION_TOLERANCE: f64 = 1e-11;

/// Why a sliding demodulator could not be built (the direct sums still work).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum SlidingError {
    /// The hop does not divide the window.
    #[error(
        "hop of {hop} samples: sliding windows of {window_samples} samples are combined from sub-blocks only for a hop that divides the window"
    )]
    Hop {
        /// The hop, samples.
        hop: usize,
        /// The window, samples.
        window_samples: usize,
    },
    /// The sub-blocks are too short to hold the detector's weights in their local
    /// basis (fewer samples than columns, or columns numerically dependent).
    #[error(
        "hop of {hop} samples: a sub-block of {hop} samples does not represent the detector's weights ({columns} local columns)"
    )]
    Basis {
        /// The hop, samples.
        hop: usize,
        /// Local basis columns kept.
        columns: usize,
    },
    /// The channels.
    #[error(transparent)]
    Frame(#[from] FrameError),
}

/// Channels whose moments are kept: three receivers and the reference.
const LANES: usize = 4;

/// A sub-block's moments per lane and its clipped samples.
#[derive(Debug, Clone, Copy)]
struct SubBlock {
    moments: [[f64; MOMENTS]; LANES],
    clipped: u32,
}

/// Sliding frequency-division windows from hop-sized blocks: push each new block of `H`
/// samples; once `W/H` contiguous blocks are in, every push gives the window that ends
/// with it, equal to [`FdmDemodulator::iq_mapped`] of that window to rounding.
#[derive(Debug, Clone)]
pub struct FdmSliding {
    demod: FdmDemodulator,
    hop: usize,
    blocks: usize,
    channels: usize,
    lanes: [usize; LANES],
    reference: bool,
    /// The local orthonormal columns, interleaved per sample: `q[20j + f]`.
    q: Vec<f64>,
    /// The maps `T`: `t[(20b + f)·6 + k]`.
    t: Vec<f64>,
    ring: Vec<SubBlock>,
    filled: usize,
    write: usize,
    next_start: Option<u64>,
}

impl FdmSliding {
    /// Windows of `demod` sliding by `hop` samples over blocks of `channels`
    /// interleaved channels: receivers `map` (x, y, z) and the optional `reference`
    /// channel, as in [`FdmDemodulator::iq_mapped`].
    pub fn new(
        demod: &FdmDemodulator,
        hop: usize,
        channels: usize,
        map: [usize; 3],
        reference: Option<usize>,
    ) -> Result<Self, SlidingError> {
        if channels < 3 || map.iter().chain(reference.iter()).any(|&c| c >= channels) {
            return Err(FrameError::Channels { channels }.into());
        }
        let fdm = *demod.fdm();
        let w = fdm.window_samples;
        if hop == 0 || !w.is_multiple_of(hop) {
            return Err(SlidingError::Hop {
                hop,
                window_samples: w,
            });
        }
        let blocks = w / hop;
        let q = local_basis(demod, hop);
        if q.len() > MOMENTS {
            return Err(SlidingError::Basis {
                hop,
                columns: q.len(),
            });
        }
        let mut t = vec![0.0f64; blocks * ROWS * MOMENTS];
        for k in 0..ROWS {
            let row: Vec<f64> = demod.row(k).collect();
            let scale = emtrack_core::math::sqrt(dot(&row, &row));
            for (b, seg) in row.chunks_exact(hop).enumerate() {
                let mut residual = seg.to_vec();
                for (f, qf) in q.iter().enumerate() {
                    let c = dot(seg, qf);
                    t[(MOMENTS * b + f) * ROWS + k] = c;
                    residual.iter_mut().zip(qf).for_each(|(r, v)| *r -= c * v);
                }
                let left = emtrack_core::math::sqrt(dot(&residual, &residual));
                if left.is_nan() || left > REPRESENTATION_TOLERANCE * scale {
                    return Err(SlidingError::Basis {
                        hop,
                        columns: q.len(),
                    });
                }
            }
        }
        let mut qi = vec![0.0f64; hop * MOMENTS];
        for (f, qf) in q.iter().enumerate() {
            for (j, v) in qf.iter().enumerate() {
                qi[j * MOMENTS + f] = *v;
            }
        }
        let rc = reference.unwrap_or(map[0]);
        Ok(Self {
            demod: demod.clone(),
            hop,
            blocks,
            channels,
            lanes: [map[0], map[1], map[2], rc],
            reference: reference.is_some(),
            q: qi,
            t,
            ring: vec![
                SubBlock {
                    moments: [[0.0; MOMENTS]; LANES],
                    clipped: 0,
                };
                blocks
            ],
            filled: 0,
            write: 0,
            next_start: None,
        })
    }

    /// Whether windows of `window_samples` every `hop` samples are cheaper by the
    /// sliding form than by the direct sums, so that a caller picks it: the hop divides
    /// the window, is shorter than it, and the work per window and channel, weighed by
    /// the measured cost of a product, is not more than the direct sums':
    /// `0.5·(20·H + 120·B) ≤ 0.8·6·W` (ns; `20·H` products for the new sub-block's
    /// moments, `120·B` to combine `B = W/H` sub-blocks of 20 moments into six
    /// coefficients, `6·W` for the direct sums; ~0.5 and ~0.8 ns per product on Zen 3,
    /// docs/design.md "FDM sliding windows: where they pay"). At `W = 600` that is
    /// `H = 15 … 200`. Short hops fail it: `H = 1` combines 72 020 products per window
    /// against 3 600, and the maps `T` (`120·B` numbers) grow with `B` (1 GB at
    /// `W = 2²⁰`, `H = 1`); where it holds they are under `10·W` numbers.
    pub fn pays_off(window_samples: usize, hop: usize) -> bool {
        if hop == 0 || hop >= window_samples || !window_samples.is_multiple_of(hop) {
            return false;
        }
        let (w, h) = (window_samples as u128, hop as u128);
        let (moments, rows) = (MOMENTS as u128, ROWS as u128);
        5 * (moments * h + rows * moments * (w / h)) <= 8 * rows * w
    }

    /// The hop, samples.
    pub fn hop(&self) -> usize {
        self.hop
    }

    /// The demodulator.
    pub fn demodulator(&self) -> &FdmDemodulator {
        &self.demod
    }

    /// The start sample of the block that continues the current run, if any.
    pub fn next_start(&self) -> Option<u64> {
        self.next_start
    }

    /// Forgets the blocks pushed so far (the next push starts a new run).
    pub fn reset(&mut self) {
        self.filled = 0;
        self.write = 0;
        self.next_start = None;
    }

    /// Pushes the block of `H` samples that starts at capture sample `start_sample`;
    /// a block that does not follow the previous one starts a new run. Once `W/H`
    /// contiguous blocks are in, the window that ends with this block (starting at
    /// `start_sample − W + H`) as [`FdmDemodulator::iq_mapped`] gives it.
    pub fn push_hop<T: Sample>(
        &mut self,
        block: &[T],
        start_sample: u64,
    ) -> Result<Option<IqFrame>, FrameError> {
        let expected = self.hop * self.channels;
        if block.len() != expected {
            return Err(FrameError::Length {
                expected,
                got: block.len(),
            });
        }
        if self.next_start != Some(start_sample) {
            self.reset();
        }
        let lanes = if self.reference { LANES } else { 3 };
        let slot = &mut self.ring[self.write];
        let mut peak = 0.0f64;
        for l in 0..lanes {
            let (m, p) = T::fdm_moments(block, self.channels, self.lanes[l], &self.q);
            slot.moments[l] = m;
            peak = if p > peak { p } else { peak };
        }
        let clip = self.demod.clip_level();
        slot.clipped = 0;
        if peak >= clip {
            for x in block.chunks_exact(self.channels) {
                slot.clipped += self.lanes[..lanes]
                    .iter()
                    .filter(|&&c| libm::fabs(x[c].to_f64()) >= clip)
                    .count() as u32;
            }
        }
        self.write = (self.write + 1) % self.blocks;
        self.filled = (self.filled + 1).min(self.blocks);
        self.next_start = start_sample.checked_add(self.hop as u64);
        if self.filled < self.blocks {
            return Ok(None);
        }
        let window_start = start_sample - ((self.blocks - 1) * self.hop) as u64;
        let sums = self.combined();
        let (i, q) = self
            .demod
            .turned_back(&[sums[0], sums[1], sums[2]], window_start);
        let reference = self.reference.then(|| {
            let (i, q) = self.demod.turned_back(&[sums[3]; 3], window_start);
            core::array::from_fn(|t| Complex::new(i[(0, t)], -q[(0, t)]))
        });
        Ok(Some(IqFrame {
            i,
            q,
            reference,
            clipped_samples: self.ring.iter().map(|s| s.clipped).sum(),
        }))
    }

    /// [`FdmSliding::push_hop`], then the per-carrier phases and the global sign as
    /// [`FdmDemodulator::demodulate`] (receivers `map`; the reference is not used).
    pub fn push_hop_demodulated<T: Sample>(
        &mut self,
        block: &[T],
        start_sample: u64,
    ) -> Result<Option<FdmDemodulated>, FrameError> {
        Ok(self
            .push_hop(block, start_sample)?
            .map(|f| self.demod.demodulated(&f.i, &f.q, f.clipped_samples)))
    }

    /// `β_k = Σ_b Σ_f T_{b,k,f} M_{b,f}` of every lane, sub-blocks oldest first (the
    /// reference lane is zero without a reference).
    fn combined(&self) -> [[f64; ROWS]; LANES] {
        let mut s = [[0.0f64; ROWS]; LANES];
        let lanes = if self.reference { LANES } else { 3 };
        for b in 0..self.blocks {
            let mut idx = self.write + b;
            if idx >= self.blocks {
                idx -= self.blocks;
            }
            let m = &self.ring[idx].moments;
            let t = &self.t[b * MOMENTS * ROWS..(b + 1) * MOMENTS * ROWS];
            for (f, tf) in t.chunks_exact(ROWS).enumerate() {
                let tf: &[f64; ROWS] = tf.try_into().expect("six rows");
                for (sl, ml) in s.iter_mut().zip(m).take(lanes) {
                    let v = ml[f];
                    for k in 0..ROWS {
                        sl[k] += v * tf[k];
                    }
                }
            }
        }
        s
    }
}

/// The detector's columns in a sub-block's local time `j = 0 … hop−1`, orthonormalized
/// (columns adding nothing new are dropped).
fn local_basis(demod: &FdmDemodulator, hop: usize) -> Vec<Vec<f64>> {
    let fdm = demod.fdm();
    let omega = fdm.omega_rad_per_sample();
    let half = ((hop as f64 - 1.0) / 2.0).max(1.0);
    let tau = |j: usize| (j as f64 - (hop as f64 - 1.0) / 2.0) / half;
    let mut cols: Vec<Vec<f64>> = Vec::new();
    for &w in &omega {
        cols.push((0..hop).map(|j| libm::cos(w * j as f64)).collect());
        cols.push((0..hop).map(|j| libm::sin(w * j as f64)).collect());
    }
    if let Detector::LeastSquares { poly_degree, mains } = demod.detector() {
        for &w in &omega {
            cols.push((0..hop).map(|j| tau(j) * libm::cos(w * j as f64)).collect());
            cols.push((0..hop).map(|j| tau(j) * libm::sin(w * j as f64)).collect());
        }
        for p in 0..=i32::from(poly_degree) {
            cols.push((0..hop).map(|j| libm::pow(tau(j), f64::from(p))).collect());
        }
        let window_s = fdm.window_samples as f64 / fdm.sample_rate_hz;
        if mains && window_s >= MAINS_MIN_WINDOW_S {
            for f in MAINS_HZ {
                let w = core::f64::consts::TAU * f / fdm.sample_rate_hz;
                cols.push((0..hop).map(|j| libm::cos(w * j as f64)).collect());
                cols.push((0..hop).map(|j| libm::sin(w * j as f64)).collect());
            }
        }
    }
    let mut q: Vec<Vec<f64>> = Vec::new();
    for mut v in cols {
        let before = emtrack_core::math::sqrt(dot(&v, &v));
        orthogonalize(&mut v, &q);
        let after = emtrack_core::math::sqrt(dot(&v, &v));
        if after > 1e-13 * before && after > 0.0 {
            v.iter_mut().for_each(|x| *x /= after);
            q.push(v);
        }
    }
    q
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Excitation, FdmFraming, Gaussian, Plant};
    use nalgebra::Matrix3;
    use proptest::prelude::*;

    fn s0() -> Matrix3<f64> {
        Matrix3::new(2e3, 3e2, -1e2, 1e2, 1.5e3, 2e2, -2e2, 1e2, 1e3)
    }

    /// A 4-channel f32 plant capture (x, y, z receivers and the current reference on
    /// channel 3), with hum, drift, noise and receiver phases.
    fn capture(fdm: FdmFraming, samples: usize, seed: u64) -> Vec<f32> {
        let drive = Excitation::fdm(fdm, 0, 0.577, 4).unwrap();
        let plant = Plant {
            hum_amplitude: 2500.0,
            noise_rms: 20.0,
            current_drift: 0.05,
            receiver_phase_rad: [0.1, 0.3, -0.2],
            reference: Some((3, 1e5)),
            channels: 4,
            ..Plant::ideal(drive, 250_000.0)
        };
        let mut raw = vec![0.0f64; 4 * samples];
        plant.fill(0, &s0(), &mut Gaussian::new(seed), &mut raw);
        raw.iter().map(|&v| v as f32).collect()
    }

    fn close(a: &IqFrame, b: &IqFrame) -> Result<(), TestCaseError> {
        let scale = a.i.norm() + a.q.norm();
        prop_assert!(
            (a.i - b.i).norm() + (a.q - b.q).norm() <= 1e-9 * scale,
            "{} {}",
            a.i - b.i,
            a.q - b.q
        );
        prop_assert_eq!(a.clipped_samples, b.clipped_samples);
        match (a.reference, b.reference) {
            (Some(x), Some(y)) => {
                let s: f64 = x.iter().map(|z| z.norm()).sum();
                let d: f64 = x.iter().zip(&y).map(|(p, q)| (p - q).norm()).sum();
                prop_assert!(d <= 1e-9 * s, "{x:?} {y:?}");
            }
            (None, None) => {}
            _ => prop_assert!(false, "reference present in one only"),
        }
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// At any start and every hop that divides the window (down to 30 samples),
        /// every detector: the sliding windows' coefficients equal the direct sums'
        /// to 1e-9, the clipped counts and the reference too.
        #[test]
        fn sliding_windows_equal_the_direct_sums(
            start in 0u64..5000,
            hop_index in 0usize..11,
            window_index in 0usize..3,
            detector_index in 0usize..6,
            clip in prop_oneof![Just(f64::INFINITY), Just(3000.0)],
            seed in any::<u64>(),
        ) {
            let window = [600usize, 1200, 300][window_index];
            let hop = [600usize, 300, 200, 150, 120, 100, 75, 60, 50, 40, 30][hop_index];
            prop_assume!(window.is_multiple_of(hop));
            let detector = [
                Detector::default(),
                Detector::PlainLockIn,
                Detector::LeastSquares { poly_degree: 0, mains: false },
                Detector::LeastSquares { poly_degree: 3, mains: true },
                Detector::LeastSquares { poly_degree: 1, mains: true },
                Detector::LeastSquares { poly_degree: 2, mains: false },
            ][detector_index];
            let fdm = FdmFraming { window_samples: window, ..FdmFraming::default() };
            let demod = FdmDemodulator::new(fdm, detector).unwrap().with_clip_level(clip);
            let cap = capture(fdm, start as usize + 3 * window, seed);
            let mut sliding = FdmSliding::new(&demod, hop, 4, [0, 1, 2], Some(3)).unwrap();
            let first = start as usize;
            let mut windows = 0;
            let mut at = first;
            while at + hop <= cap.len() / 4 {
                let out = sliding.push_hop(&cap[4 * at..4 * (at + hop)], at as u64).unwrap();
                if at + hop >= first + window {
                    let ws = at + hop - window;
                    let direct = demod
                        .iq_mapped(&cap[4 * ws..4 * (ws + window)], 4, [0, 1, 2], Some(3), ws as u64)
                        .unwrap();
                    close(&out.expect("a full window"), &direct)?;
                    windows += 1;
                } else {
                    prop_assert!(out.is_none());
                }
                at += hop;
            }
            prop_assert!(windows >= 1 + 2 * window / hop - 1);
        }
    }

    /// The demodulated sliding windows give the matrix and phases of the direct path.
    #[test]
    fn sliding_demodulated_equals_direct() {
        let fdm = FdmFraming::default();
        let demod = FdmDemodulator::new(fdm, Detector::default()).unwrap();
        let cap = capture(fdm, 3000, 9);
        let three: Vec<f32> = cap
            .chunks_exact(4)
            .flat_map(|x| [x[0], x[1], x[2]])
            .collect();
        let mut sliding = FdmSliding::new(&demod, 150, 3, [0, 1, 2], None).unwrap();
        let mut n = 0;
        for (b, block) in three.chunks_exact(450).enumerate() {
            let at = 150 * b as u64;
            if let Some(d) = sliding.push_hop_demodulated(block, at).unwrap() {
                let ws = (at + 150 - 600) as usize;
                let direct = demod
                    .demodulate(&three[3 * ws..3 * (ws + 600)], 3, ws as u64)
                    .unwrap();
                assert!((d.s - direct.s).norm() <= 1e-9 * direct.s.norm());
                for (a, b) in d.phase_rad.iter().zip(direct.phase_rad) {
                    assert!((a - b).abs() < 1e-9);
                }
                n += 1;
            }
        }
        assert_eq!(n, 3000 / 150 - 3);
    }

    /// A block that does not follow the previous one starts a new run (no window
    /// mixes two runs); bad lengths, channels and hops are errors, not panics.
    #[test]
    fn a_gap_restarts_the_run_and_bad_input_is_refused() {
        let fdm = FdmFraming::default();
        let demod = FdmDemodulator::new(fdm, Detector::default()).unwrap();
        let cap = capture(fdm, 3000, 2);
        let mut s = FdmSliding::new(&demod, 300, 4, [0, 1, 2], None).unwrap();
        assert!(s.push_hop(&cap[..1200], 0).unwrap().is_none());
        assert!(s.push_hop(&cap[1200..2400], 300).unwrap().is_some());
        // Skips samples 600..900: a new run.
        assert!(s.push_hop(&cap[3600..4800], 900).unwrap().is_none());
        assert!(s.push_hop(&cap[4800..6000], 1200).unwrap().is_some());
        assert!(matches!(
            s.push_hop(&cap[..100], 1500),
            Err(FrameError::Length {
                expected: 1200,
                got: 100
            })
        ));
        assert!(matches!(
            FdmSliding::new(&demod, 250, 4, [0, 1, 2], None),
            Err(SlidingError::Hop { hop: 250, .. })
        ));
        assert!(matches!(
            FdmSliding::new(&demod, 0, 4, [0, 1, 2], None),
            Err(SlidingError::Hop { hop: 0, .. })
        ));
        assert!(matches!(
            FdmSliding::new(&demod, 150, 3, [0, 1, 2], Some(3)),
            Err(SlidingError::Frame(FrameError::Channels { channels: 3 }))
        ));
        // Sub-blocks of 5 samples: the local basis is all of R^5, still exact.
        let mut s = FdmSliding::new(&demod, 5, 4, [0, 1, 2], None).unwrap();
        let mut last = None;
        for b in 0..120 {
            last = s
                .push_hop(&cap[20 * b..20 * (b + 1)], 5 * b as u64)
                .unwrap();
        }
        let direct = demod
            .iq_mapped(&cap[..2400], 4, [0, 1, 2], None, 0)
            .unwrap();
        let got = last.unwrap();
        assert!((got.i - direct.i).norm() <= 1e-9 * direct.i.norm());
    }
    /// Regression: the capture pipeline and `moving_chain` took the sliding form for
    /// every hop that divides the window, where short hops make it slower than the
    /// direct sums (`track --multiplex fdm --hop-samples 1`: ~10× the time per window)
    /// and its maps huge (`--window-samples 1048500 --hop-samples 1`: 1.9 GB resident
    /// against 0.3 GB); it is chosen only where it does less work per window.
    #[test]
    fn sliding_form_is_chosen_only_where_it_does_less_work() {
        for hop in [1, 2, 5, 10, 12, 300] {
            assert!(!FdmSliding::pays_off(600, hop), "{hop}");
        }
        for hop in [15, 20, 24, 30, 50, 100, 150, 200] {
            assert!(FdmSliding::pays_off(600, hop), "{hop}");
        }
        // Not dividing, not shorter than the window, zero: the direct sums.
        for hop in [0, 7, 250, 600, 1200] {
            assert!(!FdmSliding::pays_off(600, hop), "{hop}");
        }
        assert!(!FdmSliding::pays_off(1_048_500, 1));
        assert!(!FdmSliding::pays_off(usize::MAX - 1, 1));
        // Where chosen, the maps stay under 10 numbers per window sample (the direct
        // sums' weights are 6).
        for w in [300usize, 600, 1200, 6000, 1_048_500] {
            for hop in (1..w).filter(|h| FdmSliding::pays_off(w, *h)) {
                assert!(ROWS * MOMENTS * (w / hop) < 10 * w, "{w} {hop}");
            }
        }
    }
}
