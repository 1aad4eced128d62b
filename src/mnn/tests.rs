use super::kernels::{with_isa, Isa};
use super::*;
use approx::assert_relative_eq;

fn cfg(hidden: Vec<usize>, gamma: Option<f64>, norm: NormMode, output_memory: bool) -> MnnConfig {
    MnnConfig {
        n_inputs: 5,
        n_outputs: 3,
        hidden,
        gamma,
        norm,
        power_iterations: 1,
        output_memory,
        seed: 11,
    }
}

/// A smooth multi-channel sequence: inputs and targets of a toy dynamical
/// system, row-major.
fn toy_data(rows: usize, n_in: usize, n_out: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = Rng::new(seed);
    let phases: Vec<f64> = (0..n_in).map(|_| rng.uniform_range(0.0, 6.0)).collect();
    let mut x = Vec::with_capacity(rows * n_in);
    let mut y = Vec::with_capacity(rows * n_out);
    for k in 0..rows {
        let t = k as f64 * 0.05;
        for (j, p) in phases.iter().enumerate() {
            x.push((t * (1.0 + 0.3 * j as f64) + p).sin() + 0.05 * rng.normal());
        }
        for o in 0..n_out {
            y.push((t * (0.7 + 0.2 * o as f64)).cos() * 0.8);
        }
    }
    (x, y)
}

fn half_sq(net: &Mnn, t: &[f64]) -> f64 {
    net.state
        .y
        .iter()
        .zip(t)
        .map(|(y, t)| 0.5 * (y - t) * (y - t))
        .sum()
}

/// Runs a few steps so the memory state is not trivial and returns it.
fn warmed(net: &mut Mnn, x: &[f64], n_in: usize) -> State {
    net.reset();
    for k in 0..7 {
        net.step(&x[k * n_in..(k + 1) * n_in]).unwrap();
    }
    net.state()
}

#[test]
fn gradients_match_finite_differences() {
    for (hidden, om) in [
        (vec![6], true),
        (vec![6, 4], true),
        (vec![6], false),
        (vec![], true),
    ] {
        let mut net = Mnn::new(cfg(hidden.clone(), None, NormMode::Exact, om)).unwrap();
        // non-zero c and biases so every gradient path is exercised
        net.c = DVector::from_fn(3, |i, _| 0.3 - 0.2 * i as f64);
        for l in &mut net.layers {
            l.b = DVector::from_fn(l.b.len(), |i, _| 0.05 * i as f64 - 0.1);
        }
        let (x, y) = toy_data(20, 5, 3, 5);
        let s0 = warmed(&mut net, &x, 5);
        let (xk, tk) = (&x[40..45], &y[24..27]);
        net.step(xk).unwrap();
        net.backward(tk);
        let st = net.state.clone();
        let h = 1e-6;
        let fd = |net: &mut Mnn, f: &dyn Fn(&mut Mnn, f64)| -> f64 {
            let loss = |sign: f64, net: &mut Mnn| {
                let mut m = net.clone();
                f(&mut m, sign * h);
                m.set_state(s0.clone()).unwrap();
                m.step(xk).unwrap();
                half_sq(&m, tk)
            };
            (loss(1.0, net) - loss(-1.0, net)) / (2.0 * h)
        };
        let tol = |a: f64, b: f64| (a - b).abs() <= 1e-6 * (1.0 + a.abs().max(b.abs()));
        for li in 0..net.layers.len() {
            let d = net.delta[li].clone();
            let (inp, mem) = (st.n[li].clone(), st.r[li].clone());
            for i in 0..d.len() {
                for j in 0..inp.len() {
                    let g = fd(&mut net, &|m: &mut Mnn, e| m.layers[li].w[(i, j)] += e);
                    assert!(
                        tol(g, d[i] * inp[j]),
                        "W{} ({i},{j}): fd {g} vs {}",
                        li + 1,
                        d[i] * inp[j]
                    );
                    let g = fd(&mut net, &|m: &mut Mnn, e| m.layers[li].q[(i, j)] += e);
                    assert!(tol(g, d[i] * mem[j]), "Q{} ({i},{j})", li + 1);
                }
                let g = fd(&mut net, &|m: &mut Mnn, e| m.layers[li].b[i] += e);
                assert!(tol(g, d[i]), "b{} {i}", li + 1);
            }
            // memory coefficients of level li feed layer li + 1
            for i in 0..net.a[li].len() {
                let analytic = net.gmem[li][i] * st.dmem[li][i];
                let g = fd(&mut net, &|m: &mut Mnn, e| m.a[li][i] += e);
                assert!(tol(g, analytic), "a{li} {i}: fd {g} vs {analytic}");
            }
        }
        if om {
            let big_l = net.layers.len();
            let e = net.delta[big_l - 1].clone();
            for i in 0..3 {
                let g = fd(&mut net, &|m: &mut Mnn, d| m.c[i] += d);
                assert!(tol(g, e[i] * st.r[big_l][i]), "c {i}");
                let analytic = e[i] * net.c[i] * st.dmem[big_l][i];
                let g = fd(&mut net, &|m: &mut Mnn, d| m.a[big_l][i] += d);
                assert!(tol(g, analytic), "a{big_l} {i}: fd {g} vs {analytic}");
            }
        }
    }
}

/// The default learning rate of `fit` (SPEC §9).
const LR: f64 = 1e-3;

fn train_steps(net: &mut Mnn, rows: usize, mut each: impl FnMut(&Mnn, usize)) {
    let (n_in, n_out) = (net.cfg.n_inputs, net.cfg.n_outputs);
    let (x, y) = toy_data(rows, n_in, n_out, 9);
    net.reset();
    let mut rescale = net.no_rescale();
    for k in 0..rows {
        net.x.copy_from_slice(&x[k * n_in..(k + 1) * n_in]);
        net.forward();
        net.backward(&y[k * n_out..(k + 1) * n_out]);
        net.update(LR, 1e-4, &mut rescale);
        net.apply_rescale(&mut rescale);
        each(net, k);
    }
}

#[test]
fn exact_mode_holds_every_matrix_at_target_norm() {
    for gamma in [0.5, 1.0, 4.0] {
        let mut c = cfg(vec![100], Some(gamma), NormMode::Exact, true);
        c.n_inputs = 11;
        let mut net = Mnn::new(c).unwrap();
        let s = net.cfg.target_norm().unwrap();
        train_steps(&mut net, 300, |net, k| {
            for (w, q) in net.spectral_norms().unwrap() {
                assert!((w - s).abs() <= 1e-3 * s, "step {k}: W norm {w} vs {s}");
                assert!((q - s).abs() <= 1e-3 * s, "step {k}: Q norm {q} vs {s}");
            }
        });
    }
}

#[test]
fn clip_mode_never_exceeds_target_norm() {
    let mut net = Mnn::new(cfg(vec![30, 20], Some(0.8), NormMode::Clip, true)).unwrap();
    let s = net.cfg.target_norm().unwrap();
    train_steps(&mut net, 300, |net, k| {
        for (w, q) in net.spectral_norms().unwrap() {
            assert!(
                w <= s * (1.0 + 1e-3) && q <= s * (1.0 + 1e-3),
                "step {k}: {w} {q} > {s}"
            );
        }
    });
}

#[test]
fn memory_coefficients_stay_in_unit_interval() {
    let mut net = Mnn::new(cfg(vec![10], Some(1.0), NormMode::Exact, true)).unwrap();
    // a large memory learning rate pushes coefficients against both bounds
    let (x, y) = toy_data(400, 5, 3, 2);
    for e in 0..3 {
        net.fit_epoch(&x, &y, 400, &[400], 1e-2, 5.0, false, e)
            .unwrap();
        for a in &net.a {
            assert!(a.iter().all(|v| (0.0..=1.0).contains(v)));
        }
    }
    let at_bound = net
        .a
        .iter()
        .flat_map(|a| a.iter())
        .filter(|v| **v == 0.0 || **v == 1.0)
        .count();
    assert!(at_bound > 0, "the test should exercise the clipping");
}

#[test]
fn jacobian_norm_never_exceeds_lipschitz_bound() {
    for gamma in [Some(1.0), Some(3.0), None] {
        let mut c = cfg(vec![40, 20], gamma, NormMode::Exact, true);
        c.n_inputs = 11;
        let mut net = Mnn::new(c).unwrap();
        let (x, y) = toy_data(600, 11, 3, 4);
        for e in 0..2 {
            net.fit_epoch(&x, &y, 600, &[300, 300], 1e-2, 1e-3, true, e)
                .unwrap();
        }
        let bound = net.lipschitz_bound().unwrap();
        if let Some(g) = gamma {
            assert!(bound <= g * (1.0 + 1e-3), "bound {bound} > gamma {g}");
        }
        net.reset();
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for k in 0..200 {
            let xk = &x[k * 11..(k + 1) * 11];
            let s = net.state();
            let mut jac = DMatrix::zeros(3, 11);
            for j in 0..11 {
                let mut col = [0.0; 3];
                for sign in [1.0, -1.0] {
                    let mut xp = xk.to_vec();
                    xp[j] += sign * h;
                    net.set_state(s.clone()).unwrap();
                    let yk = net.step(&xp).unwrap();
                    for o in 0..3 {
                        col[o] += sign * yk[o] / (2.0 * h);
                    }
                }
                for o in 0..3 {
                    jac[(o, j)] = col[o];
                }
            }
            net.set_state(s).unwrap();
            net.step(xk).unwrap();
            let jn = crate::spectral::spectral_norm(&jac).unwrap();
            worst = worst.max(jn / bound);
            assert!(
                jn <= bound * (1.0 + 1e-6),
                "step {k}: |J| = {jn} > bound {bound}"
            );
        }
        assert!(worst > 0.05, "Jacobian suspiciously small: {worst}");
    }
}

#[test]
fn training_is_bitwise_deterministic() {
    let (x, y) = toy_data(300, 5, 3, 1);
    let run = || {
        let mut net = Mnn::new(cfg(vec![8], Some(1.0), NormMode::Exact, true)).unwrap();
        let losses: Vec<f64> = (0..3)
            .map(|e| {
                net.fit_epoch(&x, &y, 300, &[100, 120, 80], 1e-2, 1e-3, true, e)
                    .unwrap()
            })
            .collect();
        (losses, net.params())
    };
    let (l1, p1) = run();
    let (l2, p2) = run();
    assert_eq!(
        l1.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        l2.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
    assert_eq!(p1, p2);
    assert!(l1[2] < l1[0], "training should reduce the loss: {l1:?}");
}

#[test]
fn epochs_rescale_in_the_next_forward_step_with_the_bits_of_rescaling_at_once() {
    // fit_epoch leaves each update's rescaling of W and Q to the next
    // sample's forward step (and applies the last at the end): the same
    // bits as rescaling right after each update, in every ISA, for the
    // 11-100-3 network and a deeper one, in both modes
    for (hidden, norm, n_in) in [
        (vec![100], NormMode::Exact, 11),
        (vec![30, 20], NormMode::Clip, 5),
        (vec![9], NormMode::Exact, 5),
    ] {
        let (x, y) = toy_data(240, n_in, 3, 4);
        let segments = [100, 90, 50];
        for isa in Isa::available() {
            let mut c = cfg(hidden.clone(), Some(0.9), norm, true);
            c.n_inputs = n_in;
            let mut fit = Mnn::new(c).unwrap();
            fit.isa = isa;
            let mut hand = fit.clone();
            fit.fit_epoch(&x, &y, 240, &segments, 1e-2, 1e-3, false, 0)
                .unwrap();
            let mut rescale = hand.no_rescale();
            let mut k = 0;
            for &len in &segments {
                hand.reset();
                for _ in 0..len {
                    hand.x.copy_from_slice(&x[k * n_in..(k + 1) * n_in]);
                    with_isa!(isa, {
                        hand.forward();
                        hand.backward(&y[k * 3..(k + 1) * 3]);
                        hand.update(1e-2, 1e-3, &mut rescale);
                        hand.apply_rescale(&mut rescale);
                    });
                    k += 1;
                }
            }
            let bits = |n: &Mnn| -> Vec<u64> {
                n.layers
                    .iter()
                    .flat_map(|l| {
                        l.w.iter()
                            .chain(l.q.iter())
                            .chain(l.b.iter())
                            .chain(l.pi_w.u.iter())
                    })
                    .chain(n.a.iter().flat_map(|a| a.iter()))
                    .chain(n.c.iter())
                    .map(|v| v.to_bits())
                    .collect()
            };
            assert_eq!(bits(&fit), bits(&hand), "{hidden:?} {norm:?} {isa:?}");
            assert_eq!(fit, hand, "{hidden:?} {norm:?} {isa:?}");
        }
    }
}

#[test]
fn divergence_is_an_error_naming_the_epoch() {
    let mut net = Mnn::new(cfg(vec![8], None, NormMode::Exact, true)).unwrap();
    let (x, mut y) = toy_data(200, 5, 3, 1);
    for v in &mut y {
        *v *= 1e6;
    }
    let err = net
        .fit_epoch(&x, &y, 200, &[200], 10.0, 0.0, false, 4)
        .unwrap_err();
    assert!(matches!(err, Error::Diverged { epoch: 4, .. }), "{err:?}");
}

#[test]
fn bad_arguments_are_errors() {
    let mut net = Mnn::new(cfg(vec![4], Some(1.0), NormMode::Exact, true)).unwrap();
    let (x, y) = toy_data(10, 5, 3, 1);
    assert!(net
        .fit_epoch(&x, &y, 10, &[4, 5], 1e-3, 0.0, false, 0)
        .is_err());
    assert!(net
        .fit_epoch(&x, &y, 10, &[10, 0], 1e-3, 0.0, false, 0)
        .is_err());
    assert!(net
        .fit_epoch(&x[..45], &y, 10, &[10], 1e-3, 0.0, false, 0)
        .is_err());
    assert!(net.fit_epoch(&x, &y, 0, &[], 1e-3, 0.0, false, 0).is_err());
    assert!(net
        .fit_epoch(&x, &y, 10, &[10], f64::NAN, 0.0, false, 0)
        .is_err());
    let mut xn = x.clone();
    xn[7] = f64::NAN;
    assert!(matches!(
        net.fit_epoch(&xn, &y, 10, &[10], 1e-3, 0.0, false, 0),
        Err(Error::NonFinite { index: 7, .. })
    ));
    assert!(net.step(&[0.0; 4]).is_err());
    for bad in [Some(0.0), Some(-1.0), Some(f64::INFINITY)] {
        assert!(Mnn::new(cfg(vec![4], bad, NormMode::Exact, true)).is_err());
    }
    assert!(Mnn::new(cfg(vec![0], None, NormMode::Exact, true)).is_err());
}

#[test]
fn params_round_trip_and_validation() {
    let mut net = Mnn::new(cfg(vec![6, 4], Some(2.0), NormMode::Clip, true)).unwrap();
    let (x, y) = toy_data(50, 5, 3, 3);
    net.fit_epoch(&x, &y, 50, &[50], 1e-2, 1e-3, false, 0)
        .unwrap();
    let p = net.params();
    let mut other = Mnn::new(cfg(vec![6, 4], Some(2.0), NormMode::Clip, true)).unwrap();
    other.set_params(p.clone()).unwrap();
    assert_eq!(other.params(), p);
    assert_eq!(
        other.predict(&x, 50, &[50]).unwrap(),
        net.predict(&x, 50, &[50]).unwrap()
    );
    let mut bad = p.clone();
    bad.w[1] = DMatrix::zeros(3, 3);
    assert!(matches!(other.set_params(bad), Err(Error::Shape { .. })));
    let mut bad = p.clone();
    bad.a[0][0] = 1.5;
    assert!(other.set_params(bad).is_err());
    let mut bad = p;
    bad.b[0][0] = f64::NAN;
    assert!(other.set_params(bad).is_err());
    assert_relative_eq!(
        net.lipschitz_bound().unwrap(),
        net.spectral_norms()
            .unwrap()
            .iter()
            .map(|s| s.0)
            .product::<f64>()
    );
}

#[test]
fn simd_and_portable_builds_agree_bit_for_bit() {
    let (x, y) = toy_data(400, 11, 3, 6);
    let make = |isa: Isa| {
        let mut c = cfg(vec![37, 9], Some(1.0), NormMode::Exact, true);
        c.n_inputs = 11;
        let mut net = Mnn::new(c).unwrap();
        net.isa = isa;
        let loss = net
            .fit_epoch(&x, &y, 400, &[150, 250], 1e-3, 1e-4, true, 0)
            .unwrap();
        (
            loss.to_bits(),
            net.predict(&x, 400, &[400]).unwrap(),
            net.params(),
        )
    };
    let a = make(Isa::Portable);
    for isa in Isa::available() {
        let b = make(isa);
        assert_eq!(a.0, b.0, "{isa:?}");
        assert_eq!(
            a.1.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            b.1.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            "{isa:?}"
        );
        assert_eq!(a.2, b.2, "{isa:?}");
    }
}

#[test]
fn power_iterations_are_bounded() {
    for (n, ok) in [(0, false), (1, true), (MAX_POWER_ITERATIONS, true)] {
        let mut c = cfg(vec![4], Some(1.0), NormMode::Exact, true);
        c.power_iterations = n;
        assert_eq!(Mnn::new(c).is_ok(), ok, "{n}");
    }
    let mut c = cfg(vec![4], Some(1.0), NormMode::Exact, true);
    c.power_iterations = MAX_POWER_ITERATIONS + 1;
    let err = Mnn::new(c).unwrap_err();
    assert!(
        matches!(&err, Error::InvalidArgument { name, reason } if name == "power_iterations" && reason.contains("100")),
        "{err:?}"
    );
}

#[test]
fn segment_lengths_that_overflow_are_errors() {
    let mut net = Mnn::new(cfg(vec![4], Some(1.0), NormMode::Exact, true)).unwrap();
    let (x, y) = toy_data(10, 5, 3, 1);
    // the sum wraps around to 10 in two's complement
    let segs = [usize::MAX, 11];
    assert!(
        matches!(net.predict(&x, 10, &segs), Err(Error::InvalidArgument { name, .. }) if name == "segments")
    );
    assert!(net
        .fit_epoch(&x, &y, 10, &segs, 1e-3, 0.0, false, 0)
        .is_err());
}

#[test]
fn inference_on_a_caller_memory_is_inference_on_the_network() {
    let (x, y) = toy_data(60, 5, 3, 8);
    let mut net = Mnn::new(cfg(vec![7, 5], Some(1.0), NormMode::Exact, true)).unwrap();
    net.fit_epoch(&x, &y, 60, &[60], 1e-2, 1e-3, false, 0)
        .unwrap();
    let mut mem = net.new_memory();
    let shared = net.predict_in(&mut mem, &x, 60, &[25, 35]).unwrap();
    assert_eq!(shared, net.predict(&x, 60, &[25, 35]).unwrap());
    // both memories end at the end of x: the next steps agree bit for bit
    for k in 0..5 {
        let xk = &x[k * 5..(k + 1) * 5];
        let a = net.step_in(&mut mem, xk).unwrap().to_vec();
        assert_eq!(a, net.step(xk).unwrap());
    }
    // a memory of another network's shape is refused, not indexed
    let other = Mnn::new(cfg(vec![3], None, NormMode::Exact, true)).unwrap();
    let mut foreign = other.new_memory();
    assert!(net.step_in(&mut foreign, &x[..5]).is_err());
    assert!(net.predict_in(&mut foreign, &x, 60, &[60]).is_err());
}

#[test]
fn loaded_weights_must_keep_the_configured_norm() {
    for mode in [NormMode::Exact, NormMode::Clip] {
        let (x, y) = toy_data(80, 5, 3, 4);
        let mut net = Mnn::new(cfg(vec![6], Some(1.0), mode, true)).unwrap();
        net.fit_epoch(&x, &y, 80, &[80], 1e-2, 1e-3, false, 0)
            .unwrap();
        let p = net.params();
        net.set_params(p.clone()).unwrap();
        let mut bad = p.clone();
        bad.w[0] *= 1e300;
        let err = net.set_params(bad).unwrap_err();
        assert!(
            matches!(&err, Error::InvalidArgument { name, reason } if name == "W1" && reason.contains("spectral norm")),
            "{err:?}"
        );
        let mut bad = p.clone();
        bad.q[1] *= 1e3;
        assert!(
            matches!(net.set_params(bad), Err(Error::InvalidArgument { name, .. }) if name == "Q2")
        );
        // the rejected calls changed nothing
        assert_eq!(net.params(), p);
        // "exact" holds the norm at the target, "clip" only below it
        let mut small = p.clone();
        small.w[1] *= 0.5;
        assert_eq!(net.set_params(small).is_ok(), mode == NormMode::Clip);
    }
    // the plain MNN has no bound to keep
    let mut plain = Mnn::new(cfg(vec![6], None, NormMode::Exact, true)).unwrap();
    let mut p = plain.params();
    p.w[0] *= 1e10;
    assert!(plain.set_params(p).is_ok());
}

#[test]
fn predict_in_blocks_of_steps_is_stepping_row_by_row() {
    // segment lengths below, at and past the block of output layers, with
    // 1 to 3 tail steps; networks with 1, 2 and 3 weight layers, 1 to 5
    // outputs (the AVX2 block takes 2 to 4), with and without output memory
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let segs = [1, 2, 3, 4, 5, 6, 7, 8, 9, 13, 30];
    let rows: usize = segs.iter().sum();
    for (hidden, n_out, om) in [
        (vec![9], 3, true),
        (vec![9], 3, false),
        (vec![], 2, true),
        (vec![6, 4], 4, true),
        (vec![6], 1, true),
        (vec![6], 5, false),
    ] {
        let mut c = cfg(hidden.clone(), Some(1.0), NormMode::Exact, om);
        c.n_outputs = n_out;
        let (x, y) = toy_data(rows, 5, n_out, 3);
        let mut net = Mnn::new(c).unwrap();
        net.fit_epoch(&x, &y, rows, &[rows], 1e-2, 1e-3, false, 0)
            .unwrap();
        for isa in Isa::available() {
            net.isa = isa;
            let mut mem = net.new_memory();
            let got = net.predict_in(&mut mem, &x, rows, &segs).unwrap();
            let mut want = Vec::with_capacity(rows * n_out);
            let mut stepped = net.new_memory();
            let mut k = 0;
            for &len in &segs {
                stepped.clear();
                for _ in 0..len {
                    let yk = net.step_in(&mut stepped, &x[k * 5..(k + 1) * 5]).unwrap();
                    want.extend_from_slice(yk);
                    k += 1;
                }
            }
            let what = format!("{hidden:?} -> {n_out}, output memory {om}, {isa:?}");
            assert_eq!(bits(&got), bits(&want), "{what}");
            // the memory left at the end is the stepped one, every entry
            assert_eq!(mem, stepped, "{what}");
        }
    }
}

#[test]
#[ignore]
fn time_parts_of_a_training_step() {
    // cargo test --release --lib time_parts -- --ignored --nocapture
    let mut c = cfg(vec![100], Some(1.0), NormMode::Exact, true);
    c.n_inputs = 11;
    let mut net = Mnn::new(c).unwrap();
    let (x, y) = toy_data(2000, 11, 3, 5);
    let n = 2000;
    let time = |f: &mut dyn FnMut()| {
        let mut best = f64::INFINITY;
        for _ in 0..20 {
            let t0 = std::time::Instant::now();
            f();
            best = best.min(t0.elapsed().as_secs_f64() / n as f64 * 1e6);
        }
        best
    };
    let isa = net.isa;
    let mut k = 0;
    let f = time(&mut || {
        for i in 0..n {
            net.x.copy_from_slice(&x[i * 11..(i + 1) * 11]);
            with_isa!(isa, net.forward());
        }
    });
    let b = time(&mut || {
        for i in 0..n {
            k += with_isa!(isa, net.backward(&y[i * 3..(i + 1) * 3])) as usize;
        }
    });
    let u = time(&mut || {
        for _ in 0..n {
            with_isa!(isa, net.update_plain(0.0, 0.0));
        }
    });
    let s = time(&mut || {
        for _ in 0..n {
            with_isa!(isa, net.normalise(1));
        }
    });
    let tisa = isa.training();
    let sv = time(&mut || {
        for _ in 0..n {
            with_isa!(
                isa,
                for l in net.layers.iter_mut() {
                    l.pi_w.step_v(tisa, &l.w);
                    l.pi_q.step_v(tisa, &l.q);
                }
            );
        }
    });
    let nv = time(&mut || {
        for _ in 0..n {
            with_isa!(
                isa,
                for l in net.layers.iter_mut() {
                    l.pi_w.step_norm_v();
                    l.pi_q.step_norm_v();
                }
            );
        }
    });
    let su = time(&mut || {
        for _ in 0..n {
            with_isa!(
                isa,
                for l in net.layers.iter_mut() {
                    PowerIteration::step_u_pair(tisa, (&mut l.pi_w, &l.w), (&mut l.pi_q, &l.q));
                }
            );
        }
    });
    let su1 = time(&mut || {
        for _ in 0..n {
            with_isa!(
                isa,
                for l in net.layers.iter_mut().skip(1) {
                    PowerIteration::step_u_pair(tisa, (&mut l.pi_w, &l.w), (&mut l.pi_q, &l.q));
                }
            );
        }
    });
    let nu = time(&mut || {
        for _ in 0..n {
            with_isa!(
                isa,
                for l in net.layers.iter_mut() {
                    l.pi_w.step_norm_u();
                    l.pi_q.step_norm_u();
                }
            );
        }
    });
    let rs = time(&mut || {
        for _ in 0..n {
            with_isa!(
                isa,
                for l in net.layers.iter_mut() {
                    let (sw, sq) = (l.pi_w.sigma(), l.pi_q.sigma());
                    spectral::rescale(&mut l.w, sw, sw, NormMode::Exact);
                    spectral::rescale(&mut l.q, sq, sq, NormMode::Exact);
                }
            );
        }
    });
    println!("step_v {sv:.3} norm_v {nv:.3} step_u {su:.3} (output layer {su1:.3}) norm_u {nu:.3} sigma+rescale {rs:.3}");
    let mut pend = net.no_rescale();
    let sep = time(&mut || {
        for i in 0..n {
            net.x.copy_from_slice(&x[i * 11..(i + 1) * 11]);
            with_isa!(isa, {
                net.apply_rescale(&mut pend);
                net.forward();
                let sq = net.backward(&y[i * 3..(i + 1) * 3]);
                if sq.is_finite() {
                    net.update(1e-5, 1e-5, &mut pend);
                }
            });
        }
    });
    let fused = time(&mut || {
        for i in 0..n {
            net.x.copy_from_slice(&x[i * 11..(i + 1) * 11]);
            with_isa!(isa, {
                net.forward_rescaling(&mut pend);
                let sq = net.backward(&y[i * 3..(i + 1) * 3]);
                if sq.is_finite() {
                    net.update(1e-5, 1e-5, &mut pend);
                }
            });
        }
    });
    println!("step with the rescaling a pass of its own {sep:.3} us, in the next forward step {fused:.3} us");
    let mut rescale = net.no_rescale();
    let all = time(&mut || {
        for i in 0..n {
            net.x.copy_from_slice(&x[i * 11..(i + 1) * 11]);
            net.train_sample(&y[i * 3..(i + 1) * 3], 1e-5, 1e-5, &mut rescale);
        }
    });
    println!("forward {f:.3} backward {b:.3} update {u:.3} normalise {s:.3} us; sum {:.3}, train_sample {all:.3} ({k})", f + b + u + s);
}
