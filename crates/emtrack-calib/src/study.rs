//! The accuracy study of the calibrations: the gains (and the poses they give) from
//! the three points vs N known poses, at 0.01 %, 0.1 % and 1 % noise, and how the
//! three-point determinacy degrades as the offset shrinks; as Markdown.

use emtrack_core::calibration::{
    Observation, PointsFit, ThreePointSetup, three_point, three_point_signals,
};
use emtrack_core::nalgebra::{Matrix3, Vector3};
use emtrack_core::{GainMatrix, Pose, signal_matrix};
use emtrack_sim::{Noise, demo_trajectory, random_poses};
use rand::{SeedableRng, rngs::StdRng};

/// The three-point geometry of the study.
pub const STUDY_A_M: f64 = 0.2;
/// The three-point geometry of the study.
pub const STUDY_B_M: f64 = 0.3;
/// The transmitter offset of the study's three-point setup, metres.
pub const STUDY_OFFSET_M: [f64; 3] = [0.05, 0.03, 0.04];
/// The larger Δz of the study's second three-point row, metres.
pub const STUDY_FAR_DZ_M: f64 = 0.15;

#[derive(Default)]
struct Cell {
    gain_sq: f64,
    gain_n: usize,
    gain_max: f64,
    pos_sq: f64,
    att_sq: f64,
    pose_n: usize,
    offset_sq: f64,
    offset_n: usize,
    failures: usize,
}

fn rms(sum: f64, n: usize) -> f64 {
    if n == 0 {
        f64::NAN
    } else {
        (sum / n as f64).sqrt()
    }
}

/// Pose errors on the study's test trajectory with estimated gains.
fn pose_errors(truth: &GainMatrix, est: &GainMatrix, test: &[Pose], cell: &mut Cell) {
    for pose in test {
        let s = signal_matrix(truth, pose);
        match emtrack_core::closed_form(&s, est, &emtrack_core::Hemisphere::PLUS_X) {
            Ok(p) => {
                cell.pos_sq += (p.position_m - pose.position_m).norm_squared();
                cell.att_sq += p.attitude_error_rad(pose).powi(2);
                cell.pose_n += 1;
            }
            Err(_) => cell.failures += 1,
        }
    }
}

fn gain_errors(truth: &Matrix3<f64>, est: &Matrix3<f64>, cell: &mut Cell) {
    for (e, t) in est.iter().zip(truth.iter()) {
        let rel = (e - t) / t;
        cell.gain_sq += rel * rel;
        cell.gain_max = cell.gain_max.max(rel.abs());
        cell.gain_n += 1;
    }
}

/// The study as Markdown (deterministic for a seed).
pub fn study(seed: u64, trials: usize) -> String {
    let truth = GainMatrix::paper_simulation();
    let g = *truth.matrix();
    let test = demo_trajectory(200);
    let setup = ThreePointSetup::new(STUDY_A_M, STUDY_B_M);
    let offset = Vector3::from(STUDY_OFFSET_M);
    let mut md = String::new();
    md.push_str(&format!(
        "Gains of Table 1; noise Gaussian, σ = the given fraction of each matrix's largest element; {trials} trials per row (seed {seed}).\n\
         Three points: a = {STUDY_A_M} m, b = {STUDY_B_M} m, offset ({}, {}, {}) m (and Δz = {STUDY_FAR_DZ_M} m). Known poses: random, 0.15–0.5 m, any direction and orientation, full 3×3 fit.\n\
         Pose errors: the 200 noise-free poses of the demo trajectory solved with the estimated gains (closed form).\n\n",
        offset.x, offset.y, offset.z
    ));
    md.push_str("| noise | method | gain error RMS (%) | gain error max (%) | offset error RMS (mm) | position RMS (mm) | attitude RMS (°) | failed |\n");
    md.push_str("| --- | --- | --- | --- | --- | --- | --- | --- |\n");
    for (ni, noise) in [1e-4, 1e-3, 1e-2].into_iter().enumerate() {
        let far = Vector3::new(offset.x, offset.y, STUDY_FAR_DZ_M);
        let methods: [(&str, Option<Vector3<f64>>, usize); 5] = [
            ("three points", Some(offset), 0),
            ("three points, Δz = 150 mm", Some(far), 0),
            ("10 poses", None, 10),
            ("40 poses", None, 40),
            ("200 poses", None, 200),
        ];
        for (mi, &(method, three, n)) in methods.iter().enumerate() {
            let mut rng = StdRng::seed_from_u64(
                seed.wrapping_mul(1000)
                    .wrapping_add(10 * ni as u64 + mi as u64),
            );
            let mut cell = Cell::default();
            let mut failed_fits = 0;
            for _ in 0..trials {
                let est = if let Some(off) = three {
                    let s = three_point_signals(&g, &setup, &off)
                        .map(|m| Noise::Relative(noise).apply(&m, &mut rng));
                    match three_point(&s, &setup) {
                        Ok(r) => {
                            cell.offset_sq += (r.fit.offset_m - off).norm_squared();
                            cell.offset_n += 1;
                            r.fit.gains
                        }
                        Err(_) => {
                            failed_fits += 1;
                            continue;
                        }
                    }
                } else {
                    let obs: Vec<Observation> = random_poses(n, &mut rng)
                        .into_iter()
                        .map(|p| Observation {
                            position_m: p.position_m,
                            sensor_from_transmitter: p.sensor_from_transmitter,
                            s: Noise::Relative(noise).apply(&signal_matrix(&truth, &p), &mut rng),
                        })
                        .collect();
                    match PointsFit::default().fit(&obs) {
                        Ok(r) => r.gains,
                        Err(_) => {
                            failed_fits += 1;
                            continue;
                        }
                    }
                };
                gain_errors(&g, &est, &mut cell);
                match GainMatrix::new(est) {
                    Ok(e) => pose_errors(&truth, &e, &test, &mut cell),
                    Err(_) => failed_fits += 1,
                }
            }
            let offset_text = if three.is_some() {
                format!("{:.3}", 1e3 * rms(cell.offset_sq, cell.offset_n))
            } else {
                "—".into()
            };
            md.push_str(&format!(
                "| {}% | {} | {:.4} | {:.4} | {} | {:.3} | {:.4} | {} |\n",
                noise * 100.0,
                method,
                100.0 * rms(cell.gain_sq, cell.gain_n),
                100.0 * cell.gain_max,
                offset_text,
                1e3 * rms(cell.pos_sq, cell.pose_n),
                rms(cell.att_sq, cell.pose_n).to_degrees(),
                match (failed_fits, cell.failures) {
                    (0, 0) => "0".to_string(),
                    (f, 0) => format!("{f} of {trials} fits refused"),
                    (f, p) => format!("{f} of {trials} fits refused, {p} poses unsolved"),
                }
            ));
        }
    }

    md.push_str(
        "\nThree points, noise-free: how the determinacy degrades as the offset shrinks. \
                 Sensitivity = largest relative gain standard error per unit relative noise \
                 (so the gain error at 0.1 % noise ≈ sensitivity × 0.1 %); Δ in mm.\n\n",
    );
    md.push_str(
        "| Δx | Δy | Δz | sensitivity | gain error at 0.1 % noise (%) | weakest gain | result |\n",
    );
    md.push_str("| --- | --- | --- | --- | --- | --- | --- |\n");
    for d in [
        [50.0, 30.0, 150.0],
        [50.0, 30.0, 80.0],
        [50.0, 30.0, 40.0],
        [50.0, 30.0, 20.0],
        [50.0, 30.0, 10.0],
        [50.0, 30.0, 5.0],
        [50.0, 30.0, 1.0],
        [50.0, 30.0, 0.1],
        [50.0, 30.0, 0.0],
        [10.0, 30.0, 40.0],
        [1.0, 30.0, 40.0],
        [0.0, 30.0, 40.0],
        [50.0, 0.0, 40.0],
        [50.0, 200.0, 40.0],
        [50.0, 300.0, 40.0],
    ] {
        let off = Vector3::new(d[0], d[1], d[2]) / 1e3;
        let s = three_point_signals(&g, &setup, &off);
        let row = match three_point(&s, &setup) {
            Ok(r) => format!(
                "{:.3e} | {:.3} | G[{}][{}] | ok",
                r.fit.noise_sensitivity,
                r.fit.noise_sensitivity * 0.1,
                r.fit.weakest_gain.0,
                r.fit.weakest_gain.1
            ),
            Err(e) => {
                let msg = e.to_string();
                let short = msg.split(':').next().unwrap_or(&msg).to_string();
                format!("— | — | — | refused: {short}")
            }
        };
        md.push_str(&format!("| {} | {} | {} | {row} |\n", d[0], d[1], d[2]));
    }
    md
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_study_is_deterministic_and_lists_every_method() {
        let a = super::study(3, 2);
        assert_eq!(a, super::study(3, 2));
        for m in ["three points", "10 poses", "200 poses", "refused"] {
            assert!(a.contains(m), "{m}");
        }
    }
}
