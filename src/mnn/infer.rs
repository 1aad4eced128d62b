//! The forward step and teacher-forced inference.
//!
//! The step is written once, over the network's weights and a memory
//! [`State`] passed in. Training runs it on the network's own state; inference
//! can run it on a caller's memory through `&self` ([`Mnn::step_in`],
//! [`Mnn::predict_in`]), so several threads may read one network at once,
//! each with its own memory.

use nalgebra::DVector;

use super::activation::tanh_inplace;
use super::kernels::{affine, affine_steps, with_isa, Isa, STEPS};
use super::train::{check_rows, validate_segments};
use super::{Layer, Mnn, State};
use crate::error::{check_finite, Error, Result};
use crate::linalg::copy;

/// The memory of one level: `dmem` = `prev` - `r`, then `r` = a `prev` +
/// (1 - a) `r`. Vectors that do not line up are skipped.
#[inline(always)]
fn update_memory(
    a: Option<&DVector<f64>>,
    r: Option<&mut DVector<f64>>,
    prev: Option<&DVector<f64>>,
    dmem: Option<&mut DVector<f64>>,
) {
    let (Some(a), Some(r), Some(prev), Some(dmem)) = (a, r, prev, dmem) else {
        return;
    };
    let n = r.len();
    let (Some(r), Some(p), Some(d), Some(a)) = (
        r.as_mut_slice().get_mut(..n),
        prev.as_slice().get(..n),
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

/// The part of a forward step below the output layer, for the network made
/// of `layers` with memory coefficients `a`, on the memory `st` with input
/// `x` (N_0 values): the memories of levels 0..L-1, the input level, the
/// hidden layers 1..L-1, and levels 0..L-1 kept as the next step's previous
/// activations. Nothing of it reads level L, so the output layers of several
/// steps can follow together ([`Mnn::predict_in`]).
///
/// `st` must have the network's shape ([`Mnn::fits`]); entries that do not
/// line up are skipped rather than indexed.
#[inline(always)]
fn forward_below(isa: Isa, layers: &[Layer], a: &[DVector<f64>], st: &mut State, x: &[f64]) {
    let big_l = layers.len();
    for l in 0..big_l {
        update_memory(
            a.get(l),
            st.r.get_mut(l),
            st.prev.get(l),
            st.dmem.get_mut(l),
        );
    }
    if let Some(n0) = st.n.first_mut() {
        copy(n0.as_mut_slice(), x);
    }
    for (l, layer) in layers.iter().enumerate().take(big_l.saturating_sub(1)) {
        // weight layer l + 1 maps level l to level l + 1
        let (lo, hi) = st.n.split_at_mut(l + 1);
        let (Some(input), Some(out), Some(mem)) = (lo.last(), hi.first_mut(), st.r.get(l)) else {
            continue;
        };
        let out = out.as_mut_slice();
        affine(
            isa,
            out,
            Some(layer.b.as_slice()),
            layer.w.as_slice(),
            input.as_slice(),
            Some((layer.q.as_slice(), mem.as_slice())),
        );
        tanh_inplace(isa, out);
    }
    for (prev, n) in st
        .prev
        .as_mut_slice()
        .iter_mut()
        .zip(st.n.iter())
        .take(big_l)
    {
        copy(prev.as_mut_slice(), n.as_slice());
    }
}

/// The output level of a forward step whose output layer has left n^L_k in
/// `st`: the output memory r^L_k (from y_{k-1}, with coefficients `a_out`),
/// y_k = n^L_k (+ `c` r^L_k with `output_memory`) in `st.y`, and y_k kept
/// as the next step's previous output.
#[inline(always)]
fn forward_output(
    a_out: Option<&DVector<f64>>,
    c: &DVector<f64>,
    output_memory: bool,
    st: &mut State,
) {
    update_memory(a_out, st.r.last_mut(), st.prev.last(), st.dmem.last_mut());
    if let Some(out) = st.n.last() {
        copy(st.y.as_mut_slice(), out.as_slice());
    }
    if output_memory {
        if let Some(r_out) = st.r.last() {
            for ((y, &c), &r) in
                st.y.as_mut_slice()
                    .iter_mut()
                    .zip(c.as_slice())
                    .zip(r_out.as_slice())
            {
                *y += c * r;
            }
        }
    }
    if let Some(prev_out) = st.prev.last_mut() {
        copy(prev_out.as_mut_slice(), st.y.as_slice());
    }
}

/// One forward step of the network made of `layers`, memory coefficients `a`
/// and output feedback `c` on the memory `st` with input `x` (N_0 values):
/// leaves y_k in `st.y` and everything the backward pass needs in `st`.
/// [`forward_below`], the output layer, [`forward_output`].
#[inline(always)]
fn forward_parts(
    isa: Isa,
    layers: &[Layer],
    a: &[DVector<f64>],
    c: &DVector<f64>,
    output_memory: bool,
    st: &mut State,
    x: &[f64],
) {
    forward_below(isa, layers, a, st, x);
    let big_l = layers.len();
    if let Some(layer) = layers.last() {
        let (lo, hi) = st.n.split_at_mut(big_l);
        if let (Some(input), Some(out), Some(mem)) =
            (lo.last(), hi.first_mut(), st.r.get(big_l - 1))
        {
            affine(
                isa,
                out.as_mut_slice(),
                Some(layer.b.as_slice()),
                layer.w.as_slice(),
                input.as_slice(),
                Some((layer.q.as_slice(), mem.as_slice())),
            );
        }
    }
    forward_output(a.get(big_l), c, output_memory, st);
}

/// The inputs of the output layer for [`STEPS`] steps and its results
/// (row-major, one step a row), for [`Mnn::predict_in`]'s blocks of steps.
struct OutputBlock {
    /// n^{L-1}_k of each step.
    below: Vec<f64>,
    /// r^{L-1}_k of each step.
    memory: Vec<f64>,
    /// n^L_k of each step.
    out: Vec<f64>,
}

impl Mnn {
    /// One forward step on the input already in `self.x`, on the network's
    /// own state (training, in [`Isa::training`]).
    #[inline(always)]
    pub(crate) fn forward(&mut self) {
        forward_parts(
            self.isa.training(),
            &self.layers,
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
            &self.layers,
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
            && same(&st.prev, &own.prev)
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
        let n_below = self.layers.last().map_or(0, |l| l.w.ncols());
        let mut blk = OutputBlock {
            below: vec![0.0; STEPS * n_below],
            memory: vec![0.0; STEPS * n_below],
            out: vec![0.0; STEPS * n_out],
        };
        // the whole loop in one build, so the step inlines into it
        with_isa!(
            self.isa,
            self.predict_loop(mem, x, segments, &mut out, &mut blk)
        );
        Ok(out)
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
    ) {
        let (n_in, n_out) = (self.cfg.n_inputs, self.cfg.n_outputs);
        let big_l = self.layers.len();
        let Some(layer) = self.layers.last() else {
            return;
        };
        let n_below = layer.w.ncols();
        let mut k = 0;
        for &len in segments {
            mem.clear();
            let mut left = len;
            while left > 0 {
                let steps = left.min(STEPS);
                for s in 0..steps {
                    let (Some(xk), Some(below), Some(memory)) = (
                        x.get((k + s) * n_in..(k + s + 1) * n_in),
                        blk.below.get_mut(s * n_below..(s + 1) * n_below),
                        blk.memory.get_mut(s * n_below..(s + 1) * n_below),
                    ) else {
                        return;
                    };
                    forward_below(self.isa, &self.layers, &self.a, mem, xk);
                    if let (Some(n), Some(r)) = (mem.n.get(big_l - 1), mem.r.get(big_l - 1)) {
                        copy(below, n.as_slice());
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
                    let (Some(nk), Some(yk), Some(n_l)) = (
                        blk.out.get(s * n_out..(s + 1) * n_out),
                        out.get_mut((k + s) * n_out..(k + s + 1) * n_out),
                        mem.n.last_mut(),
                    ) else {
                        return;
                    };
                    copy(n_l.as_mut_slice(), nk);
                    forward_output(self.a.get(big_l), &self.c, self.cfg.output_memory, mem);
                    copy(yk, mem.y.as_slice());
                }
                k += steps;
                left -= steps;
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
