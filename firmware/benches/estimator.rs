//! Estimator step costs: one prediction (IMU, cable model) and one marker measurement update
//! (IPPE + choice + composition + gated update), on time and 100 ms late (history replay of IMU
//! or cable-model steps).

use std::hint::black_box;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use slung_firmware::estimator::{
    CableSample, DroneMotion, DroneSetup, Estimator, EstimatorConfig, ImuSample, LoadModel, MAX_DRONES,
    MarkerObservation, PredictInput, ProcessNoise,
};
use slung_firmware::vision::{
    Camera, CameraMount, DronePose, Intrinsics, MarkerMount, MeasurementNoise, marker_corners,
};

const DT_US: u64 = 5_000;

fn azimuth(i: usize) -> f64 {
    i as f64 * 2.0 * std::f64::consts::PI / 3.0
}

fn camera() -> Camera {
    Camera {
        intrinsics: Intrinsics {
            fx_px: 600.0,
            fy_px: 600.0,
            cx_px: 320.0,
            cy_px: 240.0,
            width_px: 640.0,
            height_px: 480.0,
        },
        mount: CameraMount::tilted_forward(30f64.to_radians(), Vector3::zeros()),
    }
}

fn config() -> EstimatorConfig {
    let setup = |i: usize| DroneSetup {
        camera: camera(),
        formation_pos_load_frd_m: Vector3::new(0.6 * azimuth(i).cos(), 0.6 * azimuth(i).sin(), -0.966),
        formation_load_from_drone: UnitQuaternion::from_euler_angles(0.0, 0.0, azimuth(i) + std::f64::consts::PI),
    };
    let mut attach = [Vector3::zeros(); MAX_DRONES];
    for (i, a) in attach.iter_mut().enumerate().take(3) {
        *a = Vector3::new(0.1 * azimuth(i).cos(), 0.1 * azimuth(i).sin(), -0.1);
    }
    EstimatorConfig::new(
        std::array::from_fn(|i| setup(i.min(2))),
        3,
        MarkerMount::on_top(0.2, 0.1),
        LoadModel {
            mass_kg: 1.62,
            inertia_kg_m2: Matrix3::from_diagonal(&Vector3::new(0.01175, 0.01594, 0.021)),
            attach_frd_m: attach,
            cable_length_m: [1.0; MAX_DRONES],
        },
        MeasurementNoise {
            pixel_sigma_px: 0.5,
            drone_pos_sigma_m: 0.1,
            drone_att_sigma_rad: 0.005,
        },
        ProcessNoise {
            accel_m_s2_rt_hz: 0.01,
            gyro_rad_s_rt_hz: 0.001,
            cable_accel_m_s2_rt_hz: 0.06,
            cable_ang_accel_rad_s2_rt_hz: 0.4,
        },
    )
}

/// The load hangs still at 3 m; drone `i` sits at its formation pose.
fn drone_pose(i: usize) -> DronePose {
    let c = config();
    DronePose {
        pos_ned_m: Vector3::new(0.0, 0.0, -3.0) + c.drones[i].formation_pos_load_frd_m,
        q_ned_frd: c.drones[i].formation_load_from_drone,
    }
}

fn observation(timestamp_us: u64, drone: usize) -> MarkerObservation {
    let pose = drone_pose(drone);
    let cam = camera();
    let marker = MarkerMount::on_top(0.2, 0.1);
    let r_wc = pose.q_ned_frd * cam.mount.body_from_cam;
    let corners = marker_corners(0.2).map(|c| {
        let p_w = Vector3::new(0.0, 0.0, -3.0) + marker.pos_load_frd_m + marker.load_from_marker * c;
        cam.intrinsics
            .project(&(r_wc.inverse() * (p_w - pose.pos_ned_m)))
            .expect("the marker is in view from the formation pose")
    });
    MarkerObservation {
        timestamp_us,
        drone,
        corners_px: corners.map(|[u, v]| [u + 0.3, v - 0.2]),
        drone_pose: pose,
    }
}

fn imu(timestamp_us: u64) -> PredictInput {
    PredictInput::Imu(ImuSample {
        timestamp_us,
        accel_frd_m_s2: Vector3::new(0.0, 0.0, -9.80665),
        gyro_frd_rad_s: Vector3::new(0.01, -0.02, 0.1),
    })
}

fn cable(timestamp_us: u64) -> PredictInput {
    let mut drones = [DroneMotion::default(); MAX_DRONES];
    for (i, d) in drones.iter_mut().enumerate().take(3) {
        d.pos_ned_m = drone_pose(i).pos_ned_m;
    }
    PredictInput::Cable(CableSample {
        timestamp_us,
        drones,
        count: 3,
    })
}

/// A running filter with 200 ms of IMU history behind it.
fn warm_estimator(input: fn(u64) -> PredictInput) -> (Estimator, u64) {
    let mut est: Estimator = Estimator::new(config());
    est.predict(&input(0)).expect("first input sets the clock");
    est.update_marker(&observation(0, 0)).expect("valid view");
    let mut t = 0;
    for _ in 0..40 {
        t += DT_US;
        est.predict(&input(t)).expect("time advances");
    }
    (est, t)
}

fn benches(c: &mut Criterion) {
    let (est, t) = warm_estimator(imu);
    c.bench_function("predict_imu", |b| {
        b.iter_batched_ref(
            || est.clone(),
            |e| e.predict(black_box(&imu(t + DT_US))),
            BatchSize::SmallInput,
        )
    });
    let (est_cable, t_cable) = warm_estimator(cable);
    c.bench_function("predict_cable_model", |b| {
        b.iter_batched_ref(
            || est_cable.clone(),
            |e| e.predict(black_box(&cable(t_cable + DT_US))),
            BatchSize::SmallInput,
        )
    });
    let on_time = observation(t, 1);
    c.bench_function("update_marker_on_time", |b| {
        b.iter_batched_ref(
            || est.clone(),
            |e| e.update_marker(black_box(&on_time)),
            BatchSize::SmallInput,
        )
    });
    let late = observation(t - 100_000, 2);
    c.bench_function("update_marker_100ms_late_imu", |b| {
        b.iter_batched_ref(
            || est.clone(),
            |e| e.update_marker(black_box(&late)),
            BatchSize::SmallInput,
        )
    });
    // The daemon's case: the history the late marker replays is cable-model steps.
    let late_cable = observation(t_cable - 100_000, 2);
    c.bench_function("update_marker_100ms_late_cable", |b| {
        b.iter_batched_ref(
            || est_cable.clone(),
            |e| e.update_marker(black_box(&late_cable)),
            BatchSize::SmallInput,
        )
    });
}

criterion_group!(estimator, benches);
criterion_main!(estimator);
