//! Criterion benchmarks of the solvers (docs/reference.md §6: closed-form pose with the
//! orthonormalized attitude ≤ 150 ns, refined pose ≤ 1.5 µs).

use criterion::{Criterion, criterion_group, criterion_main};
use emtrack_core::{GainMatrix, Hemisphere, Refine, closed_form, closed_form_batch};
use std::hint::black_box;

mod common;
use common::inputs;

fn bench(c: &mut Criterion) {
    let gains = GainMatrix::paper_simulation();
    let inputs = inputs();
    let mut i = 0;
    c.bench_function("closed_form_pose", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(closed_form(
                black_box(&inputs[i]),
                &gains,
                &Hemisphere::PLUS_X,
            ))
        })
    });
    // The 1024 matrices in one batch; the figure is per pose (criterion reports per
    // batch: divide by 1024).
    c.bench_function("closed_form_batch_1024", |b| {
        b.iter(|| {
            for r in closed_form_batch(black_box(&inputs), &gains, &Hemisphere::PLUS_X) {
                black_box(r.ok());
            }
        })
    });
    c.bench_function("refined_pose", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            black_box(Refine::default().solve(black_box(&inputs[i]), &gains, &Hemisphere::PLUS_X))
        })
    });
    // What a tracker's record costs: the fit and the standard deviations only.
    c.bench_function("refined_std_pose", |b| {
        let refine = Refine::default();
        b.iter(|| {
            i = (i + 1) & 1023;
            let s = black_box(&inputs[i]);
            let start = closed_form(s, &gains, &Hemisphere::PLUS_X).unwrap();
            black_box(refine.refine_std_from(s, &gains, &Hemisphere::PLUS_X, start))
        })
    });
    c.bench_function("closed_form_pose_and_angles", |b| {
        b.iter(|| {
            i = (i + 1) & 1023;
            let pose = closed_form(black_box(&inputs[i]), &gains, &Hemisphere::PLUS_X).unwrap();
            black_box((pose.spherical(), pose.euler(), pose.quat_wxyz()))
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
