//! Slice-level (vectorised) conversions with input validation, used by the
//! Python binding. Every entry point returns [`Result`] and never panics, and
//! all of them apply the one domain rule of the module docs of
//! [`crate::geodesy`]: finite values, latitudes within [-90, 90] deg, lengths
//! within [`MAX_METRES`].

use std::f64::consts::FRAC_PI_2;

use super::ecef::{outside_evolute, sphere_to_geodetic};
use super::kernels::Lanes;
use super::{ecef_to_geodetic, geodetic_to_ecef, Ellipsoid, LocalFrame, MapProjection, MAX_METRES};
use super::{enu_to_ned, ned_to_enu};
use crate::error::{Error, Result};

/// Points per step of the batch loops: eight AVX2 (four AVX-512) vectors'
/// worth, so that independent chains of divisions and square roots overlap
/// (measured: 4 lanes 90 ns/point, 8: 65, 16: 46, 32: 42, 64: 42 with AVX2).
const LANES: usize = 32;

/// Below this many points a conversion runs on the calling thread only.
const PARALLEL_MIN_POINTS: usize = 65_536;

/// The unit of the angles (latitudes, longitudes) in and out of a batch call.
/// Metres are always metres.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AngleUnit {
    /// Radians.
    Radians,
    /// Degrees.
    Degrees,
}

impl AngleUnit {
    fn unit_to_rad(self, value: f64) -> f64 {
        match self {
            AngleUnit::Radians => value,
            AngleUnit::Degrees => value.to_radians(),
        }
    }

    fn rad_to_unit(self, value: f64) -> f64 {
        match self {
            AngleUnit::Radians => value,
            AngleUnit::Degrees => value.to_degrees(),
        }
    }

    /// A right angle in this unit.
    fn quarter_turn(self) -> f64 {
        match self {
            AngleUnit::Radians => FRAC_PI_2,
            AngleUnit::Degrees => 90.0,
        }
    }

    fn symbol(self) -> &'static str {
        match self {
            AngleUnit::Radians => "rad",
            AngleUnit::Degrees => "deg",
        }
    }
}

/// Which conversion a [`Conversion`] applies to each `[f64; 3]` point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transform {
    /// `[lat, lon, h]` -> ECEF.
    GeodeticToEcef,
    /// ECEF -> `[lat, lon, h]`.
    EcefToGeodetic,
    /// ECEF -> ENU about the origin.
    EcefToEnu,
    /// ENU about the origin -> ECEF.
    EnuToEcef,
    /// ECEF -> NED about the origin.
    EcefToNed,
    /// NED about the origin -> ECEF.
    NedToEcef,
    /// ENU about the origin -> `[lat, lon, h]`.
    EnuToGeodetic,
    /// `[lat, lon, h]` -> ENU about the origin.
    GeodeticToEnu,
    /// NED about the origin -> `[lat, lon, h]`.
    NedToGeodetic,
    /// `[lat, lon, h]` -> NED about the origin.
    GeodeticToNed,
}

impl Transform {
    /// All transforms, with their names as used by the Python layer.
    pub const ALL: [(&'static str, Transform); 10] = [
        ("geodetic_to_ecef", Transform::GeodeticToEcef),
        ("ecef_to_geodetic", Transform::EcefToGeodetic),
        ("ecef_to_enu", Transform::EcefToEnu),
        ("enu_to_ecef", Transform::EnuToEcef),
        ("ecef_to_ned", Transform::EcefToNed),
        ("ned_to_ecef", Transform::NedToEcef),
        ("enu_to_geodetic", Transform::EnuToGeodetic),
        ("geodetic_to_enu", Transform::GeodeticToEnu),
        ("ned_to_geodetic", Transform::NedToGeodetic),
        ("geodetic_to_ned", Transform::GeodeticToNed),
    ];

    /// Looks a transform up by its name (`"enu_to_geodetic"`, ...).
    pub fn from_name(name: &str) -> Result<Transform> {
        Transform::ALL
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
            .ok_or_else(|| {
                let names: Vec<&str> = Transform::ALL.iter().map(|(n, _)| *n).collect();
                Error::invalid(
                    "transform",
                    format!("unknown conversion {name:?}, expected one of {names:?}"),
                )
            })
    }

    /// Whether the transform is about a local origin.
    pub fn needs_origin(self) -> bool {
        !matches!(self, Transform::GeodeticToEcef | Transform::EcefToGeodetic)
    }

    fn input_is_geodetic(self) -> bool {
        matches!(
            self,
            Transform::GeodeticToEcef | Transform::GeodeticToEnu | Transform::GeodeticToNed
        )
    }

    /// The frame of a non-geodetic input, for error messages.
    fn input_frame(self) -> &'static str {
        match self {
            Transform::EcefToGeodetic | Transform::EcefToEnu | Transform::EcefToNed => "ECEF",
            Transform::EnuToEcef | Transform::EnuToGeodetic => "ENU",
            Transform::NedToEcef | Transform::NedToGeodetic => "NED",
            Transform::GeodeticToEcef | Transform::GeodeticToEnu | Transform::GeodeticToNed => {
                "geodetic"
            }
        }
    }
}

/// A validated conversion: the transform, the ellipsoid, the angle unit and,
/// for the local frames, the origin's frame computed once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conversion {
    transform: Transform,
    ell: Ellipsoid,
    unit: AngleUnit,
    frame: Option<LocalFrame>,
}

impl Conversion {
    /// Builds a conversion. `origin` is `(lat0, lon0, h0)` in `unit` and metres;
    /// it is required for the local-frame transforms and must be `None` for the
    /// others.
    pub fn new(
        transform: Transform,
        origin: Option<[f64; 3]>,
        ell: &Ellipsoid,
        unit: AngleUnit,
    ) -> Result<Conversion> {
        ell.validate()?;
        let frame = match (transform.needs_origin(), origin) {
            (true, Some([lat0, lon0, h0])) => {
                check_scalar("lat0", lat0)?;
                check_scalar("lon0", lon0)?;
                check_scalar("h0", h0)?;
                check_latitude("lat0", lat0, unit)?;
                check_metres("h0", h0)?;
                Some(LocalFrame::new(
                    unit.unit_to_rad(lat0),
                    unit.unit_to_rad(lon0),
                    h0,
                    ell,
                ))
            }
            (true, None) => {
                return Err(Error::invalid(
                    "origin",
                    "this conversion needs an origin (lat0, lon0, h0)",
                ))
            }
            (false, Some(_)) => {
                return Err(Error::invalid("origin", "this conversion takes no origin"))
            }
            (false, None) => None,
        };
        Ok(Conversion {
            transform,
            ell: *ell,
            unit,
            frame,
        })
    }

    /// Converts one point (no validation).
    pub fn point(&self, p: [f64; 3]) -> [f64; 3] {
        let unit = self.unit;
        let ell = &self.ell;
        let geodetic_in = |p: [f64; 3]| [unit.unit_to_rad(p[0]), unit.unit_to_rad(p[1]), p[2]];
        let geodetic_out = |g: [f64; 3]| [unit.rad_to_unit(g[0]), unit.rad_to_unit(g[1]), g[2]];
        match (self.transform, &self.frame) {
            (Transform::GeodeticToEcef, _) => {
                let [lat, lon, h] = geodetic_in(p);
                geodetic_to_ecef(lat, lon, h, ell)
            }
            (Transform::EcefToGeodetic, _) => geodetic_out(ecef_to_geodetic(p[0], p[1], p[2], ell)),
            (Transform::EcefToEnu, Some(f)) => f.ecef_to_enu(p),
            (Transform::EnuToEcef, Some(f)) => f.enu_to_ecef(p),
            (Transform::EcefToNed, Some(f)) => enu_to_ned(f.ecef_to_enu(p)),
            (Transform::NedToEcef, Some(f)) => f.enu_to_ecef(ned_to_enu(p)),
            (Transform::EnuToGeodetic, Some(f)) => geodetic_out(f.enu_to_geodetic(p)),
            (Transform::GeodeticToEnu, Some(f)) => f.geodetic_to_enu(geodetic_in(p)),
            (Transform::NedToGeodetic, Some(f)) => geodetic_out(f.enu_to_geodetic(ned_to_enu(p))),
            (Transform::GeodeticToNed, Some(f)) => enu_to_ned(f.geodetic_to_enu(geodetic_in(p))),
            // `new` guarantees a frame for the local transforms.
            (_, None) => [f64::NAN; 3],
        }
    }

    /// Checks the input points: every value finite, latitudes within
    /// [-90, 90] deg and heights within [`MAX_METRES`] for geodetic input,
    /// every coordinate within [`MAX_METRES`] for the others. `name` is the
    /// argument's name for the error message.
    pub fn check(&self, name: &str, input: &[[f64; 3]]) -> Result<()> {
        // One branch-free pass for the common case of valid input (NaN fails
        // every comparison); the precise error is looked for only on failure.
        let geodetic = self.transform.input_is_geodetic();
        let all_ok = if geodetic {
            let limit = self.unit.quarter_turn();
            input.iter().fold(true, |ok, p| {
                ok & (p[0].abs() <= limit) & p[1].is_finite() & (p[2].abs() <= MAX_METRES)
            })
        } else {
            input
                .as_flattened()
                .iter()
                .fold(true, |ok, v| ok & (v.abs() <= MAX_METRES))
        };
        if all_ok {
            return Ok(());
        }
        for (row, p) in input.iter().enumerate() {
            if let Some(col) = p.iter().position(|v| !v.is_finite()) {
                return Err(Error::NonFinite {
                    name: name.to_string(),
                    index: 3 * row + col,
                });
            }
            if geodetic {
                check_latitude_row(name, row, p[0], self.unit)?;
                if p[2].abs() > MAX_METRES {
                    return Err(Error::invalid(
                        name,
                        format!("row {row}: height {:e} m beyond +-{MAX_METRES:e} m", p[2]),
                    ));
                }
            } else if p.iter().any(|v| v.abs() > MAX_METRES) {
                return Err(Error::invalid(
                    name,
                    format!(
                        "row {row}: {} coordinate beyond {MAX_METRES:e} m: {p:?}",
                        self.transform.input_frame()
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Converts `input` into `out` (same length), using up to `threads` threads
    /// (`None`: the machine's parallelism, at most 8) for large inputs. No
    /// validation beyond the lengths: call [`Conversion::check`] first.
    pub fn run(
        &self,
        input: &[[f64; 3]],
        out: &mut [[f64; 3]],
        threads: Option<usize>,
    ) -> Result<()> {
        if input.len() != out.len() {
            return Err(Error::shape(
                "out",
                format!("({}, 3)", input.len()),
                format!("({}, 3)", out.len()),
            ));
        }
        self.convert(input, out, threads);
        Ok(())
    }

    /// Whether the conversion checks its input in the same pass (see
    /// [`Kernel::valid`]) instead of in [`Conversion::check`] beforehand.
    fn validates_in_pass(&self) -> bool {
        matches!(
            self.transform,
            Transform::EcefToGeodetic | Transform::EnuToGeodetic | Transform::NedToGeodetic
        )
    }

    /// The conversion proper; for the transforms of
    /// [`Conversion::validates_in_pass`], returns whether the input was valid.
    fn convert(&self, input: &[[f64; 3]], out: &mut [[f64; 3]], threads: Option<usize>) -> bool {
        let unit_per_rad = self.unit.rad_to_unit(1.0);
        let a = self.ell.a;
        // The same bound as `check` (whose input is never geodetic here):
        // NaN fails the comparison.
        let limit = MAX_METRES;
        match (self.transform, self.frame) {
            (Transform::EcefToGeodetic, _) if self.ell.is_spherical() => par_map(
                input,
                out,
                threads,
                &Sphere {
                    to_ecef: FromEcef,
                    a,
                    unit_per_rad,
                    limit,
                },
            ),
            (Transform::EcefToGeodetic, _) => par_map(
                input,
                out,
                threads,
                &ToGeodetic {
                    to_ecef: FromEcef,
                    ell: self.ell,
                    unit_per_rad,
                    limit,
                },
            ),
            (Transform::EnuToGeodetic, Some(frame)) => par_map(
                input,
                out,
                threads,
                &ToGeodetic {
                    to_ecef: FromEnu(frame),
                    ell: self.ell,
                    unit_per_rad,
                    limit,
                },
            ),
            (Transform::NedToGeodetic, Some(frame)) => par_map(
                input,
                out,
                threads,
                &ToGeodetic {
                    to_ecef: FromNed(frame),
                    ell: self.ell,
                    unit_per_rad,
                    limit,
                },
            ),
            _ => par_map(input, out, threads, &Pointwise(|p| self.point(p))),
        }
    }

    /// [`Conversion::check`] then [`Conversion::run`] into a new vector.
    pub fn apply(
        &self,
        name: &str,
        input: &[[f64; 3]],
        threads: Option<usize>,
    ) -> Result<Vec<[f64; 3]>> {
        if !self.validates_in_pass() {
            self.check(name, input)?;
        }
        let mut out = vec![[0.0; 3]; input.len()];
        if !self.convert(input, &mut out, threads) {
            // Some point failed the in-pass check: find it and say which.
            self.check(name, input)?;
            return Err(Error::invalid(name, "invalid input"));
        }
        Ok(out)
    }
}

/// PX4's `map_project` over points `[lat, lon]` (in `unit`) about `(lat0, lon0)`:
/// returns `[north, east]` metres. Validates the reference and every point.
pub fn map_project(
    name: &str,
    latlon: &[[f64; 2]],
    lat0: f64,
    lon0: f64,
    unit: AngleUnit,
    threads: Option<usize>,
) -> Result<Vec<[f64; 2]>> {
    let proj = projection(lat0, lon0, unit)?;
    for (row, p) in latlon.iter().enumerate() {
        if let Some(col) = p.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite {
                name: name.to_string(),
                index: 2 * row + col,
            });
        }
        check_latitude_row(name, row, p[0], unit)?;
    }
    let mut out = vec![[0.0; 2]; latlon.len()];
    let project = |p: [f64; 2]| proj.project(unit.unit_to_rad(p[0]), unit.unit_to_rad(p[1]));
    par_map(latlon, &mut out, threads, &Pointwise(project));
    Ok(out)
}

/// PX4's `map_reproject` over local `[north, east]` metres about `(lat0, lon0)`:
/// returns `[lat, lon]` in `unit`. Validates the reference and every point.
pub fn map_reproject(
    name: &str,
    xy: &[[f64; 2]],
    lat0: f64,
    lon0: f64,
    unit: AngleUnit,
    threads: Option<usize>,
) -> Result<Vec<[f64; 2]>> {
    let proj = projection(lat0, lon0, unit)?;
    if let Some(index) = xy.as_flattened().iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite {
            name: name.to_string(),
            index,
        });
    }
    if let Some((row, p)) = xy
        .iter()
        .enumerate()
        .find(|(_, p)| p.iter().any(|v| v.abs() > MAX_METRES))
    {
        return Err(Error::invalid(
            name,
            format!("row {row}: coordinate beyond {MAX_METRES:e} m: {p:?}"),
        ));
    }
    let mut out = vec![[0.0; 2]; xy.len()];
    let reproject = |p: [f64; 2]| {
        let [lat, lon] = proj.reproject(p[0], p[1]);
        [unit.rad_to_unit(lat), unit.rad_to_unit(lon)]
    };
    par_map(xy, &mut out, threads, &Pointwise(reproject));
    Ok(out)
}

fn projection(lat0: f64, lon0: f64, unit: AngleUnit) -> Result<MapProjection> {
    check_scalar("lat0", lat0)?;
    check_scalar("lon0", lon0)?;
    check_latitude("lat0", lat0, unit)?;
    Ok(MapProjection::new(
        unit.unit_to_rad(lat0),
        unit.unit_to_rad(lon0),
    ))
}

fn check_scalar(name: &str, value: f64) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(Error::invalid(name, format!("must be finite, got {value}")))
    }
}

fn check_metres(name: &str, value: f64) -> Result<()> {
    if value.abs() <= MAX_METRES {
        Ok(())
    } else {
        Err(Error::invalid(
            name,
            format!("{value:e} m is beyond +-{MAX_METRES:e} m"),
        ))
    }
}

fn check_latitude(name: &str, lat: f64, unit: AngleUnit) -> Result<()> {
    let limit = unit.quarter_turn();
    if (-limit..=limit).contains(&lat) {
        Ok(())
    } else {
        Err(Error::invalid(
            name,
            format!(
                "latitude {lat} {} outside [-{limit}, {limit}] {}",
                unit.symbol(),
                unit.symbol()
            ),
        ))
    }
}

fn check_latitude_row(name: &str, row: usize, lat: f64, unit: AngleUnit) -> Result<()> {
    let limit = unit.quarter_turn();
    if (-limit..=limit).contains(&lat) {
        Ok(())
    } else {
        Err(Error::invalid(
            name,
            format!(
                "row {row}: latitude {lat} {} outside [-{limit}, {limit}] {}",
                unit.symbol(),
                unit.symbol()
            ),
        ))
    }
}

/// A per-point conversion for [`par_map`]: `fast` returns the value and
/// whether it is valid; where it is not, `slow` gives it. `fast` is inlined
/// into a loop that takes [`LANES`] points at a time, so it should be branch-free.
trait Kernel<const N: usize, const M: usize>: Sync {
    fn fast(&self, p: [f64; N]) -> ([f64; M], bool);
    fn slow(&self, p: [f64; N]) -> [f64; M];

    /// Whether `p` is acceptable input, checked in the same pass as the
    /// conversion (every point is valid for kernels whose input is checked
    /// beforehand).
    #[inline(always)]
    fn valid(&self, p: &[f64; N]) -> bool {
        let _ = p;
        true
    }

    /// `fast` on [`LANES`] points at once (by default one after the other).
    #[inline(always)]
    fn fast_lanes(&self, p: &[[f64; N]; LANES]) -> ([[f64; M]; LANES], [bool; LANES]) {
        let mut out = [[0.0; M]; LANES];
        let mut ok = [false; LANES];
        for ((o, k), q) in out.iter_mut().zip(ok.iter_mut()).zip(p) {
            (*o, *k) = self.fast(*q);
        }
        (out, ok)
    }
}

/// A closure as a [`Kernel`] with no slow path.
struct Pointwise<F>(F);

impl<const N: usize, const M: usize, F> Kernel<N, M> for Pointwise<F>
where
    F: Fn([f64; N]) -> [f64; M] + Sync,
{
    #[inline(always)]
    fn fast(&self, p: [f64; N]) -> ([f64; M], bool) {
        ((self.0)(p), true)
    }

    fn slow(&self, p: [f64; N]) -> [f64; M] {
        (self.0)(p)
    }
}

/// The first step of the conversions that end in ECEF -> geodetic.
trait ToEcef: Sync {
    fn to_ecef(&self, p: [f64; 3]) -> [f64; 3];
}

struct FromEcef;
struct FromEnu(LocalFrame);
struct FromNed(LocalFrame);

impl ToEcef for FromEcef {
    #[inline(always)]
    fn to_ecef(&self, p: [f64; 3]) -> [f64; 3] {
        p
    }
}

impl ToEcef for FromEnu {
    #[inline(always)]
    fn to_ecef(&self, p: [f64; 3]) -> [f64; 3] {
        self.0.enu_to_ecef(p)
    }
}

impl ToEcef for FromNed {
    #[inline(always)]
    fn to_ecef(&self, p: [f64; 3]) -> [f64; 3] {
        self.0.enu_to_ecef(ned_to_enu(p))
    }
}

/// `to_ecef`, then ECEF -> geodetic on an ellipsoid: the branch-free common
/// case, with the rare points near the centre redone by the general function.
struct ToGeodetic<P> {
    to_ecef: P,
    ell: Ellipsoid,
    unit_per_rad: f64,
    /// Largest accepted `|coordinate|` of the input.
    limit: f64,
}

impl<P: ToEcef> Kernel<3, 3> for ToGeodetic<P> {
    #[inline(always)]
    fn valid(&self, p: &[f64; 3]) -> bool {
        p.iter().fold(true, |ok, v| ok & (v.abs() <= self.limit))
    }

    #[inline(always)]
    fn fast(&self, p: [f64; 3]) -> ([f64; 3], bool) {
        let [x, y, z] = self.to_ecef.to_ecef(p);
        let (g, ok) = outside_evolute(x, y, z, self.ell.a, self.ell.e2());
        (
            [g[0] * self.unit_per_rad, g[1] * self.unit_per_rad, g[2]],
            ok,
        )
    }

    fn slow(&self, p: [f64; 3]) -> [f64; 3] {
        let [x, y, z] = self.to_ecef.to_ecef(p);
        let g = ecef_to_geodetic(x, y, z, &self.ell);
        [g[0] * self.unit_per_rad, g[1] * self.unit_per_rad, g[2]]
    }

    /// The points in the lanes of [`Lanes`] values.
    #[inline(always)]
    fn fast_lanes(&self, p: &[[f64; 3]; LANES]) -> ([[f64; 3]; LANES], [bool; LANES]) {
        let (mut x, mut y, mut z) = ([0.0; LANES], [0.0; LANES], [0.0; LANES]);
        for (((xi, yi), zi), q) in x.iter_mut().zip(y.iter_mut()).zip(z.iter_mut()).zip(p) {
            [*xi, *yi, *zi] = self.to_ecef.to_ecef(*q);
        }
        let ([lat, lon, h], ok) =
            outside_evolute(Lanes(x), Lanes(y), Lanes(z), self.ell.a, self.ell.e2());
        let s = self.unit_per_rad;
        let mut out = [[0.0; 3]; LANES];
        for (((o, la), lo), hi) in out.iter_mut().zip(lat.0).zip(lon.0).zip(h.0) {
            *o = [la * s, lo * s, hi];
        }
        (out, ok)
    }
}

/// `to_ecef`, then ECEF -> geodetic on a sphere.
struct Sphere<P> {
    to_ecef: P,
    a: f64,
    unit_per_rad: f64,
    /// Largest accepted `|coordinate|` of the input.
    limit: f64,
}

impl<P: ToEcef> Kernel<3, 3> for Sphere<P> {
    #[inline(always)]
    fn valid(&self, p: &[f64; 3]) -> bool {
        p.iter().fold(true, |ok, v| ok & (v.abs() <= self.limit))
    }

    #[inline(always)]
    fn fast(&self, p: [f64; 3]) -> ([f64; 3], bool) {
        (self.slow(p), true)
    }

    #[inline(always)]
    fn slow(&self, p: [f64; 3]) -> [f64; 3] {
        let [x, y, z] = self.to_ecef.to_ecef(p);
        let g = sphere_to_geodetic(x, y, z, self.a);
        [g[0] * self.unit_per_rad, g[1] * self.unit_per_rad, g[2]]
    }
}

/// [`map_lanes`], compiled for AVX2 and FMA when the CPU has them (the products of
/// the double-double arithmetic become single instructions and the
/// points can share vector registers).
fn serial_map<const N: usize, const M: usize, K: Kernel<N, M>>(
    input: &[[f64; N]],
    out: &mut [[f64; M]],
    kernel: &K,
) -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::is_x86_feature_detected as has;
        if has!("avx512f") && has!("avx2") && has!("fma") {
            // SAFETY: the CPU supports AVX-512F, AVX2 and FMA, checked just above.
            return unsafe { map_lanes_avx512(input, out, kernel) };
        }
        if has!("avx2") && has!("fma") {
            // SAFETY: the CPU supports AVX2 and FMA, checked just above.
            return unsafe { map_lanes_avx2_fma(input, out, kernel) };
        }
    }
    map_lanes(input, out, kernel)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
fn map_lanes_avx512<const N: usize, const M: usize, K: Kernel<N, M>>(
    input: &[[f64; N]],
    out: &mut [[f64; M]],
    kernel: &K,
) -> bool {
    map_lanes(input, out, kernel)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn map_lanes_avx2_fma<const N: usize, const M: usize, K: Kernel<N, M>>(
    input: &[[f64; N]],
    out: &mut [[f64; M]],
    kernel: &K,
) -> bool {
    map_lanes(input, out, kernel)
}

/// `out[i] = kernel(input[i])`, [`LANES`] points at a time; returns whether
/// every point passed [`Kernel::valid`].
#[inline(always)]
fn map_lanes<const N: usize, const M: usize, K: Kernel<N, M>>(
    input: &[[f64; N]],
    out: &mut [[f64; M]],
    kernel: &K,
) -> bool {
    let mut valid = true;
    let (in_l, in_rest) = input.as_chunks::<LANES>();
    let (out_l, out_rest) = out.as_chunks_mut::<LANES>();
    for (o, p) in out_l.iter_mut().zip(in_l) {
        valid &= p.iter().fold(true, |ok, q| ok & kernel.valid(q));
        let (r, k) = kernel.fast_lanes(p);
        *o = r;
        if !k.iter().all(|&ki| ki) {
            for ((oi, pi), ki) in o.iter_mut().zip(p).zip(k) {
                if !ki {
                    *oi = kernel.slow(*pi);
                }
            }
        }
    }
    for (o, p) in out_rest.iter_mut().zip(in_rest) {
        valid &= kernel.valid(p);
        let (r, k) = kernel.fast(*p);
        *o = if k { r } else { kernel.slow(*p) };
    }
    valid
}

/// `out[i] = kernel(input[i])` (by [`serial_map`]), split over scoped threads
/// for large inputs; returns whether every point passed [`Kernel::valid`].
/// The caller guarantees equal lengths.
fn par_map<const N: usize, const M: usize, K: Kernel<N, M>>(
    input: &[[f64; N]],
    out: &mut [[f64; M]],
    threads: Option<usize>,
    kernel: &K,
) -> bool {
    let threads = threads
        .unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1)
                .min(8)
        })
        .max(1);
    let serial = |inp: &[[f64; N]], outp: &mut [[f64; M]]| serial_map(inp, outp, kernel);
    if threads == 1 || input.len() < PARALLEL_MIN_POINTS {
        return serial(input, out);
    }
    let chunk = input.len().div_ceil(threads);
    // `spawn_scoped` reports a failed thread creation instead of panicking;
    // the chunks it could not hand out run afterwards on this thread.
    let mut failed = Vec::new();
    let mut valid = std::thread::scope(|scope| {
        let mut handles = Vec::new();
        for (i, (inp, outp)) in input.chunks(chunk).zip(out.chunks_mut(chunk)).enumerate() {
            let serial = &serial;
            match std::thread::Builder::new().spawn_scoped(scope, move || serial(inp, outp)) {
                Ok(handle) => handles.push(handle),
                Err(_) => failed.push(i),
            }
        }
        // The kernels cannot panic; were one to, its chunk counts as invalid.
        handles
            .into_iter()
            .fold(true, |ok, h| ok & h.join().unwrap_or(false))
    });
    for i in failed {
        let (lo, hi) = (i * chunk, ((i + 1) * chunk).min(input.len()));
        if let (Some(inp), Some(outp)) = (input.get(lo..hi), out.get_mut(lo..hi)) {
            valid &= serial(inp, outp);
        }
    }
    valid
}
