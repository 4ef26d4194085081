//! The MAVLink side of one emulated autopilot (system id i, component 1): decodes what the link
//! delivered, answers commands, parameters and time sync, takes offboard setpoints, and emits
//! the streams. Sans-I/O: bytes in, bytes out, with the time and the vehicle's state passed in.

use mavlink::SigningData;
use mavlink::dialects::common::{
    ATTITUDE_DATA, AUTOPILOT_VERSION_DATA, AttitudeTargetTypemask, COMMAND_INT_DATA, HIGHRES_IMU_DATA,
    HOME_POSITION_DATA, HighresImuUpdatedFlags, MESSAGE_INTERVAL_DATA, MavMessage, MavParamType, MavProtocolCapability,
    MavSysStatusSensor, PARAM_SET_DATA, PARAM_VALUE_DATA, SET_ATTITUDE_TARGET_DATA, SYS_STATUS_DATA, SYSTEM_TIME_DATA,
    TIMESYNC_DATA,
};
use slung_proto::mavlink_map::{
    attitude_to_mavlink, battery_status_to_mavlink, command_ack_to_mavlink, command_from_mavlink,
    extended_sys_state_from_land_detected, heartbeat_from_status, local_position_to_mavlink, odometry_to_mavlink,
    setpoint_from_mavlink,
};
use slung_proto::msg::{
    OffboardControlMode, TrajectorySetpoint, VehicleAttitude, VehicleCommand, VehicleCommandAck as Ack,
    VehicleLocalPosition, VehicleOdometry,
};

use super::commander::{Commander, VehicleState};
use super::frame::{Encoder, FrameDecoder, Received, signing_for_key};
use super::params::{ParamValue, Params};
use super::streams::{ON_REQUEST, Streams};

const COMPONENT_ID: u8 = 1;
const MAV_CMD_GET_MESSAGE_INTERVAL: u32 = 510;
const MAV_CMD_SET_MESSAGE_INTERVAL: u32 = 511;
const MAV_CMD_REQUEST_MESSAGE: u32 = 512;
const MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: u32 = 520;
const GRAVITY_M_S2: f32 = 9.806_65;

/// What the world says about one vehicle at a tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Snapshot {
    pub time_us: u64,
    pub unix_time_us: u64,
    /// The autopilot's estimate (NED, FRD, q w-x-y-z).
    pub odometry: VehicleOdometry,
    /// Specific force in the body (what an accelerometer reads), FRD.
    pub accel_frd_m_s2: [f32; 3],
    pub state: VehicleState,
}

/// One emulated PX4 autopilot's MAVLink server.
pub struct Vehicle {
    pub system_id: u8,
    pub commander: Commander,
    pub params: Params,
    pub streams: Streams,
    pub decoder: FrameDecoder,
    signing: Option<SigningData>,
    encoder: Encoder,
    out: Vec<u8>,
    inbox: Vec<Received>,
    /// Sender of the last message heard, to address TIMESYNC requests to.
    peer: (u8, u8),
}

impl Vehicle {
    pub fn new(system_id: u8, params: Params) -> Self {
        Self {
            system_id,
            commander: Commander::new(system_id),
            params,
            streams: Streams::onboard(),
            decoder: FrameDecoder::new(),
            signing: None,
            encoder: Encoder::new(system_id, COMPONENT_ID),
            out: Vec::with_capacity(16 * 1024),
            inbox: Vec::new(),
            peer: (0, 0),
        }
    }

    /// Sets (Some) or clears (None) the MAVLink 2 signing key. With a key, unsigned and wrongly
    /// signed messages are dropped unanswered and everything sent is signed.
    pub fn set_signing_key(&mut self, key: Option<[u8; 32]>) {
        self.signing = key.filter(|k| k.iter().any(|b| *b != 0)).map(|k| signing_for_key(k, 0));
    }

    pub fn signing_enabled(&self) -> bool {
        self.signing.is_some()
    }

    /// Bytes to send on the link; the caller empties the buffer.
    pub fn output(&mut self) -> &mut Vec<u8> {
        &mut self.out
    }

    /// Bytes from the link.
    pub fn receive(&mut self, bytes: &[u8], snap: &Snapshot) {
        let mut inbox = std::mem::take(&mut self.inbox);
        self.decoder.push(bytes, self.signing.as_ref(), &mut inbox);
        for r in inbox.drain(..) {
            self.handle(&r, snap);
        }
        self.inbox = inbox;
    }

    fn send(&mut self, message: &MavMessage) {
        self.encoder.push(message, self.signing.as_ref(), &mut self.out);
    }

    fn addressed_to_me(&self, message: &MavMessage) -> bool {
        use mavlink::Message;
        let system_ok = message.target_system_id().is_none_or(|t| t == 0 || t == self.system_id);
        let component_ok = message
            .target_component_id()
            .is_none_or(|c| c == 0 || c == COMPONENT_ID);
        system_ok && component_ok
    }

    fn handle(&mut self, r: &Received, snap: &Snapshot) {
        if !self.addressed_to_me(&r.message) {
            return;
        }
        self.peer = (r.system_id, r.component_id);
        let now = snap.time_us;
        match &r.message {
            MavMessage::COMMAND_LONG(m) => {
                let cmd = command_from_mavlink(m, r.system_id, r.component_id, now);
                self.command(&cmd, snap);
            }
            MavMessage::COMMAND_INT(m) => {
                let cmd = command_from_command_int(m, r.system_id, r.component_id, now);
                self.command(&cmd, snap);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
                // PX4 ignores frames other than LOCAL_NED and BODY_NED.
                if let Ok((sp, mode)) = setpoint_from_mavlink(m, snap.state.yaw_rad, now) {
                    self.commander.offboard_setpoint(sp, mode, now);
                }
            }
            MavMessage::SET_ATTITUDE_TARGET(m) => {
                let (sp, mode) = attitude_target_setpoint(m, snap, self.params.f32("MPC_THR_HOVER"), now);
                self.commander.offboard_setpoint(sp, mode, now);
            }
            MavMessage::MANUAL_CONTROL(_) => {
                self.commander.manual_control(now);
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for index in 0..self.params.len() {
                    self.send_param(index);
                }
            }
            MavMessage::PARAM_REQUEST_READ(m) => {
                let index = if m.param_index >= 0 {
                    Some(m.param_index as usize).filter(|i| *i < self.params.len())
                } else {
                    m.param_id.to_str().ok().and_then(|name| self.params.index_of(name))
                };
                if let Some(index) = index {
                    self.send_param(index);
                }
            }
            MavMessage::PARAM_SET(m) => self.param_set(m),
            MavMessage::TIMESYNC(m) if m.tc1 == 0 => {
                let reply = TIMESYNC_DATA {
                    tc1: (now * 1000) as i64,
                    ts1: m.ts1,
                    target_system: r.system_id,
                    target_component: r.component_id,
                };
                self.send(&MavMessage::TIMESYNC(reply));
            }
            MavMessage::SETUP_SIGNING(m) => self.set_signing_key(Some(m.secret_key)),
            _ => {}
        }
    }

    fn command(&mut self, cmd: &VehicleCommand, snap: &Snapshot) {
        let now = snap.time_us;
        let result = match cmd.command {
            MAV_CMD_SET_MESSAGE_INTERVAL => {
                if self.streams.set_interval(cmd.param1.round() as u32, cmd.param2, now) {
                    Ack::VEHICLE_CMD_RESULT_ACCEPTED
                } else {
                    Ack::VEHICLE_CMD_RESULT_FAILED
                }
            }
            MAV_CMD_GET_MESSAGE_INTERVAL => {
                let id = cmd.param1.round() as u32;
                match self.streams.interval_us(id) {
                    Some(interval_us) => {
                        let reply = MESSAGE_INTERVAL_DATA {
                            interval_us,
                            message_id: id as u16,
                        };
                        self.send(&MavMessage::MESSAGE_INTERVAL(reply));
                        Ack::VEHICLE_CMD_RESULT_ACCEPTED
                    }
                    None => Ack::VEHICLE_CMD_RESULT_DENIED,
                }
            }
            MAV_CMD_REQUEST_MESSAGE => {
                // PX4 answers DENIED when it has no such message to send.
                if self.send_message(cmd.param1.round() as u32, snap) {
                    Ack::VEHICLE_CMD_RESULT_ACCEPTED
                } else {
                    Ack::VEHICLE_CMD_RESULT_DENIED
                }
            }
            MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                self.send_message(148, snap);
                Ack::VEHICLE_CMD_RESULT_ACCEPTED
            }
            _ => self.commander.handle_command(cmd, now, &snap.state, &self.params),
        };
        let ack = Ack {
            timestamp: now,
            command: cmd.command,
            result,
            target_system: cmd.source_system,
            target_component: cmd.source_component,
            ..Ack::default()
        };
        if let Ok(m) = command_ack_to_mavlink(&ack) {
            self.send(&MavMessage::COMMAND_ACK(m));
        }
    }

    fn send_param(&mut self, index: usize) {
        let Some(p) = self.params.at(index) else {
            return;
        };
        // PX4 encodes INT32 parameters bytewise in the float (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE).
        let (param_value, param_type) = match p.value {
            ParamValue::Int(v) => (f32::from_bits(v as u32), MavParamType::MAV_PARAM_TYPE_INT32),
            ParamValue::Float(v) => (v, MavParamType::MAV_PARAM_TYPE_REAL32),
        };
        let m = PARAM_VALUE_DATA {
            param_value,
            param_count: self.params.len() as u16,
            param_index: index as u16,
            param_id: p.name.into(),
            param_type,
        };
        self.send(&MavMessage::PARAM_VALUE(m));
    }

    fn param_set(&mut self, m: &PARAM_SET_DATA) {
        let Ok(name) = m.param_id.to_str() else {
            return;
        };
        let value = match m.param_type {
            MavParamType::MAV_PARAM_TYPE_REAL32 => ParamValue::Float(m.param_value),
            _ => ParamValue::Int(m.param_value.to_bits() as i32),
        };
        // PX4 ignores unknown names (no PARAM_VALUE comes back, so the client times out).
        if let Some(index) = self.params.set(name.trim_end_matches('\0'), value) {
            self.send_param(index);
        }
    }

    /// Sends the streams due at `snap.time_us`.
    pub fn poll(&mut self, snap: &Snapshot) {
        let mut due = [0u32; 16];
        let mut n = 0;
        self.streams.due(snap.time_us, |id| {
            if n < due.len() {
                due[n] = id;
                n += 1;
            }
        });
        for id in &due[..n] {
            self.send_message(*id, snap);
        }
    }

    /// Sends message `id` once; false if this autopilot has no such message.
    pub fn send_message(&mut self, id: u32, snap: &Snapshot) -> bool {
        let Some(message) = self.build(id, snap) else {
            return false;
        };
        self.send(&message);
        true
    }

    fn build(&self, id: u32, snap: &Snapshot) -> Option<MavMessage> {
        let c = &self.commander;
        let odo = &snap.odometry;
        let now = snap.time_us;
        let boot_ms = (now / 1000) as u32;
        // PX4 stamps its estimates with the EKF's publication, which follows the sample by well
        // under a millisecond, not with the time the MAVLink stream happens to send them.
        let estimated_us = if odo.timestamp > 0 { odo.timestamp } else { now };
        let message = match id {
            0 => MavMessage::HEARTBEAT(heartbeat_from_status(&c.status)),
            1 => MavMessage::SYS_STATUS(self.sys_status()),
            2 => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                time_unix_usec: snap.unix_time_us,
                time_boot_ms: boot_ms,
            }),
            30 => {
                let q = odo.q;
                let roll = (2.0 * (q[0] * q[1] + q[2] * q[3])).atan2(1.0 - 2.0 * (q[1] * q[1] + q[2] * q[2]));
                let pitch = (2.0 * (q[0] * q[2] - q[3] * q[1])).clamp(-1.0, 1.0).asin();
                let [rollspeed, pitchspeed, yawspeed] = odo.angular_velocity;
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: (estimated_us / 1000) as u32,
                    roll,
                    pitch,
                    yaw: snap.state.yaw_rad,
                    rollspeed,
                    pitchspeed,
                    yawspeed,
                })
            }
            31 => {
                let att = VehicleAttitude {
                    timestamp: estimated_us,
                    timestamp_sample: odo.timestamp_sample,
                    q: odo.q,
                    ..VehicleAttitude::default()
                };
                MavMessage::ATTITUDE_QUATERNION(attitude_to_mavlink(&att, odo.angular_velocity))
            }
            32 => MavMessage::LOCAL_POSITION_NED(local_position_to_mavlink(&local_position(odo, estimated_us))),
            105 => MavMessage::HIGHRES_IMU(highres_imu(snap)),
            111 => MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1: 0,
                ts1: (now * 1000) as i64,
                target_system: self.peer.0,
                target_component: self.peer.1,
            }),
            147 => MavMessage::BATTERY_STATUS(battery_status_to_mavlink(&c.battery)),
            148 => MavMessage::AUTOPILOT_VERSION(autopilot_version(self.system_id)),
            242 if ON_REQUEST.contains(&242) => MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                q: [1.0, 0.0, 0.0, 0.0],
                approach_x: f32::NAN,
                approach_y: f32::NAN,
                approach_z: f32::NAN,
                time_usec: now,
                ..HOME_POSITION_DATA::default()
            }),
            245 => MavMessage::EXTENDED_SYS_STATE(extended_sys_state_from_land_detected(&c.land, c.status.nav_state)),
            331 => MavMessage::ODOMETRY(odometry_to_mavlink(odo)),
            _ => return None,
        };
        Some(message)
    }

    fn sys_status(&self) -> SYS_STATUS_DATA {
        let sensors = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            | MavSysStatusSensor::MAV_SYS_STATUS_AHRS
            | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY
            | MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
        let terminated = self.commander.nav_state() == slung_proto::msg::VehicleStatus::NAVIGATION_STATE_TERMINATION;
        let mut health = sensors;
        if terminated {
            health.remove(MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK);
        }
        let b = &self.commander.battery;
        SYS_STATUS_DATA {
            onboard_control_sensors_present: sensors,
            onboard_control_sensors_enabled: sensors,
            onboard_control_sensors_health: health,
            load: 250,
            voltage_battery: (b.voltage_v * 1000.0) as u16,
            current_battery: (b.current_a * 100.0) as i16,
            battery_remaining: (b.remaining * 100.0).round() as i8,
            ..SYS_STATUS_DATA::default()
        }
    }
}

fn local_position(odo: &VehicleOdometry, timestamp_us: u64) -> VehicleLocalPosition {
    VehicleLocalPosition {
        timestamp: timestamp_us,
        timestamp_sample: odo.timestamp_sample,
        xy_valid: true,
        z_valid: true,
        v_xy_valid: true,
        v_z_valid: true,
        x: odo.position[0],
        y: odo.position[1],
        z: odo.position[2],
        vx: odo.velocity[0],
        vy: odo.velocity[1],
        vz: odo.velocity[2],
        ..VehicleLocalPosition::default()
    }
}

/// Rotates an NED vector into the body (FRD) by the attitude q (w, x, y, z): R(q)^T v.
pub(crate) fn ned_to_body(q: [f32; 4], v: [f32; 3]) -> [f32; 3] {
    let [w, x, y, z] = q;
    let r = [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ];
    [0, 1, 2].map(|i| r[0][i] * v[0] + r[1][i] * v[1] + r[2][i] * v[2])
}

fn body_to_ned(q: [f32; 4], v: [f32; 3]) -> [f32; 3] {
    let [w, x, y, z] = q;
    ned_to_body([w, -x, -y, -z], v)
}

fn highres_imu(snap: &Snapshot) -> HIGHRES_IMU_DATA {
    let q = snap.odometry.q;
    // Earth field (gauss) of a mid-latitude site, seen in the body.
    let [xmag, ymag, zmag] = ned_to_body(q, [0.21, 0.0, 0.43]);
    let [xacc, yacc, zacc] = snap.accel_frd_m_s2;
    let [xgyro, ygyro, zgyro] = snap.odometry.angular_velocity;
    let altitude_m = -snap.odometry.position[2];
    HIGHRES_IMU_DATA {
        time_usec: snap.time_us,
        xacc,
        yacc,
        zacc,
        xgyro,
        ygyro,
        zgyro,
        xmag,
        ymag,
        zmag,
        abs_pressure: 1013.25 - 0.12 * altitude_m,
        diff_pressure: 0.0,
        pressure_alt: altitude_m,
        temperature: 25.0,
        fields_updated: HighresImuUpdatedFlags::all(),
        id: 0,
    }
}

fn autopilot_version(system_id: u8) -> AUTOPILOT_VERSION_DATA {
    AUTOPILOT_VERSION_DATA {
        capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        uid: 0x5158_0000_0000_0000 | u64::from(system_id),
        // PX4 v1.15.0 release: major 1, minor 15, patch 0, FIRMWARE_VERSION_TYPE_OFFICIAL (255).
        flight_sw_version: 1 << 24 | 15 << 16 | 255,
        middleware_sw_version: 1 << 24 | 15 << 16 | 255,
        vendor_id: 0x3643,
        product_id: 53, // Pixhawk 6X (PX4_BOARD_ID)
        ..AUTOPILOT_VERSION_DATA::default()
    }
}

/// COMMAND_INT as PX4 reads it: x and y are degrees * 1e7 in global frames, carried as param5/6.
/// (proto has no COMMAND_INT mapping; this is the one place it is read.)
fn command_from_command_int(
    m: &COMMAND_INT_DATA,
    source_system: u8,
    source_component: u8,
    now_us: u64,
) -> VehicleCommand {
    VehicleCommand {
        timestamp: now_us,
        param1: m.param1,
        param2: m.param2,
        param3: m.param3,
        param4: m.param4,
        param5: f64::from(m.x) / 1e7,
        param6: f64::from(m.y) / 1e7,
        param7: m.z,
        command: m.command as u32,
        target_system: m.target_system,
        target_component: m.target_component,
        source_system,
        source_component: u16::from(source_component),
        confirmation: 0,
        from_external: true,
    }
}

/// SET_ATTITUDE_TARGET as an acceleration setpoint: the world's controller takes trajectory
/// setpoints, and an attitude with a collective thrust is an acceleration (thrust / hover thrust
/// in g along body -z, plus gravity). Yaw comes from the attitude, yaw rate from the body rate.
fn attitude_target_setpoint(
    m: &SET_ATTITUDE_TARGET_DATA,
    snap: &Snapshot,
    hover_thrust: f32,
    now_us: u64,
) -> (TrajectorySetpoint, OffboardControlMode) {
    let mask = m.type_mask;
    let attitude_ignored = mask.contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE);
    let q = if attitude_ignored { snap.odometry.q } else { m.q };
    let thrust = if mask.contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE) {
        hover_thrust
    } else {
        m.thrust
    };
    let specific = -thrust / hover_thrust.max(0.05) * GRAVITY_M_S2;
    let [ax, ay, az] = body_to_ned(q, [0.0, 0.0, specific]);
    let yaw = (2.0 * (q[0] * q[3] + q[1] * q[2])).atan2(1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3]));
    let yawspeed = if mask.contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE) {
        f32::NAN
    } else {
        m.body_yaw_rate
    };
    let sp = TrajectorySetpoint {
        timestamp: now_us,
        position: [f32::NAN; 3],
        velocity: [f32::NAN; 3],
        acceleration: [ax, ay, az + GRAVITY_M_S2],
        jerk: [f32::NAN; 3],
        yaw: if attitude_ignored { f32::NAN } else { yaw },
        yawspeed,
    };
    let mode = OffboardControlMode {
        timestamp: now_us,
        attitude: !attitude_ignored,
        body_rate: attitude_ignored,
        ..OffboardControlMode::default()
    };
    (sp, mode)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_and_ned_rotations_are_inverse_and_yaw_turns_forward_east() {
        let h = std::f32::consts::FRAC_PI_4;
        let q = [h.cos(), 0.0, 0.0, h.sin()]; // yaw 90 deg
        let ned = body_to_ned(q, [1.0, 0.0, 0.0]);
        assert!(ned[0].abs() < 1e-6 && (ned[1] - 1.0).abs() < 1e-6);
        let back = ned_to_body(q, ned);
        assert!((back[0] - 1.0).abs() < 1e-6 && back[1].abs() < 1e-6);
    }

    #[test]
    fn level_attitude_at_hover_thrust_is_zero_acceleration() {
        let m = SET_ATTITUDE_TARGET_DATA {
            q: [1.0, 0.0, 0.0, 0.0],
            thrust: 0.6,
            type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
            ..SET_ATTITUDE_TARGET_DATA::default()
        };
        let (sp, mode) = attitude_target_setpoint(&m, &Snapshot::default(), 0.6, 0);
        assert!(sp.acceleration.iter().all(|a| a.abs() < 1e-5));
        assert!(sp.position.iter().all(|p| p.is_nan()) && mode.attitude);
    }
}
