"""The FlightLog: every stream of one flight on one time base, in SI units.

Frames and units (SPEC §6):

* world frame ENU (x east, y north, z up), metres; body frame FLU (x forward,
  y left, z up); NED sources are converted by the loaders;
* ``quat`` is the attitude quaternion (w, x, y, z) rotating body vectors into
  the world frame, unit norm, sign normalised so that consecutive samples are
  on the same hemisphere;
* ``t`` is in seconds. **Every loader starts it at 0 at the log's first
  sample**; ``meta["t0"]`` is where that sample lies on the source's own clock
  (s) and ``meta["t0_clock"]`` names that clock (e.g. "s since the vehicle
  booted (TimeUS)"), so ``meta["t0"] + t`` is the source's time. ``slice``
  keeps the parent's times (a slice starts where it was cut);
* ``rpm`` is rotor speed in revolutions per minute, one column per motor,
  motors 1-4 in the autopilot's own numbering (ArduPilot and PX4 quad X:
  front-right, rear-left, front-left, rear-right; Crazyflie: M1..M4 as its
  firmware numbers them);
  ``meta["rpm_channels"]`` names the source field of each column.
  ``omega_max`` (rev/min) is the speed used to normalise it;
* ``acc`` is the accelerometer's specific force (m/s^2, body frame, about
  +9.81 on z at rest), ``gyro`` the body rates (rad/s), ``baro_alt`` the
  barometric altitude (m, any constant offset), ``mag`` the magnetic field
  (gauss, body frame), ``gps_lla`` the GNSS fix (lat deg, lon deg, height m),
  ``vel`` the true velocity (m/s, ENU) when the source knows it;
* ``extra`` holds further named per-sample arrays ((N,) or (N, k) float64),
  e.g. a vehicle's own onboard estimate; they follow ``resample`` and
  ``slice`` and are written by ``to_csv``.

Operations: :meth:`FlightLog.resample` (linear interpolation, slerp for the
quaternion, no extrapolation), :meth:`FlightLog.slice`, :meth:`FlightLog.to_csv`
(the paper's 12-column layout, read back by :func:`snmnn.logs.csvlog.read_csv`)
and :func:`split_flights` (train/test by whole flights).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from snmnn.frames import continuous_quat, slerp
from snmnn.logs.csvformat import write_csv
from snmnn.logs.errors import LogError

__all__ = ["FlightLog", "LogError", "interp_linear", "split_flights"]


#: Optional streams and their per-sample shape (``()`` for a scalar).
OPTIONAL_STREAMS: dict[str, tuple[int, ...]] = {
    "acc": (3,),
    "gyro": (3,),
    "baro_alt": (),
    "mag": (3,),
    "gps_lla": (3,),
    "vel": (3,),
}
REQUIRED_STREAMS: dict[str, tuple[int, ...]] = {"rpm": (4,), "pos": (3,), "quat": (4,)}
RPM_SOURCES = ("measured", "commanded")
# The largest log `resample` builds: a rate that would need more memory than this is
# refused before anything is allocated (a 2 h flight at 1 kHz with every stream
# takes about 1.5 GiB).
RESAMPLE_MAX_BYTES = 4 * 2**30


def _as_stream(name: str, value: Any, n: int | None, tail: tuple[int, ...], where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise LogError(f"{where}{name}: not a numeric array ({exc})") from None
    expected = ((n if n is not None else "N"),) + tail
    if arr.ndim != 1 + len(tail) or arr.shape[1:] != tail or (n is not None and arr.shape[0] != n):
        raise LogError(f"{where}{name}: expected shape {expected}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr).reshape(arr.shape[0], -1).all(axis=1)))
        raise LogError(f"{where}{name}: {bad} sample(s) are NaN or infinite")
    return np.ascontiguousarray(arr)


@dataclass(eq=False)
class FlightLog:
    """One flight, every stream sampled on the common clock ``t``.

    Args:
        t: (N,) float64 seconds, strictly increasing.
        rpm: (N, 4) rotor speeds, rev/min.
        pos: (N, 3) ground-truth position, ENU metres (mocap / RTK).
        quat: (N, 4) attitude quaternion (w, x, y, z), body (FLU) -> world (ENU).
        acc, gyro, baro_alt, mag, gps_lla, vel: optional streams (see module doc).
        extra: further named (N,) or (N, k) streams (see module doc).
        origin: (lat0 deg, lon0 deg, h0 m) of the ENU frame, or None if unknown.
        omega_max: rotor speed (rev/min) used to normalise ``rpm``.
        rpm_source: "measured" (ESC / rpm sensor) or "commanded" (outputs).
        meta: free-form description: ``source`` file, ``format``, ``vehicle``,
            native ``rates`` (Hz), ``t0`` / ``t0_clock`` (the time origin, see
            the module doc), ``rpm_channels``.

    Raises:
        LogError: a stream has the wrong shape, is not finite, or time is not
            strictly increasing.
    """

    t: np.ndarray
    rpm: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    acc: np.ndarray | None = None
    gyro: np.ndarray | None = None
    baro_alt: np.ndarray | None = None
    mag: np.ndarray | None = None
    gps_lla: np.ndarray | None = None
    vel: np.ndarray | None = None
    origin: tuple[float, float, float] | None = None
    omega_max: float = 1.0
    rpm_source: str = "measured"
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        src = self.meta.get("source") if isinstance(self.meta, dict) else None
        where = f"{src}: " if src else ""
        self.t = _as_stream("t", self.t, None, (), where)
        n = self.t.shape[0]
        if n < 2:
            raise LogError(f"{where}t: a flight needs at least 2 samples, got {n}")
        dt = np.diff(self.t)
        if np.any(dt <= 0):
            i = int(np.argmax(dt <= 0))
            raise LogError(
                f"{where}t: timestamps must be strictly increasing; "
                f"t[{i}]={self.t[i]!r} is followed by t[{i + 1}]={self.t[i + 1]!r}"
            )
        for name, tail in REQUIRED_STREAMS.items():
            setattr(self, name, _as_stream(name, getattr(self, name), n, tail, where))
        for name, tail in OPTIONAL_STREAMS.items():
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, _as_stream(name, value, n, tail, where))
        norms = np.linalg.norm(self.quat, axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-3):
            i = int(np.argmax(np.abs(norms - 1.0)))
            raise LogError(f"{where}quat: sample {i} has norm {norms[i]:.6f}, expected unit quaternions")
        if np.any(np.abs(norms - 1.0) > 1e-12):  # idempotent: unit inputs are kept bit for bit
            self.quat = self.quat / norms[:, None]
        # q and -q are the same rotation: keep consecutive samples on one hemisphere.
        self.quat = continuous_quat(self.quat, positive_start=False)
        if np.any(self.rpm < 0):
            raise LogError(f"{where}rpm: rotor speeds must be >= 0 rev/min")
        if not (np.isfinite(self.omega_max) and self.omega_max > 0):
            raise LogError(f"{where}omega_max: must be a positive finite rev/min, got {self.omega_max!r}")
        self.omega_max = float(self.omega_max)
        if self.rpm_source not in RPM_SOURCES:
            raise LogError(f"{where}rpm_source: must be one of {RPM_SOURCES}, got {self.rpm_source!r}")
        if self.origin is not None:
            origin = tuple(float(v) for v in self.origin)
            if len(origin) != 3 or not all(np.isfinite(origin)) or abs(origin[0]) > 90:
                raise LogError(f"{where}origin: expected (lat0 deg, lon0 deg, h0 m), got {self.origin!r}")
            self.origin = origin  # type: ignore[assignment]
        if not isinstance(self.meta, dict):
            raise LogError(f"{where}meta: expected a dict, got {type(self.meta).__name__}")
        if not isinstance(self.extra, dict):
            raise LogError(f"{where}extra: expected a dict of arrays, got {type(self.extra).__name__}")
        checked: dict[str, np.ndarray] = {}
        for name, value in self.extra.items():
            if not isinstance(name, str) or not name.isidentifier():
                raise LogError(f"{where}extra: stream names must be identifiers, got {name!r}")
            if name in REQUIRED_STREAMS or name in OPTIONAL_STREAMS or name == "t":
                raise LogError(f"{where}extra[{name!r}]: clashes with a FlightLog stream")
            arr = np.asarray(value)
            tail = arr.shape[1:2] if arr.ndim == 2 else ()
            if arr.ndim not in (1, 2):
                raise LogError(f"{where}extra[{name!r}]: expected shape (N,) or (N, k), got {arr.shape}")
            checked[name] = _as_stream(f"extra[{name!r}]", arr, n, tail, where)
        self.extra = checked

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """Time span t[-1] - t[0] in seconds."""
        return float(self.t[-1] - self.t[0])

    @property
    def rate_hz(self) -> float:
        """Mean sample rate in Hz."""
        return (len(self) - 1) / self.duration

    @property
    def rpm_norm(self) -> np.ndarray:
        """(N, 4) rotor speeds normalised by ``omega_max``."""
        return self.rpm / self.omega_max

    def streams(self) -> list[str]:
        """Names of the streams present, required first (``extra`` not included)."""
        present = [n for n in OPTIONAL_STREAMS if getattr(self, n) is not None]
        return list(REQUIRED_STREAMS) + present

    def _where(self) -> str:
        src = self.meta.get("source")
        return f"{src}: " if src else ""

    def _select(self, idx: np.ndarray | slice) -> dict[str, Any]:
        out: dict[str, Any] = {"t": self.t[idx]}
        for name in list(REQUIRED_STREAMS) + list(OPTIONAL_STREAMS):
            value = getattr(self, name)
            out[name] = None if value is None else value[idx]
        out["extra"] = {k: v[idx] for k, v in self.extra.items()}
        return out

    def slice(self, t0: float, t1: float) -> FlightLog:
        """The samples with ``t0 <= t <= t1`` (seconds, log time), as a new log.

        Args:
            t0: first time kept, s (inclusive).
            t1: last time kept, s (inclusive).

        Raises:
            LogError: the window holds fewer than 2 samples or t0 > t1.
        """
        if not (np.isfinite(t0) and np.isfinite(t1)) or t0 > t1:
            raise LogError(f"{self._where()}slice: need finite t0 <= t1, got ({t0!r}, {t1!r})")
        i0 = int(np.searchsorted(self.t, t0, side="left"))
        i1 = int(np.searchsorted(self.t, t1, side="right"))
        if i1 - i0 < 2:
            raise LogError(
                f"{self._where()}slice: [{t0}, {t1}] s holds {max(i1 - i0, 0)} sample(s); "
                f"the log spans [{self.t[0]}, {self.t[-1]}] s"
            )
        return replace(self, **self._select(slice(i0, i1)), meta=dict(self.meta))

    def resample(self, hz: float) -> FlightLog:
        """Every stream on a uniform clock at ``hz``, as a new log.

        The clock is ``t[0] + k / hz`` for every k with the time not past
        ``t[-1]`` (no extrapolation). Vectors and scalars are interpolated
        linearly (``gps_lla`` too, which is exact to well below a millimetre over
        one sample interval), the quaternion by slerp.

        Args:
            hz: the new rate, Hz (> 0).

        Raises:
            LogError: ``hz`` is not positive and finite, yields < 2 samples, or
                would make a log larger than ``RESAMPLE_MAX_BYTES``.
        """
        if not (isinstance(hz, int | float | np.floating | np.integer) and np.isfinite(hz) and hz > 0):
            raise LogError(f"{self._where()}rate_hz: must be a positive finite number, got {hz!r}")
        n = int(np.floor(self.duration * hz * (1 + 1e-12))) + 1
        if n < 2:
            raise LogError(f"{self._where()}rate_hz: {hz} Hz gives fewer than 2 samples over "
                           f"{self.duration:.6g} s")
        columns = 1 + sum(int(np.prod(v.shape[1:], dtype=np.int64))
                          for v in [self.rpm, self.pos, self.quat,
                                    *(getattr(self, k) for k in OPTIONAL_STREAMS),
                                    *self.extra.values()] if v is not None)
        if n * columns * 8 > RESAMPLE_MAX_BYTES:
            raise LogError(f"{self._where()}rate_hz: {hz:g} Hz over {self.duration:.6g} s is "
                           f"{n:,} samples of {columns} columns ({n * columns * 8 / 2**30:.3g} GiB), "
                           f"more than the {RESAMPLE_MAX_BYTES / 2**30:g} GiB a resampled log may "
                           f"take; use a lower rate (the log's own rate is about "
                           f"{(len(self.t) - 1) / max(self.duration, 1e-300):.4g} Hz)")
        t = self.t[0] + np.arange(n) / float(hz)
        t = np.minimum(t, self.t[-1])  # guard the last sample against rounding past the end
        fields: dict[str, Any] = {"t": t}
        for name in ["rpm", "pos"] + list(OPTIONAL_STREAMS):
            value = getattr(self, name)
            fields[name] = None if value is None else interp_linear(self.t, value, t)
        fields["quat"] = slerp(self.t, self.quat, t)
        fields["extra"] = {k: interp_linear(self.t, v, t) for k, v in self.extra.items()}
        meta = dict(self.meta)
        meta["resampled_hz"] = float(hz)
        return replace(self, **fields, meta=meta)

    def to_csv(self, path: str | os.PathLike[str], *, extra: bool | Sequence[str] = True) -> None:
        """Write the paper's 12-column layout plus named extra columns.

        Columns: ``t, w1, w2, w3, w4, x, y, z, qw, qx, qy, qz`` (w = rpm /
        omega_max), then, with ``extra=True``, every optional stream present and
        every ``extra`` array (or only the names listed). See
        :mod:`snmnn.logs.csvformat` for the layout; floats are written with 17
        significant digits so that :func:`snmnn.load_log` reads them back
        exactly.

        Args:
            path: output file.
            extra: True for every optional and extra stream, False for the 12
                paper columns only, or a list of stream names.
        """
        write_csv(self, path, extra=extra)


def interp_linear(t: np.ndarray, values: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    """Linear interpolation of (N,) or (N, k) samples onto ``t_new``.

    Args:
        t: (N,) strictly increasing sample times, s.
        values: (N,) or (N, k) samples.
        t_new: (M,) times inside [t[0], t[-1]], s.

    Returns:
        (M,) or (M, k) float64.

    Raises:
        LogError: a requested time lies outside the samples' span.
    """
    t_new = np.asarray(t_new, dtype=np.float64)
    if t_new.size and (t_new[0] < t[0] or t_new[-1] > t[-1] or np.any(t_new < t[0]) or
                       np.any(t_new > t[-1])):
        raise LogError(f"interpolation: requested times [{t_new.min()}, {t_new.max()}] s leave the "
                       f"samples' span [{t[0]}, {t[-1]}] s (no extrapolation)")
    values = np.asarray(values, dtype=np.float64)
    i = np.clip(np.searchsorted(t, t_new, side="right") - 1, 0, t.size - 2)
    w = (t_new - t[i]) / (t[i + 1] - t[i])
    exact = t_new == t[i + 1]
    if values.ndim == 1:
        out = values[i] + w * (values[i + 1] - values[i])
        out[exact] = values[i + 1][exact]
        on = t_new == t[i]
        out[on] = values[i][on]
        return out
    out = values[i] + w[:, None] * (values[i + 1] - values[i])
    out[exact] = values[i + 1][exact]
    on = t_new == t[i]
    out[on] = values[i][on]
    return out


def split_flights(
    logs: Sequence[FlightLog], ratio: tuple[int, int] = (3, 2), seed: int = 0
) -> tuple[list[FlightLog], list[FlightLog]]:
    """Split whole flights into train and test sets (never within a flight).

    The flights are shuffled with ``numpy.random.default_rng(seed)``; the
    training set takes ``round(n * a / (a + b))`` of them, clamped so that
    each side has at least one flight.

    Args:
        logs: the flights (at least 2).
        ratio: (train, test) proportions, positive integers.
        seed: shuffle seed.

    Returns:
        (train, test) lists of FlightLog, each in shuffled order.

    Raises:
        LogError: fewer than 2 logs, or a non-positive ratio.
    """
    logs = list(logs)
    if len(logs) < 2:
        raise LogError(f"split_flights: need at least 2 flights to split, got {len(logs)}")
    if not all(isinstance(log, FlightLog) for log in logs):
        raise LogError("split_flights: every item must be a FlightLog")
    if len(ratio) != 2 or not all(np.isfinite(r) and r > 0 for r in ratio):
        raise LogError(f"split_flights: ratio must be two positive numbers, got {ratio!r}")
    n = len(logs)
    n_train = int(np.clip(round(n * ratio[0] / (ratio[0] + ratio[1])), 1, n - 1))
    order = np.random.default_rng(seed).permutation(n)
    return [logs[i] for i in order[:n_train]], [logs[i] for i in order[n_train:]]
