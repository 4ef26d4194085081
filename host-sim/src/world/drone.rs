//! The drone: X500 parameters, mixer, motors and the forces they make.

use super::body::V3;
use super::controller::ControlOutput;
use super::motor::Motor;

/// Airframe and propulsion parameters (PX4's Gazebo x500 model by default).
#[derive(Debug, Clone, PartialEq)]
pub struct DroneParams {
    pub mass_kg: f64,
    pub inertia_kg_m2: [f64; 3],
    /// Rotor positions in FRD (x, y), PX4 quad-x order: front right, back left, front left, back right.
    pub rotor_xy_m: [[f64; 2]; 4],
    /// +1 for counter-clockwise seen from above (its reaction yaws the body clockwise, +z in FRD).
    pub rotor_dir: [f64; 4],
    /// Thrust = k * w^2, N / (rad/s)^2.
    pub thrust_coeff: f64,
    pub max_rotor_speed_rad_s: f64,
    /// Yaw moment = moment_coeff * thrust, m.
    pub moment_coeff: f64,
    pub tau_up_s: f64,
    pub tau_down_s: f64,
    /// Landing-gear contact points in FRD, m.
    pub feet_frd_m: [[f64; 3]; 4],
}

impl DroneParams {
    pub fn x500() -> Self {
        let a = 0.174;
        Self {
            mass_kg: 2.108,
            inertia_kg_m2: [0.0217, 0.0217, 0.040],
            rotor_xy_m: [[a, a], [-a, -a], [a, -a], [-a, a]],
            rotor_dir: [1.0, 1.0, -1.0, -1.0],
            thrust_coeff: 8.54858e-6,
            max_rotor_speed_rad_s: 1000.0,
            moment_coeff: 0.016,
            tau_up_s: 0.0125,
            tau_down_s: 0.025,
            feet_frd_m: [
                [0.12, 0.12, 0.12],
                [0.12, -0.12, 0.12],
                [-0.12, 0.12, 0.12],
                [-0.12, -0.12, 0.12],
            ],
        }
    }

    /// Full thrust of one rotor, N.
    pub fn max_rotor_thrust_n(&self) -> f64 {
        self.thrust_coeff * self.max_rotor_speed_rad_s.powi(2)
    }
}

/// Normalised mixing (PX4 control allocation with normalised roll/pitch/yaw, linear thrust model).
#[derive(Debug, Clone)]
pub struct Mixer {
    /// Per rotor: roll, pitch, yaw coefficients.
    coeff: [[f64; 3]; 4],
}

impl Mixer {
    pub fn new(p: &DroneParams) -> Self {
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let mut coeff = [[0.0; 3]; 4];
        for (i, c) in coeff.iter_mut().enumerate() {
            let [x, y] = p.rotor_xy_m[i];
            // Roll torque of rotor thrust is -y F, pitch +x F (force along body -z).
            *c = [-y.signum() * s, x.signum() * s, p.rotor_dir[i] * s];
        }
        Self { coeff }
    }

    /// Per-rotor thrust fractions 0..1. Desaturates like PX4 without airmode: yaw gives way first,
    /// then collective thrust shifts, then roll and pitch are scaled.
    pub fn mix(&self, out: &ControlOutput) -> [f64; 4] {
        let t = out.thrust;
        let rp = |i: usize| self.coeff[i][0] * out.torque.x + self.coeff[i][1] * out.torque.y;
        let y = |i: usize| self.coeff[i][2] * out.torque.z;
        let rp_v = [rp(0), rp(1), rp(2), rp(3)];
        let y_v = [y(0), y(1), y(2), y(3)];
        let rp_min = rp_v.iter().cloned().fold(f64::INFINITY, f64::min);
        let rp_max = rp_v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let mut u = [0.0; 4];
        let spread = rp_max - rp_min;
        if spread > 1.0 {
            // Roll/pitch alone exceed the range: scale them into it around mid thrust.
            for i in 0..4 {
                u[i] = 0.5 + rp_v[i] / spread;
            }
            return u;
        }
        // Shift thrust so roll/pitch fit.
        let t = t.clamp(-rp_min, 1.0 - rp_max);
        // Largest yaw fraction that keeps every rotor within 0..1.
        let mut k: f64 = 1.0;
        for i in 0..4 {
            let base = t + rp_v[i];
            if y_v[i] > 0.0 {
                k = k.min((1.0 - base) / y_v[i]);
            } else if y_v[i] < 0.0 {
                k = k.min(base / -y_v[i]);
            }
        }
        let k = k.clamp(0.0, 1.0);
        for i in 0..4 {
            u[i] = (t + rp_v[i] + k * y_v[i]).clamp(0.0, 1.0);
        }
        u
    }
}

/// The rotor speed command for a thrust fraction `u` (the motor saturates it at `wmax`): a linear
/// thrust model, so `u` of full thrust needs `wmax sqrt(u)`.
fn rotor_speed_for(wmax: f64, u: f64) -> f64 {
    wmax * u.max(0.0).sqrt()
}

/// Propulsion: four motors and their forces.
#[derive(Debug, Clone)]
pub struct Propulsion {
    pub motors: [Motor; 4],
    mixer: Mixer,
    params: DroneParams,
    /// Last mixer input and the rotor speed commands it gave (the rate loop holds its output).
    last: Option<(ControlOutput, [f64; 4])>,
}

impl Propulsion {
    pub fn new(params: &DroneParams, dt_s: f64) -> Self {
        let m = Motor::new(params.tau_up_s, params.tau_down_s, params.max_rotor_speed_rad_s, dt_s);
        Self {
            motors: [m; 4],
            mixer: Mixer::new(params),
            params: params.clone(),
            last: None,
        }
    }

    /// Runs the mixer and motor lags for one step; `None` stops the motors (disarmed).
    pub fn step(&mut self, out: Option<&ControlOutput>) {
        let wmax = self.params.max_rotor_speed_rad_s;
        let cmd = match (out, self.last) {
            (None, _) => [0.0; 4],
            (Some(o), Some((prev, cmd))) if prev == *o => cmd,
            (Some(o), _) => {
                let cmd = self.mixer.mix(o).map(|u| rotor_speed_for(wmax, u));
                self.last = Some((*o, cmd));
                cmd
            }
        };
        for (m, c) in self.motors.iter_mut().zip(cmd) {
            m.step(c);
        }
    }

    /// Drives the motors from per-rotor thrust fractions (0..1), as an external flight stack's
    /// mixer outputs them (PX4's `actuator_motors`, linear thrust model), for one step.
    pub fn step_commanded(&mut self, fractions: &[f64; 4]) {
        let wmax = self.params.max_rotor_speed_rad_s;
        self.last = None;
        for (m, u) in self.motors.iter_mut().zip(fractions) {
            m.step(rotor_speed_for(wmax, *u));
        }
    }

    /// The collective thrust (0..1) the controller last asked the mixer for: PX4's
    /// `vehicle_thrust_setpoint`, before allocation and the motors' lag.
    pub fn thrust_setpoint(&self) -> f64 {
        self.last.map_or(0.0, |(out, _)| out.thrust)
    }

    /// Sets every rotor to the speed giving `thrust_fraction` of full thrust (for a hover start).
    pub fn set_steady(&mut self, thrust_fraction: f64) {
        let w = self.params.max_rotor_speed_rad_s * thrust_fraction.clamp(0.0, 1.0).sqrt();
        for m in &mut self.motors {
            m.speed_rad_s = w;
        }
    }

    /// Body force (FRD) and torque (FRD) of the rotors' thrust and reaction.
    // Inlined: returned through memory, the pair stalled the world step's loads of it.
    #[inline]
    pub fn wrench_frd(&self, thrust_scale: f64) -> (V3, V3) {
        let p = &self.params;
        let mut force = V3::zeros();
        let mut torque = V3::zeros();
        for (i, m) in self.motors.iter().enumerate() {
            let w = m.speed_rad_s;
            let thrust = thrust_scale * p.thrust_coeff * w * w;
            let [x, y] = p.rotor_xy_m[i];
            force.z -= thrust;
            torque.x -= y * thrust;
            torque.y += x * thrust;
            torque.z += p.rotor_dir[i] * p.moment_coeff * thrust;
        }
        (force, torque)
    }

    /// Gazebo's rotor drag, body force (FRD) from the body-frame air velocity: each rotor opposes
    /// the in-plane air velocity in proportion to its speed.
    pub fn rotor_drag_frd(&self, rotor_drag_coeff: f64, air_vel_frd: &V3) -> V3 {
        let speeds: f64 = self.motors.iter().map(|m| m.speed_rad_s).sum();
        -V3::new(air_vel_frd.x, air_vel_frd.y, 0.0) * (rotor_drag_coeff * speeds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::controller::ControlOutput;

    #[test]
    fn x500_hover_needs_about_sixty_percent_thrust() {
        let p = DroneParams::x500();
        let hover = p.mass_kg * 9.81 / (4.0 * p.max_rotor_thrust_n());
        assert!((hover - 0.605).abs() < 0.005, "{hover}");
    }

    #[test]
    fn positive_roll_command_makes_positive_roll_torque() {
        let p = DroneParams::x500();
        let mut prop = Propulsion::new(&p, 0.001);
        prop.set_steady(0.6);
        let out = ControlOutput {
            thrust: 0.6,
            torque: V3::new(0.2, 0.0, 0.0),
        };
        for _ in 0..200 {
            prop.step(Some(&out));
        }
        let (_, tq) = prop.wrench_frd(1.0);
        assert!(tq.x > 0.1 && tq.y.abs() < 1e-9 && tq.z.abs() < 1e-9, "{tq:?}");
    }

    #[test]
    fn rotor_drag_opposes_the_in_plane_air_in_proportion_to_rotor_speed() {
        let mut prop = Propulsion::new(&DroneParams::x500(), 0.001);
        prop.set_steady(0.25);
        let air = V3::new(2.0, -1.0, 5.0);
        let drag = prop.rotor_drag_frd(1e-3, &air);
        // Four rotors at half speed (a quarter of the thrust): 4 * 500 rad/s * 1e-3 per m/s.
        assert!((drag - V3::new(-4.0, 2.0, 0.0)).norm() < 1e-9, "{drag:?}");
        prop.set_steady(1.0);
        assert!((prop.rotor_drag_frd(1e-3, &air) - drag * 2.0).norm() < 1e-9);
    }

    #[test]
    fn mixer_keeps_rotors_in_range_and_yaw_gives_way() {
        let m = Mixer::new(&DroneParams::x500());
        let u = m.mix(&ControlOutput {
            thrust: 0.95,
            torque: V3::new(0.0, 0.0, 1.0),
        });
        assert!(u.iter().all(|v| (0.0..=1.0).contains(v)), "{u:?}");
        let sum: f64 = u.iter().sum();
        assert!((sum / 4.0 - 0.95).abs() < 1e-9);
    }
}
