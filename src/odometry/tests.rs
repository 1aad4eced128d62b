use approx::assert_relative_eq;
use nalgebra::{Matrix3, SMatrix, UnitQuaternion, Vector3};

use super::filter::{Filter, Matrix, Vector};
use super::model::{DragModel, Model};
use super::run::{rotation, Odometry, Streams};
use super::{B, BARO, D, GRAVITY, N, P, SC, SD, V, W};
use crate::error::Error;

/// The test model of the filter (the step tests start from it too).
pub(super) fn model() -> Model {
    let mut m = Model {
        drag_k: [0.32, 0.41],
        thrust_c: 2.6,
        thrust_kz: -0.25,
        thrust_kh: 0.017,
        offsets: [-0.1, 0.05, 0.3],
        omega_max: 20000.0,
        omega_ref: 15000.0,
        drag_model: DragModel::Rotor,
        ..Model::default()
    };
    m.noise.wind_rw = 0.01;
    m.noise.drag_scale_rw = 0.01;
    m.noise.thrust_scale_rw = 0.01;
    m
}

fn state() -> Vector {
    let mut x = Vector::zeros();
    let vals = [
        0.3, -1.2, 2.0, 2.5, -1.1, 0.4, 0.05, -0.08, 0.12, 0.02, -0.03, 0.7, -0.4, 1.1, 0.95, 0.2,
    ];
    x.copy_from_slice(&vals);
    x
}

fn cov() -> Matrix {
    // a dense SPD matrix
    let a = SMatrix::<f64, N, N>::from_fn(|i, j| ((i * 7 + j * 3) % 11) as f64 * 0.01 - 0.05);
    a * a.transpose() + Matrix::identity() * 0.02
}

fn rot() -> Matrix3<f64> {
    UnitQuaternion::from_euler_angles(0.2, -0.15, 0.9)
        .to_rotation_matrix()
        .into_inner()
}

fn fd_jacobian(x: &Vector, f: impl Fn(&Filter) -> f64) -> Vector {
    let mut out = Vector::zeros();
    for i in 0..N {
        let eps = 1e-6;
        let mut fp = Filter::new(model(), *x, cov()).unwrap();
        fp.x[i] += eps;
        let mut fm = Filter::new(model(), *x, cov()).unwrap();
        fm.x[i] -= eps;
        out[i] = (f(&fp) - f(&fm)) / (2.0 * eps);
    }
    out
}

#[test]
fn drag_jacobian_matches_finite_differences_except_in_v_z() {
    let x = state();
    let filt = Filter::new(model(), x, cov()).unwrap();
    for j in 0..2 {
        let (_, h) = filt.drag_axis(j, &rot(), 1.3);
        let mut fd = fd_jacobian(&x, |f| f.drag_axis(j, &rot(), 1.3).0);
        // the prediction depends on v_z (the body axis is tilted) ...
        assert!(fd[V + 2].abs() > 0.01, "{}", fd[V + 2]);
        // ... but the update leaves it out
        assert_eq!(h[V + 2], 0.0);
        fd[V + 2] = 0.0;
        assert_relative_eq!(h, fd, epsilon = 1e-8);
    }
}

#[test]
fn drag_update_moves_the_horizontal_velocity_not_v_z() {
    // uncorrelated prior: only the states in the update's row move
    let mut filt = Filter::new(model(), state(), Matrix::identity() * 0.1).unwrap();
    let before = filt.x;
    filt.update_drag(&Vector3::new(1.5, -0.7, 9.8), &rot(), 1.3)
        .unwrap();
    assert!((filt.x[V] - before[V]).abs() > 1e-3);
    assert!((filt.x[V + 1] - before[V + 1]).abs() > 1e-3);
    assert_eq!(filt.x[V + 2], before[V + 2]);
}

#[test]
fn thrust_jacobian_matches_finite_differences() {
    let x = state();
    let filt = Filter::new(model(), x, cov()).unwrap();
    let (_, h) = filt.thrust_axis(&rot(), 2.9, 1.1);
    let fd = fd_jacobian(&x, |f| f.thrust_axis(&rot(), 2.9, 1.1).0);
    assert_relative_eq!(h, fd, epsilon = 1e-8);
}

#[test]
fn drag_prediction_is_the_model() {
    let x = state();
    let filt = Filter::new(model(), x, cov()).unwrap();
    let r = rot();
    let u = r.transpose() * Vector3::new(x[V] - x[W], x[V + 1] - x[W + 1], x[V + 2]);
    let (pred, _) = filt.drag_axis(1, &r, 1.3);
    let want = -x[SD] * 0.41 * 1.3 * u[1] + x[B + 1] + 0.05;
    assert_relative_eq!(pred, want, epsilon = 1e-12);
    let (pred, _) = filt.thrust_axis(&r, 2.9, 1.1);
    let want = x[SC] * 2.6 * 2.9 - 0.25 * 1.1 * u[2]
        + 0.017 * (u[0] * u[0] + u[1] * u[1])
        + x[B + 2]
        + 0.3;
    assert_relative_eq!(pred, want, epsilon = 1e-12);
}

#[test]
fn propagation_is_f_x_plus_b_u_and_f_p_ft_plus_q() {
    let (x, p) = (state(), cov());
    let mut filt = Filter::new(model(), x, p).unwrap();
    let f = Vector3::new(0.3, -0.2, 9.9);
    let r = rot();
    let dt = 0.01;
    filt.propagate(dt, &f, &r);
    let fm = filt.transition(dt, &r);
    let u = r * f - Vector3::new(0.0, 0.0, GRAVITY);
    let mut bu = Vector::zeros();
    for i in 0..3 {
        bu[P + i] = 0.5 * dt * dt * u[i];
        bu[V + i] = dt * u[i];
    }
    let phi = filt.model().wind_decay(dt);
    for i in 0..2 {
        bu[W + i] = (1.0 - phi) * filt.model().wind_mean[i];
    }
    assert_relative_eq!(filt.x, fm * x + bu, epsilon = 1e-13);
    let q = filt.process_noise(dt);
    assert_relative_eq!(filt.p, fm * p * fm.transpose() + q, epsilon = 1e-13);
    // the offset d enters as a world acceleration
    assert_relative_eq!(fm[(V, D)], -dt, epsilon = 1e-15);
}

#[test]
fn scalar_update_is_the_joseph_form() {
    let (x, p) = (state(), cov());
    let mut filt = Filter::new(model(), x, p).unwrap();
    let mut h = Vector::zeros();
    h[2] = 1.0;
    h[BARO] = 1.0;
    h[V] = 0.3;
    let (y, r) = (0.4, 0.09);
    filt.update_scalar(y, &h, r).unwrap();
    let s = (h.transpose() * p * h)[0] + r;
    let k = p * h / s;
    let ikh = Matrix::identity() - k * h.transpose();
    assert_relative_eq!(filt.x, x + k * y, epsilon = 1e-13);
    assert_relative_eq!(
        filt.p,
        ikh * p * ikh.transpose() + k * k.transpose() * r,
        epsilon = 1e-13
    );
}

#[test]
fn body_velocity_update_equals_the_batch_update() {
    let (x, p) = (state(), cov());
    let mut filt = Filter::new(model(), x, p).unwrap();
    let r = rot();
    let z = Vector3::new(2.0, -0.5, 0.3);
    let c = Matrix3::new(0.04, 0.01, 0.0, 0.01, 0.09, -0.02, 0.0, -0.02, 0.05);
    assert!(filt
        .update_body_velocity(&z, &c, &r, f64::INFINITY)
        .unwrap());
    let mut h = SMatrix::<f64, 3, N>::zeros();
    for i in 0..3 {
        for m in 0..3 {
            h[(i, V + m)] = r[(m, i)];
        }
    }
    let s = h * p * h.transpose() + c;
    let k = p * h.transpose() * s.try_inverse().unwrap();
    let y = z - h * x;
    let ikh = Matrix::identity() - k * h;
    assert_relative_eq!(filt.x, x + k * y, epsilon = 1e-12);
    assert_relative_eq!(
        filt.p,
        ikh * p * ikh.transpose() + k * c * k.transpose(),
        epsilon = 1e-12
    );
}

#[test]
fn position_update_pulls_the_state_and_shrinks_the_variance() {
    let mut filt = Filter::new(model(), state(), cov()).unwrap();
    let before = filt.p[(0, 0)];
    filt.update_position(&Vector3::new(1.0, 2.0, 3.0), 0.01)
        .unwrap();
    assert!(filt.p[(0, 0)] < 1e-3 * before.max(1e-3) + 1e-4);
    assert_relative_eq!(filt.x[0], 1.0, epsilon = 1e-2);
    assert!(matches!(
        filt.update_position(&Vector3::zeros(), 0.0),
        Err(Error::InvalidArgument { .. })
    ));
}

#[test]
fn bad_covariances_are_errors() {
    let mut filt = Filter::new(model(), state(), cov()).unwrap();
    let not_pd = Matrix3::new(1.0, 2.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 1.0);
    assert!(filt
        .update_body_velocity(&Vector3::zeros(), &not_pd, &rot(), f64::INFINITY)
        .is_err());
    let asym = Matrix3::new(1.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
    assert!(filt
        .update_body_velocity(&Vector3::zeros(), &asym, &rot(), f64::INFINITY)
        .is_err());
    let mut p = cov();
    p[(0, 1)] += 0.1;
    assert!(Filter::new(model(), state(), p).is_err());
    let mut x = state();
    x[3] = f64::NAN;
    assert!(matches!(
        Filter::new(model(), x, cov()),
        Err(Error::NonFinite { .. })
    ));
    let mut m = model();
    m.noise.drag[0] = 0.0;
    assert!(Filter::new(m, state(), cov()).is_err());
}

/// A synthetic flight: constant body velocity at a constant attitude, the
/// accelerometer exactly the drag and thrust models.
fn synthetic(n: usize, dt: f64, v_world: Vector3<f64>) -> (Model, Streams, Vec<f64>) {
    let mut m = Model {
        drag_k: [0.3, 0.4],
        thrust_c: 2.0,
        omega_max: 1.0,
        omega_ref: 1.0,
        drag_model: DragModel::Linear,
        ..Model::default()
    };
    m.noise.drag = [0.05, 0.05];
    m.noise.thrust = 0.05;
    let q = UnitQuaternion::from_euler_angles(0.05, -0.04, 0.6);
    let r = q.to_rotation_matrix().into_inner();
    let u = r.transpose() * v_world;
    // specific force balancing gravity plus drag: R f = g e_z (steady flight)
    let f_world = Vector3::new(0.0, 0.0, GRAVITY);
    let f = r.transpose() * f_world;
    // choose the rotor speeds so that the thrust model is consistent: f_z = c S
    let s = f[2] / m.thrust_c;
    let w = (s / 4.0).sqrt();
    // the drag model then defines the drag coefficients' offsets
    m.offsets = [f[0] + 0.3 * u[0], f[1] + 0.4 * u[1], 0.0];
    let t: Vec<f64> = (0..n).map(|i| i as f64 * dt).collect();
    let acc: Vec<f64> = (0..n).flat_map(|_| [f[0], f[1], f[2]]).collect();
    let qv = [q.w, q.i, q.j, q.k];
    let quat: Vec<f64> = (0..n).flat_map(|_| qv).collect();
    let rpm: Vec<f64> = (0..n).flat_map(|_| [w; 4]).collect();
    let streams = Streams::new(&t, &acc, &quat, &rpm, None).unwrap();
    (m, streams, t)
}

#[test]
fn drag_alone_recovers_the_velocity() {
    let v = Vector3::new(1.5, -0.7, 0.0);
    let (m, streams, t) = synthetic(2000, 0.01, v);
    let mut p0 = Matrix::zeros();
    for i in 0..3 {
        p0[(P + i, P + i)] = 1e-4;
        p0[(V + i, V + i)] = if i < 2 { 1.0 } else { 1e-6 };
    }
    // (the vertical velocity is not observed by the drag model: known here)
    let mut x0 = Vector::zeros();
    x0[SD] = 1.0;
    x0[SC] = 1.0;
    let mut od = Odometry::new(m, streams, x0, p0).unwrap();
    od.advance(*t.last().unwrap()).unwrap();
    let x = od.filter().x;
    // the horizontal velocity is observed through the drag model
    assert_relative_eq!(x[V], v[0], epsilon = 1e-3);
    assert_relative_eq!(x[V + 1], v[1], epsilon = 1e-3);
}

#[test]
fn advancing_in_pieces_equals_advancing_at_once() {
    let (m, streams, _) = synthetic(50, 0.01, Vector3::new(1.0, 0.5, 0.1));
    let mut x0 = Vector::zeros();
    x0[SD] = 1.0;
    x0[SC] = 1.0;
    let p0 = Matrix::identity() * 0.01;
    let mut a = Odometry::new(m.clone(), streams.clone(), x0, p0).unwrap();
    let mut b = Odometry::new(m, streams, x0, p0).unwrap();
    a.advance(0.305).unwrap();
    for k in 1..=61 {
        b.advance(k as f64 * 0.005).unwrap();
    }
    // equal up to the discretisation of the random walks' process noise
    assert_relative_eq!(a.filter().x, b.filter().x, epsilon = 1e-8);
    assert_relative_eq!(a.filter().p, b.filter().p, epsilon = 1e-8);
    assert_eq!(a.cursor(), 30);
    assert!(
        a.advance(0.2).is_err(),
        "going back in time must be an error"
    );
    assert!(
        a.advance(1.0).is_err(),
        "advancing past the end must be an error"
    );
}

#[test]
fn streams_are_checked() {
    let t = [0.0, 0.01, 0.02];
    let acc = [0.0; 9];
    let q = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0];
    let rpm = [1.0; 12];
    assert!(Streams::new(&t, &acc, &q, &rpm, None).is_ok());
    assert!(Streams::new(&[0.0, 0.02, 0.01], &acc, &q, &rpm, None).is_err());
    assert!(matches!(
        Streams::new(&t, &acc[..6], &q, &rpm, None),
        Err(Error::Shape { .. })
    ));
    let mut bad = acc;
    bad[4] = f64::INFINITY;
    assert!(matches!(
        Streams::new(&t, &bad, &q, &rpm, None),
        Err(Error::NonFinite { .. })
    ));
    let mut qb = q;
    qb[0] = 2.0;
    assert!(Streams::new(&t, &acc, &qb, &rpm, None).is_err());
    let mut rb = rpm;
    rb[5] = -1.0;
    assert!(Streams::new(&t, &acc, &q, &rb, None).is_err());
    assert!(Streams::new(&t, &acc, &q, &rpm, Some(&[1.0, 2.0])).is_err());
}

#[test]
fn attitude_interpolates_between_samples() {
    let q0 = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.0);
    let q1 = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.2);
    let t = [0.0, 1.0];
    let acc = [0.0, 0.0, GRAVITY, 0.0, 0.0, GRAVITY];
    let quat = [q0.w, q0.i, q0.j, q0.k, q1.w, q1.i, q1.j, q1.k];
    let streams = Streams::new(&t, &acc, &quat, &[1.0; 8], None).unwrap();
    let m = Model {
        use_drag: false,
        use_thrust: false,
        ..Model::default()
    };
    let mut x0 = Vector::zeros();
    x0[SD] = 1.0;
    x0[SC] = 1.0;
    let mut od = Odometry::new(m, streams, x0, Matrix::identity()).unwrap();
    od.advance(0.5).unwrap();
    let mid = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.1)
        .to_rotation_matrix()
        .into_inner();
    assert_relative_eq!(od.attitude(), mid, epsilon = 1e-12);
    assert_relative_eq!(
        rotation(&[q1.w, q1.i, q1.j, q1.k]),
        q1.to_rotation_matrix().into_inner(),
        epsilon = 1e-15
    );
}

#[test]
fn the_gate_rejects_outliers_and_passes_consistent_measurements() {
    let (x, p) = (state(), cov());
    let r = rot();
    let c = Matrix3::identity() * 0.01;
    let v = Vector3::new(x[V], x[V + 1], x[V + 2]);
    let near = r.transpose() * v + Vector3::new(0.05, -0.05, 0.02);
    let far = r.transpose() * v + Vector3::new(50.0, 0.0, 0.0);
    let mut filt = Filter::new(model(), x, p).unwrap();
    assert!(filt.update_body_velocity(&near, &c, &r, 5.0).unwrap());
    let mut filt = Filter::new(model(), x, p).unwrap();
    assert!(!filt.update_body_velocity(&far, &c, &r, 5.0).unwrap());
    assert_eq!(filt.x, x, "a rejected measurement leaves the state alone");
    assert_eq!(filt.p, p);
}

#[test]
fn gauss_markov_wind_reverts_to_its_mean() {
    let mut m = model();
    m.wind_mean = [1.0, -0.5];
    m.noise.wind_tau = 2.0;
    m.noise.wind_rw = 0.3;
    let (x, p) = (state(), cov());
    let mut filt = Filter::new(m.clone(), x, p).unwrap();
    let f = Vector3::new(0.3, -0.2, 9.9);
    let r = rot();
    let dt = 0.02;
    let fm = filt.transition(dt, &r);
    filt.propagate(dt, &f, &r);
    let phi = (-dt / 2.0_f64).exp();
    assert_relative_eq!(fm[(W, W)], phi, epsilon = 1e-15);
    assert_relative_eq!(filt.x[W], 1.0 + phi * (x[W] - 1.0), epsilon = 1e-13);
    assert_relative_eq!(
        filt.x[W + 1],
        -0.5 + phi * (x[W + 1] + 0.5),
        epsilon = 1e-13
    );
    let q = filt.process_noise(dt);
    assert_relative_eq!(filt.p, fm * p * fm.transpose() + q, epsilon = 1e-13);
    // stationary variance: wind_rw^2 tau / 2 (here 0.09)
    let qw = q[(W, W)];
    assert_relative_eq!(qw, 0.09 * (1.0 - phi * phi), epsilon = 1e-15);
    // after many correlation times the estimate is the mean and its variance the stationary one
    let mut far = Filter::new(m, x, p).unwrap();
    for _ in 0..2000 {
        far.propagate(dt, &f, &r);
    }
    assert_relative_eq!(far.x[W], 1.0, epsilon = 1e-6);
    assert_relative_eq!(far.p[(W, W)], 0.09, epsilon = 1e-6);
}

#[test]
fn velocity_prior_is_a_zero_velocity_measurement() {
    let mut m = model();
    m.noise.velocity_prior = [0.5, 0.0, 0.2];
    let (x, p) = (state(), cov());
    let mut filt = Filter::new(m.clone(), x, p).unwrap();
    let dt = 0.01;
    filt.update_velocity_prior(dt).unwrap();
    let mut want = Filter::new(m, x, p).unwrap();
    for (i, s) in [(0usize, 0.5), (2, 0.2)] {
        let mut h = Vector::zeros();
        h[V + i] = 1.0;
        let y = -want.x[V + i];
        want.update_scalar(y, &h, s * s / dt).unwrap();
    }
    assert_relative_eq!(filt.x, want.x, epsilon = 1e-14);
    assert_relative_eq!(filt.p, want.p, epsilon = 1e-14);
    // the prior pulls the velocity towards zero, on the axes that have one
    assert!(filt.x[V].abs() < x[V].abs());
    assert!(filt.x[V + 2].abs() < x[V + 2].abs());
    let before = filt.x;
    filt.update_velocity_prior(0.0).unwrap();
    assert_eq!(filt.x, before);
}

#[test]
fn reverting_prior_pulls_towards_the_averaged_fixes() {
    let mut m = model();
    m.noise.velocity_prior = [0.5, 0.0, 0.2];
    m.noise.velocity_prior_tau = 2.0;
    let (x, p) = (state(), cov());
    let dt = 0.01;
    // before any fix there is no anchor: the plain zero-velocity prior
    let mut filt = Filter::new(m.clone(), x, p).unwrap();
    assert!(filt.anchor().is_none());
    filt.update_velocity_prior(dt).unwrap();
    let mut plain = m.clone();
    plain.noise.velocity_prior_tau = f64::INFINITY;
    let mut want = Filter::new(plain, x, p).unwrap();
    want.update_velocity_prior(dt).unwrap();
    assert_eq!(filt.x, want.x);
    // the first fix is the anchor; one 0.5 s later moves it by 1 - exp(-0.5 / tau) of the way
    let mut filt = Filter::new(m.clone(), x, p).unwrap();
    let z0 = Vector3::new(0.3, -1.2, 2.0);
    filt.update_position(&z0, 0.05).unwrap();
    assert_eq!(filt.anchor(), Some(z0));
    let f = Vector3::new(0.1, -0.2, 9.9);
    for _ in 0..50 {
        filt.propagate(dt, &f, &rot());
    }
    let z1 = Vector3::new(1.3, -1.2, 1.0);
    filt.update_position(&z1, 0.05).unwrap();
    let w = 1.0 - (-0.5_f64 / 2.0).exp();
    let a = filt.anchor().unwrap();
    assert_relative_eq!(a, z0 + (z1 - z0) * w, epsilon = 1e-12);
    // the update is the scalar one with h = e_v + e_p / tau, on the axes with a prior
    let (x1, p1) = (filt.x, filt.p);
    filt.update_velocity_prior(dt).unwrap();
    let mut want = filt.clone();
    want.x = x1;
    want.p = p1;
    for (i, s) in [(0usize, 0.5), (2, 0.2)] {
        let mut h = Vector::zeros();
        h[V + i] = 1.0;
        h[P + i] = 0.5;
        let y = -(want.x[V + i] + (want.x[P + i] - a[i]) / 2.0);
        want.update_scalar(y, &h, s * s / dt).unwrap();
    }
    assert_relative_eq!(filt.x, want.x, epsilon = 1e-14);
    assert_relative_eq!(filt.p, want.p, epsilon = 1e-14);
    // a reset forgets the anchor
    filt.reset(x, p).unwrap();
    assert!(filt.anchor().is_none());
}

#[test]
fn reverting_prior_brings_a_drifting_estimate_back() {
    // dead reckoning with a biased accelerometer: the prior with reversion ends nearer the fix
    let f = Vector3::new(0.05, 0.0, 9.80665);
    let ends: Vec<f64> = [f64::INFINITY, 2.0]
        .iter()
        .map(|&tau| {
            let mut m = model();
            m.use_drag = false;
            m.use_thrust = false;
            m.noise.velocity_prior = [0.05, 0.05, 0.05];
            m.noise.velocity_prior_tau = tau;
            let mut x = Vector::zeros();
            x[SD] = 1.0;
            x[SC] = 1.0;
            let mut filt = Filter::new(m, x, Matrix::identity() * 1e-4).unwrap();
            filt.update_position(&Vector3::zeros(), 0.01).unwrap();
            for _ in 0..2000 {
                filt.propagate(0.005, &f, &Matrix3::identity());
                filt.update_velocity_prior(0.005).unwrap();
            }
            filt.x[P].abs()
        })
        .collect();
    assert!(ends[1] < 0.5 * ends[0], "{ends:?}");
}

#[test]
fn pair_update_equals_the_general_scalar_update() {
    let (x, p) = (state(), cov());
    for (i, j, c) in [(V, P, 0.25), (V + 2, P + 2, -3.0), (0, N - 1, 1.0)] {
        let mut a = Filter::new(model(), x, p).unwrap();
        let mut b = Filter::new(model(), x, p).unwrap();
        let mut h = Vector::zeros();
        h[i] = 1.0;
        h[j] = c;
        a.update_scalar(0.37, &h, 0.05).unwrap();
        b.update_pair(i, j, c, 0.37, 0.05).unwrap();
        assert_relative_eq!(a.x, b.x, epsilon = 1e-15);
        assert_relative_eq!(a.p, b.p, epsilon = 1e-15);
    }
}

#[test]
fn bad_wind_tau_and_velocity_prior_are_named() {
    let mut m = model();
    m.noise.wind_tau = 0.0;
    let err = Filter::new(m, state(), cov()).unwrap_err().to_string();
    assert!(err.contains("wind_tau"), "{err}");
    let mut m = model();
    m.noise.velocity_prior = [0.1, f64::NAN, 0.1];
    let err = Filter::new(m, state(), cov()).unwrap_err().to_string();
    assert!(err.contains("velocity_prior[1]"), "{err}");
    for tau in [0.0, -1.0, f64::NAN] {
        let mut m = model();
        m.noise.velocity_prior_tau = tau;
        let err = Filter::new(m, state(), cov()).unwrap_err().to_string();
        assert!(err.contains("velocity_prior_tau"), "{err}");
    }
    let mut m = model();
    m.wind_mean = [f64::INFINITY, 0.0];
    let err = Filter::new(m, state(), cov()).unwrap_err().to_string();
    assert!(err.contains("wind_mean[0]"), "{err}");
}

#[test]
fn unit_update_equals_the_general_scalar_update() {
    let (x, p) = (state(), cov());
    for i in [0, V + 1, N - 1] {
        let mut a = Filter::new(model(), x, p).unwrap();
        let mut b = Filter::new(model(), x, p).unwrap();
        let mut h = Vector::zeros();
        h[i] = 1.0;
        a.update_scalar(0.37, &h, 0.05).unwrap();
        b.update_state(i, 0.37, 0.05).unwrap();
        assert_relative_eq!(a.x, b.x, epsilon = 1e-14);
        assert_relative_eq!(a.p, b.p, epsilon = 1e-14);
    }
    let mut f = Filter::new(model(), x, p).unwrap();
    assert!(f.update_state(2, f64::NAN, 0.1).is_err());
}
