//! Spectral norms: power iteration with a persistent left vector (the scheme of
//! torch's `spectral_norm`) and the exact value from nalgebra's SVD.

use nalgebra::{DMatrix, DVector, SVD};

use crate::error::{Error, Result};
use crate::linalg::{self, dot, normalize, scale};
use crate::mnn::kernels;

/// Normalisation floor of the power iteration (as torch's `spectral_norm`).
pub const EPS: f64 = 1e-12;

/// Persistent state of the power iteration for one matrix.
///
/// `u` (rows) is the running estimate of the top left singular vector; `v`
/// (columns) and `wv` (rows) are scratch buffers, so an update allocates
/// nothing.
#[derive(Debug, Clone, PartialEq)]
pub struct PowerIteration {
    /// Left singular vector estimate, unit norm, length = rows.
    pub u: DVector<f64>,
    v: DVector<f64>,
    wv: DVector<f64>,
}

impl PowerIteration {
    /// A power iteration for a `rows x cols` matrix starting from `u0`
    /// (normalised here). `u0` must have `rows` entries.
    pub fn new(u0: DVector<f64>, cols: usize) -> Self {
        let mut u = u0;
        normalize(u.as_mut_slice(), EPS);
        Self::from_unit(u, cols)
    }

    /// Like [`PowerIteration::new`] but keeps `u` bit for bit (a vector
    /// saved from a running iteration).
    pub fn from_unit(u: DVector<f64>, cols: usize) -> Self {
        let rows = u.len();
        PowerIteration {
            u,
            v: DVector::zeros(cols),
            wv: DVector::zeros(rows),
        }
    }

    /// Runs `iterations` steps (at least one) on `w` and returns the estimate
    /// sigma = u^T W v.
    ///
    /// Each step is v = W^T u / |W^T u|, u = W v / |W v|, as in torch.
    #[inline(always)]
    pub fn estimate(&mut self, w: &DMatrix<f64>, iterations: usize) -> f64 {
        for _ in 0..iterations.max(1) {
            linalg::gemv_t(self.v.as_mut_slice(), w.as_slice(), self.u.as_slice());
            normalize(self.v.as_mut_slice(), EPS);
            kernels::affine(
                kernels::Isa::Portable,
                self.wv.as_mut_slice(),
                None,
                w.as_slice(),
                self.v.as_slice(),
                None,
            );
            self.u.copy_from(&self.wv);
            normalize(self.u.as_mut_slice(), EPS);
        }
        dot(self.u.as_slice(), self.wv.as_slice())
    }

    /// Quarter 1 of a step of [`PowerIteration::estimate`]: v = W^T u.
    ///
    /// The quarters (1 to 4, in order) and [`PowerIteration::sigma`] let a
    /// caller interleave the independent power iterations of several
    /// matrices: each sees the same operations as in `estimate`, so the
    /// results are the same.
    #[inline(always)]
    pub(crate) fn step_v(&mut self, isa: kernels::Isa, w: &DMatrix<f64>) {
        kernels::gemv_t(isa, self.v.as_mut_slice(), w.as_slice(), self.u.as_slice());
    }

    /// Quarter 1 after an SGD step: W += alpha d x^T, then v = W^T u of
    /// the updated W, in one pass over W ([`kernels::ger_gemv_t`]; the same
    /// results as [`kernels::ger`] and then [`PowerIteration::step_v`]).
    #[inline(always)]
    pub(crate) fn step_v_after_ger(
        &mut self,
        isa: kernels::Isa,
        w: &mut DMatrix<f64>,
        alpha: f64,
        (d, x): (&[f64], &[f64]),
    ) {
        kernels::ger_gemv_t(
            isa,
            w.as_mut_slice(),
            alpha,
            (d, x),
            (self.v.as_mut_slice(), self.u.as_slice()),
        );
    }

    /// Quarter 2: v normalised.
    #[inline(always)]
    pub(crate) fn step_norm_v(&mut self) {
        normalize(self.v.as_mut_slice(), EPS);
    }

    /// Quarter 3, of two power iterations at once (`a` of `w_a`, `b` of
    /// `w_b`): u = W v of each, the two products side by side
    /// ([`kernels::affine_pair`]; the same results as one after the other).
    #[inline(always)]
    pub(crate) fn step_u_pair(
        isa: kernels::Isa,
        (a, w_a): (&mut Self, &DMatrix<f64>),
        (b, w_b): (&mut Self, &DMatrix<f64>),
    ) {
        kernels::affine_pair(
            isa,
            (a.wv.as_mut_slice(), w_a.as_slice(), a.v.as_slice()),
            (b.wv.as_mut_slice(), w_b.as_slice(), b.v.as_slice()),
        );
        linalg::copy(a.u.as_mut_slice(), a.wv.as_slice());
        linalg::copy(b.u.as_mut_slice(), b.wv.as_slice());
    }

    /// Quarter 4: u normalised.
    #[inline(always)]
    pub(crate) fn step_norm_u(&mut self) {
        normalize(self.u.as_mut_slice(), EPS);
    }

    /// The estimate u^T W v after the last step.
    #[inline(always)]
    pub(crate) fn sigma(&self) -> f64 {
        dot(self.u.as_slice(), self.wv.as_slice())
    }
}

/// How a weight matrix is held at spectral norm `s`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NormMode {
    /// Rescale to sigma = s after every update (the paper's SN-MNN).
    Exact,
    /// Rescale only when sigma > s (a bound, as in Neural-Lander).
    Clip,
}

impl NormMode {
    /// Parses "exact" or "clip".
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "exact" => Ok(NormMode::Exact),
            "clip" => Ok(NormMode::Clip),
            other => Err(Error::invalid(
                "norm",
                format!("expected \"exact\" or \"clip\", got {other:?}"),
            )),
        }
    }

    /// The name accepted by [`NormMode::parse`].
    pub fn name(self) -> &'static str {
        match self {
            NormMode::Exact => "exact",
            NormMode::Clip => "clip",
        }
    }
}

/// Runs at least `min_iterations` steps and then continues until the estimate
/// changes by less than 1e-13 relative between steps (at most `max_iterations`).
/// Returns the final estimate.
pub fn converge(
    w: &DMatrix<f64>,
    pi: &mut PowerIteration,
    min_iterations: usize,
    max_iterations: usize,
) -> f64 {
    let mut sigma = pi.estimate(w, min_iterations);
    for _ in min_iterations..max_iterations {
        let next = pi.estimate(w, 1);
        let done = (next - sigma).abs() <= 1e-13 * next.abs();
        sigma = next;
        if done {
            break;
        }
    }
    sigma
}

/// Estimates sigma(W) with `pi` and rescales `w` towards `s` per `mode`.
/// Returns the estimate before rescaling.
#[inline(always)]
pub fn project(
    w: &mut DMatrix<f64>,
    pi: &mut PowerIteration,
    s: f64,
    mode: NormMode,
    iterations: usize,
) -> f64 {
    let sigma = pi.estimate(w, iterations);
    rescale(w, sigma, s, mode);
    sigma
}

/// Rescales `w`, whose spectral norm is estimated as `sigma`, towards `s`.
#[inline(always)]
pub fn rescale(w: &mut DMatrix<f64>, sigma: f64, s: f64, mode: NormMode) {
    if let Some(c) = rescale_factor(sigma, s, mode) {
        scale(w.as_mut_slice(), c);
    }
}

/// The factor [`rescale`] multiplies a matrix by (None: it leaves it as it
/// is).
#[inline(always)]
pub fn rescale_factor(sigma: f64, s: f64, mode: NormMode) -> Option<f64> {
    let rescale = match mode {
        NormMode::Exact => sigma > EPS,
        NormMode::Clip => sigma > s,
    };
    rescale.then(|| s / sigma)
}

/// The exact spectral norm (largest singular value) of `w`.
pub fn spectral_norm(w: &DMatrix<f64>) -> Result<f64> {
    if w.is_empty() {
        return Ok(0.0);
    }
    let svd = SVD::try_new(w.clone(), false, false, f64::EPSILON, 10_000)
        .ok_or_else(|| Error::Numerical("SVD did not converge".into()))?;
    Ok(svd.singular_values.max())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use approx::assert_relative_eq;

    fn random_matrix(rows: usize, cols: usize, rng: &mut Rng) -> DMatrix<f64> {
        DMatrix::from_fn(rows, cols, |_, _| rng.normal())
    }

    #[test]
    fn power_iteration_converges_to_svd() {
        let mut rng = Rng::new(1);
        for &(r, c) in &[(100, 11), (3, 100), (50, 50), (1, 7), (7, 1)] {
            let w = random_matrix(r, c, &mut rng);
            let exact = spectral_norm(&w).unwrap();
            let mut pi = PowerIteration::new(DVector::from_fn(r, |_, _| rng.normal()), c);
            let est = pi.estimate(&w, 2000);
            assert!(
                (est - exact).abs() < 1e-9 * exact.max(1.0),
                "{r}x{c}: {est} vs {exact}"
            );
        }
    }

    #[test]
    fn estimate_never_exceeds_exact_norm() {
        // u^T W v with unit u, v is a lower bound of sigma_max.
        let mut rng = Rng::new(2);
        let w = random_matrix(20, 30, &mut rng);
        let exact = spectral_norm(&w).unwrap();
        let mut pi = PowerIteration::new(DVector::from_fn(20, |_, _| rng.normal()), 30);
        for _ in 0..50 {
            let est = pi.estimate(&w, 1);
            assert!(est <= exact * (1.0 + 1e-12));
        }
    }

    #[test]
    fn exact_and_clip_projection() {
        let mut rng = Rng::new(3);
        let mut w = random_matrix(10, 4, &mut rng);
        let mut pi = PowerIteration::new(DVector::from_fn(10, |_, _| rng.normal()), 4);
        project(&mut w, &mut pi, 0.5, NormMode::Exact, 200);
        assert_relative_eq!(spectral_norm(&w).unwrap(), 0.5, max_relative = 1e-9);
        // clip leaves a matrix already below the bound untouched
        let before = w.clone();
        project(&mut w, &mut pi, 2.0, NormMode::Clip, 5);
        assert_eq!(w, before);
        project(&mut w, &mut pi, 0.25, NormMode::Clip, 200);
        assert_relative_eq!(spectral_norm(&w).unwrap(), 0.25, max_relative = 1e-9);
    }

    #[test]
    fn zero_matrix_is_left_alone() {
        let mut w = DMatrix::zeros(3, 3);
        let mut pi = PowerIteration::new(DVector::from_element(3, 1.0), 3);
        let s = project(&mut w, &mut pi, 1.0, NormMode::Exact, 3);
        assert_eq!(s, 0.0);
        assert!(w.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn parse_modes() {
        assert_eq!(NormMode::parse("exact").unwrap(), NormMode::Exact);
        assert_eq!(NormMode::parse("clip").unwrap(), NormMode::Clip);
        assert!(NormMode::parse("EXACT").is_err());
    }
}
