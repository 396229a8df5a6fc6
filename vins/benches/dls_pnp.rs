//! DLS PnP timing: one call of `dls_pnp` (all critical points; adaptive frame, the default,
//! and the four fixed frames) on a random scene with 1 px noise, for n = 3, 10, 100; EPnP + Gauss–Newton
//! for reference.
// `criterion_group!` generates an undocumented public function.
#![allow(missing_docs)]

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use vins::geometry::{
    dls_pnp, epnp_refined, DlsFrames, DlsOptions, PointObservation, RefineOptions,
};

/// World points x, y ∈ [−2, 2], z ∈ [4, 8] seen by a camera with a small rotation, 1 px noise
/// at f = 500.
fn scene(n: usize, seed: u64) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let axis = Vector3::new(
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
        rng.random_range(-1.0..1.0),
    );
    let r: Matrix3<f64> = Rotation3::new(axis * 0.3).into_inner();
    let t = Vector3::new(0.3, -0.2, 0.5);
    let sigma = 1.0 / 500.0;
    let mut pw = Vec::with_capacity(n);
    let mut obs = Vec::with_capacity(n);
    for _ in 0..n {
        let p = Vector3::new(
            rng.random_range(-2.0..2.0),
            rng.random_range(-2.0..2.0),
            rng.random_range(4.0..8.0),
        );
        let c = r * p + t;
        obs.push(Vector3::new(
            c.x / c.z + sigma * rng.random_range(-1.7..1.7),
            c.y / c.z + sigma * rng.random_range(-1.7..1.7),
            1.0,
        ));
        pw.push(p);
    }
    (pw, obs)
}

fn bench_dls(c: &mut Criterion) {
    let four = DlsOptions {
        frames: DlsFrames::FourFixed,
        ..Default::default()
    };
    for n in [3usize, 10, 100] {
        let (pw, obs) = scene(n, 7 + n as u64);
        let data: Vec<PointObservation> = pw.into_iter().zip(obs).collect();
        c.bench_function(&format!("dls_pnp n={n}"), |b| {
            b.iter(|| dls_pnp(black_box(&data), &DlsOptions::default()))
        });
        c.bench_function(&format!("dls_pnp four frames n={n}"), |b| {
            b.iter(|| dls_pnp(black_box(&data), &four))
        });
        if n >= 4 {
            c.bench_function(&format!("epnp + gauss-newton n={n}"), |b| {
                b.iter(|| epnp_refined(black_box(&data), &RefineOptions::default()))
            });
        }
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(2));
    targets = bench_dls
}
criterion_main!(benches);
