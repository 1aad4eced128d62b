"""``OdometryEstimator``: the odometry filter of SPEC §11 behind the estimator contract.

The filter (Rust core, ``snmnn._core.Odometry``; the model is documented in
``src/odometry/mod.rs`` and in :mod:`snmnn.odometry`) propagates every native
IMU sample of a log and fuses at each the rotor-drag and thrust models (and
the barometer when the log has one), and after each propagation the velocity
prior fitted on the training flights (0 = v + (p - a) / tau, a the fixes'
average over tau; tau chosen on folds of the training flights). The estimator contract works on the log
resampled to ``rate_hz`` (:func:`snmnn.estimator.prepare_log`, so a stepper's
``t`` and ``truth`` are the baselines' in :func:`snmnn.evaluate.compare`):

* ``warm(k)``: reset at sample 0 (position = the true one, velocity = the
  log's causal velocity), then for j = 1..k-1 propagate to t_j, record the
  prior position and fuse the true position as a fix (GPS present);
* ``step(k, prev_pos)``: fuse ``prev_pos`` as a fix at t_{k-1} unless it is
  the stepper's own last output (or the fix warm already fused), then
  propagate to t_k and return the position;
* ``free(j0, j1)``: ``warm(j0 + 1)``, then dead reckon to j1 with the IMU,
  the rotor dynamics (and the learned measurement) only.

With ``learned=True`` an SN-MNN maps rotor speeds and the IMU to the
body-frame velocity (:mod:`snmnn.odometry.learned`); its output is fused at
every sample of the estimator's clock, GPS or not, with the covariance
calibrated on held-back training data.

A fix fused after an outage pulls the estimate back at once, by the
covariance the filter has grown during the outage.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from snmnn import _core
from snmnn.baselines import causal_velocity_at
from snmnn.contract import BaseEstimator, BaseStepper, Stream, as_logs, prepare_log
from snmnn.odometry.fit import DynamicsFit, fit_dynamics, native_streams
from snmnn.odometry.learned import INPUT_GROUPS, LearnedStream, LearnedVelocity
from snmnn.odometry.learned import _vector as pushed_vector

if TYPE_CHECKING:
    from snmnn.logs import FlightLog

__all__ = ["GAMMA_CANDIDATES", "N_STATES", "PRIOR_TAU_CANDIDATES", "STATE_NAMES", "WIND_AUTO_GAIN", "OdometryEstimator",
           "OdometryStepper", "OdometryStream"]

#: Number of filter states.
N_STATES = 16
#: Name of every state, in order.
STATE_NAMES = ("px", "py", "pz", "vx", "vy", "vz", "bx", "by", "bz", "dx", "dy", "wx", "wy",
               "drag_scale", "thrust_scale", "baro_offset")

_BOOL_OPTS = ("drag", "thrust", "baro", "tilt", "drag_scale", "thrust_scale", "wind_fit", "velocity_prior")
#: With ``wind="auto"`` the wind is estimated when a constant wind per training
#: flight removes at least this fraction of the drag residual's low-frequency
#: power (the power of the white noise the filter fuses the drag with).
WIND_AUTO_GAIN = 0.25
#: The gammas ``gamma="auto"`` chooses from (on held-back training data).
GAMMA_CANDIDATES: tuple[float, ...] = (0.25, 1.0, 4.0)
#: The velocity prior's reversion times ``prior_tau="auto"`` chooses from, s
#: (on held-back training data; infinite: no reversion).
PRIOR_TAU_CANDIDATES: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0, float("inf"))
#: Folds of the training data ``prior_tau="auto"`` scores the candidates on.
PRIOR_TAU_FOLDS = 4


def _gamma_key(gamma: float | None) -> str:
    """The key of a gamma in ``gamma_scores`` ("None": the plain MNN)."""
    return "None" if gamma is None else f"{gamma:g}"


_POS_OPTS = ("rate_hz", "fix_std", "velocity_std", "learned_gate")
_NONNEG_OPTS = ("bias_std", "tilt_std", "wind_std", "scale_std", "bias_rw", "tilt_rw", "wind_rw",
                "scale_rw", "baro_rw", "smooth_s", "block_s")


class OdometryStepper(BaseStepper):
    """Runs an :class:`OdometryEstimator`'s filter over one log (module docstring).

    Attributes:
        t: (N,) seconds, the log resampled to the estimator's rate.
        truth: (N, 3) true positions on that clock, ENU metres.
        log: the resampled FlightLog.
    """

    def __init__(self, estimator: OdometryEstimator, log: FlightLog) -> None:
        estimator._check_fitted()
        super().__init__(prepare_log(log, estimator.rate_hz))
        self._est = estimator
        s = native_streams(log)
        baro = s["baro"] if estimator.baro else None
        if baro is not None:
            pos = s["pos"]
            assert pos is not None
            baro = baro - (baro[0] - pos[0, 2])  # aligned at the start, where the position is known
        self._x0, self._p0 = estimator._initial_state(self.truth[0], causal_velocity_at(self.log, 0),
                                                      baro is not None)
        self._core = _core.Odometry(estimator._core_model(), s["t"], s["acc"], s["quat"], s["rpm"],  # type: ignore[arg-type]
                                    baro, self._x0, self._p0)
        self._fix_std = estimator.fix_std
        self.body: np.ndarray | None = None
        self.body_cov: np.ndarray | None = None
        if estimator.learned is not None:
            self.body, self.body_cov = estimator.learned.measure(log, self.t)
        self._k = 1
        self._last = self.truth[0].copy()

    def _body(self, a: int, b: int) -> dict[str, Any]:
        """The learned measurement's rows a..b-1 as ``run`` arguments (none without a network)."""
        if self.body is None or self.body_cov is None:
            return {}
        return {"body": self.body[a:b], "body_cov": self.body_cov[a:b], "body_gate": self._est.learned_gate}

    @property
    def rejected(self) -> int:
        """Learned measurements the innovation gate rejected since the last reset."""
        return int(self._core.rejected)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(x (16,), P (16, 16)): the filter's state and covariance now (:data:`STATE_NAMES`)."""
        x, p = self._core.state()
        return np.asarray(x), np.asarray(p)

    # -- the contract's steps (argument checks in BaseStepper) -----------------------
    def _reset(self) -> None:
        """Back to sample 0 (true position, causal velocity, fitted priors)."""
        self._core.reset(self._x0, self._p0)
        self._last = self.truth[0].copy()

    def _step(self, k: int, prev: np.ndarray) -> np.ndarray:
        """Fuses ``prev`` as the fix at sample k - 1 unless it is the stepper's own last
        output (or the fix a warm-up already fused), then propagates to sample k."""
        if not np.array_equal(prev, self._last):
            self._core.fuse_position(prev, self._fix_std)
        pos = np.asarray(self._core.run(self.t[k : k + 1], **self._body(k, k + 1)))[0]
        self._last = pos.copy()
        return pos

    def _warm(self, k: int) -> np.ndarray:
        """Samples 1..k-1 fusing the true position at each (GPS present), in one core call:
        the position at t_j before the fix at t_j is fused."""
        out = np.asarray(self._core.run(self.t[1:k], fixes=self.truth[1:k], fix_std=self._fix_std,
                                        **self._body(1, k)))
        self._last = self.truth[k - 1].copy()
        return out

    def _free(self, j0: int, j1: int) -> np.ndarray:
        """Dead reckoning of samples j0+1..j1 after ``warm(j0 + 1)``, in one core call."""
        out = np.asarray(self._core.run(self.t[j0 + 1 : j1 + 1], **self._body(j0 + 1, j1 + 1)))
        self._k = j1 + 1
        self._last = out[-1].copy()
        return out


class OdometryStream(Stream):
    """An :class:`OdometryEstimator` fed one sample at a time (the live loop's estimator).

    Each push is one native sample of the filter (``snmnn._core.OdometryStep``,
    one for the stream's life): the previous sample's accelerometer and
    attitude propagate the state to this sample's time and this sample's
    rotor dynamics (and barometer) are fused, exactly as the offline stepper
    does over a log whose native clock is the estimator's (tested equal, bit
    for bit); while the position is trusted, the previous sample's position
    is fused as a fix first. In the live loop the accelerometer is the IMU
    message's interpolated onto the estimator's clock, so the filter
    propagates at ``rate_hz`` rather than at the IMU's own rate.

    The filter starts at the first sample whose position is trusted (it is
    given with the next push). The barometer (with ``baro=True``) is aligned
    there as the offline stepper aligns a log's: its altitude is offset to
    that position's, and the offset is kept for the chain. A chain that
    starts without a barometric altitude flies without one: altitudes pushed
    later in it are not fused (a restart, :meth:`reset`, aligns again); within
    a chain that has one, a push without one fuses none at that sample.

    With the learned measurement, its network
    (:class:`snmnn.odometry.learned.LearnedStream`) sees every pushed sample and
    its body velocity is fused at each sample after the filter's first, after
    that sample's dynamics, as offline. A push that raises on its arguments
    changes nothing: the filter, the held sample and the network's memory are
    as they were (a numerical failure inside the filter leaves it unusable:
    restart the chain).
    """

    def __init__(self, estimator: OdometryEstimator) -> None:
        self._est = estimator
        self._model = estimator._core_model()
        self._fix_std = estimator.fix_std
        self._baro = bool(estimator.baro)
        self._learned = None if estimator.learned is None else LearnedStream(estimator.learned)
        self._gate = estimator.learned_gate
        self._core: _core.OdometryStep | None = None
        self.reset()

    def reset(self) -> None:
        self._prev: tuple[float, Any, Any, Any, float | None] | None = None
        self._running = False
        self._baro_offset: float | None = None
        self._last: list[float] | None = None  # the last output (a snapshot, compared as a list)
        if self._learned is not None:
            self._learned.reset()

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(x (16,), P (16, 16)) after the last push, or None before the first output."""
        if not self._running or self._core is None:
            return None
        x, p = self._core.state()
        return np.asarray(x), np.asarray(p)

    def _start(self, prev: tuple[float, Any, Any, Any, float | None], pos: np.ndarray,
               vel: np.ndarray | None) -> None:
        """The filter at sample ``prev`` with the trusted position ``pos`` there."""
        t, acc, quat, rpm, baro = prev
        v0 = np.zeros(3) if vel is None else _vector("vel", vel, 3)
        b0 = None
        self._baro_offset = None
        if baro is not None:  # aligned here as OdometryStepper aligns a log's at its start
            self._baro_offset = baro - float(pos[2])
            b0 = baro - self._baro_offset
        x0, p0 = self._est._initial_state(pos, v0, baro is not None)
        if self._core is None:
            self._core = _core.OdometryStep(self._model, t, acc, quat, rpm, b0, x0, p0)
        else:
            self._core.reset(x0, p0, t, acc, quat, rpm, b0)
        self._running = True
        self._last = pos.tolist()

    def push(self, t: float, quat: np.ndarray, rpm: np.ndarray, prev_pos: np.ndarray | None,
             trusted: bool, vel: np.ndarray | None = None, acc: np.ndarray | None = None,
             gyro: np.ndarray | None = None, baro: float | None = None) -> np.ndarray | None:
        if acc is None:
            raise ValueError("push: the odometry filter needs the accelerometer (acc, body FLU m/s^2) "
                             "at every sample")
        b = None if baro is None or not self._baro else float(baro)
        if b is not None and not np.isfinite(b):
            raise ValueError(f"push: baro must be a finite altitude in metres, got {baro!r}")
        if not self._running:  # kept for the start: checked now (the core checks the rest)
            acc, quat, rpm = _vector("acc", acc, 3), _vector("quat", quat, 4), _vector("rpm", rpm, 4)
        prev, fix, start = self._prev, None, None
        if prev is not None and not self._running:
            if not trusted or prev_pos is None:
                raise ValueError("push: the odometry filter starts from a trusted position")
            start = _vector("prev_pos", prev_pos, 3)
        elif prev is not None and trusted and prev_pos is not None and np.asarray(prev_pos).tolist() != self._last:
            fix = prev_pos  # not the stream's own last output (np.array_equal, cheaper)
        kept = (self._running, self._baro_offset, self._last)
        try:
            if start is not None and prev is not None:  # the filter starts at the held sample
                self._start(prev, start, vel)
                assert self._core is not None
                self._core.check(float(t), acc, quat, rpm, b, None, self._fix_std)
            elif self._learned is not None and self._running and self._core is not None:
                # what the core step would refuse is refused before the network steps
                self._core.check(float(t), acc, quat, rpm, b, fix, self._fix_std)
            # the network sees every sample, the first of a chain included (its memory does
            # offline); it checks its inputs before it steps
            z = None if self._learned is None else self._learned.push(acc, quat, rpm, gyro)
        except (ValueError, TypeError):
            self._running, self._baro_offset, self._last = kept  # a start is undone
            raise
        self._prev = (float(t), acc, quat, rpm, b)
        if prev is None:
            return None
        assert self._core is not None
        if b is not None:
            b = b - self._baro_offset if self._baro_offset is not None else None
        if z is None or self._learned is None:
            out = self._core.step(float(t), acc, quat, rpm, b, fix, self._fix_std)
        else:  # this sample's learned measurement, fused after its dynamics (as offline)
            out = self._core.step(float(t), acc, quat, rpm, b, fix, self._fix_std, z, self._learned.cov,
                                  self._gate)
        self._last = out.tolist()
        return out


def _vector(name: str, v: Any, n: int) -> np.ndarray:
    """A finite (n,) float64 copy of a pushed value, or a ValueError naming it."""
    a = pushed_vector(name, v, n)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"push: not finite values in {name}: {a}")
    return a


def _drag_power(dyn: DynamicsFit) -> float:
    """The drag measurement's noise power summed over body x and y, (m/s^2)^2: the
    per-sample variance of the white noise with the drag residual's low-frequency
    power (:func:`~snmnn.odometry.fit.white_std`, each flight's mean kept)."""
    return float(np.sum(np.square(np.asarray(dyn.model["noise"]["drag"], dtype=np.float64))))


class OdometryEstimator(BaseEstimator):
    """IMU + rotor-speed dynamics in one filter (SPEC §11).

    Args:
        rate_hz: the contract's clock (the filter itself runs on every native
            IMU sample), Hz.
        drag_model: ``"linear"`` (f_xy = -k u_xy) or ``"rotor"`` (k scaled by
            the mean rotor speed over its training mean).
        drag, thrust, baro: fuse the drag model, the thrust model, the
            barometer (when a log has one).
        tilt: estimate a world horizontal acceleration offset (a tilt of the
            attitude reference against gravity; prior fitted on training flights).
        wind: estimate a horizontal wind (the drag acts on the air-relative
            velocity); ``"auto"``: when a constant wind fitted per training
            flight removes at least :data:`WIND_AUTO_GAIN` of the drag
            residual's low-frequency power (the part an outage integrates).
        drag_scale, thrust_scale: estimate a scale on the fitted drag / thrust coefficient.
        wind_fit: with the wind state, take the wind's model from the training
            flights: a Gauss-Markov process reverting to their mean wind, with
            their wind's spread and correlation time, and its prior from the
            same (:func:`snmnn.odometry.fit.fit_dynamics`); False: a random
            walk from zero (``wind_std``, ``wind_rw``).
        velocity_prior: fuse the velocity prior fitted on the training flights
            (a zero-velocity pseudo-measurement with the low-frequency power of
            their velocity: it holds a hovering vehicle's drift and is weak for
            a fast one).
        prior_tau: the velocity prior's reversion time, s: its
            pseudo-measurement becomes 0 = v + (p - a) / tau, a the average of
            the position fixes over the last tau (a vehicle under position
            control comes back to where it has been); ``inf``: 0 = v;
            ``"auto"``: the one of :data:`PRIOR_TAU_CANDIDATES` whose filter
            dead reckons best on held-back training data (:meth:`fit`).
        fix_std: standard deviation of a position fix (GPS / mocap), m per axis.
        velocity_std: prior std of the initial velocity, m/s.
        bias_std, tilt_std: prior std of the accelerometer bias and world offset
            about their fitted values (plus their spread over training flights), m/s^2.
        wind_std: prior std of the wind (without ``wind_fit``), m/s. scale_std: of the scales.
        bias_rw, tilt_rw: random walks, m/s^2/sqrt(s); wind_rw m/s/sqrt(s);
            scale_rw 1/sqrt(s); baro_rw m/sqrt(s).
        smooth_s, block_s: of the fit (:func:`snmnn.odometry.fit.fit_dynamics`).
        learned: add the learned body-velocity measurement (:mod:`snmnn.odometry.learned`);
            ``"auto"``: add it only where it helps: its filter (gamma chosen as
            ``gamma`` says) is scored on held-back training data beside the
            same filter without it, and the network is kept only when its
            score is lower (``gamma_scores["off"]``; ``use_learned`` tells
            after :meth:`fit`): a fused measurement must not make the filter
            worse than it is without it.
        gamma: its Lipschitz bound in standardised units (None: the plain MNN);
            ``"auto"``: the one of :data:`GAMMA_CANDIDATES` whose filter dead
            reckons best on held-back training data (:meth:`fit`).
        hidden: its hidden layer widths. learned_inputs: its input groups.
        lr, lr_memory: its SGD learning rates. holdout: the fraction of the
            training data held back to calibrate its covariance.
        learned_output_memory: the network's output memory feedback
            (:class:`snmnn.odometry.learned.LearnedVelocity`).
        learned_loss, learned_window, learned_stride: its training loss,
            ``"one-step"`` or ``"multi-step"`` (truncated backpropagation
            through time over windows of ``learned_window`` samples starting
            every ``learned_stride``; None: non-overlapping) (``LearnedVelocity``).
        learned_gate: innovation gate of the learned measurement, standard
            deviations of its normalised innovation (``inf``: no gate); a
            measurement outside it (inputs unlike the training flights) is
            not fused and counted in the stepper's ``rejected``.
        seed: the network's initialisation and shuffling.
    """

    MODEL_KIND = "OdometryEstimator"
    DEFAULT_NAME = "odometry"
    FUSES_IMU = True

    def __init__(self, rate_hz: float = 50.0, drag_model: str = "linear", drag: bool = True,
                 thrust: bool = True, baro: bool = True, tilt: bool = True, wind: bool | str = "auto",
                 drag_scale: bool = True, thrust_scale: bool = True, wind_fit: bool = False,
                 velocity_prior: bool = True, prior_tau: float | str = "auto", fix_std: float = 0.02,
                 velocity_std: float = 1.0, bias_std: float = 0.1, tilt_std: float = 0.05,
                 wind_std: float = 1.0, scale_std: float = 0.05, bias_rw: float = 1e-3,
                 tilt_rw: float = 1e-4, wind_rw: float = 0.05, scale_rw: float = 1e-3,
                 baro_rw: float = 1e-2, smooth_s: float = 0.1, block_s: float = 4.0,
                 learned: bool | str = False, gamma: float | str | None = "auto", hidden: Sequence[int] = (32,),
                 learned_inputs: Sequence[str] = tuple(INPUT_GROUPS), lr: float = 1e-3,
                 lr_memory: float = 1e-4, holdout: float = 0.25, learned_gate: float = 5.0,
                 learned_output_memory: bool = False, learned_loss: str = "one-step",
                 learned_window: int = 50, learned_stride: int | None = 2, seed: int = 0) -> None:
        if drag_model not in ("linear", "rotor"):
            raise ValueError(f"drag_model: expected 'linear' or 'rotor', got {drag_model!r}")
        self.drag_model = drag_model
        if not (isinstance(wind, (bool, np.bool_)) or wind == "auto"):
            raise TypeError(f"wind: expected a bool or 'auto', got {wind!r}")
        self.wind_option: bool | str = wind if wind == "auto" else bool(wind)
        if isinstance(prior_tau, str):
            if prior_tau != "auto":
                raise ValueError(f"prior_tau: expected a number > 0, inf or 'auto', got {prior_tau!r}")
        elif isinstance(prior_tau, bool) or not isinstance(prior_tau, (int, float, np.integer, np.floating)):
            raise TypeError(f"prior_tau: expected a number or 'auto', got {type(prior_tau).__name__}")
        elif not prior_tau > 0:  # NaN fails too
            raise ValueError(f"prior_tau: must be > 0 (inf: no reversion), got {prior_tau!r}")
        self.prior_tau_option: float | str = prior_tau if prior_tau == "auto" else float(prior_tau)
        opts = {k: v for k, v in locals().items() if k in _BOOL_OPTS + _POS_OPTS + _NONNEG_OPTS}
        for name in _BOOL_OPTS:
            if not isinstance(opts[name], (bool, np.bool_)):
                raise TypeError(f"{name}: expected a bool, got {type(opts[name]).__name__}")
            setattr(self, name, bool(opts[name]))
        for name in _POS_OPTS + _NONNEG_OPTS:
            v = opts[name]
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise TypeError(f"{name}: expected a number, got {type(v).__name__}")
            ok = v > 0 if name in _POS_OPTS else v >= 0
            if not ((np.isfinite(v) or (name == "learned_gate" and v == np.inf)) and ok):
                raise ValueError(f"{name}: must be {'> 0' if name in _POS_OPTS else '>= 0'} and finite, "
                                 f"got {v!r}")
            setattr(self, name, float(v))
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise TypeError(f"seed: expected an int, got {type(seed).__name__}")
        self.seed = int(seed)
        if isinstance(learned, str):
            if learned != "auto":
                raise ValueError(f"learned: expected a bool or 'auto', got {learned!r}")
        elif not isinstance(learned, (bool, np.bool_)):
            raise TypeError(f"learned: expected a bool or 'auto', got {type(learned).__name__}")
        self.learned_option: bool | str = learned if learned == "auto" else bool(learned)
        if isinstance(gamma, str) and gamma != "auto":
            raise ValueError(f"gamma: expected a number, None or 'auto', got {gamma!r}")
        self.gamma_option: float | str | None = gamma if gamma == "auto" or gamma is None else float(gamma)
        self.gamma_scores: dict[str, float] = {}
        self._learned_opts: dict[str, Any] = {"gamma": None if gamma is None else
                                              (1.0 if gamma == "auto" else float(gamma)),
                                              "hidden": [int(h) for h in hidden],
                                              "groups": list(learned_inputs), "lr": float(lr),
                                              "lr_memory": float(lr_memory), "holdout": float(holdout),
                                              "smooth_s": self.smooth_s, "seed": self.seed,
                                              "output_memory": bool(learned_output_memory),
                                              "loss": learned_loss, "window": learned_window,
                                              "stride": learned_stride}
        LearnedVelocity(**self._learned_opts)  # checks the network's options now, not at fit
        self.learned: LearnedVelocity | None = None
        self.dynamics: DynamicsFit | None = None
        self._history: list[float] = []

    @property
    def prior_tau(self) -> float | str:
        """The velocity prior's reversion time, s (with ``prior_tau="auto"``: the chosen
        one once fitted, else "auto")."""
        if self.prior_tau_option != "auto":
            return self.prior_tau_option
        if self.dynamics is None:
            return "auto"
        tau = self.dynamics.extra.get("velocity_prior_tau")
        return float("inf") if tau is None else float(tau)

    @property
    def wind(self) -> bool:
        """Whether the filter estimates the wind (``wind="auto"``: decided by :meth:`fit`)."""
        if self.wind_option == "auto":
            return bool(self.dynamics is not None and self.dynamics.extra.get("wind_state", False))
        return bool(self.wind_option)

    # declared for type checkers (set in __init__ from the option tuples)
    rate_hz: float
    drag: bool
    thrust: bool
    baro: bool
    tilt: bool
    drag_scale: bool
    thrust_scale: bool
    wind_fit: bool
    velocity_prior: bool
    fix_std: float
    velocity_std: float
    learned_gate: float
    bias_std: float
    tilt_std: float
    wind_std: float
    scale_std: float
    bias_rw: float
    tilt_rw: float
    wind_rw: float
    scale_rw: float
    baro_rw: float
    smooth_s: float
    block_s: float

    # -- contract ----------------------------------------------------------------
    @property
    def config(self) -> dict[str, Any]:
        """The constructor arguments, as a dict."""
        out: dict[str, Any] = {"drag_model": self.drag_model, "wind": self.wind_option, "seed": self.seed,
                               "prior_tau": self.prior_tau_option}
        for name in _BOOL_OPTS + _POS_OPTS + _NONNEG_OPTS:
            out[name] = getattr(self, name)
        lo = self._learned_opts
        out.update(learned=self.learned_option, gamma=self.gamma_option, hidden=list(lo["hidden"]),
                   learned_inputs=list(lo["groups"]), lr=lo["lr"], lr_memory=lo["lr_memory"],
                   holdout=lo["holdout"], learned_output_memory=lo["output_memory"],
                   learned_loss=lo["loss"], learned_window=lo["window"], learned_stride=lo["stride"])
        return out

    @property
    def fitted(self) -> bool:
        """True once :meth:`fit` has fitted the dynamics."""
        return self.dynamics is not None

    @property
    def history(self) -> list[float]:
        """Training loss per epoch of the learned measurement (empty without one)."""
        return list(self._history)

    @property
    def use_learned(self) -> bool:
        """Whether the filter fuses a learned measurement: ``learned=True``; with
        ``learned="auto"``, whether :meth:`fit` kept it (True before fitting: it may)."""
        if self.learned_option != "auto":
            return bool(self.learned_option)
        if self.dynamics is None:
            return True
        return bool(self.dynamics.extra.get("learned_used", True))

    @property
    def has_network(self) -> bool:
        """Whether the filter fuses a learned measurement (:attr:`use_learned`)."""
        return self.use_learned

    @property
    def net(self) -> Any:
        """The learned measurement's :class:`snmnn.SNMNN` (None before fit or without one)."""
        return None if self.learned is None else self.learned.net

    @property
    def gamma(self) -> float | None:
        """The learned measurement's gamma (None: no network, or the plain MNN; with
        ``gamma="auto"``, the chosen one once fitted, else "auto")."""
        if not self.use_learned:
            return None
        if self.learned is not None:
            return self.learned.gamma
        return self.gamma_option  # type: ignore[return-value]

    def lipschitz_bound(self) -> float:
        """The learned measurement's Lipschitz bound in standardised units (exact singular values).

        Raises:
            AttributeError: this configuration has no network (``learned=False``, or
                ``learned="auto"`` and the fit left it out).
            RuntimeError: not fitted.
        """
        if not self.use_learned:
            why = ("the fit left the network out: it did worse than none on held-back training data "
                   f"(gamma_scores {self.gamma_scores})" if self.learned_option == "auto"
                   else "this configuration has no network")
            raise AttributeError(f"OdometryEstimator(learned={self.learned_option!r}): {why}, so no Lipschitz bound")
        if self.learned is None:
            raise RuntimeError("OdometryEstimator is not fitted; call fit(logs) first")
        return float(self.learned.net.lipschitz_bound())

    def __repr__(self) -> str:
        return (f"OdometryEstimator(rate_hz={self.rate_hz:g}, drag_model={self.drag_model!r}, "
                f"drag={self.drag}, thrust={self.thrust}, learned={self.use_learned}, fitted={self.fitted})")

    # -- the filter's model and priors ------------------------------------------
    def _wind_fitted(self) -> tuple[list[float], float, float] | None:
        """(mean (2,), stationary std, correlation time) of the fitted Gauss-Markov wind, or None."""
        dyn = self.dynamics
        if dyn is None or not (self.wind and self.wind_fit):
            return None
        ex = dyn.extra
        if not all(k in ex for k in ("wind_mean", "wind_std", "wind_tau")):
            return None
        std, tau = float(ex["wind_std"]), float(ex["wind_tau"])
        if not (np.isfinite(std) and std > 0 and np.isfinite(tau) and tau > 0):
            return None
        return [float(v) for v in ex["wind_mean"]], std, tau

    def _core_model(self) -> dict[str, Any]:
        assert self.dynamics is not None
        m = dict(self.dynamics.model)
        noise = dict(m["noise"])
        gm = self._wind_fitted()
        noise.update(bias_rw=self.bias_rw, offset_rw=self.tilt_rw if self.tilt else 0.0,
                     wind_rw=self.wind_rw if self.wind else 0.0,
                     drag_scale_rw=self.scale_rw if self.drag_scale else 0.0,
                     thrust_scale_rw=self.scale_rw if self.thrust_scale else 0.0, baro_rw=self.baro_rw)
        if gm is not None:
            mean, std, tau = gm
            noise.update(wind_rw=std * float(np.sqrt(2.0 / tau)), wind_tau=tau)
            m["wind_mean"] = mean
            raw = self.dynamics.extra.get("drag_left")
            if raw is not None:
                noise["drag"] = [float(v) for v in raw]
        else:
            m["wind_mean"] = [0.0, 0.0]
        prior = self.dynamics.extra.get("velocity_prior") if self.velocity_prior else None
        noise["velocity_prior"] = [float(v) for v in prior] if prior is not None else [0.0, 0.0, 0.0]
        # fitted, prior_tau is a number (the chosen one with "auto"); the prior's std per finite tau
        tau = float(self.prior_tau) if prior is not None else float("inf")
        noise["velocity_prior_tau"] = tau
        by_tau = self.dynamics.extra.get("velocity_prior_by_tau", {})
        if f"{tau:g}" in by_tau:
            noise["velocity_prior"] = [float(v) for v in by_tau[f"{tau:g}"]]
        m.update(noise=noise, use_drag=self.drag, use_thrust=self.thrust, use_baro=self.baro)
        return m

    def _initial_state(self, pos: np.ndarray, vel: np.ndarray, has_baro: bool
                       ) -> tuple[np.ndarray, np.ndarray]:
        dyn = self.dynamics
        assert dyn is not None
        x = np.zeros(N_STATES)
        x[0:3] = pos
        x[3:6] = vel
        x[6:9] = dyn.bias
        x[9:11] = dyn.offset if self.tilt else 0.0
        x[13] = x[14] = 1.0
        var = np.zeros(N_STATES)
        var[0:3] = self.fix_std**2
        var[3:6] = self.velocity_std**2
        var[6:9] = self.bias_std**2 + dyn.bias_spread**2
        if self.tilt:
            var[9:11] = self.tilt_std**2 + dyn.offset_spread**2
        gm = self._wind_fitted()
        if gm is not None:
            x[11:13] = gm[0]
            var[11:13] = gm[1] ** 2
        elif self.wind:
            var[11:13] = self.wind_std**2
        if self.drag_scale:
            var[13] = self.scale_std**2
        if self.thrust_scale:
            var[14] = self.scale_std**2
        if has_baro:
            var[15] = float(dyn.model["noise"].get("baro", 0.5)) ** 2
        return x, np.diag(var)

    # -- training ------------------------------------------------------------------
    def fit(self, logs: FlightLog | Sequence[FlightLog], epochs: int = 50, progress: bool = True,
            callback: Callable[[int, float], bool | None] | None = None) -> np.ndarray:
        """Fits the drag and thrust coefficients, the priors and the noise on training flights,
        and trains the learned measurement.

        Least squares on every native sample of the flights
        (:func:`snmnn.odometry.fit.fit_dynamics`); with ``learned=True`` the
        body-velocity network is trained for ``epochs`` (its covariance
        calibrated on held-back training data first: :mod:`snmnn.odometry.learned`).

        Returns:
            (epochs_run,) the learned measurement's loss per epoch (empty without one).

        Raises:
            TypeError: not FlightLogs. ValueError: no logs, a log without the
                IMU, rotor speeds, attitude or position, or a degenerate fit.
        """
        train = as_logs(logs)
        for log in train:
            prepare_log(log, self.rate_hz)  # the same stream checks as every estimator
        tau_scores: dict[str, float] | None = None
        if self.velocity_prior and self.prior_tau_option == "auto":
            tau_scores = self._choose_prior_tau(train)
        dyn = self._fit_dynamics(train)
        if tau_scores is not None:
            best = min(PRIOR_TAU_CANDIDATES, key=lambda v: tau_scores.get(f"{v:g}", np.inf)) if tau_scores \
                else float("inf")
            dyn.extra.update(velocity_prior_tau=None if np.isinf(best) else float(best), prior_tau_scores=tau_scores)
        loss = np.zeros(0)
        learned = None
        use = self.learned_option is not False
        if use and (self.gamma_option == "auto" or self.learned_option == "auto"):
            gamma, use = self._choose_gamma(train, epochs, dyn.extra.get("velocity_prior_tau"),
                                            with_off=self.learned_option == "auto")
            self._learned_opts["gamma"] = gamma
        if self.learned_option == "auto":
            dyn.extra["learned_used"] = use
        if use:
            learned = LearnedVelocity(**self._learned_opts)
            loss = learned.fit(train, self.rate_hz, dyn.model["omega_max"], epochs, progress=progress,
                               callback=callback)
        self.dynamics, self.learned = dyn, learned
        self._history = [float(v) for v in loss]
        return loss

    def _fit_dynamics(self, train: list[FlightLog]) -> DynamicsFit:
        """The rotor-dynamics fit, with ``wind="auto"`` decided."""
        opts: dict[str, Any] = {"drag_model": self.drag_model, "tilt": self.tilt,
                                "smooth_s": self.smooth_s, "block_s": self.block_s,
                                "prior_taus": PRIOR_TAU_CANDIDATES if self.velocity_prior else ()}
        if self.wind_option == "auto":
            calm = fit_dynamics(train, wind=False, **opts)
            windy = fit_dynamics(train, wind=True, **opts)
            # judged on the low-frequency power, not the per-sample variance: what an
            # outage integrates is the slow part of the drag error. A per-flight offset
            # under fast noise is little of the variance but most of that power (the
            # shared Crazyflie flights: 1 % of the variance, 56-80 % of the power), and
            # the wind state absorbs it as a wind would (it is a random walk from
            # zero, updated by the fixes before an outage)
            power0 = _drag_power(calm)
            gain = 1.0 - _drag_power(windy) / power0 if power0 > 0 else 0.0
            dyn = windy if gain >= WIND_AUTO_GAIN else calm
            dyn.extra.update(wind_state=gain >= WIND_AUTO_GAIN, wind_gain=gain, wind=windy.extra["wind"])
        else:
            dyn = fit_dynamics(train, wind=bool(self.wind_option), **opts)
            dyn.extra["wind_state"] = bool(self.wind_option)
        return dyn

    def _held_back(self, train: list[FlightLog]) -> tuple[list[FlightLog], list[FlightLog]]:
        """(fit part, held-back part) of the training flights: the last ``holdout`` of the
        flights, or the last part of a single flight."""
        hold = self._learned_opts["holdout"]
        if len(train) > 1:
            n_hold = max(1, round(hold * len(train)))
            return train[:-n_hold], train[-n_hold:]
        log = train[0]
        t0, t1 = float(log.t[0]), float(log.t[-1])
        cut = t0 + (1 - hold) * (t1 - t0)
        return [log.slice(t0, cut)], [log.slice(cut, t1)]

    def _held_errors(self, held: list[FlightLog], windows: Sequence[float] = (10.0, 5.0, 2.0)) -> list[float]:
        """Position RMSE of this (fitted) filter per outage window of the held-back flights:
        windows of the first length in ``windows`` a flight has room for after a 3 s warm-up
        (none from a shorter flight)."""
        from snmnn.evaluate import tile_windows

        errs = []
        for log in held:
            st = self.stepper(log)
            span = float(st.t[-1] - st.t[0])
            window = next((w for w in windows if span >= 3.0 + w), None)
            if window is None:
                continue
            for j0, j1 in tile_windows(st.t, window):
                e = st.free(j0, j1) - st.truth[j0 + 1 : j1 + 1]
                errs.append(float(np.sqrt(np.mean(np.sum(e * e, axis=1)))))
        return errs

    def _folds(self, train: list[FlightLog]) -> list[tuple[list[FlightLog], list[FlightLog]]]:
        """:data:`PRIOR_TAU_FOLDS` (fit part, held-back part) splits of the training data: flights
        i, i + k, ... held back in fold i, or (a single flight) its i-th of k equal parts."""
        if len(train) > 1:
            k = min(PRIOR_TAU_FOLDS, len(train))
            return [([f for j, f in enumerate(train) if j % k != i], train[i::k]) for i in range(k)]
        log = train[0]
        t0, t1 = float(log.t[0]), float(log.t[-1])
        edges = np.linspace(t0, t1, PRIOR_TAU_FOLDS + 1)
        parts = [log.slice(float(a), float(b)) for a, b in itertools.pairwise(edges)]
        return [([p for j, p in enumerate(parts) if j != i], [parts[i]]) for i in range(len(parts))]

    def _choose_prior_tau(self, train: list[FlightLog]) -> dict[str, float]:
        """Mean window RMSE of each of :data:`PRIOR_TAU_CANDIDATES` over the folds of the
        training data (:meth:`_folds`; the filter without the learned measurement fitted on
        each fold's rest, windows of 30 s where a held-back flight has room: the prior acts
        over long outages); empty when no held-back flight has room for a window."""
        from concurrent.futures import ThreadPoolExecutor

        cfg = dict(self.config)
        cfg.update(prior_tau=float("inf"), learned=False)

        def fold(part: tuple[list[FlightLog], list[FlightLog]]) -> dict[float, list[float]]:
            fit_part, held = part
            est = OdometryEstimator(**cfg)
            est.fit(fit_part, epochs=0, progress=False)
            out = {}
            for tau in PRIOR_TAU_CANDIDATES:
                est.prior_tau_option = tau
                out[tau] = est._held_errors(held, (30.0, 10.0, 5.0, 2.0))
            return out

        # the folds are independent (their own estimators; the core filter releases the GIL):
        # two threads, the results in fold order, so the scores are those of a serial loop
        with ThreadPoolExecutor(max_workers=2) as pool:
            per_fold = list(pool.map(fold, self._folds(train)))
        errs = {tau: [e for f in per_fold for e in f[tau]] for tau in PRIOR_TAU_CANDIDATES}
        if not errs[PRIOR_TAU_CANDIDATES[0]]:
            return {}
        return {f"{tau:g}": float(np.mean(e)) for tau, e in errs.items()}

    def _choose_gamma(self, train: list[FlightLog], epochs: int, prior_tau: float | None,
                      with_off: bool = False) -> tuple[float | None, bool]:
        """(gamma, keep the network): the gamma of :data:`GAMMA_CANDIDATES` (with
        ``gamma="auto"``; else the given one) with the lowest mean RMSE over outage windows of
        held-back training data (the learned measurement's holdout, :meth:`_held_back`;
        :meth:`_held_errors`), the filter (with the velocity prior's reversion time
        ``prior_tau``, None: inf) and its network fitted on the rest. With ``with_off`` the
        same filter without a network is scored on the same windows (``"off"``), and the
        network is kept only when its score is lower."""
        fit_part, held = self._held_back(train)
        what = "gamma='auto'" if self.gamma_option == "auto" else "learned='auto'"
        fixed = self.gamma_option
        candidates: tuple[float | None, ...] = GAMMA_CANDIDATES if isinstance(fixed, str) else (fixed,)
        tau = float("inf") if prior_tau is None else prior_tau
        scores: dict[str, float] = {}
        runs: list[tuple[str, dict[str, Any]]] = [(_gamma_key(g), {"gamma": g, "learned": True}) for g in candidates]
        if with_off:
            runs.append(("off", {"learned": False}))
        for key, opts in runs:
            cfg = dict(self.config)
            cfg.update(opts, prior_tau=tau)
            est = OdometryEstimator(**cfg)
            est.fit(fit_part, epochs=epochs if opts["learned"] else 0, progress=False)
            errs = est._held_errors(held)
            if not errs:
                raise ValueError(f"{what}: the held-back training data is too short for a 2 s outage "
                                 "window after a 3 s warm-up; give gamma a value and learned=True")
            scores[key] = float(np.mean(errs))
        self.gamma_scores = scores
        best = min(candidates, key=lambda g: scores[_gamma_key(g)])
        return best, not with_off or scores[_gamma_key(best)] < scores["off"]

    # -- inference -------------------------------------------------------------------
    def stepper(self, log: FlightLog) -> OdometryStepper:
        """An :class:`OdometryStepper` over ``log``."""
        return OdometryStepper(self, log)

    def stream(self, omega_max: float | None = None) -> OdometryStream:
        """An :class:`OdometryStream` (one sample at a time, no log; the live loop's).

        Args:
            omega_max: rev/min the live rotor speeds are normalised by; it must
                be the training flights' (recorded in the fitted model), so it
                is checked, not used.

        Raises:
            RuntimeError: not fitted. ValueError: a different omega_max.

        With the learned measurement every push needs the gyro too (when the
        network's inputs include it): the stream runs its own copy of the
        network over each sample's inputs (:class:`snmnn.odometry.learned.LearnedStream`).
        """
        self._check_fitted()
        om = float(self._core_model()["omega_max"])
        if omega_max is not None and abs(float(omega_max) - om) > 1e-9 * om:
            raise ValueError(f"omega_max: the filter was fitted with rotor speeds normalised by {om:g} "
                             f"rev/min, got {omega_max!r}")
        return OdometryStream(self)

    # -- export ------------------------------------------------------------------------
    def export_c(self, path: str | os.PathLike[str], dtype: str = "float64",
                 name: str = "snmnn_odo") -> dict[str, Path | None]:
        """Writes the filter with the fitted model as a C99 header (:mod:`snmnn.odometry.cexport`).

        With the learned measurement, its network (with its scaling) goes to
        ``<stem>_net.h`` beside it (:func:`snmnn.cexport.export_c`).

        Returns:
            ``{"filter": path, "network": path or None}``.

        Raises:
            RuntimeError: not fitted. ValueError: a dtype other than float64
                (a 16-state covariance in float32 loses positive definiteness).
        """
        from snmnn.cexport import export_c
        from snmnn.odometry.cexport import export_filter_c

        self._check_fitted()
        if dtype != "float64":
            raise ValueError(f"dtype: the odometry filter is exported in float64 only, got {dtype!r}")
        out = export_filter_c(self._core_model(), path, name)
        net_path = None
        if self.learned is not None:
            lv = self.learned
            assert lv.x_scaler is not None and lv.y_scaler is not None
            net_path = out.with_name(out.stem + "_net.h")
            export_c(lv.net, net_path, dtype="float64", name=f"{name}_net", input_mean=lv.x_scaler.mean,
                     input_std=lv.x_scaler.std, output_mean=lv.y_scaler.mean, output_std=lv.y_scaler.std,
                     description=f"learned body velocity (m/s) of an OdometryEstimator; inputs {list(lv.groups)}")
        return {"filter": out, "network": net_path}

    # -- persistence -------------------------------------------------------------------
    def _state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        meta: dict[str, Any] = {"config": self.config, "fitted": self.fitted, "history": self.history,
                                "gamma_scores": dict(self.gamma_scores)}
        arrays: dict[str, np.ndarray] = {}
        if self.dynamics is not None:
            d = self.dynamics
            meta["dynamics"] = {"model": d.model, "n_samples": d.n_samples, "extra": d.extra}
            arrays.update({"bias": d.bias, "offset": d.offset, "bias_spread": d.bias_spread,
                           "offset_spread": d.offset_spread, "residual_std": d.residual_std})
        if self.learned is not None:
            lmeta, larrays = self.learned.state()
            meta["learned"] = lmeta
            arrays.update({f"learned.{k}": v for k, v in larrays.items()})
        return meta, arrays

    @classmethod
    def _from_state(cls, meta: dict[str, Any], arrays: dict[str, np.ndarray],
                    source: str = "state") -> OdometryEstimator:
        try:
            est = cls(**dict(meta["config"]))
            est._history = [float(v) for v in meta.get("history", [])]
            if meta["fitted"]:
                dyn = meta["dynamics"]
                model = dict(dyn["model"])
                shapes = {"bias": (3,), "offset": (2,), "bias_spread": (3,), "offset_spread": (2,),
                          "residual_std": (3,)}
                vals: dict[str, Any] = {}
                for k, shape in shapes.items():
                    a = np.asarray(arrays[k], dtype=np.float64)
                    if a.shape != shape or not np.all(np.isfinite(a)):
                        raise ValueError(f"array {k!r}: expected finite shape {shape}, got {a.shape}")
                    vals[k] = a
                est.dynamics = DynamicsFit(model=model, n_samples=int(dyn["n_samples"]),
                                           extra=dict(dyn.get("extra", {})), **vals)
                est._core_model_check()
                est.gamma_scores = {str(k): float(v) for k, v in meta.get("gamma_scores", {}).items()}
                if est.use_learned:
                    la = {k[8:]: v for k, v in arrays.items() if k.startswith("learned.")}
                    est.learned = LearnedVelocity.from_state(dict(meta["learned"]), la, source)
                    est._learned_opts["gamma"] = est.learned.gamma
                    if est.learned.cov is None:
                        raise ValueError("the learned measurement has no covariance")
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{source}: invalid OdometryEstimator data ({exc})") from None
        return est

    def _core_model_check(self) -> None:
        """Builds a two-sample filter with the model: the core checks every field."""
        t = np.array([0.0, 0.01])
        acc = np.tile([0.0, 0.0, 9.80665], (2, 1))
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
        rpm = np.ones((2, 4))
        x, p = self._initial_state(np.zeros(3), np.zeros(3), False)
        _core.Odometry(self._core_model(), t, acc, quat, rpm, None, x, p)
