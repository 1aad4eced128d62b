"""snmnn.Estimator on synthetic flights driven through Eq. (1), and on real ones when present."""

from __future__ import annotations

import dataclasses
import pickle
import warnings

import numpy as np
import pytest
import snmnn
from snmnn import Estimator, FlightLog
from snmnn.estimator import Stepper, Track

G = 9.80665


def _quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 4) quaternions (w, x, y, z) (Shepperd)."""
    out = np.empty((r.shape[0], 4))
    for i, m in enumerate(r):
        tr = np.trace(m)
        if tr > 0:
            s = 2 * np.sqrt(1 + tr)
            out[i] = [s / 4, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
        else:
            j = int(np.argmax(np.diag(m)))
            if j == 0:
                s = 2 * np.sqrt(1 + m[0, 0] - m[1, 1] - m[2, 2])
                out[i] = [(m[2, 1] - m[1, 2]) / s, s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
            elif j == 1:
                s = 2 * np.sqrt(1 + m[1, 1] - m[0, 0] - m[2, 2])
                out[i] = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s]
            else:
                s = 2 * np.sqrt(1 + m[2, 2] - m[0, 0] - m[1, 1])
                out[i] = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4]
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def synthetic_flight(seed: int = 0, duration: float = 20.0, rate: float = 100.0, c: float = 12.0,
                     k_d: float = 0.3, omega_max: float = 20000.0, with_vel: bool = True,
                     source: str | None = None) -> FlightLog:
    """A smooth 3-D flight whose attitude and rotor speeds drive it through Eq. (1).

    The position is a sum of sinusoids; the specific thrust needed to fly it
    is f = a + g e_z + k_d v; the body z axis is f / |f| (yaw a slow
    sinusoid); sum_i (omega_i / omega_max)^2 = |f| / c, split unevenly
    (zero-sum) between the four rotors. So a = R(q) e_z c S - g e_z - k_d v
    holds exactly in continuous time.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration, 1.0 / rate)
    amp = rng.uniform(0.3, 1.0, (3, 2)) * np.array([[1.0], [1.0], [0.3]])
    freq = rng.uniform(0.05, 0.25, (3, 2))
    phase = rng.uniform(0, 2 * np.pi, (3, 2))
    w = 2 * np.pi * freq
    arg = w[None] * t[:, None, None] + phase[None]
    pos = np.array([0.0, 0.0, 1.5]) + np.sum(amp * np.sin(arg), axis=2)
    vel = np.sum(amp * w * np.cos(arg), axis=2)
    acc = -np.sum(amp * w**2 * np.sin(arg), axis=2)
    f = acc + np.array([0.0, 0.0, G]) + k_d * vel
    zb = f / np.linalg.norm(f, axis=1, keepdims=True)
    yaw = 0.4 * np.sin(2 * np.pi * 0.07 * t + rng.uniform(0, 2 * np.pi))
    xc = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=1)
    yb = np.cross(zb, xc)
    yb /= np.linalg.norm(yb, axis=1, keepdims=True)
    xb = np.cross(yb, zb)
    quat = _quat_from_matrix(np.stack([xb, yb, zb], axis=2))
    s = np.linalg.norm(f, axis=1) / c
    d = 0.05 * np.sin(2 * np.pi * 0.3 * t)[:, None] * np.array([1.0, -1.0, 1.0, -1.0])
    rpm = np.sqrt(s[:, None] / 4 * (1 + d)) * omega_max
    return FlightLog(t=t, rpm=rpm, pos=pos, quat=quat, vel=vel if with_vel else None,
                     omega_max=omega_max, meta={"source": source or f"synthetic-{seed}"})


@pytest.fixture(scope="module")
def flights() -> list[FlightLog]:
    return [synthetic_flight(seed=s) for s in range(4)]


@pytest.fixture(scope="module")
def trained(flights: list[FlightLog]) -> Estimator:
    est = Estimator(gamma=1.0, hidden=[16], rate_hz=50, seed=1)
    est.fit(flights[:3], epochs=15, progress=False)
    return est


def _rmse(track: Track) -> float:
    return float(np.sqrt(np.mean(np.sum((track.pos - track.truth) ** 2, axis=1))))


def test_synthetic_flight_obeys_eq1() -> None:
    log = synthetic_flight(seed=3)
    from snmnn.features import thrust_vector

    acc = np.gradient(log.vel, log.t, axis=0)
    model = 12.0 * thrust_vector(log.quat, log.rpm_norm) - 0.3 * log.vel - np.array([0, 0, G])
    assert np.max(np.abs(acc - model)[5:-5]) < 1e-3


def test_fit_returns_losses_and_predicts_metres(trained: Estimator, flights: list[FlightLog]) -> None:
    assert trained.fitted
    losses = np.asarray(trained.history)
    assert losses.shape == (15,) and np.all(np.isfinite(losses))
    assert losses[-1] < losses[0]
    track = trained.predict(flights[3])
    n = len(flights[3].resample(50).t)
    assert track.mode == "teacher" and track.outage_start is None
    assert track.pos.shape == (n - 1, 3) and track.truth.shape == (n - 1, 3) and track.t.shape == (n - 1,)
    np.testing.assert_allclose(track.truth, flights[3].resample(50).pos[1:])
    # metres: the prediction lives where the flight is, not in standardised units
    spread = float(np.sqrt(np.mean(np.sum((track.truth - track.truth.mean(0)) ** 2, axis=1))))
    assert _rmse(track) < 0.25 * spread


def test_teacher_rmse_beats_untrained(trained: Estimator, flights: list[FlightLog]) -> None:
    untrained = Estimator(gamma=1.0, hidden=[16], rate_hz=50, seed=1)
    assert untrained.fit(flights[:3], epochs=0, progress=False).shape == (0,)
    test = flights[3]
    good, bad = _rmse(trained.predict(test)), _rmse(untrained.predict(test))
    assert good < 0.2  # metres, on a flight spanning ~2-3 m
    assert good < 0.5 * bad


def test_delta_target_integrates(flights: list[FlightLog]) -> None:
    est = Estimator(gamma=1.0, hidden=[16], rate_hz=50, target="delta", seed=2)
    est.fit(flights[:3], epochs=10, progress=False)
    assert est.y_scaler is not None
    assert np.all(est.y_scaler.std < 0.1)  # trained on per-sample increments, metres
    teacher = est.predict(flights[3])
    assert _rmse(teacher) < 0.05
    st = est.stepper(flights[3])
    st.warm(5)
    prev = st.truth[4]
    y = st.step(5, prev)
    assert np.linalg.norm(y - prev) < 0.2  # an increment of one 20 ms step added to prev


def test_stepper_matches_batched_teacher(trained: Estimator, flights: list[FlightLog]) -> None:
    st = trained.stepper(flights[3])
    assert isinstance(st, Stepper)
    batched = st.warm(len(st))
    st.reset()
    looped = np.array([st.step(k, st.truth[k - 1]) for k in range(1, len(st))])
    np.testing.assert_allclose(looped, batched, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(trained.predict(flights[3]).pos, batched)


def test_stepper_errors(trained: Estimator, flights: list[FlightLog]) -> None:
    st = trained.stepper(flights[3])
    with pytest.raises(ValueError, match="expected sample k=1"):
        st.step(2, st.truth[1])
    with pytest.raises(ValueError, match="prev_pos"):
        st.step(1, np.zeros(2))
    with pytest.raises(ValueError, match="prev_pos"):
        st.step(1, np.array([np.nan, 0, 0]))
    st.warm(len(st))
    with pytest.raises(ValueError, match="past the last sample"):
        st.step(len(st), st.truth[-1])


def test_free_mode_matches_teacher_then_diverges(trained: Estimator, flights: list[FlightLog]) -> None:
    log = flights[3]
    teacher = trained.predict(log, mode="teacher")
    start = 8.0
    free = trained.predict(log, mode="free", outage_start=start)
    assert free.mode == "free" and free.outage_start == start
    before = free.t <= start + 0.02 / 2  # predictions made from a true previous position
    np.testing.assert_array_equal(free.pos[before], teacher.pos[before])
    after = free.t > start + 0.03
    assert np.max(np.abs(free.pos[after] - teacher.pos[after])) > 1e-3
    # free from the second sample: only the first prediction is teacher-forced
    free0 = trained.predict(log, mode="free")
    np.testing.assert_array_equal(free0.pos[0], teacher.pos[0])
    assert np.max(np.abs(free0.pos[1:] - teacher.pos[1:])) > 1e-3


def test_predict_argument_errors(trained: Estimator, flights: list[FlightLog]) -> None:
    with pytest.raises(ValueError, match="mode"):
        trained.predict(flights[0], mode="fused")
    with pytest.raises(ValueError, match="outage_start"):
        trained.predict(flights[0], mode="teacher", outage_start=3.0)
    with pytest.raises(ValueError, match="outage_start"):
        trained.predict(flights[0], mode="free", outage_start=1e6)
    with pytest.raises(RuntimeError, match="not fitted"):
        Estimator(hidden=[4]).predict(flights[0])


def test_bad_logs_raise_named_errors(flights: list[FlightLog]) -> None:
    log = synthetic_flight(seed=9, duration=3.0, source="bad-flight.ulg")
    log.rpm = None  # a log that lost a stream after construction
    est = Estimator(hidden=[4])
    with pytest.raises(ValueError, match=r"bad-flight\.ulg.*'rpm'"):
        est.fit([log], epochs=1, progress=False)
    with pytest.raises(TypeError, match="FlightLog"):
        est.fit([np.zeros((10, 3))], epochs=1, progress=False)
    with pytest.raises(ValueError, match="at least one"):
        est.fit([], epochs=1, progress=False)
    short = synthetic_flight(seed=9, duration=0.03, source="short.csv")
    with pytest.raises(ValueError, match="short.csv"):
        est.fit([short], epochs=1, progress=False)
    with pytest.raises(ValueError, match="features"):
        Estimator(features="quaternions")
    with pytest.raises(ValueError, match="target"):
        Estimator(target="velocity")
    with pytest.raises(ValueError, match="rate_hz"):
        Estimator(rate_hz=0)


@pytest.mark.parametrize("features", ["paper", "euler", "thrust"])
def test_feature_sets_train(features: str, flights: list[FlightLog]) -> None:
    est = Estimator(hidden=[8], features=features, rate_hz=25)
    losses = est.fit(flights[:2], epochs=2, progress=False)
    assert est.net.n_inputs == {"paper": 11, "euler": 10, "thrust": 14}[features]
    assert np.all(np.isfinite(losses))
    assert np.all(np.isfinite(est.predict(flights[3], mode="free", outage_start=5.0).pos))


def test_save_load_pickle_bit_exact(trained: Estimator, flights: list[FlightLog], tmp_path) -> None:
    path = tmp_path / "est.npz"
    trained.save(path)
    loaded = Estimator.load(path)
    unpickled = pickle.loads(pickle.dumps(trained))
    ref_t = trained.predict(flights[3])
    ref_f = trained.predict(flights[3], mode="free", outage_start=6.0)
    for other in (loaded, unpickled):
        assert other.config == trained.config
        assert other.history == trained.history
        np.testing.assert_array_equal(other.x_scaler.mean, trained.x_scaler.mean)
        np.testing.assert_array_equal(other.y_scaler.std, trained.y_scaler.std)
        for k, v in trained.net.weights().items():
            np.testing.assert_array_equal(other.net.weights()[k], v)
        np.testing.assert_array_equal(other.predict(flights[3]).pos, ref_t.pos)
        np.testing.assert_array_equal(other.predict(flights[3], "free", 6.0).pos, ref_f.pos)


def test_unfitted_round_trip_and_bad_files(tmp_path) -> None:
    est = Estimator(hidden=[4], gamma=None, features="thrust", target="delta")
    path = tmp_path / "raw.npz"
    est.save(path)
    back = Estimator.load(path)
    assert not back.fitted and back.gamma is None and back.features == "thrust"
    bad = tmp_path / "net.npz"
    snmnn.SNMNN(n_inputs=11, n_outputs=3, hidden=[4]).save(bad)
    with pytest.raises(ValueError, match="Estimator"):
        Estimator.load(bad)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="junk.npz"):
        Estimator.load(junk)


def test_progress_bar_and_callback(flights: list[FlightLog]) -> None:
    seen: list[int] = []
    est = Estimator(hidden=[4])
    losses = est.fit(flights[:1], epochs=5, progress=True,
                     callback=lambda e, loss: seen.append(e) or e < 2)
    assert seen == [0, 1, 2] and losses.shape == (3,)


def test_quaternion_sign_does_not_matter(trained: Estimator) -> None:
    log = synthetic_flight(seed=5)
    flipped = synthetic_flight(seed=5)
    flipped.quat = -flipped.quat
    flipped.quat[::7] *= -1  # scattered flips on top
    np.testing.assert_allclose(trained.predict(log).pos, trained.predict(flipped).pos, atol=1e-9)


def test_real_crazyflie_flights(crazyflie_files) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # RPM-deck dropout warnings of the loader
        logs = [snmnn.load_log(p) for p in crazyflie_files[:4]]
    est = Estimator(hidden=[32], seed=0)
    est.fit(logs[:3], epochs=3, progress=False)
    untrained = Estimator(hidden=[32], seed=0)
    untrained.fit(logs[:3], epochs=0, progress=False)
    track = est.predict(logs[3])
    assert np.all(np.isfinite(track.pos))
    assert _rmse(track) < _rmse(untrained.predict(logs[3]))


def test_omega_max_of_the_training_flights_is_recorded(trained: Estimator, flights: list[FlightLog],
                                                        tmp_path) -> None:
    assert trained.omega_max == flights[0].omega_max
    p = tmp_path / "e.snmnn"
    trained.save(p)
    assert Estimator.load(p).omega_max == trained.omega_max
    assert pickle.loads(pickle.dumps(trained)).omega_max == trained.omega_max
    other = dataclasses.replace(flights[1], omega_max=2 * flights[1].omega_max,
                                rpm=2 * flights[1].rpm)
    mixed = Estimator(hidden=[4])
    with pytest.warns(UserWarning, match="different omega_max"):
        mixed.fit([flights[0], other], epochs=0, progress=False)
    assert mixed.omega_max is None


@pytest.mark.parametrize("target", ["position", "delta"])
def test_feedback_model_reproduces_free_mode(flights: list[FlightLog], target: str) -> None:
    est = Estimator(hidden=[8], target=target, rate_hz=25)
    est.fit(flights[:2], epochs=1, progress=False)
    log = flights[2]
    st = est.stepper(log)
    j0 = 30
    free = st.free(j0)
    # the core's closed-loop rollout with the estimator's affine feedback
    res = snmnn.estimator.prepare_log(log, est.rate_hz)
    x, _ = snmnn.features.make_xy(res, est.features, est.target)
    xs = est.x_scaler.transform(x)
    # row r of x predicts sample r + 1 from the position at r: the free rows start at j0 + 1
    ys = est.net.predict_free(xs, est.feedback(), start=j0 + 1)
    y = est.y_scaler.inverse(ys)[j0:]
    pos = y if target == "position" else res.pos[j0] + np.cumsum(y, axis=0)
    np.testing.assert_allclose(pos, free, rtol=0, atol=1e-8)


def test_multi_step_training_option(flights: list[FlightLog]) -> None:
    est = Estimator(hidden=[8], target="delta", loss="multi-step", window=10, optimizer="adam")
    loss = est.fit(flights[:2], epochs=2, progress=False)
    assert loss.shape == (2,) and np.all(np.isfinite(loss))
    assert est.config["loss"] == "multi-step" and est.config["window"] == 10
    with pytest.raises(ValueError, match="loss"):
        Estimator(loss="many-step")
    with pytest.raises(ValueError, match="window"):
        Estimator(window=0)
    with pytest.raises(ValueError, match="optimizer"):
        Estimator(optimizer="rmsprop")


@pytest.mark.parametrize("target", ["position", "delta"])
@pytest.mark.parametrize("features", ["paper", "euler", "thrust"])
def test_free_in_the_core_equals_stepping_bit_for_bit(target: str, features: str) -> None:
    """Stepper.free runs the dead reckoning in the core (SNMNN.rollout); it gives the
    bits of the per-sample Python loop it replaced (BaseStepper._free over _step)."""
    from snmnn.contract import BaseStepper

    logs = [snmnn.simulate(p, 30.0, seed=i) for i, p in enumerate(["random", "square", "circle"])]
    est = snmnn.Estimator(hidden=[16], target=target, features=features, seed=1)
    est.fit(logs[:2], epochs=2, progress=False)
    fast, slow = est.stepper(logs[2]), est.stepper(logs[2])
    n = len(fast)
    for j0, j1 in ((0, n - 1), (100, 600), (n - 300, n - 1)):
        got = fast.free(j0, j1)
        slow.warm(j0 + 1)
        want = BaseStepper._free(slow, j0, j1)
        assert got.shape == (j1 - j0, 3)
        assert np.array_equal(got, want)


def test_rollout_checks_its_arguments() -> None:
    net = snmnn.SNMNN(n_inputs=5, n_outputs=3, hidden=[4], seed=0)
    ok = {"exo": np.zeros((4, 2)), "prev0": np.zeros(3), "x_mean": np.zeros(3), "x_std": np.ones(3),
          "y_mean": np.zeros(3), "y_std": np.ones(3)}
    assert net.rollout(**ok).shape == (4, 3)
    with pytest.raises(ValueError, match=r"exo: expected shape \(T, 2\)"):
        net.rollout(**{**ok, "exo": np.zeros((4, 3))})
    with pytest.raises(ValueError, match=r"x_std: expected shape \(3,\)"):
        net.rollout(**{**ok, "x_std": np.ones(2)})
    with pytest.raises(ValueError, match="prev0"):
        net.rollout(**{**ok, "prev0": np.array([0.0, np.nan, 0.0])})
    with pytest.raises(ValueError, match="3 outputs"):
        snmnn.SNMNN(n_inputs=5, n_outputs=2, hidden=[4]).rollout(
            **{**ok, "exo": np.zeros((4, 2))})
