//! Zero-phase smoothing and differentiation of a measured track: a local quadratic least-squares
//! fit (Savitzky–Golay on irregular samples). Noise on the drones' measured motion would otherwise
//! become the model's input, and noise on the load's would become its restart velocity.

use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};

/// Value and rate of a track at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFit {
    pub value: Vector3<f64>,
    pub rate: Vector3<f64>,
}

/// Fits `a + b τ + c τ²` (τ = t_k - t) to the samples `values(k)` (None: a sample to leave out)
/// taken at `times` (ascending, seconds) within `half_width_s` of `t`, and returns `a` and `b`.
/// None with fewer than three samples there. With exactly three evenly spaced samples it is the
/// parabola through them, whose slope is the central difference.
pub fn local_quadratic(
    times: &[f64],
    values: impl Fn(usize) -> Option<Vector3<f64>>,
    t: f64,
    half_width_s: f64,
) -> Option<LocalFit> {
    let first = times.partition_point(|&x| x < t - half_width_s);
    let last = times.partition_point(|&x| x <= t + half_width_s);
    // Powers of τ / half_width (in [-1, 1], which keeps the normal equations well conditioned).
    let mut s = [0.0f64; 5];
    let mut r = [Vector3::zeros(); 3];
    let mut n = 0usize;
    for (k, &tk) in times.iter().enumerate().take(last).skip(first) {
        let Some(y) = values(k) else { continue };
        let u = (tk - t) / half_width_s;
        let mut p = 1.0;
        for (j, sj) in s.iter_mut().enumerate() {
            *sj += p;
            if j < 3 {
                r[j] += y * p;
            }
            p *= u;
        }
        n += 1;
    }
    if n < 3 {
        return None;
    }
    let normal = Matrix3::new(s[0], s[1], s[2], s[1], s[2], s[3], s[2], s[3], s[4]);
    let inverse = normal.try_inverse()?;
    let coefficient = |row: usize| r[0] * inverse[(row, 0)] + r[1] * inverse[(row, 1)] + r[2] * inverse[(row, 2)];
    Some(LocalFit {
        value: coefficient(0),
        rate: coefficient(1) / half_width_s,
    })
}

/// Fits a cubic `a + b τ + c τ² + d τ³` (τ = t_k - t) to both the positions `pos(k)` and the
/// velocities `vel(k)` sampled at `times` within `half_width_s` of `t` (weighted by the inverse
/// variance of each, `pos_sigma` and `vel_sigma`, one axis), and returns `a` and `b`. Where the
/// velocities are the more precise, they give the track's shape and the positions little more than
/// its offset, so the fitted positions move as the measured velocities say rather than with the
/// positions' noise. None with fewer than two samples of each there.
pub fn local_cubic_with_velocity(
    times: &[f64],
    pos: impl Fn(usize) -> Option<Vector3<f64>>,
    vel: impl Fn(usize) -> Option<Vector3<f64>>,
    (pos_sigma, vel_sigma): (f64, f64),
    t: f64,
    half_width_s: f64,
) -> Option<LocalFit> {
    let first = times.partition_point(|&x| x < t - half_width_s);
    let last = times.partition_point(|&x| x <= t + half_width_s);
    // A velocity times the half width is in the positions' units: weigh it by that variance.
    let floor = 1e-9;
    let w_pos = 1.0 / pos_sigma.max(floor).powi(2);
    let w_vel = 1.0 / (vel_sigma * half_width_s).max(floor).powi(2);
    let mut normal = Matrix4::zeros();
    let mut rhs = [Vector3::zeros(); 4];
    let (mut n_pos, mut n_vel) = (0usize, 0usize);
    let mut add = |row: Vector4<f64>, y: Vector3<f64>, w: f64| {
        normal += row * row.transpose() * w;
        for (j, r) in rhs.iter_mut().enumerate() {
            *r += y * (row[j] * w);
        }
    };
    for (k, &tk) in times.iter().enumerate().take(last).skip(first) {
        let u = (tk - t) / half_width_s;
        if let Some(y) = pos(k) {
            add(Vector4::new(1.0, u, u * u, u * u * u), y, w_pos);
            n_pos += 1;
        }
        if let Some(v) = vel(k) {
            add(Vector4::new(0.0, 1.0, 2.0 * u, 3.0 * u * u), v * half_width_s, w_vel);
            n_vel += 1;
        }
    }
    if n_pos < 2 || n_vel < 2 {
        return None;
    }
    let inverse = normal.try_inverse()?;
    let coefficient = |row: usize| (0..4).fold(Vector3::zeros(), |acc, j| acc + rhs[j] * inverse[(row, j)]);
    Some(LocalFit {
        value: coefficient(0),
        rate: coefficient(1) / half_width_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(rate_hz: f64, seconds: f64, f: impl Fn(f64) -> Vector3<f64>) -> (Vec<f64>, Vec<Vector3<f64>>) {
        let times: Vec<f64> = (0..(seconds * rate_hz) as usize).map(|k| k as f64 / rate_hz).collect();
        let values = times.iter().map(|&t| f(t)).collect();
        (times, values)
    }

    /// A track of deterministic pseudo-noise, uniform in [-amplitude, amplitude] on each axis (a
    /// linear congruential sequence from `seed`).
    fn noise_track(rate_hz: f64, seconds: f64, amplitude: f64, seed: u64) -> (Vec<f64>, Vec<Vector3<f64>>) {
        let mut state = seed;
        let mut noise = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (((state >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0) * amplitude
        };
        let (times, mut values) = track(rate_hz, seconds, |_| Vector3::zeros());
        for v in &mut values {
            *v = Vector3::new(noise(), noise(), noise());
        }
        (times, values)
    }

    #[test]
    fn a_quadratic_track_is_fitted_exactly_between_and_on_samples() {
        let f = |t: f64| Vector3::new(1.0 + 2.0 * t - 0.5 * t * t, -t * t, 3.0);
        let (times, values) = track(50.0, 4.0, f);
        for t in [1.0, 1.013, 2.5] {
            let fit = local_quadratic(&times, |k| Some(values[k]), t, 0.3).expect("enough samples");
            assert!((fit.value - f(t)).norm() < 1e-9, "{t}: {:?}", fit.value);
            let rate = Vector3::new(2.0 - t, -2.0 * t, 0.0);
            assert!((fit.rate - rate).norm() < 1e-9, "{t}: {:?}", fit.rate);
        }
    }

    #[test]
    fn three_even_samples_give_the_central_difference() {
        let (times, values) = track(10.0, 1.0, |t| Vector3::new((3.0 * t).sin(), t.powi(3), 0.0));
        let fit = local_quadratic(&times, |k| Some(values[k]), 0.5, 0.15).expect("three samples");
        let central = (values[6] - values[4]) / 0.2;
        assert!((fit.rate - central).norm() < 1e-12);
        assert!((fit.value - values[5]).norm() < 1e-12);
    }

    #[test]
    fn white_noise_is_reduced_as_the_fit_predicts() {
        let sigma = 1.0 / 3f64.sqrt();
        let (times, values) = noise_track(50.0, 200.0, 1.0, 12345);
        let (mut value_sq, mut rate_sq, mut n) = (0.0, 0.0, 0.0);
        for k in (20..times.len() - 20).step_by(3) {
            let fit = local_quadratic(&times, |j| Some(values[j]), times[k], 0.3).expect("samples");
            value_sq += fit.value.x.powi(2);
            rate_sq += fit.rate.x.powi(2);
            n += 1.0;
        }
        // 31 samples: the centre value's variance is 3 (3 N^2 - 7) / (4 N (N^2 - 4)) sigma^2, the
        // slope's sigma^2 / sum(tau^2).
        let m = 31.0f64;
        let value_expected = sigma * (3.0 * (3.0 * m * m - 7.0) / (4.0 * m * (m * m - 4.0))).sqrt();
        let sum_tau2: f64 = (-15..=15).map(|j| (j as f64 * 0.02).powi(2)).sum();
        let rate_expected = sigma / sum_tau2.sqrt();
        let value_rms = (value_sq / n).sqrt();
        let rate_rms = (rate_sq / n).sqrt();
        assert!(
            (value_rms / value_expected - 1.0).abs() < 0.1,
            "{value_rms} vs {value_expected}"
        );
        assert!(
            (rate_rms / rate_expected - 1.0).abs() < 0.1,
            "{rate_rms} vs {rate_expected}"
        );
    }

    #[test]
    fn a_cubic_track_and_its_velocities_are_fitted_exactly() {
        let f = |t: f64| Vector3::new(1.0 + 2.0 * t - 0.5 * t.powi(3), -t * t, 3.0);
        let df = |t: f64| Vector3::new(2.0 - 1.5 * t * t, -2.0 * t, 0.0);
        let (times, values) = track(100.0, 4.0, f);
        for t in [1.0, 1.013, 2.5] {
            let fit = local_cubic_with_velocity(
                &times,
                |k| Some(values[k]),
                |k| Some(df(times[k])),
                (0.003, 0.003),
                t,
                0.3,
            )
            .expect("enough samples");
            assert!((fit.value - f(t)).norm() < 1e-9, "{t}: {:?}", fit.value);
            assert!((fit.rate - df(t)).norm() < 1e-9, "{t}: {:?}", fit.rate);
        }
    }

    #[test]
    fn exact_velocities_leave_the_positions_only_their_offset() {
        // Millimetre noise on the positions of a body at rest, its velocities exact: the track's
        // shape comes from the velocities alone, so the fitted position is the window's mean (a
        // box filter), and the fitted rate is exact.
        let (times, values) = noise_track(100.0, 60.0, 1e-3, 99);
        let fit = |t: f64| {
            local_cubic_with_velocity(
                &times,
                |k| Some(values[k]),
                |_| Some(Vector3::zeros()),
                (6e-4, 1e-9),
                t,
                0.3,
            )
            .expect("samples")
        };
        let (mut second_sq, mut rate_sq, mut n) = (0.0, 0.0, 0.0);
        for k in 0..500 {
            // On the samples, so each window holds 61 of them.
            let t = times[100 + 10 * k];
            second_sq += (fit(t - 0.1).value - fit(t).value * 2.0 + fit(t + 0.1).value).x.powi(2);
            rate_sq += fit(t).rate.norm_squared();
            n += 1.0;
        }
        // Windows 10 samples apart: the second difference of box means is 40 samples' noise / 61.
        let expected = 1e-3 / 3f64.sqrt() * 40f64.sqrt() / 61.0;
        let second = (second_sq / n).sqrt();
        assert!((second / expected - 1.0).abs() < 0.1, "{second} vs {expected}");
        assert!((rate_sq / n).sqrt() < 1e-6);
    }

    #[test]
    fn left_out_samples_and_sparse_tracks() {
        let (times, values) = track(10.0, 2.0, |t| Vector3::new(t, 0.0, 0.0));
        // Two samples in reach: no fit.
        assert!(local_quadratic(&times, |k| Some(values[k]), 0.05, 0.06).is_none());
        // The middle sample left out, its neighbours and theirs still fit the line.
        let fit = local_quadratic(&times, |k| (k != 10).then(|| values[k]), 1.0, 0.25).expect("four samples");
        assert!((fit.value.x - 1.0).abs() < 1e-12 && (fit.rate.x - 1.0).abs() < 1e-12);
    }
}
