//! Visual factors: zero residual at the true geometry, gradient checks of every block
//! (including the extrinsic and the time offset), failure cases.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::manifold::{Euclidean, Se3Manifold};
use factorgraph::testing::GradientChecker;
use factorgraph::{CostFunction, Manifold};
use factors::vision::{
    sqrt_information_from_pixel_sigma, tangent_basis, PinholeCamera, PinholeFactor,
    PinholeLandmarkFactor, UnitSphereFactor, UnitSphereTdFactor,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn v3(rng: &mut ChaCha8Rng, s: f64) -> Vector3<f64> {
    Vector3::new(
        rng.random_range(-s..s),
        rng.random_range(-s..s),
        rng.random_range(-s..s),
    )
}

fn block(t: &Isometry3<f64>) -> [f64; 7] {
    let q = t.rotation.quaternion();
    let p = t.translation.vector;
    [p.x, p.y, p.z, q.i, q.j, q.k, q.w]
}

fn iso(p: Vector3<f64>, q: UnitQuaternion<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(p), q)
}

struct Scene {
    t_wbi: Isometry3<f64>,
    t_wbj: Isometry3<f64>,
    t_bc: Isometry3<f64>,
    p_w: Vector3<f64>,
}

impl Scene {
    fn random(rng: &mut ChaCha8Rng) -> Self {
        // Camera looks along body x (z_c = x_b).
        let r_bc =
            UnitQuaternion::from_scaled_axis(Vector3::new(-std::f64::consts::FRAC_PI_2, 0.0, 0.0))
                * UnitQuaternion::from_scaled_axis(Vector3::new(
                    0.0,
                    std::f64::consts::FRAC_PI_2,
                    0.0,
                ));
        let t_bc = iso(
            Vector3::new(0.05, -0.02, 0.01) + v3(rng, 0.02),
            r_bc * UnitQuaternion::from_scaled_axis(v3(rng, 0.05)),
        );
        let t_wbi = iso(v3(rng, 1.0), UnitQuaternion::from_scaled_axis(v3(rng, 0.3)));
        let t_wbj = iso(
            t_wbi.translation.vector + v3(rng, 0.5),
            t_wbi.rotation * UnitQuaternion::from_scaled_axis(v3(rng, 0.2)),
        );
        // A point ~4 m in front of camera i.
        let p_ci = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-0.8..0.8),
            4.0 + v3(rng, 1.5).z,
        );
        let p_w = t_wbi * (t_bc * nalgebra::Point3::from(p_ci));
        Self {
            t_wbi,
            t_wbj,
            t_bc,
            p_w: p_w.coords,
        }
    }
    fn p_c(&self, t_wb: &Isometry3<f64>) -> Vector3<f64> {
        (t_wb * self.t_bc)
            .inverse_transform_point(&self.p_w.into())
            .coords
    }
}

const CAMERA: PinholeCamera = PinholeCamera::new(458.0, 457.0, 367.0, 248.0);

#[test]
fn vision_unit_sphere_zero_at_truth_and_gradient_check() {
    let pose = Se3Manifold::decoupled();
    let r1 = Euclidean::new(1);
    let manifolds: [Option<&dyn Manifold>; 4] = [Some(&pose), Some(&pose), Some(&pose), Some(&r1)];
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let s = sqrt_information_from_pixel_sigma(CAMERA.focal_length(), 1.5);
    for k in 0..20 {
        let scene = Scene::random(&mut rng);
        let p_ci = scene.p_c(&scene.t_wbi);
        let p_cj = scene.p_c(&scene.t_wbj);
        let ray_i = p_ci / p_ci.z;
        let factor = UnitSphereFactor::new(ray_i, p_cj / p_cj.z, s);
        let (bi, bj, be) = (block(&scene.t_wbi), block(&scene.t_wbj), block(&scene.t_bc));
        let lambda = [1.0 / p_ci.z];
        let mut r = [0.0; 2];
        assert!(factor.evaluate(&[&bi, &bj, &be, &lambda], &mut r, None));
        assert!(r[0].abs() < 1e-9 && r[1].abs() < 1e-9, "{r:?}");
        // Away from the truth (every block perturbed).
        let lambda = [lambda[0] * (1.0 + 0.1 * rng.random_range(-1.0..1.0))];
        let t_bc = scene.t_bc
            * iso(
                v3(&mut rng, 0.02),
                UnitQuaternion::from_scaled_axis(v3(&mut rng, 0.02)),
            );
        let be = block(&t_bc);
        let report = GradientChecker::new(&factor, &manifolds).check(&[&bi, &bj, &be, &lambda]);
        assert!(report.ok, "case {k}: {report}");
    }
}

#[test]
fn vision_unit_sphere_td_gradient_check() {
    let pose = Se3Manifold::decoupled();
    let r1 = Euclidean::new(1);
    let manifolds: [Option<&dyn Manifold>; 5] =
        [Some(&pose), Some(&pose), Some(&pose), Some(&r1), Some(&r1)];
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for k in 0..20 {
        let scene = Scene::random(&mut rng);
        let p_ci = scene.p_c(&scene.t_wbi);
        let p_cj = scene.p_c(&scene.t_wbj);
        let vel_i = Vector3::new(
            rng.random_range(-0.5..0.5),
            rng.random_range(-0.5..0.5),
            0.0,
        );
        let vel_j = Vector3::new(
            rng.random_range(-0.5..0.5),
            rng.random_range(-0.5..0.5),
            0.0,
        );
        let (td_i, td_j) = (0.002, -0.001);
        let factor = UnitSphereTdFactor::new(
            p_ci / p_ci.z,
            p_cj / p_cj.z,
            vel_i,
            vel_j,
            td_i,
            td_j,
            300.0,
        );
        let (bi, bj, be) = (block(&scene.t_wbi), block(&scene.t_wbj), block(&scene.t_bc));
        // At t_d = t_d,i = t_d,j and the true depth the residual vanishes.
        let same = UnitSphereTdFactor::new(
            p_ci / p_ci.z,
            p_cj / p_cj.z,
            vel_i,
            vel_j,
            0.003,
            0.003,
            300.0,
        );
        let mut r = [0.0; 2];
        assert!(same.evaluate(&[&bi, &bj, &be, &[1.0 / p_ci.z], &[0.003]], &mut r, None));
        assert!(r[0].abs() < 1e-9 && r[1].abs() < 1e-9);
        let lambda = [0.9 / p_ci.z];
        let td = [0.01];
        let report =
            GradientChecker::new(&factor, &manifolds).check(&[&bi, &bj, &be, &lambda, &td]);
        assert!(report.ok, "case {k}: {report}");
    }
}

#[test]
fn vision_pinhole_zero_at_truth_and_gradient_check() {
    let pose = Se3Manifold::decoupled();
    let r1 = Euclidean::new(1);
    let manifolds: [Option<&dyn Manifold>; 4] = [Some(&pose), Some(&pose), Some(&pose), Some(&r1)];
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for k in 0..20 {
        let scene = Scene::random(&mut rng);
        let p_ci = scene.p_c(&scene.t_wbi);
        let p_cj = scene.p_c(&scene.t_wbj);
        let (Some(uv_i), Some(uv_j)) = (CAMERA.project(&p_ci), CAMERA.project(&p_cj)) else {
            panic!("in front");
        };
        let factor = PinholeFactor::new(CAMERA, uv_i, uv_j, 1.0);
        let (bi, bj, be) = (block(&scene.t_wbi), block(&scene.t_wbj), block(&scene.t_bc));
        let mut r = [0.0; 2];
        assert!(factor.evaluate(&[&bi, &bj, &be, &[1.0 / p_ci.z]], &mut r, None));
        assert!(r[0].abs() < 1e-8 && r[1].abs() < 1e-8, "{r:?}");
        let report =
            GradientChecker::new(&factor, &manifolds).check(&[&bi, &bj, &be, &[1.1 / p_ci.z]]);
        assert!(report.ok, "case {k}: {report}");
        // Behind camera j: rejected.
        assert!(!factor.evaluate(&[&bi, &bj, &be, &[-1.0 / p_ci.z]], &mut r, None));
    }
}

#[test]
fn vision_pinhole_landmark_gradient_check() {
    let pose = Se3Manifold::decoupled();
    let r3 = Euclidean::new(3);
    let manifolds: [Option<&dyn Manifold>; 3] = [Some(&pose), Some(&pose), Some(&r3)];
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for k in 0..20 {
        let scene = Scene::random(&mut rng);
        let p_cj = scene.p_c(&scene.t_wbj);
        let Some(uv) = CAMERA.project(&p_cj) else {
            panic!("in front");
        };
        let factor = PinholeLandmarkFactor::new(CAMERA, uv, 0.5);
        let (bj, be) = (block(&scene.t_wbj), block(&scene.t_bc));
        let mut r = [0.0; 2];
        assert!(factor.evaluate(&[&bj, &be, scene.p_w.as_slice()], &mut r, None));
        assert!(r[0].abs() < 1e-8 && r[1].abs() < 1e-8);
        let p = scene.p_w + v3(&mut rng, 0.1);
        let report = GradientChecker::new(&factor, &manifolds).check(&[&bj, &be, p.as_slice()]);
        assert!(report.ok, "case {k}: {report}");
    }
}

#[test]
fn vision_tangent_basis_is_orthonormal() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for a in [Vector3::z(), Vector3::x(), -Vector3::y()]
        .into_iter()
        .chain((0..20).map(|_| v3(&mut rng, 1.0).normalize()))
    {
        let b = tangent_basis(&a);
        let b1 = b.row(0).transpose();
        let b2 = b.row(1).transpose();
        assert!((b1.norm() - 1.0).abs() < 1e-14 && (b2.norm() - 1.0).abs() < 1e-14);
        assert!(b1.dot(&b2).abs() < 1e-14 && b1.dot(&a).abs() < 1e-14 && b2.dot(&a).abs() < 1e-14);
    }
    let uv = Vector2::new(100.0, 50.0);
    let ray = CAMERA.unproject(&uv);
    let back = CAMERA.project(&(ray * 3.0)).unwrap();
    assert!((back - uv).norm() < 1e-12);
    assert!(CAMERA.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
}
