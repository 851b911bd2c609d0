//! DLQR timings: the 4-state cart at Ts = 10 ms and the same cart with one sample of input
//! delay (5 states, singular F), as the controller designs them at start-up. Each iteration
//! is the whole `dlqr` call: input validation (PSD/PD and PBH tests), the doubling iteration,
//! the gain and the closed-loop eigenvalues.

use criterion::{Criterion, black_box, criterion_group, criterion_main};
use design::{DMatrix, DVector, Plant, discretize, dlqr, lqr};
use plant::CartParams;

fn bench(c: &mut Criterion) {
    let cart = Plant::cart(CartParams::default()).unwrap();
    let model = discretize(&cart, 0.01).unwrap();
    let delayed = model.with_input_delay(1);
    let r = DMatrix::identity(1, 1);
    let q4 = DMatrix::from_diagonal(&DVector::from_column_slice(&[1.0, 0.0, 1.0, 0.0]));
    let q5 = DMatrix::from_diagonal(&DVector::from_column_slice(&[1.0, 0.0, 1.0, 0.0, 0.0]));

    c.bench_function("dlqr cart 4 states, Ts = 10 ms", |b| {
        b.iter(|| dlqr(black_box(&model.f), black_box(&model.g), &q4, &r).unwrap())
    });
    c.bench_function("dlqr cart + 1 sample delay, 5 states", |b| {
        b.iter(|| dlqr(black_box(&delayed.f), black_box(&delayed.g), &q5, &r).unwrap())
    });
    c.bench_function("lqr cart 4 states (continuous)", |b| {
        b.iter(|| lqr(black_box(&cart.a), black_box(&cart.b), &q4, &r).unwrap())
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
