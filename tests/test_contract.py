"""The estimator contract: every kind trains, predicts, steps, streams, saves and loads the same way."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import snmnn
from snmnn import features
from snmnn.contract import BaseEstimator, BaseStepper, Stream, Track, estimator_kinds
from snmnn.estimator import Estimator
from snmnn.hybrid import HybridEstimator, HybridStream
from snmnn.live import AccuracyModel, LiveConfig, LiveEstimator
from snmnn.logs import read_tlog, write_tlog
from snmnn.models import adaptive_physics, hybrid, load_model, recommended
from snmnn.sim import simulate

OUTAGE_T = 6.0


def _kinds() -> dict[str, BaseEstimator]:
    from snmnn.odometry import OdometryEstimator

    # the odometry filter with its defaults (the barometer too: the live loop reads one)
    return {"paper": Estimator(gamma=1.0, hidden=[8], seed=0),
            "physics": adaptive_physics(seed=0),
            "hybrid": hybrid(seed=0),
            "odometry": OdometryEstimator()}


@pytest.fixture(scope="module")
def train() -> list[snmnn.FlightLog]:
    return [simulate("random", 20.0, seed=21), simulate("square", 12.0, seed=22)]


@pytest.fixture(scope="module")
def fitted(train: list[snmnn.FlightLog]) -> dict[str, BaseEstimator]:
    out = _kinds()
    for e in out.values():
        e.fit(train, epochs=2, progress=False)
    return out


@pytest.fixture(scope="module")
def learned_odometry(train: list[snmnn.FlightLog]) -> BaseEstimator:
    """The odometry filter with its learned body-velocity measurement (no barometer)."""
    from snmnn.odometry import OdometryEstimator

    est = OdometryEstimator(baro=False, learned=True, gamma=1.0, hidden=[8], seed=0)
    est.fit(train, epochs=2, progress=False)
    return est


def _estimator(kind: str, fitted: dict[str, BaseEstimator], request: pytest.FixtureRequest) -> BaseEstimator:
    return request.getfixturevalue("learned_odometry") if kind == "odometry+learned" else fitted[kind]


@pytest.fixture(scope="module")
def sim_tlog(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("contract") / "figure8.tlog"
    write_tlog(simulate("figure8", 12.0, seed=3), p)
    return p


def test_every_kind_is_registered_and_public() -> None:
    kinds = estimator_kinds()
    assert kinds["Estimator"] is Estimator and kinds["HybridEstimator"] is HybridEstimator
    assert snmnn.recommended(seed=0).config == recommended(seed=0).config
    assert isinstance(snmnn.recommended(), BaseEstimator) and not snmnn.recommended().fitted
    # the recommended estimator is the odometry filter with its defaults (docs/odometry.md)
    from snmnn.odometry import OdometryEstimator

    assert type(snmnn.recommended()) is OdometryEstimator
    assert snmnn.recommended(seed=3).config == OdometryEstimator(seed=3).config


@pytest.mark.parametrize("kind", ["paper", "physics", "hybrid", "odometry"])
def test_interface(kind: str, fitted: dict[str, BaseEstimator], tmp_path: Path) -> None:
    est = fitted[kind]
    log = simulate("circle", 8.0, seed=5)
    assert isinstance(est, BaseEstimator) and est.fitted
    st = est.stepper(log)
    assert isinstance(st, BaseStepper) and isinstance(st, snmnn.fusion.Stepper)
    teach = est.predict(log, "teacher")
    free = est.predict(log, "free", outage_start=3.0)
    assert isinstance(teach, Track) and teach.pos.shape == free.pos.shape == (len(st) - 1, 3)
    j0 = int(np.searchsorted(st.t, 3.0, side="right")) - 1
    # up to the outage the free track is the teacher-forced one; then it differs
    np.testing.assert_array_equal(free.pos[:j0], teach.pos[:j0])
    assert np.any(free.pos[j0 + 5:] != teach.pos[j0 + 5:])
    # warm, then stepping by hand, equals free (for the SN-MNN stepping from the start too:
    # the hybrid's teacher-forced warm-up also sets its velocity from the log)
    if kind == "paper":
        st.reset()
        by_hand = [st.step(k, st.truth[k - 1]) for k in range(1, j0 + 1)]
    else:
        by_hand = list(st.warm(j0 + 1))
    prev = st.truth[j0]
    for k in range(j0 + 1, len(st)):
        prev = st.step(k, prev)
        by_hand.append(prev)
    np.testing.assert_allclose(np.array(by_hand), free.pos, atol=1e-12)
    with pytest.raises(ValueError, match="expected sample"):
        st.step(3, st.truth[0])
    # save / load through any-kind loader, and pickling: the same predictions
    path = tmp_path / f"{kind}.snmnn"
    est.save(path)
    back = load_model(path)
    assert type(back) is type(est) and back.config == est.config
    np.testing.assert_array_equal(back.predict(log, "free", outage_start=3.0).pos, free.pos)
    again = pickle.loads(pickle.dumps(est))
    np.testing.assert_array_equal(again.predict(log, "teacher").pos, teach.pos)
    assert isinstance(est.config, dict) and isinstance(est.history, list)
    if est.has_network:
        assert est.lipschitz_bound() > 0 and len(est.history) == 2
    else:
        with pytest.raises(AttributeError, match="no network"):
            est.lipschitz_bound()
        assert est.history == [] and est.gamma is None


def test_unfitted_estimators_say_so() -> None:
    log = simulate("hover", 3.0, seed=1)
    for est in _kinds().values():
        with pytest.raises(RuntimeError, match="not fitted"):
            est.predict(log)
        with pytest.raises(RuntimeError, match="not fitted"):
            est.stream(20000.0)


def test_fit_rejects_what_is_not_a_log() -> None:
    for est in _kinds().values():
        with pytest.raises(TypeError, match="FlightLog"):
            est.fit([np.zeros((3, 3))], epochs=0, progress=False)  # type: ignore[list-item]
        with pytest.raises(ValueError, match="at least one"):
            est.fit([], epochs=0, progress=False)


# -- the streaming feature row -----------------------------------------------------------
def _hostile_attitudes(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Quaternions with sign flips and yaw crossing +-pi (and an exact +pi step), rotor speeds."""
    rng = np.random.default_rng(seed)
    yaw = np.cumsum(rng.normal(0.0, 0.4, n)) + np.pi - 0.05
    roll, pitch = rng.normal(0, 0.2, n), rng.normal(0, 0.2, n)
    cr, sr, cp, sp = np.cos(roll / 2), np.sin(roll / 2), np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    q = np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                  cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=1)
    q[rng.random(n) < 0.3] *= -1.0
    q[0] = -np.abs(q[0])  # the first sample with w < 0
    rpm = rng.uniform(5000, 20000, (n, 4))
    return q, rpm


@pytest.mark.parametrize("fs", ["paper", "euler", "thrust"])
def test_feature_row_is_the_batch_row(fs: str) -> None:
    q, rpm = _hostile_attitudes(400, seed=3)
    log = simulate("hover", 8.0, seed=0).resample(50.0)
    n = min(len(log), 400)
    log = log.slice(0, n) if hasattr(log, "slice") else log
    for quat, w in ((q[:n], rpm[:n]), (np.asarray(log.quat), np.asarray(log.rpm))):
        lg = snmnn.FlightLog(t=np.arange(len(quat)) * 0.02, rpm=w, pos=np.zeros((len(quat), 3)),
                             quat=quat / np.linalg.norm(quat, axis=1, keepdims=True),
                             omega_max=24000.0)
        batch = features.exogenous(lg, fs)
        row = features.FeatureRow(fs, 24000.0)
        stream = np.array([row.push(a, b) for a, b in zip(lg.quat, lg.rpm, strict=True)])
        np.testing.assert_array_equal(stream, batch)
        row.reset()
        np.testing.assert_array_equal(row.push(lg.quat[0], lg.rpm[0]), batch[0])


def test_feature_row_bad_omega_max() -> None:
    with pytest.raises(ValueError, match="omega_max"):
        features.FeatureRow("paper", 0.0)


# -- streams: what the live loop runs is what the steppers run -----------------------------
@pytest.mark.parametrize("kind", ["paper", "physics", "hybrid", "odometry", "odometry+learned"])
def test_stream_equals_stepper(kind: str, fitted: dict[str, BaseEstimator], request: pytest.FixtureRequest) -> None:
    est = _estimator(kind, fitted, request)
    kind = kind.split("+")[0]
    # on the estimator's own clock, so the odometry filter's native samples are the stream's
    log = simulate("figure8", 10.0, seed=8).resample(50.0)
    st = est.stepper(log)
    j0 = int(np.searchsorted(st.t, 4.0, side="right")) - 1
    free = st.free(j0)
    teach = st.warm(len(st))
    lg = st.log
    vel = np.asarray(lg.vel) if lg.vel is not None else None
    if kind == "odometry":
        from snmnn.baselines import causal_velocity

        vel = np.zeros_like(st.truth)
        vel[0] = causal_velocity(lg)[0]  # what the offline filter starts from
    s = est.stream()
    assert isinstance(s, Stream)
    assert lg.baro_alt is not None  # the simulated flight has a barometer
    assert s.push(lg.t[0], lg.quat[0], lg.rpm[0], None, False, acc=lg.acc[0], gyro=lg.gyro[0],
                  baro=float(lg.baro_alt[0])) is None
    out = []
    own = None
    for k in range(1, len(st)):
        trusted = k <= j0 + 1
        prev = st.truth[k - 1] if trusted else own
        v = None if vel is None or not trusted else vel[k - 1]
        baro = None if lg.baro_alt is None else float(lg.baro_alt[k])
        own = s.push(lg.t[k], lg.quat[k], lg.rpm[k], prev, trusted, v, acc=lg.acc[k], gyro=lg.gyro[k],
                     baro=baro)
        out.append(own)
    out_a = np.array(out)
    np.testing.assert_allclose(out_a[:j0], teach[:j0], atol=1e-12)
    if kind == "odometry":
        np.testing.assert_array_equal(out_a, np.vstack([teach[:j0], free]))
    elif isinstance(s, HybridStream):
        # the last trusted sample went out before the outage was known: without the offset
        dt = st.t[1] - st.t[0]
        assert np.linalg.norm(out_a[j0] - free[0]) <= 0.5 * np.linalg.norm(s.bias) * dt * dt + 1e-12
        np.testing.assert_allclose(out_a[j0 + 1:], free[1:], atol=1e-9)
    else:
        np.testing.assert_allclose(out_a[j0:], free, atol=1e-12)


@pytest.mark.parametrize("kind", ["paper", "physics", "hybrid", "odometry", "odometry+learned"])
def test_live_loop_flies_every_kind(kind: str, fitted: dict[str, BaseEstimator],
                                    sim_tlog: Path, request: pytest.FixtureRequest) -> None:
    from pymavlink import mavutil

    est = _estimator(kind, fitted, request)
    kind = kind.split("+")[0]
    log = read_tlog(sim_tlog)
    ref = est.predict(log, "free", outage_start=OUTAGE_T)
    cfg = LiveConfig(omega_max=log.omega_max, send_hz=50.0,
                     accuracy=AccuracyModel(0.2, 0.5, 0.3, 0.25, source="test"))
    live = LiveEstimator(est, cfg)
    live.command_outage(True, t=OUTAGE_T)
    conn = mavutil.mavlink_connection(str(sim_tlog), robust_parsing=True)
    out = []
    i = 0
    while (m := conn.recv_match()) is not None:
        if m.get_type() != "BAD_DATA":
            out += live.on_message(m, i * 1e-4)
            i += 1
    if kind != "odometry":  # it waits for the first IMU message
        assert [f.t for f in out] == pytest.approx(list(ref.t), abs=1e-9)
    got = np.array([f.enu for f in out])
    j0 = int(np.searchsorted(ref.t, OUTAGE_T, side="right"))  # first dead-reckoned row
    if kind != "odometry":
        np.testing.assert_allclose(got[:j0], ref.pos[:j0], atol=1e-9)
    if kind == "odometry":
        # live, the filter propagates on the estimator's clock with the IMU interpolated onto
        # it; offline on the log's own clock: close, and better than holding still
        assert len(out) >= len(ref.t) - 1
        on = np.searchsorted(ref.t, np.array([f.t for f in out]) - 1e-6)
        d = np.linalg.norm(got - ref.pos[on], axis=1)
        assert d.max() < 0.05
        hold = np.linalg.norm(ref.truth[-1] - ref.truth[j0 - 1])
        assert np.linalg.norm(got[-1] - ref.truth[-1]) < 0.5 * hold
    elif kind == "paper":
        np.testing.assert_allclose(got[j0:], ref.pos[j0:], atol=1e-9)
    else:
        np.testing.assert_allclose(got[j0 + 1:], ref.pos[j0 + 1:], atol=1e-9)
        assert np.linalg.norm(got[j0] - ref.pos[j0]) < 1e-3


def test_live_rejects_what_is_not_an_estimator() -> None:
    with pytest.raises(TypeError, match="estimator"):
        LiveEstimator(object(), LiveConfig(omega_max=20000.0))  # type: ignore[arg-type]


# -- C export of every kind ------------------------------------------------------------------
_HYBRID_DRIVER = r"""
#include <stdio.h>
#define SNMNN_HYBRID_IMPLEMENTATION
#include "snmnn_hybrid.h"
/* records: t, q[4], rpm[4], prev[3], vel[3], trusted; writes rc then out[3] */
int main(void) {
    double rec[16], out[3], res[4];
    snmnn_hybrid_real tr, qr[4], wr[4], pr[3], vr[3], o[3];
    snmnn_hybrid_state s;
    int i, rc;
    snmnn_hybrid_init(&s);
    while (fread(rec, sizeof(double), 16, stdin) == 16) {
        tr = (snmnn_hybrid_real)rec[0];
        for (i = 0; i < 4; ++i) { qr[i] = (snmnn_hybrid_real)rec[1 + i]; wr[i] = (snmnn_hybrid_real)rec[5 + i]; }
        for (i = 0; i < 3; ++i) { pr[i] = (snmnn_hybrid_real)rec[9 + i]; vr[i] = (snmnn_hybrid_real)rec[12 + i]; }
        rc = snmnn_hybrid_push(&s, tr, qr, wr, pr, vr, (int)rec[15], o);
        for (i = 0; i < 3; ++i) out[i] = (double)o[i];
        res[0] = (double)rc; res[1] = out[0]; res[2] = out[1]; res[3] = out[2];
        fwrite(res, sizeof(double), 4, stdout);
    }
    fprintf(stderr, "%u\n", (unsigned)sizeof(snmnn_hybrid_state));
    return 0;
}
"""


@pytest.mark.parametrize("kind,dtype", [("physics", "float64"), ("hybrid", "float64"),
                                        ("hybrid", "float32")])
def test_hybrid_c_export_equals_the_stream(kind: str, dtype: str, fitted: dict[str, BaseEstimator],
                                           tmp_path: Path) -> None:
    import shutil
    import subprocess

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler on PATH")
    est = fitted[kind]
    info = est.export_c(tmp_path / "snmnn_hybrid.h", dtype=dtype)
    (tmp_path / "main.c").write_text(_HYBRID_DRIVER)
    exe = tmp_path / "prog"
    res = subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-ffp-contract=off",
                          "-I", str(tmp_path), str(tmp_path / "main.c"), "-o", str(exe), "-lm"],
                         capture_output=True, text=True, check=False, timeout=120)
    assert res.returncode == 0 and res.stderr.strip() == "", res.stderr
    log = simulate("figure8", 10.0, seed=8)
    st = est.stepper(log)
    lg = st.log
    j0 = int(np.searchsorted(st.t, 4.0, side="right")) - 1
    vel = np.asarray(lg.vel)
    ref_stream = est.stream()
    recs, ref = [], []
    own = np.zeros(3)
    for k in range(len(st)):
        trusted = 1 <= k <= j0 + 1
        prev = st.truth[k - 1] if k >= 1 else np.zeros(3)
        v = vel[k - 1] if k >= 1 else np.zeros(3)
        out = ref_stream.push(lg.t[k], lg.quat[k], lg.rpm[k], prev if trusted else own, trusted,
                              v if trusted else None)
        if out is not None:
            own = out
        ref.append(np.full(3, np.nan) if out is None else out)
        recs.append(np.r_[lg.t[k], lg.quat[k], lg.rpm[k], prev, v, float(trusted)])
    run = subprocess.run([str(exe)], input=np.array(recs, dtype="<f8").tobytes(), capture_output=True,
                         timeout=60, check=True)
    got = np.frombuffer(run.stdout, dtype="<f8").reshape(-1, 4)
    assert got[0, 0] == 0 and np.all(got[1:, 0] == 1)
    tol = 1e-12 if dtype == "float64" else 2e-3
    # times are absolute seconds of a simulated log (small), so float32 keeps ~1e-6 s
    np.testing.assert_allclose(got[1:, 1:], np.array(ref[1:]), atol=tol, rtol=0)
    assert int(run.stderr.decode().strip()) >= info.state_bytes - 64


def test_sweep_any_kind(train: list[snmnn.FlightLog]) -> None:
    import concurrent.futures as cf

    test = [simulate("circle", 8.0, seed=31)]
    with cf.ThreadPoolExecutor(2) as ex:
        res = snmnn.sweep(train, test, gammas=[0.5, 2.0], estimator="hybrid", epochs=1, executor=ex,
                          windows=(2.0,), progress=False)
    ests = list(res.estimators.values())
    assert all(isinstance(e, HybridEstimator) and e.fitted for e in ests)
    assert sorted(e.gamma for e in ests) == [0.5, 2.0]
    assert all(e.lipschitz_bound() <= e.gamma * (1 + 1e-3) for e in ests)
    free = res.metric("free", window=2.0)[0]
    assert len(free) == 2 and all(np.isfinite(free))
    with pytest.raises(ValueError, match="estimator"):
        snmnn.sweep(train, test, gammas=[1.0], estimator="nope", progress=False)


def test_an_estimator_that_fuses_the_imu_is_its_own_fused_row() -> None:
    from snmnn.evaluate import compare
    from snmnn.odometry import OdometryEstimator

    train = [simulate("random", 20.0, seed=41), simulate("circle", 15.0, seed=42)]
    test = [simulate("square", 15.0, seed=43)]
    odo = OdometryEstimator()
    comp = compare(train, test, estimators={"odometry": odo}, windows=(2.0, 5.0))
    free, fused = comp.row("odometry", "free"), comp.row("odometry", "fused")
    assert free.rmse_3d == fused.rmse_3d
    for w in (2.0, 5.0):
        assert free.windows[w].end_error == fused.windows[w].end_error
    # and it beats holding still on the same windows
    assert free.windows[5.0].end_error < comp.row("hold", "free").windows[5.0].end_error


def test_odometry_stream_refuses_what_it_cannot_fly(fitted: dict[str, BaseEstimator]) -> None:
    from snmnn.odometry import OdometryEstimator

    odo = fitted["odometry"]
    with pytest.raises(ValueError, match="omega_max"):
        odo.stream(omega_max=1.0)
    s = odo.stream()
    s.push(0.0, [1.0, 0, 0, 0], [1e4] * 4, None, False, acc=[0, 0, 9.8])
    with pytest.raises(ValueError, match="accelerometer"):
        s.push(0.02, [1.0, 0, 0, 0], [1e4] * 4, [0.0, 0, 0], True)
    learned = OdometryEstimator(learned=True, hidden=[4])
    learned.fit([simulate("random", 20.0, seed=51), simulate("circle", 15.0, seed=52)], epochs=1,
                progress=False)
    s = learned.stream()  # its network sees the gyro: every push needs it
    with pytest.raises(ValueError, match="gyro"):
        s.push(0.0, [1.0, 0, 0, 0], [1e4] * 4, None, False, acc=[0, 0, 9.8])
    with pytest.raises(ValueError, match="not finite.*acc"):
        s.push(0.0, [1.0, 0, 0, 0], [1e4] * 4, None, False, acc=[0, np.nan, 9.8], gyro=[0, 0, 0])
    with pytest.raises(ValueError, match=r"gyro: expected shape \(3,\)"):
        s.push(0.0, [1.0, 0, 0, 0], [1e4] * 4, None, False, acc=[0, 0, 9.8], gyro=[0, 0])
    with pytest.raises(ValueError, match="gyro: expected 3 numbers"):
        s.push(0.0, [1.0, 0, 0, 0], [1e4] * 4, None, False, acc=[0, 0, 9.8], gyro="fast")


def _odometry_with_network(gamma: float | None, seed: int) -> BaseEstimator:
    from snmnn.odometry import OdometryEstimator

    return OdometryEstimator(learned=True, gamma=gamma, hidden=[8], seed=seed)


def test_sweep_the_odometry_filters_network(train: list[snmnn.FlightLog]) -> None:
    import concurrent.futures as cf

    test = [simulate("circle", 8.0, seed=31)]
    with cf.ThreadPoolExecutor(2) as ex:
        res = snmnn.sweep(train, test, gammas=[0.5, 2.0], estimator=_odometry_with_network, epochs=1,
                          executor=ex, windows=(2.0,), progress=False)
    ests = list(res.estimators.values())
    assert sorted(e.gamma for e in ests) == [0.5, 2.0]
    assert all(e.lipschitz_bound() <= e.gamma * (1 + 1e-3) for e in ests)
    assert all(np.isfinite(v) for v in res.metric("free", window=2.0)[0])
