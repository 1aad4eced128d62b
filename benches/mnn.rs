//! Criterion benchmarks of the 11-100-3 SN-MNN: one inference step and one
//! training step (forward, backward, SGD, spectral projection).

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;

use snmnn::mnn::{Mnn, MnnConfig, NormMode};

fn paper_net(gamma: Option<f64>) -> Mnn {
    let cfg = MnnConfig {
        n_inputs: 11,
        n_outputs: 3,
        hidden: vec![100],
        gamma,
        norm: NormMode::Exact,
        power_iterations: 1,
        output_memory: true,
        seed: 0,
    };
    match Mnn::new(cfg) {
        Ok(net) => net,
        Err(e) => panic!("benchmark network: {e}"),
    }
}

fn bench(c: &mut Criterion) {
    let x: Vec<f64> = (0..11).map(|i| (i as f64 * 0.37).sin()).collect();
    let mut net = paper_net(Some(1.0));
    c.bench_function("step 11-100-3", |b| {
        b.iter(|| {
            let y = net.step(black_box(&x)).map(|y| y[0]).unwrap_or(f64::NAN);
            black_box(y)
        })
    });
    // one training step = fit_epoch over a single sample (its fixed overhead
    // is a segment reset and argument checks)
    let y = [0.1, -0.2, 0.3];
    for (name, gamma) in [("train step 11-100-3 (SN)", Some(1.0)), ("train step 11-100-3 (plain)", None)] {
        let mut net = paper_net(gamma);
        c.bench_function(name, |b| {
            b.iter(|| {
                let l = net.fit_epoch(black_box(&x), &y, 1, &[1], 1e-3, 1e-4, false, 0);
                black_box(l.unwrap_or(f64::NAN))
            })
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
