"""Evaluation protocol (SPEC §4): metrics, outage windows, and the comparison table.

Every figure says which mode produced it:

* ``teacher``: the true previous position is fed at every sample (one-step
  prediction, what the paper's 5.84 cm measures). Baselines: persistence and
  constant velocity.
* ``free``: dead reckoning. For whole-flight figures only the first position
  is known; in an outage window the true state at the window's anchor is
  known and nothing after it. Baselines: hold, constant-velocity
  extrapolation, physics dead reckoning (:mod:`snmnn.baselines`).
* ``fused``: an EKF (:func:`snmnn.fusion.replay` or any callable with its
  signature) fuses IMU, barometer and a position fix from the estimator (its
  free-mode dead reckoning in the outage, with a noise growing as its error
  does on the training flights), the log's GPS, or nothing.

Metrics (all in metres, ENU):

* whole-flight RMSE = sqrt(mean_k ||yhat_k - y_k||^2) over the resampled
  samples k = 1..N-1 of every test flight pooled, and the per-axis RMSEs;
* outage windows of ``window_s`` seconds, tiled over each test flight: the
  first anchor is the first sample at least ``warmup_s`` after the flight's
  start, each window covers the ``n = round(window_s * rate)`` samples after
  its anchor, and the next anchor is the previous window's last sample, so
  windows are back to back and never overlap; windows that would run past
  the flight's end are dropped (a flight shorter than ``warmup_s + window_s``
  has none). Per window: the error at its last sample, the sum of squared
  errors of its n samples, and the distance travelled (sum of the true
  step lengths ||y_k - y_{k-1}|| over its samples). Pooled over all windows of
  all flights: the mean end error, the RMSE over every in-window sample, and
  drift = 100 * sum(end errors) / sum(distances) (a ratio of sums: per-window
  ratios explode on windows spent hovering).
"""

from __future__ import annotations

import csv
import io
import math
import os
import textwrap
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from snmnn.baselines import (
    Physics,
    causal_velocity,
    constant_velocity,
    cv_extrapolation,
    hold,
    persistence,
)
from snmnn.contract import BaseEstimator, prepare_log
from snmnn.estimator import Estimator

if TYPE_CHECKING:
    from snmnn.logs import FlightLog

__all__ = [
    "DEFAULT_WINDOWS",
    "WARMUP_S",
    "Comparison",
    "Row",
    "WindowResult",
    "WindowSummary",
    "axis_rmse",
    "compare",
    "fusion_metrics",
    "imu_row_name",
    "rmse",
    "summarise_windows",
    "tile_windows",
    "window_errors",
    "window_result",
]

#: Outage window lengths, seconds.
DEFAULT_WINDOWS: tuple[float, ...] = (2.0, 10.0, 30.0, 60.0)
#: Seconds from a flight's start before its first outage window.
WARMUP_S = 3.0

FusionFn = Callable[..., Any]


def _pair(pred: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(pred, dtype=np.float64)
    y = np.asarray(truth, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape != y.shape or p.shape[0] == 0:
        raise ValueError(f"pred and truth: expected equal (M, 3) shapes with M >= 1, got {p.shape} "
                         f"and {y.shape}")
    return p, y


def rmse(pred: np.ndarray, truth: np.ndarray) -> float:
    """3-D RMSE sqrt(mean_k ||pred_k - truth_k||^2) of (M, 3) arrays, metres."""
    p, y = _pair(pred, truth)
    return float(np.sqrt(np.mean(np.sum((p - y) ** 2, axis=1))))


def axis_rmse(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(3,) per-axis RMSE (x, y, z) of (M, 3) arrays, metres."""
    p, y = _pair(pred, truth)
    return np.sqrt(np.mean((p - y) ** 2, axis=0))


def fusion_metrics(result: Any) -> dict[str, Any]:
    """Summary figures of one EKF replay (a :class:`snmnn.fusion.FusionResult`), metres throughout.

    Keys: ``source``, ``projection``, ``rmse`` (3-D, whole track),
    ``rmse_axes`` (east, north, up), ``max_error``, ``final_error`` (last
    sample), ``fixes_fused``, ``fixes_rejected``, ``streams_used``; with an
    outage that has samples also ``rmse_outage`` and ``outage_end_error``
    (the error at its last sample).
    """
    err = np.linalg.norm(result.error(), axis=1)
    out: dict[str, Any] = {
        "source": result.source,
        "projection": result.projection,
        "rmse": result.rmse(),
        "rmse_axes": result.rmse_axes().tolist(),
        "max_error": float(err.max()),
        "final_error": float(err[-1]),
        "fixes_fused": int(result.fix_fused.sum()),
        "fixes_rejected": int(result.fix_rejected.sum()),
        "streams_used": list(result.streams_used),
    }
    if result.outage is not None:
        mask = (result.t > result.outage[0]) & (result.t <= result.outage[1])
        if mask.any():
            out["rmse_outage"] = result.rmse("outage")
            out["outage_end_error"] = float(err[np.flatnonzero(mask)[-1]])
    return out


# -- outage windows -----------------------------------------------------------
def tile_windows(t: np.ndarray, window_s: float, warmup_s: float = WARMUP_S) -> list[tuple[int, int]]:
    """Back-to-back outage windows on a uniform clock (see the module docstring).

    Args:
        t: (N,) seconds, uniformly sampled.
        window_s: window length, seconds (> 0).
        warmup_s: time from t[0] to the first anchor, seconds (>= 0).

    Returns:
        (j0, j1) pairs: the anchor (last known sample) and the window's last
        sample; the window's samples are j0+1..j1, j1 - j0 = round(window_s * rate).
    """
    tt = np.asarray(t, dtype=np.float64)
    if tt.ndim != 1 or tt.shape[0] < 2:
        raise ValueError(f"t: expected shape (N,) with N >= 2, got {tt.shape}")
    if not (np.isfinite(window_s) and window_s > 0):
        raise ValueError(f"window_s: must be positive, got {window_s!r}")
    if not (np.isfinite(warmup_s) and warmup_s >= 0):
        raise ValueError(f"warmup_s: must be >= 0, got {warmup_s!r}")
    dt = float(np.median(np.diff(tt)))
    n = max(1, round(window_s / dt))
    j0 = int(np.searchsorted(tt - tt[0], warmup_s - 1e-9 * dt, side="left"))
    out = []
    while j0 + n <= tt.shape[0] - 1:
        out.append((j0, j0 + n))
        j0 += n
    return out


@dataclass(frozen=True)
class WindowResult:
    """Errors of one outage window.

    Attributes:
        window_s: nominal length, s. j0: anchor sample. j1: last sample.
        t_start: time of the anchor, s. end_error: ||yhat_{j1} - y_{j1}||, m.
        sq_error_sum: sum of ||yhat_k - y_k||^2 over k = j0+1..j1, m^2.
        n_samples: j1 - j0. distance: true distance travelled over the window, m.
    """

    window_s: float
    j0: int
    j1: int
    t_start: float
    end_error: float
    sq_error_sum: float
    n_samples: int
    distance: float

    @property
    def rmse(self) -> float:
        """RMSE inside the window, metres."""
        return math.sqrt(self.sq_error_sum / self.n_samples)


def window_result(pred: np.ndarray, truth: np.ndarray, t: np.ndarray, j0: int, j1: int,
                  window_s: float | None = None) -> WindowResult:
    """Errors of the predictions of samples j0+1..j1.

    Args:
        pred: (j1 - j0, 3) predictions of samples j0+1..j1, metres.
        truth: (N, 3) true positions, metres. t: (N,) seconds.
        j0: anchor. j1: last sample. window_s: nominal length (default t[j1] - t[j0]).
    """
    y = np.asarray(truth, dtype=np.float64)
    p = np.asarray(pred, dtype=np.float64)
    if not (0 <= j0 < j1 < y.shape[0]):
        raise ValueError(f"window: need 0 <= j0 < j1 < {y.shape[0]}, got ({j0}, {j1})")
    if p.shape != (j1 - j0, 3):
        raise ValueError(f"pred: expected shape ({j1 - j0}, 3) for samples {j0 + 1}..{j1}, got {p.shape}")
    e = p - y[j0 + 1 : j1 + 1]
    sq = np.sum(e * e, axis=1)
    dist = float(np.sum(np.linalg.norm(np.diff(y[j0 : j1 + 1], axis=0), axis=1)))
    tt = np.asarray(t, dtype=np.float64)
    w = float(tt[j1] - tt[j0]) if window_s is None else float(window_s)
    return WindowResult(w, int(j0), int(j1), float(tt[j0]), float(math.sqrt(sq[-1])), float(sq.sum()),
                        int(j1 - j0), dist)


def window_errors(track: np.ndarray | Callable[[int, int], np.ndarray], truth: np.ndarray,
                  t: np.ndarray, windows: Iterable[float] = DEFAULT_WINDOWS, *,
                  warmup_s: float = WARMUP_S) -> list[WindowResult]:
    """Tiles outage windows over one flight and measures each.

    Args:
        track: either (N, 3) predictions aligned with ``truth`` (one track for
            every window, row 0 unused), or a callable ``track(j0, j1)``
            returning the (j1 - j0, 3) predictions of samples j0+1..j1 made
            knowing the truth up to j0 (dead reckoning restarts per window).
        truth: (N, 3) true positions, metres. t: (N,) seconds, uniform.
        windows: window lengths, seconds.
        warmup_s: seconds before the first anchor.

    Returns:
        One :class:`WindowResult` per window, in order of length then time.
    """
    y = np.asarray(truth, dtype=np.float64)
    tt = np.asarray(t, dtype=np.float64)
    if y.ndim != 2 or y.shape[1] != 3 or tt.shape != (y.shape[0],):
        raise ValueError(f"truth and t: expected (N, 3) and (N,), got {y.shape} and {tt.shape}")
    if callable(track):
        fn = track
    else:
        arr = np.asarray(track, dtype=np.float64)
        if arr.shape != y.shape:
            raise ValueError(f"track: expected shape {y.shape} to match truth, got {arr.shape}")

        def fn(j0: int, j1: int) -> np.ndarray:
            return arr[j0 + 1 : j1 + 1]

    out = []
    for w in windows:
        for j0, j1 in tile_windows(tt, float(w), warmup_s):
            out.append(window_result(fn(j0, j1), y, tt, j0, j1, float(w)))
    return out


@dataclass(frozen=True)
class WindowSummary:
    """Pooled errors of every window of one length (module docstring).

    Attributes:
        window_s: length, s. n_windows: how many. end_error: mean end error, m.
        rmse: RMSE over every in-window sample, m. drift_pct: 100 * sum of end
        errors / sum of distances travelled (NaN without distance).
    """

    window_s: float
    n_windows: int
    end_error: float
    rmse: float
    drift_pct: float


def summarise_windows(results: Iterable[WindowResult],
                      windows: Iterable[float] = DEFAULT_WINDOWS) -> dict[float, WindowSummary]:
    """Pools window results by length; lengths with no window give NaNs and n_windows 0."""
    res = list(results)
    out = {}
    for w in windows:
        sel = [r for r in res if r.window_s == float(w)]
        if not sel:
            out[float(w)] = WindowSummary(float(w), 0, math.nan, math.nan, math.nan)
            continue
        end = float(np.mean([r.end_error for r in sel]))
        rm = math.sqrt(sum(r.sq_error_sum for r in sel) / sum(r.n_samples for r in sel))
        dist = sum(r.distance for r in sel)
        drift = 100.0 * sum(r.end_error for r in sel) / dist if dist > 0 else math.nan
        out[float(w)] = WindowSummary(float(w), len(sel), end, rm, drift)
    return out


# -- the comparison table -----------------------------------------------------
@dataclass
class Row:
    """One line of a :class:`Comparison`.

    Attributes:
        name: the estimator or baseline. mode: ``"teacher"``, ``"free"`` or ``"fused"``.
        rmse_3d, rmse_x, rmse_y, rmse_z: whole-flight RMSEs, m (NaN if not measured).
        windows: window length (s) -> :class:`WindowSummary` (empty in teacher mode).
    """

    name: str
    mode: str
    rmse_3d: float
    rmse_x: float
    rmse_y: float
    rmse_z: float
    windows: dict[float, WindowSummary] = field(default_factory=dict)


class _Acc:
    """Accumulates whole-flight squared errors and window results of one row."""

    def __init__(self) -> None:
        self.sq = np.zeros(3)
        self.n = 0
        self.windows: list[WindowResult] = []

    def add(self, pred: np.ndarray, truth: np.ndarray) -> None:
        p, y = _pair(pred, truth)
        self.sq += np.sum((p - y) ** 2, axis=0)
        self.n += p.shape[0]

    def merge(self, other: _Acc) -> None:
        """Adds another accumulator's figures (one flight's) to this one's."""
        self.sq += other.sq
        self.n += other.n
        self.windows.extend(other.windows)

    def row(self, name: str, mode: str, windows: Sequence[float], with_windows: bool) -> Row:
        if self.n:
            ax = np.sqrt(self.sq / self.n)
            r3 = float(np.sqrt(self.sq.sum() / self.n))
        else:
            ax, r3 = np.full(3, math.nan), math.nan
        summ = summarise_windows(self.windows, windows) if with_windows else {}
        return Row(name, mode, r3, float(ax[0]), float(ax[1]), float(ax[2]), summ)


def _fmt(v: float, digits: int) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def _wlabel(w: float) -> str:
    return f"{w:g}s"


@dataclass
class Comparison:
    """The evaluation table of :func:`compare`.

    Attributes:
        rows: the lines, teacher rows first, then free, then fused.
        windows: the window lengths, seconds.
        n_test_flights: number of test flights. rate_hz: evaluation rate, Hz.
        warmup_s: seconds before the first window of each flight.
        physics: the fitted physics baseline (c, k_d) or None.
        estimators: name -> the estimator evaluated.
        accuracy: name -> window length (s) -> the
            :class:`~snmnn.live.AccuracyModel` of its fix in outages of that
            length, calibrated on the training flights (empty without fused
            rows or training flights).
    """

    rows: list[Row]
    windows: tuple[float, ...]
    n_test_flights: int
    rate_hz: float
    warmup_s: float
    physics: Physics | None = None
    estimators: dict[str, BaseEstimator] = field(default_factory=dict)
    accuracy: dict[str, dict[float, Any]] = field(default_factory=dict)

    def row(self, name: str, mode: str) -> Row:
        """The row with this name and mode (KeyError if absent)."""
        for r in self.rows:
            if r.name == name and r.mode == mode:
                return r
        raise KeyError(f"no row ({name!r}, {mode!r}); rows: {[(r.name, r.mode) for r in self.rows]}")

    def columns(self) -> list[str]:
        """Column names of :meth:`records` (metres unless the name says %)."""
        cols = ["name", "mode", "rmse_3d_m", "rmse_x_m", "rmse_y_m", "rmse_z_m"]
        for w in self.windows:
            lab = f"{w:g}"
            cols += [f"n_windows_{lab}s", f"end_error_{lab}s_m", f"rmse_{lab}s_m", f"drift_{lab}s_pct"]
        return cols

    def records(self) -> list[dict[str, Any]]:
        """One dict per row with the keys of :meth:`columns`."""
        out = []
        for r in self.rows:
            d: dict[str, Any] = {"name": r.name, "mode": r.mode, "rmse_3d_m": r.rmse_3d,
                                 "rmse_x_m": r.rmse_x, "rmse_y_m": r.rmse_y, "rmse_z_m": r.rmse_z}
            for w in self.windows:
                s = r.windows.get(float(w))
                lab = f"{w:g}"
                d[f"n_windows_{lab}s"] = s.n_windows if s else 0
                d[f"end_error_{lab}s_m"] = s.end_error if s else math.nan
                d[f"rmse_{lab}s_m"] = s.rmse if s else math.nan
                d[f"drift_{lab}s_pct"] = s.drift_pct if s else math.nan
            out.append(d)
        return out

    def n_windows(self, window_s: float) -> int:
        """How many windows of this length the table has (the most of any row)."""
        return max((r.windows[float(window_s)].n_windows for r in self.rows
                    if float(window_s) in r.windows), default=0)

    def to_markdown(self, compact: bool = False, width: int = 100) -> str:
        """A Markdown table: RMSEs and window errors in metres, drift in %.

        Window lengths without any window (flights too short for them, n = 0)
        get no columns here; :meth:`records` and :meth:`to_csv` keep them
        (``n_windows_*`` 0, NaN errors) so that their columns do not depend on
        the flights.

        Args:
            compact: for a terminal: the 3-D RMSE and each window's mean end
                error, three decimals, the columns padded to line up, the rows
                at most ``width`` characters (long names are cut to fit, with
                "~" at the cut; still valid Markdown), units and window counts
                in the note below.
            width: the compact table's largest row width, characters.
        """
        wins = [float(w) for w in self.windows if self.n_windows(w) > 0]
        if compact:
            return self._compact(wins, width)
        head = ["name", "mode", "RMSE 3-D (m)", "x (m)", "y (m)", "z (m)"]
        for w in wins:
            lab = _wlabel(w)
            head += [f"{lab} end (m) [n={self.n_windows(w)}]", f"{lab} RMSE (m)", f"{lab} drift (%)"]
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in self.rows:
            cells = [r.name, r.mode] + [_fmt(v, 4) for v in (r.rmse_3d, r.rmse_x, r.rmse_y, r.rmse_z)]
            for w in wins:
                s = r.windows.get(w)
                cells += ([_fmt(s.end_error, 4), _fmt(s.rmse, 4), _fmt(s.drift_pct, 1)] if s
                          else ["-", "-", "-"])
            lines.append("| " + " | ".join(cells) + " |")
        note = (f"\n{self.n_test_flights} test flight(s) at {self.rate_hz:g} Hz; windows tiled back to "
                f"back after a {self.warmup_s:g} s warm-up; n = windows per length.")
        return "\n".join(lines) + "\n" + note + "\n"

    def _compact(self, wins: list[float], width: int) -> str:
        head = ["name", "mode", "RMSE"] + [f"{_wlabel(w)} end" for w in wins]
        body = []
        for r in self.rows:
            cells = [r.name, r.mode, _fmt(r.rmse_3d, 3)]
            for w in wins:
                s = r.windows.get(w)
                cells.append(_fmt(s.end_error, 3) if s else "-")
            body.append(cells)
        widths = [max(len(row[i]) for row in [head, *body]) for i in range(len(head))]
        # "| a | b |": the cells, three characters around each, one at the end
        spare = width - (sum(widths[1:]) + 3 * len(widths) + 1)
        widths[0] = max(min(widths[0], spare), len(head[0]))

        def line(cells: list[str]) -> str:
            out = []
            for i, (c, n) in enumerate(zip(cells, widths, strict=True)):
                if len(c) > n:
                    c = c[: n - 1] + "~"
                out.append(c.ljust(n) if i < 2 else c.rjust(n))
            return "| " + " | ".join(out) + " |"

        rule = "|" + "|".join("-" * (n + 1) + (":" if i >= 2 else "-")
                              for i, n in enumerate(widths)) + "|"
        counts = ", ".join(f"{self.n_windows(w)} of {w:g} s" for w in wins)
        note = (f"Metres. {self.n_test_flights} test flight(s) at {self.rate_hz:g} Hz; RMSE over "
                f"the whole flight, end = mean error at the end of the outage windows "
                f"({counts or 'none'}), tiled after a {self.warmup_s:g} s warm-up.")
        return "\n".join([line(head), rule] + [line(c) for c in body]) + "\n\n" + \
            textwrap.fill(note, width) + "\n"

    def to_csv(self, path: str | os.PathLike[str] | None = None) -> str:
        """The table as CSV text (columns of :meth:`columns`); also written to ``path`` if given."""
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=self.columns(), lineterminator="\n")
        writer.writeheader()
        for rec in self.records():
            writer.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in rec.items()})
        text = buf.getvalue()
        if path is not None:
            with open(path, "w", encoding="utf-8", newline="") as fh:
                fh.write(text)
        return text

    def to_frame(self) -> Any:
        """The table as a pandas DataFrame (ImportError if pandas is not installed)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Comparison.to_frame needs pandas: pip install pandas "
                              "(or use to_csv / to_markdown)") from None
        return pd.DataFrame(self.records(), columns=self.columns())


def imu_row_name(logs: Sequence[FlightLog]) -> str:
    """The name of the IMU-only EKF row, saying what it fused on these test flights.

    "EKF IMU+baro" when every flight has a barometer (``baro_alt``), "EKF IMU
    (no baro)" when none has, "EKF IMU (+baro on k of n flights)" when mixed.
    """
    logs = list(logs)
    k = sum(getattr(log, "baro_alt", None) is not None for log in logs)
    if k == len(logs):
        return "EKF IMU+baro"
    if k == 0:
        return "EKF IMU (no baro)"
    return f"EKF IMU (+baro on {k} of {len(logs)} flights)"


def _default_fusion() -> FusionFn | None:
    try:
        from snmnn.fusion import replay  # type: ignore[attr-defined]
    except ImportError:
        return None
    return replay  # type: ignore[no-any-return]


def _replay_kw(fuse: Any, source: Any, rate: float, noise: Any) -> dict[str, Any]:
    """The default replay runs ``"gps"``/None sources on the estimators' clock
    (an estimator sets its own) and an estimator with its calibrated noise;
    other fusion callables get no extra argument."""
    from snmnn import fusion as _fusion

    if fuse is not _fusion.replay:
        return {}
    if source is None or isinstance(source, str):
        return {"rate_hz": rate}
    return {} if noise is None else {"noise": noise}


def _on_clock(result: Any, t: np.ndarray) -> np.ndarray:
    """A fusion result's (M, 3) positions linearly interpolated onto t (N,)."""
    rt = np.asarray(result.t, dtype=np.float64)
    rp = np.asarray(result.pos, dtype=np.float64)
    if rp.ndim != 2 or rp.shape[1] != 3 or rt.shape != (rp.shape[0],):
        raise ValueError(f"fusion result: expected t (M,) and pos (M, 3), got {rt.shape} and {rp.shape}")
    return np.stack([np.interp(t, rt, rp[:, i]) for i in range(3)], axis=1)


def _name_estimators(estimators: Mapping[str, BaseEstimator] | Sequence[BaseEstimator]
                     ) -> dict[str, BaseEstimator]:
    items = list(estimators.items()) if isinstance(estimators, Mapping) else \
        [(None, e) for e in estimators]
    for i, (name, e) in enumerate(items):
        if not isinstance(e, BaseEstimator):
            where = f"estimators[{name!r}]" if name is not None else f"estimators[{i}]"
            raise TypeError(f"{where}: expected an estimator (a snmnn.contract.BaseEstimator), got "
                            f"{type(e).__name__}")
    if isinstance(estimators, Mapping):
        return dict(estimators)
    ests = [e for _, e in items]
    sn = [e for e in ests if isinstance(e, Estimator) and e.gamma is not None]
    named: dict[str, BaseEstimator] = {}
    for e in ests:
        if isinstance(e, Estimator) and e.gamma is not None and len(sn) > 1:
            base = f"SN-MNN (gamma={e.gamma:g})"
        else:
            base = e.name
        name, i = base, 2
        while name in named:
            name, i = f"{base} #{i}", i + 1
        named[name] = e
    return named


def _flight_rows(log: FlightLog, rate: float, named: dict[str, BaseEstimator], physics: Physics | None,
                 windows: tuple[float, ...], warmup_s: float, fuse: FusionFn | None,
                 keys: Sequence[tuple[str, str]], noises: Mapping[str, Any],
                 imu_row: str, baselines: bool = True) -> dict[tuple[str, str], _Acc]:
    """One test flight's errors, one accumulator per row (a task of :func:`compare`'s executor)."""
    acc = {k: _Acc() for k in keys}
    _evaluate_flight(log, rate, named, physics, windows, warmup_s, fuse, acc, noises, imu_row, baselines)
    return acc


def _evaluate_flight(log: FlightLog, rate: float, named: dict[str, BaseEstimator], physics: Physics | None,
                     windows: tuple[float, ...], warmup_s: float, fuse: FusionFn | None,
                     acc: dict[tuple[str, str], _Acc], noises: Mapping[str, Any],
                     imu_row: str, baselines: bool = True) -> None:
    """Adds one test flight's errors to every row's accumulator; without ``baselines``
    only the estimators' rows (each row's figures do not depend on the others)."""
    res = prepare_log(log, rate)
    t, y = res.t, res.pos
    n = len(t)
    tiles = [(w, j0, j1) for w in windows for j0, j1 in tile_windows(t, w, warmup_s)]

    def add_windows(key: tuple[str, str], fn: Callable[[int, int], np.ndarray]) -> None:
        for w, j0, j1 in tiles:
            acc[key].windows.append(window_result(fn(j0, j1), y, t, j0, j1, w))

    # each estimator's free-mode predictions, by (j0, j1): its fused replays dead-reckon
    # the same stretches open loop and take them from here
    free: dict[str, dict[tuple[int, int], np.ndarray]] = {}
    for name, est in named.items():
        st = est.stepper(log)
        if st.t.shape != t.shape or not np.array_equal(st.truth, y):
            raise ValueError(f"compare: {name} resamples {log.meta.get('source', 'a log')} "
                             "differently from the baselines")
        made = free[name] = {}

        def free_of(j0: int, j1: int, st: Any = st, made: dict[tuple[int, int], np.ndarray] = made
                    ) -> np.ndarray:
            out = made[(j0, j1)] = st.free(j0, j1)
            return out  # type: ignore[no-any-return]

        acc[(name, "teacher")].add(st.warm(n), y[1:])
        acc[(name, "free")].add(free_of(0, n - 1), y[1:])
        add_windows((name, "free"), free_of)
        if fuse is not None and est.FUSES_IMU:
            # a filter that fuses the IMU itself is its own fused estimate: an outer EKF
            # over its output would fuse the same IMU twice (and be worse than it)
            acc[(name, "fused")].add(st.free(0), y[1:])
            add_windows((name, "fused"), st.free)
    if baselines:
        vel = causal_velocity(res)  # the outage anchors may not see the future
        acc[("persistence", "teacher")].add(persistence(y), y[1:])
        acc[("constant velocity", "teacher")].add(constant_velocity(y), y[1:])
        acc[("hold", "free")].add(hold(y, 0, n - 1), y[1:])
        add_windows(("hold", "free"), lambda j0, j1: hold(y, j0, j1))
        key = ("constant-velocity extrapolation", "free")
        acc[key].add(cv_extrapolation(t, y, vel, 0, n - 1), y[1:])
        add_windows(key, lambda j0, j1: cv_extrapolation(t, y, vel, j0, j1))
        if physics is not None:
            key = ("physics dead reckoning", "free")
            acc[key].add(physics.rollout(res, 0, n - 1, vel), y[1:])
            rolled = physics.rollout_windows(res, [(j0, j1) for _, j0, j1 in tiles], vel)
            for (w, j0, j1), roll in zip(tiles, rolled):
                acc[key].windows.append(window_result(roll, y, t, j0, j1, w))

    sources: list[tuple[str, Any, Any]] = [(nm, e, e) for nm, e in named.items()
                                           if not e.FUSES_IMU]
    if baselines:
        sources += [(imu_row, None, "gps")]
    gps_pass = None
    if fuse is not None and sources:
        outages = [(float(t[j0]), float(t[j1])) for _, j0, j1 in tiles]
        from snmnn import fusion as _fusion

        if fuse is _fusion.replay and tiles:
            # one GPS-fused pass, then every window from its own start, with the fix's
            # noise calibrated on outages of the window's length; the pass is also the
            # "EKF GPS (no outage)" row (the same replay, run once)
            whole_noises = []
            for name, _, _ in sources:
                by_length = noises.get(name, {})
                whole_noises.append(by_length.get(max(by_length)) if by_length else None)
            per_window, gps_pass, wholes = _fusion._replay_windows(
                log, [ws for _, _, ws in sources], outages,
                [[noises.get(name, {}).get(w) for w, _, _ in tiles] for name, _, _ in sources],
                rate_hz=rate, projection="wgs84", fix_latency_s=0.0, origin=None,
                closed_loop=False, whole_noises=whole_noises,
                free=[free.get(name) for name, _, _ in sources])
            # the estimators' whole-flight replays come with their windows (the IMU-only
            # row's is of source None, replayed below)
            wholes = [w if ws is whole_src else None
                      for w, (_, whole_src, ws) in zip(wholes, sources, strict=True)]
        else:
            per_window = [[fuse(log, ws, outage=o) for o in outages] for _, _, ws in sources]
            wholes = [None] * len(sources)
        for (name, whole_src, _), results, pre in zip(sources, per_window, wholes, strict=True):
            by_length = noises.get(name, {})
            whole_noise = by_length.get(max(by_length)) if by_length else None
            if pre is None:
                pre = fuse(log, whole_src, outage=None,
                           **_replay_kw(fuse, whole_src, rate, whole_noise))
            whole = _on_clock(pre, t)
            acc[(name, "fused")].add(whole[1:], y[1:])
            for (w, j0, j1), r in zip(tiles, results):
                track = _on_clock(r, t)
                acc[(name, "fused")].windows.append(
                    window_result(track[j0 + 1 : j1 + 1], y, t, j0, j1, w))
    if fuse is not None and baselines:
        if gps_pass is None:
            gps_pass = fuse(log, "gps", outage=None, **_replay_kw(fuse, "gps", rate, None))
        gps = _on_clock(gps_pass, t)
        key = ("EKF GPS (no outage)", "fused")
        acc[key].add(gps[1:], y[1:])
        def gps_window(j0: int, j1: int, g: np.ndarray = gps) -> np.ndarray:
            return g[j0 + 1 : j1 + 1]

        add_windows(key, gps_window)


def compare(train: Sequence[FlightLog], test: Sequence[FlightLog], *,
            gammas: Sequence[float | None] = (1.0, None),
            estimators: Mapping[str, BaseEstimator] | Sequence[BaseEstimator] | None = None,
            windows: Sequence[float] = DEFAULT_WINDOWS, epochs: int = 50,
            fusion: FusionFn | bool | None = None, warmup_s: float = WARMUP_S,
            progress: bool = False, executor: Executor | None = None,
            **estimator_options: Any) -> Comparison:
    """Trains (if needed) and evaluates estimators against the baselines on test flights.

    Args:
        train: training FlightLogs (the physics baseline and any unfitted
            estimator are fitted on these only).
        test: test FlightLogs (whole flights, never seen in training).
        gammas: one Estimator per gamma is trained when ``estimators`` is
            None (None = the plain MNN); named "SN-MNN" and "MNN".
        estimators: instead of gammas, the estimators to evaluate (a name ->
            Estimator mapping or a sequence); unfitted ones are fitted on
            ``train`` for ``epochs``. All must share one ``rate_hz``.
        windows: outage window lengths, seconds.
        epochs: training epochs for the estimators trained here.
        fusion: an EKF replay callable ``fusion(log, source, outage=...)``
            returning an object with ``.t`` (M,) s and ``.pos`` (M, 3) ENU m;
            None uses :func:`snmnn.fusion.replay` when that module imports,
            False disables the fused rows. It is called with ``source`` an
            Estimator (the network's position is the fix), ``"gps"`` (the
            log's own fix) or None (IMU + barometer only), and ``outage`` None
            (the whole flight) or ``(t0, t1)`` seconds (no GPS fix inside).
            Rows: "<name>" fused (whole flight: ``(est, None)``; windows:
            ``(est, (t0, t1))``), "EKF IMU+baro" (``(None, None)``; windows:
            ``("gps", (t0, t1))``, GPS up to the outage and IMU + baro in it;
            named by :func:`imu_row_name`: "EKF IMU (no baro)" when no test
            flight has a barometer),
            "EKF GPS" (``("gps", None)`` for both, no outage: the upper bound).
            With the default replay each estimator's fix is fused with the
            noise of an :class:`~snmnn.live.AccuracyModel` calibrated on the
            training flights (:func:`~snmnn.live.calibrate_accuracy`, on
            outages of each window's length, every half window; the whole
            flight uses the longest window's), kept in
            :attr:`Comparison.accuracy`; without training flights, the
            uncalibrated defaults of :class:`~snmnn.fusion.FusionNoise`.
        warmup_s: seconds before each flight's first window.
        progress: progress bars (training epochs, test flights).
        executor: a :class:`concurrent.futures.Executor` the test flights are
            evaluated on, one task per flight (a process pool runs them in
            parallel: the EKF replays are Python and hold the GIL), and the
            accuracy calibrations, one task per estimator; None
            evaluates them one after another here. The table is the same to
            the bit either way (each flight's sums are added in flight order).
            With a process pool the estimators, the flights and ``fusion`` are
            pickled to the workers.
        **estimator_options: passed to :class:`Estimator` for the estimators
            trained here (hidden, features, target, rate_hz, lr, seed, ...).

    Returns:
        A :class:`Comparison`.
    """
    train, test = list(train), list(test)
    if not test:
        raise ValueError("compare: need at least one test flight, got none")
    if executor is not None and not isinstance(executor, Executor):
        raise TypeError(f"executor: expected a concurrent.futures.Executor or None, got "
                        f"{type(executor).__name__}")
    windows = tuple(float(w) for w in windows)
    if estimators is None:
        ests = [Estimator(gamma=g, **estimator_options) for g in gammas]
        named = _name_estimators(ests)
    else:
        if estimator_options:
            raise TypeError(f"compare: estimator options {sorted(estimator_options)} are only "
                            "used with gammas, not with estimators=")
        named = _name_estimators(estimators)
    for name, e in named.items():
        if not e.fitted:
            if not train:
                raise ValueError(f"compare: {name} is not fitted and no training flights were given")
            e.fit(train, epochs=epochs, progress=progress)
    rates = {e.rate_hz for e in named.values()}
    if len(rates) > 1:
        raise ValueError(f"compare: estimators run at different rates {sorted(rates)}; use one rate_hz")
    rate = rates.pop() if rates else float(estimator_options.get("rate_hz", 50.0))
    return _evaluate(train, test, named, rate, windows, _resolve_fusion(fusion), float(warmup_s),
                     progress, executor)


def _resolve_fusion(fusion: FusionFn | bool | None) -> FusionFn | None:
    """:func:`compare`'s ``fusion`` argument as the replay to run, or None (no fused rows)."""
    if fusion is None or fusion is True:
        fuse = _default_fusion()
        if fusion is True and fuse is None:
            raise ImportError("compare: fusion=True but snmnn.fusion.replay is not importable")
        return fuse
    if fusion is False:
        return None
    if callable(fusion):
        return fusion
    raise TypeError(f"fusion: expected a callable, None or False, got {type(fusion).__name__}")


def _evaluate(train: list[FlightLog], test: list[FlightLog], named: dict[str, BaseEstimator], rate: float,
              windows: tuple[float, ...], fuse: FusionFn | None, warmup_s: float, progress: bool,
              executor: Executor | None, baselines: bool = True) -> Comparison:
    """:func:`compare` of fitted estimators ``named`` on the clock ``rate``; without
    ``baselines`` only their rows (no baseline is run: a sweep runs them once for all
    its points, :func:`snmnn.sweep`), with no estimator only the baselines'."""
    # the physics baseline is fitted on the training flights; without them
    # (evaluating saved models only) its row is left out
    physics = Physics.fit([prepare_log(log, rate) for log in train]) if train and baselines else None
    # the accuracy of each estimator's fix, measured on outages of each window's
    # length in the training flights (its free-mode error growth); without
    # training flights the fused rows use FusionNoise's uncalibrated guess
    accuracy: dict[str, dict[float, Any]] = {}
    noises: dict[str, dict[float, Any]] = {}
    if fuse is not None and fuse is _default_fusion() and train:
        from snmnn.fusion import FusionNoise
        from snmnn.live.accuracy import calibrate_accuracies

        every = {w: max(1.0, w / 2) for w in windows}
        if executor is not None:
            # one task per estimator, on the flights' executor
            calibrating = {name: executor.submit(calibrate_accuracies, e, train, every)
                           for name, e in named.items()}
            for name in named:
                accuracy[name] = calibrating[name].result()
        else:
            for name, e in named.items():
                accuracy[name] = calibrate_accuracies(e, train, every)
        for name in named:
            noises[name] = {w: FusionNoise().with_accuracy(a) for w, a in accuracy[name].items()}

    imu_row = imu_row_name(test)
    keys: list[tuple[str, str]] = []
    for name in named:
        keys.append((name, "teacher"))
    if baselines:
        keys += [("persistence", "teacher"), ("constant velocity", "teacher")]
    for name in named:
        keys.append((name, "free"))
    if baselines:
        keys += [("hold", "free"), ("constant-velocity extrapolation", "free")]
    if physics is not None:
        keys.append(("physics dead reckoning", "free"))
    if fuse is not None:
        for name in named:
            keys.append((name, "fused"))
        if baselines:
            keys += [(imu_row, "fused"), ("EKF GPS (no outage)", "fused")]
    acc = {k: _Acc() for k in keys}

    args = (rate, named, physics, windows, warmup_s, fuse, keys, noises, imu_row, baselines)
    parts: Iterable[dict[tuple[str, str], _Acc]]
    if executor is None:
        parts = (_flight_rows(log, *args) for log in test)
    else:
        futures = [executor.submit(_flight_rows, log, *args) for log in test]
        parts = (f.result() for f in futures)
    if progress:
        from tqdm.auto import tqdm

        parts = tqdm(parts, total=len(test), desc="evaluating", unit="flight")
    for part in parts:
        # flight by flight, in order: the same sums as accumulating in place
        for k, a in acc.items():
            a.merge(part[k])

    rows = [acc[k].row(k[0], k[1], windows, with_windows=k[1] != "teacher") for k in keys]
    return Comparison(rows=rows, windows=windows, n_test_flights=len(test), rate_hz=rate,
                      warmup_s=float(warmup_s), physics=physics, estimators=named,
                      accuracy=accuracy)
