//! Local tangent frames (ENU, NED) about a geodetic origin.

use super::{ecef_to_geodetic, geodetic_to_ecef, Ellipsoid};

/// A local tangent frame about the origin `(lat0, lon0, h0)` (radians, radians,
/// metres): the origin's ECEF position and the ECEF -> ENU rotation, computed
/// once and reused for every point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    origin: [f64; 3],
    /// Rows: the east, north and up unit vectors in ECEF.
    rot: [[f64; 3]; 3],
    ell: Ellipsoid,
}

impl LocalFrame {
    /// The frame about `(lat0, lon0, h0)` on `ell`.
    pub fn new(lat0: f64, lon0: f64, h0: f64, ell: &Ellipsoid) -> Self {
        let (sp, cp) = lat0.sin_cos();
        let (sl, cl) = lon0.sin_cos();
        LocalFrame {
            origin: geodetic_to_ecef(lat0, lon0, h0, ell),
            rot: [
                [-sl, cl, 0.0],
                [-sp * cl, -sp * sl, cp],
                [cp * cl, cp * sl, sp],
            ],
            ell: *ell,
        }
    }

    /// The origin in ECEF, metres.
    pub fn origin_ecef(&self) -> [f64; 3] {
        self.origin
    }

    /// ECEF (metres) to ENU (metres).
    pub fn ecef_to_enu(&self, ecef: [f64; 3]) -> [f64; 3] {
        let d = [
            ecef[0] - self.origin[0],
            ecef[1] - self.origin[1],
            ecef[2] - self.origin[2],
        ];
        let [e, n, u] = self.rot;
        [
            e[0] * d[0] + e[1] * d[1],
            n[0] * d[0] + n[1] * d[1] + n[2] * d[2],
            u[0] * d[0] + u[1] * d[1] + u[2] * d[2],
        ]
    }

    /// ENU (metres) to ECEF (metres).
    pub fn enu_to_ecef(&self, enu: [f64; 3]) -> [f64; 3] {
        let [e, n, u] = self.rot;
        [
            self.origin[0] + (e[0] * enu[0] + n[0] * enu[1] + u[0] * enu[2]),
            self.origin[1] + (e[1] * enu[0] + n[1] * enu[1] + u[1] * enu[2]),
            self.origin[2] + (n[2] * enu[1] + u[2] * enu[2]),
        ]
    }

    /// Geodetic `[lat, lon, h]` (radians, metres) to ENU (metres).
    pub fn geodetic_to_enu(&self, lla: [f64; 3]) -> [f64; 3] {
        self.ecef_to_enu(geodetic_to_ecef(lla[0], lla[1], lla[2], &self.ell))
    }

    /// ENU (metres) to geodetic `[lat, lon, h]` (radians, metres).
    pub fn enu_to_geodetic(&self, enu: [f64; 3]) -> [f64; 3] {
        let [x, y, z] = self.enu_to_ecef(enu);
        ecef_to_geodetic(x, y, z, &self.ell)
    }
}

/// `[north, east, down]` to `[east, north, up]` (and back: the map is its own inverse).
pub fn ned_to_enu(ned: [f64; 3]) -> [f64; 3] {
    [ned[1], ned[0], -ned[2]]
}

/// `[east, north, up]` to `[north, east, down]`.
pub fn enu_to_ned(enu: [f64; 3]) -> [f64; 3] {
    [enu[1], enu[0], -enu[2]]
}

/// ECEF (metres) to ENU (metres) about `(lat0, lon0, h0)` (radians, metres).
pub fn ecef_to_enu(ecef: [f64; 3], lat0: f64, lon0: f64, h0: f64, ell: &Ellipsoid) -> [f64; 3] {
    LocalFrame::new(lat0, lon0, h0, ell).ecef_to_enu(ecef)
}

/// ENU (metres) about `(lat0, lon0, h0)` to ECEF (metres).
pub fn enu_to_ecef(enu: [f64; 3], lat0: f64, lon0: f64, h0: f64, ell: &Ellipsoid) -> [f64; 3] {
    LocalFrame::new(lat0, lon0, h0, ell).enu_to_ecef(enu)
}

/// ENU (metres) about `(lat0, lon0, h0)` to geodetic `[lat, lon, h]` (radians, metres).
pub fn enu_to_geodetic(
    enu: [f64; 3],
    lat0: f64,
    lon0: f64,
    h0: f64,
    ell: &Ellipsoid,
) -> [f64; 3] {
    LocalFrame::new(lat0, lon0, h0, ell).enu_to_geodetic(enu)
}

/// Geodetic `[lat, lon, h]` (radians, metres) to ENU (metres) about `(lat0, lon0, h0)`.
pub fn geodetic_to_enu(
    lla: [f64; 3],
    lat0: f64,
    lon0: f64,
    h0: f64,
    ell: &Ellipsoid,
) -> [f64; 3] {
    LocalFrame::new(lat0, lon0, h0, ell).geodetic_to_enu(lla)
}

/// ECEF (metres) to NED (metres) about `(lat0, lon0, h0)`.
pub fn ecef_to_ned(ecef: [f64; 3], lat0: f64, lon0: f64, h0: f64, ell: &Ellipsoid) -> [f64; 3] {
    enu_to_ned(ecef_to_enu(ecef, lat0, lon0, h0, ell))
}

/// NED (metres) about `(lat0, lon0, h0)` to ECEF (metres).
pub fn ned_to_ecef(ned: [f64; 3], lat0: f64, lon0: f64, h0: f64, ell: &Ellipsoid) -> [f64; 3] {
    enu_to_ecef(ned_to_enu(ned), lat0, lon0, h0, ell)
}

/// NED (metres) about `(lat0, lon0, h0)` to geodetic `[lat, lon, h]` (radians, metres).
pub fn ned_to_geodetic(
    ned: [f64; 3],
    lat0: f64,
    lon0: f64,
    h0: f64,
    ell: &Ellipsoid,
) -> [f64; 3] {
    enu_to_geodetic(ned_to_enu(ned), lat0, lon0, h0, ell)
}

/// Geodetic `[lat, lon, h]` (radians, metres) to NED (metres) about `(lat0, lon0, h0)`.
pub fn geodetic_to_ned(
    lla: [f64; 3],
    lat0: f64,
    lon0: f64,
    h0: f64,
    ell: &Ellipsoid,
) -> [f64; 3] {
    enu_to_ned(geodetic_to_enu(lla, lat0, lon0, h0, ell))
}
