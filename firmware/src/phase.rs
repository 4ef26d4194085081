//! The flight phases: a Moore machine (DESIGN.md §2).
//!
//! Each phase has one output rule ([`Phase::output`]: what the drone commands), and the
//! transitions are guards evaluated every tick ([`Guards`], computed by the core from the
//! autopilot session, the peers and the failsafes). Guards that change cable state already
//! contain the ready barrier: the core sets them only when every peer is ready.

use crate::proto::msg::FlightPhase;

/// One flight phase; `code` is its `FlightPhase::PHASE_*` value. It serialises as its
/// [`Phase::name`] (the variant name), as reports and `summary.json` spell it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Phase {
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

impl core::fmt::Display for Phase {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

/// Where the drone's position setpoint comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum SetpointSource {
    /// No setpoint stream.
    None,
    /// Where the drone is now (before take-off).
    CurrentPosition,
    /// The virtual structure around the load reference.
    Formation,
    /// The position latched on entering the phase.
    HoldPosition,
}

/// What the drone asks of its autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum AutopilotIntent {
    /// Nothing.
    Idle,
    /// Arm, then switch to OFFBOARD once the setpoint stream has run long enough.
    ArmAndOffboard,
    /// Stay armed in OFFBOARD (ask for it again if it drops for a reason other than the RC).
    Offboard,
    /// Leave mode and arming as they are (a pilot may have taken over).
    Keep,
    /// AUTO.LAND, then disarm once landed.
    Land,
    /// Flight termination.
    Terminate,
}

/// The Moore output of a phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct PhaseOutput {
    pub setpoint: SetpointSource,
    pub autopilot: AutopilotIntent,
}

impl Phase {
    pub const ALL: [Phase; 10] = [
        Phase::Setup,
        Phase::Arming,
        Phase::TakeoffPreTension,
        Phase::Tensioning,
        Phase::Hover,
        Phase::Mission,
        Phase::Lowering,
        Phase::Landing,
        Phase::Hold,
        Phase::Kill,
    ];

    /// The `FlightPhase::PHASE_*` code.
    pub fn code(self) -> u8 {
        match self {
            Phase::Setup => FlightPhase::PHASE_SETUP,
            Phase::Arming => FlightPhase::PHASE_ARMING,
            Phase::TakeoffPreTension => FlightPhase::PHASE_TAKEOFF_PRE_TENSION,
            Phase::Tensioning => FlightPhase::PHASE_TENSIONING,
            Phase::Hover => FlightPhase::PHASE_HOVER,
            Phase::Mission => FlightPhase::PHASE_MISSION,
            Phase::Lowering => FlightPhase::PHASE_LOWERING,
            Phase::Landing => FlightPhase::PHASE_LANDING,
            Phase::Hold => FlightPhase::PHASE_HOLD,
            Phase::Kill => FlightPhase::PHASE_KILL,
        }
    }

    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|p| p.code() == code)
    }

    /// The name used in DESIGN.md's table and in `summary.json`.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Setup => "Setup",
            Phase::Arming => "Arming",
            Phase::TakeoffPreTension => "TakeoffPreTension",
            Phase::Tensioning => "Tensioning",
            Phase::Hover => "Hover",
            Phase::Mission => "Mission",
            Phase::Lowering => "Lowering",
            Phase::Landing => "Landing",
            Phase::Hold => "Hold",
            Phase::Kill => "Kill",
        }
    }

    /// The phase named `name`, ignoring case, `_` and `-` (`takeoff_pre_tension`, `Hover`).
    pub fn from_name(name: &str) -> Option<Self> {
        let wanted = || name.bytes().filter(|b| *b != b'_' && *b != b'-');
        Self::ALL.into_iter().find(|p| {
            p.name().len() == wanted().count()
                && p.name().bytes().zip(wanted()).all(|(a, b)| a.eq_ignore_ascii_case(&b))
        })
    }

    /// Entering this phase changes the cables' state, so every peer must be ready.
    pub fn changes_cable_state(self) -> bool {
        matches!(
            self,
            Phase::TakeoffPreTension | Phase::Tensioning | Phase::Mission | Phase::Lowering | Phase::Landing
        )
    }

    /// The load hangs from the cables in this phase (leaving it means lowering first).
    pub fn carries_load(self) -> bool {
        matches!(
            self,
            Phase::Tensioning | Phase::Hover | Phase::Mission | Phase::Lowering
        )
    }

    /// The Moore output: depends on the phase alone.
    pub fn output(self) -> PhaseOutput {
        let (setpoint, autopilot) = match self {
            Phase::Setup => (SetpointSource::None, AutopilotIntent::Idle),
            Phase::Arming => (SetpointSource::CurrentPosition, AutopilotIntent::ArmAndOffboard),
            Phase::TakeoffPreTension | Phase::Tensioning | Phase::Hover | Phase::Mission | Phase::Lowering => {
                (SetpointSource::Formation, AutopilotIntent::Offboard)
            }
            Phase::Landing => (SetpointSource::None, AutopilotIntent::Land),
            Phase::Hold => (SetpointSource::HoldPosition, AutopilotIntent::Keep),
            Phase::Kill => (SetpointSource::None, AutopilotIntent::Terminate),
        };
        PhaseOutput { setpoint, autopilot }
    }
}

/// Everything the transitions look at, computed by the core each tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Guards {
    /// Terminate: with its `FlightPhase::REASON_*`.
    pub kill: Option<u8>,
    /// The autopilot left OFFBOARD by the RC (or its own failsafe).
    pub rc_override: bool,
    /// A cause for Hold, with its reason.
    pub hold: Option<u8>,
    /// Setup done here and at every peer.
    pub setup_done: bool,
    /// Armed and in OFFBOARD here and at every peer.
    pub armed_offboard: bool,
    /// At pre-tension height here and at every peer.
    pub at_height: bool,
    /// Load at take-off height here and at every peer.
    pub tensioned: bool,
    /// A mission is requested (operator or a peer already flying it) and every peer is ready.
    pub mission_go: bool,
    /// The trajectory is done, or the operator asked to stop it.
    pub mission_over: bool,
    /// A landing is requested (operator, battery, lost peer or a peer already lowering) and
    /// every live peer is ready for it; with its reason.
    pub land_go: Option<u8>,
    /// Load on the ground here and at every peer.
    pub load_down: bool,
    /// Landed and disarmed.
    pub landed_disarmed: bool,
    /// Leave Hold for the phase it interrupted: cause cleared, resume asked, peers ready too;
    /// with its reason.
    pub resume_go: Option<u8>,
}

/// A phase change: the content of a `FlightPhase` message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Transition {
    pub from: Phase,
    pub to: Phase,
    /// `FlightPhase::REASON_*`.
    pub reason: u8,
}

/// The machine's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PhaseMachine {
    phase: Phase,
    previous: Phase,
    reason: u8,
    /// The phase that Hold interrupted, to resume (or to decide how to land).
    resumes: Phase,
    entered_us: u64,
}

impl Default for PhaseMachine {
    fn default() -> Self {
        Self::new()
    }
}

impl PhaseMachine {
    pub fn new() -> Self {
        Self {
            phase: Phase::Setup,
            previous: Phase::Setup,
            reason: FlightPhase::REASON_NONE,
            resumes: Phase::Setup,
            entered_us: 0,
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    pub fn previous(&self) -> Phase {
        self.previous
    }

    /// The `FlightPhase::REASON_*` of the last change.
    pub fn reason(&self) -> u8 {
        self.reason
    }

    /// The phase Hold will resume.
    pub fn resumes(&self) -> Phase {
        self.resumes
    }

    pub fn entered_us(&self) -> u64 {
        self.entered_us
    }

    /// The Moore output of the current state.
    pub fn output(&self) -> PhaseOutput {
        self.phase.output()
    }

    /// The transition the guards select, without taking it.
    pub fn next(&self, g: &Guards) -> Option<(Phase, u8)> {
        use Phase::*;
        let p = self.phase;
        if p == Kill {
            return None;
        }
        if let Some(reason) = g.kill {
            return Some((Kill, reason));
        }
        if p == Setup {
            return g.setup_done.then_some((Arming, FlightPhase::REASON_GUARD));
        }
        if p == Hold {
            if let Some(reason) = g.land_go {
                return Some((if self.resumes.carries_load() { Lowering } else { Landing }, reason));
            }
            return g.resume_go.map(|reason| (self.resumes, reason));
        }
        if g.rc_override {
            return Some((Hold, FlightPhase::REASON_RC_OVERRIDE));
        }
        if let Some(reason) = g.hold {
            return Some((Hold, reason));
        }
        if let Some(reason) = g.land_go {
            match p {
                Arming | TakeoffPreTension => return Some((Landing, reason)),
                Tensioning | Hover | Mission => return Some((Lowering, reason)),
                _ => {}
            }
        }
        let guard = FlightPhase::REASON_GUARD;
        match p {
            Arming if g.armed_offboard => Some((TakeoffPreTension, guard)),
            TakeoffPreTension if g.at_height => Some((Tensioning, guard)),
            Tensioning if g.tensioned => Some((Hover, guard)),
            Hover if g.mission_go => Some((Mission, FlightPhase::REASON_OPERATOR)),
            Mission if g.mission_over => Some((Hover, guard)),
            Lowering if g.load_down => Some((Landing, guard)),
            Landing if g.landed_disarmed => Some((Setup, guard)),
            _ => None,
        }
    }

    /// Takes the transition the guards select, if any.
    pub fn step(&mut self, now_us: u64, g: &Guards) -> Option<Transition> {
        let (to, reason) = self.next(g)?;
        let from = self.phase;
        if to == Phase::Hold {
            self.resumes = from;
        }
        self.previous = from;
        self.phase = to;
        self.reason = reason;
        self.entered_us = now_us;
        Some(Transition { from, to, reason })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn go_through(m: &mut PhaseMachine, g: Guards) -> Phase {
        m.step(0, &g);
        m.phase()
    }

    #[test]
    fn codes_round_trip_and_names_match_the_design_table() {
        for p in Phase::ALL {
            assert_eq!(Phase::from_code(p.code()), Some(p));
        }
        assert_eq!(Phase::from_code(10), None);
        assert_eq!(Phase::TakeoffPreTension.name(), "TakeoffPreTension");
        for p in Phase::ALL {
            assert_eq!(Phase::from_name(p.name()), Some(p));
        }
        assert_eq!(Phase::from_name("takeoff_pre_tension"), Some(Phase::TakeoffPreTension));
        assert_eq!(Phase::from_name("HOVER"), Some(Phase::Hover));
        assert_eq!(Phase::from_name("Hov"), None);
        assert_eq!(Phase::from_name("Hovering"), None);
    }

    #[test]
    fn nominal_flight_visits_the_phases_in_order() {
        let mut m = PhaseMachine::new();
        let d = Guards::default();
        assert_eq!(go_through(&mut m, d), Phase::Setup);
        assert_eq!(go_through(&mut m, Guards { setup_done: true, ..d }), Phase::Arming);
        assert_eq!(
            go_through(
                &mut m,
                Guards {
                    armed_offboard: true,
                    ..d
                }
            ),
            Phase::TakeoffPreTension
        );
        assert_eq!(go_through(&mut m, Guards { at_height: true, ..d }), Phase::Tensioning);
        assert_eq!(go_through(&mut m, Guards { tensioned: true, ..d }), Phase::Hover);
        assert_eq!(go_through(&mut m, Guards { mission_go: true, ..d }), Phase::Mission);
        assert_eq!(
            go_through(
                &mut m,
                Guards {
                    mission_over: true,
                    ..d
                }
            ),
            Phase::Hover
        );
        let land = Some(FlightPhase::REASON_OPERATOR);
        assert_eq!(go_through(&mut m, Guards { land_go: land, ..d }), Phase::Lowering);
        assert_eq!(go_through(&mut m, Guards { load_down: true, ..d }), Phase::Landing);
        assert_eq!(
            go_through(
                &mut m,
                Guards {
                    landed_disarmed: true,
                    ..d
                }
            ),
            Phase::Setup
        );
    }

    #[test]
    fn rc_override_holds_and_resume_restores_the_phase() {
        let mut m = PhaseMachine::new();
        let d = Guards::default();
        for g in [
            Guards { setup_done: true, ..d },
            Guards {
                armed_offboard: true,
                ..d
            },
            Guards { at_height: true, ..d },
        ] {
            m.step(0, &g);
        }
        assert_eq!(m.phase(), Phase::Tensioning);
        let t = m.step(5, &Guards { rc_override: true, ..d });
        assert_eq!(t.map(|t| t.reason), Some(FlightPhase::REASON_RC_OVERRIDE));
        assert_eq!((m.phase(), m.resumes()), (Phase::Hold, Phase::Tensioning));
        // Guards of other phases do nothing in Hold.
        assert_eq!(
            go_through(
                &mut m,
                Guards {
                    tensioned: true,
                    mission_go: true,
                    ..d
                }
            ),
            Phase::Hold
        );
        m.step(
            9,
            &Guards {
                resume_go: Some(FlightPhase::REASON_OFFBOARD_RESTORED),
                ..d
            },
        );
        assert_eq!(m.phase(), Phase::Tensioning);
        assert_eq!(m.reason(), FlightPhase::REASON_OFFBOARD_RESTORED);
    }

    #[test]
    fn landing_from_hold_lowers_the_load_first_when_it_is_carried() {
        let d = Guards::default();
        let land = Guards {
            land_go: Some(FlightPhase::REASON_PEER_LOST),
            ..d
        };
        let mut m = PhaseMachine::new();
        m.step(0, &Guards { setup_done: true, ..d });
        m.step(
            0,
            &Guards {
                hold: Some(FlightPhase::REASON_OPERATOR),
                ..d
            },
        );
        assert_eq!(go_through(&mut m, land), Phase::Landing);
        let mut m = PhaseMachine::new();
        for g in [
            Guards { setup_done: true, ..d },
            Guards {
                armed_offboard: true,
                ..d
            },
            Guards { at_height: true, ..d },
        ] {
            m.step(0, &g);
        }
        m.step(
            0,
            &Guards {
                hold: Some(FlightPhase::REASON_PEER_LOST),
                ..d
            },
        );
        assert_eq!(go_through(&mut m, land), Phase::Lowering);
    }

    #[test]
    fn kill_is_final() {
        let mut m = PhaseMachine::new();
        m.step(
            0,
            &Guards {
                kill: Some(FlightPhase::REASON_OPERATOR),
                ..Guards::default()
            },
        );
        assert_eq!(m.phase(), Phase::Kill);
        let all = Guards {
            setup_done: true,
            resume_go: Some(0),
            land_go: Some(0),
            hold: Some(0),
            landed_disarmed: true,
            ..Guards::default()
        };
        assert_eq!(m.step(1, &all), None);
        assert_eq!(m.output().autopilot, AutopilotIntent::Terminate);
    }

    fn guards() -> impl Strategy<Value = Guards> {
        let reason = proptest::option::weighted(0.05, 0u8..13);
        (
            (
                reason.clone(),
                any::<bool>(),
                reason.clone(),
                any::<bool>(),
                any::<bool>(),
                any::<bool>(),
                any::<bool>(),
            ),
            (
                any::<bool>(),
                any::<bool>(),
                reason.clone(),
                any::<bool>(),
                any::<bool>(),
                reason,
            ),
        )
            .prop_map(
                |((kill, rc, hold, setup, armed, height, tens), (mgo, mover, land, down, landed, resume))| Guards {
                    kill,
                    rc_override: rc && kill.is_none() && hold.is_none() && land.is_none(),
                    hold,
                    setup_done: setup,
                    armed_offboard: armed,
                    at_height: height,
                    tensioned: tens,
                    mission_go: mgo,
                    mission_over: mover,
                    land_go: land,
                    load_down: down,
                    landed_disarmed: landed,
                    resume_go: resume,
                },
            )
    }

    proptest! {
        #[test]
        fn kill_is_reachable_from_every_reachable_phase(seq in proptest::collection::vec(guards(), 0..60)) {
            let mut m = PhaseMachine::new();
            for (t, g) in seq.iter().enumerate() {
                m.step(t as u64, g);
            }
            m.step(99, &Guards { kill: Some(FlightPhase::REASON_OPERATOR), ..Guards::default() });
            prop_assert_eq!(m.phase(), Phase::Kill);
        }

        #[test]
        fn barrier_guards_are_required_to_enter_tensioning_and_mission(seq in proptest::collection::vec(guards(), 0..80)) {
            let mut m = PhaseMachine::new();
            for (t, g) in seq.iter().enumerate() {
                if let Some(tr) = m.step(t as u64, g) {
                    match (tr.from, tr.to) {
                        (Phase::TakeoffPreTension, Phase::Tensioning) => prop_assert!(g.at_height),
                        (Phase::Hover, Phase::Mission) => prop_assert!(g.mission_go),
                        (Phase::Hold, to) if to != Phase::Kill => prop_assert!(g.resume_go.is_some() || g.land_go.is_some()),
                        (_, Phase::Tensioning) | (_, Phase::Mission) => prop_assert!(false, "entered {:?} from {:?}", tr.to, tr.from),
                        _ => {}
                    }
                }
            }
        }

        #[test]
        fn output_depends_only_on_the_state(seq in proptest::collection::vec(guards(), 0..60), g in guards()) {
            let mut a = PhaseMachine::new();
            for (t, g) in seq.iter().enumerate() {
                a.step(t as u64, g);
                prop_assert_eq!(a.output(), a.phase().output());
            }
            // A copy with the same state gives the same output whatever the current inputs are.
            let b = a;
            let c = a;
            c.next(&g);
            prop_assert_eq!(b.output(), c.output());
        }

        #[test]
        fn same_guards_give_the_same_run(seq in proptest::collection::vec(guards(), 0..60)) {
            let (mut a, mut b) = (PhaseMachine::new(), PhaseMachine::new());
            for (t, g) in seq.iter().enumerate() {
                prop_assert_eq!(a.step(t as u64, g), b.step(t as u64, g));
            }
            prop_assert_eq!(a, b);
        }
    }
}
