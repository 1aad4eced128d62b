"""snmnn.odometry.bound: the outage lower bound on simulated flights.

Checked against independent references: filterpy's Kalman filter for the
covariance, a finely sub-stepped integration for the discretisation, a Monte
Carlo of the model for the estimator's actual error, and the simulator's own
flights for the model itself.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from scipy.linalg import expm
from snmnn import simulate
from snmnn.odometry.bound import axis_model, oracle_errors, outage_bound


@pytest.fixture(scope="module")
def params() -> dict:
    return simulate("hover", 1.0, seed=0).meta["params"]


def test_covariance_is_filterpys_kalman_filter(params: dict) -> None:
    rate, warm, out = 50.0, 3.0, 60.0
    m = axis_model(params, rate)
    kf = KalmanFilter(dim_x=4, dim_z=1)
    kf.F, kf.Q, kf.P = m.F.copy(), m.Q.copy(), m.p0.copy()
    acc, fix = m.H.reshape(1, 4), np.array([[1.0, 0.0, 0.0, 0.0]])
    kf.update(np.zeros(1), R=m.r, H=acc)
    for _ in range(round(warm * rate)):
        kf.predict()
        kf.update(np.zeros(1), R=m.r, H=acc)
        kf.update(np.zeros(1), R=m.fix_var, H=fix)
    ends = {}
    for i in range(1, round(out * rate) + 1):
        kf.predict()
        kf.update(np.zeros(1), R=m.r, H=acc)
        ends[i] = math.sqrt(kf.P[0, 0])
    b = outage_bound(params, (2.0, 10.0, 60.0), rate_hz=rate, warmup_s=warm)
    for w, (sx, sy) in zip(b.windows, b.sigma, strict=True):
        assert sx == pytest.approx(ends[round(w * rate)], rel=1e-9)
        assert sy == pytest.approx(sx, rel=1e-12)  # equal drag and gusts on x and y
    # equal axes: the mean of a Rayleigh norm
    assert b.mean_norm[-1] == pytest.approx(b.sigma[-1][0] * math.sqrt(math.pi / 2), rel=1e-12)


def test_mean_norm_of_unequal_axes_is_the_sampled_mean() -> None:
    from snmnn.odometry.bound import _mean_norm

    z = np.random.default_rng(3).standard_normal((400_000, 2)) * [2.0, 0.5]
    assert _mean_norm(2.0, 0.5) == pytest.approx(np.mean(np.hypot(z[:, 0], z[:, 1])), rel=5e-3)
    assert _mean_norm(0.5, 2.0) == _mean_norm(2.0, 0.5)
    assert _mean_norm(1.5, 0.0) == pytest.approx(1.5 * math.sqrt(2.0 / math.pi), rel=1e-12)


def test_discretisation_matches_a_finely_substepped_integration(params: dict) -> None:
    rate = 50.0
    m = axis_model(params, rate, attitude_noise=False)
    k = params["vehicle"]["drag"][0] / params["vehicle"]["mass"]
    tau, sw = params["wind"]["gust_tau"], params["wind"]["gust_std"][0]
    a = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, -k, k, 0.0], [0.0, 0.0, -1.0 / tau, 0.0], [0.0] * 4])
    n = 4000
    h = 1.0 / rate / n
    f = expm(a * h)
    q_step = np.zeros((4, 4))
    q_step[2, 2] = 2.0 * sw * sw / tau * h
    F, Q = np.eye(4), np.zeros((4, 4))
    for _ in range(n):
        F = f @ F
        Q = f @ Q @ f.T + q_step
    np.testing.assert_allclose(m.F, F, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(m.Q, Q, rtol=2e-3, atol=1e-12)


def test_covariance_is_the_filters_actual_error_on_the_model(params: dict) -> None:
    # 4000 draws of the model itself through the Kalman filter with the same gains
    rate, warm, out, runs = 50.0, 3.0, 30.0, 4000
    m = axis_model(params, rate)
    rng = np.random.default_rng(7)
    x = rng.standard_normal((runs, 4)) * np.sqrt(np.diag(m.p0))
    xh = np.zeros((runs, 4))
    P = m.p0.copy()
    lq = np.linalg.cholesky(m.Q + 1e-30 * np.eye(4))

    def update(xh: np.ndarray, P: np.ndarray, h: np.ndarray, r: float, z: np.ndarray):
        ph = P @ h
        g = ph / (h @ ph + r)
        i_kh = np.eye(4) - np.outer(g, h)
        return xh + np.outer(z - xh @ h, g), i_kh @ P @ i_kh.T + r * np.outer(g, g)

    fix = np.array([1.0, 0.0, 0.0, 0.0])
    xh, P = update(xh, P, m.H, m.r, x @ m.H + math.sqrt(m.r) * rng.standard_normal(runs))
    for i in range(round((warm + out) * rate)):
        x = x @ m.F.T + rng.standard_normal((runs, 4)) @ lq.T
        xh, P = xh @ m.F.T, m.F @ P @ m.F.T + m.Q
        xh, P = update(xh, P, m.H, m.r, x @ m.H + math.sqrt(m.r) * rng.standard_normal(runs))
        if i < round(warm * rate):
            xh, P = update(xh, P, fix, m.fix_var, x[:, 0] + math.sqrt(m.fix_var) * rng.standard_normal(runs))
    err = xh[:, 0] - x[:, 0]
    b = outage_bound(params, (out,), rate_hz=rate, warmup_s=warm)
    assert math.sqrt(P[0, 0]) == pytest.approx(b.sigma[0][0], rel=1e-9)
    # sample sd of an sd estimate from 4000 draws: 1.1 %
    assert np.std(err) == pytest.approx(b.sigma[0][0], rel=0.05)
    assert abs(np.mean(err)) < 4 * b.sigma[0][0] / math.sqrt(runs)


def test_the_model_describes_the_simulators_flights() -> None:
    # the filter given the truth it assumes, on random flights: errors as its covariance says
    errs, pred = [], []
    for seed in range(200, 206):
        for e, p in oracle_errors(simulate("random", 40.0, seed=seed), 30.0, warmup_s=3.0):
            errs.append(e)
            pred.append(p)
    assert len(errs) == 6
    # in rms: for a 2-D Gaussian of equal axes, E|z|^2 = (4 / pi) (E|z|)^2
    rms_err = math.sqrt(np.mean(np.square(errs)))
    rms_pred = math.sqrt(np.mean(np.square(pred)) * 4.0 / math.pi)
    assert 0.6 < rms_err / rms_pred < 1.5, (errs, pred)


def test_the_bound_moves_the_right_way(params: dict) -> None:
    def end(p: dict, **kw) -> float:
        return outage_bound(p, (30.0,), rate_hz=50.0, warmup_s=kw.pop("warmup_s", 3.0), **kw).mean_norm[0]

    base = end(params)
    assert end(params, attitude_noise=False) < base
    assert end(params, warmup_s=30.0) < base
    gusty = copy.deepcopy(params)
    gusty["wind"]["gust_std"] = [0.6, 0.6, 0.1]
    assert end(gusty) > base
    calm = copy.deepcopy(params)
    calm["wind"]["gust_std"] = [0.0, 0.0, 0.0]
    # no gusts and the true attitude: the drag pins the velocity, the bias is learned
    assert end(calm, attitude_noise=False) < 0.05 * base


def test_bad_input_is_named(params: dict) -> None:
    with pytest.raises(ValueError, match="windows"):
        outage_bound(params, (0.0,), rate_hz=50.0, warmup_s=3.0)
    with pytest.raises(ValueError, match="warmup_s"):
        outage_bound(params, (2.0,), rate_hz=50.0, warmup_s=-1.0)
    with pytest.raises(ValueError, match="rate_hz"):
        outage_bound(params, (2.0,), rate_hz=float("nan"), warmup_s=3.0)
    with pytest.raises(ValueError, match=r"vehicle\.mass"):
        outage_bound({"wind": params["wind"]}, (2.0,), rate_hz=50.0, warmup_s=3.0)
    no_drag = copy.deepcopy(params)
    no_drag["vehicle"]["drag"] = [0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="drag"):
        outage_bound(no_drag, (2.0,), rate_hz=50.0, warmup_s=3.0)
    lg = simulate("hover", 5.0, seed=1)
    lg.meta.pop("truth")
    with pytest.raises(ValueError, match="simulated flight"):
        oracle_errors(lg, 1.0, warmup_s=1.0)
