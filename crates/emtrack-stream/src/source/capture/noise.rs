//! The noise of a sensor's amplitudes in one frame, measured from its own detection
//! windows, so that a silent receiver channel is told from a weak one
//! ([`emtrack_core::StatusRules::noise_sigma`]).
//!
//! A carrier sampled at `ω` rad/sample obeys `x[k+1] − 2cos ω · x[k] + x[k−1] = 0`, so
//! the filtered window `e[k] = x[k+1] − 2cos ω · x[k] + x[k−1]` holds no carrier at
//! all, whatever its amplitude and phase. White noise of variance `σ²` comes out with
//! variance `σ²·(2 + 4cos²ω)`; an offset becomes a constant (removed with the mean of
//! `e`), slow hum and drift nearly one. The least-squares amplitude of a carrier over
//! `L` samples then has a standard deviation `σ_A = σ·√(2/L)` per quadrature
//! component. The median over the nine windows is taken, so that one disturbed window
//! does not raise the level.
//!
//! # Reference
//! The three-term recurrence of a sampled sinusoid, `cos((k+1)ω) + cos((k−1)ω) =
//! 2cos ω · cos(kω)`; Kay, *Fundamentals of Statistical Signal Processing: Estimation
//! Theory* (1993), §3.5 (the variance of a sinusoid's amplitude estimate, `2σ²/L`).

use emtrack_dsp::Framing;

/// σ of one amplitude of the sensor on channels `map` (x, y, z) in `frame` (three
/// slots of `channels` interleaved channels), in sample units (module docs); `None`
/// when the windows are too short (fewer than 3 samples after the settle).
pub(super) fn amplitude_noise(
    frame: &[f32],
    channels: usize,
    map: [usize; 3],
    f: &Framing,
) -> Option<f64> {
    let (n, m) = (f.slot_samples, f.settle_samples);
    let l = n.checked_sub(m).filter(|l| *l >= 3)?;
    let c2 = 2.0 * f.omega_rad_per_sample().cos();
    let gain = 2.0 + c2 * c2;
    let mut variances = [0.0f64; 9];
    let mut e = vec![0.0f64; l - 2];
    for t in 0..3 {
        for (r, &ch) in map.iter().enumerate() {
            let x = |k: usize| f64::from(frame[(t * n + m + k) * channels + ch]);
            for (k, v) in e.iter_mut().enumerate() {
                *v = x(k + 2) - c2 * x(k + 1) + x(k);
            }
            let mean = e.iter().sum::<f64>() / e.len() as f64;
            let var = e.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (e.len() - 1) as f64;
            variances[3 * t + r] = var / gain;
        }
    }
    variances.sort_by(f64::total_cmp);
    let sample_sigma = variances[4].sqrt();
    Some(sample_sigma * (2.0 / l as f64).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use emtrack_dsp::Gaussian;

    /// Three slots of a carrier of amplitude 1000 on three channels, plus noise σ and
    /// an offset.
    fn frame(sigma: f64, seed: u64) -> (Vec<f32>, Framing) {
        let f = Framing::default();
        let n = f.slot_samples;
        let mut rng = Gaussian::new(seed);
        let omega = f.omega_rad_per_sample();
        let mut out = Vec::with_capacity(3 * n * 3);
        for k in 0..3 * n {
            for ch in 0..3 {
                let carrier = 1000.0 * (omega * k as f64 + 0.3 * ch as f64).cos();
                out.push((carrier + 50.0 + sigma * rng.normal()) as f32);
            }
        }
        (out, f)
    }

    #[test]
    fn the_measured_noise_ignores_the_carrier_and_matches_sigma() {
        let f = Framing::default();
        let l = (f.slot_samples - f.settle_samples) as f64;
        for sigma in [1.0, 10.0] {
            let (x, f) = frame(sigma, 7);
            let got = amplitude_noise(&x, 3, [0, 1, 2], &f).unwrap();
            let want = sigma * (2.0 / l).sqrt();
            assert!(
                (got / want - 1.0).abs() < 0.15,
                "σ {sigma}: {got} vs {want}"
            );
        }
        // Without noise only the f32 rounding of a 1000-amplitude carrier is left.
        let (x, f) = frame(0.0, 7);
        assert!(amplitude_noise(&x, 3, [0, 1, 2], &f).unwrap() < 1e-3);
    }
}
