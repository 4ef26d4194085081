//! Property tests of the whole core over random disturbances: lost and replayed peer
//! messages, RC switches, reboots, silent links, refused arming, lost acks, random operator
//! commands, on top of a ground station flying the nominal mission.
mod common;

use common::{Fleet, TICK_US};
use proptest::prelude::*;
use slung_firmware::phase::SetpointSource;
use slung_firmware::proto::msg::{PeerStatus, VehicleStatus};
use slung_firmware::{GroundCommand, Phase};

#[derive(Debug, Clone, Copy)]
enum Action {
    Ground(usize, GroundCommand),
    Mute(usize, bool),
    Replay(usize),
    RcSwitch(usize),
    RcBack(usize),
    Reboot(usize),
    Silent(usize, bool),
    DenyArms(usize, u32),
    DropAcks(usize, u32),
}

fn command() -> impl Strategy<Value = GroundCommand> {
    prop_oneof![
        Just(GroundCommand::Start),
        Just(GroundCommand::Mission),
        Just(GroundCommand::StopMission),
        Just(GroundCommand::Land),
        Just(GroundCommand::Hold),
        Just(GroundCommand::Resume),
    ]
}

fn action() -> impl Strategy<Value = Action> {
    let d = 0usize..3;
    prop_oneof![
        (d.clone(), command()).prop_map(|(i, c)| Action::Ground(i, c)),
        (d.clone(), any::<bool>()).prop_map(|(i, b)| Action::Mute(i, b)),
        d.clone().prop_map(Action::Replay),
        d.clone().prop_map(Action::RcSwitch),
        d.clone().prop_map(Action::RcBack),
        d.clone().prop_map(Action::Reboot),
        (d.clone(), any::<bool>()).prop_map(|(i, b)| Action::Silent(i, b)),
        (d.clone(), 0u32..3).prop_map(|(i, n)| Action::DenyArms(i, n)),
        (d, 0u32..4).prop_map(|(i, n)| Action::DropAcks(i, n)),
    ]
}

/// Random actions, each after a random number of ticks.
fn scenario() -> impl Strategy<Value = Vec<(u16, Action)>> {
    proptest::collection::vec((0u16..600, action()), 0..12)
}

fn apply(f: &mut Fleet, a: Action, old: &[Option<PeerStatus>; common::MAX]) {
    match a {
        Action::Ground(i, c) => {
            let _ = f.ground[i].push(c);
        }
        Action::Mute(i, b) => f.mute[i] = b,
        // A stale, reordered copy arrives instead of the newest.
        Action::Replay(i) => f.statuses[i] = old[i].or(f.statuses[i]),
        Action::RcSwitch(i) => f.px4[i].nav_state = VehicleStatus::NAVIGATION_STATE_POSCTL,
        Action::RcBack(i) => {
            if f.px4[i].armed {
                f.px4[i].nav_state = VehicleStatus::NAVIGATION_STATE_OFFBOARD;
            }
        }
        Action::Reboot(i) => f.px4[i].reboot(),
        Action::Silent(i, b) => f.px4[i].silent = b,
        Action::DenyArms(i, n) => f.px4[i].deny_arms = n,
        Action::DropAcks(i, n) => f.px4[i].drop_acks = n,
    }
}

/// The ground station of a nominal flight: start, fly the mission once, land.
fn operator(f: &mut Fleet, flown: &mut bool) {
    let phases: heapless::Vec<Phase, 8> = f.cores.iter().map(|c| c.phase()).collect();
    for (i, p) in phases.iter().enumerate() {
        let c = match p {
            Phase::Setup if !*flown => Some(GroundCommand::Start),
            Phase::Hover if !*flown => Some(GroundCommand::Mission),
            Phase::Hover => Some(GroundCommand::Land),
            Phase::Hold => Some(GroundCommand::Resume),
            _ => None,
        };
        if *p == Phase::Mission {
            *flown = true;
        }
        if let Some(c) = c
            && f.now_us.is_multiple_of(1_000_000)
        {
            let _ = f.ground[i].push(c);
        }
    }
}

/// Runs the scenario, checking the invariants at every step of every drone.
fn run(scenario: &[(u16, Action)], mut also: impl FnMut(&Fleet)) -> Result<Fleet, TestCaseError> {
    let mut f = Fleet::new(3);
    let mut flown = false;
    let mut old = f.statuses;
    let mut failure: Option<String> = None;
    let mut each_tick = |f: &mut Fleet, failure: &mut Option<String>| {
        operator(f, &mut flown);
        let now = f.now_us + TICK_US;
        f.tick_with(|i, core, out, before| {
            let after = core.phase();
            let peers = core.peers();
            let bad = match after {
                _ if after == before => None,
                Phase::Tensioning if !peers.all_ready(now, PeerStatus::READY_AT_HEIGHT) => Some("Tensioning"),
                Phase::Mission if !peers.all_ready(now, PeerStatus::READY_TENSIONED) => Some("Mission"),
                _ => None,
            };
            if let Some(p) = bad {
                *failure = Some(format!(
                    "drone {} entered {p} from {before:?} without every peer ready",
                    i + 1
                ));
            }
            // Moore: the outputs follow the phase's output rule.
            if after.output().setpoint == SetpointSource::None && out.trajectory_setpoint.is_some() {
                *failure = Some(format!("drone {} streams setpoints in {after:?}", i + 1));
            }
        });
        also(f);
    };
    let mut t = 0u32;
    for (wait, a) in scenario {
        for _ in 0..*wait {
            each_tick(&mut f, &mut failure);
            t += 1;
            if t.is_multiple_of(50) {
                old = f.statuses;
            }
        }
        apply(&mut f, *a, &old);
    }
    for _ in 0..1500 {
        each_tick(&mut f, &mut failure);
    }
    if let Some(msg) = failure {
        return Err(TestCaseError::fail(msg));
    }
    Ok(f)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn no_drone_tensions_or_flies_the_mission_unless_all_peers_are_ready(s in scenario()) {
        run(&s, |_| {})?;
    }

    #[test]
    fn kill_is_reachable_from_wherever_the_fleet_ends_up(s in scenario()) {
        let mut f = run(&s, |_| {})?;
        f.mute = [false; common::MAX];
        f.kill_switch[0] = true;
        f.run(0.3);
        let phases: Vec<Phase> = f.cores.iter().map(|c| c.phase()).collect();
        prop_assert!(phases.iter().all(|p| *p == Phase::Kill), "{:?}", phases);
    }

    #[test]
    fn same_inputs_give_the_same_outputs(s in scenario()) {
        let mut a: Vec<_> = Vec::new();
        run(&s, |f| a.push(f.cores.iter().map(|c| c.outputs().clone()).collect::<Vec<_>>()))?;
        let mut k = 0;
        let mut same = true;
        run(&s, |f| {
            same &= a.get(k).is_some_and(|o| f.cores.iter().zip(o).all(|(c, o)| c.outputs() == o));
            k += 1;
        })?;
        prop_assert!(same && k == a.len());
    }
}
