//! Physics steps per second: one RK4 step of each plant (`cargo bench -p plant`).

use criterion::{Criterion, Throughput, black_box, criterion_group, criterion_main};
use plant::{CartParams, CartPlant, RotaryParams, RotaryPlant};

const STEPS: u64 = 1000;

fn cart(c: &mut Criterion) {
    let mut group = c.benchmark_group("physics");
    group.throughput(Throughput::Elements(STEPS));
    group.bench_function("cart_rk4_1000_steps", |b| {
        let mut plant = CartPlant::new(CartParams::document_000(), [0.0, 0.0, 0.05, 0.0]);
        b.iter(|| {
            for k in 0..STEPS {
                let u = if k % 2 == 0 { 0.3 } else { -0.3 };
                black_box(plant.step(black_box(u), 1e-3));
            }
        })
    });
    group.bench_function("rotary_rk4_1000_steps", |b| {
        let mut plant = RotaryPlant::new(RotaryParams::printed(), [0.0, 0.05, 0.0, 0.0]);
        b.iter(|| {
            for k in 0..STEPS {
                let v = if k % 2 == 0 { 1.0 } else { -1.0 };
                black_box(plant.step(black_box(v), 1e-3));
            }
        })
    });
    group.bench_function("rotary_static_friction_rk4_1000_steps", |b| {
        let params = RotaryParams {
            breakaway_voltage_v: 1.83,
            ..RotaryParams::printed()
        };
        let mut plant = RotaryPlant::new(params, [0.0, 0.05, 0.0, 0.0]);
        b.iter(|| {
            for k in 0..STEPS {
                let v = if (k / 100) % 2 == 0 { 3.0 } else { -3.0 };
                black_box(plant.step(black_box(v), 1e-3));
            }
        })
    });
    group.finish();
}

criterion_group!(benches, cart);
criterion_main!(benches);
