"""Contract tests of snmnn.fusion.replay on synthetic flights with consistent sensors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from snmnn import FlightLog, fusion, geodesy
from snmnn.evaluate import fusion_metrics
from snmnn.fusion import FusionNoise, fix_from_local, local_from_fix, replay

G = 9.80665
ORIGIN = (13.0219, 77.5671, 920.0)
RATE = 100.0
ACC_SD = 0.05  # per-sample accelerometer noise, m/s^2, at RATE
BARO_SD = 0.3
GPS_SD = (0.5, 0.5, 1.0)
# the filter told the truth about the sensors it is given
NOISE = FusionNoise(acc_noise=ACC_SD / np.sqrt(RATE), baro=BARO_SD, gps_h=GPS_SD[0], gps_v=GPS_SD[2])


def quat_from_rot(r: np.ndarray) -> np.ndarray:
    """(N, 3, 3) proper rotations with trace > -1 -> (N, 4) (w, x, y, z)."""
    w = np.sqrt(np.maximum(0.0, 1 + r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2])) / 2
    x = (r[:, 2, 1] - r[:, 1, 2]) / (4 * w)
    y = (r[:, 0, 2] - r[:, 2, 0]) / (4 * w)
    z = (r[:, 1, 0] - r[:, 0, 1]) / (4 * w)
    q = np.column_stack([w, x, y, z])
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def flight(
    duration: float = 60.0,
    rate: float = RATE,
    seed: int = 0,
    amp: tuple[float, float, float] = (8.0, 6.0, 1.0),
    offset: tuple[float, float, float] = (0.0, 0.0, 3.0),
    acc_bias: tuple[float, float, float] = (0.0, 0.0, 0.0),
    acc_sd: float = ACC_SD,
    baro_sd: float = BARO_SD,
    gps_sd: tuple[float, float, float] = GPS_SD,
    yaw_rate: float = 0.1,
    baro: bool = True,
    gps: bool = True,
    acc: bool = True,
) -> FlightLog:
    """A smooth 3-D flight whose IMU is consistent with its trajectory.

    Position is a sum of sinusoids; the attitude points the body z axis along
    the thrust a + g e_z (as a multirotor's does) with yaw = yaw_rate * t; the
    specific force is R^T (a + g e_z) + bias + white noise; baro = up + noise
    + a constant offset; GPS = WGS-84 fix of the truth + white noise.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(round(duration * rate) + 1) / rate
    w = np.array([0.21, 0.17, 0.3])
    ph = np.array([0.0, 0.7, 0.3])
    amp_ = np.array(amp)
    pos = amp_ * np.sin(w * t[:, None] + ph) + np.array(offset)
    vel = amp_ * w * np.cos(w * t[:, None] + ph)
    a = -amp_ * w**2 * np.sin(w * t[:, None] + ph)
    thrust = a + np.array([0.0, 0.0, G])
    zb = thrust / np.linalg.norm(thrust, axis=1, keepdims=True)
    yaw = yaw_rate * t
    xc = np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros_like(t)])
    yb = np.cross(zb, xc)
    yb /= np.linalg.norm(yb, axis=1, keepdims=True)
    xb = np.cross(yb, zb)
    rot = np.stack([xb, yb, zb], axis=2)  # columns: body axes in ENU
    f = np.einsum("nji,nj->ni", rot, thrust) + np.array(acc_bias)
    f += acc_sd * rng.standard_normal(f.shape)
    kw: dict[str, np.ndarray] = {}
    if acc:
        kw["acc"] = f
    if baro:
        kw["baro_alt"] = pos[:, 2] + 123.4 + baro_sd * rng.standard_normal(len(t))
    if gps:
        noisy = pos + np.array(gps_sd) * rng.standard_normal(pos.shape)
        kw["gps_lla"] = geodesy.enu_to_geodetic(noisy, *ORIGIN)
    return FlightLog(
        t=t, rpm=np.full((len(t), 4), 1e4), pos=pos, quat=quat_from_rot(rot), vel=vel,
        origin=ORIGIN, omega_max=2e4, **kw,
    )


def at(res: fusion.FusionResult, t: float) -> int:
    return int(np.searchsorted(res.t, t))


class TruthStub:
    """An estimator whose network returns the truth plus white noise (decimated clock)."""

    name = "truth-stub"

    def __init__(self, sd: float = 0.05, drift: tuple[float, float, float] | None = None,
                 decimate: int = 2) -> None:
        self.sd = sd
        self.drift = None if drift is None else np.array(drift)
        self.decimate = decimate

    def stepper(self, log: FlightLog) -> _Stepper:
        return _Stepper(self, log)


class _Stepper:
    def __init__(self, est: TruthStub, log: FlightLog) -> None:
        self.est = est
        self.t = log.t[:: est.decimate].copy()
        self.truth = log.pos[:: est.decimate].copy()
        self.calls: list[tuple[int, np.ndarray]] = []
        self.outputs: list[np.ndarray] = []
        self.resets = 0
        est.last = self  # type: ignore[attr-defined]

    def reset(self) -> None:
        self.resets += 1

    def step(self, k: int, prev_pos: np.ndarray) -> np.ndarray:
        self.calls.append((k, prev_pos.copy()))
        if self.est.drift is not None:
            # follows the true increment from the given previous position, with a
            # velocity bias: a network that dead-reckons with a drift
            dt = self.t[k] - self.t[k - 1]
            out = prev_pos + (self.truth[k] - self.truth[k - 1]) + self.est.drift * dt
        else:
            out = self.truth[k] + self.est.sd * np.random.default_rng((7, k)).standard_normal(3)
        self.outputs.append(out.copy())
        return out


# ------------------------------------------------------------------ GPS source


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gps_tracks_within_its_noise_and_covariance(seed: int) -> None:
    log = flight(seed=seed)
    res = replay(log, "gps", noise=NOISE)
    assert res.streams_used == ("imu", "baro", "fix")
    assert res.pos.shape == res.vel.shape == res.truth.shape == (len(log), 3)
    assert res.cov.shape == (len(log), 9) and np.all(res.cov > 0)
    rmse = res.rmse_axes()
    assert rmse[0] < GPS_SD[0] / 3 and rmse[1] < GPS_SD[1] / 3 and rmse[2] < BARO_SD / 3
    e, s = res.error(), res.std[:, :3]
    assert np.all(np.mean(np.abs(e) < 3 * s, axis=0) > 0.97)
    # and the covariance is not merely inflated: normalised errors have RMS near 1
    z = np.sqrt(np.mean((e / s) ** 2, axis=0))
    assert np.all((z > 0.4) & (z < 1.6)), z
    assert res.fix_fused.all() and not res.fix_rejected.any()
    # the residual of the start-up baro alignment is estimated within its uncertainty
    first = log.t <= 0.5
    c_true = 123.4 - np.median(log.baro_alt[first] - log.pos[first, 2])  # z = p_z + c
    c, c_sd = res.baro_offset[-1]
    assert abs(c - c_true) < 3 * c_sd and c_sd < res.baro_offset[0, 1]
    m = fusion_metrics(res)
    assert m["rmse"] == pytest.approx(res.rmse()) and m["fixes_fused"] == len(log)


def test_gps_outage_then_recovery() -> None:
    log = flight(seed=3, acc_bias=(0.03, 0.02, 0.0))
    res = replay(log, "gps", outage=(20.0, 40.0), noise=NOISE)
    inside = (res.t > 20.0) & (res.t <= 40.0)
    assert not res.fix_fused[inside].any() and res.fix_fused[~inside].all()
    horiz = np.linalg.norm(res.error()[:, :2], axis=1)
    before = float(np.sqrt(np.mean(horiz[res.t < 20.0] ** 2)))
    assert fusion_metrics(res)["outage_end_error"] > 3 * before
    assert horiz[at(res, 39.9)] > horiz[at(res, 25.0)]
    after = res.t > 45.0
    assert float(np.sqrt(np.mean(horiz[after] ** 2))) < 2 * before + 0.02
    assert res.rmse("outage") > res.rmse((45.0, 60.0))


def test_held_fix_is_fused_once_per_new_value() -> None:
    log = flight(duration=20.0, seed=4)
    held = log.gps_lla.copy()
    idx = (np.arange(len(log)) // 20) * 20  # 5 Hz receiver, zero-order hold at 100 Hz
    log.gps_lla = held[idx]
    res = replay(log, "gps", noise=NOISE)
    assert res.fix_fused.sum() == len(np.unique(idx))
    assert res.rmse_axes()[:2].max() < GPS_SD[0]


def test_latency_is_respected_and_compensated() -> None:
    log = flight(duration=30.0, seed=5)
    res = replay(log, "gps", noise=NOISE, fix_latency_s=0.2)
    first = res.t[np.argmax(res.fix_fused)]
    assert first == pytest.approx(0.2, abs=1e-9)
    assert res.rmse_axes()[:2].max() < GPS_SD[0] / 3


def test_log_without_fix_or_baro_makes_a_seeded_fix_from_truth() -> None:
    log = flight(duration=20.0, gps=False, baro=False)
    with pytest.warns(UserWarning) as rec:
        res = replay(log, "gps", noise=NOISE)
    msgs = " ".join(str(w.message) for w in rec)
    assert "baro_alt" in msgs and "gps_lla" in msgs
    assert len(res.warnings) == 2 and res.streams_used == ("imu", "fix")
    assert res.rmse_axes().max() < GPS_SD[2] / 2
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        again = replay(log, "gps", noise=NOISE)
        other = replay(log, "gps", noise=FusionNoise(**{**NOISE.__dict__, "seed": 1}))
    np.testing.assert_array_equal(again.pos, res.pos)
    assert not np.array_equal(other.pos, res.pos)


def test_rate_hz_resamples_onto_a_uniform_clock() -> None:
    log = flight(duration=20.0, rate=200.0, seed=6)
    noise = FusionNoise(**{**NOISE.__dict__, "acc_noise": ACC_SD / np.sqrt(200.0)})
    res = replay(log, "gps", rate_hz=50.0, noise=noise)
    assert len(res.t) == 1001
    np.testing.assert_allclose(np.diff(res.t), 0.02, atol=1e-9)
    np.testing.assert_allclose(res.truth[:, 0], np.interp(res.t, log.t, log.pos[:, 0]), atol=1e-12)
    assert res.rmse_axes()[:2].max() < GPS_SD[0] / 2


def test_innovation_gate_rejects_a_glitch() -> None:
    log = flight(duration=30.0, seed=12)
    glitch = (log.t >= 10.0) & (log.t < 11.0)
    enu = geodesy.geodetic_to_enu(log.gps_lla, *ORIGIN)
    enu[glitch, 0] += 30.0
    log.gps_lla = geodesy.enu_to_geodetic(enu, *ORIGIN)
    gated = replay(log, "gps", noise=FusionNoise(**{**NOISE.__dict__, "fix_gate": 5.0}))
    plain = replay(log, "gps", noise=NOISE)
    assert gated.fix_rejected[glitch].all() and not gated.fix_rejected[~glitch].any()
    assert fusion_metrics(gated)["fixes_rejected"] == int(glitch.sum())
    assert np.abs(gated.error()[glitch, 0]).max() < 1.0
    assert np.abs(plain.error()[glitch, 0]).max() > 10.0


@pytest.mark.filterwarnings("ignore:.*baro_alt")
def test_slower_filter_averages_the_imu_instead_of_aliasing_it() -> None:
    # noise-free IMU, no baro: dead reckoning is exact up to integration error
    log = flight(duration=10.0, rate=500.0, seed=13, acc_sd=0.0, yaw_rate=0.0, baro=False)
    # propeller vibration at exactly 2x the filter rate: point-sampled at 50 Hz it
    # becomes a constant 1.9 m/s^2 error
    log.acc = log.acc + 2.0 * np.sin(2 * np.pi * 100.0 * log.t + 1.2)[:, None] * [1, 0, 0]
    slow = replay(log, None, rate_hz=50.0, noise=NOISE)
    assert np.abs(slow.error()).max() < 0.01
    k = np.arange(0, len(log), 10)
    sampled = FlightLog(t=log.t[k], rpm=log.rpm[k], pos=log.pos[k], quat=log.quat[k],
                        acc=log.acc[k], vel=log.vel[k], origin=ORIGIN)
    aliased = replay(sampled, None, noise=NOISE)
    assert np.abs(aliased.error()[:, 0]).max() > 10.0


def test_log_with_a_fix_but_no_origin_is_anchored_at_its_first_sample() -> None:
    log = flight(duration=10.0, seed=14, offset=(30.0, -20.0, 3.0))
    log.origin = None
    with pytest.warns(UserWarning, match="origin"):
        res = replay(log, "gps", noise=NOISE)
    assert res.rmse_axes()[:2].max() < GPS_SD[0] / 2


# ---------------------------------------------------- no fix: dead reckoning


def test_no_fix_dead_reckons_with_quadratic_growth_and_baro_bounds_height() -> None:
    bias = (0.05, -0.03, 0.0)
    log = flight(seed=2, acc_bias=bias, yaw_rate=0.0, amp=(2.0, 2.0, 0.5))
    res = replay(log, None, noise=NOISE)
    assert res.source == "none" and res.streams_used == ("imu", "baro")
    assert not res.fix_fused.any()
    horiz = np.linalg.norm(res.error()[:, :2], axis=1)
    e6, e12, e24 = horiz[at(res, 6.0)], horiz[at(res, 12.0)], horiz[at(res, 24.0)]
    assert e6 < e12 < e24
    assert 3.0 < e12 / e6 < 5.0 and 3.0 < e24 / e12 < 5.0  # a bias: ~t^2, not ~t
    expect = 0.5 * np.hypot(bias[0], bias[1]) * 12.0**2
    assert e12 == pytest.approx(expect, rel=0.3)
    # the reported uncertainty grows with it and still covers it
    sh = res.std[:, 0]
    assert sh[at(res, 24.0)] > sh[at(res, 12.0)] > sh[at(res, 6.0)]
    assert np.mean(np.abs(res.error()) < 3 * res.std[:, :3]) > 0.97
    # the barometer holds the height: bounded over the whole minute
    assert np.abs(res.error()[:, 2]).max() < 2 * BARO_SD
    assert horiz[-1] > 20 * np.abs(res.error()[:, 2]).max()


def test_without_baro_height_drifts_too() -> None:
    log = flight(seed=2, acc_bias=(0.0, 0.0, 0.03), yaw_rate=0.0, baro=False)
    with pytest.warns(UserWarning, match="baro_alt"):
        res = replay(log, None, noise=NOISE)
    ez = np.abs(res.error()[:, 2])
    with_baro = replay(flight(seed=2, acc_bias=(0.0, 0.0, 0.03), yaw_rate=0.0), None, noise=NOISE)
    assert ez[-1] > 10 * np.abs(with_baro.error()[:, 2]).max()
    assert ez[at(res, 40.0)] > ez[at(res, 20.0)] > ez[at(res, 10.0)]


# -------------------------------------------------- closed loop (fused mode)


def _constant(noise: FusionNoise, sd: float) -> FusionNoise:
    """``noise`` with the estimator's fix stated at a constant ``sd`` metres."""
    return FusionNoise(**{**noise.__dict__, "net_fix_h": sd, "net_fix_v": sd,
                          "net_fix_h_rate": 0.0, "net_fix_v_rate": 0.0})


def test_fused_estimator_dead_reckons_on_its_own_output() -> None:
    log = flight(seed=8)
    est = TruthStub(sd=0.05)
    net = _constant(NOISE, 0.05)
    res = replay(log, est, outage=(10.0, 50.0), noise=net)
    st = est.last
    inside = np.flatnonzero((st.t > 10.0) & (st.t <= 50.0))
    assert st.resets == 1 and [k for k, _ in st.calls] == list(range(1, inside[-1] + 1))
    np.testing.assert_array_equal(res.t, st.t)
    # teacher-forced before the outage; from its start on, the true position at
    # the start, then the estimator's own last output (as in free mode)
    outputs = dict(zip((k for k, _ in st.calls), st.outputs))
    for k, prev in st.calls:
        want = st.truth[k - 1] if k <= inside[0] else outputs[k - 1]
        np.testing.assert_array_equal(prev, want)
    assert res.rmse("outage") < 0.05
    assert res.fix_fused[1:].all()
    assert res.source == "truth-stub" and res.origin == ORIGIN and res.noise is net


def test_closed_loop_feeds_the_filters_position() -> None:
    log = flight(seed=8)
    est = TruthStub(sd=0.05)
    res = replay(log, est, outage=(10.0, 50.0), noise=_constant(NOISE, 0.05), closed_loop=True)
    st = est.last
    inside = np.flatnonzero((st.t > 10.0) & (st.t <= 50.0))
    for k, prev in st.calls:
        want = res.pos[k - 1] if k >= inside[0] else st.truth[k - 1]
        np.testing.assert_array_equal(prev, want)
    assert res.rmse("outage") < 0.05


def test_drifting_estimator_is_followed_no_worse_and_gps_takes_over_at_once() -> None:
    log = flight(seed=9, duration=80.0)
    drift = np.array([0.2, -0.1, 0.0])  # m/s: the estimator's own dead reckoning drifts
    noise = FusionNoise(**{**NOISE.__dict__, "net_fix_h": 0.05, "net_fix_h_rate": 0.25,
                           "net_fix_v": 0.05, "net_fix_v_rate": 0.05})
    res = replay(log, TruthStub(drift=tuple(drift)), outage=(10.0, 50.0), noise=noise)
    horiz = np.linalg.norm(res.error()[:, :2], axis=1)
    k_end = at(res, 49.99)
    # a drift fused as white noise is still followed (with a lag), never beyond
    # the estimator's own error
    assert 0.5 * np.hypot(*drift[:2]) * 40.0 < horiz[k_end] < np.hypot(*drift[:2]) * 40.0
    # the stated uncertainty grows with the dead-reckoning time
    sd = res.std[:, :2]
    assert sd[k_end].min() > sd[at(res, 30.0)].max() > sd[at(res, 20.0)].max() > sd[at(res, 12.0)].max()
    # GPS back at 50 s fails the reset gate: the position restarts from it, and
    # stays within twice its noise from then on
    assert horiz[at(res, 50.03)] < 2 * GPS_SD[0]
    assert horiz[res.t > 50.0].max() < 2 * GPS_SD[0]


def test_constant_noise_closed_loop_is_overconfident_and_slow_to_recover() -> None:
    # the paper's loop with the fix's noise constant (what the fused mode was):
    # the fix drifts with the fused position it is fed and the filter, trusting it
    # at 0.1 m, ends the outage with a cm-level std; the returning GPS pulls it in
    # slowly; the growing noise with the source resets recovers at once
    log = flight(seed=9, duration=80.0)
    stub = TruthStub(drift=(0.2, -0.1, 0.0))
    old = FusionNoise(**{**_constant(NOISE, 0.1).__dict__, "net_fix_position_only": False,
                         "source_reset": False})
    res = replay(log, stub, outage=(10.0, 50.0), noise=old, closed_loop=True)
    horiz = np.linalg.norm(res.error()[:, :2], axis=1)
    assert 1.0 < horiz[at(res, 49.9)] < np.hypot(0.2, 0.1) * 40.0
    assert res.std[at(res, 49.9), 0] < 0.05
    assert horiz[at(res, 52.0)] > 2 * GPS_SD[0]
    new = replay(log, stub, outage=(10.0, 50.0), noise=NOISE)
    assert np.linalg.norm(new.error()[at(new, 51.0):, :2], axis=1).max() < 2 * GPS_SD[0]


def test_closed_loop_uses_a_batched_warm_up_when_the_stepper_has_one() -> None:
    class Warm(TruthStub):
        def stepper(self, log: FlightLog) -> _Stepper:
            st = super().stepper(log)
            st.warmed = []  # type: ignore[attr-defined]

            def warm(k: int) -> None:
                st.reset()
                st.warmed.append(k)  # type: ignore[attr-defined]

            st.warm = warm  # type: ignore[attr-defined]
            return st

    log = flight(duration=10.0, seed=15)
    est = Warm(sd=0.05)
    plain = replay(log, TruthStub(sd=0.05), outage=(4.0, 6.0), noise=NOISE)
    res = replay(log, est, outage=(4.0, 6.0), noise=NOISE)
    k0 = int(np.flatnonzero(est.last.t > 4.0)[0])
    assert est.last.warmed == [k0] and est.last.calls[0][0] == k0
    np.testing.assert_array_equal(res.pos, plain.pos)


def test_estimator_without_outage_replaces_gps_everywhere() -> None:
    log = flight(duration=10.0, seed=10)
    est = TruthStub(drift=(0.3, 0.0, 0.0))
    res = replay(log, est, noise=NOISE)
    st = est.last
    np.testing.assert_array_equal(st.calls[0][1], st.truth[0])
    assert all(np.array_equal(p, st.outputs[i]) for i, (_, p) in enumerate(st.calls[1:]))
    assert not res.fix_fused[0] and res.fix_fused[1:].all()
    ex = res.error()[:, 0]
    assert ex[-1] > ex[at(res, 5.0)] > 0.05 and ex[-1] < 0.3 * res.t[-1]
    closed = replay(log, est, noise=NOISE, closed_loop=True)
    assert all(np.array_equal(p, closed.pos[k - 1]) for k, p in est.last.calls)


def test_estimator_sets_the_clock() -> None:
    log = flight(duration=5.0)
    with pytest.raises(ValueError, match="rate_hz"):
        replay(log, TruthStub(), rate_hz=100.0)
    res = replay(log, TruthStub(), rate_hz=50.0)
    assert len(res.t) == len(log.t[::2])


def test_estimator_names_follow_gamma() -> None:
    class Gamma(TruthStub):
        name = ""

        def __init__(self, gamma: float | None) -> None:
            super().__init__()
            self.gamma = gamma

    log = flight(duration=2.0)
    assert replay(log, Gamma(1.0)).source == "SN-MNN"
    assert replay(log, Gamma(None)).source == "MNN"


def test_estimator_returning_nan_is_named() -> None:
    class Bad(TruthStub):
        def stepper(self, log: FlightLog) -> _Stepper:
            st = super().stepper(log)
            st.step = lambda k, p: np.array([np.nan, 0.0, 0.0])  # type: ignore[method-assign]
            return st

    with pytest.raises(ValueError, match="stepper returned"):
        replay(flight(duration=2.0), Bad())


# ------------------------------------------------------------------ projections


@pytest.mark.parametrize("north", [10.0, 100.0])
def test_projection_round_trips_and_mixing_costs_centimetres(north: float) -> None:
    rng = np.random.default_rng(0)
    enu = np.column_stack([rng.uniform(-north, north, 50), np.full(50, north), rng.uniform(0, 5, 50)])
    # each projection both ways: exact
    np.testing.assert_allclose(local_from_fix(fix_from_local(enu, ORIGIN), ORIGIN, "wgs84"), enu,
                               atol=1e-6)
    latlon = geodesy.map_reproject(enu[:, [1, 0]], ORIGIN[0], ORIGIN[1])
    px4_fix = np.column_stack([latlon, ORIGIN[2] + enu[:, 2]])
    np.testing.assert_allclose(local_from_fix(px4_fix, ORIGIN, "px4"), enu, atol=1e-6)
    # WGS-84 fix read back on PX4's sphere: ~5 mm per metre north at 13 deg N (SPEC §5)
    mixed = local_from_fix(fix_from_local(enu, ORIGIN), ORIGIN, "px4") - enu
    assert np.all(np.abs(mixed[:, 1]) == pytest.approx(0.0051 * north, rel=0.1))
    assert np.abs(mixed[:, 1]).min() > 0.04 * north / 10


def test_replay_with_mixed_projection_is_biased_by_centimetres() -> None:
    log = flight(seed=11, offset=(0.0, 80.0, 3.0), gps_sd=(0.01, 0.01, 0.02))
    rtk = FusionNoise(**{**NOISE.__dict__, "gps_h": 0.01, "gps_v": 0.02})
    same = replay(log, "gps", noise=rtk, projection="wgs84")
    mixed = replay(log, "gps", noise=rtk, projection="px4")
    expect = 0.0051 * float(np.mean(log.pos[:, 1]))  # ~0.4 m at 80 m north
    assert np.mean(mixed.error()[:, 1]) == pytest.approx(expect, rel=0.15)
    assert abs(np.mean(same.error()[:, 1])) < 0.05 * expect
    assert mixed.rmse() > 10 * same.rmse()


# ------------------------------------------------------------------ bad input


def test_bad_inputs_raise_named_errors() -> None:
    log = flight(duration=2.0)
    with pytest.raises(ValueError, match="outage"):
        replay(log, "gps", outage=(5.0, 1.0))
    with pytest.raises(ValueError, match="outage"):
        replay(log, "gps", outage=(1.0,))
    with pytest.raises(ValueError, match="source"):
        replay(log, "rtk")
    with pytest.raises(TypeError, match="source"):
        replay(log, 3.0)
    with pytest.raises(ValueError, match="projection"):
        replay(log, "gps", projection="utm")
    with pytest.raises(ValueError, match="acc"):
        replay(flight(duration=2.0, acc=False), "gps")
    with pytest.raises(ValueError, match="fix_latency_s"):
        replay(log, "gps", fix_latency_s=-0.1)
    with pytest.raises(ValueError, match="rate_hz"):
        replay(log, "gps", rate_hz=0.0)
    with pytest.raises(ValueError, match="origin"):
        replay(log, "gps", origin=(91.0, 0.0, 0.0))
    with pytest.raises(TypeError, match="noise"):
        replay(log, "gps", noise={"baro": 1.0})  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="log"):
        replay(log.pos, "gps")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="FusionNoise.baro"):
        FusionNoise(baro=-1.0)
    with pytest.raises(ValueError, match="window"):
        replay(log, "gps").rmse("outage")


def test_replay_windows_equals_full_replays_restricted_to_each_window() -> None:
    log = flight(duration=20.0, seed=21)
    rate = RATE / 2  # the stub estimator runs on every second sample
    wins = [(3.0, 5.0), (8.0, 13.0), (13.0, 19.0)]
    est = TruthStub(drift=(0.2, -0.1, 0.0))
    got = fusion.replay_windows(log, ["gps", None, est], wins, rate_hz=rate, noise=NOISE)
    assert len(got) == 3 and all(len(row) == len(wins) for row in got)
    for i, src in enumerate(["gps", "gps", est]):
        for j, (t0, t1) in enumerate(wins):
            full = replay(log, src, outage=(t0, t1), rate_hz=None if src is est else rate,
                          noise=NOISE)
            inside = (full.t > t0) & (full.t <= t1)
            w = got[i][j]
            np.testing.assert_allclose(w.t, full.t[inside], rtol=0, atol=1e-9)
            np.testing.assert_allclose(w.pos, full.pos[inside], rtol=0, atol=1e-9)
            np.testing.assert_allclose(w.cov, full.cov[inside], rtol=1e-9, atol=1e-12)
            assert not w.fix_fused.any() or src is est
    # the windows are not trivially equal to each other
    assert not np.allclose(got[0][1].pos[-1], got[2][1].pos[-1])


def test_filter_object_predicts_exactly_and_restores_a_checkpoint() -> None:
    x0 = np.zeros(10)
    x0[3:6] = [1.0, -0.5, 0.2]
    filt = fusion.FusionFilter(NOISE, x0, baro_c0=0.1)
    accel = np.array([0.0, 0.5, -0.1])
    filt.predict(0.1, np.eye(3), accel)
    cp = filt.checkpoint(1)
    p_before = filt.P.copy()
    for _ in range(9):
        filt.predict(0.1, np.eye(3), accel)
    t = 1.0
    np.testing.assert_allclose(filt.x[:3], x0[3:6] * t + 0.5 * accel * t**2, rtol=0, atol=1e-12)
    assert np.all(filt.P.diagonal()[:3] > p_before.diagonal()[:3])
    # a fix pulls the position; the restored checkpoint is the state before it
    filt.queue(1.0, np.zeros(3), filt.r_gps)
    assert filt.update(1.0, None) == (True, False) and not filt.pending
    filt.restore(cp)
    np.testing.assert_array_equal(filt.x, cp.x)
    np.testing.assert_array_equal(filt.P, p_before)


def test_a_stepper_outside_the_contract_is_refused_by_name() -> None:
    class NoTruth(TruthStub):
        def stepper(self, log: FlightLog) -> object:
            return object()

    with pytest.raises(TypeError, match="snmnn.contract.Stepper"):
        replay(flight(duration=2.0), NoTruth())


def test_contract_estimators_are_named_by_their_name() -> None:
    from snmnn.models import adaptive_physics

    log = flight(duration=12.0, seed=16)
    est = adaptive_physics()
    est.fit([log], epochs=0, progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = replay(log, est, outage=(5.0, 8.0))
    assert res.source == est.name and res.fix_fused[res.t > 5.0].all()


def test_accuracy_model_becomes_per_axis_standard_deviations() -> None:
    from snmnn.live import AccuracyModel

    acc = AccuracyModel(h0=0.5, h_rate=0.2, v0=0.3, v_rate=0.1)
    noise = FusionNoise(gps_h=0.7).with_accuracy(acc)
    # a circular Gaussian's 95 % radius is 2.448 sigma; |N(0, sigma)|'s 95 % point 1.960 sigma
    assert noise.net_fix_h == pytest.approx(0.5 / 2.4477, rel=1e-4)
    assert noise.net_fix_h_rate == pytest.approx(0.2 / 2.4477, rel=1e-4)
    assert noise.net_fix_v == pytest.approx(0.3 / 1.9600, rel=1e-4)
    assert noise.net_fix_sd(10.0) == pytest.approx(
        (noise.net_fix_h + 10 * noise.net_fix_h_rate, noise.net_fix_v + 10 * noise.net_fix_v_rate))
    assert noise.gps_h == 0.7 and noise.net_fix_sd(-1.0) == noise.net_fix_sd(0.0)
    # the default is the live loop's uncalibrated guess read the same way
    assert FusionNoise().net_fix_sd(3.0) == pytest.approx(
        FusionNoise().with_accuracy(AccuracyModel()).net_fix_sd(3.0))
    # a sample of the model's assumption: 95 % of circular Gaussian radii within h0
    rng = np.random.default_rng(0)
    r = np.hypot(*rng.standard_normal((2, 200_000)) * noise.net_fix_h)
    assert np.mean(r <= acc.h0) == pytest.approx(0.95, abs=0.005)
    with pytest.raises(ValueError, match="quantile"):
        FusionNoise().with_accuracy(acc, quantile=0.4)
    with pytest.raises(ValueError, match="net_fix_h_rate"):
        FusionNoise(net_fix_h_rate=-0.1)
    with pytest.raises(TypeError, match="source_reset"):
        FusionNoise(source_reset=1)  # type: ignore[arg-type]
