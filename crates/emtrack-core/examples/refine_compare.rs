//! Old and new refinements compared on many records: `write FILE` stores every
//! record's refined pose, standard deviations, iterations and objective
//! `‖S − Ŝ(pose)‖²` (recomputed from the returned pose); `diff OLD NEW` reports the
//! largest position and attitude differences and how the objectives compare, per set
//! (0.1 % and 1 % noise, near and far, pitch ±90°).
//!
//!     cargo run --release -p emtrack-core --features std --example refine_compare write /tmp/old.bin
//!     (change the refinement)
//!     cargo run --release -p emtrack-core --features std --example refine_compare write /tmp/new.bin
//!     cargo run --release -p emtrack-core --features std --example refine_compare diff /tmp/old.bin /tmp/new.bin

use emtrack_core::nalgebra::{Matrix3, Rotation3, Vector3};
use emtrack_core::*;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Values stored per record.
const WIDTH: usize = 3 + 9 + 6 + 3;

/// The sets: name, distance range (m), relative noise, pitch (deg, `None` = random).
const SETS: [(&str, f64, f64, f64, Option<f64>); 8] = [
    ("0.1% 0.05-0.65 m", 0.05, 0.65, 1e-3, None),
    ("1%   0.05-0.65 m", 0.05, 0.65, 1e-2, None),
    ("0.1% near 0.02-0.08 m", 0.02, 0.08, 1e-3, None),
    ("0.1% far 0.8-2 m", 0.8, 2.0, 1e-3, None),
    ("1%   far 0.8-2 m", 0.8, 2.0, 1e-2, None),
    ("0.1% pitch +90", 0.05, 0.65, 1e-3, Some(90.0)),
    ("0.1% pitch -90", 0.05, 0.65, 1e-3, Some(-90.0)),
    ("1%   pitch +-90", 0.05, 0.65, 1e-2, Some(90.0)),
];

const PER_SET: usize = 50_000;

fn records(set: usize) -> Vec<Matrix3<f64>> {
    let (_, r0, r1, level, pitch) = SETS[set];
    let gains = GainMatrix::paper_simulation();
    let mut rng = StdRng::seed_from_u64(7 + set as u64);
    (0..PER_SET)
        .map(|k| {
            let pitch = match pitch {
                Some(p) if k % 2 == 1 && set == 7 => -p,
                Some(p) => p,
                None => rng.random_range(-90.0..90.0),
            };
            let truth = Pose::from_spherical_euler(
                SphericalPosition::from_degrees(
                    rng.random_range(r0..r1),
                    rng.random_range(-180.0..180.0),
                    rng.random_range(0.0..90.0),
                ),
                EulerAngles::from_degrees(
                    rng.random_range(-180.0..180.0),
                    pitch,
                    rng.random_range(-180.0..180.0),
                ),
            );
            let s = signal_matrix(&gains, &truth);
            let scale = s.amax();
            // Gaussian (Box–Muller) noise of `level` times the largest signal.
            s.map(|v| {
                let (u1, u2): (f64, f64) = (rng.random_range(1e-300..1.0), rng.random());
                let z = (-2.0 * u1.ln()).sqrt() * (core::f64::consts::TAU * u2).cos();
                v + level * scale * z
            })
        })
        .collect()
}

fn write(path: &str) {
    let gains = GainMatrix::paper_simulation();
    let h = Hemisphere::PLUS_X;
    let refine = Refine::default();
    let mut out = Vec::new();
    let mut iterations = vec![0usize; 10];
    for set in 0..SETS.len() {
        for s in records(set) {
            let mut row = [f64::NAN; WIDTH];
            if let Ok(start) = refine.start.solve(&s, &gains, &h) {
                let full = refine.refine_from(&s, &gains, &h, start);
                let (pose, ps, at) = refine.refine_std_from(&s, &gains, &h, start);
                assert_eq!(pose, full.pose);
                row[..3].copy_from_slice(pose.position_m.as_slice());
                row[3..12].copy_from_slice(pose.sensor_from_transmitter.matrix().as_slice());
                row[12..15].copy_from_slice(&ps);
                row[15..18].copy_from_slice(&at);
                row[18] = full.iterations as f64;
                row[19] = (s - signal_matrix(&gains, &pose)).norm_squared();
                row[20] = full.cost;
                iterations[full.iterations.min(9)] += 1;
            }
            out.extend(row.iter().flat_map(|v| v.to_le_bytes()));
        }
    }
    std::fs::write(path, out).unwrap();
    println!("accepted steps: {iterations:?}");
}

fn read(path: &str) -> Vec<[f64; WIDTH]> {
    let bytes = std::fs::read(path).unwrap();
    bytes
        .chunks(8 * WIDTH)
        .map(|c| {
            core::array::from_fn(|i| f64::from_le_bytes(c[8 * i..8 * i + 8].try_into().unwrap()))
        })
        .collect()
}

fn diff(a: &str, b: &str) {
    let (a, b) = (read(a), read(b));
    assert_eq!(a.len(), b.len());
    for (set, (name, ..)) in SETS.iter().enumerate() {
        let range = set * PER_SET..(set + 1) * PER_SET;
        let (mut dp, mut de, mut dstd, mut worse, mut better, mut rel_worst) =
            (0.0f64, 0.0f64, 0.0f64, 0usize, 0usize, 0.0f64);
        let (mut status, mut it_a, mut it_b) = (0usize, 0.0, 0.0);
        let level = SETS[set].3;
        let inputs = records(set);
        let (mut obj_worst, mut obj_best) = (0.0f64, 0.0f64);
        for ((x, y), s) in a[range.clone()].iter().zip(&b[range]).zip(&inputs) {
            if x[0].is_nan() != y[0].is_nan() {
                status += 1;
                continue;
            }
            if x[0].is_nan() {
                continue;
            }
            it_a += x[18];
            it_b += y[18];
            let d = ((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2) + (x[2] - y[2]).powi(2)).sqrt();
            dp = dp.max(d);
            let rx = Rotation3::from_matrix_unchecked(Matrix3::from_column_slice(&x[3..12]));
            let ry = Rotation3::from_matrix_unchecked(Matrix3::from_column_slice(&y[3..12]));
            // The angle of `RxᵀRy` from its skew part (`acos` of the trace loses half
            // the digits near the identity).
            let m = (rx.transpose() * ry).into_inner();
            let skew = Vector3::new(
                m[(2, 1)] - m[(1, 2)],
                m[(0, 2)] - m[(2, 0)],
                m[(1, 0)] - m[(0, 1)],
            );
            de = de.max(0.5 * skew.norm());
            for i in 12..18 {
                dstd = dstd.max(((x[i] - y[i]) / x[i]).abs());
            }
            // Objective: relative change (new − old)/old.
            // And in units of the noise variance σ² (the objective is ≈ 3σ²).
            let sigma2 = (level * s.amax()).powi(2);
            obj_worst = obj_worst.max((y[19] - x[19]) / sigma2);
            obj_best = obj_best.min((y[19] - x[19]) / sigma2);
            let rel = (y[19] - x[19]) / x[19];
            rel_worst = rel_worst.max(rel);
            if rel > 1e-12 {
                worse += 1;
            } else if rel < -1e-12 {
                better += 1;
            }
        }
        let n = PER_SET as f64;
        println!(
            "{name:24} |dp| max {dp:.2e} m, angle max {de:.2e} rad, std rel max {dstd:.2e}, \
             objective worse {worse} (max +{rel_worst:.1e} rel), better {better}, \
             Δobjective/σ² in [{obj_best:.1e}, {obj_worst:.1e}], \
             status changes {status}, mean steps {:.3} -> {:.3}",
            it_a / n,
            it_b / n
        );
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.iter().map(String::as_str).collect::<Vec<_>>()[..] {
        ["write", path] => write(path),
        ["diff", a, b] => diff(a, b),
        _ => {
            eprintln!("usage: refine_compare write FILE | diff OLD NEW");
            std::process::exit(2);
        }
    }
}
