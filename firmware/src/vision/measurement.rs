//! From a marker pose in the camera to a load pose in NED, with its covariance.
//!
//! T_W^L = T_W^B T_B^C T_C^M (T_L^M)^-1. Errors: position in NED, attitude as a rotation vector
//! in the load's FRD frame (R_true = R_est Exp(dtheta)), the filter's convention.

use nalgebra::{Matrix3, Matrix6, Rotation3, SMatrix, UnitQuaternion, Vector3};

use super::camera::Camera;
use super::ippe::{MarkerPose, marker_corners, sq};

/// Where the square marker sits on the load.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarkerMount {
    /// Side of the square, metres.
    pub side_m: f64,
    /// Rotates marker-frame vectors into the load's FRD frame (R_L^M).
    pub load_from_marker: Rotation3<f64>,
    /// The marker centre in the load frame, metres.
    pub pos_load_frd_m: Vector3<f64>,
}

impl MarkerMount {
    /// A marker on the top face of the load, `height_m` above its centre, marker x along the
    /// load's x; the marker z axis (out of its face) points up, so R_L^M is pi about x.
    pub fn on_top(side_m: f64, height_m: f64) -> Self {
        Self {
            side_m,
            load_from_marker: Rotation3::from_axis_angle(&Vector3::x_axis(), core::f64::consts::PI),
            pos_load_frd_m: Vector3::new(0.0, 0.0, -height_m),
        }
    }
}

/// A drone's pose in NED.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DronePose {
    pub pos_ned_m: Vector3<f64>,
    /// Rotates FRD body vectors into NED.
    pub q_ned_frd: UnitQuaternion<f64>,
}

/// Uncertainty of what goes into one measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeasurementNoise {
    /// Corner detection noise, pixels (1 sigma per axis).
    pub pixel_sigma_px: f64,
    /// The drone's own position error, metres (1 sigma per axis).
    pub drone_pos_sigma_m: f64,
    /// The drone's own attitude error, radians (1 sigma per axis).
    pub drone_att_sigma_rad: f64,
}

/// A load pose measured by one camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadPoseMeasurement {
    pub pos_ned_m: Vector3<f64>,
    /// Rotates load FRD vectors into NED.
    pub q_ned_frd: UnitQuaternion<f64>,
    /// Covariance over (position NED, attitude error in the load frame).
    pub covariance: Matrix6<f64>,
}

/// The marker rotation the camera should see if the load had attitude `q_ned_load` (Eq. 4.7/4.8).
pub fn expected_cam_from_marker(
    drone: &DronePose,
    camera: &Camera,
    marker: &MarkerMount,
    q_ned_load: &UnitQuaternion<f64>,
) -> Rotation3<f64> {
    let cam_from_ned = (drone.q_ned_frd * camera.mount.body_from_cam).inverse();
    (cam_from_ned * q_ned_load).to_rotation_matrix() * marker.load_from_marker
}

/// Composes the chosen marker pose with the camera extrinsics and drone pose into a load pose.
pub fn load_pose_from_marker(
    marker_pose: &MarkerPose,
    drone: &DronePose,
    camera: &Camera,
    marker: &MarkerMount,
    noise: &MeasurementNoise,
) -> LoadPoseMeasurement {
    let r_wb = drone.q_ned_frd.to_rotation_matrix();
    let r_bc = camera.mount.body_from_cam.to_rotation_matrix();
    let r_wc = r_wb * r_bc;
    let r_wl = r_wc * marker_pose.cam_from_marker * marker.load_from_marker.inverse();
    let marker_body = camera.mount.pos_body_frd_m + r_bc * marker_pose.pos_cam_m;
    let load_body = marker_body - r_wb.inverse() * (r_wl * marker.pos_load_frd_m);
    let pos_ned_m = drone.pos_ned_m + r_wb * load_body;

    // Pixel noise through the projection Jacobian gives the camera-frame pose covariance.
    let cov_cam = camera_pose_covariance(marker_pose, camera, marker.side_m, noise.pixel_sigma_px);
    let r_lc = r_wl.inverse() * r_wc;
    let lever = r_wl.matrix() * marker.pos_load_frd_m.cross_matrix();
    let mut g = Matrix6::zeros();
    g.fixed_view_mut::<3, 3>(0, 0).copy_from(&(lever * r_lc.matrix()));
    g.fixed_view_mut::<3, 3>(0, 3).copy_from(r_wc.matrix());
    g.fixed_view_mut::<3, 3>(3, 0).copy_from(r_lc.matrix());
    let mut covariance = g * cov_cam * g.transpose();

    // The drone's own pose error: position adds directly, attitude swings the lever arm.
    let lever_ned = r_wb * load_body;
    let att_var = sq(noise.drone_att_sigma_rad);
    let d = lever_ned.cross_matrix();
    let r_lw = r_wl.inverse();
    let mut drone = Matrix6::zeros();
    drone
        .fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(Matrix3::identity() * sq(noise.drone_pos_sigma_m) + d * d.transpose() * att_var));
    let cross = -d * r_lw.matrix().transpose() * att_var;
    drone.fixed_view_mut::<3, 3>(0, 3).copy_from(&cross);
    drone.fixed_view_mut::<3, 3>(3, 0).copy_from(&cross.transpose());
    drone
        .fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(Matrix3::identity() * att_var));
    covariance += drone;

    LoadPoseMeasurement {
        pos_ned_m,
        q_ned_frd: UnitQuaternion::from_rotation_matrix(&r_wl),
        covariance: 0.5 * (covariance + covariance.transpose()),
    }
}

/// Covariance of (rotation error, translation error) of a marker pose in the camera frame,
/// rotation perturbed on the left: R_true = Exp(dtheta) R_est.
pub fn camera_pose_covariance(
    marker_pose: &MarkerPose,
    camera: &Camera,
    side_m: f64,
    pixel_sigma_px: f64,
) -> Matrix6<f64> {
    let k = &camera.intrinsics;
    let mut jac = SMatrix::<f64, 8, 6>::zeros();
    for (i, corner) in marker_corners(side_m).iter().enumerate() {
        let rotated = marker_pose.cam_from_marker * corner;
        let p = rotated + marker_pose.pos_cam_m;
        let z = p.z.max(1e-6);
        let d_proj = SMatrix::<f64, 2, 3>::new(
            k.fx_px / z,
            0.0,
            -k.fx_px * p.x / (z * z),
            0.0,
            k.fy_px / z,
            -k.fy_px * p.y / (z * z),
        );
        jac.fixed_view_mut::<2, 3>(2 * i, 0)
            .copy_from(&(d_proj * -rotated.cross_matrix()));
        jac.fixed_view_mut::<2, 3>(2 * i, 3).copy_from(&d_proj);
    }
    let info = jac.transpose() * jac;
    // Four points in general position make the 6x6 information matrix positive definite; a
    // near-degenerate view gets a huge covariance instead, which the gate then refuses.
    let inverse = info.cholesky().map_or(Matrix6::identity() * 1e6, |c| c.inverse());
    inverse * sq(pixel_sigma_px)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::camera::{CameraMount, Intrinsics};
    use crate::vision::ippe::ippe_square;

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
            mount: CameraMount::tilted_forward(30f64.to_radians(), Vector3::new(0.05, 0.0, 0.05)),
        }
    }

    #[test]
    fn composing_a_projected_marker_recovers_the_load_pose() {
        let cam = camera();
        let marker = MarkerMount::on_top(0.2, 0.1);
        let q_load = UnitQuaternion::from_euler_angles(0.05, -0.04, 1.0);
        let pos_load = Vector3::new(1.0, 2.0, -3.0);
        // A drone 0.6 m behind the load along its heading's opposite, 0.9 m above, facing it.
        let drone = DronePose {
            pos_ned_m: pos_load + Vector3::new(-0.6 * 1f64.cos(), -0.6 * 1f64.sin(), -0.9),
            q_ned_frd: UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0),
        };
        let r_wc = drone.q_ned_frd * cam.mount.body_from_cam;
        let p_wc = drone.pos_ned_m + drone.q_ned_frd * cam.mount.pos_body_frd_m;
        let corners = marker_corners(0.2).map(|c| {
            let p_w = pos_load + q_load * (marker.pos_load_frd_m + marker.load_from_marker * c);
            cam.intrinsics
                .project(&(r_wc.inverse() * (p_w - p_wc)))
                .expect("the marker is in front of the camera")
        });
        let poses = ippe_square(&corners, 0.2, &cam.intrinsics).expect("a valid view");
        let expected = expected_cam_from_marker(&drone, &cam, &marker, &q_load);
        assert!((poses[0].cam_from_marker.matrix() - expected.matrix()).norm() < 1e-9);
        let noise = MeasurementNoise {
            pixel_sigma_px: 0.5,
            drone_pos_sigma_m: 0.1,
            drone_att_sigma_rad: 0.01,
        };
        let m = load_pose_from_marker(&poses[0], &drone, &cam, &marker, &noise);
        assert!((m.pos_ned_m - pos_load).norm() < 1e-9);
        assert!(m.q_ned_frd.angle_to(&q_load) < 1e-7);
        assert!(m.covariance.cholesky().is_some());
        assert!(m.covariance[(0, 0)] > 0.01 && m.covariance[(0, 0)] < 0.011);
    }

    #[test]
    fn pose_covariance_grows_with_range() {
        let cam = camera();
        let near = MarkerPose {
            cam_from_marker: Rotation3::from_axis_angle(&Vector3::x_axis(), 3.0),
            pos_cam_m: Vector3::new(0.0, 0.0, 1.0),
            reprojection_error_px: 0.0,
        };
        let far = MarkerPose {
            pos_cam_m: Vector3::new(0.0, 0.0, 4.0),
            ..near
        };
        let c_near = camera_pose_covariance(&near, &cam, 0.2, 1.0);
        let c_far = camera_pose_covariance(&far, &cam, 0.2, 1.0);
        assert!(c_far[(5, 5)] > 10.0 * c_near[(5, 5)]);
        assert!(c_far[(0, 0)] > c_near[(0, 0)]);
    }
}
