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
//! [`decorrelated_velocity`] uses the central difference of the two neighbours,
//! `v_k = (m_{k+1} − m_{k−1}) / (t_{k+1} − t_{k−1})` (second order, at `t_k`, free of `n_k`);
//! at the ends of a track the difference of the two nearest other observations; for a track
//! of two observations (or repeated times) the front end's velocity, the only one there is.

use nalgebra::Vector2;

use super::feature_manager::TrackObservation;

/// The velocity (1/s, normalised plane) of observation `k` of `observations` computed without
/// `observations[k]` itself (see the module docs); `observations[k].velocity` when the track
/// has fewer than three observations or the times do not increase. `k` out of range gives a
/// zero velocity.
pub fn decorrelated_velocity(observations: &[TrackObservation], k: usize) -> Vector2<f64> {
    let Some(own) = observations.get(k) else {
        return Vector2::zeros();
    };
    let n = observations.len();
    if n < 3 {
        return own.velocity;
    }
    let (a, b) = if k == 0 {
        (1, 2)
    } else if k + 1 == n {
        (n - 3, n - 2)
    } else {
        (k - 1, k + 1)
    };
    let (oa, ob) = (&observations[a], &observations[b]);
    let dt = ob.t - oa.t;
    if !(dt > 0.0 && dt.is_finite()) {
        return own.velocity;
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
    fn velocity_of_a_linear_track_is_exact_and_ignores_the_observation_itself() {
        // x = 0.2 t, one observation displaced by a large error.
        let times = [0.0, 0.05, 0.15, 0.2, 0.3];
        let mut obs: Vec<TrackObservation> = times
            .iter()
            .map(|&t| observation(t, 0.2 * t, 0.0))
            .collect();
        for k in 0..obs.len() {
            let v = decorrelated_velocity(&obs, k);
            assert!((v - Vector2::new(0.2, 0.0)).norm() < 1e-12, "{k}: {v}");
        }
        // The error of observation 2 changes the velocities of its neighbours only.
        obs[2] = observation(0.15, 0.2 * 0.15, 0.01);
        let v = decorrelated_velocity(&obs, 2);
        assert!((v - Vector2::new(0.2, 0.0)).norm() < 1e-12, "{v}");
        assert!((decorrelated_velocity(&obs, 1) - Vector2::new(0.2, 0.0)).norm() > 1e-3);
    }

    #[test]
    fn short_tracks_and_repeated_times_keep_the_front_end_velocity() {
        let two = [observation(0.0, 0.0, 0.0), observation(0.05, 0.01, 0.0)];
        assert_eq!(decorrelated_velocity(&two, 1), two[1].velocity);
        let repeated = [
            observation(0.0, 0.0, 0.0),
            observation(0.05, 0.01, 0.0),
            observation(0.0, 0.02, 0.0),
        ];
        assert_eq!(decorrelated_velocity(&repeated, 1), repeated[1].velocity);
        assert_eq!(decorrelated_velocity(&two, 5), Vector2::zeros());
    }
}
