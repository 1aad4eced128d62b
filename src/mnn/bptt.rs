//! Multi-step (outage) training by truncated backpropagation through time,
//! and the closed-loop ("free") rollout it trains for.
//!
//! # Feedback model
//!
//! In free mode the network's own output becomes part of its next input. The
//! core stays agnostic of features: F input columns `cols` are fed back, each
//! by an affine map in the network's own (standardised) units,
//!
//! ```text
//! x_k[cols[i]] = d[i] * x_{k-1}[cols[i]] + alpha[i] * y_{k-1}[outputs[i]] + beta[i]
//! ```
//!
//! where x_{k-1} is the input actually fed at step k-1 (true or fed back) and
//! the other columns of x_k are data. With input standardisation
//! (mu_x, sigma_x) and target standardisation (mu_y, sigma_y):
//! target "position": d = 0, alpha = sigma_y / sigma_x,
//! beta = (mu_y - mu_x) / sigma_x; target "delta" (y is the displacement):
//! d = 1, alpha = sigma_y / sigma_x, beta = mu_y / sigma_x (the previous
//! position integrates the predicted displacement).
//!
//! # Windows and loss
//!
//! Along each segment windows of K steps start at offsets 0, stride,
//! 2 stride, ... (the last one is cut at the segment end). Within a window
//! the first step gets the true input and every later step the fed-back
//! columns computed from the previous step. The loss of a window of K' <= K
//! steps is reported as the mean of (y_k - t_k)^2 over its steps and outputs;
//! its gradient is that of
//!
//! ```text
//! J = (1 / K') sum_j 0.5 |y_j - t_j|^2
//! ```
//!
//! (for K = 1 exactly the one-step objective, so `lr` means the same). The
//! memory state at the window start is held constant (truncation).
//!
//! # Backward pass (adjoints of step j, from j = K'-1 down to 0)
//!
//! Step j+1 reads step j through r^l_{j+1} = a^l p^l_{j+1} + (1-a^l) r^l_j
//! (p^l = n^l_j for l < L, with n^0_j = x_j, and p^L = y_j) and through the
//! feedback. With G^l_{j+1} = dJ/dr^l_{j+1} and g^x_{j+1} the adjoint of the
//! fed-back input columns of step j+1:
//!
//! ```text
//! dJ/dy_j   = e_j / K' + a^L * G^L_{j+1} + sum_i alpha_i g^x_{j+1,i} [at outputs[i]]
//! delta^L_j = dJ/dy_j;   G^L_j = c * dJ/dy_j + (1 - a^L) G^L_{j+1}  (0 without output memory)
//! G^{l-1}_j = Q^l^T delta^l_j + (1 - a^{l-1}) G^{l-1}_{j+1}
//! delta^{l-1}_j = (W^l^T delta^l_j + a^{l-1} G^{l-1}_{j+1}) * (1 - (n^{l-1}_j)^2)   (hidden)
//! g^x_{j,i} = (W^1^T delta^1_j)[cols[i]] + a^0 G^0_{j+1}[cols[i]] + d_i g^x_{j+1,i}
//! dW^l += delta^l_j n^{l-1}_j^T,  dQ^l += delta^l_j r^{l-1}_j^T,  db^l += delta^l_j
//! da^l += G^l_j * (p^l_j - r^l_{j-1}),  dc += dJ/dy_j * r^L_j
//! ```
//!
//! with all adjoints from step K' zero, and nothing propagated before step 0.
//!
//! # Warm-up of the next window
//!
//! A teacher-forced "shadow" run of the memory carries the state along the
//! segment: it starts at zero at the segment start, and after a window's
//! forward pass (and before its update) it advances `stride` steps on the
//! true inputs with the weights that window used. The next window starts
//! from that state. So with K = 1 and stride = 1 the multi-step epoch is the
//! one-step epoch (tested), and in general the state a window starts from is
//! the one a teacher-forced run with the weights of the moment would reach,
//! up to the weight changes of the last windows.
//!
//! One parameter update (SGD or Adam) per window, then a clipped to [0, 1]
//! and the spectral projection of W and Q, as in the one-step training.

use nalgebra::DVector;

use super::infer::OutputBlock;
use super::kernels::{gemv_t, ger, with_isa};
use super::optim::{Optimizer, ParamSet};
use super::train::{check_rows, validate_segments};
use super::{Mnn, State};
use crate::error::{Error, Result};
use crate::linalg::{copy, dot};

/// The affine feedback of outputs into inputs (see the module docs).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Feedback {
    /// Input columns that are fed back (distinct, < N_0).
    pub cols: Vec<usize>,
    /// Output feeding each column (< N_L).
    pub outputs: Vec<usize>,
    /// Weight of the column's previous value.
    pub d: Vec<f64>,
    /// Weight of the output.
    pub alpha: Vec<f64>,
    /// Offset.
    pub beta: Vec<f64>,
}

impl Feedback {
    /// Checks lengths, ranges and finiteness; errors name the argument
    /// (fb_cols, fb_out, fb_d, fb_alpha, fb_beta).
    pub fn validate(&self, n_inputs: usize, n_outputs: usize) -> Result<()> {
        let f = self.cols.len();
        for (name, n) in [
            ("fb_out", self.outputs.len()),
            ("fb_d", self.d.len()),
            ("fb_alpha", self.alpha.len()),
            ("fb_beta", self.beta.len()),
        ] {
            if n != f {
                return Err(Error::shape(
                    name,
                    format!("({f},) like fb_cols"),
                    format!("({n},)"),
                ));
            }
        }
        for (i, &c) in self.cols.iter().enumerate() {
            if c >= n_inputs {
                return Err(Error::invalid(
                    "fb_cols",
                    format!("fb_cols[{i}] = {c} is not an input column (n_inputs = {n_inputs})"),
                ));
            }
            if self.cols.iter().take(i).any(|&o| o == c) {
                return Err(Error::invalid(
                    "fb_cols",
                    format!("column {c} appears twice"),
                ));
            }
        }
        for (i, &o) in self.outputs.iter().enumerate() {
            if o >= n_outputs {
                return Err(Error::invalid(
                    "fb_out",
                    format!("fb_out[{i}] = {o} is not an output (n_outputs = {n_outputs})"),
                ));
            }
        }
        for (name, v) in [
            ("fb_d", &self.d),
            ("fb_alpha", &self.alpha),
            ("fb_beta", &self.beta),
        ] {
            crate::error::check_finite(name, v)?;
        }
        Ok(())
    }

    /// Overwrites the fed-back columns of `x` from the previous input and
    /// output.
    #[inline(always)]
    pub(crate) fn apply(&self, x: &mut [f64], x_prev: &[f64], y_prev: &[f64]) {
        for ((&col, &out), ((&d, &al), &be)) in self
            .cols
            .iter()
            .zip(&self.outputs)
            .zip(self.d.iter().zip(&self.alpha).zip(&self.beta))
        {
            if let (Some(xc), Some(&xp), Some(&yp)) =
                (x.get_mut(col), x_prev.get(col), y_prev.get(out))
            {
                *xc = d * xp + al * yp + be;
            }
        }
    }
}

/// What the backward pass needs of one step of a window.
#[derive(Debug, Clone)]
struct StepRec {
    n: Vec<DVector<f64>>,
    r: Vec<DVector<f64>>,
    dmem: Vec<DVector<f64>>,
    /// y_j - t_j.
    e: DVector<f64>,
}

/// Buffers of multi-step training for windows of up to K steps, allocated
/// once per epoch call.
#[derive(Debug, Clone)]
pub(crate) struct Window {
    steps: Vec<StepRec>,
    /// Teacher-forced state at the next window's start.
    pub(crate) shadow: State,
    /// Gradient of the last window.
    pub(crate) grad: ParamSet,
    /// dJ/dr^l_j per level.
    gr: Vec<DVector<f64>>,
    /// (1 - a^l) dJ/dr^l_{j+1} per level.
    cr: Vec<DVector<f64>>,
    /// a^l dJ/dr^l_{j+1} per level.
    cp: Vec<DVector<f64>>,
    /// delta^l_j per weight layer.
    delta: Vec<DVector<f64>>,
    /// Adjoint of the fed-back input columns, per feedback entry.
    gx: Vec<f64>,
    /// d_i times the adjoint of step j+1, per feedback entry.
    cx: Vec<f64>,
    /// The outputs of the teacher-forced warm-up: not kept, but the blocked
    /// loop reads each step's previous output from them.
    pred: Vec<f64>,
    /// The output block of the warm-up's blocked steps.
    blk: OutputBlock,
}

fn copy_state(dst: &mut State, src: &State) {
    for (d, s) in dst
        .n
        .iter_mut()
        .zip(&src.n)
        .chain(dst.r.iter_mut().zip(&src.r))
        .chain(dst.dmem.iter_mut().zip(&src.dmem))
    {
        copy(d.as_mut_slice(), s.as_slice());
    }
    copy(dst.y.as_mut_slice(), src.y.as_slice());
}

impl Window {
    pub(crate) fn new(net: &Mnn, k: usize, n_feedback: usize) -> Self {
        let sizes = net.cfg.sizes();
        let levels = || sizes.iter().map(|&s| DVector::zeros(s)).collect::<Vec<_>>();
        let rec = StepRec {
            n: levels(),
            r: levels(),
            dmem: levels(),
            e: DVector::zeros(net.cfg.n_outputs),
        };
        let mut shadow = net.state.clone();
        shadow.clear();
        Window {
            steps: vec![rec; k],
            shadow,
            grad: ParamSet::zeros_like(net),
            gr: levels(),
            cr: levels(),
            cp: levels(),
            delta: net.delta.clone(),
            gx: vec![0.0; n_feedback],
            cx: vec![0.0; n_feedback],
            pred: Vec::new(),
            blk: OutputBlock::new(net),
        }
    }
}

/// Most values (float64) the step records of one window may hold: 100
/// million, 800 MB (for the paper's 11-100-3 network a window of 290,000
/// steps, over an hour and a half at 50 Hz).
pub const MAX_WINDOW_VALUES: usize = 100_000_000;

/// The window length actually needed: `window` clipped to the longest
/// segment (a window never outlives its segment); an error naming `window`
/// when its step records would not fit in [`MAX_WINDOW_VALUES`].
fn window_steps(net: &Mnn, window: usize, segments: &[usize]) -> Result<usize> {
    if window == 0 {
        return Err(Error::invalid("window", "must be >= 1"));
    }
    let k = window.min(segments.iter().copied().max().unwrap_or(1));
    let sizes = net.cfg.sizes();
    let per_step = sizes.iter().try_fold(net.cfg.n_outputs, |acc, &s| {
        acc.checked_add(s.checked_mul(3)?)
    });
    match per_step.and_then(|p| p.checked_mul(k)) {
        Some(n) if n <= MAX_WINDOW_VALUES => Ok(k),
        _ => Err(Error::invalid(
            "window",
            format!(
                "{k} steps (after clipping to the longest segment) need more than \
                 {MAX_WINDOW_VALUES} recorded values for this network; use a shorter window"
            ),
        )),
    }
}

fn check_rate(name: &str, v: f64) -> Result<()> {
    if !(v.is_finite() && v >= 0.0) {
        return Err(Error::invalid(
            name,
            format!("must be finite and >= 0, got {v}"),
        ));
    }
    Ok(())
}

fn segment_starts(segments: &[usize]) -> Vec<usize> {
    let mut starts = Vec::with_capacity(segments.len());
    let mut acc = 0;
    for &s in segments {
        starts.push(acc);
        acc += s;
    }
    starts
}

impl Mnn {
    /// Runs a window of `len` steps from `win.shadow`, rows `start..` of
    /// `x` / `y`, feeding back from the second step on; records every step
    /// and returns (sum of squared errors, first step with a non-finite
    /// error).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn window_forward(
        &mut self,
        win: &mut Window,
        x: &[f64],
        y: &[f64],
        start: usize,
        len: usize,
        fb: &Feedback,
    ) -> (f64, Option<usize>) {
        let (n_in, n_out) = (self.cfg.n_inputs, self.cfg.n_outputs);
        copy_state(&mut self.state, &win.shadow);
        let mut sq = 0.0;
        let mut bad = None;
        for (j, rec) in win.steps.iter_mut().take(len).enumerate() {
            let k = start + j;
            let (Some(xk), Some(tk)) = (
                x.get(k * n_in..(k + 1) * n_in),
                y.get(k * n_out..(k + 1) * n_out),
            ) else {
                break;
            };
            self.x.copy_from_slice(xk);
            if j > 0 {
                if let Some(x_prev) = self.state.n.first() {
                    fb.apply(
                        self.x.as_mut_slice(),
                        x_prev.as_slice(),
                        self.state.y.as_slice(),
                    );
                }
            }
            self.forward_fast();
            let st = &self.state;
            for (d, s) in rec
                .n
                .iter_mut()
                .zip(&st.n)
                .chain(rec.r.iter_mut().zip(&st.r))
                .chain(rec.dmem.iter_mut().zip(&st.dmem))
            {
                copy(d.as_mut_slice(), s.as_slice());
            }
            let mut s = 0.0;
            for ((e, &yv), &t) in rec
                .e
                .as_mut_slice()
                .iter_mut()
                .zip(st.y.as_slice().iter())
                .zip(tk)
            {
                *e = yv - t;
                s += *e * *e;
            }
            if bad.is_none() && !s.is_finite() {
                bad = Some(k);
            }
            sq += s;
        }
        (sq, bad)
    }

    /// Adds the gradient of the window objective J (module docs) of the last
    /// [`Mnn::window_forward`] of `len` steps to `win.grad`.
    #[inline(always)]
    fn window_backward_impl(&self, win: &mut Window, len: usize, fb: &Feedback) {
        let big_l = self.layers.len();
        let om = self.cfg.output_memory;
        let w = 1.0 / len as f64;
        for v in win.cr.iter_mut().chain(win.cp.iter_mut()) {
            v.as_mut_slice().fill(0.0);
        }
        win.gx.fill(0.0);
        let Window {
            steps,
            grad,
            gr,
            cr,
            cp,
            delta,
            gx,
            cx,
            ..
        } = win;
        for j in (0..len).rev() {
            let Some(rec) = steps.get(j) else {
                continue;
            };
            let last = j + 1 == len;
            // output level
            if let (Some(dl), Some(cpl)) = (delta.last_mut(), cp.last()) {
                for ((d, &e), &c) in dl
                    .as_mut_slice()
                    .iter_mut()
                    .zip(rec.e.as_slice().iter())
                    .zip(cpl.as_slice().iter())
                {
                    *d = w * e + c;
                }
                for (i, ((&out, &al), &d)) in
                    fb.outputs.iter().zip(&fb.alpha).zip(&fb.d).enumerate()
                {
                    let (Some(g), Some(c)) = (gx.get(i), cx.get_mut(i)) else {
                        continue;
                    };
                    if last {
                        *c = 0.0;
                    } else {
                        if let Some(dv) = dl.get_mut(out) {
                            *dv += al * g;
                        }
                        *c = d * g;
                    }
                }
                if let (Some(grl), Some(crl), Some(r_out)) =
                    (gr.last_mut(), cr.last(), rec.r.last())
                {
                    let gc = &mut grad.c;
                    if om {
                        for ((((g, &d), &c), &cr), (gc, &r)) in grl
                            .as_mut_slice()
                            .iter_mut()
                            .zip(dl.as_slice().iter())
                            .zip(self.c.as_slice().iter())
                            .zip(crl.as_slice().iter())
                            .zip(gc.as_mut_slice().iter_mut().zip(r_out.as_slice().iter()))
                        {
                            *g = c * d + cr;
                            *gc += d * r;
                        }
                    } else {
                        grl.as_mut_slice().fill(0.0);
                    }
                }
            }
            // weight layers L..1
            for l in (1..=big_l).rev() {
                let (lo, hi) = delta.split_at_mut(l - 1);
                let (Some(d), Some(layer), Some(inp), Some(mem)) = (
                    hi.first(),
                    self.layers.get(l - 1),
                    rec.n.get(l - 1),
                    rec.r.get(l - 1),
                ) else {
                    continue;
                };
                if let (Some(gw), Some(gq), Some(gb)) = (
                    grad.w.get_mut(l - 1),
                    grad.q.get_mut(l - 1),
                    grad.b.get_mut(l - 1),
                ) {
                    ger::<false>(
                        self.isa,
                        gw.as_mut_slice(),
                        1.0,
                        d.as_slice(),
                        inp.as_slice(),
                    );
                    ger::<false>(
                        self.isa,
                        gq.as_mut_slice(),
                        1.0,
                        d.as_slice(),
                        mem.as_slice(),
                    );
                    for (g, &dv) in gb.as_mut_slice().iter_mut().zip(d.as_slice().iter()) {
                        *g += dv;
                    }
                }
                let (Some(g), Some(crl), Some(cpl)) =
                    (gr.get_mut(l - 1), cr.get(l - 1), cp.get(l - 1))
                else {
                    continue;
                };
                gemv_t(self.isa, g.as_mut_slice(), layer.q.as_slice(), d.as_slice());
                for (g, &c) in g.as_mut_slice().iter_mut().zip(crl.as_slice().iter()) {
                    *g += c;
                }
                if l >= 2 {
                    if let Some(dn) = lo.last_mut() {
                        gemv_t(
                            self.isa,
                            dn.as_mut_slice(),
                            layer.w.as_slice(),
                            d.as_slice(),
                        );
                        for ((dv, &c), &n) in dn
                            .as_mut_slice()
                            .iter_mut()
                            .zip(cpl.as_slice().iter())
                            .zip(inp.as_slice().iter())
                        {
                            *dv = (*dv + c) * (1.0 - n * n);
                        }
                    }
                } else {
                    let rows = d.len();
                    for (i, &col) in fb.cols.iter().enumerate() {
                        let (Some(wcol), Some(&c0), Some(&c), Some(g)) = (
                            layer.w.as_slice().get(col * rows..(col + 1) * rows),
                            cpl.get(col),
                            cx.get(i),
                            gx.get_mut(i),
                        ) else {
                            continue;
                        };
                        *g = dot(wcol, d.as_slice()) + c0 + c;
                    }
                }
            }
            // memory coefficients and the carries into step j-1
            for ((((ga, g), dm), a), (crl, cpl)) in grad
                .a
                .iter_mut()
                .zip(gr.iter())
                .zip(&rec.dmem)
                .zip(&self.a)
                .zip(cr.iter_mut().zip(cp.iter_mut()))
            {
                for ((((ga, &g), &dm), &a), (rc, pc)) in ga
                    .as_mut_slice()
                    .iter_mut()
                    .zip(g.as_slice().iter())
                    .zip(dm.as_slice().iter())
                    .zip(a.as_slice().iter())
                    .zip(
                        crl.as_mut_slice()
                            .iter_mut()
                            .zip(cpl.as_mut_slice().iter_mut()),
                    )
                {
                    *ga += g * dm;
                    *rc = (1.0 - a) * g;
                    *pc = a * g;
                }
            }
        }
    }

    /// [`Mnn::window_backward_impl`] in the fastest build this CPU runs
    /// (bit-identical results).
    pub(crate) fn window_backward(&self, win: &mut Window, len: usize, fb: &Feedback) {
        with_isa!(self.isa, self.window_backward_impl(win, len, fb))
    }

    /// Advances `win.shadow` teacher-forced over rows `start..start + n`
    /// (in [`Mnn::predict_in`]'s blocks: the same bits as one
    /// [`Mnn::forward`] after another) and leaves the network's state and
    /// input there.
    fn advance_shadow(&mut self, win: &mut Window, x: &[f64], start: usize, n: usize) {
        let (n_in, n_out) = (self.cfg.n_inputs, self.cfg.n_outputs);
        let Some(xs) = x.get(start * n_in..(start + n) * n_in) else {
            return;
        };
        win.pred.resize(n * n_out, 0.0);
        let Window {
            shadow, pred, blk, ..
        } = win;
        self.advance_in(shadow, xs, n, pred, blk);
        copy_state(&mut self.state, &win.shadow);
        if let Some(last) = xs.get((n - 1) * n_in..) {
            copy(self.x.as_mut_slice(), last);
        }
    }

    /// One epoch of multi-step training by truncated backpropagation
    /// through time (module docs) over row-major `x` (rows x N_0) and `y`
    /// (rows x N_L) split into `segments`, in an order shuffled by the
    /// network's generator when `shuffle` is set. Windows of `window` steps
    /// start every `stride` samples of a segment; one update (`opt`) per
    /// window. Returns the mean squared error over all windows' steps and
    /// outputs, each window measured before its update.
    ///
    /// `epoch` only labels a [`Error::Diverged`] error. The memory state is
    /// left where the last window's shadow run ended.
    #[allow(clippy::too_many_arguments)]
    pub fn fit_epoch_multistep(
        &mut self,
        x: &[f64],
        y: &[f64],
        rows: usize,
        segments: &[usize],
        window: usize,
        stride: usize,
        fb: &Feedback,
        lr: f64,
        lr_memory: f64,
        shuffle: bool,
        epoch: usize,
        opt: &Optimizer,
    ) -> Result<f64> {
        check_rate("lr", lr)?;
        check_rate("lr_memory", lr_memory)?;
        opt.validate()?;
        self.multistep_pass(
            x,
            y,
            rows,
            segments,
            window,
            stride,
            fb,
            Some((lr, lr_memory, opt)),
            shuffle,
            epoch,
        )
    }

    /// The multi-step loss of [`Mnn::fit_epoch_multistep`] without training:
    /// the same windows, feedback and teacher-forced warm-up, no update.
    #[allow(clippy::too_many_arguments)]
    pub fn multistep_loss(
        &mut self,
        x: &[f64],
        y: &[f64],
        rows: usize,
        segments: &[usize],
        window: usize,
        stride: usize,
        fb: &Feedback,
    ) -> Result<f64> {
        self.multistep_pass(x, y, rows, segments, window, stride, fb, None, false, 0)
    }

    #[allow(clippy::too_many_arguments)]
    fn multistep_pass(
        &mut self,
        x: &[f64],
        y: &[f64],
        rows: usize,
        segments: &[usize],
        window: usize,
        stride: usize,
        fb: &Feedback,
        train: Option<(f64, f64, &Optimizer)>,
        shuffle: bool,
        epoch: usize,
    ) -> Result<f64> {
        let (n_in, n_out) = (self.cfg.n_inputs, self.cfg.n_outputs);
        if rows == 0 {
            return Err(Error::invalid("X", "is empty: expected at least one row"));
        }
        check_rows("X", x, rows, n_in)?;
        check_rows("Y", y, rows, n_out)?;
        validate_segments(segments, rows)?;
        let window = window_steps(self, window, segments)?;
        if stride == 0 {
            return Err(Error::invalid("stride", "must be >= 1"));
        }
        fb.validate(n_in, n_out)?;
        let starts = segment_starts(segments);
        let mut order: Vec<usize> = (0..segments.len()).collect();
        if shuffle {
            self.rng.shuffle(&mut order);
        }
        let mut win = Window::new(self, window, fb.cols.len());
        let (mut total, mut count) = (0.0, 0usize);
        for &seg in &order {
            let (Some(&start), Some(&len)) = (starts.get(seg), segments.get(seg)) else {
                continue;
            };
            win.shadow.clear();
            let mut off = 0;
            while off < len {
                let k_len = window.min(len - off);
                let s = start + off;
                let (sq, bad) = self.window_forward(&mut win, x, y, s, k_len, fb);
                if let (Some(sample), Some(_)) = (bad, train) {
                    return Err(Error::Diverged { epoch, sample });
                }
                total += sq;
                count += k_len;
                self.advance_shadow(&mut win, x, s, stride.min(len - off));
                if let Some((lr, lr_memory, opt)) = train {
                    win.grad.fill_zero();
                    self.window_backward(&mut win, k_len, fb);
                    if !win.grad.all_finite() {
                        return Err(Error::Diverged { epoch, sample: s });
                    }
                    let Window { grad, .. } = &win;
                    self.apply_gradient(grad, lr, lr_memory, opt);
                }
                off = off.saturating_add(stride);
            }
        }
        if train.is_some() && (!total.is_finite() || !self.params_finite()) {
            return Err(Error::Diverged {
                epoch,
                sample: rows - 1,
            });
        }
        Ok(total / (count * n_out) as f64)
    }

    /// Closed-loop prediction over row-major `x` (rows x N_0) split into
    /// `segments` (memory reset at each start): within segment s, steps
    /// j < `starts[s]` get the true input and steps j >= `starts[s]` the
    /// columns of `fb` fed back from the previous step's input and output.
    /// `starts[s]` must be >= 1 (it may exceed the segment: no feedback).
    /// Returns rows x N_L, row-major, and leaves the network's memory at the
    /// end of `x`.
    pub fn predict_free(
        &mut self,
        x: &[f64],
        rows: usize,
        segments: &[usize],
        starts: &[usize],
        fb: &Feedback,
    ) -> Result<Vec<f64>> {
        let mut mem = self.new_memory();
        let out = self.predict_free_in(&mut mem, x, rows, segments, starts, fb)?;
        self.state = mem;
        Ok(out)
    }

    /// [`Mnn::predict_free`] on the caller's memory `mem` (from
    /// [`Mnn::new_memory`]), which it leaves at the end of `x`: the network
    /// is only read.
    pub fn predict_free_in(
        &self,
        mem: &mut State,
        x: &[f64],
        rows: usize,
        segments: &[usize],
        starts: &[usize],
        fb: &Feedback,
    ) -> Result<Vec<f64>> {
        let (n_in, n_out) = (self.cfg.n_inputs, self.cfg.n_outputs);
        self.check_memory(mem)?;
        check_rows("X", x, rows, n_in)?;
        validate_segments(segments, rows)?;
        fb.validate(n_in, n_out)?;
        if starts.len() != segments.len() {
            return Err(Error::shape(
                "start",
                format!("({},) one per segment", segments.len()),
                format!("({},)", starts.len()),
            ));
        }
        if let Some(i) = starts.iter().position(|&s| s == 0) {
            return Err(Error::invalid(
                "start",
                format!("must be >= 1 (step 0 has no previous output), start[{i}] = 0"),
            ));
        }
        let mut out = vec![0.0; rows * n_out];
        let mut xb = vec![0.0; n_in];
        let mut k = 0;
        for (&len, &s0) in segments.iter().zip(starts) {
            mem.clear();
            for j in 0..len {
                let (Some(xk), Some(yk)) = (
                    x.get(k * n_in..(k + 1) * n_in),
                    out.get_mut(k * n_out..(k + 1) * n_out),
                ) else {
                    break;
                };
                copy(&mut xb, xk);
                if j >= s0 {
                    if let Some(x_prev) = mem.n.first() {
                        fb.apply(&mut xb, x_prev.as_slice(), mem.y.as_slice());
                    }
                }
                self.forward_on_fast(mem, &xb);
                copy(yk, mem.y.as_slice());
                k += 1;
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
#[path = "bptt_tests.rs"]
mod tests;
