"""The FlightLog: every stream of one flight on one time base, in SI units.

Frames and units (SPEC §6):

* world frame ENU (x east, y north, z up), metres; body frame FLU (x forward,
  y left, z up); NED sources are converted by the loaders;
* ``quat`` is the attitude quaternion (w, x, y, z) rotating body vectors into
  the world frame, unit norm, sign normalised so that consecutive samples are
  on the same hemisphere;
* ``rpm`` is rotor speed in revolutions per minute; ``omega_max`` (rev/min)
  is the speed used to normalise it;
* ``acc`` is the accelerometer's specific force (m/s^2, body frame, about
  +9.81 on z at rest), ``gyro`` the body rates (rad/s), ``baro_alt`` the
  barometric altitude (m, any constant offset), ``mag`` the magnetic field
  (gauss, body frame), ``gps_lla`` the GNSS fix (lat deg, lon deg, height m),
  ``vel`` the true velocity (m/s, ENU) when the source knows it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["FlightLog", "LogError"]


class LogError(ValueError):
    """A flight log is missing, unreadable, corrupt or inconsistent.

    The message names the file (when there is one) and the stream or field.
    """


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
        origin: (lat0 deg, lon0 deg, h0 m) of the ENU frame, or None if unknown.
        omega_max: rotor speed (rev/min) used to normalise ``rpm``.
        rpm_source: "measured" (ESC / rpm sensor) or "commanded" (outputs).
        meta: free-form description: ``source`` file, ``vehicle``, native ``rates``.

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
        self.quat = self.quat / norms[:, None]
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
        """Names of the streams present, required first."""
        present = [n for n in OPTIONAL_STREAMS if getattr(self, n) is not None]
        return list(REQUIRED_STREAMS) + present
