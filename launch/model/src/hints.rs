//! What a failed registration tells the user to try: the messages name the option that
//! would change the outcome (`--ransac-iters`, `--voxel-size`) and the clouds' size, since
//! clouds in millimetres (or any unit but metres) are the usual cause of "no
//! correspondences" (every threshold and voxel size of d3former is in metres).

use d3former_common::PointCloud;
use d3former_pose::PoseError;

use crate::registration::{Method, Scene};

/// `[dx, dy, dz]` of the bounding box (zero for an empty cloud).
pub fn extent(cloud: &PointCloud) -> [f32; 3] {
    cloud.bounds().map_or([0.0; 3], |(lo, hi)| {
        [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]]
    })
}

/// Bounding-box diagonals beyond this (in file units) are not a scan of metres: a room in
/// millimetres spans thousands, a LiDAR sweep in metres a few hundred at most.
const NOT_METRES_DIAGONAL: f32 = 1000.0;

/// The message of "fewer than 3 correspondences": what the front end ran with.
pub fn too_few_correspondences(
    n: usize,
    method: Method,
    scene: Scene,
    voxel_size_m: f32,
) -> String {
    let front = match method {
        Method::Fpfh => format!("FPFH at voxel size {voxel_size_m} m ({scene} scene)"),
        Method::Learned => format!("the learned model ({scene} scene)"),
    };
    format!(
        "only {n} correspondences (need at least 3) from {front}: d3former works in metres, so clouds in \
         other units (e.g. millimetres) need scaling; or set --voxel-size / --scene"
    )
}

/// The clouds' extents, appended to a "too few correspondences" failure where the clouds
/// are at hand (`register`, the Python package).
pub fn extents_note(source: &PointCloud, target: &PointCloud) -> String {
    let show = |e: [f32; 3]| format!("{:.3} x {:.3} x {:.3}", e[0], e[1], e[2]);
    let (es, et) = (extent(source), extent(target));
    let diag = |e: [f32; 3]| (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
    let mut note = format!(
        "; the clouds span {} (source) and {} (target) in file units",
        show(es),
        show(et)
    );
    if diag(es).max(diag(et)) > NOT_METRES_DIAGONAL {
        note.push_str(": over 1000 units across, probably millimetres (scale the points by 0.001)");
    }
    note
}

/// A pose estimator's error as one message with a hint, without repeating the estimator's
/// name when the error already starts with it (`ransac: no valid hypothesis ...`).
pub fn pose_failure(estimator: &str, err: &PoseError, correspondences: usize) -> String {
    let text = err.to_string();
    let text = if text.starts_with(&format!("{estimator}:")) {
        text
    } else {
        format!("{estimator}: {text}")
    };
    match err {
        PoseError::NoValidHypothesis { .. } => format!(
            "{text} over {correspondences} correspondences: raise --ransac-iters (Python: ransac_iters), \
             or check that the clouds overlap and are in metres"
        ),
        _ => text,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ransac_failure_names_the_option_once() {
        let msg = pose_failure(
            "ransac",
            &PoseError::NoValidHypothesis { iterations: 10 },
            42,
        );
        assert!(
            msg.starts_with("ransac: no valid hypothesis in 10 iterations over 42"),
            "{msg}"
        );
        assert_eq!(msg.matches("ransac:").count(), 1, "{msg}");
        assert!(msg.contains("--ransac-iters"), "{msg}");
        let other = pose_failure("svd", &PoseError::ZeroWeights { count: 3 }, 3);
        assert_eq!(other, "svd: all 3 weights are zero");
    }

    #[test]
    fn millimetre_clouds_are_called_out() {
        let mm = PointCloud::new(vec![[0.0, 0.0, 0.0], [3000.0, 2500.0, 2400.0]]);
        let m = PointCloud::new(vec![[0.0, 0.0, 0.0], [3.0, 2.5, 2.4]]);
        assert!(extents_note(&mm, &mm).contains("millimetres"));
        let note = extents_note(&m, &m);
        assert!(
            note.contains("3.000 x 2.500 x 2.400") && !note.contains("millimetres"),
            "{note}"
        );
        let few = too_few_correspondences(0, Method::Fpfh, Scene::Outdoor, 0.3);
        assert!(
            few.contains("0.3 m") && few.contains("--voxel-size") && few.contains("metres"),
            "{few}"
        );
    }
}
