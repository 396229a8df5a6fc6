//! Images in, states out, on the real static EuRoC excerpt (issues 13 and 15): the front end
//! tracks the 95 cam0 images of `euroc_V1_01_easy_micro` (4.7 s, the MAV standing on the
//! ground), the estimator reads them with the real IMU and must report the stationary start,
//! never start tracking without motion, and never produce a non-finite state.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use factorgraph::testing::shared_data;
use vins::camera::read_euroc_sensor_yaml;
use vins::dataset::read_euroc;
use vins::estimator::{Estimator, EstimatorConfig, EstimatorStatus, EventKind};
use vins::frontend::{track_euroc_camera, TrackerOptions};

#[test]
#[cfg_attr(not(shared_data), ignore = "needs ../shared/data")]
fn static_start_on_real_images_is_reported_and_does_not_diverge() {
    let root = shared_data("vio/euroc_V1_01_easy_micro");
    let sequence = read_euroc(&root).expect("EuRoC folder");
    let frames = track_euroc_camera(
        &root,
        "cam0",
        sequence.time_origin_ns,
        TrackerOptions::default(),
    )
    .expect("front end");
    // 95 images at 20 Hz, published at VINS-Mono's 10 Hz (`TrackerOptions::publish_rate_hz`).
    assert_eq!(frames.len(), 48);
    let sensor = read_euroc_sensor_yaml(root.join("mav0/cam0/sensor.yaml")).unwrap();
    let config = EstimatorConfig {
        t_bc: sensor.body_from_sensor,
        ..Default::default()
    };
    let mut estimator = Estimator::new(config).expect("estimator");
    let (mut next, mut stationary_at, mut tracking) = (0, None, 0);
    for frame in &frames {
        while let Some(s) = sequence.imu.get(next) {
            next += 1;
            if let Some(state) = estimator.push_imu(*s) {
                assert!(state.t_wb.translation.iter().all(|v| v.is_finite()));
            }
            if s.time.as_seconds() >= frame.t {
                break;
            }
        }
        let r = estimator.push_frame(frame);
        if let Some(s) = r.state {
            assert!(
                s.t_wb.translation.iter().all(|v| v.is_finite()),
                "t = {}",
                frame.t
            );
        }
        if matches!(r.status, EstimatorStatus::Tracking) {
            tracking += 1;
        }
        for e in estimator.drain_events() {
            if matches!(e.kind, EventKind::StationaryStart { .. }) {
                stationary_at.get_or_insert(e.t);
            }
            assert!(
                !matches!(e.kind, EventKind::Reset { .. }),
                "unexpected reset: {e}"
            );
        }
    }
    let first_frame = frames[0].t;
    let at = stationary_at.expect("the stationary start is reported");
    // A full window (10 keyframes + the latest, 1.0 s at 10 Hz) is needed before the decision.
    assert!(at - first_frame < 1.5, "stationary reported at {at} s");
    // Without translation there is no parallax to initialise from.
    assert_eq!(tracking, 0, "tracking started without motion");
}
