//! Cost of one IMU step of the odometry filter (propagation + drag x, drag y
//! and thrust updates), in microseconds, on a synthetic 500 Hz stream.
//!
//! ```text
//! cargo run --release --example odometry_cost -- [SAMPLES] [REPEATS]
//! ```
//!
//! Prints the best of REPEATS runs of `Odometry::advance` over SAMPLES IMU
//! samples (default 100000 and 5), and the same with the barometer, with a
//! Gauss-Markov wind and the velocity prior, and with only the propagation.

use std::error::Error;
use std::hint::black_box;
use std::time::Instant;

use snmnn::odometry::{Matrix, Model, Odometry, Streams, Vector, SC, SD};

fn streams(n: usize, baro: bool) -> Result<Streams, Box<dyn Error>> {
    let dt = 0.002;
    let mut t = Vec::with_capacity(n);
    let mut acc = Vec::with_capacity(3 * n);
    let mut quat = Vec::with_capacity(4 * n);
    let mut rpm = Vec::with_capacity(4 * n);
    let mut alt = Vec::with_capacity(n);
    for i in 0..n {
        let s = i as f64 * dt;
        t.push(s);
        let (roll, pitch, yaw) = (0.1 * (0.7 * s).sin(), 0.1 * (0.5 * s).cos(), 0.2 * s);
        let (cr, sr, cp, sp, cy, sy) = (
            (roll / 2.0).cos(),
            (roll / 2.0).sin(),
            (pitch / 2.0).cos(),
            (pitch / 2.0).sin(),
            (yaw / 2.0).cos(),
            (yaw / 2.0).sin(),
        );
        quat.extend_from_slice(&[
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]);
        acc.extend_from_slice(&[
            0.3 * (1.3 * s).sin(),
            -0.2 * (0.9 * s).cos(),
            9.8 + 0.5 * s.sin(),
        ]);
        let w = 15000.0 + 500.0 * (2.0 * s).sin();
        rpm.extend_from_slice(&[w, w + 10.0, w - 10.0, w]);
        alt.push(0.1 * s.sin());
    }
    Ok(Streams::new(
        &t,
        &acc,
        &quat,
        &rpm,
        if baro { Some(&alt) } else { None },
    )?)
}

fn model(drag: bool, thrust: bool) -> Model {
    let mut m = Model {
        drag_k: [0.3, 0.35],
        thrust_c: 2.7,
        thrust_kz: -0.2,
        thrust_kh: 0.02,
        omega_max: 24000.0,
        omega_ref: 15000.0,
        use_drag: drag,
        use_thrust: thrust,
        ..Model::default()
    };
    m.noise.wind_rw = 0.05;
    m.noise.drag_scale_rw = 1e-3;
    m.noise.thrust_scale_rw = 1e-3;
    m
}

fn best_us_per_step(m: &Model, s: &Streams, repeats: usize) -> Result<f64, Box<dyn Error>> {
    let mut x0 = Vector::zeros();
    x0[SD] = 1.0;
    x0[SC] = 1.0;
    let p0 = Matrix::identity() * 0.01;
    let last = *s.t().last().ok_or("empty stream")?;
    let mut best = f64::INFINITY;
    for _ in 0..repeats {
        let mut od = Odometry::new(m.clone(), s.clone(), x0, p0)?;
        let start = Instant::now();
        od.advance(last)?;
        let us = start.elapsed().as_secs_f64() * 1e6 / (s.len() - 1) as f64;
        black_box(od.filter().x);
        best = best.min(us);
    }
    Ok(best)
}

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().collect();
    let n: usize = args
        .get(1)
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(100_000);
    let repeats: usize = args.get(2).map(|a| a.parse()).transpose()?.unwrap_or(5);
    let plain = streams(n, false)?;
    let with_baro = streams(n, true)?;
    let full = best_us_per_step(&model(true, true), &plain, repeats)?;
    let baro = best_us_per_step(&model(true, true), &with_baro, repeats)?;
    let prop = best_us_per_step(&model(false, false), &plain, repeats)?;
    let mut fullm = model(true, true);
    fullm.noise.wind_tau = 2.0;
    fullm.wind_mean = [1.0, 0.5];
    fullm.noise.velocity_prior = [0.8, 0.9, 0.6];
    let all = best_us_per_step(&fullm, &with_baro, repeats)?;
    println!("odometry filter, {n} IMU samples, best of {repeats}:");
    println!("  propagation + drag x, y + thrust:         {full:.3} us per IMU step");
    println!("  propagation + drag x, y + thrust + baro:  {baro:.3} us per IMU step");
    println!("  + Gauss-Markov wind + velocity prior:     {all:.3} us per IMU step");
    println!("  propagation only:                         {prop:.3} us per IMU step");
    Ok(())
}
