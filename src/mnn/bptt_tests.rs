use super::*;
use crate::mnn::kernels::Isa;
use crate::mnn::{AdamConfig, MnnConfig, NormMode};
use crate::rng::Rng;
use nalgebra::DVector;

fn cfg(n_in: usize, hidden: Vec<usize>, gamma: Option<f64>, norm: NormMode, om: bool) -> MnnConfig {
    MnnConfig {
        n_inputs: n_in,
        n_outputs: 3,
        hidden,
        gamma,
        norm,
        power_iterations: 1,
        output_memory: om,
        seed: 11,
    }
}

/// Inputs and targets of a toy closed-loop system: columns 0..3 of x hold
/// the previous target (as the Estimator's previous position), the rest are
/// smooth drive signals.
fn toy(rows: usize, n_in: usize, seed: u64) -> (Vec<f64>, Vec<f64>) {
    let mut rng = Rng::new(seed);
    let phases: Vec<f64> = (0..n_in).map(|_| rng.uniform_range(0.0, 6.0)).collect();
    let mut x = Vec::with_capacity(rows * n_in);
    let mut y = Vec::with_capacity(rows * 3);
    let target = |k: usize, o: usize| (k as f64 * 0.05 * (0.7 + 0.2 * o as f64)).cos() * 0.8;
    for k in 0..rows {
        let t = k as f64 * 0.05;
        for (j, p) in phases.iter().enumerate() {
            if j < 3 {
                x.push(if k == 0 { 0.0 } else { target(k - 1, j) });
            } else {
                x.push((t * (1.0 + 0.3 * j as f64) + p).sin() + 0.05 * rng.normal());
            }
        }
        for o in 0..3 {
            y.push(target(k, o));
        }
    }
    (x, y)
}

fn fb_position() -> Feedback {
    Feedback {
        cols: vec![0, 2],
        outputs: vec![0, 2],
        d: vec![0.0, 0.0],
        alpha: vec![0.7, 1.1],
        beta: vec![0.1, -0.05],
    }
}

fn fb_delta() -> Feedback {
    Feedback {
        cols: vec![1, 0, 2],
        outputs: vec![1, 0, 0],
        d: vec![1.0, 1.0, 1.0],
        alpha: vec![0.5, -0.3, 0.2],
        beta: vec![0.05, 0.0, 0.01],
    }
}

/// A network with non-zero c and biases so every gradient path matters.
fn net_for(hidden: Vec<usize>, om: bool) -> Mnn {
    let mut net = Mnn::new(cfg(5, hidden, None, NormMode::Exact, om)).unwrap();
    net.c = DVector::from_fn(3, |i, _| 0.4 - 0.3 * i as f64);
    for l in &mut net.layers {
        l.b = DVector::from_fn(l.b.len(), |i, _| 0.05 * i as f64 - 0.1);
    }
    net
}

/// Window buffers whose shadow state is the teacher-forced state after
/// `warm` rows.
fn warmed_window(net: &mut Mnn, x: &[f64], warm: usize, k: usize, f: usize) -> Window {
    net.reset();
    for j in 0..warm {
        net.step(&x[j * 5..(j + 1) * 5]).unwrap();
    }
    let mut win = Window::new(net, k, f);
    win.shadow = net.state();
    win
}

/// J of the window (module docs) for the network as it is.
fn objective(
    net: &mut Mnn,
    win: &mut Window,
    x: &[f64],
    y: &[f64],
    s: usize,
    k: usize,
    fb: &Feedback,
) -> f64 {
    let (sq, _) = net.window_forward(win, x, y, s, k, fb);
    0.5 * sq / k as f64
}

#[test]
fn window_gradient_matches_finite_differences() {
    let (x, y) = toy(60, 5, 3);
    let mut checked = 0;
    for (hidden, om) in [
        (vec![6], true),
        (vec![6], false),
        (vec![6, 4], true),
        (vec![6, 4], false),
    ] {
        for fb in [fb_position(), fb_delta()] {
            for k in [1, 5, 12, 20] {
                let mut net = net_for(hidden.clone(), om);
                let warm = 9;
                let mut win = warmed_window(&mut net, &x, warm, k, fb.cols.len());
                net.window_forward(&mut win, &x, &y, warm, k, &fb);
                win.grad.fill_zero();
                net.window_backward(&mut win, k, &fb);
                let grad = win.grad.clone();
                let h = 1e-6;
                let mut fd = |f: &dyn Fn(&mut Mnn, f64)| -> f64 {
                    let mut j = [0.0; 2];
                    for (slot, sign) in j.iter_mut().zip([1.0, -1.0]) {
                        let mut m = net.clone();
                        f(&mut m, sign * h);
                        *slot = objective(&mut m, &mut win, &x, &y, warm, k, &fb);
                    }
                    (j[0] - j[1]) / (2.0 * h)
                };
                let ctx = format!("hidden {hidden:?} om {om} d {:?} K {k}", fb.d);
                let close = |name: String, fd: f64, an: f64| {
                    assert!(
                        (fd - an).abs() <= 2e-6 * (1.0 + fd.abs().max(an.abs())),
                        "{ctx}: {name}: fd {fd} vs analytic {an}"
                    );
                };
                for li in 0..net.layers.len() {
                    let (rows, cols) = net.layers[li].w.shape();
                    for i in 0..rows {
                        for j in 0..cols {
                            let g = fd(&|m: &mut Mnn, e| m.layers[li].w[(i, j)] += e);
                            close(format!("W{} ({i},{j})", li + 1), g, grad.w[li][(i, j)]);
                            let g = fd(&|m: &mut Mnn, e| m.layers[li].q[(i, j)] += e);
                            close(format!("Q{} ({i},{j})", li + 1), g, grad.q[li][(i, j)]);
                        }
                        let g = fd(&|m: &mut Mnn, e| m.layers[li].b[i] += e);
                        close(format!("b{} {i}", li + 1), g, grad.b[li][i]);
                        checked += 2 * cols + 1;
                    }
                }
                for l in 0..net.a.len() {
                    for i in 0..net.a[l].len() {
                        let g = fd(&|m: &mut Mnn, e| m.a[l][i] += e);
                        close(format!("a{l} {i}"), g, grad.a[l][i]);
                        checked += 1;
                    }
                }
                for i in 0..3 {
                    let g = fd(&|m: &mut Mnn, e| m.c[i] += e);
                    close(format!("c {i}"), g, grad.c[i]);
                    if !om {
                        assert_eq!(grad.c[i], 0.0);
                    }
                }
                // the recurrences matter: the one-step gradient is not it
                if k > 1 {
                    let mut one = net.clone();
                    one.set_state(win.shadow.clone()).unwrap();
                    one.step(&x[warm * 5..warm * 5 + 5]).unwrap();
                    one.backward(&y[warm * 3..warm * 3 + 3]);
                    let mut g1 = ParamSet::zeros_like(&one);
                    one.one_step_gradient(&mut g1);
                    assert!((&g1.w[0] - &grad.w[0]).amax() > 1e-6, "{ctx}");
                }
            }
        }
    }
    assert!(checked > 4000, "{checked}");
}

#[test]
fn window_of_one_step_is_the_one_step_gradient_exactly() {
    let (x, y) = toy(40, 5, 4);
    for (hidden, om) in [(vec![6], true), (vec![7, 4], false), (vec![], true)] {
        let mut net = net_for(hidden, om);
        let fb = fb_delta();
        let mut win = warmed_window(&mut net, &x, 11, 1, fb.cols.len());
        net.window_forward(&mut win, &x, &y, 11, 1, &fb);
        win.grad.fill_zero();
        net.window_backward(&mut win, 1, &fb);
        let mut one = net.clone();
        one.set_state(win.shadow.clone()).unwrap();
        one.x.copy_from_slice(&x[55..60]);
        one.forward();
        one.backward(&y[33..36]);
        let mut g1 = ParamSet::zeros_like(&one);
        one.one_step_gradient(&mut g1);
        assert_eq!(win.grad, g1);
    }
}

#[test]
fn multistep_epoch_with_unit_windows_is_the_one_step_epoch() {
    let (x, y) = toy(300, 5, 5);
    let segs = [120, 180];
    for opt in [Optimizer::Sgd, Optimizer::Adam(AdamConfig::default())] {
        let mut a = Mnn::new(cfg(5, vec![8], Some(1.0), NormMode::Exact, true)).unwrap();
        let mut b = a.clone();
        let la = a
            .fit_epoch_with(&x, &y, 300, &segs, 1e-2, 1e-3, true, 0, &opt)
            .unwrap();
        let lb = b
            .fit_epoch_multistep(
                &x,
                &y,
                300,
                &segs,
                1,
                1,
                &fb_position(),
                1e-2,
                1e-3,
                true,
                0,
                &opt,
            )
            .unwrap();
        match opt {
            // same gradients, same update code: bit for bit
            Optimizer::Adam(_) => {
                assert_eq!(la.to_bits(), lb.to_bits());
                assert_eq!(a.params(), b.params());
            }
            // W - lr (d n) against W + (-lr n) d: rounding only
            Optimizer::Sgd => {
                assert!((la - lb).abs() <= 1e-12 * la, "{la} vs {lb}");
                let (pa, pb) = (a.params(), b.params());
                for (wa, wb) in pa.w.iter().zip(&pb.w) {
                    assert!((wa - wb).amax() < 1e-10);
                }
                for (aa, ab) in pa.a.iter().zip(&pb.a) {
                    assert!((aa - ab).amax() < 1e-10);
                }
            }
        }
    }
}

#[test]
fn windows_start_from_the_teacher_forced_state() {
    // With zero learning rates the weights never change, so every window
    // must start from the teacher-forced state at its first row and its
    // outputs must be the closed-loop rollout from there.
    let (x, y) = toy(97, 5, 6);
    let fb = fb_delta();
    for (k, stride) in [(10, 10), (10, 4), (6, 15)] {
        let mut net = net_for(vec![6], true);
        let loss = net
            .fit_epoch_multistep(
                &x,
                &y,
                97,
                &[97],
                k,
                stride,
                &fb,
                0.0,
                0.0,
                false,
                0,
                &Optimizer::Sgd,
            )
            .unwrap();
        let (mut total, mut count) = (0.0, 0);
        let mut s = 0;
        while s < 97 {
            let out = net.predict_free(&x, 97, &[97], &[s + 1], &fb).unwrap();
            for r in s..(s + k).min(97) {
                for o in 0..3 {
                    total += (out[r * 3 + o] - y[r * 3 + o]).powi(2);
                }
                count += 3;
            }
            s += stride;
        }
        let want = total / count as f64;
        assert!(
            (loss - want).abs() <= 1e-13 * want,
            "K {k} stride {stride}: {loss} vs {want}"
        );
        let eval = net
            .multistep_loss(&x, &y, 97, &[97], k, stride, &fb)
            .unwrap();
        assert_eq!(eval.to_bits(), loss.to_bits());
    }
}

#[test]
fn predict_free_is_the_hand_loop() {
    let (x, y) = toy(80, 5, 7);
    let mut net = net_for(vec![6, 4], true);
    net.fit_epoch(&x, &y, 80, &[80], 1e-2, 1e-3, false, 0)
        .unwrap();
    for fb in [fb_position(), fb_delta()] {
        let segs = [30, 50];
        let starts = [4, 1];
        let got = net.predict_free(&x, 80, &segs, &starts, &fb).unwrap();
        let mut k = 0;
        for (&len, &s0) in segs.iter().zip(&starts) {
            net.reset();
            let mut prev_x = vec![0.0; 5];
            let mut prev_y = vec![0.0; 3];
            for j in 0..len {
                let mut xk = x[k * 5..(k + 1) * 5].to_vec();
                if j >= s0 {
                    for i in 0..fb.cols.len() {
                        let c = fb.cols[i];
                        xk[c] =
                            fb.d[i] * prev_x[c] + fb.alpha[i] * prev_y[fb.outputs[i]] + fb.beta[i];
                    }
                }
                let yk = net.step(&xk).unwrap().to_vec();
                assert_eq!(&got[k * 3..(k + 1) * 3], &yk[..], "row {k}");
                prev_x = xk;
                prev_y = yk;
                k += 1;
            }
        }
        // no feedback before start: a start past the end is `predict`
        let tf = net.predict_free(&x, 80, &segs, &[31, 51], &fb).unwrap();
        assert_eq!(tf, net.predict(&x, 80, &segs).unwrap());
        assert_ne!(got, tf);
    }
}

#[test]
fn spectral_norm_holds_after_every_multistep_update() {
    let (x, y) = toy(400, 11, 8);
    let adam = Optimizer::Adam(AdamConfig::default());
    for (norm, opt, lr) in [
        (NormMode::Exact, Optimizer::Sgd, 1e-2),
        (NormMode::Exact, adam, 1e-3),
        (NormMode::Clip, Optimizer::Sgd, 1e-2),
        (NormMode::Clip, adam, 1e-3),
    ] {
        let mut net = Mnn::new(cfg(11, vec![30, 20], Some(1.5), norm, true)).unwrap();
        let s = net.cfg.target_norm().unwrap();
        let fb = Feedback {
            cols: vec![0, 1, 2],
            outputs: vec![0, 1, 2],
            d: vec![1.0; 3],
            alpha: vec![0.3; 3],
            beta: vec![0.0; 3],
        };
        // one window per call, so the norms are checked after every update
        let k = 10;
        for w in 0..40 {
            let (xs, ys) = (
                &x[w * k * 11..(w + 1) * k * 11],
                &y[w * k * 3..(w + 1) * k * 3],
            );
            net.fit_epoch_multistep(xs, ys, k, &[k], k, k, &fb, lr, 1e-3, false, w, &opt)
                .unwrap();
            for (wn, qn) in net.spectral_norms().unwrap() {
                match norm {
                    NormMode::Exact => {
                        assert!((wn - s).abs() <= 1e-3 * s, "update {w}: W {wn} vs {s}");
                        assert!((qn - s).abs() <= 1e-3 * s, "update {w}: Q {qn} vs {s}");
                    }
                    NormMode::Clip => {
                        assert!(
                            wn <= s * (1.0 + 1e-3) && qn <= s * (1.0 + 1e-3),
                            "update {w}: {wn} {qn} > {s}"
                        );
                    }
                }
            }
            for a in &net.a {
                assert!(a.iter().all(|v| (0.0..=1.0).contains(v)));
            }
        }
    }
}

/// Adam written out on flat vectors, independently of the core's loops.
struct RefAdam {
    t: i32,
    m: Vec<f64>,
    v: Vec<f64>,
}

fn flat(p: &crate::mnn::Params) -> Vec<f64> {
    let mut out = Vec::new();
    for w in p.w.iter().chain(&p.q) {
        out.extend(w.iter());
    }
    for b in p.b.iter().chain(&p.a) {
        out.extend(b.iter());
    }
    out.extend(p.c.iter());
    out
}

fn flat_grad(g: &ParamSet) -> Vec<f64> {
    let mut out = Vec::new();
    for w in g.w.iter().chain(&g.q) {
        out.extend(w.iter());
    }
    for b in g.b.iter().chain(&g.a) {
        out.extend(b.iter());
    }
    out.extend(g.c.iter());
    out
}

#[test]
fn adam_matches_a_hand_written_reference() {
    let (x, y) = toy(60, 5, 9);
    let fb = fb_delta();
    let (b1, b2, eps) = (0.8, 0.99, 1e-7);
    let opt = Optimizer::Adam(AdamConfig {
        beta1: b1,
        beta2: b2,
        eps,
    });
    let (lr, lr_mem) = (1e-2, 3e-2);
    let mut net = net_for(vec![6], true);
    let n_w = net
        .layers
        .iter()
        .map(|l| 2 * l.w.len() + l.b.len())
        .sum::<usize>();
    let n_a: usize = net.a.iter().map(|a| a.len()).sum();
    let mut reference = net.clone();
    let mut theta = flat(&reference.params());
    let mut st = RefAdam {
        t: 0,
        m: vec![0.0; theta.len()],
        v: vec![0.0; theta.len()],
    };
    let k = 12;
    for w in 0..4 {
        let (xs, ys) = (
            &x[w * k * 5..(w + 1) * k * 5],
            &y[w * k * 3..(w + 1) * k * 3],
        );
        net.fit_epoch_multistep(xs, ys, k, &[k], k, k, &fb, lr, lr_mem, false, w, &opt)
            .unwrap();
        // the reference gradient at the reference's own parameters
        let mut win = Window::new(&reference, k, fb.cols.len());
        reference.window_forward(&mut win, xs, ys, 0, k, &fb);
        win.grad.fill_zero();
        reference.window_backward(&mut win, k, &fb);
        let g = flat_grad(&win.grad);
        st.t += 1;
        for i in 0..theta.len() {
            st.m[i] = b1 * st.m[i] + (1.0 - b1) * g[i];
            st.v[i] = b2 * st.v[i] + (1.0 - b2) * g[i] * g[i];
            let mh = st.m[i] / (1.0 - b1.powi(st.t));
            let vh = st.v[i] / (1.0 - b2.powi(st.t));
            let rate = if i >= n_w && i < n_w + n_a {
                lr_mem
            } else {
                lr
            };
            theta[i] -= rate * mh / (vh.sqrt() + eps);
            if i >= n_w && i < n_w + n_a {
                theta[i] = theta[i].clamp(0.0, 1.0);
            }
        }
        // write theta back into the reference network
        let mut p = reference.params();
        let mut it = theta.iter().copied();
        for m in p.w.iter_mut().chain(p.q.iter_mut()) {
            for v in m.iter_mut() {
                *v = it.next().unwrap();
            }
        }
        for b in p.b.iter_mut().chain(p.a.iter_mut()) {
            for v in b.iter_mut() {
                *v = it.next().unwrap();
            }
        }
        for v in p.c.iter_mut() {
            *v = it.next().unwrap();
        }
        reference.set_params(p).unwrap();
        let got = flat(&net.params());
        let worst = got
            .iter()
            .zip(&theta)
            .map(|(a, b)| (a - b).abs() / (1.0 + b.abs()))
            .fold(0.0, f64::max);
        assert!(worst < 1e-13, "window {w}: worst {worst}");
        assert_eq!(net.adam_state().unwrap().t, (w + 1) as u64);
    }
    // Adam moved every kind of parameter
    let p0 = flat(&net_for(vec![6], true).params());
    let moved = flat(&net.params())
        .iter()
        .zip(&p0)
        .filter(|(a, b)| a != b)
        .count();
    assert!(moved > p0.len() / 2);
}

#[test]
fn multistep_training_is_bitwise_deterministic_and_simd_agnostic() {
    let (x, y) = toy(300, 11, 10);
    let fb = Feedback {
        cols: vec![0, 1, 2],
        outputs: vec![0, 1, 2],
        d: vec![1.0; 3],
        alpha: vec![0.2; 3],
        beta: vec![0.01; 3],
    };
    let run = |isa: Isa, opt: Optimizer| {
        let mut net = Mnn::new(cfg(11, vec![37, 9], Some(1.0), NormMode::Exact, true)).unwrap();
        net.isa = isa;
        let losses: Vec<u64> = (0..3)
            .map(|e| {
                net.fit_epoch_multistep(
                    &x,
                    &y,
                    300,
                    &[100, 120, 80],
                    17,
                    9,
                    &fb,
                    1e-2,
                    1e-3,
                    true,
                    e,
                    &opt,
                )
                .unwrap()
                .to_bits()
            })
            .collect();
        (losses, net.params())
    };
    for opt in [Optimizer::Sgd, Optimizer::Adam(AdamConfig::default())] {
        let best = Isa::detect();
        let a = run(best, opt);
        let b = run(best, opt);
        assert_eq!(a, b);
        for isa in Isa::available() {
            assert_eq!(a, run(isa, opt), "{isa:?}");
        }
        assert!(
            f64::from_bits(a.0[2]) < f64::from_bits(a.0[0]),
            "training should reduce the loss: {:?}",
            a.0.iter().map(|v| f64::from_bits(*v)).collect::<Vec<_>>()
        );
    }
}

#[test]
fn multistep_divergence_is_an_error_naming_the_epoch() {
    let (x, mut y) = toy(200, 5, 1);
    for v in &mut y {
        *v *= 1e6;
    }
    let mut net = Mnn::new(cfg(5, vec![8], None, NormMode::Exact, true)).unwrap();
    let err = net
        .fit_epoch_multistep(
            &x,
            &y,
            200,
            &[200],
            20,
            20,
            &fb_delta(),
            10.0,
            0.0,
            false,
            3,
            &Optimizer::Sgd,
        )
        .unwrap_err();
    assert!(matches!(err, Error::Diverged { epoch: 3, .. }), "{err:?}");
}

#[test]
fn multistep_bad_arguments_are_errors() {
    let (x, y) = toy(20, 5, 1);
    let mut net = Mnn::new(cfg(5, vec![4], Some(1.0), NormMode::Exact, true)).unwrap();
    let sgd = Optimizer::Sgd;
    let mut fit = |k: usize, s: usize, fb: &Feedback, opt: &Optimizer| {
        net.fit_epoch_multistep(&x, &y, 20, &[20], k, s, fb, 1e-3, 0.0, false, 0, opt)
    };
    assert!(fit(5, 5, &fb_delta(), &sgd).is_ok());
    assert!(fit(5, 5, &Feedback::default(), &sgd).is_ok());
    assert!(
        matches!(fit(0, 5, &fb_delta(), &sgd), Err(Error::InvalidArgument { name, .. }) if name == "window")
    );
    assert!(
        matches!(fit(5, 0, &fb_delta(), &sgd), Err(Error::InvalidArgument { name, .. }) if name == "stride")
    );
    let mut fb = fb_delta();
    fb.cols[0] = 5;
    assert!(
        matches!(fit(5, 5, &fb, &sgd), Err(Error::InvalidArgument { name, .. }) if name == "fb_cols")
    );
    let mut fb = fb_delta();
    fb.cols[1] = fb.cols[0];
    assert!(fit(5, 5, &fb, &sgd).is_err());
    let mut fb = fb_delta();
    fb.outputs[0] = 3;
    assert!(
        matches!(fit(5, 5, &fb, &sgd), Err(Error::InvalidArgument { name, .. }) if name == "fb_out")
    );
    let mut fb = fb_delta();
    fb.alpha.pop();
    assert!(matches!(fit(5, 5, &fb, &sgd), Err(Error::Shape { name, .. }) if name == "fb_alpha"));
    let mut fb = fb_delta();
    fb.beta[0] = f64::NAN;
    assert!(fit(5, 5, &fb, &sgd).is_err());
    for (b1, b2, eps) in [(1.0, 0.999, 1e-8), (0.9, -0.1, 1e-8), (0.9, 0.999, 0.0)] {
        let opt = Optimizer::Adam(AdamConfig {
            beta1: b1,
            beta2: b2,
            eps,
        });
        assert!(fit(5, 5, &fb_delta(), &opt).is_err());
    }
    assert!(net.predict_free(&x, 20, &[20], &[0], &fb_delta()).is_err());
    assert!(net
        .predict_free(&x, 20, &[10, 10], &[3], &fb_delta())
        .is_err());
}

#[test]
fn adam_state_survives_params_round_trip() {
    let (x, y) = toy(100, 5, 2);
    let opt = Optimizer::Adam(AdamConfig::default());
    let mut net = Mnn::new(cfg(5, vec![6], Some(1.0), NormMode::Exact, true)).unwrap();
    assert!(net.params().adam.is_none());
    net.fit_epoch_multistep(
        &x,
        &y,
        100,
        &[100],
        10,
        10,
        &fb_delta(),
        1e-3,
        1e-3,
        true,
        0,
        &opt,
    )
    .unwrap();
    let p = net.params();
    assert_eq!(p.adam.as_ref().unwrap().t, 10);
    let mut other = Mnn::new(cfg(5, vec![6], Some(1.0), NormMode::Exact, true)).unwrap();
    other.set_params(p.clone()).unwrap();
    for net in [&mut net, &mut other] {
        net.fit_epoch_multistep(
            &x,
            &y,
            100,
            &[100],
            10,
            10,
            &fb_delta(),
            1e-3,
            1e-3,
            true,
            1,
            &opt,
        )
        .unwrap();
    }
    assert_eq!(net.params(), other.params());
    let mut bad = p;
    if let Some(a) = bad.adam.as_mut() {
        a.v.b[0][0] = -1.0;
    }
    assert!(other.set_params(bad).is_err());
}

#[test]
fn windows_longer_than_every_segment_are_clipped_to_it() {
    let (x, y) = toy(60, 5, 7);
    let run = |window: usize| {
        let mut net = net_for(vec![6], true);
        let loss = net
            .fit_epoch_multistep(
                &x,
                &y,
                60,
                &[25, 35],
                window,
                window,
                &fb_delta(),
                1e-3,
                1e-4,
                true,
                0,
                &Optimizer::Sgd,
            )
            .unwrap();
        let ms = net
            .multistep_loss(&x, &y, 60, &[25, 35], window, 3, &fb_delta())
            .unwrap();
        (loss.to_bits(), ms.to_bits(), net.params())
    };
    let longest = run(35);
    // a window the size of the address space allocates nothing extra
    for w in [36, 1_000_000_000, usize::MAX] {
        assert_eq!(run(w), longest, "window {w}");
    }
}

#[test]
fn windows_whose_records_do_not_fit_are_errors() {
    // a 50-2000-3 network records 3 x 2053 + 3 values per step: 20,000
    // steps would need 123 million
    let mut net = Mnn::new(cfg(50, vec![2000], Some(1.0), NormMode::Exact, true)).unwrap();
    let rows = 20_000;
    let x = vec![0.1; rows * 50];
    let y = vec![0.0; rows * 3];
    let err = net
        .multistep_loss(&x, &y, rows, &[rows], rows, rows, &Feedback::default())
        .unwrap_err();
    assert!(
        matches!(&err, Error::InvalidArgument { name, .. } if name == "window"),
        "{err:?}"
    );
}
