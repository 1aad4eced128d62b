"""The accuracy the live estimator states in every GPS_INPUT fix.

A linear envelope of the position error against dead-reckoning time tau (the
time the network has been fed its own output, 0 while GPS is good)::

    h_acc(tau) = h0 + h_rate * tau        (horizontal, metres)
    v_acc(tau) = v0 + v_rate * tau        (vertical, metres)

:func:`calibrate_accuracy` fits it to an estimator's measured free-mode
error growth on flights it was not trained on: h0 / v0 are a quantile of the
teacher-forced (one-step) errors, and the rates the smallest slopes that keep
that quantile of the dead-reckoning errors below the line at every tau. The
envelope is only as good as the flights it was measured on; a linear model
under-states a drift that grows faster than linearly over longer outages
than it was fitted on, which is why the live estimator also stops sending
fixes after ``max_outage_s``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from snmnn.contract import BaseEstimator
    from snmnn.logs import FlightLog

__all__ = ["AccuracyModel", "calibrate_accuracies", "calibrate_accuracy"]


@dataclass(frozen=True)
class AccuracyModel:
    """Stated horizontal / vertical accuracy as a function of dead-reckoning time.

    Attributes:
        h0, v0: accuracy while the network is teacher-forced, metres (> 0).
        h_rate, v_rate: growth per second of dead reckoning, m/s (>= 0).
        source: where the numbers come from (logged at start-up).
    """

    h0: float = 0.5
    h_rate: float = 1.0
    v0: float = 0.5
    v_rate: float = 0.5
    source: str = "uncalibrated default (conservative guess, not measured)"

    def __post_init__(self) -> None:
        for name in ("h0", "v0"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"accuracy {name}: must be a positive number of metres, got {v!r}")
        for name in ("h_rate", "v_rate"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"accuracy {name}: must be >= 0 m/s, got {v!r}")

    def __call__(self, tau_s: float) -> tuple[float, float]:
        """(h_acc, v_acc) in metres after ``tau_s`` seconds of dead reckoning."""
        tau = max(0.0, float(tau_s))
        return self.h0 + self.h_rate * tau, self.v0 + self.v_rate * tau


def _quantile_slope(tau: np.ndarray, err: np.ndarray, base: float, q: float) -> float:
    """Smallest b with quantile_q(err | tau) <= base + b tau in every 0.5 s bin of tau."""
    if tau.size == 0:
        return 0.0
    edges = np.arange(0.0, float(tau.max()) + 0.5, 0.5)
    rate = 0.0
    for lo in edges:
        sel = (tau > lo) & (tau <= lo + 0.5)
        if np.count_nonzero(sel) < 5:
            continue
        need = (float(np.quantile(err[sel], q)) - base) / max(lo + 0.5, 1e-9)
        rate = max(rate, need)
    return rate


def calibrate_accuracy(estimator: BaseEstimator, logs: Sequence[FlightLog], *, window_s: float = 10.0,
                       every_s: float = 2.0, quantile: float = 0.95) -> AccuracyModel:
    """Fits the accuracy envelope to an estimator's errors on held-out flights.

    Outages of ``window_s`` start every ``every_s`` seconds in each flight
    (free mode: teacher-forced up to the start, own output after it); their
    horizontal and vertical errors against the flight's truth, with the
    one-step teacher-mode errors, give the envelope (see the module docstring).

    Args:
        estimator: a fitted :class:`snmnn.Estimator`.
        logs: flights the estimator was not trained on (FlightLogs).
        window_s: length of each simulated outage, s.
        every_s: spacing of the outage starts, s.
        quantile: the error quantile the envelope bounds (0.5 < q < 1).

    Returns:
        The fitted :class:`AccuracyModel` (``source`` says how it was made).

    Raises:
        ValueError: no flight long enough for one window, or a bad quantile.
    """
    return calibrate_accuracies(estimator, logs, {window_s: every_s}, quantile=quantile)[window_s]


def calibrate_accuracies(estimator: BaseEstimator, logs: Sequence[FlightLog],
                         windows: Mapping[float, float], *,
                         quantile: float = 0.95) -> dict[float, AccuracyModel]:
    """:func:`calibrate_accuracy` for several outage lengths at once, with the same results.

    One stepper and one teacher-forced run per flight serve every length, and
    the outages that start at the same sample are dead-reckoned once, as long
    as the longest of them (a shorter one is the start of it: the same steps).

    Args:
        estimator: a fitted estimator.
        logs: flights the estimator was not trained on (FlightLogs).
        windows: window_s -> every_s (the outage length and the spacing of
            the outage starts, s).
        quantile: the error quantile the envelope bounds (0.5 < q < 1).

    Returns:
        window_s -> the :class:`AccuracyModel` ``calibrate_accuracy(estimator,
        logs, window_s=window_s, every_s=every_s, quantile=quantile)`` fits.

    Raises:
        ValueError: for the first length no flight is long enough for, or a bad quantile.
    """
    if not (0.5 < quantile < 1.0):
        raise ValueError(f"quantile: must be in (0.5, 1), got {quantile!r}")
    lengths = list(windows)
    parts: dict[float, tuple[list[np.ndarray], ...]] = {
        w: ([], [], [], [], []) for w in lengths}  # teach_h, teach_v, taus, err_h, err_v
    rate = estimator.rate_hz
    for log in logs:
        st = estimator.stepper(log)
        n = len(st)
        size = {w: round(w * rate) for w in lengths}
        fits = [w for w in lengths if n >= size[w] + 3]
        if not fits:
            continue
        starts = {w: range(1, n - size[w] - 1, max(1, round(windows[w] * rate))) for w in fits}
        longest: dict[int, int] = {}
        for w in fits:
            for j0 in starts[w]:
                longest[j0] = max(longest.get(j0, 0), size[w])
        runs = {j0: st.free(j0, j0 + m) for j0, m in sorted(longest.items())}
        pos = st.warm(n)
        d = pos - st.truth[1:]
        th, tv = np.hypot(d[:, 0], d[:, 1]), np.abs(d[:, 2])
        for w in fits:
            teach_h, teach_v, taus, err_h, err_v = parts[w]
            teach_h.append(th)
            teach_v.append(tv)
            m = size[w]
            for j0 in starts[w]:
                d = runs[j0][:m] - st.truth[j0 + 1: j0 + m + 1]
                # the first free sample is still fed the true position (tau = 0)
                taus.append(np.arange(m) / rate)
                err_h.append(np.hypot(d[:, 0], d[:, 1]))
                err_v.append(np.abs(d[:, 2]))
    out = {}
    for w in lengths:
        teach_h, teach_v, taus, err_h, err_v = parts[w]
        if not taus:
            raise ValueError(f"calibrate_accuracy: no flight is longer than one {w} s window")
        th, tv = np.concatenate(teach_h), np.concatenate(teach_v)
        tau, eh, ev = np.concatenate(taus), np.concatenate(err_h), np.concatenate(err_v)
        h0 = max(float(np.quantile(th, quantile)), 1e-3)
        v0 = max(float(np.quantile(tv, quantile)), 1e-3)
        out[w] = AccuracyModel(h0=h0, h_rate=_quantile_slope(tau, eh, h0, quantile),
                               v0=v0, v_rate=_quantile_slope(tau, ev, v0, quantile),
                               source=f"calibrated: q{quantile:g} of {len(taus)} outages of {w:g} s "
                                      f"on {len(logs)} flight(s)")
    return out
