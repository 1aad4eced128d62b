//! Unit tests of the geodesy core.

use approx::assert_abs_diff_eq;

use super::batch::{map_project, map_reproject};
use super::ecef::vermeille_height;
use super::*;
use crate::error::Error;
use crate::rng::Rng;

const WGS84: Ellipsoid = Ellipsoid::WGS84;

fn dms(d: f64, m: f64, s: f64) -> f64 {
    (d + m / 60.0 + s / 3600.0).to_radians()
}

/// Wraps a longitude difference to (-pi, pi].
fn dlon(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(2.0 * std::f64::consts::PI);
    if d > std::f64::consts::PI {
        d - 2.0 * std::f64::consts::PI
    } else {
        d
    }
}

#[test]
fn epsg_guidance_note_7_2_worked_example() {
    // EPSG Guidance Note 7-2, geographic/geocentric conversions (method 9602):
    // 53 48 33.820 N, 2 07 46.380 E, h = 73.0 m on WGS 84
    // is X = 3771793.968 m, Y = 140253.342 m, Z = 5124304.349 m.
    let (lat, lon) = (dms(53.0, 48.0, 33.820), dms(2.0, 7.0, 46.380));
    let [x, y, z] = geodetic_to_ecef(lat, lon, 73.0, &WGS84);
    assert_abs_diff_eq!(x, 3_771_793.968, epsilon = 1e-3);
    assert_abs_diff_eq!(y, 140_253.342, epsilon = 1e-3);
    assert_abs_diff_eq!(z, 5_124_304.349, epsilon = 1e-3);
    let [lat2, lon2, h2] = ecef_to_geodetic(3_771_793.968, 140_253.342, 5_124_304.349, &WGS84);
    // 1 mm of ECEF rounding in the published values is 1.6e-10 rad.
    assert_abs_diff_eq!(lat2, lat, epsilon = 2e-10);
    assert_abs_diff_eq!(lon2, lon, epsilon = 2e-10);
    assert_abs_diff_eq!(h2, 73.0, epsilon = 1e-3);
}

#[test]
fn axis_points_are_exact() {
    let (a, b) = (WGS84.a, WGS84.b());
    let cases = [
        ([0.0f64, 0.0, 0.0], [a, 0.0, 0.0]),
        ([0.0, 90.0, 10.0], [0.0, a + 10.0, 0.0]),
        ([0.0, 180.0, -5.0], [-(a - 5.0), 0.0, 0.0]),
        ([90.0, 0.0, 100.0], [0.0, 0.0, b + 100.0]),
        ([-90.0, 0.0, 0.0], [0.0, 0.0, -b]),
    ];
    for (lla, xyz) in cases {
        let got = geodetic_to_ecef(lla[0].to_radians(), lla[1].to_radians(), lla[2], &WGS84);
        for i in 0..3 {
            assert_abs_diff_eq!(got[i], xyz[i], epsilon = 1e-9);
        }
        let [lat, _, h] = ecef_to_geodetic(xyz[0], xyz[1], xyz[2], &WGS84);
        assert_abs_diff_eq!(lat.to_degrees(), lla[0], epsilon = 1e-12);
        assert_abs_diff_eq!(h, lla[2], epsilon = 1e-9);
    }
}

#[test]
fn round_trip_within_1e_9_m_from_minus_10_km_to_1000_km() {
    let mut rng = Rng::new(42);
    for ell in [WGS84, Ellipsoid::GRS80, Ellipsoid::sphere(6_371_000.0)] {
        for _ in 0..100_000 {
            let lat = rng.uniform_range(-1.0, 1.0).asin();
            let lon = rng.uniform_range(-std::f64::consts::PI, std::f64::consts::PI);
            let h = rng.uniform_range(-1e4, 1e6);
            let [x, y, z] = geodetic_to_ecef(lat, lon, h, &ell);
            let [lat2, lon2, h2] = ecef_to_geodetic(x, y, z, &ell);
            assert!((h2 - h).abs() <= 1e-9, "h {h} at lat {lat}: {h2}");
            assert!((lat2 - lat).abs() <= 1e-12f64.to_radians());
            assert!(dlon(lon2, lon).abs() <= 1e-12f64.to_radians());
        }
    }
}

#[test]
fn stationary_height_is_more_accurate_than_vermeilles_own() {
    // Against the round trip, over the same points: the height formula used
    // here must beat (k + e^2 - 1) / k sqrt(D^2 + Z^2) by a clear margin.
    let mut rng = Rng::new(3);
    let (mut ours, mut theirs) = (0.0f64, 0.0f64);
    for _ in 0..50_000 {
        let lat = rng.uniform_range(-1.5, 1.5);
        let lon = rng.uniform_range(-3.0, 3.0);
        let h = rng.uniform_range(-1e4, 1e5);
        let [x, y, z] = geodetic_to_ecef(lat, lon, h, &WGS84);
        ours = ours.max((ecef_to_geodetic(x, y, z, &WGS84)[2] - h).abs());
        theirs = theirs.max((vermeille_height(x, y, z, &WGS84) - h).abs());
        // Both solve the same problem.
        assert_abs_diff_eq!(vermeille_height(x, y, z, &WGS84), h, epsilon = 1e-7);
    }
    assert!(
        ours < 1e-9 && ours * 2.0 < theirs,
        "ours {ours}, Vermeille's {theirs}"
    );
}

#[test]
fn poles_equator_and_centre_have_no_nan() {
    let b = WGS84.b();
    let [lat, lon, h] = ecef_to_geodetic(0.0, 0.0, 0.0, &WGS84);
    assert_eq!((lat, lon), (std::f64::consts::FRAC_PI_2, 0.0));
    assert_abs_diff_eq!(h, -b, epsilon = 1e-6);
    for z in [b + 1.0, -(b + 1.0), 1e3, -1e3, 1e-9, 5e6] {
        let [lat, _, h] = ecef_to_geodetic(0.0, 0.0, z, &WGS84);
        assert_eq!(lat, std::f64::consts::FRAC_PI_2.copysign(z));
        assert_abs_diff_eq!(h, z.abs() - b, epsilon = 1e-8);
    }
    // Just off the equatorial plane near the centre, where the squares of
    // z / a underflow (this gave NaN once).
    for (x, y, z) in [
        (
            -2.338_608_302_391_977_3e-63,
            -2.6e-282,
            -1.048_427_367_898_219_2e-155,
        ),
        (1e3, 0.0, 1e-150),
        (1e3, 0.0, -1e-160),
        (1e-300, 1e-300, 1e-300),
    ] {
        let [lat, _, h] = ecef_to_geodetic(x, y, z, &WGS84);
        assert!(lat.is_finite() && h.is_finite(), "{x} {y} {z}: {lat} {h}");
        assert_eq!(lat.is_sign_negative(), z < 0.0);
        let [lat0, _, h0] = ecef_to_geodetic(x, y, 0.0, &WGS84);
        assert_abs_diff_eq!(lat.abs(), lat0, epsilon = 1e-15);
        assert_abs_diff_eq!(h, h0, epsilon = 1e-9);
    }
    for rho in [1.0, 1e3, 4e4, 1e5, 6e6, 7e6] {
        let [lat, _, h] = ecef_to_geodetic(rho, 0.0, 0.0, &WGS84);
        assert!(lat.is_finite() && h.is_finite());
        // Back to the same point: the solution is a valid one.
        let [x, y, z] = geodetic_to_ecef(lat, 0.0, h, &WGS84);
        assert_abs_diff_eq!(x, rho, epsilon = 1e-6);
        assert_abs_diff_eq!(y, 0.0, epsilon = 1e-6);
        assert_abs_diff_eq!(z, 0.0, epsilon = 1e-6);
    }
}

#[test]
fn ellipsoids_too_round_for_vermeille_are_their_spheres() {
    // f = 8.8e-146 near the polar axis gave NaN (e^4 q and r^3 underflow to
    // 0 and Vermeille's root to 0 / 0): such ellipsoids are taken as their
    // spheres, and just above the threshold the ellipsoid path agrees with
    // the sphere to its rounding
    let a = 33_396_367_408_887.0;
    let found = (0.0, 0.0, f64::from_bits(0x3770_3e3c_1ca9_f332));
    for f in [
        8.820_769_517_262_45e-146,
        1e-300,
        5e-324,
        1e-60,
        4e-41,
        6e-41,
        1e-30,
    ] {
        for ell in [Ellipsoid { a, f }, Ellipsoid { a: 6_378_137.0, f }] {
            let sphere = Ellipsoid::sphere(ell.a);
            assert_eq!(ell.is_spherical(), ell.e2() < SPHERICAL_E2);
            for (x, y, z) in [
                found,
                (0.0, 0.0, 1e-300),
                (1e-41, 0.0, 1e-41),
                (1e3, -2e3, 5e2),
                (ell.a, 0.0, 0.0),
                (0.3 * ell.a, 0.4 * ell.a, 0.5 * ell.a),
            ] {
                let got = ecef_to_geodetic(x, y, z, &ell);
                let want = ecef_to_geodetic(x, y, z, &sphere);
                assert!(
                    got.iter().all(|v| v.is_finite()),
                    "f {f} a {}: {x} {y} {z}: {got:?}",
                    ell.a
                );
                let r = (x * x + y * y + z * z).sqrt();
                if !ell.is_spherical() && r < 1e3 * ell.e2() * ell.a {
                    // around the evolute an ellipsoid's normals are not a
                    // sphere's, however round it is
                    continue;
                }
                assert_abs_diff_eq!(got[0], want[0], epsilon = 1e-15);
                assert_abs_diff_eq!(got[1], want[1], epsilon = 1e-15);
                assert_abs_diff_eq!(got[2], want[2], epsilon = 1e-15 * ell.a);
            }
        }
    }
}

/// Distance from (rho, z) to the meridian ellipse: a grid search refined by
/// ternary search around the best grid point.
fn distance_to_ellipse(rho: f64, z: f64, ell: &Ellipsoid) -> f64 {
    let dist = |t: f64| (rho - ell.a * t.cos()).hypot(z - ell.b() * t.sin());
    let n = 20_000;
    let step = std::f64::consts::PI / n as f64;
    let mut best = -std::f64::consts::FRAC_PI_2;
    for i in 0..=n {
        let t = -std::f64::consts::FRAC_PI_2 + step * i as f64;
        if dist(t) < dist(best) {
            best = t;
        }
    }
    let (mut lo, mut hi) = (best - step, best + step);
    for _ in 0..200 {
        let (m1, m2) = (lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0);
        if dist(m1) < dist(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    dist(0.5 * (lo + hi)).min(dist(best))
}

#[test]
fn near_the_centre_the_height_is_minus_the_distance_to_the_ellipsoid() {
    // Inside the evolute (within ~43 km of the centre), on the singular disc
    // and deep below the surface: the closed form must still give the nearest
    // point, i.e. h = -distance, and map back onto the input.
    let mut rng = Rng::new(5);
    let mut points = vec![
        [0.0, 0.0, 0.0],
        [30e3, 0.0, 0.0],
        [1e3, 2e3, 0.0],
        [0.0, 0.0, 20e3],
    ];
    for _ in 0..40 {
        let scale = [5e4, 1e6, 6.3e6][rng.below(3)];
        points.push([
            rng.uniform_range(-scale, scale),
            rng.uniform_range(-scale, scale),
            rng.uniform_range(-scale, scale),
        ]);
    }
    for [x, y, z] in points {
        let [lat, lon, h] = ecef_to_geodetic(x, y, z, &WGS84);
        assert!(lat.is_finite() && lon.is_finite() && h.is_finite());
        let rho = x.hypot(y);
        let inside = (rho / WGS84.a).powi(2) + (z / WGS84.b()).powi(2) < 1.0;
        let d = distance_to_ellipse(rho, z, &WGS84);
        assert_abs_diff_eq!(h.abs(), d, epsilon = 1e-3);
        assert_eq!(h < 0.0, inside, "({x}, {y}, {z}) -> h {h}");
        let back = geodetic_to_ecef(lat, lon, h, &WGS84);
        for (got, want) in back.iter().zip([x, y, z]) {
            assert_abs_diff_eq!(*got, want, epsilon = 1e-6);
        }
    }
}

#[test]
fn enu_of_a_point_10_m_north_at_13_deg() {
    let (lat0, lon0, h0) = (13f64.to_radians(), 77.6f64.to_radians(), 900.0);
    let lla = enu_to_geodetic([0.0, 10.0, 0.0], lat0, lon0, h0, &WGS84);
    let enu = geodetic_to_enu(lla, lat0, lon0, h0, &WGS84);
    assert_abs_diff_eq!(enu[0], 0.0, epsilon = 1e-9);
    assert_abs_diff_eq!(enu[1], 10.0, epsilon = 1e-9);
    assert_abs_diff_eq!(enu[2], 0.0, epsilon = 1e-9);
    let ned = geodetic_to_ned(lla, lat0, lon0, h0, &WGS84);
    assert_abs_diff_eq!(ned[0], 10.0, epsilon = 1e-9);
    // PX4's sphere is larger than the meridian radius of curvature at 13 deg,
    // M = a (1 - e^2) / (1 - e^2 sin^2)^1.5, so it puts the fix
    // 10 (R / (M + h0) - 1) m further north: about 5 cm.
    let e2 = WGS84.e2();
    let m = WGS84.a * (1.0 - e2) / (1.0 - e2 * lat0.sin().powi(2)).powf(1.5);
    let [x, y] = MapProjection::new(lat0, lon0).project(lla[0], lla[1]);
    assert_abs_diff_eq!(
        x - 10.0,
        10.0 * (PX4_EARTH_RADIUS / (m + h0) - 1.0),
        epsilon = 1e-6
    );
    assert!((0.04..0.06).contains(&(x - 10.0)), "{x}");
    assert_abs_diff_eq!(y, 0.0, epsilon = 1e-9);
}

#[test]
fn enu_and_ned_round_trip() {
    let mut rng = Rng::new(11);
    for _ in 0..10_000 {
        let (lat0, lon0, h0) = (
            rng.uniform_range(-1.5, 1.5),
            rng.uniform_range(-3.0, 3.0),
            rng.uniform_range(-100.0, 3000.0),
        );
        let frame = LocalFrame::new(lat0, lon0, h0, &WGS84);
        let enu = [
            rng.uniform_range(-1e4, 1e4),
            rng.uniform_range(-1e4, 1e4),
            rng.uniform_range(-1e3, 1e3),
        ];
        let back = frame.ecef_to_enu(frame.enu_to_ecef(enu));
        for i in 0..3 {
            assert_abs_diff_eq!(back[i], enu[i], epsilon = 2e-9);
        }
        let ned = enu_to_ned(enu);
        assert_eq!(ned_to_enu(ned), enu);
        let ecef = ned_to_ecef(ned, lat0, lon0, h0, &WGS84);
        let again = ecef_to_ned(ecef, lat0, lon0, h0, &WGS84);
        for i in 0..3 {
            assert_abs_diff_eq!(again[i], ned[i], epsilon = 2e-9);
        }
    }
}

#[test]
fn map_projection_edge_cases() {
    let proj = MapProjection::new(13f64.to_radians(), 77f64.to_radians());
    assert_eq!(
        proj.project(13f64.to_radians(), 77f64.to_radians()),
        [0.0, 0.0]
    );
    assert_eq!(proj.reproject(0.0, 0.0), proj.reference());
    // Round trip, and distance = R * central angle.
    let mut rng = Rng::new(1);
    for _ in 0..10_000 {
        let lat = rng.uniform_range(-1.5, 1.5);
        let lon = rng.uniform_range(-3.1, 3.1);
        let [x, y] = proj.project(lat, lon);
        let [lat2, lon2] = proj.reproject(x, y);
        assert_abs_diff_eq!(lat2, lat, epsilon = 1e-9);
        assert_abs_diff_eq!(dlon(lon2, lon), 0.0, epsilon = 1e-9);
        let [lat0, lon0] = proj.reference();
        let c = (lat0.sin() * lat.sin() + lat0.cos() * lat.cos() * (lon - lon0).cos())
            .clamp(-1.0, 1.0)
            .acos();
        assert_abs_diff_eq!(x.hypot(y), PX4_EARTH_RADIUS * c, epsilon = 1e-3);
    }
    // Antipode (and next to it): finite, at distance c R.
    for d in [0.0, 1e-12, 1e-9, 1e-6] {
        let (lat, lon) = (-13f64.to_radians() + d, (77f64 - 180.0).to_radians());
        let [x, y] = proj.project(lat, lon);
        let c = std::f64::consts::PI - d;
        assert_abs_diff_eq!(x.hypot(y), c * PX4_EARTH_RADIUS, epsilon = 1e-3);
        if d > 1e-9 {
            let [lat2, lon2] = proj.reproject(x, y);
            assert_abs_diff_eq!(lat2, lat, epsilon = 1e-6);
            assert_abs_diff_eq!(dlon(lon2, lon), 0.0, epsilon = 1e-3);
        }
    }
    // Reference at a pole: north of the north pole is nowhere, everything is south.
    let pole = MapProjection::new(std::f64::consts::FRAC_PI_2, 0.0);
    let [x, _] = pole.project(89f64.to_radians(), 0.0);
    assert_abs_diff_eq!(x, -PX4_EARTH_RADIUS * 1f64.to_radians(), epsilon = 1e-6);
    let [lat, _] = pole.reproject(-1000.0, 0.0);
    assert!(lat < std::f64::consts::FRAC_PI_2 && lat.is_finite());
    for xy in [[1e7, 0.0], [-3e7, 1e7], [0.0, 2.1e7]] {
        let [lat, lon] = pole.reproject(xy[0], xy[1]);
        assert!(lat.is_finite() && (-std::f64::consts::PI..=std::f64::consts::PI).contains(&lon));
    }
}

#[test]
fn batch_validates_and_matches_the_scalar_functions() {
    let conv =
        Conversion::new(Transform::GeodeticToEcef, None, &WGS84, AngleUnit::Degrees).unwrap();
    let err = conv
        .apply("lla", &[[10.0, 0.0, 0.0], [90.5, 0.0, 0.0]], None)
        .unwrap_err();
    assert!(
        matches!(&err, Error::InvalidArgument { name, .. } if name == "lla"),
        "{err}"
    );
    assert!(err.to_string().contains("row 1"));
    let err = conv
        .apply("lla", &[[10.0, f64::NAN, 0.0]], None)
        .unwrap_err();
    assert_eq!(
        err,
        Error::NonFinite {
            name: "lla".into(),
            index: 1
        }
    );
    assert!(Conversion::new(Transform::EcefToEnu, None, &WGS84, AngleUnit::Degrees).is_err());
    assert!(Conversion::new(
        Transform::EcefToEnu,
        Some([91.0, 0.0, 0.0]),
        &WGS84,
        AngleUnit::Degrees
    )
    .is_err());
    assert!(Conversion::new(
        Transform::EcefToGeodetic,
        None,
        &Ellipsoid { a: -1.0, f: 0.0 },
        AngleUnit::Degrees
    )
    .is_err());
    assert!(Transform::from_name("ecef_to_lla").is_err());
    assert!(map_project("latlon", &[[95.0, 0.0]], 0.0, 0.0, AngleUnit::Degrees, None).is_err());
    assert!(map_reproject(
        "xy",
        &[[f64::INFINITY, 0.0]],
        0.0,
        0.0,
        AngleUnit::Degrees,
        None
    )
    .is_err());

    // Mixed points (some near the centre, handled off the fast path) in every
    // position of the four-point groups, serial and threaded.
    let mut rng = Rng::new(9);
    let input: Vec<[f64; 3]> = (0..70_001)
        .map(|i| {
            let s = if i % 7 == 3 { 3e4 } else { 7e6 };
            [
                rng.uniform_range(-s, s),
                rng.uniform_range(-s, s),
                rng.uniform_range(-s, s),
            ]
        })
        .collect();
    let conv =
        Conversion::new(Transform::EcefToGeodetic, None, &WGS84, AngleUnit::Radians).unwrap();
    let serial = conv.apply("ecef", &input, Some(1)).unwrap();
    let threaded = conv.apply("ecef", &input, Some(3)).unwrap();
    assert_eq!(serial, threaded);
    // Checked in the same pass as the conversion: the error still names the
    // first bad entry, wherever it is and however many threads run.
    for (row, col, value) in [
        (0, 2, f64::NAN),
        (69_999, 0, f64::INFINITY),
        (70_000, 1, 1e21),
    ] {
        let mut bad = input.clone();
        bad[row][col] = value;
        for threads in [Some(1), Some(3)] {
            let err = conv.apply("ecef", &bad, threads).unwrap_err();
            if value.is_finite() {
                assert!(err.to_string().contains(&format!("row {row}")), "{err}");
            } else {
                let index = 3 * row + col;
                assert_eq!(
                    err,
                    Error::NonFinite {
                        name: "ecef".into(),
                        index
                    }
                );
            }
        }
    }
    for (p, g) in input.iter().zip(&serial) {
        assert_eq!(*g, ecef_to_geodetic(p[0], p[1], p[2], &WGS84));
    }
}

/// Values of every magnitude from 1e-300 up to `hi`, both signs, and zero.
fn any_magnitude(rng: &mut Rng, hi: f64) -> f64 {
    let exp = rng.uniform_range(-300.0, hi.log10());
    let v = match rng.below(8) {
        0 => 0.0,
        1 => hi,
        _ => 10f64.powf(exp).min(hi),
    };
    if rng.below(2) == 0 {
        v
    } else {
        -v
    }
}

#[test]
fn one_domain_rule_for_every_conversion() {
    // Within the domain (finite, |lat| <= 90 deg, every length <= MAX_METRES,
    // a >= 1 m) no conversion returns NaN or infinity ...
    let mut rng = Rng::new(11);
    let ellipsoids = [
        WGS84,
        Ellipsoid::sphere(6_371_000.0),
        Ellipsoid { a: 1.0, f: 0.5 },
        Ellipsoid {
            a: MAX_METRES,
            f: 0.99,
        },
    ];
    for ell in ellipsoids {
        for (name, t) in Transform::ALL {
            let origin = t.needs_origin().then(|| {
                [
                    rng.uniform_range(-90.0, 90.0),
                    any_magnitude(&mut rng, 1e300),
                    any_magnitude(&mut rng, MAX_METRES),
                ]
            });
            let conv = Conversion::new(t, origin, &ell, AngleUnit::Degrees).unwrap();
            let input: Vec<[f64; 3]> = (0..2000)
                .map(|_| {
                    if name.starts_with("geodetic") {
                        [
                            rng.uniform_range(-90.0, 90.0),
                            any_magnitude(&mut rng, 1e300),
                            any_magnitude(&mut rng, MAX_METRES),
                        ]
                    } else {
                        [0; 3].map(|_| any_magnitude(&mut rng, MAX_METRES))
                    }
                })
                .collect();
            let out = conv.apply("p", &input, Some(1)).unwrap();
            for (p, o) in input.iter().zip(&out) {
                assert!(
                    o.iter().all(|v| v.is_finite()),
                    "{name} {ell:?} {origin:?}: {p:?} -> {o:?}"
                );
            }
            // ... and one step beyond any bound is an error naming the argument.
            let mut bad = input.clone();
            let col = if name.starts_with("geodetic") { 2 } else { 1 };
            bad[1234][col] = -1.000_001 * MAX_METRES;
            let err = conv.apply("p", &bad, Some(1)).unwrap_err();
            assert!(err.to_string().starts_with("p: row 1234:"), "{name}: {err}");
        }
    }
    // The origin's height and the ellipsoid are held to the same rule.
    let beyond = 1.000_001 * MAX_METRES;
    let err = Conversion::new(
        Transform::EnuToGeodetic,
        Some([13.0, 77.5, beyond]),
        &WGS84,
        AngleUnit::Degrees,
    )
    .unwrap_err();
    assert!(err.to_string().starts_with("h0:"), "{err}");
    for a in [0.5, beyond] {
        assert!(Ellipsoid { a, f: 0.0 }.validate().is_err());
    }
    assert!(map_reproject("xy", &[[0.0, beyond]], 0.0, 0.0, AngleUnit::Degrees, None).is_err());
    let xy = [[MAX_METRES, -MAX_METRES], [1e-300, 0.0]];
    let ll = map_reproject("xy", &xy, 13.0, 77.5, AngleUnit::Degrees, None).unwrap();
    assert!(ll.as_flattened().iter().all(|v| v.is_finite()));
}

#[test]
fn the_reported_nan_cases_are_now_errors() {
    // ENU 1e61 m up, and a 1e300 m origin height, used to give a NaN height.
    for (enu, h0) in [([0.0, 0.0, 1e61], 920.0), ([0.0, 0.0, 1.0], 1e300)] {
        for t in [Transform::EnuToGeodetic, Transform::NedToGeodetic] {
            let conv = Conversion::new(t, Some([13.0, 77.5, h0]), &WGS84, AngleUnit::Degrees);
            let res = conv.and_then(|c| c.apply("enu", &[enu], None));
            assert!(res.is_err(), "{t:?} {enu:?} {h0}: {res:?}");
        }
    }
}
