"""The odometry filter one sample at a time (``OdometryEstimator.stream()``, the live loop's):
bit for bit the offline stepper, with and without a barometer, on simulated and real flights;
bad samples are ValueErrors that leave the filter as it was; the live loop feeds the barometer."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import snmnn
from snmnn import _core
from snmnn.baselines import causal_velocity
from snmnn.live import AccuracyModel, LiveConfig, LiveEstimator
from snmnn.logs import write_tlog
from snmnn.odometry import OdometryEstimator
from snmnn.odometry.estimator import OdometryStream
from snmnn.sim import simulate

RATE = 50.0


def _without_baro(log: snmnn.FlightLog) -> snmnn.FlightLog:
    import dataclasses

    return dataclasses.replace(log, baro_alt=None)


def _stream_and_stepper(est: OdometryEstimator, log: snmnn.FlightLog, outage_s: float
                        ) -> tuple[np.ndarray, np.ndarray, OdometryStream]:
    """(stream outputs, stepper outputs, the stream) over ``log`` (on the estimator's clock):
    trusted positions up to ``outage_s`` after the start, then the stream's own output. The
    stream's final state and covariance are checked equal to the stepper's."""
    st = est.stepper(log)
    lg = st.log
    j0 = int(np.searchsorted(st.t, st.t[0] + outage_s, side="right")) - 1
    teach = st.warm(len(st))
    free = st.free(j0)
    offline = np.vstack([teach[:j0], free])
    x_off, p_off = st.state()
    v0 = causal_velocity(lg)[0]  # what the offline filter starts from
    baro = None if lg.baro_alt is None else np.asarray(lg.baro_alt, dtype=np.float64)
    gyro = lg.gyro if est.learned is not None else None
    s = est.stream()
    assert s.push(lg.t[0], lg.quat[0], lg.rpm[0], None, False, acc=lg.acc[0],
                  gyro=None if gyro is None else gyro[0], baro=None if baro is None else baro[0]) is None
    assert s.state is None
    out = []
    own = None
    for k in range(1, len(st)):
        trusted = k <= j0 + 1
        prev = st.truth[k - 1] if trusted else own
        own = s.push(lg.t[k], lg.quat[k], lg.rpm[k], prev, trusted, v0 if k == 1 else None,
                     acc=lg.acc[k], gyro=None if gyro is None else gyro[k],
                     baro=None if baro is None else baro[k])
        out.append(own)
    assert s.state is not None
    np.testing.assert_array_equal(s.state[0], x_off)
    np.testing.assert_array_equal(s.state[1], p_off)
    return np.array(out), offline, s


@pytest.fixture(scope="module")
def sim_est() -> OdometryEstimator:
    est = OdometryEstimator(rate_hz=RATE)
    est.fit([simulate("random", 20.0, seed=61), simulate("circle", 12.0, seed=62)], progress=False)
    return est


@pytest.fixture(scope="module")
def sim_flight() -> snmnn.FlightLog:
    # on the estimator's clock, so the filter's native samples are the stream's
    return simulate("figure8", 12.0, seed=63).resample(RATE)


@pytest.mark.parametrize("with_baro", [True, False])
def test_stream_is_the_stepper_bit_for_bit_on_a_simulated_flight(sim_est, sim_flight, with_baro) -> None:
    log = sim_flight if with_baro else _without_baro(sim_flight)
    assert (log.baro_alt is not None) == with_baro
    out, offline, _ = _stream_and_stepper(sim_est, log, outage_s=5.0)
    assert len(out) > 500
    np.testing.assert_array_equal(out, offline)


@pytest.mark.parametrize("with_baro", [True, False])
def test_with_the_learned_measurement_too(sim_flight, with_baro) -> None:
    est = OdometryEstimator(rate_hz=RATE, learned=True, gamma=1.0, hidden=[8], seed=0)
    est.fit([simulate("random", 20.0, seed=61), simulate("circle", 12.0, seed=62)], epochs=1,
            progress=False)
    log = sim_flight if with_baro else _without_baro(sim_flight)
    out, offline, s = _stream_and_stepper(est, log, outage_s=5.0)
    np.testing.assert_array_equal(out, offline)
    st = est.stepper(log)
    st.free(int(np.searchsorted(st.t, st.t[0] + 5.0, side="right")) - 1)
    assert s._core is not None and s._core.rejected == st.rejected


def test_the_barometer_changes_the_track(sim_est, sim_flight) -> None:
    # the stream fuses the altitude it is given (the stream before the barometer was read
    # flew the same track with and without one)
    with_b, _, _ = _stream_and_stepper(sim_est, sim_flight, outage_s=2.0)
    without, _, _ = _stream_and_stepper(sim_est, _without_baro(sim_flight), outage_s=2.0)
    assert np.max(np.abs(with_b[:, 2] - without[:, 2])) > 1e-4
    # and an estimator fitted with baro=False ignores it, as its offline stepper does
    est = OdometryEstimator(rate_hz=RATE, baro=False)
    est.fit([simulate("random", 20.0, seed=61), simulate("circle", 12.0, seed=62)], progress=False)
    a, offline, _ = _stream_and_stepper(est, sim_flight, outage_s=2.0)
    b, _, _ = _stream_and_stepper(est, _without_baro(sim_flight), outage_s=2.0)
    np.testing.assert_array_equal(a, offline)
    np.testing.assert_array_equal(a, b)


def test_stream_is_the_stepper_bit_for_bit_on_a_real_flight_with_a_barometer(px4_esc_ulog: Path) -> None:
    # a real PX4 flight with measured esc rpm, an IMU and a barometer (about 31 Hz native)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        raw = snmnn.load_log(px4_esc_ulog)
    assert raw.baro_alt is not None and raw.acc is not None
    est = OdometryEstimator(rate_hz=25.0)
    est.fit([raw], progress=False)
    log = raw.resample(25.0)
    for lg in (log, _without_baro(log)):
        out, offline, _ = _stream_and_stepper(est, lg, outage_s=10.0)
        assert len(out) > 500
        np.testing.assert_array_equal(out, offline)


def test_stream_is_the_stepper_bit_for_bit_on_a_real_crazyflie_flight(crazyflie_files) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        logs = [snmnn.load_log(p) for p in crazyflie_files[:3]]
    assert logs[0].baro_alt is None  # the uSD-deck logs have no barometer
    est = OdometryEstimator(rate_hz=100.0, drag_model="rotor")
    est.fit(logs[1:], progress=False)
    log = logs[0].slice(logs[0].t[0], logs[0].t[0] + 8.0).resample(100.0)
    out, offline, _ = _stream_and_stepper(est, log, outage_s=3.0)
    assert len(out) > 700
    np.testing.assert_array_equal(out, offline)


# -- bad input ------------------------------------------------------------------------------
def _running(est: OdometryEstimator) -> OdometryStream:
    s = est.stream()
    s.push(0.0, [1.0, 0, 0, 0], [1e4] * 4, None, False, acc=[0, 0, 9.8], baro=1.0)
    s.push(0.02, [1.0, 0, 0, 0], [1e4] * 4, np.zeros(3), True, acc=[0, 0, 9.8], baro=1.0)
    return s


GOOD: dict[str, Any] = {"t": 0.04, "quat": [1.0, 0, 0, 0], "rpm": [1e4] * 4, "prev_pos": np.zeros(3),
                        "trusted": True, "acc": [0.0, 0, 9.8], "baro": 1.01}


@pytest.mark.parametrize("bad,match", [
    ({"t": 0.02}, "after the last sample"),
    ({"t": 0.01}, "after the last sample"),
    ({"t": float("nan")}, "t"),
    ({"acc": [0.0, 9.8]}, r"acc.*\(3,\)"),
    ({"acc": [0.0, float("nan"), 9.8]}, "acc"),
    ({"quat": [1.0, 0, 0]}, r"quat.*\(4,\)"),
    ({"quat": [0.5, 0, 0, 0]}, "unit quaternion"),
    ({"quat": [float("inf"), 0, 0, 0]}, "quat"),
    ({"rpm": [1e4, -1.0, 1e4, 1e4]}, "negative rotor speed"),
    ({"rpm": np.ones((2, 4))}, "rpm"),
    ({"baro": float("nan")}, "baro"),
    ({"prev_pos": np.array([0.1, np.nan, 0.0])}, "fix"),
])
def test_bad_samples_are_value_errors_that_leave_the_filter(sim_est, bad, match) -> None:
    s = _running(sim_est)
    x, p = s.state  # type: ignore[misc]
    with pytest.raises(ValueError, match=match):
        s.push(**{**GOOD, **bad})
    x1, p1 = s.state  # type: ignore[misc]
    np.testing.assert_array_equal(x1, x)
    np.testing.assert_array_equal(p1, p)
    # and the stream goes on as if the bad push had not been made
    ref = _running(sim_est)
    np.testing.assert_array_equal(s.push(**GOOD), ref.push(**GOOD))


def test_a_bad_first_sample_is_named_at_its_push(sim_est) -> None:
    s = sim_est.stream()
    with pytest.raises(ValueError, match="acc"):
        s.push(0.0, [1.0, 0, 0, 0], [1e4] * 4, None, False, acc=[0, 0])
    with pytest.raises(ValueError, match="quat"):
        s.push(0.0, [1.0, 0, np.nan, 0], [1e4] * 4, None, False, acc=[0, 0, 9.8])
    s.push(0.0, [1.0, 0, 0, 0], [1e4] * 4, None, False, acc=[0, 0, 9.8])
    with pytest.raises(ValueError, match="trusted position"):
        s.push(0.02, [1.0, 0, 0, 0], [1e4] * 4, None, False, acc=[0, 0, 9.8])
    with pytest.raises(ValueError, match=r"prev_pos.*\(3,\)"):
        s.push(0.02, [1.0, 0, 0, 0], [1e4] * 4, [0.0, 0.0], True, acc=[0, 0, 9.8])
    with pytest.raises(ValueError, match="not finite.*prev_pos"):
        s.push(0.02, [1.0, 0, 0, 0], [1e4] * 4, [0.0, np.nan, 0.0], True, acc=[0, 0, 9.8])
    with pytest.raises(ValueError, match=r"vel.*\(3,\)"):
        s.push(0.02, [1.0, 0, 0, 0], [1e4] * 4, [0.0, 0.0, 0.0], True, vel=[1.0], acc=[0, 0, 9.8])
    assert s.state is None
    # a refused push keeps nothing: the chain starts from the last sample accepted
    assert s.push(0.04, [1.0, 0, 0, 0], [1e4] * 4, [0.0, 0.0, 0.0], True, acc=[0, 0, 9.8]) is not None
    assert s.state is not None


@pytest.fixture(scope="module")
def learned_est() -> OdometryEstimator:
    est = OdometryEstimator(rate_hz=RATE, learned=True, gamma=1.0, hidden=[8], seed=0)
    est.fit([simulate("random", 20.0, seed=61), simulate("circle", 12.0, seed=62)], epochs=1,
            progress=False)
    return est


def _push(s: OdometryStream, lg: snmnn.FlightLog, k: int, trusted: bool, prev: Any, **bad: Any) -> Any:
    kw: dict[str, Any] = {"t": lg.t[k], "quat": lg.quat[k], "rpm": lg.rpm[k], "prev_pos": prev,
                          "trusted": trusted, "acc": lg.acc[k], "gyro": lg.gyro[k]}
    return s.push(**{**kw, **bad})


@pytest.mark.parametrize("bad,match", [
    ({"t": None}, "after the last sample"),  # None: the previous sample's time
    ({"rpm": np.array([1e4, -1.0, 1e4, 1e4])}, "negative rotor speed"),
    ({"quat": np.array([0.5, 0.0, 0.0, 0.0])}, "unit quaternion"),
    ({"gyro": None}, "gyro"),
])
@pytest.mark.parametrize("when", ["start", "running"])
def test_a_refused_push_leaves_the_learned_network_as_it_was(learned_est, sim_flight, bad, match,
                                                             when) -> None:
    """A push the filter refuses does not step the learned measurement's network (nor start the
    filter): the stream goes on bit for bit as one that never saw it."""
    lg = sim_flight
    s, ref = learned_est.stream(), learned_est.stream()
    n_trusted = 1 if when == "start" else 30
    outs: dict[str, list[Any]] = {"s": [], "ref": []}
    for name, st in (("s", s), ("ref", ref)):
        outs[name].append(_push(st, lg, 0, False, None))
        for k in range(1, n_trusted):
            outs[name].append(_push(st, lg, k, True, lg.pos[k - 1]))
    k = n_trusted
    bad = {key: (lg.t[k - 1] if key == "t" and v is None else v) for key, v in bad.items()}
    with pytest.raises(ValueError, match=match):
        _push(s, lg, k, True, lg.pos[k - 1], **bad)
    assert (s.state is None) == (when == "start")
    for name, st in (("s", s), ("ref", ref)):
        own = None
        for j in range(k, k + 200):
            trusted = j < k + 20
            own = _push(st, lg, j, trusted, lg.pos[j - 1] if trusted else own)
            outs[name].append(own)
    np.testing.assert_array_equal(np.array(outs["s"][1:], dtype=float), np.array(outs["ref"][1:], dtype=float))


def test_the_learned_measurement_moves_the_stream(learned_est, sim_flight) -> None:
    """(What the test above compares would not tell a stepped network apart if the measurement
    did not move the track.) A network stepped on one extra sample gives another track."""
    lg = sim_flight
    s, ref = learned_est.stream(), learned_est.stream()
    assert s._learned is not None
    s._learned.push(lg.acc[0], lg.quat[0], lg.rpm[0], lg.gyro[0])  # one sample ahead
    tracks = []
    for st in (s, ref):
        _push(st, lg, 0, False, None)
        own = None
        for j in range(1, 200):
            trusted = j < 20
            own = _push(st, lg, j, trusted, lg.pos[j - 1] if trusted else own)
        tracks.append(own)
    assert not np.array_equal(tracks[0], tracks[1])


def test_core_step_checks_its_arguments(sim_est) -> None:
    x0, p0 = sim_est._initial_state(np.zeros(3), np.zeros(3), False)
    args = (sim_est._core_model(), 0.0, [0, 0, 9.8], [1.0, 0, 0, 0], [1e4] * 4, None, x0, p0)
    core = _core.OdometryStep(*args)
    with pytest.raises(TypeError, match="acc"):
        core.step(0.02, "up", [1.0, 0, 0, 0], [1e4] * 4)
    with pytest.raises(TypeError):
        core.step("soon", [0, 0, 9.8], [1.0, 0, 0, 0], [1e4] * 4)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="fix_std"):
        core.step(0.02, [0, 0, 9.8], [1.0, 0, 0, 0], [1e4] * 4, fix=np.zeros(3), fix_std=0.0)
    with pytest.raises(ValueError, match=r"fix.*\(3,\)"):
        core.step(0.02, [0, 0, 9.8], [1.0, 0, 0, 0], [1e4] * 4, fix=np.zeros(2))
    with pytest.raises(ValueError, match="x0"):
        _core.OdometryStep(*args[:6], np.zeros(15), p0)
    with pytest.raises(ValueError, match="P0"):
        core.reset(x0, np.eye(3), 0.0, [0, 0, 9.8], [1.0, 0, 0, 0], [1e4] * 4)
    assert core.time == 0.0
    pos = core.step(0.02, np.array([0, 0, 9.8]), np.array([1.0, 0, 0, 0]), np.full(4, 1e4))
    assert pos.shape == (3,) and pos.dtype == np.float64 and core.time == 0.02
    # F-ordered and sliced inputs are the same sample
    core.reset(x0, p0, 0.0, [0, 0, 9.8], [1.0, 0, 0, 0], [1e4] * 4)
    acc = np.asfortranarray(np.array([[0, 0, 9.8], [0, 0, 0]]).T)[:, 0]
    np.testing.assert_array_equal(core.step(0.02, acc, np.array([1.0, 0, 0, 0, 0])[:4],
                                            np.full(8, 1e4)[::2]), pos)


# -- the live loop feeds the barometer ------------------------------------------------------
class _Spy:
    """Records what the live loop pushes into a stream."""

    def __init__(self, inner: Any, received: list[Any]) -> None:
        self.inner = inner
        self.received = received
        self.pushes: list[tuple[float, float | None, int]] = []

    def reset(self) -> None:
        self.inner.reset()

    def push(self, t: float, *args: Any, **kw: Any) -> Any:
        self.pushes.append((t, kw.get("baro"), len(self.received)))
        return self.inner.push(t, *args, **kw)


def test_the_live_loop_feeds_the_barometric_altitude(sim_est, tmp_path: Path) -> None:
    from pymavlink import mavutil

    flight = simulate("figure8", 8.0, seed=64, rate_hz=RATE)
    tlog = tmp_path / "f.tlog"
    write_tlog(flight, tlog)
    live = LiveEstimator(sim_est, LiveConfig(omega_max=flight.omega_max, send_hz=RATE,
                                             accuracy=AccuracyModel(0.2, 0.5, 0.3, 0.25, source="test")))
    baro_t: list[float] = []
    baro_v: list[float] = []
    fixes = []
    spy = _Spy(live._stream, baro_t)
    live._stream = spy  # type: ignore[assignment]
    conn = mavutil.mavlink_connection(str(tlog), robust_parsing=True)
    i = 0
    while (m := conn.recv_match()) is not None:
        if m.get_type() == "HIGHRES_IMU":
            assert m.fields_updated & 0x800
            baro_t.append(m.time_usec / 1e6)
            baro_v.append(m.pressure_alt)
        if m.get_type() != "BAD_DATA":
            fixes += live.on_message(m, i * 1e-4)
            i += 1
    assert len(fixes) > 300 and len(spy.pushes) > 300
    got = np.array([np.nan if p[1] is None else p[1] for p in spy.pushes])
    # every sample has the HIGHRES_IMU altitude received before it interpolated at its time, or
    # the last one held (a sample runs at its ATTITUDE_QUATERNION, before that time's HIGHRES_IMU)
    want = []
    for t, _, n in spy.pushes:
        assert n > 0 and t - baro_t[n - 1] <= 0.1
        want.append(np.interp(t, baro_t[:n], baro_v[:n]))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert len(set(got)) > 300
    # and the filter fused it: its barometer offset has the prior of a flight with one
    assert spy.inner.state is not None and live.counters.get("estimator failures", 0) == 0


class _Msg:
    """A decoded MAVLink message stand-in (type and fields)."""

    def __init__(self, kind: str, **fields: Any) -> None:
        self._kind = kind
        self.__dict__.update(fields)

    def get_type(self) -> str:
        return self._kind


def test_scaled_pressure_is_the_barometer_until_highres_imu_brings_one(sim_est) -> None:
    from snmnn.logs._streams import pressure_to_altitude

    live = LiveEstimator(sim_est, LiveConfig(omega_max=sim_est._core_model()["omega_max"]))
    live.on_message(_Msg("SCALED_PRESSURE", time_boot_ms=1000, press_abs=1000.0), 0.0)
    live.on_message(_Msg("SCALED_PRESSURE", time_boot_ms=1020, press_abs=999.9), 0.0)
    h0, h1 = (float(pressure_to_altitude(np.array(p))) for p in (100000.0, 99990.0))
    assert live._baro_at(1.01) == pytest.approx(0.5 * (h0 + h1), abs=1e-9)
    live.on_message(_Msg("SCALED_PRESSURE", time_boot_ms=1040, press_abs=-1.0), 0.0)
    assert live.counters["dropped barometer (NaN)"] == 1
    live.on_message(_Msg("HIGHRES_IMU", time_usec=1_030_000, id=0, fields_updated=0x800,
                         xacc=0.0, yacc=0.0, zacc=-9.8, pressure_alt=5.0), 0.0)
    live.on_message(_Msg("SCALED_PRESSURE", time_boot_ms=1060, press_abs=999.8), 0.0)
    # HIGHRES_IMU's altitude replaces SCALED_PRESSURE's (another offset): only its own is kept
    assert live._baro_at(1.03) == 5.0
    assert live._baro_at(1.01) is None
    live.on_message(_Msg("HIGHRES_IMU", time_usec=1_050_000, id=0, fields_updated=0x807,
                         xacc=0.0, yacc=0.0, zacc=-9.8, pressure_alt=5.2), 0.0)
    assert live._baro_at(1.04) == pytest.approx(5.1, abs=1e-12)
    assert live._baro_at(1.2) is None  # held for pos_hold_s only
