//! `CoreConfig` loads from TOML as the daemon reads it.
use slung_firmware::CoreConfig;
use slung_firmware::config::TrajectoryKind;

#[test]
fn empty_toml_gives_the_defaults() {
    let c: CoreConfig = toml::from_str("").expect("empty TOML is the default config");
    assert_eq!(c, CoreConfig::default());
}

#[test]
fn sections_override_defaults_and_validate() {
    let text = r#"
        drone_id = 2
        drones = 4
        [offboard]
        setpoint_rate_hz = 50.0
        streams = [{ message_id = 32, rate_hz = 30.0 }]
        [trajectory]
        kind = "figure8"
        speed_m_s = 1.5
        [mission]
        load_start_ned_m = [1.0, 2.0]
    "#;
    let c: CoreConfig = toml::from_str(text).expect("valid TOML");
    assert_eq!((c.drone_id, c.drones, c.offboard.setpoint_rate_hz), (2, 4, 50.0));
    assert_eq!(c.offboard.streams.len(), 1);
    assert_eq!(c.trajectory.kind, TrajectoryKind::FigureEight);
    assert_eq!(c.mission.load_start_ned_m, Some([1.0, 2.0]));
    assert_eq!(c.formation.cable_length_m, 2.2);
    assert_eq!(c.validate(), Ok(()));
    let steps: CoreConfig = toml::from_str("[trajectory]\nkind = \"steps\"").expect("steps is an alias");
    assert_eq!(steps.trajectory.kind, TrajectoryKind::Waypoints);
}

#[test]
fn unknown_keys_are_rejected_by_name() {
    let err = toml::from_str::<CoreConfig>("[formation]\nradius = 1.0").expect_err("unknown key");
    assert!(err.to_string().contains("radius"), "{err}");
}

#[test]
fn a_zero_stream_rate_stops_the_stream_and_a_negative_one_is_refused() {
    let stop: CoreConfig =
        toml::from_str("[offboard]\nstreams = [{ message_id = 331, rate_hz = 0.0 }]").expect("valid TOML");
    assert_eq!(stop.validate(), Ok(()));
    let negative: CoreConfig =
        toml::from_str("[offboard]\nstreams = [{ message_id = 331, rate_hz = -5.0 }]").expect("valid TOML");
    assert_eq!(negative.validate().map_err(|e| e.key), Err("offboard.streams.rate_hz"));
}
