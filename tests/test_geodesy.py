"""Contract and accuracy tests of snmnn.geodesy (SPEC §5)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from snmnn import _core, geodesy
from snmnn.geodesy import GRS80, WGS84, Ellipsoid

pymap3d = pytest.importorskip("pymap3d")

B = WGS84.a * (1 - WGS84.f)
DEG_M = math.pi / 180 * 6.4e6  # metres per degree of latitude, roughly (upper bound)


def random_lla(rng: np.random.Generator, n: int, h_lo: float, h_hi: float) -> np.ndarray:
    """Points uniform over directions, heights uniform in [h_lo, h_hi] m."""
    lat = np.degrees(np.arcsin(rng.uniform(-1, 1, n)))
    return np.column_stack([lat, rng.uniform(-180, 180, n), rng.uniform(h_lo, h_hi, n)])


def lon_diff(a, b):
    return (np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0


# -- a high-precision reference (mpmath), for the accuracy claims ---------------------------


def mp_ecef_to_geodetic(x: float, y: float, z: float):
    """Exact geodetic coordinates of an ECEF point by fixed-point iteration in 40 digits."""
    mp = pytest.importorskip("mpmath")
    with mp.workdps(40):
        a = mp.mpf(6378137)
        f = 1 / mp.mpf("298.257223563")
        e2 = f * (2 - f)
        x, y, z = mp.mpf(x), mp.mpf(y), mp.mpf(z)
        rho = mp.sqrt(x * x + y * y)
        lat = mp.atan2(z, rho * (1 - e2))
        for _ in range(80):
            n = a / mp.sqrt(1 - e2 * mp.sin(lat) ** 2)
            lat = mp.atan2(z + e2 * n * mp.sin(lat), rho)
        h = rho * mp.cos(lat) + z * mp.sin(lat) - a * mp.sqrt(1 - e2 * mp.sin(lat) ** 2)
        return float(mp.degrees(lat)), float(mp.degrees(mp.atan2(y, x))), float(h)


# -- known points -----------------------------------------------------------------------------


def test_epsg_guidance_note_7_2_worked_example():
    # EPSG Guidance Note 7-2, geographic <-> geocentric (method 9602), WGS 84:
    # 53 48 33.820 N, 2 07 46.380 E, 73.0 m  <->  3771793.968, 140253.342, 5124304.349 m.
    lla = [53 + 48 / 60 + 33.820 / 3600, 2 + 7 / 60 + 46.380 / 3600, 73.0]
    xyz = [3771793.968, 140253.342, 5124304.349]
    np.testing.assert_allclose(geodesy.geodetic_to_ecef(lla), xyz, rtol=0, atol=1e-3)
    back = geodesy.ecef_to_geodetic(xyz)
    np.testing.assert_allclose(back[:2], lla[:2], rtol=0, atol=1e-8)  # 1 mm ~ 9e-9 deg
    assert back[2] == pytest.approx(73.0, abs=1e-3)


def test_pymap3d_reference_point():
    # The reference point of pymap3d's own test-suite: (42, -82, 200) on WGS-84.
    xyz = geodesy.geodetic_to_ecef([42.0, -82.0, 200.0])
    np.testing.assert_allclose(xyz, [660675.2518247, -4700948.68316, 4245737.66222], atol=1e-5)


@pytest.mark.parametrize(
    ("lla", "xyz"),
    [
        ([0, 0, 0], [WGS84.a, 0, 0]),
        ([0, 90, 10], [0, WGS84.a + 10, 0]),
        ([0, -90, 0], [0, -WGS84.a, 0]),
        ([90, 0, 100], [0, 0, B + 100]),
        ([-90, 45, -50], [0, 0, -(B - 50)]),
    ],
)
def test_axis_points(lla, xyz):
    np.testing.assert_allclose(geodesy.geodetic_to_ecef(lla), xyz, rtol=0, atol=1e-9)
    back = geodesy.ecef_to_geodetic(xyz)
    assert back[0] == pytest.approx(lla[0], abs=1e-12)
    assert back[2] == pytest.approx(lla[2], abs=1e-9)


def test_centre_poles_and_equator_give_no_nan():
    pts = np.array(
        [
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -7e6],
            [1.0, 0.0, 0.0],
            [30e3, 0.0, 0.0],  # inside the singular disc rho < e^2 a
            [0.0, -7e6, 0.0],
            [1e-300, 0.0, 1e-300],
        ]
    )
    out = geodesy.ecef_to_geodetic(pts)
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(out[0], [90.0, 0.0, -B], atol=1e-6)
    # every answer maps back onto its point
    np.testing.assert_allclose(geodesy.geodetic_to_ecef(out), pts, rtol=0, atol=1e-6)


def test_large_negative_heights_and_points_near_the_centre_map_back():
    rng = np.random.default_rng(1)
    pts = np.concatenate(
        [rng.uniform(-5e4, 5e4, (2000, 3)), rng.uniform(-6.3e6, 6.3e6, (2000, 3))]
    )
    lla = geodesy.ecef_to_geodetic(pts)
    assert np.all(np.isfinite(lla))
    inside = (pts[:, 0] ** 2 + pts[:, 1] ** 2) / WGS84.a**2 + pts[:, 2] ** 2 / B**2 < 1
    assert np.array_equal(lla[:, 2] < 0, inside)
    np.testing.assert_allclose(geodesy.geodetic_to_ecef(lla), pts, rtol=0, atol=1e-6)
    # round trip from heights down to -6000 km
    deep = random_lla(rng, 5000, -6.0e6, -1e4)
    back = geodesy.ecef_to_geodetic(geodesy.geodetic_to_ecef(deep))
    np.testing.assert_allclose(back[:, 2], deep[:, 2], rtol=0, atol=1e-8)
    np.testing.assert_allclose(back[:, 0], deep[:, 0], rtol=0, atol=1e-12)


# -- round trips --------------------------------------------------------------------------------

lats = st.floats(-90, 90, allow_nan=False)
lons = st.floats(-180, 180, allow_nan=False)
heights = st.floats(-1e4, 1e6, allow_nan=False)


@settings(max_examples=500, deadline=None)
@given(st.lists(st.tuples(lats, lons, heights), min_size=1, max_size=64))
def test_geodetic_ecef_geodetic_round_trip(points):
    lla = np.array(points, dtype=np.float64)
    back = geodesy.ecef_to_geodetic(geodesy.geodetic_to_ecef(lla))
    assert np.max(np.abs(back[:, 2] - lla[:, 2])) <= 1e-9
    assert np.max(np.abs(back[:, 0] - lla[:, 0])) <= 1e-12
    off_pole = np.abs(lla[:, 0]) < 90
    assert np.all(np.abs(lon_diff(back[off_pole, 1], lla[off_pole, 1])) <= 1e-12)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-89.9, 89.9),
    st.floats(-180, 180),
    st.floats(-100, 5000),
    st.lists(
        st.tuples(st.floats(-2e4, 2e4), st.floats(-2e4, 2e4), st.floats(-1e3, 1e3)),
        min_size=1,
        max_size=32,
    ),
)
def test_local_frames_round_trip(lat0, lon0, h0, points):
    enu = np.array(points, dtype=np.float64)
    ecef = geodesy.enu_to_ecef(enu, lat0, lon0, h0)
    np.testing.assert_allclose(geodesy.ecef_to_enu(ecef, lat0, lon0, h0), enu, rtol=0, atol=2e-9)
    ned = enu[:, [1, 0, 2]] * [1, 1, -1]
    np.testing.assert_array_equal(geodesy.ned_to_ecef(ned, lat0, lon0, h0), ecef)
    np.testing.assert_allclose(geodesy.ecef_to_ned(ecef, lat0, lon0, h0), ned, rtol=0, atol=2e-9)
    # Through geodetic degrees: a latitude in degrees is itself only good to
    # ~1.6e-9 m (one ulp of 90 deg), so the tolerance is a few of those.
    lla = geodesy.enu_to_geodetic(enu, lat0, lon0, h0)
    np.testing.assert_allclose(geodesy.geodetic_to_enu(lla, lat0, lon0, h0), enu, atol=1e-8)
    np.testing.assert_array_equal(geodesy.ned_to_geodetic(ned, lat0, lon0, h0), lla)
    np.testing.assert_allclose(geodesy.geodetic_to_ned(lla, lat0, lon0, h0), ned, atol=1e-8)


# -- accuracy against a high-precision reference and against pymap3d -----------------------------


def test_ecef_to_geodetic_matches_a_40_digit_reference():
    rng = np.random.default_rng(7)
    lla = np.concatenate([random_lla(rng, 300, -1e4, 1e6), random_lla(rng, 50, -6e6, -1e4)])
    ecef = geodesy.geodetic_to_ecef(lla)
    ours = geodesy.ecef_to_geodetic(ecef)
    ref = np.array([mp_ecef_to_geodetic(*p) for p in ecef])
    # metres; deep down a height is itself only good to its own ulp (9e-10 m at -5000 km)
    assert np.all(np.abs(ours[:, 2] - ref[:, 2]) <= 5e-10 + np.spacing(np.abs(ref[:, 2])))
    assert np.max(np.abs(ours[:, 0] - ref[:, 0])) * DEG_M < 5e-9  # metres along the meridian
    assert np.max(np.abs(lon_diff(ours[:, 1], ref[:, 1]))) < 1e-13


def test_agrees_with_pymap3d_on_100000_points():
    rng = np.random.default_rng(2026)
    n = 100_000
    # pymap3d's ecef2geodetic (You 2000, one correction step) is itself only
    # good to 1e-6 m below ~80 km height (it is 8 mm off at 1000 km, see the
    # next test), so the agreement is checked from -10 km to 50 km.
    lla = random_lla(rng, n, -1e4, 5e4)
    ecef = geodesy.geodetic_to_ecef(lla)
    np.testing.assert_allclose(
        ecef, np.column_stack(pymap3d.geodetic2ecef(*lla.T)), rtol=0, atol=1e-6
    )
    ours = geodesy.ecef_to_geodetic(ecef)
    theirs = np.column_stack(pymap3d.ecef2geodetic(*ecef.T))
    r = WGS84.a + lla[:, 2]
    assert np.max(np.abs(np.radians(ours[:, 0] - theirs[:, 0])) * r) < 1e-6
    cos_lat = np.cos(np.radians(lla[:, 0]))
    assert np.max(np.abs(np.radians(lon_diff(ours[:, 1], theirs[:, 1]))) * r * cos_lat) < 1e-6
    assert np.max(np.abs(ours[:, 2] - theirs[:, 2])) < 1e-6

    # local frames about a few origins
    enu = rng.uniform(-5e4, 5e4, (n, 3))
    for lat0, lon0, h0 in [(13.0, 77.6, 900.0), (-33.9, 151.2, 20.0), (78.2, 15.6, 0.0)]:
        ecef = geodesy.enu_to_ecef(enu, lat0, lon0, h0)
        theirs = np.column_stack(pymap3d.enu2ecef(*enu.T, lat0, lon0, h0))
        np.testing.assert_allclose(ecef, theirs, rtol=0, atol=1e-6)
        back = np.column_stack(pymap3d.ecef2enu(*ecef.T, lat0, lon0, h0))
        np.testing.assert_allclose(geodesy.ecef_to_enu(ecef, lat0, lon0, h0), back, atol=1e-6)
        ned = np.column_stack(pymap3d.ecef2ned(*ecef.T, lat0, lon0, h0))
        np.testing.assert_allclose(geodesy.ecef_to_ned(ecef, lat0, lon0, h0), ned, atol=1e-6)
        lla_ours = geodesy.enu_to_geodetic(enu, lat0, lon0, h0)
        lla_theirs = np.column_stack(pymap3d.enu2geodetic(*enu.T, lat0, lon0, h0))
        assert np.max(np.abs(lla_ours[:, 0] - lla_theirs[:, 0])) * DEG_M < 1e-6
        assert np.max(np.abs(lla_ours[:, 2] - lla_theirs[:, 2])) < 1e-6
        np.testing.assert_allclose(
            geodesy.geodetic_to_enu(lla_theirs, lat0, lon0, h0),
            np.column_stack(pymap3d.geodetic2enu(*lla_theirs.T, lat0, lon0, h0)),
            atol=1e-6,
        )


def test_where_pymap3d_disagrees_the_reference_sides_with_snmnn():
    rng = np.random.default_rng(3)
    lla = random_lla(rng, 20_000, 2e5, 1e6)
    ecef = geodesy.geodetic_to_ecef(lla)
    ours = geodesy.ecef_to_geodetic(ecef)
    theirs = np.column_stack(pymap3d.ecef2geodetic(*ecef.T))
    gap = np.abs(ours[:, 0] - theirs[:, 0]) * DEG_M
    worst = np.argsort(gap)[-20:]
    assert gap[worst[-1]] > 1e-4  # they do disagree, by far more than our error
    for i in worst:
        ref_lat = mp_ecef_to_geodetic(*ecef[i])[0]
        assert abs(ours[i, 0] - ref_lat) * DEG_M < 5e-9
        assert abs(theirs[i, 0] - ref_lat) * DEG_M > 1e-5


# -- the projection PX4's EKF2 uses ---------------------------------------------------------------


def test_10_m_north_at_13_deg_and_px4_projection_of_its_fix():
    lat0, lon0, h0 = 13.0, 77.6, 0.0
    fix = geodesy.enu_to_geodetic([0.0, 10.0, 0.0], lat0, lon0, h0)
    enu = geodesy.geodetic_to_enu(fix, lat0, lon0, h0)
    np.testing.assert_allclose(enu, [0.0, 10.0, 0.0], rtol=0, atol=1e-9)
    north, east = geodesy.map_project(fix[:2], lat0, lon0)
    # SPEC §5: PX4's sphere (R = 6371 km) against the ellipsoid's meridian
    # radius of curvature at 13 deg (6338.7 km): ~5 cm per 10 m.
    assert 0.04 < north - 10.0 < 0.06
    assert abs(east) < 1e-9
    e2 = WGS84.e2
    m = WGS84.a * (1 - e2) / (1 - e2 * math.sin(math.radians(lat0)) ** 2) ** 1.5
    assert north - 10.0 == pytest.approx(10.0 * (geodesy.PX4_EARTH_RADIUS / m - 1), abs=1e-6)
    # the whole difference is the sphere: on PX4's sphere ENU and the projection agree
    fix_s = geodesy.enu_to_geodetic([0.0, 10.0, 0.0], lat0, lon0, h0, ellipsoid="sphere")
    np.testing.assert_allclose(geodesy.map_project(fix_s[:2], lat0, lon0), [10.0, 0.0], atol=1e-6)
    # and reprojecting PX4's metres gives the fix back
    np.testing.assert_allclose(
        geodesy.map_reproject([north, east], lat0, lon0), fix[:2], rtol=0, atol=1e-12
    )


def test_map_projection_round_trip_and_edge_cases():
    rng = np.random.default_rng(4)
    latlon = random_lla(rng, 10_000, 0, 0)[:, :2]
    for lat0, lon0 in [(13.0, 77.6), (90.0, 0.0), (-90.0, 120.0), (0.0, 180.0)]:
        xy = geodesy.map_project(latlon, lat0, lon0)
        assert np.all(np.isfinite(xy))
        dist = np.hypot(xy[:, 0], xy[:, 1])
        assert np.max(dist) <= math.pi * geodesy.PX4_EARTH_RADIUS + 1e-6
        back = geodesy.map_reproject(xy, lat0, lon0)
        ok = (dist < 0.99 * math.pi * geodesy.PX4_EARTH_RADIUS) & (np.abs(latlon[:, 0]) < 89.9)
        np.testing.assert_allclose(back[ok, 0], latlon[ok, 0], rtol=0, atol=1e-8)
        assert np.max(np.abs(lon_diff(back[ok, 1], latlon[ok, 1]))) < 1e-7
        assert np.all((back[:, 1] > -180) & (back[:, 1] <= 180))
    # from the north pole everything is south: x = -R * colatitude
    xy = geodesy.map_project([[89.0, 0.0], [80.0, 0.0]], 90.0, 0.0)
    np.testing.assert_allclose(xy[:, 0], -geodesy.PX4_EARTH_RADIUS * np.radians([1.0, 10.0]))
    # the reference maps to the origin, the antipode to distance pi R
    np.testing.assert_array_equal(geodesy.map_project([13.0, 77.6], 13.0, 77.6), [0.0, 0.0])
    anti = geodesy.map_project([-13.0, 77.6 - 180.0], 13.0, 77.6)
    assert np.hypot(*anti) == pytest.approx(math.pi * geodesy.PX4_EARTH_RADIUS, abs=1e-3)


# -- ellipsoids -------------------------------------------------------------------------------------


def test_ellipsoids():
    assert Ellipsoid.sphere().a == 6371000.0 and Ellipsoid.sphere().f == 0.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        WGS84.a = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="Ellipsoid.f"):
        Ellipsoid(6378137.0, 1.5)
    lla = random_lla(np.random.default_rng(5), 1000, -1e4, 1e5)
    w = geodesy.geodetic_to_ecef(lla)
    # GRS-80 and WGS-84 differ only in 1/f (in the 9th digit): ~0.1 mm, nothing at the equator
    g = geodesy.geodetic_to_ecef(lla, ellipsoid=GRS80)
    d = np.linalg.norm(w - g, axis=1)
    assert 5e-5 < d.max() < 2e-4
    assert geodesy.geodetic_to_ecef([0, 0, 0], ellipsoid="grs80")[0] == WGS84.a
    # on a sphere geodetic latitude is geocentric latitude
    s = geodesy.geodetic_to_ecef(lla, ellipsoid="sphere")
    np.testing.assert_allclose(np.linalg.norm(s, axis=1), 6371000.0 + lla[:, 2], rtol=1e-15)
    back = geodesy.ecef_to_geodetic(s, ellipsoid=Ellipsoid.sphere())
    np.testing.assert_allclose(back[:, 2], lla[:, 2], rtol=0, atol=1e-9)
    geocentric = np.degrees(np.arcsin(s[:, 2] / np.linalg.norm(s, axis=1)))
    np.testing.assert_allclose(back[:, 0], geocentric, rtol=0, atol=1e-12)
    # sphere vs ellipsoid for the same ECEF point: up to ~0.19 deg in latitude
    diff = geodesy.ecef_to_geodetic(w, ellipsoid="sphere") - lla
    assert 0.15 < np.max(np.abs(diff[:, 0])) < 0.2
    with pytest.raises(ValueError, match="ellipsoid"):
        geodesy.geodetic_to_ecef(lla, ellipsoid="clarke1866")  # type: ignore[arg-type]


# -- the array contract -------------------------------------------------------------------------------

ALL_3 = [
    ("geodetic_to_ecef", False),
    ("ecef_to_geodetic", False),
    ("ecef_to_enu", True),
    ("enu_to_ecef", True),
    ("ecef_to_ned", True),
    ("ned_to_ecef", True),
    ("enu_to_geodetic", True),
    ("geodetic_to_enu", True),
    ("ned_to_geodetic", True),
    ("geodetic_to_ned", True),
]
ORIGIN = (13.0, 77.6, 900.0)


def sample_input(name: str, rng: np.random.Generator, n: int) -> np.ndarray:
    if name.startswith("geodetic"):
        return random_lla(rng, n, -1e3, 1e4)
    if name.startswith("ecef"):
        return geodesy.geodetic_to_ecef(random_lla(rng, n, -1e3, 1e4))
    return rng.uniform(-1e4, 1e4, (n, 3))


def call(name: str, local: bool, arr, **kw):
    fn = getattr(geodesy, name)
    return fn(arr, *ORIGIN, **kw) if local else fn(arr, **kw)


@pytest.mark.parametrize(("name", "local"), ALL_3)
def test_layouts_and_shapes(name, local):
    rng = np.random.default_rng(6)
    base = sample_input(name, rng, 2000)
    ref = call(name, local, np.ascontiguousarray(base))
    assert ref.shape == (2000, 3) and ref.dtype == np.float64 and ref.flags.c_contiguous
    np.testing.assert_array_equal(call(name, local, np.asfortranarray(base)), ref)
    wide = np.zeros((4000, 7))
    wide[::2, 4:1:-1] = base  # row stride 2, negative column stride
    np.testing.assert_array_equal(call(name, local, wide[::2, 4:1:-1]), ref)
    one = call(name, local, base[5])
    assert one.shape == (3,)
    np.testing.assert_array_equal(one, ref[5])
    np.testing.assert_array_equal(call(name, local, base[5].tolist()), ref[5])
    np.testing.assert_array_equal(call(name, local, base[:7].tolist()), ref[:7])
    assert call(name, local, np.empty((0, 3))).shape == (0, 3)
    # large inputs run threaded: the same bits as one thread
    big = sample_input(name, rng, 100_003)
    origin = ORIGIN if local else None
    one_thread = _core.geodesy_convert(name, big, origin, WGS84.a, WGS84.f, threads=1)
    np.testing.assert_array_equal(call(name, local, big), one_thread)


def test_map_projection_layouts():
    rng = np.random.default_rng(8)
    ll = random_lla(rng, 500, 0, 0)[:, :2]
    ref = geodesy.map_project(ll, 13.0, 77.6)
    assert ref.shape == (500, 2)
    np.testing.assert_array_equal(geodesy.map_project(np.asfortranarray(ll), 13.0, 77.6), ref)
    wide = np.zeros((1000, 5))
    wide[::2, 3:1:-1] = ll
    np.testing.assert_array_equal(geodesy.map_project(wide[::2, 3:1:-1], 13.0, 77.6), ref)
    assert geodesy.map_project(ll[0], 13.0, 77.6).shape == (2,)
    back = geodesy.map_reproject(np.asfortranarray(ref), 13.0, 77.6)
    np.testing.assert_array_equal(back, geodesy.map_reproject(ref, 13.0, 77.6))
    assert geodesy.map_reproject(ref[0].tolist(), 13.0, 77.6).shape == (2,)


# -- bad input ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("name", "local"), ALL_3)
def test_bad_input_raises_value_error_naming_the_argument(name, local):
    arg = name.split("_to_")[0].replace("geodetic", "lla")
    good = sample_input(name, np.random.default_rng(0), 4)
    for bad in (np.zeros((4, 4)), np.zeros((2,)), np.zeros((2, 3, 3)), np.zeros(())):
        with pytest.raises(ValueError, match=rf"{arg}: expected shape \(N, 3\)"):
            call(name, local, bad)
    for value in (np.nan, np.inf, -np.inf):
        bad = good.copy()
        bad[2, 1] = value
        with pytest.raises(ValueError, match=rf"{arg}.*non-finite.*index 7"):
            call(name, local, bad)
    with pytest.raises(TypeError, match=arg):
        call(name, local, [["a", "b", "c"]])
    with pytest.raises(TypeError, match=arg):
        call(name, local, np.zeros((2, 3), dtype=complex))
    if arg == "lla":
        for lat in (90.000001, -91.0, 1e300):
            bad = good.copy()
            bad[3, 0] = lat
            with pytest.raises(ValueError, match=r"lla: row 3: latitude .* outside \[-90, 90\]"):
                call(name, local, bad)
    if arg == "ecef":
        with pytest.raises(ValueError, match="ecef: row 0: ECEF coordinate beyond"):
            call(name, local, [[1e21, 0.0, 0.0]])
    if local:
        fn = getattr(geodesy, name)
        with pytest.raises(ValueError, match="lat0"):
            fn(good, 90.5, 0.0, 0.0)
        with pytest.raises(ValueError, match="lon0"):
            fn(good, 0.0, np.nan, 0.0)
        with pytest.raises(ValueError, match="h0"):
            fn(good, 0.0, 0.0, np.inf)
        with pytest.raises(TypeError, match="lat0"):
            fn(good, "north", 0.0, 0.0)


def test_map_projection_bad_input():
    with pytest.raises(ValueError, match=r"latlon: row 1: latitude"):
        geodesy.map_project([[0.0, 0.0], [95.0, 0.0]], 0.0, 0.0)
    with pytest.raises(ValueError, match=r"latlon: expected shape \(N, 2\)"):
        geodesy.map_project(np.zeros((3, 3)), 0.0, 0.0)
    with pytest.raises(ValueError, match="xy.*non-finite"):
        geodesy.map_reproject([[np.nan, 0.0]], 0.0, 0.0)
    with pytest.raises(ValueError, match="lat0"):
        geodesy.map_reproject([[0.0, 0.0]], -90.5, 0.0)
    with pytest.raises(ValueError, match="lon0"):
        geodesy.map_project([[0.0, 0.0]], 0.0, np.inf)
