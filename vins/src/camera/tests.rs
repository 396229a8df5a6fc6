//! Tests of the camera models and readers.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use super::*;
use nalgebra::{Vector2, Vector3};

/// EuRoC cam0, the renderer's default camera.
fn euroc_cam0() -> PinholeRadtan {
    match crate::render::euroc_cam0().unwrap().0 {
        Camera::PinholeRadtan(camera) => camera,
        other => panic!("EuRoC cam0 is a pinhole camera, got {}", other.model_name()),
    }
}

/// VINS-Mono's TUM-VI configuration (`tum_config.yaml`).
fn tum_fisheye() -> KannalaBrandt {
    KannalaBrandt::new(
        190.97847715128717,
        190.9733070521226,
        254.93170605935475,
        256.8974428996504,
        [
            0.0034823894022493434,
            0.0007150348452162257,
            -0.0020532361418706202,
            0.00020293673591811182,
        ],
        (512, 512),
    )
    .unwrap()
}

/// A MEI calibration of a wide-angle camera (CamOdoCal's example magnitudes).
fn mei_camera() -> Mei {
    Mei::new(
        1.4,
        [-0.25, 0.12, 4e-4, -3e-4],
        1100.0,
        1098.0,
        376.0,
        240.0,
        (752, 480),
    )
    .unwrap()
}

/// A synthetic OCamCalib-style fisheye (about 230° field of view over the image diagonal):
/// `ρ(α) = 200 α + 8 α³ − 0.5 α⁵` in the angle from the axis, a slightly non-identity affine
/// part, and a rough forward polynomial (only the start of `lift`).
fn scaramuzza_camera() -> Scaramuzza {
    let inv =
        super::scaramuzza::theta_polynomial_from_axis_angle(&[0.0, 200.0, 0.0, 8.0, 0.0, -0.5]);
    Scaramuzza::new(
        [1.002, 0.001, -0.0005],
        (320.5, 240.2),
        inv,
        [-200.0, 0.0, 1e-3, 0.0, 0.0],
        (640, 480),
    )
    .unwrap()
}

fn cameras() -> Vec<Camera> {
    vec![
        Camera::PinholeRadtan(euroc_cam0()),
        Camera::PinholeRadtan(
            PinholeRadtan::new(
                536.07,
                536.02,
                342.37,
                235.54,
                [-0.2651, -0.0466, 0.00183, -0.000315, 0.2522],
                (640, 480),
            )
            .unwrap(),
        ),
        Camera::KannalaBrandt(tum_fisheye()),
        Camera::Mei(mei_camera()),
        Camera::Scaramuzza(scaramuzza_camera()),
        // Without a forward polynomial (lift starts from its bracket).
        Camera::Scaramuzza(
            Scaramuzza::from_intrinsics(scaramuzza_camera().intrinsics(), (640, 480)).unwrap(),
        ),
    ]
}

#[test]
fn euroc_cam0_reproduces_opencv_projections() {
    // cv2.projectPoints (OpenCV 5.1) with EuRoC cam0's K and (k1, k2, p1, p2).
    let cases = [
        ([0.1, -0.2, 1.0], [412.4359631187609, 158.2060897098615]),
        ([-0.5, 0.3, 2.0], [255.2474748380397, 315.3645402829004]),
        ([0.7, 0.45, 1.5], [564.1140622678764, 374.60384459644087]),
        ([-0.9, -0.6, 1.2], [85.72195031902356, 61.33616843480911]),
    ];
    let cam = euroc_cam0();
    for (p, uv) in cases {
        let got = cam.project(&Vector3::from(p)).unwrap();
        assert!((got - Vector2::from(uv)).norm() < 1e-9, "{got} vs {uv:?}");
    }
}

#[test]
fn lift_project_round_trip_over_the_whole_image() {
    for cam in cameras() {
        let (w, h) = cam.image_size();
        let mut worst: f64 = 0.0;
        let mut lifted = 0;
        let mut total = 0;
        for v in (0..=h).step_by(8) {
            for u in (0..=w).step_by(8) {
                total += 1;
                let uv = Vector2::new(u as f64 - 0.5, v as f64 - 0.5);
                let f = match cam.lift(&uv) {
                    Ok(f) => f,
                    Err(e) => panic!("{}: lift({uv}) failed: {e}", cam.model_name()),
                };
                assert!((f.norm() - 1.0).abs() < 1e-14);
                let back = cam.project(&f).unwrap();
                worst = worst.max((back - uv).norm());
                // Scale does not matter.
                let back3 = cam.project(&(f * 3.7)).unwrap();
                worst = worst.max((back3 - uv).norm());
                lifted += 1;
            }
        }
        assert_eq!(lifted, total);
        assert!(
            worst < 1e-10,
            "{}: worst round trip {worst:e} px",
            cam.model_name()
        );
    }
}

#[test]
fn project_lift_returns_the_bearing() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(14);
    for cam in cameras() {
        let (w, h) = cam.image_size();
        let mut n = 0;
        while n < 200 {
            let p = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(0.3..3.0),
            );
            let Ok(uv) = cam.project(&p) else { continue };
            if !(uv.x >= 0.0 && uv.y >= 0.0 && uv.x < w as f64 && uv.y < h as f64) {
                continue;
            }
            let f = cam.lift(&uv).unwrap();
            assert!(
                (f - p.normalize()).norm() < 1e-11,
                "{}: {f} vs {}",
                cam.model_name(),
                p.normalize()
            );
            n += 1;
        }
    }
}

#[test]
fn projection_jacobians_match_central_differences() {
    let points = [
        Vector3::new(0.1, -0.2, 1.0),
        Vector3::new(-0.4, 0.3, 1.5),
        Vector3::new(0.3, 0.25, 0.8),
        Vector3::new(0.0, 0.0, 2.0),
    ];
    for cam in cameras() {
        for p in points {
            let j = cam.project_with_jacobians(&p).unwrap();
            assert!((j.uv - cam.project(&p).unwrap()).norm() < 1e-12);
            for c in 0..3 {
                let h = 1e-6;
                let mut pp = p;
                let mut pm = p;
                pp[c] += h;
                pm[c] -= h;
                let num = (cam.project(&pp).unwrap() - cam.project(&pm).unwrap()) / (2.0 * h);
                let an = j.d_point.column(c);
                assert!(
                    (num - an).norm() < 1e-5 * (1.0 + an.norm()),
                    "{} d/dp{c}: {num} vs {an}",
                    cam.model_name()
                );
            }
            let theta = cam.intrinsics().to_vec();
            for k in 0..theta.len() {
                let h = 1e-6 * (1.0 + theta[k].abs());
                let eval = |d: f64| {
                    let mut t = theta.clone();
                    t[k] += d;
                    let c = match &cam {
                        Camera::PinholeRadtan(_) => Camera::PinholeRadtan(
                            PinholeRadtan::from_intrinsics(&t, cam.image_size()).unwrap(),
                        ),
                        Camera::KannalaBrandt(_) => Camera::KannalaBrandt(
                            KannalaBrandt::from_intrinsics(&t, cam.image_size()).unwrap(),
                        ),
                        Camera::Mei(_) => {
                            Camera::Mei(Mei::from_intrinsics(&t, cam.image_size()).unwrap())
                        }
                        Camera::Scaramuzza(_) => Camera::Scaramuzza(
                            Scaramuzza::from_intrinsics(&t, cam.image_size()).unwrap(),
                        ),
                    };
                    c.project(&p).unwrap()
                };
                let num = (eval(h) - eval(-h)) / (2.0 * h);
                let an = j.d_intrinsics.column(k);
                assert!(
                    (num - an).norm() < 1e-5 * (1.0 + an.norm()),
                    "{} d/d{}: {num} vs {an}",
                    cam.model_name(),
                    cam.intrinsic_names()[k]
                );
            }
        }
    }
}

#[test]
fn on_axis_jacobians_are_finite_for_the_fisheye() {
    let cam = tum_fisheye();
    let j = cam
        .project_with_jacobians(&Vector3::new(0.0, 0.0, 1.0))
        .unwrap();
    assert!(j.d_point.iter().all(|v| v.is_finite()));
    assert!((j.d_point[(0, 0)] - cam.intrinsics()[0]).abs() < 1e-9);
}

#[test]
fn points_outside_the_domain_are_errors() {
    let cam = euroc_cam0();
    assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_err());
    assert!(cam.project(&Vector3::new(0.0, 0.0, 0.0)).is_err());
    assert!(cam.project(&Vector3::new(f64::NAN, 0.0, 1.0)).is_err());
    assert!(cam.lift(&Vector2::new(f64::INFINITY, 0.0)).is_err());
    assert!(mei_camera().project(&Vector3::zeros()).is_err());
    assert!(PinholeRadtan::new(0.0, 1.0, 0.0, 0.0, [0.0; 5], (1, 1)).is_err());
    assert!(PinholeRadtan::from_intrinsics(&[1.0; 4], (1, 1)).is_err());
}

#[test]
fn pixel_to_normalized_inverts_the_pinhole() {
    let cam = euroc_cam0();
    let p = Vector3::new(0.3, -0.1, 1.0);
    let n = cam.pixel_to_normalized(&cam.project(&p).unwrap()).unwrap();
    assert!((n - Vector2::new(0.3, -0.1)).norm() < 1e-12);
    assert!((cam.mean_focal_length() - 457.975).abs() < 1e-12);
}

#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
#[test]
fn reads_vins_mono_configs_and_euroc_sensor_yaml() {
    let cam = read_camera_yaml(factorgraph::testing::shared_data(
        "vio/vins_mono_config/euroc_config.yaml",
    ))
    .unwrap();
    assert_eq!(cam.model_name(), "PINHOLE");
    assert_eq!(cam.image_size(), (752, 480));
    assert_eq!(
        cam.intrinsics(),
        &[4.616e2, 4.603e2, 3.630e2, 2.481e2, -2.917e-1, 8.228e-2, 5.333e-5, -1.578e-4, 0.0]
    );
    let fisheye = read_camera_yaml(factorgraph::testing::shared_data(
        "vio/vins_mono_config/tum_config.yaml",
    ))
    .unwrap();
    assert_eq!(fisheye, Camera::KannalaBrandt(tum_fisheye()));

    let sensor = read_euroc_sensor_yaml(factorgraph::testing::shared_data(
        "vio/euroc_V1_01_easy_micro/mav0/cam0/sensor.yaml",
    ))
    .unwrap();
    assert_eq!(sensor.camera, Camera::PinholeRadtan(euroc_cam0()));
    assert_eq!(sensor.rate_hz, 20.0);
    let t = sensor.body_from_sensor;
    assert!(
        (t.translation - Vector3::new(-0.0216401454975, -0.064676986768, 0.00981073058949)).norm()
            < 1e-15
    );
    let r = t.rotation.to_rotation_matrix();
    assert!((r[(0, 1)] - -0.999880929698).abs() < 1e-9);
}

#[test]
fn reads_kalibr_camchain_and_mei_yaml() {
    let dir = std::env::temp_dir().join(format!("vins-camera-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let chain = dir.join("camchain.yaml");
    std::fs::write(
        &chain,
        "cam0:\n  T_cam_imu:\n  - [0.0148655429818, 0.999557249008, -0.0257744366974, 0.0652229095355]\n  - [-0.999880929698, 0.0149672133247, 0.00375618835797, -0.0207063854021]\n  - [0.00414029679422, 0.025715529948, 0.999660727178, -0.0080546303376]\n  - [0.0, 0.0, 0.0, 1.0]\n  cam_overlaps: [1]\n  camera_model: pinhole\n  distortion_coeffs: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]\n  distortion_model: radtan\n  intrinsics: [458.654, 457.296, 367.215, 248.375]\n  resolution: [752, 480]\n  rostopic: /cam0/image_raw\ncam1:\n  camera_model: omni\n  distortion_model: radtan\n  intrinsics: [1.4, 1100.0, 1098.0, 376.0, 240.0]\n  distortion_coeffs: [-0.25, 0.12, 4e-4, -3e-4]\n  resolution: [752, 480]\n",
    )
    .unwrap();
    let cams = read_kalibr_camchain(&chain).unwrap();
    assert_eq!(cams.len(), 2);
    assert_eq!(cams[0].name, "cam0");
    assert_eq!(cams[0].camera, Camera::PinholeRadtan(euroc_cam0()));
    assert_eq!(cams[0].rostopic.as_deref(), Some("/cam0/image_raw"));
    assert!(cams[0].cam_from_imu.is_some());
    assert_eq!(cams[1].camera, Camera::Mei(mei_camera()));

    let mei = "%YAML:1.0\n---\nmodel_type: MEI\ncamera_name: camera\nimage_width: 752\nimage_height: 480\nmirror_parameters:\n   xi: 1.4\ndistortion_parameters:\n   k1: -0.25\n   k2: 0.12\n   p1: 4e-4\n   p2: -3e-4\nprojection_parameters:\n   gamma1: 1100.0\n   gamma2: 1098.0\n   u0: 376.0\n   v0: 240.0\n";
    assert_eq!(
        parse_camera_yaml(mei, "mei.yaml").unwrap(),
        Camera::Mei(mei_camera())
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn malformed_files_name_file_and_line() {
    let cases = [
        // Missing key: reported at its section.
        (
            "model_type: PINHOLE\nimage_width: 752\nimage_height: 480\nprojection_parameters:\n   fx: 1\n   fy: 1\n   cx: 1\ndistortion_parameters:\n   k1: 0\n   k2: 0\n   p1: 0\n   p2: 0\n",
            5,
            "cy",
        ),
        // Bad number.
        (
            "model_type: PINHOLE\nimage_width: 75x2\nimage_height: 480\n",
            2,
            "integer",
        ),
        // Unknown model.
        ("model_type: OCAM\nimage_width: 1\nimage_height: 1\n", 1, "unsupported"),
        // Scaramuzza: a missing section, an unknown coefficient, a singular affine part.
        (
            "model_type: scaramuzza\nimage_width: 1\nimage_height: 1\npoly_parameters:\n   p0: -200\n   p1: 0\n   p2: 0\n   p3: 0\n   p4: 0\n",
            1,
            "inv_poly_parameters",
        ),
        (
            "model_type: scaramuzza\nimage_width: 1\nimage_height: 1\npoly_parameters:\n   p0: -200\n   p1: 0\n   p2: 0\n   p3: 0\n   p4: 0\ninv_poly_parameters:\n   p0: 314\n   p20: 1\n",
            12,
            "p20",
        ),
        (
            "model_type: scaramuzza\nimage_width: 1\nimage_height: 1\npoly_parameters:\n   p0: -200\n   p1: 0\n   p2: 0\n   p3: 0\n   p4: 0\ninv_poly_parameters:\n   p0: 314\n   p1: 200\naffine_parameters:\n   ac: 1\n   ad: 1\n   ae: 1\n   cx: 0\n   cy: 0\n",
            1,
            "affine",
        ),
        // Syntax.
        ("model_type: PINHOLE\n  oops: 1\n", 2, "indentation"),
        // Zero focal length.
        (
            "model_type: PINHOLE\nimage_width: 752\nimage_height: 480\nprojection_parameters:\n   fx: 0\n   fy: 1\n   cx: 1\n   cy: 1\ndistortion_parameters:\n   k1: 0\n   k2: 0\n   p1: 0\n   p2: 0\n",
            1,
            "focal",
        ),
    ];
    for (text, line, needle) in cases {
        let e = parse_camera_yaml(text, "cam.yaml").unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with(&format!("cam.yaml:{line}: ")), "{msg}");
        assert!(msg.contains(needle), "{msg}");
    }
    let missing = read_camera_yaml("/nonexistent/cam.yaml").unwrap_err();
    assert!(matches!(missing, CameraError::Io { .. }));
}

#[test]
fn reads_a_camodocal_scaramuzza_file() {
    let cam = scaramuzza_camera();
    let mut text = String::from(
        "%YAML:1.0\n---\nmodel_type: scaramuzza\ncamera_name: cam0\nimage_width: 640\nimage_height: 480\npoly_parameters:\n",
    );
    for (i, a) in cam.poly().iter().enumerate() {
        text += &format!("   p{i}: {a:e}\n");
    }
    text += "inv_poly_parameters:\n";
    for (i, p) in cam.inv_poly().iter().enumerate() {
        text += &format!("   p{i}: {p:e}\n");
    }
    text += "affine_parameters:\n   ac: 1.002\n   ad: 0.001\n   ae: -0.0005\n   cx: 320.5\n   cy: 240.2\n";
    let read = parse_camera_yaml(&text, "ocam.yaml").unwrap();
    assert_eq!(read, Camera::Scaramuzza(cam.clone()));
    assert_eq!(read.model_name(), "SCARAMUZZA");
    // Centre scale ρ'(−π/2) = 200 px/rad, times (|c| + 1)/2.
    assert!((read.mean_focal_length() - 200.0 * 1.001).abs() < 1e-9);
    // The inverse polynomial beyond the written coefficients is zero (CamOdoCal reads
    // missing keys as 0).
    let short = text.replace("   p19:", "   #p19:");
    assert!(parse_camera_yaml(&short, "ocam.yaml").is_ok());
}

#[test]
fn scaramuzza_from_pinhole_matches_the_pinhole_near_the_axis() {
    let pinhole = PinholeRadtan::new(460.0, 455.0, 370.0, 250.0, [0.0; 5], (752, 480)).unwrap();
    let ocam = Scaramuzza::from_pinhole(460.0, 455.0, 370.0, 250.0, (752, 480));
    for p in [
        Vector3::new(0.05, -0.03, 1.0),
        Vector3::new(-0.2, 0.1, 1.0),
        Vector3::new(0.0, 0.0, 1.0),
    ] {
        let (a, b) = (pinhole.project(&p).unwrap(), ocam.project(&p).unwrap());
        // Truncated tan series: relative error ~ α¹¹ (6e-4 px at 13°).
        assert!((a - b).norm() < 1e-3, "{a} vs {b}");
        let f = ocam.lift(&b).unwrap();
        assert!((ocam.project(&f).unwrap() - b).norm() < 1e-10);
    }
    assert!((ocam.mean_focal_length() - 0.5 * 455.0 * (460.0 / 455.0 + 1.0)).abs() < 1e-9);
}

#[test]
fn scaramuzza_on_axis_jacobian_is_the_centre_scale() {
    let cam = scaramuzza_camera();
    let j = cam
        .project_with_jacobians(&Vector3::new(0.0, 0.0, 2.0))
        .unwrap();
    assert!(j.d_point.iter().all(|v| v.is_finite()));
    // ∂u/∂X = c ρ'(−π/2) / Z, ∂v/∂Y = ρ'(−π/2) / Z.
    assert!(
        (j.d_point[(0, 0)] - 1.002 * 200.0 / 2.0).abs() < 1e-9,
        "{}",
        j.d_point
    );
    assert!(
        (j.d_point[(1, 1)] - 200.0 / 2.0).abs() < 1e-9,
        "{}",
        j.d_point
    );
    assert!(cam.project(&Vector3::zeros()).is_err());
    assert!(cam.lift(&Vector2::new(f64::NAN, 1.0)).is_err());
}
