//! The virtual structure (thesis Eq. 3.5): T_id^W = T_Ld^W T_id^Ld.
//!
//! Drones sit evenly on a circle of radius r about the load, at the height where a taut cable of
//! length L reaches an attachment point at radius r_a, each yawed to face the load. Also the two
//! safety limits of the formation: a minimum drone height, and inter-drone distance bounds.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::config::FormationConfig;

/// A desired load state: pose, and its derivatives for feed-forward (NED world frame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadReference {
    pub position_ned: Vector3<f32>,
    /// Load yaw; the reference load is level.
    pub yaw_rad: f32,
    pub velocity_ned: Vector3<f32>,
    pub acceleration_ned: Vector3<f32>,
    pub yawspeed_rad_s: f32,
    pub yaw_accel_rad_s2: f32,
}

impl LoadReference {
    /// The load at rest at `position_ned` with `yaw_rad`.
    pub fn at_rest(position_ned: Vector3<f32>, yaw_rad: f32) -> Self {
        Self {
            position_ned,
            yaw_rad,
            velocity_ned: Vector3::zeros(),
            acceleration_ned: Vector3::zeros(),
            yawspeed_rad_s: 0.0,
            yaw_accel_rad_s2: 0.0,
        }
    }

    pub fn pose(&self) -> Isometry3<f32> {
        Isometry3::from_parts(
            Translation3::from(self.position_ned),
            UnitQuaternion::from_euler_angles(0.0, 0.0, self.yaw_rad),
        )
    }

    /// Quaternion (w, x, y, z) of the load's FRD body in NED.
    pub fn q_wxyz(&self) -> [f32; 4] {
        let q = self.pose().rotation;
        [q.w, q.i, q.j, q.k]
    }
}

/// One drone's setpoint in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DroneSetpoint {
    pub position_ned: Vector3<f32>,
    pub velocity_ned: Vector3<f32>,
    pub acceleration_ned: Vector3<f32>,
    pub yaw_rad: f32,
    pub yawspeed_rad_s: f32,
}

/// The virtual structure of N drones around the load.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Formation {
    drones: u8,
    radius_m: f32,
    slot0_angle_rad: f32,
    /// z of every drone in the load frame (FRD, negative: above the load).
    drone_z_m: f32,
    /// Horizontal acceleration that cancels one cable's nominal inward pull on its drone, per unit
    /// of carried load (outward, in the load frame's radial direction); 0 when switched off.
    pull_accel_m_s2: f32,
    /// Per unit of the load's horizontal acceleration: how much of it one drone's cable pull
    /// passes on to that drone (2 m_L / (n m_d), from the least-norm tension split); 0 when off.
    inertial_share: f32,
}

/// Wraps an angle to (-pi, pi].
pub fn wrap_pi(angle_rad: f32) -> f32 {
    let two_pi = 2.0 * core::f32::consts::PI;
    let a = angle_rad - two_pi * libm::floorf((angle_rad + core::f32::consts::PI) / two_pi);
    if a <= -core::f32::consts::PI { a + two_pi } else { a }
}

impl Formation {
    /// The structure for `drones` drones; the config must have been validated.
    pub fn new(config: &FormationConfig, drones: u8) -> Self {
        let horizontal_m = config.radius_m - config.attach_radius_m;
        let cable_height_m =
            libm::sqrtf((config.cable_length_m * config.cable_length_m - horizontal_m * horizontal_m).max(0.0));
        // Each taut cable carries m g / n vertically; its horizontal part is that times the
        // cable's run over its rise.
        let n = f32::from(drones.max(1));
        let pull_accel_m_s2 = if config.cable_feedforward && cable_height_m > 1e-3 {
            config.load_mass_kg * crate::estimator::GRAVITY_M_S2 as f32 / n * (horizontal_m / cable_height_m)
                / config.drone_mass_kg
        } else {
            0.0
        };
        Self {
            drones: drones.max(1),
            radius_m: config.radius_m,
            slot0_angle_rad: config.slot0_angle_rad,
            drone_z_m: config.load_attach_z_m - cable_height_m - config.drone_attach_z_m,
            pull_accel_m_s2,
            inertial_share: if config.cable_feedforward {
                2.0 * config.load_mass_kg / (n * config.drone_mass_kg)
            } else {
                0.0
            },
        }
    }

    /// The acceleration feed-forward (world frame) that cancels drone `slot`'s cable pull when the
    /// cables carry `carried` (0..=1) of the load's weight: outward from the load's axis.
    ///
    /// The load's horizontal acceleration `a` needs a horizontal cable force m_L a. With n cables
    /// evenly spaced at one angle, the least-norm split of the tensions changes cable i's by
    /// (2 / (n sin θ)) e_i · m_L a, with e_i its radial direction; its horizontal part on the drone
    /// is then (2 / n) (e_i · m_L a) e_i, whatever the cable angle θ. The vertical part is left to
    /// PX4's hover-thrust estimate, which learns the load's weight.
    pub fn cable_pull_feedforward(&self, load: &LoadReference, slot: u8, carried: f32) -> Vector3<f32> {
        let phi = self.slot_angle_rad(slot) + load.yaw_rad;
        let (s, c) = libm::sincosf(phi);
        let radial = Vector3::new(c, s, 0.0);
        let inertial = self.inertial_share * radial.dot(&load.acceleration_ned);
        radial * ((self.pull_accel_m_s2 + inertial) * carried.clamp(0.0, 1.0))
    }

    pub fn drones(&self) -> u8 {
        self.drones
    }

    /// Height of the drones above the load's centre when the cables are taut.
    pub fn height_above_load_m(&self) -> f32 {
        -self.drone_z_m
    }

    /// Angle of slot `slot` about the load's z axis.
    pub fn slot_angle_rad(&self, slot: u8) -> f32 {
        self.slot0_angle_rad + 2.0 * core::f32::consts::PI * f32::from(slot) / f32::from(self.drones)
    }

    /// T_id^Ld: drone `slot` in the load frame, its x axis pointing at the load's axis.
    pub fn drone_in_load(&self, slot: u8) -> Isometry3<f32> {
        let phi = self.slot_angle_rad(slot);
        let (s, c) = libm::sincosf(phi);
        Isometry3::from_parts(
            Translation3::new(self.radius_m * c, self.radius_m * s, self.drone_z_m),
            UnitQuaternion::from_euler_angles(0.0, 0.0, wrap_pi(phi + core::f32::consts::PI)),
        )
    }

    /// Eq. 3.5 with feed-forward: the drone moves rigidly with the load.
    pub fn drone_setpoint(&self, load: &LoadReference, slot: u8) -> DroneSetpoint {
        let load_pose = load.pose();
        let local = self.drone_in_load(slot);
        let world = load_pose * local;
        // Lever arm from the load centre to the drone, in the world frame.
        let arm = load_pose.rotation * local.translation.vector;
        let omega = Vector3::new(0.0, 0.0, load.yawspeed_rad_s);
        let alpha = Vector3::new(0.0, 0.0, load.yaw_accel_rad_s2);
        let velocity = load.velocity_ned + omega.cross(&arm);
        let acceleration = load.acceleration_ned + alpha.cross(&arm) + omega.cross(&omega.cross(&arm));
        let (_, _, yaw) = world.rotation.euler_angles();
        DroneSetpoint {
            position_ned: world.translation.vector,
            velocity_ned: velocity,
            acceleration_ned: acceleration,
            yaw_rad: yaw,
            yawspeed_rad_s: load.yawspeed_rad_s,
        }
    }

    /// The load pose that puts drone `slot` at `drone_position_ned` (the inverse of Eq. 3.5
    /// for a level load with `yaw_rad`): the quasi-static estimate of where the load hangs.
    pub fn load_from_drone(&self, drone_position_ned: Vector3<f32>, yaw_rad: f32, slot: u8) -> Vector3<f32> {
        let rotation = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad);
        drone_position_ned - rotation * self.drone_in_load(slot).translation.vector
    }
}

/// The first pair of drones closer than `min_m` or farther than `max_m`, with their distance.
pub fn distance_violation(positions: &[(u8, Vector3<f32>)], min_m: f32, max_m: f32) -> Option<(u8, u8, f32)> {
    for (i, (a, pa)) in positions.iter().enumerate() {
        for (b, pb) in &positions[i + 1..] {
            let d = (Point3::from(*pa) - Point3::from(*pb)).norm();
            if !(min_m..=max_m).contains(&d) {
                return Some((*a, *b, d));
            }
        }
    }
    None
}

/// Raises a setpoint to `min_height_m` above the ground (z = 0, NED); true when it had to.
pub fn clamp_min_height(setpoint: &mut DroneSetpoint, min_height_m: f32) -> bool {
    let floor_z = -min_height_m;
    if setpoint.position_ned.z > floor_z {
        setpoint.position_ned.z = floor_z;
        setpoint.velocity_ned.z = setpoint.velocity_ned.z.min(0.0);
        setpoint.acceleration_ned.z = setpoint.acceleration_ned.z.min(0.0);
        true
    } else {
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::PI;

    const TOL: f32 = 1e-5;

    /// The real rig: r 1.25 m, L 2.2 m, attachment radius 0.095 m.
    fn thesis(drones: u8) -> Formation {
        Formation::new(&FormationConfig::default(), drones)
    }

    fn close(a: f32, b: f32) -> bool {
        (a - b).abs() < TOL
    }

    #[test]
    fn height_follows_from_cable_and_radii() {
        // sqrt(2.2^2 - (1.25 - 0.095)^2) = sqrt(4.84 - 1.334025) = sqrt(3.505975)
        assert!(close(thesis(3).height_above_load_m(), 1.872_424_7));
    }

    #[test]
    fn cable_pull_feedforward_cancels_the_static_pull_and_turns_with_the_load() {
        let f = thesis(3);
        // Per cable m g / 3 upward; horizontally that times (1.25 - 0.095) / 1.8724247; over 2 kg.
        let expected = 1.62 * 9.806_65 / 3.0 * (1.155 / 1.872_424_7) / 2.0;
        let load = LoadReference::at_rest(Vector3::new(0.0, 0.0, -1.0), 0.0);
        let a0 = f.cable_pull_feedforward(&load, 0, 1.0);
        assert!(close(a0.x, expected) && close(a0.y, 0.0) && a0.z == 0.0, "{a0:?}");
        // Half the weight carried, half the pull; never more than all of it.
        assert!(close(f.cable_pull_feedforward(&load, 0, 0.5).x, 0.5 * expected));
        assert!(close(f.cable_pull_feedforward(&load, 0, 3.0).x, expected));
        // Turned by 90 degrees, slot 0 sits east of the load and is pulled west: push east.
        let turned = LoadReference::at_rest(Vector3::new(0.0, 0.0, -1.0), PI / 2.0);
        let a = f.cable_pull_feedforward(&turned, 0, 1.0);
        assert!(close(a.x, 0.0) && close(a.y, expected), "{a:?}");
        // The load accelerating north at 1 m/s^2: slot 0 (north of it) is pulled back south by
        // 2/3 of m_L a over its mass, so it pushes north the more; slot 1 (at 120 deg) a quarter
        // of that, and it is radial.
        let mut moving = load;
        moving.acceleration_ned = Vector3::new(1.0, 0.0, 0.0);
        let share = 2.0 * 1.62 / (3.0 * 2.0);
        let a0 = f.cable_pull_feedforward(&moving, 0, 1.0);
        assert!(close(a0.x, expected + share) && close(a0.y, 0.0), "{a0:?}");
        let a1 = f.cable_pull_feedforward(&moving, 1, 1.0);
        let e1 = Vector3::new(-0.5, 0.866_025_4, 0.0);
        assert!(close((a1 - e1 * (expected - 0.5 * share)).norm(), 0.0), "{a1:?}");
        // Summed over the drones (times their mass), the feed-forwards make up m_L a: the static
        // parts cancel.
        let total: Vector3<f32> = (0..3).map(|k| f.cable_pull_feedforward(&moving, k, 1.0) * 2.0).sum();
        assert!(close(total.x, 1.62) && close(total.y, 0.0), "{total:?}");
        let off = Formation::new(
            &FormationConfig {
                cable_feedforward: false,
                ..FormationConfig::default()
            },
            3,
        );
        assert_eq!(off.cable_pull_feedforward(&load, 0, 1.0), Vector3::zeros());
    }

    #[test]
    fn three_drone_setpoints_match_hand_computed_values() {
        let f = thesis(3);
        let load = LoadReference::at_rest(Vector3::new(0.0, 0.0, -1.0), 0.0);
        let s0 = f.drone_setpoint(&load, 0);
        assert!(close(s0.position_ned.x, 1.25) && close(s0.position_ned.y, 0.0));
        assert!(close(s0.position_ned.z, -2.872_424_7));
        assert!(close(s0.yaw_rad.abs(), PI));
        let s1 = f.drone_setpoint(&load, 1);
        // 1.25 (cos 120, sin 120) = (-0.625, 1.0825318); facing the load: 300 deg = -60 deg.
        assert!(close(s1.position_ned.x, -0.625) && close(s1.position_ned.y, 1.082_531_8));
        assert!(close(s1.yaw_rad, -PI / 3.0));
        let s2 = f.drone_setpoint(&load, 2);
        assert!(close(s2.position_ned.x, -0.625) && close(s2.position_ned.y, -1.082_531_8));
        assert!(close(s2.yaw_rad, PI / 3.0));
    }

    #[test]
    fn load_yaw_and_offset_rotate_and_translate_the_structure() {
        let f = thesis(3);
        let load = LoadReference::at_rest(Vector3::new(10.0, -5.0, -2.0), PI / 2.0);
        let s0 = f.drone_setpoint(&load, 0);
        // Slot 0 at (1.25, 0) in the load frame, rotated by 90 deg: (0, 1.25).
        assert!(close(s0.position_ned.x, 10.0) && close(s0.position_ned.y, -3.75));
        assert!(close(s0.position_ned.z, -3.872_424_7));
        assert!(close(s0.yaw_rad, -PI / 2.0));
    }

    #[test]
    fn every_drone_faces_the_load_for_any_count() {
        for n in 3..=8 {
            let f = thesis(n);
            let load = LoadReference::at_rest(Vector3::new(1.0, 2.0, -1.5), 0.3);
            for slot in 0..n {
                let s = f.drone_setpoint(&load, slot);
                let to_load = load.position_ned - s.position_ned;
                let bearing = libm::atan2f(to_load.y, to_load.x);
                assert!(wrap_pi(bearing - s.yaw_rad).abs() < 1e-4, "n {n} slot {slot}");
                let horizontal = (to_load.x * to_load.x + to_load.y * to_load.y).sqrt();
                assert!((horizontal - 1.25).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn yawing_load_gives_tangential_velocity_and_centripetal_acceleration() {
        let f = thesis(3);
        let mut load = LoadReference::at_rest(Vector3::zeros(), 0.0);
        load.yawspeed_rad_s = 0.4;
        let s0 = f.drone_setpoint(&load, 0);
        // Drone at (1.25, 0): v = w x r = (0, 0.5, 0); a = -w^2 r = (-0.2, 0, 0).
        assert!(close(s0.velocity_ned.x, 0.0) && close(s0.velocity_ned.y, 0.5) && close(s0.velocity_ned.z, 0.0));
        assert!(close(s0.acceleration_ned.x, -0.2) && close(s0.acceleration_ned.y, 0.0));
        assert!(close(s0.yawspeed_rad_s, 0.4));
    }

    #[test]
    fn load_from_drone_inverts_the_structure() {
        let f = thesis(4);
        let load = LoadReference::at_rest(Vector3::new(3.0, 1.0, -1.2), 0.7);
        for slot in 0..4 {
            let s = f.drone_setpoint(&load, slot);
            let back = f.load_from_drone(s.position_ned, 0.7, slot);
            assert!((back - load.position_ned).norm() < 1e-4);
        }
    }

    #[test]
    fn distance_bounds_flag_close_and_far_pairs() {
        let f = thesis(3);
        let load = LoadReference::at_rest(Vector3::zeros(), 0.0);
        let mut p: heapless::Vec<(u8, Vector3<f32>), 3> = (0..3)
            .map(|s| (s + 1, f.drone_setpoint(&load, s).position_ned))
            .collect();
        // Side of the triangle: 1.25 sqrt(3) = 2.165 m.
        assert_eq!(distance_violation(&p, 0.7, 4.0), None);
        p[2].1 = p[0].1 + Vector3::new(0.3, 0.0, 0.0);
        assert_eq!(distance_violation(&p, 0.7, 4.0).map(|v| (v.0, v.1)), Some((1, 3)));
        p[2].1 = p[0].1 + Vector3::new(5.0, 0.0, 0.0);
        assert!(distance_violation(&p, 0.7, 4.0).is_some_and(|v| v.2 > 4.0));
    }

    #[test]
    fn min_height_raises_low_setpoints_only() {
        let mut s = DroneSetpoint {
            position_ned: Vector3::new(0.0, 0.0, -0.5),
            velocity_ned: Vector3::new(0.0, 0.0, 0.3),
            acceleration_ned: Vector3::zeros(),
            yaw_rad: 0.0,
            yawspeed_rad_s: 0.0,
        };
        assert!(clamp_min_height(&mut s, 1.0));
        assert_eq!(s.position_ned.z, -1.0);
        assert_eq!(s.velocity_ned.z, 0.0);
        assert!(!clamp_min_height(&mut s, 1.0));
    }

    #[test]
    fn wrap_pi_stays_in_range() {
        for k in -20..20 {
            let a = k as f32 * 0.7;
            let w = wrap_pi(a);
            assert!(w > -PI - 1e-6 && w <= PI + 1e-6);
            assert!((libm::sinf(w) - libm::sinf(a)).abs() < 1e-4);
        }
    }
}
