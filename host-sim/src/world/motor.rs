//! Rotor speed dynamics: first-order lag, faster spinning up than down, saturated at the maximum.

/// One motor with its propeller.
#[derive(Debug, Clone, Copy)]
pub struct Motor {
    pub speed_rad_s: f64,
    alpha_up: f64,
    alpha_down: f64,
    max_rad_s: f64,
}

impl Motor {
    /// Exact discretisation of the first-order lag for a step `dt_s`.
    pub fn new(tau_up_s: f64, tau_down_s: f64, max_rad_s: f64, dt_s: f64) -> Self {
        Self {
            speed_rad_s: 0.0,
            alpha_up: 1.0 - (-dt_s / tau_up_s).exp(),
            alpha_down: 1.0 - (-dt_s / tau_down_s).exp(),
            max_rad_s,
        }
    }

    /// Advances one step towards the commanded speed (clamped to 0..max).
    pub fn step(&mut self, command_rad_s: f64) {
        let target = command_rad_s.clamp(0.0, self.max_rad_s);
        let alpha = if target > self.speed_rad_s {
            self.alpha_up
        } else {
            self.alpha_down
        };
        self.speed_rad_s += (target - self.speed_rad_s) * alpha;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn time_to_63_percent(tau_up: f64, tau_down: f64, from: f64, to: f64) -> f64 {
        let dt = 1e-4;
        let mut m = Motor::new(tau_up, tau_down, 1000.0, dt);
        m.speed_rad_s = from;
        let level = from + (to - from) * (1.0 - (-1.0f64).exp());
        let mut t = 0.0;
        while (m.speed_rad_s - level) * (to - from).signum() < 0.0 {
            m.step(to);
            t += dt;
        }
        t
    }

    #[test]
    fn step_up_reaches_63_percent_at_the_up_time_constant() {
        let t = time_to_63_percent(0.0125, 0.025, 0.0, 800.0);
        assert!((t - 0.0125).abs() < 2e-4, "{t}");
    }

    #[test]
    fn step_down_reaches_63_percent_at_the_down_time_constant() {
        let t = time_to_63_percent(0.0125, 0.025, 800.0, 100.0);
        assert!((t - 0.025).abs() < 2e-4, "{t}");
    }

    #[test]
    fn command_above_maximum_saturates() {
        let mut m = Motor::new(0.0125, 0.025, 1000.0, 0.001);
        for _ in 0..2000 {
            m.step(5000.0);
        }
        assert!((m.speed_rad_s - 1000.0).abs() < 1e-6);
    }
}
