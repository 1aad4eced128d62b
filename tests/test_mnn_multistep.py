"""Multi-step (free-mode) training, Adam and closed-loop prediction of SNMNN."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from snmnn import SNMNN


def closed_loop(T, seed):
    """A toy closed-loop system: x = (previous position, two drive inputs),
    target the position, which the inputs drive through a leaky integrator."""
    rng = np.random.default_rng(seed)
    u = np.tanh(np.cumsum(rng.normal(scale=0.15, size=(T, 2)), axis=0) / 3)
    p = np.zeros(T)
    prev = 0.0
    for k in range(T):
        prev = 0.97 * prev + 0.15 * np.tanh(2 * u[k, 0]) + 0.05 * u[k, 1]
        p[k] = prev
    return np.column_stack([np.concatenate([[0.0], p[:-1]]), u]), p[:, None]


@pytest.fixture(scope="module")
def data():
    """Standardised inputs and targets and the matching "position" feedback."""
    Xr, Yr = closed_loop(3000, 1)
    mx, sx = Xr.mean(0), Xr.std(0)
    my, sy = Yr.mean(0), Yr.std(0)
    fb = {"cols": [0], "outputs": [0], "d": 0.0, "alpha": sy[0] / sx[0], "beta": (my[0] - mx[0]) / sx[0]}
    return (Xr - mx) / sx, (Yr - my) / sy, fb


FB3 = {"cols": [0, 2, 4], "outputs": [0, 1, 2], "d": [1.0, 1.0, 0.0], "alpha": [0.3, -0.2, 0.5],
       "beta": [0.01, 0.0, -0.1]}


def toy5(T=200, seed=0):
    rng = np.random.default_rng(seed)
    X = np.tanh(np.cumsum(rng.normal(scale=0.2, size=(T, 5)), axis=0) / 3)
    Y = np.column_stack([np.sin(X[:, 0] + X[:, 1]), X[:, 2] * X[:, 3], np.cos(X[:, 4])])
    return X, Y


def test_multistep_training_lowers_the_multistep_loss_more_than_one_step_training(data):
    X, Y, fb = data
    segs = [1000, 1000, 1000]
    base = SNMNN(n_inputs=3, n_outputs=1, hidden=[16], gamma=1.0, seed=4)
    base.fit(X, Y, epochs=10, lr=1e-2, lr_memory=1e-3, segments=segs)
    before = base.multistep_loss(X, Y, 20, fb, segments=segs)
    one = pickle.loads(pickle.dumps(base))
    one.fit(X, Y, epochs=10, lr=1e-2, lr_memory=1e-3, segments=segs)
    multi = pickle.loads(pickle.dumps(base))
    hist = multi.fit(X, Y, epochs=10, lr=1e-4, lr_memory=1e-3, segments=segs, loss="multi-step",
                     window=20, stride=4, feedback=fb, optimizer="adam")
    l_one = one.multistep_loss(X, Y, 20, fb, segments=segs)
    l_multi = multi.multistep_loss(X, Y, 20, fb, segments=segs)
    assert hist[-1] < hist[0]
    assert l_multi < before
    assert l_multi < 0.5 * l_one, (before, l_one, l_multi)


def test_predict_free_equals_the_hand_loop():
    X, Y = toy5(150)
    m = SNMNN(n_inputs=5, n_outputs=3, hidden=[8, 6], gamma=1.0, seed=2)
    m.fit(X, Y, epochs=2, lr=1e-2, segments=[70, 80])
    segs, starts = [70, 80], [5, 1]
    got = m.predict_free(X, FB3, segments=segs, start=starts)
    cols, outs = FB3["cols"], FB3["outputs"]
    d, alpha, beta = (np.asarray(FB3[k]) for k in ("d", "alpha", "beta"))
    want = np.empty_like(got)
    k = 0
    for length, s0 in zip(segs, starts):
        m.reset()
        prev_x, prev_y = np.zeros(5), np.zeros(3)
        for j in range(length):
            x = X[k].copy()
            if j >= s0:
                x[cols] = d * prev_x[cols] + alpha * prev_y[outs] + beta
            prev_y = m.step(x)
            prev_x = x
            want[k] = prev_y
            k += 1
    np.testing.assert_array_equal(got, want)
    # before start: teacher forced; a start past the end is predict()
    np.testing.assert_array_equal(m.predict_free(X, FB3, segments=segs, start=[70, 80]), m.predict(X, segs))
    np.testing.assert_array_equal(got[:5], m.predict(X, segs)[:5])
    assert not np.array_equal(got[5:70], m.predict(X, segs)[5:70])


def test_unit_windows_with_adam_are_one_step_adam_bit_for_bit():
    X, Y = toy5(200)
    a = SNMNN(n_inputs=5, n_outputs=3, hidden=[8], gamma=1.0, seed=5)
    b = pickle.loads(pickle.dumps(a))
    la = a.fit(X, Y, epochs=2, lr=1e-3, segments=[80, 120], optimizer="adam")
    lb = b.fit(X, Y, epochs=2, lr=1e-3, segments=[80, 120], optimizer="adam", loss="multi-step",
               window=1, stride=1, feedback=FB3)
    np.testing.assert_array_equal(la, lb)
    wa, wb = a.weights(), b.weights()
    assert wa.keys() == wb.keys()
    assert "adam_t" in wa and int(wa["adam_t"][0]) == 400
    for k in wa:
        np.testing.assert_array_equal(wa[k], wb[k], err_msg=k)


def test_adam_state_survives_save_load_and_pickle(tmp_path):
    X, Y = toy5(200)
    kw = {"lr": 1e-3, "lr_memory": 1e-3, "segments": [100, 100], "loss": "multi-step", "window": 10, "feedback": FB3,
              "optimizer": "adam", "betas": (0.8, 0.99), "eps": 1e-7}
    m = SNMNN(n_inputs=5, n_outputs=3, hidden=[8], gamma=1.0, seed=1)
    m.fit(X, Y, epochs=2, **kw)
    path = tmp_path / "adam.snmnn"
    m.save(path)
    loaded = SNMNN.load(path)
    pickled = pickle.loads(pickle.dumps(m))
    assert int(loaded.weights()["adam_t"][0]) == 40
    runs = [net.fit(X, Y, epochs=2, **kw) for net in (m, loaded, pickled)]
    for r in runs[1:]:
        np.testing.assert_array_equal(r, runs[0])
    for net in (loaded, pickled):
        w, w0 = net.weights(), m.weights()
        for k in w0:
            np.testing.assert_array_equal(w[k], w0[k], err_msg=k)
    # without the moments the next epoch differs: the state matters
    fresh = SNMNN(n_inputs=5, n_outputs=3, hidden=[8], gamma=1.0, seed=1)
    fresh.set_weights({k: v for k, v in m.weights().items() if not k.startswith("adam")})
    assert "adam_t" not in fresh.weights()
    assert fresh.fit(X, Y, epochs=1, **kw)[0] != m.fit(X, Y, epochs=1, **kw)[0]


def test_sgd_models_have_no_adam_state_and_still_load(tmp_path):
    X, Y = toy5(100)
    m = SNMNN(n_inputs=5, n_outputs=3, hidden=[6], seed=1)
    m.fit(X, Y, epochs=1, loss="multi-step", window=10, feedback=FB3)
    assert not any(k.startswith("adam") for k in m.weights())
    m.save(tmp_path / "sgd.snmnn")
    np.testing.assert_array_equal(SNMNN.load(tmp_path / "sgd.snmnn").predict(X), m.predict(X))


def test_multistep_spectral_norm_and_memory_bounds():
    X, Y = toy5(300)
    m = SNMNN(n_inputs=5, n_outputs=3, hidden=[12], gamma=1.0, norm="exact", seed=3)
    m.fit(X, Y, epochs=3, lr=1e-2, lr_memory=1e-2, loss="multi-step", window=15, stride=5, feedback=FB3)
    s = 1.0 ** (1 / 2)
    for name, v in m.spectral_norms().items():
        assert abs(v - s) <= 1e-3 * s, name
    for k, v in m.weights().items():
        if k[0] == "a" and k[1:].isdigit():
            assert np.all((v >= 0) & (v <= 1)), k


def test_divergence_raises_training_error():
    import snmnn

    X, Y = toy5(200)
    m = SNMNN(n_inputs=5, n_outputs=3, hidden=[8], gamma=None, seed=1)
    with pytest.raises(snmnn.TrainingError, match="epoch 0"):
        m.fit(X, Y * 1e6, epochs=1, lr=10.0, loss="multi-step", window=20, feedback=FB3)


@pytest.mark.parametrize("kwargs,exc,words", [
    ({"loss": "two-step"}, ValueError, "loss"),
    ({"loss": "multi-step"}, ValueError, "window"),
    ({"loss": "multi-step", "window": 0}, ValueError, "window"),
    ({"loss": "multi-step", "window": 2.5}, TypeError, "window"),
    ({"loss": "multi-step", "window": 5, "stride": True}, TypeError, "stride"),
    ({"loss": "multi-step", "window": 5, "stride": 0}, ValueError, "stride"),
    ({"window": 5}, ValueError, "window"),
    ({"feedback": FB3}, ValueError, "feedback"),
    ({"loss": "multi-step", "window": 5, "feedback": [0, 1]}, TypeError, "feedback"),
    ({"loss": "multi-step", "window": 5, "feedback": {"cols": [0]}}, ValueError, "outputs"),
    ({"loss": "multi-step", "window": 5, "feedback": {"cols": [0], "outputs": [0], "gain": 1}}, ValueError, "gain"),
    ({"loss": "multi-step", "window": 5, "feedback": {"cols": [5], "outputs": [0]}}, ValueError, "cols"),
    ({"loss": "multi-step", "window": 5, "feedback": {"cols": [1, 1], "outputs": [0, 1]}}, ValueError, "cols"),
    ({"loss": "multi-step", "window": 5, "feedback": {"cols": [0.5], "outputs": [0]}}, TypeError, "cols"),
    ({"loss": "multi-step", "window": 5, "feedback": {"cols": [0, 1], "outputs": [0]}}, ValueError, "outputs"),
    ({"loss": "multi-step", "window": 5, "feedback": {"cols": [0], "outputs": [3]}}, ValueError, "outputs"),
    ({"loss": "multi-step", "window": 5, "feedback": {"cols": [0, 1], "outputs": [0, 1], "alpha": [1.0, 2.0, 3.0]}},
     ValueError, "alpha"),
    ({"loss": "multi-step", "window": 5, "feedback": {"cols": [0], "outputs": [0], "beta": np.nan}}, ValueError, "beta"),
    ({"loss": "multi-step", "window": 5, "feedback": {"cols": [0], "outputs": [0], "d": "one"}}, TypeError, "d"),
    ({"optimizer": "rmsprop"}, ValueError, "optimizer"),
    ({"optimizer": "adam", "betas": (0.9,)}, TypeError, "betas"),
    ({"optimizer": "adam", "betas": (0.9, 1.0)}, ValueError, "betas"),
    ({"optimizer": "adam", "eps": 0.0}, ValueError, "eps"),
    ({"optimizer": "adam", "eps": "small"}, TypeError, "eps"),
])
def test_bad_fit_options_raise_named_errors(kwargs, exc, words):
    X, Y = toy5(50)
    m = SNMNN(n_inputs=5, n_outputs=3, hidden=[4], seed=0)
    with pytest.raises(exc, match=words):
        m.fit(X, Y, epochs=1, **kwargs)


def test_bad_arrays_and_predict_free_arguments():
    X, Y = toy5(50)
    m = SNMNN(n_inputs=5, n_outputs=3, hidden=[4], seed=0)
    with pytest.raises(ValueError, match=r"X: expected shape \(T, 5\)"):
        m.fit(X[:, :4], Y, epochs=1, loss="multi-step", window=5, feedback=FB3)
    with pytest.raises(ValueError, match="Y"):
        m.fit(X, Y[:40], epochs=1, loss="multi-step", window=5, feedback=FB3)
    with pytest.raises(TypeError, match="X"):
        m.fit(X.astype(np.float32), Y, epochs=1, loss="multi-step", window=5, feedback=FB3)
    with pytest.raises(ValueError, match="start"):
        m.predict_free(X, FB3, start=0)
    with pytest.raises(ValueError, match="start"):
        m.predict_free(X, FB3, segments=[20, 30], start=[3])
    with pytest.raises(TypeError, match="feedback"):
        m.predict_free(X, "position")
    with pytest.raises(ValueError, match="X"):
        m.predict_free(X[:, :3], FB3)
    assert m.predict_free(X, FB3, segments=[20, 30], start=[3, 4]).shape == (50, 3)
