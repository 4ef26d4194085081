//! The demo's ground-station operator: what to command, from the phases the drones report.
//!
//! Start when every drone waits in Setup; Mission once all hover; Land when all hover again with
//! the trajectory flown; Resume after a Hold once every drone is heard from again (an RC override
//! resumes by itself when the pilot gives OFFBOARD back; a link cut needs the operator). With a
//! drone silent it commands nothing: the daemons' own failsafe (Hold, then lower and land) flies.
//! Commands are repeated every second while the condition lasts, since one may be lost.

use slung_firmware::{GroundCommand, Phase};

/// Repeat period of an unanswered command.
const REPEAT_S: f64 = 1.0;
/// A Hold shorter than this may still be settling (peers joining it); wait before resuming.
const HOLD_SETTLE_S: f64 = 1.0;

#[derive(Debug, Clone, Default)]
pub struct Operator {
    started: bool,
    mission_begun: bool,
    landing: bool,
    hold_since_s: Option<f64>,
    last: Option<(GroundCommand, f64)>,
}

/// What the operator sees of one drone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DroneView {
    pub phase: Option<Phase>,
    /// Heard from (PeerStatus) within the last second.
    pub alive: bool,
}

impl Operator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether Land has been commanded (or a failsafe landing began).
    pub fn landing(&self) -> bool {
        self.landing
    }

    /// The command to publish now (to all drones), if any.
    pub fn poll(&mut self, t_s: f64, drones: &[DroneView]) -> Option<GroundCommand> {
        let live: Vec<Phase> = drones.iter().filter(|d| d.alive).filter_map(|d| d.phase).collect();
        let everyone_heard = drones.iter().all(|d| d.alive && d.phase.is_some());
        let all = |p: Phase| !live.is_empty() && live.iter().all(|q| *q == p);
        let any = |p: Phase| live.contains(&p);
        if live.iter().any(|p| *p != Phase::Setup) {
            self.started = true;
        }
        if any(Phase::Mission) {
            self.mission_begun = true;
        }
        if any(Phase::Lowering) || any(Phase::Landing) {
            self.landing = true;
        }
        if any(Phase::Hold) {
            self.hold_since_s.get_or_insert(t_s);
        } else {
            self.hold_since_s = None;
        }
        let want = if !self.started && everyone_heard && all(Phase::Setup) {
            Some(GroundCommand::Start)
        } else if everyone_heard && !self.mission_begun && all(Phase::Hover) {
            Some(GroundCommand::Mission)
        } else if everyone_heard && self.mission_begun && !self.landing && all(Phase::Hover) {
            Some(GroundCommand::Land)
        } else if everyone_heard && self.hold_since_s.is_some_and(|t0| t_s - t0 >= HOLD_SETTLE_S) {
            Some(GroundCommand::Resume)
        } else {
            None
        };
        let command = want?;
        match self.last {
            Some((c, t)) if c == command && t_s - t < REPEAT_S => None,
            _ => {
                self.last = Some((command, t_s));
                Some(command)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Phase::*;

    fn view(phases: &[Phase]) -> Vec<DroneView> {
        phases
            .iter()
            .map(|p| DroneView {
                phase: Some(*p),
                alive: true,
            })
            .collect()
    }

    #[test]
    fn a_whole_mission_is_start_mission_land() {
        let mut op = Operator::new();
        assert_eq!(op.poll(0.0, &view(&[Setup, Setup])), Some(GroundCommand::Start));
        // Repeated only after a second.
        assert_eq!(op.poll(0.5, &view(&[Setup, Setup])), None);
        assert_eq!(op.poll(1.1, &view(&[Setup, Setup])), Some(GroundCommand::Start));
        assert_eq!(op.poll(2.0, &view(&[Arming, Setup])), None);
        assert_eq!(op.poll(3.0, &view(&[Hover, Tensioning])), None);
        assert_eq!(op.poll(4.0, &view(&[Hover, Hover])), Some(GroundCommand::Mission));
        assert_eq!(op.poll(5.0, &view(&[Mission, Mission])), None);
        assert_eq!(op.poll(9.0, &view(&[Hover, Hover])), Some(GroundCommand::Land));
        assert_eq!(op.poll(10.0, &view(&[Lowering, Lowering])), None);
        // Back in Setup after landing: no second start.
        assert_eq!(op.poll(20.0, &view(&[Setup, Setup])), None);
    }

    #[test]
    fn hold_is_resumed_only_when_everyone_is_heard_from() {
        let mut op = Operator::new();
        op.poll(0.0, &view(&[Mission, Mission]));
        assert_eq!(op.poll(1.0, &view(&[Hold, Hold])), None);
        assert_eq!(op.poll(2.1, &view(&[Hold, Hold])), Some(GroundCommand::Resume));
        let mut lost = view(&[Hold, Hold]);
        lost[1].alive = false;
        let mut op = Operator::new();
        op.poll(0.0, &view(&[Mission, Mission]));
        for t in 1..10 {
            assert_eq!(op.poll(f64::from(t), &lost), None, "no command with a drone lost");
        }
    }
}
