//! The memory neuron network (SPEC §2) with optional spectral normalisation.
//!
//! Levels l = 0..L carry neurons (level 0 is the input, level L the output);
//! weight layers l = 1..L map level l-1 to level l. Every neuron of every
//! level has one memory neuron:
//!
//! ```text
//! r^l_k = a^l * n^l_{k-1} + (1 - a^l) * r^l_{k-1}          l = 0..L-1
//! n^l_k = phi_l(W^l n^{l-1}_k + Q^l r^{l-1}_k + b^l)        l = 1..L
//! r^L_k = a^L * y_{k-1} + (1 - a^L) * r^L_{k-1}
//! y_k   = n^L_k + c * r^L_k                                 (output memory, optional)
//! ```
//!
//! phi is tanh for hidden levels and the identity at the output. All memory
//! starts at zero at the start of a segment.

mod activation;
mod bptt;
mod infer;
pub(crate) mod kernels;
mod optim;
mod params;
pub(crate) mod train;

use nalgebra::{DMatrix, DVector};

use crate::error::{Error, Result};
use crate::linalg;
use crate::rng::Rng;
pub use crate::spectral::NormMode;
use crate::spectral::{self, PowerIteration};

pub use bptt::Feedback;
pub use infer::RolloutScale;
pub use optim::{AdamConfig, AdamState, Optimizer, ParamSet};
pub use params::Params;

/// Power-iteration steps used at least once at initialisation (SPEC §2, as
/// torch's `spectral_norm`).
pub const INIT_POWER_ITERATIONS: usize = 15;
/// Upper limit of the initial power iteration. Fifteen steps are not enough
/// for a freshly drawn 100 x 11 matrix, whose top singular values are close
/// together (Marchenko-Pastur): the estimate is then low by ~0.2 % and the
/// "exact" rescaling overshoots the bound by as much. So initialisation
/// iterates on until the estimate is stationary to 1e-13 (typically a few
/// hundred steps, once); every later update uses `power_iterations` steps.
pub const INIT_MAX_POWER_ITERATIONS: usize = 5000;
/// Most power-iteration steps per update. The persistent left vector already
/// tracks the top singular vector from one update to the next, so one step
/// (torch's default) is usual; each step costs two matrix-vector products per
/// matrix, so 100 steps make an update about 100 times slower, and more would
/// only look like a hang.
pub const MAX_POWER_ITERATIONS: usize = 100;
/// How far the exact spectral norm of a loaded W or Q may exceed the target
/// gamma^(1/L) (a factor). One power-iteration step per update lets the true
/// norm run ahead of its estimate while the weights move fast: trained
/// networks measured up to 1.24 times the target (Adam, lr 0.03, 3 epochs).
/// Weights beyond twice the target do not come from this network's training.
pub const LOAD_NORM_SLACK: f64 = 2.0;
/// Relative amount by which an "exact" W or Q may fall short of the target.
/// The projection divides by an estimate that never exceeds the true norm,
/// so a trained matrix is never below the target but for rounding.
pub const LOAD_NORM_SHORTFALL: f64 = 1e-6;
/// Largest number of weights (all W and Q) a network may have: 50 million
/// (400 MB of float64, 100,000 times the paper's 11-100-3 network).
pub const MAX_WEIGHTS: usize = 50_000_000;

/// Architecture and normalisation of a network.
#[derive(Debug, Clone, PartialEq)]
pub struct MnnConfig {
    /// Number of inputs N_0.
    pub n_inputs: usize,
    /// Number of outputs N_L.
    pub n_outputs: usize,
    /// Hidden level widths N_1..N_{L-1} (may be empty: L = 1).
    pub hidden: Vec<usize>,
    /// Lipschitz bound gamma; each W and Q is held at spectral norm
    /// gamma^(1/L). `None` is the plain MNN.
    pub gamma: Option<f64>,
    /// Exact rescaling or clipping.
    pub norm: NormMode,
    /// Power-iteration steps per update, 1..=[`MAX_POWER_ITERATIONS`].
    pub power_iterations: usize,
    /// Whether y_k = n^L_k + c * r^L_k (true) or y_k = n^L_k (false).
    pub output_memory: bool,
    /// Seed of initialisation and of segment shuffling.
    pub seed: u64,
}

impl MnnConfig {
    /// Level widths N_0..N_L.
    pub fn sizes(&self) -> Vec<usize> {
        let mut s = Vec::with_capacity(self.hidden.len() + 2);
        s.push(self.n_inputs);
        s.extend_from_slice(&self.hidden);
        s.push(self.n_outputs);
        s
    }

    /// Number of weight layers L.
    pub fn n_layers(&self) -> usize {
        self.hidden.len() + 1
    }

    /// Target spectral norm per matrix, gamma^(1/L), if normalised.
    pub fn target_norm(&self) -> Option<f64> {
        self.gamma.map(|g| g.powf(1.0 / self.n_layers() as f64))
    }

    /// Checks every field; the error names the offending argument.
    pub fn validate(&self) -> Result<()> {
        if self.n_inputs == 0 {
            return Err(Error::invalid("n_inputs", "must be >= 1"));
        }
        if self.n_outputs == 0 {
            return Err(Error::invalid("n_outputs", "must be >= 1"));
        }
        if let Some(i) = self.hidden.iter().position(|&h| h == 0) {
            return Err(Error::invalid(
                "hidden",
                format!("layer widths must be >= 1, hidden[{i}] = 0"),
            ));
        }
        if let Some(g) = self.gamma {
            if !(g.is_finite() && g > 0.0) {
                return Err(Error::invalid(
                    "gamma",
                    format!("must be a positive finite number or None, got {g}"),
                ));
            }
        }
        if !(1..=MAX_POWER_ITERATIONS).contains(&self.power_iterations) {
            return Err(Error::invalid(
                "power_iterations",
                format!(
                    "must lie in [1, {MAX_POWER_ITERATIONS}], got {}",
                    self.power_iterations
                ),
            ));
        }
        // W and Q of every layer: refuse sizes whose allocation would abort the
        // process instead of raising an error
        let sizes = self.sizes();
        let weights = sizes.windows(2).try_fold(0usize, |acc, w| {
            w[0].checked_mul(w[1])
                .and_then(|n| n.checked_mul(2))
                .and_then(|n| acc.checked_add(n))
        });
        match weights {
            Some(n) if n <= MAX_WEIGHTS => Ok(()),
            _ => Err(Error::invalid(
                "n_inputs, hidden, n_outputs",
                format!(
                    "layer sizes {sizes:?} need more than {MAX_WEIGHTS} weights; \
                     this network is far larger than the method needs"
                ),
            )),
        }
    }
}

/// The projection's rescaling of each layer's W and Q ([`Mnn::update`]),
/// not yet applied: `[c_W, c_Q]` per layer, None where a matrix stays as it
/// is.
pub(crate) type Rescale = Vec<[Option<f64>; 2]>;

/// One weight layer l (maps level l-1 to level l) with its power iterations.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Layer {
    pub(crate) w: DMatrix<f64>,
    pub(crate) q: DMatrix<f64>,
    pub(crate) b: DVector<f64>,
    pub(crate) pi_w: PowerIteration,
    pub(crate) pi_q: PowerIteration,
}

impl Layer {
    /// The factors [`spectral::rescale`] would multiply W and Q by after
    /// their power iterations' last step (toward norm `s`).
    #[inline(always)]
    fn rescale_factors(&self, s: f64, mode: NormMode) -> [Option<f64>; 2] {
        [self.pi_w.sigma(), self.pi_q.sigma()].map(|sigma| spectral::rescale_factor(sigma, s, mode))
    }

    /// W *= c_W and Q *= c_Q, each where its factor is set.
    #[inline(always)]
    fn rescale(&mut self, [cw, cq]: [Option<f64>; 2]) {
        for (m, c) in [(&mut self.w, cw), (&mut self.q, cq)] {
            if let Some(c) = c {
                linalg::scale(m.as_mut_slice(), c);
            }
        }
    }
}

/// Memory and activations of the network between steps (the part that is
/// reset at a segment start), plus the per-step buffers of training. A step
/// reads its previous activations n^l_{k-1} and output y_{k-1} from `n` and
/// `y` before it overwrites them.
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    /// n^l_k for l = 0..L (n[L] is the output level before memory feedback).
    pub(crate) n: Vec<DVector<f64>>,
    /// r^l_k for l = 0..L.
    pub(crate) r: Vec<DVector<f64>>,
    /// (n^l_{k-1} - r^l_{k-1}) of the current step, for the memory gradient.
    pub(crate) dmem: Vec<DVector<f64>>,
    /// y_k.
    pub(crate) y: DVector<f64>,
}

impl State {
    fn zeros(sizes: &[usize]) -> Self {
        let z = |n: usize| DVector::zeros(n);
        let last = sizes.last().copied().unwrap_or(0);
        State {
            n: sizes.iter().map(|&s| z(s)).collect(),
            r: sizes.iter().map(|&s| z(s)).collect(),
            dmem: sizes.iter().map(|&s| z(s)).collect(),
            y: z(last),
        }
    }

    /// Zeroes every entry (the memory at a segment start).
    pub fn clear(&mut self) {
        for v in self
            .n
            .iter_mut()
            .chain(self.r.iter_mut())
            .chain(self.dmem.iter_mut())
        {
            v.fill(0.0);
        }
        self.y.fill(0.0);
    }
}

/// A memory neuron network, spectrally normalised when `gamma` is set.
#[derive(Debug, Clone, PartialEq)]
pub struct Mnn {
    pub(crate) cfg: MnnConfig,
    /// Weight layers 1..L, stored at index l-1.
    pub(crate) layers: Vec<Layer>,
    /// Memory coefficients a^l, l = 0..L, each in [0, 1].
    pub(crate) a: Vec<DVector<f64>>,
    /// Output memory feedback gains c (N_L).
    pub(crate) c: DVector<f64>,
    pub(crate) state: State,
    /// delta^l for l = 1..L at index l-1 (training scratch).
    pub(crate) delta: Vec<DVector<f64>>,
    /// Back-propagated signal into each level's memory, Q^{l+1}^T delta^{l+1}
    /// (training scratch, index l for l = 0..L-1).
    pub(crate) gmem: Vec<DVector<f64>>,
    /// Input buffer of one step.
    pub(crate) x: DVector<f64>,
    pub(crate) rng: Rng,
    /// The instruction set the hot loops run in (detected at run time).
    /// Results are bit-identical in every one: the kernels fix their order
    /// of operations and never fuse a multiply and an add.
    pub(crate) isa: kernels::Isa,
    /// Adam's moments, from the first Adam update on (None for SGD).
    pub(crate) adam: Option<AdamState>,
    /// `cfg.target_norm()`, computed once.
    pub(crate) target_norm: Option<f64>,
}

impl Mnn {
    /// A freshly initialised network.
    ///
    /// W and Q are drawn uniformly in +-1/sqrt(N_{l-1}), biases and c are
    /// zero, memory coefficients uniform in [0, 1] (Sastry et al. 1994), and
    /// the power-iteration vectors are random normal. With `gamma` set, each
    /// matrix is then projected with [`INIT_POWER_ITERATIONS`] iterations.
    pub fn new(cfg: MnnConfig) -> Result<Self> {
        cfg.validate()?;
        let sizes = cfg.sizes();
        let mut rng = Rng::new(cfg.seed);
        let mut layers = Vec::with_capacity(cfg.n_layers());
        for win in sizes.windows(2) {
            let (fan_in, fan_out) = (win[0], win[1]);
            let bound = 1.0 / (fan_in as f64).sqrt();
            let mut mat =
                || DMatrix::from_fn(fan_out, fan_in, |_, _| rng.uniform_range(-bound, bound));
            let w = mat();
            let q = mat();
            let pi_w = PowerIteration::new(DVector::from_fn(fan_out, |_, _| rng.normal()), fan_in);
            let pi_q = PowerIteration::new(DVector::from_fn(fan_out, |_, _| rng.normal()), fan_in);
            layers.push(Layer {
                w,
                q,
                b: DVector::zeros(fan_out),
                pi_w,
                pi_q,
            });
        }
        let a = sizes
            .iter()
            .map(|&s| DVector::from_fn(s, |_, _| rng.uniform()))
            .collect();
        let n_out = cfg.n_outputs;
        let cfg_norm = cfg.target_norm();
        let mut net = Mnn {
            state: State::zeros(&sizes),
            delta: sizes[1..].iter().map(|&s| DVector::zeros(s)).collect(),
            gmem: sizes[..sizes.len() - 1]
                .iter()
                .map(|&s| DVector::zeros(s))
                .collect(),
            x: DVector::zeros(cfg.n_inputs),
            c: DVector::zeros(n_out),
            layers,
            a,
            rng,
            cfg,
            isa: kernels::Isa::detect(),
            adam: None,
            target_norm: cfg_norm,
        };
        if let Some(s) = net.cfg.target_norm() {
            let mode = net.cfg.norm;
            for layer in &mut net.layers {
                for (w, pi) in [
                    (&mut layer.w, &mut layer.pi_w),
                    (&mut layer.q, &mut layer.pi_q),
                ] {
                    let sigma =
                        spectral::converge(w, pi, INIT_POWER_ITERATIONS, INIT_MAX_POWER_ITERATIONS);
                    spectral::rescale(w, sigma, s, mode);
                }
            }
        }
        Ok(net)
    }

    /// The configuration.
    pub fn config(&self) -> &MnnConfig {
        &self.cfg
    }

    /// Projects every W and Q onto the spectral-norm constraint (no-op for
    /// the plain MNN).
    #[inline(always)]
    pub(crate) fn normalise(&mut self, iterations: usize) {
        let Some(s) = self.target_norm else {
            return;
        };
        self.step_v_all();
        self.power_steps_after_v(iterations);
        let mode = self.cfg.norm;
        for l in self.layers.iter_mut() {
            let f = l.rescale_factors(s, mode);
            l.rescale(f);
        }
    }

    /// Quarter 1 of a power-iteration step, v = W^T u, of every W and Q.
    #[inline(always)]
    fn step_v_all(&mut self) {
        let isa = self.isa.training();
        for l in self.layers.iter_mut() {
            l.pi_w.step_v(isa, &l.w);
            l.pi_q.step_v(isa, &l.q);
        }
    }

    /// [`Mnn::normalise`] once quarter 1 of its first power-iteration step
    /// (v = W^T u of every W and Q) is done ([`Mnn::update`] computes it in
    /// the SGD step's pass over the weights), with the rescaling left in
    /// `rescale` (one entry per layer) instead of applied: for the next
    /// [`Mnn::forward_rescaling`] or [`Mnn::apply_rescale`].
    #[inline(always)]
    pub(crate) fn normalise_after_v_deferred(&mut self, iterations: usize, rescale: &mut Rescale) {
        let Some(s) = self.target_norm else {
            return;
        };
        self.power_steps_after_v(iterations);
        let mode = self.cfg.norm;
        for (l, f) in self.layers.iter().zip(rescale.iter_mut()) {
            *f = l.rescale_factors(s, mode);
        }
    }

    /// No rescaling pending, for each layer (see [`Rescale`]).
    pub(crate) fn no_rescale(&self) -> Rescale {
        vec![[None; 2]; self.layers.len()]
    }

    /// Applies the rescaling left in `rescale` and clears it.
    pub(crate) fn apply_rescale(&mut self, rescale: &mut Rescale) {
        for (l, f) in self.layers.iter_mut().zip(rescale.iter_mut()) {
            l.rescale(std::mem::take(f));
        }
    }

    /// The power-iteration steps of [`Mnn::normalise`] after its first
    /// quarter 1.
    #[inline(always)]
    fn power_steps_after_v(&mut self, iterations: usize) {
        // spectral::project of every W and Q, their independent power
        // iterations interleaved step by step so that one matrix's chains of
        // dependent operations (reductions, square roots, divisions) overlap
        // the others'; each matrix sees the same operations as in `project`
        let isa = self.isa.training();
        for step in 0..iterations.max(1) {
            if step > 0 {
                self.step_v_all();
            }
            for l in self.layers.iter_mut() {
                l.pi_w.step_norm_v();
                l.pi_q.step_norm_v();
            }
            for l in self.layers.iter_mut() {
                PowerIteration::step_u_pair(isa, (&mut l.pi_w, &l.w), (&mut l.pi_q, &l.q));
            }
            for l in self.layers.iter_mut() {
                l.pi_w.step_norm_u();
                l.pi_q.step_norm_u();
            }
        }
    }

    /// Zeroes all memory (start of a segment).
    pub fn reset(&mut self) {
        self.state.clear();
    }

    /// Exact spectral norms (SVD) of (W^l, Q^l) for l = 1..L.
    pub fn spectral_norms(&self) -> Result<Vec<(f64, f64)>> {
        self.layers
            .iter()
            .map(|l| {
                Ok((
                    spectral::spectral_norm(&l.w)?,
                    spectral::spectral_norm(&l.q)?,
                ))
            })
            .collect()
    }

    /// prod_l sigma(W^l): a Lipschitz constant of y_k with respect to the
    /// current input x_k, memory held fixed (the paper's theorem; tanh is
    /// 1-Lipschitz).
    pub fn lipschitz_bound(&self) -> Result<f64> {
        self.layers
            .iter()
            .try_fold(1.0, |acc, l| Ok(acc * spectral::spectral_norm(&l.w)?))
    }

    /// A copy of the memory state (for streaming from a saved point).
    pub fn state(&self) -> State {
        self.state.clone()
    }

    /// Restores a state taken by [`Mnn::state`] from a network of the same shape.
    pub fn set_state(&mut self, state: State) -> Result<()> {
        if !self.fits(&state) {
            return Err(Error::invalid(
                "state",
                "taken from a network of another shape",
            ));
        }
        self.state = state;
        Ok(())
    }
}

#[cfg(test)]
mod tests;
