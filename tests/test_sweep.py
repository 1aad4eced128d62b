"""gamma sweeps on a process pool, a thread pool and a Dask cluster."""

from __future__ import annotations

import concurrent.futures as cf
import math

import numpy as np
import pytest
import snmnn
from snmnn.sweep import SweepResult, sweep_name


@pytest.fixture(scope="module")
def flights():
    logs = [snmnn.simulate(p, 25.0, seed=i) for i, p in enumerate(["random", "circle", "random", "square"])]
    return snmnn.split_flights(logs, ratio=(1, 1), seed=0)


OPTS = {"epochs": 2, "hidden": [8], "windows": (2.0, 10.0), "progress": False}


def _check(result, gammas, seeds=(0,)):
    assert isinstance(result, SweepResult)
    assert isinstance(result, snmnn.evaluate.Comparison)
    for g in gammas:
        for s in seeds:
            for mode in ("teacher", "free"):
                r = result.row(sweep_name(g, s), mode)
                assert math.isfinite(r.rmse_3d) and r.rmse_3d > 0
    # baselines appear once
    assert [r.name for r in result.rows].count("persistence") == 1
    assert set(result.estimators) == {sweep_name(g, s) for g in gammas for s in seeds}
    for name, est in result.estimators.items():
        g, _ = result.points[name]
        assert est.gamma == g and est.fitted


def test_thread_pool_matches_serial_results(flights):
    train, test = flights
    gammas = [0.5, None]
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        a = snmnn.sweep(train, test, gammas, executor=ex, **OPTS)
    with cf.ThreadPoolExecutor(max_workers=1) as ex:
        b = snmnn.sweep(train, test, gammas, executor=ex, **OPTS)
    _check(a, gammas)
    # training is deterministic, so the executor does not change any figure
    assert a.to_csv() == b.to_csv()


def test_default_process_pool_and_seeds(flights, tmp_path):
    train, test = flights
    res = snmnn.sweep(train, test, [1.0, 2.0], seeds=(0, 1), **OPTS)
    _check(res, [1.0, 2.0], seeds=(0, 1))
    m = res.metric("teacher")
    assert set(m) == {0, 1} and all(len(v) == 2 for v in m.values())
    # different seeds give different networks
    w0 = res.estimators[sweep_name(1.0, 0)].net.weights()["W1"]
    w1 = res.estimators[sweep_name(1.0, 1)].net.weights()["W1"]
    assert not np.array_equal(w0, w1)
    fig = res.plot(tmp_path / "gamma.png", window=2.0)
    assert (tmp_path / "gamma.png").stat().st_size > 5000 and fig is not None


def test_dask_local_cluster_executor(flights):
    distributed = pytest.importorskip("distributed")
    train, test = flights
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        res = snmnn.sweep(train, test, [0.5, 1.0], executor=client.get_executor(), **OPTS)
    _check(res, [0.5, 1.0])
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        local = snmnn.sweep(train, test, [0.5, 1.0], executor=ex, **OPTS)
    assert res.to_csv() == local.to_csv()


def test_bad_arguments(flights):
    train, test = flights
    with pytest.raises(ValueError, match="gamma"):
        snmnn.sweep(train, test, [0.0], **OPTS)
    with pytest.raises(TypeError, match="unknown options"):
        snmnn.sweep(train, test, [1.0], widths=[3], **OPTS)
    with pytest.raises(ValueError, match="test flights"):
        snmnn.sweep(train, [], [1.0], **OPTS)


def test_rows_are_each_points_compare_and_the_baselines_run_once(flights):
    # every row of a fused sweep is the row compare() gives for that point's estimator alone
    # (the baselines from one run for all points, the same bits), and the baselines' EKF
    # replays run once per test flight and window, not once per point
    from snmnn.fusion import replay

    train, test = flights
    calls: list[str] = []

    def counting(log, source, outage=None, **kw):
        calls.append("estimator" if isinstance(source, snmnn.BaseEstimator) else str(source))
        return replay(log, source, outage=outage, **kw)

    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        res = snmnn.sweep(train, test, [0.5, 2.0, None], executor=ex, fusion=counting, **OPTS)
    baseline_calls = len([c for c in calls if c != "estimator"])
    keys = [(r.name, r.mode) for r in res.rows]
    assert len(keys) == len(set(keys))
    for name, est in res.estimators.items():
        calls.clear()
        comp = snmnn.evaluate.compare(train, test, estimators={name: est}, windows=OPTS["windows"],
                                      fusion=counting)
        assert len([c for c in calls if c != "estimator"]) == baseline_calls > 0
        assert {(r.name, r.mode) for r in comp.rows} <= set(keys)
        for r in comp.rows:
            assert res.row(r.name, r.mode) == r, (r.name, r.mode)
    # with the default replay too (its own one-pass windows)
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        res = snmnn.sweep(train, test, [0.5, None], executor=ex, fusion=None, **OPTS)
    for name, est in res.estimators.items():
        comp = snmnn.evaluate.compare(train, test, estimators={name: est}, windows=OPTS["windows"],
                                      fusion=None)
        for r in comp.rows:
            assert res.row(r.name, r.mode) == r, (r.name, r.mode)


def test_mixed_rates_are_refused(flights):
    train, test = flights

    def make(gamma, seed):
        return snmnn.Estimator(gamma=gamma, seed=seed, hidden=[8], rate_hz=50.0 if gamma else 25.0)

    with cf.ThreadPoolExecutor(max_workers=1) as ex, pytest.raises(ValueError, match="different rates"):
        snmnn.sweep(train, test, [1.0, None], estimator=make, epochs=1, windows=(2.0,), progress=False,
                    executor=ex)
