//! Criterion benches of IMU preintegration on the real EuRoC V1_01_easy IMU stream
//! (`../shared/data/vio/euroc_V1_01_easy_micro/mav0/imu0/data.csv`, 200 Hz): one `push` per
//! sample with covariance and bias Jacobians, and with `propagate_uncertainty = false`
//! (deltas only). Each iteration preintegrates 1 s (200 samples) from the stream; criterion's
//! throughput is per sample. The GTSAM peer is `benchmarks/peers/gtsam_imu.py`.
//!
//! Run: `cargo bench -p benchmarks --bench imu`. Skipped with a message when the file is absent.
#![allow(missing_docs)] // criterion_group! generates an undocumented function

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use factors::imu::{ImuBias, ImuPreintegration, ImuSample, PreintegrationParams, Timestamp};
use nalgebra::Vector3;

const WINDOW: usize = 200;

fn imu_csv() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/vio/euroc_V1_01_easy_micro/mav0/imu0/data.csv")
}

/// EuRoC rows `t_ns, ω (3), a (3)`, absolute nanosecond timestamps as they are.
fn read_samples() -> Result<Vec<ImuSample>, String> {
    let path = imu_csv();
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        if line.starts_with('#') || line.trim().is_empty() {
            continue;
        }
        let bad = || format!("{}:{}: malformed IMU row", path.display(), n + 1);
        let mut it = line.split(',').map(str::trim);
        let t: i64 = it.next().and_then(|v| v.parse().ok()).ok_or_else(bad)?;
        let v: Vec<f64> = it
            .map(|v| v.parse().map_err(|_| bad()))
            .collect::<Result<_, _>>()?;
        if v.len() != 6 {
            return Err(bad());
        }
        out.push(ImuSample {
            time: Timestamp::from_nanos(t),
            accel: Vector3::new(v[3], v[4], v[5]),
            gyro: Vector3::new(v[0], v[1], v[2]),
        });
    }
    Ok(out)
}

fn bench(c: &mut Criterion) {
    let samples = match read_samples() {
        Ok(s) if s.len() > 10 * WINDOW => s,
        Ok(_) => {
            eprintln!("skipping imu benches: too few samples");
            return;
        }
        Err(e) => {
            eprintln!("skipping imu benches: {e}");
            return;
        }
    };
    let bias = ImuBias {
        accel: Vector3::new(-0.0226, 0.1236, 0.0812),
        gyro: Vector3::new(-0.0021, 0.0208, 0.0761),
    };
    let mut group = c.benchmark_group("imu_preintegration");
    group.throughput(Throughput::Elements(WINDOW as u64));
    for (name, propagate_uncertainty) in
        [("push_with_covariance", true), ("push_deltas_only", false)]
    {
        let params = PreintegrationParams {
            propagate_uncertainty,
            ..Default::default()
        };
        let mut start = 0;
        group.bench_function(name, |b| {
            b.iter_batched(
                || {
                    start = (start + WINDOW) % (samples.len() - WINDOW - 1);
                    let pre = ImuPreintegration::new(samples[start], bias, params);
                    (pre, &samples[start + 1..=start + WINDOW])
                },
                |(pre, window)| {
                    let Ok(mut pre) = pre else { return None };
                    for s in window {
                        pre.push(*s).ok()?;
                    }
                    Some(pre.delta_position())
                },
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
