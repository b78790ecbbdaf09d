//! Criterion benchmark of the characterized-coil solve (issue 13: ≤ 60 µs per pose for
//! the `docs/coils-example.toml` trio over 0.05–0.5 m; `emtrack bench --json` reports the
//! same path as `characterized_ns`).

use criterion::{Criterion, criterion_group, criterion_main};
use emtrack_core::{
    Coil, CoilModel, CoilShape, EulerAngles, GainMatrix, Hemisphere, Pose, Refine,
    SphericalPosition,
    nalgebra::{Matrix3, Vector3},
};
use std::hint::black_box;

/// The `docs/coils-example.toml` trio: 5 mm circles, 0.5° axis errors, 0.1 mm centre
/// offsets, ±5 % gains.
fn example_model() -> CoilModel {
    let t = 0.006_170_827_393;
    let circle = CoilShape::Circle { radius_m: 0.005 };
    let coil = |i: usize, axis: [f64; 3], centre: [f64; 3]| {
        Coil::new(i, Vector3::from(axis), Vector3::from(centre), circle).unwrap()
    };
    let tx = [
        coil(0, [1.0, t, t], [1e-4, 0.0, 0.0]),
        coil(1, [t, 1.0, -t], [0.0, -1e-4, 0.0]),
        coil(2, [-t, t, 1.0], [0.0, 6e-5, 8e-5]),
    ];
    let rx = [
        coil(0, [1.0, -t, t], [0.0, 1e-4, 0.0]),
        coil(1, [t, 1.0, t], [0.0, 0.0, -1e-4]),
        coil(2, [t, t, 1.0], [-8e-5, 6e-5, 0.0]),
    ];
    let gains = GainMatrix::from_factors(
        &Vector3::new(1.0, 1.05, 0.95),
        &Vector3::new(0.96, 1.05, 1.0),
    )
    .unwrap();
    CoilModel::new(gains, tx, rx)
}

/// 256 matrices from 5 cm to 0.5 m (log-uniform), assorted directions and attitudes,
/// with a deterministic 0.1 % perturbation.
fn inputs(model: &CoilModel) -> Vec<Matrix3<f64>> {
    (0..256)
        .map(|k| {
            let k = k as f64;
            let truth = Pose::from_spherical_euler(
                SphericalPosition::from_degrees(
                    0.05 * 10f64.powf(k / 255.0),
                    -80.0 + 0.61 * k,
                    10.0 + 0.63 * k,
                ),
                EulerAngles::from_degrees(1.37 * k - 180.0, 0.7 * k - 89.0, 179.0 - 1.3 * k),
            );
            let s = model.signals(&truth).unwrap();
            let scale = 1e-3 * s.amax();
            s.map_with_location(|r, c, v| v + scale * (k + 3.0 * r as f64 + c as f64).sin())
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let model = example_model();
    let inputs = inputs(&model);
    let refine = Refine::default();
    let mut i = 0;
    c.bench_function("characterized_pose", |b| {
        b.iter(|| {
            i = (i + 1) & 255;
            black_box(refine.solve_model(
                black_box(&inputs[i]),
                &model,
                model.gains(),
                &Hemisphere::PLUS_X,
            ))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
