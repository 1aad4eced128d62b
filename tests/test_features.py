"""snmnn.features: feature sets, targets, attitude helpers and the Scaler."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from snmnn import features as F
from test_estimator import synthetic_flight


def _quat_axis(axis: str, angle: np.ndarray) -> np.ndarray:
    a = np.atleast_1d(np.asarray(angle, dtype=np.float64))
    q = np.zeros((a.size, 4))
    q[:, 0] = np.cos(a / 2)
    q[:, "xyz".index(axis) + 1] = np.sin(a / 2)
    return q


def _qmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    w1, x1, y1, z1 = p.T
    w2, x2, y2, z2 = q.T
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=1)


@pytest.mark.parametrize("features,n", [("paper", 11), ("euler", 10), ("thrust", 14)])
@pytest.mark.parametrize("target", ["position", "delta"])
def test_shapes_and_units(features: str, n: int, target: str) -> None:
    log = synthetic_flight(seed=1, duration=4.0)
    x, y = F.make_xy(log, features, target)
    N = len(log.t)
    assert x.shape == (N - 1, n) and y.shape == (N - 1, 3)
    assert F.n_features(features) == n and len(F.feature_names(features)) == n
    np.testing.assert_array_equal(x[:, :3], log.pos[:-1])  # previous position, metres
    np.testing.assert_allclose(x[:, 3:7], log.rpm[1:] / log.omega_max)  # rpm / omega_max
    if target == "position":
        np.testing.assert_array_equal(y, log.pos[1:])
    else:
        np.testing.assert_allclose(y, log.pos[1:] - log.pos[:-1])


def test_prev_pos_is_what_the_caller_feeds() -> None:
    log = synthetic_flight(seed=2, duration=2.0)
    fed = log.pos[:-1] + np.array([1.0, -2.0, 0.5])
    x_free, y_free = F.make_xy(log, "paper", "position", prev_pos=fed)
    x_teacher, y_teacher = F.make_xy(log, "paper", "position")
    np.testing.assert_array_equal(x_free[:, :3], fed)
    np.testing.assert_array_equal(x_free[:, 3:], x_teacher[:, 3:])
    np.testing.assert_array_equal(y_free, y_teacher)
    with pytest.raises(ValueError, match="prev_pos"):
        F.make_xy(log, prev_pos=fed[:, :2])
    with pytest.raises(ValueError, match="exo"):
        F.make_xy(log, prev_pos=fed[:-1])


def test_thrust_feature_against_hand_computed_rotation() -> None:
    theta = np.array([0.0, 0.3, -0.5, np.pi / 2])
    rpm_norm = np.full((4, 4), 0.5)  # sum of squares = 1
    np.testing.assert_allclose(F.thrust_vector(_quat_axis("x", theta), rpm_norm),
                               np.stack([0 * theta, -np.sin(theta), np.cos(theta)], axis=1), atol=1e-15)
    np.testing.assert_allclose(F.thrust_vector(_quat_axis("y", theta), 2 * rpm_norm),  # sum = 4
                               4 * np.stack([np.sin(theta), 0 * theta, np.cos(theta)], axis=1),
                               atol=1e-15)
    # yaw does not tilt the thrust
    yawed = _qmul(_quat_axis("z", np.full(4, 1.2)), _quat_axis("x", theta))
    np.testing.assert_allclose(F.thrust_vector(yawed, rpm_norm)[:, 2], np.cos(theta), atol=1e-15)
    rows = F.exogenous(_make_log(_quat_axis("x", theta), rpm_norm), "thrust")
    np.testing.assert_allclose(rows[:, 8:], np.stack([0 * theta, -np.sin(theta), np.cos(theta)], 1),
                               atol=1e-15)


def _make_log(quat: np.ndarray, rpm_norm: np.ndarray):
    from snmnn import FlightLog

    n = quat.shape[0]
    return FlightLog(t=np.arange(n) * 0.02, rpm=rpm_norm * 1000.0, pos=np.zeros((n, 3)), quat=quat,
                     omega_max=1000.0)


def test_rotation_matrices_rotate_vectors() -> None:
    r = F.rotation_matrices(_quat_axis("z", np.pi / 2))[0]
    np.testing.assert_allclose(r @ np.array([1.0, 0, 0]), [0, 1, 0], atol=1e-15)  # body x -> north
    q = synthetic_flight(seed=3, duration=1.0).quat
    rr = F.rotation_matrices(q)
    np.testing.assert_allclose(rr @ rr.transpose(0, 2, 1), np.broadcast_to(np.eye(3), rr.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rr), 1.0, atol=1e-12)


def test_continuous_quaternion() -> None:
    q = synthetic_flight(seed=4, duration=2.0).quat
    flipped = q.copy()
    flipped[0] *= -1
    flipped[10:] *= -1
    flipped[40::3] *= -1
    out = F.continuous_quat(flipped)
    assert out[0, 0] >= 0
    assert np.all(np.einsum("ij,ij->i", out[1:], out[:-1]) > 0)
    # same attitudes
    np.testing.assert_allclose(F.rotation_matrices(out), F.rotation_matrices(flipped), atol=1e-15)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", out, q)), 1.0, atol=1e-12)
    # the feature rows do not see the flips
    a, b = _make_log(q, np.full((len(q), 4), 0.5)), _make_log(flipped, np.full((len(q), 4), 0.5))
    np.testing.assert_allclose(F.exogenous(a, "paper"), F.exogenous(b, "paper"), atol=1e-15)


@settings(max_examples=50, deadline=None)
@given(st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), st.floats(-3.0, 3.0))
def test_euler_round_trip(roll: float, pitch: float, yaw: float) -> None:
    q = _qmul(_qmul(_quat_axis("z", np.array([yaw])), _quat_axis("y", np.array([pitch]))),
              _quat_axis("x", np.array([roll])))
    np.testing.assert_allclose(F.quat_to_euler(q)[0], [roll, pitch, yaw], atol=1e-9)


def test_euler_yaw_is_unwrapped() -> None:
    yaw = np.linspace(2.5, 4.0, 50)  # crosses +pi
    e = F.quat_to_euler(_quat_axis("z", yaw))
    np.testing.assert_allclose(e[:, 2], yaw, atol=1e-12)
    log = _make_log(_quat_axis("z", yaw), np.full((50, 4), 0.5))
    np.testing.assert_allclose(F.exogenous(log, "euler")[:, 6], yaw, atol=1e-12)


def test_scaler_round_trip_and_zero_std() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal([1.0, -5.0, 100.0], [0.1, 3.0, 20.0], size=(500, 3))
    x = np.hstack([x, np.full((500, 1), 7.0)])  # a constant column
    s = F.Scaler.fit(x)
    z = s.transform(x)
    np.testing.assert_allclose(z[:, :3].mean(0), 0.0, atol=1e-12)
    np.testing.assert_allclose(z[:, :3].std(0), 1.0, atol=1e-12)
    assert s.std[3] == 1.0 and np.all(z[:, 3] == 0.0)
    np.testing.assert_allclose(s.inverse(z), x, rtol=1e-14, atol=1e-12)
    np.testing.assert_allclose(s.inverse(s.transform(x[0])), x[0], rtol=1e-14)
    with pytest.raises(ValueError, match="columns"):
        s.transform(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="NaN"):
        F.Scaler.fit(np.array([[np.nan, 1.0]]))
    with pytest.raises(ValueError, match="std"):
        F.Scaler(np.zeros(2), np.array([1.0, 0.0]))


def test_bad_arguments() -> None:
    log = synthetic_flight(seed=1, duration=1.0, source="flight-7.ulg")
    with pytest.raises(ValueError, match="features"):
        F.exogenous(log, "rpy")
    with pytest.raises(ValueError, match="target"):
        F.make_xy(log, "paper", "speed")
    log.quat = None
    with pytest.raises(ValueError, match=r"flight-7\.ulg.*'quat'"):
        F.exogenous(log, "paper")
    with pytest.raises(ValueError, match="quat"):
        F.rotation_matrices(np.zeros((3, 3)))
