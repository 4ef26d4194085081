//! The gap diagnosis on flights `slung-hil fly` logged in the full-order world (15-link chains,
//! noisy sensors), written without the truth: the effect the world adds is hidden from the tool,
//! which must find it, fit it and shrink the held-out gap; on clean flights it must add nothing.

use std::path::{Path, PathBuf};

use slung_firmware::estimator::GRAVITY_M_S2;
use slung_hil::diagnose::Diagnosis;
use slung_hil::diagnose::bench;
use slung_hil::diagnose::evaluate::{Gap, Replay, residuals};
use slung_hil::diagnose::flight::Flight;
use slung_hil::diagnose::trial::{self, NOISE_M};
use slung_proto::ulog::file::UlogFile;

/// Flies `text` with `seed` into `dir/name.ulg` (no truth) and returns the log's path.
fn flown(dir: &Path, name: &str, text: &str, seed: u64) -> PathBuf {
    trial::flown(dir, name, text, seed).expect("the flight completes").0
}

/// Two circles to fit on and a figure eight held out, all with `effects`; diagnosed.
fn diagnosed(name: &str, effects: &str, seed: u64) -> Diagnosis {
    let dir = tempfile::tempdir().unwrap();
    let d = trial::trial(dir.path(), name, effects, seed).expect("the fly logs diagnose");
    eprintln!("{}", slung_hil::diagnose::report::markdown(&d));
    d
}

/// Checks that `effect` is ranked first with `param` fitted within 25 % of `truth` (issue 9's
/// bar); returns the fitted value.
fn assert_found(d: &Diagnosis, effect: &str, param: &str, truth: f64) -> f64 {
    assert_eq!(d.effects[0].name, effect, "top-ranked");
    let params = d.effects[0].params.as_ref().expect("identifiable");
    let value = params[param].as_f64().expect("a number");
    assert!(
        (value / truth - 1.0).abs() < 0.25,
        "{param} fitted {value}, truth {truth}"
    );
    value
}

/// Checks that the top-ranked effect removes at least 60 % of the held-out load position gap.
fn assert_position_shrink(d: &Diagnosis) {
    let shrink = d.effects[0].holdout_shrink;
    assert!(
        shrink >= 0.6,
        "{} shrinks the held-out gap by {shrink}",
        d.effects[0].name
    );
}

/// A scored channel: the load's position (m) or the drones' force balance (N) across their thrust
/// or along it.
#[derive(Debug, Clone, Copy)]
enum Channel {
    LoadPosition,
    DroneForce,
    DroneThrust,
}

impl Channel {
    fn of(self, gap: &Gap) -> f64 {
        match self {
            Channel::LoadPosition => gap.load_pos_rms_m,
            Channel::DroneForce => gap.drone_force_rms_n.expect("a force channel"),
            Channel::DroneThrust => gap.drone_thrust_rms_n.expect("a thrust channel"),
        }
    }

    fn floor(self, d: &Diagnosis) -> f64 {
        match self {
            Channel::LoadPosition => d.noise_floor.load_pos_rms_m,
            Channel::DroneForce => d.noise_floor.drone_force_rms_n.expect("a force channel"),
            Channel::DroneThrust => d.noise_floor.drone_thrust_rms_n.expect("a thrust channel"),
        }
    }
}

/// Checks that the top-ranked effect removes at least 60 % of the held-out gap above the noise
/// floor in `channel`: the floor is what no model can remove, and where the floor is most of the
/// gap (an effect the load's pose hardly shows) the shrink of the whole gap says little.
fn assert_shrink_above_floor(d: &Diagnosis, channel: Channel) {
    let floor = channel.floor(d);
    let excess = |gap: f64| (gap * gap - floor * floor).max(0.0).sqrt();
    let (before, after) = (
        channel.of(&d.nominal.holdout_gap),
        channel.of(&d.effects[0].holdout_gap),
    );
    assert!(
        excess(after) <= 0.4 * excess(before),
        "{} in {channel:?}: {before} -> {after}, floor {floor}",
        d.effects[0].name
    );
}

#[test]
fn the_nominal_model_replays_a_taut_noise_free_world_exactly() {
    // The world with taut cables and no noise is the nominal model itself: what is left is the
    // 10 Hz resampling. This pins the timing of the logged states (a stale time stamp on the
    // drones' positions shows as several millimetres here).
    let dir = tempfile::tempdir().unwrap();
    let log = flown(
        dir.path(),
        "taut",
        &bench::scenario("circle", "taut", "", 0.0, trial::MISSION_S),
        1,
    );
    let flight = Flight::from_ulog(&UlogFile::open(&log).unwrap(), "taut".into()).unwrap();
    let nominal = flight.nominal.clone().expect("a fly log says its rig");
    let gap = residuals(&[flight], &nominal, &Replay::default()).gap();
    assert!(gap.load_pos_rms_m < 1.5e-3, "{gap:?}");
    assert!(gap.load_att_rms_deg < 1.0, "{gap:?}");
}

#[test]
fn a_longer_cable_is_found_fitted_and_removed_on_a_held_out_shape() {
    let d = diagnosed("length", "cable_length_error_m = 0.1", 1);
    assert_found(&d, "cable_length_error", "cable_length_error_m", 0.1);
    assert_eq!(d.selected.first().copied(), Some("cable_length_error"));
    assert_position_shrink(&d);
    // The report's plots: the held-out residual over time and the ranked effects.
    let dir = tempfile::tempdir().unwrap();
    let drawn = slung_hil::diagnose::plots::draw_all(&d, dir.path()).expect("plots draw");
    assert_eq!(drawn, ["residual_1.png", "effects.png"]);
    for name in drawn {
        let bytes = std::fs::read(dir.path().join(&name)).unwrap();
        assert!(bytes.starts_with(b"\x89PNG"), "{name} is a PNG");
    }
}

#[test]
fn a_latency_in_the_drones_states_is_found_fitted_and_removed() {
    let d = diagnosed("latency", "sensor_latency_s = 0.05", 4);
    assert_found(&d, "sensor_latency", "sensor_latency_s", 0.05);
    assert_position_shrink(&d);
}

#[test]
fn a_heavier_load_is_found_from_the_drones_force_balance() {
    // Three taut cables fix the load's position whatever it weighs: only the drones' tilt and
    // acceleration (the force their cables pull with) tell.
    let d = diagnosed("load_mass", "load_mass_error_kg = 0.3", 7);
    assert_found(&d, "load_mass_error", "load_mass_error_kg", 0.3);
    assert_shrink_above_floor(&d, Channel::DroneForce);
}

#[test]
fn a_lower_attachment_is_told_from_a_longer_cable() {
    // Both lower the load; only the attachment swings with the drone's tilt, and pulls the drone
    // from below its centre.
    let d = diagnosed("offset", "attachment_offset_m = 0.1", 61);
    assert_found(&d, "attachment_offset", "attachment_offset_m", 0.1);
    assert_eq!(d.selected.first().copied(), Some("attachment_offset"));
    assert_position_shrink(&d);
}

#[test]
fn a_stretchy_cable_is_found_from_the_load_sagging_as_its_pull_grows() {
    // A braided cord's EA: the load hangs 6 mm lower at hover and sinks further in the turns.
    let d = diagnosed("elastic", "cable_stiffness_n = 2000", 51);
    assert_found(&d, "cable_elasticity", "cable_stiffness_n", 2000.0);
    assert_shrink_above_floor(&d, Channel::LoadPosition);
}

#[test]
fn heavy_cables_are_told_from_a_heavier_load() {
    // About a 4 mm steel wire rope, 0.11 kg per cable: half of it hangs on the load as a heavier
    // load would, but the other half on the drones, and the chord shortens by its sag.
    let d = diagnosed("cable_mass", "cable_linear_density_kg_m = 0.05", 41);
    assert_found(&d, "cable_mass", "cable_linear_density_kg_m", 0.05);
    assert_eq!(d.selected.first().copied(), Some("cable_mass"));
    assert_shrink_above_floor(&d, Channel::DroneForce);
}

#[test]
fn load_drag_is_found_from_the_drones_force_balance() {
    // A 0.5 m box's drag: 0.4 N at the circle's 1.5 m/s, which the three cables carry back to the
    // drones; the load's pose, held by the cables, hardly shows it.
    let d = diagnosed("load_drag", "load_drag_cd_area_m2 = 0.3", 71);
    assert_found(&d, "load_drag", "load_drag_cd_area_m2", 0.3);
    assert_shrink_above_floor(&d, Channel::DroneForce);
}

#[test]
fn a_steady_wind_on_the_load_is_found_with_its_direction() {
    // A light breeze from the north on the load's own box (the model's wind acts through it).
    let d = diagnosed(
        "wind",
        "wind_ned_m_s = [3.0, 0.0, 0.0]\nload_drag_cd_area_m2 = 0.063",
        81,
    );
    let north = assert_found(&d, "wind", "wind_north_m_s", 3.0);
    let east = d.effects[0].params.as_ref().expect("identifiable")["wind_east_m_s"]
        .as_f64()
        .expect("a number");
    assert!(east.abs() < 0.25 * north, "wind east {east} m/s");
    assert_shrink_above_floor(&d, Channel::DroneForce);
}

#[test]
fn rotor_drag_is_found_from_the_drones_force_balance() {
    let per_rotor = 1.75e-4;
    let d = diagnosed("rotor_drag", &format!("drone_drag_coeff = {per_rotor}"), 10);
    // The world's rotor drag grows with rotor speed: at hover (the drone and a third of the load)
    // four rotors make this many newtons per m/s. The tool fits that without knowing the rotors.
    let x500 = slung_host_sim::world::drone::DroneParams::x500();
    let hover_thrust_n = (x500.mass_kg + 1.62 / 3.0) * GRAVITY_M_S2 / 4.0;
    let truth = 4.0 * (hover_thrust_n / x500.thrust_coeff).sqrt() * per_rotor;
    assert_found(&d, "drone_drag", "drone_drag_n_s_m", truth);
    assert_eq!(d.selected.first().copied(), Some("drone_drag"));
}

#[test]
fn weak_rotors_are_found_from_the_thrust_their_autopilots_logged() {
    // Rotors giving 10 % less than asked for (a sagging battery): the autopilots ask for more, and
    // their logged thrust setpoints, in newtons of their rotors' CA_ROTORn_CT, outweigh what the
    // drones' motion and their cables need. The load's pose does not show it at all.
    let d = diagnosed("thrust_scale", "thrust_scale = 0.9", 91);
    assert_found(&d, "thrust_scale", "thrust_scale", 0.9);
    assert_eq!(d.selected.first().copied(), Some("thrust_scale"));
    assert_shrink_above_floor(&d, Channel::DroneThrust);
}

#[test]
fn clean_flights_select_nothing_and_sit_on_the_measured_noise_floor() {
    let d = diagnosed("clean", "", 11);
    assert!(d.selected.is_empty(), "selected {:?}", d.selected);
    // Nor does the learned catch-all find a law in noise.
    assert!(!d.catch_all.generalises, "{:?}", d.catch_all);
    // The floor is measured by replaying with noise like the logs' own: a model that is right
    // leaves that much and no more.
    let (gap, floor) = (d.nominal.holdout_gap.load_pos_rms_m, d.noise_floor.load_pos_rms_m);
    assert!((gap / floor - 1.0).abs() < 0.3, "gap {gap} m, floor {floor} m");
    let gap = d
        .nominal
        .holdout_gap
        .drone_force_rms_n
        .expect("the rig says the drones' mass");
    let floor = d.noise_floor.drone_force_rms_n.expect("a force channel");
    // The force balance is sharp enough to show a little more than its noise: the full-order
    // world's fast motion (the drones' controllers answering their noisy odometry, the chains'
    // waves), which the 10 Hz replay cannot follow and no effect explains (none is selected).
    assert!(
        gap > 0.9 * floor && gap < 1.5 * floor,
        "force gap {gap} N, floor {floor} N"
    );
    assert!(
        (d.noise_floor.drone_position_sigma_m / NOISE_M - 1.0).abs() < 0.2,
        "drone noise estimated at {} m",
        d.noise_floor.drone_position_sigma_m
    );
}

#[test]
fn the_learned_cable_force_generalises_to_a_shape_it_was_not_trained_on() {
    // A latency in the drones' states, with no named effect to take it: the cables' upper ends
    // lag, which pulls each cable across its length in proportion to the relative velocity of its
    // two ends, a force law the catch-all can learn. Trained on circles, scored on a figure eight.
    let dir = tempfile::tempdir().unwrap();
    let effect = "sensor_latency_s = 0.05";
    let circle = trial::scenario("circle", effect);
    let figure8 = trial::scenario("figure8", effect);
    let read = |path: PathBuf| Flight::from_ulog(&UlogFile::open(&path).unwrap(), "fly".into()).unwrap();
    let train = [
        read(flown(dir.path(), "learn_circle_a", &circle, 21)),
        read(flown(dir.path(), "learn_circle_b", &circle, 22)),
    ];
    let holdout = [read(flown(dir.path(), "learn_figure8", &figure8, 23))];
    let nominal = train[0].nominal.clone().expect("a fly log says its rig");
    let replay = Replay::default();
    // Through the diagnosis's own catch-all step, as its report says it, against the measured floor.
    let before = residuals(&holdout, &nominal, &replay);
    let floor = slung_hil::diagnose::breakdown::noise_floor(&holdout, &nominal, &before, &replay);
    let c = slung_hil::diagnose::catch_all(&nominal, &before, &train, &holdout, &replay, &floor, &mut |_| {});
    eprintln!("{c:?}");
    assert!(
        c.kept_step > 1,
        "a step in the replay loop helped the validation windows"
    );
    let (gap0, gap1) = (c.unexplained_residual, c.holdout_gap);
    assert_eq!(gap0, before.gap());
    assert!(
        gap1.load_pos_rms_m < 0.4 * gap0.load_pos_rms_m,
        "held-out load position {} m -> {} m",
        gap0.load_pos_rms_m,
        gap1.load_pos_rms_m
    );
    assert!(
        c.holdout_shrink_cost > 0.7,
        "held-out cost shrinks by {}",
        c.holdout_shrink_cost
    );
    assert!(c.generalises, "the report says it generalises");
}

/// Runs `slung-hil sweep-diagnose` with `args`; its JSON (null when it printed none), its stderr
/// and whether it exited 0.
fn sweep(args: &[&str]) -> (serde_json::Value, String, bool) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_slung-hil"))
        .arg("sweep-diagnose")
        .args(args)
        .output()
        .expect("slung-hil runs");
    let json = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    (
        json,
        String::from_utf8_lossy(&out.stderr).into_owned(),
        out.status.success(),
    )
}

#[test]
fn a_sweep_says_how_often_the_hidden_effect_was_found() {
    let (json, stderr, ok) = sweep(&[
        "--effects",
        "cable_length_error_m = 0.1",
        "--expect",
        "cable_length_error",
        "--seeds",
        "1",
        "--first-seed",
        "5",
    ]);
    assert!(ok, "{stderr}");
    assert_eq!(json["seeds"], 1);
    assert_eq!(json["runs"][0]["top_ranked"], "cable_length_error", "{json}");
    assert_eq!(json["all_expected_selected"], 1.0);
    assert_eq!(json["nothing_selected"], 0.0);
}

#[test]
fn a_sweep_refuses_an_unknown_effect_or_key_naming_it() {
    let (json, stderr, ok) = sweep(&["--expect", "cable_stretch", "--seeds", "1"]);
    assert!(!ok && json.is_null());
    assert!(stderr.contains("--expect cable_stretch: not an effect"), "{stderr}");
    let (_, stderr, ok) = sweep(&["--effects", "cable_strech_n = 5", "--seeds", "1"]);
    assert!(!ok);
    assert!(stderr.contains("cable_strech_n"), "{stderr}");
}
