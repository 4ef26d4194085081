//! Per-drone camera: pinhole projection of the load marker's corners, with field of view, marker
//! facing, cable occlusion, pixel noise and dropouts decided by the caller.

use nalgebra::Matrix3;

use super::super::body::V3;
use super::super::config::CameraConfig;

/// Camera extrinsics: rotation camera -> drone body (FRD) and position in the body frame.
///
/// Camera frame as OpenCV: x right, y down, z along the optical axis. The axis points straight down
/// tilted `tilt_deg` towards the drone's front; image x is the drone's right, image top its front.
#[derive(Debug, Clone, Copy)]
pub struct Extrinsics {
    pub rot_body_from_cam: Matrix3<f64>,
    pub position_frd_m: V3,
}

impl Extrinsics {
    pub fn new(cfg: &CameraConfig) -> Self {
        let t = cfg.tilt_deg.to_radians();
        let z_c = V3::new(t.sin(), 0.0, t.cos());
        let x_c = V3::new(0.0, 1.0, 0.0);
        let y_c = z_c.cross(&x_c);
        Self {
            rot_body_from_cam: Matrix3::from_columns(&[x_c, y_c, z_c]),
            position_frd_m: V3::from(cfg.position_frd_m),
        }
    }
}

/// Why a frame has no observation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Miss {
    BehindCamera,
    OutOfView,
    MarkerFacingAway,
    Occluded,
}

/// Projects world points through a camera at `cam_pos` with rotation world <- camera `rot_w_c`.
/// `corners` are the marker corners in NED, `normal` the marker's outward normal in NED, and
/// `cables` the cable polylines as (start, end) segments in NED.
pub fn project_marker(
    cfg: &CameraConfig,
    cam_pos: &V3,
    rot_w_c: &Matrix3<f64>,
    corners: &[V3; 4],
    normal: &V3,
    cables: &[(V3, V3)],
) -> Result<[[f64; 2]; 4], Miss> {
    let mut px = [[0.0; 2]; 4];
    let rot_c_w = rot_w_c.transpose();
    for (k, corner) in corners.iter().enumerate() {
        let to_corner = corner - cam_pos;
        if normal.dot(&to_corner) >= 0.0 {
            return Err(Miss::MarkerFacingAway);
        }
        let pc = rot_c_w * to_corner;
        if pc.z <= 1e-6 {
            return Err(Miss::BehindCamera);
        }
        let u = cfg.fx_px * pc.x / pc.z + cfg.cx_px;
        let v = cfg.fy_px * pc.y / pc.z + cfg.cy_px;
        if !(0.0..=f64::from(cfg.width_px)).contains(&u) || !(0.0..=f64::from(cfg.height_px)).contains(&v) {
            return Err(Miss::OutOfView);
        }
        // Cheap exact reject first: a cable segment whose bounding box is farther than the
        // occlusion radius from the sight line's box cannot come closer than that to it.
        let r = cfg.occlusion_radius_m;
        let lo = cam_pos.inf(corner).add_scalar(-r);
        let hi = cam_pos.sup(corner).add_scalar(r);
        for (a, b) in cables {
            let apart = (0..3).any(|i| a[i].max(b[i]) < lo[i] || a[i].min(b[i]) > hi[i]);
            if !apart && segment_distance(cam_pos, corner, a, b) < r {
                return Err(Miss::Occluded);
            }
        }
        px[k] = [u, v];
    }
    Ok(px)
}

/// Closest distance between segments p0-p1 and q0-q1, ignoring the last centimetre at the corner end
/// of the sight line (a cable attached next to the marker must not hide the corner it ends beside).
fn segment_distance(p0: &V3, p1: &V3, q0: &V3, q1: &V3) -> f64 {
    let d1 = p1 - p0;
    let d2 = q1 - q0;
    let r = p0 - q0;
    let a = d1.dot(&d1);
    let e = d2.dot(&d2);
    let f = d2.dot(&r);
    if a < 1e-12 || e < 1e-12 {
        return f64::INFINITY;
    }
    let c = d1.dot(&r);
    let b = d1.dot(&d2);
    let denom = a * e - b * b;
    let s_max = 1.0 - (0.01 / a.sqrt()).min(1.0);
    let mut s = if denom > 1e-12 {
        ((b * f - c * e) / denom).clamp(0.0, s_max)
    } else {
        0.0
    };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, s_max);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, s_max);
    }
    ((p0 + d1 * s) - (q0 + d2 * t)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::config::WorldConfig;

    fn cfg() -> CameraConfig {
        WorldConfig::default().sensors.camera
    }

    #[test]
    fn optical_axis_is_tilted_thirty_degrees_forward_from_down() {
        let e = Extrinsics::new(&cfg());
        let axis = e.rot_body_from_cam * V3::z();
        let tilt = axis.x.atan2(axis.z).to_degrees();
        assert!((tilt - 30.0).abs() < 1e-9 && axis.y.abs() < 1e-12);
        assert!((e.rot_body_from_cam.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn point_on_the_axis_projects_to_the_principal_point() {
        let c = cfg();
        let e = Extrinsics::new(&c);
        let axis = e.rot_body_from_cam * V3::z();
        let (ex, ey) = (
            e.rot_body_from_cam * V3::x() * 0.01,
            e.rot_body_from_cam * V3::y() * 0.01,
        );
        let corners = [ex, ey, -ex, -ey].map(|d| axis * 2.0 + d);
        let px = project_marker(&c, &V3::zeros(), &e.rot_body_from_cam, &corners, &(-axis), &[]).unwrap();
        let mean_u: f64 = px.iter().map(|p| p[0]).sum::<f64>() / 4.0;
        let mean_v: f64 = px.iter().map(|p| p[1]).sum::<f64>() / 4.0;
        assert!((mean_u - c.cx_px).abs() < 1e-6 && (mean_v - c.cy_px).abs() < 1e-6);
    }

    #[test]
    fn cable_across_the_sight_line_hides_the_marker() {
        let c = cfg();
        let e = Extrinsics::new(&c);
        let axis = e.rot_body_from_cam * V3::z();
        let corners = [
            V3::new(0.01, 0.0, 0.0),
            V3::new(0.0, 0.01, 0.0),
            V3::new(-0.01, 0.0, 0.0),
            V3::new(0.0, -0.01, 0.0),
        ]
        .map(|d| axis * 2.0 + d);
        let mid = axis * 1.0;
        let side = e.rot_body_from_cam * V3::x();
        let cable = [(mid - side, mid + side)];
        let r = project_marker(&c, &V3::zeros(), &e.rot_body_from_cam, &corners, &(-axis), &cable);
        assert_eq!(r, Err(Miss::Occluded));
    }

    #[test]
    fn marker_behind_is_not_seen() {
        let c = cfg();
        let e = Extrinsics::new(&c);
        let axis = e.rot_body_from_cam * V3::z();
        let corners = [V3::new(0.01, 0.0, 0.0); 4].map(|d| -axis * 2.0 + d);
        let r = project_marker(&c, &V3::zeros(), &e.rot_body_from_cam, &corners, &axis, &[]);
        assert_eq!(r, Err(Miss::BehindCamera));
    }
}
