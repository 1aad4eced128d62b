"""The velocity known at an outage start uses no sample after it."""

import numpy as np
import pytest
from snmnn.baselines import causal_velocity, causal_velocity_at


class _Log:
    def __init__(self, t, pos, vel=None):
        self.t, self.pos, self.vel = t, pos, vel


def test_exact_for_constant_acceleration_and_causal():
    t = np.linspace(0.0, 10.0, 501)
    pos = np.c_[3 * t, 0.5 * 2.0 * t**2, -t]
    v = causal_velocity(_Log(t, pos))
    np.testing.assert_allclose(v[20:], np.c_[np.full(481, 3.0), 2.0 * t[20:], -np.ones(481)],
                               rtol=0, atol=1e-9)
    # changing the future does not change the past
    later = pos.copy()
    later[300:] += 5.0
    np.testing.assert_array_equal(causal_velocity(_Log(t, later))[:300], v[:300])


def test_logged_velocity_wins_and_short_logs():
    t = np.array([0.0, 0.1])
    pos = np.array([[0.0, 0, 0], [1.0, 0, 0]])
    np.testing.assert_array_equal(causal_velocity(_Log(t, pos, np.ones((2, 3)))), np.ones((2, 3)))
    v = causal_velocity(_Log(t, pos))
    assert v[1, 0] == pytest.approx(10.0) and np.all(v[0] == 0)


def test_one_sample_is_the_whole_series_sample():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.01, 0.03, 200))
    pos = np.cumsum(rng.normal(size=(200, 3)), axis=0)
    log = _Log(t, pos)
    v = causal_velocity(log)
    for k in (0, 1, 2, 3, 57, 199):
        np.testing.assert_array_equal(causal_velocity_at(log, k), v[k])
    np.testing.assert_array_equal(causal_velocity_at(_Log(t, pos, np.ones((200, 3))), 5), np.ones(3))
    with pytest.raises(IndexError, match="sample 200"):
        causal_velocity_at(log, 200)
