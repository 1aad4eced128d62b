"""The EKF on flights from the simulator (the data the demo uses)."""

from __future__ import annotations

import numpy as np
import pytest
import snmnn
from snmnn import fusion, geodesy


@pytest.fixture(scope="module")
def flight():
    return snmnn.simulate("random", 60.0, seed=11)


def test_gps_ekf_tracks_within_the_fix_noise(flight):
    res = fusion.replay(flight, "gps", rate_hz=50.0)
    # the raw fix's error, in the same local frame
    fix = geodesy.geodetic_to_enu(flight.gps_lla, *flight.origin)
    fix_err = np.sqrt(np.mean(np.sum((fix - flight.pos) ** 2, axis=1)))
    assert res.rmse() < fix_err
    # and the filter does not lose the track: its error is of the fix's size, not metres beyond
    assert res.rmse() < 1.5 * fix_err + 0.1
    assert res.streams_used == ("imu", "baro", "fix")


def test_without_a_fix_the_error_grows_like_dead_reckoning(flight):
    gps = fusion.replay(flight, "gps", rate_hz=50.0)
    none = fusion.replay(flight, None, rate_hz=50.0)
    err = np.linalg.norm(none.error()[:, :2], axis=1)
    at = [int(np.searchsorted(none.t, s)) for s in (5.0, 20.0, 50.0)]
    # horizontal error grows with time without a fix...
    assert err[at[0]] < err[at[1]] < err[at[2]]
    # ...far beyond the GPS-aided filter's
    assert err[at[2]] > 5 * np.linalg.norm(gps.error()[at[2], :2])
    # while the barometer bounds the vertical error
    assert np.abs(none.error()[:, 2]).max() < 3.0


def test_outage_window_replays_equal_full_replays_on_a_simulated_flight(flight):
    wins = [(10.0, 20.0), (30.0, 45.0)]
    got = fusion.replay_windows(flight, ["gps"], wins, rate_hz=50.0)[0]
    for (t0, t1), w in zip(wins, got, strict=True):
        full = fusion.replay(flight, "gps", outage=(t0, t1), rate_hz=50.0)
        inside = (full.t > t0) & (full.t <= t1)
        np.testing.assert_allclose(w.pos, full.pos[inside], rtol=0, atol=1e-9)
