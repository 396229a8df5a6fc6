//! Marginalising the oldest state of a VIO-sized sliding window.
//!
//! 11 states (SE(3) pose + 9-D speed/biases), 200 inverse-depth landmarks (anchored round-robin
//! in the first 5 frames, each observed in the next 6 frames), a 15-D relative constraint between
//! consecutive states (IMU-factor shaped), and a dense prior from a previous marginalisation over
//! all poses. Marginalised: the oldest pose, its speed/biases and the 40 landmarks anchored in it
//! (VINS-Mono's MARGIN_OLD). Run on one core: `cargo bench -p solvers --bench marginalize`.
#![allow(missing_docs)] // criterion_group! generates an undocumented function

use criterion::{criterion_group, criterion_main, Criterion};
use factorgraph::loss::HuberLoss;
use factorgraph::manifold::Se3Manifold;
use factorgraph::{AutoDiffCostFunction, CostFunctor, ParameterBlockId, Problem, Scalar};
use nalgebra::Vector3;
use solvers::{marginalize, marginalize_in_place, MarginalizationOptions};

mod common;

use common::window::{conj, pose_at, quat, rotate, Relative, DT};

/// Inverse-depth projection: landmark with bearing `b` in anchor frame `a`, observed in `j`.
struct Projection {
    bearing: [f64; 3],
    uv: [f64; 2],
}

impl CostFunctor for Projection {
    const NUM_RESIDUALS: usize = 2;
    const PARAMETER_SIZES: &'static [usize] = &[7, 7, 1];
    fn evaluate<T: Scalar>(&self, p: &[&[T]], r: &mut [T]) -> bool {
        let (xa, xj, rho) = (p[0], p[1], p[2][0]);
        let b = self.bearing.map(T::from_f64);
        let pa = [b[0] / rho, b[1] / rho, b[2] / rho];
        let w = rotate(&quat(xa), pa);
        let w = [w[0] + xa[0], w[1] + xa[1], w[2] + xa[2]];
        let c = rotate(&conj(&quat(xj)), [w[0] - xj[0], w[1] - xj[1], w[2] - xj[2]]);
        r[0] = (c[0] / c[2] - self.uv[0]) * 460.0;
        r[1] = (c[1] / c[2] - self.uv[1]) * 460.0;
        true
    }
}

struct Window {
    problem: Problem,
    poses: Vec<ParameterBlockId>,
    speed_biases: Vec<ParameterBlockId>,
    landmarks: Vec<(usize, ParameterBlockId)>,
}

/// Frames `first..first + count`, landmarks anchored in `anchors` frames.
fn build() -> Window {
    let mut problem = Problem::new();
    let frames = 12; // frame 0 is marginalised first to create a dense prior
    let mut poses = Vec::new();
    let mut speed_biases = Vec::new();
    let truth: Vec<_> = (0..frames).map(|k| pose_at(k as f64)).collect();
    for (q, p) in &truth {
        let c = q.coords;
        let x = [p.x, p.y, p.z, c[0], c[1], c[2], c[3]];
        poses.push(
            problem
                .add_parameter_block_on(&x, Se3Manifold::decoupled())
                .unwrap_or_else(|e| panic!("{e}")),
        );
        speed_biases
            .push(problem.add_parameter_block(&[3.0, 0.1, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    }
    for k in 0..frames - 1 {
        let (qi, pi) = truth[k];
        let (_, pj) = truth[k + 1];
        let dp = qi.inverse() * (pj - pi - Vector3::new(3.0, 0.1, 0.1) * DT);
        let cost = AutoDiffCostFunction::<_, 32>::new(Relative {
            dp: [dp.x + 0.01, dp.y, dp.z],
            dv: [0.0, 0.0, 0.01],
        });
        problem
            .add_residual_block(
                cost,
                None,
                &[poses[k], speed_biases[k], poses[k + 1], speed_biases[k + 1]],
            )
            .unwrap_or_else(|e| panic!("{e}"));
    }
    // 30 landmarks anchored in frame 0 seen by every frame (they make the first prior dense),
    // then 200 anchored round-robin in frames 1..=5, each seen in the next 6 frames.
    let mut landmarks = Vec::new();
    let add_landmark = |problem: &mut Problem, l: usize, anchor: usize, seen: &[usize]| {
        let (qa, pa) = truth[anchor];
        let point = pa
            + qa * Vector3::new(
                (l as f64 * 0.37).sin() * 2.0,
                (l as f64 * 0.73).cos(),
                4.0 + (l % 7) as f64,
            );
        let local = qa.inverse() * (point - pa);
        let depth = local.norm();
        let bearing = local / depth;
        let id = problem.add_parameter_block(&[1.0 / depth * 1.05]);
        for &j in seen {
            let (qj, pj) = truth[j];
            let c = qj.inverse() * (point - pj);
            let cost = AutoDiffCostFunction::<_, 15>::new(Projection {
                bearing: [bearing.x, bearing.y, bearing.z],
                uv: [c.x / c.z + 0.001, c.y / c.z - 0.001],
            });
            problem
                .add_residual_block(
                    cost,
                    Some(Box::new(HuberLoss::new(1.0))),
                    &[poses[anchor], poses[j], id],
                )
                .unwrap_or_else(|e| panic!("{e}"));
        }
        (anchor, id)
    };
    let all: Vec<usize> = (1..frames).collect();
    for l in 0..30 {
        let lm = add_landmark(&mut problem, 1000 + l, 0, &all);
        landmarks.push(lm);
    }
    for l in 0..200 {
        let anchor = 1 + l % 5;
        let seen: Vec<usize> = (anchor + 1..(anchor + 7).min(frames)).collect();
        let lm = add_landmark(&mut problem, l, anchor, &seen);
        landmarks.push(lm);
    }
    Window {
        problem,
        poses,
        speed_biases,
        landmarks,
    }
}

fn removal_set(window: &Window, frame: usize) -> Vec<ParameterBlockId> {
    let mut v = vec![window.poses[frame], window.speed_biases[frame]];
    v.extend(
        window
            .landmarks
            .iter()
            .filter(|(a, _)| *a == frame)
            .map(|(_, id)| *id),
    );
    v
}

fn bench_marginalize(c: &mut Criterion) {
    faer::set_global_parallelism(faer::Par::Seq);
    let mut window = build();
    let options = MarginalizationOptions::default();
    // Warm-up step: marginalise frame 0 into a dense prior over frames 1..=11.
    let first = removal_set(&window, 0);
    marginalize_in_place(&mut window.problem, &first, &options).unwrap_or_else(|e| panic!("{e}"));
    let to_remove = removal_set(&window, 1);
    let prior =
        marginalize(&window.problem, &to_remove, &options).unwrap_or_else(|e| panic!("{e}"));
    eprintln!(
        "window: {} blocks, {} residual blocks; removing {} blocks ({} dims), prior over {} blocks \
         ({} dims, rank {})",
        window.problem.num_parameter_blocks(),
        window.problem.num_residual_blocks(),
        to_remove.len(),
        prior.removed_dimension(),
        prior.kept_blocks().len(),
        prior.tangent_dimension(),
        prior.rank()
    );
    c.bench_function("marginalize_oldest_state_vio_window", |b| {
        b.iter(|| marginalize(&window.problem, &to_remove, &options))
    });
}

criterion_group!(benches, bench_marginalize);
criterion_main!(benches);
