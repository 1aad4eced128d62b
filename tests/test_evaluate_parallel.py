"""compare on an executor, and the demo in worker processes, give the serial table to the bit."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import sys
import warnings

import pytest
import snmnn
from snmnn.demo import DemoConfig, run_demo
from snmnn.evaluate import compare


@pytest.fixture(scope="module")
def setup() -> tuple[list[snmnn.FlightLog], list[snmnn.FlightLog], dict[str, object]]:
    train = [snmnn.simulate("random", 20.0, seed=41)]
    test = [snmnn.simulate("square", 20.0, seed=42), snmnn.simulate("random", 16.0, seed=43)]
    sn = snmnn.Estimator(gamma=1.0, hidden=[8], seed=0)
    sn.fit(train, epochs=2, progress=False)
    rec = snmnn.recommended(seed=0)
    rec.fit(train, progress=False)
    return train, test, {"SN-MNN": sn, "recommended": rec}


def _pools() -> list[cf.Executor]:
    pools: list[cf.Executor] = [cf.ThreadPoolExecutor(2)]
    if sys.platform.startswith("linux"):
        pools.append(cf.ProcessPoolExecutor(2, mp_context=mp.get_context("fork")))
    return pools


def test_compare_on_an_executor_equals_the_serial_table(setup) -> None:
    train, test, ests = setup
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        serial = compare(train, test, estimators=ests, windows=(2.0, 10.0))
        for pool in _pools():
            with pool:
                got = compare(train, test, estimators=ests, windows=(2.0, 10.0), executor=pool)
            assert got.to_csv() == serial.to_csv(), type(pool).__name__
    # the table has both flights in it (the 2 s windows of two flights)
    assert serial.n_test_flights == 2
    assert serial.row("hold", "free").windows[2.0].n_windows == 8 + 6


def test_compare_refuses_a_non_executor(setup) -> None:
    train, test, ests = setup
    for fusion in (False, None):
        with pytest.raises(TypeError, match="executor: expected a concurrent.futures.Executor"):
            compare(train, test, estimators=ests, windows=(2.0,), fusion=fusion,
                    executor="processes")  # type: ignore[arg-type]


def test_demo_in_worker_processes_writes_the_serial_files(tmp_path) -> None:
    cfg = DemoConfig(patterns=("random", "random", "square", "circle", "random"), duration_s=20.0,
                     epochs=2, hidden=(8,), windows=(2.0, 10.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = run_demo(tmp_path / "serial", config=cfg, progress=False, parallel=False)
        b = run_demo(tmp_path / "parallel", config=cfg, progress=False, parallel=True)
    assert list(a.files) == list(b.files)
    for name in a.files:
        if name != "results.json":  # it holds the stages' timings
            assert a.files[name].read_bytes() == b.files[name].read_bytes(), name
    assert a.comparison.records() == b.comparison.records()
    assert set(b.seconds) == {"simulate", "train", "evaluate", "figures"}


def test_calibrations_at_once_equal_one_by_one(setup) -> None:
    from snmnn.live.accuracy import calibrate_accuracies, calibrate_accuracy

    train, test, ests = setup
    every = {2.0: 1.0, 10.0: 5.0, 4.0: 0.5}
    flights = train + test
    for est in ests.values():
        got = calibrate_accuracies(est, flights, every)
        assert list(got) == list(every)
        for w, e in every.items():
            assert got[w] == calibrate_accuracy(est, flights, window_s=w, every_s=e)
    with pytest.raises(ValueError, match="no flight is longer than one 60.0 s window"):
        calibrate_accuracies(ests["SN-MNN"], flights, {2.0: 1.0, 60.0: 30.0})


def test_demo_without_worker_processes_runs_here(tmp_path, monkeypatch) -> None:
    from snmnn import demo

    def refused(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise OSError("no processes in this sandbox")

    monkeypatch.setattr(demo, "ProcessPoolExecutor", refused)
    cfg = DemoConfig(patterns=("random", "random", "square", "circle", "random"), duration_s=16.0,
                     epochs=1, hidden=(4,), windows=(2.0,))
    with pytest.warns(UserWarning, match="no worker processes"):
        res = run_demo(tmp_path, config=cfg, progress=False)
    assert res.files["table.csv"].is_file() and res.files["error"].is_file()
