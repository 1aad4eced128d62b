"""Sweeps of the Lipschitz bound gamma (and seeds) on any executor.

One training and evaluation per (gamma, seed) runs as one task on a
:class:`concurrent.futures.Executor`: local processes by default, a thread
pool (the Rust training releases the GIL, so threads scale too), or a Dask
``distributed`` cluster through ``client.get_executor()``::

    from distributed import Client
    client = Client("scheduler-address:8786")
    result = snmnn.sweep(train, test, gammas=[0.25, 0.5, 1, 2, 4, None],
                         executor=client.get_executor())

A task receives the flights by pickling (a FlightLog is a handful of numpy
arrays; nothing is re-simulated or re-read on the workers) and returns its
rows of the comparison table and the trained estimator. The baselines'
rows (the filterpy EKF replays among them, with ``fusion``) are one more
task, run once for all points.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from snmnn.contract import BaseEstimator
from snmnn.estimator import Estimator
from snmnn.evaluate import (
    DEFAULT_WINDOWS,
    WARMUP_S,
    Comparison,
    FusionFn,
    Row,
    _evaluate,
    _resolve_fusion,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from snmnn.logs import FlightLog

if TYPE_CHECKING:
    from snmnn.logs import FlightLog

__all__ = ["SweepResult", "sweep", "sweep_name"]

#: Keyword arguments of Estimator that pass through sweep().
_ESTIMATOR_ARGS = {"hidden", "features", "target", "rate_hz", "norm", "output_memory", "lr",
                   "lr_memory", "power_iterations"}


def sweep_name(gamma: float | None, seed: int, kind: str = "SN-MNN") -> str:
    """The row name of one sweep point (``kind`` names the estimator with a network:
    "SN-MNN" for the paper's, whose gamma None is the plain "MNN")."""
    if kind == "SN-MNN":
        return f"{'MNN' if gamma is None else f'SN-MNN (gamma={gamma:g})'} seed={seed}"
    return f"{kind} ({'plain MNN' if gamma is None else f'gamma={gamma:g}'}) seed={seed}"


@dataclass
class SweepResult(Comparison):
    """A :class:`Comparison` with one estimator row per (gamma, seed) and the
    baselines once, plus what is needed to plot a metric against gamma.

    Attributes:
        gammas: the swept gammas (None = plain MNN). seeds: the seeds.
    """

    gammas: tuple[float | None, ...] = ()
    seeds: tuple[int, ...] = ()
    points: dict[str, tuple[float | None, int]] = field(default_factory=dict)
    kind: str = "SN-MNN"

    def metric(self, mode: str = "teacher", metric: str | None = None,
               window: float | None = None) -> dict[int, list[float]]:
        """seed -> the metric per gamma (in ``gammas`` order).

        Args:
            mode: "teacher", "free" or "fused". metric: a :class:`Row`
                attribute ("rmse_3d", ...) or, with ``window``, one of
                "end_error", "rmse", "drift_pct" of that window length. Default:
                "rmse_3d", or "end_error" with a window.
        """
        if metric is None:
            metric = "rmse_3d" if window is None else "end_error"
        out: dict[int, list[float]] = {}
        for seed in self.seeds:
            vals = []
            for g in self.gammas:
                try:
                    r = self.row(sweep_name(g, seed, self.kind), mode)
                except KeyError:
                    vals.append(math.nan)
                    continue
                if window is None:
                    vals.append(float(getattr(r, metric)))
                else:
                    s = r.windows.get(float(window))
                    vals.append(float(getattr(s, metric)) if s else math.nan)
            out[seed] = vals
        return out

    def plot(self, path: str | os.PathLike[str] | None = None, *, modes: Sequence[str] = ("teacher", "free"),
             window: float | None = None, metric: str | None = None) -> Figure:
        """RMSE (or a window metric) per gamma, one line per mode and seed.

        Without ``window`` the whole-flight 3-D RMSE; with it, the mean end
        error of that window length (or ``metric``). Returns the Figure.
        """
        from snmnn.plots import plot_gamma_sweep

        series: dict[str, list[float]] = {}
        for mode in modes:
            m = metric or ("rmse_3d" if window is None else "end_error")
            for seed, vals in self.metric(mode, m, window).items():
                label = f"{mode}" + (f" {window:g} s" if window is not None else "")
                series[label + (f" seed={seed}" if len(self.seeds) > 1 else "")] = vals
        what = "3-D RMSE" if window is None else f"{window:g} s window {metric or 'end error'}"
        return plot_gamma_sweep(list(self.gammas), series, title=f"{what} per gamma",
                                ylabel=f"{what} (m)", path=path)


#: The estimator kinds sweep() builds by name: name -> make(gamma, seed, **options).
def _make_paper(gamma: float | None, seed: int, **kw: Any) -> BaseEstimator:
    return Estimator(gamma=gamma, seed=seed, **kw)


def _make_hybrid(gamma: float | None, seed: int, **kw: Any) -> BaseEstimator:
    from snmnn.models import hybrid

    if kw:
        raise TypeError(f"sweep: estimator='hybrid' takes no options, got {sorted(kw)}")
    return hybrid(seed=seed, gamma=gamma)


KINDS: dict[str, Callable[..., BaseEstimator]] = {"paper": _make_paper, "hybrid": _make_hybrid}


def _one(train: list[FlightLog], test: list[FlightLog], gamma: float | None, seed: int,
         est_kwargs: dict[str, Any], epochs: int, windows: tuple[float, ...], warmup_s: float,
         fuse: FusionFn | None, rate: float, make: Callable[..., BaseEstimator] = _make_paper,
         kind: str = "SN-MNN") -> tuple[list[Row], BaseEstimator]:
    """One sweep point (runs on a worker): its estimator trained and its rows of the
    table on the sweep's clock ``rate`` (the baselines are run once on it, by
    :func:`_baselines`)."""
    est = _made(make(gamma, seed, **est_kwargs))
    if float(est.rate_hz) != rate:
        raise ValueError(f"sweep: the estimators run at different rates ({rate:g} Hz and "
                         f"{float(est.rate_hz):g} Hz for gamma={gamma}, seed={seed}); use one rate_hz")
    est.fit(train, epochs=epochs, progress=False)
    name = sweep_name(gamma, seed, kind)
    comp = _evaluate(train, test, {name: est}, rate, windows, fuse, warmup_s,
                     progress=False, executor=None, baselines=False)
    return comp.rows, est


def _made(est: Any) -> BaseEstimator:
    """``est``, checked to be what an estimator factory must return."""
    if not isinstance(est, BaseEstimator):
        raise TypeError(f"sweep: the estimator factory returned a {type(est).__name__}, not an estimator")
    return est


def _baselines(train: list[FlightLog], test: list[FlightLog], rate: float, windows: tuple[float, ...],
               warmup_s: float, fuse: FusionFn | None) -> Comparison:
    """The baselines' rows of a sweep on the points' clock, once for all points (a task)."""
    return _evaluate(train, test, {}, rate, windows, fuse, warmup_s, progress=False, executor=None)


def sweep(train: Sequence[FlightLog], test: Sequence[FlightLog], gammas: Sequence[float | None], *,
          seeds: Sequence[int] = (0,), executor: cf.Executor | None = None, epochs: int = 50,
          windows: Sequence[float] = DEFAULT_WINDOWS, warmup_s: float = WARMUP_S,
          fusion: FusionFn | bool | None = False, progress: bool = True,
          estimator: str | Callable[..., BaseEstimator] = "paper",
          **estimator_options: Any) -> SweepResult:
    """Trains and evaluates one estimator per (gamma, seed).

    Args:
        train, test: FlightLogs (split by flight).
        gammas: Lipschitz bounds; None is the plain MNN.
        seeds: network seeds (initialisation and shuffling).
        executor: where the tasks run; default a process pool with one
            worker per core (closed when done). Any
            ``concurrent.futures.Executor`` works, e.g. a Dask client's
            ``get_executor()`` or a ``ThreadPoolExecutor``.
        epochs: training epochs per point.
        windows, warmup_s: outage windows of the evaluation (SPEC §4).
        fusion: passed to :func:`snmnn.evaluate.compare` (False: no EKF rows).
        progress: a tqdm bar over finished points.
        estimator: which estimator each point trains: ``"paper"`` (the
            SN-MNN :class:`snmnn.Estimator`, the default), ``"hybrid"``
            (:func:`snmnn.models.hybrid`: Eq. (1) with a residual SN-MNN), or
            any picklable ``make(gamma, seed, **estimator_options)``
            returning an unfitted :class:`snmnn.BaseEstimator` with a network.
        **estimator_options: Estimator arguments (hidden, features, target,
            rate_hz, norm, lr, ...) for ``"paper"``, or passed to ``make``.

    Returns:
        A :class:`SweepResult` (a Comparison: the table of every point and the
        baselines), with ``estimators`` holding every trained Estimator.
    """
    if isinstance(estimator, str):
        if estimator not in KINDS:
            raise ValueError(f"estimator: expected one of {sorted(KINDS)} or a callable, got {estimator!r}")
        make = KINDS[estimator]
        kind = {"paper": "SN-MNN", "hybrid": "hybrid"}[estimator]
    elif callable(estimator):
        make = estimator
        kind = str(getattr(estimator, "__name__", "estimator"))
    else:
        raise TypeError(f"estimator: expected a kind name or a callable, got {type(estimator).__name__}")
    unknown = set(estimator_options) - _ESTIMATOR_ARGS
    if make is _make_paper and unknown:
        raise TypeError(f"sweep: unknown options {sorted(unknown)}; Estimator options are "
                        f"{sorted(_ESTIMATOR_ARGS)}")
    gammas = tuple(None if g is None else float(g) for g in gammas)
    for g in gammas:
        if g is not None and not (math.isfinite(g) and g > 0):
            raise ValueError(f"gammas: every gamma must be positive and finite or None, got {g}")
    seeds = tuple(int(s) for s in seeds)
    if not gammas or not seeds:
        raise ValueError("sweep: need at least one gamma and one seed")
    train, test = list(train), list(test)
    if not train or not test:
        raise ValueError(f"sweep: need training and test flights, got {len(train)} and {len(test)}")
    points = [(g, s) for g in gammas for s in seeds]
    fuse = _resolve_fusion(fusion)
    windows = tuple(float(w) for w in windows)
    # the clock every point's estimator runs on (the baselines run on it once)
    rate = float(_made(make(gammas[0], seeds[0], **estimator_options)).rate_hz)
    own = executor is None
    if own:
        workers = min(len(points), os.cpu_count() or 1)
        executor = cf.ProcessPoolExecutor(max_workers=workers)
    assert executor is not None
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(points), desc="sweep", unit="point")
    try:
        futures = {executor.submit(_one, train, test, g, s, dict(estimator_options), int(epochs),
                                   windows, float(warmup_s), fuse, rate, make, kind): (g, s)
                   for g, s in points}
        # the baselines once (with fused rows, their EKF replays would otherwise run again
        # for every point), after the points so that they fill a worker's idle end
        base_future = executor.submit(_baselines, train, test, rate, windows, float(warmup_s), fuse)
        results: dict[tuple[float | None, int], tuple[list[Row], BaseEstimator]] = {}
        for fut in cf.as_completed(futures):
            results[futures[fut]] = fut.result()
            if bar is not None:
                bar.update(1)
        base = base_future.result()
    finally:
        if bar is not None:
            bar.close()
        if own:
            executor.shutdown(wait=True)
    est_rows = [r for p in points for r in results[p][0]]
    order = {"teacher": 0, "free": 1, "fused": 2}
    rows = sorted(est_rows + base.rows, key=lambda r: order.get(r.mode, 3))
    return SweepResult(rows=rows, windows=base.windows, n_test_flights=base.n_test_flights,
                       rate_hz=base.rate_hz, warmup_s=base.warmup_s, physics=base.physics,
                       estimators={sweep_name(g, s, kind): results[(g, s)][1] for g, s in points},
                       gammas=gammas, seeds=seeds,
                       points={sweep_name(g, s, kind): (g, s) for g, s in points}, kind=kind)
