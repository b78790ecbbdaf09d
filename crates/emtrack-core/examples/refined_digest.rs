//! A digest of every bit the refined tracker writes (pose, standard deviations,
//! residual, distortion, errors) over N noisy matrices, through
//! [`Tracker::solve_batch`] (the path of `solve` and `emtrack.solve`): a speed change
//! that must not change a bit prints the same digest before and after.
//!
//!     cargo run --release -p emtrack-core --features std --example refined_digest 200000
//!
//! (`--features std` for the runtime-dispatched AVX2 copies; without it, or with
//! `EMTRACK_SIMD=portable`, the portable ones.)

use emtrack_core::*;

/// FNV-1a over 64-bit words.
struct Digest(u64);

impl Digest {
    fn add(&mut self, bits: u64) {
        for b in bits.to_le_bytes() {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
}

fn main() {
    let n: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(200_000);
    let gains = GainMatrix::paper_simulation();
    let inputs: Vec<_> = (0..n)
        .map(|k| {
            let x = k as f64;
            let truth = Pose::from_spherical_euler(
                SphericalPosition::from_degrees(
                    0.05 + 0.6 * ((x * 0.618_034) % 1.0),
                    (x * 0.37) % 360.0 - 180.0,
                    (x * 0.113) % 180.0,
                ),
                EulerAngles::from_degrees(
                    (x * 0.71) % 360.0 - 180.0,
                    (x * 0.29) % 180.0 - 90.0,
                    (x * 0.53) % 360.0 - 180.0,
                ),
            );
            // 0.01 %–3 % perturbations (the last bits of every branch of the fit).
            let level = 1e-4 * 300f64.powf((x * 0.414_214) % 1.0);
            signal_matrix(&gains, &truth).map_with_location(|r, c, v| {
                v * (1.0 + level * (x + 3.0 * r as f64 + c as f64).sin())
            })
        })
        .collect();
    let mut tracker =
        Tracker::new(gains, HemisphereMode::Fixed(Hemisphere::PLUS_X)).with_method(Method::Refined);
    let mut digest = Digest(0xcbf2_9ce4_8422_2325);
    let mut errors = 0usize;
    tracker.solve_batch(&inputs, |_, r| match r {
        Ok(s) => {
            let p = &s.pose;
            for v in p
                .position_m
                .iter()
                .chain(p.sensor_from_transmitter.matrix().iter())
            {
                digest.add(v.to_bits());
            }
            let u = s
                .uncertainty
                .expect("refined records carry their uncertainty");
            for v in u.position_std_m.iter().chain(&u.attitude_std_rad) {
                digest.add(v.to_bits());
            }
            digest.add(s.residual.to_bits());
            digest.add(s.distortion.map_or(1, f64::to_bits));
        }
        Err(e) => {
            errors += 1;
            for b in e.to_string().bytes() {
                digest.add(u64::from(b));
            }
        }
    });
    println!("{n} records, {errors} errors, digest {:016x}", digest.0);
}
