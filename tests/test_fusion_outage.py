"""Around a GPS outage on simulated flights: the fused estimator is no worse than its free
run, and the returning GPS takes over at once (it did not when the fix's noise was constant
and the fused position was fed back)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from snmnn import fusion
from snmnn.demo import DemoConfig, demo_flights
from snmnn.estimator import prepare_log
from snmnn.evaluate import compare, summarise_windows, tile_windows, window_result
from snmnn.fusion import FusionNoise
from snmnn.logs import split_flights
from snmnn.models import adaptive_physics

WINDOWS = (2.0, 10.0)
#: the fused mode as it was: constant fix noise, every state updated, no source resets,
#: the filter's position fed back to the estimator
LEGACY = FusionNoise(net_fix_h=0.1, net_fix_v=0.1, net_fix_h_rate=0.0, net_fix_v_rate=0.0,
                     net_fix_position_only=False, source_reset=False)


@pytest.fixture(scope="module")
def setup():
    # the quick demo's kind of flights (random manual-style, a square, a circle)
    cfg = DemoConfig(patterns=("random",) * 3 + ("square", "circle"), duration_s=40.0)
    train, test = split_flights(demo_flights(cfg), ratio=(3, 2), seed=0)
    rec = adaptive_physics()
    rec.fit(train, epochs=0, progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        comp = compare(train, test, estimators={"physics": rec}, windows=WINDOWS)
    return train, test, rec, comp


def test_fused_is_never_worse_than_free_on_the_same_windows(setup) -> None:
    _, test, rec, comp = setup
    free, fused = comp.row("physics", "free"), comp.row("physics", "fused")
    for w in WINDOWS:
        assert fused.windows[w].n_windows == free.windows[w].n_windows > 0
        assert fused.windows[w].end_error <= free.windows[w].end_error, w
        assert fused.windows[w].rmse <= free.windows[w].rmse, w
    # the fused rows now start from what the estimator knows (no GPS error at the start):
    # the IMU-only filter's 2 s windows are metres off, the fused ones centimetres
    assert fused.windows[2.0].end_error < 0.2 < comp.row("EKF IMU+baro", "fused").windows[2.0].end_error
    # the same check fails for the fused mode as it was, on the same windows
    legacy = []
    for log in test:
        res = prepare_log(log, rec.rate_hz)
        tiles = [(w, j0, j1) for w in WINDOWS for j0, j1 in tile_windows(res.t, w, comp.warmup_s)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            out = fusion.replay_windows(log, [rec], [(res.t[j0], res.t[j1]) for _, j0, j1 in tiles],
                                        rate_hz=rec.rate_hz, noise=LEGACY, closed_loop=True)[0]
        legacy += [window_result(r.pos, res.pos, res.t, j0, j1, w) for (w, j0, j1), r in zip(tiles, out)]
    old = summarise_windows(legacy, WINDOWS)
    assert all(old[w].end_error > free.windows[w].end_error for w in WINDOWS)


def test_returning_gps_takes_over_at_once(setup) -> None:
    _, test, rec, comp = setup
    noise = FusionNoise().with_accuracy(comp.accuracy["physics"][10.0])
    slowest = {"new": 0.0, "legacy": 0.0}
    for log in test:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gps = fusion.replay(log, "gps", rate_hz=rec.rate_hz)
            runs = {"new": fusion.replay(log, rec, outage=(15.0, 25.0), noise=noise),
                    "legacy": fusion.replay(log, rec, outage=(15.0, 25.0), noise=LEGACY,
                                            closed_loop=True)}
        # "back": within twice the horizontal error the GPS-aided filter has on this flight
        level = 2 * float(np.sqrt(np.mean(np.sum(gps.error()[:, :2] ** 2, axis=1))))
        for name, r in runs.items():
            eh = np.linalg.norm(r.error()[:, :2], axis=1)
            beyond = np.flatnonzero((r.t > 25.0) & (eh > level))
            if beyond.size:
                slowest[name] = max(slowest[name], float(r.t[beyond[-1]] - 25.0))
        assert runs["new"].std[np.searchsorted(runs["new"].t, 25.0), :2].min() > \
            runs["legacy"].std[np.searchsorted(runs["legacy"].t, 25.0), :2].max()
    assert slowest["new"] < 0.5
    assert slowest["legacy"] > 2.0
