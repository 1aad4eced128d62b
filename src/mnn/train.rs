//! Forward step, one-step ("modified") backpropagation, SGD and the epoch loop.
//!
//! Gradients treat the memory outputs r as fixed inputs at step k (no
//! backpropagation through time), as in Sastry et al. (1994):
//!
//! ```text
//! e = y_k - t_k,  delta^L = e,  delta^l = (W^{l+1}^T delta^{l+1}) * (1 - (n^l_k)^2)
//! dW^l = delta^l n^{l-1}^T,  dQ^l = delta^l r^{l-1}^T,  db^l = delta^l
//! da^l = (Q^{l+1}^T delta^{l+1}) * (n^l_{k-1} - r^l_{k-1})      l = 0..L-1
//! dc   = e * r^L_k,  da^L = e * c * (y_{k-1} - r^L_{k-1})
//! ```
//!
//! These are the exact gradients of 0.5 |e|^2 for the step with the memory
//! state at k-1 held fixed. W, Q, b and c move with `lr`, the memory
//! coefficients a with `lr_memory` and are clipped to [0, 1]; then W and Q are
//! projected onto the spectral-norm constraint.

use super::kernels::{gemv_t, ger, with_isa};
use super::{Mnn, Optimizer, ParamSet, Rescale};
use crate::error::{check_finite, Error, Result};

/// Checks that `segments` are positive and sum to `total`.
pub fn validate_segments(segments: &[usize], total: usize) -> Result<()> {
    if let Some(i) = segments.iter().position(|&s| s == 0) {
        return Err(Error::invalid(
            "segments",
            format!("segment lengths must be >= 1, segments[{i}] = 0"),
        ));
    }
    let sum = segments
        .iter()
        .try_fold(0usize, |acc, &s| acc.checked_add(s));
    match sum {
        Some(sum) if sum == total => {}
        Some(sum) => {
            return Err(Error::invalid(
                "segments",
                format!("segment lengths sum to {sum} but X has {total} rows"),
            ))
        }
        None => {
            return Err(Error::invalid(
                "segments",
                format!("segment lengths sum to more than X's {total} rows"),
            ))
        }
    }
    Ok(())
}

pub(crate) fn check_rows(name: &str, data: &[f64], rows: usize, cols: usize) -> Result<()> {
    if data.len() != rows * cols {
        return Err(Error::shape(
            name,
            format!("({rows}, {cols})"),
            format!("{} values", data.len()),
        ));
    }
    check_finite(name, data)
}

impl Mnn {
    /// Backward pass for target `t` after [`Mnn::forward`]; fills the deltas
    /// and memory signals and returns |y_k - t_k|^2.
    #[inline(always)]
    pub(crate) fn backward(&mut self, t: &[f64]) -> f64 {
        let big_l = self.layers.len();
        let mut sq = 0.0;
        if let Some(e) = self.delta.last_mut() {
            for ((e, &y), &t) in e
                .as_mut_slice()
                .iter_mut()
                .zip(self.state.y.as_slice())
                .zip(t)
            {
                *e = y - t;
                sq += *e * *e;
            }
        }
        // delta^l = (W^{l+1}^T delta^{l+1}) * phi'(.) for l = L-1 .. 1
        for l in (1..big_l).rev() {
            let (lo, hi) = self.delta.split_at_mut(l);
            let (Some(d), Some(d_next), Some(next), Some(n)) = (
                lo.last_mut(),
                hi.first(),
                self.layers.get(l),
                self.state.n.get(l),
            ) else {
                continue;
            };
            gemv_t(
                self.isa,
                d.as_mut_slice(),
                next.w.as_slice(),
                d_next.as_slice(),
            );
            for (d, &n) in d.as_mut_slice().iter_mut().zip(n.as_slice()) {
                *d *= 1.0 - n * n;
            }
        }
        for ((g, layer), d) in self
            .gmem
            .as_mut_slice()
            .iter_mut()
            .zip(&self.layers)
            .zip(&self.delta)
        {
            gemv_t(self.isa, g.as_mut_slice(), layer.q.as_slice(), d.as_slice());
        }
        sq
    }

    /// SGD step with the gradients of the last [`Mnn::backward`], then the
    /// projection of W and Q, its rescaling left in `rescale`
    /// ([`Mnn::normalise_after_v_deferred`]) for the next training forward
    /// step to apply in its pass over the weights
    /// ([`Mnn::forward_rescaling`]), so that it is not a pass of its own.
    #[inline(always)]
    pub(crate) fn update(&mut self, lr: f64, lr_memory: f64, rescale: &mut Rescale) {
        if self.target_norm.is_some() {
            // the weights' SGD step and v = W^T u of the projection's power
            // iteration in one pass (the same results as one after the other)
            self.update_weights::<true>(lr, lr_memory);
            self.normalise_after_v_deferred(self.cfg.power_iterations, rescale);
        } else {
            self.update_plain(lr, lr_memory);
        }
    }

    /// The SGD step of [`Mnn::update`] without the projection.
    #[inline(always)]
    pub(crate) fn update_plain(&mut self, lr: f64, lr_memory: f64) {
        self.update_weights::<false>(lr, lr_memory);
    }

    /// The SGD step; with `STEP_V` each W and Q also gets quarter 1 of its
    /// power iteration (v = W^T u) from the updated values, in the same pass
    /// ([`crate::spectral::PowerIteration::step_v_after_ger`]).
    #[inline(always)]
    fn update_weights<const STEP_V: bool>(&mut self, lr: f64, lr_memory: f64) {
        let st = &self.state;
        let isa = self.isa.training();
        for (l, (layer, d)) in self
            .layers
            .as_mut_slice()
            .iter_mut()
            .zip(&self.delta)
            .enumerate()
        {
            let (Some(input), Some(mem)) = (st.n.get(l), st.r.get(l)) else {
                continue;
            };
            if STEP_V {
                let (d, input, mem) = (d.as_slice(), input.as_slice(), mem.as_slice());
                layer
                    .pi_w
                    .step_v_after_ger(isa, &mut layer.w, -lr, (d, input));
                layer
                    .pi_q
                    .step_v_after_ger(isa, &mut layer.q, -lr, (d, mem));
            } else {
                ger::<false>(
                    isa,
                    layer.w.as_mut_slice(),
                    -lr,
                    d.as_slice(),
                    input.as_slice(),
                );
                ger::<false>(
                    isa,
                    layer.q.as_mut_slice(),
                    -lr,
                    d.as_slice(),
                    mem.as_slice(),
                );
            }
            for (b, &di) in layer.b.as_mut_slice().iter_mut().zip(d.as_slice()) {
                *b -= lr * di;
            }
        }
        for ((a, g), dm) in self
            .a
            .as_mut_slice()
            .iter_mut()
            .zip(&self.gmem)
            .zip(&st.dmem)
        {
            for ((a, &g), &dm) in a
                .as_mut_slice()
                .iter_mut()
                .zip(g.as_slice())
                .zip(dm.as_slice())
            {
                *a = (*a - lr_memory * g * dm).clamp(0.0, 1.0);
            }
        }
        if self.cfg.output_memory {
            if let (Some(e), Some(a_out), Some(dm), Some(r_out)) = (
                self.delta.last(),
                self.a.last_mut(),
                st.dmem.last(),
                st.r.last(),
            ) {
                for ((((&e, a), c), &dm), &r) in e
                    .as_slice()
                    .iter()
                    .zip(a_out.as_mut_slice())
                    .zip(self.c.as_mut_slice())
                    .zip(dm.as_slice())
                    .zip(r_out.as_slice())
                {
                    *a = (*a - lr_memory * e * *c * dm).clamp(0.0, 1.0);
                    *c -= lr * e * r;
                }
            }
        }
    }

    /// Forward, backward and (when the error is finite) the update for one
    /// sample whose input is in `self.x`; returns |y_k - t_k|^2. The
    /// forward step first applies the rescaling pending in `rescale`, and the
    /// update leaves its own there ([`Mnn::update`]): the caller
    /// applies the last one ([`Mnn::apply_rescale`]) before the weights are
    /// read by anything else.
    #[inline(always)]
    fn train_sample_impl(
        &mut self,
        t: &[f64],
        lr: f64,
        lr_memory: f64,
        rescale: &mut Rescale,
    ) -> f64 {
        self.forward_rescaling(rescale);
        let sq = self.backward(t);
        if sq.is_finite() {
            self.update(lr, lr_memory, rescale);
        }
        sq
    }

    /// [`Mnn::train_sample_impl`] in the fastest build this CPU runs.
    pub(crate) fn train_sample(
        &mut self,
        t: &[f64],
        lr: f64,
        lr_memory: f64,
        rescale: &mut Rescale,
    ) -> f64 {
        with_isa!(self.isa, self.train_sample_impl(t, lr, lr_memory, rescale))
    }

    /// One training epoch over row-major `x` (rows x N_0) and `y`
    /// (rows x N_L) split into `segments`, visited in an order shuffled by
    /// the network's generator when `shuffle` is set. Returns the mean
    /// squared error over the epoch's samples and outputs (before each
    /// sample's update).
    ///
    /// `epoch` only labels a [`Error::Diverged`] error.
    #[allow(clippy::too_many_arguments)]
    pub fn fit_epoch(
        &mut self,
        x: &[f64],
        y: &[f64],
        rows: usize,
        segments: &[usize],
        lr: f64,
        lr_memory: f64,
        shuffle: bool,
        epoch: usize,
    ) -> Result<f64> {
        self.fit_epoch_with(
            x,
            y,
            rows,
            segments,
            lr,
            lr_memory,
            shuffle,
            epoch,
            &Optimizer::Sgd,
        )
    }

    /// [`Mnn::fit_epoch`] with the update rule `opt` (SGD is exactly
    /// `fit_epoch`; Adam updates once per sample with the one-step gradient).
    #[allow(clippy::too_many_arguments)]
    pub fn fit_epoch_with(
        &mut self,
        x: &[f64],
        y: &[f64],
        rows: usize,
        segments: &[usize],
        lr: f64,
        lr_memory: f64,
        shuffle: bool,
        epoch: usize,
        opt: &Optimizer,
    ) -> Result<f64> {
        opt.validate()?;
        let (n_in, n_out) = (self.cfg.n_inputs, self.cfg.n_outputs);
        if rows == 0 {
            return Err(Error::invalid("X", "is empty: expected at least one row"));
        }
        check_rows("X", x, rows, n_in)?;
        check_rows("Y", y, rows, n_out)?;
        validate_segments(segments, rows)?;
        for (name, v) in [("lr", lr), ("lr_memory", lr_memory)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(
                    name,
                    format!("must be finite and >= 0, got {v}"),
                ));
            }
        }
        let mut starts = Vec::with_capacity(segments.len());
        let mut acc = 0;
        for &s in segments {
            starts.push(acc);
            acc += s;
        }
        let mut order: Vec<usize> = (0..segments.len()).collect();
        if shuffle {
            self.rng.shuffle(&mut order);
        }
        let mut grad = match opt {
            Optimizer::Sgd => None,
            Optimizer::Adam(_) => Some(ParamSet::zeros_like(self)),
        };
        let mut total = 0.0;
        // each SGD update's rescaling of W and Q is applied by the next
        // sample's forward step, the last one here once the loop ends
        let mut rescale = self.no_rescale();
        let mut diverged = None;
        'segments: for &seg in &order {
            let (Some(&start), Some(&len)) = (starts.get(seg), segments.get(seg)) else {
                continue;
            };
            self.reset();
            for k in start..start + len {
                let (Some(xk), Some(tk)) = (
                    x.get(k * n_in..(k + 1) * n_in),
                    y.get(k * n_out..(k + 1) * n_out),
                ) else {
                    continue;
                };
                self.x.copy_from_slice(xk);
                let sq = match grad.as_mut() {
                    Some(g) => self.train_sample_opt(tk, lr, lr_memory, opt, g),
                    None => self.train_sample(tk, lr, lr_memory, &mut rescale),
                };
                if !sq.is_finite() {
                    diverged = Some(k);
                    break 'segments;
                }
                total += sq;
            }
        }
        self.apply_rescale(&mut rescale);
        if let Some(sample) = diverged {
            return Err(Error::Diverged { epoch, sample });
        }
        if !total.is_finite() || !self.params_finite() {
            return Err(Error::Diverged {
                epoch,
                sample: rows - 1,
            });
        }
        Ok(total / (rows * n_out) as f64)
    }

    pub(crate) fn params_finite(&self) -> bool {
        self.layers.iter().all(|l| {
            l.w.iter()
                .chain(l.q.iter())
                .chain(l.b.iter())
                .all(|v| v.is_finite())
        }) && self.c.iter().all(|v| v.is_finite())
    }
}
