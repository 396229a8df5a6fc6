//! PnP comparison scenes and our results: writes random scenes (n points, pixel noise σ) with
//! the estimates of DLS, DLS + reprojection refinement and EPnP + Gauss–Newton, as JSON for
//! `benchmarks/peers/pnp_compare.py` (which adds OpenCV's SQPnP and EPnP + LM and prints the
//! table).
//!
//! ```text
//! cargo run --release -p vins --example pnp_compare -- /tmp/pnp_scenes.json [trials]
//! ```
//!
//! Camera: `f = 500 px`, principal point (320, 240); points `x, y ∈ [−2, 2]`, depth
//! `z ∈ [4, 8]` in the camera frame, the camera at a uniformly random orientation in the world.
//! Times are thread CPU time per call (µs), averaged over each (n, σ) group.
// Example binary: printing and exiting on failure is the interface.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::lie::Se3;
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};
use vins::geometry::{
    dls_pnp, dls_pnp_refined, epnp_refined, DlsOptions, PointObservation, RefineOptions,
};

const FOCAL: f64 = 500.0;

/// World points and their normalised observations.
type Scene = Vec<PointObservation>;

/// CPU time of this thread in microseconds (`/proc/thread-self/schedstat`, first field in ns):
/// wall-clock timings are meaningless on a shared, overloaded machine.
fn cpu_micros() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or(f64::NAN, |ns| ns * 1e-3)
}

/// Mean CPU time (µs) per call of `f` over the scenes of a group, repeated until at least
/// 50 ms of CPU time have been spent (the kernel's thread clock is coarse).
fn batch_micros(scenes: &[Scene], mut f: impl FnMut(&[PointObservation])) -> f64 {
    let t0 = cpu_micros();
    let mut calls = 0usize;
    while cpu_micros() - t0 < 50_000.0 || calls == 0 {
        for correspondences in scenes {
            f(correspondences);
            calls += 1;
        }
    }
    (cpu_micros() - t0) / calls as f64
}

/// Standard normal sample (the project's test helper).
fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    factorgraph::testing::gaussian(rng, 1.0)
}

fn random_rotation(rng: &mut ChaCha8Rng) -> UnitQuaternion<f64> {
    // Uniform on SO(3): a normalised 4-D Gaussian.
    let q = nalgebra::Quaternion::new(gauss(rng), gauss(rng), gauss(rng), gauss(rng));
    UnitQuaternion::from_quaternion(q)
}

fn rms_px(t_cw: &Se3, pw: &[Vector3<f64>], obs: &[Vector3<f64>]) -> f64 {
    let s: f64 = pw
        .iter()
        .zip(obs)
        .map(|(p, o)| {
            let c = t_cw.act(p);
            if c.z <= 0.0 {
                return 1e6;
            }
            (c.x / c.z - o.x).powi(2) + (c.y / c.z - o.y).powi(2)
        })
        .sum();
    FOCAL * (s / pw.len() as f64).sqrt()
}

fn errors(est: &Se3, truth: &Se3) -> (f64, f64) {
    let rot = est.rotation.angle_to(&truth.rotation).to_degrees();
    let trans = 100.0 * (est.translation - truth.translation).norm() / truth.translation.norm();
    (rot, trans)
}

fn result(
    name: &str,
    est: Option<Se3>,
    micros: f64,
    truth: &Se3,
    pw: &[Vector3<f64>],
    obs: &[Vector3<f64>],
) -> Value {
    match est {
        Some(e) => {
            let (r, t) = errors(&e, truth);
            json!({"method": name, "ok": true, "rot_deg": r, "trans_pct": t,
                   "rms_px": rms_px(&e, pw, obs), "micros": micros})
        }
        None => json!({"method": name, "ok": false, "micros": micros}),
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let out = args
        .get(1)
        .cloned()
        .unwrap_or_else(|| "/tmp/pnp_scenes.json".into());
    let trials: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(50);
    let mut rng = ChaCha8Rng::seed_from_u64(2011);
    let mut scenes = Vec::new();
    let refine = RefineOptions::default();
    let dls_opts = DlsOptions::default();
    for n in [4usize, 6, 10, 20, 50, 100] {
        for sigma_px in [0.0, 0.5, 1.0, 2.0] {
            let mut group = Vec::with_capacity(trials);
            for _ in 0..trials {
                let r_cw = random_rotation(&mut rng);
                let c_w = Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng));
                let truth = Se3::new(r_cw, -(r_cw * c_w));
                let inv = truth.inverse();
                let mut pw = Vec::with_capacity(n);
                let mut obs = Vec::with_capacity(n);
                for _ in 0..n {
                    let pc = Vector3::new(
                        rng.random_range(-2.0..2.0),
                        rng.random_range(-2.0..2.0),
                        rng.random_range(4.0..8.0),
                    );
                    pw.push(inv.act(&pc));
                    let s = sigma_px / FOCAL;
                    obs.push(Vector3::new(
                        pc.x / pc.z + s * gauss(&mut rng),
                        pc.y / pc.z + s * gauss(&mut rng),
                        1.0,
                    ));
                }
                let correspondences: Scene = pw.iter().copied().zip(obs.iter().copied()).collect();
                let dls = dls_pnp(&correspondences, &dls_opts).ok().map(|s| s.pose);
                let dls_ref = dls_pnp_refined(&correspondences, &dls_opts, &refine, 4)
                    .ok()
                    .map(|r| r.pose);
                let epnp = epnp_refined(&correspondences, &refine).ok().map(|r| r.pose);
                let q = truth.rotation;
                scenes.push(json!({
                    "n": n, "sigma_px": sigma_px, "focal": FOCAL, "cx": 320.0, "cy": 240.0,
                    "points_w": pw.iter().map(|p| [p.x, p.y, p.z]).collect::<Vec<_>>(),
                    "uv": obs.iter().map(|o| [o.x, o.y]).collect::<Vec<_>>(),
                    "truth_q_wxyz": [q.w, q.i, q.j, q.k],
                    "truth_t": [truth.translation.x, truth.translation.y, truth.translation.z],
                    "results": [
                        result("DLS", dls, 0.0, &truth, &pw, &obs),
                        result("DLS + LM", dls_ref, 0.0, &truth, &pw, &obs),
                        result("EPnP + LM (ours)", epnp, 0.0, &truth, &pw, &obs),
                    ],
                }));
                group.push(correspondences);
            }
            let times = [
                batch_micros(&group, |c| {
                    let _ = dls_pnp(c, &dls_opts);
                }),
                batch_micros(&group, |c| {
                    let _ = dls_pnp_refined(c, &dls_opts, &refine, 4);
                }),
                batch_micros(&group, |c| {
                    let _ = epnp_refined(c, &refine);
                }),
            ];
            let start = scenes.len() - group.len();
            for scene in &mut scenes[start..] {
                for (k, t) in times.iter().enumerate() {
                    scene["results"][k]["micros"] = json!(t);
                }
            }
        }
    }
    std::fs::write(
        &out,
        serde_json::to_string(&json!({"scenes": scenes})).unwrap(),
    )
    .unwrap();
    println!("wrote {} scenes to {out}", scenes.len());
}
