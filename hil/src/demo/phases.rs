//! Flight phase names as DESIGN.md §2 spells them, from `FlightPhase::PHASE_*` codes.

use std::fmt;
use std::str::FromStr;

use serde::Serialize;
use slung_proto::msg::FlightPhase;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum PhaseName {
    Setup,
    Arming,
    TakeoffPreTension,
    Tensioning,
    Hover,
    Mission,
    Lowering,
    Landing,
    Hold,
    Kill,
}

impl PhaseName {
    pub const ALL: [PhaseName; 10] = [
        PhaseName::Setup,
        PhaseName::Arming,
        PhaseName::TakeoffPreTension,
        PhaseName::Tensioning,
        PhaseName::Hover,
        PhaseName::Mission,
        PhaseName::Lowering,
        PhaseName::Landing,
        PhaseName::Hold,
        PhaseName::Kill,
    ];

    /// The phases of a whole mission, in the order they are flown.
    pub const MISSION: [PhaseName; 8] = [
        PhaseName::Setup,
        PhaseName::Arming,
        PhaseName::TakeoffPreTension,
        PhaseName::Tensioning,
        PhaseName::Hover,
        PhaseName::Mission,
        PhaseName::Lowering,
        PhaseName::Landing,
    ];

    pub fn from_code(code: u8) -> Option<Self> {
        Some(match code {
            FlightPhase::PHASE_SETUP => Self::Setup,
            FlightPhase::PHASE_ARMING => Self::Arming,
            FlightPhase::PHASE_TAKEOFF_PRE_TENSION => Self::TakeoffPreTension,
            FlightPhase::PHASE_TENSIONING => Self::Tensioning,
            FlightPhase::PHASE_HOVER => Self::Hover,
            FlightPhase::PHASE_MISSION => Self::Mission,
            FlightPhase::PHASE_LOWERING => Self::Lowering,
            FlightPhase::PHASE_LANDING => Self::Landing,
            FlightPhase::PHASE_HOLD => Self::Hold,
            FlightPhase::PHASE_KILL => Self::Kill,
            _ => return None,
        })
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Setup => "Setup",
            Self::Arming => "Arming",
            Self::TakeoffPreTension => "TakeoffPreTension",
            Self::Tensioning => "Tensioning",
            Self::Hover => "Hover",
            Self::Mission => "Mission",
            Self::Lowering => "Lowering",
            Self::Landing => "Landing",
            Self::Hold => "Hold",
            Self::Kill => "Kill",
        }
    }

    /// Whether the load hangs from the drones (the phases formation error is scored over).
    pub fn lifted(self) -> bool {
        matches!(self, Self::Hover | Self::Mission | Self::Lowering)
    }
}

impl fmt::Display for PhaseName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for PhaseName {
    type Err = ();

    /// Case-insensitive, `_` and `-` ignored: `takeoff_pre_tension`, `Hover`.
    fn from_str(s: &str) -> Result<Self, ()> {
        let want: String = s
            .chars()
            .filter(|c| *c != '_' && *c != '-')
            .map(|c| c.to_ascii_lowercase())
            .collect();
        Self::ALL
            .into_iter()
            .find(|p| p.name().to_ascii_lowercase() == want)
            .ok_or(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_code_maps_to_its_design_name_and_back() {
        for (code, p) in PhaseName::ALL.iter().enumerate() {
            assert_eq!(PhaseName::from_code(code as u8), Some(*p));
            assert_eq!(p.name().parse::<PhaseName>(), Ok(*p));
        }
        assert_eq!(PhaseName::from_code(10), None);
        assert_eq!("takeoff_pre_tension".parse(), Ok(PhaseName::TakeoffPreTension));
    }
}
