//! Air: quadratic drag and wind with gusts.
//!
//! Gusts follow the Dryden spectrum's first-order shape: per axis a Gauss-Markov process with
//! time constant L / V (turbulence length over the mean air speed seen, at least 1 m/s) and
//! stationary standard deviation `gust_std_m_s`, discretised exactly. The field is uniform in space.

use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

use super::body::V3;
use super::config::AirConfig;

/// Quadratic drag force for `cd_area_m2` moving at `air_vel` relative to the air.
pub fn quadratic_drag(density_kg_m3: f64, cd_area_m2: f64, air_vel: &V3) -> V3 {
    -air_vel * (0.5 * density_kg_m3 * cd_area_m2 * air_vel.norm())
}

#[derive(Debug, Clone)]
pub struct Wind {
    mean: V3,
    gust: V3,
    std: f64,
    a: f64,
    b: f64,
}

impl Wind {
    pub fn new(cfg: &AirConfig, dt_s: f64) -> Self {
        let mean = V3::from(cfg.wind_ned_m_s);
        let tau = cfg.gust_length_m / mean.norm().max(1.0);
        let a = (-dt_s / tau).exp();
        Self {
            mean,
            gust: V3::zeros(),
            std: cfg.gust_std_m_s,
            a,
            b: cfg.gust_std_m_s * (1.0 - a * a).sqrt(),
        }
    }

    /// Advances the gust process one step.
    pub fn step(&mut self, rng: &mut StdRng) {
        if self.std > 0.0 {
            for k in 0..3 {
                let n: f64 = StandardNormal.sample(rng);
                self.gust[k] = self.a * self.gust[k] + self.b * n;
            }
        }
    }

    /// Wind velocity now, NED.
    pub fn velocity_ned(&self) -> V3 {
        self.mean + self.gust
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn gusts_have_the_configured_spread_and_mean() {
        let cfg = AirConfig {
            density_kg_m3: 1.225,
            wind_ned_m_s: [2.0, 0.0, 0.0],
            gust_std_m_s: 0.5,
            gust_length_m: 2.0,
            load_drag_cd_area_m2: 0.0,
            rotor_drag_coeff: 0.0,
        };
        let mut w = Wind::new(&cfg, 0.01);
        let mut rng = StdRng::seed_from_u64(7);
        let (mut sum, mut sq, n) = (0.0, 0.0, 200_000);
        for _ in 0..n {
            w.step(&mut rng);
            let v = w.velocity_ned().x - 2.0;
            sum += v;
            sq += v * v;
        }
        let mean = sum / n as f64;
        let std = (sq / n as f64 - mean * mean).sqrt();
        assert!(mean.abs() < 0.05, "{mean}");
        assert!((std - 0.5).abs() < 0.05, "{std}");
    }

    #[test]
    fn drag_opposes_motion_quadratically() {
        let f1 = quadratic_drag(1.225, 0.1, &V3::new(1.0, 0.0, 0.0));
        let f2 = quadratic_drag(1.225, 0.1, &V3::new(2.0, 0.0, 0.0));
        assert!(f1.x < 0.0 && (f2.x / f1.x - 4.0).abs() < 1e-12);
    }
}
