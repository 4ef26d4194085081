//! IPPE-square against OpenCV's `solvePnPGeneric(..., SOLVEPNP_IPPE_SQUARE)` on the same corners.

use slung_firmware::vision::nalgebra::{Rotation3, UnitQuaternion, Vector3};
use slung_firmware::vision::{Intrinsics, ippe_square, marker_corners};

const SIDE_M: f64 = 0.2;

/// Reads corners (8 numbers a line) from argv, prints per line both solutions as
/// 9 rotation entries + 3 translation entries each.
const OPENCV_SCRIPT: &str = r#"
import sys
import numpy as np
import cv2
fx, fy, cx, cy, side = (float(v) for v in sys.argv[1:6])
K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], dtype=np.float64)
h = side / 2
obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], dtype=np.float64)
for line in sys.argv[6].strip().split(";"):
    img = np.array([float(v) for v in line.split(",")], dtype=np.float64).reshape(4, 1, 2)
    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, K, None, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    out = []
    for r, t in zip(rvecs, tvecs):
        R, _ = cv2.Rodrigues(r)
        out.extend(R.reshape(-1).tolist())
        out.extend(t.reshape(-1).tolist())
    print(" ".join(repr(v) for v in out))
"#;

/// A small deterministic generator, so the test needs no RNG crate.
struct SplitMix(u64);

impl SplitMix {
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        lo + (hi - lo) * (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

#[test]
fn ippe_square_matches_opencv_solve_pnp_generic_on_both_solutions() {
    let k = Intrinsics {
        fx_px: 612.5,
        fy_px: 608.25,
        cx_px: 321.0,
        cy_px: 238.5,
        width_px: 640.0,
        height_px: 480.0,
    };
    let mut rng = SplitMix(0x5EED);
    let mut cases = Vec::new();
    while cases.len() < 60 {
        // Marker facing the camera within 70 deg, 0.4 m to 6 m away, anywhere in view.
        let tilt = UnitQuaternion::from_euler_angles(
            rng.uniform(-1.2, 1.2),
            rng.uniform(-1.2, 1.2),
            rng.uniform(-std::f64::consts::PI, std::f64::consts::PI),
        );
        let rotation: Rotation3<f64> =
            (UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0) * tilt).to_rotation_matrix();
        let z = rng.uniform(0.4, 6.0);
        let t = Vector3::new(rng.uniform(-0.3, 0.3) * z, rng.uniform(-0.2, 0.2) * z, z);
        let corners: Vec<[f64; 2]> = marker_corners(SIDE_M)
            .iter()
            .filter_map(|c| k.project(&(rotation * c + t)))
            .map(|[u, v]| [u + rng.uniform(-0.5, 0.5), v + rng.uniform(-0.5, 0.5)])
            .collect();
        let Ok(corners) = <[[f64; 2]; 4]>::try_from(corners) else {
            continue;
        };
        if ippe_square(&corners, SIDE_M, &k).is_ok() {
            cases.push(corners);
        }
    }
    let joined = cases
        .iter()
        .map(|c| {
            c.iter()
                .flat_map(|p| p.iter().map(|v| format!("{v:.17e}")))
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect::<Vec<_>>()
        .join(";");
    let args = [k.fx_px, k.fy_px, k.cx_px, k.cy_px, SIDE_M].map(|v| format!("{v:.17e}"));
    let mut argv: Vec<&str> = args.iter().map(String::as_str).collect();
    argv.push(&joined);
    let output = slung_tests::run_python(OPENCV_SCRIPT, &argv);
    let lines: Vec<&str> = output.lines().collect();
    assert_eq!(lines.len(), cases.len(), "one OpenCV answer per case");

    let mut worst = 0.0f64;
    for (i, (corners, line)) in cases.iter().zip(&lines).enumerate() {
        let theirs: Vec<f64> = line
            .split_whitespace()
            .map(|v| v.parse().expect("OpenCV prints floats"))
            .collect();
        assert_eq!(theirs.len(), 24, "case {i}: OpenCV returns two solutions");
        let ours = ippe_square(corners, SIDE_M, &k).expect("accepted above");
        let flat = |j: usize| -> Vec<f64> {
            let r = ours[j].cam_from_marker.matrix();
            let mut v: Vec<f64> = (0..3).flat_map(|row| (0..3).map(move |col| r[(row, col)])).collect();
            v.extend(ours[j].pos_cam_m.iter());
            v
        };
        let distance = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0f64, f64::max);
        let (o0, o1) = (flat(0), flat(1));
        let (c0, c1) = (&theirs[..12], &theirs[12..]);
        // Order-independent: OpenCV sorts by a float32 error, which may swap near-ties.
        let same = distance(&o0, c0).max(distance(&o1, c1));
        let swapped = distance(&o0, c1).max(distance(&o1, c0));
        let d = same.min(swapped);
        assert!(
            d < 1e-6,
            "case {i}: max difference {d:e} from OpenCV\nours {o0:?} {o1:?}\ntheirs {theirs:?}"
        );
        worst = worst.max(d);
    }
    eprintln!("IPPE vs OpenCV: {} cases, worst difference {worst:e}", cases.len());
}
