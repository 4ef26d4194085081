//! PX4's multicopter cascade: P position -> PID velocity -> thrust vector -> P attitude (quaternion,
//! yaw weighted) -> PID rate -> normalised torque and thrust for the mixer.
//!
//! Follows PX4's `PositionControl`, `AttitudeControl` and `RateControl` (v1.14/1.15), default gains
//! from the parameter files (MPC_*, MC_*), and mc_pos_control's `TakeoffHandling`: after arming the
//! motors spool up for COM_SPOOLUP_TIME with no thrust, and a takeoff ramps the upward speed limit
//! over MPC_TKO_RAMP_T from -g / MPC_Z_VEL_P_ACC, at the landing tilt limit. Thrust is normalised:
//! 1 is the vehicle's full collective thrust, `hover_thrust` the value expected to hover (PX4's
//! MPC_THR_HOVER; the x500 airframe sets 0.60, which is also what the x500 model needs, 20.7 N of
//! 34.2 N).

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use super::body::V3;
use super::every::{Every, steps_per_period};

/// PX4's `TrajectorySetpoint` (NED, f32, NaN = not controlled), as offboard setpoints arrive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectorySetpoint {
    pub timestamp_us: u64,
    pub position: [f32; 3],
    pub velocity: [f32; 3],
    pub acceleration: [f32; 3],
    pub jerk: [f32; 3],
    pub yaw: f32,
    pub yawspeed: f32,
}

impl Default for TrajectorySetpoint {
    /// Nothing controlled: the drone holds its velocity at zero and its yaw.
    fn default() -> Self {
        Self {
            timestamp_us: 0,
            position: [f32::NAN; 3],
            velocity: [f32::NAN; 3],
            acceleration: [f32::NAN; 3],
            jerk: [f32::NAN; 3],
            yaw: f32::NAN,
            yawspeed: f32::NAN,
        }
    }
}

impl TrajectorySetpoint {
    /// Position and yaw only.
    pub fn position_yaw(position_ned_m: [f64; 3], yaw_rad: f64) -> Self {
        Self {
            position: position_ned_m.map(|v| v as f32),
            yaw: yaw_rad as f32,
            ..Self::default()
        }
    }

    /// Adds `acc` (NED, m/s^2) to the acceleration feed-forward; an axis left NaN stays so.
    pub fn add_acceleration(&mut self, acc: &V3) {
        for (a, f) in self.acceleration.iter_mut().zip(acc.iter()) {
            *a += *f as f32;
        }
    }
}

/// Gains and limits, named after their PX4 parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerParams {
    pub mpc_xy_p: f64,
    pub mpc_z_p: f64,
    pub mpc_xy_vel_p_acc: f64,
    pub mpc_xy_vel_i_acc: f64,
    pub mpc_xy_vel_d_acc: f64,
    pub mpc_z_vel_p_acc: f64,
    pub mpc_z_vel_i_acc: f64,
    pub mpc_z_vel_d_acc: f64,
    pub mpc_xy_vel_max: f64,
    pub mpc_z_vel_max_up: f64,
    pub mpc_z_vel_max_dn: f64,
    pub mpc_tiltmax_air_deg: f64,
    pub mpc_thr_hover: f64,
    pub mpc_thr_min: f64,
    /// MPC_TILTMAX_LND: the tilt limit until the takeoff is done.
    pub mpc_tiltmax_lnd_deg: f64,
    /// COM_SPOOLUP_TIME: no thrust for this long after arming.
    pub com_spoolup_time_s: f64,
    /// MPC_TKO_RAMP_T: the takeoff's upward speed limit ramp.
    pub mpc_tko_ramp_t_s: f64,
    pub mpc_thr_max: f64,
    pub mpc_thr_xy_marg: f64,
    /// MPC_VELD_LP: low-pass on the velocity derivative (D term), Hz.
    pub mpc_veld_lp_hz: f64,
    pub mc_roll_p: f64,
    pub mc_pitch_p: f64,
    pub mc_yaw_p: f64,
    pub mc_rollrate_max_deg_s: f64,
    pub mc_pitchrate_max_deg_s: f64,
    pub mc_yawrate_max_deg_s: f64,
    /// Roll, pitch, yaw rate gains: P, I, D; MC_*RATE_K is 1.
    pub rate_p: [f64; 3],
    pub rate_i: [f64; 3],
    pub rate_d: [f64; 3],
    pub rate_int_lim: [f64; 3],
    /// IMU_DGYRO_CUTOFF: low-pass on the angular acceleration (D term), Hz.
    pub dgyro_cutoff_hz: f64,
    /// The position/velocity loop runs at this rate (PX4 runs it with each local position, ~100 Hz).
    pub position_rate_hz: f64,
    /// The attitude loop runs with each attitude estimate (PX4: IMU_INTEG_RATE, 200-250 Hz).
    pub attitude_rate_hz: f64,
    /// The rate loop runs with each gyro sample (PX4: IMU_GYRO_RATEMAX, 400 Hz; 500 divides 1 kHz).
    pub rate_loop_hz: f64,
}

impl ControllerParams {
    /// PX4 defaults (MPC_THR_HOVER as the x500 airframe sets it, see the module docs).
    pub fn px4_default() -> Self {
        Self {
            mpc_xy_p: 0.95,
            mpc_z_p: 1.0,
            mpc_xy_vel_p_acc: 1.8,
            mpc_xy_vel_i_acc: 0.4,
            mpc_xy_vel_d_acc: 0.2,
            mpc_z_vel_p_acc: 4.0,
            mpc_z_vel_i_acc: 2.0,
            mpc_z_vel_d_acc: 0.0,
            mpc_xy_vel_max: 12.0,
            mpc_z_vel_max_up: 3.0,
            mpc_z_vel_max_dn: 1.0,
            mpc_tiltmax_air_deg: 45.0,
            mpc_thr_hover: 0.60,
            mpc_thr_min: 0.12,
            mpc_tiltmax_lnd_deg: 12.0,
            com_spoolup_time_s: 1.0,
            mpc_tko_ramp_t_s: 3.0,
            mpc_thr_max: 1.0,
            mpc_thr_xy_marg: 0.3,
            mpc_veld_lp_hz: 5.0,
            mc_roll_p: 6.5,
            mc_pitch_p: 6.5,
            mc_yaw_p: 2.8,
            mc_rollrate_max_deg_s: 220.0,
            mc_pitchrate_max_deg_s: 220.0,
            mc_yawrate_max_deg_s: 200.0,
            rate_p: [0.15, 0.15, 0.2],
            rate_i: [0.2, 0.2, 0.1],
            rate_d: [0.003, 0.003, 0.0],
            rate_int_lim: [0.3, 0.3, 0.3],
            dgyro_cutoff_hz: 30.0,
            position_rate_hz: 100.0,
            attitude_rate_hz: 250.0,
            rate_loop_hz: 500.0,
        }
    }
}

/// The vehicle state the controller sees.
#[derive(Debug, Clone, Copy)]
pub struct ControlInput {
    pub pos_ned_m: V3,
    pub vel_ned_m_s: V3,
    pub att: UnitQuaternion<f64>,
    pub omega_frd_rad_s: V3,
    /// PX4's land detector: integrators are held while landed.
    pub landed: bool,
}

/// What the cascade asks of the mixer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Normalised collective thrust, 0..1.
    pub thrust: f64,
    /// Normalised torque roll, pitch, yaw, -1..1.
    pub torque: V3,
}

/// PX4's TakeoffState (mc_pos_control/Takeoff): a controller is built (and reset) disarmed, and
/// runs only while armed, so it starts spooling up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum TakeoffState {
    Spoolup,
    ReadyForTakeoff,
    Rampup,
    Flight,
}

/// One vehicle's cascade with its integrators and filters.
#[derive(Debug, Clone)]
pub struct Controller {
    p: ControllerParams,
    vel_int: V3,
    vel_dot: V3,
    vel_prev: Option<V3>,
    thr_sp: V3,
    att_sp: UnitQuaternion<f64>,
    yawspeed_ff: f64,
    yaw_hold: Option<f64>,
    rate_int: V3,
    ang_acc: V3,
    rate_prev: Option<V3>,
    rate_sp: V3,
    output: ControlOutput,
    dt_s: f64,
    position_dt_s: f64,
    position_every: Every,
    attitude_every: Every,
    rate_every: Every,
    rate_dt_s: f64,
    takeoff: TakeoffState,
    armed_s: f64,
    ramp_progress: f64,
    // Fixed per controller: the filters' coefficients at their loops' rates, the yaw weight, the
    // cosines of the tilt limits.
    veld_alpha: f64,
    dgyro_alpha: f64,
    yaw_weight: f64,
    cos_tilt_max: f64,
    cos_tilt_max_lnd: f64,
}

/// PX4's CONSTANTS_ONE_G, which its position controller scales thrust with.
const ONE_G: f64 = 9.80665;

fn finite_or(v: f32) -> Option<f64> {
    if v.is_finite() { Some(f64::from(v)) } else { None }
}

fn lowpass_alpha(cutoff_hz: f64, dt_s: f64) -> f64 {
    let rc = 1.0 / (2.0 * std::f64::consts::PI * cutoff_hz);
    dt_s / (rc + dt_s)
}

/// `q` scaled to unit length (one division, where nalgebra's `new_normalize` divides each part).
fn normalised(q: Quaternion<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::new_unchecked(q * (1.0 / q.norm()))
}

/// The body z axis in NED of attitude `q` (PX4's `dcm_z`: the rotation matrix's third column).
fn dcm_z(q: &UnitQuaternion<f64>) -> V3 {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    V3::new(
        2.0 * (x * z + w * y),
        2.0 * (y * z - w * x),
        w * w - x * x - y * y + z * z,
    )
}

/// The NED z axis in the body frame of attitude `q` (the rotation matrix's third row).
fn world_z_in_body(q: &UnitQuaternion<f64>) -> V3 {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    V3::new(
        2.0 * (x * z - w * y),
        2.0 * (y * z + w * x),
        w * w - x * x - y * y + z * z,
    )
}

fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// The shortest rotation taking direction `from` to `to`, as PX4's `Quaternion(src, dst)` builds it:
/// the half-way quaternion (|from||to| + from.to, from x to) normalised, with no trigonometry; for
/// opposite directions, a half turn about an axis perpendicular to `from`.
fn shortest_arc(from: &V3, to: &V3) -> UnitQuaternion<f64> {
    let cross = from.cross(to);
    let cos = from.dot(to);
    let q = if cross.norm() < 1e-5 && cos < 0.0 {
        // Any axis perpendicular to `from`: its cross with the basis axis it leans on least.
        let a = from.abs();
        let basis = if a.x < a.y && a.x < a.z {
            V3::x()
        } else if a.y < a.z {
            V3::y()
        } else {
            V3::z()
        };
        let axis = from.cross(&basis);
        Quaternion::new(0.0, axis.x, axis.y, axis.z)
    } else {
        let w = cos + (from.norm_squared() * to.norm_squared()).sqrt();
        Quaternion::new(w, cross.x, cross.y, cross.z)
    };
    normalised(q)
}

/// `weight` of the yaw error `q_mix`, a turn about body z (cos psi/2, 0, 0, sin psi/2) with w >= 0.
/// PX4 writes it (cos(weight acos w), 0, 0, sin(weight asin z)); for a unit `q_mix` that is the turn
/// by weight psi, which one atan2 and one sin_cos give (PX4's form takes four calls).
fn share_of_yaw(q_mix: &Quaternion<f64>, weight: f64) -> UnitQuaternion<f64> {
    let (sin, cos) = (weight * q_mix.k.atan2(q_mix.w)).sin_cos();
    UnitQuaternion::new_unchecked(Quaternion::new(cos, 0.0, 0.0, sin))
}

/// PX4 ControlMath::bodyzToAttitude: the attitude whose body z is `body_z` with the given yaw.
pub(crate) fn bodyz_to_attitude(body_z: &V3, yaw: f64) -> UnitQuaternion<f64> {
    let (sin, cos) = yaw.sin_cos();
    let y_c = V3::new(-sin, cos, 0.0);
    let mut body_x = y_c.cross(body_z);
    if body_z.z < 0.0 {
        body_x = -body_x;
    }
    if body_z.z.abs() < 1e-6 {
        body_x = V3::new(0.0, 0.0, 1.0);
    }
    let body_x = body_x.normalize();
    let body_y = body_z.cross(&body_x);
    let m = nalgebra::Matrix3::from_columns(&[body_x, body_y, *body_z]);
    UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(m))
}

impl Controller {
    pub fn new(p: ControllerParams, dt_s: f64) -> Self {
        let steps = |hz: f64| steps_per_period(hz, dt_s);
        let steps_per_position = steps(p.position_rate_hz);
        let steps_per_rate = steps(p.rate_loop_hz);
        let position_dt_s = steps_per_position as f64 * dt_s;
        let rate_dt_s = steps_per_rate as f64 * dt_s;
        Self {
            rate_sp: V3::zeros(),
            output: ControlOutput {
                thrust: 0.0,
                torque: V3::zeros(),
            },
            dt_s,
            attitude_every: Every::from_first(steps(p.attitude_rate_hz)),
            rate_every: Every::from_first(steps_per_rate),
            rate_dt_s,
            vel_int: V3::zeros(),
            vel_dot: V3::zeros(),
            vel_prev: None,
            thr_sp: V3::new(0.0, 0.0, -p.mpc_thr_hover),
            att_sp: UnitQuaternion::identity(),
            yawspeed_ff: 0.0,
            yaw_hold: None,
            rate_int: V3::zeros(),
            ang_acc: V3::zeros(),
            rate_prev: None,
            position_dt_s,
            veld_alpha: lowpass_alpha(p.mpc_veld_lp_hz, position_dt_s),
            dgyro_alpha: lowpass_alpha(p.dgyro_cutoff_hz, rate_dt_s),
            yaw_weight: (p.mc_yaw_p / p.mc_roll_p).clamp(0.0, 1.0),
            cos_tilt_max: p.mpc_tiltmax_air_deg.to_radians().cos(),
            cos_tilt_max_lnd: p.mpc_tiltmax_lnd_deg.to_radians().cos(),
            takeoff: TakeoffState::Spoolup,
            armed_s: 0.0,
            ramp_progress: 0.0,
            position_every: Every::from_first(steps_per_position),
            p,
        }
    }

    pub fn params(&self) -> &ControllerParams {
        &self.p
    }

    /// Forgets integrators and filters (on disarm).
    pub fn reset(&mut self) {
        let p = self.p.clone();
        *self = Self::new(p, self.dt_s);
    }

    /// Presets the velocity integrators so that, at rest on its setpoint, the cascade asks for the
    /// thrust vector `thrust_ned` (normalised, NED; e.g. (0, 0, -0.6) to hover). At rest the cascade
    /// gives thr = (h / g)(acc - g z), so the integrators must hold acc = (g / h) thr + g z.
    pub fn preset_thrust(&mut self, thrust_ned: &V3) {
        let g = ONE_G;
        let h = self.p.mpc_thr_hover;
        self.vel_int = thrust_ned * (g / h) + V3::new(0.0, 0.0, g);
        self.thr_sp = *thrust_ned;
        // Already flying: no spool-up, no takeoff ramp.
        self.takeoff = TakeoffState::Flight;
    }

    /// PX4's TakeoffHandling::updateTakeoffState and updateRamp: the state after this position
    /// loop step, and the upward speed limit (m/s, negative: a descent is demanded).
    fn takeoff_step(&mut self, sp: &TrajectorySetpoint, s: &ControlInput, dt: f64) -> f64 {
        let p = &self.p;
        self.armed_s += dt;
        // PX4's offboard rule for a takeoff request: a setpoint above, or one that climbs.
        let want = finite_or(sp.position[2]).is_some_and(|z| z < s.pos_ned_m.z)
            || finite_or(sp.velocity[2]).is_some_and(|v| v < 0.0)
            || finite_or(sp.acceleration[2]).is_some_and(|a| a < 0.0);
        if self.takeoff == TakeoffState::Spoolup && self.armed_s >= p.com_spoolup_time_s {
            self.takeoff = TakeoffState::ReadyForTakeoff;
        }
        if self.takeoff == TakeoffState::ReadyForTakeoff && want {
            self.takeoff = TakeoffState::Rampup;
            self.ramp_progress = 0.0;
        }
        if self.takeoff == TakeoffState::Rampup && self.ramp_progress >= 1.0 {
            self.takeoff = TakeoffState::Flight;
        }
        if self.takeoff == TakeoffState::Flight && s.landed {
            self.takeoff = TakeoffState::ReadyForTakeoff;
        }
        let vz_init = -ONE_G / p.mpc_z_vel_p_acc.max(0.01);
        match self.takeoff {
            TakeoffState::Spoolup | TakeoffState::ReadyForTakeoff => vz_init,
            TakeoffState::Rampup => {
                self.ramp_progress = if p.mpc_tko_ramp_t_s > dt {
                    self.ramp_progress + dt / p.mpc_tko_ramp_t_s
                } else {
                    1.0
                };
                if self.ramp_progress < 1.0 {
                    vz_init + self.ramp_progress * (p.mpc_z_vel_max_up - vz_init)
                } else {
                    p.mpc_z_vel_max_up
                }
            }
            TakeoffState::Flight => p.mpc_z_vel_max_up,
        }
    }

    /// The last thrust vector setpoint (NED, normalised).
    pub fn thrust_setpoint(&self) -> V3 {
        self.thr_sp
    }

    /// One call per world step; each loop runs at its own rate and holds its output in between.
    pub fn update(&mut self, sp: &TrajectorySetpoint, s: &ControlInput) -> ControlOutput {
        if self.position_every.tick() {
            self.position_loop(sp, s);
        }
        if self.attitude_every.tick() {
            self.rate_sp = self.attitude_loop(s);
        }
        if self.rate_every.tick() {
            let rate_sp = self.rate_sp;
            self.output = self.rate_loop(&rate_sp, s);
        }
        self.output
    }

    fn position_loop(&mut self, sp: &TrajectorySetpoint, s: &ControlInput) {
        let dt = self.position_dt_s;
        let speed_up = self.takeoff_step(sp, s, dt);
        let flying = self.takeoff == TakeoffState::Flight;
        let mut sp = *sp;
        if self.takeoff < TakeoffState::Rampup {
            // Not flying yet: no corrections, no thrust (a strong downward acceleration), and no
            // integrator windup, as MulticopterPositionControl does.
            sp = TrajectorySetpoint {
                acceleration: [0.0, 0.0, 100.0],
                ..TrajectorySetpoint::default()
            };
            self.vel_int = V3::zeros();
        } else if self.takeoff == TakeoffState::Rampup && sp.velocity[2].is_finite() {
            // The ramp is not to be amended by an acceleration feed-forward.
            sp.acceleration[2] = f32::NAN;
        }
        let sp = &sp;
        let p = &self.p;
        let g = ONE_G;
        let thr_min = if flying { p.mpc_thr_min } else { 0.0 };
        let cos_tilt_max = if flying {
            self.cos_tilt_max
        } else {
            self.cos_tilt_max_lnd
        };
        // Velocity derivative for the D term, low-passed as MPC_VELD_LP does.
        if let Some(prev) = self.vel_prev {
            let raw = (s.vel_ned_m_s - prev) / dt;
            self.vel_dot += (raw - self.vel_dot) * self.veld_alpha;
        }
        self.vel_prev = Some(s.vel_ned_m_s);

        let gain_pos = [p.mpc_xy_p, p.mpc_xy_p, p.mpc_z_p];
        let gain_vp = V3::new(p.mpc_xy_vel_p_acc, p.mpc_xy_vel_p_acc, p.mpc_z_vel_p_acc);
        let gain_vi = V3::new(p.mpc_xy_vel_i_acc, p.mpc_xy_vel_i_acc, p.mpc_z_vel_i_acc);
        let gain_vd = V3::new(p.mpc_xy_vel_d_acc, p.mpc_xy_vel_d_acc, p.mpc_z_vel_d_acc);

        // Position P plus velocity feed-forward; an axis with neither holds zero velocity.
        let mut vel_sp = V3::zeros();
        for k in 0..3 {
            let ff = finite_or(sp.velocity[k]);
            let pos = finite_or(sp.position[k]).map(|x| (x - s.pos_ned_m[k]) * gain_pos[k]);
            let acc = finite_or(sp.acceleration[k]);
            vel_sp[k] = match (pos, ff) {
                (Some(a), Some(b)) => a + b,
                (Some(a), None) => a,
                (None, Some(b)) => b,
                // Acceleration-only axis: no velocity loop on it (see below); else hold still.
                (None, None) if acc.is_some() => f64::NAN,
                (None, None) => 0.0,
            };
        }
        // Velocity limits (PX4 constrains the horizontal norm and each vertical direction).
        let vxy = (vel_sp.x.powi(2) + vel_sp.y.powi(2)).sqrt();
        if vxy.is_finite() && vxy > p.mpc_xy_vel_max {
            vel_sp.x *= p.mpc_xy_vel_max / vxy;
            vel_sp.y *= p.mpc_xy_vel_max / vxy;
        }
        if vel_sp.z.is_finite() {
            // PX4's constrain(v, -up, down), which during the takeoff ramp has -up above down
            // and then demands the descent -up (clamp would panic there).
            let up = speed_up.min(p.mpc_z_vel_max_up);
            vel_sp.z = if vel_sp.z < -up {
                -up
            } else if vel_sp.z > p.mpc_z_vel_max_dn {
                p.mpc_z_vel_max_dn
            } else {
                vel_sp.z
            };
        }

        // Velocity PID on the axes that have a velocity setpoint, plus acceleration feed-forward.
        let mut vel_error = V3::zeros();
        let mut acc_sp = V3::zeros();
        for k in 0..3 {
            let ff = finite_or(sp.acceleration[k]).unwrap_or(0.0);
            if vel_sp[k].is_finite() {
                vel_error[k] = vel_sp[k] - s.vel_ned_m_s[k];
                acc_sp[k] = ff + vel_error[k] * gain_vp[k] + self.vel_int[k] - self.vel_dot[k] * gain_vd[k];
            } else {
                acc_sp[k] = ff;
            }
        }

        // Acceleration to thrust (PositionControl::_accelerationControl).
        let z_specific_force = -g + acc_sp.z;
        let mut body_z = V3::new(-acc_sp.x, -acc_sp.y, -z_specific_force);
        body_z = if body_z.norm() > 1e-9 {
            body_z.normalize()
        } else {
            V3::new(0.0, 0.0, 1.0)
        };
        let tilt_max = if flying {
            p.mpc_tiltmax_air_deg
        } else {
            p.mpc_tiltmax_lnd_deg
        }
        .to_radians();
        let up = V3::new(0.0, 0.0, 1.0);
        // Tilted beyond the limit: the angle to up exceeds it, i.e. its cosine is below the limit's.
        if body_z.dot(&up) < cos_tilt_max {
            let rot_axis = up.cross(&body_z);
            if rot_axis.norm() > 1e-9 {
                let rot = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(rot_axis), tilt_max);
                body_z = rot * up;
            } else {
                body_z = up;
            }
        }
        let hover = p.mpc_thr_hover;
        let thrust_ned_z = acc_sp.z * (hover / g) - hover;
        let cos_ned_body = up.dot(&body_z);
        let collective = (thrust_ned_z / cos_ned_body).min(-thr_min);
        let mut thr_sp = body_z * collective;

        // Vertical anti-windup, vertical priority with a horizontal margin, tracking anti-windup.
        if (thr_sp.z >= -thr_min && vel_error.z >= 0.0) || (thr_sp.z <= -p.mpc_thr_max && vel_error.z <= 0.0) {
            vel_error.z = 0.0;
        }
        let thr_xy = (thr_sp.x.powi(2) + thr_sp.y.powi(2)).sqrt();
        let thr_max_sq = p.mpc_thr_max.powi(2);
        let allocated_xy = thr_xy.min(p.mpc_thr_xy_marg);
        let thr_z_max_sq = thr_max_sq - allocated_xy.powi(2);
        thr_sp.z = thr_sp.z.max(-thr_z_max_sq.sqrt());
        let thr_max_xy_sq = thr_max_sq - thr_sp.z.powi(2);
        let thr_max_xy = if thr_max_xy_sq > 0.0 { thr_max_xy_sq.sqrt() } else { 0.0 };
        if thr_xy > thr_max_xy && thr_xy > 0.0 {
            thr_sp.x *= thr_max_xy / thr_xy;
            thr_sp.y *= thr_max_xy / thr_xy;
        }
        let arw_gain = 2.0 / gain_vp.x;
        let produced = [thr_sp.x * (g / hover), thr_sp.y * (g / hover)];
        let acc_xy_sq = acc_sp.x.powi(2) + acc_sp.y.powi(2);
        let produced_sq = produced[0].powi(2) + produced[1].powi(2);
        let limited = if acc_xy_sq > produced_sq {
            produced
        } else {
            [acc_sp.x, acc_sp.y]
        };
        vel_error.x -= arw_gain * (acc_sp.x - limited[0]);
        vel_error.y -= arw_gain * (acc_sp.y - limited[1]);
        if !s.landed {
            self.vel_int += vel_error.component_mul(&gain_vi) * dt;
            self.vel_int.z = self.vel_int.z.clamp(-g, g);
        }
        self.thr_sp = thr_sp;

        // Yaw: hold the current yaw when none is given; yaw speed feeds forward.
        let yaw_sp = match finite_or(sp.yaw) {
            Some(y) => {
                self.yaw_hold = None;
                y
            }
            None => *self.yaw_hold.get_or_insert_with(|| yaw_of(&s.att)),
        };
        self.yawspeed_ff = finite_or(sp.yawspeed).unwrap_or(0.0);
        if sp.yaw.is_nan() && self.yawspeed_ff != 0.0 {
            // Yaw-rate control: the held yaw moves with the commanded rate.
            if let Some(h) = self.yaw_hold.as_mut() {
                *h += self.yawspeed_ff * dt;
            }
        }
        let mag = thr_sp.norm();
        let bz = if mag > 1e-9 {
            -thr_sp / mag
        } else {
            V3::new(0.0, 0.0, 1.0)
        };
        self.att_sp = bodyz_to_attitude(&bz, yaw_sp);
    }

    /// PX4 AttitudeControl::update: reduced attitude first, yaw with weight MC_YAW_P / MC_ROLL_P.
    fn attitude_loop(&self, s: &ControlInput) -> V3 {
        let p = &self.p;
        let q = s.att;
        let mut qd = self.att_sp;
        let e_z = dcm_z(&q);
        let e_z_d = dcm_z(&qd);
        let mut qd_red = shortest_arc(&e_z, &e_z_d);
        if qd_red.i.abs() > 1.0 - 1e-5 || qd_red.j.abs() > 1.0 - 1e-5 {
            qd_red = qd;
        } else {
            qd_red *= q;
        }
        let yaw_w = self.yaw_weight;
        let mut q_mix = (qd_red.inverse() * qd).into_inner();
        if q_mix.w < 0.0 {
            q_mix = -q_mix;
        }
        qd = qd_red * share_of_yaw(&q_mix, yaw_w);
        let mut qe = (q.inverse() * qd).into_inner();
        if qe.w < 0.0 {
            qe = -qe;
        }
        let eq = qe.imag() * 2.0;
        let gain = V3::new(p.mc_roll_p, p.mc_pitch_p, p.mc_roll_p);
        let mut rate_sp = eq.component_mul(&gain);
        // Yaw speed feed-forward about the world z axis, expressed in the body frame.
        rate_sp += world_z_in_body(&q) * self.yawspeed_ff;
        let lim = V3::new(
            p.mc_rollrate_max_deg_s.to_radians(),
            p.mc_pitchrate_max_deg_s.to_radians(),
            p.mc_yawrate_max_deg_s.to_radians(),
        );
        Vector3::from_fn(|k, _| rate_sp[k].clamp(-lim[k], lim[k]))
    }

    /// PX4 RateControl::update: P on the error, I with a limit, D on the measured angular acceleration.
    fn rate_loop(&mut self, rate_sp: &V3, s: &ControlInput) -> ControlOutput {
        let p = &self.p;
        let dt_s = self.rate_dt_s;
        let rate = s.omega_frd_rad_s;
        if let Some(prev) = self.rate_prev {
            let raw = (rate - prev) * (1.0 / dt_s);
            self.ang_acc += (raw - self.ang_acc) * self.dgyro_alpha;
        }
        self.rate_prev = Some(rate);
        let err = rate_sp - rate;
        let mut torque = V3::zeros();
        for k in 0..3 {
            torque[k] = p.rate_p[k] * err[k] + self.rate_int[k] - p.rate_d[k] * self.ang_acc[k];
        }
        if s.landed {
            self.rate_int = V3::zeros();
        } else {
            // Less integration for large errors, as PX4 does (400 deg/s scale).
            let inv_scale = 1.0 / 400f64.to_radians();
            for k in 0..3 {
                let i_factor = (1.0 - (err[k] * inv_scale).powi(2)).clamp(0.0, 1.0);
                let lim = p.rate_int_lim[k];
                self.rate_int[k] = (self.rate_int[k] + i_factor * p.rate_i[k] * err[k] * dt_s).clamp(-lim, lim);
            }
        }
        // PX4 hands the allocator the collective magnitude |thr_sp| along body -z.
        let thrust = self.thr_sp.norm().clamp(0.0, 1.0);
        ControlOutput {
            thrust: if thrust.is_finite() { thrust } else { 0.0 },
            torque: Vector3::from_fn(|k, _| torque[k].clamp(-1.0, 1.0)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn level_input() -> ControlInput {
        ControlInput {
            pos_ned_m: V3::zeros(),
            vel_ned_m_s: V3::zeros(),
            att: UnitQuaternion::identity(),
            omega_frd_rad_s: V3::zeros(),
            landed: false,
        }
    }

    /// A controller past its takeoff, as a drone in the air has.
    fn flying() -> Controller {
        let mut c = Controller::new(ControllerParams::px4_default(), 0.001);
        c.preset_thrust(&V3::new(0.0, 0.0, -0.60));
        c
    }

    #[test]
    fn share_of_yaw_is_px4s_blend() {
        for psi in [-3.1, -1.0, 0.0, 0.4, 2.9f64] {
            let q_mix = Quaternion::new((psi / 2.0).cos(), 0.0, 0.0, (psi / 2.0).sin());
            let w = 0.43;
            let px4 = normalised(Quaternion::new(
                (w * q_mix.w.acos()).cos(),
                0.0,
                0.0,
                (w * q_mix.k.asin()).sin(),
            ));
            assert!(
                (share_of_yaw(&q_mix, w).into_inner() - px4.into_inner()).norm() < 1e-12,
                "{psi}"
            );
        }
    }

    #[test]
    fn axis_shortcuts_match_the_full_rotation() {
        let q = UnitQuaternion::from_euler_angles(0.3, -0.7, 2.1);
        assert!((dcm_z(&q) - q * V3::z()).norm() < 1e-15);
        assert!((world_z_in_body(&q) - q.inverse() * V3::z()).norm() < 1e-15);
    }

    #[test]
    fn shortest_arc_turns_one_direction_onto_the_other_even_when_opposite() {
        let a = V3::new(0.2, -0.3, 0.9).normalize();
        for b in [V3::new(-0.5, 0.1, 0.4).normalize(), a, -a, V3::z(), -V3::z()] {
            let q = shortest_arc(&a, &b);
            assert!((q * a - b).norm() < 1e-12, "{b:?}");
            assert!((q.norm() - 1.0).abs() < 1e-15);
        }
    }

    #[test]
    fn at_the_setpoint_the_cascade_asks_for_hover_thrust_and_no_torque() {
        let mut c = flying();
        let out = c.update(&TrajectorySetpoint::position_yaw([0.0; 3], 0.0), &level_input());
        assert!((out.thrust - 0.60).abs() < 1e-9, "{out:?}");
        assert!(out.torque.norm() < 1e-9);
    }

    #[test]
    fn setpoint_north_tilts_the_thrust_north() {
        let mut c = flying();
        c.update(&TrajectorySetpoint::position_yaw([1.0, 0.0, 0.0], 0.0), &level_input());
        let thr = c.thrust_setpoint();
        assert!(thr.x > 0.0 && thr.y.abs() < 1e-9, "{thr:?}");
        // Pitching nose down (negative pitch rate) tilts thrust forward.
        let out = c.update(&TrajectorySetpoint::position_yaw([1.0, 0.0, 0.0], 0.0), &level_input());
        assert!(out.torque.y < 0.0, "{out:?}");
    }

    #[test]
    fn nan_position_with_velocity_feedforward_tracks_velocity() {
        let mut c = flying();
        let sp = TrajectorySetpoint {
            velocity: [0.0, 0.0, -1.0],
            ..TrajectorySetpoint::default()
        };
        c.update(&sp, &level_input());
        // Climb: more than hover thrust (NED z negative is up).
        assert!(c.thrust_setpoint().z < -0.60);
    }

    #[test]
    fn tilt_is_limited_to_tiltmax() {
        let mut c = flying();
        let sp = TrajectorySetpoint {
            acceleration: [50.0, 0.0, 0.0],
            velocity: [f32::NAN; 3],
            ..TrajectorySetpoint::default()
        };
        c.update(&sp, &level_input());
        let t = c.thrust_setpoint();
        let tilt = (t.x.hypot(t.y)).atan2(-t.z).to_degrees();
        assert!(tilt <= 45.0 + 1e-6, "{tilt}");
    }

    #[test]
    fn after_arming_no_thrust_for_the_spool_up_then_the_takeoff_ramps_the_climb() {
        let p = ControllerParams::px4_default();
        let mut c = Controller::new(p.clone(), 0.001);
        let up = TrajectorySetpoint::position_yaw([0.0, 0.0, -2.0], 0.0);
        let mut grounded = level_input();
        grounded.landed = true;
        let mut t = 0.0;
        let mut step = |c: &mut Controller, until_s: f64, s: &ControlInput| {
            let mut out = c.update(&up, s);
            while t < until_s {
                out = c.update(&up, s);
                t += 0.001;
            }
            out
        };
        // COM_SPOOLUP_TIME: a setpoint 2 m up asks for nothing yet.
        assert_eq!(step(&mut c, p.com_spoolup_time_s - 0.1, &grounded).thrust, 0.0);
        // The ramp's upward speed limit starts at -g / MPC_Z_VEL_P_ACC and crosses zero
        // 0.45 of MPC_TKO_RAMP_T in: no climb is asked for before that.
        let zero_at_s = p.com_spoolup_time_s
            + p.mpc_tko_ramp_t_s * (ONE_G / p.mpc_z_vel_p_acc) / (ONE_G / p.mpc_z_vel_p_acc + p.mpc_z_vel_max_up);
        step(&mut c, zero_at_s - 0.05, &level_input());
        assert!(c.thrust_setpoint().z > -p.mpc_thr_hover, "{:?}", c.thrust_setpoint());
        step(&mut c, zero_at_s + 0.5, &level_input());
        assert!(c.thrust_setpoint().z < -p.mpc_thr_hover, "{:?}", c.thrust_setpoint());
        // After the ramp it flies: the tilt limit is MPC_TILTMAX_AIR, and a landing ends it.
        step(&mut c, p.com_spoolup_time_s + p.mpc_tko_ramp_t_s + 0.1, &level_input());
        assert_eq!(c.takeoff, TakeoffState::Flight);
        let here = TrajectorySetpoint::position_yaw([0.0; 3], 0.0);
        for _ in 0..100 {
            c.update(&here, &grounded);
        }
        assert_eq!(c.takeoff, TakeoffState::ReadyForTakeoff);
    }
}
