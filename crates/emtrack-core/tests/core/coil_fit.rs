//! Issue 7, item 4: characterization (gains, coil centres and axes) from known poses.

use emtrack_core::calibration::{CoilFit, CoilFitResult, FitError, Observation, axis_tangents};
use emtrack_core::nalgebra::{Matrix3, Rotation3, Vector3};
use emtrack_core::{Coil, CoilModel, CoilShape, GainMatrix, Pose};
use rand::{Rng, SeedableRng, rngs::StdRng};

const RADIUS_M: f64 = 0.005;

/// The trio of `docs/coils-example.toml`.
fn example_trio() -> CoilModel {
    let a = 0.006170827393;
    let shape = CoilShape::Circle { radius_m: RADIUS_M };
    let c = |i, axis: [f64; 3], centre: [f64; 3]| {
        Coil::new(i, Vector3::from(axis), Vector3::from(centre), shape).unwrap()
    };
    let tx = [
        c(0, [1.0, a, a], [1e-4, 0.0, 0.0]),
        c(1, [a, 1.0, -a], [0.0, -1e-4, 0.0]),
        c(2, [-a, a, 1.0], [0.0, 6e-5, 8e-5]),
    ];
    let rx = [
        c(0, [1.0, -a, a], [0.0, 1e-4, 0.0]),
        c(1, [a, 1.0, a], [0.0, 0.0, -1e-4]),
        c(2, [a, a, 1.0], [-8e-5, 6e-5, 0.0]),
    ];
    let ct = Vector3::new(1.0, 1.05, 0.95);
    let kr = Vector3::new(0.96, 1.05, 1.0);
    let gains = GainMatrix::new(Matrix3::from_fn(|r, t| kr[r] * ct[t])).unwrap();
    CoilModel::new(gains, tx, rx)
}

/// The nominal start: the same shapes on the coordinate axes at the origin, unit gains.
fn nominal() -> CoilModel {
    let shape = CoilShape::Circle { radius_m: RADIUS_M };
    let c = |i| Coil::new(i, *Coil::ideal(i).axis(), Vector3::zeros(), shape).unwrap();
    CoilModel::new(
        GainMatrix::isotropic(1.0).unwrap(),
        [c(0), c(1), c(2)],
        [c(0), c(1), c(2)],
    )
}

fn gaussian(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// `n` random poses 6–30 cm away, any direction and orientation; signals of `truth`
/// with Gaussian noise of `noise` × each matrix's largest element.
fn observations(truth: &CoilModel, n: usize, noise: f64, seed: u64) -> Vec<Observation> {
    let mut rng = StdRng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let d = loop {
                let v = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
                if v.norm() > 0.1 && v.norm() <= 1.0 {
                    break v.normalize();
                }
            };
            let p = d * rng.random_range(0.06..0.3);
            let rot = Rotation3::from_euler_angles(
                rng.random_range(-3.1..3.1),
                rng.random_range(-1.5..1.5),
                rng.random_range(-3.1..3.1),
            );
            let s = truth.signals(&Pose::new(p, rot)).unwrap();
            let sigma = noise * s.amax();
            let s = s.map(|v| v + sigma * gaussian(&mut rng));
            Observation {
                position_m: p,
                sensor_from_transmitter: rot,
                s,
            }
        })
        .collect()
}

/// Errors of the fit against the truth, each divided by its standard error when
/// `normalized`: (gains relative, centres m, axes rad along the fitted axis's tangents).
struct Errors {
    gain: f64,
    centre: f64,
    axis: f64,
    /// Largest |error| / standard error over all 39 parameters, and their RMS.
    worst_z: f64,
    rms_z: f64,
}

fn errors(fit: &CoilFitResult, truth: &CoilModel) -> Errors {
    let (g, gt) = (fit.model.gains().matrix(), truth.gains().matrix());
    let mut z = Vec::new();
    let mut gain: f64 = 0.0;
    for i in 0..9 {
        let (r, t) = (i / 3, i % 3);
        gain = gain.max(((g[(r, t)] - gt[(r, t)]) / gt[(r, t)]).abs());
        z.push((g[(r, t)] - gt[(r, t)]) / fit.gain_std_err[(r, t)]);
    }
    let (mut centre, mut axis): (f64, f64) = (0.0, 0.0);
    for k in 0..6 {
        let (c, ct, ce, ae) = if k < 3 {
            (
                &fit.model.transmitter()[k],
                &truth.transmitter()[k],
                fit.transmitter_centre_std_err_m[k],
                fit.transmitter_axis_std_err_rad[k],
            )
        } else {
            (
                &fit.model.receiver()[k - 3],
                &truth.receiver()[k - 3],
                fit.receiver_centre_std_err_m[k - 3],
                fit.receiver_axis_std_err_rad[k - 3],
            )
        };
        let dc = ct.centre_m() - c.centre_m();
        centre = centre.max(dc.amax());
        let (e1, e2) = axis_tangents(c.axis());
        let da = [ct.axis().dot(&e1), ct.axis().dot(&e2)];
        axis = axis.max(da[0].abs()).max(da[1].abs());
        for i in 0..3 {
            z.push(dc[i] / ce[i]);
        }
        z.push(da[0] / ae[0]);
        z.push(da[1] / ae[1]);
    }
    let worst_z = z.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let rms_z = (z.iter().map(|v| v * v).sum::<f64>() / z.len() as f64).sqrt();
    Errors {
        gain,
        centre,
        axis,
        worst_z,
        rms_z,
    }
}

#[test]
fn issue7_characterization_noise_free_recovers_the_example_trio() {
    let truth = example_trio();
    let obs = observations(&truth, 60, 0.0, 7);
    let t0 = std::time::Instant::now();
    let fit = CoilFit::default().fit(&nominal(), &obs).unwrap();
    let e = errors(&fit, &truth);
    println!(
        "noise-free, 60 poses: {} iterations, {:.2} s; max errors: gains {:.1e} (relative), centres {:.1e} m, axes {:.1e} rad; residual RMS {:.1e}",
        fit.iterations,
        t0.elapsed().as_secs_f64(),
        e.gain,
        e.centre,
        e.axis,
        fit.residual_rms
    );
    assert!(e.centre <= 1e-7, "centre error {:.1e} m", e.centre);
    assert!(e.axis <= 1e-7, "axis error {:.1e} rad", e.axis);
    assert!(e.gain <= 1e-7, "gain error {:.1e}", e.gain);
    assert!(fit.residual_rms < 1e-10);
    assert_eq!(fit.unknowns, 39);
    assert_eq!(fit.points, 60);
}

#[test]
fn issue7_characterization_noisy_errors_within_three_standard_errors() {
    let truth = example_trio();
    let obs = observations(&truth, 60, 1e-4, 11);
    let fit = CoilFit::default().fit(&nominal(), &obs).unwrap();
    let e = errors(&fit, &truth);
    let worst_se_centre = fit
        .transmitter_centre_std_err_m
        .iter()
        .chain(&fit.receiver_centre_std_err_m)
        .fold(0.0f64, |m, v| m.max(v.amax()));
    let worst_se_axis = fit
        .transmitter_axis_std_err_rad
        .iter()
        .chain(&fit.receiver_axis_std_err_rad)
        .fold(0.0f64, |m, v| m.max(v.amax()));
    println!(
        "0.01 % noise, 60 poses: max errors gains {:.1e}, centres {:.1e} m, axes {:.1e} rad; largest standard errors centres {:.1e} m, axes {:.1e} rad; |error|/SE worst {:.2}, RMS {:.2}; σ̂ {:.2e}",
        e.gain, e.centre, e.axis, worst_se_centre, worst_se_axis, e.worst_z, e.rms_z, fit.sigma
    );
    assert!(
        e.worst_z <= 3.0,
        "an error is {:.2} standard errors",
        e.worst_z
    );
    assert!((0.5..1.5).contains(&e.rms_z), "RMS z {:.2}", e.rms_z);
    // σ̂ estimates the noise (1e-4 of the largest element, the relative weighting).
    assert!((0.8e-4..1.2e-4).contains(&fit.sigma), "σ̂ {:.2e}", fit.sigma);
}

#[test]
fn issue7_characterization_too_few_points_is_refused() {
    let truth = example_trio();
    let fitter = CoilFit::default();
    assert_eq!(fitter.min_points(), 7);
    let obs = observations(&truth, 6, 0.0, 3);
    match fitter.fit(&nominal(), &obs) {
        Err(FitError::TooFewPoints {
            points: 6,
            needed: 7,
            unknowns: 39,
            ..
        }) => {}
        other => panic!("{other:?}"),
    }
}

#[test]
fn issue7_characterization_repeated_pose_is_undetermined() {
    let truth = example_trio();
    let one = observations(&truth, 1, 0.0, 5)[0];
    match CoilFit::default().fit(&nominal(), &[one; 8]) {
        Err(e @ FitError::Undetermined { .. }) => {
            assert!(e.to_string().contains("do not determine"), "{e}");
        }
        other => panic!("{other:?}"),
    }
}
