//! What each drone's sensors read, as PX4's MAVLink simulator interface carries them:
//! HIL_SENSOR (accelerometer and gyroscope every step, magnetometer, barometer), HIL_GPS, and
//! HIL_STATE_QUATERNION (the ground truth PX4 logs as `vehicle_*_groundtruth`).
//!
//! The world's NED origin lies on the ground at [`Home`]; positions become latitude and
//! longitude on a local tangent plane (metres of flight, so the flat Earth is exact to well under
//! a millimetre).

use mavlink::dialects::common::{
    HIL_GPS_DATA, HIL_SENSOR_DATA, HIL_STATE_QUATERNION_DATA, HilSensorUpdatedFlags, MavMessage,
};
use nalgebra::UnitQuaternion;
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

use crate::world::{RigidBody, V3};

const EARTH_RADIUS_M: f64 = 6_378_137.0;
/// ISA sea-level pressure (hPa) and temperature (K), lapse rate (K/m) and the exponent g M / (R L).
const SEA_LEVEL_HPA: f64 = 1013.25;
const SEA_LEVEL_K: f64 = 288.15;
const LAPSE_K_M: f64 = 0.0065;
const BARO_EXPONENT: f64 = 5.255_88;

/// Where the world's origin is on Earth, and the Earth's field there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Home {
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Ground height above mean sea level, m.
    pub alt_m: f64,
    /// Magnetic declination and inclination (rad) and field strength (gauss).
    pub mag_declination_rad: f64,
    pub mag_inclination_rad: f64,
    pub mag_strength_gauss: f64,
}

impl Home {
    /// PX4's default SITL home (Zurich), with the field PX4's own world magnetic model table
    /// gives there: EKF2 refuses a magnetometer that disagrees with that table.
    pub const PX4_DEFAULT: Self = Self {
        lat_deg: 47.397742,
        lon_deg: 8.545594,
        alt_m: 488.0,
        mag_declination_rad: 0.058_476,
        mag_inclination_rad: 1.102_170,
        mag_strength_gauss: 0.482_237,
    };

    /// Latitude and longitude (degE7) and altitude above sea level (mm) of a NED position.
    pub fn geodetic(&self, ned: &V3) -> (i32, i32, i32) {
        let lat = self.lat_deg + (ned.x / EARTH_RADIUS_M).to_degrees();
        let lon = self.lon_deg + (ned.y / (EARTH_RADIUS_M * self.lat_deg.to_radians().cos())).to_degrees();
        let alt = self.alt_m - ned.z;
        (
            (lat * 1e7).round() as i32,
            (lon * 1e7).round() as i32,
            (alt * 1e3).round() as i32,
        )
    }

    /// The Earth's field in NED, gauss.
    pub fn field_ned_gauss(&self) -> V3 {
        let (d, i, f) = (
            self.mag_declination_rad,
            self.mag_inclination_rad,
            self.mag_strength_gauss,
        );
        V3::new(f * i.cos() * d.cos(), f * i.cos() * d.sin(), f * i.sin())
    }
}

/// Standard-atmosphere static pressure (hPa) and temperature (°C) at `alt_m` above sea level.
pub fn isa(alt_m: f64) -> (f64, f64) {
    let t = SEA_LEVEL_K - LAPSE_K_M * alt_m;
    (SEA_LEVEL_HPA * (t / SEA_LEVEL_K).powf(BARO_EXPONENT), t - 273.15)
}

/// One standard deviation of each sensor's white noise, per sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorNoise {
    pub accel_m_s2: f64,
    pub gyro_rad_s: f64,
    pub mag_gauss: f64,
    pub baro_hpa: f64,
    /// GNSS position, per axis; an RTK receiver, as a lab flying a slung load would use.
    pub gps_m: f64,
    pub gps_vel_m_s: f64,
}

impl SensorNoise {
    /// An IMU of the Pixhawk 6X's class (ICM-42688-P), a baro of 1 Pa, RTK GNSS.
    pub const PIXHAWK: Self = Self {
        accel_m_s2: 0.02,
        gyro_rad_s: 0.002,
        mag_gauss: 0.001,
        baro_hpa: 0.01,
        gps_m: 0.01,
        gps_vel_m_s: 0.02,
    };
    pub const NONE: Self = Self {
        accel_m_s2: 0.0,
        gyro_rad_s: 0.0,
        mag_gauss: 0.0,
        baro_hpa: 0.0,
        gps_m: 0.0,
        gps_vel_m_s: 0.0,
    };
}

/// How often the slower sensors report, µs (the IMU reports at every step).
const MAG_PERIOD_US: u64 = 10_000;
const BARO_PERIOD_US: u64 = 20_000;
const GPS_PERIOD_US: u64 = 100_000;
const TRUTH_PERIOD_US: u64 = 20_000;

#[derive(Debug, Clone)]
struct DroneSensors {
    prev_vel_ned: V3,
    next_mag_us: u64,
    next_baro_us: u64,
    next_gps_us: u64,
    next_truth_us: u64,
}

/// The sensors of every drone, with one seeded generator for their noise.
#[derive(Debug, Clone)]
pub struct HilSensors {
    home: Home,
    noise: SensorNoise,
    gravity_m_s2: f64,
    /// Added to the world's time for HIL_GPS's UTC time.
    unix_start_us: u64,
    rng: StdRng,
    drones: Vec<DroneSensors>,
}

fn gauss(rng: &mut StdRng, std: f64) -> f64 {
    if std > 0.0 {
        Normal::new(0.0, std).map_or(0.0, |n| n.sample(rng))
    } else {
        0.0
    }
}

fn noisy(rng: &mut StdRng, v: V3, std: f64) -> V3 {
    v + V3::new(gauss(rng, std), gauss(rng, std), gauss(rng, std))
}

impl HilSensors {
    pub fn new(
        drones: usize,
        home: Home,
        noise: SensorNoise,
        gravity_m_s2: f64,
        seed: u64,
        unix_start_us: u64,
    ) -> Self {
        let d = DroneSensors {
            prev_vel_ned: V3::zeros(),
            next_mag_us: 0,
            next_baro_us: 0,
            next_gps_us: 0,
            next_truth_us: 0,
        };
        Self {
            home,
            noise,
            gravity_m_s2,
            unix_start_us,
            rng: StdRng::seed_from_u64(seed),
            drones: vec![d; drones],
        }
    }

    pub fn home(&self) -> &Home {
        &self.home
    }

    /// Drone `i`'s messages at `t_us` (µs, nonzero: PX4's clock follows it), `dt_s` after the
    /// last call: the sensors read `body` (the drone as it was a latency ago, for the
    /// `sensor_latency_s` effect), the ground truth reads `truth`. The IMU's specific force is the
    /// mean acceleration over the interval, as a delta-velocity IMU measures it.
    pub fn sample(
        &mut self,
        i: usize,
        t_us: u64,
        body: &RigidBody,
        truth: &RigidBody,
        dt_s: f64,
        out: &mut Vec<MavMessage>,
    ) {
        let rng = &mut self.rng;
        let n = self.noise;
        let s = &mut self.drones[i];
        let acc_ned = if dt_s > 0.0 {
            (body.vel_ned_m_s - s.prev_vel_ned) / dt_s
        } else {
            V3::zeros()
        };
        s.prev_vel_ned = body.vel_ned_m_s;
        let to_body = body.att.inverse();
        let specific = to_body * (acc_ned - V3::new(0.0, 0.0, self.gravity_m_s2));
        let accel = noisy(rng, specific, n.accel_m_s2);
        let gyro = noisy(rng, body.omega_frd_rad_s, n.gyro_rad_s);
        let mut flags = HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_XACC
            | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_YACC
            | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_ZACC
            | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_XGYRO
            | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_YGYRO
            | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_ZGYRO;
        let mut mag = V3::zeros();
        if due(&mut s.next_mag_us, t_us, MAG_PERIOD_US) {
            mag = noisy(rng, to_body * self.home.field_ned_gauss(), n.mag_gauss);
            flags |= HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_XMAG
                | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_YMAG
                | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_ZMAG;
        }
        let alt_m = self.home.alt_m - body.pos_ned_m.z;
        let (mut pressure, mut temperature, mut pressure_alt) = (0.0, 0.0, 0.0);
        if due(&mut s.next_baro_us, t_us, BARO_PERIOD_US) {
            let (p, t) = isa(alt_m);
            pressure = p + gauss(rng, n.baro_hpa);
            temperature = t;
            pressure_alt = alt_m;
            flags |= HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_ABS_PRESSURE
                | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_PRESSURE_ALT
                | HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_TEMPERATURE;
        }
        out.push(MavMessage::HIL_SENSOR(HIL_SENSOR_DATA {
            time_usec: t_us,
            xacc: accel.x as f32,
            yacc: accel.y as f32,
            zacc: accel.z as f32,
            xgyro: gyro.x as f32,
            ygyro: gyro.y as f32,
            zgyro: gyro.z as f32,
            xmag: mag.x as f32,
            ymag: mag.y as f32,
            zmag: mag.z as f32,
            abs_pressure: pressure as f32,
            diff_pressure: 0.0,
            pressure_alt: pressure_alt as f32,
            temperature: temperature as f32,
            fields_updated: flags,
            id: 0,
        }));
        if due(&mut s.next_gps_us, t_us, GPS_PERIOD_US) {
            let pos = noisy(rng, body.pos_ned_m, n.gps_m);
            let vel = noisy(rng, body.vel_ned_m_s, n.gps_vel_m_s);
            let (lat, lon, alt) = self.home.geodetic(&pos);
            let ground_speed = vel.x.hypot(vel.y);
            let cog = if ground_speed > 0.1 {
                (vel.y.atan2(vel.x).to_degrees().rem_euclid(360.0) * 100.0) as u16
            } else {
                u16::MAX
            };
            out.push(MavMessage::HIL_GPS(HIL_GPS_DATA {
                time_usec: self.unix_start_us + t_us,
                lat,
                lon,
                alt,
                eph: 30,
                epv: 40,
                vel: cm_u16(ground_speed),
                vn: cm_i16(vel.x),
                ve: cm_i16(vel.y),
                vd: cm_i16(vel.z),
                cog,
                fix_type: 3,
                satellites_visible: 16,
                id: 0,
                yaw: 0,
            }));
        }
        if due(&mut s.next_truth_us, t_us, TRUTH_PERIOD_US) {
            out.push(ground_truth(&self.home, t_us, truth, &acc_ned));
        }
    }
}

/// Whether a sensor of this period reports at `t_us`; keeps its phase, so its mean rate is exact
/// whatever the step, and skips what a stall left behind.
fn due(next_us: &mut u64, t_us: u64, period_us: u64) -> bool {
    if t_us < *next_us {
        return false;
    }
    *next_us += period_us;
    if *next_us <= t_us {
        *next_us = t_us + period_us;
    }
    true
}

fn cm_u16(v: f64) -> u16 {
    (v * 100.0).round().clamp(0.0, f64::from(u16::MAX)) as u16
}

fn cm_i16(v: f64) -> i16 {
    (v * 100.0).round().clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
}

/// The truth PX4 logs; its acceleration is the sensed one (PX4's ground-truth topics do not
/// carry it).
fn ground_truth(home: &Home, t_us: u64, body: &RigidBody, acc_ned: &V3) -> MavMessage {
    let q: &UnitQuaternion<f64> = &body.att;
    let (lat, lon, alt) = home.geodetic(&body.pos_ned_m);
    let milli_g = |a: f64| {
        (a / 9.806_65 * 1000.0)
            .round()
            .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
    };
    MavMessage::HIL_STATE_QUATERNION(HIL_STATE_QUATERNION_DATA {
        time_usec: t_us,
        attitude_quaternion: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        rollspeed: body.omega_frd_rad_s.x as f32,
        pitchspeed: body.omega_frd_rad_s.y as f32,
        yawspeed: body.omega_frd_rad_s.z as f32,
        lat,
        lon,
        alt,
        vx: cm_i16(body.vel_ned_m_s.x),
        vy: cm_i16(body.vel_ned_m_s.y),
        vz: cm_i16(body.vel_ned_m_s.z),
        ind_airspeed: 0,
        true_airspeed: 0,
        xacc: milli_g(acc_ned.x),
        yacc: milli_g(acc_ned.y),
        zacc: milli_g(acc_ned.z),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn body() -> RigidBody {
        let mut b = RigidBody::new(2.0, V3::new(0.02, 0.02, 0.04));
        b.refresh_frames();
        b
    }

    fn sensor(msgs: &[MavMessage]) -> &HIL_SENSOR_DATA {
        msgs.iter()
            .find_map(|m| match m {
                MavMessage::HIL_SENSOR(s) => Some(s),
                _ => None,
            })
            .unwrap()
    }

    #[test]
    fn a_drone_at_rest_feels_gravity_up_and_the_local_field() {
        let mut s = HilSensors::new(1, Home::PX4_DEFAULT, SensorNoise::NONE, 9.81, 1, 0);
        let mut out = Vec::new();
        s.sample(0, 4000, &body(), &body(), 0.004, &mut out);
        let imu = sensor(&out);
        assert_eq!((imu.xacc, imu.yacc), (0.0, 0.0));
        assert!((imu.zacc + 9.81).abs() < 1e-6, "FRD z points down: {}", imu.zacc);
        let b = V3::new(f64::from(imu.xmag), f64::from(imu.ymag), f64::from(imu.zmag));
        assert!((b.norm() - 0.482_237).abs() < 1e-5);
        // Inclination: the field dips 63 degrees below the horizon in Zurich.
        assert!((b.z.atan2(b.x.hypot(b.y)).to_degrees() - 63.15).abs() < 0.01);
        assert!(out.iter().any(|m| matches!(m, MavMessage::HIL_GPS(_))));
    }

    #[test]
    fn a_yawed_drone_sees_the_field_turned_the_other_way() {
        let mut s = HilSensors::new(1, Home::PX4_DEFAULT, SensorNoise::NONE, 9.81, 1, 0);
        let mut b = body();
        b.att = UnitQuaternion::from_euler_angles(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        b.refresh_frames();
        let mut out = Vec::new();
        s.sample(0, 4000, &b, &b, 0.004, &mut out);
        let imu = sensor(&out);
        // Facing east, magnetic north (3.35 deg east of true) is on the left: -y in FRD.
        let heading = -f64::from(imu.ymag).atan2(f64::from(imu.xmag));
        assert!(
            (heading.to_degrees() - (90.0 - 3.35)).abs() < 0.01,
            "{}",
            heading.to_degrees()
        );
    }

    #[test]
    fn barometer_follows_the_standard_atmosphere() {
        // ISA: 1013.25 hPa at sea level, 898.75 hPa at 1000 m (ICAO tables).
        assert!((isa(0.0).0 - 1013.25).abs() < 1e-9);
        assert!((isa(1000.0).0 - 898.75).abs() < 0.05, "{}", isa(1000.0).0);
        assert!((isa(1000.0).1 - 8.5).abs() < 1e-9);
    }

    #[test]
    fn geodetic_moves_a_metre_north_by_its_angle() {
        let h = Home::PX4_DEFAULT;
        let (lat0, lon0, alt0) = h.geodetic(&V3::zeros());
        let (lat1, lon1, alt1) = h.geodetic(&V3::new(100.0, 0.0, -10.0));
        // 100 m along a meridian of the 6378 km sphere: 0.000898 deg.
        let dlat_deg = f64::from(lat1 - lat0) * 1e-7;
        assert!(
            (dlat_deg - (100.0 / 6_378_137.0f64).to_degrees()).abs() < 2e-7,
            "{dlat_deg}"
        );
        assert_eq!(lon1, lon0);
        assert_eq!(alt1 - alt0, 10_000);
    }

    #[test]
    fn slower_sensors_report_at_their_rates() {
        let mut s = HilSensors::new(1, Home::PX4_DEFAULT, SensorNoise::PIXHAWK, 9.81, 1, 0);
        let (mut gps, mut baro, mut mag) = (0, 0, 0);
        let mut out = Vec::new();
        // The second second at 250 Hz: the first reports of all come at the first sample.
        for t_us in (1..=500u64).map(|k| k * 4000) {
            out.clear();
            s.sample(0, t_us, &body(), &body(), 0.004, &mut out);
            if t_us <= 1_000_000 {
                continue;
            }
            let imu = sensor(&out);
            baro += u32::from(
                imu.fields_updated
                    .contains(HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_ABS_PRESSURE),
            );
            mag += u32::from(
                imu.fields_updated
                    .contains(HilSensorUpdatedFlags::HIL_SENSOR_UPDATED_XMAG),
            );
            gps += out.iter().filter(|m| matches!(m, MavMessage::HIL_GPS(_))).count();
        }
        assert_eq!((gps, baro, mag), (10, 50, 100));
    }
}
