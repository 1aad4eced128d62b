"""The replay's fast paths give the same bits as the plain ones.

* the lean filter (filterpy's arithmetic without its bookkeeping, the
  estimators' fused filters) against filterpy's own predict/update;
* an open-loop estimator whose stepper is a BaseStepper (dead-reckoned in one
  ``free`` call, its fixes round-tripped through geodesy in one batch)
  against the same estimator stepped one sample at a time;
* the GPS-fused pass that replay windows start from against ``replay``.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import snmnn
from snmnn import fusion
from snmnn.contract import BaseStepper
from snmnn.fusion import FusionFilter, FusionNoise

FIELDS = ("t", "pos", "vel", "bias", "cov", "baro_offset", "truth", "fix_fused", "fix_rejected")


def _same(a: fusion.FusionResult, b: fusion.FusionResult) -> None:
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    assert a.streams_used == b.streams_used and a.source == b.source


@pytest.mark.parametrize("noise", [FusionNoise(), FusionNoise(net_fix_position_only=False,
                                                              source_reset=False, fix_gate=3.0)])
def test_lean_filter_is_filterpys_arithmetic_to_the_bit(noise: FusionNoise) -> None:
    rng = np.random.default_rng(3)
    x0 = rng.standard_normal(10)
    plain = FusionFilter(noise, x0, 0.2, fix_latency_s=0.03)
    lean = FusionFilter(noise, x0, 0.2, fix_latency_s=0.03, lean=True)
    t = 0.0
    for k in range(400):
        dt = 0.02 + 1e-17 * k  # a clock whose steps differ in their last bits
        t += dt
        q = rng.standard_normal(4)
        q /= np.linalg.norm(q)
        rot = snmnn.features.rotation_matrices(q[None])[0]
        accel = rng.standard_normal(3)
        baro = None if k % 7 == 3 else float(rng.standard_normal())
        for f in (plain, lean):
            f.predict(dt, rot, accel)
        if k % 3 == 0:  # GPS fixes, fused late (latency: the lagged model)
            z = x0[:3] + rng.standard_normal(3)
            for f in (plain, lean):
                f.queue(t - 0.01, z.copy(), f.r_gps)
        if 100 <= k < 200:  # the estimator's fix (source changes: resets)
            z = x0[:3] + 0.1 * rng.standard_normal(3)
            for f in (plain, lean):
                f.queue(t, z.copy(), f.net_noise(0.02 * (k - 100)), "net")
        got = [f.update(t, baro) for f in (plain, lean)]
        assert got[0] == got[1]
        np.testing.assert_array_equal(lean.x, plain.x)
        np.testing.assert_array_equal(lean.P, plain.P)
    assert plain.resets == lean.resets and (plain.resets > 0) == noise.source_reset


class _Drift(BaseStepper):
    """A BaseStepper that dead-reckons the true increments plus a velocity bias."""

    def __init__(self, log: snmnn.FlightLog, drift: np.ndarray) -> None:
        super().__init__(log)
        self.drift = drift

    def _reset(self) -> None:
        pass

    def _step(self, k: int, prev: np.ndarray) -> np.ndarray:
        dt = self.t[k] - self.t[k - 1]
        return prev + (self.truth[k] - self.truth[k - 1]) + self.drift * dt


class DriftEstimator:
    name = "drift"

    def __init__(self, rate_hz: float = 50.0, drift: tuple[float, float, float] = (0.3, -0.2, 0.05)):
        self.rate_hz = rate_hz
        self.drift = np.array(drift)

    def stepper(self, log: snmnn.FlightLog) -> BaseStepper:
        return _Drift(log.resample(self.rate_hz), self.drift)


class _OneByOne:
    """The same stepper behind the bare Stepper protocol (no free: stepped per sample)."""

    def __init__(self, st: BaseStepper) -> None:
        self.st, self.t, self.truth = st, st.t, st.truth

    def reset(self) -> None:
        self.st.reset()

    def warm(self, k: int) -> np.ndarray:
        return self.st.warm(k)

    def step(self, k: int, prev_pos: np.ndarray) -> np.ndarray:
        return self.st.step(k, prev_pos)


class OneByOne:
    def __init__(self, est: object) -> None:
        self.est = est
        self.name = getattr(est, "name", None) or type(est).__name__

    def stepper(self, log: snmnn.FlightLog) -> _OneByOne:
        return _OneByOne(self.est.stepper(log))  # type: ignore[attr-defined]


@pytest.fixture(scope="module")
def flights() -> tuple[list[snmnn.FlightLog], snmnn.FlightLog]:
    train = [snmnn.simulate("random", 20.0, seed=31)]
    return train, snmnn.simulate("square", 20.0, seed=32)


@pytest.fixture(scope="module")
def estimators(flights: tuple[list[snmnn.FlightLog], snmnn.FlightLog]) -> list[object]:
    train, _ = flights
    sn = snmnn.Estimator(gamma=1.0, hidden=[8], seed=0)
    sn.fit(train, epochs=2, progress=False)
    rec = snmnn.recommended(seed=0)
    rec.fit(train, progress=False)
    return [DriftEstimator(), sn, rec]


@pytest.mark.parametrize("which", [0, 1, 2], ids=["drift", "SN-MNN", "recommended"])
@pytest.mark.parametrize("projection", ["wgs84", "px4"])
def test_open_loop_estimator_in_one_batch_equals_stepping_it(flights, estimators, which: int,
                                                             projection: str) -> None:
    _, log = flights
    est = estimators[which]
    slow = OneByOne(est)
    noise = FusionNoise(net_fix_h_rate=0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for outage in (None, (4.0, 9.5)):
            fast = fusion.replay(log, est, outage=outage, projection=projection, noise=noise)
            plain = fusion.replay(log, slow, outage=outage, projection=projection, noise=noise)
            plain.source = fast.source  # the wrapper's name
            _same(fast, plain)
        wins = [(3.0, 5.0), (5.0, 15.0), (12.0, 14.0)]
        fast_w = fusion.replay_windows(log, [est], wins, rate_hz=50.0, projection=projection)
        plain_w = fusion.replay_windows(log, [slow], wins, rate_hz=50.0, projection=projection)
    for a, b in zip(fast_w[0], plain_w[0], strict=True):
        b.source = a.source
        _same(a, b)
    # not trivially equal: the windows dead-reckon apart from each other
    assert not np.array_equal(fast_w[0][0].pos[-1], fast_w[0][2].pos[-1])


def test_open_loop_estimator_returning_nan_is_named(flights) -> None:
    _, log = flights

    class NaNAfter(_Drift):
        def _step(self, k: int, prev: np.ndarray) -> np.ndarray:
            return np.full(3, np.nan) if k == 300 else super()._step(k, prev)

    class Est(DriftEstimator):
        name = "nan-est"

        def stepper(self, log: snmnn.FlightLog) -> BaseStepper:
            return NaNAfter(log.resample(self.rate_hz), self.drift)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(ValueError, match=r"nan-est's stepper returned .* at sample 300"):
            fusion.replay(log, Est(), outage=(4.0, 9.5))


def test_the_windows_gps_pass_is_the_gps_replay(flights, estimators) -> None:
    _, log = flights
    wins = [(3.0, 5.0), (8.0, 13.0)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        noise = FusionNoise(net_fix_h=0.7, net_fix_h_rate=0.2)  # only the estimator's fields differ
        _, gps_pass, _ = fusion._replay_windows(
            log, [estimators[1], None], wins, [[noise, noise], [noise, noise]], rate_hz=50.0,
            projection="wgs84", fix_latency_s=0.0, origin=None, closed_loop=False)
        _same(gps_pass, fusion.replay(log, "gps", rate_hz=50.0))


def _no_baro(log: snmnn.FlightLog) -> snmnn.FlightLog:
    keep = ("t", "rpm", "pos", "quat", "acc", "gyro", "gps_lla", "vel")
    return snmnn.FlightLog(**{k: getattr(log, k) for k in keep}, origin=log.origin,
                           omega_max=log.omega_max, meta=dict(log.meta))


@pytest.mark.parametrize("baro", [True, False], ids=["baro", "no-baro"])
def test_windows_and_whole_flights_run_side_by_side_equal_one_replay_each(flights, estimators,
                                                                         baro: bool) -> None:
    """The stacked runs (several estimators, windows of two lengths, whole flights, each
    with its own noise) give each replay's bits, and the stacks are really used."""
    _, log = flights
    if not baro:
        log = _no_baro(log)
    wins = [(3.0, 5.0), (5.0, 7.0), (7.0, 9.0), (3.0, 13.0), (13.0, 15.0)]
    sources = [estimators[1], estimators[2], None, estimators[0]]
    noises = [[FusionNoise(net_fix_h=0.2 + 0.1 * i, net_fix_h_rate=0.05 * j) for j in range(len(wins))]
              for i in range(len(sources))]
    whole_noises = [FusionNoise(net_fix_v_rate=0.4), None, None, FusionNoise(net_fix_h=0.9)]
    calls: list[int] = []
    run = fusion._fusion_batch._run_stack

    def counting(plans):  # type: ignore[no-untyped-def]
        calls.append(len(plans))
        return run(plans)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fusion._fusion_batch._run_stack = counting
        try:
            got, _, whole = fusion._replay_windows(
                log, sources, wins, noises, rate_hz=50.0, projection="wgs84", fix_latency_s=0.0,
                origin=None, closed_loop=False, whole_noises=whole_noises)
        finally:
            fusion._fusion_batch._run_stack = run
        # four estimator windows of 2 s and one of 10 s per estimator, three whole
        # flights: one stack
        assert calls == [3 * 5 + 3]
        for i, src in enumerate(sources):
            for j, win in enumerate(wins):
                full = fusion.replay(log, "gps" if src is None else src, outage=win,
                                     rate_hz=50.0 if src is None else None, noise=noises[i][j])
                inside = (full.t > win[0]) & (full.t <= win[1])
                for f in ("pos", "cov", "vel", "bias"):
                    np.testing.assert_array_equal(getattr(got[i][j], f),
                                                  getattr(full, f)[inside], err_msg=f"{i} {j} {f}")
            if src is None:
                assert whole[i] is None
            else:
                _same(whole[i], fusion.replay(log, src, noise=whole_noises[i]))


def test_position_update_without_lag_is_the_general_one_to_the_bit() -> None:
    rng = np.random.default_rng(5)
    for _ in range(200):
        a = rng.standard_normal((10, 10))
        p = a @ a.T + 0.1 * np.eye(10)
        x = rng.standard_normal(10)
        z = rng.standard_normal(3)
        r = np.diag(rng.uniform(0.01, 1.0, 3))
        out = []
        for no_lag in (False, True):
            f = FusionFilter(FusionNoise(), x, 0.2, lean=True)
            f.ekf.P = p.copy()
            f._position_update(z, r, no_lag=no_lag)
            out.append((f.x.copy(), f.P.copy()))
        np.testing.assert_array_equal(out[0][0], out[1][0])
        np.testing.assert_array_equal(out[0][1], out[1][1])
        assert not np.array_equal(out[0][0], x)  # the fix moved the position


def test_nested_gps_denied_windows_are_cut_from_one_replay(flights) -> None:
    """Windows from one start are run once (the longest) and cut: each equals its own
    replay, every field, and the longer ones really go on."""
    _, log = flights
    wins = [(3.0, 5.0), (3.0, 13.0), (13.0, 15.0), (13.0, 19.0), (5.0, 7.0)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        got = fusion.replay_windows(log, ["gps", None], wins, rate_hz=50.0,
                                    noise=FusionNoise(baro=0.3))
        for i, src in enumerate(["gps", None]):
            for j, win in enumerate(wins):
                alone = fusion.replay_windows(log, [src], [win], rate_hz=50.0,
                                              noise=FusionNoise(baro=0.3))[0][0]
                _same(got[i][j], alone)
                assert got[i][j].outage == win
    assert got[0][1].t.shape[0] == 500 and got[0][0].t.shape[0] == 100
    np.testing.assert_array_equal(got[0][1].pos[:100], got[0][0].pos)
