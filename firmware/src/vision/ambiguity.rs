//! The choice between IPPE's two solutions (thesis Eq. 4.7, 4.8) and its temporal consistency.
//!
//! At range the two solutions reproject almost equally well, so the reprojection error alone
//! flips between them. The expected marker rotation in the camera (from the formation before
//! the filter is valid, from the filter after) picks the right one; without a prior, the
//! solution closest to the previous choice keeps the sequence from jumping.

use nalgebra::Rotation3;

use super::ippe::MarkerPose;

/// What decided the choice.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChoiceBasis {
    /// The second solution reprojects so badly that the first is certain.
    Reprojection,
    /// Geodesic distance to the expected rotation (Eq. 4.8).
    Prior,
    /// Geodesic distance to the previous choice from the same camera.
    Temporal,
    /// Nothing else known: the lower reprojection error.
    LowestError,
}

/// When the reprojection error alone is trusted over the prior.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AmbiguityConfig {
    /// The second solution's error must exceed this multiple of the first's ...
    pub decisive_error_ratio: f64,
    /// ... and this many pixels.
    pub decisive_error_px: f64,
}

impl Default for AmbiguityConfig {
    fn default() -> Self {
        Self {
            decisive_error_ratio: 4.0,
            decisive_error_px: 4.0,
        }
    }
}

/// The chosen solution and why.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Choice {
    pub pose: MarkerPose,
    /// Index into the solutions as IPPE sorted them (0: lower reprojection error).
    pub index: usize,
    pub basis: ChoiceBasis,
}

/// Picks one of IPPE's solutions (sorted by reprojection error, as `ippe_square` returns them).
///
/// `expected` is the prior rotation of the marker in the camera (Eq. 4.7/4.8), `previous` the
/// last rotation chosen for this camera, if recent.
pub fn choose_solution(
    solutions: &[MarkerPose; 2],
    expected: Option<&Rotation3<f64>>,
    previous: Option<&Rotation3<f64>>,
    config: &AmbiguityConfig,
) -> Choice {
    let [best, other] = solutions;
    let decisive = other.reprojection_error_px > config.decisive_error_px
        && other.reprojection_error_px > config.decisive_error_ratio * best.reprojection_error_px;
    let (index, basis) = if decisive {
        (0, ChoiceBasis::Reprojection)
    } else if let Some(reference) = expected {
        (closest(solutions, reference), ChoiceBasis::Prior)
    } else if let Some(reference) = previous {
        (closest(solutions, reference), ChoiceBasis::Temporal)
    } else {
        (0, ChoiceBasis::LowestError)
    };
    Choice {
        pose: solutions[index],
        index,
        basis,
    }
}

fn closest(solutions: &[MarkerPose; 2], reference: &Rotation3<f64>) -> usize {
    let d0 = solutions[0].cam_from_marker.angle_to(reference);
    let d1 = solutions[1].cam_from_marker.angle_to(reference);
    usize::from(d1 < d0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn pose(roll: f64, err: f64) -> MarkerPose {
        MarkerPose {
            cam_from_marker: UnitQuaternion::from_euler_angles(roll, 0.0, 0.0).to_rotation_matrix(),
            pos_cam_m: Vector3::new(0.0, 0.0, 5.0),
            reprojection_error_px: err,
        }
    }

    #[test]
    fn prior_overrides_a_slightly_lower_reprojection_error() {
        let solutions = [pose(3.0, 0.50), pose(2.6, 0.55)];
        let expected = UnitQuaternion::from_euler_angles(2.62, 0.0, 0.0).to_rotation_matrix();
        let choice = choose_solution(&solutions, Some(&expected), None, &AmbiguityConfig::default());
        assert_eq!((choice.index, choice.basis), (1, ChoiceBasis::Prior));
    }

    #[test]
    fn decisive_reprojection_error_overrides_a_wrong_prior() {
        let solutions = [pose(3.0, 0.5), pose(2.6, 12.0)];
        let expected = UnitQuaternion::from_euler_angles(2.6, 0.0, 0.0).to_rotation_matrix();
        let choice = choose_solution(&solutions, Some(&expected), None, &AmbiguityConfig::default());
        assert_eq!((choice.index, choice.basis), (0, ChoiceBasis::Reprojection));
    }

    #[test]
    fn previous_choice_keeps_the_sequence_consistent_without_a_prior() {
        let previous = UnitQuaternion::from_euler_angles(2.58, 0.0, 0.0).to_rotation_matrix();
        let solutions = [pose(3.0, 0.50), pose(2.6, 0.52)];
        let choice = choose_solution(&solutions, None, Some(&previous), &AmbiguityConfig::default());
        assert_eq!((choice.index, choice.basis), (1, ChoiceBasis::Temporal));
        let choice = choose_solution(&solutions, None, None, &AmbiguityConfig::default());
        assert_eq!((choice.index, choice.basis), (0, ChoiceBasis::LowestError));
    }
}
