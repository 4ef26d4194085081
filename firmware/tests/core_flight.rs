//! Whole flights of a lockstep fleet of cores against scripted PX4s.
mod common;

use common::Fleet;
use slung_firmware::proto::msg::{FlightPhase, PeerStatus, VehicleStatus};
use slung_firmware::{GroundCommand, Phase};

#[test]
fn three_drones_fly_the_whole_mission_in_phase_order() {
    let mut f = Fleet::new(3);
    assert!(f.fly_to_hover(), "phases: {:?}", f.phases[0]);
    f.command_all(GroundCommand::Mission);
    assert!(f.run_until(Phase::Mission, 1.0));
    assert!(f.run_until(Phase::Hover, 30.0), "trajectory done");
    f.command_all(GroundCommand::Land);
    assert!(f.run_until(Phase::Landing, 60.0));
    assert!(f.run_until(Phase::Setup, 30.0));
    use Phase::*;
    let expected = [
        Setup,
        Arming,
        TakeoffPreTension,
        Tensioning,
        Hover,
        Mission,
        Hover,
        Lowering,
        Landing,
        Setup,
    ];
    for i in 0..3 {
        assert_eq!(f.phases[i].as_slice(), &expected, "drone {}", i + 1);
        assert!(!f.px4[i].armed && f.px4[i].landed());
    }
}

#[test]
fn a_drone_that_finishes_first_stays_in_hover_while_late_peers_finish() {
    let mut f = Fleet::new(3);
    assert!(f.fly_to_hover());
    // Only drone 1 hears the command; the others join through its status, later.
    let _ = f.ground[0].push(GroundCommand::Mission);
    assert!(f.run_until(Phase::Mission, 1.0));
    assert!(f.run_until(Phase::Hover, 30.0), "trajectory done");
    // Long enough for any rejoin to show.
    f.run(5.0);
    for i in 0..3 {
        let missions = f.phases[i].iter().filter(|p| **p == Phase::Mission).count();
        assert_eq!(missions, 1, "drone {} phases {:?}", i + 1, f.phases[i]);
        assert_eq!(f.cores[i].phase(), Phase::Hover);
    }
}

#[test]
fn a_peer_lost_while_arming_holds_and_resume_still_takes_off() {
    let mut f = Fleet::new(3);
    f.start();
    assert!(f.run_until(Phase::Arming, 2.0));
    f.mute[2] = true;
    assert!(f.run_until(Phase::Hold, 5.0), "phases: {:?}", f.phases[0]);
    f.mute[2] = false;
    f.run(1.0);
    f.command_all(GroundCommand::Resume);
    assert!(f.run_until(Phase::Hover, 60.0), "phases: {:?}", f.phases[0]);
}

#[test]
fn formation_holds_its_shape_around_a_shared_load_reference_in_the_mission() {
    let mut f = Fleet::new(3);
    assert!(f.fly_to_hover());
    f.command_all(GroundCommand::Mission);
    let mut worst_ref = 0.0f32;
    for _ in 0..800 {
        f.tick();
        let r0 = f.cores[0].load_reference().position_ned;
        for c in &f.cores[1..] {
            worst_ref = worst_ref.max((c.load_reference().position_ned - r0).norm());
        }
    }
    assert!(f.cores.iter().all(|c| c.phase() == Phase::Mission));
    // The drones enter the mission within a tick of each other: 0.5 m/s x 10 ms.
    assert!(worst_ref < 0.011, "load references differ by {worst_ref} m");
    // The drones themselves fly the formation: pairwise distance of an equilateral triangle.
    let side = 1.25 * 3f32.sqrt();
    for i in 0..3 {
        for j in i + 1..3 {
            let pi = f.px4[i].position;
            let o = f.cores[i].config().mission.local_origin_ned_m;
            let pj = f.px4[j].position;
            let oj = f.cores[j].config().mission.local_origin_ned_m;
            let d: f32 = (0..3)
                .map(|k| ((pi[k] + o[k]) - (pj[k] + oj[k])).powi(2))
                .sum::<f32>()
                .sqrt();
            assert!(
                (d - side).abs() < 0.05,
                "drones {} and {} are {d} m apart",
                i + 1,
                j + 1
            );
        }
    }
}

#[test]
fn eight_drones_reach_hover() {
    let mut f = Fleet::new(8);
    assert!(f.fly_to_hover(), "phases: {:?}", f.phases[7]);
}

#[test]
fn arming_refused_then_accepted_still_takes_off_together() {
    let mut f = Fleet::new(3);
    f.px4[1].deny_arms = 2;
    f.px4[2].drop_acks = 3;
    assert!(f.fly_to_hover());
}

#[test]
fn nobody_takes_off_until_every_drone_is_armed_and_offboard() {
    let mut f = Fleet::new(3);
    f.px4[2].deny_arms = 1000;
    f.start();
    f.run(10.0);
    assert!(f.cores.iter().all(|c| c.phase() == Phase::Arming));
    // Drones 1 and 2 are ready, drone 3 is not.
    assert!(f.cores[0].ready_flags() & PeerStatus::READY_ARMED_OFFBOARD != 0);
    assert!(f.cores[2].ready_flags() & PeerStatus::READY_ARMED_OFFBOARD == 0);
}

#[test]
fn lost_peer_holds_the_others_then_lowers_and_lands_them() {
    let mut f = Fleet::new(3);
    assert!(f.fly_to_hover());
    f.mute[2] = true;
    f.run(1.0);
    for c in &f.cores[..2] {
        assert_eq!(
            (c.phase(), c.phase_machine().reason()),
            (Phase::Hold, FlightPhase::REASON_PEER_LOST)
        );
    }
    // After 5 s in Hold: coordinated lowering, then landing, without the lost drone.
    f.run(5.0);
    assert!(f.cores[..2].iter().all(|c| c.phase() == Phase::Lowering));
    for _ in 0..4000 {
        f.tick();
    }
    assert!(
        f.cores[..2]
            .iter()
            .all(|c| matches!(c.phase(), Phase::Landing | Phase::Setup)),
        "{:?}",
        f.phases[0]
    );
}

#[test]
fn rc_takeover_holds_everyone_and_resume_continues() {
    let mut f = Fleet::new(3);
    assert!(f.fly_to_hover());
    f.px4[1].nav_state = VehicleStatus::NAVIGATION_STATE_POSCTL;
    f.run(0.5);
    assert_eq!(f.cores[1].phase_machine().reason(), FlightPhase::REASON_RC_OVERRIDE);
    assert!(f.cores.iter().all(|c| c.phase() == Phase::Hold));
    assert_eq!(f.cores[0].phase_machine().reason(), FlightPhase::REASON_PEER);
    // OFFBOARD back on the RC: drone 2 is ready, but waits for the others.
    f.px4[1].nav_state = VehicleStatus::NAVIGATION_STATE_OFFBOARD;
    f.run(1.0);
    assert!(f.cores[1].ready_flags() & PeerStatus::READY_RESUME != 0);
    assert!(f.cores.iter().all(|c| c.phase() == Phase::Hold));
    f.command_all(GroundCommand::Resume);
    assert!(f.run_until(Phase::Hover, 1.0));
}

#[test]
fn autopilot_reboot_in_flight_holds_the_formation() {
    let mut f = Fleet::new(3);
    assert!(f.fly_to_hover());
    f.px4[0].reboot();
    f.run(0.3);
    assert_eq!(
        f.cores[0].phase_machine().reason(),
        FlightPhase::REASON_AUTOPILOT_REBOOT
    );
    assert!(f.cores.iter().all(|c| c.phase() == Phase::Hold));
}

#[test]
fn autopilot_link_loss_holds_the_formation() {
    let mut f = Fleet::new(3);
    assert!(f.fly_to_hover());
    f.px4[2].silent = true;
    f.run(1.2);
    assert_eq!(
        f.cores[2].phase_machine().reason(),
        FlightPhase::REASON_AUTOPILOT_LINK_LOST
    );
    assert!(f.cores.iter().all(|c| c.phase() == Phase::Hold));
}

#[test]
fn kill_from_one_drone_terminates_all() {
    let mut f = Fleet::new(3);
    assert!(f.fly_to_hover());
    f.kill_switch[0] = true;
    f.run(0.5);
    assert!(f.cores.iter().all(|c| c.phase() == Phase::Kill));
    assert!(f.px4.iter().all(|p| p.terminated));
}

#[test]
fn mission_is_refused_until_the_load_is_lifted() {
    let mut f = Fleet::new(3);
    f.start();
    assert!(f.run_until(Phase::Tensioning, 30.0));
    f.command_all(GroundCommand::Mission);
    f.run(1.0);
    assert!(f.cores.iter().all(|c| c.phase() == Phase::Tensioning));
}
