//! Sensors in a hovering world: example scenarios load, the camera sees the marker inside the image
//! with capture timestamps that precede arrival by the configured latency, blackouts silence one
//! drone, odometry lags the truth by the configured latency.

use slung_host_sim::world::{Scenario, Start, V3, World, WorldConfig};

fn scenario_path(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios")
        .join(name)
}

#[test]
fn example_scenarios_load_and_build_worlds() {
    for name in ["thesis_sim.toml", "real_rig.toml", "estimator_test.toml"] {
        let s = Scenario::from_file(&scenario_path(name)).unwrap();
        let mut world = World::new(WorldConfig::from_scenario(&s)).unwrap();
        world.run_until(0.2);
        assert!(world.load().pos_ned_m.iter().all(|v| v.is_finite()), "{name}");
    }
}

#[test]
fn missing_scenario_file_names_the_file() {
    let err = Scenario::from_file(&scenario_path("nope.toml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("nope.toml"), "{err}");
}

fn hovering(latency_s: f64, blackout: bool) -> World {
    let mut s = Scenario::default();
    s.world.start = Start::Hover;
    s.sensors.measurement_latency_s = latency_s;
    s.effects.sensor_latency_s = latency_s;
    if blackout {
        s.sensors.camera_blackout = vec![slung_host_sim::world::config::CameraBlackout {
            drone: 2,
            start_s: 0.0,
            duration_s: 10.0,
        }];
    }
    World::new(WorldConfig::from_scenario(&s)).unwrap()
}

#[test]
fn every_camera_sees_the_marker_inside_the_image_while_hovering() {
    let mut world = hovering(0.0, false);
    world.run_until(1.0);
    let obs: Vec<_> = world.outputs_mut().marker.drain().collect();
    let cam = world.config().sensors.camera.clone();
    for drone in 1..=3u8 {
        let mine: Vec<_> = obs.iter().filter(|o| o.drone == drone).collect();
        // 30 Hz for a second.
        assert!(
            mine.len() >= 28,
            "drone {drone}: {} frames, misses {:?}",
            mine.len(),
            world.camera_misses()
        );
        for o in mine {
            for [u, v] in o.corners_px {
                assert!(u >= 0.0 && u <= cam.width_px as f32 && v >= 0.0 && v <= cam.height_px as f32);
            }
        }
    }
}

#[test]
fn late_observations_keep_their_capture_time() {
    let mut world = hovering(0.05, false);
    let mut delays = Vec::new();
    while world.time_s() < 1.0 {
        world.step();
        let now = world.time_us();
        for o in world.outputs_mut().marker.drain() {
            delays.push(now - o.capture_timestamp_us);
        }
    }
    assert!(!delays.is_empty());
    assert!(delays.iter().all(|&d| d == 50_000), "{delays:?}");
}

#[test]
fn blackout_silences_one_camera() {
    let mut world = hovering(0.0, true);
    world.run_until(1.0);
    let obs: Vec<_> = world.outputs_mut().marker.drain().collect();
    assert!(obs.iter().all(|o| o.drone != 2));
    assert!(obs.iter().any(|o| o.drone == 1));
    assert!(world.camera_misses()[3] > 0);
}

#[test]
fn odometry_lags_the_truth_by_the_configured_latency() {
    let mut world = hovering(0.05, false);
    // Push drone 1 sideways so its position changes quickly, then compare with the truth 50 ms ago.
    world.drone_mut(0).vel_ned_m_s = V3::new(2.0, 0.0, 0.0);
    let mut truth = Vec::new();
    let mut odo = Vec::new();
    while world.time_s() < 0.5 {
        world.step();
        truth.push((world.time_us(), world.drone(0).pos_ned_m.x));
        odo.extend(world.outputs_mut().odometry.drain().filter(|o| o.drone == 1));
    }
    let late = odo.iter().filter(|o| o.timestamp_us > 100_000).collect::<Vec<_>>();
    assert!(!late.is_empty());
    for o in late {
        let then = truth.iter().find(|(t, _)| *t == o.timestamp_us - 50_000).unwrap().1;
        assert!(
            (f64::from(o.position_ned_m[0]) - then).abs() < 1e-5,
            "{} vs {then}",
            o.position_ned_m[0]
        );
    }
}

#[test]
fn odometry_with_latency_starts_where_the_drones_stand_not_at_the_origin() {
    let mut world = hovering(0.05, false);
    let start = world.drone(0).pos_ned_m;
    assert!(start.norm() > 0.5, "drone 1 hovers off the origin: {start:?}");
    let mut first = Vec::new();
    while world.time_s() < 0.06 {
        world.step();
        first.extend(world.outputs_mut().odometry.drain().filter(|o| o.drone == 1));
    }
    assert!(!first.is_empty());
    for o in &first {
        let p = V3::new(
            o.position_ned_m[0].into(),
            o.position_ned_m[1].into(),
            o.position_ned_m[2].into(),
        );
        assert!(
            (p - start).norm() < 0.01,
            "at {} us: {p:?}, started at {start:?}",
            o.timestamp_us
        );
        assert!((o.q_wxyz.iter().map(|v| v * v).sum::<f32>() - 1.0).abs() < 1e-4);
    }
}
