//! The acceptance scenarios on synthetic data from `testsim`.

use nalgebra::{UnitQuaternion, Vector3};

use super::filter::{EstimateSource, Estimator, MarkerObservation, UpdateOutcome};
use super::predict::{ImuSample, PredictInput};
use super::testsim::{self, DRONES, Scenario, run};

/// Chi-square quantile by the Wilson-Hilferty approximation (z: the normal quantile).
fn chi2_quantile(dof: f64, z: f64) -> f64 {
    let a = 2.0 / (9.0 * dof);
    dof * (1.0 - a + z * a.sqrt()).powi(3)
}

#[test]
fn imu_fusion_meets_the_thesis_accuracy() {
    let m = run(&Scenario::thesis(1, true));
    assert!(m.pos_rms_m <= 0.03, "{m:?}");
    assert!(m.att_rms_deg <= 2.0, "{m:?}");
    assert_eq!(m.fallback_samples, 0, "{m:?}");
}

#[test]
fn cable_model_fusion_meets_the_thesis_accuracy() {
    let m = run(&Scenario::thesis(2, false));
    assert!(m.pos_rms_m <= 0.05, "{m:?}");
    assert_eq!(m.fallback_samples, 0, "{m:?}");
}

#[test]
fn blind_camera_flips_and_latency_keep_imu_errors_within_one_and_a_half_times() {
    let m = run(&Scenario::real_world(3, true));
    // The ambiguity is real here: IPPE's better-reprojecting solution is often the wrong one.
    assert!(m.ippe_flips * 20 > m.observations, "{m:?}");
    assert!(m.pos_rms_m <= 1.5 * 0.03, "{m:?}");
    assert!(m.att_rms_deg <= 1.5 * 2.0, "{m:?}");
    assert!(m.max_att_jump_deg < 20.0, "{m:?}");
    assert_eq!(m.fallback_samples, 0, "{m:?}");
}

#[test]
fn blind_camera_flips_and_latency_keep_cable_model_errors_within_one_and_a_half_times() {
    let m = run(&Scenario::real_world(4, false));
    assert!(m.ippe_flips * 20 > m.observations, "{m:?}");
    assert!(m.pos_rms_m <= 1.5 * 0.05, "{m:?}");
    assert!(m.max_att_jump_deg < 20.0, "{m:?}");
    assert_eq!(m.fallback_samples, 0, "{m:?}");
}

#[test]
fn average_nees_lies_in_the_95_percent_band() {
    for make in [Scenario::thesis, Scenario::real_world] {
        let runs = 6;
        let mut sum = 0.0;
        for seed in 0..runs {
            let scenario = Scenario {
                duration_s: 20.0,
                ..make(100 + seed, true)
            };
            sum += run(&scenario).mean_nees;
        }
        let mean = sum / runs as f64;
        let dof = 9.0 * runs as f64;
        let (lo, hi) = (
            chi2_quantile(dof, -1.96) / runs as f64,
            chi2_quantile(dof, 1.96) / runs as f64,
        );
        assert!(lo < mean && mean < hi, "mean NEES {mean} outside [{lo}, {hi}]");
    }
}

fn observation(t: f64, drone: usize) -> MarkerObservation {
    MarkerObservation {
        timestamp_us: (t * 1e6) as u64,
        drone,
        corners_px: testsim::project_marker(t, drone, 0.2).expect("the marker is in view"),
        drone_pose: testsim::drone_pose(t, drone),
    }
}

fn imu(t: f64) -> PredictInput {
    let tr = testsim::truth(t);
    PredictInput::Imu(ImuSample {
        timestamp_us: (t * 1e6) as u64,
        accel_frd_m_s2: tr.state.q_ned_frd.inverse()
            * (tr.acc_ned_m_s2 - Vector3::new(0.0, 0.0, super::cable::GRAVITY_M_S2)),
        gyro_frd_rad_s: tr.state.ang_vel_frd_rad_s,
    })
}

#[test]
fn falls_back_to_the_formation_centre_without_valid_estimate() {
    let mut est: Estimator = Estimator::new(testsim::config(&Scenario::thesis(0, true)));
    assert_eq!(est.estimate().source, EstimateSource::None);
    for i in 0..DRONES {
        est.observe_drone_pose(i, 0, testsim::drone_pose(0.0, i));
    }
    let out = est.estimate();
    assert_eq!(out.source, EstimateSource::QuasiStatic);
    let truth = testsim::truth(0.0).state;
    assert!((out.pos_ned_m - truth.pos_ned_m).norm() < 0.1);
    assert!(out.q_ned_frd.angle_to(&truth.q_ned_frd) < 0.15);

    // Initialized by a marker, then blind for longer than the coasting limit.
    est.predict(&imu(0.0)).expect("first input sets the clock");
    assert_eq!(est.update_marker(&observation(0.0, 1)), Ok(UpdateOutcome::Initialized));
    assert_eq!(est.estimate().source, EstimateSource::Filter);
    for k in 1..=250 {
        est.predict(&imu(k as f64 * 0.005)).expect("time advances");
    }
    assert_eq!(est.estimate().source, EstimateSource::QuasiStatic);
}

#[test]
fn late_observation_is_fused_at_its_capture_time() {
    let config = testsim::config(&Scenario::thesis(0, true));
    let mut on_time: Estimator = Estimator::new(config);
    let mut late: Estimator = Estimator::new(config);
    for est in [&mut on_time, &mut late] {
        est.predict(&imu(0.0)).expect("first input sets the clock");
        est.update_marker(&observation(0.0, 0)).expect("valid view");
    }
    let capture = 0.0505;
    for k in 1..=40 {
        let t = k as f64 * 0.005;
        for est in [&mut on_time, &mut late] {
            est.predict(&imu(t)).expect("time advances");
        }
        if t >= capture && t - 0.005 < capture {
            on_time.update_marker(&observation(capture, 2)).expect("valid view");
        }
    }
    // 150 ms after capture the late copy arrives.
    let outcome = late.update_marker(&observation(capture, 2)).expect("valid view");
    assert!(matches!(outcome, UpdateOutcome::Accepted { .. }), "{outcome:?}");
    let (a, b) = (on_time.estimate(), late.estimate());
    assert!((a.pos_ned_m - b.pos_ned_m).norm() < 1e-3, "{a:?} {b:?}");
    assert!(a.q_ned_frd.angle_to(&b.q_ned_frd) < 1e-3);
    assert!((a.pose_covariance - b.pose_covariance).norm() < 1e-6);
}

#[test]
fn flipped_measurement_is_gated() {
    let mut est: Estimator = Estimator::new(testsim::config(&Scenario::thesis(0, true)));
    est.predict(&imu(0.0)).expect("first input sets the clock");
    est.update_marker(&observation(0.0, 0)).expect("valid view");
    for k in 1..=20 {
        est.predict(&imu(k as f64 * 0.005)).expect("time advances");
        if k % 4 == 0 {
            est.update_marker(&observation(k as f64 * 0.005, k % DRONES))
                .expect("valid view");
        }
    }
    // A drone whose attitude is reported 30 deg off gives an inconsistent load pose.
    let mut obs = observation(0.1, 1);
    obs.drone_pose.q_ned_frd = UnitQuaternion::from_euler_angles(0.5, 0.0, 0.0) * obs.drone_pose.q_ned_frd;
    let outcome = est.update_marker(&obs).expect("valid view");
    assert!(matches!(outcome, UpdateOutcome::Gated { .. }), "{outcome:?}");
    assert_eq!(est.estimate().source, EstimateSource::Filter);
}

#[test]
fn cable_model_recovers_the_load_accelerations_from_the_drones_motion() {
    let model = testsim::load_model();
    for t in [0.0, 1.3, 4.7] {
        let truth = testsim::truth(t);
        let drones = testsim::drone_motion(t);
        let d = super::cable::cable_dynamics(&truth.state, &drones, &model).expect("three taut cables");
        assert!((d.acc_ned_m_s2 - truth.acc_ned_m_s2).norm() < 1e-3, "{d:?}");
        assert!((d.ang_acc_frd_rad_s2 - truth.ang_acc_frd_rad_s2).norm() < 1e-2, "{d:?}");
        assert!(d.tension_n[..DRONES].iter().all(|&t| t > 1.0));
    }
}

#[test]
fn unknown_drone_and_bad_corners_are_errors_not_panics() {
    let mut est: Estimator = Estimator::new(testsim::config(&Scenario::thesis(0, true)));
    let mut obs = observation(0.0, 0);
    obs.drone = 7;
    assert!(est.update_marker(&obs).is_err());
    obs.drone = 0;
    obs.corners_px = [[f64::NAN; 2]; 4];
    assert!(est.update_marker(&obs).is_err());
    assert!(est.predict(&imu(1.0)).is_ok());
    assert!(est.predict(&imu(0.5)).is_err());
}
