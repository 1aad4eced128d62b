"""``LiveEstimator``: the estimator run on a stream of decoded MAVLink messages.

No sockets here: feed it messages (pymavlink message objects, or the typed
``on_*`` methods) with their receive time, get :class:`Fix` objects back.
:mod:`snmnn.live.link` wraps it in a pymavlink connection.

Samples. The network runs on a uniform clock at the estimator's ``rate_hz``
in the vehicle's time (``time_boot_ms`` / ``time_usec``), anchored at the
first ATTITUDE_QUATERNION received after a rotor speed: t_k = t_0 + k /
rate_hz. Each attitude message is paired with the latest rotor speeds
received before it (ESC_TELEMETRY_1_TO_4 carries no timestamp); sample k is
computed as soon as an attitude message at or after t_k arrives, with the
attitude slerped and the rotor speeds interpolated linearly between the two
attitude messages that bracket t_k. This is how :meth:`snmnn.FlightLog.resample`
treats a telemetry log read by :func:`snmnn.read_tlog`, so a recorded flight
replayed here gives the samples ``Estimator.predict`` sees (tested).

Previous position. Sample k is fed the position at t_{k-1}: while the
vehicle's own position is trusted, LOCAL_POSITION_NED (or GPS_RAW_INT through
the origin, ``position="gps"``) interpolated at t_{k-1} (teacher forcing);
otherwise the network's own output at k-1 (dead reckoning, the outage mode).
A position sample is not trusted when its time falls inside an outage
(start, end]. An outage starts

* when GPS_RAW_INT reports fix_type < 3, eph > ``max_eph`` or
  h_acc > ``max_h_acc_m`` (the outage starts at the last good report's time),
* when GPS_RAW_INT has been received and then stops for ``gps_timeout_s``,
* or on request (:meth:`LiveEstimator.command_outage`),

and ends when GPS has been good for ``recover_s`` (vehicle time) and no
outage is requested. Without any GPS_RAW_INT (indoor motion capture) the
position stream alone is trusted.

Robustness (every drop is counted in :attr:`LiveEstimator.counters`):

* late, duplicated and out-of-order messages: an attitude or position
  message not newer than the last one of its stream is dropped (no reorder
  buffer: a late sample is lost, and the missing one is interpolated across);
* NaN / infinite fields, and quaternions far from unit norm: the message is
  dropped, never forwarded;
* a stream that stops: no attitude or no rotor speed for ``stale_s`` of
  receive time, no rotor speed over ``stale_messages`` attitude messages, or
  a gap of more than ``gap_s`` in the vehicle's attitude clock: no fix is
  sent, a warning is logged once, and the network restarts from zero memory at the next sample with a trusted position (in an outage,
  that means when GPS returns: a dead-reckoning chain with a hole in its
  inputs is not continued);
* a vehicle reboot (attitude clock steps back by more than 1 s): full reset;
* dead reckoning longer than ``max_outage_s``: no more fixes, logged once.

Accelerometer and barometer. Estimators that propagate the IMU (the
odometry filter) get, at each sample, the accelerometer of HIGHRES_IMU (else
SCALED_IMU) and the barometric altitude of HIGHRES_IMU.pressure_alt (else
SCALED_PRESSURE.press_abs through the standard atmosphere, as
:func:`snmnn.read_tlog` reads a log), each interpolated at the sample's time
(the last value held up to ``pos_hold_s``; no altitude when there is none).

Memory is bounded: fixed-size position, IMU and barometer buffers, a few
scalars per stream, integer counters.

Fix. The ENU estimate becomes a WGS-84 geodetic fix about the origin with
:func:`snmnn.geodesy.enu_to_geodetic` (exact ellipsoidal ENU, SPEC §5). The
origin is, in order: the ``origin`` argument, GPS_GLOBAL_ORIGIN (the frame of
LOCAL_POSITION_NED), HOME_POSITION, the first good GPS_RAW_INT. Its altitude
is taken as the height h0, so the altitude sent is the origin's altitude
(MSL, as GPS_GLOBAL_ORIGIN gives it) plus the up offset.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from snmnn import geodesy
from snmnn._core import TrainingError
from snmnn.contract import BaseEstimator
from snmnn.frames import frd_to_flu, ned_to_enu, quat_ned_frd_to_enu_flu, slerp
from snmnn.live.accuracy import AccuracyModel
from snmnn.logs._streams import pressure_to_altitude

__all__ = ["Fix", "LiveConfig", "LiveEstimator"]

log = logging.getLogger("snmnn.live")

_EPS_T = 1e-9  # s: a sample time within this of a message time is at that message
_REBOOT_S = 1.0
_UNIX_US = 1e15


@dataclass(frozen=True)
class Fix:
    """One position fix, ready to be sent as GPS_INPUT.

    Attributes:
        t: vehicle time of the sample, s since boot.
        k: sample index since the last (re)start of the network.
        enu: (3,) estimated position, ENU metres about the origin.
        lat, lon: WGS-84 degrees. alt: metres (origin altitude + up).
        h_acc, v_acc: stated accuracy, metres.
        dead_reckoning_s: time the network has been fed its own output, s
            (0 while teacher-forced).
        outage: True if the vehicle's own position was not trusted for this sample.
    """

    t: float
    k: int
    enu: np.ndarray
    lat: float
    lon: float
    alt: float
    h_acc: float
    v_acc: float
    dead_reckoning_s: float
    outage: bool


@dataclass
class LiveConfig:
    """Settings of :class:`LiveEstimator` (see the module docstring).

    Attributes:
        omega_max: rev/min the rotor speeds are divided by; must be the value
            the estimator's training flights were normalised with.
        origin: (lat0 deg, lon0 deg, h0 m) or None (taken from the stream).
        send_hz: fixes per second (the network runs at the estimator's rate).
        send: ``"always"`` (fixes while GPS is good too) or ``"outage"``.
        position: ``"local"`` (LOCAL_POSITION_NED) or ``"gps"`` (GPS_RAW_INT).
        max_eph: GPS_RAW_INT.eph (HDOP x 100) above which GPS is not trusted.
        max_h_acc_m: GPS_RAW_INT.h_acc (when reported) above which it is not.
        gps_timeout_s: GPS_RAW_INT silence (receive time) that starts an outage.
        recover_s: GPS must be good this long (vehicle time) to end an outage.
        stale_s: attitude / rotor speed silence (receive time) that stops fixes.
        stale_messages: attitude messages in a row without a rotor speed that
            stop fixes (a stop detected independently of the receive clock).
        gap_s: largest gap in the attitude clock bridged by interpolation.
        pos_hold_s: a position up to this old (vehicle time) is used as is.
        max_outage_s: dead reckoning after which no fix is sent.
        system_id: the vehicle's MAVLink system id, or None (the first system
            that sends ATTITUDE_QUATERNION).
        accuracy: the stated accuracy model.
    """

    omega_max: float
    origin: tuple[float, float, float] | None = None
    send_hz: float = 10.0
    send: str = "always"
    position: str = "local"
    max_eph: float = 200.0
    max_h_acc_m: float = 3.0
    gps_timeout_s: float = 1.0
    recover_s: float = 1.0
    stale_s: float = 0.25
    stale_messages: int = 25
    gap_s: float = 0.25
    pos_hold_s: float = 0.1
    max_outage_s: float = 60.0
    system_id: int | None = None
    accuracy: AccuracyModel = field(default_factory=AccuracyModel)

    def __post_init__(self) -> None:
        if not (isinstance(self.omega_max, (int, float)) and math.isfinite(self.omega_max)
                and self.omega_max > 0):
            raise ValueError(f"omega_max: must be a positive rev/min, got {self.omega_max!r}")
        if self.send not in ("always", "outage"):
            raise ValueError(f"send: expected 'always' or 'outage', got {self.send!r}")
        if self.position not in ("local", "gps"):
            raise ValueError(f"position: expected 'local' or 'gps', got {self.position!r}")
        for name in ("send_hz", "stale_s", "gap_s", "gps_timeout_s", "max_outage_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be positive, got {v!r}")
        for name in ("recover_s", "pos_hold_s", "max_eph", "max_h_acc_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be >= 0, got {v!r}")
        if self.origin is not None:
            _check_origin(self.origin, "origin")


def _check_origin(o: Any, name: str) -> tuple[float, float, float]:
    try:
        lat, lon, h = (float(v) for v in o)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected (lat deg, lon deg, alt m), got {o!r}") from None
    if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(h)
            and -90 <= lat <= 90 and -180 <= lon <= 180):
        raise ValueError(f"{name}: not a valid (lat, lon, alt): {o!r}")
    return lat, lon, h


def _finite(*vals: float) -> bool:
    return all(math.isfinite(v) for v in vals)


class _Once:
    """Logs a condition once when it starts and once when it ends."""

    def __init__(self) -> None:
        self.active: set[str] = set()

    def start(self, key: str, msg: str, level: int = logging.WARNING) -> None:
        if key not in self.active:
            self.active.add(key)
            log.log(level, msg)

    def end(self, key: str, msg: str) -> None:
        if key in self.active:
            self.active.discard(key)
            log.info(msg)


class LiveEstimator:
    """The live state machine: messages in, fixes out (no I/O).

    Args:
        estimator: a fitted :class:`snmnn.Estimator`.
        config: a :class:`LiveConfig`.

    Example:
        >>> live = LiveEstimator(est, LiveConfig(omega_max=24000.0))   # doctest: +SKIP
        >>> for msg in messages:                                        # doctest: +SKIP
        ...     for fix in live.on_message(msg, time.monotonic()):
        ...         send(fix)
    """

    def __init__(self, estimator: BaseEstimator, config: LiveConfig) -> None:
        if not isinstance(estimator, BaseEstimator):
            raise TypeError(f"estimator: expected a snmnn estimator, got {type(estimator).__name__}")
        estimator._check_fitted()
        self.est = estimator
        self.cfg = config
        self.rate_hz = float(estimator.rate_hz)
        self._dt = 1.0 / self.rate_hz
        self._stream = estimator.stream(config.omega_max)
        self.counters: dict[str, int] = {}
        self._once = _Once()
        self.origin: tuple[float, float, float] | None = config.origin
        self._origin_src = "argument" if config.origin is not None else None
        self._sysid = config.system_id
        self._pos: deque[tuple[float, np.ndarray, np.ndarray | None]] = deque(maxlen=64)
        # (t, accelerometer FLU, gyro FLU or None)
        self._imu: deque[tuple[float, np.ndarray, np.ndarray | None]] = deque(maxlen=64)
        self._imu_highres = False
        self._baro: deque[tuple[float, float]] = deque(maxlen=64)
        self._baro_highres = False
        self._outages: deque[list[float]] = deque(maxlen=8)  # [start, end] vehicle s, end inf = open
        self._commanded = False
        self._gps_seen = False
        self._gps_good_since: float | None = None
        self._gps_last_good_t: float = -math.inf
        self._gps_recv: float | None = None
        self._gps_t: float = -math.inf
        self._rpm: np.ndarray | None = None
        self._rpm_recv = -math.inf
        self._att_since_rpm = 0
        self._att_recv = -math.inf
        self._last_t: float = -math.inf  # latest vehicle time seen (attitude clock)
        self.last_fix: Fix | None = None
        self._restart()

    # -- bookkeeping ---------------------------------------------------------
    def _count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    def _restart(self) -> None:
        """Forget the sample clock and the network's memory (next attitude re-anchors)."""
        self._t0: float | None = None
        self._k = 0
        self._att: tuple[float, np.ndarray, np.ndarray] | None = None  # (t, q ENU/FLU, rpm)
        self._out_prev: np.ndarray | None = None
        self._own_steps = 0
        self._last_sent_t = -math.inf
        self._stream.reset()

    @property
    def state(self) -> str:
        """``"waiting"`` (no sample clock), ``"healthy"`` or ``"outage"``."""
        if self._t0 is None:
            return "waiting"
        return "outage" if self._denied(self._last_t) else "healthy"

    @property
    def commanded(self) -> bool:
        """True while an outage is requested (:meth:`command_outage`)."""
        return self._commanded

    @property
    def outage(self) -> bool:
        """True while the vehicle's own position is not trusted."""
        return self._denied(self._last_t)

    # -- outages ---------------------------------------------------------------
    def _denied(self, t: float) -> bool:
        return any(s < t <= e for s, e in self._outages)

    def _open_outage(self, start: float, why: str) -> None:
        if self._outages and math.isinf(self._outages[-1][1]):
            return
        self._outages.append([start, math.inf])
        self._count("outages")
        log.warning("outage from t=%.3f s (%s): dead reckoning on the network's own output", start, why)

    def _close_outage(self, end: float, why: str) -> None:
        if self._outages and math.isinf(self._outages[-1][1]):
            self._outages[-1][1] = end
            log.info("outage ended at t=%.3f s (%s): teacher-forced again", end, why)

    def command_outage(self, on: bool, t: float | None = None) -> None:
        """Starts or ends a requested outage.

        Args:
            on: True to deny the vehicle's own position, False to release it
                (GPS health still applies).
            t: vehicle time, s since boot, at which the outage starts / ends;
                default the latest attitude time received.
        """
        at = self._last_t if t is None else float(t)
        self._commanded = bool(on)
        if on:
            self._open_outage(at, "requested")
        elif self._gps_ok_now():
            self._close_outage(at, "request released")

    def _gps_ok_now(self) -> bool:
        return not self._gps_seen or self._gps_good_since is not None

    # -- messages --------------------------------------------------------------
    def on_message(self, msg: Any, now: float) -> list[Fix]:
        """Feeds one pymavlink message; returns the fixes it completes.

        Args:
            msg: a pymavlink message (``get_type()``, ``get_srcSystem()`` and fields).
            now: its receive time, seconds on a monotonic clock.
        """
        kind = msg.get_type()
        src = msg.get_srcSystem() if hasattr(msg, "get_srcSystem") else None
        if kind == "ATTITUDE_QUATERNION" and self._sysid is None and src is not None:
            self._sysid = int(src)
            log.info("following vehicle system id %d", self._sysid)
        if self._sysid is not None and src is not None and src != self._sysid:
            return []
        try:
            if kind == "ATTITUDE_QUATERNION":
                return self.on_attitude(msg.time_boot_ms / 1e3, (msg.q1, msg.q2, msg.q3, msg.q4), now)
            if kind == "ESC_TELEMETRY_1_TO_4":
                self.on_rpm(msg.rpm, now)
            elif kind == "ESC_STATUS":
                if getattr(msg, "index", 0) == 0:
                    self.on_rpm([abs(v) for v in msg.rpm], now)
            elif kind == "HIGHRES_IMU":
                updated = getattr(msg, "fields_updated", 63)  # bits 0-2 accelerometer, 3-5 gyro
                if getattr(msg, "id", 0) == 0 and (updated & 7) == 7:
                    gyro = (msg.xgyro, msg.ygyro, msg.zgyro) if (updated & 56) == 56 else None
                    self.on_imu(msg.time_usec / 1e6, (msg.xacc, msg.yacc, msg.zacc), gyro)
                if getattr(msg, "id", 0) == 0 and updated & 0x800:  # bit 11 pressure_alt
                    self.on_baro(msg.time_usec / 1e6, msg.pressure_alt)
            elif kind == "SCALED_PRESSURE" and not self._baro_highres:
                p_pa = float(msg.press_abs) * 100.0
                alt = float(pressure_to_altitude(np.array(p_pa))) if p_pa > 0 else math.nan
                self.on_baro(msg.time_boot_ms / 1e3, alt, highres=False)
            elif kind == "SCALED_IMU" and not self._imu_highres:
                g = 9.80665e-3  # milli-g
                self.on_imu(msg.time_boot_ms / 1e3, (msg.xacc * g, msg.yacc * g, msg.zacc * g),
                            (msg.xgyro * 1e-3, msg.ygyro * 1e-3, msg.zgyro * 1e-3), highres=False)
            elif kind == "LOCAL_POSITION_NED":
                if self.cfg.position == "local":
                    self.on_local_position(msg.time_boot_ms / 1e3, (msg.x, msg.y, msg.z),
                                           (msg.vx, msg.vy, msg.vz))
            elif kind == "GPS_RAW_INT":
                self.on_gps(msg.time_usec, msg.fix_type, msg.lat, msg.lon, msg.alt, msg.eph,
                            getattr(msg, "h_acc", 0), now)
            elif kind == "GPS_GLOBAL_ORIGIN":
                self.on_origin(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3,
                               "GPS_GLOBAL_ORIGIN")
            elif kind == "HOME_POSITION" and self._origin_src in (None, "GPS_RAW_INT"):
                self.on_origin(msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3,
                               "HOME_POSITION")
        except (AttributeError, TypeError, ValueError):
            self._count(f"malformed {kind}")
        return []

    def on_imu(self, t: float, acc_frd: Any, gyro_frd: Any = None, *, highres: bool = True) -> None:
        """Accelerometer specific force (3, body FRD, m/s^2) and, when given, gyro rates
        (3, body FRD, rad/s) at vehicle time ``t`` (HIGHRES_IMU, else SCALED_IMU); the
        estimators that propagate the IMU get them interpolated onto their clock."""
        a = np.asarray(acc_frd, dtype=np.float64)
        if a.shape != (3,) or not np.all(np.isfinite(a)) or not math.isfinite(t):
            self._count("dropped IMU (NaN)")
            return
        w = None
        if gyro_frd is not None:
            w = np.asarray(gyro_frd, dtype=np.float64)
            if w.shape != (3,) or not np.all(np.isfinite(w)):
                self._count("dropped gyro (NaN)")
                w = None
        if highres:
            self._imu_highres = True
        if self._imu and t <= self._imu[-1][0] + _EPS_T:
            self._count("dropped IMU (late or duplicate)")
            return
        self._imu.append((t, frd_to_flu(a), None if w is None else frd_to_flu(w)))

    def on_baro(self, t: float, alt: float, *, highres: bool = True) -> None:
        """Barometric altitude (m, any constant offset) at vehicle time ``t``
        (HIGHRES_IMU.pressure_alt, else SCALED_PRESSURE); the estimators that fuse
        a barometer get it interpolated onto their clock."""
        if not (math.isfinite(t) and math.isfinite(alt)):
            self._count("dropped barometer (NaN)")
            return
        if highres and not self._baro_highres:
            self._baro_highres = True
            self._baro.clear()  # SCALED_PRESSURE's ISA altitude may sit at another offset
        if self._baro and t <= self._baro[-1][0] + _EPS_T:
            self._count("dropped barometer (late or duplicate)")
            return
        self._baro.append((t, float(alt)))

    def _baro_at(self, t: float) -> float | None:
        """The barometric altitude at vehicle time t, as :meth:`_imu_at` (None if unknown)."""
        for i in range(len(self._baro) - 1, -1, -1):
            ti, hi = self._baro[i]
            if ti <= t + _EPS_T:
                if i + 1 < len(self._baro):
                    tj, hj = self._baro[i + 1]
                    return hi + (t - ti) / (tj - ti) * (hj - hi)
                return hi if t - ti <= self.cfg.pos_hold_s else None
        return None

    def _imu_at(self, t: float) -> tuple[np.ndarray | None, np.ndarray | None]:
        """(accelerometer, gyro), body FLU, at vehicle time t: interpolated between the IMU
        samples around it, the last one held up to ``pos_hold_s`` after it; None where
        unknown (the gyro also when a bracketing sample has none)."""
        for i in range(len(self._imu) - 1, -1, -1):
            ti, ai, wi = self._imu[i]
            if ti <= t + _EPS_T:
                if i + 1 < len(self._imu):
                    tj, aj, wj = self._imu[i + 1]
                    f = (t - ti) / (tj - ti)
                    return ai + f * (aj - ai), None if wi is None or wj is None else wi + f * (wj - wi)
                return (ai, wi) if t - ti <= self.cfg.pos_hold_s else (None, None)
        return None, None

    def on_rpm(self, rpm: Any, now: float) -> None:
        """Rotor speeds (4, rev/min) received at ``now``."""
        r = np.asarray(rpm, dtype=np.float64).reshape(-1)[:4]
        if r.shape != (4,) or not np.all(np.isfinite(r)) or np.any(r < 0):
            self._count("dropped rpm (NaN or bad)")
            return
        self._rpm = r
        self._rpm_recv = now
        self._att_since_rpm = 0

    def on_origin(self, lat: float, lon: float, alt: float, source: str) -> None:
        """The local frame's origin (degrees, degrees, metres)."""
        if self._origin_src == "argument" or not _finite(lat, lon, alt):
            return
        o = _check_origin((lat, lon, alt), source)
        if self.origin != o:
            if self.origin is not None:
                log.warning("origin changed to %.7f, %.7f, %.2f m (%s)", *o, source)
            else:
                log.info("origin %.7f, %.7f, %.2f m from %s", *o, source)
            self.origin, self._origin_src = o, source

    def on_local_position(self, t: float, ned: Any, vel_ned: Any = None) -> None:
        """LOCAL_POSITION_NED position (NED metres about the origin) and, when given, velocity
        (NED m/s) at vehicle time ``t``."""
        p = np.asarray(ned, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)) or not math.isfinite(t):
            self._count("dropped position (NaN)")
            return
        v = None
        if vel_ned is not None:
            vv = np.asarray(vel_ned, dtype=np.float64)
            if vv.shape == (3,) and np.all(np.isfinite(vv)):
                v = ned_to_enu(vv)
        self._add_pos(t, ned_to_enu(p), v)

    def _add_pos(self, t: float, enu: np.ndarray, vel: np.ndarray | None = None) -> None:
        if self._pos and t <= self._pos[-1][0] + _EPS_T:
            self._count("dropped position (late or duplicate)")
            return
        self._pos.append((t, enu, vel))

    def on_gps(self, time_usec: int, fix_type: int, lat: int, lon: int, alt_mm: int, eph: int,
               h_acc_mm: int, now: float) -> None:
        """GPS_RAW_INT: health, and (``position="gps"``) the position."""
        t = time_usec / 1e6 if 0 < time_usec < _UNIX_US else self._last_t
        if not math.isfinite(t) or (self._gps_seen and t <= self._gps_t):
            self._count("dropped GPS_RAW_INT (late or duplicate)")
            return
        self._gps_seen, self._gps_recv, self._gps_t = True, now, t
        good = fix_type >= 3 and eph <= self.cfg.max_eph and (
            h_acc_mm <= 0 or h_acc_mm / 1e3 <= self.cfg.max_h_acc_m)
        if good:
            if self._origin_src is None:
                self.on_origin(lat / 1e7, lon / 1e7, alt_mm / 1e3, "GPS_RAW_INT")
            if self._gps_good_since is None:
                self._gps_good_since = t
            self._gps_last_good_t = t
            if (t - self._gps_good_since >= self.cfg.recover_s - _EPS_T and not self._commanded):
                self._close_outage(t, "GPS good again")
            if self.cfg.position == "gps" and self.origin is not None:
                enu = geodesy.geodetic_to_enu([lat / 1e7, lon / 1e7, alt_mm / 1e3], *self.origin)
                self._add_pos(t, enu, None)
        else:
            self._gps_good_since = None
            why = f"GPS fix_type {fix_type}" if fix_type < 3 else f"GPS eph {eph} / h_acc {h_acc_mm} mm"
            start = self._gps_last_good_t if math.isfinite(self._gps_last_good_t) else t
            self._open_outage(start, why)

    def tick(self, now: float) -> None:
        """Time-outs; call it regularly (the I/O loop does, between messages)."""
        if self._gps_recv is not None and now - self._gps_recv > self.cfg.gps_timeout_s:
            self._gps_good_since = None
            start = self._gps_last_good_t if math.isfinite(self._gps_last_good_t) else self._last_t
            self._open_outage(start, f"no GPS_RAW_INT for {self.cfg.gps_timeout_s:g} s")
        if self._t0 is not None:
            if now - self._att_recv > self.cfg.stale_s:
                self._stop("attitude", f"no ATTITUDE_QUATERNION for {self.cfg.stale_s:g} s")
            elif now - self._rpm_recv > self.cfg.stale_s:
                self._stop("rpm", f"no rotor speed (ESC_TELEMETRY_1_TO_4 / ESC_STATUS) for "
                                  f"{self.cfg.stale_s:g} s")

    def _stop(self, key: str, why: str) -> None:
        if f"stale {key}" not in self._once.active:
            self._count("stream stops")
        self._once.start(f"stale {key}", f"{why}: not sending fixes until it resumes")
        self._restart()

    def on_attitude(self, t: float, q_ned_frd: Any, now: float) -> list[Fix]:
        """ATTITUDE_QUATERNION (w, x, y, z body FRD -> NED) at vehicle time ``t``.

        Returns:
            The fixes of every sample this message completes (usually 0 or 1).
        """
        q = np.asarray(q_ned_frd, dtype=np.float64)
        norm = float(np.linalg.norm(q)) if q.shape == (4,) else math.nan
        if not (math.isfinite(t) and math.isfinite(norm) and abs(norm - 1.0) < 0.1):
            self._count("dropped attitude (NaN or not a rotation)")
            return []
        if t < self._last_t - _REBOOT_S:
            log.warning("attitude clock stepped back from %.3f to %.3f s: vehicle reboot, restarting",
                        self._last_t, t)
            self._count("reboots")
            self._pos.clear()
            self._imu.clear()
            self._baro.clear()
            self._outages.clear()
            self._gps_seen, self._gps_good_since, self._gps_recv = False, None, None
            self._gps_t, self._gps_last_good_t = -math.inf, -math.inf
            self._last_t = -math.inf
            self._restart()
        if t <= self._last_t + _EPS_T:
            self._count("dropped attitude (late or duplicate)")
            return []
        self._last_t = t
        self._att_recv = now
        self._once.end("stale attitude", "ATTITUDE_QUATERNION resumed")
        q_enu = quat_ned_frd_to_enu_flu(q / norm)
        self._att_since_rpm += 1
        if self._rpm is None:
            return []
        if now - self._rpm_recv > self.cfg.stale_s or self._att_since_rpm > self.cfg.stale_messages:
            self._stop("rpm", f"no rotor speed (ESC_TELEMETRY_1_TO_4 / ESC_STATUS) for "
                              f"{now - self._rpm_recv:.2f} s and {self._att_since_rpm - 1} attitude "
                              "messages")
            return []
        self._once.end("stale rpm", "rotor speeds resumed")
        rpm = self._rpm.copy()
        if self._att is not None and t - self._att[0] > self.cfg.gap_s:
            self._once.start("gap", f"gap of {t - self._att[0]:.3f} s in the attitude clock: "
                                    "restarting the network", logging.WARNING)
            self._count("clock gaps")
            self._restart()
        if self._t0 is None:
            self._t0 = t
            self._k = 0
            self._att = (t, q_enu, rpm)
            # sample 0: sets the estimator's references (quaternion sign, yaw, thrust)
            acc0, gyro0 = self._imu_at(t)
            if self.est.FUSES_IMU and acc0 is None:
                self._once.start("noimu", "no IMU (HIGHRES_IMU / SCALED_IMU) yet: the estimator "
                                          "propagates the accelerometer; waiting", logging.INFO)
                self._t0 = None
                return []
            self._once.end("noimu", "IMU received")
            self._stream.push(t, q_enu, rpm, None, False, acc=acc0, gyro=gyro0, baro=self._baro_at(t))
            return []
        self._once.active.discard("gap")
        assert self._att is not None  # set with the sample clock above
        t_prev, q_prev, rpm_prev = self._att
        if float(np.dot(q_prev, q_enu)) < 0:
            q_enu = -q_enu
        fixes = []
        while True:
            tk = self._t0 + (self._k + 1) / self.rate_hz
            if tk > t + _EPS_T:
                break
            u = min(1.0, max(0.0, (tk - t_prev) / (t - t_prev)))
            if u <= 0.0:
                qk, rk = q_prev, rpm_prev
            elif u >= 1.0:
                qk, rk = q_enu, rpm
            else:
                qk = slerp(np.array([t_prev, t]), np.stack([q_prev, q_enu]), np.array([tk]))[0]
                rk = rpm_prev + u * (rpm - rpm_prev)
            fix = self._sample(self._k + 1, tk, qk, rk)
            if self._t0 is None:  # the sample could not run: re-anchored
                break
            if fix is not None:
                fixes.append(fix)
        if self._t0 is not None:
            self._att = (t, q_enu, rpm)
        return fixes

    # -- one sample --------------------------------------------------------------
    def _trusted_pos(self, t: float) -> tuple[np.ndarray, np.ndarray | None] | None:
        """The vehicle's position (and velocity, if its source gives one) at vehicle time t,
        if trusted and known."""
        if self._denied(t) or not self._pos:
            return None
        for i in range(len(self._pos) - 1, -1, -1):
            ti, pi, vi = self._pos[i]
            if ti <= t + _EPS_T:
                if abs(ti - t) <= _EPS_T:
                    return pi, vi
                if i + 1 < len(self._pos):
                    tj, pj, vj = self._pos[i + 1]
                    if not self._denied(tj):
                        u = (t - ti) / (tj - ti)
                        vel = None if vi is None or vj is None else vi + u * (vj - vi)
                        return pi + u * (pj - pi), vel
                if t - ti <= self.cfg.pos_hold_s and not self._denied(ti):
                    return pi, vi
                return None
        return None

    def _sample(self, k: int, tk: float, q: np.ndarray, rpm: np.ndarray) -> Fix | None:
        t_prev = tk - self._dt
        trusted = self._trusted_pos(t_prev)
        truth = None if trusted is None else trusted[0]
        vel = None if trusted is None else trusted[1]
        if truth is not None:
            prev, self._own_steps = truth, 0
        elif self._out_prev is not None:
            prev = self._out_prev
            self._own_steps += 1
        else:
            # no position at all yet: this sample becomes sample 0 of a new start
            self._once.start("nopos", "no trusted position yet: waiting for one to start", logging.INFO)
            self._restart()
            return None
        self._once.end("nopos", "position received: estimator running")
        acc, gyro = self._imu_at(tk)
        if self.est.FUSES_IMU and acc is None:
            self._once.start("noimu", "the IMU stopped: restarting the estimator", logging.WARNING)
            self._restart()
            return None
        try:
            pushed = self._stream.push(tk, q, rpm, prev, truth is not None, vel, acc=acc, gyro=gyro,
                                       baro=self._baro_at(tk))
        except (ValueError, TrainingError) as exc:
            self._count("estimator failures")
            self._once.start("fail", f"the estimator failed ({exc}): restarting")
            self._restart()
            return None
        if pushed is None:  # pragma: no cover - the stream was started at sample 0
            return None
        out = np.asarray(pushed, dtype=np.float64)
        self._k = k
        self._count("samples")
        if not np.all(np.isfinite(out)):
            self._count("non-finite outputs")
            self._once.start("nan", "the network produced a non-finite position: restarting")
            self._restart()
            return None
        self._out_prev = out
        tau = self._own_steps * self._dt
        if tau > self.cfg.max_outage_s:
            self._once.start("max_outage", f"dead reckoning for more than {self.cfg.max_outage_s:g} s: "
                                           "no more fixes until the position returns")
            return None
        self._once.active.discard("max_outage")
        if self.cfg.send == "outage" and truth is not None:
            return None
        if tk < self._last_sent_t + 1.0 / self.cfg.send_hz - 1e-6:
            return None
        if self.origin is None:
            self._once.start("origin", "no origin yet (GPS_GLOBAL_ORIGIN / HOME_POSITION / GPS fix "
                                       "or --origin): not sending fixes")
            return None
        self._once.end("origin", "origin known: sending fixes")
        lat, lon, alt = (float(v) for v in geodesy.enu_to_geodetic(out, *self.origin))
        h_acc, v_acc = self.cfg.accuracy(tau)
        if not _finite(lat, lon, alt, h_acc, v_acc):
            self._count("non-finite fixes")
            return None
        self._last_sent_t = tk
        fix = Fix(t=tk, k=k, enu=out.copy(), lat=lat, lon=lon, alt=alt, h_acc=h_acc, v_acc=v_acc,
                  dead_reckoning_s=tau, outage=truth is None)
        self.last_fix = fix
        self._count("fixes")
        return fix
