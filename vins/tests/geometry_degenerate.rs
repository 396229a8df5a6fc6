//! Degenerate inputs of the geometry solvers are answered as errors, not as numbers.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::lie::Se3;
use nalgebra::{Matrix3, Vector3};
use vins::geometry::{
    p3p, sampson_distance, triangulate, triangulate_dlt, GeometryError, TriangulationOptions,
};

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
    assert!(matches!(p3p(&pw, &f), Err(GeometryError::Degenerate(_))));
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
