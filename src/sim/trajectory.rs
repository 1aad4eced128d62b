//! Reference trajectories: the flight patterns the controller tracks.
//!
//! Every pattern starts with the vehicle hovering at its start point for
//! `hold_s` seconds, then flies:
//!
//! * `hover`: stays at (0, 0, altitude).
//! * `circle`: centre (0, 0, altitude), radius `radius`, counter-clockwise
//!   seen from above, starting at (radius, 0); the path speed ramps up
//!   linearly to `speed` over `ramp_s` and is then constant.
//! * `figure8`: the lemniscate of Gerono x = r sin(phi), y = (r/2) sin(2 phi)
//!   (2r wide, r tall) centred at (0, 0, altitude), starting at the centre;
//!   the phase rate ramps like the circle's, its peak path speed is `speed`.
//! * `square`: side `side` centred on (0, 0, altitude), starting at the
//!   south-west corner and flown counter-clockwise: each side is a
//!   minimum-jerk move (peak speed `speed`) followed by a `pause_s` stop.
//! * `random`: manual-style flight: random waypoints in a `area` x `area` m
//!   box around the origin at altitudes in [`alt_min`, `alt_max`], joined by
//!   quintic segments that pass some waypoints without stopping, with random
//!   cruise speeds up to `max_speed`, random pauses and smooth heading
//!   changes.
//!
//! Headings: 0 (facing east) for the shapes; random for `random`. After the
//! last segment of a segmented pattern the vehicle holds the last waypoint.

use nalgebra::Vector3;

use crate::error::{Error, Result};
use crate::rng::Rng;

/// One sample of the reference: what the position controller tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// Position, world ENU, m.
    pub pos: Vector3<f64>,
    /// Velocity (feed-forward), m/s.
    pub vel: Vector3<f64>,
    /// Acceleration (feed-forward), m/s^2.
    pub acc: Vector3<f64>,
    /// Heading, rad from east, counter-clockwise (unwrapped).
    pub yaw: f64,
}

/// The flight patterns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pattern {
    /// Station keeping.
    Hover,
    /// Constant-speed circle.
    Circle,
    /// Square with stops at the corners.
    Square,
    /// Figure of eight.
    Figure8,
    /// Random waypoints, like a manual flight.
    Random,
}

impl Pattern {
    /// All pattern names, in the order of the enum.
    pub const NAMES: [&'static str; 5] = ["hover", "circle", "square", "figure8", "random"];

    /// Parses a pattern name.
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "hover" => Ok(Pattern::Hover),
            "circle" => Ok(Pattern::Circle),
            "square" => Ok(Pattern::Square),
            "figure8" => Ok(Pattern::Figure8),
            "random" => Ok(Pattern::Random),
            _ => Err(Error::invalid(
                "pattern",
                format!("expected one of {:?}, got {name:?}", Pattern::NAMES),
            )),
        }
    }

    /// The name [`Pattern::parse`] accepts.
    pub fn name(self) -> &'static str {
        match self {
            Pattern::Hover => "hover",
            Pattern::Circle => "circle",
            Pattern::Square => "square",
            Pattern::Figure8 => "figure8",
            Pattern::Random => "random",
        }
    }
}

/// Sizes and speeds of the patterns (each pattern reads the ones it needs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatternParams {
    /// Flight altitude of hover, circle, square and figure8, m above the origin.
    pub altitude: f64,
    /// Radius of the circle and half-width of the figure8, m.
    pub radius: f64,
    /// Side of the square, m.
    pub side: f64,
    /// Path speed of circle / figure8 and peak speed of a square side, m/s.
    pub speed: f64,
    /// Time over which circle and figure8 ramp up to speed, s.
    pub ramp_s: f64,
    /// Stop at each square corner, s.
    pub pause_s: f64,
    /// Initial hover at the start point, s.
    pub hold_s: f64,
    /// Side of the square box of the random waypoints, m.
    pub area: f64,
    /// Lowest random-waypoint altitude, m.
    pub alt_min: f64,
    /// Highest random-waypoint altitude, m.
    pub alt_max: f64,
    /// Largest cruise speed of a random leg, m/s.
    pub max_speed: f64,
}

impl Default for PatternParams {
    fn default() -> Self {
        PatternParams {
            altitude: 2.0,
            radius: 2.0,
            side: 4.0,
            speed: 1.0,
            ramp_s: 3.0,
            pause_s: 1.0,
            hold_s: 2.0,
            area: 10.0,
            alt_min: 1.0,
            alt_max: 5.0,
            max_speed: 3.0,
        }
    }
}

impl PatternParams {
    /// Checks every value.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("radius", self.radius),
            ("side", self.side),
            ("speed", self.speed),
            ("area", self.area),
            ("max_speed", self.max_speed),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(
                    name,
                    format!("must be positive and finite, got {v}"),
                ));
            }
        }
        let non_negative = [
            ("ramp_s", self.ramp_s),
            ("pause_s", self.pause_s),
            ("hold_s", self.hold_s),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::invalid(
                    name,
                    format!("must be >= 0 and finite, got {v}"),
                ));
            }
        }
        for (name, v) in [
            ("altitude", self.altitude),
            ("alt_min", self.alt_min),
            ("alt_max", self.alt_max),
        ] {
            if !v.is_finite() {
                return Err(Error::invalid(name, format!("must be finite, got {v}")));
            }
        }
        if self.alt_min > self.alt_max {
            return Err(Error::invalid(
                "alt_min",
                format!(
                    "must not exceed alt_max ({}), got {}",
                    self.alt_max, self.alt_min
                ),
            ));
        }
        Ok(())
    }
}

/// A quintic segment between two states with zero end accelerations.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    t0: f64,
    dur: f64,
    /// Polynomial coefficients in s = (t - t0) / dur: p(s) = sum c_k s^k.
    c: [Vector3<f64>; 6],
    yaw0: f64,
    yaw1: f64,
}

impl Segment {
    fn new(
        t0: f64,
        dur: f64,
        p0: Vector3<f64>,
        v0: Vector3<f64>,
        p1: Vector3<f64>,
        v1: Vector3<f64>,
        yaw: (f64, f64),
    ) -> Self {
        let a = v0 * dur;
        let b = v1 * dur;
        let c = [
            p0,
            a,
            Vector3::zeros(),
            (p1 - p0) * 10.0 - a * 6.0 - b * 4.0,
            (p0 - p1) * 15.0 + a * 8.0 + b * 7.0,
            (p1 - p0) * 6.0 - a * 3.0 - b * 3.0,
        ];
        Segment {
            t0,
            dur,
            c,
            yaw0: yaw.0,
            yaw1: yaw.1,
        }
    }

    fn end(&self) -> f64 {
        self.t0 + self.dur
    }

    fn eval(&self, t: f64) -> Reference {
        let s = ((t - self.t0) / self.dur).clamp(0.0, 1.0);
        let c = &self.c;
        let pos = c[0] + (c[1] + (c[2] + (c[3] + (c[4] + c[5] * s) * s) * s) * s) * s;
        let dp = c[1] + (c[2] * 2.0 + (c[3] * 3.0 + (c[4] * 4.0 + c[5] * 5.0 * s) * s) * s) * s;
        let ddp = c[2] * 2.0 + (c[3] * 6.0 + (c[4] * 12.0 + c[5] * 20.0 * s) * s) * s;
        let smooth = s * s * (3.0 - 2.0 * s);
        Reference {
            pos,
            vel: dp / self.dur,
            acc: ddp / (self.dur * self.dur),
            yaw: self.yaw0 + (self.yaw1 - self.yaw0) * smooth,
        }
    }
}

/// A reference generator: [`Trajectory::eval`] is allocation-free.
#[derive(Debug, Clone)]
pub struct Trajectory {
    pattern: Pattern,
    p: PatternParams,
    segments: Vec<Segment>,
}

/// Duration of a minimum-jerk move of length `d` with peak speed `v`.
fn min_jerk_duration(d: f64, v: f64) -> f64 {
    (1.875 * d / v).max(0.5)
}

impl Trajectory {
    /// Builds the reference of `pattern` for a flight of `duration` seconds;
    /// `rng` draws the waypoints of `random`.
    pub fn new(pattern: Pattern, p: PatternParams, duration: f64, rng: &mut Rng) -> Result<Self> {
        p.validate()?;
        let mut segments = Vec::new();
        match pattern {
            Pattern::Square => {
                let h = 0.5 * p.side;
                let corners = [
                    Vector3::new(-h, -h, p.altitude),
                    Vector3::new(h, -h, p.altitude),
                    Vector3::new(h, h, p.altitude),
                    Vector3::new(-h, h, p.altitude),
                ];
                let dur = min_jerk_duration(p.side, p.speed);
                let mut t = p.hold_s;
                let mut i = 0usize;
                let zero = Vector3::zeros();
                while t < duration {
                    let a = corners[i % 4];
                    let b = corners[(i + 1) % 4];
                    segments.push(Segment::new(t, dur, a, zero, b, zero, (0.0, 0.0)));
                    t += dur;
                    segments.push(Segment::new(
                        t,
                        p.pause_s.max(1e-3),
                        b,
                        zero,
                        b,
                        zero,
                        (0.0, 0.0),
                    ));
                    t += p.pause_s.max(1e-3);
                    i += 1;
                }
            }
            Pattern::Random => segments = random_segments(&p, duration, rng),
            _ => {}
        }
        Ok(Trajectory {
            pattern,
            p,
            segments,
        })
    }

    /// The start point (where the flight begins in hover) and heading.
    pub fn start(&self) -> (Vector3<f64>, f64) {
        let r = self.eval(0.0);
        (r.pos, r.yaw)
    }

    /// The reference at time `t` (s).
    pub fn eval(&self, t: f64) -> Reference {
        let p = &self.p;
        let alt = Vector3::new(0.0, 0.0, p.altitude);
        let still = |pos: Vector3<f64>, yaw: f64| Reference {
            pos,
            vel: Vector3::zeros(),
            acc: Vector3::zeros(),
            yaw,
        };
        match self.pattern {
            Pattern::Hover => still(alt, 0.0),
            Pattern::Circle | Pattern::Figure8 => {
                let r = p.radius;
                let rate = match self.pattern {
                    Pattern::Circle => p.speed / r,
                    _ => p.speed / (r * std::f64::consts::SQRT_2),
                };
                let (phi, dphi, ddphi) = ramped_phase(t - p.hold_s, rate, p.ramp_s);
                let (s, c) = phi.sin_cos();
                if self.pattern == Pattern::Circle {
                    let radial = Vector3::new(c, s, 0.0);
                    let tangent = Vector3::new(-s, c, 0.0);
                    Reference {
                        pos: alt + radial * r,
                        vel: tangent * (r * dphi),
                        acc: tangent * (r * ddphi) - radial * (r * dphi * dphi),
                        yaw: 0.0,
                    }
                } else {
                    let (s2, c2) = (2.0 * phi).sin_cos();
                    Reference {
                        pos: alt + Vector3::new(r * s, 0.5 * r * s2, 0.0),
                        vel: Vector3::new(r * c * dphi, r * c2 * dphi, 0.0),
                        acc: Vector3::new(
                            -r * s * dphi * dphi + r * c * ddphi,
                            -2.0 * r * s2 * dphi * dphi + r * c2 * ddphi,
                            0.0,
                        ),
                        yaw: 0.0,
                    }
                }
            }
            Pattern::Square | Pattern::Random => {
                let (Some(first), Some(last)) = (self.segments.first(), self.segments.last())
                else {
                    return still(alt, 0.0);
                };
                if t <= first.t0 {
                    let r = first.eval(first.t0);
                    return still(r.pos, r.yaw);
                }
                if t >= last.end() {
                    let r = last.eval(last.end());
                    return still(r.pos, r.yaw);
                }
                let i = self
                    .segments
                    .partition_point(|s| s.t0 <= t)
                    .saturating_sub(1);
                match self.segments.get(i) {
                    Some(seg) => seg.eval(t),
                    None => still(alt, 0.0),
                }
            }
        }
    }
}

/// Phase, phase rate and phase acceleration of a motion whose rate ramps
/// linearly from 0 to `rate` (rad/s) over `ramp` seconds starting at t = 0.
fn ramped_phase(t: f64, rate: f64, ramp: f64) -> (f64, f64, f64) {
    if t <= 0.0 {
        (0.0, 0.0, 0.0)
    } else if t < ramp {
        let a = rate / ramp;
        (0.5 * a * t * t, a * t, a)
    } else {
        (rate * (t - 0.5 * ramp), rate, 0.0)
    }
}

fn random_segments(p: &PatternParams, duration: f64, rng: &mut Rng) -> Vec<Segment> {
    let half = 0.5 * p.area;
    let draw_alt = |rng: &mut Rng| {
        if p.alt_max > p.alt_min {
            rng.uniform_range(p.alt_min, p.alt_max)
        } else {
            p.alt_min
        }
    };
    // Waypoints first (with leg speeds and headings), then the velocities
    // with which the path passes through them, then the segments.
    let start = Vector3::new(
        rng.uniform_range(-0.3 * half, 0.3 * half),
        rng.uniform_range(-0.3 * half, 0.3 * half),
        draw_alt(rng),
    );
    let mut points = vec![start];
    let mut speeds = Vec::new();
    let mut yaws = vec![rng.uniform_range(-std::f64::consts::PI, std::f64::consts::PI)];
    let mut pauses = vec![p.hold_s];
    let mut t = p.hold_s;
    let max_leg = (0.6 * p.area).max(1.0);
    while t < duration + 10.0 {
        let last = points.last().copied().unwrap_or(start);
        // A new waypoint a random distance away, kept inside the box.
        let heading = rng.uniform_range(-std::f64::consts::PI, std::f64::consts::PI);
        let dist = rng.uniform_range(0.25, 1.0) * max_leg;
        let mut next = last + Vector3::new(heading.cos(), heading.sin(), 0.0) * dist;
        next.x = next.x.clamp(-half, half);
        next.y = next.y.clamp(-half, half);
        next.z = draw_alt(rng);
        let d = (next - last).norm().max(0.2);
        let v = rng.uniform_range(0.3, 1.0) * p.max_speed;
        let yaw_prev = yaws.last().copied().unwrap_or(0.0);
        let yaw = yaw_prev + rng.uniform_range(-0.5, 0.5) * std::f64::consts::PI;
        let pause = if rng.uniform() < 0.35 {
            rng.uniform_range(0.5, 4.0)
        } else {
            0.0
        };
        t += 1.875 * d / v + pause;
        points.push(next);
        speeds.push(v);
        yaws.push(yaw);
        pauses.push(pause);
    }
    // Pass-through velocity at each interior waypoint without a pause: along
    // the bisector of the legs, a fraction of the slower leg's speed.
    let n = points.len();
    let mut vels = vec![Vector3::zeros(); n];
    for i in 1..n.saturating_sub(1) {
        if pauses.get(i).copied().unwrap_or(0.0) > 0.0 {
            continue;
        }
        let (Some(a), Some(b), Some(c)) = (points.get(i - 1), points.get(i), points.get(i + 1))
        else {
            continue;
        };
        let din = (b - a).try_normalize(1e-9);
        let dout = (c - b).try_normalize(1e-9);
        if let (Some(din), Some(dout)) = (din, dout) {
            let cosang = din.dot(&dout);
            if let Some(dir) = (din + dout).try_normalize(1e-9) {
                let vmin = speeds
                    .get(i - 1)
                    .copied()
                    .unwrap_or(0.0)
                    .min(speeds.get(i).copied().unwrap_or(0.0));
                // Sharper turns are taken slower.
                let k = 0.6 * (0.5 * (1.0 + cosang)).max(0.0);
                if let Some(slot) = vels.get_mut(i) {
                    // Climbs and descents stop at each waypoint (no vertical overshoot).
                    *slot = dir * (vmin * k);
                    slot.z = 0.0;
                }
            }
        }
    }
    let mut segments = Vec::with_capacity(2 * n);
    let mut t = p.hold_s;
    for i in 0..n.saturating_sub(1) {
        let (Some(&a), Some(&b), Some(&va), Some(&vb)) = (
            points.get(i),
            points.get(i + 1),
            vels.get(i),
            vels.get(i + 1),
        ) else {
            break;
        };
        let v = speeds.get(i).copied().unwrap_or(p.max_speed);
        let d = (b - a).norm().max(0.2);
        // A stop-to-stop leg peaks at the leg speed v.
        let dur = (1.875 * d / v).max(1.0);
        let yaw = (
            yaws.get(i).copied().unwrap_or(0.0),
            yaws.get(i + 1).copied().unwrap_or(0.0),
        );
        segments.push(Segment::new(t, dur, a, va, b, vb, yaw));
        t += dur;
        let pause = pauses.get(i + 1).copied().unwrap_or(0.0);
        if pause > 0.0 {
            let z = Vector3::zeros();
            segments.push(Segment::new(t, pause, b, z, b, z, (yaw.1, yaw.1)));
            t += pause;
        }
        if t > duration + 1.0 {
            break;
        }
    }
    segments
}

#[cfg(test)]
mod tests {
    use super::*;

    fn numeric_derivative(tr: &Trajectory, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let h = 1e-4;
        let a = tr.eval(t - h);
        let b = tr.eval(t + h);
        ((b.pos - a.pos) / (2.0 * h), (b.vel - a.vel) / (2.0 * h))
    }

    #[test]
    fn feed_forward_is_the_derivative_of_the_path() {
        for pattern in [
            Pattern::Circle,
            Pattern::Figure8,
            Pattern::Square,
            Pattern::Random,
        ] {
            let tr = Trajectory::new(pattern, PatternParams::default(), 120.0, &mut Rng::new(5))
                .unwrap();
            let mut t = 0.37;
            while t < 120.0 {
                let r = tr.eval(t);
                let (v, a) = numeric_derivative(&tr, t);
                assert!((r.vel - v).norm() < 1e-5, "{pattern:?} vel at {t}");
                // Acceleration is piecewise continuous (circle ramp ends).
                if (t - 2.0 - 3.0).abs() > 1e-3 {
                    assert!(
                        (r.acc - a).norm() < 1e-3,
                        "{pattern:?} acc at {t}: {} vs {}",
                        r.acc,
                        a
                    );
                }
                t += 0.731;
            }
        }
    }

    #[test]
    fn shapes_have_their_sizes() {
        let p = PatternParams::default();
        let tr = Trajectory::new(Pattern::Circle, p, 60.0, &mut Rng::new(0)).unwrap();
        for k in 0..100 {
            let r = tr.eval(10.0 + 0.5 * k as f64);
            assert!((r.pos.xy().norm() - p.radius).abs() < 1e-12);
            assert!((r.vel.norm() - p.speed).abs() < 1e-12);
            assert!((r.pos.z - p.altitude).abs() < 1e-12);
        }
        let sq = Trajectory::new(Pattern::Square, p, 60.0, &mut Rng::new(0)).unwrap();
        let mut max_abs = 0.0f64;
        for k in 0..6000 {
            let r = sq.eval(0.01 * k as f64);
            max_abs = max_abs.max(r.pos.x.abs()).max(r.pos.y.abs());
            assert!(r.vel.norm() <= p.speed * (1.0 + 1e-9));
        }
        assert!((max_abs - 0.5 * p.side).abs() < 1e-9);
    }

    #[test]
    fn random_flight_stays_in_its_box_and_speed_range() {
        let p = PatternParams::default();
        for seed in 0..5 {
            let tr = Trajectory::new(Pattern::Random, p, 300.0, &mut Rng::new(seed)).unwrap();
            let mut vmax = 0.0f64;
            for k in 0..30_000 {
                let r = tr.eval(0.01 * k as f64);
                assert!(
                    r.pos.z > p.alt_min - 0.5 && r.pos.z < p.alt_max + 0.5,
                    "z {}",
                    r.pos.z
                );
                assert!(r.pos.x.abs() < 0.5 * p.area + 1.0 && r.pos.y.abs() < 0.5 * p.area + 1.0);
                vmax = vmax.max(r.vel.norm());
            }
            assert!(vmax > 0.5 && vmax < 1.6 * p.max_speed, "vmax {vmax}");
        }
    }

    #[test]
    fn bad_names_and_values_are_rejected() {
        assert!(Pattern::parse("loop").is_err());
        let p = PatternParams {
            radius: 0.0,
            ..PatternParams::default()
        };
        assert!(Trajectory::new(Pattern::Circle, p, 10.0, &mut Rng::new(0)).is_err());
    }
}
