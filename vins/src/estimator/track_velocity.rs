//! The image velocity of a feature observation for the time-offset factor, taken from the
//! track's *other* observations so that it is independent of the observation's own noise.
//!
//! The time-offset factor ([`UnitSphereTdFactor`](factors::vision::UnitSphereTdFactor)) moves
//! the observation `m_k` along its velocity `v_k` by `t_d − t_{d,k}` and compares it with the
//! prediction: `r_k = π̂_k − m_k + (t_d − t_{d,k}) v_k`. A front end's velocity is the backward
//! difference `v_k = (m_k − m_{k−1}) / Δt` (VINS-Mono's feature tracker, the simulators). It
//! carries the noise `n_k` of `m_k` divided by `Δt`, the residual carries `−n_k`, and the
//! least-squares offset `δ = t_d − t_{d,k} = −Σ rₖ·vₖ / Σ vₖ·vₖ` is biased by
//!
//! ```text
//! E[δ] ≈ (2σ²/Δt) / (|v|² + 4σ²/Δt²)        (σ: per-axis noise on the normalised plane)
//! ```
//!
//! positive whatever the motion. At 1 px (σ = 1/458), Δt = 50 ms and |v| = 0.1 s⁻¹ (2.3 px per
//! frame) that is +11 ms: the drift of `t_d` to +18.5 ms on V1_01 with simulated tracks and no
//! true offset.
//!
//! The factor also takes the anchor observation `m_0` as exact: its noise `n_0` enters every
//! residual of the track (through the transfer), so a velocity computed from `m_0` biases `t_d`
//! in the same way. [`decorrelated_velocity`] therefore differences two observations that are
//! neither `m_k` nor the anchor: the neighbours `v_k = (m_{k+1} − m_{k−1}) / (t_{k+1} − t_{k−1})`
//! (second order, at `t_k`), at the ends of the track the two nearest such observations, and
//! for the anchor itself `m_1`, `m_2` (whose contributions to the two residuals they enter
//! cancel). A track too short for that (or with repeated times) gives a zero velocity: that
//! residual then carries no information on `t_d`, rather than a biased one.

use nalgebra::Vector2;

use super::feature_manager::TrackObservation;

/// The velocity (1/s, normalised plane) of observation `k` of a track (`observations[0]` its
/// anchor) computed from two observations other than `observations[k]` and the anchor (see the
/// module docs); zero when the track is too short for that, the times do not increase, or `k`
/// is out of range.
pub fn decorrelated_velocity(observations: &[TrackObservation], k: usize) -> Vector2<f64> {
    let n = observations.len();
    // Candidates: 1..n, without k.
    let pair = if k >= n {
        None
    } else if k == 0 {
        (n >= 3).then_some((1, 2))
    } else if k >= 2 && k + 1 < n {
        Some((k - 1, k + 1))
    } else if k == 1 {
        (n >= 4).then_some((2, 3))
    } else {
        // k = n − 1 ≥ 1: the two before it, not the anchor.
        (n >= 4).then_some((n - 3, n - 2))
    };
    let Some((a, b)) = pair else {
        return Vector2::zeros();
    };
    let (oa, ob) = (&observations[a], &observations[b]);
    let dt = ob.t - oa.t;
    if !(dt > 0.0 && dt.is_finite()) {
        return Vector2::zeros();
    }
    (ob.point.xy() - oa.point.xy()) / dt
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn observation(t: f64, x: f64, noise: f64) -> TrackObservation {
        TrackObservation {
            point: Vector3::new(x + noise, 0.1, 1.0),
            uv: Vector2::zeros(),
            velocity: Vector2::new(-1.0, -1.0),
            t,
            td: 0.0,
        }
    }

    #[test]
    fn velocity_of_a_linear_track_is_exact_and_ignores_the_observation_and_the_anchor() {
        // x = 0.2 t.
        let times = [0.0, 0.05, 0.15, 0.2, 0.3];
        let track = |errors: &[(usize, f64)]| -> Vec<TrackObservation> {
            times
                .iter()
                .enumerate()
                .map(|(k, &t)| {
                    let e = errors
                        .iter()
                        .find(|(i, _)| *i == k)
                        .map_or(0.0, |(_, e)| *e);
                    observation(t, 0.2 * t, e)
                })
                .collect()
        };
        let exact = Vector2::new(0.2, 0.0);
        let clean = track(&[]);
        for k in 0..clean.len() {
            let v = decorrelated_velocity(&clean, k);
            assert!((v - exact).norm() < 1e-12, "{k}: {v}");
        }
        // An error on observation k or on the anchor leaves v_k unchanged.
        for k in 1..times.len() {
            let noisy = track(&[(0, 0.01), (k, 0.01)]);
            let v = decorrelated_velocity(&noisy, k);
            assert!((v - exact).norm() < 1e-12, "{k}: {v}");
        }
        let noisy = track(&[(0, 0.01)]);
        assert!((decorrelated_velocity(&noisy, 0) - exact).norm() < 1e-12);
        // It does change the neighbours'.
        let noisy = track(&[(2, 0.01)]);
        assert!((decorrelated_velocity(&noisy, 1) - exact).norm() > 1e-3);
    }

    #[test]
    fn short_tracks_and_repeated_times_give_no_velocity() {
        let three = [
            observation(0.0, 0.0, 0.0),
            observation(0.05, 0.01, 0.0),
            observation(0.1, 0.02, 0.0),
        ];
        assert!((decorrelated_velocity(&three, 0) - Vector2::new(0.2, 0.0)).norm() < 1e-12);
        assert_eq!(decorrelated_velocity(&three, 1), Vector2::zeros());
        assert_eq!(decorrelated_velocity(&three, 2), Vector2::zeros());
        assert_eq!(decorrelated_velocity(&three[..2], 1), Vector2::zeros());
        let repeated = [
            observation(0.0, 0.0, 0.0),
            observation(0.05, 0.01, 0.0),
            observation(0.05, 0.02, 0.0),
        ];
        assert_eq!(decorrelated_velocity(&repeated, 0), Vector2::zeros());
        assert_eq!(decorrelated_velocity(&three, 5), Vector2::zeros());
    }
}
