"""Baselines a learned position estimator must beat (SPEC §4).

One-step (teacher mode) baselines, rows k = 1..N-1 of a log:

* persistence: yhat_k = y_{k-1};
* constant velocity: yhat_k = 2 y_{k-1} - y_{k-2} (persistence at k = 1).

Outage baselines, dead reckoning from the true state at an anchor sample j0
(the last sample whose position is known) over samples j0+1..j1:

* hold: yhat_k = y_{j0};
* constant-velocity extrapolation: yhat_k = y_{j0} + v_{j0} (t_k - t_{j0});
* physics dead reckoning (:class:`Physics`): Eq. (1) of the paper reduced to
  the translational part, a = R(q) e_z c S - g e_z - k_d v with
  S = sum_i (omega_i / omega_max)^2, c (m/s^2) and k_d (1/s) fitted by least
  squares on training flights, integrated from y_{j0}, v_{j0}.

Velocity (:func:`velocity`) is the log's ``vel`` when it has one, otherwise
central finite differences of ``pos`` (``numpy.gradient``). At an outage's
anchor a central difference looks one sample (1 / rate_hz) ahead; that
favours the baselines, never the network.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from snmnn import _core
from snmnn.features import rotation_matrices

if TYPE_CHECKING:
    from snmnn.logs import FlightLog

__all__ = ["G", "Physics", "causal_velocity", "causal_velocity_at", "constant_velocity", "cv_extrapolation",
           "hold", "persistence", "quadratic_velocity", "velocity"]

#: Standard gravity, m/s^2.
G = 9.80665


def _pos(pos: np.ndarray) -> np.ndarray:
    p = np.asarray(pos, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 2:
        raise ValueError(f"pos: expected shape (N, 3) with N >= 2, got {p.shape}")
    return p


def persistence(pos: np.ndarray) -> np.ndarray:
    """yhat_k = y_{k-1}: (N - 1, 3) predictions of samples 1..N-1 from pos (N, 3), metres."""
    return _pos(pos)[:-1].copy()


def constant_velocity(pos: np.ndarray) -> np.ndarray:
    """yhat_k = 2 y_{k-1} - y_{k-2} (persistence at k = 1): (N - 1, 3), metres."""
    p = _pos(pos)
    out = p[:-1].copy()
    out[1:] = 2 * p[1:-1] - p[:-2]
    return out


def velocity(log: FlightLog) -> np.ndarray:
    """(N, 3) ENU velocity, m/s: ``log.vel`` if present, else central differences of pos."""
    vel = getattr(log, "vel", None)
    if vel is not None:
        return np.asarray(vel, dtype=np.float64)
    return np.gradient(np.asarray(log.pos, dtype=np.float64), np.asarray(log.t, dtype=np.float64),
                       axis=0)


def quadratic_velocity(tt: np.ndarray, pp: np.ndarray) -> np.ndarray:
    """d/dt at 0 of the least-squares quadratic through the points (tt (M,) s, pp (M, 3) m), M >= 3:
    p(t) ~ p0 + v t + a t^2 / 2, v the linear coefficient."""
    design = np.stack([np.ones_like(tt), tt, tt * tt], axis=1)
    coef, *_ = np.linalg.lstsq(design, pp, rcond=None)
    return np.asarray(coef[1])


def _causal_row(t: np.ndarray, p: np.ndarray, lo: int, i: int) -> np.ndarray:
    """The velocity of :func:`causal_velocity` at sample i from samples lo..i."""
    tt = t[lo : i + 1] - t[i]
    if tt.size >= 3:
        return quadratic_velocity(tt, p[lo : i + 1])
    if i > 0:
        return (p[i] - p[i - 1]) / (t[i] - t[i - 1])
    return np.zeros(p.shape[1])


def causal_velocity(log: FlightLog, window_s: float = 0.2) -> np.ndarray:
    """(N, 3) ENU velocity, m/s, from the past only: ``log.vel`` if the log has
    it (a true or onboard velocity), else the derivative at t_k of a
    least-squares quadratic through the positions of the last ``window_s``
    seconds (a line through the last two samples where fewer than three are
    in the window).

    This is the velocity an estimator may know at an outage start: unlike a
    central difference it uses no sample after that instant, and the
    quadratic, unlike a line, carries no lag under constant acceleration.
    (Fitting on training flights may use :func:`velocity`, which is centred.)
    """
    vel = getattr(log, "vel", None)
    if vel is not None:
        return np.asarray(vel, dtype=np.float64)
    t = np.asarray(log.t, dtype=np.float64)
    p = np.asarray(log.pos, dtype=np.float64)
    out = np.zeros_like(p)
    lo = np.searchsorted(t, t - window_s - 1e-12, side="left")
    for i in range(t.shape[0]):
        out[i] = _causal_row(t, p, int(lo[i]), i)
    return out


def causal_velocity_at(log: FlightLog, k: int, window_s: float = 0.2) -> np.ndarray:
    """(3,) :func:`causal_velocity` at sample ``k`` alone (the same numbers, without the
    other samples' fits)."""
    vel = getattr(log, "vel", None)
    if vel is not None:
        return np.asarray(vel[k], dtype=np.float64)
    t = np.asarray(log.t, dtype=np.float64)
    p = np.asarray(log.pos, dtype=np.float64)
    if not 0 <= k < t.shape[0]:
        raise IndexError(f"causal_velocity_at: sample {k} of a log of {t.shape[0]}")
    lo = int(np.searchsorted(t, t[k] - window_s - 1e-12, side="left"))
    return _causal_row(t, p, lo, k)


def _span(n: int, j0: int, j1: int) -> None:
    if not (0 <= j0 < j1 <= n - 1):
        raise ValueError(f"window: need 0 <= j0 < j1 <= {n - 1}, got j0={j0}, j1={j1}")


def hold(pos: np.ndarray, j0: int, j1: int) -> np.ndarray:
    """Hold the last known position y_{j0} over samples j0+1..j1: (j1 - j0, 3), metres."""
    p = _pos(pos)
    _span(len(p), j0, j1)
    return np.repeat(p[j0][None, :], j1 - j0, axis=0)


def cv_extrapolation(t: np.ndarray, pos: np.ndarray, vel: np.ndarray, j0: int, j1: int) -> np.ndarray:
    """y_{j0} + v_{j0} (t_k - t_{j0}) over samples j0+1..j1: (j1 - j0, 3), metres.

    Args:
        t: (N,) seconds. pos: (N, 3) metres. vel: (N, 3) m/s.
        j0: anchor sample. j1: last predicted sample.
    """
    p = _pos(pos)
    _span(len(p), j0, j1)
    tt = np.asarray(t, dtype=np.float64)
    v = np.asarray(vel, dtype=np.float64)
    return p[j0] + v[j0] * (tt[j0 + 1 : j1 + 1] - tt[j0])[:, None]


@dataclass
class Physics:
    """Translational Eq. (1): a = R(q) e_z c S - g e_z - k_d v.

    Attributes:
        c: thrust acceleration per unit summed squared normalised rotor speed, m/s^2.
        k_d: linear drag per unit mass, 1/s.
        g: gravity, m/s^2.
    """

    c: float
    k_d: float
    g: float = G

    @staticmethod
    def _thrust(log: FlightLog) -> np.ndarray:
        """(N, 3) R(q) e_z * S of a log."""
        rpm = np.asarray(log.rpm, dtype=np.float64) / float(log.omega_max)
        ez = rotation_matrices(np.asarray(log.quat, dtype=np.float64))[:, :, 2]
        return ez * np.sum(rpm * rpm, axis=1)[:, None]

    @classmethod
    def fit(cls, logs: Sequence[FlightLog], g: float = G) -> Physics:
        """Least-squares c and k_d on training flights.

        The acceleration is the central-difference derivative of
        :func:`velocity`; the regression stacks the three axes of every sample
        of every flight: a + g e_z = c (R e_z S) - k_d v.

        Args:
            logs: training FlightLogs (any rate; use the evaluation rate).

        Raises:
            ValueError: no logs, or the regression is degenerate.
        """
        logs = list(logs)
        if not logs:
            raise ValueError("Physics.fit: need at least one training flight")
        rows, rhs = [], []
        for log in logs:
            t = np.asarray(log.t, dtype=np.float64)
            v = velocity(log)
            a = np.gradient(v, t, axis=0)
            a[:, 2] += g
            rows.append(np.stack([cls._thrust(log).reshape(-1), -v.reshape(-1)], axis=1))
            rhs.append(a.reshape(-1))
        A, b = np.vstack(rows), np.concatenate(rhs)
        if np.linalg.matrix_rank(A) < 2:
            raise ValueError("Physics.fit: degenerate regression (no thrust or no motion)")
        (c, k_d), *_ = np.linalg.lstsq(A, b, rcond=None)
        return cls(float(c), float(k_d), float(g))

    def acceleration(self, thrust: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """a (.., 3) m/s^2 from thrust R e_z S (.., 3) and velocity (.., 3) m/s."""
        a = self.c * np.asarray(thrust) - self.k_d * np.asarray(vel)
        a[..., 2] -= self.g
        return a

    def rollout(self, log: FlightLog, j0: int, j1: int, vel: np.ndarray | None = None) -> np.ndarray:
        """Dead reckoning over samples j0+1..j1 from the true state at j0.

        Integrates with Heun's method (second order): the acceleration at
        sample k uses that sample's attitude and rotor speeds and the current
        velocity; a predictor step gives v_{k+1}, the acceleration is
        re-evaluated there, and the two are averaged for v and p. Runs in the
        core (:func:`snmnn._core.eq1_rollout`).

        Args:
            log: a FlightLog (pos, rpm, quat, t used). j0, j1: samples.
            vel: (N, 3) velocity to start from (default :func:`causal_velocity`).

        Returns:
            (j1 - j0, 3) positions, ENU metres.

        Raises:
            ValueError: a bad window, or non-finite values where the rollout reads.
            snmnn.TrainingError: the integration diverged (non-finite).
        """
        return self.rollout_windows(log, [(j0, j1)], vel)[0]

    def rollout_windows(self, log: FlightLog, windows: Sequence[tuple[int, int]],
                        vel: np.ndarray | None = None) -> list[np.ndarray]:
        """:meth:`rollout` of every window (j0, j1) of one log, in one core call.

        Returns:
            One (j1 - j0, 3) array of positions per window, ENU metres.
        """
        p = _pos(log.pos)
        wins = [(operator.index(j0), operator.index(j1)) for j0, j1 in windows]
        for j0, j1 in wins:
            _span(len(p), j0, j1)
        t = np.asarray(log.t, dtype=np.float64)
        v_all = causal_velocity(log) if vel is None else np.asarray(vel, dtype=np.float64)
        return list(_core.eq1_rollout_windows(t, p, v_all, self._thrust(log), wins,
                                              c=self.c, k_d=self.k_d, g=self.g))
