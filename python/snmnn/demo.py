"""The main job: the paper's experiment on simulated flights (``snmnn demo``).

Simulates the paper's kind of data set (random manual-style flights plus
autonomous squares and circles, a 1.1 kg 250-size quadrotor in mild wind),
splits it 3:2 by flight, trains the SN-MNN (gamma = 1) and the plain MNN in
the paper's configuration, fits the recommended estimator
(:func:`snmnn.recommended`: the odometry filter, the IMU with the rotor
drag and thrust as measurements; docs/odometry.md says why) and the one
recommended before it (:func:`snmnn.models.adaptive_physics`), evaluates
them against the baselines of SPEC §4 in teacher, free and fused modes,
and writes the table (Markdown, CSV, JSON) and the figures.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import sys
import time
import warnings
from concurrent.futures import BrokenExecutor, Executor, ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from snmnn.estimator import Estimator
from snmnn.evaluate import Comparison, compare
from snmnn.literals import Pattern
from snmnn.logs import FlightLog, split_flights
from snmnn.models import RECOMMENDED_EPOCHS, adaptive_physics, recommended
from snmnn.sim import simulate

__all__ = ["DemoConfig", "DemoResult", "demo_flights", "run_demo"]


@dataclass(frozen=True)
class DemoConfig:
    """What the demo flies and trains.

    Attributes:
        patterns: one simulated flight per entry.
        duration_s: length of each flight, s.
        epochs: training epochs of both networks.
        hidden: hidden layer widths.
        windows: outage window lengths, s.
        seed: seed of the flights, the split and the networks.
        fusion: evaluate the fused (EKF) rows too.
    """

    patterns: tuple[Pattern, ...] = ("random",) * 6 + ("square", "square", "circle", "circle")
    duration_s: float = 90.0
    epochs: int = 50
    hidden: tuple[int, ...] = (100,)
    windows: tuple[float, ...] = (2.0, 10.0, 30.0, 60.0)
    seed: int = 0
    fusion: bool = True

    @classmethod
    def quick(cls) -> DemoConfig:
        """A small run for a first look and for tests (well under 30 s)."""
        return cls(patterns=("random", "random", "random", "square", "circle"), duration_s=40.0,
                   epochs=5, hidden=(32,), windows=(2.0, 10.0, 30.0))


@dataclass
class DemoResult:
    """What :func:`run_demo` produced.

    Attributes:
        comparison: the evaluation table. sn, mnn: the trained estimators.
        files: name -> path of every file written. seconds: wall time per stage.
    """

    comparison: Comparison
    sn: Estimator
    mnn: Estimator
    recommended: Any
    train: list[FlightLog]
    test: list[FlightLog]
    files: dict[str, Path] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)


def demo_flights(config: DemoConfig) -> list[FlightLog]:
    """The simulated flights of the demo (deterministic for a config)."""
    return [simulate(p, config.duration_s, seed=config.seed * 1000 + i)
            for i, p in enumerate(config.patterns)]


def _figures(sn: Estimator, mnn: Estimator, rec: Any, log: FlightLog, out: Path,
             config: DemoConfig) -> tuple[dict[str, Path], float]:
    """Draws the figures of one test flight; returns name -> path and the seconds it took."""
    tic = time.perf_counter()
    from snmnn import plots

    files: dict[str, Path] = {}
    files["loss"] = out / "loss.png"
    plots.plot_loss({"SN-MNN (gamma=1)": sn.history, "MNN (no normalisation)": mnn.history},
                    title="Training loss with and without spectral normalisation",
                    path=files["loss"])
    name = log.meta.get("pattern", "test flight")
    sn_t = sn.predict(log, mode="teacher")
    # one GPS outage in the middle of the flight, as long as the longest window that fits
    t = sn_t.t
    span = t[-1] - t[0]
    length = max([w for w in config.windows if w <= 0.6 * span], default=0.3 * span)
    t0 = float(t[0] + 0.5 * (span - length))
    t1 = t0 + length
    sn_f = sn.predict(log, mode="free", outage_start=t0)
    mnn_f = mnn.predict(log, mode="free", outage_start=t0)
    inside = (sn_f.t > t0) & (sn_f.t <= t1)
    errors = {"SN-MNN (free)": np.where(inside, sn_f.error, np.nan),
              "MNN (free)": np.where(inside, mnn_f.error, np.nan)}
    rec_st = rec.stepper(log)
    j0 = int(np.searchsorted(rec_st.t, t0, side="right")) - 1
    j1 = int(np.searchsorted(rec_st.t, t1, side="right")) - 1
    rec_free = rec_st.free(j0, j1)
    rec_err = np.full(t.shape, np.nan)
    rec_err[j0:j1] = np.linalg.norm(rec_free - rec_st.truth[j0 + 1 : j1 + 1], axis=1)
    errors["recommended (free)"] = rec_err
    # the trajectory shows what the table grades: each estimate's free run inside the outage
    # (NaN outside it), on the truth's clock
    def in_outage(track: np.ndarray, tt: np.ndarray) -> np.ndarray:
        on = np.stack([np.interp(t, tt, track[:, i]) for i in range(3)], axis=1)
        on[~inside] = np.nan
        return on

    rec_track = np.full((t.shape[0], 3), np.nan)
    rec_track[j0:j1] = rec_free
    tracks = {"SN-MNN (free)": np.where(inside[:, None], sn_f.pos, np.nan),
              "MNN (free)": np.where(inside[:, None], mnn_f.pos, np.nan),
              "recommended (free)": rec_track}
    if config.fusion:
        from snmnn.fusion import replay

        fused = replay(log, sn, outage=(t0, t1))
        none = replay(log, "gps", outage=(t0, t1), rate_hz=sn.rate_hz)
        tracks["SN-MNN + EKF"] = in_outage(fused.pos, fused.t)
        runs = [("SN-MNN + EKF", fused)]
        # an estimator that fuses the IMU itself (the odometry filter) is its own fused
        # estimate, as in the table: a second EKF over it is not drawn
        if not rec.FUSES_IMU:
            rec_fused = replay(log, rec, outage=(t0, t1))
            tracks["recommended + EKF"] = in_outage(rec_fused.pos, rec_fused.t)
            runs.append(("recommended + EKF", rec_fused))
        for label, r in (*runs, ("EKF IMU+baro", none)):
            e = np.linalg.norm(r.error(), axis=1)
            errors[label] = np.interp(t, r.t, e)
    files["trajectory"] = out / "trajectory.png"
    plots.plot_trajectory(sn_t.truth, tracks, t=t, outage=(t0, t1),
                          title=f"Test flight ({name}), {length:g} s GPS outage",
                          path=files["trajectory"])
    files["error"] = out / "error.png"
    plots.plot_error(t, errors, outages=[(t0, t1)],
                     title=f"Position error during a {length:g} s GPS outage ({name})",
                     path=files["error"])
    return files, time.perf_counter() - tic


def _pool(tasks: int) -> Executor | None:
    """Worker processes for the demo's evaluation and figures (None on one core).

    One per task, up to one per core: the figures' task (matplotlib's import,
    then the drawing) is the longest single task, so it gets a core of its
    own and the evaluation's tasks share the others (with more workers than
    cores they would slow it down). Forked where the platform forks (Linux):
    the workers start at once with the package already imported, and run
    nothing but the tasks they are sent.
    """
    cores = os.cpu_count() or 1
    if cores < 2:
        return None
    workers = min(tasks, cores)
    if workers < 2:
        return None
    ctx = mp.get_context("fork") if sys.platform.startswith("linux") else None
    pool = None
    try:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx)
        for f in [pool.submit(os.getpid) for _ in range(workers)]:
            f.result()
    except (OSError, NotImplementedError, BrokenExecutor) as exc:
        # no worker processes here (a sandbox, a platform without them): one after another
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)
        warnings.warn(f"demo: no worker processes ({exc}); evaluating in this process",
                      stacklevel=3)
        return None
    return pool


def run_demo(out: str | os.PathLike[str] = "out/demo", *, quick: bool = False,
             config: DemoConfig | None = None, progress: bool = True,
             figures: bool = True, parallel: bool = True) -> DemoResult:
    """Runs the demo and writes its files to ``out``.

    Args:
        out: output folder (created).
        quick: use :meth:`DemoConfig.quick` (ignored when ``config`` is given).
        config: what to fly and train.
        progress: tqdm bars.
        figures: write the PNG figures.
        parallel: evaluate the test flights (one per task, and the accuracy
            calibrations, one per estimator) and draw the figures in worker
            processes, up to one per core (the same table and
            figures as one after another; on one core, or with False, they run
            here in turn). ``seconds`` then holds each stage's own time: the
            figures' overlaps the evaluation's.

    Returns:
        A :class:`DemoResult`; ``files`` has table.md, table.csv, results.json
        and the figures.
    """
    cfg = config or (DemoConfig.quick() if quick else DemoConfig())
    outdir = Path(out)
    outdir.mkdir(parents=True, exist_ok=True)
    seconds: dict[str, float] = {}
    tic = time.perf_counter()
    logs = demo_flights(cfg)
    train, test = split_flights(logs, ratio=(3, 2), seed=cfg.seed)
    seconds["simulate"] = time.perf_counter() - tic

    tic = time.perf_counter()
    sn = Estimator(gamma=1.0, hidden=list(cfg.hidden), seed=cfg.seed)
    mnn = Estimator(gamma=None, hidden=list(cfg.hidden), seed=cfg.seed)
    for est in (sn, mnn):
        est.fit(train, epochs=cfg.epochs, progress=progress)
    rec = recommended(seed=cfg.seed)
    rec.fit(train, epochs=RECOMMENDED_EPOCHS, progress=False)
    # the estimator recommended before the odometry filter, for comparison (no IMU needed)
    phys = adaptive_physics(seed=cfg.seed)
    phys.fit(train, epochs=RECOMMENDED_EPOCHS, progress=False)
    seconds["train"] = time.perf_counter() - tic

    # the test flights are evaluated in worker processes, one task each, and the figures
    # (which need only the trained estimators) drawn in another meanwhile
    pool = _pool(len(test) + int(figures)) if parallel else None
    try:
        drawn = None
        if figures and pool is not None:
            drawn = pool.submit(_figures, sn, mnn, rec, test[0], outdir, cfg)
        tic = time.perf_counter()
        comp = compare(train, test, estimators={"SN-MNN": sn, "MNN": mnn, "recommended": rec,
                                                "physics + adaptation": phys},
                       windows=cfg.windows, fusion=None if cfg.fusion else False,
                       progress=progress, executor=pool)
        seconds["evaluate"] = time.perf_counter() - tic
        files: dict[str, Path] = {}
        if figures:
            files, seconds["figures"] = (drawn.result() if drawn is not None else
                                         _figures(sn, mnn, rec, test[0], outdir, cfg))
    finally:
        if pool is not None:
            pool.shutdown()

    res = DemoResult(comparison=comp, sn=sn, mnn=mnn, recommended=rec, train=list(train),
                     test=list(test))
    res.files["table.md"] = outdir / "table.md"
    res.files["table.md"].write_text(comp.to_markdown(), encoding="utf-8")
    res.files["table.csv"] = outdir / "table.csv"
    comp.to_csv(res.files["table.csv"])
    res.files.update(files)
    res.seconds = seconds
    summary: dict[str, Any] = {
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in cfg.__dict__.items()},
        "flights": {"train": [lg.meta.get("pattern") for lg in train],
                    "test": [lg.meta.get("pattern") for lg in test]},
        "rows": [{k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                  for k, v in rec.items()} for rec in comp.records()],
        "seconds": seconds,
        "lipschitz_bound": {"SN-MNN": sn.net.lipschitz_bound(), "MNN": mnn.net.lipschitz_bound()},
        "recommended": {"estimator": f"{rec.name} (snmnn.recommended)", "config": rec.config},
    }
    res.files["results.json"] = outdir / "results.json"
    res.files["results.json"].write_text(json.dumps(summary, indent=2), encoding="utf-8")
    return res
