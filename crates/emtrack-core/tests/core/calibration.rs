//! Calibration (issue 3): the paper's three known points (eq. 18–20) and least squares
//! from known poses.

use emtrack_core::calibration::{
    FitError, GainModel, Observation, OffsetZSign, Param, PointsFit, ThreePointError,
    ThreePointSetup, coupling_gradient, three_point, three_point_closed_form, three_point_signals,
};
use emtrack_core::nalgebra::{Matrix3, Rotation3, Vector3};
use emtrack_core::{EulerAngles, GainMatrix, Pose, coupling_matrix};
use proptest::prelude::*;
use rand::{Rng, SeedableRng, rngs::StdRng};

fn table1() -> Matrix3<f64> {
    *GainMatrix::paper_simulation().matrix()
}

fn table3() -> Matrix3<f64> {
    *GainMatrix::paper_experiment().matrix()
}

fn max_rel(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    (a - b).component_div(b).amax()
}

fn rms_rel(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    ((a - b).component_div(b).norm_squared() / 9.0).sqrt()
}

fn gauss(rng: &mut StdRng) -> f64 {
    // Box–Muller.
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn noisy(s: &Matrix3<f64>, fraction: f64, rng: &mut StdRng) -> Matrix3<f64> {
    let sigma = fraction * s.amax();
    s.map(|v| v + sigma * gauss(rng))
}

const SETUP: ThreePointSetup = ThreePointSetup {
    a_m: 0.2,
    b_m: 0.3,
    z_sign: OffsetZSign::Auto,
};

#[test]
fn issue3_three_point_noise_free_table1_and_table3() {
    for (gains, offset) in [
        (table1(), Vector3::new(0.03, 0.02, 0.04)),
        (table3(), Vector3::new(0.05, -0.04, 0.03)),
        (table3(), Vector3::new(-0.02, 0.06, -0.05)),
        (table1(), Vector3::new(0.15, 0.1, 0.12)),
    ] {
        let s = three_point_signals(&gains, &SETUP, &offset);
        let (g0, d0) = three_point_closed_form(&s, &SETUP).unwrap();
        assert!(max_rel(&g0, &gains) < 1e-9, "closed form {g0} vs {gains}");
        assert!((d0 - offset).norm() < 1e-9, "closed form {d0} vs {offset}");
        let res = three_point(&s, &SETUP).unwrap();
        assert!(max_rel(&res.fit.gains, &gains) < 1e-6);
        assert!((res.fit.offset_m - offset).norm() < 1e-6);
        assert!(res.fit.residual_rms < 1e-12);
    }
}

#[test]
fn issue3_three_point_keeps_signs() {
    // A reversed receiver x coil: row x negative. The automatic sign rule picks the
    // offset with fewer negative gains, which is the true one.
    let mut g = table1();
    g.row_mut(0).neg_mut();
    let offset = Vector3::new(0.03, 0.02, 0.04);
    let s = three_point_signals(&g, &SETUP, &offset);
    let res = three_point(&s, &SETUP).unwrap();
    assert!(max_rel(&res.fit.gains, &g) < 1e-6, "{}", res.fit.gains);
    assert!((res.fit.offset_m - offset).norm() < 1e-6);

    // A reversed transmitter z coil looks like a reversed receiver z coil with −Δz:
    // refused without a sign, exact with one.
    let mut g = table3();
    g.column_mut(2).neg_mut();
    let offset = Vector3::new(0.03, 0.02, -0.04);
    let s = three_point_signals(&g, &SETUP, &offset);
    assert_eq!(
        three_point(&s, &SETUP).unwrap_err(),
        ThreePointError::ZSignAmbiguous
    );
    let setup = ThreePointSetup {
        z_sign: OffsetZSign::Negative,
        ..SETUP
    };
    let res = three_point(&s, &setup).unwrap();
    assert!(max_rel(&res.fit.gains, &g) < 1e-6, "{}", res.fit.gains);
    assert!((res.fit.offset_m - offset).norm() < 1e-6);

    // A full (not rank-one) gain matrix with mixed signs, and b < 0.
    let g = Matrix3::new(
        310.0, -250.0, 280.0, 190.0, 330.0, -270.0, 300.0, 260.0, 410.0,
    );
    let setup = ThreePointSetup {
        a_m: 0.25,
        b_m: -0.35,
        z_sign: OffsetZSign::Positive,
    };
    let offset = Vector3::new(-0.04, 0.03, 0.05);
    let s = three_point_signals(&g, &setup, &offset);
    let res = three_point(&s, &setup).unwrap();
    assert!(max_rel(&res.fit.gains, &g) < 1e-6, "{}", res.fit.gains);
    assert!((res.fit.offset_m - offset).norm() < 1e-6);
}

#[test]
fn issue3_three_point_dx_zero_is_determined() {
    // The paper's eq. 20 divides by Δx, but P1 and P2 (p_x = ±a) determine the gains.
    let offset = Vector3::new(0.0, 0.02, 0.04);
    let s = three_point_signals(&table1(), &SETUP, &offset);
    let res = three_point(&s, &SETUP).unwrap();
    assert!(max_rel(&res.fit.gains, &table1()) < 1e-6);
    assert!((res.fit.offset_m - offset).norm() < 1e-6);
    assert!(
        res.fit.noise_sensitivity < 100.0,
        "{}",
        res.fit.noise_sensitivity
    );
}

#[test]
fn issue3_three_point_degenerate_setups_are_refused() {
    let g = table1();
    // Δz = 0: four gains carry no signal.
    let s = three_point_signals(&g, &SETUP, &Vector3::new(0.03, 0.02, 0.0));
    let e = three_point(&s, &SETUP).unwrap_err();
    assert!(matches!(e, ThreePointError::ZeroOffsetZ { .. }), "{e}");
    assert!(e.to_string().contains("Δz is zero"), "{e}");
    // Δz tiny: determined in exact arithmetic, refused by its noise sensitivity.
    let s = three_point_signals(&g, &SETUP, &Vector3::new(0.03, 0.02, 1e-7));
    let e = three_point(&s, &SETUP).unwrap_err();
    assert!(matches!(e, ThreePointError::ZeroOffsetZ { .. }), "{e}");
    // Δy = b.
    let s = three_point_signals(&g, &SETUP, &Vector3::new(0.03, 0.3, 0.04));
    let e = three_point(&s, &SETUP).unwrap_err();
    assert!(matches!(e, ThreePointError::ZeroHeight { .. }), "{e}");
    // a = 0: the three points coincide.
    let setup = ThreePointSetup { a_m: 0.0, ..SETUP };
    let s = three_point_signals(&g, &setup, &Vector3::new(0.03, 0.02, 0.04));
    let e = three_point(&s, &setup).unwrap_err();
    assert!(matches!(e, ThreePointError::BadGeometry { .. }), "{e}");
    // The same point measured twice.
    let mut s = three_point_signals(&g, &SETUP, &Vector3::new(0.03, 0.02, 0.04));
    s[2] = s[1];
    assert_eq!(
        three_point(&s, &SETUP).unwrap_err(),
        ThreePointError::RepeatedPoints {
            first: 1,
            second: 2
        }
    );
    // NaN.
    s[2][(1, 0)] = f64::NAN;
    assert_eq!(
        three_point(&s, &SETUP).unwrap_err(),
        ThreePointError::NonFinite {
            point: 2,
            row: 1,
            col: 0
        }
    );
    // Zeros.
    let s = [Matrix3::zeros(); 3];
    assert!(three_point(&s, &SETUP).is_err());
}

/// Issue 10 item 11: overflowing signals were reported as "a repeated point?".
#[test]
fn issue10_three_point_overflow_is_not_a_repeated_point() {
    let g = table1();
    let good = three_point_signals(&g, &SETUP, &Vector3::new(0.03, 0.02, 0.04));
    for (k, scale) in [(0usize, 1e300), (1, 1e-300), (2, 1e200)] {
        let mut s = good;
        s[k] *= scale;
        let e = three_point(&s, &SETUP).unwrap_err();
        assert!(
            matches!(e, ThreePointError::OutOfRange { point, .. } if point == k),
            "P{k} × {scale:e}: {e}"
        );
        assert!(e.to_string().contains(&format!("point P{k}")), "{e}");
        assert!(!e.to_string().contains("repeated"), "{e}");
    }
    // Mixed ±1e308 everywhere: overflow, not a repeated point.
    let mut s = [Matrix3::from_element(1e308); 3];
    s[1][(0, 0)] = -1e308;
    let e = three_point(&s, &SETUP).unwrap_err();
    assert!(
        matches!(e, ThreePointError::OutOfRange { point: 0, .. }),
        "{e}"
    );
    // Large but representable signals that differ are not repeated points either.
    let s = good.map(|m| m * 1e140);
    if let Err(e) = three_point(&s, &SETUP) {
        assert!(!matches!(e, ThreePointError::RepeatedPoints { .. }), "{e}");
    }
}

#[test]
fn issue3_three_point_with_noise_is_close() {
    let mut rng = StdRng::seed_from_u64(3);
    let offset = Vector3::new(0.05, 0.03, 0.06);
    let clean = three_point_signals(&table1(), &SETUP, &offset);
    let s = clean.map(|m| noisy(&m, 1e-4, &mut rng));
    let res = three_point(&s, &SETUP).unwrap();
    assert!(
        max_rel(&res.fit.gains, &table1()) < 5e-3,
        "{}",
        res.fit.gains
    );
    assert!((res.fit.offset_m - offset).norm() < 1e-3);
    // The reported standard errors are of the size of the actual errors.
    let z = (res.fit.gains - table1()).component_div(&res.fit.gain_std_err);
    assert!(z.amax() < 6.0, "{z}");
}

#[test]
fn coupling_gradient_matches_finite_differences() {
    let mut rng = StdRng::seed_from_u64(11);
    for _ in 0..50 {
        let p = Vector3::new(
            rng.random_range(-0.5..0.5),
            rng.random_range(-0.5..0.5),
            rng.random_range(-0.5..0.5),
        );
        if p.norm() < 0.05 {
            continue;
        }
        let rot = EulerAngles {
            yaw_rad: rng.random_range(-3.0..3.0),
            pitch_rad: rng.random_range(-1.5..1.5),
            roll_rad: rng.random_range(-3.0..3.0),
        }
        .sensor_from_transmitter();
        let grad = coupling_gradient(rot.matrix(), &p);
        for c in 0..3 {
            let h = 1e-6 * p.norm();
            let mut e = Vector3::zeros();
            e[c] = h;
            let fp = coupling_matrix(&Pose::new(p + e, rot));
            let fm = coupling_matrix(&Pose::new(p - e, rot));
            let fd = (fp - fm) / (2.0 * h);
            let scale = fd.amax().max(grad[c].amax());
            assert!((fd - grad[c]).amax() < 1e-6 * scale, "{fd} vs {}", grad[c]);
        }
    }
}

#[test]
fn three_point_jacobian_matches_finite_differences() {
    // The polish's residual Jacobian wrt the offset is F's gradient (above) times G;
    // check the whole model: the signals of the three points vs Δ.
    let g = table3();
    let offset = Vector3::new(0.03, 0.02, 0.04);
    let q = SETUP.lab_points();
    for c in 0..3 {
        let h = 1e-7;
        let mut e = Vector3::zeros();
        e[c] = h;
        let sp = three_point_signals(&g, &SETUP, &(offset + e));
        let sm = three_point_signals(&g, &SETUP, &(offset - e));
        for k in 0..3 {
            let fd = (sp[k] - sm[k]) / (2.0 * h);
            let an =
                -g.component_mul(&coupling_gradient(&Matrix3::identity(), &(q[k] - offset))[c]);
            assert!((fd - an).amax() < 1e-5 * an.amax(), "{fd} vs {an}");
        }
    }
}

/// Random poses, 0.15–0.5 m from the transmitter in any direction, any orientation.
fn random_poses(n: usize, rng: &mut StdRng) -> Vec<Pose> {
    (0..n)
        .map(|_| {
            let d = loop {
                let v = Vector3::new(
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                    rng.random_range(-1.0..1.0),
                );
                let n: f64 = v.norm();
                if n > 0.1 && n <= 1.0 {
                    break v / n;
                }
            };
            let r = rng.random_range(0.15..0.5);
            let rot = Rotation3::from_euler_angles(
                rng.random_range(-3.1..3.1),
                rng.random_range(-1.5..1.5),
                rng.random_range(-3.1..3.1),
            );
            Pose::new(d * r, rot)
        })
        .collect()
}

fn observations(
    gains: &Matrix3<f64>,
    poses: &[Pose],
    offset: &Vector3<f64>,
    noise: f64,
    rng: &mut StdRng,
) -> Vec<Observation> {
    let g = GainMatrix::new(*gains).unwrap();
    poses
        .iter()
        .map(|p| Observation {
            // Lab position = transmitter-frame position + offset.
            position_m: p.position_m + offset,
            sensor_from_transmitter: p.sensor_from_transmitter,
            s: noisy(&emtrack_core::signal_matrix(&g, p), noise, rng),
        })
        .collect()
}

#[test]
fn issue3_points_40_noisy_poses_full_rank_one_and_offset() {
    let mut rng = StdRng::seed_from_u64(40);
    let poses = random_poses(40, &mut rng);
    // A full matrix (not rank one) for the full fit.
    let full = Matrix3::new(
        299.76, 356.78, 400.54, 308.91, 367.66, 412.76, 330.0, 360.0, 430.0,
    );
    let obs = observations(&full, &poses, &Vector3::zeros(), 1e-3, &mut rng);
    let fit = PointsFit::default().fit(&obs).unwrap();
    let e = rms_rel(&fit.gains, &full);
    assert!(e <= 1e-3, "full fit RMS relative error {e}");
    assert!(fit.factors.is_none());
    assert!(
        (fit.residual_rms - 1e-3).abs() < 3e-4,
        "{}",
        fit.residual_rms
    );
    let z = (fit.gains - full).component_div(&fit.gain_std_err);
    assert!(z.amax() < 5.0, "{z}");

    // Rank-one fit of the paper's (rank-one) Table 1.
    let obs = observations(&table1(), &poses, &Vector3::zeros(), 1e-3, &mut rng);
    let rank_one = PointsFit {
        model: GainModel::RankOne,
        ..PointsFit::default()
    };
    let fit = rank_one.fit(&obs).unwrap();
    let e = rms_rel(&fit.gains, &table1());
    assert!(e <= 1e-3, "rank-one fit RMS relative error {e}");
    let (k, c) = fit.factors.unwrap();
    assert_eq!(c.x, 1.0);
    assert!((k * c.transpose() - fit.gains).norm() < 1e-9);

    // Offset fit, full and rank-one.
    let offset = Vector3::new(0.04, -0.03, 0.05);
    let obs = observations(&table1(), &poses, &offset, 1e-3, &mut rng);
    for model in [GainModel::Full, GainModel::RankOne] {
        let fit = PointsFit {
            model,
            fit_offset: true,
            ..PointsFit::default()
        }
        .fit(&obs)
        .unwrap();
        let e = rms_rel(&fit.gains, &table1());
        assert!(e <= 1e-3, "{model:?} offset fit RMS relative error {e}");
        assert!((fit.offset_m - offset).norm() < 1e-3, "{}", fit.offset_m);
        assert!(fit.offset_std_err_m.amax() < 1e-3);
    }
}

#[test]
fn issue3_points_large_offset_is_found() {
    // An offset as large as the distances: LM from Δ = 0 alone stalls; the gain-free
    // offset estimate (closed form with unit gains) starts it in the right basin.
    let mut rng = StdRng::seed_from_u64(8);
    let poses = random_poses(40, &mut rng);
    for offset in [Vector3::new(0.3, 0.3, 0.3), Vector3::new(-0.5, 0.2, 0.4)] {
        let obs = observations(&table1(), &poses, &offset, 1e-3, &mut rng);
        let rough = emtrack_core::calibration::offset_estimate(&obs).unwrap();
        assert!((rough - offset).norm() < 0.1 * offset.norm(), "{rough}");
        for model in [GainModel::Full, GainModel::RankOne] {
            let fit = PointsFit {
                model,
                fit_offset: true,
                ..PointsFit::default()
            }
            .fit(&obs)
            .unwrap();
            assert!(
                (fit.offset_m - offset).norm() < 1e-3,
                "{model:?}: {}",
                fit.offset_m
            );
            assert!(rms_rel(&fit.gains, &table1()) <= 1e-3);
        }
    }
}

#[test]
fn issue3_points_noise_free_is_exact() {
    let mut rng = StdRng::seed_from_u64(5);
    let poses = random_poses(12, &mut rng);
    let offset = Vector3::new(0.02, 0.01, -0.03);
    // Table 3 is not exactly rank one (its integers are rounded): an exact K·Cᵀ for
    // the rank-one model.
    let rank_one = Vector3::new(300.0, -315.0, 330.0) * Vector3::new(1.0, 1.2, 1.35).transpose();
    for (model, gains) in [(GainModel::Full, table3()), (GainModel::RankOne, rank_one)] {
        let obs = observations(&gains, &poses, &offset, 0.0, &mut rng);
        let fit = PointsFit {
            model,
            fit_offset: true,
            ..PointsFit::default()
        }
        .fit(&obs)
        .unwrap();
        assert!(
            max_rel(&fit.gains, &gains) < 1e-9,
            "{model:?}: {}",
            fit.gains
        );
        assert!((fit.offset_m - offset).norm() < 1e-9);
    }
}

#[test]
fn issue3_points_too_few_and_degenerate() {
    let mut rng = StdRng::seed_from_u64(6);
    let poses = random_poses(3, &mut rng);
    let obs = observations(&table1(), &poses, &Vector3::zeros(), 0.0, &mut rng);
    let e = PointsFit::default().fit(&obs[..1]).unwrap_err();
    assert_eq!(
        e,
        FitError::TooFewPoints {
            points: 1,
            needed: 2,
            unknowns: 9,
            model: "full 3×3"
        }
    );
    assert!(e.to_string().contains("needs at least 2 points"), "{e}");
    assert!(PointsFit::default().fit(&[]).is_err());
    // Rank-one needs one point (9 numbers, 5 unknowns).
    let rank_one = PointsFit {
        model: GainModel::RankOne,
        ..PointsFit::default()
    };
    assert!(rank_one.fit(&obs[..1]).is_ok());
    // The same pose repeated cannot determine an offset.
    let same = vec![obs[0]; 5];
    let e = PointsFit {
        fit_offset: true,
        ..PointsFit::default()
    }
    .fit(&same)
    .unwrap_err();
    assert!(matches!(e, FitError::Undetermined { .. }), "{e}");
    // NaN.
    let mut bad = obs.clone();
    bad[1].s[(0, 0)] = f64::NAN;
    assert_eq!(
        PointsFit::default().fit(&bad).unwrap_err(),
        FitError::NonFinite {
            point: 1,
            what: "the signal matrix"
        }
    );
    // A gain no pose measures: every pose on the transmitter's x axis, aligned, has
    // F[x][y] = 0.
    let on_axis: Vec<Observation> = [0.2, 0.3, 0.4]
        .iter()
        .map(|&x| {
            let pose = Pose::new(Vector3::new(x, 0.0, 0.0), Rotation3::identity());
            Observation {
                position_m: pose.position_m,
                sensor_from_transmitter: pose.sensor_from_transmitter,
                s: emtrack_core::signal_matrix(&GainMatrix::paper_simulation(), &pose),
            }
        })
        .collect();
    let e = PointsFit::default().fit(&on_axis).unwrap_err();
    assert!(
        matches!(
            e,
            FitError::Undetermined {
                param: Param::Gain { .. },
                ..
            }
        ),
        "{e}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn three_point_never_panics(
        v in proptest::collection::vec(prop_oneof![
            -1e3f64..1e3,
            Just(0.0),
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(1e-300),
            Just(1e300),
        ], 27),
        a in prop_oneof![-1.0f64..1.0, Just(0.0), Just(f64::NAN)],
        b in prop_oneof![-1.0f64..1.0, Just(0.0)],
    ) {
        let s = [0, 1, 2].map(|k| Matrix3::from_row_slice(&v[9 * k..9 * k + 9]));
        let setup = ThreePointSetup { a_m: a, b_m: b, z_sign: OffsetZSign::Auto };
        if let Ok(res) = three_point(&s, &setup) {
            prop_assert!(res.fit.gains.iter().all(|x| x.is_finite()));
            prop_assert!(res.fit.offset_m.iter().all(|x| x.is_finite()));
        }
    }

    #[test]
    fn points_fit_never_panics(
        v in proptest::collection::vec(prop_oneof![-1e3f64..1e3, Just(0.0), Just(f64::NAN)], 24),
        rank_one in any::<bool>(),
        fit_offset in any::<bool>(),
    ) {
        let obs: Vec<Observation> = v
            .chunks(12)
            .map(|c| Observation {
                position_m: Vector3::new(c[0], c[1], c[2]),
                sensor_from_transmitter: Rotation3::identity(),
                s: Matrix3::from_row_slice(&c[3..12]),
            })
            .collect();
        let fit = PointsFit {
            model: if rank_one { GainModel::RankOne } else { GainModel::Full },
            fit_offset,
            max_iterations: 30,
            ..PointsFit::default()
        };
        if let Ok(r) = fit.fit(&obs) {
            prop_assert!(r.gains.iter().all(|x| x.is_finite()));
        }
    }
}
