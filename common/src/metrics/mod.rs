//! Benchmark metrics (docs/method.md §12): pure functions in `f64`.
//!
//! - correspondences: inlier ratio (IR), feature match recall (FMR);
//! - pose errors: RRE, RTE, the KITTI success test;
//! - 3DMatch: `rmse2` (the official `computeTransformationErr`), the information matrix
//!   `gt.info` holds, and registration recall (RR) per scene and over scenes;
//! - keypoints and patches: keypoint repeatability (KR), patch inlier ratio (PIR).

mod correspondence;
mod keypoint;
mod pose_error;
mod recall;
mod rmse;
#[cfg(test)]
mod testutil;

pub use correspondence::{feature_match_recall, inlier_ratio, FMR_INLIER_RATIO};
pub use keypoint::{keypoint_repeatability, patch_inlier_ratio, patch_overlap};
pub use pose_error::{kitti_registered, rre_deg, rte_m, KITTI_MAX_RRE_DEG, KITTI_MAX_RTE_M};
pub use recall::{counts_for_recall, registration_recall, PairOutcome, RecallSummary, SceneRecall};
pub use rmse::{
    information_matrix, relative_quaternion_wxyz, rmse2, rmse2_registered, transform_information,
    RMSE2_THRESHOLD,
};
