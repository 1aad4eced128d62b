"""``snmnn.HybridEstimator``: physics in the loop, an SN-MNN learning the residual acceleration.

The state is position and velocity (p, v), ENU. Each step integrates the
translational Eq. (1) of the paper with coefficients fitted on the training
flights (:class:`snmnn.baselines.Physics`, SPEC §4's physics baseline),

    a = R(q) e_z c S - g e_z - k_d v + a_res,     S = sum_i (omega_i / omega_max)^2,

where a_res is the output of a spectrally normalised memory neuron network
fed by quantities the vehicle knows without a position fix (velocity, the
thrust vector, rotor speeds, attitude; see :data:`RESIDUAL_FEATURES`). This
is the Neural-Lander / Neural-Fly arrangement: the physics carries the
state, the network only corrects the acceleration, and its Lipschitz bound
gamma bounds how fast that correction can change with its inputs
(standardised units: inputs and the residual are divided by their training
standard deviations). With a_res = 0 the estimator *is* the physics baseline
(tested).

Integration over one step k-1 -> k (dt = t_k - t_{k-1}), Heun's method as in
:meth:`Physics.rollout`, with the residual evaluated once per step at the
step's start and held over it:

    r      = network(features(v_{k-1}, sample k-1))
    a0     = a_phys(sample k-1, v_{k-1}) + r
    v_pred = v_{k-1} + a0 dt
    a1     = a_phys(sample k, v_pred) + r
    v_k    = v_{k-1} + (a0 + a1) dt / 2
    p_k    = p_{k-1} + (v_{k-1} + v_k) dt / 2

Training (one step, teacher forcing of the whole state): the velocity is the
log's (``log.vel``, else central differences of position) smoothed by a
centred moving average of ``smooth_s`` seconds (mocap positions are
differentiated twice; the filter keeps the noise out of the targets, and
training is offline so a centred filter is legitimate); the target at step k
is the residual the integration above needs to reproduce the smoothed
velocity, r_k = (v_k - v_{k-1}) / dt - (a_phys(k-1, v_{k-1}) + a_phys(k, v_k)) / 2.

Velocity at inference. The :class:`HybridStepper` carries v itself:
``warm(k)`` (the teacher-forced run while the fix is still there) sets it
to the true velocity at sample k-1, the same velocity the physics and
constant-velocity baselines start from (:func:`snmnn.baselines.velocity`).
``step(k, prev_pos)`` takes the position from the caller and keeps its own
velocity. When the caller's ``prev_pos`` differs from the stepper's last
output (the EKF corrected it, or teacher mode fed the truth) the difference
d feeds back into the velocity as v += velocity_gain * d / dt (an alpha-beta
observer with alpha = 1); ``velocity_gain = 0`` (default) keeps the velocity
unchanged. In free mode d = 0 and the estimator dead reckons.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from snmnn import features as F
from snmnn.baselines import Physics, causal_velocity, velocity
from snmnn.estimator import Track, prepare_log, track_of
from snmnn.mnn import SNMNN
from snmnn.modelfile import Persistent

__all__ = ["RESIDUAL_FEATURES", "HybridEstimator", "HybridStepper", "residual_inputs"]

#: Residual feature set name -> its columns (all known without a position fix).
RESIDUAL_FEATURES: dict[str, tuple[str, ...]] = {
    "vt": ("vel", "thrust"),
    "vtq": ("vel", "thrust", "quat"),
    "vtr": ("vel", "thrust", "rpm"),
    "vtrq": ("vel", "thrust", "rpm", "quat"),
}
_WIDTH = {"vel": 3, "thrust": 3, "rpm": 4, "quat": 4}


def _check_residual_features(name: str) -> str:
    if not isinstance(name, str) or name not in RESIDUAL_FEATURES:
        raise ValueError(f"residual_features: expected one of {sorted(RESIDUAL_FEATURES)}, got {name!r}")
    return name


def _n_inputs(name: str) -> int:
    return sum(_WIDTH[c] for c in RESIDUAL_FEATURES[_check_residual_features(name)])


def _exo(log: Any) -> dict[str, np.ndarray]:
    """The velocity-independent streams of a resampled log: thrust, rpm, quat."""
    _, rpm_norm, quat = F._log_streams(log)
    q = F.continuous_quat(quat)
    return {"thrust": F.thrust_vector(q, rpm_norm), "rpm": rpm_norm, "quat": q}


def residual_inputs(name: str, vel: np.ndarray, exo: dict[str, np.ndarray]) -> np.ndarray:
    """Rows of the residual network's inputs.

    Args:
        name: a :data:`RESIDUAL_FEATURES` key.
        vel: (M, 3) velocities, m/s.
        exo: the log's ``thrust``, ``rpm``, ``quat`` rows (M each).

    Returns:
        (M, n) float64 inputs in the feature set's column order.
    """
    cols = [np.asarray(vel, dtype=np.float64) if c == "vel" else exo[c]
            for c in RESIDUAL_FEATURES[_check_residual_features(name)]]
    return np.hstack(cols)


def smooth(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average of width n samples along axis 0 (edges: shrinking window)."""
    a = np.asarray(x, dtype=np.float64)
    if n <= 1:
        return a.copy()
    c = np.cumsum(np.vstack([np.zeros((1,) + a.shape[1:]), a]), axis=0)
    m = a.shape[0]
    lo = np.clip(np.arange(m) - n // 2, 0, m)
    hi = np.clip(np.arange(m) - n // 2 + n, 0, m)
    return (c[hi] - c[lo]) / (hi - lo).reshape((-1,) + (1,) * (a.ndim - 1))


class HybridStepper:
    """Runs a :class:`HybridEstimator` one sample at a time over one log.

    The interface of :class:`snmnn.estimator.Stepper` (``t``, ``truth``,
    ``reset``, ``step``, ``warm``, ``free``), with the velocity carried as
    state (see the module docstring for what ``step`` does with it).

    Attributes:
        t: (N,) seconds, the resampled clock. truth: (N, 3) true positions, m.
        vel: (N, 3) the log's velocity on that clock (warm's anchor), m/s.
        log: the resampled FlightLog.
    """

    def __init__(self, estimator: HybridEstimator, log: Any) -> None:
        estimator._check_fitted()
        self._est = estimator
        self.log = prepare_log(estimator._prepare(log), estimator.rate_hz)
        self.t = np.asarray(self.log.t, dtype=np.float64)
        self.truth = np.asarray(self.log.pos, dtype=np.float64)
        self.vel = causal_velocity(self.log)  # what is known at an outage start
        self._exo = _exo(self.log)
        self._phys = estimator.physics
        assert self._phys is not None
        self._net = copy.deepcopy(estimator.net)
        xs, ys = estimator.x_scaler, estimator.y_scaler
        assert xs is not None and ys is not None
        self._xm, self._xs, self._ym, self._ys = xs.mean, xs.std, ys.mean, ys.std
        self._zero = estimator.zero_residual
        self._gain = estimator.velocity_gain
        self._adapt_n = round(estimator.adapt_s * estimator.rate_hz)
        self.reset()

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def next_k(self) -> int:
        """The sample index the next :meth:`step` must be called with."""
        return self._k

    @property
    def velocity(self) -> np.ndarray:
        """(3,) the carried velocity (at sample next_k - 1), m/s."""
        return self._v.copy()

    def reset(self) -> None:
        """Zeroes the network's memory; velocity = the log's at sample 0; next step k = 1."""
        self._net.reset()
        self._k = 1
        self._v = self.vel[0].copy()
        self._last: np.ndarray | None = None
        self._bias = np.zeros(3)

    @property
    def bias(self) -> np.ndarray:
        """(3,) the residual acceleration offset adapted by the last :meth:`warm`, m/s^2."""
        return self._bias.copy()

    def _residual(self, x: np.ndarray) -> np.ndarray:
        if self._zero:
            return np.zeros(x.shape[:-1] + (3,))
        z = (x - self._xm) / self._xs
        r = self._net.predict(z) if x.ndim == 2 else self._net.step(z)
        return np.asarray(r) * self._ys + self._ym

    def _heun(self, k: int, p: np.ndarray, v: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One step k-1 -> k from (p, v) with residual r; works row-wise on (M, 3) too."""
        phys = self._phys
        assert phys is not None
        th = self._exo["thrust"]
        dt = (self.t[k] - self.t[k - 1])
        if np.ndim(dt):
            dt = dt[:, None]
        a0 = phys.acceleration(th[k - 1], v) + r
        v_pred = v + a0 * dt
        a1 = phys.acceleration(th[k], v_pred) + r
        v_new = v + 0.5 * (a0 + a1) * dt
        return p + 0.5 * (v + v_new) * dt, v_new

    def step(self, k: int, prev_pos: np.ndarray) -> np.ndarray:
        """Predicted position at sample k given the previous position.

        Args:
            k: resampled sample index, 1 <= k < N, equal to :attr:`next_k`.
            prev_pos: (3,) the position at sample k - 1, ENU metres (true, the
                stepper's own last output, or a fused estimate). The carried
                velocity is kept; with ``velocity_gain`` > 0 it is corrected
                by the difference between prev_pos and the last output.

        Returns:
            (3,) predicted position at sample k, ENU metres.

        Raises:
            ValueError: k out of order or range, or prev_pos not finite (3,).
        """
        if k != self._k:
            raise ValueError(f"step: expected sample k={self._k} next (state is sequential), got {k}; "
                             "call reset() to start again")
        if k >= len(self):
            raise ValueError(f"step: k={k} is past the last sample {len(self) - 1}")
        prev = np.asarray(prev_pos, dtype=np.float64)
        if prev.shape != (3,) or not np.all(np.isfinite(prev)):
            raise ValueError(f"step: prev_pos must be a finite (3,) ENU position, got shape {prev.shape}")
        if self._gain > 0 and self._last is not None:
            dt = self.t[k - 1] - self.t[k - 2]
            self._v = self._v + self._gain * (prev - self._last) / dt
        exo = {c: v[k - 1] for c, v in self._exo.items()}
        r = self._residual(residual_inputs(self._est.residual_features, self._v, exo)) + self._bias
        p, self._v = self._heun(k, prev, self._v, r)
        self._last = p
        self._k += 1
        return p.copy()

    def warm(self, k: int) -> np.ndarray:
        """Resets, then runs teacher-forced (true position and velocity) over samples 1..k-1.

        Afterwards the carried velocity is the log's velocity at sample k - 1.

        Args:
            k: the sample the next step will be (1 <= k <= N).

        Returns:
            (k - 1, 3) teacher-forced one-step predictions of samples 1..k-1, m.
        """
        if not (1 <= k <= len(self)):
            raise ValueError(f"warm: k must be in [1, {len(self)}], got {k}")
        self.reset()
        if k == 1:
            return np.zeros((0, 3))
        j = np.arange(1, k)
        exo = {c: v[j - 1] for c, v in self._exo.items()}
        v0 = self.vel[j - 1]
        r = self._residual(residual_inputs(self._est.residual_features, v0, exo))
        p, v1 = self._heun(j, self.truth[j - 1], v0, r)
        self._k = k
        self._v = self.vel[k - 1].copy()
        m = min(self._adapt_n, k - 1)
        if m >= 2:
            # mean observed minus mean modelled acceleration over the last m steps
            span = self.t[k - 1] - self.t[k - 1 - m]
            observed = (self.vel[k - 1] - self.vel[k - 1 - m]) / span
            modelled = np.sum(v1[-m:] - v0[-m:], axis=0) / span
            self._bias = observed - modelled
        return p

    def free(self, j0: int, j1: int | None = None) -> np.ndarray:
        """Dead reckoning from the true position and velocity at sample j0.

        Returns:
            (j1 - j0, 3) predictions of samples j0+1..j1 (default j1 = N - 1), m.
        """
        n = len(self)
        j1 = n - 1 if j1 is None else j1
        if not (0 <= j0 < j1 <= n - 1):
            raise ValueError(f"free: need 0 <= j0 < j1 <= {n - 1}, got j0={j0}, j1={j1}")
        self.warm(j0 + 1)
        out = np.empty((j1 - j0, 3))
        prev = self.truth[j0]
        for i, k in enumerate(range(j0 + 1, j1 + 1)):
            prev = self.step(k, prev)
            out[i] = prev
        return out


class HybridEstimator(Persistent):
    """Physics dead reckoning (Eq. 1, fitted c and k_d) plus an SN-MNN residual acceleration.

    Args:
        gamma: Lipschitz bound of the residual network in standardised units;
            None: the plain MNN.
        hidden: hidden layer widths of the residual network.
        residual_features: a :data:`RESIDUAL_FEATURES` key.
        rate_hz: every log is resampled to this rate, Hz.
        smooth_s: width of the centred moving average applied to the
            training velocity before the residual targets are formed, s.
        velocity_gain: correction of the carried velocity by the caller's
            position innovations (module docstring); 0 keeps it.
        repair_rpm: substitute invalid rotor-speed samples
            (:func:`snmnn.features.repair_rpm`) in every log, training and
            inference alike.
        zero_residual: skip the network (a_res = 0): the physics baseline
            through this estimator's interface.
        physics: a known Eq. (1) model (a :class:`Physics` or its fields as a
            dict) to use instead of fitting c and k_d on the training flights.
        norm, output_memory, power_iterations: of the :class:`snmnn.SNMNN`.
        seed: the network's initialisation and shuffling.
        lr, lr_memory: learning rates (plain SGD, one update per sample).
    """

    MODEL_KIND = "HybridEstimator"

    def __init__(self, gamma: float | None = 1.0, hidden: Sequence[int] = (32,),
                 residual_features: str = "vtrq", rate_hz: float = 50.0, smooth_s: float = 0.1,
                 velocity_gain: float = 0.0, adapt_s: float = 0.0, center_targets: bool = False,
                 repair_rpm: bool = True, zero_residual: bool = False,
                 physics: Physics | dict[str, float] | None = None,
                 norm: str = "exact", output_memory: bool = True, power_iterations: int = 1,
                 seed: int = 0, lr: float = 1e-3, lr_memory: float = 1e-4) -> None:
        self.residual_features = _check_residual_features(residual_features)
        for name, v in (("rate_hz", rate_hz), ("smooth_s", smooth_s), ("velocity_gain", velocity_gain),
                        ("adapt_s", adapt_s),
                        ("lr", lr), ("lr_memory", lr_memory)):
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise TypeError(f"{name}: expected a number, got {type(v).__name__}")
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be >= 0 and finite, got {v!r}")
        if rate_hz <= 0:
            raise ValueError(f"rate_hz: must be positive, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self.smooth_s = float(smooth_s)
        self.velocity_gain = float(velocity_gain)
        self.adapt_s = float(adapt_s)
        self.center_targets = bool(center_targets)
        self.repair_rpm = bool(repair_rpm)
        self.zero_residual = bool(zero_residual)
        self.lr = float(lr)
        self.lr_memory = float(lr_memory)
        self.net = SNMNN(n_inputs=_n_inputs(self.residual_features), n_outputs=3, hidden=hidden,
                         gamma=gamma, norm=norm, power_iterations=power_iterations,
                         output_memory=output_memory, seed=seed)
        if isinstance(physics, dict):
            physics = Physics(**physics)
        if physics is not None and not isinstance(physics, Physics):
            raise TypeError(f"physics: expected a Physics, a dict or None, got {type(physics).__name__}")
        self.known_physics = physics
        self.physics: Physics | None = None
        self.x_scaler: F.Scaler | None = None
        self.y_scaler: F.Scaler | None = None

    # -- configuration -----------------------------------------------------
    @property
    def config(self) -> dict[str, Any]:
        """The constructor arguments, as a dict."""
        c = self.net.config
        return {"gamma": c["gamma"], "hidden": list(c["hidden"]),
                "residual_features": self.residual_features, "rate_hz": self.rate_hz,
                "smooth_s": self.smooth_s, "velocity_gain": self.velocity_gain,
                "adapt_s": self.adapt_s, "center_targets": self.center_targets,
                "repair_rpm": self.repair_rpm, "zero_residual": self.zero_residual,
                "norm": c["norm"], "output_memory": bool(c["output_memory"]),
                "power_iterations": int(c["power_iterations"]), "seed": int(c["seed"]),
                "physics": (None if self.known_physics is None else
                            {"c": self.known_physics.c, "k_d": self.known_physics.k_d,
                             "g": self.known_physics.g}),
                "lr": self.lr, "lr_memory": self.lr_memory}

    @property
    def gamma(self) -> float | None:
        return self.net.gamma

    @property
    def fitted(self) -> bool:
        """True once :meth:`fit` has fitted the physics and the scalers."""
        return self.x_scaler is not None and self.physics is not None

    @property
    def history(self) -> list[float]:
        """Mean squared error (standardised units) of every epoch trained so far."""
        return list(self.net.history)

    def __repr__(self) -> str:
        c = self.config
        return (f"HybridEstimator(gamma={c['gamma']}, hidden={c['hidden']}, "
                f"residual_features={c['residual_features']!r}, rate_hz={c['rate_hz']}, "
                f"fitted={self.fitted})")

    def _check_fitted(self) -> None:
        if not self.fitted:
            raise RuntimeError("HybridEstimator is not fitted; call fit(logs) first")

    def _prepare(self, log: Any) -> Any:
        return F.repair_rpm(log) if self.repair_rpm else log

    # -- training ------------------------------------------------------------
    def training_data(self, logs: Sequence[Any]) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Per-flight residual inputs and targets (one step, teacher forcing).

        Fits :attr:`physics` on the flights first (resampled to ``rate_hz``),
        unless the model is known (``physics`` argument).

        Returns:
            (xs, ys): per flight, (N - 1, n) inputs at samples 0..N-2 and the
            (N - 1, 3) residual accelerations of steps 1..N-1, m/s^2.
        """
        res = [prepare_log(self._prepare(log), self.rate_hz) for log in logs]
        self.physics = Physics.fit(res) if self.known_physics is None else self.known_physics
        n_smooth = max(1, round(self.smooth_s * self.rate_hz))
        xs, ys = [], []
        for log in res:
            t = np.asarray(log.t, dtype=np.float64)
            v = smooth(velocity(log), n_smooth)
            exo = _exo(log)
            dt = np.diff(t)[:, None]
            a_step = np.diff(v, axis=0) / dt
            th = exo["thrust"]
            a_phys = 0.5 * (self.physics.acceleration(th[:-1], v[:-1])
                            + self.physics.acceleration(th[1:], v[1:]))
            xs.append(residual_inputs(self.residual_features, v[:-1], {c: e[:-1] for c, e in exo.items()}))
            r = a_step - a_phys
            ys.append(r - r.mean(axis=0) if self.center_targets else r)
        return xs, ys

    def fit(self, logs: Any, epochs: int = 50, progress: bool = True,
            callback: Callable[[int, float], bool | None] | None = None) -> np.ndarray:
        """Fits the physics coefficients, then trains the residual network.

        Args:
            logs: a FlightLog or a sequence of them (whole training flights).
            epochs: passes over the flights (0 fits physics and scalers only).
            progress: tqdm bar over epochs.
            callback: ``callback(epoch, loss)`` after each epoch; False stops.

        Returns:
            (epochs_run,) mean squared error per epoch, standardised units.
        """
        if hasattr(logs, "resample"):
            logs = [logs]
        logs = list(logs)
        if not logs:
            raise ValueError("logs: need at least one training flight")
        xs, ys = self.training_data(logs)
        x_all, y_all = np.vstack(xs), np.vstack(ys)
        self.x_scaler = F.Scaler.fit(x_all)
        self.y_scaler = F.Scaler.fit(y_all)
        if self.zero_residual:
            return np.zeros(0)
        return self.net.fit(self.x_scaler.transform(x_all), self.y_scaler.transform(y_all),
                            epochs=epochs, lr=self.lr, lr_memory=self.lr_memory,
                            segments=[len(x) for x in xs], callback=callback, progress=progress)

    # -- inference -----------------------------------------------------------
    def stepper(self, log: Any) -> HybridStepper:
        """A :class:`HybridStepper` over ``log`` resampled to ``rate_hz``."""
        return HybridStepper(self, log)

    def predict(self, log: Any, mode: str = "teacher", outage_start: float | None = None) -> Track:
        """Predicted trajectory of one flight (as :meth:`snmnn.Estimator.predict`)."""
        if mode not in ("teacher", "free"):
            raise ValueError(f"mode: expected 'teacher' or 'free', got {mode!r}")
        return track_of(self.stepper(log), mode, outage_start)

    # -- persistence -----------------------------------------------------------
    def _state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta: dict[str, Any] = {"config": self.config, "fitted": self.fitted,
                                "net": {"config": self.net.config, "history": self.net.history}}
        arrays = {f"net.{k}": v for k, v in self.net.weights().items()}
        if self.fitted:
            assert self.physics is not None and self.x_scaler is not None and self.y_scaler is not None
            meta["physics"] = {"c": self.physics.c, "k_d": self.physics.k_d, "g": self.physics.g}
            arrays.update({"x_mean": self.x_scaler.mean, "x_std": self.x_scaler.std,
                           "y_mean": self.y_scaler.mean, "y_std": self.y_scaler.std})
        return meta, arrays

    @classmethod
    def _from_state(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray],
                    source: str = "state") -> HybridEstimator:
        try:
            est = cls(**dict(meta["config"]))
            net_arrays = {k[4:]: v for k, v in arrays.items() if k.startswith("net.")}
            est.net = SNMNN._from_state(dict(meta["net"]), net_arrays, source=source)
            if meta["fitted"]:
                p = meta["physics"]
                est.physics = Physics(float(p["c"]), float(p["k_d"]), float(p["g"]))
                est.x_scaler = F.Scaler(arrays["x_mean"], arrays["x_std"])
                est.y_scaler = F.Scaler(arrays["y_mean"], arrays["y_std"])
                if est.x_scaler.mean.shape != (est.net.n_inputs,) or est.y_scaler.mean.shape != (3,):
                    raise ValueError("scaler shapes do not match the network")
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{source}: invalid HybridEstimator data ({exc})") from None
        return est
