//! The PX4 parameters that make PX4's control allocation drive the world's drone.
//!
//! PX4 starts as airframe 10016 (`none_iris`: the generic quadrotor that talks to an external
//! simulator over `simulator_mavlink`), and these defaults, written as PX4's per-instance
//! `px4-rc.params` hook, replace the Iris geometry with the world's: rotor positions, spin
//! directions, thrust and moment coefficients, and the hover thrust. The world maps each motor
//! output `u` (0..1) to thrust `u * T_max` (a linear thrust model), so `THR_MDL_FAC` is 0.

use crate::world::drone::DroneParams;

/// `SYS_AUTOSTART` of the airframe PX4 boots: quadrotor X, external MAVLink simulator.
pub const AUTOSTART: u32 = 10016;
/// `PX4_SIM_MODEL` that goes with [`AUTOSTART`].
pub const SIM_MODEL: &str = "none_iris";

/// One PX4 parameter default.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    pub name: String,
    pub value: f64,
}

impl Param {
    fn new(name: impl Into<String>, value: f64) -> Self {
        Self {
            name: name.into(),
            value,
        }
    }
}

/// The airframe parameters for `drone`, in the order PX4 would list them.
pub fn px4_params(drone: &DroneParams, gravity_m_s2: f64) -> Vec<Param> {
    let max_thrust = drone.max_rotor_thrust_n();
    let mut params = vec![Param::new("CA_AIRFRAME", 0.0), Param::new("CA_ROTOR_COUNT", 4.0)];
    for (i, ([x, y], dir)) in drone.rotor_xy_m.iter().zip(drone.rotor_dir).enumerate() {
        params.push(Param::new(format!("CA_ROTOR{i}_PX"), *x));
        params.push(Param::new(format!("CA_ROTOR{i}_PY"), *y));
        // PX4's KM is positive for a counter-clockwise rotor, as the world's rotor_dir is.
        params.push(Param::new(format!("CA_ROTOR{i}_KM"), dir * drone.moment_coeff));
        params.push(Param::new(format!("CA_ROTOR{i}_CT"), max_thrust));
    }
    for i in 1..=4 {
        // Output i is motor i (PX4's OutputFunction::Motor1 = 101).
        params.push(Param::new(format!("PWM_MAIN_FUNC{i}"), f64::from(100 + i)));
    }
    params.push(Param::new("THR_MDL_FAC", 0.0));
    let hover = drone.mass_kg * gravity_m_s2 / (4.0 * max_thrust);
    params.push(Param::new("MPC_THR_HOVER", (hover * 1000.0).round() / 1000.0));
    params
}

/// The `px4-rc.params` script PX4's rcS sources (found first on `PATH`) with `params` as
/// defaults, so a parameter the user set since keeps its value.
pub fn rc_params_script(params: &[Param]) -> String {
    let mut s = String::from("#!/bin/sh\n# Written by slung: the world's drone as PX4's airframe.\n");
    for p in params {
        s.push_str(&format!("param set-default {} {}\n", p.name, p.value));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn value(params: &[Param], name: &str) -> f64 {
        params.iter().find(|p| p.name == name).map(|p| p.value).unwrap()
    }

    #[test]
    fn x500_rotors_and_hover_thrust() {
        let p = px4_params(&DroneParams::x500(), 9.81);
        // Front right and back left spin counter-clockwise in PX4's quad X.
        assert_eq!(value(&p, "CA_ROTOR0_PX"), 0.174);
        assert_eq!(value(&p, "CA_ROTOR0_PY"), 0.174);
        assert_eq!(value(&p, "CA_ROTOR0_KM"), 0.016);
        assert_eq!(value(&p, "CA_ROTOR1_KM"), 0.016);
        assert_eq!(value(&p, "CA_ROTOR2_KM"), -0.016);
        assert_eq!(value(&p, "CA_ROTOR3_PX"), -0.174);
        assert_eq!(value(&p, "CA_ROTOR3_PY"), 0.174);
        assert!((value(&p, "CA_ROTOR2_CT") - 8.54858).abs() < 1e-9);
        // 2.108 kg on four 8.55 N rotors.
        assert_eq!(value(&p, "MPC_THR_HOVER"), 0.605);
    }

    #[test]
    fn script_sets_defaults_only() {
        let s = rc_params_script(&px4_params(&DroneParams::x500(), 9.81));
        assert!(s.lines().skip(2).all(|l| l.starts_with("param set-default ")), "{s}");
        assert!(s.contains("param set-default CA_ROTOR1_PX -0.174\n"), "{s}");
    }
}
