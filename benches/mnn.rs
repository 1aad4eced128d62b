//! Criterion benchmarks of the 11-100-3 SN-MNN: one inference step and one
//! training step (forward, backward, SGD, spectral projection).

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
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
    // training: one epoch over 1,000 samples, reported per sample
    let rows = 1000;
    let xs: Vec<f64> = (0..rows * 11).map(|i| (i as f64 * 0.37).sin()).collect();
    let ys: Vec<f64> = (0..rows * 3).map(|i| (i as f64 * 0.01).cos()).collect();
    let mut group = c.benchmark_group("train 11-100-3");
    group.throughput(Throughput::Elements(rows as u64));
    for (name, gamma) in [("sn", Some(1.0)), ("plain", None)] {
        let mut net = paper_net(gamma);
        group.bench_function(name, |b| {
            b.iter(|| {
                let l = net.fit_epoch(black_box(&xs), &ys, rows, &[rows], 1e-3, 1e-4, false, 0);
                black_box(l.unwrap_or(f64::NAN))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
