//! The forward step and teacher-forced inference.
//!
//! The step is written once, over the network's weights and a memory
//! [`State`] passed in. Training runs it on the network's own state; inference
//! can run it on a caller's memory through `&self` ([`Mnn::step_in`],
//! [`Mnn::predict_in`]), so several threads may read one network at once,
//! each with its own memory.

use nalgebra::DVector;

use super::activation::tanh_inplace;
use super::kernels::{affine, affine_rescaled, affine_steps, with_isa, Isa, STEPS};
use super::train::{check_rows, validate_segments};
use super::{Layer, Mnn, Rescale, State};
use crate::error::{check_finite, Error, Result};
use crate::linalg::copy;

/// The memory of one level: `dmem` = `prev` - `r`, then `r` = a `prev` +
/// (1 - a) `r`. Vectors that do not line up are skipped.
#[inline(always)]
fn update_memory(
    a: Option<&DVector<f64>>,
    r: Option<&mut DVector<f64>>,
    prev: Option<&[f64]>,
    dmem: Option<&mut DVector<f64>>,
) {
    let (Some(a), Some(r), Some(prev), Some(dmem)) = (a, r, prev, dmem) else {
        return;
    };
    let n = r.len();
    let (Some(r), Some(p), Some(d), Some(a)) = (
        r.as_mut_slice().get_mut(..n),
        prev.get(..n),
        dmem.as_mut_slice().get_mut(..n),
        a.as_slice().get(..n),
    ) else {
        return;
    };
    for i in 0..n {
        let r_old = r[i];
        d[i] = p[i] - r_old;
        r[i] = a[i] * p[i] + (1.0 - a[i]) * r_old;
    }
}

// predict_loop's block holds the previous step's row beside the current one
const _: () = assert!(STEPS >= 2);

/// Where [`forward_below`] keeps the top hidden level L - 1 (L >= 2) instead
/// of `st.n[L-1]`: n^{L-1}_k into `out`, n^{L-1}_{k-1} read from `prev`
/// (`None`: from `st.n[L-1]`).
struct Top<'a> {
    out: &'a mut [f64],
    prev: Option<&'a [f64]>,
}

/// The weight layers as a forward step reads them: out = b + W x + Q r of
/// layer `l` (mapping level l to level l + 1, with the memory `mem` of level
/// l).
pub(crate) trait Layers {
    /// The number of weight layers, L.
    fn count(&self) -> usize;
    /// out = b + W x + Q mem of layer `l` ([`affine`]).
    fn affine(&mut self, isa: Isa, l: usize, out: &mut [f64], x: &[f64], mem: &[f64]);
}

impl Layers for &[Layer] {
    #[inline(always)]
    fn count(&self) -> usize {
        self.len()
    }

    #[inline(always)]
    fn affine(&mut self, isa: Isa, l: usize, out: &mut [f64], x: &[f64], mem: &[f64]) {
        if let Some(layer) = self.get(l) {
            affine(
                isa,
                out,
                Some(layer.b.as_slice()),
                layer.w.as_slice(),
                x,
                Some((layer.q.as_slice(), mem)),
            );
        }
    }
}

/// Training's layers: each layer's W and Q first take the rescaling the last
/// update left in `rescale` (then cleared), in the pass of the product
/// ([`affine_rescaled`]; the same bits as rescaling and then reading them).
pub(crate) struct Rescaling<'a> {
    pub(crate) layers: &'a mut [Layer],
    pub(crate) rescale: &'a mut Rescale,
}

impl Layers for Rescaling<'_> {
    #[inline(always)]
    fn count(&self) -> usize {
        self.layers.len()
    }

    #[inline(always)]
    fn affine(&mut self, isa: Isa, l: usize, out: &mut [f64], x: &[f64], mem: &[f64]) {
        let Some(layer) = self.layers.get_mut(l) else {
            return;
        };
        // (a layer without an entry has nothing pending)
        let [cw, cq] = self
            .rescale
            .get_mut(l)
            .map(std::mem::take)
            .unwrap_or_default();
        affine_rescaled(
            isa,
            out,
            Some(layer.b.as_slice()),
            (layer.w.as_mut_slice(), cw),
            x,
            Some(((layer.q.as_mut_slice(), cq), mem)),
        );
    }
}

/// The part of a forward step below the output layer, for the network made
/// of `layers` with memory coefficients `a`, on the memory `st` with input
/// `x` (N_0 values): the memories of levels 0..L-1 from the previous
/// activations still in `st.n`, then the input level and the hidden layers
/// 1..L-1 over them. Nothing of it reads level L, so the output layers of
/// several steps can follow together ([`Mnn::predict_in`]).
///
/// `x_prev` is the previous step's input when the caller holds it (then
/// `st.n[0]` is neither read nor written: the caller keeps it); `None` takes
/// it from `st.n[0]` and leaves `x` there. `top` likewise moves level L - 1
/// out of `st` (ignored when L = 1).
///
/// `st` must have the network's shape ([`Mnn::fits`]); entries that do not
/// line up are skipped rather than indexed.
#[inline(always)]
fn forward_below(
    isa: Isa,
    layers: &mut impl Layers,
    a: &[DVector<f64>],
    st: &mut State,
    x: &[f64],
    x_prev: Option<&[f64]>,
    mut top: Option<Top<'_>>,
) {
    let big_l = layers.count();
    let top_level = big_l.saturating_sub(1);
    if top_level == 0 {
        top = None;
    }
    let State { n, r, dmem, .. } = st;
    for l in 0..big_l {
        let prev = match (l, x_prev, top.as_ref().and_then(|t| t.prev)) {
            (0, Some(p), _) => Some(p),
            (l, _, Some(p)) if l == top_level => Some(p),
            _ => n.get(l).map(|v| v.as_slice()),
        };
        update_memory(a.get(l), r.get_mut(l), prev, dmem.get_mut(l));
    }
    if x_prev.is_none() {
        if let Some(n0) = n.first_mut() {
            copy(n0.as_mut_slice(), x);
        }
    }
    for l in 0..top_level {
        // weight layer l + 1 maps level l to level l + 1
        let (lo, hi) = n.split_at_mut(l + 1);
        let input = if l == 0 {
            Some(x)
        } else {
            lo.last().map(|v| v.as_slice())
        };
        let out = match top.as_mut() {
            Some(t) if l + 1 == top_level => Some(&mut *t.out),
            _ => hi.first_mut().map(|v| v.as_mut_slice()),
        };
        let (Some(input), Some(out), Some(mem)) = (input, out, r.get(l)) else {
            continue;
        };
        layers.affine(isa, l, out, input, mem.as_slice());
        tanh_inplace(isa, out);
    }
}

/// The output y_k = n^L_k (+ `c` r^L_k with `output_memory`) into `y`.
#[inline(always)]
fn output_of(
    c: &DVector<f64>,
    output_memory: bool,
    n_l: &[f64],
    r_l: Option<&[f64]>,
    y: &mut [f64],
) {
    match (output_memory, r_l) {
        (true, Some(r_l)) => {
            for (((y, &n), &c), &r) in y.iter_mut().zip(n_l).zip(c.as_slice()).zip(r_l) {
                *y = n + c * r;
            }
        }
        _ => copy(y, n_l),
    }
}

/// One forward step of the network made of `layers`, memory coefficients `a`
/// and output feedback `c` on the memory `st` with input `x` (N_0 values):
/// leaves y_k in `st.y` and everything the backward pass needs in `st`.
/// [`forward_below`], the output layer, the output memory r^L_k (from
/// y_{k-1}, still in `st.y`, with coefficients `a[L]`), [`output_of`].
#[inline(always)]
fn forward_parts(
    isa: Isa,
    layers: &mut impl Layers,
    a: &[DVector<f64>],
    c: &DVector<f64>,
    output_memory: bool,
    st: &mut State,
    x: &[f64],
) {
    forward_below(isa, layers, a, st, x, None, None);
    let big_l = layers.count();
    let State { n, r, dmem, y } = st;
    if big_l > 0 {
        let (lo, hi) = n.split_at_mut(big_l);
        if let (Some(input), Some(out), Some(mem)) = (lo.last(), hi.first_mut(), r.get(big_l - 1)) {
            layers.affine(
                isa,
                big_l - 1,
                out.as_mut_slice(),
                input.as_slice(),
                mem.as_slice(),
            );
        }
    }
    update_memory(
        a.get(big_l),
        r.last_mut(),
        Some(y.as_slice()),
        dmem.last_mut(),
    );
    if let Some(n_l) = n.last() {
        output_of(
            c,
            output_memory,
            n_l.as_slice(),
            r.last().map(|v| v.as_slice()),
            y.as_mut_slice(),
        );
    }
}

/// The inputs of the output layer for [`STEPS`] steps and its results
/// (row-major, one step a row), for [`Mnn::predict_in`]'s blocks of steps.
#[derive(Debug, Clone)]
pub(crate) struct OutputBlock {
    /// n^{L-1}_k of each step.
    below: Vec<f64>,
    /// r^{L-1}_k of each step.
    memory: Vec<f64>,
    /// n^L_k of each step.
    out: Vec<f64>,
}

impl OutputBlock {
    /// A block for `net`'s output layer.
    pub(crate) fn new(net: &Mnn) -> Self {
        let n_below = net.layers.last().map_or(0, |l| l.w.ncols());
        let n_out = net.cfg.n_outputs;
        OutputBlock {
            below: vec![0.0; STEPS * n_below],
            memory: vec![0.0; STEPS * n_below],
            out: vec![0.0; STEPS * n_out],
        }
    }
}

impl Mnn {
    /// One forward step on the input already in `self.x`, on the network's
    /// own state (training, in [`Isa::training`]).
    #[inline(always)]
    pub(crate) fn forward(&mut self) {
        // nothing pending (an empty `Rescale` allocates nothing)
        self.forward_rescaling(&mut Rescale::new());
    }

    /// [`Mnn::forward`] with each W and Q first rescaled by the factors an
    /// update left in `rescale` (then cleared), in the forward step's own
    /// pass over the weights: the same bits as [`Mnn::apply_rescale`] and
    /// then [`Mnn::forward`].
    #[inline(always)]
    pub(crate) fn forward_rescaling(&mut self, rescale: &mut Rescale) {
        forward_parts(
            self.isa.training(),
            &mut Rescaling {
                layers: &mut self.layers,
                rescale,
            },
            &self.a,
            &self.c,
            self.cfg.output_memory,
            &mut self.state,
            self.x.as_slice(),
        );
    }

    /// One forward step with input `x` on the memory `st` (see
    /// [`forward_parts`]).
    #[inline(always)]
    fn forward_on(&self, st: &mut State, x: &[f64]) {
        forward_parts(
            self.isa,
            &mut &self.layers[..],
            &self.a,
            &self.c,
            self.cfg.output_memory,
            st,
            x,
        );
    }

    /// [`Mnn::forward`] in the fastest build this CPU runs.
    pub(crate) fn forward_fast(&mut self) {
        with_isa!(self.isa, self.forward())
    }

    /// [`Mnn::forward_on`] in the fastest build this CPU runs.
    pub(crate) fn forward_on_fast(&self, st: &mut State, x: &[f64]) {
        with_isa!(self.isa, self.forward_on(st, x))
    }

    /// A zero memory shaped for this network (the state at a segment start),
    /// for [`Mnn::step_in`], [`Mnn::predict_in`] and [`Mnn::predict_free_in`].
    pub fn new_memory(&self) -> State {
        State::zeros(&self.cfg.sizes())
    }

    /// Whether `st` has this network's shape (every level's length).
    pub fn fits(&self, st: &State) -> bool {
        let same = |a: &[DVector<f64>], b: &[DVector<f64>]| {
            a.len() == b.len() && a.iter().zip(b).all(|(u, v)| u.len() == v.len())
        };
        let own = &self.state;
        same(&st.n, &own.n)
            && same(&st.r, &own.r)
            && same(&st.dmem, &own.dmem)
            && st.y.len() == own.y.len()
    }

    pub(crate) fn check_memory(&self, st: &State) -> Result<()> {
        if self.fits(st) {
            Ok(())
        } else {
            Err(Error::invalid(
                "memory",
                "taken from a network of another shape",
            ))
        }
    }

    /// One streaming step: feeds `x` (N_0 values) and returns y_k (N_L values).
    pub fn step(&mut self, x: &[f64]) -> Result<&[f64]> {
        self.check_input(x)?;
        self.x.copy_from_slice(x);
        self.forward_fast();
        Ok(self.state.y.as_slice())
    }

    /// [`Mnn::step`] on the caller's memory `mem` (from [`Mnn::new_memory`]):
    /// the network is only read.
    pub fn step_in<'m>(&self, mem: &'m mut State, x: &[f64]) -> Result<&'m [f64]> {
        self.check_input(x)?;
        self.check_memory(mem)?;
        self.forward_on_fast(mem, x);
        Ok(mem.y.as_slice())
    }

    /// Dead reckoning of a 3-D position estimator on the caller's memory,
    /// continuing from it: row k of `exo` (rows x (N_0 - 3), already
    /// standardised) follows the previous position standardised as
    /// `(p - x_mean) / x_std` in the input, and the output `y * y_std +
    /// y_mean` is the next position (`delta`: the change, added to the
    /// previous position). Starts from `prev0`; returns rows x 3, row-major.
    /// Each step is [`Mnn::step_in`] with the arithmetic of stepping from
    /// Python one sample at a time (the same bits), without the calls.
    pub fn rollout_in(
        &self,
        mem: &mut State,
        exo: &[f64],
        rows: usize,
        prev0: &[f64],
        scale: &RolloutScale,
        delta: bool,
    ) -> Result<Vec<f64>> {
        let n_in = self.cfg.n_inputs;
        if self.cfg.n_outputs != 3 || n_in < 3 {
            return Err(Error::invalid(
                "rollout",
                format!(
                    "needs a network with 3 outputs and at least 3 inputs (the position), got {} -> {}",
                    n_in, self.cfg.n_outputs
                ),
            ));
        }
        check_rows("exo", exo, rows, n_in - 3)?;
        if prev0.len() != 3 {
            return Err(Error::shape("prev0", "(3,)", format!("({},)", prev0.len())));
        }
        for (name, v) in [
            ("prev0", prev0),
            ("x_mean", &scale.x_mean[..]),
            ("x_std", &scale.x_std[..]),
            ("y_mean", &scale.y_mean[..]),
            ("y_std", &scale.y_std[..]),
        ] {
            check_finite(name, v)?;
        }
        self.check_memory(mem)?;
        let mut out = vec![0.0; rows * 3];
        let mut x = vec![0.0; n_in];
        let mut prev = [prev0[0], prev0[1], prev0[2]];
        for k in 0..rows {
            for i in 0..3 {
                x[i] = (prev[i] - scale.x_mean[i]) / scale.x_std[i];
            }
            x[3..].copy_from_slice(&exo[k * (n_in - 3)..(k + 1) * (n_in - 3)]);
            check_finite("x", &x)?;
            self.forward_on_fast(mem, &x);
            let ys = mem.y.as_slice();
            for i in 0..3 {
                let y = ys[i] * scale.y_std[i] + scale.y_mean[i];
                prev[i] = if delta { prev[i] + y } else { y };
            }
            out[k * 3..(k + 1) * 3].copy_from_slice(&prev);
        }
        Ok(out)
    }

    fn check_input(&self, x: &[f64]) -> Result<()> {
        if x.len() != self.cfg.n_inputs {
            return Err(Error::shape(
                "x",
                format!("({},)", self.cfg.n_inputs),
                format!("({},)", x.len()),
            ));
        }
        check_finite("x", x)
    }

    /// Teacher-forced prediction over row-major `x` (rows x N_0) split into
    /// `segments` (memory reset at each start). Returns rows x N_L, row-major,
    /// and leaves the network's memory at the end of `x`.
    pub fn predict(&mut self, x: &[f64], rows: usize, segments: &[usize]) -> Result<Vec<f64>> {
        let mut mem = self.new_memory();
        let out = self.predict_in(&mut mem, x, rows, segments)?;
        self.state = mem;
        Ok(out)
    }

    /// [`Mnn::predict`] on the caller's memory `mem`, which it leaves at the
    /// end of `x`: the network is only read.
    pub fn predict_in(
        &self,
        mem: &mut State,
        x: &[f64],
        rows: usize,
        segments: &[usize],
    ) -> Result<Vec<f64>> {
        let (n_in, n_out) = (self.cfg.n_inputs, self.cfg.n_outputs);
        check_rows("X", x, rows, n_in)?;
        validate_segments(segments, rows)?;
        self.check_memory(mem)?;
        let mut out = vec![0.0; rows * n_out];
        let mut blk = OutputBlock::new(self);
        // the whole loop in one build, so the step inlines into it
        with_isa!(
            self.isa,
            self.predict_loop(mem, x, segments, &mut out, &mut blk, true)
        );
        Ok(out)
    }

    /// Teacher-forced steps over row-major `x` (rows x N_0) continuing from
    /// the memory `mem` (not reset), their outputs into `out` (rows x N_L):
    /// [`Mnn::predict_in`]'s blocked loop, the same bits as stepping row by
    /// row from `mem` (multi-step training's teacher-forced warm-up). The
    /// caller checks the shapes.
    pub(crate) fn advance_in(
        &self,
        mem: &mut State,
        x: &[f64],
        rows: usize,
        out: &mut [f64],
        blk: &mut OutputBlock,
    ) {
        with_isa!(
            self.isa,
            self.predict_loop(mem, x, &[rows], out, blk, false)
        );
    }

    /// The loop of [`Mnn::predict_in`] (arguments checked there): each
    /// segment in blocks of [`STEPS`] steps, the levels below the output
    /// one step after another, then the output layers of the block together
    /// ([`affine_steps`]), then the output level one step after another:
    /// the same operations on every value as [`Mnn::step_in`] row by row.
    #[inline(always)]
    fn predict_loop(
        &self,
        mem: &mut State,
        x: &[f64],
        segments: &[usize],
        out: &mut [f64],
        blk: &mut OutputBlock,
        reset: bool,
    ) {
        let (n_in, n_out) = (self.cfg.n_inputs, self.cfg.n_outputs);
        let big_l = self.layers.len();
        let Some(layer) = self.layers.last() else {
            return;
        };
        let n_below = layer.w.ncols();
        let mut k = 0;
        for &len in segments {
            // (without `reset`, the first step reads its previous input,
            // top level and output from `mem`, as it does at a segment start)
            if reset {
                mem.clear();
            }
            let first = k;
            let mut left = len;
            let mut last = 0;
            while left > 0 {
                let steps = left.min(STEPS);
                for s in 0..steps {
                    let row = k + s;
                    // the previous row of X is the previous input (st.n[0]
                    // is set once, at the end of the segment)
                    let x_prev = match row.checked_sub(1) {
                        Some(p) if row > first => x.get(p * n_in..row * n_in),
                        _ => None,
                    };
                    let Some(xk) = x.get(row * n_in..(row + 1) * n_in) else {
                        return;
                    };
                    // level L - 1 straight into the block's row s, from the
                    // row before (wrapping: the last row of the previous
                    // block; st.n[L-1] at the segment start and set at its
                    // end). When L = 1 it is the input.
                    let (head, tail) = blk.below.split_at_mut(s * n_below);
                    let (below, after) = tail.split_at_mut(n_below.min(tail.len()));
                    let Some(memory) = blk.memory.get_mut(s * n_below..(s + 1) * n_below) else {
                        return;
                    };
                    let prev = match s {
                        _ if row == first => None,
                        0 => after.get(after.len().saturating_sub(n_below)..),
                        _ => head.get((s - 1) * n_below..),
                    };
                    if big_l == 1 {
                        copy(below, xk);
                    }
                    let top = Top { out: below, prev };
                    forward_below(
                        self.isa,
                        &mut &self.layers[..],
                        &self.a,
                        mem,
                        xk,
                        x_prev,
                        Some(top),
                    );
                    if let Some(r) = mem.r.get(big_l - 1) {
                        copy(memory, r.as_slice());
                    }
                }
                let (Some(o), Some(below), Some(memory)) = (
                    blk.out.get_mut(..steps * n_out),
                    blk.below.get(..steps * n_below),
                    blk.memory.get(..steps * n_below),
                ) else {
                    return;
                };
                affine_steps(
                    self.isa,
                    o,
                    steps,
                    Some(layer.b.as_slice()),
                    layer.w.as_slice(),
                    below,
                    Some((layer.q.as_slice(), memory)),
                );
                for s in 0..steps {
                    // y_k straight into its row, from y_{k-1} in the row
                    // before (in the memory at the segment start)
                    let row = k + s;
                    let (done, rest) = out.split_at_mut(row * n_out);
                    let y_prev = if row > first {
                        done.get(done.len().saturating_sub(n_out)..)
                    } else {
                        Some(mem.y.as_slice())
                    };
                    let (Some(nk), Some(yk)) = (
                        blk.out.get(s * n_out..(s + 1) * n_out),
                        rest.get_mut(..n_out),
                    ) else {
                        return;
                    };
                    update_memory(
                        self.a.get(big_l),
                        mem.r.last_mut(),
                        y_prev,
                        mem.dmem.last_mut(),
                    );
                    output_of(
                        &self.c,
                        self.cfg.output_memory,
                        nk,
                        mem.r.last().map(|v| v.as_slice()),
                        yk,
                    );
                }
                last = steps;
                k += steps;
                left -= steps;
            }
            // the memory where stepping row by row leaves it: the last input,
            // n^L and output of the segment
            let end = k.saturating_sub(1);
            if let (Some(n0), Some(xk)) = (mem.n.first_mut(), x.get(end * n_in..k * n_in)) {
                copy(n0.as_mut_slice(), xk);
            }
            let s = last.saturating_sub(1);
            if let (true, Some(n_top), Some(nk)) = (
                big_l >= 2,
                mem.n.get_mut(big_l - 1),
                blk.below.get(s * n_below..(s + 1) * n_below),
            ) {
                copy(n_top.as_mut_slice(), nk);
            }
            if let (Some(n_l), Some(nk)) =
                (mem.n.last_mut(), blk.out.get(s * n_out..(s + 1) * n_out))
            {
                copy(n_l.as_mut_slice(), nk);
            }
            if let Some(yk) = out.get(end * n_out..k * n_out) {
                copy(mem.y.as_mut_slice(), yk);
            }
        }
    }
}

/// The standardisation around [`Mnn::rollout_in`]: the position's input
/// columns (x) and the outputs (y), each (3,).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RolloutScale {
    /// Means of the three position input columns.
    pub x_mean: [f64; 3],
    /// Standard deviations of the three position input columns.
    pub x_std: [f64; 3],
    /// Means of the three outputs.
    pub y_mean: [f64; 3],
    /// Standard deviations of the three outputs.
    pub y_std: [f64; 3],
}
