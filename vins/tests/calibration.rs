//! Calibration against OpenCV on its own chessboard samples, and synthetic recovery of known
//! intrinsics for every camera model.
#![allow(clippy::unwrap_used, clippy::expect_used)]
// The OpenCV numbers are pinned as printed (`%.17g`).
#![allow(clippy::excessive_precision)]

use factorgraph::lie::{exp_so3, Se3};
use nalgebra::{Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use vins::calibration::{
    calibrate_kind, Board, CalibrationModelKind, CalibrationOptions, Corner, CornerFile,
    ViewCorners,
};
use vins::camera::{CameraModel, KannalaBrandt, Mei, PinholeRadtan};

/// Printed by `benchmarks/peers/opencv_calibrate.py --corners data/calib/opencv_left_corners.txt`
/// (OpenCV 5.1.0 `calibrateCameraExtended`, default flags).
const OPENCV_RMS: f64 = 0.40800148623346316;
const OPENCV_INTRINSICS: [f64; 9] = [
    536.06537523293332,
    536.0081552011319,
    342.37039756834781,
    235.53241334219496,
    -0.26511712271421328,
    -0.046614763959065324,
    0.0018318965822874233,
    -0.00031472901897652448,
    0.2521798275985902,
];
const OPENCV_STD: [f64; 9] = [
    0.926403,
    0.970284,
    0.96988,
    1.06878,
    0.0116195,
    0.0906739,
    0.000234902,
    0.000297382,
    0.197152,
];

#[test]
fn matches_opencv_calibrate_camera_on_its_chessboard_samples() {
    let corners = CornerFile::read(factorgraph::testing::bundled_data(
        "calib/opencv_left_corners.txt",
    ))
    .unwrap();
    assert_eq!(corners.views.len(), 13);
    let res = calibrate_kind(
        CalibrationModelKind::PinholeRadtan,
        &corners,
        &CalibrationOptions::default(),
    )
    .unwrap();
    assert!(
        ((res.rms_px - OPENCV_RMS) / OPENCV_RMS).abs() < 1e-6,
        "rms {} vs {OPENCV_RMS}",
        res.rms_px
    );
    for i in 0..4 {
        let rel = ((res.intrinsics[i] - OPENCV_INTRINSICS[i]) / OPENCV_INTRINSICS[i]).abs();
        assert!(
            rel < 1e-5,
            "{}: {} vs {}",
            res.intrinsic_names[i],
            res.intrinsics[i],
            OPENCV_INTRINSICS[i]
        );
    }
    for i in 4..9 {
        // Distortion: same minimum to within its own uncertainty's 1e-3.
        let d = (res.intrinsics[i] - OPENCV_INTRINSICS[i]).abs();
        assert!(
            d < 1e-3 * OPENCV_STD[i],
            "{}: {} vs {}",
            res.intrinsic_names[i],
            res.intrinsics[i],
            OPENCV_INTRINSICS[i]
        );
    }
    for i in 0..9 {
        // OpenCV prints 6 significant digits.
        let rel = ((res.std_devs[i] - OPENCV_STD[i]) / OPENCV_STD[i]).abs();
        assert!(
            rel < 1e-4,
            "std {}: {} vs {}",
            res.intrinsic_names[i],
            res.std_devs[i],
            OPENCV_STD[i]
        );
    }
}

/// Views of a 9×6 board (3 cm squares) from poses spread like a hand-held calibration.
fn synthetic_corners(
    camera: &dyn CameraModel,
    num_views: usize,
    sigma_px: f64,
    seed: u64,
    spread_factor: f64,
) -> CornerFile {
    let board = Board {
        cols: 9,
        rows: 6,
        square: 0.03,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, sigma_px).unwrap();
    let centre = Vector3::new(0.12, 0.075, 0.0);
    let (w, h) = camera.image_size();
    let mut views = Vec::new();
    while views.len() < num_views {
        let rot = exp_so3(&Vector3::new(
            rng.random_range(-0.7..0.7),
            rng.random_range(-0.7..0.7),
            rng.random_range(-0.5..0.5),
        ));
        let depth = rng.random_range(0.25..0.6);
        let spread = rng.random_range(0.0..spread_factor) * depth;
        let offset = Vector3::new(
            rng.random_range(-1.0..1.0) * spread,
            rng.random_range(-0.7..0.7) * spread,
            depth,
        );
        let t_cb = Se3::new(rot, offset - rot * centre);
        let mut corners = Vec::new();
        for id in 0..board.num_corners() {
            let p = t_cb.act(&board.point(id));
            let Ok(uv) = camera.project(&p) else { continue };
            let uv = uv + Vector2::new(noise.sample(&mut rng), noise.sample(&mut rng));
            if uv.x >= 0.0 && uv.y >= 0.0 && uv.x < w as f64 && uv.y < h as f64 {
                corners.push(Corner { id, uv });
            }
        }
        if corners.len() == board.num_corners() {
            views.push(ViewCorners {
                view: views.len(),
                corners,
            });
        }
    }
    CornerFile {
        image_size: (w, h),
        board,
        views,
    }
}

fn check_recovery(kind: CalibrationModelKind, truth: &dyn CameraModel, seed: u64, spread: f64) {
    let sigma = 0.3;
    let corners = synthetic_corners(truth, 20, sigma, seed, spread);
    let res = calibrate_kind(kind, &corners, &CalibrationOptions::default()).unwrap();
    // The residual variance estimates σ² (χ² with m − n dof, a 5σ window).
    let m = 2 * res.num_observations;
    let n = res.intrinsics.len() + 6 * corners.views.len();
    let dof = (m - n) as f64;
    let chi2 = res.residual_variance * dof / (sigma * sigma);
    assert!(
        (chi2 - dof).abs() < 5.0 * (2.0 * dof).sqrt(),
        "{}: χ² {chi2} dof {dof}",
        res.model
    );
    // Every intrinsic within 4.5 of its standard deviations (9 parameters: P(any > 4.5σ) ≈ 6e-5).
    for (i, name) in res.intrinsic_names.iter().enumerate() {
        let z = (res.intrinsics[i] - truth.intrinsics()[i]) / res.std_devs[i];
        assert!(
            z.abs() < 4.5,
            "{} {name}: {} vs {} (std {}, z {z})",
            res.model,
            res.intrinsics[i],
            truth.intrinsics()[i],
            res.std_devs[i]
        );
    }
}

#[test]
fn synthetic_pinhole_radtan_recovers_known_intrinsics() {
    let truth = PinholeRadtan::new(
        610.0,
        605.0,
        322.0,
        241.0,
        [-0.28, 0.09, 8e-4, -5e-4, -0.01],
        (640, 480),
    )
    .unwrap();
    check_recovery(CalibrationModelKind::PinholeRadtan, &truth, 21, 0.3);
}

#[test]
fn synthetic_kannala_brandt_recovers_known_intrinsics() {
    let truth = KannalaBrandt::new(
        380.0,
        379.0,
        322.0,
        241.0,
        [0.02, -0.01, 0.004, -0.001],
        (640, 480),
    )
    .unwrap();
    check_recovery(CalibrationModelKind::KannalaBrandt, &truth, 22, 0.6);
}

#[test]
fn synthetic_mei_recovers_known_intrinsics() {
    // A wide field of view (γ/(1 + ξ) ≈ 160 px on 640×480, boards out to the image edges):
    // at narrow angles ξ is confounded with γ and k1 and the Jacobian is rank deficient.
    let truth = Mei::new(
        0.9,
        [-0.05, 0.01, 5e-4, -4e-4],
        300.0,
        298.0,
        322.0,
        241.0,
        (640, 480),
    )
    .unwrap();
    check_recovery(CalibrationModelKind::Mei, &truth, 23, 1.2);
}
