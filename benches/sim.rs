//! Simulator throughput: a 10-minute flight at 500 Hz integration (50 Hz log),
//! and one controller + RK4 step.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use snmnn::sim::controller::Controller;
use snmnn::sim::dynamics::{Model, State};
use snmnn::sim::trajectory::Reference;
use snmnn::sim::{simulate, Gains, Pattern, SimConfig, Vehicle};

fn ten_minute_flights(c: &mut Criterion) {
    let mut group = c.benchmark_group("simulate_600s_500Hz");
    group.sample_size(10);
    for pattern in [Pattern::Random, Pattern::Circle] {
        let cfg = SimConfig {
            duration: 600.0,
            seed: 1,
            ..SimConfig::new(pattern)
        };
        group.bench_function(pattern.name(), |b| b.iter(|| simulate(black_box(&cfg))));
    }
    group.finish();
}

fn one_step(c: &mut Criterion) {
    let v = Vehicle::default();
    let model = Model::new(&v);
    let Ok(mut ctrl) = Controller::new(&v, Gains::default()) else {
        return;
    };
    let state = State::at_rest(Vector3::new(0.0, 0.0, 2.0), 0.0, v.hover_omega());
    let r = Reference {
        pos: Vector3::new(0.5, -0.2, 2.3),
        vel: Vector3::new(0.5, 0.0, 0.0),
        acc: Vector3::zeros(),
        yaw: 0.3,
    };
    let wind = Vector3::new(1.0, 0.5, 0.0);
    c.bench_function("controller_plus_rk4_step", |b| {
        b.iter(|| {
            let cmd = ctrl.update(black_box(&state), black_box(&r), 0.002);
            model.step_rk4(black_box(&state), &cmd, &wind, 0.002)
        })
    });
}

criterion_group!(benches, ten_minute_flights, one_step);
criterion_main!(benches);
