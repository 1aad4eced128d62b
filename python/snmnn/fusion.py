"""Replay a flight log through an EKF fusing IMU, barometer and a GPS-like fix (SPEC §8).

:func:`replay` runs filterpy's :class:`~filterpy.kalman.ExtendedKalmanFilter`
over a :class:`snmnn.FlightLog` and returns a :class:`FusionResult`: the fused
track, its covariance and its errors against the log's ground truth
(:func:`snmnn.evaluate.fusion_metrics` summarises it). It is three parts:
:func:`prepare_inputs` (validation, the origin, the filter's clock and every
stream on it, the fix as local metres, the barometer's alignment) returning a
:class:`ReplayInputs`; :class:`FusionFilter` (the EKF with its F, B, Q, H and R
matrices: predict, queue a fix, update with gating, checkpoint and restore);
and the loop over the clock that steps the estimator and feeds the filter.

State (10): position ``p`` (ENU, m), velocity ``v`` (ENU, m/s), accelerometer
bias ``b`` (body FLU, m/s^2) and the barometer's residual offset ``c`` (m).

Prediction (IMU-driven, strapdown with the log's attitude). With ``f`` the
measured specific force (body, m/s^2, +9.81 on z at rest), ``R`` the attitude
(body FLU -> world ENU) of the log at the start of the step, ``g = 9.80665``
m/s^2 and step ``dt``::

    a  = R (f - b) - g e_z                  (world acceleration, gravity removed)
    p' = p + v dt + a dt^2 / 2
    v' = v + a dt
    b' = b                                  (random walk)
    c' = c                                  (random walk)

This is linear in the state, so the EKF's Jacobian ``F`` is exact:
``F = [[I, dt I, -dt^2/2 R, 0], [0, I, -dt R, 0], [0, 0, I, 0], [0, 0, 0, 1]]``,
with the control input ``u = R f - g e_z`` entering through
``B = [dt^2/2 I; dt I; 0; 0]``; ``u``
is the mean over the step of ``R f - g e_z`` computed on the log's own clock
(trapezoids), a delta-velocity as a flight controller downsamples its IMU, so
a filter slower than the log does not alias the IMU. The
filter's ``F``, ``B`` and ``Q`` are set in place each step and filterpy's
``predict(u)`` propagates ``x`` and ``P``. The attitude is taken as known (it
is the log's, i.e. the flight controller's own estimate): attitude error is
not modelled. Process noise: white accelerometer noise of density
``acc_noise`` (continuous-time, so ``Q_vv = acc_noise^2 dt I``,
``Q_pv = acc_noise^2 dt^2/2 I``, ``Q_pp = acc_noise^2 dt^3/3 I``) and a bias
random walk (``Q_bb = acc_bias_rw^2 dt I``), and a barometer drift
(``Q_cc = baro_drift^2 dt``).

Updates (filterpy ``update(z, HJacobian, Hx, R=...)``):

* barometer: ``z = baro_alt - offset`` against ``p_z + c``. The barometer's
  arbitrary constant offset is removed at the start: the median of
  ``baro_alt - p_z`` over the first ``baro_align_s`` seconds, with ``p_z`` the
  ground truth (as a flight controller aligns its baro to its height
  reference while the position is known). What that median gets wrong (its
  standard error, ``1.25 baro / sqrt(n)``, is the initial std of ``c``) and
  any later drift are the state ``c``: without it a few centimetres of
  offset error would sit in the height estimate unaccounted for by its
  covariance. A fix makes ``c`` observable; without one it stays at its
  initial uncertainty. A log without a barometer (the Crazyflie logs) is replayed
  without one, with a warning.
* position fix: a geodetic fix ``(lat, lon, h)`` turned into local metres by
  the chosen ``projection``: ``"wgs84"`` (exact ellipsoidal ENU,
  :func:`snmnn.geodesy.geodetic_to_enu`) or ``"px4"`` (PX4's spherical
  azimuthal-equidistant :func:`snmnn.geodesy.map_project` for north/east plus
  the height difference ``h - h0`` for up, which is what EKF2 does). Fixes are
  always *produced* from local metres by the exact WGS-84
  :func:`snmnn.geodesy.enu_to_geodetic` (the paper's Eq. ecef_geo), so
  ``"px4"`` carries the sphere/ellipsoid mismatch of SPEC §5 (about 5 mm per
  metre from the origin at 13 deg N); ``"wgs84"`` round-trips to well below a
  millimetre.

A barometer sample and a fix at the same step are fused in one filterpy
update (stacked ``z``, block-diagonal ``R``), which is the same estimate as
two sequential updates at half the cost.

Fix latency: a fix measured at ``t_j`` is fused at the first filter step
``t_k >= t_j + fix_latency_s``, with the measurement model moved back by
constant velocity, ``h(x) = p - (t_k - t_j) v`` (``H = [I, -(t_k - t_j) I, 0]``).

Sources:

* ``"gps"``: the log's own ``gps_lla``. A new fix is fused whenever the
  stream's value changes (a fix held over several samples by a loader is
  fused once). When the log has no ``gps_lla`` (the Crazyflie logs: indoor
  mocap) the fix is made from ``pos`` (the mocap/RTK truth) plus white noise
  of the ``FusionNoise`` GPS standard deviations (seeded by
  ``FusionNoise.seed``) through ``enu_to_geodetic`` about the origin. Within
  ``outage`` no fix is fused.
* an estimator (any object with a ``stepper(log)`` method: the SN-MNN, the
  hybrid, the recommended estimator): the ``fused`` mode of SPEC §4. The
  filter runs on the estimator's clock (``stepper.t``). Before the outage the
  estimator is run teacher-forced (true previous position:
  ``stepper.warm(k0)`` if the stepper has it, else ``reset()`` and
  ``step(k, truth[k-1])`` for ``k = 1 .. k0-1``) while the filter fuses the
  real GPS fix. Inside the outage the estimator dead-reckons exactly as in
  free mode: ``step(k, prev_pos)`` is fed the true position at the outage's
  start, then its own last output (with ``closed_loop=True``, the paper's
  loop, the filter's last fused position instead); its output, turned into a
  geodetic fix and back through the projection, is the position
  measurement. Its noise grows with the dead-reckoning time ``tau`` (the
  time since the last true position fed): ``net_fix_h + net_fix_h_rate *
  tau`` per horizontal axis, ``net_fix_v + net_fix_v_rate * tau`` up, from
  an :class:`~snmnn.live.AccuracyModel` (:meth:`FusionNoise.with_accuracy`;
  :func:`snmnn.evaluate.compare` calibrates one per estimator and window
  length on the training flights). The fix corrects the position only (a
  Schmidt update, ``net_fix_position_only``): its error is one drift,
  correlated from fix to fix, and a filter that took the differences of
  successive fixes as velocity measurements would integrate the IMU with
  that drift. When the fix changes source the position restarts from the
  new one (``source_reset``, as EKF2 resets on starting an aiding source):
  at the first estimator fix, and at the returning GPS fix if it fails
  ``reset_gate`` (then the velocity uncertainty is restored to ``vel0``
  too). After the outage the estimator is no longer stepped.
  ``outage=None`` means the estimator replaces GPS over the whole flight
  (from ``k = 1``, dead reckoning from the first true position).
* ``None``: IMU + barometer only, never a fix (dead reckoning).

Initial state: position from the ground truth at the first sample, velocity
from the log's ``vel`` if present, else a least-squares slope of the ground
truth over the first 0.2 s; bias zero. Initial standard deviations from
``FusionNoise``. A log without ``acc`` raises ``ValueError``: there is no
process model without the IMU (no constant-velocity fallback).

Behaviour worth knowing:

* The barometer also moves the horizontal estimate, through the bias states:
  when the vehicle is tilted a body-axis accelerometer bias has a vertical
  component that the barometer observes, so baro noise leaks into the
  horizontal bias estimate (on the synthetic flights of the tests, with a
  noise-free IMU and a 0.3 m baro: 0.1-0.6 m after 10 s of dead reckoning,
  metres after a minute).
* A fix fused with a stated noise smaller than its real error (a biased or
  drifting network) makes the filter overconfident: with a constant fix
  noise, every state updated by the fix, the fused position fed back and no
  reset (``closed_loop=True`` with zero rates, ``net_fix_position_only`` and
  ``source_reset`` False: the fused mode before the accuracy model), the
  returning GPS took 3-8 s to pull the track in on the simulated flights and
  ~20 s on the synthetic drifting network of the tests. A growing noise
  keeps the stated uncertainty growing, and the reset at the GPS's return
  removes what is left: back within twice the GPS-aided error at once. A
  drift fused as white noise is still followed, with a lag (the filter
  cannot tell a slow drift of the fix from motion the IMU does not see);
  the fused track then ends no worse than the estimator's own.
* Cost: about 35 us per step on one core, two thirds of it inside filterpy's
  ``predict``/``update`` (a 60 s log replays in ~0.1 s at 50 Hz, ~0.2 s at
  100 Hz, ~1.0 s at 500 Hz; CPU time, GPS source; a 51 s Crazyflie log at
  506 Hz in 0.9 s). Use ``rate_hz`` to run
  slower than the log: the IMU is averaged over each step, not sampled.
  An estimator's replay runs filterpy's arithmetic without filterpy's
  per-call bookkeeping (the same bits; the GPS and IMU-only replays, the
  reference baseline, stay filterpy's), and open loop its fixes are made in
  one batch; :func:`replay_windows` runs the windows of open-loop estimators
  in the default fused mode side by side (:mod:`snmnn._fusion_batch`, the
  same bits per window).

Differences from PX4 EKF2 (the filter the paper replays through, PX4-ECL):

* EKF2 has 24 states (quaternion, velocity, position, gyro bias, accelerometer
  bias, earth and body magnetic field, wind); this filter has 10. It does not
  estimate attitude or gyro bias (it uses the log's attitude, so attitude
  errors are not in its covariance), magnetic field or wind.
* EKF2 fuses on a delayed time horizon (measurements at their timestamps,
  buffered, e.g. ``EKF2_GPS_DELAY`` 110 ms) and an output predictor brings the
  state to the present; this filter fuses a late fix at its arrival with the
  constant-velocity correction above.
* EKF2 fuses GPS velocity as well as position, and a barometer with its own
  offset and bias estimator (and ground-effect compensation); here only GPS
  position, and a baro altitude with its offset removed at the start and the
  residual offset carried as one state.
* EKF2 gates every measurement on its innovation (``EKF2_GPS_P_GATE`` and
  ``EKF2_BARO_GATE``, 5 standard deviations by default) and resets the
  position to GPS after the fix has been rejected for a timeout. Here the gate
  is optional (``FusionNoise.fix_gate``/``baro_gate``, off by default: after a
  plain GPS outage there is no reset, and a filter that has dead-reckoned
  through a long one would reject the returning fix forever); rejected fixes
  are counted in the result. After an estimator's outage the returning fix is
  checked against ``reset_gate`` (5) and resets the position at once when it
  fails, instead of after a timeout.
* EKF2 takes the measurement noise of a fix from the receiver's reported
  accuracy (``eph``/``epv`` as standard deviations, bounded below by
  ``EKF2_GPS_P_NOISE`` horizontally and 1.5 times it vertically); here the
  GPS noise is fixed, and the estimator's grows with its dead-reckoning time
  (what the live loop states in ``GPS_INPUT`` is the 95 % bound, which EKF2
  reads as one standard deviation: 2.45 times more cautious horizontally).
  GPS error is modelled white; real GPS error is correlated in time.
* EKF2 propagates the covariance with a 24-state symbolic Jacobian at about
  100 Hz; here ``F`` is exact for this linear model and the filter runs at the
  log's (or ``rate_hz``'s, or the estimator's) rate.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields, replace
from statistics import NormalDist
from typing import Any, Literal

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import NDArray
from scipy.linalg import inv as _inv

try:  # numpy's solve kernel, which np.linalg.solve calls after checking its arguments
    from numpy.linalg import _umath_linalg

    def _solve(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
        return _umath_linalg.solve(a, b, signature="dd->d")  # type: ignore[no-any-return]
except ImportError:  # pragma: no cover - another numpy layout
    _solve = np.linalg.solve  # type: ignore[assignment]

from snmnn import _fusion_batch, geodesy
from snmnn.contract import BaseEstimator, BaseStepper, Stepper
from snmnn.features import rotation_matrices
from snmnn.live.accuracy import AccuracyModel
from snmnn.logs import FlightLog

__all__ = [
    "DEFAULT_ORIGIN",
    "GRAVITY",
    "PROJECTIONS",
    "FusionFilter",
    "FusionNoise",
    "FusionResult",
    "ReplayInputs",
    "Stepper",
    "fix_from_local",
    "local_from_fix",
    "prepare_inputs",
    "replay",
    "replay_windows",
]

#: Standard gravity, m/s^2.
GRAVITY = 9.80665
#: Origin (lat deg, lon deg, h m) used when neither the log nor the caller gives one.
DEFAULT_ORIGIN: tuple[float, float, float] = (13.0219, 77.5671, 920.0)
#: Projections a geodetic fix can be turned into local metres with.
PROJECTIONS = ("wgs84", "px4")

Projection = Literal["wgs84", "px4"]
Array = NDArray[np.float64]

# 95 % quantiles of a circular Gaussian's magnitude and of |N(0, 1)|, in standard deviations
_H95 = math.sqrt(-2.0 * math.log(0.05))
_V95 = NormalDist().inv_cdf(0.975)


@dataclass(frozen=True)
class FusionNoise:
    """Noise model and initial uncertainty of the EKF (all standard deviations).

    Defaults suit a small multirotor with a flight-controller MEMS IMU (e.g. a
    Pixhawk 4's ICM-20689/BMI055), a MEMS barometer and a u-blox class GNSS
    receiver.

    Attributes:
        acc_noise: accelerometer white-noise density, m/s^2/sqrt(Hz). 0.035 is
            PX4 EKF2's ``EKF2_ACC_NOISE`` (0.35 m/s^2 per sample at its 100 Hz
            prediction rate): sensor noise plus propeller vibration, far above
            the datasheet density (~0.002).
        acc_bias_rw: accelerometer bias random walk, m/s^2/sqrt(s).
        baro: barometer altitude noise, m (sensor noise ~0.1 m plus prop wash;
            EKF2's default ``EKF2_BARO_NOISE`` of 3.5 m is far more cautious).
        baro_drift: random walk of the barometer's offset, m/sqrt(s) (weather
            and temperature: ~0.1 m per minute).
        gps_h: horizontal GPS position noise, m (``EKF2_GPS_P_NOISE`` 0.5 m).
        gps_v: vertical GPS position noise, m.
        net_fix_h: horizontal noise (per axis) of the estimator's fix at the
            start of its dead reckoning, m.
        net_fix_h_rate: its growth per second of dead reckoning, m/s: the fix
            at ``tau`` seconds after the last true position has noise
            ``net_fix_h + net_fix_h_rate * tau`` (0: constant).
        net_fix_v, net_fix_v_rate: the same vertically, m and m/s. The
            defaults are the live loop's uncalibrated accuracy guess
            (:class:`snmnn.live.AccuracyModel`'s defaults) read as 95 % bounds
            (see :meth:`with_accuracy`); calibrate them on training flights
            with ``noise.with_accuracy(calibrate_accuracy(est, train_logs))``
            (:func:`snmnn.evaluate.compare` does).
        pos0: initial position standard deviation, m.
        vel0: initial velocity standard deviation, m/s.
        bias0: initial accelerometer-bias standard deviation, m/s^2 (a
            calibrated MEMS accelerometer keeps ~10 mg of offset).
        fix_gate: innovation gate for position fixes in standard deviations of
            the innovation (EKF2 uses 5), or None for no gating.
        baro_gate: the same for the barometer, or None.
        net_fix_position_only: the estimator's fix corrects the position only,
            not the velocity, the accelerometer bias or the baro offset (a
            Schmidt consider-state update): its error is a drift, correlated
            from one fix to the next, so the differences of successive fixes
            are no velocity measurement, and a filter that took them as one
            would integrate the IMU with a velocity pulled by that drift.
            False: a plain Kalman update of every state.
        source_reset: reset the position when the fix changes source, as EKF2
            does when it starts fusing an aiding source: to the estimator's
            first fix at the outage start (position covariance = that fix's
            noise), and to the returning GPS fix after it when that fix fails
            ``reset_gate`` (the velocity uncertainty is then restored to
            ``vel0``, as the dead-reckoned velocity is no better known). Only
            replays with an estimator as source switch sources; False fuses
            every fix as a plain update.
        reset_gate: innovation gate, in standard deviations, beyond which the
            returning GPS fix resets the position instead of updating it.
        baro_align_s: seconds at the start over which the baro offset is estimated.
        seed: seed of the noise added to a fix made from ground truth.
    """

    acc_noise: float = 0.035
    acc_bias_rw: float = 1e-3
    baro: float = 0.5
    baro_drift: float = 0.01
    gps_h: float = 0.5
    gps_v: float = 1.0
    net_fix_h: float = 0.5 / _H95
    net_fix_h_rate: float = 1.0 / _H95
    net_fix_v: float = 0.5 / _V95
    net_fix_v_rate: float = 0.5 / _V95
    pos0: float = 0.1
    vel0: float = 0.3
    bias0: float = 0.1
    fix_gate: float | None = None
    baro_gate: float | None = None
    net_fix_position_only: bool = True
    source_reset: bool = True
    reset_gate: float = 5.0
    baro_align_s: float = 0.5
    seed: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "seed":
                if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
                    raise TypeError(f"FusionNoise.seed: expected an int, got {value!r}")
                continue
            if f.name in ("source_reset", "net_fix_position_only"):
                if not isinstance(value, (bool, np.bool_)):
                    raise TypeError(f"FusionNoise.{f.name}: expected a bool, got {value!r}")
                continue
            if value is None and f.name in ("fix_gate", "baro_gate"):
                continue
            if not isinstance(value, (int, float, np.floating, np.integer)) or isinstance(value, bool):
                raise TypeError(f"FusionNoise.{f.name}: expected a number, got {value!r}")
            if f.name.endswith("_rate"):
                if not (math.isfinite(value) and value >= 0):
                    raise ValueError(f"FusionNoise.{f.name}: must be >= 0 and finite, got {value!r}")
            elif not (math.isfinite(value) and value > 0):
                raise ValueError(f"FusionNoise.{f.name}: must be positive and finite, got {value!r}")

    def with_accuracy(self, accuracy: AccuracyModel, quantile: float = 0.95) -> FusionNoise:
        """This noise model with the estimator fix's noise taken from an accuracy model.

        An :class:`~snmnn.live.AccuracyModel` bounds the ``quantile`` of the
        horizontal error's magnitude and of the vertical error's
        (:func:`~snmnn.live.calibrate_accuracy` fits it, by default at 0.95).
        The filter wants per-axis standard deviations: for a circular Gaussian
        horizontal error the q-quantile of its magnitude is
        ``sigma * sqrt(-2 ln(1 - q))`` (2.45 sigma at 0.95), for a Gaussian
        vertical error that of ``|e|`` is ``sigma * Phi^-1((1 + q) / 2)``
        (1.96 sigma), so both the offsets and the rates are divided by these.

        Args:
            accuracy: the model (``h0``, ``h_rate``, ``v0``, ``v_rate``).
            quantile: the error quantile it bounds, 0.5 < q < 1.

        Returns:
            A copy with ``net_fix_h``, ``net_fix_h_rate``, ``net_fix_v``, ``net_fix_v_rate`` set.

        Raises:
            ValueError: a quantile outside (0.5, 1).
        """
        if not (isinstance(quantile, (int, float)) and 0.5 < quantile < 1.0):
            raise ValueError(f"quantile: must be in (0.5, 1), got {quantile!r}")
        kh = math.sqrt(-2.0 * math.log(1.0 - quantile))
        kv = NormalDist().inv_cdf(0.5 + 0.5 * quantile)
        return replace(self, net_fix_h=accuracy.h0 / kh, net_fix_h_rate=accuracy.h_rate / kh,
                       net_fix_v=accuracy.v0 / kv, net_fix_v_rate=accuracy.v_rate / kv)

    def net_fix_sd(self, tau_s: float) -> tuple[float, float]:
        """(horizontal, vertical) standard deviation of the estimator's fix after
        ``tau_s`` seconds of dead reckoning, metres."""
        tau = max(0.0, float(tau_s))
        return self.net_fix_h + self.net_fix_h_rate * tau, self.net_fix_v + self.net_fix_v_rate * tau


@dataclass(eq=False)
class FusionResult:
    """A fused track on the filter's clock, with the ground truth beside it.

    Attributes:
        t: (M,) seconds (log time).
        pos: (M, 3) fused position, ENU metres (posterior at each sample).
        vel: (M, 3) fused velocity, ENU m/s.
        bias: (M, 3) estimated accelerometer bias, body FLU m/s^2.
        cov: (M, 9) diagonal of the state covariance: position m^2, velocity
            (m/s)^2, accelerometer bias (m/s^2)^2.
        baro_offset: (M, 2) the barometer's residual offset ``c`` and its
            standard deviation, metres (zeros and the prior if no baro).
        truth: (M, 3) ground-truth position, ENU metres.
        source: "gps", "none", or the estimator's name ("SN-MNN", "MNN", or
            its ``name`` attribute).
        outage: (t0, t1) seconds of GPS denial, or None.
        projection: "wgs84" or "px4".
        origin: (lat0 deg, lon0 deg, h0 m) the fixes were converted about.
        noise: the noise model used.
        streams_used: which of "imu", "baro", "fix" ran.
        warnings: the warning messages issued during the replay.
        fix_fused: (M,) bool, a fix was fused at this sample.
        fix_rejected: (M,) bool, a fix arrived here and was rejected by the gate.
    """

    t: Array
    pos: Array
    vel: Array
    bias: Array
    cov: Array
    baro_offset: Array
    truth: Array
    source: str
    outage: tuple[float, float] | None
    projection: str
    origin: tuple[float, float, float]
    noise: FusionNoise
    streams_used: tuple[str, ...]
    warnings: tuple[str, ...]
    fix_fused: NDArray[np.bool_]
    fix_rejected: NDArray[np.bool_]

    @property
    def std(self) -> Array:
        """(M, 9) standard deviations (square root of ``cov``)."""
        return np.sqrt(self.cov)

    def error(self) -> Array:
        """(M, 3) position error ``pos - truth``, ENU metres."""
        return self.pos - self.truth

    def _mask(self, window: tuple[float, float] | str | None) -> NDArray[np.bool_]:
        if window is None:
            return np.ones(self.t.shape, dtype=bool)
        if isinstance(window, str):
            if window != "outage":
                raise ValueError(f"window: expected None, 'outage' or (t0, t1), got {window!r}")
            if self.outage is None:
                raise ValueError("window='outage': this replay had no outage")
            mask = (self.t > self.outage[0]) & (self.t <= self.outage[1])
        else:
            t0, t1 = _check_window(window, "window")
            mask = (self.t >= t0) & (self.t <= t1)
        if not mask.any():
            raise ValueError(f"window {window!r}: no sample of the track falls inside it")
        return mask

    def rmse(self, window: tuple[float, float] | str | None = None) -> float:
        """3-D position RMSE, metres: sqrt(mean_k ||pos_k - truth_k||^2).

        Args:
            window: None (whole track), "outage" (the denied samples,
                ``t0 < t <= t1``), or (t0, t1) seconds (inclusive).
        """
        e = self.error()[self._mask(window)]
        return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))

    def rmse_axes(self, window: tuple[float, float] | str | None = None) -> Array:
        """(3,) per-axis (east, north, up) position RMSE, metres."""
        e = self.error()[self._mask(window)]
        return np.sqrt(np.mean(e * e, axis=0))


# ---------------------------------------------------------------- conversions


def fix_from_local(enu: Array, origin: tuple[float, float, float]) -> Array:
    """Local ENU metres to a geodetic fix with the exact WGS-84 conversion.

    Args:
        enu: (N, 3) or (3,) ENU metres about ``origin``.
        origin: (lat0 deg, lon0 deg, h0 m).

    Returns:
        (N, 3) or (3,) ``[lat deg, lon deg, h m]``.
    """
    return geodesy.enu_to_geodetic(enu, *origin)


def local_from_fix(
    lla: Array, origin: tuple[float, float, float], projection: Projection = "wgs84"
) -> Array:
    """A geodetic fix to local ENU metres with the chosen projection.

    Args:
        lla: (N, 3) or (3,) ``[lat deg, lon deg, h m]``.
        origin: (lat0 deg, lon0 deg, h0 m).
        projection: "wgs84" (exact ellipsoidal ENU) or "px4" (PX4's spherical
            map projection for north/east, ``h - h0`` for up, as EKF2).

    Returns:
        (N, 3) or (3,) ENU metres.

    Raises:
        ValueError: unknown projection.
    """
    if projection == "wgs84":
        return geodesy.geodetic_to_enu(lla, *origin)
    if projection == "px4":
        arr = np.asarray(lla, dtype=np.float64)
        one = arr.ndim == 1
        arr2 = np.atleast_2d(arr)
        ne = np.atleast_2d(geodesy.map_project(arr2[:, :2], origin[0], origin[1]))
        out = np.column_stack([ne[:, 1], ne[:, 0], arr2[:, 2] - origin[2]])
        return out[0] if one else out
    raise ValueError(f"projection: expected one of {PROJECTIONS}, got {projection!r}")


def _interp(t_new: Array, t: Array, arr: Array) -> Array:
    if arr.ndim == 1:
        return np.interp(t_new, t, arr)
    return np.column_stack([np.interp(t_new, t, arr[:, i]) for i in range(arr.shape[1])])


def _check_window(window: Any, name: str) -> tuple[float, float]:
    try:
        t0, t1 = (float(v) for v in window)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected (t0, t1) seconds, got {window!r}") from None
    if not (math.isfinite(t0) and math.isfinite(t1)):
        raise ValueError(f"{name}: (t0, t1) must be finite seconds, got {window!r}")
    if t1 <= t0:
        raise ValueError(f"{name}: t1 must be after t0, got t0={t0!r}, t1={t1!r}")
    return t0, t1


# ------------------------------------------------------- 1. input preparation


@dataclass(frozen=True)
class ReplayInputs:
    """A replay's inputs, checked and put on the filter's clock (:func:`prepare_inputs`).

    Attributes:
        t: (M,) seconds, the filter's clock (the log's, a uniform ``rate_hz``
            one, or the estimator's).
        truth: (M, 3) ground-truth position on it, ENU metres.
        rot: (M, 3, 3) attitude (body FLU -> world ENU) on it.
        accel: (M-1, 3) mean world acceleration ``R f - g e_z`` over each step, m/s^2.
        baro: (M,) barometer altitude minus its start-up offset (m), or None.
        baro_c0: initial standard deviation of the baro's residual offset, m.
        fix: (M, 3) the real fix as local metres (by ``projection``), or None
            when the source uses none.
        fix_new: (M,) True where ``fix`` holds a new value, or None.
        x0: (10,) initial state (position, velocity, bias, baro offset).
        source_name: "gps", "none" or the estimator's name.
        stepper: the estimator's stepper (a :class:`snmnn.contract.Stepper`), or None.
        outage: (t0, t1) seconds of GPS denial, or None.
        projection: "wgs84" or "px4".
        origin: (lat0 deg, lon0 deg, h0 m).
        noise: the noise model.
        fix_latency_s: delay between a fix's measurement and its fusion, s.
        closed_loop: the estimator is fed the filter's position (else its own).
        streams: the streams fused besides a fix ("imu", "baro").
        warnings: what was said about the log, in order.
    """

    t: Array
    truth: Array
    rot: Array
    accel: Array
    baro: Array | None
    baro_c0: float
    fix: Array | None
    fix_new: NDArray[np.bool_] | None
    x0: Array
    source_name: str
    stepper: Stepper | None
    outage: tuple[float, float] | None
    projection: Projection
    origin: tuple[float, float, float]
    noise: FusionNoise
    fix_latency_s: float
    closed_loop: bool
    streams: tuple[str, ...]
    warnings: tuple[str, ...]


def prepare_inputs(
    log: FlightLog,
    source: Any,
    *,
    outage: tuple[float, float] | None = None,
    projection: Projection = "wgs84",
    rate_hz: float | None = None,
    noise: FusionNoise | None = None,
    fix_latency_s: float = 0.0,
    origin: tuple[float, float, float] | None = None,
    closed_loop: bool = False,
    stacklevel: int = 2,
) -> ReplayInputs:
    """Checks a replay's arguments and puts every stream on the filter's clock.

    Validation, the ENU origin, the clock (an estimator's own, else the log's
    or a uniform ``rate_hz`` one), the IMU's mean world acceleration per step,
    the barometer aligned to the ground truth over the first
    ``noise.baro_align_s``, the real fix as local metres, and the initial
    state. Arguments as :func:`replay`; ``stacklevel`` is that of the warnings
    about the log. Creates the estimator's stepper (its network is not run).

    Raises:
        As :func:`replay`.
    """
    if not isinstance(log, FlightLog):
        raise TypeError(f"log: expected a snmnn.FlightLog, got {type(log).__name__}")
    noise = FusionNoise() if noise is None else noise
    if not isinstance(noise, FusionNoise):
        raise TypeError(f"noise: expected a FusionNoise, got {type(noise).__name__}")
    if projection not in PROJECTIONS:
        raise ValueError(f"projection: expected one of {PROJECTIONS}, got {projection!r}")
    if isinstance(source, str):
        if source != "gps":
            raise ValueError(f"source: expected 'gps', None or an Estimator, got {source!r}")
        estimator = None
        source_name = "gps"
    elif source is None:
        estimator = None
        source_name = "none"
    elif isinstance(source, BaseEstimator):
        estimator = source
        source_name = source.name
    elif callable(getattr(source, "stepper", None)):
        # any other object whose stepper(log) is a snmnn.contract.Stepper (a test double,
        # an estimator of one's own)
        estimator = source
        source_name = _estimator_name(source)
    else:
        raise TypeError(
            f"source: expected 'gps', None or an estimator (a snmnn.contract.BaseEstimator), "
            f"got {type(source).__name__}"
        )
    win = None if outage is None else _check_window(outage, "outage")
    if not (isinstance(fix_latency_s, (int, float)) and math.isfinite(fix_latency_s)
            and fix_latency_s >= 0):
        raise ValueError(f"fix_latency_s: expected finite seconds >= 0, got {fix_latency_s!r}")
    if rate_hz is not None and not (
        isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0
    ):
        raise ValueError(f"rate_hz: expected a positive finite rate in Hz or None, got {rate_hz!r}")
    where = f"{log.meta['source']}: " if log.meta.get("source") else ""
    if log.acc is None:
        raise ValueError(
            f"{where}acc: the log has no accelerometer stream; the EKF's prediction needs the IMU"
        )
    issued: list[str] = []

    def warn(msg: str) -> None:
        issued.append(msg)
        warnings.warn(msg, stacklevel=stacklevel + 1)

    given: Any = origin
    if given is None and log.origin is not None:
        given = log.origin
    elif given is None and log.gps_lla is not None and source_name != "none":
        # the fix and the ground truth must share a frame: anchor the fixes of the
        # first second on the ground truth (mean offset)
        first = tuple(geodesy.enu_to_geodetic(-log.pos[0], *log.gps_lla[0]))
        sel = log.t <= log.t[0] + 1.0
        off = np.mean(geodesy.geodetic_to_enu(log.gps_lla[sel], *first) - log.pos[sel], axis=0)
        given = tuple(float(v) for v in geodesy.enu_to_geodetic(off, *first))
        warn(
            f"{where}origin: the log has a GNSS fix but no ENU origin; taking the origin "
            f"that puts the fixes of its first second on pos (mean): {given}"
        )
    elif given is None:
        given = DEFAULT_ORIGIN
    try:
        vals = tuple(float(v) for v in given)
    except (TypeError, ValueError):
        raise ValueError(f"origin: expected (lat0 deg, lon0 deg, h0 m), got {given!r}") from None
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals) or abs(vals[0]) > 90:
        raise ValueError(f"origin: expected (lat0 deg, lon0 deg, h0 m), got {given!r}")
    org: tuple[float, float, float] = (vals[0], vals[1], vals[2])

    # --- the filter's clock and the streams on it
    stepper = None
    if estimator is not None:
        stepper = estimator.stepper(log)
        if not isinstance(stepper, Stepper):
            raise TypeError(f"source: {source_name}'s stepper(log) returned a "
                            f"{type(stepper).__name__}, not a snmnn.contract.Stepper "
                            "(t, truth, reset(), step(k, prev_pos))")
        t = np.asarray(stepper.t, dtype=np.float64)
        truth = np.asarray(stepper.truth, dtype=np.float64)
        if t.ndim != 1 or t.shape[0] < 2 or truth.shape != (t.shape[0], 3):
            raise ValueError(
                f"source: the stepper's t must be (M,) and truth (M, 3); got {t.shape}, {truth.shape}"
            )
        if rate_hz is not None:
            own = (t.shape[0] - 1) / (t[-1] - t[0])
            if abs(own - rate_hz) > 1e-6 * own:
                raise ValueError(
                    f"rate_hz: the estimator runs at {own:g} Hz and sets the filter's clock; "
                    f"got rate_hz={rate_hz!r} (give None)"
                )
        resample = True
    elif rate_hz is not None:
        t = log.t[0] + np.arange(math.floor(log.duration * rate_hz + 1e-9) + 1) / rate_hz
        resample = True
    else:
        t = log.t
        resample = False

    def on_clock(arr: Array) -> Array:
        return _interp(t, log.t, arr) if resample else arr

    if estimator is None:
        truth = on_clock(log.pos)
    quat = on_clock(log.quat)
    if resample:
        quat = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    m = t.shape[0]

    streams = ["imu"]
    baro = None
    baro_c0 = noise.baro
    if log.baro_alt is None:
        warn(f"{where}baro_alt: the log has no barometer; replaying without baro updates")
    else:
        baro_log = log.baro_alt
        n_align = log.t <= log.t[0] + noise.baro_align_s
        n_align[: min(2, len(log))] = True
        offset = float(np.median(baro_log[n_align] - log.pos[n_align, 2]))
        baro_c0 = 1.2533 * noise.baro / math.sqrt(int(n_align.sum()))
        baro = on_clock(baro_log) - offset
        streams.append("baro")

    # --- the real fix, as local metres
    fix: Array | None = None
    fix_new: NDArray[np.bool_] | None = None
    if source_name == "gps" or estimator is not None:
        if log.gps_lla is not None:
            lla = on_clock(log.gps_lla)
            new = np.ones(m, dtype=bool)
            new[1:] = np.any(lla[1:] != lla[:-1], axis=1)
        else:
            warn(
                f"{where}gps_lla: the log has no GNSS fix; making one from its ground truth "
                f"(pos) plus white noise ({noise.gps_h} m horizontal, {noise.gps_v} m vertical, "
                f"seed {noise.seed}) about origin {org}"
            )
            rng = np.random.default_rng(noise.seed)
            sd = np.array([noise.gps_h, noise.gps_h, noise.gps_v])
            lla = fix_from_local(truth + rng.standard_normal((m, 3)) * sd, org)
            new = np.ones(m, dtype=bool)
        fix = local_from_fix(lla, org, projection)
        fix_new = new

    x0 = np.zeros(10)
    x0[:3] = truth[0]
    x0[3:6] = _initial_velocity(log, t[0])
    return ReplayInputs(
        t=t, truth=truth, rot=rotation_matrices(quat), accel=_mean_world_accel(log.t, log.quat, log.acc, t),
        baro=baro, baro_c0=baro_c0, fix=fix, fix_new=fix_new, x0=x0, source_name=source_name,
        stepper=stepper, outage=win, projection=projection,
        origin=org,
        noise=noise, fix_latency_s=float(fix_latency_s), closed_loop=bool(closed_loop),
        streams=tuple(streams),
        warnings=tuple(issued),
    )


# ----------------------------------------------------------------- 2. the filter


@dataclass
class _Checkpoint:
    """The filter between two samples: everything the loop carries forward."""

    k: int
    x: Array
    P: Array
    pending: list[tuple[float, Array, Array, str]]
    aiding: str | None


class FusionFilter:
    """filterpy's EKF with this module's model: its F, B, Q, H and R matrices.

    The state and the model are those of the module documentation. The
    matrices are preallocated and set in place; a step is :meth:`predict`,
    then :meth:`queue` for each fix measured at it, then :meth:`update`
    (the barometer and the fixes that have arrived, gated if the noise model
    says so; a fix from another source than the last one fused resets the
    position if ``noise.source_reset``).

    Args:
        noise: the noise model (process noise, measurement noise, gates,
            initial standard deviations).
        x0: (10,) initial state: position m, velocity m/s, bias m/s^2, baro offset m.
        baro_c0: initial standard deviation of the baro offset, m.
        fix_latency_s: a fix measured at t_j is fused at the first step t_k >=
            t_j + fix_latency_s, moved back by constant velocity.
        lean: propagate and update with this class's own copy of filterpy's
            ``predict``/``update`` arithmetic (the same numpy operations in the
            same order, so the same bits, tested) without filterpy's per-call
            bookkeeping (prior/posterior copies, the measurement's deepcopy):
            the estimators' fused filters use it; the GPS and IMU-only rows,
            the filterpy reference, do not.

    Attributes:
        ekf: the filterpy ``ExtendedKalmanFilter`` (``x``, ``P``).
        r_gps: (3, 3) measurement noise of a GPS fix, m^2.
        pending: fixes measured but not yet fused: (t measured, local fix, R, source).
        aiding: the source of the last fix fused ("gps", "net") or None.
        resets: how many times the position was reset to a new source.
    """

    def __init__(self, noise: FusionNoise, x0: Array, baro_c0: float,
                 fix_latency_s: float = 0.0, *, lean: bool = False) -> None:
        self.noise = noise
        self.lean = bool(lean)
        self._eye10 = np.eye(10)
        ekf = ExtendedKalmanFilter(dim_x=10, dim_z=3)
        ekf.x = np.array(x0, dtype=np.float64)
        ekf.P = np.diag(
            np.r_[np.repeat([noise.pos0**2, noise.vel0**2, noise.bias0**2], 3), baro_c0**2]
        )
        self.ekf = ekf
        self._eye3 = np.eye(3)
        self._F = np.eye(10)
        self._B = np.zeros((10, 3))
        self._Q = np.zeros((10, 10))
        ekf.F, ekf.B, ekf.Q = self._F, self._B, self._Q
        self._qa, self._qb = noise.acc_noise**2, noise.acc_bias_rw**2
        self._qc = noise.baro_drift**2
        self._last_dt = -1.0
        # B and Q of each step length met (a uniform clock has a handful, differing in
        # their last bits), built once each
        self._by_dt: dict[float, tuple[Array, Array]] = {}
        self._f_pb = self._F[0:3, 6:9]
        self._f_vb = self._F[3:6, 6:9]

        self._h_baro = np.zeros((1, 10))
        self._h_baro[0, 2] = 1.0
        self._h_baro[0, 9] = 1.0
        self._r_baro = np.array([[noise.baro**2]])
        self._h_fix = np.zeros((3, 10))
        self._h_fix[:, :3] = self._eye3
        self._h_lag = self._h_fix[:, 3:6]
        self._last_lag = 0.0
        self.r_gps = np.diag([noise.gps_h**2, noise.gps_h**2, noise.gps_v**2])
        self._baro_z = np.zeros(1)
        self._h_both = np.vstack([self._h_fix, self._h_baro])
        self._r_both = np.zeros((4, 4))
        self._r_both[3, 3] = self._r_baro[0, 0]
        self._z_both = np.zeros(4)
        self.pending: list[tuple[float, Array, Array, str]] = []
        self._latency = float(fix_latency_s)
        self.aiding: str | None = None
        self.resets = 0

    @property
    def x(self) -> Array:
        """(10,) the state (the filter's own array: copy it to keep it)."""
        return self.ekf.x  # type: ignore[no-any-return]

    @property
    def P(self) -> Array:
        """(10, 10) the state covariance (the filter's own array)."""
        return self.ekf.P  # type: ignore[no-any-return]

    # the measurement models, as filterpy wants them (Jacobian, prediction)
    def _hj_baro(self, _x: Array) -> Array:
        return self._h_baro

    def _hx_baro(self, x: Array) -> Array:
        return self._h_baro @ x

    def _hj_fix(self, _x: Array) -> Array:
        return self._h_fix

    def _hx_fix(self, x: Array) -> Array:
        return self._h_fix @ x

    def _hj_both(self, _x: Array) -> Array:
        return self._h_both

    def _hx_both(self, x: Array) -> Array:
        return self._h_both @ x

    def predict(self, dt: float, rot: Array, accel: Array) -> None:
        """Propagates the state and covariance over one step.

        Args:
            dt: step length, s.
            rot: (3, 3) attitude at the step's start (body -> world).
            accel: (3,) mean world acceleration ``R f - g e_z`` over the step, m/s^2.
        """
        np.multiply(rot, -0.5 * dt * dt, out=self._f_pb)
        np.multiply(rot, -dt, out=self._f_vb)
        if dt != self._last_dt:
            eye3, F = self._eye3, self._F
            F[0:3, 3:6] = eye3 * dt
            bq = self._by_dt.get(dt)
            if bq is None:
                bq = self._by_dt[dt] = _process_matrices(dt, self._qa, self._qb, self._qc)
            self._B, self._Q = bq
            self.ekf.B, self.ekf.Q = bq
            self._last_dt = dt
        if self.lean:
            # filterpy's ExtendedKalmanFilter.predict, operation for operation
            ekf = self.ekf
            F = self._F
            ekf.x = np.dot(F, ekf.x) + np.dot(self._B, accel)
            ekf.P = np.dot(F, ekf.P).dot(F.T) + self._Q
        else:
            self.ekf.predict(u=accel)

    def _ekf_update(self, z: Array, h: Array, r: Array) -> None:
        """filterpy's ``ExtendedKalmanFilter.update(z, HJacobian, Hx, R=r)`` with the
        Jacobian ``h`` and ``Hx(x) = h @ x``, its arithmetic written out (the same
        operations in the same order) without its bookkeeping (the lean filter)."""
        ekf = self.ekf
        P = ekf.P
        if h is self._h_baro:
            self._baro_update(z, r)
            return
        pht = np.dot(P, h.T)
        s = np.dot(h, pht) + r
        # scipy's inverse (LU, then getri) of a 1 x 1 matrix is exactly 1 / s
        si = np.divide(1.0, s) if s.shape == (1, 1) else _inv(s)
        gain = pht.dot(si)
        hx = h @ ekf.x
        ekf.x = ekf.x + np.dot(gain, np.subtract(z, hx))
        i_kh = self._eye10 - np.dot(gain, h)
        ekf.P = np.dot(i_kh, P).dot(i_kh.T) + np.dot(gain, r).dot(gain.T)

    def _baro_update(self, z: Array, r: Array) -> None:
        """:meth:`_ekf_update` for the barometer (``H`` picks ``p_z + c``) with the products
        by H's zeros and ones, and its two-term sums, done directly: each is exact (a
        product by 0 or 1, or one rounded sum of two terms, in any order), so the
        bits are filterpy's; the dense products stay as filterpy computes them."""
        ekf = self.ekf
        P = ekf.P
        x = ekf.x
        pht = (P[:, 2] + P[:, 9]).reshape(10, 1)  # P H^T
        s = (pht[2] + pht[9]).reshape(1, 1) + r  # H P H^T + R
        gain = pht * np.divide(1.0, s)[0, 0]
        y = np.subtract(z, x[2] + x[9])
        ekf.x = x + gain[:, 0] * y[0]
        i_kh = self._eye10.copy()
        i_kh[:, 2] -= gain[:, 0]
        i_kh[:, 9] -= gain[:, 0]
        ekf.P = np.dot(i_kh, P).dot(i_kh.T) + np.dot(gain, r).dot(gain.T)

    def net_noise(self, tau_s: float) -> Array:
        """(3, 3) noise of the estimator's fix after ``tau_s`` s of dead reckoning, m^2."""
        h, v = self.noise.net_fix_sd(tau_s)
        return np.diag([h * h, h * h, v * v])

    def queue(self, t_measured: float, z: Array, r: Array, source: str = "gps") -> None:
        """A position fix measured at ``t_measured``: (3,) local ENU metres, (3, 3) noise
        m^2, and its source ("gps" or "net", the estimator)."""
        self.pending.append((t_measured, z, r, source))

    def _reset_position(self, z: Array, r: Array, lag: float, velocity: bool) -> None:
        """Position := the fix (moved forward by ``lag`` s at the filter's velocity), its
        covariance := the fix's, uncorrelated with the rest; ``velocity``: the
        velocity's covariance back to at least its initial one, uncorrelated too."""
        x = self.ekf.x.copy()
        x[:3] = z + lag * x[3:6]
        P = self.ekf.P.copy()
        P[:3, :] = 0.0
        P[:, :3] = 0.0
        P[:3, :3] = r
        if velocity:
            vv = np.maximum(P.diagonal()[3:6], self.noise.vel0**2)
            P[3:6, :] = 0.0
            P[:, 3:6] = 0.0
            P[3:6, 3:6] = np.diag(vv)
        self.ekf.x = x
        self.ekf.P = P
        self.resets += 1

    def gated(self, z: Array, h: Array, r: Array, gate: float | None) -> bool:
        """True if a measurement's innovation exceeds ``gate`` standard deviations on an axis."""
        if gate is None:
            return False
        y = z - h @ self.ekf.x
        s = np.einsum("ij,jk,ik->i", h, self.ekf.P, h) + np.diag(r)
        return bool(np.any(y * y > gate * gate * s))

    def update(self, tk: float, baro: float | None) -> tuple[bool, bool]:
        """Fuses the barometer sample (None: none) and every queued fix that has arrived by ``tk``.

        The barometer and the first fix are fused in one update (stacked z,
        block-diagonal R); further fixes each in their own.

        Returns:
            (a fix was fused, a fix was rejected by the gate).
        """
        noise = self.noise
        fused = rejected = False
        use_baro = baro is not None
        if use_baro:
            self._baro_z[0] = baro
            if noise.baro_gate is not None:
                use_baro = not self.gated(self._baro_z, self._h_baro, self._r_baro, noise.baro_gate)
        pending = self.pending
        while pending and pending[0][0] + self._latency <= tk + 1e-9:
            tm, z, r_fix, src = pending.pop(0)
            lag = tk - tm
            if lag != self._last_lag:
                np.multiply(self._eye3, -lag, out=self._h_lag)
                self._last_lag = lag
            if noise.source_reset and src != self.aiding and "net" in (src, self.aiding) and (
                    src == "net" or self.gated(z, self._h_fix, r_fix, noise.reset_gate)):
                # a new aiding source: start from it (EKF2's reset on aiding start)
                self._reset_position(z, r_fix, lag, velocity=src != "net")
                self.aiding = src
                fused = True
                continue
            if noise.fix_gate is not None and self.gated(z, self._h_fix, r_fix, noise.fix_gate):
                rejected = True
                continue
            if src == "net" and noise.net_fix_position_only:
                self._position_update(z, r_fix, lag == 0.0)
            elif use_baro:
                self._h_both[:3] = self._h_fix
                self._r_both[:3, :3] = r_fix
                self._z_both[:3] = z
                self._z_both[3] = self._baro_z[0]
                if self.lean:
                    self._ekf_update(self._z_both, self._h_both, self._r_both)
                else:
                    self.ekf.update(self._z_both, self._hj_both, self._hx_both, R=self._r_both)
                use_baro = False
            elif self.lean:
                self._ekf_update(z, self._h_fix, r_fix)
            else:
                self.ekf.update(z, self._hj_fix, self._hx_fix, R=r_fix)
            self.aiding = src
            fused = True
        if use_baro:
            if self.lean:
                self._ekf_update(self._baro_z, self._h_baro, self._r_baro)
            else:
                self.ekf.update(self._baro_z, self._hj_baro, self._hx_baro, R=self._r_baro)
        return fused, rejected

    def _position_update(self, z: Array, r: Array, no_lag: bool = False) -> None:
        """A fix that corrects the position only (Schmidt's consider-state update).

        The Kalman gain's rows of velocity, bias and baro offset are zeroed and
        the covariance is updated in Joseph form, which holds for any gain:
        the fix's errors are correlated over the outage, so it must not teach
        the filter a velocity. filterpy's update has no such option, so this
        one is written out (as filterpy writes its own).

        ``no_lag``: the fix is fused when measured, so ``H = [I, 0, 0]``; the
        products by H's zeros and ones are then taken directly (each exact: the
        same bits) and the linear solve calls numpy's kernel without its
        wrapper's checks (the same kernel: the same bits).
        """
        h = self._h_fix
        P = self.ekf.P
        if no_lag:
            x = self.ekf.x
            pht = P[:, :3]
            gain = _solve(P[:3, :3] + r, pht.T).T
            gain[3:] = 0.0
            x = x + gain @ (z - x[:3])
            i_kh = self._eye10.copy()
            i_kh[:, :3] -= gain
            self.ekf.x = x
            self.ekf.P = i_kh @ P @ i_kh.T + gain @ r @ gain.T
            return
        pht = P @ h.T
        gain = np.linalg.solve(h @ pht + r, pht.T).T
        gain[3:] = 0.0
        x = self.ekf.x + gain @ (z - h @ self.ekf.x)
        i_kh = np.eye(10) - gain @ h
        self.ekf.x = x
        self.ekf.P = i_kh @ P @ i_kh.T + gain @ r @ gain.T

    def checkpoint(self, k: int) -> _Checkpoint:
        """The filter's state before sample ``k`` (copies)."""
        return _Checkpoint(k, self.ekf.x.copy(), self.ekf.P.copy(), list(self.pending),
                           self.aiding)

    def restore(self, cp: _Checkpoint) -> None:
        """Resets the filter to a :meth:`checkpoint`."""
        self.ekf.x = cp.x.copy()
        self.ekf.P = cp.P.copy()
        self.pending = list(cp.pending)
        self.aiding = cp.aiding
        self._last_lag = math.nan


def _process_matrices(dt: float, qa: float, qb: float, qc: float) -> tuple[Array, Array]:
    """(10, 3) B and (10, 10) Q of one step of ``dt`` seconds (``qa``, ``qb``, ``qc``: the
    squared accelerometer noise density, bias random walk and baro drift)."""
    eye3 = np.eye(3)
    B = np.zeros((10, 3))
    Q = np.zeros((10, 10))
    B[0:3] = eye3 * (0.5 * dt * dt)
    B[3:6] = eye3 * dt
    Q[0:3, 0:3] = eye3 * (qa * dt**3 / 3)
    Q[0:3, 3:6] = Q[3:6, 0:3] = eye3 * (qa * dt**2 / 2)
    Q[3:6, 3:6] = eye3 * (qa * dt)
    Q[6:9, 6:9] = eye3 * (qb * dt)
    Q[9, 9] = qc * dt
    return B, Q


# --------------------------------------------------------------- 3. the loop


def _denied(inp: ReplayInputs) -> tuple[NDArray[np.bool_], NDArray[np.bool_], int, int]:
    """(denied, gps_at, net_from, net_to): the samples without the real fix, those
    with a real fix to fuse, and the samples net_from..net_to-1 the estimator is
    stepped over (m, 0 without an estimator or an outage)."""
    t, m = inp.t, inp.t.shape[0]
    win = inp.outage
    if win is None:
        denied = np.ones(m, dtype=bool) if inp.stepper is not None else np.zeros(m, dtype=bool)
    else:
        denied = (t > win[0]) & (t <= win[1])
    gps_at = np.zeros(m, dtype=bool) if inp.fix_new is None else inp.fix_new & ~denied
    net_from, net_to = m, 0
    if inp.stepper is not None:
        idx = np.flatnonzero(denied[1:]) + 1
        if idx.size:
            net_from, net_to = int(idx[0]), int(idx[-1]) + 1
    return denied, gps_at, net_from, net_to


def _open_loop_fixes(inp: ReplayInputs, net_from: int, net_to: int,
                     known: Mapping[tuple[int, int], Array] | None = None) -> Array:
    """The estimator's fixes at samples net_from..net_to-1 as local metres, open loop.

    Its outputs do not depend on the filter: a BaseStepper dead-reckons the whole
    stretch in one call (``free``: the same steps as one at a time) and the
    fixes go through the geodetic round trip in one batch (row by row the same
    kernel). ``known``: ``free(j0, j1)`` of this estimator on this log already
    computed, by (j0, j1).
    """
    stepper = inp.stepper
    assert isinstance(stepper, BaseStepper)
    ys = None if known is None else known.get((net_from - 1, net_to - 1))
    if ys is None:
        ys = np.asarray(stepper.free(net_from - 1, net_to - 1), dtype=np.float64)
    shape_ok = ys.shape == (net_to - net_from, 3)
    bad = ~np.all(np.isfinite(ys), axis=1) if shape_ok else np.ones(1, dtype=bool)
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"source: {inp.source_name}'s stepper returned {ys[j] if shape_ok else ys!r} at "
            f"sample {net_from + j}; expected a finite (3,) ENU position"
        )
    return local_from_fix(fix_from_local(ys, inp.origin), inp.origin, inp.projection)


def _stacked_plan(inp: ReplayInputs, start: _Checkpoint | None, stop: float | None,
                  known: Mapping[tuple[int, int], Array] | None = None
                  ) -> _fusion_batch.Plan | None:
    """A plan for :mod:`snmnn._fusion_batch` when this replay is one its stacks run."""
    if inp.stepper is None or inp.closed_loop or not isinstance(inp.stepper, BaseStepper):
        return None
    _, gps_at, net_from, net_to = _denied(inp)
    k_end = inp.t.shape[0] if stop is None else int(np.searchsorted(inp.t, stop, side="right"))
    noise = inp.noise
    p0 = np.diag(np.r_[np.repeat([noise.pos0**2, noise.vel0**2, noise.bias0**2], 3),
                       inp.baro_c0**2])
    plan = _fusion_batch.plan(inp, start, k_end, net_from, net_to, gps_at, p0)
    if plan is not None:
        plan.net_z = _open_loop_fixes(inp, net_from, net_to, known)
    return plan


def _run(
    inp: ReplayInputs,
    *,
    checkpoints: Sequence[float] = (),
    start: _Checkpoint | None = None,
    stop: float | None = None,
) -> tuple[FusionResult, dict[float, _Checkpoint]]:
    """Runs the filter over prepared inputs.

    Optionally keeps the filter's state after the last sample at or before each
    time in ``checkpoints``, starts from such a state (``start``) and stops
    after the last sample at or before ``stop``.
    """
    t, truth, stepper = inp.t, inp.truth, inp.stepper
    m = t.shape[0]
    # an estimator's fused filter is ours: filterpy's arithmetic without its bookkeeping
    filt = FusionFilter(inp.noise, inp.x0, inp.baro_c0, inp.fix_latency_s,
                        lean=stepper is not None)
    state = np.empty((m, 10))
    pos = state[:, :3]
    cov = np.empty((m, 10))
    fused = np.zeros(m, dtype=bool)
    rejected = np.zeros(m, dtype=bool)
    # where a fix is measured: the network's window, the real fix outside it
    win = inp.outage
    _, gps_at, net_from, net_to = _denied(inp)
    origin, projection, closed_loop = inp.origin, inp.projection, inp.closed_loop
    net_z: Array | None = None
    if stepper is not None and net_from < net_to:
        if not closed_loop and isinstance(stepper, BaseStepper):
            net_z = _open_loop_fixes(inp, net_from, net_to)
        else:
            # teacher-forced warm-up over 1 .. net_from-1 (its outputs are not fused);
            # batched where the stepper has it (every BaseStepper does)
            warm = getattr(stepper, "warm", None)
            if callable(warm):
                warm(net_from)
            else:
                stepper.reset()
                for j in range(1, net_from):
                    stepper.step(j, truth[j - 1].copy())
    tl = t.tolist()
    rot, accel, baro, fix = inp.rot, inp.accel, inp.baro, inp.fix
    own: Array | None = None  # the estimator's last output

    k_begin = 0
    if start is not None:
        k_begin = start.k
        filt.restore(start)
    k_end = m if stop is None else int(np.searchsorted(t, stop, side="right"))
    # checkpoint c is taken before the first sample with t > c
    take: dict[int, list[float]] = {}
    for c in checkpoints:
        take.setdefault(int(np.searchsorted(t, c, side="right")), []).append(float(c))
    saved: dict[float, _Checkpoint] = {}

    for k in range(k_begin, k_end):
        if k in take:
            snap = filt.checkpoint(k)
            for c in take[k]:
                saved[c] = snap
        tk = tl[k]
        if k > 0:
            filt.predict(tk - tl[k - 1], rot[k - 1], accel[k - 1])
            # the estimator's fix measured at this sample: its previous position is
            # the true one at the outage start, then its own last output (closed
            # loop: the filter's last posterior)
            if net_z is not None and net_from <= k < net_to:
                filt.queue(tk, net_z[k - net_from],
                           filt.net_noise(tl[k - 1] - tl[net_from - 1]), "net")
            elif stepper is not None and net_from <= k < net_to:
                if closed_loop:
                    prev = (start.x[:3].copy() if start is not None and k == k_begin
                            else pos[k - 1].copy())
                elif own is None or k == net_from:
                    prev = truth[k - 1].copy()
                else:
                    prev = own
                y = np.asarray(stepper.step(k, prev), dtype=np.float64)
                if y.shape != (3,) or not np.all(np.isfinite(y)):
                    raise ValueError(
                        f"source: {inp.source_name}'s stepper returned {y!r} at sample {k}; "
                        "expected a finite (3,) ENU position"
                    )
                own = y.copy()
                z = local_from_fix(fix_from_local(y, origin), origin, projection)
                filt.queue(tk, z, filt.net_noise(tl[k - 1] - tl[net_from - 1]), "net")
        if gps_at[k]:
            filt.queue(tk, fix[k], filt.r_gps)  # type: ignore[index]
        fused[k], rejected[k] = filt.update(tk, None if baro is None else baro[k])
        state[k] = filt.x
        cov[k] = filt.P.diagonal()

    for k in range(k_end, m + 1):
        if k in take:
            for c in take[k]:
                saved[c] = filt.checkpoint(k)
    sl = slice(k_begin, k_end)
    streams = inp.streams + (("fix",) if fused[sl].any() else ())
    if not np.all(np.isfinite(pos[sl])):
        raise FloatingPointError("the EKF diverged (non-finite state)")
    result = FusionResult(
        t=np.array(t[sl], dtype=np.float64),
        pos=state[sl, :3].copy(),
        vel=state[sl, 3:6].copy(),
        bias=state[sl, 6:9].copy(),
        cov=cov[sl, :9].copy(),
        baro_offset=np.column_stack([state[sl, 9], np.sqrt(cov[sl, 9])]),
        truth=np.array(truth[sl], dtype=np.float64),
        source=inp.source_name,
        outage=win,
        projection=projection,
        origin=origin,
        noise=inp.noise,
        streams_used=streams,
        warnings=inp.warnings,
        fix_fused=fused[sl].copy(),
        fix_rejected=rejected[sl].copy(),
    )
    return result, saved


# ------------------------------------------------------------------- replays


def replay(
    log: FlightLog,
    source: Any,
    *,
    outage: tuple[float, float] | None = None,
    projection: Projection = "wgs84",
    rate_hz: float | None = None,
    noise: FusionNoise | None = None,
    fix_latency_s: float = 0.0,
    origin: tuple[float, float, float] | None = None,
    closed_loop: bool = False,
) -> FusionResult:
    """Replay a flight through the EKF (see the module documentation for the model).

    Args:
        log: the flight. Needs ``acc`` (the IMU drives the prediction); uses
            ``baro_alt`` and ``gps_lla`` if present.
        source: the position fix: ``"gps"`` (the log's fix, or one made from
            its ground truth), ``None`` (no fix: IMU + baro), or an estimator
            (a :class:`snmnn.contract.BaseEstimator`, or any object whose
            ``stepper(log)`` is a :class:`snmnn.contract.Stepper`; SPEC §4
            ``fused``: its fix is its own dead reckoning, see the module
            documentation, with the noise of ``noise.net_fix_*``).
        outage: (t0, t1) seconds of log time without the real GPS, or None.
            The samples denied are those with ``t0 < t <= t1``: the fix at
            ``t0`` is the last one (as in the estimator's ``free`` mode, whose
            last true position is that of the last sample with
            ``t <= outage_start``), and the error at ``t1`` is still a
            dead-reckoned one. For ``"gps"`` no fix is fused in the window; for
            an estimator its fix replaces GPS in it (None: the whole flight).
        projection: how a geodetic fix becomes local metres, "wgs84" or "px4".
        rate_hz: filter rate for ``"gps"``/``None`` (the log is interpolated
            onto a uniform clock; None keeps the log's clock). An estimator
            sets the clock itself: give None or its rate.
        noise: noise model; None for the defaults of :class:`FusionNoise`.
        fix_latency_s: delay between a fix's measurement and its fusion, s.
        origin: (lat0 deg, lon0 deg, h0 m) of the log's ENU frame; None takes
            the log's; a log with a fix but no origin gets the origin that puts
            the fixes of its first second on ``pos`` on average (with a
            warning); else
            :data:`DEFAULT_ORIGIN`.
        closed_loop: an estimator is fed the filter's last fused position
            (the paper's loop) instead of its own last output.

    Returns:
        The fused track and its errors.

    Raises:
        ValueError: unknown source string or projection, an outage with
            ``t1 <= t0``, a log without ``acc``, a bad rate, latency or origin,
            or an estimator returning a non-finite or wrongly shaped position.
        TypeError: ``log`` not a FlightLog; a source that is neither a string,
            None nor an estimator, or whose stepper is not a Stepper;
            ``noise`` not a :class:`FusionNoise`.
        FloatingPointError: the filter's state became non-finite.
    """
    res, _ = _replay(log, source, outage=outage, projection=projection, rate_hz=rate_hz,
                     noise=noise, fix_latency_s=fix_latency_s, origin=origin,
                     closed_loop=closed_loop)
    return res


def replay_windows(
    log: FlightLog,
    sources: Sequence[Any],
    windows: Sequence[tuple[float, float]],
    *,
    rate_hz: float,
    projection: Projection = "wgs84",
    noise: FusionNoise | None = None,
    fix_latency_s: float = 0.0,
    origin: tuple[float, float, float] | None = None,
    closed_loop: bool = False,
) -> list[list[FusionResult]]:
    """Many GPS outages of one flight, each replayed only over its own window.

    The filter runs once over the flight fusing the real GPS fix (source
    ``"gps"``, no outage) and keeps its state at each window's start; each
    (source, window) is then replayed from that state to the window's end.
    Every result is therefore exactly the corresponding
    ``replay(log, source, outage=(t0, t1), rate_hz=rate_hz)`` restricted to
    the window (tested), at the cost of the window instead of the flight.

    Args:
        log: the flight.
        sources: each ``"gps"`` (no fix in the window: IMU + baro), ``None``
            (the same inside a window) or an estimator (its fix in the window).
        windows: (t0, t1) seconds: the last fix is fused at the last sample
            with t <= t0, none after it up to and including t1.
        rate_hz: the filter's clock (an estimator's own rate).
        projection, noise, fix_latency_s, origin, closed_loop: as :func:`replay`.

    Returns:
        ``results[i][j]`` for source i and window j, covering the samples
        t0 < t <= t1.
    """
    wins = [_check_window(w, "windows") for w in windows]
    out, _, _ = _replay_windows(log, sources, wins, [[noise] * len(wins) for _ in sources],
                             rate_hz=rate_hz, projection=projection, fix_latency_s=fix_latency_s,
                             origin=origin, closed_loop=closed_loop)
    return out


#: FusionNoise fields that only the estimator's fix uses (a GPS-fused pass ignores them)
_NET_FIELDS = ("net_fix_h", "net_fix_h_rate", "net_fix_v", "net_fix_v_rate",
               "net_fix_position_only", "source_reset", "reset_gate")


def _replay_windows(
    log: FlightLog,
    sources: Sequence[Any],
    wins: Sequence[tuple[float, float]],
    noises: Sequence[Sequence[FusionNoise | None]],
    *,
    rate_hz: float,
    projection: Projection,
    fix_latency_s: float,
    origin: tuple[float, float, float] | None,
    closed_loop: bool,
    whole_noises: Sequence[FusionNoise | None] | None = None,
    free: Sequence[Mapping[tuple[int, int], Array] | None] | None = None,
) -> tuple[list[list[FusionResult]], FusionResult, list[FusionResult | None]]:
    """:func:`replay_windows` with a noise model per source and window (``noises[i][j]``);
    they may differ only in the estimator fix's fields (:data:`_NET_FIELDS`).

    Also returns the GPS-fused pass the windows start from: it is
    ``replay(log, "gps", rate_hz=rate_hz)`` with these options, to the bit (a
    GPS-fused pass does not read the estimator fix's fields); and, with
    ``whole_noises``, for each estimator source i its replay over the whole
    flight (``replay(log, source, noise=whole_noises[i])`` with these
    options, to the bit; None for the other sources). ``free[i]``: estimator
    source i's free-mode predictions on this log already made, ``(j0, j1) ->
    stepper.free(j0, j1)``, used instead of running it again.

    Each source's inputs are prepared once (its stepper, its streams on the
    filter's clock) and shared by its windows, which differ only in the
    outage and the estimator fix's noise.
    """
    flat = [FusionNoise() if n is None else n for row in noises for n in row]
    pass_noise = flat[0] if flat else FusionNoise()
    for n in flat:
        if not isinstance(n, FusionNoise):
            raise TypeError(f"noise: expected a FusionNoise, got {type(n).__name__}")
        if replace(n, **{f: getattr(pass_noise, f) for f in _NET_FIELDS}) != pass_noise:
            raise ValueError("noise: the windows' noise models may differ only in the "
                             f"estimator fix's fields {_NET_FIELDS}")
    common = {"projection": projection, "fix_latency_s": fix_latency_s, "origin": origin}
    gps_pass, checkpoints = _replay(log, "gps", rate_hz=rate_hz, checkpoints=[w[0] for w in wins],
                                    noise=pass_noise, **common)  # type: ignore[arg-type]
    out: list[list[FusionResult | None]] = []
    whole: list[FusionResult | None] = [None] * len(sources)
    # open-loop estimator replays of the default fused mode run side by side (stacks of
    # equal length, :mod:`snmnn._fusion_batch`); the others one by one
    plans: list[_fusion_batch.Plan] = []
    slots: list[tuple[int, int]] = []  # (source, window; -1: the whole flight) of each plan
    for i, (src, row_noise) in enumerate(zip(sources, noises, strict=True)):
        row: list[FusionResult | None] = []
        is_est = src is not None and not isinstance(src, str)
        base: ReplayInputs | None = None
        ran: dict[tuple[float, float], FusionResult] = {}
        for j, ((t0, t1), noise) in enumerate(zip(wins, row_noise, strict=True)):
            if base is None:
                base = prepare_inputs(log, "gps" if src is None else src, outage=(t0, t1),
                                      rate_hz=None if is_est else rate_hz, closed_loop=closed_loop,
                                      noise=noise, stacklevel=3, **common)  # type: ignore[arg-type]
                inputs = base
            else:
                # what a log lacks was said once, by the first window's preparation
                inputs = replace(base, outage=(t0, t1),
                                 noise=FusionNoise() if noise is None else noise)
            known = None if free is None else free[i]
            plan = _stacked_plan(inputs, checkpoints[t0], t1, known) if is_est else None
            if plan is None and not is_est:
                # a window without the estimator's fix is the start of every longer window
                # from the same start: run the longest once, cut the others from it
                longest = max(b for a, b in wins if a == t0)
                if (t0, longest) not in ran:
                    ran[(t0, longest)], _ = _run(replace(inputs, outage=(t0, longest)),
                                                 start=checkpoints[t0], stop=longest)
                row.append(_prefix(ran[(t0, longest)], t1, inputs.noise))
            elif plan is None:
                res, _ = _run(inputs, start=checkpoints[t0], stop=t1)
                row.append(res)
            else:
                plans.append(plan)
                slots.append((i, j))
                row.append(None)
        out.append(row)
        if whole_noises is not None and is_est:
            wn = whole_noises[i]
            if base is None:
                base = prepare_inputs(log, src, outage=None, closed_loop=closed_loop, noise=wn,
                                      stacklevel=3, **common)  # type: ignore[arg-type]
            inputs = replace(base, outage=None, noise=FusionNoise() if wn is None else wn)
            plan = _stacked_plan(inputs, None, None, None if free is None else free[i])
            if plan is None:
                whole[i], _ = _run(inputs)
            else:
                plans.append(plan)
                slots.append((i, -1))
    for (i, j), res in zip(slots, _fusion_batch.run(plans), strict=True):
        if j < 0:
            whole[i] = res
        else:
            out[i][j] = res
    done = [[r for r in row if r is not None] for row in out]
    return done, gps_pass, whole


def _prefix(res: FusionResult, t1: float, noise: FusionNoise) -> FusionResult:
    """A GPS-denied replay cut after the last sample at or before ``t1``: the replay of
    the outage (t0, t1) from the same start, stopped there (the same samples, the same
    bits: the filter has seen nothing later)."""
    assert res.outage is not None
    c = int(np.searchsorted(res.t, t1, side="right"))
    fused = res.fix_fused[:c].copy()
    streams = tuple(s for s in res.streams_used if s != "fix") + (("fix",) if fused.any() else ())
    return replace(res, t=res.t[:c].copy(), pos=res.pos[:c].copy(), vel=res.vel[:c].copy(),
                   bias=res.bias[:c].copy(), cov=res.cov[:c].copy(),
                   baro_offset=res.baro_offset[:c].copy(), truth=res.truth[:c].copy(),
                   outage=(res.outage[0], float(t1)), noise=noise, streams_used=streams,
                   fix_fused=fused, fix_rejected=res.fix_rejected[:c].copy())


def _replay(
    log: FlightLog,
    source: Any,
    *,
    checkpoints: Sequence[float] = (),
    start: _Checkpoint | None = None,
    stop: float | None = None,
    **options: Any,
) -> tuple[FusionResult, dict[float, _Checkpoint]]:
    """:func:`replay` (``options`` are its keywords) with the checkpoints of :func:`_run`."""
    inputs = prepare_inputs(log, source, stacklevel=4, **options)
    return _run(inputs, checkpoints=checkpoints, start=start, stop=stop)


def _estimator_name(est: Any) -> str:
    """An estimator that is not a BaseEstimator: ``est.name`` if set, else "SN-MNN" /
    "MNN" from its ``gamma``, else the class name."""
    name = getattr(est, "name", None)
    if name:
        return str(name)
    if hasattr(est, "gamma"):
        return "MNN" if est.gamma is None else "SN-MNN"
    return type(est).__name__


def _mean_world_accel(t_log: Array, quat: Array, acc: Array, t: Array) -> Array:
    """(M-1, 3) mean of ``R f - g e_z`` (ENU m/s^2) over each step [t_k, t_k+1].

    The specific force is rotated into the world on the log's own clock and
    integrated there (trapezoid); each step takes the increment of that
    integral over its interval (a delta-velocity, as a flight controller
    downsamples its IMU), so running the filter slower than the log does not
    alias the IMU.
    """
    u = np.einsum("nij,nj->ni", rotation_matrices(quat), acc)
    u[:, 2] -= GRAVITY
    steps = np.diff(t_log)[:, None]
    integral = np.vstack([np.zeros((1, 3)), np.cumsum(0.5 * (u[1:] + u[:-1]) * steps, axis=0)])
    at_t = _interp(t, t_log, integral)
    return np.diff(at_t, axis=0) / np.diff(t)[:, None]


def _initial_velocity(log: FlightLog, t0: float) -> Array:
    """ENU m/s at ``t0``: the log's ``vel`` if present, else the LS slope of ``pos`` over 0.2 s."""
    if log.vel is not None:
        return _interp(np.array([t0]), log.t, log.vel)[0]
    sel = (log.t >= t0) & (log.t <= t0 + 0.2)
    if np.count_nonzero(sel) < 2:
        i = min(int(np.searchsorted(log.t, t0)), len(log) - 2)
        sel = np.zeros(len(log), dtype=bool)
        sel[i : i + 2] = True
    tt = log.t[sel] - log.t[sel].mean()
    pp = log.pos[sel] - log.pos[sel].mean(axis=0)
    return (tt @ pp) / (tt @ tt)
