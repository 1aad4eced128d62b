"""FlightLog contract: validation, resample (linear + slerp), slice, CSV round trip, split."""

from __future__ import annotations

import numpy as np
import pytest
import snmnn
from snmnn import FlightLog, LogError, load_log, split_flights
from snmnn.frames import slerp


def yaw_quat(angle: np.ndarray) -> np.ndarray:
    """(N, 4) quaternions of a rotation by ``angle`` (rad) about z."""
    angle = np.asarray(angle, dtype=float)
    return np.stack([np.cos(angle / 2), 0 * angle, 0 * angle, np.sin(angle / 2)], axis=1)


def make_log(n: int = 50, rate: float = 10.0, seed: int = 0, **extra_fields) -> FlightLog:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate + 3.25
    q = rng.normal(size=(n, 4)) * 0.05 + np.array([1.0, 0, 0, 0])
    q /= np.linalg.norm(q, axis=1)[:, None]
    fields = {
        "t": t, "rpm": rng.uniform(15000, 22000, (n, 4)), "pos": rng.normal(size=(n, 3)), "quat": q,
        "acc": rng.normal(size=(n, 3)), "gyro": rng.normal(size=(n, 3)),
        "baro_alt": rng.normal(size=n), "omega_max": 24000.0, "meta": {"source": "synthetic.log"},
    }
    fields.update(extra_fields)
    return FlightLog(**fields)


def test_public_api_exports() -> None:
    for name in ("FlightLog", "LogError", "load_log", "split_flights"):
        assert name in snmnn.__all__
    assert issubclass(LogError, ValueError)


@pytest.mark.parametrize("bad_t", [[0.0, 1.0, 1.0, 2.0], [0.0, 2.0, 1.0, 3.0]])
def test_rejects_duplicated_or_decreasing_time(bad_t: list[float]) -> None:
    n = len(bad_t)
    with pytest.raises(LogError, match=r"x\.log: t: .*strictly increasing"):
        FlightLog(t=bad_t, rpm=np.ones((n, 4)), pos=np.zeros((n, 3)), quat=yaw_quat(np.zeros(n)),
                  meta={"source": "x.log"})


@pytest.mark.parametrize("field", ["rpm", "pos", "quat", "acc"])
def test_rejects_nan_naming_the_field(field: str) -> None:
    log = make_log(10)
    arr = getattr(log, field).copy()
    arr[3, 0] = np.nan
    with pytest.raises(LogError, match=rf"synthetic\.log: {field}: 1 sample"):
        make_log(10, **{field: arr})


@pytest.mark.parametrize(("field", "shape"), [("rpm", (10, 3)), ("pos", (9, 3)), ("quat", (10,)),
                                              ("gyro", (10, 3, 1)), ("baro_alt", (10, 2))])
def test_rejects_wrong_shapes(field: str, shape: tuple[int, ...]) -> None:
    with pytest.raises(LogError, match=rf"{field}: expected shape"):
        make_log(10, **{field: np.ones(shape)})


def test_rejects_non_numeric_and_bad_extra() -> None:
    with pytest.raises(LogError, match="rpm: not a numeric array"):
        make_log(10, rpm=np.full((10, 4), "a", dtype=object))
    with pytest.raises(LogError, match=r"extra\['e'\]: expected shape"):
        make_log(10, extra={"e": np.ones(9)})
    with pytest.raises(LogError, match="clashes"):
        make_log(10, extra={"pos": np.ones(10)})


def test_rejects_non_unit_quaternion_and_negative_rpm() -> None:
    with pytest.raises(LogError, match="quat: sample 0 has norm"):
        make_log(10, quat=np.tile([2.0, 0, 0, 0], (10, 1)))
    rpm = np.ones((10, 4))
    rpm[2, 1] = -1
    with pytest.raises(LogError, match="rpm: rotor speeds must be >= 0"):
        make_log(10, rpm=rpm)


def test_quaternion_hemisphere_made_continuous() -> None:
    q = yaw_quat(np.linspace(0, 0.5, 10))
    q[4:7] *= -1
    log = make_log(10, quat=q)
    assert np.all(np.einsum("ij,ij->i", log.quat[1:], log.quat[:-1]) > 0)
    np.testing.assert_array_equal(np.abs(log.quat), np.abs(q))


def test_resample_linear_against_hand_values() -> None:
    t = np.array([0.0, 1.0, 3.0])
    pos = np.array([[0.0, 0, 0], [1.0, 2, 3], [3.0, 2, -1]])
    rpm = np.array([[100.0] * 4, [200.0] * 4, [400.0] * 4])
    log = FlightLog(t=t, rpm=rpm, pos=pos, quat=yaw_quat(np.zeros(3)), omega_max=400.0)
    r = log.resample(2.0)
    np.testing.assert_allclose(r.t, [0, 0.5, 1, 1.5, 2, 2.5, 3])
    # pos at 0.5 is halfway to (1, 2, 3); at 2.0 halfway from (1, 2, 3) to (3, 2, -1)
    np.testing.assert_allclose(r.pos[1], [0.5, 1.0, 1.5])
    np.testing.assert_allclose(r.pos[4], [2.0, 2.0, 1.0])
    np.testing.assert_allclose(r.rpm[5, 0], 350.0)
    np.testing.assert_array_equal(r.pos[[0, 2, 6]], pos)  # sample times are returned exactly


def test_resample_never_extrapolates() -> None:
    log = make_log(23, rate=10.0)  # spans 2.2 s
    r = log.resample(3.0)
    assert r.t[0] == log.t[0] and r.t[-1] <= log.t[-1]
    assert len(r) == 7  # 0, 1/3, ..., 2.0 s: 2.333 s would leave the span
    np.testing.assert_allclose(np.diff(r.t), 1 / 3)
    for bad in (0.0, -5.0, float("nan"), float("inf")):
        with pytest.raises(LogError, match="rate_hz"):
            log.resample(bad)


def test_resample_refuses_a_rate_that_would_exhaust_memory() -> None:
    """A rate far above any sensor's (1e9 Hz on a 2 s log: 2e9 samples, over 100
    GiB) is refused before anything is allocated, naming the rate and the size;
    the estimators resample through this, so ``Estimator(rate_hz=1e9).fit`` too."""
    import snmnn
    from snmnn.logs.flightlog import RESAMPLE_MAX_BYTES

    log = make_log(23, rate=10.0)
    with pytest.raises(LogError, match=r"rate_hz: 1e\+09 Hz .* GiB.*lower rate"):
        log.resample(1e9)
    assert len(log.resample(1e5)) == 220_001  # 2.2 s at 100 kHz: large but allowed
    assert 220_001 * 8 * 12 < RESAMPLE_MAX_BYTES
    with pytest.raises(LogError, match="rate_hz"):
        snmnn.Estimator(rate_hz=1e9).fit([log], epochs=1)


def test_slerp_against_hand_values() -> None:
    t = np.array([0.0, 1.0])
    q = yaw_quat(np.array([0.0, np.pi / 2]))
    out = slerp(t, q, np.array([0.0, 0.25, 0.5, 1.0]))
    np.testing.assert_allclose(out, yaw_quat(np.array([0, np.pi / 8, np.pi / 4, np.pi / 2])), atol=1e-15)
    # Shorter arc even when the second sample is stored on the other hemisphere.
    out2 = slerp(t, np.stack([q[0], -q[1]]), np.array([0.5]))
    np.testing.assert_allclose(np.abs(out2), np.abs(yaw_quat(np.array([np.pi / 4]))), atol=1e-15)
    # Linear interpolation of the components would give a shorter-than-unit vector.
    naive = (q[0] + q[1]) / 2
    assert np.linalg.norm(naive) < 0.93


def test_resample_slerps_quaternion_in_log() -> None:
    t = np.array([0.0, 1.0, 2.0])
    angles = np.array([0.0, 1.0, 1.6])
    log = FlightLog(t=t, rpm=np.ones((3, 4)), pos=np.zeros((3, 3)), quat=yaw_quat(angles))
    r = log.resample(4.0)
    expected = np.interp(r.t, t, angles)  # a yaw-only path: slerp is linear in the angle
    np.testing.assert_allclose(r.quat, yaw_quat(expected), atol=1e-14)


def test_resample_carries_extra_and_gps() -> None:
    n = 11
    gps = np.column_stack([np.linspace(47.0, 47.001, n), np.full(n, 8.5), np.linspace(400, 410, n)])
    log = make_log(n, gps_lla=gps, extra={"est_pos": np.arange(3 * n, dtype=float).reshape(n, 3)})
    r = log.resample(20.0)
    assert r.gps_lla is not None and r.gps_lla.shape == (len(r), 3)
    np.testing.assert_allclose(r.gps_lla[1], (gps[0] + gps[1]) / 2)
    np.testing.assert_allclose(r.extra["est_pos"][1], [1.5, 2.5, 3.5])
    assert r.meta["resampled_hz"] == 20.0 and log.meta.get("resampled_hz") is None


def test_slice_inclusive_bounds() -> None:
    log = make_log(50, rate=10.0)
    s = log.slice(log.t[5], log.t[9])
    np.testing.assert_array_equal(s.t, log.t[5:10])
    np.testing.assert_array_equal(s.pos, log.pos[5:10])
    np.testing.assert_array_equal(s.acc, log.acc[5:10])
    inner = log.slice(log.t[5] + 1e-9, log.t[9] - 1e-9)
    assert len(inner) == 3
    with pytest.raises(LogError, match="slice"):
        log.slice(log.t[-1] + 1, log.t[-1] + 2)
    with pytest.raises(LogError, match="slice"):
        log.slice(5.0, 4.0)


def test_csv_round_trip_exact(tmp_path) -> None:
    n = 40
    gps = np.column_stack([np.linspace(47.0, 47.001, n), np.full(n, 8.5), np.linspace(400, 410, n)])
    log = make_log(n, gps_lla=gps, origin=(47.0, 8.5, 400.0), rpm_source="commanded",
                   extra={"est_pos": np.random.default_rng(3).normal(size=(n, 3)),
                          "vbat": np.linspace(4.1, 3.7, n)})
    path = tmp_path / "flight.csv"
    log.to_csv(path)
    back = load_log(path)
    # Every loader starts t at 0; the file's first t (3.25 s) is kept as meta["t0"].
    np.testing.assert_array_equal(back.t, log.t - log.t[0])
    assert back.meta["t0"] == log.t[0] == 3.25
    assert back.meta["t0_clock"] == "s on the file's t column"
    for name in ["rpm", "pos", "quat", "acc", "gyro", "baro_alt", "gps_lla"]:
        np.testing.assert_array_equal(getattr(back, name), getattr(log, name), err_msg=name)
    # A log that starts at 0 comes back bit for bit, and its time origin with it.
    again = tmp_path / "again.csv"
    back.to_csv(again)
    back2 = load_log(again)
    np.testing.assert_array_equal(back2.t, back.t)
    assert back2.meta["t0"] == 3.25 and back2.meta["t0_clock"] == "s on the file's t column"
    assert back.mag is None and back.vel is None
    assert back.omega_max == log.omega_max and back.origin == log.origin
    assert back.rpm_source == "commanded"
    assert set(back.extra) == {"est_pos", "vbat"}
    for k, v in log.extra.items():
        np.testing.assert_array_equal(back.extra[k], v)
    header = next(ln for ln in path.read_text().splitlines() if not ln.startswith("#")).split(",")
    assert header[:12] == ["t", "w1", "w2", "w3", "w4", "x", "y", "z", "qw", "qx", "qy", "qz"]


def test_csv_paper_columns_only_and_headerless(tmp_path) -> None:
    log = make_log(20)
    path = tmp_path / "paper.csv"
    log.to_csv(path, extra=False)
    back = load_log(path)
    np.testing.assert_array_equal(back.pos, log.pos)
    np.testing.assert_allclose(back.rpm, log.rpm, rtol=4e-16)  # w = rpm / omega_max, one rounding
    assert back.acc is None and not back.extra
    # A bare numeric file in the paper's layout (no header, no comments).
    bare = tmp_path / "bare.txt"
    data = np.column_stack([log.t, log.rpm_norm, log.pos, log.quat])
    np.savetxt(bare, data, delimiter=",", fmt="%.17g")
    plain = load_log(bare, omega_max=24000.0)
    np.testing.assert_allclose(plain.rpm, log.rpm, rtol=4e-16)
    np.testing.assert_array_equal(plain.quat, log.quat)


@pytest.mark.parametrize(("content", "match"), [
    ("t,w1,w2,w3,w4,x,y,z,qw,qx,qy,qz\n0,1,1,1,1,0,0,0,1,0,0,0\n0,1,1,1,1,0,0,0,1,0,0,0\n", "strictly"),
    ("t,w1,w2,w3,w4,x,y,z,qw,qx,qy,qz\n0,1,1,1,1,0,0,0,1,0,0,0\n1,1,1,1,nan,0,0,0,1,0,0,0\n", "w4"),
    ("t,w1,w2,w3,w4,x,y,z,qw,qx,qy,qz\n0,1,1,1,1,0,0,0,1,0,0\n", "column"),
    ("t,w1,w2,w3,w4,x,y,z,qw,qx,qy,qz,acc_x\n0,1,1,1,1,0,0,0,1,0,0,0,1\n1,1,1,1,1,0,0,0,1,0,0,0,1\n",
     "acc"),
])
def test_csv_errors_name_file_and_field(tmp_path, content: str, match: str) -> None:
    path = tmp_path / "bad.csv"
    path.write_text(content)
    with pytest.raises(LogError, match=match) as info:
        load_log(path)
    assert "bad.csv" in str(info.value)


def test_split_flights() -> None:
    logs = [make_log(5, seed=i) for i in range(10)]
    train, test = split_flights(logs, ratio=(3, 2), seed=0)
    assert (len(train), len(test)) == (6, 4)
    ids = {id(x) for x in train} | {id(x) for x in test}
    assert ids == {id(x) for x in logs} and not {id(x) for x in train} & {id(x) for x in test}
    again = split_flights(logs, seed=0)
    assert [id(x) for x in again[0]] == [id(x) for x in train]
    other = [split_flights(logs, seed=s)[0] for s in range(1, 6)]
    assert any([id(x) for x in o] != [id(x) for x in train] for o in other)
    tr2, te2 = split_flights(logs[:2], ratio=(99, 1))
    assert len(tr2) == 1 and len(te2) == 1
    with pytest.raises(LogError, match="at least 2"):
        split_flights(logs[:1])
    with pytest.raises(LogError, match="ratio"):
        split_flights(logs, ratio=(0, 1))
