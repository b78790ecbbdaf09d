//! The batched closed form against the scalar one: the same poses to 1e-12 and the same
//! errors, record by record, over dense grids (the awkward angles included), noise,
//! and hostile lanes mixed with good ones.

use emtrack_core::{
    ClosedForm, EulerAngles, GainMatrix, Hemisphere, Pose, SolveError, SphericalPosition,
    closed_form_batch, nalgebra::Matrix3, signal_matrix, solver::LANES,
};
use proptest::prelude::*;

fn pose(r: f64, alpha: f64, beta: f64, yaw: f64, pitch: f64, roll: f64) -> Pose {
    Pose::from_spherical_euler(
        SphericalPosition::from_degrees(r, alpha, beta),
        EulerAngles::from_degrees(yaw, pitch, roll),
    )
}

/// Every batch result equals the scalar one: poses to 1e-12 (position relative to R,
/// rotation matrix elements), errors exactly.
fn assert_batch_matches(solver: ClosedForm, inputs: &[Matrix3<f64>], h: &Hemisphere) {
    let gains = GainMatrix::paper_simulation();
    let batch: Vec<_> = solver.solve_batch(inputs, &gains, h).collect();
    assert_eq!(batch.len(), inputs.len());
    for (i, (s, b)) in inputs.iter().zip(&batch).enumerate() {
        let scalar = solver.solve(s, &gains, h);
        match (&scalar, b) {
            (Ok(a), Ok(b)) => {
                let r = a.position_m.norm();
                let dp = (a.position_m - b.position_m).norm() / r;
                let dr = (a.sensor_from_transmitter.matrix() - b.sensor_from_transmitter.matrix())
                    .amax();
                assert!(dp <= 1e-12 && dr <= 1e-12, "record {i}: {dp:e} {dr:e}");
            }
            (a, b) => assert_eq!(a, b, "record {i}"),
        }
    }
}

#[test]
fn batch_equals_scalar_on_a_dense_grid_with_the_awkward_angles() {
    let gains = GainMatrix::paper_simulation();
    let mut inputs = Vec::new();
    // α, β on the axes and the gimbal-lock pitches, where single cofactor rows vanish.
    for alpha in [-180.0, -135.0, -90.0, -30.0, 0.0, 0.001, 45.0, 90.0, 179.0] {
        for beta in [-90.0, -89.999, -45.0, 0.0, 30.0, 89.9, 90.0] {
            for (yaw, pitch, roll) in [
                (0.0, 0.0, 0.0),
                (10.0, 30.0, 45.0),
                (-170.0, 90.0, 20.0),
                (90.0, -90.0, -90.0),
                (179.0, 0.0, 180.0),
            ] {
                for r in [0.05, 0.3, 1.5] {
                    inputs.push(signal_matrix(
                        &gains,
                        &pose(r, alpha, beta, yaw, pitch, roll),
                    ));
                }
            }
        }
    }
    for h in [Hemisphere::PLUS_X, Hemisphere::MINUS_Z] {
        assert_batch_matches(ClosedForm::default(), &inputs, &h);
        assert_batch_matches(ClosedForm::paper(), &inputs, &h);
    }
}

#[test]
fn hostile_lanes_do_not_poison_their_neighbours() {
    let gains = GainMatrix::paper_simulation();
    let good = signal_matrix(&gains, &pose(0.3, 30.0, 45.0, 10.0, 30.0, 45.0));
    let mut nan = good;
    nan[(1, 2)] = f64::NAN;
    let mut inf = good;
    inf[(0, 0)] = f64::INFINITY;
    let mut dead = good;
    dead.row_mut(1).fill(0.0);
    let saturated = good * 1e300; // F overflows past f64
    let tiny = good * 1e-300;
    let skewed = good.map_with_location(|r, c, v| v * if r == c { 1.6 } else { 0.7 });
    let mut inputs = vec![
        good,
        nan,
        good,
        Matrix3::zeros(),
        inf,
        good,
        dead,
        -good,
        saturated,
        tiny,
        skewed,
        Matrix3::repeat(3.0),
        good,
    ];
    // Every hostile record in every lane position, and a ragged tail.
    let n = inputs.len();
    for shift in 1..LANES {
        inputs.extend_from_within(shift..n);
    }
    assert_batch_matches(ClosedForm::default(), &inputs, &Hemisphere::PLUS_X);
    let batch: Vec<_> = closed_form_batch(&inputs, &gains, &Hemisphere::PLUS_X).collect();
    assert_eq!(batch[1], Err(SolveError::NonFinite { row: 1, col: 2 }));
    assert_eq!(batch[3], Err(SolveError::ZeroSignal));
    assert!(batch[0].is_ok() && batch[2].is_ok() && batch[5].is_ok() && batch[12].is_ok());
    assert!(
        closed_form_batch(&[], &gains, &Hemisphere::PLUS_X)
            .next()
            .is_none()
    );
}

proptest! {
    #[test]
    fn batch_equals_scalar_on_noisy_random_poses(
        records in prop::collection::vec(
            (0.05f64..1.5, -180.0f64..180.0, -90.0f64..90.0,
             -180.0f64..180.0, -90.0f64..90.0, -180.0f64..180.0,
             prop::array::uniform9(-1.0f64..1.0), 0.0f64..0.05),
            1..23,
        )
    ) {
        let gains = GainMatrix::paper_simulation();
        let inputs: Vec<_> = records
            .iter()
            .map(|&(r, a, b, y, p, rl, noise, level)| {
                let s = signal_matrix(&gains, &pose(r, a, b, y, p, rl));
                s.map_with_location(|i, j, v| v * (1.0 + level * noise[3 * i + j]))
            })
            .collect();
        assert_batch_matches(ClosedForm::default(), &inputs, &Hemisphere::PLUS_Y);
    }
}

/// `Tracker::solve_batch` gives the records of `Tracker::solve` called in order: both
/// methods, the `auto` hemisphere following a path across the x = 0 plane, failed
/// records (which keep the continuity state) in between.
#[test]
fn tracker_batch_equals_the_stream_of_single_solves() {
    use emtrack_core::{HemisphereMode, Method, Tracker};
    let gains = GainMatrix::paper_simulation();
    let mut inputs: Vec<Matrix3<f64>> = (0..41)
        .map(|k| {
            let k = k as f64;
            let truth = Pose::new(
                emtrack_core::nalgebra::Vector3::new(0.2 - 0.01 * k, 0.1 + 0.002 * k, 0.05),
                pose(1.0, 0.0, 0.0, 3.0 * k, 20.0, -10.0).sensor_from_transmitter,
            );
            let s = signal_matrix(&gains, &truth);
            s.map_with_location(|r, c, v| v * (1.0 + 1e-3 * (k + 3.0 * r as f64 + c as f64).sin()))
        })
        .collect();
    inputs[7] = Matrix3::zeros();
    inputs[20][(0, 0)] = f64::NAN;
    inputs[21] = -inputs[21];
    for method in [Method::ClosedForm, Method::Refined] {
        for mode in [
            HemisphereMode::Auto(Hemisphere::PLUS_X),
            HemisphereMode::Fixed(Hemisphere::PLUS_X),
        ] {
            let tracker = Tracker::new(gains, mode).with_method(method);
            let mut single = tracker.clone();
            let mut batched = tracker.clone();
            let expected: Vec<_> = inputs.iter().map(|s| single.solve(s)).collect();
            let mut got = Vec::new();
            // Two calls: the continuity carries over from one batch to the next.
            batched.solve_batch(&inputs[..18], |i, r| got.push((i, r)));
            batched.solve_batch(&inputs[18..], |i, r| got.push((18 + i, r)));
            assert_eq!(got.len(), inputs.len());
            let mut flips = 0;
            for ((i, b), a) in got.iter().zip(&expected) {
                match (a, b) {
                    (Ok(a), Ok(b)) => {
                        let dp = (a.pose.position_m - b.pose.position_m).norm();
                        assert!(dp <= 1e-12, "{method:?} {mode:?} record {i}: {dp:e}");
                        assert!((a.residual - b.residual).abs() <= 1e-12);
                        assert_eq!(a.distorted, b.distorted);
                        flips += usize::from(a.pose.position_m.x < 0.0);
                    }
                    (a, b) => assert_eq!(a, b, "{method:?} {mode:?} record {i}"),
                }
            }
            if matches!(mode, HemisphereMode::Auto(_)) {
                assert!(flips > 10, "the path crosses x = 0: {flips}");
            }
        }
    }
}
