"""One domain rule for every geodesy entry point (property-based).

Every value finite, latitudes within [-90, 90] deg, every length in metres
(coordinates, heights, h0, the semi-major axis) within ``MAX_METRES``: inside
that domain a conversion returns finite numbers; outside it, ValueError naming
the argument. Never NaN, never another exception.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from snmnn import geodesy
from snmnn.geodesy import MAX_METRES, Ellipsoid

LOCAL = ["ecef_to_enu", "enu_to_ecef", "ecef_to_ned", "ned_to_ecef", "enu_to_geodetic",
         "geodetic_to_enu", "ned_to_geodetic", "geodetic_to_ned"]
GLOBAL = ["geodetic_to_ecef", "ecef_to_geodetic"]


def _arg(name: str) -> str:
    return name.split("_to_")[0].replace("geodetic", "lla")


def _call(name: str, points, origin, ellipsoid):
    fn = getattr(geodesy, name)
    if name in GLOBAL:
        return fn(points, ellipsoid=ellipsoid)
    return fn(points, *origin, ellipsoid=ellipsoid)


# Any float at all, with the edges of the domain made likely.
EDGES = [0.0, -0.0, 1e-300, 5e-324, 90.0, -90.0, 90.000001, MAX_METRES, -MAX_METRES,
         MAX_METRES * (1 + 1e-15), 1e21, 1e61, 1e300, -1e300, 1.7976931348623157e308]
any_float = st.one_of(st.floats(), st.sampled_from(EDGES + [float("nan"), float("inf")]))
metres = st.one_of(st.floats(-MAX_METRES, MAX_METRES),
                   st.sampled_from([0.0, 1e-300, 5e-324, MAX_METRES, -MAX_METRES, 920.0]))
lats = st.one_of(st.floats(-90.0, 90.0), st.sampled_from([90.0, -90.0, 0.0]))
lons = st.one_of(st.floats(-1e300, 1e300), st.sampled_from([180.0, -180.0, 1e300]))
ellipsoids = st.one_of(
    st.sampled_from(["wgs84", "grs80", "sphere"]),
    st.builds(Ellipsoid, st.floats(1.0, MAX_METRES), st.floats(0.0, 0.999999)),
)


@st.composite
def domain_points(draw, name: str):
    n = draw(st.integers(1, 8))
    if name.startswith("geodetic"):
        rows = [[draw(lats), draw(lons), draw(metres)] for _ in range(n)]
    else:
        rows = [[draw(metres) for _ in range(3)] for _ in range(n)]
    return np.array(rows, dtype=np.float64)


@settings(max_examples=300, deadline=None)
@given(st.data())
@pytest.mark.parametrize("name", GLOBAL + LOCAL)
def test_inside_the_domain_every_conversion_is_finite(name, data):
    points = data.draw(domain_points(name))
    origin = (data.draw(lats), data.draw(lons), data.draw(metres))
    ell = data.draw(ellipsoids)
    out = _call(name, points, origin, ell)
    assert out.shape == points.shape
    assert np.isfinite(out).all(), (points, origin, ell, out)


@settings(max_examples=300, deadline=None)
@given(st.data())
@pytest.mark.parametrize("name", GLOBAL + LOCAL)
def test_any_input_is_finite_or_a_value_error_naming_the_argument(name, data):
    n = data.draw(st.integers(1, 4))
    points = np.array([[data.draw(any_float) for _ in range(3)] for _ in range(n)])
    origin = tuple(data.draw(any_float) for _ in range(3))
    a, f = data.draw(any_float), data.draw(any_float)
    try:
        out = _call(name, points, origin, Ellipsoid(a, f))
    except ValueError as exc:
        assert str(exc).split(":")[0] in {_arg(name), "lat0", "lon0", "h0", "Ellipsoid.a",
                                          "Ellipsoid.f"}, exc
    else:
        assert np.isfinite(out).all(), (points, origin, a, f, out)


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_map_projection_any_input_is_finite_or_a_value_error(data):
    pts = np.array([[data.draw(any_float), data.draw(any_float)]])
    lat0, lon0 = data.draw(any_float), data.draw(any_float)
    for fn, arg in ((geodesy.map_project, "latlon"), (geodesy.map_reproject, "xy")):
        try:
            out = fn(pts, lat0, lon0)
        except ValueError as exc:
            assert str(exc).split(":")[0] in {arg, "lat0", "lon0"}, exc
        else:
            assert np.isfinite(out).all(), (fn, pts, lat0, lon0, out)


@settings(max_examples=200, deadline=None)
@given(st.tuples(metres, metres), lats, lons)
def test_map_reproject_inside_the_domain_is_finite(xy, lat0, lon0):
    assert np.isfinite(geodesy.map_reproject(list(xy), lat0, lon0)).all()


@pytest.mark.parametrize("name", ["enu_to_geodetic", "ned_to_geodetic", "enu_to_ecef"])
def test_the_reported_nan_cases_raise(name):
    # these returned a NaN height: a 1e61 m offset, a 1e300 m origin height
    with pytest.raises(ValueError, match=r"^(enu|ned): row 0: (ENU|NED) coordinate beyond 1e\+?20 m"):
        getattr(geodesy, name)([0.0, 0.0, 1e61], 13.0, 77.5, 920.0)
    with pytest.raises(ValueError, match=r"^h0: 1e\+?300 m is beyond"):
        getattr(geodesy, name)([0.0, 0.0, 1.0], 13.0, 77.5, 1e300)


def test_one_limit_for_every_length():
    lim = MAX_METRES
    over = np.nextafter(lim, np.inf)
    for name in GLOBAL + LOCAL:
        good = np.array([[0.0, 0.0, lim]])
        assert np.isfinite(_call(name, good, (13.0, 77.5, -lim), "wgs84")).all()
        with pytest.raises(ValueError, match=rf"^{_arg(name)}: row 0: .*beyond"):
            _call(name, np.array([[0.0, 0.0, over]]), (13.0, 77.5, 0.0), "wgs84")
    with pytest.raises(ValueError, match="lla: row 0: height"):
        geodesy.geodetic_to_ecef([0.0, 0.0, 1e300])
    with pytest.raises(ValueError, match="xy: row 0: coordinate beyond"):
        geodesy.map_reproject([1e21, 0.0], 0.0, 0.0)
    for a in (0.5, 1e21):
        with pytest.raises(ValueError, match="Ellipsoid.a"):
            Ellipsoid(a, 0.0)


def test_points_just_off_the_equatorial_plane_near_the_centre():
    # (z / a)^2 underflows here: this once gave a NaN height
    p = np.array([[-2.3386083023919773e-63, -2.617983998556888e-282, -1.0484273678982192e-155]])
    lla = geodesy.ecef_to_geodetic(p)
    assert np.isfinite(lla).all() and lla[0, 0] < 0
    on_plane = geodesy.ecef_to_geodetic(p * [1, 1, 0])
    np.testing.assert_allclose(lla[0, 2], on_plane[0, 2], rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", GLOBAL + LOCAL)
def test_an_ellipsoid_too_round_for_vermeille_is_finite(name):
    # a case the property test above found: f = 8.8e-146 just off the centre
    # on the polar axis gave NaN (Vermeille's root underflowed to 0 / 0)
    ell = Ellipsoid(33396367408887.0, float.fromhex("0x1.19f88f6b4517fp-482"))
    tiny = float.fromhex("0x1.03e3c1ca9f332p-136")
    if name.startswith("geodetic"):
        points = np.array([[90.0, 0.0, tiny], [12.5, -63.4, 5e2]])
    else:
        points = np.array([[0.0, 0.0, tiny], [1e3, -2e3, 5e2]])
    out = _call(name, points, (0.0, 0.0, 0.0), ell)
    assert np.isfinite(out).all(), out
    if name == "ecef_to_geodetic":
        sphere = geodesy.ecef_to_geodetic(points, ellipsoid=Ellipsoid(ell.a, 0.0))
        np.testing.assert_allclose(out, sphere, rtol=0, atol=1e-9)
