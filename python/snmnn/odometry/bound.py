"""How well any filter can hold position over an outage on simulated flights: a lower bound.

The simulator (:func:`snmnn.simulate`) moves the vehicle by its thrust, a
linear body-frame drag ``D`` against the air velocity, and gravity; the air
is a steady wind plus first-order Gauss-Markov gusts; the accelerometer adds
white noise and a constant bias drawn once per flight; the reported attitude
adds white noise. For small tilt and equal drag along body x and y, each
horizontal world axis is then a linear system::

    p' = v
    v' = u + k (w - v)              u = T/m * tilt, known; k = D_xy / m
    w' = -w / tau + gust noise      (the gust about the steady wind)
    b' = 0                          (the accelerometer bias on that axis)
    y  = k (w - v) + b + noise      (the accelerometer's body x/y reading)

with ``g * dt * att_std`` of white velocity noise per sample when the filter
uses the reported attitude for ``u``. The Kalman filter of this system is
the minimum-mean-square-error estimator, so its covariance at the end of an
outage is the smallest expected squared error of *any* estimator that sees
these sensors: position fixes (``rtk_std``) from the flight start until the
outage, then the accelerometer alone. The bound gives that estimator more
than a real one has (the thrust, the drag coefficient, the steady wind, the
gust statistics, the velocity at the flight start, and with
``attitude_noise=False`` the true attitude), which only lowers it. It does
not cover an estimator that models the simulator's flight controller, whose
attitude reacts to the true position against a reference the estimator does
not know; real flight controllers and pilots are not that model. In tilted
flight the body-z reading also carries part of the horizontal airspeed, which
the level-flight model leaves out; :func:`oracle_errors` includes it (given
noise-free, so its covariance is lower still) and is the bound along a flown
trajectory.

:func:`outage_bound` computes the bound from a flight's ``meta["params"]``;
:func:`oracle_errors` runs the same filter, in 3-D with the true attitude, on
a simulated log, which checks that the linear model describes the
simulator's flights (its errors match its covariance).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from snmnn.frames import rotation_matrices
from snmnn.logs import FlightLog

__all__ = ["AxisModel", "OutageBound", "axis_model", "oracle_errors", "outage_bound"]


@dataclass(frozen=True)
class AxisModel:
    """One horizontal axis discretised at the IMU rate: ``x = [p, v, w, b]``,
    ``x_{k+1} = F x_k + noise(Q)``, accelerometer ``y = H x + noise(r)``."""

    F: np.ndarray
    Q: np.ndarray
    H: np.ndarray
    r: float
    p0: np.ndarray
    fix_var: float
    dt: float


def _param(params: Mapping[str, Any], group: str, key: str, index: int | None = None) -> float:
    try:
        v = params[group][key]
        return float(v if index is None else v[index])
    except (KeyError, TypeError, IndexError, ValueError) as err:
        where = f"{group}.{key}" + ("" if index is None else f"[{index}]")
        raise ValueError(f"params: expected a number at {where} (a simulated flight's meta['params'])") from err


def axis_model(params: Mapping[str, Any], rate_hz: float, axis: int = 0, *,
               attitude_noise: bool = True) -> AxisModel:
    """The linear model of world axis ``axis`` (0 east, 1 north) for simulator
    parameters ``params`` at ``rate_hz``, with the drag along body axis
    ``axis`` (exact for any yaw when body x and y drag alike, as the
    simulator's default vehicle).

    The velocity and the gust follow the drag exactly over one sample (the
    matrix exponential of the continuous system, the gust's noise integrated
    through it); the attitude noise enters the velocity as ``g dt att_std``.
    """
    if axis not in (0, 1):
        raise ValueError(f"axis: expected 0 (east) or 1 (north), got {axis!r}")
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate_hz: must be positive and finite, got {rate_hz!r}")
    dt = 1.0 / float(rate_hz)
    mass = _param(params, "vehicle", "mass")
    k = _param(params, "vehicle", "drag", axis) / mass
    tau = _param(params, "wind", "gust_tau")
    sw = _param(params, "wind", "gust_std", axis)
    sa, sb, sth, fix = (_param(params, "noise", n) for n in ("acc_std", "acc_bias_std", "att_std", "rtk_std"))
    g = float(params.get("gravity", 9.80665))
    if not (k > 0 and tau > 0 and sa > 0):
        raise ValueError(f"params: the bound needs drag > 0, gust_tau > 0 and acc_std > 0 "
                         f"(got k = {k}, tau = {tau}, acc_std = {sa})")
    # [p, v, w] through the matrix exponential of the continuous system
    a = np.array([[0.0, 1.0, 0.0], [0.0, -k, k], [0.0, 0.0, -1.0 / tau]])
    n = 3
    # Van Loan: the transition and the noise the gust's white input leaves over dt
    qc = np.zeros((n, n))
    qc[2, 2] = 2.0 * sw * sw / tau
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -a
    m[:n, n:] = qc
    m[n:, n:] = a.T
    e = _expm(m * dt)
    f3 = e[n:, n:].T
    q3 = f3 @ e[:n, n:]
    q3 = 0.5 * (q3 + q3.T)
    F = np.eye(4)
    F[:3, :3] = f3
    Q = np.zeros((4, 4))
    Q[:3, :3] = q3
    if attitude_noise:
        Q[1, 1] += (g * dt * sth) ** 2
    H = np.array([0.0, -k, k, 1.0])
    p0 = np.diag([fix * fix, 0.0, sw * sw, sb * sb])
    return AxisModel(F=F, Q=Q, H=H, r=sa * sa, p0=p0, fix_var=fix * fix, dt=dt)


def _expm(m: np.ndarray) -> np.ndarray:
    from scipy.linalg import expm

    return np.asarray(expm(m), dtype=np.float64)


def _update(P: np.ndarray, h: np.ndarray, r: float) -> np.ndarray:
    """The covariance after a scalar measurement h x + noise(r), Joseph form."""
    ph = P @ h
    kg = ph / (float(h @ ph) + r)
    i_kh = np.eye(len(h)) - np.outer(kg, h)
    return i_kh @ P @ i_kh.T + r * np.outer(kg, kg)


def _covariances(model: AxisModel, warm_steps: int, out_steps: int) -> np.ndarray:
    """Position variance after each outage step (1..out_steps), the fixes and
    the accelerometer before it."""
    P = model.p0.copy()
    fix_h = np.array([1.0, 0.0, 0.0, 0.0])
    P = _update(P, model.H, model.r)
    for _ in range(warm_steps):
        P = model.F @ P @ model.F.T + model.Q
        P = _update(P, model.H, model.r)
        P = _update(P, fix_h, model.fix_var)
    var = np.empty(out_steps)
    for i in range(out_steps):
        P = model.F @ P @ model.F.T + model.Q
        P = _update(P, model.H, model.r)
        var[i] = P[0, 0]
    return var


def _mean_norm(sx: float, sy: float) -> float:
    """E|z| for z ~ N(0, diag(sx^2, sy^2)): sqrt(2/pi) a E(1 - b^2/a^2), a >= b,
    E the complete elliptic integral of the second kind (a Rayleigh mean when
    a = b)."""
    from scipy.special import ellipe

    a, b = max(sx, sy), min(sx, sy)
    if a == 0.0:
        return 0.0
    return float(math.sqrt(2.0 / math.pi) * a * ellipe(1.0 - (b / a) ** 2))


@dataclass(frozen=True)
class OutageBound:
    """The bound at each outage length: ``sigma`` the per-axis standard
    deviation of the position error (m; east, north), ``mean_norm`` the
    expected horizontal error (m), the same measure as a window's end error."""

    windows: tuple[float, ...]
    sigma: tuple[tuple[float, float], ...]
    mean_norm: tuple[float, ...]
    warmup_s: float
    attitude_noise: bool


def outage_bound(params: Mapping[str, Any], windows: Sequence[float], *, rate_hz: float,
                 warmup_s: float, attitude_noise: bool = True) -> OutageBound:
    """The smallest expected horizontal error at the end of outages of
    ``windows`` seconds that start ``warmup_s`` after the flight start (fixes
    until then), for simulator parameters ``params`` (a simulated log's
    ``meta["params"]``) and IMU rate ``rate_hz`` (see the module docstring
    for what it assumes and covers).

    Raises:
        ValueError: a parameter is missing or out of its domain, a window is
            not positive, or ``warmup_s`` is negative.
    """
    ws = tuple(float(w) for w in windows)
    if not ws or not all(math.isfinite(w) and w > 0 for w in ws):
        raise ValueError(f"windows: expected positive lengths in seconds, got {windows!r}")
    if not (math.isfinite(warmup_s) and warmup_s >= 0):
        raise ValueError(f"warmup_s: must be >= 0, got {warmup_s!r}")
    # axis_model checks rate_hz before it is used to count steps
    models = [axis_model(params, rate_hz, axis, attitude_noise=attitude_noise) for axis in (0, 1)]
    steps = [max(1, round(w * rate_hz)) for w in ws]
    warm = round(warmup_s * rate_hz)
    per_axis = []
    for model in models:
        var = _covariances(model, warm, max(steps))
        per_axis.append([math.sqrt(var[s - 1]) for s in steps])
    sigma = tuple((sx, sy) for sx, sy in zip(*per_axis, strict=True))
    return OutageBound(windows=ws, sigma=sigma, mean_norm=tuple(_mean_norm(sx, sy) for sx, sy in sigma),
                       warmup_s=float(warmup_s), attitude_noise=attitude_noise)


def oracle_errors(log: FlightLog, window_s: float, *, warmup_s: float) -> list[tuple[float, float]]:
    """The bound's filter run on simulated ``log`` in 3-D, for each outage
    window of ``window_s`` seconds tiled after ``warmup_s``
    (:func:`snmnn.evaluate.tile_windows`): the fixes of ``log.pos`` from the
    flight start, then the accelerometer's body x/y against the drag, with
    the true attitude, the true body-z specific force, the steady wind and
    the gust statistics given. Returns (horizontal end error, the filter's
    own expected horizontal error) per window, metres.

    Raises:
        ValueError: ``log`` is not a simulated flight (no ``meta["params"]``
            or ``meta["truth"]``).
    """
    from snmnn.evaluate import tile_windows

    if "params" not in log.meta or "truth" not in log.meta:
        raise ValueError("log: expected a simulated flight (meta['params'] and meta['truth'])")
    params, truth = log.meta["params"], log.meta["truth"]
    if log.acc is None or log.vel is None:
        raise ValueError("log: a simulated flight has acc and vel; this one lacks one")
    acc, vel0 = log.acc, log.vel[0]
    dt = float(np.median(np.diff(log.t)))
    mass = float(params["vehicle"]["mass"])
    d = np.asarray(params["vehicle"]["drag"], dtype=np.float64) / mass
    s_xy = np.diag([d[0], d[1], 0.0])
    tau = float(params["wind"]["gust_tau"])
    sw = np.asarray(params["wind"]["gust_std"], dtype=np.float64)
    mean_wind = np.asarray(params["wind"]["mean"], dtype=np.float64)
    noise = params["noise"]
    sa, sb, fix = float(noise["acc_std"]), float(noise["acc_bias_std"]), float(noise["rtk_std"])
    g = np.array([0.0, 0.0, -float(params.get("gravity", 9.80665))])
    rot = rotation_matrices(np.asarray(truth["quat"], dtype=np.float64))
    f_true = np.asarray(truth["acc"], dtype=np.float64)
    phi, qw = np.exp(-dt / tau), sw * sw * (1.0 - np.exp(-2.0 * dt / tau))
    # x = [p (3), v (3), gust (3), b_x, b_y]
    n = 11
    q = np.zeros((n, n))
    q[6:9, 6:9] = np.diag(qw)
    hp = np.zeros((3, n))
    hp[:, :3] = np.eye(3)

    def step(x: np.ndarray, P: np.ndarray, k: int, fix: bool) -> tuple[np.ndarray, np.ndarray]:
        """Propagate sample k - 1 -> k (k > 0), then sample k's accelerometer (and fix)."""
        if k > 0:
            # v' = R [-(S R^T (v - wind))_xy, f_z] + g
            r = rot[k - 1]
            a_vv = -r @ s_xy @ r.T
            F = np.eye(n)
            F[:3, 3:6] = dt * np.eye(3)
            F[3:6, 3:6] += dt * a_vv
            F[3:6, 6:9] = -dt * a_vv
            F[6:9, 6:9] = phi * np.eye(3)
            x = F @ x
            x[3:6] += dt * (r[:, 2] * f_true[k - 1, 2] + g - a_vv @ mean_wind)
            P = F @ P @ F.T + q
        # the accelerometer's body x/y: -(S R^T (v - wind))_xy + b
        hv = -(s_xy @ rot[k].T)[:2]
        H = np.zeros((2, n))
        H[:, 3:6] = hv
        H[:, 6:9] = -hv
        H[:, 9:11] = np.eye(2)
        x, P = _kf_update(x, P, H, acc[k, :2] + hv @ mean_wind, sa * sa)
        if fix:
            x, P = _kf_update(x, P, hp, log.pos[k], fix_var)
        return x, P

    fix_var = fix * fix
    tiles = sorted(tile_windows(log.t, window_s, warmup_s))
    out = []
    x = np.zeros(n)
    x[:3] = log.pos[0]
    x[3:6] = vel0
    P = np.diag(np.r_[np.full(3, fix_var), np.zeros(3), sw * sw, np.full(2, sb * sb)])
    k = -1
    for j0, j1 in tiles:
        # the fixes up to the anchor, then the outage from a copy
        while k < j0:
            k += 1
            x, P = step(x, P, k, True)
        xo, po = x, P
        for kk in range(j0 + 1, j1 + 1):
            xo, po = step(xo, po, kk, False)
        err = float(np.linalg.norm(xo[:2] - truth["pos"][j1, :2]))
        out.append((err, _mean_norm(math.sqrt(po[0, 0]), math.sqrt(po[1, 1]))))
    return out


def _kf_update(x: np.ndarray, P: np.ndarray, H: np.ndarray, z: np.ndarray,
               r: float) -> tuple[np.ndarray, np.ndarray]:
    S = H @ P @ H.T + r * np.eye(len(z))
    K = np.linalg.solve(S, H @ P).T
    i_kh = np.eye(len(x)) - K @ H
    return x + K @ (z - H @ x), i_kh @ P @ i_kh.T + r * K @ K.T
