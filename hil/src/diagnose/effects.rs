//! The ten candidate effects of DESIGN.md §5: each a named, bounded parameter vector added to the
//! nominal model.

use super::model::{NOMINAL_STIFFNESS_N, Params};

/// One parameter of an effect: its name in the report, its search range, and whether it is searched
/// on a log scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamSpec {
    pub name: &'static str,
    pub min: f64,
    pub max: f64,
    pub log_scale: bool,
}

/// A candidate effect.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Effect {
    pub name: &'static str,
    pub params: &'static [ParamSpec],
    /// Acts on the drones only: the load's prediction does not depend on it (the drones' measured
    /// motion is the replay's input), only their force balance, without which it is unidentifiable.
    pub drone_side: bool,
}

const fn p(name: &'static str, min: f64, max: f64) -> ParamSpec {
    ParamSpec {
        name,
        min,
        max,
        log_scale: false,
    }
}

pub const EFFECTS: [Effect; 10] = [
    Effect {
        name: "cable_mass",
        params: &[p("cable_linear_density_kg_m", 0.0, 0.2)],
        drone_side: false,
    },
    Effect {
        name: "cable_elasticity",
        params: &[ParamSpec {
            name: "cable_stiffness_n",
            min: 300.0,
            max: NOMINAL_STIFFNESS_N,
            log_scale: true,
        }],
        drone_side: false,
    },
    Effect {
        name: "attachment_offset",
        params: &[p("attachment_offset_m", -0.2, 0.3)],
        drone_side: false,
    },
    Effect {
        name: "load_drag",
        params: &[p("load_drag_cd_area_m2", 0.0, 0.6)],
        drone_side: false,
    },
    Effect {
        name: "drone_drag",
        params: &[p("drone_drag_n_s_m", 0.0, 2.0)],
        drone_side: true,
    },
    Effect {
        name: "wind",
        params: &[p("wind_north_m_s", -6.0, 6.0), p("wind_east_m_s", -6.0, 6.0)],
        drone_side: false,
    },
    Effect {
        name: "sensor_latency",
        params: &[p("sensor_latency_s", -0.3, 0.3)],
        drone_side: false,
    },
    Effect {
        name: "thrust_scale",
        params: &[p("thrust_scale", 0.7, 1.3)],
        drone_side: true,
    },
    Effect {
        name: "load_mass_error",
        params: &[p("load_mass_error_kg", -1.0, 2.0)],
        drone_side: false,
    },
    Effect {
        name: "cable_length_error",
        params: &[p("cable_length_error_m", -0.3, 0.3)],
        drone_side: false,
    },
];

/// The effect of this name.
pub fn by_name(name: &str) -> Option<&'static Effect> {
    EFFECTS.iter().find(|e| e.name == name)
}

impl Effect {
    /// Sets the effect's parameters (in `params` order) on the model.
    pub fn apply(&self, values: &[f64], model: &mut Params) {
        for (spec, &v) in self.params.iter().zip(values) {
            match spec.name {
                "cable_linear_density_kg_m" => model.cable_linear_density_kg_m = v,
                "cable_stiffness_n" => model.cable_stiffness_n = v,
                "attachment_offset_m" => model.attachment_offset_m = v,
                "load_drag_cd_area_m2" => model.load_drag_cd_area_m2 = v,
                "drone_drag_n_s_m" => model.drone_drag_n_s_m = v,
                "wind_north_m_s" => model.wind_ned_m_s[0] = v,
                "wind_east_m_s" => model.wind_ned_m_s[1] = v,
                "sensor_latency_s" => model.sensor_latency_s = v,
                "thrust_scale" => model.thrust_scale = v,
                "load_mass_error_kg" => model.load_mass_error_kg = v,
                "cable_length_error_m" => model.cable_length_error_m = v,
                other => unreachable!("effect parameter {other} is listed in EFFECTS but not applied"),
            }
        }
    }

    /// The nominal model's values of the effect's parameters (where the effect is absent).
    pub fn nominal(&self) -> Vec<f64> {
        let nominal = Params::musls_rig();
        self.params
            .iter()
            .map(|spec| match spec.name {
                "cable_stiffness_n" => nominal.cable_stiffness_n,
                "thrust_scale" => 1.0,
                _ => 0.0,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_parameter_of_every_effect_changes_the_model() {
        for effect in &EFFECTS {
            let mid: Vec<f64> = effect.params.iter().map(|s| 0.5 * (s.min + s.max) + 0.01).collect();
            let mut model = Params::musls_rig();
            effect.apply(&mid, &mut model);
            assert_ne!(model, Params::musls_rig(), "{}", effect.name);
        }
    }

    #[test]
    fn nominal_values_leave_the_model_nominal() {
        for effect in &EFFECTS {
            let mut model = Params::musls_rig();
            effect.apply(&effect.nominal(), &mut model);
            assert_eq!(model, Params::musls_rig(), "{}", effect.name);
        }
    }
}
