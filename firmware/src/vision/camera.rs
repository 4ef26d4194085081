//! Pinhole camera: intrinsics (Eq. 4.2, no skew, no distortion) and its mount on the drone.
//!
//! Camera frame as in OpenCV: x right, y down, z along the optical axis.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};

/// Intrinsics in pixels: focal lengths and principal point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
    pub width_px: f64,
    pub height_px: f64,
}

impl Intrinsics {
    /// Pixel to normalized image coordinates (the z = 1 plane of the camera frame).
    pub fn normalize(&self, pixel: [f64; 2]) -> Vector2<f64> {
        Vector2::new(
            (pixel[0] - self.cx_px) / self.fx_px,
            (pixel[1] - self.cy_px) / self.fy_px,
        )
    }

    /// Projects a point in the camera frame to pixels; `None` behind the camera.
    pub fn project(&self, point_cam: &Vector3<f64>) -> Option<[f64; 2]> {
        // Points this close to the image plane have no meaningful projection.
        if point_cam.z <= 1e-9 {
            return None;
        }
        Some([
            self.fx_px * point_cam.x / point_cam.z + self.cx_px,
            self.fy_px * point_cam.y / point_cam.z + self.cy_px,
        ])
    }

    /// Whether a pixel lies inside the image.
    pub fn in_image(&self, pixel: [f64; 2]) -> bool {
        (0.0..self.width_px).contains(&pixel[0]) && (0.0..self.height_px).contains(&pixel[1])
    }

    /// The matrix K of Eq. 4.2 (zero skew).
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx_px, 0.0, self.cx_px, 0.0, self.fy_px, self.cy_px, 0.0, 0.0, 1.0)
    }
}

/// Where a camera sits on its drone: the body (FRD) to camera extrinsics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraMount {
    /// Rotates camera-frame vectors into the drone's FRD body frame (R_B^C).
    pub body_from_cam: UnitQuaternion<f64>,
    /// The camera's optical centre in the body frame, metres.
    pub pos_body_frd_m: Vector3<f64>,
}

impl CameraMount {
    /// A camera looking forward and down, its optical axis `tilt_rad` from straight down
    /// towards the drone's nose, image "up" towards the nose (the simulator's mount at 30 deg).
    pub fn tilted_forward(tilt_rad: f64, pos_body_frd_m: Vector3<f64>) -> Self {
        let (s, c) = (libm::sin(tilt_rad), libm::cos(tilt_rad));
        let x_cam = Vector3::new(0.0, 1.0, 0.0);
        let z_cam = Vector3::new(s, 0.0, c);
        let y_cam = z_cam.cross(&x_cam);
        let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x_cam, y_cam, z_cam]));
        Self {
            body_from_cam: UnitQuaternion::from_rotation_matrix(&rotation),
            pos_body_frd_m,
        }
    }
}

/// A calibrated camera on a drone.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub intrinsics: Intrinsics,
    pub mount: CameraMount,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn intrinsics() -> Intrinsics {
        Intrinsics {
            fx_px: 600.0,
            fy_px: 610.0,
            cx_px: 320.0,
            cy_px: 240.0,
            width_px: 640.0,
            height_px: 480.0,
        }
    }

    #[test]
    fn projection_and_normalization_are_inverse() {
        let k = intrinsics();
        let p = Vector3::new(0.3, -0.2, 2.0);
        let px = k.project(&p).expect("point is in front of the camera");
        let n = k.normalize(px);
        assert!((n.x - 0.15).abs() < 1e-12 && (n.y + 0.1).abs() < 1e-12);
        let homogeneous = k.matrix() * (p / p.z);
        assert!((homogeneous.x - px[0]).abs() < 1e-9 && (homogeneous.y - px[1]).abs() < 1e-9);
    }

    #[test]
    fn points_behind_the_camera_do_not_project() {
        assert!(intrinsics().project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn tilted_mount_looks_forward_and_down() {
        let mount = CameraMount::tilted_forward(30f64.to_radians(), Vector3::zeros());
        let axis_body = mount.body_from_cam * Vector3::z();
        assert!((axis_body - Vector3::new(0.5, 0.0, 0.75f64.sqrt())).norm() < 1e-12);
        // Image right is the drone's right.
        assert!((mount.body_from_cam * Vector3::x() - Vector3::y()).norm() < 1e-12);
    }
}
