"""snmnn.simulate: the contract of the simulated FlightLog and its physics."""

from __future__ import annotations

import numpy as np
import pytest
import snmnn
from snmnn import geodesy
from snmnn.sim import DEFAULT_ORIGIN, defaults

G = 9.80665
RPM = 2 * np.pi / 60  # rev/min -> rad/s


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotates body vectors v (N, 3) into the world by quaternions q (N, 4) (w, x, y, z)."""
    w, u = q[:, :1], q[:, 1:]
    t = 2 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _rotate_inv(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return _rotate(conj, v)


@pytest.fixture(scope="module")
def hover_log() -> snmnn.FlightLog:
    return snmnn.simulate("hover", 200.0, seed=4)


@pytest.fixture(scope="module")
def random_log() -> snmnn.FlightLog:
    return snmnn.simulate("random", 120.0, seed=2)


def test_flightlog_has_every_stream_on_one_clock(random_log: snmnn.FlightLog) -> None:
    log = random_log
    n = 120 * 50 + 1
    assert isinstance(log, snmnn.FlightLog)
    assert len(log) == n
    np.testing.assert_allclose(log.t, np.arange(n) / 50.0, rtol=0, atol=1e-12)
    shapes = {"rpm": (n, 4), "pos": (n, 3), "vel": (n, 3), "quat": (n, 4), "acc": (n, 3),
              "gyro": (n, 3), "baro_alt": (n,), "mag": (n, 3), "gps_lla": (n, 3)}
    for name, shape in shapes.items():
        arr = getattr(log, name)
        assert arr.shape == shape, name
        assert arr.dtype == np.float64, name
    assert log.rpm_source == "measured"
    assert log.origin == DEFAULT_ORIGIN
    assert log.omega_max == defaults()["vehicle"]["max_rpm"]
    np.testing.assert_allclose(np.linalg.norm(log.quat, axis=1), 1.0, atol=1e-12)
    # Consecutive quaternions on the same hemisphere (no sign flips).
    assert np.all(np.sum(log.quat[1:] * log.quat[:-1], axis=1) > 0.9)
    meta = log.meta
    assert meta["source"] == "simulate" and meta["pattern"] == "random" and meta["seed"] == 2
    assert meta["rates"]["sim"] >= 500 and meta["rates"]["log"] == 50
    assert meta["params"]["vehicle"]["mass"] == pytest.approx(1.1)
    for key in ("pos", "quat", "rpm", "acc", "gyro", "ref_pos", "wind", "gps_enu"):
        assert meta["truth"][key].shape[0] == n


def test_same_seed_same_flight_other_seed_other_flight() -> None:
    a = snmnn.simulate("random", 20.0, seed=7)
    b = snmnn.simulate("random", 20.0, seed=7)
    c = snmnn.simulate("random", 20.0, seed=8)
    for name in ("rpm", "pos", "quat", "acc", "gyro", "baro_alt", "mag", "gps_lla"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.allclose(a.pos, c.pos)


def test_hover_rpm_matches_sqrt_mg_over_4kw() -> None:
    for mass in (1.1, 1.4):
        log = snmnn.simulate("hover", 10.0, wind=False, noise=False, vehicle={"mass": mass})
        p = log.meta["params"]["vehicle"]
        expected = np.sqrt(p["mass"] * G / (4 * p["k_w"])) / RPM
        np.testing.assert_allclose(log.rpm[-50:], expected, rtol=1e-3)
        np.testing.assert_allclose(log.meta["params"]["hover_rpm"], expected, rtol=1e-12)
        # A level hover reads +g on the accelerometer's z axis.
        np.testing.assert_allclose(log.acc[-50:], [[0, 0, G]] * 50, atol=1e-3)


def test_rotor_speeds_drive_the_motion_through_eq1(random_log: snmnn.FlightLog) -> None:
    # m a = R e_z K_w sum(omega^2) + drag - m g e_z, with the true rotor speeds
    # and attitude; the drag is the only other force (linear, known).
    log = random_log
    tr = log.meta["truth"]
    p = log.meta["params"]["vehicle"]
    dt = log.t[1] - log.t[0]
    acc_world = np.gradient(log.vel, dt, axis=0)[1:-1]
    q = tr["quat"][1:-1]
    thrust = p["k_w"] * np.sum((tr["rpm"][1:-1] * RPM) ** 2, axis=1)
    air_body = _rotate_inv(q, log.vel[1:-1] - tr["wind"][1:-1])
    drag_body = -np.asarray(p["drag"]) * air_body
    f_body = np.column_stack([drag_body[:, 0], drag_body[:, 1], drag_body[:, 2] + thrust])
    predicted = _rotate(q, f_body) / p["mass"] - [0, 0, G]
    err = np.linalg.norm(predicted - acc_world, axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.05
    # The IMU's true specific force is that same force per unit mass.
    np.testing.assert_allclose(tr["acc"][1:-1], f_body / p["mass"], atol=1e-9)


def test_circle_tracked_within_10_cm_rms_without_wind() -> None:
    log = snmnn.simulate("circle", 40.0, wind=False, noise=False)
    tr = log.meta["truth"]
    keep = log.t > 8.0  # after the 2 s hold, the 3 s ramp and its transient
    err = np.linalg.norm(tr["pos"][keep] - tr["ref_pos"][keep], axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.10
    radius = np.linalg.norm(tr["pos"][keep, :2], axis=1)
    assert abs(radius.mean() - 2.0) < 0.05
    assert np.ptp(tr["pos"][keep, 2]) < 0.05


@pytest.mark.parametrize(
    ("pattern", "half_x", "half_y"),
    [("square", 2.0, 2.0), ("figure8", 2.0, 1.0), ("circle", 2.0, 2.0)],
)
def test_shapes_have_their_default_sizes(pattern: str, half_x: float, half_y: float) -> None:
    log = snmnn.simulate(pattern, 60.0, seed=1)
    xy = log.meta["truth"]["pos"][:, :2]
    assert np.max(np.abs(xy[:, 0])) == pytest.approx(half_x, abs=0.1)
    assert np.max(np.abs(xy[:, 1])) == pytest.approx(half_y, abs=0.1)


def test_pattern_options_change_the_shape() -> None:
    log = snmnn.simulate("circle", 40.0, radius=3.0, altitude=4.0, speed=1.5, wind=False)
    tr = log.meta["truth"]["pos"][log.t > 10]
    assert np.linalg.norm(tr[:, :2], axis=1).mean() == pytest.approx(3.0, abs=0.05)
    assert tr[:, 2].mean() == pytest.approx(4.0, abs=0.05)
    assert np.linalg.norm(log.vel[log.t > 10], axis=1).mean() == pytest.approx(1.5, abs=0.1)


def test_random_flight_looks_like_a_manual_flight(random_log: snmnn.FlightLog) -> None:
    pos = random_log.meta["truth"]["pos"]
    speed = np.linalg.norm(random_log.vel, axis=1)
    assert 0.9 < pos[:, 2].min() and pos[:, 2].max() < 5.1
    assert np.ptp(pos[:, 0]) > 3 and np.ptp(pos[:, 1]) > 3
    assert 1.0 < speed.max() < 4.5
    # Smooth: no velocity jumps between samples.
    assert np.max(np.linalg.norm(np.diff(random_log.vel, axis=0), axis=1)) < 0.2


def test_sensor_noise_statistics_match_configuration(hover_log: snmnn.FlightLog) -> None:
    log = hover_log
    nz = log.meta["params"]["noise"]
    tr = log.meta["truth"]
    h0 = log.origin[2]

    def std(x: np.ndarray) -> float:
        return float(np.std(x, ddof=1))

    acc_err = log.acc - tr["acc"] - tr["acc_bias"]
    gyro_err = log.gyro - tr["gyro"] - tr["gyro_bias"]
    for axis in range(3):
        assert std(acc_err[:, axis]) == pytest.approx(nz["acc_std"], rel=0.05)
        assert std(gyro_err[:, axis]) == pytest.approx(nz["gyro_std"], rel=0.05)
    assert np.abs(acc_err.mean(axis=0)).max() < 4 * nz["acc_std"] / np.sqrt(len(log))
    field = np.asarray(log.meta["params"]["mag_field"])
    mag_true = _rotate_inv(tr["quat"], np.broadcast_to(field, log.mag.shape))
    assert std((log.mag - mag_true - tr["mag_bias"]).ravel()) == pytest.approx(nz["mag_std"], rel=0.05)
    assert std((log.pos - tr["pos"]).ravel()) == pytest.approx(nz["rtk_std"], rel=0.05)
    baro_err = log.baro_alt - h0 - tr["pos"][:, 2] - tr["baro_drift"]
    assert std(baro_err) == pytest.approx(nz["baro_std"], rel=0.05)
    # Quantised ESC telemetry: noise plus the rounding error's q^2 / 12.
    q = nz["rpm_quantum"]
    np.testing.assert_allclose(np.round(log.rpm / q) * q, log.rpm)
    expected = np.sqrt(nz["rpm_std"] ** 2 + q**2 / 12)
    assert std((log.rpm - tr["rpm"]).ravel()) == pytest.approx(expected, rel=0.05)
    # Attitude: a rotation of N(0, s^2) per axis has E[angle^2] = 3 s^2.
    dots = np.abs(np.sum(log.quat * tr["quat"], axis=1)).clip(max=1.0)
    angle = 2 * np.arccos(dots)
    assert np.sqrt(np.mean(angle**2) / 3) == pytest.approx(nz["att_std"], rel=0.05)
    # Biases are drawn per flight and differ between seeds.
    other = snmnn.simulate("hover", 2.0, seed=5)
    assert not np.allclose(other.meta["truth"]["acc_bias"], tr["acc_bias"])


def test_configured_noise_is_what_comes_out() -> None:
    log = snmnn.simulate("hover", 60.0, noise={"acc_std": 0.2, "rtk_std": 0.0, "acc_bias_std": 0.0})
    tr = log.meta["truth"]
    assert np.std(log.acc - tr["acc"]) == pytest.approx(0.2, rel=0.05)
    np.testing.assert_array_equal(log.pos, tr["pos"])
    ideal = snmnn.simulate("hover", 5.0, noise=False)
    np.testing.assert_array_equal(ideal.acc, ideal.meta["truth"]["acc"])
    np.testing.assert_allclose(ideal.quat, ideal.meta["truth"]["quat"], rtol=0, atol=1e-12)


def test_gps_fix_is_consumer_grade_held_at_its_rate(hover_log: snmnn.FlightLog) -> None:
    log = hover_log
    lat0, lon0, h0 = log.origin
    enu = geodesy.geodetic_to_enu(log.gps_lla, lat0, lon0, h0)
    np.testing.assert_allclose(enu, log.meta["truth"]["gps_enu"], atol=1e-6)
    changes = np.count_nonzero(np.any(np.diff(log.gps_lla, axis=0) != 0, axis=1))
    assert changes == pytest.approx(log.duration * 5, abs=2)
    err = enu - log.meta["truth"]["pos"]
    horiz = np.linalg.norm(err[:, :2], axis=1)
    assert 0.2 < np.sqrt(np.mean(horiz**2)) < 5.0


def test_gps_error_wanders_slowly_around_white_noise() -> None:
    def fix_errors(noise: dict) -> np.ndarray:
        log = snmnn.simulate("hover", 120.0, seed=3, noise=noise, rate_hz=5.0)
        return log.meta["truth"]["gps_enu"][:, 0] - log.meta["truth"]["pos"][:, 0]

    wander = fix_errors({"gps_std_h": 0.0, "gps_std_v": 0.0})
    # A Gauss-Markov error: increments one second apart have std
    # sigma * sqrt(2 (1 - exp(-1 / tau))), far below sigma.
    nz = defaults()["noise"]
    step = nz["gps_wander_h"] * np.sqrt(2 * (1 - np.exp(-1.0 / nz["gps_wander_tau"])))
    assert np.std(wander[5:] - wander[:-5]) == pytest.approx(step, rel=0.15)
    white = fix_errors({"gps_wander_h": 0.0, "gps_wander_v": 0.0})
    assert abs(np.corrcoef(white[:-1], white[1:])[0, 1]) < 0.15
    assert np.std(white) == pytest.approx(defaults()["noise"]["gps_std_h"], rel=0.1)


def test_barometer_and_magnetometer_are_physical(hover_log: snmnn.FlightLog) -> None:
    log = hover_log
    assert np.median(log.baro_alt) == pytest.approx(log.origin[2] + 2.0, abs=1.5)
    field = np.linalg.norm(log.meta["params"]["mag_field"])
    assert np.median(np.linalg.norm(log.mag, axis=1)) == pytest.approx(field, abs=0.05)


def test_wind_is_steady_plus_gusts() -> None:
    log = snmnn.simulate("hover", 60.0, wind={"mean": (2.0, 0.0, 0.0)})
    wind = log.meta["truth"]["wind"]
    assert wind[:, 0].mean() == pytest.approx(2.0, abs=0.3)
    assert 0.1 < wind[:, 0].std() < 0.6
    calm = snmnn.simulate("hover", 5.0, wind=False)
    np.testing.assert_array_equal(calm.meta["truth"]["wind"], 0.0)


def test_rates_and_plus_frame() -> None:
    log = snmnn.simulate("square", 6.0, rate_hz=30.0, vehicle={"frame": "plus"}, wind=False)
    assert len(log) == 181
    assert log.meta["rates"]["sim"] == 510.0
    assert log.meta["params"]["vehicle"]["frame"] == "plus"
    fast = snmnn.simulate("hover", 2.0, rate_hz=200.0, sim_hz=1000.0)
    assert len(fast) == 401 and fast.meta["rates"]["sim"] == 1000.0


@pytest.mark.parametrize(
    ("kwargs", "exc", "word"),
    [
        ({"pattern": "loop"}, ValueError, "pattern"),
        ({"pattern": 3}, TypeError, "pattern"),
        ({"duration_s": 0.0}, ValueError, "duration_s"),
        ({"duration_s": "long"}, TypeError, "duration_s"),
        ({"seed": -1}, ValueError, "seed"),
        ({"seed": 1.5}, TypeError, "seed"),
        ({"rate_hz": -5.0}, ValueError, "rate_hz"),
        ({"sim_hz": 10.0}, ValueError, "sim_hz"),
        ({"bogus": 1.0}, TypeError, "bogus"),
        ({"vehicle": {"weight": 1.0}}, TypeError, "weight"),
        ({"vehicle": {"mass": -1.0}}, ValueError, "vehicle.mass"),
        ({"vehicle": {"mass": 30.0}}, ValueError, "hover"),
        ({"vehicle": {"inertia": 1.0}}, TypeError, "vehicle.inertia"),
        ({"vehicle": {"frame": "hexa"}}, ValueError, "vehicle.frame"),
        ({"wind": {"gust": 1.0}}, TypeError, "gust"),
        ({"wind": {"gust_tau": 0.0}}, ValueError, "wind.gust_tau"),
        ({"wind": "strong"}, TypeError, "wind"),
        ({"noise": {"acc": 1.0}}, TypeError, "acc"),
        ({"noise": {"gps_rate": 0.0}}, ValueError, "noise.gps_rate"),
        ({"radius": -2.0}, ValueError, "radius"),
        ({"radius": "big"}, TypeError, "radius"),
        ({"origin": (95.0, 0.0, 0.0)}, ValueError, "origin"),
        ({"origin": 3}, TypeError, "origin"),
        ({"mag_field": (1.0, 2.0)}, ValueError, "mag_field"),
    ],
)
def test_bad_arguments_raise_naming_them(kwargs: dict, exc: type, word: str) -> None:
    args = {"pattern": "circle", "duration_s": 1.0}
    args.update(kwargs)
    with pytest.raises(exc, match=word):
        snmnn.simulate(**args)


def test_defaults_list_every_option() -> None:
    d = defaults()
    assert set(d["pattern"]) >= {"radius", "side", "speed", "altitude", "max_speed"}
    assert d["vehicle"]["frame"] == "x"
    assert set(d["patterns"]) == set(snmnn.sim.PATTERNS)
