"""snmnn.hybrid.HybridEstimator: physics integration, residual learning, interface, rpm repair."""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import pytest
import snmnn
from snmnn.baselines import Physics, velocity
from snmnn.estimator import prepare_log
from snmnn.evaluate import compare
from snmnn.features import repair_rpm
from snmnn.hybrid import HybridEstimator, smooth
from test_estimator import synthetic_flight


@pytest.fixture(scope="module")
def flights() -> list:
    return [synthetic_flight(seed=s, duration=16.0, c=12.0, k_d=0.3) for s in range(4)]


def _pushed(log, a_res: np.ndarray):
    """The flight with an extra constant acceleration a_res the rotor speeds do not explain."""
    t = log.t - log.t[0]
    return replace(log, pos=log.pos + 0.5 * np.outer(t * t, a_res), vel=log.vel + np.outer(t, a_res))


def test_zero_residual_reproduces_physics_rollout(flights) -> None:
    est = HybridEstimator(zero_residual=True, rate_hz=50)
    est.fit(flights[:3], epochs=0, progress=False)
    res = [prepare_log(lg, 50) for lg in flights[:3]]
    phys = Physics.fit(res)
    assert est.physics is not None
    assert (est.physics.c, est.physics.k_d) == (phys.c, phys.k_d)
    st = est.stepper(flights[3])
    for j0, j1 in ((0, 40), (150, 250), (300, len(st) - 1)):
        expect = phys.rollout(st.log, j0, j1, velocity(st.log))
        np.testing.assert_allclose(st.free(j0, j1), expect, rtol=0, atol=1e-12)
    # and the fitted physics is the true one on these Eq. (1) flights
    assert phys.c == pytest.approx(12.0, rel=1e-2) and phys.k_d == pytest.approx(0.3, rel=5e-2)


def test_learns_a_known_residual() -> None:
    # drag-free Eq. (1) flights plus a push the rotor speeds do not explain
    push = np.array([0.3, -0.2, 0.25])
    logs = [_pushed(synthetic_flight(seed=s, duration=16.0, c=12.0, k_d=0.0), push) for s in range(4)]
    known = Physics(12.0, 0.0)
    est = HybridEstimator(gamma=1.0, hidden=[16], residual_features="vt", seed=0, physics=known)
    est.fit(logs[:3], epochs=10, progress=False)
    plain = HybridEstimator(zero_residual=True, physics={"c": 12.0, "k_d": 0.0})
    plain.fit(logs[:3], epochs=0, progress=False)
    _, ys = est.training_data(logs[:3])
    np.testing.assert_allclose(np.median(np.vstack(ys), axis=0), push, atol=0.02)
    st, sp = est.stepper(logs[3]), plain.stepper(logs[3])
    e_hyb = np.linalg.norm(st.free(200, 300)[-1] - st.truth[300])
    e_phys = np.linalg.norm(sp.free(200, 300)[-1] - sp.truth[300])
    # physics alone misses 0.5 |push| (2 s)^2 = 0.9 m; the learned residual recovers most of it
    assert e_phys == pytest.approx(0.5 * np.linalg.norm(push) * 4.0, rel=0.1)
    assert e_hyb < 0.2 * e_phys


def test_adaptation_removes_an_unknown_offset() -> None:
    push = np.array([0.1, 0.0, 0.3])
    test = _pushed(synthetic_flight(seed=5, duration=16.0, c=12.0, k_d=0.0), push)
    train = [synthetic_flight(seed=s, duration=16.0, c=12.0, k_d=0.0) for s in range(2)]
    a = HybridEstimator(zero_residual=True, adapt_s=4.0, physics=Physics(12.0, 0.0))
    b = HybridEstimator(zero_residual=True, physics=Physics(12.0, 0.0))
    for e in (a, b):
        e.fit(train, epochs=0, progress=False)
    sa, sb = a.stepper(test), b.stepper(test)
    ea = np.linalg.norm(sa.free(400, 500)[-1] - sa.truth[500])
    eb = np.linalg.norm(sb.free(400, 500)[-1] - sb.truth[500])
    np.testing.assert_allclose(sa.bias, push, atol=0.01)
    np.testing.assert_array_equal(sb.bias, 0.0)
    assert eb > 0.5 and ea < 0.05 * eb


def test_stepper_semantics(flights) -> None:
    est = HybridEstimator(hidden=[8], rate_hz=25, velocity_gain=0.0, seed=2)
    est.fit(flights[:2], epochs=2, progress=False)
    st = est.stepper(flights[2])
    out = st.warm(30)
    assert out.shape == (29, 3) and st.next_k == 30
    np.testing.assert_array_equal(st.velocity, st.vel[29])
    # teacher forcing of the whole state is a one-step prediction: close to the truth
    assert np.max(np.linalg.norm(out - st.truth[1:30], axis=1)) < 0.05
    with pytest.raises(ValueError, match="expected sample k=30"):
        st.step(31, st.truth[29])
    with pytest.raises(ValueError, match="finite"):
        st.step(30, np.array([np.nan, 0, 0]))
    # a position correction by the caller keeps the carried velocity (gain 0)
    v = st.velocity
    st.step(30, st.truth[29])
    v_after = st.velocity
    st.warm(30)
    st.step(30, st.truth[29] + 1.0)
    np.testing.assert_allclose(st.velocity, v_after, atol=1e-12)
    assert not np.allclose(v, v_after)
    # with a gain the velocity takes part of the correction
    g = HybridEstimator(hidden=[8], rate_hz=25, velocity_gain=0.5, seed=2)
    g.fit(flights[:2], epochs=0, progress=False)
    sg = g.stepper(flights[2])
    sg.warm(30)
    y = sg.step(30, sg.truth[29])
    v1 = sg.velocity
    sg.step(31, y + np.array([0.04, 0.0, 0.0]))
    assert sg.velocity[0] - v1[0] > 0.5 * 0.5 * 0.04 * 25


def test_compare_save_load_pickle(flights, tmp_path) -> None:
    est = HybridEstimator(hidden=[8], adapt_s=2.0, seed=3)
    est.fit(flights[:2], epochs=2, progress=False)
    cmp = compare(flights[:2], flights[2:], estimators={"hybrid": est}, windows=(2.0,), fusion=False)
    assert cmp.row("hybrid", "free").windows[2.0].n_windows > 0
    assert cmp.row("hybrid", "teacher").rmse_3d < cmp.row("persistence", "teacher").rmse_3d
    ref = est.stepper(flights[3]).free(100, 200)
    path = tmp_path / "h.npz"
    est.save(path)
    for other in (HybridEstimator.load(path), pickle.loads(pickle.dumps(est))):
        assert other.config == est.config
        np.testing.assert_array_equal(other.stepper(flights[3]).free(100, 200), ref)
    with pytest.raises(ValueError):
        snmnn.Estimator.load(path)
    with pytest.raises(RuntimeError, match="not fitted"):
        HybridEstimator().stepper(flights[0])
    with pytest.raises(ValueError, match="residual_features"):
        HybridEstimator(residual_features="nope")


def test_fusion_replay_closed_loop() -> None:
    logs = [snmnn.simulate("random", 20.0, seed=s) for s in (1, 2)]
    est = HybridEstimator(hidden=[8], adapt_s=3.0, seed=0)
    est.fit(logs[:1], epochs=1, progress=False)
    res = snmnn.fusion.replay(logs[1], est, outage=(8.0, 10.0))
    assert np.all(np.isfinite(res.pos))
    gps = snmnn.fusion.replay(logs[1], None, outage=(8.0, 10.0), rate_hz=est.rate_hz)
    assert res.pos.shape[1] == 3 and gps.pos.shape[1] == 3


def test_repair_rpm_from_pwm_and_from_others(flights) -> None:
    log = flights[0]
    n = len(log.t)
    true = np.asarray(log.rpm)
    pwm = 1000.0 + 2.5 * true  # a known monotone command map
    valid = np.ones((n, 4))
    valid[:, 1] = 0.0  # motor 2's channel is broken for the whole flight
    broken = true.copy()
    broken[:, 1] = np.where(np.arange(n) % 3 == 0, 0.0, 0.5 * true[:, 1])
    bad = replace(log, rpm=broken, extra={"rpm_valid": valid, "pwm": pwm})
    fixed = repair_rpm(bad)
    assert fixed.meta["rpm_repair"] == "pwm-fit"
    np.testing.assert_allclose(fixed.rpm[:, 1], true[:, 1], rtol=1e-6)
    np.testing.assert_array_equal(fixed.rpm[:, 0], true[:, 0])
    np.testing.assert_array_equal(fixed.extra["rpm_repaired"][:, 1], 1.0)
    # without commands: the mean of the working motors
    nopwm = repair_rpm(replace(bad, extra={"rpm_valid": valid}))
    assert nopwm.meta["rpm_repair"] == "mean-of-others"
    np.testing.assert_allclose(nopwm.rpm[:, 1], true[:, [0, 2, 3]].mean(axis=1))
    # logs without faults come back unchanged
    assert repair_rpm(log) is log
    assert repair_rpm(replace(log, extra={"rpm_valid": np.ones((n, 4))})).rpm is log.rpm
    # the hybrid repairs by default: the broken log predicts like the true one
    est = HybridEstimator(zero_residual=True)
    est.fit(flights[1:], epochs=0, progress=False)
    np.testing.assert_allclose(est.stepper(bad).free(100, 150), est.stepper(log).free(100, 150),
                               atol=1e-9)


def test_smooth_is_a_centred_mean() -> None:
    x = np.arange(10.0)[:, None] ** 2
    s = smooth(x, 3)
    np.testing.assert_allclose(s[1:-1, 0], (x[:-2, 0] + x[1:-1, 0] + x[2:, 0]) / 3)
    np.testing.assert_allclose(s[0, 0], (x[0, 0] + x[1, 0]) / 2)
    np.testing.assert_array_equal(smooth(x, 1), x)
