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
import os
from collections import deque
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from snmnn import _core
from snmnn import features as featureset
from snmnn.baselines import Physics, causal_velocity, quadratic_velocity, velocity
from snmnn.contract import BaseEstimator, BaseStepper, Stream, as_logs, check_omega_max, prepare_log
from snmnn.literals import Norm
from snmnn.mnn import SNMNN

if TYPE_CHECKING:
    from snmnn.logs import FlightLog

__all__ = ["RESIDUAL_FEATURES", "HybridEstimator", "HybridStepper", "HybridStream", "residual_inputs"]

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


def _split_row(row: np.ndarray) -> dict[str, np.ndarray]:
    """A ``"thrust"`` feature row (or rows) as its rpm, quat and thrust columns."""
    return {"thrust": row[..., 8:11], "rpm": row[..., 0:4], "quat": row[..., 4:8]}


def _exo(log: FlightLog) -> dict[str, np.ndarray]:
    """The velocity-independent streams of a resampled log: thrust, rpm, quat.

    The columns of the ``"thrust"`` feature row (:func:`snmnn.features.exogenous`):
    rpm / omega_max, the sign-continuous quaternion, R(q) e_z * sum((rpm / omega_max)^2).
    """
    return _split_row(featureset.exogenous(log, "thrust"))


def _exo_columns(name: str, exo: dict[str, np.ndarray]) -> np.ndarray:
    """The residual network's inputs after the velocity (the core's ``exo``), (N, n - 3)."""
    cols = RESIDUAL_FEATURES[_check_residual_features(name)]
    assert cols[0] == "vel"  # every set starts with the velocity: the core's row is [v, exo]
    return np.hstack([exo[c] for c in cols[1:]])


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


class HybridStepper(BaseStepper):
    """Runs a :class:`HybridEstimator` one sample at a time over one log.

    The :class:`snmnn.contract.BaseStepper` interface, with the velocity
    carried as state (see the module docstring for what ``step`` does with it).
    The numerics (Heun's step, the residual network, the velocity gain and the
    offset adaptation) run in the core, :class:`snmnn._core.Eq1Stepper`, which
    holds its own copy of the network.

    Attributes:
        t: (N,) seconds, the resampled clock. truth: (N, 3) true positions, m.
        vel: (N, 3) the log's velocity on that clock (warm's anchor), m/s.
        log: the resampled FlightLog.
    """

    def __init__(self, estimator: HybridEstimator, log: FlightLog) -> None:
        estimator._check_fitted()
        super().__init__(prepare_log(estimator._prepare(log), estimator.rate_hz))
        self.vel = causal_velocity(self.log)  # what is known at an outage start
        phys = estimator.physics
        assert phys is not None
        exo = _exo(self.log)
        residual: dict[str, Any] = {}
        if not estimator.zero_residual:
            xs, ys = estimator.x_scaler, estimator.y_scaler
            assert xs is not None and ys is not None
            residual = {"net": estimator.net._net, "exo": _exo_columns(estimator.residual_features, exo),
                        "x_mean": xs.mean, "x_std": xs.std, "y_mean": ys.mean, "y_std": ys.std}
        self._core = _core.Eq1Stepper(
            self.t, self.truth, self.vel, exo["thrust"], c=phys.c, k_d=phys.k_d, g=phys.g,
            velocity_gain=estimator.velocity_gain, adapt_n=round(estimator.adapt_s * estimator.rate_hz),
            **residual)

    @property
    def velocity(self) -> np.ndarray:
        """(3,) the carried velocity (at sample next_k - 1), m/s."""
        return self._core.velocity

    @property
    def bias(self) -> np.ndarray:
        """(3,) the residual acceleration offset adapted by the last :meth:`warm`, m/s^2."""
        return self._core.bias

    def _reset(self) -> None:
        """Zeroes the network's memory; velocity = the log's at sample 0."""
        self._core.reset()

    def _step(self, k: int, prev: np.ndarray) -> np.ndarray:
        """Step k from prev_pos; the carried velocity is kept (with ``velocity_gain`` > 0
        corrected by the difference between prev_pos and the last output)."""
        return self._core.step(k, prev)

    def _warm(self, k: int) -> np.ndarray:
        """Teacher-forced (true position and velocity) over samples 1..k-1; afterwards the
        carried velocity is the log's at sample k - 1 and the offset is adapted."""
        return self._core.warm(k)

    def free(self, j0: int, j1: int | None = None) -> np.ndarray:
        """Dead reckoning from the true position at sample j0, as :meth:`BaseStepper.free`,
        in one core call (its warm-up integrates only what the adaptation needs)."""
        j0, j1 = self._window(j0, j1)
        out = self._core.free(j0, j1)
        self._k = j1 + 1
        return out


class HybridStream(Stream):
    """A :class:`HybridEstimator` fed one sample at a time (the live loop's estimator).

    While the position is trusted each push is a teacher-forced step from the
    trusted position and velocity (the velocity given, or the derivative of a
    least-squares quadratic through the trusted positions of the last 0.2 s,
    as :func:`snmnn.baselines.causal_velocity`), and the stream keeps the
    last ``adapt_s`` of velocities and modelled velocity increments. At the
    first push whose position is not trusted the outage has begun at the
    previous sample: the residual offset is adapted over the steps before it
    (as :meth:`HybridStepper.warm`), the last trusted step is re-run with
    that offset, and from then on the stream carries its own position and
    velocity (``prev_pos`` is ignored) exactly as :meth:`HybridStepper.free`
    does (tested equal). The one difference from offline free mode: the
    output already sent for that last trusted sample had no offset in it
    (the stream could not know the outage was coming), which moves that one
    output by bias * dt^2 / 2.
    ``velocity_gain`` (the closed-loop observer) is not used here.

    The feature row is the core's (:class:`snmnn.features.FeatureRow`, the
    rows the offline stepper runs on) and every step is the core's
    :class:`snmnn._core.Eq1State` (Heun's method with the residual and the
    offset); the network's step and the adaptation's sums run here.
    """

    _VEL_WINDOW_S = 0.2

    def __init__(self, estimator: HybridEstimator, omega_max: float) -> None:
        estimator._check_fitted()
        om = float(omega_max)
        if not (np.isfinite(om) and om > 0):
            raise ValueError(f"omega_max: must be a positive rev/min, got {omega_max!r}")
        self._est = estimator
        self._om = om
        phys = estimator.physics
        assert phys is not None
        self._state = _core.Eq1State(np.zeros(3), c=phys.c, k_d=phys.k_d, g=phys.g)
        self._net = copy.deepcopy(estimator.net)
        xs, ys = estimator.x_scaler, estimator.y_scaler
        assert xs is not None and ys is not None
        self._xs, self._ys = xs, ys
        self._adapt_n = round(estimator.adapt_s * estimator.rate_hz)
        self._dt_nominal = 1.0 / estimator.rate_hz
        self._feature_row = _core.FeatureRow("thrust", om)
        self.reset()

    def reset(self) -> None:
        self._net.reset()
        self._feature_row.reset()
        self._exo_prev: dict[str, np.ndarray] | None = None
        self._t_prev: float | None = None
        self._pos_hist: deque[tuple[float, np.ndarray]] = deque(maxlen=64)
        self._vel_hist: deque[np.ndarray] = deque(maxlen=self._adapt_n + 2)
        self._inc_hist: deque[np.ndarray] = deque(maxlen=self._adapt_n + 2)
        self._t_hist: deque[float] = deque(maxlen=self._adapt_n + 2)
        self._last_trusted: tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._free = False
        self._p = np.zeros(3)
        self._state.restart(np.zeros(3))
        self._bias = np.zeros(3)

    @property
    def bias(self) -> np.ndarray:
        """(3,) the residual offset adapted at the last outage start, m/s^2."""
        return self._bias.copy()

    def _row(self, quat: np.ndarray, rpm: np.ndarray) -> dict[str, np.ndarray]:
        """The sample's thrust, rpm and quat: the ``"thrust"`` feature row (the core's
        :class:`snmnn.features.FeatureRow`, the rows offline steppers run on)."""
        return _split_row(self._feature_row.push(quat, rpm))

    def _heun(self, th0: np.ndarray, th1: np.ndarray, dt: float, p: np.ndarray, v: np.ndarray,
              r: np.ndarray, bias: np.ndarray | None = None) -> np.ndarray:
        """One Heun step of Eq. (1) from (p, v) with the residual r (+ bias) held; the
        state's velocity is the step's end velocity afterwards."""
        self._state.restart(v)
        if bias is not None:
            self._state.set_bias(bias)
        return self._state.step(dt, th0, th1, p, r)

    def _residual(self, v: np.ndarray, exo: dict[str, np.ndarray]) -> np.ndarray:
        if self._est.zero_residual:
            return np.zeros(3)
        x = residual_inputs(self._est.residual_features, v[None], {c: e[None] for c, e in exo.items()})[0]
        return np.asarray(self._ys.inverse(self._net.step(self._xs.transform(x))))

    def _trusted_velocity(self, t: float, pos: np.ndarray, vel: np.ndarray | None) -> np.ndarray:
        self._pos_hist.append((t, pos))
        if vel is not None:
            return np.asarray(vel, dtype=np.float64).reshape(3)
        pts = [(ti, pi) for ti, pi in self._pos_hist if ti >= t - self._VEL_WINDOW_S - 1e-12]
        if len(pts) >= 3:
            tt = np.array([ti - t for ti, _ in pts])
            return quadratic_velocity(tt, np.array([pi for _, pi in pts]))
        if len(self._pos_hist) >= 2:
            (ta, pa), (tb, pb) = self._pos_hist[-2], self._pos_hist[-1]
            return np.asarray((pb - pa) / (tb - ta))
        return np.zeros(3)

    def push(self, t: float, quat: np.ndarray, rpm: np.ndarray, prev_pos: np.ndarray | None,
             trusted: bool, vel: np.ndarray | None = None,
             acc: np.ndarray | None = None, gyro: np.ndarray | None = None,
             baro: float | None = None) -> np.ndarray | None:
        exo = self._row(quat, rpm)
        exo_prev, t_prev = self._exo_prev, self._t_prev
        self._exo_prev, self._t_prev = exo, float(t)
        if exo_prev is None or t_prev is None:
            return None
        dt = float(t) - t_prev
        if trusted:
            if prev_pos is None:
                raise ValueError("push: a trusted push needs prev_pos")
            self._free = False
            prev = np.asarray(prev_pos, dtype=np.float64).reshape(3)
            v0 = self._trusted_velocity(t_prev, prev, vel)
            r = self._residual(v0, exo_prev)
            p = self._heun(exo_prev["thrust"], exo["thrust"], dt, prev, v0, r)
            v1 = self._state.velocity
            self._vel_hist.append(v0)
            self._t_hist.append(t_prev)
            self._inc_hist.append(v1 - v0)
            self._last_trusted = (dt, prev, v0, r, exo_prev["thrust"])
            self._th_last = exo["thrust"]
            self._p = p
            return p
        if not self._free:
            # the outage began at the previous sample: adapt the offset over the steps before
            # the last trusted one, then re-run that step with it
            if self._last_trusted is None:
                raise ValueError("push: no trusted position yet to dead reckon from")
            self._free = True
            n_prior = len(self._inc_hist) - 1  # steps before the last trusted one
            m = min(self._adapt_n, n_prior)
            self._bias = np.zeros(3)
            if m >= 2:
                vels, times = list(self._vel_hist), list(self._t_hist)
                incs = list(self._inc_hist)[:-1]
                span = times[-1] - times[-1 - m]
                observed = (vels[-1] - vels[-1 - m]) / span
                modelled = np.sum(np.array(incs[-m:]), axis=0) / span
                self._bias = observed - modelled
            dt0, p0, v0, r0, th0 = self._last_trusted
            self._p = self._heun(th0, self._th_last, dt0, p0, v0, r0, self._bias)
        # dead reckoning: the state carries the velocity and adds the offset
        r = self._residual(self._state.velocity, exo_prev)
        self._p = self._state.step(dt, exo_prev["thrust"], exo["thrust"], self._p, r)
        return self._p.copy()


class HybridEstimator(BaseEstimator):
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
    DEFAULT_NAME = "hybrid"

    def __init__(self, gamma: float | None = 1.0, hidden: Sequence[int] = (32,),
                 residual_features: str = "vtrq", rate_hz: float = 50.0, smooth_s: float = 0.1,
                 velocity_gain: float = 0.0, adapt_s: float = 0.0, center_targets: bool = False,
                 repair_rpm: bool = True, zero_residual: bool = False,
                 physics: Physics | dict[str, float] | None = None,
                 norm: Norm = "exact", output_memory: bool = True, power_iterations: int = 1,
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
        self.x_scaler: featureset.Scaler | None = None
        self.y_scaler: featureset.Scaler | None = None
        #: rev/min the training flights' rotor speeds were divided by (None: mixed or unfitted)
        self.omega_max: float | None = None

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
    def fitted(self) -> bool:
        """True once :meth:`fit` has fitted the physics and the scalers."""
        return self.x_scaler is not None and self.physics is not None

    @property
    def has_network(self) -> bool:
        """False for ``zero_residual`` (the physics alone), else True."""
        return not self.zero_residual

    @property
    def name(self) -> str:
        """"physics + adaptation" without a network, else "hybrid"."""
        return "physics + adaptation" if self.zero_residual else "hybrid"

    def __repr__(self) -> str:
        c = self.config
        return (f"HybridEstimator(gamma={c['gamma']}, hidden={c['hidden']}, "
                f"residual_features={c['residual_features']!r}, rate_hz={c['rate_hz']}, "
                f"fitted={self.fitted})")

    def _prepare(self, log: FlightLog) -> FlightLog:
        return featureset.repair_rpm(log) if self.repair_rpm else log

    # -- training ------------------------------------------------------------
    def training_data(self, logs: Sequence[FlightLog]) -> tuple[list[np.ndarray], list[np.ndarray]]:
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

    def fit(self, logs: FlightLog | Sequence[FlightLog], epochs: int = 50, progress: bool = True,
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
        logs = as_logs(logs)
        oms = sorted({float(getattr(log, "omega_max", float("nan"))) for log in logs})
        self.omega_max = oms[0] if len(oms) == 1 and np.isfinite(oms[0]) else None
        xs, ys = self.training_data(logs)
        x_all, y_all = np.vstack(xs), np.vstack(ys)
        self.x_scaler = featureset.Scaler.fit(x_all)
        self.y_scaler = featureset.Scaler.fit(y_all)
        if self.zero_residual:
            return np.zeros(0)
        return self.net.fit(self.x_scaler.transform(x_all), self.y_scaler.transform(y_all),
                            epochs=epochs, lr=self.lr, lr_memory=self.lr_memory,
                            segments=[len(x) for x in xs], callback=callback, progress=progress)

    # -- inference -----------------------------------------------------------
    def stepper(self, log: FlightLog) -> HybridStepper:
        """A :class:`HybridStepper` over ``log`` resampled to ``rate_hz``."""
        return HybridStepper(self, log)

    def stream(self, omega_max: float | None = None) -> HybridStream:
        """A :class:`HybridStream` (one sample at a time, no log; the live loop's).

        Args:
            omega_max: rev/min the rotor speeds are divided by; None: the
                training flights' (:attr:`omega_max`).
        """
        om = self.omega_max if omega_max is None else omega_max
        if om is None:
            raise ValueError("omega_max: the training flights recorded none; give the rev/min the "
                             "rotor speeds are normalised by")
        return HybridStream(self, float(om))

    def export_c(self, path: str | os.PathLike[str], dtype: str = "float64",
                 name: str = "snmnn_hybrid") -> Any:
        """Writes the estimator's per-sample step (Eq. (1) with Heun's method, the offset
        adaptation and, with a network, the residual SN-MNN) as a C99 header.

        See :func:`snmnn.cexport.export_hybrid_c` and ``docs/flight_controller.md``.
        """
        from snmnn.cexport import export_hybrid_c

        self._check_fitted()
        return export_hybrid_c(self, path, dtype=dtype, name=name)

    # -- persistence -----------------------------------------------------------
    def _validate(self) -> None:
        """Checks that the parts of a loaded estimator belong together (run by ``load`` and
        :func:`snmnn.models.load_model`): the residual feature set gives the network's
        inputs, the network has 3 outputs, the scalers fit it (finite, positive std), the
        physics coefficients (fitted and known) are finite, omega_max is a positive rev/min.

        Raises:
            ValueError: naming what does not match.
        """
        n = _n_inputs(self.residual_features)
        if self.net.n_inputs != n:
            raise ValueError(f"residual_features {self.residual_features!r} give {n} inputs but "
                             f"the network has {self.net.n_inputs}")
        if self.net.n_outputs != 3:
            raise ValueError(f"the residual network has {self.net.n_outputs} outputs, expected 3")
        fitted = (self.physics is not None, self.x_scaler is not None, self.y_scaler is not None)
        if any(fitted) and not all(fitted):
            raise ValueError("physics, x_scaler and y_scaler: a fitted estimator has all three")
        if self.x_scaler is not None and self.y_scaler is not None:
            self.x_scaler.check("x_scaler", n)
            self.y_scaler.check("y_scaler", 3)
        for name, ph in (("physics", self.physics), ("config physics", self.known_physics)):
            if ph is None:
                continue
            for coef in ("c", "k_d", "g"):
                v = getattr(ph, coef)
                if not (isinstance(v, (int, float, np.integer, np.floating)) and np.isfinite(v)):
                    raise ValueError(f"{name}: {coef} must be a finite number, got {v!r}")
        check_omega_max(self.omega_max)

    def _state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta: dict[str, Any] = {"config": self.config, "fitted": self.fitted,
                                "omega_max": self.omega_max,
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
            om = meta.get("omega_max")
            est.omega_max = None if om is None else float(om)
            if meta["fitted"]:
                p = meta["physics"]
                est.physics = Physics(float(p["c"]), float(p["k_d"]), float(p["g"]))
                est.x_scaler = featureset.Scaler(arrays["x_mean"], arrays["x_std"])
                est.y_scaler = featureset.Scaler(arrays["y_mean"], arrays["y_std"])
                if est.x_scaler.mean.shape != (est.net.n_inputs,) or est.y_scaler.mean.shape != (3,):
                    raise ValueError("scaler shapes do not match the network")
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{source}: invalid HybridEstimator data ({exc})") from None
        return est
