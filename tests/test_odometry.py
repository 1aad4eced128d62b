"""snmnn.odometry: the Rust odometry filter against a filterpy implementation, and the estimator contract."""

from __future__ import annotations

import pickle
import shutil
import subprocess
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import snmnn
from filterpy.kalman import ExtendedKalmanFilter
from snmnn import _core
from snmnn.evaluate import compare
from snmnn.features import rotation_matrices
from snmnn.models import load_model
from snmnn.odometry import N_STATES, OdometryEstimator
from snmnn.odometry.estimator import GAMMA_CANDIDATES, PRIOR_TAU_CANDIDATES
from snmnn.odometry.fit import GRAVITY, native_streams, rotor_terms, white_std
from snmnn.odometry.learned import learned_inputs

# state indices (src/odometry/mod.rs)
P, V, B, D, W, SD, SC, BARO = 0, 3, 6, 9, 11, 13, 14, 15


class FilterpyOdometry:
    """The odometry filter's model on filterpy's ExtendedKalmanFilter (the test oracle).

    Same state, propagation (x = F x + B u, P = F P F^T + Q with filterpy's
    ``predict``; the Gauss-Markov wind's reversion to its mean is a column
    of B; then the velocity prior's scalar updates) and measurements (filterpy's Joseph-form ``update``, one
    call per scalar measurement in the filter's order: drag x, drag y,
    thrust, barometer at every native sample; fixes per axis; the body
    velocity as one 3-D update with its full covariance).
    """

    def __init__(self, model: dict, streams: dict, x0: np.ndarray, p0: np.ndarray) -> None:
        self.m = model
        self.t = streams["t"]
        self.acc = streams["acc"]
        self.rot = rotation_matrices(streams["quat"])
        self.quat = streams["quat"]
        self.baro = streams["baro"]
        self.s, self.r = rotor_terms(streams["rpm"], model["omega_max"], model["omega_ref"],
                                     model["drag_model"])
        self.ekf = ExtendedKalmanFilter(dim_x=N_STATES, dim_z=1)
        self.ekf.x = x0.copy()
        self.ekf.P = p0.copy()
        self.time = float(self.t[0])
        self.i = 0
        self.last_baro: float | None = None
        self.anchor: np.ndarray | None = None  # the velocity prior's: the fixes' average over its tau
        self.since_fix = 0.0
        self.fuse(0)

    # -- propagation ---------------------------------------------------------
    def _predict(self, dt: float) -> None:
        n = self.m["noise"]
        rot, f = self.rot[self.i], self.acc[self.i]
        e = np.eye(3)
        F = np.eye(N_STATES)
        F[P:P + 3, V:V + 3] = dt * e
        F[P:P + 3, B:B + 3] = -0.5 * dt * dt * rot
        F[V:V + 3, B:B + 3] = -dt * rot
        F[P:P + 2, D:D + 2] = -0.5 * dt * dt * e[:2, :2]
        F[V:V + 2, D:D + 2] = -dt * e[:2, :2]
        tau = n.get("wind_tau", np.inf)
        phi = np.exp(-dt / tau) if np.isfinite(tau) else 1.0
        F[W:W + 2, W:W + 2] = phi * e[:2, :2]
        # u = (R f - g e_z, 1): the last column is the wind's reversion to its mean
        Bm = np.zeros((N_STATES, 4))
        Bm[P:P + 3, :3] = 0.5 * dt * dt * e
        Bm[V:V + 3, :3] = dt * e
        Bm[W:W + 2, 3] = (1.0 - phi) * np.asarray(self.m.get("wind_mean", [0.0, 0.0]))
        Q = np.zeros((N_STATES, N_STATES))
        qa = np.diag(np.asarray(n["acc"]) ** 2)
        Q[P:P + 3, P:P + 3] = qa * dt**3 / 3
        Q[P:P + 3, V:V + 3] = Q[V:V + 3, P:P + 3] = qa * dt**2 / 2
        Q[V:V + 3, V:V + 3] = qa * dt
        Q[B:B + 3, B:B + 3] = n["bias_rw"] ** 2 * dt * e
        Q[D:D + 2, D:D + 2] = n["offset_rw"] ** 2 * dt * e[:2, :2]
        qw = n["wind_rw"] ** 2 * (tau / 2 * (1 - phi**2) if np.isfinite(tau) else dt)
        Q[W:W + 2, W:W + 2] = qw * e[:2, :2]
        Q[SD, SD] = n["drag_scale_rw"] ** 2 * dt
        Q[SC, SC] = n["thrust_scale_rw"] ** 2 * dt
        Q[BARO, BARO] = n["baro_rw"] ** 2 * dt
        self.ekf.F, self.ekf.B, self.ekf.Q = F, Bm, Q
        self.ekf.predict(u=np.append(rot @ f - np.array([0.0, 0.0, GRAVITY]), 1.0))
        self.since_fix += dt
        # the velocity prior: 0 = v_i + (p_i - a_i) / tau (0 = v_i without an anchor or reversion)
        # with variance s_i^2 / dt
        tau_p = n.get("velocity_prior_tau", np.inf)
        revert = self.anchor is not None and np.isfinite(tau_p)
        for i, sv in enumerate(n.get("velocity_prior", [0.0, 0.0, 0.0])):
            if sv > 0 and dt > 0:
                h = np.zeros(N_STATES)
                h[V + i] = 1.0
                if revert:
                    h[P + i] = 1.0 / tau_p
                    a = self.anchor[i]
                    self._scalar(0.0, lambda x, i=i, a=a: x[V + i] + (x[P + i] - a) / tau_p, lambda x, h=h: h,
                                 sv**2 / dt)
                else:
                    self._scalar(0.0, lambda x, i=i: x[V + i], lambda x, h=h: h, sv**2 / dt)

    # -- measurements ----------------------------------------------------------
    def _scalar(self, z: float, hx, jac, r: float) -> None:
        self.ekf.update(np.array([z]), lambda x: jac(x).reshape(1, -1), lambda x: np.array([hx(x)]),
                        R=np.array([[r]]))

    def _air(self, x: np.ndarray, rot: np.ndarray) -> np.ndarray:
        return rot.T @ (x[V:V + 3] - np.array([x[W], x[W + 1], 0.0]))

    def fuse(self, i: int) -> None:
        m, rot, f, s, r = self.m, self.rot[i], self.acc[i], self.s[i], self.r[i]
        if m["use_drag"]:
            for j in (0, 1):
                k = m["drag_k"][j] * r

                def hx(x, j=j, k=k):
                    return -x[SD] * k * self._air(x, rot)[j] + x[B + j] + m["offsets"][j]

                def jac(x, j=j, k=k):
                    h = np.zeros(N_STATES)
                    h[V:V + 2] = -x[SD] * k * rot[:2, j]  # the update leaves v_z (Filter::drag_axis)
                    h[W:W + 2] = x[SD] * k * rot[:2, j]
                    h[SD] = -k * self._air(x, rot)[j]
                    h[B + j] = 1.0
                    return h

                self._scalar(f[j], hx, jac, m["noise"]["drag"][j] ** 2)
        if m["use_thrust"]:
            kz, kh, c = m["thrust_kz"] * r, m["thrust_kh"], m["thrust_c"]

            def hx(x):
                u = self._air(x, rot)
                return x[SC] * c * s + kz * u[2] + kh * (u[0] ** 2 + u[1] ** 2) + x[B + 2] + m["offsets"][2]

            def jac(x):
                u = self._air(x, rot)
                h = np.zeros(N_STATES)
                dv = kz * rot[:, 2] + 2 * kh * (u[0] * rot[:, 0] + u[1] * rot[:, 1])
                h[V:V + 3] = dv
                h[W:W + 2] = -dv[:2]
                h[SC] = c * s
                h[B + 2] = 1.0
                return h

            self._scalar(f[2], hx, jac, m["noise"]["thrust"] ** 2)
        if m["use_baro"] and self.baro is not None and self.last_baro != self.baro[i]:
            h = np.zeros(N_STATES)
            h[P + 2] = h[BARO] = 1.0
            self._scalar(self.baro[i], lambda x: x[P + 2] + x[BARO], lambda x: h, m["noise"]["baro"] ** 2)
            self.last_baro = float(self.baro[i])

    def advance(self, t: float) -> None:
        while self.i + 1 < len(self.t) and self.t[self.i + 1] <= t:
            self._predict(self.t[self.i + 1] - self.time)
            self.time = float(self.t[self.i + 1])
            self.i += 1
            self.fuse(self.i)
        if t > self.time:
            self._predict(t - self.time)
            self.time = t

    def fix(self, z: np.ndarray, std: float) -> None:
        for j in range(3):
            h = np.zeros(N_STATES)
            h[P + j] = 1.0
            self._scalar(z[j], lambda x, j=j: x[P + j], lambda x, h=h: h, std**2)
        tau = self.m["noise"].get("velocity_prior_tau", np.inf)
        z = np.asarray(z, dtype=np.float64)
        if self.anchor is None or not np.isfinite(tau):
            self.anchor = z.copy()
        else:
            self.anchor = self.anchor + (z - self.anchor) * (1.0 - np.exp(-self.since_fix / tau))
        self.since_fix = 0.0

    def body_velocity(self, z: np.ndarray, cov: np.ndarray) -> None:
        i = self.i
        if i + 1 < len(self.t):
            a = (self.time - self.t[i]) / (self.t[i + 1] - self.t[i])
            q0, q1 = self.quat[i], self.quat[i + 1]
            q1 = -q1 if q0 @ q1 < 0 else q1
            q = (1 - a) * q0 + a * q1
            rot = rotation_matrices((q / np.linalg.norm(q))[None, :])[0]
        else:
            rot = self.rot[i]
        H = np.zeros((3, N_STATES))
        H[:, V:V + 3] = rot.T
        self.ekf.update(z, lambda x: H, lambda x: H @ x, R=cov)


def _every_state_estimator(**kw) -> OdometryEstimator:
    kw.setdefault("prior_tau", 2.0)  # the velocity prior with reversion (auto may choose none)
    return OdometryEstimator(wind=True, wind_fit=True, drag_scale=True, thrust_scale=True, tilt=True, **kw)


def _compare_with_filterpy(est: OdometryEstimator, log, n_fix: int, body: bool) -> None:
    st = est.stepper(log)
    streams = native_streams(log)
    if streams["baro"] is not None:
        streams["baro"] = streams["baro"] - (streams["baro"][0] - streams["pos"][0, 2])
    model = est._core_model()
    core = st._core
    times = st.t[1:]
    k = len(times)
    rng = np.random.default_rng(0)
    zb = cb = None
    if body:
        zb = np.einsum("nji,nj->ni", rotation_matrices(st.log.quat[1:]), np.gradient(st.truth, st.t, axis=0)[1:])
        zb = zb + rng.normal(0, 0.1, zb.shape)
        a = rng.normal(0, 0.1, (k, 3, 3))
        cb = np.einsum("nij,nkj->nik", a, a) + 0.01 * np.eye(3)
    pos, xs, ps = core.run(times, fixes=st.truth[1:1 + n_fix], fix_std=est.fix_std, body=zb, body_cov=cb,
                           record_state=True)
    oracle = FilterpyOdometry(model, streams, st._x0, st._p0)
    for j, t in enumerate(times):
        oracle.advance(float(t))
        if body:
            oracle.body_velocity(zb[j], cb[j])
        np.testing.assert_allclose(xs[j], oracle.ekf.x, rtol=1e-9, atol=1e-9, err_msg=f"state at t={t}")
        np.testing.assert_allclose(ps[j], oracle.ekf.P, rtol=1e-9, atol=1e-9, err_msg=f"covariance at t={t}")
        if j < n_fix:
            oracle.fix(st.truth[1 + j], est.fix_std)
    np.testing.assert_array_equal(pos, xs[:, :3])


@pytest.fixture(scope="module")
def sim_logs() -> list:
    return [snmnn.simulate("random", 30, seed=s) for s in range(3)]


@pytest.fixture(scope="module")
def sim_est(sim_logs) -> OdometryEstimator:
    est = _every_state_estimator()
    est.fit(sim_logs[1:], progress=False)
    return est


def test_equals_filterpy_on_a_simulated_flight(sim_est, sim_logs) -> None:
    # simulate("random", 30, seed=0): fixes for 10 s, then dead reckoning; baro, wind, scales, body velocity
    model = sim_est._core_model()
    # the twin covers the fitted Gauss-Markov wind and the velocity prior with its reversion
    assert np.isfinite(model["noise"]["wind_tau"]) and np.all(np.asarray(model["noise"]["velocity_prior"]) > 0)
    assert model["noise"]["velocity_prior_tau"] == 2.0
    assert np.any(np.asarray(model["wind_mean"]) != 0)
    _compare_with_filterpy(sim_est, sim_logs[0], n_fix=500, body=True)


def test_equals_filterpy_on_a_real_flight(crazyflie_files) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        logs = [snmnn.load_log(p) for p in crazyflie_files[:3]]
    est = _every_state_estimator(drag_model="rotor")
    est.fit(logs[1:], progress=False)
    # 12 s of a real 500 Hz flight: fixes for 4 s, then dead reckoning
    log = logs[0].slice(logs[0].t[0], logs[0].t[0] + 12.0)
    _compare_with_filterpy(est, log, n_fix=200, body=False)


# -- the estimator contract -------------------------------------------------------
def test_fit_recovers_the_simulated_drag(sim_logs) -> None:
    # the simulator's drag is -D (v - wind) / m with D = 0.25 N s/m on body x, y and m = 1.1 kg
    est = OdometryEstimator(wind=True)
    est.fit(sim_logs, progress=False)
    k = np.array(est.dynamics.model["drag_k"])
    np.testing.assert_allclose(k, 0.25 / 1.1, rtol=0.15)
    # the thrust coefficient: f_z = K_w omega^2 sum / m with omega in rad/s
    d = snmnn.sim.defaults()["vehicle"]
    c = d["k_w"] * (d["max_rpm"] * 2 * np.pi / 60) ** 2 / d["mass"]
    assert est.dynamics.model["thrust_c"] == pytest.approx(c, rel=0.05)


def test_white_std_of_correlated_noise() -> None:
    rng = np.random.default_rng(1)
    dt = 0.01
    white = rng.normal(0, 1.0, 200_000)
    assert white_std([white], [dt]) == pytest.approx(1.0, rel=0.05)
    # a first-order Gauss-Markov process with std 1 and tau = 0.1 s: PSD(0) = 2 tau, so 2 tau / dt per sample
    a = np.exp(-dt / 0.1)
    gm = np.zeros_like(white)
    for i in range(1, gm.size):
        gm[i] = a * gm[i - 1] + np.sqrt(1 - a * a) * white[i]
    assert white_std([gm], [dt]) == pytest.approx(np.sqrt(2 * 0.1 / dt), rel=0.1)


def test_stepper_semantics(sim_est, sim_logs) -> None:
    st = sim_est.stepper(sim_logs[0])
    n = len(st)
    warm = st.warm(200)
    assert warm.shape == (199, 3)
    # warm is reset + step(j, truth[j - 1]) for j = 1..k-1
    st.reset()
    steps = np.array([st.step(j, st.truth[j - 1]) for j in range(1, 200)])
    np.testing.assert_allclose(steps, warm, rtol=0, atol=1e-12)
    # free(j0) continues from warm(j0 + 1) without fusing its own output
    free = st.free(199, 260)
    assert free.shape == (61, 3)
    st.warm(200)
    prev = st.truth[199]
    for i, j in enumerate(range(200, 261)):
        prev = st.step(j, prev)
        np.testing.assert_allclose(prev, free[i], rtol=0, atol=1e-12)
    # a fix pulls the estimate back (teacher forcing after an outage)
    st.warm(200)
    p = st.truth[199]
    for j in range(200, 700):
        p = st.step(j, p)
    err_before = np.linalg.norm(p - st.truth[699])
    # the filter knows it is lost: its stated position std covers the error (no overconfidence)
    _, cov = st.state()
    assert err_before <= 3.0 * np.sqrt(np.trace(cov[:3, :3]))
    p = st.step(700, st.truth[699])
    assert np.linalg.norm(p - st.truth[700]) < 0.2 * max(err_before, 0.05)
    with pytest.raises(ValueError, match="expected sample"):
        st.step(5, st.truth[4])
    with pytest.raises(ValueError, match="finite"):
        st.step(701, np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError):
        st.free(n - 1)


def test_predict_modes(sim_est, sim_logs) -> None:
    log = sim_logs[0]
    teacher = sim_est.predict(log, mode="teacher")
    free = sim_est.predict(log, mode="free", outage_start=10.0)
    assert teacher.pos.shape == free.pos.shape == teacher.truth.shape
    before = free.t <= 10.0
    np.testing.assert_allclose(free.pos[before], teacher.pos[before], rtol=0, atol=1e-12)
    # GPS (teacher) tracks to centimetres; dead reckoning drifts but stays bounded over 20 s
    assert np.sqrt(np.mean(teacher.error**2)) < 0.05
    assert free.error[~before].max() > teacher.error[~before].max()
    assert free.error[-1] < 20.0
    with pytest.raises(ValueError, match="mode"):
        sim_est.predict(log, mode="fused")
    with pytest.raises(ValueError, match="outage_start"):
        sim_est.predict(log, mode="free", outage_start=1e6)


def test_in_compare_and_beats_imu_only(sim_logs) -> None:
    # the ablation's IMU-only row: no rotor dynamics, no velocity prior
    est = OdometryEstimator(wind=True)
    imu = OdometryEstimator(drag=False, thrust=False, velocity_prior=False)
    imu_prior = OdometryEstimator(drag=False, thrust=False)
    comp = compare(sim_logs[1:], sim_logs[:1], estimators={"odometry": est, "imu": imu, "imu+prior": imu_prior},
                   windows=(10.0,), fusion=False)
    end = {k: comp.row(k, "free").windows[10.0].end_error for k in ("odometry", "imu", "imu+prior")}
    assert end["odometry"] < end["imu"]
    # the velocity prior fitted on the training flights holds the IMU's drift
    assert end["imu+prior"] < end["imu"]


def test_prior_tau_auto_is_chosen_on_folds_of_the_training_data(sim_logs, tmp_path: Path) -> None:
    est = OdometryEstimator()
    assert est.prior_tau == "auto"
    est.fit(sim_logs[1:], progress=False)
    scores = est.dynamics.extra["prior_tau_scores"]
    assert set(scores) == {f"{t:g}" for t in PRIOR_TAU_CANDIDATES}
    best = min(PRIOR_TAU_CANDIDATES, key=lambda t: scores[f"{t:g}"])
    assert est.prior_tau == best
    assert est._core_model()["noise"]["velocity_prior_tau"] == best
    # each finite candidate has its own calibrated prior; no reversion keeps the plain one
    by_tau = est.dynamics.extra["velocity_prior_by_tau"]
    assert set(by_tau) == {f"{t:g}" for t in PRIOR_TAU_CANDIDATES if np.isfinite(t)}
    fixed = OdometryEstimator(prior_tau=float("inf"))
    fixed.fit(sim_logs[1:], progress=False)
    assert fixed._core_model()["noise"]["velocity_prior"] == est.dynamics.extra["velocity_prior"]
    assert "prior_tau_scores" not in fixed.dynamics.extra
    # the choice survives a save and a load, as do a fixed infinite one
    for e in (est, fixed):
        path = tmp_path / "odo.npz"
        e.save(path)
        back = OdometryEstimator.load(path)
        assert back.prior_tau == e.prior_tau and back.config == e.config
        assert back._core_model() == e._core_model()
    # a training set too short for a window: no reversion
    short = [log.slice(log.t[0], log.t[0] + 4.5) for log in sim_logs[1:]]
    tiny = OdometryEstimator()
    tiny.fit(short, progress=False)
    assert tiny.prior_tau == float("inf") and tiny.dynamics.extra["prior_tau_scores"] == {}


def test_prior_tau_is_checked() -> None:
    for bad, exc in (("x", ValueError), (0.0, ValueError), (-1.0, ValueError), (float("nan"), ValueError),
                     (True, TypeError), ([1.0], TypeError)):
        with pytest.raises(exc, match="prior_tau"):
            OdometryEstimator(prior_tau=bad)


def test_reverting_prior_holds_the_crazyflie_flights_better_than_holding_still(crazyflie_files) -> None:
    # trained on 3/5 of the shared hovering flights (split seed 0), 10 s outages on the rest: the
    # reversion time chosen on folds of the training flights beats holding the last fix, and
    # the prior without reversion does not
    from snmnn.evaluate import tile_windows
    from snmnn.logs import split_flights

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        logs = [snmnn.load_log(p) for p in crazyflie_files]
    train, test = split_flights(logs, seed=0)
    ends: dict[str, list[float]] = {"auto": [], "none": [], "hold": []}
    for key, est in (("auto", OdometryEstimator()), ("none", OdometryEstimator(prior_tau=float("inf")))):
        est.fit(train, progress=False)
        if key == "auto":
            assert np.isfinite(est.prior_tau)
        for log in test:
            st = est.stepper(log)
            for j0, j1 in tile_windows(st.t, 10.0):
                ends[key].append(float(np.linalg.norm(st.free(j0, j1)[-1] - st.truth[j1])))
                if key == "auto":
                    ends["hold"].append(float(np.linalg.norm(st.truth[j0] - st.truth[j1])))
    mean = {k: float(np.mean(v)) for k, v in ends.items()}
    assert len(ends["hold"]) >= 5
    assert mean["auto"] < mean["hold"] < mean["none"], mean


def test_save_load_and_pickle(sim_est, sim_logs, tmp_path: Path) -> None:
    path = tmp_path / "odo.npz"
    sim_est.save(path)
    for other in (OdometryEstimator.load(path), load_model(path), pickle.loads(pickle.dumps(sim_est))):
        assert isinstance(other, OdometryEstimator)
        assert other.config == sim_est.config
        np.testing.assert_array_equal(other.predict(sim_logs[0], "free", 5.0).pos,
                                      sim_est.predict(sim_logs[0], "free", 5.0).pos)
    with pytest.raises(ValueError, match="OdometryEstimator"):
        snmnn.Estimator.load(path)
    unfitted = OdometryEstimator(rate_hz=25.0)
    unfitted.save(path)
    back = OdometryEstimator.load(path)
    assert not back.fitted and back.rate_hz == 25.0


def test_bad_input(sim_est, sim_logs) -> None:
    with pytest.raises(RuntimeError, match="not fitted"):
        OdometryEstimator().predict(sim_logs[0])
    with pytest.raises(ValueError, match="acc"):
        sim_est.predict(replace(sim_logs[0], acc=None))
    with pytest.raises(TypeError):
        OdometryEstimator().fit(3)
    with pytest.raises(ValueError, match="at least one"):
        OdometryEstimator().fit([])
    with pytest.raises(ValueError, match="drag_model"):
        OdometryEstimator(drag_model="quadratic")
    with pytest.raises(TypeError, match="wind"):
        OdometryEstimator(wind=1)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="gamma"):
        OdometryEstimator(learned=True, gamma="best")
    with pytest.raises(ValueError, match="fix_std"):
        OdometryEstimator(fix_std=0.0)
    with pytest.raises(AttributeError, match="no network"):
        sim_est.lipschitz_bound()
    with pytest.raises(ValueError, match="omega_max"):
        sim_est.stream(omega_max=-1.0)


def test_core_rejects_bad_arrays(sim_est, sim_logs) -> None:
    st = sim_est.stepper(sim_logs[0])
    s = native_streams(sim_logs[0])
    model = sim_est._core_model()
    args = {"model": model, "t": s["t"], "acc": s["acc"], "quat": s["quat"], "rpm": s["rpm"], "baro": None,
            "x0": st._x0, "p0": st._p0}

    def build(**over):
        a = dict(args)
        a.update(over)
        return _core.Odometry(a["model"], a["t"], a["acc"], a["quat"], a["rpm"], a["baro"], a["x0"], a["p0"])

    build()
    with pytest.raises(ValueError, match=r"acc: expected shape \(\d+, 3\)"):
        build(acc=s["acc"][:, :2].copy())
    with pytest.raises(TypeError, match="float64"):
        build(acc=s["acc"].astype(np.float32))
    bad = s["acc"].copy()
    bad[7, 1] = np.nan
    with pytest.raises(ValueError, match="acc: non-finite"):
        build(acc=bad)
    t = s["t"].copy()
    t[5] = t[4]
    with pytest.raises(ValueError, match="strictly increasing"):
        build(t=t)
    with pytest.raises(ValueError, match="P0"):
        build(p0=-st._p0)
    with pytest.raises(TypeError, match="unknown key"):
        build(model={**model, "drag_coef": 1.0})
    with pytest.raises(ValueError, match="noise.drag"):
        build(model={**model, "noise": {**model["noise"], "drag": [0.0, 1.0]}})
    # F-order and sliced inputs are read correctly
    core = build(acc=np.asfortranarray(s["acc"]), quat=s["quat"][::1])
    ref = build()
    times = st.t[1:50]
    np.testing.assert_array_equal(core.run(times), ref.run(times))
    with pytest.raises(ValueError, match="cannot advance"):
        ref.advance(0.0)
    with pytest.raises(ValueError, match="after the last sample"):
        ref.advance(1e9)
    with pytest.raises(ValueError, match="not positive definite"):
        ref.fuse_body_velocity(np.zeros(3), -np.eye(3))


# -- the learned measurement ----------------------------------------------------------
@pytest.fixture(scope="module")
def learned_est(sim_logs) -> OdometryEstimator:
    est = OdometryEstimator(learned=True, gamma=0.5, hidden=[16], seed=1)
    loss = est.fit(sim_logs[1:], epochs=3, progress=False)
    assert loss.shape == (3,) and est.history == list(loss)
    return est


def test_gamma_auto_is_chosen_on_held_back_training_data(sim_logs, tmp_path: Path) -> None:
    est = OdometryEstimator(learned=True, hidden=[8], seed=0)
    assert est.gamma == "auto"
    est.fit(sim_logs[1:], epochs=2, progress=False)
    # one score per candidate (mean outage RMSE on the held-back flight), the best one chosen
    assert set(est.gamma_scores) == {f"{g:g}" for g in GAMMA_CANDIDATES}
    best = min(GAMMA_CANDIDATES, key=lambda g: est.gamma_scores[f"{g:g}"])
    assert est.gamma == best and est.learned is not None and est.learned.gamma == best
    assert est.lipschitz_bound() <= best * (1 + 1e-3)
    assert all(np.isfinite(v) and v > 0 for v in est.gamma_scores.values())
    est.save(tmp_path / "auto.snmnn")
    back = load_model(tmp_path / "auto.snmnn")
    assert back.gamma == best and back.gamma_scores == est.gamma_scores and back.config["gamma"] == "auto"


@pytest.mark.parametrize("network_wins", [True, False])
def test_learned_auto_keeps_the_network_only_where_it_helps(sim_logs, tmp_path: Path, monkeypatch,
                                                            network_wins: bool) -> None:
    # the held-back scores decided here, so that both outcomes are exercised; the rule itself
    # (lowest mean held-back RMSE, the filter without a network among the candidates) is the code's
    real = OdometryEstimator._held_errors

    def held(self, logs, windows=(10.0, 5.0, 2.0)):
        errs = real(self, logs, windows)
        assert errs
        return [1.0 if (self.learned is None) == network_wins else 0.5] * len(errs)

    monkeypatch.setattr(OdometryEstimator, "_held_errors", held)
    est = OdometryEstimator(learned="auto", gamma=2.0, hidden=[8], seed=0, prior_tau=float("inf"))
    assert est.use_learned and est.config["learned"] == "auto"
    est.fit(sim_logs[1:], epochs=2, progress=False)
    assert set(est.gamma_scores) == {"2", "off"}
    assert est.use_learned is network_wins and est.has_network is network_wins
    assert (est.learned is not None) is network_wins and est.dynamics.extra["learned_used"] is network_wins
    log = sim_logs[0]
    pred = est.predict(log, "free", 5.0).pos
    assert np.all(np.isfinite(pred))
    if network_wins:
        assert est.gamma == 2.0 and est.lipschitz_bound() <= 2.0 * (1 + 1e-3)
    else:
        assert est.gamma is None
        with pytest.raises(AttributeError, match="left the network out"):
            est.lipschitz_bound()
        # without the network it is the filter without one, bit for bit
        plain = OdometryEstimator(hidden=[8], seed=0, prior_tau=float("inf"))
        plain.fit(sim_logs[1:], progress=False)
        np.testing.assert_array_equal(pred, plain.predict(log, "free", 5.0).pos)
    est.save(tmp_path / "auto.snmnn")
    back = load_model(tmp_path / "auto.snmnn")
    assert back.use_learned is network_wins and back.gamma_scores == est.gamma_scores
    np.testing.assert_array_equal(back.predict(log, "free", 5.0).pos, pred)
    assert back.stream() is not None


def test_learned_auto_with_gamma_auto_scores_every_candidate_and_none(sim_logs) -> None:
    est = OdometryEstimator(learned="auto", hidden=[8], seed=0, prior_tau=float("inf"))
    est.fit(sim_logs[1:], epochs=2, progress=False)
    assert set(est.gamma_scores) == {f"{g:g}" for g in GAMMA_CANDIDATES} | {"off"}
    best = min(GAMMA_CANDIDATES, key=lambda g: est.gamma_scores[f"{g:g}"])
    assert est.use_learned is (est.gamma_scores[f"{best:g}"] < est.gamma_scores["off"])
    if est.use_learned:
        assert est.gamma == best


def test_learned_option_is_checked() -> None:
    with pytest.raises(ValueError, match="learned"):
        OdometryEstimator(learned="sometimes")
    with pytest.raises(TypeError, match="learned"):
        OdometryEstimator(learned=1.0)


def test_out_of_range_rotor_speeds_move_the_measurement_at_most_gamma_times(learned_est, sim_logs) -> None:
    lv = learned_est.learned
    assert lv is not None and lv.x_scaler is not None
    assert learned_est.gamma == 0.5
    bound = learned_est.lipschitz_bound()
    assert bound <= 0.5 * (1 + 1e-4)  # the projection uses a power-iteration estimate of sigma
    st = learned_est.stepper(sim_logs[0])
    x = learned_inputs(sim_logs[0], st.t, lv.omega_max, lv.groups)
    zx = lv.x_scaler.transform(x)
    scaled = x.copy()
    scaled[:, :4] *= 3.0  # rotor speeds three times the flown ones: far outside the training range
    zs = lv.x_scaler.transform(scaled)
    assert np.min(np.abs(zs[:, :4] - zx[:, :4])) > 3.0  # more than 3 training std away
    for k in (0, 1, 50, 400, 1000):
        ys = []
        for z in (zx[k], zs[k]):
            lv.net.reset()
            if k:
                lv.net.predict(zx[:k])
            ys.append(lv.net.step(z))
        change, step = np.linalg.norm(ys[1] - ys[0]), np.linalg.norm(zs[k] - zx[k])
        assert 0 < change <= bound * step * (1 + 1e-9)


def test_the_gate_keeps_a_wild_measurement_out(learned_est, sim_logs) -> None:
    st = learned_est.stepper(sim_logs[0])
    free = st.free(300, 800)
    assert st.rejected < 10
    wild = learned_est.stepper(sim_logs[0])
    wild.body = np.full_like(st.body, 100.0)  # 100 m/s in every axis: never within 5 sigma
    plain = learned_est.stepper(sim_logs[0])
    plain.body = plain.body_cov = None
    np.testing.assert_array_equal(wild.free(300, 800), plain.free(300, 800))
    assert wild.rejected == 800
    assert not np.array_equal(free, plain.free(300, 800))


def test_learned_save_load(learned_est, sim_logs, tmp_path: Path) -> None:
    path = tmp_path / "odo_net.npz"
    learned_est.save(path)
    back = load_model(path)
    assert isinstance(back, OdometryEstimator) and back.config == learned_est.config
    assert back.lipschitz_bound() == pytest.approx(learned_est.lipschitz_bound(), rel=1e-12)
    np.testing.assert_array_equal(back.predict(sim_logs[0], "free", 8.0).pos,
                                  learned_est.predict(sim_logs[0], "free", 8.0).pos)
    files = back.export_c(tmp_path / "odo.h")
    assert files["filter"].is_file() and files["network"] is not None
    assert "snmnn_odo_net_step" in files["network"].read_text()


# -- C export ------------------------------------------------------------------------
CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-Wshadow",
          "-Wstrict-prototypes", "-Wmissing-prototypes", "-Wdouble-promotion", "-O2"]
DRIVER = r"""
#include <stdio.h>
#define {NAME}_IMPLEMENTATION
#include "{header}"

static int rd(double *v, size_t n) {{ return fread(v, sizeof(double), n, stdin) == n; }}

int main(void) {{
    double hdr[4], x0[{NAME}_N], P0[{NAME}_N * {NAME}_N], r[16], prev[16];
    {name}_state s;
    if (!rd(hdr, 4) || !rd(x0, {NAME}_N) || !rd(P0, {NAME}_N * {NAME}_N)) return 2;
    long n = (long)hdr[0], n_fix = (long)hdr[1];
    int baro = hdr[3] > 0.5;
    double last_baro = 0.0;
    {name}_set(&s, x0, P0);
    for (long i = 0; i < n; i++) {{
        if (!rd(r, 16)) return 3;
        /* r: t, acc[3], quat[4], rpm[4], baro, pos[3] */
        if (i > 0 && {name}_propagate(&s, r[0] - prev[0], prev + 1, prev + 4) < 0) return 7;
        if ({name}_fuse_imu(&s, r + 1, r + 4, r + 8) < 0) return 4;
        if (baro && (i == 0 || r[12] != last_baro)) {{
            if ({name}_fuse_baro(&s, r[12]) < 0) return 5;
            last_baro = r[12];
        }}
        if (i > 0) {{
            fwrite(s.x, sizeof(double), {NAME}_N, stdout);
            if (i <= n_fix && {name}_fuse_position(&s, r + 13, hdr[2]) < 0) return 6;
        }}
        for (int k = 0; k < 16; k++) prev[k] = r[k];
    }}
    return 0;
}}
"""


@pytest.mark.skipif(CC is None, reason="no C compiler (cc/gcc/clang) on PATH")
def test_c_export_equals_the_rust_filter(sim_est, sim_logs, tmp_path: Path) -> None:
    log = sim_logs[0]
    files = sim_est.export_c(tmp_path / "odo.h", name="odo")
    assert files["network"] is None
    src = DRIVER.format(name="odo", NAME="ODO", header="odo.h")
    (tmp_path / "driver.c").write_text(src)
    exe = tmp_path / "driver"
    res = subprocess.run([str(CC), *CFLAGS, "-I", str(tmp_path), str(tmp_path / "driver.c"), "-o", str(exe), "-lm"],
                         capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 0 and res.stderr.strip() == "", res.stderr
    st = sim_est.stepper(log)
    s = native_streams(log)
    baro = s["baro"] - (s["baro"][0] - s["pos"][0, 2])
    n, n_fix = len(s["t"]), 600
    rec = np.hstack([s["t"][:, None], s["acc"], s["quat"], s["rpm"], baro[:, None], s["pos"]])
    payload = np.concatenate([[n, n_fix, sim_est.fix_std, 1.0], st._x0, st._p0.ravel(), rec.ravel()])
    out = subprocess.run([str(exe)], input=payload.astype("<f8").tobytes(), capture_output=True, timeout=60,
                         check=False)
    assert out.returncode == 0, out.stderr
    c_states = np.frombuffer(out.stdout, dtype="<f8").reshape(n - 1, N_STATES)
    core = _core.Odometry(sim_est._core_model(), s["t"], s["acc"], s["quat"], s["rpm"], baro, st._x0, st._p0)
    _, xs, _ = core.run(s["t"][1:], fixes=s["pos"][1:n_fix + 1], fix_std=sim_est.fix_std, record_state=True)
    np.testing.assert_allclose(c_states, xs, rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="float64"):
        sim_est.export_c(tmp_path / "odo32.h", dtype="float32")


LEARNED_DRIVER = r"""
#include <stdio.h>
#define ODO_IMPLEMENTATION
#include "odo.h"
#define ODO_NET_IMPLEMENTATION
#include "odo_net.h"

static int rd(double *v, size_t n) { return fread(v, sizeof(double), n, stdin) == n; }

int main(void) {
    /* hdr: n, n_fix, fix_std, gate, cov[9]; then x0, P0; records of 16 + ODO_NET_N_IN */
    double hdr[13], x0[ODO_N], P0[ODO_N * ODO_N], r[16 + ODO_NET_N_IN], prev[16 + ODO_NET_N_IN], z[3];
    odo_state s;
    odo_net_state net;
    if (!rd(hdr, 13) || !rd(x0, ODO_N) || !rd(P0, ODO_N * ODO_N)) return 2;
    long n = (long)hdr[0], n_fix = (long)hdr[1];
    odo_set(&s, x0, P0);
    odo_net_init(&net);
    for (long i = 0; i < n; i++) {
        if (!rd(r, 16 + ODO_NET_N_IN)) return 3;
        /* r: t, acc[3], quat[4], rpm[4], baro, pos[3], the network's raw inputs */
        if (i > 0 && odo_propagate(&s, r[0] - prev[0], prev + 1, prev + 4) < 0) return 7;
        if (odo_fuse_imu(&s, r + 1, r + 4, r + 8) < 0) return 4;
        odo_net_step(&net, r + 16, z);  /* every sample: its memory sees the first too */
        if (i > 0) {
            if (odo_fuse_body_velocity(&s, z, hdr + 4, r + 4, hdr[3]) < 0) return 5;
            fwrite(s.x, sizeof(double), ODO_N, stdout);
            if (i <= n_fix && odo_fuse_position(&s, r + 13, hdr[2]) < 0) return 6;
        }
        for (int k = 0; k < 16 + ODO_NET_N_IN; k++) prev[k] = r[k];
    }
    return 0;
}
"""


@pytest.mark.skipif(CC is None, reason="no C compiler (cc/gcc/clang) on PATH")
def test_c_export_with_the_learned_measurement_equals_the_rust_filter(learned_est, sim_logs,
                                                                      tmp_path: Path) -> None:
    # the filter's header and the network's, driven as a flight controller would: on a log whose
    # native clock is the estimator's, the learned measurement is fused at every sample
    log = sim_logs[0].resample(learned_est.rate_hz)
    st = learned_est.stepper(log)
    s = native_streams(log)
    np.testing.assert_array_equal(s["t"], st.t)
    assert st.body is not None and st.body_cov is not None
    files = learned_est.export_c(tmp_path / "odo.h", name="odo")
    assert files["network"] == tmp_path / "odo_net.h"
    (tmp_path / "driver.c").write_text(LEARNED_DRIVER)
    exe = tmp_path / "driver"
    res = subprocess.run([str(CC), *CFLAGS, "-I", str(tmp_path), str(tmp_path / "driver.c"), "-o", str(exe), "-lm"],
                         capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 0 and res.stderr.strip() == "", res.stderr
    lv = learned_est.learned
    assert lv is not None and lv.cov is not None
    x_in = learned_inputs(log, st.t, lv.omega_max, lv.groups)
    n, n_fix = len(st.t), 200
    rec = np.hstack([s["t"][:, None], s["acc"], s["quat"], s["rpm"], np.zeros((n, 1)), s["pos"], x_in])
    gate = learned_est.learned_gate
    payload = np.concatenate([[n, n_fix, learned_est.fix_std, gate], lv.cov.ravel(), st._x0, st._p0.ravel(),
                              rec.ravel()])
    out = subprocess.run([str(exe)], input=payload.astype("<f8").tobytes(), capture_output=True, timeout=60,
                         check=False)
    assert out.returncode == 0, out.stderr
    c_states = np.frombuffer(out.stdout, dtype="<f8").reshape(n - 1, N_STATES)
    # the Rust filter with the same measurement, without the barometer as the driver
    core = _core.Odometry(learned_est._core_model(), s["t"], s["acc"], s["quat"], s["rpm"], None, st._x0, st._p0)
    _, xs, _ = core.run(st.t[1:], fixes=s["pos"][1:n_fix + 1], fix_std=learned_est.fix_std, body=st.body[1:],
                        body_cov=st.body_cov[1:], body_gate=gate, record_state=True)
    np.testing.assert_allclose(c_states, xs, rtol=1e-9, atol=1e-9)
    # and the measurement moved the dead reckoning (the test would not see a dropped update otherwise)
    plain = _core.Odometry(learned_est._core_model(), s["t"], s["acc"], s["quat"], s["rpm"], None, st._x0, st._p0)
    _, xp, _ = plain.run(st.t[1:], fixes=s["pos"][1:n_fix + 1], fix_std=learned_est.fix_std, record_state=True)
    assert np.abs(xp[-1, :3] - xs[-1, :3]).max() > 1e-3


def test_learned_multi_step_training(sim_logs, tmp_path: Path) -> None:
    # truncated BPTT over windows: another network than one-step training, the same contract
    kw = {"learned": True, "gamma": 1.0, "hidden": [8], "seed": 0}
    multi = OdometryEstimator(learned_loss="multi-step", learned_window=20, learned_stride=5, **kw)
    one = OdometryEstimator(**kw)
    loss = multi.fit(sim_logs[1:], epochs=2, progress=False)
    one.fit(sim_logs[1:], epochs=2, progress=False)
    assert loss.shape == (2,) and np.all(np.isfinite(loss))
    assert multi.config["learned_loss"] == "multi-step" and multi.config["learned_window"] == 20
    assert multi.lipschitz_bound() <= 1.0 * (1 + 1e-3)  # one power iteration per update, as one-step
    a, b = multi.predict(sim_logs[0], "free", 8.0).pos, one.predict(sim_logs[0], "free", 8.0).pos
    assert np.all(np.isfinite(a)) and not np.array_equal(a, b)
    path = tmp_path / "multi.npz"
    multi.save(path)
    back = load_model(path)
    assert back.config == multi.config
    np.testing.assert_array_equal(back.predict(sim_logs[0], "free", 8.0).pos, a)
    with pytest.raises(ValueError, match="learned_loss"):
        OdometryEstimator(learned=True, learned_loss="two-step")
    with pytest.raises(ValueError, match="learned_window"):
        OdometryEstimator(learned=True, learned_window=0)
    with pytest.raises(ValueError, match="learned_stride"):
        OdometryEstimator(learned=True, learned_stride=1.5)  # type: ignore[arg-type]


# -- wind="auto" on real flights ----------------------------------------------------
def _variance_gain(logs):
    """The fraction of the drag residual's per-sample variance a constant wind per flight
    removes (what wind="auto" compared before it judged the low-frequency power)."""
    from snmnn.odometry.fit import fit_dynamics

    calm, windy = (fit_dynamics(logs, wind=w) for w in (False, True))
    return 1 - np.sum(windy.residual_std[:2] ** 2) / np.sum(calm.residual_std[:2] ** 2)


def test_wind_auto_on_hovering_flights_with_per_flight_drag_offsets(crazyflie_files) -> None:
    # a constant per flight explains ~1 % of the drag residual's variance here but most of
    # its low-frequency power, which is what an outage integrates: the wind state is on
    from conftest import CRAZYFLIE_DIR
    from snmnn.study import load_crazyflie

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        logs = load_crazyflie(CRAZYFLIE_DIR)
    train, _ = snmnn.split_flights(logs, seed=0)
    est = OdometryEstimator()
    est.fit(train, epochs=0, progress=False)
    assert _variance_gain(train) < 0.05
    assert est.wind and est.dynamics.extra["wind_gain"] > 0.5


def test_wind_auto_off_on_the_fast_blackbird_flight() -> None:
    pytest.importorskip("h5py")
    from conftest import DATA_DIR

    path = DATA_DIR / "blackbird" / "clover-yawforward-5ms" / "train" / "data.hdf5"
    if not path.is_file():
        pytest.skip(f"Blackbird flight not found at {path}")
    log = snmnn.load_log(path)
    est = OdometryEstimator()
    est.fit([log], epochs=0, progress=False)
    assert not est.wind and est.dynamics.extra["wind_gain"] < 0.1
