//! IPPE-square: the two poses of a square marker from its four corner pixels
//! (Collins & Bartoli 2014, "Infinitesimal Plane-Based Pose Estimation"; thesis Sec. 4.2.2).
//!
//! The homography of the square is differentiated at the marker centre; its 2x2 Jacobian
//! fixes the first two columns of the rotation up to the sign of their third row, which gives
//! the two solutions. Each rotation's translation is then the linear least-squares fit.

use core::fmt;

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector2, Vector3};

use super::camera::Intrinsics;

/// x squared (`f64::powi` needs std).
pub(crate) fn sq(x: f64) -> f64 {
    x * x
}

/// Marker corners in OpenCV's IPPE_SQUARE order, in units of half the side:
/// (-s/2, s/2), (s/2, s/2), (s/2, -s/2), (-s/2, -s/2).
pub const CORNER_SIGNS: [[f64; 2]; 4] = [[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]];

/// The corners of a square marker of side `side_m` in its own frame (z = 0), IPPE_SQUARE order.
pub fn marker_corners(side_m: f64) -> [Vector3<f64>; 4] {
    let h = 0.5 * side_m;
    CORNER_SIGNS.map(|[x, y]| Vector3::new(x * h, y * h, 0.0))
}

/// One pose of the marker in the camera frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MarkerPose {
    /// Rotates marker-frame vectors into the camera frame (R_C^M).
    pub cam_from_marker: Rotation3<f64>,
    /// The marker centre in the camera frame, metres.
    pub pos_cam_m: Vector3<f64>,
    /// RMS distance between the observed and reprojected corners, pixels.
    pub reprojection_error_px: f64,
}

/// Why IPPE-square found no pose.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum IppeError {
    /// A corner pixel or the marker side is NaN or infinite.
    NonFinite,
    /// The marker side is zero or negative.
    NonPositiveSide,
    /// The corners do not form a proper quadrilateral (collinear or repeated points).
    DegenerateCorners,
}

impl fmt::Display for IppeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFinite => write!(f, "marker observation: non-finite corner pixel or side"),
            Self::NonPositiveSide => write!(f, "marker observation: marker side must be positive"),
            Self::DegenerateCorners => {
                write!(f, "marker observation: the four corners do not form a quadrilateral")
            }
        }
    }
}

/// Both IPPE-square poses, the one with the lower reprojection error first (as OpenCV sorts).
pub fn ippe_square(
    corners_px: &[[f64; 2]; 4],
    side_m: f64,
    intrinsics: &Intrinsics,
) -> Result<[MarkerPose; 2], IppeError> {
    if !side_m.is_finite() || corners_px.iter().flatten().any(|c| !c.is_finite()) {
        return Err(IppeError::NonFinite);
    }
    if side_m <= 0.0 {
        return Err(IppeError::NonPositiveSide);
    }
    if !is_convex_quadrilateral(corners_px) {
        return Err(IppeError::DegenerateCorners);
    }
    let image = corners_px.map(|c| intrinsics.normalize(c));
    let model = marker_corners(side_m).map(|p| Vector2::new(p.x, p.y));
    let h = square_homography(&model, &image)?;

    // Jacobian of the homography at the marker centre (h22 = 1) and the centre's image.
    let jac = nalgebra::Matrix2::new(
        h[(0, 0)] - h[(2, 0)] * h[(0, 2)],
        h[(0, 1)] - h[(2, 1)] * h[(0, 2)],
        h[(1, 0)] - h[(2, 0)] * h[(1, 2)],
        h[(1, 1)] - h[(2, 1)] * h[(1, 2)],
    );
    let centre = Vector2::new(h[(0, 2)], h[(1, 2)]);
    let (rot_a, rot_b) = ippe_rotations(&jac, &centre).ok_or(IppeError::DegenerateCorners)?;

    let mut poses = [rot_a, rot_b].map(|rotation| {
        let pos_cam_m = least_squares_translation(&model, &image, &rotation);
        MarkerPose {
            cam_from_marker: rotation,
            pos_cam_m,
            reprojection_error_px: reprojection_rms_px(corners_px, side_m, intrinsics, &rotation, &pos_cam_m),
        }
    });
    if poses.iter().any(|p| !p.pos_cam_m.iter().all(|v| v.is_finite())) {
        return Err(IppeError::DegenerateCorners);
    }
    if poses[1].reprojection_error_px < poses[0].reprojection_error_px {
        poses.swap(0, 1);
    }
    Ok(poses)
}

/// Whether the corners form a convex quadrilateral of at least one square pixel, as any view
/// of a square in front of a pinhole camera does.
fn is_convex_quadrilateral(corners_px: &[[f64; 2]; 4]) -> bool {
    let mut area2 = 0.0;
    let mut signs = [0.0; 4];
    for (i, sign) in signs.iter_mut().enumerate() {
        let [a, b, c] = [0, 1, 2].map(|k| corners_px[(i + k) % 4]);
        *sign = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
        area2 += a[0] * b[1] - b[0] * a[1];
    }
    let all_positive = signs.iter().all(|&s| s > 0.0);
    let all_negative = signs.iter().all(|&s| s < 0.0);
    (all_positive || all_negative) && area2.abs() >= 2.0
}

/// RMS reprojection error of a pose, pixels (a point behind the camera counts as infinitely far).
pub fn reprojection_rms_px(
    corners_px: &[[f64; 2]; 4],
    side_m: f64,
    intrinsics: &Intrinsics,
    cam_from_marker: &Rotation3<f64>,
    pos_cam_m: &Vector3<f64>,
) -> f64 {
    let mut sum_sq = 0.0;
    for (corner, observed) in marker_corners(side_m).iter().zip(corners_px) {
        match intrinsics.project(&(cam_from_marker * corner + pos_cam_m)) {
            Some(px) => {
                sum_sq += sq(px[0] - observed[0]) + sq(px[1] - observed[1]);
            }
            None => return f64::INFINITY,
        }
    }
    libm::sqrt(sum_sq / 4.0)
}

/// The homography (h22 = 1) taking the model square to the normalized image corners.
fn square_homography(model: &[Vector2<f64>; 4], image: &[Vector2<f64>; 4]) -> Result<Matrix3<f64>, IppeError> {
    let mut a = SMatrix::<f64, 8, 8>::zeros();
    let mut b = SVector::<f64, 8>::zeros();
    for (i, (m, p)) in model.iter().zip(image).enumerate() {
        let (r0, r1) = (2 * i, 2 * i + 1);
        a.row_mut(r0)
            .copy_from_slice(&[m.x, m.y, 1.0, 0.0, 0.0, 0.0, -p.x * m.x, -p.x * m.y]);
        a.row_mut(r1)
            .copy_from_slice(&[0.0, 0.0, 0.0, m.x, m.y, 1.0, -p.y * m.x, -p.y * m.y]);
        b[r0] = p.x;
        b[r1] = p.y;
    }
    let h = a.lu().solve(&b).ok_or(IppeError::DegenerateCorners)?;
    if !h.iter().all(|v| v.is_finite()) {
        return Err(IppeError::DegenerateCorners);
    }
    Ok(Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], 1.0))
}

/// The rotation taking the unit z axis onto the direction of `v` (Rodrigues about z x v).
fn rotation_z_to(v: &Vector3<f64>) -> Matrix3<f64> {
    let n = v.normalize();
    let c = n.z;
    // v points exactly away from the optical axis: rotate by pi about x.
    if (1.0 + c).abs() < f64::from(f32::EPSILON) {
        return Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0);
    }
    let d = 1.0 / (1.0 + c);
    Matrix3::new(
        1.0 - n.x * n.x * d,
        -n.x * n.y * d,
        n.x,
        -n.x * n.y * d,
        1.0 - n.y * n.y * d,
        n.y,
        -n.x,
        -n.y,
        1.0 - (n.x * n.x + n.y * n.y) * d,
    )
}

/// The two IPPE rotations from the homography's Jacobian at the centre and the centre's image.
fn ippe_rotations(jac: &nalgebra::Matrix2<f64>, centre: &Vector2<f64>) -> Option<(Rotation3<f64>, Rotation3<f64>)> {
    // Rotate the camera so the line of sight through the centre becomes its z axis; in that
    // frame the projection is locally affine and the 2x2 block of the rotation is J scaled.
    let rv = rotation_z_to(&Vector3::new(centre.x, centre.y, 1.0));
    let b = nalgebra::Matrix2::new(
        rv[(0, 0)] - centre.x * rv[(2, 0)],
        rv[(0, 1)] - centre.x * rv[(2, 1)],
        rv[(1, 0)] - centre.y * rv[(2, 0)],
        rv[(1, 1)] - centre.y * rv[(2, 1)],
    );
    let a = b.try_inverse()? * jac;
    let ata = a * a.transpose();
    let gamma_sq =
        0.5 * (ata[(0, 0)] + ata[(1, 1)] + libm::sqrt(sq(ata[(0, 0)] - ata[(1, 1)]) + 4.0 * sq(ata[(0, 1)])));
    let gamma = libm::sqrt(gamma_sq);
    if !gamma.is_finite() || gamma < f64::from(f32::EPSILON) {
        return None;
    }
    let r = a / gamma;
    // Complete the two columns to unit length; their dot product fixes the relative sign.
    let b0 = libm::sqrt((1.0 - sq(r[(0, 0)]) - sq(r[(1, 0)])).max(0.0));
    let mut b1 = libm::sqrt((1.0 - sq(r[(0, 1)]) - sq(r[(1, 1)])).max(0.0));
    if -(r[(0, 0)] * r[(0, 1)] + r[(1, 0)] * r[(1, 1)]) < 0.0 {
        b1 = -b1;
    }
    let build = |sign: f64| {
        let c0 = Vector3::new(r[(0, 0)], r[(1, 0)], sign * b0);
        let c1 = Vector3::new(r[(0, 1)], r[(1, 1)], sign * b1);
        let c2 = c0.cross(&c1);
        Rotation3::from_matrix_unchecked(rv * Matrix3::from_columns(&[c0, c1, c2]))
    };
    Some((build(1.0), build(-1.0)))
}

/// The translation minimizing the algebraic projection error for a given rotation.
fn least_squares_translation(
    model: &[Vector2<f64>; 4],
    image: &[Vector2<f64>; 4],
    rotation: &Rotation3<f64>,
) -> Vector3<f64> {
    // Each point gives t_x - u t_z = u (r3 . X) - r1 . X and t_y - v t_z = v (r3 . X) - r2 . X.
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    let m = rotation.matrix();
    for (x, p) in model.iter().zip(image) {
        let rx = m[(0, 0)] * x.x + m[(0, 1)] * x.y;
        let ry = m[(1, 0)] * x.x + m[(1, 1)] * x.y;
        let rz = m[(2, 0)] * x.x + m[(2, 1)] * x.y;
        let rows = [
            (Vector3::new(1.0, 0.0, -p.x), p.x * rz - rx),
            (Vector3::new(0.0, 1.0, -p.y), p.y * rz - ry),
        ];
        for (row, rhs) in rows {
            ata += row * row.transpose();
            atb += row * rhs;
        }
    }
    // A^T A is invertible for any four distinct image points (its first block is 4 I).
    ata.try_inverse().map_or(Vector3::repeat(f64::NAN), |inv| inv * atb)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn intrinsics() -> Intrinsics {
        Intrinsics {
            fx_px: 600.0,
            fy_px: 600.0,
            cx_px: 320.0,
            cy_px: 240.0,
            width_px: 640.0,
            height_px: 480.0,
        }
    }

    fn project(rotation: &Rotation3<f64>, t: &Vector3<f64>, side_m: f64) -> [[f64; 2]; 4] {
        marker_corners(side_m).map(|c| {
            intrinsics()
                .project(&(rotation * c + t))
                .expect("test marker is in front of the camera")
        })
    }

    #[test]
    fn exact_corners_give_the_true_pose_with_zero_error() {
        let rotation = UnitQuaternion::from_euler_angles(2.6, 0.3, -0.4).to_rotation_matrix();
        let t = Vector3::new(0.1, -0.05, 1.2);
        let poses = ippe_square(&project(&rotation, &t, 0.2), 0.2, &intrinsics()).expect("a well-posed marker view");
        assert!(poses[0].reprojection_error_px < 1e-9);
        assert!((poses[0].cam_from_marker.matrix() - rotation.matrix()).norm() < 1e-9);
        assert!((poses[0].pos_cam_m - t).norm() < 1e-9);
        // The other solution is the marker mirrored about a plane parallel to the image.
        assert!(poses[1].reprojection_error_px > poses[0].reprojection_error_px);
        assert!(poses[1].cam_from_marker.angle_to(&rotation) > 1e-3);
    }

    #[test]
    fn two_solutions_have_similar_error_at_range() {
        let rotation = UnitQuaternion::from_euler_angles(3.1, 0.05, 0.0).to_rotation_matrix();
        let poses = ippe_square(
            &project(&rotation, &Vector3::new(0.0, 0.0, 8.0), 0.2),
            0.2,
            &intrinsics(),
        )
        .expect("a distant but valid marker view");
        assert!(poses[1].reprojection_error_px < 0.2);
    }

    #[test]
    fn degenerate_and_non_finite_corners_are_errors() {
        let k = intrinsics();
        let collinear = [[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]];
        assert_eq!(ippe_square(&collinear, 0.2, &k), Err(IppeError::DegenerateCorners));
        let repeated = [[10.0, 10.0]; 4];
        assert!(ippe_square(&repeated, 0.2, &k).is_err());
        let nan = [[f64::NAN, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        assert_eq!(ippe_square(&nan, 0.2, &k), Err(IppeError::NonFinite));
        let square = [[300.0, 200.0], [340.0, 200.0], [340.0, 240.0], [300.0, 240.0]];
        assert_eq!(ippe_square(&square, 0.0, &k), Err(IppeError::NonPositiveSide));
    }
}
