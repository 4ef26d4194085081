//! The reduced-order load model the diagnosis replays: a rigid load hung from the measured drones
//! by massless cables that go slack, plus the candidate effects as parameterised additions.
//!
//! The drones are the input (their measured motion moves the cables' upper ends); the load's pose
//! is the output. The nominal model is the thesis's: inextensible (here: Kevlar-stiff) massless
//! cables, no drag, no wind, ideal sensors.

use std::sync::Arc;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use slung_firmware::estimator::GRAVITY_M_S2;

use super::flight::{DroneCursor, Flight};
use super::learned::CableNet;

const AIR_DENSITY_KG_M3: f64 = 1.225;
/// Kevlar: stiff enough to act as a constraint; the step is then bound by its axial mode
/// ([`stable_step_s`]).
pub const NOMINAL_STIFFNESS_N: f64 = 1.0e5;
/// Ground contact (the load resting before the lift).
const GROUND_STIFFNESS_N_M: f64 = 2.0e4;
const GROUND_DAMPING_N_S_M: f64 = 400.0;

/// How fast a heavy cable's sag follows its tension: slow against the cable's axial mode (tens of
/// hertz), quick against the load's swing.
const SAG_TENSION_TIME_CONSTANT_S: f64 = 0.05;

/// A load slower than these hangs still.
const STILL_SPEED_M_S: f64 = 0.1;
const STILL_RATE_RAD_S: f64 = 0.05;
/// Still samples enough to place the attachments by (a second at 10 Hz).
const MIN_STILL_SAMPLES: usize = 10;

/// The model's parameters: the nominal rig plus every candidate effect (zero = absent).
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    pub cable_length_m: f64,
    pub load_mass_kg: f64,
    /// Box dimensions for the inertia (x, y, z), metres.
    pub load_size_m: [f64; 3],
    pub load_attach_radius_m: f64,
    /// Height of the attachments above the load's centre of mass (its top face): what makes a
    /// hanging load level itself.
    pub load_attach_height_m: f64,
    /// Axial stiffness EA.
    pub cable_stiffness_n: f64,
    /// Damping ratio of each cable's axial mode (numerical as much as physical).
    pub cable_damping_ratio: f64,
    /// The longest integration step; stiff cables on a light load take shorter ones
    /// ([`stable_step_s`]).
    pub dt_s: f64,
    // Candidate effects.
    pub cable_linear_density_kg_m: f64,
    pub attachment_offset_m: f64,
    pub load_drag_cd_area_m2: f64,
    pub wind_ned_m_s: [f64; 3],
    /// The wind acts through this drag area when `load_drag_cd_area_m2` is zero.
    pub wind_cd_area_m2: f64,
    pub sensor_latency_s: f64,
    pub load_mass_error_kg: f64,
    pub cable_length_error_m: f64,
    /// Each drone's mass, which turns its measured motion into the force its cable must have
    /// exerted; zero where unknown (no force channel).
    pub drone_mass_kg: f64,
    /// Drone-side effects: they do not reach the load (the drones' motion is the input), only the
    /// force balance of the drones. The rotors give this times the thrust their autopilot logged
    /// asking for; invisible where the thrust is not logged.
    pub thrust_scale: f64,
    /// Rotor drag: a force against the drone's air velocity in its rotor plane, N per m/s.
    pub drone_drag_n_s_m: f64,
    /// The catch-all: a learned shift of each cable's upper end ([`super::learned`]).
    pub learned: Option<Arc<CableNet>>,
}

impl Params {
    /// The musls rig (data/musls/FORMAT.md): 2.421 m cables, 0.1 m connection radius; the thesis load.
    pub fn musls_rig() -> Self {
        Self {
            cable_length_m: 2.421,
            load_mass_kg: 1.62,
            load_size_m: [0.3, 0.3, 0.2],
            load_attach_radius_m: 0.1,
            load_attach_height_m: 0.1,
            cable_stiffness_n: NOMINAL_STIFFNESS_N,
            cable_damping_ratio: 0.2,
            dt_s: 2e-3,
            cable_linear_density_kg_m: 0.0,
            attachment_offset_m: 0.0,
            load_drag_cd_area_m2: 0.0,
            wind_ned_m_s: [0.0; 3],
            wind_cd_area_m2: 1.05 * 0.3 * 0.2,
            sensor_latency_s: 0.0,
            load_mass_error_kg: 0.0,
            cable_length_error_m: 0.0,
            drone_mass_kg: 0.0,
            thrust_scale: 1.0,
            drone_drag_n_s_m: 0.0,
            learned: None,
        }
    }

    /// The rig the drones were configured with (a daemon configuration's formation and load), the
    /// effects off: the nominal model of a flight `slung-hil fly` logged.
    pub fn from_config(core: &slung_firmware::CoreConfig, tuning: &slung_firmware::config::EstimatorTuning) -> Self {
        let f = &core.formation;
        let m = f64::from(f.load_mass_kg);
        // A box's sides from its principal moments: I_x = m (b^2 + c^2) / 12, and so on.
        let [ix, iy, iz] = tuning.load_inertia_kg_m2;
        let side = |a: f64, b: f64, c: f64| (6.0 * (b + c - a) / m).max(0.0).sqrt();
        Self {
            cable_length_m: f64::from(f.cable_length_m),
            load_mass_kg: m,
            load_size_m: [side(ix, iy, iz), side(iy, iz, ix), side(iz, ix, iy)],
            load_attach_radius_m: f64::from(f.attach_radius_m),
            // FRD: the attachments sit above the centre at negative z.
            load_attach_height_m: -f64::from(f.load_attach_z_m),
            attachment_offset_m: f64::from(f.drone_attach_z_m),
            drone_mass_kg: f64::from(f.drone_mass_kg),
            ..Self::musls_rig()
        }
    }

    /// Whether the drones' force balance can be scored: their mass is known.
    pub fn has_force_channel(&self) -> bool {
        self.drone_mass_kg > 0.0
    }

    fn mass_kg(&self) -> f64 {
        (self.load_mass_kg + self.load_mass_error_kg).max(0.05)
    }

    fn inertia(&self) -> Matrix3<f64> {
        let m = self.mass_kg();
        let [x, y, z] = self.load_size_m;
        Matrix3::from_diagonal(&Vector3::new(
            m * (y * y + z * z) / 12.0,
            m * (x * x + z * z) / 12.0,
            m * (x * x + y * y) / 12.0,
        ))
    }
}

/// The load's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadState {
    pub pos: Vector3<f64>,
    pub vel: Vector3<f64>,
    pub att: UnitQuaternion<f64>,
    /// Body frame (FRD).
    pub omega: Vector3<f64>,
}

/// Where each cable meets the load, in the load's body frame, found from the flight itself: while
/// the load hangs still, each attachment lies towards its drone (the mean direction over those
/// samples). Moving samples would bias it: a load turning with its formation lags it.
pub fn attachment_points(flight: &Flight, params: &Params) -> Vec<Vector3<f64>> {
    let lifted = |k: usize| flight.load_valid[k] && flight.ground_z_m - flight.load_pos[k].z > 0.3;
    let still = |k: usize| {
        flight.load_fit[k].vel.norm() < STILL_SPEED_M_S && flight.load_fit[k].omega.norm() < STILL_RATE_RAD_S
    };
    let hanging_still: Vec<usize> = (0..flight.len()).filter(|&k| lifted(k) && still(k)).collect();
    // A flight that never hangs still: every lifted sample.
    let samples = if hanging_still.len() >= MIN_STILL_SAMPLES {
        hanging_still
    } else {
        (0..flight.len()).filter(|&k| lifted(k)).collect()
    };
    (0..flight.drones())
        .map(|i| {
            let mut sum = Vector3::zeros();
            for &k in &samples {
                let body = flight.load_att[k].inverse() * (flight.drone_pos[i][k] - flight.load_pos[k]);
                let horizontal = Vector3::new(body.x, body.y, 0.0);
                if horizontal.norm() > 1e-6 {
                    sum += horizontal.normalize();
                }
            }
            let dir = if sum.norm() > 1e-9 {
                sum.normalize()
            } else {
                Vector3::x()
            };
            dir * params.load_attach_radius_m - Vector3::z() * params.load_attach_height_m
        })
        .collect()
}

/// The model's state at a restart: the load as logged at sample `k` (velocities by central
/// differences), moved (attitude kept) to the nearest position where no cable is longer than the
/// model allows, by cyclic projection onto each cable's reach. Without the projection a model with
/// shorter cables than the rig starts with its cables overstretched.
pub fn restart_state(flight: &Flight, params: &Params, attachments: &[Vector3<f64>], k: usize) -> LoadState {
    let fit = flight.load_fit[k];
    let mut state = LoadState {
        pos: fit.pos,
        vel: fit.vel,
        att: flight.load_att[k],
        omega: fit.omega,
    };
    let t0_s = flight.t_s[k];
    let length = (params.cable_length_m + params.cable_length_error_m).max(0.1);
    let offset = Vector3::new(0.0, 0.0, params.attachment_offset_m);
    let mut drones = flight.drone_cursor();
    for _ in 0..100 {
        let mut worst = 0.0f64;
        for (i, r_body) in attachments.iter().enumerate() {
            let (attachment, vel) = drone_attachment(&mut drones, i, t0_s + params.sensor_latency_s, &offset);
            let bottom = state.pos + state.att * r_body;
            let d = upper_end(params, &attachment, &vel, length, &bottom) - bottom;
            let over = d.norm() - length;
            if over > 0.0 {
                state.pos += d.normalize() * over;
                worst = worst.max(over);
            }
        }
        if worst < 1e-6 {
            break;
        }
    }
    state
}

/// Where a cable pulls a drone from: its attachment `offset` below the drone, moved by the
/// catch-all ([`super::learned`]) where there is one, from the relative motion of the cable's ends.
fn upper_end(
    params: &Params,
    attachment: &Vector3<f64>,
    vel: &Vector3<f64>,
    length: f64,
    bottom: &Vector3<f64>,
) -> Vector3<f64> {
    match &params.learned {
        Some(net) => attachment + net.shift_m(&((attachment - bottom) / length), vel),
        None => *attachment,
    }
}

/// Where drone i's cable is attached at time t (below its centre by `offset` in its body frame,
/// turning with its tilt), and the drone's velocity.
fn drone_attachment(
    drones: &mut DroneCursor<'_>,
    i: usize,
    t: f64,
    offset: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    if offset.z == 0.0 {
        // The attitude is not needed: most model steps skip its blending.
        drones.motion(i, t)
    } else {
        let drone = drones.at(i, t);
        (drone.pos + drone.att * offset, drone.vel)
    }
}

/// The longest step at which [`predict`]'s explicit (semi-implicit Euler) integration stays well
/// inside its stability limit: 80 % of it, for each stiff part, the cables and the ground contact.
/// A damped oscillator of natural frequency w and damping ratio z is stable for
/// w h < 2 (sqrt(1 + z^2) - z); w^2 of the cables is bounded by the trace of their stiffness over
/// the load's mass and inertia (each cable at the load's mass and, at its lever arm, at the
/// smallest principal moment), which holds for any cable directions. At the nominal rig that
/// allows over 2 ms; a load lightened by a mass-error fit needs less.
pub fn stable_step_s(
    k_axial: f64,
    cable_damping_ratio: f64,
    mass: f64,
    inertia: &Matrix3<f64>,
    attachments: &[Vector3<f64>],
) -> f64 {
    let limit = |omega_sq: f64, zeta: f64| 0.8 * 2.0 * ((1.0 + zeta * zeta).sqrt() - zeta) / omega_sq.sqrt();
    let inertia_min = inertia.diagonal().min().max(1e-9);
    let cables: f64 = attachments
        .iter()
        .map(|r| k_axial * (1.0 / mass + r.norm_squared() / inertia_min))
        .sum();
    let ground_zeta = GROUND_DAMPING_N_S_M / (2.0 * (GROUND_STIFFNESS_N_M * mass).sqrt());
    limit(cables, cable_damping_ratio.max(0.0)).min(limit(GROUND_STIFFNESS_N_M / mass, ground_zeta))
}

/// What a model run predicts at each of its times.
#[derive(Debug, Clone, Default)]
pub struct Prediction {
    pub states: Vec<LoadState>,
    /// Per time, drone after drone: the mean force the cable exerted on that drone since the
    /// previous time.
    pub drone_forces: Vec<Vector3<f64>>,
}

/// Integrates the load from `state` at `t0_s` to each time in `times` (ascending), writing the
/// predictions into `out`.
pub fn predict(
    flight: &Flight,
    params: &Params,
    attachments: &[Vector3<f64>],
    mut state: LoadState,
    t0_s: f64,
    times: &[f64],
    out: &mut Prediction,
) {
    let Prediction { states, drone_forces } = out;
    states.clear();
    drone_forces.clear();
    let m_load = params.mass_kg();
    let n = attachments.len() as f64;
    // Half of each cable's mass rides on the load end (reduced-order cable mass).
    let cable_mass = params.cable_linear_density_kg_m.max(0.0) * (params.cable_length_m + params.cable_length_error_m);
    let mass = m_load + 0.5 * cable_mass * n;
    let inertia = params.inertia();
    let inertia_inv = inertia.try_inverse().unwrap_or_else(Matrix3::identity);
    let length = (params.cable_length_m + params.cable_length_error_m).max(0.1);
    let k_axial = params.cable_stiffness_n.max(1.0) / length;
    let c_axial = 2.0 * params.cable_damping_ratio * (k_axial * mass / n).sqrt();
    let drag_area = if params.load_drag_cd_area_m2 > 0.0 {
        params.load_drag_cd_area_m2
    } else if params.wind_ned_m_s.iter().any(|w| *w != 0.0) {
        params.wind_cd_area_m2
    } else {
        0.0
    };
    let wind = Vector3::from(params.wind_ned_m_s);
    let offset = Vector3::new(0.0, 0.0, params.attachment_offset_m);
    let w_cable = params.cable_linear_density_kg_m.max(0.0) * GRAVITY_M_S2;
    let dt = params.dt_s.min(stable_step_s(
        k_axial,
        params.cable_damping_ratio,
        mass,
        &inertia,
        attachments,
    ));
    let mut t = t0_s;
    let mut drones = flight.drone_cursor();
    // The tension a cable's sag is computed from, low-passed: the sag shortens the chord as the
    // tension falls, and with a stiff cable the step-to-step loop through the sag has a gain of
    // several (k dsag/dT), which would make each step's tension swing from slack to twice its own.
    // It starts at the static share along the cable, so a restart does not jolt the load.
    let mut sag_tension: Vec<f64> = attachments
        .iter()
        .enumerate()
        .map(|(i, r_body)| {
            let (attachment, vel) = drone_attachment(&mut drones, i, t0_s + params.sensor_latency_s, &offset);
            let bottom = state.pos + state.att * r_body;
            let chord = upper_end(params, &attachment, &vel, length, &bottom) - bottom;
            let steepness = (-chord.z / chord.norm().max(1e-9)).max(0.2);
            mass * GRAVITY_M_S2 / (n * steepness)
        })
        .collect();
    // What the cables do to each drone, integrated over the interval up to each target time.
    let mut impulse = vec![Vector3::zeros(); attachments.len()];
    let mut interval_start = t0_s;
    // The other half rides on the drone end: its weight, and its inertia as the drone accelerates.
    let half_cable_mass = 0.5 * cable_mass;
    let half_cable_weight = Vector3::new(0.0, 0.0, half_cable_mass * GRAVITY_M_S2);
    // Each drone's velocity where the current interval began (for the riding half's inertia).
    let mut interval_start_vel: Vec<Vector3<f64>> = if half_cable_mass > 0.0 {
        (0..attachments.len())
            .map(|i| drones.motion(i, t0_s + params.sensor_latency_s).1)
            .collect()
    } else {
        Vec::new()
    };
    for &target in times {
        while t < target - 1e-9 {
            let h = dt.min(target - t);
            let sag_tension_blend = (h / SAG_TENSION_TIME_CONSTANT_S).min(1.0);
            // One rotation matrix per step: cheaper than rotating by the quaternion each time.
            let rot = state.att.to_rotation_matrix();
            let mut force = Vector3::new(0.0, 0.0, mass * GRAVITY_M_S2);
            let mut torque = Vector3::zeros();
            for (i, r_body) in attachments.iter().enumerate() {
                // Logged drone states lag the truth by the latency: the truth at t is logged at t + latency.
                let (attachment, drone_vel) = drone_attachment(&mut drones, i, t + params.sensor_latency_s, &offset);
                let r_world = rot * r_body;
                let bottom = state.pos + r_world;
                let top = upper_end(params, &attachment, &drone_vel, length, &bottom);
                let d = top - bottom;
                let dist = d.norm();
                if dist < 1e-9 {
                    continue;
                }
                let u = d / dist;
                // A heavy cable's chord is shorter than the cable by its sag (quasi-static catenary).
                let sag = if w_cable > 0.0 {
                    let horizontal = (d.x * d.x + d.y * d.y).sqrt();
                    let t_ref = sag_tension[i].max(0.2 * m_load * GRAVITY_M_S2 / n);
                    (w_cable * horizontal).powi(2) * length / (24.0 * t_ref * t_ref)
                } else {
                    0.0
                };
                let stretch = dist - (length - sag);
                let bottom_vel = state.vel + rot * state.omega.cross(r_body);
                let rate = u.dot(&(drone_vel - bottom_vel));
                let tension = if stretch > 0.0 {
                    (k_axial * stretch + c_axial * rate).max(0.0)
                } else {
                    0.0
                };
                sag_tension[i] += (tension - sag_tension[i]) * sag_tension_blend;
                let f = u * tension;
                impulse[i] += (half_cable_weight - f) * h;
                force += f;
                // The cable's lower half (in `mass`) hangs from the attachment, not the centre of mass.
                torque += r_body.cross(&(rot.transpose() * (f + half_cable_weight)));
            }
            if drag_area > 0.0 {
                let v_rel = state.vel - wind;
                force -= v_rel * (0.5 * AIR_DENSITY_KG_M3 * drag_area * v_rel.norm());
            }
            let penetration = state.pos.z - flight.ground_z_m;
            if penetration > 0.0 {
                let normal = (GROUND_STIFFNESS_N_M * penetration + GROUND_DAMPING_N_S_M * state.vel.z).max(0.0);
                force.z -= normal;
                // Friction and rolling resistance: a resting load does not slide or spin.
                force.x -= GROUND_DAMPING_N_S_M * state.vel.x;
                force.y -= GROUND_DAMPING_N_S_M * state.vel.y;
                torque -= state.omega * 2.0;
            }
            let acc = force / mass;
            let omega_dot = inertia_inv * (torque - state.omega.cross(&(inertia * state.omega)));
            state.vel += acc * h;
            state.pos += state.vel * h;
            state.omega += omega_dot * h;
            state.att *= UnitQuaternion::from_scaled_axis(state.omega * h);
            t += h;
        }
        states.push(state);
        // Empty without cable mass: nothing to do.
        for (i, (j, v0)) in impulse.iter_mut().zip(interval_start_vel.iter_mut()).enumerate() {
            let v1 = drones.motion(i, target + params.sensor_latency_s).1;
            *j -= (v1 - *v0) * half_cable_mass;
            *v0 = v1;
        }
        let span = target - interval_start;
        for j in &mut impulse {
            drone_forces.push(if span > 0.0 { *j / span } else { Vector3::zeros() });
            *j = Vector3::zeros();
        }
        interval_start = target;
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::diagnose::flight::Track;

    /// Drones hovering still on a circle of radius `r` (one drone: straight above), the load below.
    pub(crate) fn hovering_flight(drones: usize, r: f64, seconds: f64, p: &Params) -> Flight {
        let h = ((p.cable_length_m).powi(2) - (r - p.load_attach_radius_m).powi(2)).sqrt() + p.load_attach_height_m;
        let n = (seconds * 10.0) as usize + 1;
        let drone_pos = (0..drones)
            .map(|i| {
                let a = i as f64 * 2.0 * std::f64::consts::PI / drones as f64;
                vec![Vector3::new(r * a.cos(), r * a.sin(), -h - 1.0); n]
            })
            .collect();
        Flight {
            name: "hover".into(),
            t_s: (0..n).map(|k| k as f64 * 0.1).collect(),
            phase: vec!["HOLD"; n],
            load_pos: vec![Vector3::new(0.0, 0.0, -1.0); n],
            load_att: vec![UnitQuaternion::identity(); n],
            load_valid: vec![true; n],
            load_fit: Vec::new(),
            drone_vel: vec![Vec::new(); drones],
            drone_thrust_axis: vec![Vec::new(); drones],
            drone_pos,
            drone_att: vec![vec![UnitQuaternion::identity(); n]; drones],
            drone_thrust: Vec::new(),
            ground_z_m: 0.0,
            nominal: None,
            load_track: Track::default(),
            drone_tracks: Vec::new(),
        }
        .with_tracks_from_samples()
    }

    /// `p`'s prediction at `times` from the load at rest where `flight` logged it first.
    fn from_rest(flight: &Flight, p: &Params, att: &[Vector3<f64>], times: &[f64]) -> Prediction {
        let mut out = Prediction::default();
        predict(flight, p, att, at_rest(flight.load_pos[0]), 0.0, times, &mut out);
        out
    }

    fn at_rest(pos: Vector3<f64>) -> LoadState {
        LoadState {
            pos,
            vel: Vector3::zeros(),
            att: UnitQuaternion::identity(),
            omega: Vector3::zeros(),
        }
    }

    #[test]
    fn load_hangs_still_at_the_geometric_equilibrium() {
        let p = Params::musls_rig();
        let flight = hovering_flight(3, 1.0, 5.0, &p);
        let att = attachment_points(&flight, &p);
        let out = from_rest(&flight, &p, &att, &[1.0, 3.0, 5.0]);
        // The static stretch under m g / 3 per cable (well under 0.1 mm) is the only departure.
        for s in &out.states {
            assert!((s.pos - flight.load_pos[0]).norm() < 1e-3, "{:?}", s.pos);
            assert!(s.att.angle() < 1e-3);
        }
    }

    #[test]
    fn a_light_load_on_stiff_cables_takes_shorter_steps_and_still_hangs_still() {
        let mut p = Params::musls_rig();
        let flight = hovering_flight(3, 1.0, 5.0, &p);
        let att = attachment_points(&flight, &p);
        let k = p.cable_stiffness_n / p.cable_length_m;
        let nominal = stable_step_s(k, p.cable_damping_ratio, p.mass_kg(), &p.inertia(), &att);
        assert!(nominal > p.dt_s, "the nominal rig's step limit {nominal} s");
        // A 0.1 kg load: its axial mode (3 k / m)^0.5 is 1170 rad/s, unstable at 2 ms steps.
        p.load_mass_kg = 0.1;
        let light = stable_step_s(k, p.cable_damping_ratio, p.mass_kg(), &p.inertia(), &att);
        let axial = (3.0 * k / p.mass_kg()).sqrt();
        let limit = 2.0 * ((1.0 + 0.04f64).sqrt() - 0.2) / axial;
        assert!(light < limit && light < p.dt_s, "step {light} s, limit {limit} s");
        let out = from_rest(&flight, &p, &att, &[1.0, 3.0, 5.0]);
        for s in &out.states {
            assert!((s.pos - flight.load_pos[0]).norm() < 1e-3, "{:?}", s.pos);
            assert!(s.att.angle() < 1e-3);
        }
    }

    #[test]
    fn small_swing_under_one_drone_has_the_pendulum_period() {
        let mut p = Params::musls_rig();
        p.load_attach_radius_m = 0.0;
        p.load_attach_height_m = 0.0;
        p.cable_damping_ratio = 0.0;
        let flight = hovering_flight(1, 0.0, 20.0, &p);
        let att = attachment_points(&flight, &p);
        let times: Vec<f64> = (1..=20_000).map(|k| k as f64 * 1e-3).collect();
        let mut out = Prediction::default();
        let start = at_rest(flight.load_pos[0] + Vector3::new(0.05, 0.0, 0.0));
        predict(&flight, &p, &att, start, 0.0, &times, &mut out);
        let out = &out.states;
        let crossings: Vec<f64> = (1..out.len())
            .filter(|&k| out[k - 1].pos.x > 0.0 && out[k].pos.x <= 0.0)
            .map(|k| times[k])
            .collect();
        assert!(crossings.len() >= 4, "{} crossings", crossings.len());
        let period = (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
        let expected = 2.0 * std::f64::consts::PI * (p.cable_length_m / GRAVITY_M_S2).sqrt();
        assert!(
            (period - expected).abs() / expected < 0.01,
            "period {period} s, expected {expected} s"
        );
    }

    #[test]
    fn heavy_cables_pull_the_hovering_drones_as_a_shallow_catenary_does() {
        // A parabolic cable between the load's attachment and the drone: the horizontal pull H is
        // the same at both ends, the drone carries the load's share plus the whole cable's weight
        // w L, and the chord's slope is the mean of the end slopes, so H = (V_load + w L / 2) s / z.
        let mut p = Params::musls_rig();
        p.cable_linear_density_kg_m = 0.05;
        let flight = hovering_flight(3, 1.0, 4.0, &p);
        let att = attachment_points(&flight, &p);
        let out = from_rest(&flight, &p, &att, &[3.0, 4.0]);
        let load = out.states[1].pos;
        let cable_weight = 0.05 * p.cable_length_m * GRAVITY_M_S2;
        // Step by step the pull is steady: the sag follows the tension slowly (taken from the
        // previous step's tension, the two chatter from step to step).
        let steps: Vec<f64> = (1..=50).map(|k| 3.0 + k as f64 * 1e-3).collect();
        let mut fine = Prediction::default();
        predict(&flight, &p, &att, out.states[0], 3.0, &steps, &mut fine);
        let pulls: Vec<f64> = fine.drone_forces.iter().step_by(3).map(|f| f.z).collect();
        let (lo, hi) = pulls
            .iter()
            .fold((f64::MAX, f64::MIN), |(lo, hi), &z| (lo.min(z), hi.max(z)));
        assert!(
            hi - lo < 0.01 * hi,
            "drone 1's pull ranges {lo} to {hi} N from step to step"
        );
        for (i, r_body) in att.iter().enumerate() {
            let chord = flight.drone_pos[i][0] - (load + r_body);
            let (s, z) = (chord.xy().norm(), -chord.z);
            let v_load = p.load_mass_kg * GRAVITY_M_S2 / 3.0;
            let h = (v_load + 0.5 * cable_weight) * s / z;
            let on_drone = out.drone_forces[3 + i];
            let toward_load = -chord.xy().normalize();
            assert!(
                (on_drone.xy().dot(&toward_load) / h - 1.0).abs() < 0.01,
                "drone {i}: {on_drone:?}, H {h}"
            );
            assert!(
                (on_drone.z / (v_load + cable_weight) - 1.0).abs() < 0.01,
                "drone {i}: {on_drone:?}"
            );
        }
    }

    #[test]
    fn a_drone_climbing_at_constant_acceleration_carries_load_and_cable_at_g_plus_a() {
        // One drone straight above: once the start's transient has rung down (the axial mode's
        // decay time is 0.03 s), its cable pulls it down with (m_load + m_cable)(g + a): the load
        // and the lower half through the tension, the upper half by its weight and inertia.
        let mut p = Params::musls_rig();
        p.load_attach_radius_m = 0.0;
        p.load_attach_height_m = 0.0;
        p.cable_linear_density_kg_m = 0.2;
        let climb = 5.0;
        let mut flight = hovering_flight(1, 0.0, 3.0, &p);
        for (k, &t) in flight.t_s.iter().enumerate() {
            flight.drone_pos[0][k].z -= 0.5 * climb * t * t;
        }
        let flight = flight.with_tracks_from_samples();
        let att = attachment_points(&flight, &p);
        let times: Vec<f64> = (0..=20).map(|k| 1.0 + 0.05 * k as f64).collect();
        let mut out = Prediction::default();
        predict(&flight, &p, &att, at_rest(flight.load_pos[0]), 0.0, &times, &mut out);
        let cable_kg = 0.2 * p.cable_length_m;
        let expected = (p.load_mass_kg + cable_kg) * (GRAVITY_M_S2 + climb);
        let without_inertia = expected - 0.5 * cable_kg * climb;
        for f in &out.drone_forces[1..] {
            assert!(
                (f.z / expected - 1.0).abs() < 0.005,
                "pull {} N, expected {expected} N (without the upper half's inertia {without_inertia} N)",
                f.z
            );
            assert!(f.xy().norm() < 1e-6 * expected, "{f:?}");
        }
    }

    #[test]
    fn longer_cables_lower_the_load_by_the_length_change_projected_on_the_vertical() {
        let p = Params::musls_rig();
        let flight = hovering_flight(3, 1.0, 3.0, &p);
        let att = attachment_points(&flight, &p);
        let mut longer = p.clone();
        longer.cable_length_error_m = 0.05;
        longer.cable_damping_ratio = 1.0;
        let out = from_rest(&flight, &longer, &att, &[3.0]);
        let h0 = (p.cable_length_m.powi(2) - 0.81).sqrt();
        let h1 = ((p.cable_length_m + 0.05).powi(2) - 0.81).sqrt();
        let drop = out.states[0].pos.z - flight.load_pos[0].z;
        assert!(
            (drop - (h1 - h0)).abs() < 2e-3,
            "dropped {drop} m, geometry says {}",
            h1 - h0
        );
    }
}
