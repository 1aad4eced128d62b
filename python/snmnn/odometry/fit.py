"""Least-squares fit of the odometry filter's rotor-dynamics model on training flights.

Everything here works on the flights' native clocks (every IMU sample).
With the velocity v from the log (``log.vel``, else central differences of
the position) smoothed by a centred moving average of ``smooth_s`` seconds,
its derivative a, the body velocity u = R^T v, the rotor factor r (1, or the
mean rotor speed over its training mean for ``drag_model="rotor"``) and
S = sum_i (omega_i / omega_max)^2:

1. accelerometer bias and world offset: R f - g e_z - a = R b + [d; 0]
   (least squares over every sample of every flight; d only with ``tilt``);
2. drag, body x and y: f_j - b_j = -k_j r u_j + o_j;
3. thrust, body z: f_z - b_z = c S + k_z r u_z + k_h (u_x^2 + u_y^2) + o_z.

With ``wind``, the drag residual of each training flight, divided by the
drag coefficient and rotated to the world, is that flight's horizontal wind
series (smoothed over ``wind_smooth_s``); its mean over every training
sample is the mean wind the filter's wind state reverts to, its spread the
stationary std, and its low-frequency power (2 sigma^2 tau for a
Gauss-Markov process) the correlation time tau. The drag noise is then the
per-sample std of the residual left once that wind series is removed (its
low-frequency part is the wind, which the wind state carries).

The velocity prior: per world axis, the white-noise density with the
low-frequency power of the training flights' velocity (``white_std`` of the
velocity, its mean kept, times sqrt(dt)). A vehicle that hovers or flies
back and forth has little velocity power at low frequency, so the prior
holds its drift; for a vehicle that flies fast and far it is weak.

Noise levels come from the residuals. The residuals are strongly
correlated in time (model error, not sensor noise), so each is turned into
the white noise with the same low-frequency power, which is what a filter
fusing every sample must be told (:func:`white_std`: sqrt(L var(block
means)) for blocks of L samples, the largest over blocks of 1 s up to
``block_s``). The accelerometer noise density (per world axis: attitude
errors add horizontal noise) is the same for the residual of (1) with b and
d fitted per flight (the filter estimates both per flight), times sqrt(dt).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from snmnn.baselines import velocity
from snmnn.features import rotation_matrices
from snmnn.hybrid import smooth

if TYPE_CHECKING:
    from snmnn.logs import FlightLog

__all__ = ["GRAVITY", "DynamicsFit", "fit_dynamics", "native_streams", "rotor_terms", "white_std"]

#: Standard gravity, m/s^2 (the filter's).
GRAVITY = 9.80665


def _where(log: FlightLog) -> str:
    meta = getattr(log, "meta", None)
    src = meta.get("source") if isinstance(meta, dict) else None
    return str(src) if src else "log"


def native_streams(log: FlightLog) -> dict[str, np.ndarray | None]:
    """The native-rate streams the filter runs on, checked.

    Returns:
        ``t`` (n,), ``acc`` (n, 3), ``quat`` (n, 4), ``rpm`` (n, 4), ``pos``
        (n, 3) and ``baro`` (n,) or None, float64, C-contiguous.

    Raises:
        TypeError: not a FlightLog. ValueError: a needed stream is missing
            (the message names the log's source and the stream).
    """
    if not hasattr(log, "t") or not hasattr(log, "resample"):
        raise TypeError(f"expected a snmnn.FlightLog, got {type(log).__name__}")
    out: dict[str, np.ndarray | None] = {}
    for name in ("t", "acc", "quat", "rpm", "pos"):
        value = getattr(log, name, None)
        if value is None:
            raise ValueError(f"{_where(log)}: stream {name!r} is missing; the odometry filter needs t, acc "
                             "(the IMU), quat, rpm and pos")
        out[name] = np.ascontiguousarray(value, dtype=np.float64)
    baro = getattr(log, "baro_alt", None)
    out["baro"] = None if baro is None else np.ascontiguousarray(baro, dtype=np.float64)
    return out


def rotor_terms(rpm: np.ndarray, omega_max: float, omega_ref: float, drag_model: str
                ) -> tuple[np.ndarray, np.ndarray]:
    """(S, r): summed squared normalised rotor speeds and the rotor factor, (n,) each."""
    w = np.asarray(rpm, dtype=np.float64)
    s = np.sum((w / omega_max) ** 2, axis=1)
    r = np.mean(w, axis=1) / omega_ref if drag_model == "rotor" else np.ones(w.shape[0])
    return s, r


def white_std(residuals: Sequence[np.ndarray], dts: Sequence[float], block_s: float = 4.0,
              demean: bool = True) -> float:
    """White-noise std per sample with the low-frequency power of correlated residuals.

    For blocks of T seconds (L = T / dt samples), L * var(block means)
    estimates the power spectral density at zero frequency over dt, which is
    the variance per sample a filter fusing every sample as white noise must
    be told. Blocks of 1 s, 2 s, 4 s ... up to ``block_s`` are tried and the
    largest value is taken (it grows with T until T passes the residual's
    correlation time).

    Args:
        residuals: one (n_i,) residual series per flight.
        dts: sample interval of each flight, s.
        block_s: the longest block, s (>= 1 s to try more than one length).
        demean: remove each flight's mean first (for a residual whose
            per-flight offset a filter state absorbs); False keeps it in the
            low-frequency power (an error the filter cannot absorb).

    Returns:
        The std; the plain standard deviation when no flight has two blocks of 1 s.
    """
    best = -1.0
    t_block = min(1.0, block_s)
    while t_block <= block_s * (1 + 1e-9):
        num, den = 0.0, 0
        for r, dt in zip(residuals, dts):
            r = np.asarray(r, dtype=np.float64)
            n = max(1, round(t_block / dt))
            nb = r.shape[0] // n
            if nb < 2:
                continue
            means = r[: nb * n].reshape(nb, n).mean(axis=1)
            if demean:
                means = means - means.mean()
            num += n * float(np.sum(means * means))
            den += nb - 1 if demean else nb
        if den >= 4:
            best = max(best, num / den)
        t_block *= 2.0
    if best < 0:
        allr = np.concatenate([np.asarray(r, dtype=np.float64) - (np.mean(r) if demean else 0.0)
                               for r in residuals])
        return float(np.sqrt(np.mean(allr * allr)))
    return float(np.sqrt(best))


@dataclass
class DynamicsFit:
    """What :func:`fit_dynamics` found.

    Attributes:
        model: the filter model dict (the keys of ``snmnn._core.Odometry``'s
            ``model``), noise included.
        bias: (3,) accelerometer bias b, body m/s^2 (the prior mean).
        offset: (2,) world acceleration offset d, m/s^2 (the prior mean).
        bias_spread: (3,) standard deviation of per-flight b (0 with one flight).
        offset_spread: (2,) the same for d.
        residual_std: raw (per-sample) residual stds of drag x, drag y, thrust, m/s^2.
        n_samples: native samples used.
        extra: ``wind``: the (n_flights, 2) constant wind fitted per flight
            (zeros without ``wind``), m/s; with ``wind``, ``wind_mean`` (2,)
            m/s, ``wind_std`` (the stationary std, m/s) and ``wind_tau`` (s) of
            the wind series; ``velocity_prior`` (3,) m/s sqrt(s).
    """

    model: dict[str, Any]
    bias: np.ndarray
    offset: np.ndarray
    bias_spread: np.ndarray
    offset_spread: np.ndarray
    residual_std: np.ndarray
    n_samples: int
    extra: dict[str, Any] = field(default_factory=dict)


def _lstsq(a: np.ndarray, b: np.ndarray, what: str) -> np.ndarray:
    # lstsq's rank (rcond=None) uses matrix_rank's tolerance, sigma_max max(M, N) eps: one SVD, not two
    rank = 0
    if a.shape[0] >= a.shape[1]:
        coef, _, rank, _ = np.linalg.lstsq(a, b, rcond=None)
    if rank < a.shape[1]:
        raise ValueError(f"odometry fit: degenerate {what} regression (too few samples or no motion)")
    return np.asarray(coef)


def _wind_series(flight: dict[str, Any], fb: np.ndarray, r: np.ndarray, k: tuple[float, float],
                 o: tuple[float, float]) -> np.ndarray:
    """(n, 2) world horizontal wind implied by the drag residual of one flight: per sample the
    2 x 2 solve of k_j r (R^T [w; 0])_j = f_j - b_j + k_j r u_j - o_j (j = x, y)."""
    rot, u = flight["rot"], flight["u"]
    e = np.column_stack([(fb[:, j] + k[j] * r * u[:, j] - o[j]) / (k[j] * r) for j in (0, 1)])
    a = np.transpose(rot[:, :2, :2], (0, 2, 1))  # rows j: R[0, j], R[1, j]
    det = a[:, 0, 0] * a[:, 1, 1] - a[:, 0, 1] * a[:, 1, 0]
    det = np.where(np.abs(det) < 0.25, np.nan, det)  # tilted past ~60 deg: no horizontal solve
    wx = (a[:, 1, 1] * e[:, 0] - a[:, 0, 1] * e[:, 1]) / det
    wy = (a[:, 0, 0] * e[:, 1] - a[:, 1, 0] * e[:, 0]) / det
    return np.column_stack([wx, wy])


def _averages_at(x: np.ndarray, alpha: float, idx: Sequence[int]) -> np.ndarray:
    """a_j = a_{j-1} + alpha (x_j - a_{j-1}) from a_0 = x_0, at the increasing indices ``idx``."""
    out = np.empty(len(idx))
    a, last = float(x[0]), 0
    for w, j in enumerate(idx):
        if j > last:
            seg = x[last + 1 : j + 1]
            decay = (1.0 - alpha) ** np.arange(seg.shape[0] - 1, -1, -1)
            a = (1.0 - alpha) ** seg.shape[0] * a + alpha * float(decay @ seg)
            last = j
        out[w] = a
    return out


def reverting_prior(flights: Sequence[dict[str, Any]], tau: float, block_s: float, window_s: float
                    ) -> list[float]:
    """The velocity prior's std per world axis (m/s sqrt(s)) for reversion time ``tau``.

    Its pseudo-measurement is 0 = v + (p - a) / tau with white noise, a the
    average of the fixes over the last tau, frozen when they stop. On
    windows of ``window_s`` tiled over each training flight, a = the true
    positions' exponential average over tau up to the window's start; the
    residual's low-frequency power (:func:`white_std`, each window's mean
    kept in) is the std.
    """
    out = []
    for axis in range(3):
        series, dts = [], []
        for f in flights:
            n = max(2, round(window_s / f["dt"]))
            v, p = f["v"][:, axis], f["p"][:, axis]
            starts = list(range(0, v.shape[0], n))
            anchors = _averages_at(p, 1.0 - float(np.exp(-f["dt"] / tau)), starts) if np.isfinite(tau) else None
            for w, j0 in enumerate(starts):
                r = v[j0 : j0 + n].copy()
                if anchors is not None:
                    r += (p[j0 : j0 + n] - anchors[w]) / tau
                series.append(r)
                dts.append(f["dt"])
        out.append(float(white_std(series, dts, block_s, demean=False) * np.sqrt(np.median(dts))))
    return out


def fit_dynamics(logs: Sequence[FlightLog], *, drag_model: str = "linear", tilt: bool = True,
                 wind: bool = False, thrust_kz: bool = True, thrust_kh: bool = True,
                 smooth_s: float = 0.1, block_s: float = 4.0, wind_smooth_s: float = 0.5,
                 wind_block_s: float = 16.0, prior_taus: Sequence[float] = (),
                 prior_window_s: float = 10.0) -> DynamicsFit:
    """Fits the rotor-dynamics model and its noise on training flights (module docstring).

    Args:
        logs: training FlightLogs with acc, quat, rpm and pos at their native rate.
        drag_model: ``"linear"`` or ``"rotor"``.
        tilt: fit the world acceleration offset d (else d = 0).
        wind: fit a constant horizontal wind per flight as a nuisance (the drag
            and the inflow act on the air-relative velocity); its values are
            not kept (the filter estimates the wind of each flight).
        thrust_kz, thrust_kh: fit the inflow and horizontal-speed thrust terms (else 0).
        smooth_s: width of the moving average on the training velocity, s.
        block_s: longest block of :func:`white_std`, s.
        wind_smooth_s: width of the moving average on the wind series, s.
        wind_block_s: longest block of the wind's low-frequency power, s.
        prior_taus: reversion times of the velocity prior to fit its std for
            (:func:`reverting_prior`; ``extra["velocity_prior_by_tau"]``).
        prior_window_s: the outage windows of that fit, s.

    Returns:
        A :class:`DynamicsFit`.

    Raises:
        ValueError: no logs, a missing stream, rotor speeds normalised by
            different omega_max, or a degenerate regression.
    """
    logs = list(logs)
    if not logs:
        raise ValueError("odometry fit: need at least one training flight")
    if drag_model not in ("linear", "rotor"):
        raise ValueError(f"drag_model: expected 'linear' or 'rotor', got {drag_model!r}")
    flights = []
    for log in logs:
        s = native_streams(log)
        t = s["t"]
        assert t is not None
        dt = float(np.median(np.diff(t)))
        n_smooth = max(1, round(smooth_s / dt))
        v = smooth(velocity(log), n_smooth)
        a = np.gradient(v, t, axis=0)
        rot = rotation_matrices(s["quat"])  # type: ignore[arg-type]
        flights.append({"t": t, "dt": dt, "acc": s["acc"], "rpm": s["rpm"], "rot": rot, "v": v, "a": a,
                        "p": s["pos"],
                        "u": np.einsum("nji,nj->ni", rot, v)})
    omega_max = float(getattr(logs[0], "omega_max", 1.0))
    omega_ref = float(np.mean(np.concatenate([np.mean(f["rpm"], axis=1) for f in flights])))
    if not omega_ref > 0:
        raise ValueError("odometry fit: the training flights' rotor speeds are all zero")

    # 1. accelerometer bias (body) and world offset: R f - g e_z - a = R b + [d; 0]
    def imu_design(f: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        n = f["t"].shape[0]
        res = np.einsum("nij,nj->ni", f["rot"], f["acc"]) - f["a"]
        res[:, 2] -= GRAVITY
        cols = [f["rot"].reshape(3 * n, 3)]
        if tilt:
            cols.append(np.tile(np.eye(3)[:, :2], (n, 1)))
        return np.hstack(cols), res.reshape(-1)

    designs = [imu_design(f) for f in flights]
    coef = _lstsq(np.vstack([d[0] for d in designs]), np.concatenate([d[1] for d in designs]), "bias")
    bias = coef[:3]
    offset = coef[3:5] if tilt else np.zeros(2)
    per = np.array([_lstsq(a, b, "bias") for a, b in designs])
    multi = len(flights) > 1
    bias_spread = np.std(per[:, :3], axis=0, ddof=1) if multi else np.zeros(3)
    offset_spread = np.std(per[:, 3:5], axis=0, ddof=1) if multi and tilt else np.zeros(2)
    imu_res = [(a @ c - b).reshape(-1, 3) for (a, b), c in zip(designs, per)]
    dts = [f["dt"] for f in flights]
    acc_white = np.array([white_std([r[:, j] for r in imu_res], dts, block_s) for j in range(3)])
    dt_all = float(np.median(np.concatenate([np.diff(f["t"]) for f in flights])))
    acc_density = [float(v) for v in acc_white * np.sqrt(dt_all)]

    # 2. drag, 3. thrust
    # with wind, -k r R^T (v - w) = -k r u + r (R^T w) k: per flight, two nuisance
    # columns r R[0, j], r R[1, j] per axis carry k w (zero blocks in other flights)
    n_nuis = 2 * len(flights) if wind else 0
    rows: dict[int, list[np.ndarray]] = {0: [], 1: [], 2: []}
    rhs: dict[int, list[np.ndarray]] = {0: [], 1: [], 2: []}
    for i, f in enumerate(flights):
        s_sum, r = rotor_terms(f["rpm"], omega_max, omega_ref, drag_model)
        u, fb, rot = f["u"], f["acc"] - bias, f["rot"]
        one = np.ones_like(s_sum)

        def nuisance(j: int, r: np.ndarray = r, rot: np.ndarray = rot, i: int = i) -> np.ndarray:
            out = np.zeros((r.shape[0], n_nuis))
            if wind:
                out[:, 2 * i] = r * rot[:, 0, j]
                out[:, 2 * i + 1] = r * rot[:, 1, j]
            return out

        for j in (0, 1):
            rows[j].append(np.column_stack([-r * u[:, j], one, nuisance(j)]))
            rhs[j].append(fb[:, j])
        cols = [s_sum]
        if thrust_kz:
            cols.append(r * u[:, 2])
        if thrust_kh:
            cols.append(u[:, 0] ** 2 + u[:, 1] ** 2)
        rows[2].append(np.column_stack(cols + [one] + ([nuisance(2)] if thrust_kz else [])))
        rhs[2].append(fb[:, 2])
    coefs = {j: _lstsq(np.vstack(rows[j]), np.concatenate(rhs[j]), ("drag x", "drag y", "thrust")[j])
             for j in (0, 1, 2)}
    resid = {j: [a @ coefs[j] - b for a, b in zip(rows[j], rhs[j])] for j in (0, 1, 2)}
    n_thrust = 1 + int(thrust_kz) + int(thrust_kh) + 1  # c, k_z, k_h, o_z
    # each flight's mean residual stays in (demean=False): a new flight's model offset is not known
    # in advance and the few seconds of fixes before an outage do not pin it down
    white = [white_std(resid[j], dts, block_s, demean=False) for j in (0, 1, 2)]
    winds = np.zeros((len(flights), 2))
    if wind:
        # each drag axis j carries k_j w per flight: the wind is their mean over axes
        kw = np.stack([coefs[j][2:].reshape(-1, 2) / coefs[j][0] for j in (0, 1)])
        winds = np.mean(kw, axis=0)
    raw = np.array([float(np.std(np.concatenate(resid[j]))) for j in (0, 1, 2)])
    extra: dict[str, Any] = {}
    if wind:
        series, drag_left = [], {0: [], 1: []}  # type: ignore[var-annotated]
        for f in flights:
            _, r = rotor_terms(f["rpm"], omega_max, omega_ref, drag_model)
            fb = f["acc"] - bias
            k = (float(coefs[0][0]), float(coefs[1][0]))
            o = (float(coefs[0][1]), float(coefs[1][1]))
            w = _wind_series(f, fb, r, k, o)
            w = np.where(np.isfinite(w), w, np.nanmean(w, axis=0))
            w = smooth(w, max(1, round(wind_smooth_s / f["dt"])))
            series.append(w)
            wb = np.einsum("nji,nj->ni", f["rot"][:, :2, :], w)  # R^T [w; 0]
            for j in (0, 1):
                drag_left[j].append(fb[:, j] - (-k[j] * r * (f["u"][:, j] - wb[:, j]) + o[j]))
        allw = np.concatenate(series)
        w_mean = np.mean(allw, axis=0)
        var = float(np.mean((allw - w_mean) ** 2))
        power = float(np.mean([white_std([w[:, a] - w_mean[a] for w in series], dts, wind_block_s,
                                         demean=False) ** 2 * dt_all for a in (0, 1)]))
        tau = power / (2.0 * var) if var > 0 else float("inf")
        extra.update(wind_mean=[float(v) for v in w_mean], wind_std=float(np.sqrt(var)),
                     wind_tau=float(tau), drag_left=[float(np.std(np.concatenate(drag_left[j]))) for j in (0, 1)])
    vel_prior = [float(white_std([f["v"][:, a] for f in flights], dts, block_s, demean=False)
                       * np.sqrt(f_dt)) for a, f_dt in zip(range(3), [dt_all] * 3)]
    extra["velocity_prior"] = vel_prior
    extra["velocity_prior_by_tau"] = {f"{tau:g}": reverting_prior(flights, tau, block_s, prior_window_s)
                                      for tau in prior_taus if np.isfinite(tau)}
    c = coefs[2]
    kz = float(c[1]) if thrust_kz else 0.0
    kh = float(c[1 + int(thrust_kz)]) if thrust_kh else 0.0
    baro_std = None
    if all(getattr(log, "baro_alt", None) is not None for log in logs):
        baro_res = []
        for log, f in zip(logs, flights):
            r = np.asarray(log.baro_alt, dtype=np.float64) - np.asarray(log.pos, dtype=np.float64)[:, 2]
            baro_res.append(r - np.mean(r))
        baro_std = white_std(baro_res, dts, block_s)
    model: dict[str, Any] = {
        "omega_max": omega_max,
        "omega_ref": omega_ref,
        "drag_model": drag_model,
        "drag_k": [float(coefs[0][0]), float(coefs[1][0])],
        "thrust_c": float(c[0]),
        "thrust_kz": kz,
        "thrust_kh": kh,
        "offsets": [float(coefs[0][1]), float(coefs[1][1]), float(c[n_thrust - 1])],
        "noise": {"acc": acc_density, "drag": [white[0], white[1]], "thrust": white[2]},
    }
    if baro_std is not None and baro_std > 0:
        model["noise"]["baro"] = float(baro_std)
    return DynamicsFit(model=model, bias=np.asarray(bias, dtype=np.float64),
                       offset=np.asarray(offset, dtype=np.float64), bias_spread=bias_spread,
                       offset_spread=offset_spread, residual_std=raw,
                       n_samples=int(sum(f["t"].shape[0] for f in flights)),
                       extra={"wind": winds.tolist(), **extra})
