"""snmnn._core.Eq1Stepper / Eq1State / eq1_rollout: Eq. (1), the hybrid stepper
and the physics baseline in the core, equal to the NumPy reference.

References (``tests/reference_physics.py``, the package's Python
implementations from before the numerics moved into the core):
``ReferenceHybridStepper`` (``warm``, ``step``, ``free``, ``bias``,
``velocity``), ``rollout`` (``Physics.rollout``) and
``ReferenceHybridStream``, and :meth:`snmnn.baselines.Physics.acceleration`.
Under test: the core objects themselves and the package's public paths that
now run them (:class:`snmnn.hybrid.HybridStepper`, ``Physics.rollout`` /
``rollout_windows``, :class:`snmnn.hybrid.HybridStream`). Estimators: ``snmnn.models.adaptive_physics(seed=0)`` (zero
residual, offset adaptation) and ``snmnn.models.hybrid(seed=0)`` (an SN-MNN
residual, trained a few epochs; the core runs that network itself), each
fitted on simulated flights and on Crazyflie flights. Tolerance: 1e-12 m
(absolute) on every window of ``tile_windows(t, 2.0)`` and ``(t, 10.0)``.
"""

from __future__ import annotations

import numpy as np
import pytest
import reference_physics as RP
import snmnn
from snmnn import _core
from snmnn import features as F
from snmnn.baselines import Physics, causal_velocity
from snmnn.estimator import prepare_log
from snmnn.evaluate import tile_windows
from snmnn.hybrid import RESIDUAL_FEATURES, HybridEstimator, HybridStepper, residual_inputs
from snmnn.models import adaptive_physics, hybrid

TOL = 1e-12
RATE = 50.0
EPOCHS = 2


def _thrust(log) -> np.ndarray:
    return F.thrust_vector(F.continuous_quat(log.quat), log.rpm / log.omega_max)


def core_stepper(est: HybridEstimator, st) -> _core.Eq1Stepper:
    """The core stepper of the flight a (reference) HybridStepper runs on, from public state."""
    ph = est.physics
    assert ph is not None
    kw = {}
    if not est.zero_residual:
        cols = RESIDUAL_FEATURES[est.residual_features]
        assert cols[0] == "vel"  # the core's input row is [v, exo]
        log = st.log
        exo = {"thrust": _thrust(log), "rpm": log.rpm / log.omega_max, "quat": F.continuous_quat(log.quat)}
        xs, ys = est.x_scaler, est.y_scaler
        assert xs is not None and ys is not None
        kw = {"net": est.net._net, "exo": residual_inputs(est.residual_features, np.zeros((len(st), 3)), exo)[:, 3:],
              "x_mean": xs.mean, "x_std": xs.std, "y_mean": ys.mean, "y_std": ys.std}
    return _core.Eq1Stepper(st.t, st.truth, st.vel, _thrust(st.log), c=ph.c, k_d=ph.k_d, g=ph.g,
                            velocity_gain=est.velocity_gain, adapt_n=round(est.adapt_s * est.rate_hz), **kw)


def _split(logs: list) -> tuple[list, list]:
    return snmnn.split_flights(logs, ratio=(3, 2), seed=0)


@pytest.fixture(scope="module")
def sim_flights() -> tuple[list, list]:
    patterns = ("random", "square", "random", "circle", "random", "figure8", "random")
    logs = [snmnn.simulate(p, 40.0, seed=s) for s, p in enumerate(patterns)]
    return _split(logs)


@pytest.fixture(scope="module")
def cf_flights(crazyflie_files) -> tuple[list, list]:
    from snmnn.study import load_crazyflie

    return _split(load_crazyflie(crazyflie_files[0].parent))


@pytest.fixture(scope="module", params=["sim", "crazyflie"])
def split(request, sim_flights) -> tuple[list, list]:
    """(train, test) of the simulated flights, then of the Crazyflie flights (skipped when absent)."""
    return sim_flights if request.param == "sim" else request.getfixturevalue("cf_flights")


def _fitted(kind: str, train: list) -> HybridEstimator:
    est = adaptive_physics(seed=0) if kind == "physics" else hybrid(seed=0)
    est.fit(train, epochs=0 if kind == "physics" else EPOCHS, progress=False)
    return est


@pytest.fixture(scope="module", params=[("sim", "physics"), ("sim", "hybrid"),
                                        ("crazyflie", "physics"), ("crazyflie", "hybrid")],
                ids=lambda p: f"{p[0]}-{p[1]}")
def case(request, sim_flights) -> tuple[HybridEstimator, list]:
    data, kind = request.param
    train, test = sim_flights if data == "sim" else request.getfixturevalue("cf_flights")
    return _fitted(kind, train), test


def _max_err(a: np.ndarray, b: np.ndarray) -> float:
    assert a.shape == b.shape
    return float(np.max(np.abs(a - b))) if a.size else 0.0


#: What is tested against the reference: the core object, and the package's stepper on it.
IMPLS = ("core", "HybridStepper")


def _pair(impl: str, est: HybridEstimator, log) -> tuple[RP.ReferenceHybridStepper, object]:
    """(the NumPy reference stepper, the stepper under test) of one flight."""
    ref = RP.ReferenceHybridStepper(est, log)
    if impl == "core":
        return ref, core_stepper(est, ref)
    st = est.stepper(log)
    assert isinstance(st, HybridStepper)
    np.testing.assert_array_equal(st.t, ref.t)
    np.testing.assert_array_equal(st.truth, ref.truth)
    return ref, st


def _windows(impl: str, st, tiles: list) -> list:
    if impl == "core":
        return st.free_windows(tiles)
    return [st.free(j0, j1) for j0, j1 in tiles]


@pytest.mark.parametrize("impl", IMPLS)
def test_warm_equals_python(case, impl: str) -> None:
    est, test = case
    for log in test:
        st, core = _pair(impl, est, log)
        n = len(st)
        assert len(core) == n
        assert _max_err(core.warm(n), st.warm(n)) <= TOL
        for k in (1, 2, 3, n // 3, n // 2, n - 1):
            assert _max_err(core.warm(k), st.warm(k)) <= TOL
            assert _max_err(core.bias, st.bias) <= TOL
            np.testing.assert_array_equal(core.velocity, st.velocity)
            assert core.next_k == st.next_k == k


@pytest.mark.parametrize("impl", IMPLS)
@pytest.mark.parametrize("window_s", [2.0, 10.0])
def test_free_equals_python_on_every_window(case, window_s: float, impl: str) -> None:
    est, test = case
    n_windows = 0
    for log in test:
        st, core = _pair(impl, est, log)
        tiles = tile_windows(st.t, window_s)
        got = _windows(impl, core, tiles)
        assert len(got) == len(tiles)
        for (j0, j1), g in zip(tiles, got):
            expect = st.free(j0, j1)
            assert _max_err(g, expect) <= TOL, f"window ({j0}, {j1})"
            n_windows += 1
        for j0, j1 in tiles[:3]:  # one call per window gives the same
            assert _max_err(core.free(j0, j1), st.free(j0, j1)) <= TOL
            assert _max_err(core.bias, st.bias) <= TOL
            assert core.next_k == st.next_k == j1 + 1
        # the whole flight from its first sample
        assert _max_err(core.free(0), st.free(0)) <= TOL
    assert n_windows > 0


@pytest.mark.parametrize("impl", IMPLS)
def test_step_sequences_equal_python(case, impl: str) -> None:
    est, test = case
    rng = np.random.default_rng(0)
    for log in test[:3]:
        st, core = _pair(impl, est, log)
        n = len(st)
        j0 = n // 3
        st.warm(j0 + 1)
        core.warm(j0 + 1)
        prev_py = prev_core = st.truth[j0]
        for k in range(j0 + 1, min(n, j0 + 501)):
            p_py = st.step(k, prev_py)
            p_core = core.step(k, prev_core)
            assert _max_err(p_core, p_py) <= TOL, f"step {k}"
            assert _max_err(core.velocity, st.velocity) <= TOL
            # fused-like feedback: the position a filter would hand back, or the truth
            if k % 7 == 0:
                prev_py = prev_core = st.truth[k]
            else:
                d = rng.normal(0.0, 0.01, 3)
                prev_py, prev_core = p_py + d, p_core + d
        assert core.next_k == st.next_k


@pytest.mark.parametrize("impl", IMPLS)
def test_velocity_gain_steps_equal_python(split, impl: str) -> None:
    train, test = split
    est = HybridEstimator(zero_residual=True, adapt_s=2.0, velocity_gain=0.3)
    est.fit(train, epochs=0, progress=False)
    for log in test[:2]:
        st, core = _pair(impl, est, log)
        rng = np.random.default_rng(1)
        for start in (1, len(st) // 2):
            st.warm(start)
            core.warm(start)
            prev = st.truth[start - 1]
            for k in range(start, min(len(st), start + 300)):
                p_py, p_core = st.step(k, prev), core.step(k, prev)
                assert _max_err(p_core, p_py) <= TOL
                assert _max_err(core.velocity, st.velocity) <= TOL
                prev = p_py + rng.normal(0.0, 0.02, 3)


def test_physics_rollout_equals_python(split) -> None:
    train, test = split
    phys = Physics.fit([prepare_log(lg, RATE) for lg in train])
    n_windows = 0
    for log in test:
        res = prepare_log(log, RATE)
        vel = causal_velocity(res)
        args = (res.t, res.pos, vel, _thrust(res))
        coef = {"c": phys.c, "k_d": phys.k_d, "g": phys.g}
        n = len(res.t)
        for window_s in (2.0, 10.0):
            tiles = tile_windows(res.t, window_s)
            got = _core.eq1_rollout_windows(*args, tiles, **coef)
            public = phys.rollout_windows(res, tiles, vel)
            assert len(got) == len(public) == len(tiles)
            for (j0, j1), g, pub in zip(tiles, got, public):
                assert _max_err(g, RP.rollout(phys, res, j0, j1, vel)) <= TOL
                np.testing.assert_array_equal(pub, g)
                np.testing.assert_array_equal(phys.rollout(res, j0, j1, vel), g)
                n_windows += 1
        whole = RP.rollout(phys, res, 0, n - 1, vel)
        assert _max_err(_core.eq1_rollout(*args, 0, n - 1, **coef), whole) <= TOL
        assert _max_err(phys.rollout(res, 0, n - 1), RP.rollout(phys, res, 0, n - 1)) <= TOL
        a = _core.eq1_acceleration(_thrust(res), vel, **coef)
        assert _max_err(a, phys.acceleration(_thrust(res), vel)) <= TOL
    assert n_windows > 0


def test_without_adaptation_free_is_the_physics_rollout(split) -> None:
    # with adaptation off, free() is the physics baseline (same numbers, one code path)
    train, test = split
    est = HybridEstimator(zero_residual=True)
    est.fit(train, epochs=0, progress=False)
    ph = est.physics
    assert ph is not None
    st = est.stepper(test[0])
    core = core_stepper(est, st)
    tiles = tile_windows(st.t, 2.0)
    roll = _core.eq1_rollout_windows(st.t, st.truth, st.vel, _thrust(st.log), tiles, c=ph.c, k_d=ph.k_d, g=ph.g)
    for a, b in zip(core.free_windows(tiles), roll):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(core.bias, 0.0)


def test_network_copy_is_independent(sim_flights) -> None:
    train, test = sim_flights
    est = _fitted("hybrid", train)
    st = est.stepper(test[0])
    core = core_stepper(est, st)
    before = core.free(100, 200)
    est.net.fit(np.zeros((10, est.net.n_inputs)), np.ones((10, 3)), epochs=1)  # changes the estimator's net
    np.testing.assert_array_equal(core.free(100, 200), before)
    assert not np.array_equal(core_stepper(est, st).free(100, 200), before)


def _small_flight(n: int = 50) -> dict:
    t = np.arange(n) / RATE
    return {"t": t, "pos": np.zeros((n, 3)), "vel": np.zeros((n, 3)),
            "thrust": np.tile([0.0, 0.0, 0.8], (n, 1))}


def test_bad_input_raises_naming_the_argument() -> None:
    f = _small_flight()
    coef = {"c": 12.0, "k_d": 0.3, "g": 9.80665}
    for name, value in (("t", f["t"][:-1]), ("pos", f["pos"][:, :2]), ("vel", f["vel"][:10]),
                        ("thrust", np.where(np.arange(150).reshape(50, 3) == 40, np.nan, f["thrust"])),
                        ("t", np.where(np.arange(50) == 7, f["t"][6], f["t"])),
                        ("pos", np.full((50, 3), np.inf))):
        with pytest.raises(ValueError, match=name):
            _core.Eq1Stepper(**(f | {name: value}), **coef)
    for name in ("c", "k_d", "g"):
        with pytest.raises(ValueError, match=name):
            _core.Eq1Stepper(**f, **(coef | {name: np.nan}))
    with pytest.raises(ValueError, match="velocity_gain"):
        _core.Eq1Stepper(**f, **coef, velocity_gain=-0.1)
    with pytest.raises(ValueError, match="adapt_n"):
        _core.Eq1Stepper(**f, **coef, adapt_n=-1)
    with pytest.raises(ValueError, match="exo"):
        _core.Eq1Stepper(**f, **coef, exo=np.zeros((50, 3)))
    net = snmnn.SNMNN(n_inputs=6, n_outputs=3, hidden=[4])
    scalers = {"x_mean": np.zeros(6), "x_std": np.ones(6), "y_mean": np.zeros(3), "y_std": np.ones(3)}
    with pytest.raises(ValueError, match="exo"):
        _core.Eq1Stepper(**f, **coef, net=net._net, **scalers)
    with pytest.raises(ValueError, match="exo"):
        _core.Eq1Stepper(**f, **coef, net=net._net, exo=np.zeros((49, 3)), **scalers)
    with pytest.raises(ValueError, match="exo"):
        _core.Eq1Stepper(**f, **coef, net=net._net, exo=np.zeros((50, 4)), **scalers)
    with pytest.raises(ValueError, match="x_std"):
        _core.Eq1Stepper(**f, **coef, net=net._net, exo=np.zeros((50, 3)), **(scalers | {"x_std": np.zeros(6)}))
    with pytest.raises(ValueError, match="y_mean"):
        _core.Eq1Stepper(**f, **coef, net=net._net, exo=np.zeros((50, 3)), **(scalers | {"y_mean": np.zeros(2)}))
    with pytest.raises(TypeError, match="net"):
        _core.Eq1Stepper(**f, **coef, net=net)  # the SNMNN, not its core
    st = _core.Eq1Stepper(**f, **coef, net=net._net, exo=np.zeros((50, 3)), **scalers)
    with pytest.raises(ValueError, match="k=1 next"):
        st.step(2, np.zeros(3))
    with pytest.raises(ValueError, match="prev_pos"):
        st.step(1, np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="prev_pos"):
        st.step(1, np.zeros(2))
    with pytest.raises(ValueError, match="k"):
        st.step(-1, np.zeros(3))
    assert st.next_k == 1
    with pytest.raises(ValueError, match="warm"):
        st.warm(0)
    with pytest.raises(ValueError, match="warm"):
        st.warm(51)
    with pytest.raises(ValueError, match="free"):
        st.free(10, 10)
    with pytest.raises(ValueError, match="free"):
        st.free(10, 50)
    with pytest.raises(ValueError, match="windows"):
        st.free_windows([(0, 5), (-1, 5)])
    st.warm(50)
    with pytest.raises(ValueError, match="past the last sample"):
        st.step(50, np.zeros(3))
    with pytest.raises(ValueError, match="window"):
        _core.eq1_rollout(f["t"], f["pos"], f["vel"], f["thrust"], 5, 60, **coef)
    with pytest.raises(ValueError, match="vel"):
        _core.eq1_acceleration(f["thrust"], f["vel"][:3], **coef)


def test_divergence_raises_instead_of_returning_nan() -> None:
    f = _small_flight()
    coef = {"c": 12.0, "k_d": 1e307, "g": 9.80665}
    f["vel"][:] = 1.0
    st = _core.Eq1Stepper(**f, **coef)
    with pytest.raises(snmnn.TrainingError, match="diverged"):
        st.free(0, 40)
    with pytest.raises(snmnn.TrainingError, match="diverged"):
        _core.eq1_rollout(f["t"], f["pos"], f["vel"], f["thrust"], 0, 40, **coef)


def test_state_driven_from_python_equals_the_python_stepper(sim_flights) -> None:
    """The per-step API with the residual passed in: the network stays in Python."""
    train, test = sim_flights
    est = hybrid(seed=0)
    est.velocity_gain = 0.3
    est.fit(train, epochs=EPOCHS, progress=False)
    ph, xs, ys = est.physics, est.x_scaler, est.y_scaler
    assert ph is not None and xs is not None and ys is not None
    for log in test[:2]:
        st = RP.ReferenceHybridStepper(est, log)
        th = _thrust(st.log)
        exo = residual_inputs(est.residual_features, np.zeros((len(st), 3)),
                              {"thrust": th, "rpm": st.log.rpm / st.log.omega_max,
                               "quat": F.continuous_quat(st.log.quat)})[:, 3:]
        j0 = len(st) // 2
        st.warm(j0 + 1)
        net = est.net
        net.predict(xs.transform(np.hstack([st.vel[:j0], exo[:j0]])))  # the warm's memory
        state = _core.Eq1State(st.velocity, c=ph.c, k_d=ph.k_d, g=ph.g, velocity_gain=est.velocity_gain)
        state.set_bias(st.bias)
        rng = np.random.default_rng(2)
        prev = st.truth[j0]
        for k in range(j0 + 1, min(len(st), j0 + 300)):
            v = state.corrected_velocity(prev)
            r = ys.inverse(net.step(xs.transform(np.concatenate([v, exo[k - 1]]))))
            p = state.step(st.t[k] - st.t[k - 1], th[k - 1], th[k], prev, r)
            assert _max_err(p, st.step(k, prev)) <= TOL, f"step {k}"
            assert _max_err(state.velocity, st.velocity) <= TOL
            prev = p + rng.normal(0.0, 0.01, 3)
        np.testing.assert_array_equal(state.last_output, p)


def test_state_rejects_bad_input_and_is_unchanged() -> None:
    coef = {"c": 12.0, "k_d": 0.3, "g": 9.80665}
    s = _core.Eq1State([0.1, 0.0, 0.0], **coef)
    th = np.array([0.0, 0.0, 0.8])
    zero = np.zeros(3)
    for args, name in (((0.0, th, th, zero), "dt"), ((np.nan, th, th, zero), "dt"),
                       ((0.02, th[:2], th, zero), "thrust_prev"), ((0.02, th, th * np.nan, zero), "thrust"),
                       ((0.02, th, th, [np.inf, 0, 0]), "prev_pos")):
        with pytest.raises(ValueError, match=name):
            s.step(*args)
    with pytest.raises(ValueError, match="residual"):
        s.step(0.02, th, th, zero, [np.nan, 0, 0])
    with pytest.raises(ValueError, match="bias"):
        s.set_bias([0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="velocity_gain"):
        _core.Eq1State(zero, **coef, velocity_gain=-1.0)
    np.testing.assert_array_equal(s.velocity, [0.1, 0.0, 0.0])
    assert s.last_output is None
    p = s.step(0.02, th, th, zero)
    np.testing.assert_array_equal(s.last_output, p)
    s.restart([0.0, 0.0, 1.0])
    assert s.last_output is None
    np.testing.assert_array_equal(s.bias, 0.0)


def test_public_stepper_owns_its_network(sim_flights) -> None:
    train, test = sim_flights
    est = _fitted("hybrid", train)
    st = est.stepper(test[0])
    before = st.free(100, 200)
    est.net.fit(np.zeros((10, est.net.n_inputs)), np.ones((10, 3)), epochs=1)
    np.testing.assert_array_equal(st.free(100, 200), before)
    assert not np.array_equal(est.stepper(test[0]).free(100, 200), before)


def _push_all(stream, log, trusted: np.ndarray, vel: np.ndarray | None) -> np.ndarray:
    """Pushes every sample of a resampled log; trusted samples get the true position,
    the others the stream's own last output."""
    assert stream.push(log.t[0], log.quat[0], log.rpm[0], None, False) is None
    out, own = [], None
    for k in range(1, len(log.t)):
        prev = log.pos[k - 1] if trusted[k] else own
        v = None if vel is None or not trusted[k] else vel[k - 1]
        own = stream.push(log.t[k], log.quat[k], log.rpm[k], prev, bool(trusted[k]), v)
        out.append(own)
    return np.array(out)


@pytest.mark.parametrize("kind", ["physics", "hybrid"])
def test_stream_equals_python(split, kind: str) -> None:
    train, test = split
    est = _fitted(kind, train)
    for log in test[:2]:
        res = prepare_log(est._prepare(log), est.rate_hz)
        n = len(res.t)
        # trusted stretches and outages of several lengths, with the velocity given or derived
        trusted = np.ones(n, dtype=bool)
        for start, length in ((n // 5, 40), (n // 2, 150), (4 * n // 5, 7)):
            trusted[start:start + length] = False
        for vel in (None, causal_velocity(res)):
            stream = est.stream(res.omega_max)
            got = _push_all(stream, res, trusted, vel)
            expect = _push_all(RP.ReferenceHybridStream(est, res.omega_max), res, trusted, vel)
            assert _max_err(got, expect) <= TOL
            if kind == "physics":
                assert np.any(stream.bias != 0.0)  # the adaptation ran
