//! Degenerate inputs of the geometry solvers are answered as errors, not as numbers.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::lie::Se3;
use nalgebra::{Matrix3, Vector3};
use vins::geometry::{
    essential_8point, essential_five_point, p3p, recover_pose, sampson_distance, triangulate,
    triangulate_dlt, CheiralityOptions, GeometryError, TriangulationOptions,
};

/// The correspondences `(a[i], b[i])`.
fn zip(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    a.iter().copied().zip(b.iter().copied()).collect()
}

#[test]
fn dlt_with_identical_cameras_is_degenerate() {
    let pose = Se3::from_matrix_parts(Matrix3::identity(), Vector3::new(0.1, 0.2, 0.3));
    let obs = [Vector3::new(0.1, 0.0, 1.0), Vector3::new(0.1, 0.0, 1.0)];
    assert!(matches!(
        triangulate_dlt(&[pose, pose], &obs),
        Err(GeometryError::Degenerate(_))
    ));
}

#[test]
fn refinement_without_depth_check_returns_a_point_behind_the_camera() {
    let poses = [
        Se3::identity(),
        Se3::from_matrix_parts(Matrix3::identity(), Vector3::new(-1.0, 0.0, 0.0)),
    ];
    // The point (0.5, 0, -5) lies behind both cameras; bearings point away from it.
    let x = Vector3::new(0.5, 0.0, -5.0);
    let obs: Vec<Vector3<f64>> = poses.iter().map(|p| -p.transform_point(&x)).collect();
    let options = TriangulationOptions {
        refine: true,
        check_depth: false,
        min_parallax_deg: 0.0,
        ..TriangulationOptions::default()
    };
    let t = triangulate(&poses, &obs, &options).unwrap();
    assert!((t.point - x).norm() < 1e-9, "{}", t.point);
    let checked = TriangulationOptions {
        check_depth: true,
        ..options
    };
    assert_eq!(
        triangulate(&poses, &obs, &checked).unwrap_err(),
        GeometryError::NegativeDepth
    );
}

#[test]
fn p3p_with_identical_bearings_is_degenerate() {
    let pw = [
        Vector3::new(0.0, 0.0, 5.0),
        Vector3::new(1.0, 0.0, 5.0),
        Vector3::new(0.0, 1.0, 5.0),
    ];
    let f = [Vector3::new(0.0, 0.0, 1.0); 3];
    assert!(matches!(
        p3p(&pw.into_iter().zip(f).collect::<Vec<_>>()),
        Err(GeometryError::Degenerate(_))
    ));
}

#[test]
fn sampson_distance_of_a_zero_matrix_is_infinite() {
    let d = sampson_distance(
        &Matrix3::zeros(),
        &Vector3::new(0.1, 0.2, 1.0),
        &Vector3::new(0.0, 0.1, 1.0),
    );
    assert_eq!(d, f64::INFINITY);
}

/// Bearings whose squared norm overflows (finite components, `|f|² = ∞`) normalise to the zero
/// vector: they must be rejected as invalid input, not read as a pure rotation or a zero ray.
#[test]
fn bearings_near_overflow_are_invalid_input() {
    let huge = Vector3::new(1e200, 1e200, 1e200);
    let tiny = Vector3::new(1e-170, 1e-170, 1e-170);
    let x1: Vec<Vector3<f64>> = (0..8)
        .map(|k| Vector3::new(0.05 * k as f64, -0.03 * k as f64, 1.0))
        .collect();
    for bad in [huge, tiny] {
        let mut x2 = x1.clone();
        x2[3] = bad;
        assert!(
            matches!(
                essential_five_point(&zip(&x1, &x2)),
                Err(GeometryError::InvalidInput(_))
            ),
            "{bad}"
        );
        assert!(matches!(
            essential_8point(&zip(&x1, &x2)),
            Err(GeometryError::InvalidInput(_))
        ));
        let e = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        assert!(matches!(
            recover_pose(&e, &zip(&x1, &x2), &CheiralityOptions::default()),
            Err(GeometryError::InvalidInput(_))
        ));
        let poses = [
            Se3::identity(),
            Se3::from_matrix_parts(Matrix3::identity(), Vector3::new(-1.0, 0.0, 0.0)),
        ];
        assert!(matches!(
            triangulate(&poses, &[x1[0], bad], &TriangulationOptions::default()),
            Err(GeometryError::InvalidInput(_))
        ));
        let pw = [
            Vector3::new(0.0, 0.0, 5.0),
            Vector3::new(1.0, 0.0, 5.0),
            Vector3::new(0.0, 1.0, 5.0),
        ];
        assert!(matches!(
            p3p(&pw.into_iter().zip([x1[0], x1[1], bad]).collect::<Vec<_>>()),
            Err(GeometryError::InvalidInput(_))
        ));
    }
    // The same directions at unit scale are accepted.
    let mut x2 = x1.clone();
    x2[3] = huge / huge.x;
    assert!(!matches!(
        essential_8point(&zip(&x1, &x2)),
        Err(GeometryError::InvalidInput(_))
    ));
}
