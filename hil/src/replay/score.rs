//! The estimation against a log's truth (the replay JSON's `estimator`): each re-run load
//! estimate against the truth pose interpolated at the estimate's sample time, over the phases
//! the demo scores too (the load hangs and the formation is settled).

use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;
use slung_proto::msg::{LoadPoseEstimate, VehicleOdometry};

use crate::demo::record::{attitude_error_deg, rms};

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EstimatorScore {
    pub pos_rms_m: f64,
    pub att_rms_deg: f64,
    pub samples: usize,
}

fn v3(a: [f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(a[0]), f64::from(a[1]), f64::from(a[2]))
}

fn quat(q: [f32; 4]) -> UnitQuaternion<f64> {
    let [w, x, y, z] = q.map(f64::from);
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z))
}

/// The truth pose at `t_us`, interpolated between the samples around it (sorted by timestamp);
/// `None` outside their span or across a gap of more than a second.
fn truth_at(truth: &[VehicleOdometry], t_us: u64) -> Option<(Vector3<f64>, UnitQuaternion<f64>)> {
    let after = truth.partition_point(|s| s.timestamp < t_us);
    let b = truth.get(after)?;
    let a = if b.timestamp == t_us {
        b
    } else {
        truth.get(after.checked_sub(1)?)?
    };
    if b.timestamp - a.timestamp > 1_000_000 {
        return None;
    }
    let k = if b.timestamp > a.timestamp {
        (t_us - a.timestamp) as f64 / (b.timestamp - a.timestamp) as f64
    } else {
        0.0
    };
    let pos = v3(a.position).lerp(&v3(b.position), k);
    let q = quat(a.q).try_slerp(&quat(b.q), k, 1e-9).unwrap_or_else(|| quat(a.q));
    Some((pos, q))
}

/// Scores `estimates` (each with whether its phase is scored) against `truth`; `None` when no
/// estimate falls inside the truth's span.
pub fn score(estimates: &[(LoadPoseEstimate, bool)], truth: &[VehicleOdometry]) -> Option<EstimatorScore> {
    let mut truth = truth.to_vec();
    truth.sort_by_key(|s| s.timestamp);
    // (position error m, attitude error deg) of each scored estimate, as the demo measures them.
    let errors: Vec<(f64, f64)> = estimates
        .iter()
        .filter(|(e, scored)| *scored && e.source != LoadPoseEstimate::SOURCE_NONE)
        .filter_map(|(e, _)| {
            let (pos, q) = truth_at(&truth, e.timestamp_sample)?;
            let q_wxyz = [q.w, q.i, q.j, q.k];
            Some((
                (v3(e.position) - pos).norm(),
                attitude_error_deg(e.q.map(f64::from), q_wxyz),
            ))
        })
        .collect();
    Some(EstimatorScore {
        pos_rms_m: rms(errors.iter().map(|e| e.0))?,
        att_rms_deg: rms(errors.iter().map(|e| e.1))?,
        samples: errors.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(t_us: u64, x: f32, yaw_deg: f32) -> VehicleOdometry {
        let q = UnitQuaternion::from_euler_angles(0.0, 0.0, f64::from(yaw_deg).to_radians());
        VehicleOdometry {
            timestamp: t_us,
            position: [x, 0.0, -1.0],
            q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            ..VehicleOdometry::default()
        }
    }

    fn estimate(t_us: u64, x: f32) -> LoadPoseEstimate {
        LoadPoseEstimate {
            timestamp: t_us + 5_000,
            timestamp_sample: t_us,
            source: LoadPoseEstimate::SOURCE_FILTER,
            position: [x, 0.0, -1.0],
            q: [1.0, 0.0, 0.0, 0.0],
            ..LoadPoseEstimate::default()
        }
    }

    #[test]
    fn errors_are_taken_against_the_truth_interpolated_at_the_sample_time() {
        // Truth moves 1 m and turns 20 degrees between 1 s and 2 s.
        let truth = [truth(2_000_000, 1.0, 20.0), truth(1_000_000, 0.0, 0.0)];
        let estimates = [
            // Halfway: the truth is at x = 0.5, yaw 10 degrees; this estimate is 0.1 m off.
            (estimate(1_500_000, 0.6), true),
            // Not scored (its phase), outside the span, or without a source: left out.
            (estimate(1_500_000, 9.0), false),
            (estimate(2_500_000, 9.0), true),
            (
                LoadPoseEstimate {
                    source: LoadPoseEstimate::SOURCE_NONE,
                    ..estimate(1_200_000, 9.0)
                },
                true,
            ),
        ];
        let s = score(&estimates, &truth).expect("one estimate in the span");
        assert_eq!(s.samples, 1);
        assert!((s.pos_rms_m - 0.1).abs() < 1e-6, "{s:?}");
        assert!((s.att_rms_deg - 10.0).abs() < 1e-3, "{s:?}");
        assert_eq!(score(&estimates[1..], &truth), None);
    }
}
