//! Optimisers: plain SGD and Adam (Kingma & Ba 2015), for the one-step and
//! the multi-step training alike.
//!
//! Adam keeps, per parameter (W, Q, b, a, c), the moment estimates
//!
//! ```text
//! m <- beta1 m + (1 - beta1) g,   v <- beta2 v + (1 - beta2) g^2,   t <- t + 1
//! theta <- theta - lr * (m / (1 - beta1^t)) / (sqrt(v / (1 - beta2^t)) + eps)
//! ```
//!
//! with `lr_memory` for the memory coefficients a (then clipped to [0, 1])
//! and `lr` for the rest. After every update W and Q are projected onto the
//! spectral-norm constraint as with SGD, so the moments describe the
//! gradient of the unprojected problem: the projection is not part of the
//! gradient Adam sees. The moments and t are part of [`super::Params`], so
//! training resumes bit-identically after a save and a load.

use nalgebra::{DMatrix, DVector};

use super::kernels::{ger, with_isa};
use super::Mnn;
use crate::error::{check_finite, Error, Result};

/// One array per parameter of a network, shaped like it: gradients and
/// Adam's moments.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSet {
    /// Per weight layer l = 1..L at index l-1, (N_l, N_{l-1}).
    pub w: Vec<DMatrix<f64>>,
    /// Per weight layer, (N_l, N_{l-1}).
    pub q: Vec<DMatrix<f64>>,
    /// Per weight layer, (N_l,).
    pub b: Vec<DVector<f64>>,
    /// Per level l = 0..L, (N_l,).
    pub a: Vec<DVector<f64>>,
    /// (N_L,).
    pub c: DVector<f64>,
}

impl ParamSet {
    /// Zeros shaped like the parameters of `net`.
    pub fn zeros_like(net: &Mnn) -> Self {
        ParamSet {
            w: net.layers.iter().map(|l| l.w.map(|_| 0.0)).collect(),
            q: net.layers.iter().map(|l| l.q.map(|_| 0.0)).collect(),
            b: net.layers.iter().map(|l| l.b.map(|_| 0.0)).collect(),
            a: net.a.iter().map(|a| a.map(|_| 0.0)).collect(),
            c: net.c.map(|_| 0.0),
        }
    }

    fn slices_mut(&mut self) -> impl Iterator<Item = &mut [f64]> {
        self.w
            .iter_mut()
            .map(|m| m.as_mut_slice())
            .chain(self.q.iter_mut().map(|m| m.as_mut_slice()))
            .chain(self.b.iter_mut().map(|v| v.as_mut_slice()))
            .chain(self.a.iter_mut().map(|v| v.as_mut_slice()))
            .chain(std::iter::once(self.c.as_mut_slice()))
    }

    fn slices(&self) -> impl Iterator<Item = &[f64]> {
        self.w
            .iter()
            .map(|m| m.as_slice())
            .chain(self.q.iter().map(|m| m.as_slice()))
            .chain(self.b.iter().map(|v| v.as_slice()))
            .chain(self.a.iter().map(|v| v.as_slice()))
            .chain(std::iter::once(self.c.as_slice()))
    }

    /// Every array with its name under `prefix` (W1.., Q1.., b1.., a0.., c).
    fn named(&self, prefix: &str) -> Vec<(String, &[f64])> {
        let mut out = Vec::new();
        for (i, ((w, q), b)) in self.w.iter().zip(&self.q).zip(&self.b).enumerate() {
            out.push((format!("{prefix}W{}", i + 1), w.as_slice()));
            out.push((format!("{prefix}Q{}", i + 1), q.as_slice()));
            out.push((format!("{prefix}b{}", i + 1), b.as_slice()));
        }
        for (l, a) in self.a.iter().enumerate() {
            out.push((format!("{prefix}a{l}"), a.as_slice()));
        }
        out.push((format!("{prefix}c"), self.c.as_slice()));
        out
    }

    /// Sets every entry to zero.
    pub fn fill_zero(&mut self) {
        for s in self.slices_mut() {
            s.fill(0.0);
        }
    }

    /// Whether every entry is finite.
    pub fn all_finite(&self) -> bool {
        self.slices().all(|s| s.iter().all(|v| v.is_finite()))
    }

    /// Checks that the shapes are those of `net`'s parameters; `prefix`
    /// names the arrays in the error (adam_m.W1, adam_v.b2, ...).
    pub(crate) fn check_shape(&self, net: &Mnn, prefix: &str) -> Result<()> {
        let want = ParamSet::zeros_like(net);
        let count = |name: &str, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(Error::invalid(
                    &format!("{prefix}{name}"),
                    format!("expected {want} arrays, got {got}"),
                ))
            }
        };
        count("W", self.w.len(), want.w.len())?;
        count("Q", self.q.len(), want.q.len())?;
        count("b", self.b.len(), want.b.len())?;
        count("a", self.a.len(), want.a.len())?;
        let shape = |name: String, got: (usize, usize), want: (usize, usize)| {
            if got == want {
                Ok(())
            } else {
                Err(Error::shape(
                    &name,
                    format!("({}, {})", want.0, want.1),
                    format!("({}, {})", got.0, got.1),
                ))
            }
        };
        for (i, (g, w)) in self.w.iter().zip(&want.w).enumerate() {
            shape(format!("{prefix}W{}", i + 1), g.shape(), w.shape())?;
        }
        for (i, (g, w)) in self.q.iter().zip(&want.q).enumerate() {
            shape(format!("{prefix}Q{}", i + 1), g.shape(), w.shape())?;
        }
        let len = |name: String, got: usize, want: usize| {
            if got == want {
                Ok(())
            } else {
                Err(Error::shape(
                    &name,
                    format!("({want},)"),
                    format!("({got},)"),
                ))
            }
        };
        for (i, (g, w)) in self.b.iter().zip(&want.b).enumerate() {
            len(format!("{prefix}b{}", i + 1), g.len(), w.len())?;
        }
        for (i, (g, w)) in self.a.iter().zip(&want.a).enumerate() {
            len(format!("{prefix}a{i}"), g.len(), w.len())?;
        }
        len(format!("{prefix}c"), self.c.len(), want.c.len())
    }
}

/// Adam's hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamConfig {
    /// Decay of the first moment, in [0, 1).
    pub beta1: f64,
    /// Decay of the second moment, in [0, 1).
    pub beta2: f64,
    /// Added to sqrt(v_hat), > 0.
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// How the parameters move given a gradient.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Optimizer {
    /// theta <- theta - lr * g.
    Sgd,
    /// Adam with bias correction.
    Adam(AdamConfig),
}

impl Optimizer {
    /// Checks the hyper-parameters; the error names the offending one.
    pub fn validate(&self) -> Result<()> {
        if let Optimizer::Adam(c) = self {
            for (name, v) in [("beta1", c.beta1), ("beta2", c.beta2)] {
                if !(v.is_finite() && (0.0..1.0).contains(&v)) {
                    return Err(Error::invalid(name, format!("must lie in [0, 1), got {v}")));
                }
            }
            if !(c.eps.is_finite() && c.eps > 0.0) {
                return Err(Error::invalid(
                    "eps",
                    format!("must be finite and > 0, got {}", c.eps),
                ));
            }
        }
        Ok(())
    }

    /// `"sgd"` or `"adam"` (with the given hyper-parameters).
    pub fn parse(name: &str, adam: AdamConfig) -> Result<Self> {
        let opt = match name {
            "sgd" => Optimizer::Sgd,
            "adam" => Optimizer::Adam(adam),
            other => {
                return Err(Error::invalid(
                    "optimizer",
                    format!("expected \"sgd\" or \"adam\", got {other:?}"),
                ))
            }
        };
        opt.validate()?;
        Ok(opt)
    }
}

/// Adam's persistent state: the step count and both moments.
#[derive(Debug, Clone, PartialEq)]
pub struct AdamState {
    /// Number of updates taken.
    pub t: u64,
    /// First moments.
    pub m: ParamSet,
    /// Second moments (>= 0).
    pub v: ParamSet,
}

impl AdamState {
    /// The state before the first update.
    pub fn new(net: &Mnn) -> Self {
        AdamState {
            t: 0,
            m: ParamSet::zeros_like(net),
            v: ParamSet::zeros_like(net),
        }
    }

    /// Checks shapes against `net`, finiteness and v >= 0.
    pub(crate) fn validate(&self, net: &Mnn) -> Result<()> {
        self.m.check_shape(net, "adam_m.")?;
        self.v.check_shape(net, "adam_v.")?;
        for (name, s) in self.m.named("adam_m.") {
            check_finite(&name, s)?;
        }
        for (name, s) in self.v.named("adam_v.") {
            check_finite(&name, s)?;
            if s.iter().any(|&v| v < 0.0) {
                return Err(Error::invalid(&name, "second moments must be >= 0"));
            }
        }
        Ok(())
    }
}

/// theta -= lr * g.
#[inline(always)]
fn sgd_slice(theta: &mut [f64], g: &[f64], lr: f64) {
    for (t, &g) in theta.iter_mut().zip(g) {
        *t -= lr * g;
    }
}

/// One Adam step on a slice; `bc1`, `bc2` are the bias corrections.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn adam_slice(
    theta: &mut [f64],
    g: &[f64],
    m: &mut [f64],
    v: &mut [f64],
    lr: f64,
    cfg: &AdamConfig,
    bc1: f64,
    bc2: f64,
) {
    // x / 1.0 is x exactly (NaN, infinities and signed zeros included), and
    // both corrections round to 1.0 once beta^t < 2^-54 (t > 350 for beta1
    // = 0.9, t > 37,000 for beta2 = 0.999): skipping those divisions then
    // gives the same bits and saves the divider, this loop's bottleneck
    match (bc1 == 1.0, bc2 == 1.0) {
        (false, false) => adam_loop::<true, true>(theta, g, m, v, lr, cfg, bc1, bc2),
        (true, false) => adam_loop::<false, true>(theta, g, m, v, lr, cfg, bc1, bc2),
        (false, true) => adam_loop::<true, false>(theta, g, m, v, lr, cfg, bc1, bc2),
        (true, true) => adam_loop::<false, false>(theta, g, m, v, lr, cfg, bc1, bc2),
    }
}

/// [`adam_slice`] with the divisions by `bc1` (`DIV1`) and `bc2` (`DIV2`)
/// done or, when the correction is exactly 1, left out.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn adam_loop<const DIV1: bool, const DIV2: bool>(
    theta: &mut [f64],
    g: &[f64],
    m: &mut [f64],
    v: &mut [f64],
    lr: f64,
    cfg: &AdamConfig,
    bc1: f64,
    bc2: f64,
) {
    let (b1, b2, eps) = (cfg.beta1, cfg.beta2, cfg.eps);
    for (((t, &g), m), v) in theta.iter_mut().zip(g).zip(m).zip(v) {
        *m = b1 * *m + (1.0 - b1) * g;
        *v = b2 * *v + (1.0 - b2) * (g * g);
        let mh = if DIV1 { *m / bc1 } else { *m };
        let vh = if DIV2 { *v / bc2 } else { *v };
        *t -= lr * mh / (vh.sqrt() + eps);
    }
}

impl Mnn {
    /// The Adam state, if Adam has been used (or one was loaded).
    pub fn adam_state(&self) -> Option<&AdamState> {
        self.adam.as_ref()
    }

    /// Moves the parameters by gradient `g` (of the same shapes), clips a to
    /// [0, 1] and projects W and Q. The first Adam update allocates the
    /// moments (once).
    pub(crate) fn apply_gradient(
        &mut self,
        g: &ParamSet,
        lr: f64,
        lr_memory: f64,
        opt: &Optimizer,
    ) {
        with_isa!(self.isa, self.apply_gradient_impl(g, lr, lr_memory, opt))
    }

    /// [`Mnn::apply_gradient`] (inlined into its caller's instruction set).
    #[inline(always)]
    fn apply_gradient_impl(&mut self, g: &ParamSet, lr: f64, lr_memory: f64, opt: &Optimizer) {
        match opt {
            Optimizer::Sgd => {
                for (layer, ((gw, gq), gb)) in
                    self.layers.iter_mut().zip(g.w.iter().zip(&g.q).zip(&g.b))
                {
                    sgd_slice(layer.w.as_mut_slice(), gw.as_slice(), lr);
                    sgd_slice(layer.q.as_mut_slice(), gq.as_slice(), lr);
                    sgd_slice(layer.b.as_mut_slice(), gb.as_slice(), lr);
                }
                for (a, ga) in self.a.iter_mut().zip(&g.a) {
                    sgd_slice(a.as_mut_slice(), ga.as_slice(), lr_memory);
                }
                sgd_slice(self.c.as_mut_slice(), g.c.as_slice(), lr);
            }
            Optimizer::Adam(cfg) => {
                if self.adam.is_none() {
                    self.adam = Some(AdamState::new(self));
                }
                let Some(st) = self.adam.as_mut() else {
                    return;
                };
                st.t += 1;
                let t = st.t as f64;
                let bc1 = 1.0 - cfg.beta1.powf(t);
                let bc2 = 1.0 - cfg.beta2.powf(t);
                let (m, v) = (&mut st.m, &mut st.v);
                for (i, layer) in self.layers.iter_mut().enumerate() {
                    let (Some(gw), Some(gq), Some(gb)) = (g.w.get(i), g.q.get(i), g.b.get(i))
                    else {
                        continue;
                    };
                    let (Some(mw), Some(vw), Some(mq), Some(vq), Some(mb), Some(vb)) = (
                        m.w.get_mut(i),
                        v.w.get_mut(i),
                        m.q.get_mut(i),
                        v.q.get_mut(i),
                        m.b.get_mut(i),
                        v.b.get_mut(i),
                    ) else {
                        continue;
                    };
                    adam_slice(
                        layer.w.as_mut_slice(),
                        gw.as_slice(),
                        mw.as_mut_slice(),
                        vw.as_mut_slice(),
                        lr,
                        cfg,
                        bc1,
                        bc2,
                    );
                    adam_slice(
                        layer.q.as_mut_slice(),
                        gq.as_slice(),
                        mq.as_mut_slice(),
                        vq.as_mut_slice(),
                        lr,
                        cfg,
                        bc1,
                        bc2,
                    );
                    adam_slice(
                        layer.b.as_mut_slice(),
                        gb.as_slice(),
                        mb.as_mut_slice(),
                        vb.as_mut_slice(),
                        lr,
                        cfg,
                        bc1,
                        bc2,
                    );
                }
                for (((a, ga), ma), va) in self
                    .a
                    .iter_mut()
                    .zip(&g.a)
                    .zip(m.a.iter_mut())
                    .zip(v.a.iter_mut())
                {
                    adam_slice(
                        a.as_mut_slice(),
                        ga.as_slice(),
                        ma.as_mut_slice(),
                        va.as_mut_slice(),
                        lr_memory,
                        cfg,
                        bc1,
                        bc2,
                    );
                }
                adam_slice(
                    self.c.as_mut_slice(),
                    g.c.as_slice(),
                    m.c.as_mut_slice(),
                    v.c.as_mut_slice(),
                    lr,
                    cfg,
                    bc1,
                    bc2,
                );
            }
        }
        for a in &mut self.a {
            for v in a.as_mut_slice() {
                *v = v.clamp(0.0, 1.0);
            }
        }
        self.normalise(self.cfg.power_iterations);
    }

    /// Writes the one-step gradient of the last [`Mnn::backward`] into `g`
    /// (the gradients of `update`, as arrays).
    #[inline(always)]
    pub(crate) fn one_step_gradient(&self, g: &mut ParamSet) {
        let st = &self.state;
        let isa = self.isa.training();
        for (l, d) in self.delta.iter().enumerate() {
            let (Some(gw), Some(gq), Some(gb), Some(input), Some(mem)) = (
                g.w.get_mut(l),
                g.q.get_mut(l),
                g.b.get_mut(l),
                st.n.get(l),
                st.r.get(l),
            ) else {
                continue;
            };
            ger::<true>(isa, gw.as_mut_slice(), 1.0, d.as_slice(), input.as_slice());
            ger::<true>(isa, gq.as_mut_slice(), 1.0, d.as_slice(), mem.as_slice());
            crate::linalg::copy(gb.as_mut_slice(), d.as_slice());
        }
        for ((ga, gm), dm) in g.a.iter_mut().zip(&self.gmem).zip(&st.dmem) {
            for ((ga, &gm), &dm) in ga
                .as_mut_slice()
                .iter_mut()
                .zip(gm.as_slice())
                .zip(dm.as_slice())
            {
                *ga = gm * dm;
            }
        }
        let big_l = self.layers.len();
        let (Some(ga_out), Some(e), Some(dm), Some(r_out)) = (
            g.a.get_mut(big_l),
            self.delta.last(),
            st.dmem.last(),
            st.r.last(),
        ) else {
            return;
        };
        if self.cfg.output_memory {
            for (((ga, gc), &e), (&c, (&dm, &r))) in ga_out
                .iter_mut()
                .zip(g.c.iter_mut())
                .zip(e.iter())
                .zip(self.c.iter().zip(dm.iter().zip(r_out.iter())))
            {
                *ga = c * e * dm;
                *gc = e * r;
            }
        } else {
            ga_out.fill(0.0);
            g.c.fill(0.0);
        }
    }

    /// One-step training of one sample (input in `self.x`) with `opt`;
    /// returns |y_k - t_k|^2. SGD is exactly [`Mnn::train_sample`].
    pub(crate) fn train_sample_opt(
        &mut self,
        t: &[f64],
        lr: f64,
        lr_memory: f64,
        opt: &Optimizer,
        g: &mut ParamSet,
    ) -> f64 {
        match opt {
            Optimizer::Sgd => {
                let mut rescale = self.no_rescale();
                let sq = self.train_sample(t, lr, lr_memory, &mut rescale);
                self.apply_rescale(&mut rescale);
                sq
            }
            Optimizer::Adam(_) => with_isa!(self.isa, {
                self.forward();
                let sq = self.backward(t);
                if sq.is_finite() {
                    self.one_step_gradient(g);
                    self.apply_gradient_impl(g, lr, lr_memory, opt);
                }
                sq
            }),
        }
    }
}
