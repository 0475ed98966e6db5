//! Relative rotation and translation errors, and the KITTI success test.

use crate::Transform;

/// KITTI: registered when RRE is below this (degrees)...
pub const KITTI_MAX_RRE_DEG: f64 = 5.0;
/// ...and RTE below this (metres).
pub const KITTI_MAX_RTE_M: f64 = 2.0;

/// RRE = `arccos((tr(R_est^T R_gt) - 1) / 2)` in degrees, the cosine clamped to [-1, 1].
pub fn rre_deg(t_est: &Transform, t_gt: &Transform) -> f64 {
    let r_est = t_est.fixed_view::<3, 3>(0, 0);
    let r_gt = t_gt.fixed_view::<3, 3>(0, 0);
    let cos = (((r_est.transpose() * r_gt).trace() - 1.0) / 2.0).clamp(-1.0, 1.0);
    cos.acos().to_degrees()
}

/// RTE = `|t_est - t_gt|` in metres.
pub fn rte_m(t_est: &Transform, t_gt: &Transform) -> f64 {
    (t_est.fixed_view::<3, 1>(0, 3) - t_gt.fixed_view::<3, 1>(0, 3)).norm()
}

/// KITTI: RRE < 5 deg and RTE < 2 m.
pub fn kitti_registered(t_est: &Transform, t_gt: &Transform) -> bool {
    rre_deg(t_est, t_gt) < KITTI_MAX_RRE_DEG && rte_m(t_est, t_gt) < KITTI_MAX_RTE_M
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::testutil::pose;
    use nalgebra::Vector3;

    #[test]
    fn rre_of_ten_degrees_is_ten() {
        let gt = pose(
            Vector3::new(1.0, 2.0, -0.5),
            30.0,
            Vector3::new(1.0, 2.0, 3.0),
        );
        let delta = pose(Vector3::new(0.3, -1.0, 0.2), 10.0, Vector3::zeros());
        let est = gt * delta;
        assert!((rre_deg(&est, &gt) - 10.0).abs() < 1e-9);
        assert!(rre_deg(&gt, &gt).abs() < 1e-6);
        let flip = pose(Vector3::z(), 180.0, Vector3::zeros());
        assert!((rre_deg(&flip, &Transform::identity()) - 180.0).abs() < 1e-6);
    }

    #[test]
    fn rte_and_kitti_thresholds() {
        let gt = pose(Vector3::z(), 0.0, Vector3::new(1.0, 0.0, 0.0));
        let est = pose(Vector3::z(), 4.0, Vector3::new(1.0, 1.5, 0.0));
        assert!((rte_m(&est, &gt) - 1.5).abs() < 1e-12);
        assert!(kitti_registered(&est, &gt));
        let far = pose(Vector3::z(), 4.0, Vector3::new(1.0, 2.5, 0.0));
        assert!(!kitti_registered(&far, &gt));
        let turned = pose(Vector3::z(), 6.0, Vector3::new(1.0, 0.0, 0.0));
        assert!(!kitti_registered(&turned, &gt));
    }
}
