//! The PX4 parameters the emulator models, with PX4's defaults, as PARAM_* serves them.

use crate::world::ControllerParams;
use crate::world::drone::DroneParams;

/// Control allocation's rotor thrust coefficients, one per rotor of a quad.
const ROTOR_CT_NAMES: [&str; 4] = ["CA_ROTOR0_CT", "CA_ROTOR1_CT", "CA_ROTOR2_CT", "CA_ROTOR3_CT"];

/// A parameter value; PX4 has only INT32 and FLOAT parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    Int(i32),
    Float(f32),
}

impl ParamValue {
    pub fn as_f32(self) -> f32 {
        match self {
            Self::Int(v) => v as f32,
            Self::Float(v) => v,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    pub name: &'static str,
    pub value: ParamValue,
}

/// One vehicle's parameter table, in PX4's (alphabetical) order.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    list: Vec<Param>,
}

impl Params {
    /// PX4 defaults; the MPC_* gains are those the world's controller flies with, and control
    /// allocation's rotor thrust (CA_ROTORn_CT, N at full output) that of the world's drone: a
    /// log's reader turns the thrust setpoint into newtons with it, as on a real vehicle.
    pub fn px4_default(system_id: u8, controller: &ControllerParams, drone: &DroneParams) -> Self {
        use ParamValue::{Float, Int};
        let c = controller;
        let f = |v: f64| Float(v as f32);
        let mut list = vec![
            Param {
                name: "BAT_CRIT_THR",
                value: Float(0.07),
            },
            Param {
                name: "BAT_LOW_THR",
                value: Float(0.15),
            },
            Param {
                name: "COM_DISARM_LAND",
                value: Float(2.0),
            },
            Param {
                name: "COM_DISARM_PRFLT",
                value: Float(10.0),
            },
            Param {
                name: "COM_SPOOLUP_TIME",
                value: f(c.com_spoolup_time_s),
            },
            Param {
                name: "COM_FAIL_ACT_T",
                value: Float(5.0),
            },
            Param {
                name: "COM_OBL_RC_ACT",
                value: Int(0),
            },
            Param {
                name: "COM_OF_LOSS_T",
                value: Float(1.0),
            },
            Param {
                name: "COM_RC_LOSS_T",
                value: Float(0.5),
            },
            Param {
                name: "MAV_SYS_ID",
                value: Int(i32::from(system_id)),
            },
            Param {
                name: "MIS_TAKEOFF_ALT",
                value: Float(2.5),
            },
            Param {
                name: "MPC_LAND_SPEED",
                value: Float(0.7),
            },
            Param {
                name: "MPC_THR_HOVER",
                value: f(c.mpc_thr_hover),
            },
            Param {
                name: "MPC_TILTMAX_AIR",
                value: f(c.mpc_tiltmax_air_deg),
            },
            Param {
                name: "MPC_TILTMAX_LND",
                value: f(c.mpc_tiltmax_lnd_deg),
            },
            Param {
                name: "MPC_TKO_RAMP_T",
                value: f(c.mpc_tko_ramp_t_s),
            },
            Param {
                name: "MPC_TKO_SPEED",
                value: Float(1.5),
            },
            Param {
                name: "MPC_XY_P",
                value: f(c.mpc_xy_p),
            },
            Param {
                name: "MPC_XY_VEL_D_ACC",
                value: f(c.mpc_xy_vel_d_acc),
            },
            Param {
                name: "MPC_XY_VEL_I_ACC",
                value: f(c.mpc_xy_vel_i_acc),
            },
            Param {
                name: "MPC_XY_VEL_MAX",
                value: f(c.mpc_xy_vel_max),
            },
            Param {
                name: "MPC_XY_VEL_P_ACC",
                value: f(c.mpc_xy_vel_p_acc),
            },
            Param {
                name: "MPC_Z_P",
                value: f(c.mpc_z_p),
            },
            Param {
                name: "MPC_Z_VEL_D_ACC",
                value: f(c.mpc_z_vel_d_acc),
            },
            Param {
                name: "MPC_Z_VEL_I_ACC",
                value: f(c.mpc_z_vel_i_acc),
            },
            Param {
                name: "MPC_Z_VEL_MAX_DN",
                value: f(c.mpc_z_vel_max_dn),
            },
            Param {
                name: "MPC_Z_VEL_MAX_UP",
                value: f(c.mpc_z_vel_max_up),
            },
            Param {
                name: "MPC_Z_VEL_P_ACC",
                value: f(c.mpc_z_vel_p_acc),
            },
            Param {
                name: "NAV_RCL_ACT",
                value: Int(2),
            },
            Param {
                name: "RTL_RETURN_ALT",
                value: Float(60.0),
            },
        ];
        list.push(Param {
            name: "CA_ROTOR_COUNT",
            value: Int(ROTOR_CT_NAMES.len() as i32),
        });
        list.extend(ROTOR_CT_NAMES.iter().map(|&name| Param {
            name,
            value: f(drone.max_rotor_thrust_n()),
        }));
        list.sort_by(|a, b| a.name.cmp(b.name));
        Self { list }
    }

    pub fn len(&self) -> usize {
        self.list.len()
    }

    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    pub fn at(&self, index: usize) -> Option<&Param> {
        self.list.get(index)
    }

    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.list.iter().position(|p| p.name == name)
    }

    pub fn get(&self, name: &str) -> Option<ParamValue> {
        self.list.iter().find(|p| p.name == name).map(|p| p.value)
    }

    /// A modelled parameter as f32 (0 if the name is not modelled, which is a bug in the caller).
    pub fn f32(&self, name: &str) -> f32 {
        self.get(name).map_or(0.0, ParamValue::as_f32)
    }

    pub fn i32(&self, name: &str) -> i32 {
        match self.get(name) {
            Some(ParamValue::Int(v)) => v,
            Some(ParamValue::Float(v)) => v as i32,
            None => 0,
        }
    }

    /// Sets a parameter, keeping its type (as PX4 does: the type in PARAM_SET must match, but
    /// clients commonly send INT32 values bytewise in the float, so the caller decodes first).
    /// Returns the index, or `None` if the name is not modelled.
    pub fn set(&mut self, name: &str, value: ParamValue) -> Option<usize> {
        let index = self.index_of(name)?;
        let p = &mut self.list[index];
        p.value = match (p.value, value) {
            (ParamValue::Int(_), v) => ParamValue::Int(match v {
                ParamValue::Int(i) => i,
                ParamValue::Float(f) => f.round() as i32,
            }),
            (ParamValue::Float(_), v) => ParamValue::Float(v.as_f32()),
        };
        Some(index)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_px4s_and_sorted() {
        let p = Params::px4_default(2, &ControllerParams::px4_default(), &DroneParams::x500());
        assert_eq!(p.get("COM_OF_LOSS_T"), Some(ParamValue::Float(1.0)));
        // The X500's rotor at 1000 rad/s: 8.55 N, a quarter of its 34.2 N.
        assert_eq!(p.i32("CA_ROTOR_COUNT"), 4);
        assert!((p.f32("CA_ROTOR3_CT") - 8.54858).abs() < 1e-4);
        assert_eq!(p.get("COM_OBL_RC_ACT"), Some(ParamValue::Int(0)));
        assert_eq!(p.i32("MAV_SYS_ID"), 2);
        let names: Vec<_> = (0..p.len()).map(|i| p.at(i).unwrap().name).collect();
        let mut sorted = names.clone();
        sorted.sort();
        assert_eq!(names, sorted);
    }

    #[test]
    fn set_keeps_the_parameter_type_and_refuses_unknown_names() {
        let mut p = Params::px4_default(1, &ControllerParams::px4_default(), &DroneParams::x500());
        p.set("COM_OBL_RC_ACT", ParamValue::Float(4.0)).unwrap();
        assert_eq!(p.get("COM_OBL_RC_ACT"), Some(ParamValue::Int(4)));
        assert_eq!(p.set("NO_SUCH_PARAM", ParamValue::Int(1)), None);
    }
}
